"""Real arms: torque saturation, Coulomb friction, stiff joints (the automatic plant step),
imperfect sensing, and every example-robot-data arm by name."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PAPER_URDF, REPO

from pdrbf_pin.controllers import PAPER_KD, PAPER_KP, Controller, PDGravityController
from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.experiments import Experiment, run_experiment
from pdrbf_pin.integrators import INTEGRATORS
from pdrbf_pin.model import ROBOTS, ArmModel
from pdrbf_pin.plant import PlantBatch
from pdrbf_pin.references import StepReference
from pdrbf_pin.sensing import Sensing, Sensors
from pdrbf_pin.simulation import (
    AUTO_MARGIN,
    Actuators,
    SimulationSettings,
    damping_pole,
    resolve_plant_step,
    simulate,
)

ONE_LINK = REPO / "tests" / "data" / "one_link_horizontal.urdf"
HOLD = StepReference.create([0.0], [0.0])


class Constant(Controller):
    kind = "constant"

    def __init__(self, tau):
        super().__init__(len(tau))
        self.tau = np.asarray(tau, dtype=float)

    def _torque(self, q, v, q_d, v_d, a_d):
        return self.tau.copy()


def rubbing_link(friction: float) -> ArmModel:
    """The horizontal one-link arm (no gravity torque) with Coulomb friction f [N·m]."""
    arm = ArmModel.from_urdf(ONE_LINK)
    name = arm.joint_names[0]
    return arm.perturbed({f"{name}.friction": friction, f"{name}.damping": 0.0})


# ------------------------------------------------------------------------------- friction


def test_friction_holds_a_joint_below_its_breakaway_torque():
    arm = rubbing_link(2.0)
    actuators = Actuators(friction=True, friction_velocity=1e-3)
    settings, _ = resolve_plant_step(arm, SimulationSettings(2.0), "auto", actuators)
    run = simulate(arm, Constant([1.0]), HOLD, settings, actuators=actuators)[0]
    # The model's stated tolerance: a creep of at most v_s·atanh(τ / f).
    creep = 1e-3 * math.atanh(1.0 / 2.0)
    assert np.abs(run.v[len(run.t) // 2 :]).max() <= creep * (1 + 1e-6)
    assert abs(run.q[-1, 0]) < 2.0 * creep


def test_above_breakaway_the_joint_accelerates_with_tau_minus_f_over_inertia():
    arm = rubbing_link(2.0)
    inertia = float(arm.mass_matrix(np.zeros(1))[0, 0])
    actuators = Actuators(friction=True, friction_velocity=1e-3)
    settings, _ = resolve_plant_step(arm, SimulationSettings(1.0), "auto", actuators)
    run = simulate(arm, Constant([5.0]), HOLD, settings, actuators=actuators)[0]
    late = run.t > 0.2  # |q̇| ≫ v_s: tanh(q̇ / v_s) = 1 to round-off
    slope = np.polyfit(run.t[late], run.v[late, 0], 1)[0]
    assert slope == pytest.approx((5.0 - 2.0) / inertia, rel=1e-6)


def test_friction_off_gives_the_frictionless_plant():
    arm = rubbing_link(2.0)
    run = simulate(
        arm, Constant([1.0]), HOLD, SimulationSettings(0.2), actuators=Actuators(friction=False)
    )[0]
    inertia = float(arm.mass_matrix(np.zeros(1))[0, 0])
    assert run.v[-1, 0] == pytest.approx(0.2 / inertia, rel=1e-9)


@pytest.mark.parametrize("native", [True, False])
def test_compiled_and_fallback_friction_agree(native):
    arm = rubbing_link(2.0)
    models = [arm.model] * 3
    damping = np.tile([0.1], (3, 1))
    friction = np.array([[2.0], [0.0], [0.5]])
    rows = [
        PlantBatch(
            models, damping, native=path, friction=friction, effort_limit=np.full((3, 1), 3.0)
        )
        for path in (native, False)
    ]
    results = []
    for plant in rows:
        q, v = np.zeros((3, 1)), np.array([[0.01], [0.0], [-0.2]])
        applied, speed = np.zeros((3, 1)), np.zeros(3)
        plant.step(
            q,
            v,
            np.array([[5.0], [1.0], [-9.0]]),
            None,
            1e-4,
            5,
            "rk4",
            np.ones(3, bool),
            speed,
            applied=applied,
        )
        results.append((q, v, applied))
    for ours, theirs in zip(*results, strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-14, atol=1e-300)
    np.testing.assert_array_equal(results[0][2], [[3.0], [1.0], [-3.0]])


# ----------------------------------------------------------------------------- saturation


def test_saturation_clips_the_applied_torque_and_logs_both(paper_arm):
    reference = StepReference.create([6.0, 3.0], [0.0, 0.0])
    controller = PDGravityController(paper_arm, PAPER_KP, PAPER_KD)
    settings = SimulationSettings(1.0)
    saturated = simulate(
        paper_arm, controller, reference, settings, actuators=Actuators(saturation=True)
    )[0]
    assert saturated.tau_applied is not None
    assert np.abs(saturated.tau).max() > 200.0  # the controller asks for more than the limit
    assert np.abs(saturated.tau_applied).max() == pytest.approx(200.0, abs=0)
    np.testing.assert_array_equal(np.clip(saturated.tau, -200.0, 200.0), saturated.tau_applied)
    free = simulate(
        paper_arm,
        PDGravityController(paper_arm, PAPER_KP, PAPER_KD),
        reference,
        settings,
        actuators=Actuators(saturation=False),
    )[0]
    assert free.tau_applied is None
    assert not np.allclose(free.q, saturated.q)
    # One default, the experiment files' too: the actuators saturate unless told not to.
    default = simulate(
        paper_arm, PDGravityController(paper_arm, PAPER_KP, PAPER_KD), reference, settings
    )[0]
    np.testing.assert_array_equal(default.tau_applied, saturated.tau_applied)


def test_effort_limits_given_in_the_file_override_the_urdf(paper_arm):
    limits = Actuators(saturation=True, effort_limit=(20.0, 5.0)).limits(paper_arm)
    np.testing.assert_array_equal(limits, [20.0, 5.0])
    with pytest.raises(SimulationError, match=r"plant\.effort_limit: expected 2 limits > 0"):
        Actuators(effort_limit=(20.0,)).limits(paper_arm)


# ------------------------------------------------------------------------------ stiff joints


def test_auto_step_keeps_the_paper_arm_at_one_substep(paper_arm):
    settings, note = resolve_plant_step(paper_arm, SimulationSettings(15.0), "auto")
    assert settings.substeps == 1
    assert "1 per control period" in note


def test_auto_step_makes_a_stiff_arm_stable():
    xarm = ArmModel.from_robot("xarm7")
    pole = damping_pole(xarm)
    assert pole.rate * 1e-3 > INTEGRATORS["rk4"].stability_limit  # RK4 at 1 ms is unstable on it
    settings, note = resolve_plant_step(xarm, SimulationSettings(0.2), "auto")
    assert settings.step * pole.rate <= AUTO_MARGIN * INTEGRATORS["rk4"].stability_limit
    assert pole.joint in note
    with pytest.raises(
        SimulationError,
        match=r"plant_step: plant step 1 ms is unstable: the damping pole of joint '.+', λ = .* set plant_step = ",
    ):
        resolve_plant_step(xarm, SimulationSettings(0.2), 1e-3)


def test_the_pole_of_an_arm_is_found_once_and_goes_with_it(paper_arm, monkeypatch):
    import gc
    import weakref

    from pdrbf_pin.engine import stiffness

    pole = damping_pole(paper_arm)
    calls: list[object] = []
    original = stiffness._joint_pole

    def counted(*args: object) -> stiffness.DampingPole:
        calls.append(args)
        return original(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(stiffness, "_joint_pole", counted)
    assert damping_pole(paper_arm) is pole  # the same arm, coefficients and q0
    damping_pole(paper_arm, q0=np.array([0.5, -0.2]))  # another q0: found anew
    mass = 1.5 * paper_arm.parameters()["link1.mass"]
    perturbed = paper_arm.perturbed({"link1.mass": mass})
    assert damping_pole(perturbed).rate != pole.rate  # another arm, another pole
    assert len(calls) == 2
    entry = weakref.ref(perturbed)
    del perturbed
    calls.clear()  # (they hold the arm too)
    gc.collect()
    assert entry() is None  # the table does not keep an arm alive


# --------------------------------------------------------------------------------- sensing


def test_quantisation_noise_and_difference_velocity():
    sensing = Sensing(counts_per_revolution=4096, velocity="difference", position_noise=0.0)
    sensors = Sensors(sensing, 1, 2, 1e-3)
    step = 2 * math.pi / 4096
    q = np.array([[0.30001, -0.1]])
    measured_q, measured_v = sensors.measure(0, q, np.array([[0.5, 0.0]]))
    np.testing.assert_allclose(measured_q, np.round(q / step) * step, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(measured_v, [[0.5, 0.0]])  # k = 0: the known initial state
    later = q + np.array([[3 * step, 0.0]])
    _, measured_v = sensors.measure(1, later, np.zeros((1, 2)))
    np.testing.assert_allclose(measured_v, [[3 * step / 1e-3, 0.0]], rtol=1e-9)


def test_noise_is_seeded_per_run_whatever_the_batch():
    sensing = Sensing(position_noise=0.01, velocity_noise=0.1, seed=3)
    one = Sensors(sensing, 1, 2, 1e-3)
    many = Sensors(sensing, 5, 2, 1e-3)
    q, v = np.zeros((5, 2)), np.zeros((5, 2))
    for k in range(3):
        a = one.measure(k, q[:1], v[:1])[0].copy()
        b = many.measure(k, q, v)[0]
        np.testing.assert_array_equal(a[0], b[0])
    assert np.std(many.measure(3, q, v)[0]) > 0.001


def test_bad_sensing_is_rejected():
    with pytest.raises(
        SimulationError, match=r"sensing\.cutoff_hz: a cut-off filters the differenced velocity"
    ):
        Sensing(cutoff_hz=50.0)
    with pytest.raises(
        SimulationError, match=r"sensing\.counts_per_revolution: expected a whole number >= 1"
    ):
        Sensing(counts_per_revolution=0)


def test_sensing_degrades_tracking_in_an_experiment():
    base = REPO / "experiments" / "paper" / "step.toml"
    ideal = run_experiment(Experiment.load(base, ["duration=3.0"]).with_controllers(["pdg"]))
    noisy = run_experiment(
        Experiment.load(
            base,
            [
                "duration=3.0",
                "sensing.counts_per_revolution=1024",
                'sensing.velocity="difference"',
            ],
        ).with_controllers(["pdg"])
    )
    assert noisy.runs["pdg"].metrics.aggregate.itae != ideal.runs["pdg"].metrics.aggregate.itae


# ------------------------------------------------------------------------------ every arm


def test_every_listed_robot_loads_with_its_dof():
    for name in ROBOTS:
        arm = ArmModel.from_robot(name)
        assert arm.n >= 2, name


def test_lock_option_locks_joints_of_any_urdf(tmp_path):
    arm = ArmModel.load(urdf=PAPER_URDF, locked_joints=["joint2"])
    assert arm.n == 1
    with pytest.raises(ConfigError, match="cannot lock unknown joints"):
        Experiment.load(REPO / "experiments/paper/step.toml", ['plant.lock=["nope"]']).build()


@pytest.mark.slow
def test_generic_sinusoid_runs_on_every_robot():
    """Default settings (the automatic plant step, saturation), shortened to 1 s for the suite."""
    for name in ROBOTS:
        experiment = Experiment.load(
            REPO / "experiments" / "generic" / "sinusoid.toml",
            [f"plant.robot={name}", f"nominal.robot={name}", "duration=1.0"],
        )
        run = run_experiment(experiment)
        diverged = [key for key, value in run.runs.items() if value.result.diverged]
        assert not diverged, (name, diverged)


def test_the_sampler_varies_non_zero_friction():
    from pdrbf_pin.urdf_tools import RandomPerturbation

    arm = rubbing_link(2.0)
    sampler = RandomPerturbation(0.2)
    keys = sampler.perturbable(arm.parameters())
    assert f"{arm.joint_names[0]}.friction" in keys
    paper = ArmModel.from_urdf(PAPER_URDF)
    assert not any(key.endswith(".friction") for key in sampler.perturbable(paper.parameters()))


def test_limit_violations_are_reported_with_saturation_off():
    run = run_experiment(
        Experiment.load(
            REPO / "experiments/paper/step.toml",
            ["duration=1.0", "reference.amplitude=[6.0, 3.0]"],
        ).with_controllers(["pdg"])
    )
    report = run.metrics_dict()["controllers"]["pdg"]["limits"]
    assert report["saturated"] is False
    effort = report["effort"][0]
    assert effort["joint"] == "joint1"
    assert effort["limit"] == 200.0
    assert effort["ratio"] > 1.5
    assert report["position"][0]["excess"] > 0.5
    assert "plant step 1 ms" in run.metrics_dict()["controllers"]["pdg"]["plant_step"]


def test_torque_aware_tuning_objective_penalises_demand_beyond_the_limits():
    from pdrbf_pin.tuning import parse_objective

    assert parse_objective("itae,torque_excess:1e-3") == {"itae": 1.0, "torque_excess": 1e-3}
    experiment = Experiment.load(
        REPO / "experiments/paper/step.toml",
        ["duration=2.0", "actuators.effort_limit=[20.0, 10.0]"],
    ).with_controllers(["pdg"])
    run = run_experiment(experiment)
    aggregate = run.runs["pdg"].metrics.aggregate
    assert aggregate.torque_excess is not None
    assert aggregate.torque_excess > 0.0  # Table 2's gains ask for more than 20 N·m
    assert aggregate.effort is not None
    assert aggregate.effort > aggregate.torque_excess


def test_stiff_friction_is_refused_with_a_way_out():
    xarm = ArmModel.from_robot("xarm7")
    with pytest.raises(
        SimulationError,
        match=r"plant_step: the damping pole of joint 'joint7'.* raise actuators\.friction_velocity",
    ):
        resolve_plant_step(xarm, SimulationSettings(0.1), "auto", Actuators(friction=True))
    settings, _ = resolve_plant_step(xarm, SimulationSettings(0.1), "auto")
    assert settings.substeps > 1  # its joint damping alone is stiff at 1 ms
