"""Disturbances that depend on the state: a Cartesian spring-damper on a plant frame
(pdrbf_pin.engine.disturbances.SpringDisturbance), part of the plant's dynamics at every
integrator stage, in the C++ plant step and its numpy fallback alike, beside (and summed with)
the time-only disturbances; its experiment-file tables ([disturbance] or [[disturbance]]) and
its share of the automatic plant step."""

from __future__ import annotations

import tomllib

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_URDF, REPO
from test_compiled_loop import LAWS, REFERENCE, assert_identical, both
from test_engine import MyPD, sample_plants

from pdrbf_pin import plant as plant_module
from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.experiments.config import Experiment
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import PlantBatch, SpringRows
from pdrbf_pin.simulation import (
    Disturbances,
    SimulationSettings,
    SpringDisturbance,
    StepDisturbance,
    resolve_plant_step,
    simulate,
)

EXAMPLE = REPO / "experiments" / "examples" / "spring_disturbance.toml"
PATHS = [False, True] if plant_module.NATIVE else [False]
needs_native = pytest.mark.skipif(not plant_module.NATIVE, reason=plant_module.native_status())

#: A spring pulling the tool toward a point off the arm, acting from 0.1 s to 0.3 s.
SPRING = SpringDisturbance(
    "tool", (300.0, 200.0, 100.0), damping=(5.0, 0.0, 2.0), anchor=(0.3, 0.1, 0.5), start=0.1,
    stop=0.3,
)  # fmt: skip
STEP = StepDisturbance(0.2, (3.0, -2.0))
SETTINGS = SimulationSettings(0.4, 2e-3, plant_step=1e-3)


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel.from_urdf(PAPER_URDF)


def spring_rows(arm, spring, batch=1, steps=(0, 10**9)):
    stiffness, damping = spring.gains()
    tool = spring.frame_id(arm)
    return SpringRows(
        np.full((batch, 1), tool),
        np.tile(np.asarray(spring.anchor, float), (batch, 1, 1)),
        np.tile(stiffness, (batch, 1, 1)),
        np.tile(damping, (batch, 1, 1)),
        np.array([steps]),
    )


def spring_force_torque(arm, spring, q, v):
    """Jᵀ·F by Pinocchio in Python, with matrix products (not the plant's arithmetic)."""
    data = arm.model.createData()
    jacobian = pin.computeFrameJacobian(
        arm.model, data, q, spring.frame_id(arm), pin.LOCAL_WORLD_ALIGNED
    )[:3]
    pin.framesForwardKinematics(arm.model, data, q)
    position = data.oMf[spring.frame_id(arm)].translation
    stiffness, damping = spring.gains()
    force = stiffness * (np.asarray(spring.anchor) - position) - damping * (jacobian @ v)
    return jacobian.T @ force


# ------------------------------------------------------------------------- the plant step


@pytest.mark.parametrize("native", PATHS)
def test_the_spring_torque_is_jacobian_transpose_force(arm, native):
    rng = np.random.default_rng(7)
    batch = 6
    q, v, tau = (rng.uniform(-2.0, 2.0, (batch, 2)) for _ in range(3))
    damping = np.array([arm.damping] * batch)
    plant = PlantBatch(
        [arm.model] * batch, damping, native=native, springs=spring_rows(arm, SPRING, batch)
    )
    alive = np.ones(batch, dtype=bool)
    out = np.empty((batch, 2))
    plant.accelerations(q, v, tau, alive, out, 5)
    data = arm.model.createData()
    for b in range(batch):
        effort = tau[b] - damping[b] * v[b] + spring_force_torque(arm, SPRING, q[b], v[b])
        expected = pin.aba(arm.model, data, q[b], v[b], effort)
        np.testing.assert_allclose(out[b], expected, rtol=1e-10, atol=1e-10)
        # Without the spring, the accelerations differ by D⁻¹·JᵀF: the spring was felt.
        bare = pin.aba(arm.model, data, q[b], v[b], tau[b] - damping[b] * v[b])
        assert np.abs(out[b] - bare).max() > 1e-3


@pytest.mark.parametrize("native", PATHS)
def test_the_spring_acts_only_inside_its_window(arm, native):
    q, v, tau = np.array([[0.3, -0.4]]), np.array([[0.5, 0.1]]), np.array([[1.0, 2.0]])
    windowed = PlantBatch(
        [arm.model], [arm.damping], native=native, springs=spring_rows(arm, SPRING, 1, (3, 5))
    )
    bare = PlantBatch([arm.model], [arm.damping], native=native)
    alive = np.ones(1, dtype=bool)
    outside, inside, none = (np.empty((1, 2)) for _ in range(3))
    windowed.accelerations(q, v, tau, alive, outside, 5)  # stop is exclusive
    windowed.accelerations(q, v, tau, alive, inside, 3)
    bare.accelerations(q, v, tau, alive, none)
    np.testing.assert_array_equal(outside, none)
    assert np.abs(inside - none).max() > 1e-3


@pytest.mark.usefixtures("numeric_kernels")
@needs_native
@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
def test_native_step_equals_the_numpy_fallback(arm, integrator):
    plants = sample_plants(arm, 3, fraction=0.3, seed=2)
    springs = spring_rows(arm, SPRING, 3, (2, 9))
    rng = np.random.default_rng(3)
    q0, v0, tau = (rng.uniform(-1.0, 1.0, (3, 2)) for _ in range(3))
    disturbance = rng.uniform(-1.0, 1.0, (4, 2))
    results = []
    for native in (True, False):
        batch = PlantBatch(
            [p.model for p in plants], [p.damping for p in plants], native=native,
            springs=springs,
        )  # fmt: skip
        q, v, speed = q0.copy(), v0.copy(), np.zeros(3)
        for k in range(4):  # sub-steps 0 … 15: in, then out of the window
            batch.step(
                q, v, tau, disturbance, 1e-3, 4, integrator, np.ones(3, bool), speed,
                first_step=4 * k,
            )  # fmt: skip
        results.append((q, v))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


def energy(arm, spring, q, v):
    """Kinetic + gravity potential + the spring's ½ΔpᵀKΔp [J]."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    stretch = np.asarray(spring.anchor) - data.oMf[spring.frame_id(arm)].translation
    stiffness, _ = spring.gains()
    elastic = 0.5 * float(stretch @ (stiffness * stretch))
    return arm.kinetic_energy(q, v) + arm.potential_energy(q) + elastic


def plant_alone(arm, spring, seconds, h=1e-3):
    """The arm with gravity and the spring, τ = 0, from rest: (the total energy and the
    kinetic one at each 10 ms, the final q)."""
    plant = PlantBatch([arm.model], np.zeros((1, 2)), springs=spring_rows(arm, spring))
    q, v, speed = np.array([[0.4, -0.3]]), np.zeros((1, 2)), np.zeros(1)
    energies, kinetic = [energy(arm, spring, q[0], v[0])], [0.0]
    for k in range(round(seconds / 0.01)):
        plant.step(q, v, np.zeros((1, 2)), None, h, 10, "rk4", np.ones(1, bool), speed,
                   first_step=10 * k)  # fmt: skip
        energies.append(energy(arm, spring, q[0], v[0]))
        kinetic.append(arm.kinetic_energy(q[0], v[0]))
    return np.array(energies), np.array(kinetic), q[0]


def test_without_damping_the_total_energy_is_conserved(arm):
    spring = SpringDisturbance("tool", (40.0, 0.0, 25.0), anchor=(1.0, 0.0, 1.0))
    energies, kinetic, _ = plant_alone(arm, spring, 1.0)
    # The motion is large: joules move between the terms ...
    assert kinetic.max() > 1.0
    # ... and RK4 at h = 1 ms keeps their sum to 1e-6 of that.
    assert np.ptp(energies) <= 1e-6 * kinetic.max()


def test_with_damping_the_energy_decreases_to_the_spring_equilibrium(arm):
    spring = SpringDisturbance("tool", 60.0, damping=15.0, anchor=(1.0, 0.0, 1.0))
    energies, _, q = plant_alone(arm, spring, 6.0)
    assert np.all(np.diff(energies) <= 1e-9)
    assert energies[-1] < energies[0] - 1.0
    # At rest, the spring balances gravity: JᵀF = G(q) (to the decay left after 6 s).
    data = arm.model.createData()
    np.testing.assert_allclose(
        spring_force_torque(arm, spring, q, np.zeros(2)),
        pin.computeGeneralizedGravity(arm.model, data, q),
        atol=1e-3,
    )


# --------------------------------------------------------------------------- the two loops


@pytest.mark.usefixtures("numeric_kernels")
@needs_native
@pytest.mark.parametrize("law", ["pd", "pdg_rbfnn", "slotine_li", "filtered"])
def test_compiled_loop_equals_python_loop_with_a_spring_and_a_step(arm, law):
    plants = sample_plants(arm, 3, fraction=0.3, seed=4)
    disturbance = Disturbances((SPRING, STEP))
    compiled, python = both(plants, LAWS[law], settings=SETTINGS, disturbance=disturbance)
    assert_identical(compiled, python)
    fallback = simulate(
        plants, LAWS[law](plants[0]), REFERENCE, SETTINGS, disturbance=disturbance, native=False
    )
    np.testing.assert_array_equal(compiled.q, fallback.q)
    two = simulate(
        plants, LAWS[law](plants[0]), REFERENCE, SETTINGS, disturbance=disturbance, threads=2
    )
    np.testing.assert_array_equal(compiled.q, two.q)


@pytest.mark.parametrize("native", PATHS)
def test_the_spring_starts_at_its_start_and_adds_to_the_step(arm, native):
    """Before 0.1 s the run is the undisturbed one, bit for bit; the logged disturbance is the
    step's torque alone; spring and step together differ from each alone."""
    law = lambda: MyPD(2, [50.0, 20.0], [16.0, 20.0])  # noqa: E731 (a Python law)
    runs = {
        name: simulate(arm, law(), REFERENCE, SETTINGS, disturbance=d, native=native)[0]
        for name, d in {
            "none": None,
            "spring": SPRING,
            "step": STEP,
            "both": Disturbances((SPRING, STEP)),
        }.items()
    }
    start = round(0.1 / SETTINGS.control_period)  # the sample at 0.1 s: the spring not yet felt
    np.testing.assert_array_equal(runs["spring"].q[: start + 1], runs["none"].q[: start + 1])
    assert np.abs(runs["spring"].q[start + 2] - runs["none"].q[start + 2]).max() > 0.0
    np.testing.assert_array_equal(runs["both"].disturbance, runs["step"].disturbance)
    assert not runs["spring"].disturbance.any()
    for alone in ("spring", "step"):
        assert np.abs(runs["both"].q - runs[alone].q).max() > 1e-4


# ---------------------------------------------------------------------- the automatic step


def test_a_stiff_spring_takes_a_smaller_automatic_step(arm):
    settings = SimulationSettings(1.0, 1e-3)
    _, plain = resolve_plant_step(arm, settings, "auto")
    stiff = SpringDisturbance("tool", 4e6, damping=50.0)  # |λ| ≈ 4.8e3 1/s
    resolved, note = resolve_plant_step(arm, settings, "auto", q0=np.zeros(2), springs=[stiff])
    assert resolved.substeps > 1
    assert "spring-damper on 'tool'" in note
    assert "spring" not in plain
    with pytest.raises(SimulationError, match=r"unstable: the pole of joint .* spring-damper"):
        resolve_plant_step(arm, settings, 1e-3, q0=np.zeros(2), springs=[stiff])
    # The automatic step keeps it stable.
    law = LAWS["pdg"](arm)
    run = simulate(arm, law, REFERENCE, SimulationSettings(0.3, 1e-3), disturbance=stiff)
    assert not run.diverged.any()


# ------------------------------------------------------------------------ experiment files


def test_the_example_file_runs(arm):
    setup = Experiment.load(EXAMPLE, ["duration=1.5"]).build()
    assert isinstance(setup.disturbance, SpringDisturbance)
    assert setup.disturbance.start == 1.0
    result = simulate(
        setup.plant,
        setup.controller("pdg"),
        setup.reference,
        setup.settings,
        q0=setup.q0,
        disturbance=setup.disturbance,
        actuators=setup.actuators,
    )
    assert not result.diverged.any()
    # Pulled from 1 s on: the tracking error grows after the spring starts.
    error = np.abs(result.q[0] - result.q_d).max(axis=1)
    assert error[1400] > error[999] + 1e-3


def test_a_list_of_disturbance_tables_adds_up():
    text = EXAMPLE.read_text() + (
        '\n[[disturbance]]\nkind = "step"\ntime = 0.5\namplitude = [3.0, 3.0]\n'
    )
    raw = tomllib.loads(text)
    experiment = Experiment.from_dict(raw, source=EXAMPLE, base=EXAMPLE.parent)
    disturbance = experiment.build().disturbance
    assert isinstance(disturbance, Disturbances)
    assert [type(part) for part in disturbance.parts] == [SpringDisturbance, StepDisturbance]
    assert disturbance.springs == (disturbance.parts[0],)
    torque = disturbance.sample(np.array([0.0, 0.5, 1.0]), 2)
    np.testing.assert_array_equal(torque, [[0.0, 0.0], [3.0, 3.0], [3.0, 3.0]])
    # The file round-trips, its tables as [[disturbance]].
    again = tomllib.loads(experiment.to_toml())
    assert [table["kind"] for table in again["disturbance"]] == ["spring", "step"]
    assert Experiment.from_dict(again).config.disturbance == experiment.config.disturbance


def test_the_anchor_defaults_to_the_frame_at_the_initial_state(arm):
    relaxed = SpringDisturbance("tool", 500.0, damping=10.0)
    q0 = np.array([0.3, -0.2])
    quiet = simulate(arm, MyPD(2, [0.0, 0.0], [0.0, 0.0]), REFERENCE, SETTINGS, q0=q0)
    held = simulate(
        arm, MyPD(2, [0.0, 0.0], [0.0, 0.0]), REFERENCE, SETTINGS, q0=q0, disturbance=relaxed
    )
    # Falling under gravity, the relaxed spring holds the tool back toward where it started.
    start = arm.end_effector_position(q0)
    moved = [np.linalg.norm(arm.end_effector_position(r.q[0, -1]) - start) for r in (quiet, held)]
    assert moved[1] < 0.5 * moved[0]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            'disturbance=[{kind="spring", frame="tol", stiffness=20.0}]',
            r"disturbance\[0\]\.frame: arm2dof has no frame 'tol' \(did you mean 'tool'\?\)",
        ),
        (
            'disturbance={kind="spring", frame="tool", stiffness=-2.0}',
            r"disturbance\.stiffness: expected finite values >= 0, got -2\.0",
        ),
        (
            'disturbance={kind="spring", frame="tool", stiffness=[1.0, 2.0]}',
            r"disturbance\.stiffness: expected one number or 3 \(x, y, z\), got \[1\.0, 2\.0\]",
        ),
        (
            'disturbance={kind="spring", frame="tool", stiffness=1.0, damping=[1.0, 2.0, 3.0, 4.0]}',
            r"disturbance\.damping: expected one number or 3",
        ),
        (
            'disturbance={kind="spring", frame="tool", stiffness=1.0, anchor=[1.0, 2.0]}',
            r"disturbance\.anchor: expected 3 finite values \(x, y, z\) \[m\], got \[1\.0, 2\.0\]",
        ),
        (
            'disturbance={kind="spring", frame="tool", stiffness=1.0, start=2.0, stop=1.0}',
            r"disturbance\.stop: expected a time after start \(2 s\), got 1\.0",
        ),
        (
            'disturbance=[{kind="none"}, {kind="sprang", frame="tool"}]',
            r"disturbance\[1\]\.kind: expected one of 'none', 'step', 'sinusoid', 'spring', got "
            r"'sprang' \(did you mean 'spring'\?\)",
        ),
        (
            'disturbance=[{kind="spring", frame="tool", stiffness=1.0, dampng=2.0}]',
            r"disturbance\[0\]\.dampng: unknown key 'dampng' \(did you mean 'damping'\?\)",
        ),
        (
            'disturbance=[{kind="step", time=1.0, amplitude=[1.0]}]',
            r"disturbance\[0\]\.amplitude: expected 2 values \(one per joint\), got \[1\.0\]",
        ),
        (  # a single table: the messages of before
            'disturbance={kind="step", time=1.0, amplitude=[1.0]}',
            r"disturbance\.amplitude: expected 2 values \(one per joint\), got \[1\.0\]",
        ),
    ],
)
def test_bad_spring_tables_name_the_key(override, message):
    with pytest.raises(ConfigError, match=message):
        Experiment.load(EXAMPLE, [override]).build()


def test_bad_spring_rows_are_refused(arm):
    rows = spring_rows(arm, SPRING, 1)
    with pytest.raises(SimulationError, match=r"springs\.anchor: expected shape \(1, 1, 3\)"):
        SpringRows(rows.frames, np.zeros((1, 1, 2)), rows.stiffness, rows.damping, rows.steps)
    with pytest.raises(SimulationError, match=r"springs\.damping: expected finite values >= 0"):
        SpringRows(rows.frames, rows.anchor, rows.stiffness, -rows.stiffness, rows.steps)
    for native in PATHS:
        bad = SpringRows([[arm.model.nframes]], rows.anchor, rows.stiffness, rows.damping,
                         rows.steps)  # fmt: skip
        with pytest.raises(SimulationError, match=r"frame id \d+ of row 0 is not a frame"):
            PlantBatch([arm.model], [arm.damping], native=native, springs=bad)
        with pytest.raises(SimulationError, match=r"springs\.frames: expected 2 rows, got 1"):
            PlantBatch([arm.model] * 2, [arm.damping] * 2, native=native, springs=rows)
