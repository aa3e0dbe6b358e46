"""Controllers: the paper's laws (eqs. 6-13), one adaptation per sample, bad gains."""

from __future__ import annotations

import numpy as np
import pytest

from pdrbf_pin.controllers import (
    PAPER_KD,
    PAPER_KP,
    PDController,
    PDGravityController,
    RBFNNController,
)
from pdrbf_pin.controllers.rbf import PAPER_CENTRES
from pdrbf_pin.errors import ConfigError

KP, KD = np.array(PAPER_KP), np.array(PAPER_KD)
STATE = (np.array([0.1, -0.2]), np.array([0.3, 0.05]))
REFERENCE = (np.array([0.5, 0.3]), np.array([0.0, 0.1]), np.zeros(2))


def test_pd_law():
    controller = PDController(2, PAPER_KP, PAPER_KD)
    tau = controller.step(*STATE, *REFERENCE)
    e = REFERENCE[0] - STATE[0]
    e_dot = REFERENCE[1] - STATE[1]
    np.testing.assert_allclose(tau, KP * e + KD * e_dot, rtol=1e-15)


def test_pdg_uses_the_nominal_model(paper_arm, table7_arm):
    controller = PDGravityController(table7_arm, PAPER_KP, PAPER_KD)
    tau = controller.step(*STATE, *REFERENCE)
    pd = KP * (REFERENCE[0] - STATE[0]) + KD * (REFERENCE[1] - STATE[1])
    np.testing.assert_allclose(tau, pd + table7_arm.gravity(STATE[0]), rtol=1e-14)
    assert not np.allclose(table7_arm.gravity(STATE[0]), paper_arm.gravity(STATE[0]))
    np.testing.assert_allclose(controller.signals["tau_g"], table7_arm.gravity(STATE[0]))


def reference_rbf_step(weights, e, e_dot, pd, alpha=0.01):
    """Eqs. (8), (10), (12) for the per-joint layout, written out in numpy."""
    centres = np.array(PAPER_CENTRES).T  # (5, 2)
    phi = np.array(
        [
            [np.exp(-np.sum((np.array([e[j], e_dot[j]]) - c) ** 2) / 2.0) for c in centres]
            for j in range(2)
        ]
    )
    tau_nn = np.sum(weights * phi, axis=1)
    return tau_nn, weights + alpha * pd[:, None] * phi


def test_rbf_per_joint_follows_eqs_8_to_13(paper_arm):
    controller = RBFNNController(paper_arm, PAPER_KP, PAPER_KD, initial_weights=0.2)
    weights = np.full((2, 5), 0.2)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, v = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        q_d, v_d = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        tau = controller.step(q, v, q_d, v_d, np.zeros(2))
        e, e_dot = q_d - q, v_d - v
        pd = KP * e + KD * e_dot
        tau_nn, weights = reference_rbf_step(weights, e, e_dot, pd)
        np.testing.assert_allclose(tau, pd + paper_arm.gravity(q) + tau_nn, rtol=1e-13)
        np.testing.assert_allclose(controller.weights, weights, rtol=1e-13)
    assert controller.samples == 5
    controller.reset()
    np.testing.assert_array_equal(controller.weights, np.full((2, 5), 0.2))


def test_rbf_stacked_layout(paper_arm):
    controller = RBFNNController(
        paper_arm, PAPER_KP, PAPER_KD, layout="stacked", initial_weights=0.1
    )
    q, v = STATE
    q_d, v_d, a_d = REFERENCE
    tau = controller.step(q, v, q_d, v_d, a_d)
    e, e_dot = q_d - q, v_d - v
    x = np.concatenate([e, e_dot])
    rows = np.array(PAPER_CENTRES)
    centres = np.concatenate([np.repeat(rows[:1], 2, 0), np.repeat(rows[1:], 2, 0)]).T  # (5, 4)
    phi = np.exp(-np.sum((x - centres) ** 2, axis=1) / 2.0)
    pd = KP * e + KD * e_dot
    np.testing.assert_allclose(
        tau, pd + paper_arm.gravity(q) + phi @ np.full((5, 2), 0.1), rtol=1e-13
    )
    np.testing.assert_allclose(controller.weights, 0.1 + 0.01 * np.outer(phi, pd), rtol=1e-13)


def test_rbf_works_for_seven_joints():
    from pdrbf_pin.model import ArmModel

    panda = ArmModel.from_robot("panda")
    controller = RBFNNController(panda, 10.0, 2.0)
    tau = controller.step(np.zeros(7), np.zeros(7), np.full(7, 0.1), np.zeros(7), np.zeros(7))
    assert tau.shape == (7,)
    assert controller.weights.shape == (7, 5)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"kp": [1.0, 2.0, 3.0]},
            r"kp: expected 2 values \(one per joint\) or one number, got \[1.0, 2.0, 3.0\]",
        ),
        ({"kd": [1.0, -2.0]}, r"kd: expected positive values, got \[1.0, -2.0\]"),
        ({"alpha": -1.0}, r"alpha: expected a finite alpha >= 0"),
        ({"layout": "deep"}, r"layout: unknown layout 'deep'"),
        ({"centres": [[1, 2, 3]]}, r"centres: expected a 2×M matrix or 2×2×M, got shape \(1, 3\)"),
        ({"widths": [1.0, 0.0]}, r"widths: expected positive widths"),
        ({"basis": "cubic"}, r"basis: unknown basis 'cubic'"),
        ({"basis": "constant", "widths": 1.0}, r"widths: a constant basis has no centres"),
        (
            {"initial_weights": [1.0, 2.0, 3.0]},
            r"initial_weights: expected a number or shape \(2, 5\)",
        ),
    ],
)
def test_bad_parameters(paper_arm, kwargs, message):
    arguments = {"kp": PAPER_KP, "kd": PAPER_KD, **kwargs}
    kp, kd = arguments.pop("kp"), arguments.pop("kd")
    with pytest.raises(ConfigError, match=message):
        RBFNNController(paper_arm, kp, kd, **arguments)
