"""Sampled-data analysis (`pdrbf analyze`): the linearised loop against the analytic
discretisation, the engine's noise and the delay sweep's divergence."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
import scipy.signal
from conftest import REPO, pdrbf

from pdrbf_pin.analysis import FD_STEP, analyse, linearise
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.sensing import Sensing
from pdrbf_pin.simulation import simulate
from pdrbf_pin.sweeps import delay_sweep

STEP = REPO / "experiments" / "paper" / "step.toml"
#: A plant step of T_c / 10: RK4's error in e^{λh} is ~(λh)⁵/120 ≈ 1e-9 for the paper arm's
#: fastest pole (λ·T_c ≈ 0.6), far below the tolerance of the analytic comparison.
SHORT = ["duration=1.0", "reference.step_time=[0.0, 0.0]"]
FINE = [*SHORT, "plant_step=0.0001"]


def _gravity_gradient(arm, q):
    model = arm.model
    return pin.computeGeneralizedGravityDerivatives(model, model.createData(), q)


def _pdg_zoh(arm, q, kp, kd, period, delay):
    """The PD+G loop linearised at rest at q: the plant M δq̈ = -∂G/∂q δq - B δq̇ + δτ,
    ZOH-discretised (scipy), closed by δτ = (∂G/∂q - K_p) δq_m - K_d δq̇_m, with the
    measurement ``delay`` samples old."""
    n = arm.n
    inverse = np.linalg.inv(arm.mass_matrix(q))
    gradient = _gravity_gradient(arm, q)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-inverse @ gradient, -inverse * arm.damping]])
    b = np.vstack([np.zeros((n, n)), inverse])
    ad, bd, *_ = scipy.signal.cont2discrete((a, b, np.eye(2 * n), np.zeros((2 * n, n))), period)
    gain = np.hstack([gradient - np.diag(kp), -np.diag(kd)])
    if delay == 0:
        return ad + bd @ gain
    size = 2 * n * (delay + 1)
    loop = np.zeros((size, size))
    loop[: 2 * n, : 2 * n] = ad
    loop[: 2 * n, -2 * n :] = bd @ gain
    loop[2 * n :, : -2 * n] = np.eye(2 * n * delay)
    return loop


@pytest.mark.parametrize("delay", [0, 2])
def test_pdg_eigenvalues_are_the_zoh_discretisation(delay):
    setup = Experiment.load(STEP, [*FINE, f"delay_samples={delay}"]).build()
    result = analyse(setup, names=["pdg"], max_delay=5).controllers["pdg"]
    q = np.array([0.5011, 0.2970])  # the final step target: PD+G holds it exactly
    np.testing.assert_allclose(result.linearisation.q, q, atol=1e-12)
    expected = np.linalg.eigvals(
        _pdg_zoh(setup.plant, q, [49.8072, 18.4379], [16.0914, 19.6671], 1e-3, delay)
    )
    got = result.eigenvalues
    assert got.shape == expected.shape

    def ordered(values):
        return values[np.lexsort((values.imag, values.real))]

    np.testing.assert_allclose(ordered(got), ordered(expected), atol=1e-7)


def test_jacobian_does_not_depend_on_the_step():
    """Central differences at ε^(1/3) and 10× that agree to ~1e-7 relative: the truncation
    error (∝ h²) and the round-off (∝ ε/h) are both far below it."""
    setup = Experiment.load(STEP, ["duration=1.0"]).build()
    for name in ("pdg", "pdg_rbfnn"):
        fine, _ = linearise(setup, setup.controller(name))
        coarse, _ = linearise(setup, setup.controller(name), step=10 * FD_STEP)
        assert fine.neutral == coarse.neutral
        for part in ("plant_a", "plant_b", "torque_input", "torque"):
            first, second = getattr(fine, part), getattr(coarse, part)
            np.testing.assert_allclose(first, second, rtol=1e-7, atol=1e-9 * np.abs(first).max())
        np.testing.assert_allclose(
            np.sort(np.abs(np.linalg.eigvals(fine.loop(1)[0]))),
            np.sort(np.abs(np.linalg.eigvals(coarse.loop(1)[0]))),
            atol=1e-9,
        )


def test_the_weights_the_measurement_never_reaches_are_left_out():
    """pdg_rbfnn: W_j += α·τ_PD,j·φ_j moves W_j along φ_j(x*) only, one of its 5 neurons'
    directions per joint: 8 of the 10 weights neither move nor act (|λ| = 1), 2 act as an
    integral state (inside the unit circle)."""
    setup = Experiment.load(STEP, ["duration=1.0"]).build()
    result = analyse(setup, names=["pdg_rbfnn"], max_delay=0).controllers["pdg_rbfnn"]
    assert result.linearisation.neutral == 8
    assert result.eigenvalues.shape == (6,)
    assert result.spectral_radius < 1.0 - 1e-4
    assert not any(row["marginal"] for row in result.modes())


def test_noise_gain_matches_the_engine():
    """RMS torque per RMS position noise of the engine run at the target with white position
    noise σ = 1e-5 rad (seeded), 7500 samples, one sample of delay: within 3 % of the Lyapunov
    prediction (it agrees to 1 %; the estimate's spread is ~1 %, and at σ = 1e-5 rad the
    loop is linear to ~1e-5). Leaving the delay out of the prediction would miss τ2's by 8 %."""
    setup = Experiment.load(STEP, [*SHORT, "delay_samples=1"]).build()
    result = analyse(setup, names=["pdg"], max_delay=0).controllers["pdg"]
    lin = result.linearisation
    sigma, settings = 1e-5, setup.settings
    run = simulate(
        setup.plant,
        setup.controller("pdg"),
        setup.reference,  # both steps at t = 0: held at q* from the start
        replace(settings, duration=8.0),
        q0=lin.q,
        sensing=Sensing(position_noise=sigma, seed=7),
        actuators=setup.actuators,
    )[0]
    torque = run.tau[500:] - lin.torque
    measured = np.sqrt(np.mean(torque**2, axis=0)) / sigma
    np.testing.assert_allclose(measured, result.total_noise_gain, rtol=0.03)


def test_predicted_margin_matches_the_delay_sweeps_divergence():
    """The linearised loop turns unstable at the delay where the sweep's run first diverges
    (the paper arm: 3 ms for both laws; within ±1 sample allowed). The sweep's *margin* can
    be smaller: pdg_rbfnn's ITAE at 2 ms already exceeds 2× its delay-free value (a
    performance threshold, not a loss of stability), so its margin is 1 ms."""
    sweep = delay_sweep(Experiment.load(STEP, SHORT), max_ms=4.0, jobs=1)
    for name in ("pdg", "pdg_rbfnn"):
        first = sweep.first_divergence(name)
        predicted = sweep.predicted_ms[name]
        assert first is not None
        assert predicted is not None
        assert abs(predicted - first[0]) <= 1.0, (name, predicted, first)
        margin = sweep.margin_ms(name)
        assert margin is not None
        assert margin <= predicted - 1.0
    assert sweep.to_dict()["controllers"]["pdg"]["predicted_unstable_ms"] == 3.0


def test_a_pd_without_gravity_settles_short_and_a_continuous_law_is_skipped(tmp_path):
    urdf = REPO / "urdf" / "arm2dof.urdf"
    path = tmp_path / "pd.toml"
    path.write_text(
        f"""name = "pd"
duration = 1.0
[plant]
urdf = "{urdf}"
[nominal]
urdf = "{urdf}"
[reference]
kind = "step"
amplitude = [0.5, 0.3]
step_time = [0.0, 0.0]
[controllers.pd]
kp = [200.0, 100.0]
kd = [20.0, 10.0]
[controllers.filtered]
type = "rbfnn_filtered"
"""
    )
    setup = Experiment.load(path).build()
    result = analyse(setup, max_delay=3)
    assert "continuous-time law" in result.skipped["filtered"]
    lin = result.controllers["pd"].linearisation
    gravity = setup.plant.gravity(lin.q)
    # The equilibrium: K_p (q_d - q*) = G(q*), short of the target.
    np.testing.assert_allclose([200.0, 100.0] * (np.array([0.5, 0.3]) - lin.q), gravity, rtol=1e-8)
    np.testing.assert_allclose(lin.torque, gravity, rtol=1e-8)
    assert np.all(np.abs(lin.q - [0.5, 0.3]) > 1e-3)


def test_bad_max_delay_is_refused():
    with pytest.raises(ConfigError, match=r"expected a whole number of samples >= 0, got -1"):
        analyse(Experiment.load(STEP, ["duration=1.0"]), max_delay=-1)


def test_cli_prints_the_table_and_the_json():
    result = pdrbf(
        "analyze",
        str(STEP),
        "--set",
        "duration=1.0",
        "--set",
        "reference.step_time=[0.0, 0.0]",
        "--controllers",
        "pdg",
    )
    assert result.returncode == 0, result.stderr
    assert "pdg (pdg): at q* = [0.5011, 0.297] rad" in result.stdout
    assert "predicted delay margin: unstable from 3 samples (3 ms)" in result.stdout
    assert "noise → torque" in result.stdout
    result = pdrbf(
        "analyze",
        str(STEP),
        "--set",
        "duration=1.0",
        "--set",
        "reference.step_time=[0.0, 0.0]",
        "--json",
        "--max-delay",
        "5",
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)["controllers"]
    assert set(data) == {"pdg", "pdg_rbfnn"}
    assert data["pdg"]["unstable_delay_samples"] == 3
    assert data["pdg"]["margin_ms"] == pytest.approx(2.0)
    assert len(data["pdg_rbfnn"]["eigenvalues"]) == 6


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--max-delay", "-1"], "--max-delay: expected a whole number of samples >= 0, got -1"),
        (["--controllers", "nope"], "nope"),
        (["--set", "delay_samples=-2"], "delay_samples"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(args, message):
    result = pdrbf("analyze", str(STEP), *args)
    assert result.returncode == 2
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr
