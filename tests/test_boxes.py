"""The closed-loop search boxes of tuning: every controller in the same (bandwidth, damping,
integral rate) box, mapped to its own gains; the RBFNN's equivalent PID inside the PID's."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import REPO

from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.tuning import ClosedLoopBox, search_space, tune

STEP = str(REPO / "experiments" / "paper" / "step.toml")
EXTRA = ["controllers.pidg.type=pidg", "controllers.sl.type=slotine_li"]


@pytest.fixture(scope="module")
def setup():
    return Experiment.load(STEP, ["duration=0.2", *EXTRA]).build()


def _point(space, omega: float, zeta: float, rho: float) -> np.ndarray:
    """The search point with every joint at (ω, ζ) and integral rate ρ (in the box's x; a
    relative entry at the file's value, x = 0)."""
    value = {"omega": omega, "zeta": zeta, "rho": rho}
    return np.array(
        [c.point(value[c.name]) if c.name in value else 0.0 for c in space.coordinates]
    )


def test_pid_and_rbfnn_reach_the_same_corners(setup) -> None:
    pid = search_space(setup, "pidg", ["kp", "kd", "ki"], boxes="closed-loop")
    rbf = search_space(setup, "pdg_rbfnn", ["kp", "kd", "alpha"], boxes="closed-loop")
    expected = {"omega": [[2.0, 50.0]] * 2, "zeta": [[0.2, 2.0]] * 2, "rho": [[0.0, 50.0]] * 2}
    for name, ranges in expected.items():  # ω, ζ through exp(ln ·): to round-off
        np.testing.assert_allclose(pid.box()[name], ranges, rtol=1e-14)
    assert rbf.box()["rho"] == [[0.0, 50.0]]  # α is one number: one rate for all joints
    box = ClosedLoopBox()
    rate_per_alpha = rbf.integral_per_alpha
    assert rate_per_alpha is not None
    for omega, zeta, rho in itertools.product(box.omega, box.zeta, box.rho):
        a = pid.gains(_point(pid, omega, zeta, rho))
        b = rbf.gains(_point(rbf, omega, zeta, rho))
        np.testing.assert_allclose(a["kp"], b["kp"], rtol=1e-12)
        np.testing.assert_allclose(a["kd"], b["kd"], rtol=1e-12)
        np.testing.assert_allclose(np.array(a["ki"]) / a["kp"], rho, rtol=1e-12, atol=1e-12)
        assert b["alpha"][0] * rate_per_alpha == pytest.approx(rho, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(a["kp"], omega**2 * np.array(pid.inertia), rtol=1e-12)


def test_the_untuned_rbfnn_is_inside_the_pid_closed_loop_box_not_the_relative_one(setup):
    rbf = setup.controller("pdg_rbfnn")
    # K_I = α‖φ(0)‖²/T_c ≈ 16 /s (Table 3's network at 1 kHz), the review's number.
    k_i = rbf.alpha * rbf.integral_rate_per_alpha(setup.context.control_period)
    assert k_i == pytest.approx(16.07, abs=0.01)
    kp, kd, ki = rbf.kp + k_i * rbf.kd, rbf.kd, k_i * rbf.kp  # its equivalent PID
    np.testing.assert_allclose(kp, [308.4, 334.5], atol=0.1)
    np.testing.assert_allclose(ki, [800.3, 296.3], atol=0.1)
    pid = search_space(setup, "pidg", ["kp", "kd", "ki"], boxes="closed-loop")
    inertia = np.array(pid.inertia)
    omega, zeta = np.sqrt(kp / inertia), kd / (2.0 * np.sqrt(kp * inertia))
    box = ClosedLoopBox()
    for values, (low, high) in ((omega, box.omega), (zeta, box.zeta), (ki / kp, box.rho)):
        assert np.all((low <= values) & (values <= high)), (values, low, high)
    relative = search_space(setup, "pidg", ["kp", "kd", "ki"], boxes="relative").box()
    outside = [
        name
        for name, values in (("kp", kp), ("kd", kd), ("ki", ki))
        for value, (low, high) in zip(values, relative[name], strict=True)
        if not low <= value <= high
    ]
    assert outside  # the file's ×/÷ 5 cannot reach it


def test_filtered_error_laws_get_kd_and_lambda_and_keep_the_rate_relative(setup) -> None:
    space = search_space(setup, "sl", ["kd", "lam", "rate"], boxes="closed-loop")
    assert space.relative() == ["rate"]
    gains = space.gains(_point(space, 10.0, 1.0, 0.0))
    np.testing.assert_allclose(gains["lam"], 5.0)  # Λ = ω / 2ζ
    np.testing.assert_allclose(gains["kd"], 20.0 * np.array(space.inertia))
    assert space.lines()[-1] == "rate [1, 25] (relative)"  # ×/÷ 5 of κ = 5 /s
    np.testing.assert_allclose(space.gains(space.origin())["lam"], space.base["lam"])


def test_a_closed_loop_search_starts_from_the_file_and_stays_in_the_box(setup) -> None:
    arguments = {"controller": "pidg", "params": ["kp", "kd", "ki"], "budget": 12}
    closed = tune(setup, **arguments, boxes="closed-loop")
    relative = tune(setup, **arguments)
    # The file's gains (inside the box) are the population's first member either way.
    assert closed.initial_score == pytest.approx(relative.initial_score, rel=1e-9)
    assert closed.to_dict()["boxes"] == "closed-loop"
    for name, values in closed.best_point.items():
        for value, (low, high) in zip(values, closed.space["box"][name], strict=True):
            assert low * (1 - 1e-12) <= value <= high * (1 + 1e-12)
    np.testing.assert_allclose(
        np.array(closed.best["ki"]) / closed.best["kp"], closed.best_point["rho"], rtol=1e-12
    )


def test_unknown_boxes_are_refused(setup) -> None:
    with pytest.raises(ConfigError, match="unknown boxes 'absolute'; expected relative"):
        search_space(setup, "pidg", ["kp"], boxes="absolute")
    assert math.isfinite(ClosedLoopBox().omega[1])
