"""The simulator: integration order, zero-order hold, adaptation count, disturbance, delay,
divergence, determinism, export."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pdrbf_pin.controllers import PAPER_KD, PAPER_KP, PDGravityController, RBFNNController
from pdrbf_pin.controllers.base import Controller
from pdrbf_pin.errors import ResultsError, SimulationError
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import (
    Actuators,
    FunctionDisturbance,
    RunResult,
    SimulationSettings,
    StepDisturbance,
    simulate,
)

ONE_LINK = Path(__file__).parent / "data" / "one_link_horizontal.urdf"


class ConstantTorque(Controller):
    kind = "constant"

    def __init__(self, tau):
        super().__init__(len(tau))
        self.tau = np.asarray(tau, dtype=float)

    def _torque(self, q, v, q_d, v_d, a_d):
        return self.tau.copy()


class Recorder(ConstantTorque):
    """Counts torque and adaptation calls and records what it was shown."""

    def __init__(self, n):
        super().__init__(np.zeros(n))
        self.torque_calls = 0
        self.adapt_calls = 0
        self.seen_q: list[np.ndarray] = []

    def _torque(self, q, v, q_d, v_d, a_d):
        self.torque_calls += 1
        self.seen_q.append(q.copy())
        return super()._torque(q, v, q_d, v_d, a_d)

    def _adapt(self):
        self.adapt_calls += 1


def closed_form_one_link(arm: ArmModel, tau: float, t: float) -> tuple[float, float]:
    """I q̈ = τ - b q̇ from rest: q̇ = (τ/b)(1 - e^(-bt/I)), q = (τ/b)(t - (I/b)(1 - e^(-bt/I)))."""
    inertia = float(arm.mass_matrix(np.zeros(1))[0, 0])
    b = float(arm.damping[0])
    decay = math.exp(-b * t / inertia)
    return (tau / b) * (t - inertia / b * (1 - decay)), (tau / b) * (1 - decay)


@pytest.mark.parametrize(("integrator", "order"), [("rk4", 4), ("semi_implicit_euler", 1)])
def test_convergence_order_on_a_known_solution(integrator, order):
    arm = ArmModel.from_urdf(ONE_LINK)
    tau, duration = 1.5, 2.0
    exact_q, exact_v = closed_form_one_link(arm, tau, duration)
    errors = []
    steps = (0.2, 0.1, 0.05) if integrator == "rk4" else (0.02, 0.01, 0.005)
    for h in steps:
        settings = SimulationSettings(
            duration, control_period=0.2, plant_step=h, integrator=integrator
        )
        result = simulate(
            arm, ConstantTorque([tau]), StepReference.create([0.0], [0.0]), settings
        )[0]
        errors.append(abs(result.q[-1, 0] - exact_q) + abs(result.v[-1, 0] - exact_v))
    observed = [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    assert all(abs(value - order) < 0.15 for value in observed), observed


def test_zero_order_hold_and_one_adaptation_per_sample(paper_arm):
    recorder = Recorder(2)
    settings = SimulationSettings(0.5, control_period=0.01, plant_step=0.001)
    result = simulate(paper_arm, recorder, StepReference.create([0.1, 0.1], [0.0, 0.0]), settings)[
        0
    ]
    samples = settings.samples + 1
    assert recorder.torque_calls == recorder.adapt_calls == samples == 51
    assert result.adaptation_steps == samples
    assert result.t.shape == (samples,)


def test_rbf_weights_change_once_per_sample(paper_arm):
    controller = RBFNNController(paper_arm, PAPER_KP, PAPER_KD)
    settings = SimulationSettings(0.05, control_period=0.01, plant_step=0.0025)
    result = simulate(
        paper_arm, controller, StepReference.create([0.5, 0.3], [0.0, 0.0]), settings
    )[0]
    weights = result.signals["weights"]
    assert weights.shape == (6, 2, 5)
    # Each logged W is the one used for that sample's torque: W_k+1 - W_k = α·PD_k·φ_k.
    for k in range(5):
        e = result.error[k]
        e_dot = result.v_d[k] - result.v[k]
        phi = controller.basis(e, e_dot)
        pd = result.signals["tau_pd"][k]
        np.testing.assert_allclose(
            weights[k + 1] - weights[k], 0.01 * pd[:, None] * phi, atol=1e-14
        )


def test_pdg_steady_state_error_under_constant_disturbance(paper_arm):
    disturbance = np.array([2.0, -1.0])
    settings = SimulationSettings(30.0)
    controller = PDGravityController(paper_arm, PAPER_KP, PAPER_KD)
    reference = StepReference.create([0.4, 0.2], [0.0, 0.0])
    result = simulate(
        paper_arm,
        controller,
        reference,
        settings,
        disturbance=StepDisturbance(0.0, tuple(disturbance)),
    )[0]
    np.testing.assert_allclose(result.error[-1], -disturbance / np.array(PAPER_KP), atol=1e-6)


def test_step_disturbance_timing(paper_arm):
    settings = SimulationSettings(1.0, control_period=0.01)
    result = simulate(
        paper_arm,
        ConstantTorque([0.0, 0.0]),
        StepReference.create([0.0, 0.0], [0.0, 0.0]),
        settings,
        disturbance=StepDisturbance(0.5, (3.0, 3.0)),
    )[0]
    assert not result.disturbance[result.t < 0.5].any()
    assert (result.disturbance[result.t >= 0.5] == 3.0).all()


def test_controller_sees_only_the_nominal_model(paper_arm, table7_arm):
    controller = PDGravityController(table7_arm, PAPER_KP, PAPER_KD)
    result = simulate(
        paper_arm,
        controller,
        StepReference.create([0.3, 0.2], [0.0, 0.0]),
        SimulationSettings(0.2),
    )[0]
    k = 100
    np.testing.assert_allclose(
        result.signals["tau_g"][k], table7_arm.gravity(result.q[k]), rtol=1e-12
    )


def test_delay_feeds_old_measurements(paper_arm):
    recorder = Recorder(2)
    settings = SimulationSettings(0.1, control_period=0.01, delay_samples=3)
    result = simulate(
        paper_arm,
        recorder,
        StepReference.create([0.0, 0.0], [0.0, 0.0]),
        settings,
        q0=np.array([0.2, 0.1]),
    )[0]
    for k in range(3, 11):
        np.testing.assert_array_equal(recorder.seen_q[k], result.q[k - 3])
    np.testing.assert_array_equal(recorder.seen_q[1], result.q[0])


def test_divergence_is_detected_and_kept(paper_arm):
    # Table 2's K_d is unstable when sampled every 10 ms (K_d·T·(D⁻¹)₂₂ ≈ 5 > 2).
    controller = PDGravityController(paper_arm, PAPER_KP, PAPER_KD)
    settings = SimulationSettings(5.0, control_period=0.01, plant_step=0.001, max_speed=50.0)
    result = simulate(
        paper_arm,
        controller,
        StepReference.create([0.5, 0.3], [0.0, 0.0]),
        settings,
        actuators=Actuators(saturation=False),  # the effort limits would bound the growth
    )[0]
    assert result.diverged
    assert result.diverged_at is not None
    assert 0 < result.diverged_at < 5.0
    assert "exceeds max_speed 50 rad/s" in str(result.reason)
    assert result.t[-1] == pytest.approx(result.diverged_at)
    assert np.abs(result.v[-1]).max() > 50.0


def test_non_finite_state_is_divergence(paper_arm):
    disturbance = FunctionDisturbance(lambda t: [math.nan, 0.0] if t > 0.05 else [0.0, 0.0])
    result = simulate(
        paper_arm,
        ConstantTorque([0.0, 0.0]),
        StepReference.create([0.0, 0.0], [0.0, 0.0]),
        SimulationSettings(1.0),
        disturbance=disturbance,
    )[0]
    assert result.diverged
    assert result.reason == "the state is not finite"


def test_deterministic(paper_arm):
    def run():
        controller = RBFNNController(paper_arm, PAPER_KP, PAPER_KD)
        return simulate(
            paper_arm,
            controller,
            StepReference.create([0.5, 0.3], [0.0, 0.2]),
            SimulationSettings(0.5),
        )[0]

    first, second = run(), run()
    for name in ("q", "v", "tau"):
        assert np.array_equal(getattr(first, name), getattr(second, name))
    assert np.array_equal(first.signals["weights"], second.signals["weights"])


def test_energy_balance_of_the_integrator(paper_arm):
    """E(T) - E(0) = ∫ q̇ᵀ(τ - Bq̇) dt for the uncontrolled, damped arm falling from rest."""
    settings = SimulationSettings(2.0, control_period=0.001)
    result = simulate(
        paper_arm,
        ConstantTorque([0.0, 0.0]),
        StepReference.create([0.0, 0.0], [0.0, 0.0]),
        settings,
        q0=np.array([0.3, 0.0]),
    )[0]
    energy = np.array(
        [
            paper_arm.kinetic_energy(q, v) + paper_arm.potential_energy(q)
            for q, v in zip(result.q, result.v, strict=True)
        ]
    )
    power = -np.einsum("ki,i,ki->k", result.v, paper_arm.damping, result.v)
    dissipated = np.trapezoid(power, result.t)
    assert energy[-1] - energy[0] == pytest.approx(dissipated, rel=1e-4)
    assert dissipated < -0.01  # the check is not vacuous: damping did remove energy


def test_npz_and_csv_round_trip(tmp_path, paper_arm):
    controller = RBFNNController(paper_arm, PAPER_KP, PAPER_KD)
    result = simulate(
        paper_arm,
        controller,
        StepReference.create([0.5, 0.3], [0.0, 0.0]),
        SimulationSettings(0.05),
    )[0]
    loaded = RunResult.from_npz(result.to_npz(tmp_path / "run.npz"))
    np.testing.assert_array_equal(loaded.q, result.q)
    np.testing.assert_array_equal(loaded.signals["weights"], result.signals["weights"])
    assert loaded.controller == "pdg_rbfnn"
    assert loaded.adaptation_steps == result.adaptation_steps
    header = (tmp_path / "run.csv").write_text("") or result.to_csv(
        tmp_path / "run.csv"
    ).read_text().splitlines()[0]
    assert header.startswith("t,q_1,q_2,v_1")
    assert "weights_2_5" in header


def test_npz_errors(tmp_path):
    with pytest.raises(ResultsError, match=r"missing\.npz: file not found"):
        RunResult.from_npz(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(2))
    with pytest.raises(ResultsError, match=r"missing series \['t', 'q'"):
        RunResult.from_npz(tmp_path / "other.npz")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"duration": 0.0}, "duration: expected a positive number, got 0.0"),
        ({"duration": 1.0, "control_period": -1e-3}, "control_period: expected a positive number"),
        (
            {"duration": 1.0, "control_period": 1e-3, "plant_step": 3e-4},
            "plant_step: control_period 0.001 s is not a whole multiple of plant_step 0.0003 s",
        ),
        ({"duration": 1.0, "integrator": "euler"}, "integrator: unknown integrator 'euler'"),
        ({"duration": 1.0, "delay_samples": -1}, "delay_samples: expected a whole number >= 0"),
        (
            {"duration": 1.0005},
            "duration: duration 1.0005 s is not a whole number of control periods",
        ),
    ],
)
def test_bad_settings(kwargs, message):
    with pytest.raises(SimulationError, match=message):
        SimulationSettings(**kwargs)


def test_joint_count_mismatch(paper_arm):
    with pytest.raises(SimulationError, match="the plant has 2 joints, the controller 3"):
        simulate(
            paper_arm,
            ConstantTorque([0.0, 0.0, 0.0]),
            StepReference.create([0.0] * 3, [0.0] * 3),
            SimulationSettings(1.0),
        )[0]
