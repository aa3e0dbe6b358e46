"""The fair rivals of the RBFNN (issue 20): the two-degree-of-freedom PID+G with conditional
integration (``pidg_2dof``), the network's linear ablation (``basis = "constant"``), and the
linear equivalence near e = 0 that motivates both."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO

from pdrbf_pin.controllers import (
    PAPER_KD,
    PAPER_KP,
    PDGravityController,
    PIDGravity2DOFController,
    PIDGravityController,
    RBFNNController,
)
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, StepDisturbance, simulate

KP, KD = np.array(PAPER_KP), np.array(PAPER_KD)
KI = np.array([30.0, 10.0])
PERIOD = 1e-3  # T_c [s]
STEPS = StepReference.create([0.5, 0.3], [0.0, 0.4])


def _sample(controller, q, v, q_d, v_d):
    """One control sample (torque, then the update) of a single run; returns τ [N·m]."""
    zeros = np.zeros(controller.n)
    state = (np.asarray(value, float) for value in (q, v, q_d, v_d))
    return controller.step(*state, zeros)


def test_unit_weights_are_pidg_bit_for_bit(paper_arm):
    """b = c = 1 and an effort limit never reached: the same law as pidg, the same bits (the
    weights' terms are exactly 0); with a disturbance so the integrator works."""
    settings = SimulationSettings(1.5, PERIOD)
    disturbance = StepDisturbance(0.7, (3.0, -2.0))
    pidg = PIDGravityController(paper_arm, KP, KD, KI, integral_limit=[4.0, 2.0])
    two_dof = PIDGravity2DOFController(
        paper_arm,
        KP,
        KD,
        KI,
        integral_limit=[4.0, 2.0],
        setpoint_weight_p=1.0,
        setpoint_weight_d=1.0,
        operating_point=[0.3, -0.2],
    )
    ours, theirs = (
        simulate(paper_arm, law, STEPS, settings, disturbance=disturbance)[0]
        for law in (two_dof, pidg)
    )
    for name in ("q", "v", "tau"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)
    for name in ("tau_pd", "tau_i", "tau_g"):
        np.testing.assert_array_equal(ours.signals[name], theirs.signals[name], err_msg=name)


def test_setpoint_weights_act_on_the_reference_only(paper_arm):
    """τ = Ĝ(q) + K_p(b(q_d − q̄) − (q − q̄)) + K_d(c q̇_d − q̇) + K_i z at z = 0, and the
    integrator then steps by T_c·e with the unweighted error."""
    b, c, anchor = np.array([0.25, 0.6]), np.array([0.0, 0.5]), np.array([0.1, -0.3])
    controller = PIDGravity2DOFController(
        paper_arm,
        KP,
        KD,
        KI,
        integral_limit=100.0,
        setpoint_weight_p=b,
        setpoint_weight_d=c,
        operating_point=anchor,
    )
    controller.start(1, period=PERIOD)
    q, v = np.array([0.2, 0.1]), np.array([0.5, -1.0])
    q_d, v_d = np.array([0.7, -0.4]), np.array([1.5, 2.0])
    tau = _sample(controller, q, v, q_d, v_d)
    expected = paper_arm.gravity(q) + KP * (b * (q_d - anchor) - (q - anchor)) + KD * (c * v_d - v)
    np.testing.assert_allclose(tau, expected, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(controller.integral[0], PERIOD * (q_d - q), rtol=1e-15)


def test_conditional_integration_holds_past_the_effort_limit(paper_arm):
    """Joint 1 demands more than its limit with e > 0: its integrator holds; joint 2, below its
    limit, integrates; a demand past the limit with e of the other sign integrates (unwinds).
    pidg in the same state integrates both."""
    limits = [5.0, 50.0]
    controller = PIDGravity2DOFController(
        paper_arm, KP, KD, KI, integral_limit=100.0, effort_limit=limits
    )
    pidg = PIDGravityController(paper_arm, KP, KD, KI, integral_limit=100.0)
    q, v = np.zeros(2), np.zeros(2)
    q_d = np.array([0.5, 0.05])  # K_p e ≈ [24.9, 0.92] N·m (+ b-weighted, + Ĝ(0))
    pidg.start(1, period=PERIOD)
    _sample(pidg, q, v, q_d, np.zeros(2))
    controller.start(1, period=PERIOD)
    tau = _sample(controller, q, v, q_d, np.zeros(2))
    assert tau[0] > limits[0]  # the case is the one meant: joint 1 past its limit,
    assert abs(tau[1]) < limits[1]  # joint 2 within it
    np.testing.assert_array_equal(controller.integral[0], [0.0, PERIOD * 0.05])
    np.testing.assert_array_equal(pidg.integral[0], PERIOD * q_d)
    # Wound up (z_1 > 0), past the limit with e_1 < 0: integrating unwinds, so it does.
    controller.integral[0] = [1.0, 0.0]
    tau = _sample(controller, [0.6, 0.0], np.zeros(2), [0.5, 0.0], np.zeros(2))
    assert tau[0] > limits[0]
    np.testing.assert_allclose(controller.integral[0, 0], 1.0 - PERIOD * 0.1, rtol=1e-14)


def test_pidg_2dof_defaults_and_table_errors():
    setup = Experiment.load(
        REPO / "experiments/paper/step.toml",
        [
            "duration=6.0",  # joint 2 steps at 5 s: the default integral limit sees it
            "controllers.pidg.type=pidg",
            "controllers.two.type=pidg_2dof",
            "controllers.ipd.type=pidg_2dof",
            "controllers.ipd.setpoint_weight_p=0.0",
        ],
    ).build()
    pidg, two, ipd = (setup.controller(name) for name in ("pidg", "two", "ipd"))
    for name in ("kp", "kd", "ki"):
        np.testing.assert_array_equal(getattr(two, name), getattr(pidg, name), err_msg=name)
    np.testing.assert_array_equal(two.setpoint_weight_p, [0.5, 0.5])
    np.testing.assert_array_equal(two.setpoint_weight_d, [1.0, 1.0])
    np.testing.assert_array_equal(two.effort_limit, setup.nominal.effort_limits)
    # The integral must also hold the share K_p(1 − b)·|q_d − q0| the P term leaves it.
    share = ipd.kp * np.array([0.5011, 0.2970])
    assert np.all(ipd.integral_limit >= share)
    assert np.all(ipd.integral_limit > two.integral_limit)
    for override, message in [
        ("setpoint_weight_p=1.5", r"setpoint_weight_p: expected weights in \[0, 1\], got"),
        ("setpoint_weight_d=[0.5, -0.1]", r"setpoint_weight_d: expected weights in \[0, 1\]"),
        ("setpoint_weight_p=[0.5, 0.5, 0.5]", r"setpoint_weight_p: expected 2 values"),
        ("effort_limit=[10.0, 0.0]", r"effort_limit: expected 2 limits > 0"),
    ]:
        with pytest.raises(ConfigError, match=message):
            Experiment.load(
                REPO / "experiments/paper/step.toml",
                ["controllers.x.type=pidg_2dof", f"controllers.x.{override}"],
            ).build()


def test_constant_neuron_weight_is_the_running_sum_of_alpha_pd(paper_arm):
    """φ ≡ 1: W_j(k) = α Σ_{i<k} τ_PD,j(i) (the logged W is the one of sample k's torque),
    τ_NN = W; the centres of a Gaussian basis are refused."""
    alpha = 0.02
    controller = RBFNNController(paper_arm, KP, KD, alpha=alpha, basis="constant")
    assert controller.weights.shape == (2, 1)
    result = simulate(paper_arm, controller, STEPS, SimulationSettings(0.6, PERIOD))[0]
    weights, tau_pd = result.signals["weights"][:, :, 0], result.signals["tau_pd"]
    running = np.vstack([np.zeros((1, 2)), np.cumsum(alpha * tau_pd[:-1], axis=0)])
    np.testing.assert_allclose(weights, running, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(result.signals["tau_nn"], weights)
    assert np.abs(weights[-1]).min() > 1.0  # the sum is far from 0: the check has teeth
    table = ["controllers.x.type=pdg_rbfnn", 'controllers.x.basis="constant"']
    setup = Experiment.load(REPO / "experiments/paper/step.toml", table).build()
    assert setup.controller("x").neurons == 1  # the defaults of the Gaussians are let be
    with pytest.raises(ConfigError, match="centres: a constant basis has no centres"):
        Experiment.load(
            REPO / "experiments/paper/step.toml", [*table, "controllers.x.centres=[[0.5], [0.0]]"]
        ).build()


def test_the_rbfnn_near_rest_is_the_equivalent_pid(paper_arm):
    """At rest, a 0.3 N·m step disturbance: the per-sample RBFNN (Table 3) and the PID+G with
    K_p′ = K_p + K_I·K_d, K_i′ = K_I·K_p, K_I = α‖φ_j(0)‖²/T_c per joint (from the
    controller's own basis: 16.07 /s) move alike, within 1 % of the peak error (0.60 % and
    0.21 % measured); PD+G alone is off by far more."""
    settings = SimulationSettings(3.0, PERIOD)
    rbf = RBFNNController(paper_arm, KP, KD, alpha=0.01)
    phi = rbf.basis(np.zeros(2), np.zeros(2))  # (n, M)
    k_i = rbf.alpha * np.sum(phi**2, axis=1) / settings.control_period  # [1/s]
    pid = PIDGravityController(paper_arm, KP + k_i * KD, KD, k_i * KP, integral_limit=1e6)
    rest = StepReference.create([0.0, 0.0], [0.0, 0.0])
    disturbance = StepDisturbance(0.1, (0.3, 0.3))
    network, equivalent, pdg = (
        simulate(paper_arm, law, rest, settings, disturbance=disturbance)[0].error
        for law in (rbf, pid, PDGravityController(paper_arm, KP, KD))
    )
    peak = np.abs(equivalent).max(axis=0)
    assert np.all(peak > 5e-4)  # the disturbance moves the arm
    assert np.all(np.abs(network - equivalent).max(axis=0) < 0.01 * peak)
    assert np.all(np.abs(pdg - equivalent).max(axis=0) > 0.1 * peak)
