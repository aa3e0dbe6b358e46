"""The classic baselines: PID/PID+G, adaptive gravity compensation, Slotine–Li."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO

from pdrbf_pin.controllers import (
    AdaptiveGravityController,
    PIDGravityController,
    SlotineLiController,
    registry,
)
from pdrbf_pin.controllers.regressor import (
    Regressor,
    inertial_parameters,
    parameter_labels,
    true_parameters,
)
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment, run_controller
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, StepDisturbance, simulate
from pdrbf_pin.tuning import search_centre

PAPER_KP, PAPER_KD = [49.8072, 18.4379], [16.0914, 19.6671]
BASELINES = ("pid", "pidg", "pidg_2dof", "adaptive_gravity", "slotine_li")


@pytest.fixture(scope="module")
def ur5() -> ArmModel:
    return ArmModel.from_robot("ur5")


def _random_state(arm: ArmModel, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    q = arm.sample_configuration(rng)
    v, v_r, a_r = rng.uniform(-2.0, 2.0, size=(3, arm.n))
    return q, v, v_r, a_r


@pytest.mark.parametrize("robot", ["paper", "ur5", "panda"])
def test_slotine_li_regressor_is_exact(robot, paper_arm, ur5):
    """Y(q, q̇, q̇_r, q̈_r)·θ = M(q)q̈_r + C(q, q̇)q̇_r + G(q) with ArmModel's M, C, G."""
    arm = {"paper": paper_arm, "ur5": ur5}.get(robot) or ArmModel.from_robot(robot)
    regressor = Regressor(arm.model)
    theta = inertial_parameters(arm.model)
    assert theta.shape == (10 * arm.n,)
    rng = np.random.default_rng(12)
    worst = 0.0
    for _ in range(100):
        q, v, v_r, a_r = _random_state(arm, rng)
        expected = arm.mass_matrix(q) @ a_r + arm.coriolis_matrix(q, v) @ v_r + arm.gravity(q)
        y = regressor.slotine_li(q, v, v_r, a_r)
        assert y.shape == (arm.n, 10 * arm.n)
        worst = max(worst, float(np.max(np.abs(y @ theta - expected))))
        np.testing.assert_allclose(regressor.gravity(q) @ theta, arm.gravity(q), atol=1e-10)
    assert worst < 1e-10
    # Not vacuous: Pinocchio's own regressor at (q, q̇, q̈_r) has C(q, q̇)q̇ instead.
    q, v, v_r, a_r = _random_state(arm, rng)
    plain = regressor.torque(q, v, a_r) @ theta
    assert np.max(np.abs(regressor.slotine_li(q, v, v_r, a_r) @ theta - plain)) > 1e-3


def test_parameter_layout(paper_arm):
    labels = parameter_labels(paper_arm.model, damping=True)
    assert labels[:2] == ["joint1/m", "joint1/mc_x"]
    assert labels[-1] == "joint2/b"
    assert true_parameters(paper_arm, 20).shape == (20,)
    np.testing.assert_array_equal(true_parameters(paper_arm, 22)[20:], paper_arm.damping)
    assert true_parameters(paper_arm, 7) is None


def test_frozen_slotine_li_is_pd_plus_the_nominal_feedforward(paper_arm):
    """With Γ = 0 the torque is M q̈_r + C(q, q̇)q̇_r + G + B̂q̇_r + K_D s, from ArmModel."""
    kd, lam = np.array(PAPER_KD), np.array(PAPER_KP) / np.array(PAPER_KD)
    controller = SlotineLiController(paper_arm, kd, lam, gamma=0.0)
    controller.start(1, period=1e-3)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = paper_arm.sample_configuration(rng), rng.normal(size=2)
        q_d, v_d, a_d = rng.normal(size=(3, 2))
        e, e_dot = q_d - q, v_d - v
        v_r, a_r = v_d + lam * e, a_d + lam * e_dot
        expected = (
            paper_arm.mass_matrix(q) @ a_r
            + paper_arm.coriolis_matrix(q, v) @ v_r
            + paper_arm.gravity(q)
            + paper_arm.damping * v_r
            + kd * (e_dot + lam * e)
        )
        np.testing.assert_allclose(controller.step(q, v, q_d, v_d, a_d), expected, atol=1e-10)
    np.testing.assert_array_equal(controller.theta_hat[0], inertial_parameters(paper_arm.model))


def test_slotine_li_update_is_the_gradient_law(paper_arm):
    """θ̂ ← θ̂ + T_c Γ Yᵀ s, once per sample, after the torque."""
    controller = SlotineLiController(paper_arm, 10.0, 2.0, adapt_damping=True)
    controller.start(1, period=2e-3)  # the simulator gives the period; alone, start does
    q, v = np.array([0.3, -0.2]), np.array([0.1, 0.4])
    q_d, v_d, a_d = np.array([0.5, 0.1]), np.array([0.0, 0.2]), np.array([1.0, -1.0])
    before = controller.initial_parameters.copy()
    controller.step(q, v, q_d, v_d, a_d)
    e = q_d - q
    v_r, a_r = v_d + 2.0 * e, a_d + 2.0 * (v_d - v)
    y = controller.regressor(q, v, v_r, a_r)
    assert y.shape == (2, 22)
    np.testing.assert_array_equal(y[:, 20:], np.diag(v_r))
    expected = before + 2e-3 * controller.gamma * (y.T @ (v_r - v))
    np.testing.assert_allclose(controller.theta_hat[0], expected, rtol=1e-12, atol=1e-15)
    assert controller.samples == 1


def _experiment(name: str, overrides: list[str]) -> Experiment:
    return Experiment.load(REPO / "experiments" / name, overrides)


@pytest.mark.parametrize(
    ("file", "duration"),
    [
        ("paper/step.toml", 0.5),
        ("robots/ur5_payload.toml", 0.2),
        ("robots/panda_payload.toml", 0.2),
    ],
)
def test_every_baseline_runs_on_any_arm_with_its_defaults(file, duration):
    tables = [f"controllers.{kind}.type={kind}" for kind in (*BASELINES, "ctc")]
    setup = _experiment(file, [f"duration={duration}", *tables]).build()
    n = setup.plant.n
    for kind in BASELINES:
        run = run_controller(setup, kind)
        assert not run.result.diverged, (file, kind)
        assert np.isfinite(run.metrics.aggregate.itae)
        signals = run.result.signals
        if kind in ("adaptive_gravity", "slotine_li"):
            assert signals["theta_hat"].shape == (len(run.result.t), 10 * n)
            truth = true_parameters(setup.plant, 10 * n)
            np.testing.assert_allclose(signals["theta_error"], signals["theta_hat"] - truth)
        else:
            assert signals["tau_i"].shape == (len(run.result.t), n)


def test_adaptive_gravity_learns_the_missing_payload_gravity():
    """UR5 holding its pose with an unknown 2 kg payload: PD+G keeps a steady error, the
    adaptive gravity term removes most of it, and its torque approaches the plant's G."""
    overrides = [
        "duration=3.0",
        "reference.amplitude=0.0",
        "controllers.adaptive_gravity.type=adaptive_gravity",
        "controllers.adaptive_gravity.rate=20.0",
    ]
    setup = _experiment("robots/ur5_payload.toml", overrides).build()
    pdg = run_controller(setup, "pdg").result
    adaptive = run_controller(setup, "adaptive_gravity").result
    final_pdg = np.abs(pdg.error[-1]).max()
    final_adaptive = np.abs(adaptive.error[-1]).max()
    assert final_pdg > 1e-2
    assert final_adaptive < 0.1 * final_pdg
    q_end = adaptive.q[-1]
    missing = setup.plant.gravity(q_end) - setup.nominal.gravity(q_end)
    learned = adaptive.signals["tau_g"][-1] - setup.nominal.gravity(q_end)
    assert np.linalg.norm(learned - missing) < 0.2 * np.linalg.norm(missing)


def test_pidg_removes_a_constant_disturbance_and_clamps_its_integral(paper_arm):
    reference = StepReference.create([0.0, 0.0], [0.0, 0.0])
    disturbance = StepDisturbance(0.0, (3.0, 3.0))
    settings = SimulationSettings(duration=12.0)
    ki = 0.4 * np.array(PAPER_KP) ** 2 / np.array(PAPER_KD)
    pidg = PIDGravityController(paper_arm, PAPER_KP, PAPER_KD, ki, integral_limit=10.0)
    result = simulate(paper_arm, pidg, reference, settings, disturbance=disturbance)[0]
    assert np.abs(result.error[-1]).max() < 2e-3  # PD+G: |e| = d / K_p = [0.060, 0.163]
    np.testing.assert_allclose(result.signals["tau_i"][-1], [-3.0, -3.0], atol=0.05)
    tight = PIDGravityController(paper_arm, PAPER_KP, PAPER_KD, ki, integral_limit=1.0)
    clamped = simulate(paper_arm, tight, reference, settings, disturbance=disturbance)[0]
    assert np.abs(clamped.signals["tau_i"]).max() <= 1.0 + 1e-12
    np.testing.assert_allclose(clamped.signals["tau_i"][-1], [-1.0, -1.0])


@pytest.mark.parametrize("kind", BASELINES)
def test_batched_runs_equal_single_runs(kind, paper_arm, table7_arm):
    setup = _experiment(
        "paper/uncertainty.toml", ["duration=0.3", f"controllers.{kind}.type={kind}"]
    ).build()
    plants = [paper_arm, table7_arm, paper_arm.perturbed({"link2.mass": 1.3})]
    settings = setup.settings
    batch = simulate(plants, setup.controller(kind), setup.reference, settings)
    for index, plant in enumerate(plants):
        single = simulate(plant, setup.controller(kind), setup.reference, settings)[0]
        np.testing.assert_array_equal(batch[index].q, single.q)


def test_defaults_follow_the_nominal_model(paper_arm):
    setup = _experiment(
        "paper/step.toml",
        ["duration=0.1", *(f"controllers.{kind}.type={kind}" for kind in BASELINES)],
    ).build()
    pidg = setup.controller("pidg")
    np.testing.assert_allclose(pidg.ki, 0.4 * pidg.kp**2 / pidg.kd)
    assert np.all(pidg.integral_limit >= 0.1 * pidg.kp)
    adaptive = setup.controller("adaptive_gravity")
    np.testing.assert_allclose(adaptive.lam, adaptive.kp / adaptive.kd)
    assert adaptive.rate == pytest.approx(float(np.mean(adaptive.lam)))
    assert isinstance(adaptive, AdaptiveGravityController)
    slotine = setup.controller("slotine_li")
    np.testing.assert_allclose(slotine.lam, 5.0)  # ω / (2ζ) of the default gains
    assert np.all(slotine.gamma > 0)
    assert slotine.gamma.shape == (20,)


def test_tuning_finds_the_baselines_parameters():
    setup = _experiment(
        "paper/step.toml",
        ["duration=0.1", "controllers.pidg.type=pidg", "controllers.sl.type=slotine_li"],
    ).build()
    values = search_centre(setup, "pidg", ["kp", "ki"])
    assert len(values["ki"]) == 2
    values = search_centre(setup, "sl", ["kd", "lam", "rate"])
    assert len(values["rate"]) == 1
    with pytest.raises(ConfigError, match="unknown parameter 'gain'; tunable: kp, kd, alpha, ki"):
        search_centre(setup, "pidg", ["gain"])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("controllers.x.gamma=[1.0, 2.0]", "controllers.x.gamma: expected one number or 20"),
        ("controllers.x.rate=-1.0", "controllers.x.rate: expected a rate > 0"),
        (
            "controllers.x.initial_parameters=[1.0]",
            "controllers.x.initial_parameters: expected 20",
        ),
        ("controllers.x.lam=[1.0, 2.0, 3.0]", "controllers.x.lam: expected 2 values"),
    ],
)
def test_bad_baseline_tables(override, message):
    with pytest.raises(ConfigError, match=message):
        _experiment("paper/step.toml", ["controllers.x.type=slotine_li", override]).build()


def test_registered_with_descriptions():
    for kind in BASELINES:
        assert registry.get(kind).description


def test_physical_projection(paper_arm):
    from pdrbf_pin.controllers.regressor import project_physical, pseudo_inertia

    bodies = inertial_parameters(paper_arm.model).reshape(2, 10)
    np.testing.assert_array_equal(project_physical(bodies), bodies)  # physical: untouched
    bad = bodies.copy()
    bad[0, 0] = -0.5  # a negative mass
    bad[1, 4:] = [1.0, 0.0, 0.01, 0.0, 0.0, 0.01]  # breaks the triangle inequality
    fixed = project_physical(bad)
    assert np.linalg.eigvalsh(pseudo_inertia(bad)).min() < 0
    assert np.linalg.eigvalsh(pseudo_inertia(fixed)).min() >= 1e-8 * (1 - 1e-6)
    setup = _experiment(
        "paper/uncertainty.toml",
        [
            "duration=2.0",
            "controllers.sl.type=slotine_li",
            "controllers.sl.initial_parameters=zero",
            "controllers.sl.physical=true",
            "controllers.sl.rate=50.0",
        ],
    ).build()
    theta = run_controller(setup, "sl").result.signals["theta_hat"]
    smallest = np.linalg.eigvalsh(pseudo_inertia(theta[1:].reshape(-1, 2, 10))).min()
    assert smallest >= 1e-8 * (1 - 1e-6)


def test_the_study_script_runs_end_to_end(tmp_path):
    """experiments/baselines/study.py on a sliver: 2 controllers, 5 tuning runs, 3 plants."""
    import importlib.util

    path = REPO / "experiments" / "baselines" / "study.py"
    spec = importlib.util.spec_from_file_location("baseline_study", path)
    assert spec is not None
    assert spec.loader is not None
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    out = tmp_path / "study"
    arguments = ["--tests", "step", "--controllers", "pdg,slotine_li", "--count", "3"]
    study.main([*arguments, "--budget", "5", "--out", str(out)])
    table = (out / "table.md").read_text()
    assert "| step | Slotine–Li |" in table
    assert table.count("\n") == 4
    assert (out / "step" / "mc_slotine_li.csv").read_text().count("\n") == 4
    nominal = json.loads((out / "step" / "nominal.json").read_text())
    for name in ("pdg", "slotine_li"):
        roundoff = nominal[name]["file"]["roundoff"]
        assert roundoff["members"] == 30
        assert roundoff["sensitive"] is False
        assert roundoff["itae"]["relative_spread"] < 1e-9
    assert "sensitive" not in table
