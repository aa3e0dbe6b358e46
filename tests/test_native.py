"""pdrbf_pin.plant: the compiled plant step against the numpy fallback and Pinocchio, bit for
bit; argument checks; the switch between the two paths.

Why exact equality (np.array_equal, tolerance 0): both paths run the same Pinocchio
algorithms (ABA in the LOCAL convention, RNEA, generalized gravity) on the same inputs and do
the same IEEE-754 element-wise operations in the same order (no FMA contraction, no
reassociation), so nothing can round differently. Hence the numeric Pinocchio path here
(``numeric_kernels``): the generated kernels, the default, are other arithmetic, compared to
round-off in tests/test_generated_plant.py.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pdrbf_pin import plant
from pdrbf_pin.errors import SimulationError
from pdrbf_pin.integrators import INTEGRATORS as REGISTRY
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import ModelBatch, PlantBatch, rk4, semi_implicit_euler

PAPER_URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"
INTEGRATORS = tuple(REGISTRY)
INTEGRATOR_CODES = {name: entry.code for name, entry in REGISTRY.items()}

needs_native = pytest.mark.skipif(not plant.NATIVE, reason=plant.native_status())
pytestmark = pytest.mark.usefixtures("numeric_kernels")


@pytest.fixture(scope="module", params=["paper", "ur5", "panda"])
def arm(request: pytest.FixtureRequest) -> ArmModel:
    if request.param == "paper":
        return ArmModel.from_urdf(PAPER_URDF)
    return ArmModel.from_robot(request.param)


@pytest.fixture(scope="module")
def paper() -> ArmModel:
    return ArmModel.from_urdf(PAPER_URDF)


def states(arm: ArmModel, batch: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random (q, v, tau), (B, n): q in ±π [rad], v in ±2 [rad/s], tau in ±5 [N·m]."""
    rng = np.random.default_rng(seed)
    n = arm.n
    return (
        rng.uniform(-math.pi, math.pi, (batch, n)),
        rng.uniform(-2.0, 2.0, (batch, n)),
        rng.uniform(-5.0, 5.0, (batch, n)),
    )


def perturbed_models(arm: ArmModel, batch: int, seed: int) -> list[pin.Model]:
    """Copies of arm.model with every link mass scaled by a factor in [0.8, 1.2]."""
    rng = np.random.default_rng(seed)
    models = []
    for _ in range(batch):
        model = arm.model.copy()
        for i in range(1, model.njoints):
            model.inertias[i].mass = model.inertias[i].mass * rng.uniform(0.8, 1.2)
        models.append(model)
    return models


def run_step(
    batch: PlantBatch,
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    disturbance: np.ndarray | None,
    h: float,
    substeps: int,
    integrator: str,
    alive: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q, v = q.copy(), v.copy()
    alive = np.ones(batch.batch, dtype=bool) if alive is None else alive
    speed = np.full(batch.batch, -1.0)
    batch.step(q, v, tau, disturbance, h, substeps, integrator, alive, speed)
    return q, v, speed


# ------------------------------------------------------------------------------- status


def test_status_line_names_the_path() -> None:
    status = plant.native_status()
    if plant.NATIVE:
        assert status == f"compiled extension (Pinocchio {pin.__version__})"
    else:
        assert status.startswith("numpy fallback: ")


@pytest.mark.skipif(
    os.environ.get("PDRBF_REQUIRE_NATIVE") != "1", reason="PDRBF_REQUIRE_NATIVE=1 is not set"
)
def test_native_is_required_and_loaded() -> None:
    assert plant.NATIVE, plant.native_status()


def test_environment_forces_the_fallback() -> None:
    code = "import pdrbf_pin.plant as p; print(p.NATIVE); print(p.native_status())"
    env = {**os.environ, "PDRBF_NATIVE": "0"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout.splitlines()
    assert out == ["False", "numpy fallback: PDRBF_NATIVE=0 in the environment"]


def test_forced_native_without_extension_is_an_error(paper: ArmModel) -> None:
    if plant.NATIVE:
        batch = PlantBatch([paper.model], paper.damping[None, :], native=True)
        assert batch.native
    else:
        with pytest.raises(SimulationError, match=r"native: the compiled extension is not"):
            PlantBatch([paper.model], paper.damping[None, :], native=True)
    assert not PlantBatch([paper.model], paper.damping[None, :], native=False).native


@needs_native
def test_extension_reports_its_pinocchio() -> None:
    from pdrbf_pin import _native

    assert pin.__version__ == _native.PINOCCHIO_VERSION


# ------------------------------------------------------------------ compiled == fallback


@needs_native
@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_compiled_step_equals_fallback(arm: ArmModel, integrator: str) -> None:
    batch, substeps, h = 5, 4, 2.5e-4
    q, v, tau = states(arm, batch, seed=1)
    disturbance = np.random.default_rng(2).uniform(-1.0, 1.0, (substeps, arm.n))
    damping = np.tile(arm.damping, (batch, 1))
    native = PlantBatch([arm.model] * batch, damping, native=True)
    numpy = PlantBatch([arm.model] * batch, damping, native=False)
    for dist in (disturbance, None):
        got = run_step(native, q, v, tau, dist, h, substeps, integrator)
        want = run_step(numpy, q, v, tau, dist, h, substeps, integrator)
        for g, w in zip(got, want, strict=True):
            assert np.array_equal(g, w)
        assert not np.array_equal(got[0], q)  # it moved
        assert np.array_equal(got[2], np.abs(got[1]).max(axis=1))


@needs_native
@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_repeated_steps_stay_equal(paper: ArmModel, integrator: str) -> None:
    """Fifty control periods of 3 sub-steps, fed back: no drift between the paths."""
    batch = 3
    q, v, tau = states(paper, batch, seed=3)
    damping = np.tile(paper.damping, (batch, 1))
    paths = [PlantBatch([paper.model] * batch, damping, native=flag) for flag in (True, False)]
    runs = [(q.copy(), v.copy()) for _ in paths]
    alive, speed = np.ones(batch, dtype=bool), np.empty(batch)
    for _ in range(50):
        for path, (qr, vr) in zip(paths, runs, strict=True):
            path.step(qr, vr, tau, None, 1e-3, 3, integrator, alive, speed)
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_step_matches_the_engines_arithmetic(
    paper: ArmModel, native: bool, integrator: str
) -> None:
    """The brief's formulas written out with pin.aba, one sub-step at a time."""
    q0, v0, tau = states(paper, 2, seed=4)
    h, substeps = 1e-3, 3
    disturbance = np.random.default_rng(5).normal(size=(substeps, paper.n))
    batch = PlantBatch([paper.model] * 2, np.tile(paper.damping, (2, 1)), native=native)
    got_q, got_v, _ = run_step(batch, q0, v0, tau, disturbance, h, substeps, integrator)
    data, b_ = paper.new_data(), paper.damping
    half, sixth = 0.5 * h, h / 6.0
    for row in range(2):
        q, v = q0[row].copy(), v0[row].copy()
        for s in range(substeps):
            u = tau[row] + disturbance[s]

            def aba(qs: np.ndarray, vs: np.ndarray, u: np.ndarray = u) -> np.ndarray:
                return pin.aba(paper.model, data, qs, vs, u - b_ * vs)

            if integrator == "semi_implicit_euler":
                v = v + h * aba(q, v)
                q = q + h * v
                continue
            a1 = aba(q, v)
            q2, v2 = q + half * v, v + half * a1
            a2 = aba(q2, v2)
            q3, v3 = q + half * v2, v + half * a2
            a3 = aba(q3, v3)
            q4, v4 = q + h * v3, v + h * a3
            a4 = aba(q4, v4)
            q = q + sixth * (v + 2.0 * (v2 + v3) + v4)
            v = v + sixth * (a1 + 2.0 * (a2 + a3) + a4)
        assert np.array_equal(got_q[row], q)
        assert np.array_equal(got_v[row], v)


@needs_native
@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_perturbed_batch_equals_each_row_alone(arm: ArmModel, integrator: str) -> None:
    batch = 6
    models = perturbed_models(arm, batch, seed=6)
    damping = arm.damping * np.random.default_rng(7).uniform(0.5, 1.5, (batch, arm.n))
    q, v, tau = states(arm, batch, seed=8)
    disturbance = np.full((2, arm.n), 0.25)
    together = run_step(
        PlantBatch(models, damping, native=True), q, v, tau, disturbance, 5e-4, 2, integrator
    )
    for b in range(batch):
        for native in (True, False):
            alone = PlantBatch([models[b]], damping[b : b + 1], native=native)
            row = run_step(
                alone, q[b : b + 1], v[b : b + 1], tau[b : b + 1], disturbance, 5e-4, 2, integrator
            )
            for whole, single in zip(together, row, strict=True):
                assert np.array_equal(whole[b], single[0])
    # The perturbation matters: row 0's plant differs from the nominal one.
    nominal = run_step(
        PlantBatch([arm.model], damping[:1], native=True),
        q[:1],
        v[:1],
        tau[:1],
        disturbance,
        5e-4,
        2,
        integrator,
    )
    assert not np.array_equal(nominal[1][0], together[1][0])


@needs_native
@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_thread_count_does_not_change_bits(arm: ArmModel, integrator: str) -> None:
    batch = 7  # not a multiple of the thread counts: uneven chunks
    models = perturbed_models(arm, batch, seed=9)
    damping = np.tile(arm.damping, (batch, 1))
    q, v, tau = states(arm, batch, seed=10)
    alive = np.array([True, True, False, True, True, True, False])
    results = [
        run_step(
            PlantBatch(models, damping, threads=threads, native=True, min_rows_per_thread=1),
            q,
            v,
            tau,
            None,
            1e-3,
            3,
            integrator,
            alive,
        )
        for threads in (1, 2, 3, 16)
    ]
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            assert np.array_equal(a, b)


@needs_native
def test_accelerations_equal_pin_aba(arm: ArmModel) -> None:
    batch = 5
    models = perturbed_models(arm, batch, seed=11)
    damping = np.tile(arm.damping, (batch, 1)) + 0.1
    q, v, tau = states(arm, batch, seed=12)
    alive = np.array([True, False, True, True, True])
    outs = []
    for native, threads in ((True, 1), (True, 2), (False, 1)):
        out = np.full((batch, arm.n), 7.0)
        PlantBatch(
            models, damping, threads=threads, native=native, min_rows_per_thread=1
        ).accelerations(q, v, tau, alive, out)
        outs.append(out)
    for b in range(batch):
        data = models[b].createData()
        want = pin.aba(models[b], data, q[b], v[b], tau[b] - damping[b] * v[b])
        for out in outs:
            assert np.array_equal(out[b], want) if alive[b] else np.all(out[b] == 7.0)


# ---------------------------------------------------------------------- one model, B rows


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
@pytest.mark.parametrize("threads", [1, 2])
def test_model_batch_equals_pinocchio(arm: ArmModel, native: bool, threads: int) -> None:
    batch = 5
    q, v, a = states(arm, batch, seed=13)
    rows = ModelBatch(arm.model, batch, threads=threads, native=native, min_rows_per_thread=1)
    gravity, torque = np.empty((batch, arm.n)), np.empty((batch, arm.n))
    rows.gravity(q, gravity)
    rows.inverse_dynamics(q, v, a, torque)
    data = arm.model.createData()
    for b in range(batch):
        assert np.array_equal(gravity[b], pin.computeGeneralizedGravity(arm.model, data, q[b]))
        assert np.array_equal(torque[b], pin.rnea(arm.model, data, q[b], v[b], a[b]))


# ------------------------------------------------------------------------------ divergence


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_state_gives_infinite_speed(
    paper: ArmModel, native: bool, integrator: str, bad: float
) -> None:
    q, v, tau = states(paper, 3, seed=14)
    q[1, 0] = bad
    v[2, 1] = bad
    batch = PlantBatch([paper.model] * 3, np.tile(paper.damping, (3, 1)), native=native)
    _, v_out, speed = run_step(batch, q, v, tau, None, 1e-3, 2, integrator)
    assert speed[0] == np.abs(v_out[0]).max()
    assert math.isfinite(speed[0])
    assert speed[1] == math.inf
    assert speed[2] == math.inf


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
def test_dead_rows_are_untouched(paper: ArmModel, native: bool) -> None:
    q, v, tau = states(paper, 4, seed=15)
    alive = np.array([False, True, False, True])
    batch = PlantBatch([paper.model] * 4, np.tile(paper.damping, (4, 1)), native=native)
    q_out, v_out, speed = run_step(batch, q, v, tau, None, 1e-3, 2, "rk4", alive)
    assert np.array_equal(q_out[~alive], q[~alive])
    assert np.array_equal(v_out[~alive], v[~alive])
    assert np.all(speed[~alive] == -1.0)
    assert np.all(speed[alive] >= 0.0)
    assert not np.array_equal(q_out[alive], q[alive])


# --------------------------------------------------------------------------- arguments


def good_arguments(paper: ArmModel, batch: int = 3) -> dict[str, object]:
    q, v, tau = states(paper, batch, seed=16)
    return {
        "q": q,
        "v": v,
        "tau": tau,
        "disturbance": np.zeros((2, paper.n)),
        "h": 1e-3,
        "substeps": 2,
        "integrator": "rk4",
        "alive": np.ones(batch, dtype=bool),
        "speed": np.empty(batch),
    }


BAD_STEP_ARGUMENTS = [
    (
        "q",
        np.zeros((2, 2)),
        r"q: expected a C-contiguous float64 array of shape \(3, 2\), got a float64 array of shape \(2, 2\)",
    ),
    (
        "v",
        np.zeros((3, 3)),
        r"v: expected a C-contiguous float64 array of shape \(3, 2\), got a float64 array of shape \(3, 3\)",
    ),
    (
        "tau",
        np.zeros((3, 2), dtype=np.float32),
        r"tau: expected a C-contiguous float64 array of shape \(3, 2\), got a float32 array",
    ),
    (
        "tau",
        [[0.0, 0.0]] * 3,
        r"tau: expected a C-contiguous float64 array of shape \(3, 2\), got list",
    ),
    (
        "q",
        np.zeros((2, 3)).T,
        r"q: expected a C-contiguous float64 array of shape \(3, 2\), got a non-contiguous",
    ),
    ("v", np.zeros((3, 4))[:, ::2], r"v: expected a C-contiguous float64 array .*non-contiguous"),
    (
        "disturbance",
        np.zeros((3, 2)),
        r"disturbance: expected a C-contiguous float64 array of shape \(2, 2\)",
    ),
    (
        "alive",
        np.ones(3),
        r"alive: expected a C-contiguous bool array of shape \(3,\), got a float64",
    ),
    (
        "alive",
        np.ones(4, dtype=bool),
        r"alive: expected a C-contiguous bool array of shape \(3,\)",
    ),
    (
        "speed",
        np.empty(3, dtype=np.float32),
        r"speed: expected a C-contiguous float64 array of shape \(3,\)",
    ),
    ("speed", np.empty(6)[::2], r"speed: expected .* got a non-contiguous"),
    ("h", 0.0, r"h: expected a finite step > 0"),
    ("h", math.nan, r"h: expected a finite step > 0"),
    ("substeps", 0, r"substeps: expected a whole number >= 1"),
    ("integrator", "euler", r"integrator: unknown integrator 'euler'"),
]


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
@pytest.mark.parametrize(("name", "value", "message"), BAD_STEP_ARGUMENTS)
def test_bad_step_arguments_are_rejected(
    paper: ArmModel, native: bool, name: str, value: object, message: str
) -> None:
    batch = PlantBatch([paper.model] * 3, np.tile(paper.damping, (3, 1)), native=native)
    arguments = good_arguments(paper) | {name: value}
    before = {k: a.copy() for k, a in arguments.items() if isinstance(a, np.ndarray)}
    with pytest.raises(SimulationError, match=message):
        batch.step(**arguments)
    for key, array in before.items():  # nothing was written
        assert np.array_equal(arguments[key], array, equal_nan=True)


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
def test_read_only_and_shared_outputs_are_rejected(paper: ArmModel, native: bool) -> None:
    batch = PlantBatch([paper.model] * 3, np.tile(paper.damping, (3, 1)), native=native)
    arguments = good_arguments(paper)
    frozen = np.array(arguments["q"])
    frozen.setflags(write=False)
    with pytest.raises(SimulationError, match=r"q: expected a writable array, got a read-only"):
        batch.step(**(arguments | {"q": frozen}))
    with pytest.raises(SimulationError, match=r"q and v share memory"):
        batch.step(**(arguments | {"v": arguments["q"]}))
    with pytest.raises(SimulationError, match=r"v and tau share memory"):
        batch.step(**(arguments | {"tau": arguments["v"]}))


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
def test_bad_accelerations_and_model_batch_arguments(paper: ArmModel, native: bool) -> None:
    batch = PlantBatch([paper.model] * 3, np.tile(paper.damping, (3, 1)), native=native)
    q, v, tau = states(paper, 3, seed=17)
    alive = np.ones(3, dtype=bool)
    with pytest.raises(
        SimulationError, match=r"out: expected a C-contiguous float64 array of shape \(3, 2\)"
    ):
        batch.accelerations(q, v, tau, alive, np.empty((2, 3)).T)
    with pytest.raises(
        SimulationError,
        match=r"tau: expected .* shape \(3, 2\), got a float64 array of shape \(3,\)",
    ):
        batch.accelerations(q, v, tau[:, 0].copy(), alive, np.empty((3, 2)))
    rows = ModelBatch(paper.model, 3, native=native)
    with pytest.raises(
        SimulationError, match=r"q: expected a C-contiguous float64 array of shape \(3, 2\)"
    ):
        rows.gravity(q[:2], np.empty((3, 2)))
    with pytest.raises(SimulationError, match=r"a: expected a C-contiguous float64 array"):
        rows.inverse_dynamics(q, v, np.zeros((3, 4))[:, ::2], np.empty((3, 2)))
    frozen = np.empty((3, 2))
    frozen.setflags(write=False)
    with pytest.raises(SimulationError, match=r"out: expected a writable array"):
        rows.gravity(q, frozen)


@pytest.mark.parametrize("native", [pytest.param(True, marks=needs_native), False])
def test_bad_construction_is_rejected(paper: ArmModel, native: bool) -> None:
    ur5 = ArmModel.from_robot("ur5")
    with pytest.raises(
        SimulationError,
        match=r"models: every model must have the same nv: model 0 has 2, model 1 has 6",
    ):
        PlantBatch([paper.model, ur5.model], np.zeros((2, 2)), native=native)
    with pytest.raises(SimulationError, match=r"models: expected at least one"):
        PlantBatch([], np.zeros((0, 2)), native=native)
    with pytest.raises(SimulationError, match=r"models: model 1 is a str"):
        PlantBatch([paper.model, "arm"], np.zeros((2, 2)), native=native)
    with pytest.raises(
        SimulationError,
        match=r"damping: expected finite values of shape \(2, 2\), got shape \(2,\)",
    ):
        PlantBatch([paper.model] * 2, paper.damping, native=native)
    with pytest.raises(SimulationError, match=r"damping: expected finite values, got a NaN"):
        PlantBatch([paper.model], np.array([[0.1, math.nan]]), native=native)
    with pytest.raises(SimulationError, match=r"model: the model is a int"):
        ModelBatch(3, 2, native=native)
    with pytest.raises(SimulationError, match=r"threads: expected a whole number >= 1, got 0"):
        PlantBatch([paper.model], paper.damping[None, :], threads=0, native=native)
    with pytest.raises(SimulationError, match=r"batch: expected a whole number >= 1, got 0"):
        ModelBatch(paper.model, 0, native=native)


@needs_native
def test_extension_checks_its_arguments_itself(paper: ArmModel) -> None:
    """Called directly (not through the facade) the extension still refuses bad arrays."""
    from pdrbf_pin import _native

    batch = _native.PlantBatch([paper.model] * 3, np.tile(paper.damping, (3, 1)), 1)
    arguments = good_arguments(paper) | {"integrator": INTEGRATOR_CODES["rk4"]}
    batch.step(**arguments)
    # A list would become a temporary array, freed while the threads write into it.
    for name in ("q", "applied", "speed", "disturbance"):
        value = arguments.get(name, np.zeros((3, 2)))
        with pytest.raises(TypeError, match=rf"^{name}: expected a numpy.ndarray, got .*list"):
            batch.step(**(arguments | {name: np.asarray(value).tolist()}))
    with pytest.raises(TypeError, match=r"^friction: expected a numpy.ndarray"):
        _native.PlantBatch([paper.model], paper.damping[None], 1, 0, [[0.1, 0.1]])
    with pytest.raises(
        ValueError, match=r"integrator: expected the code of pdrbf_pin.integrators"
    ):
        batch.step(**(arguments | {"integrator": 7}))
    with pytest.raises(
        ValueError,
        match=r"q: expected a C-contiguous float64 array of shape \(3, 2\), got shape \(2, 2\)",
    ):
        batch.step(**(arguments | {"q": np.zeros((2, 2))}))
    with pytest.raises(TypeError, match=r"alive: expected a C-contiguous bool array"):
        batch.step(**(arguments | {"alive": np.ones(3)}))
    with pytest.raises(ValueError, match=r"speed: .* got a strided view"):
        batch.step(**(arguments | {"speed": np.empty(6)[::2]}))
    with pytest.raises(ValueError, match=r"every model must have the same nv"):
        _native.PlantBatch([paper.model, ArmModel.from_robot("ur5").model], np.zeros((2, 2)), 1)
    with pytest.raises(TypeError, match=r"expected a pinocchio.Model"):
        _native.ModelBatch(object(), 2, 1)


@needs_native
def test_models_are_copied(paper: ArmModel) -> None:
    model = paper.model.copy()
    batch = PlantBatch([model], paper.damping[None, :], native=True)
    q, v, tau = states(paper, 1, seed=18)
    before = run_step(batch, q, v, tau, None, 1e-3, 1, "rk4")
    model.inertias[1].mass = model.inertias[1].mass * 3.0
    after = run_step(batch, q, v, tau, None, 1e-3, 1, "rk4")
    assert np.array_equal(before[1], after[1])


@needs_native
def test_concurrent_calls_on_one_batch_are_serialised(paper: ArmModel) -> None:
    """Two Python threads stepping the same PlantBatch (the GIL is released inside): the
    object's lock makes that two whole steps, as if one after the other."""
    import threading

    batch = 64
    q, v, tau = states(paper, batch, seed=19)
    damping = np.tile(paper.damping, (batch, 1))
    shared = PlantBatch([paper.model] * batch, damping, threads=2, native=True)
    alive, speeds = np.ones(batch, dtype=bool), [np.empty(batch), np.empty(batch)]
    q_threads, v_threads = q.copy(), v.copy()
    workers = [
        threading.Thread(
            target=shared.step,
            args=(q_threads, v_threads, tau, None, 1e-3, 20, "rk4", alive, speed),
        )
        for speed in speeds
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    q_serial, v_serial, _ = run_step(shared, q, v, tau, None, 1e-3, 40, "rk4")
    assert np.array_equal(q_threads, q_serial)
    assert np.array_equal(v_threads, v_serial)


# -------------------------------------------------------------------- generic integrators


def test_generic_integrators_on_a_harmonic_oscillator() -> None:
    """x'' = -x from (1, 0): RK4 is 4th order (error ≈ h⁵/120 per step), semi-implicit Euler
    keeps the energy bounded; a third state array (here: time, slope 1) is carried along."""

    def slopes(state: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        x, v, _t = state
        return v, -x, np.ones(())

    h, steps = 0.01, 100
    state: tuple[np.ndarray, ...] = (np.array([1.0]), np.array([0.0]), np.zeros(()))
    euler = state
    for _ in range(steps):
        state = rk4(slopes, state, h)
        euler = semi_implicit_euler(slopes, euler, h)
    assert abs(state[0][0] - math.cos(1.0)) < 1e-9
    assert abs(state[1][0] + math.sin(1.0)) < 1e-9
    assert abs(float(state[2]) - 1.0) < 1e-12
    assert abs(euler[0][0] - math.cos(1.0)) < 1e-2
    assert abs(euler[0][0] ** 2 + euler[1][0] ** 2 - 1.0) < 1e-2
    assert abs(float(euler[2]) - 1.0) < 1e-12


def test_public_flag_names_the_path_in_use():
    import pdrbf_pin.native
    from pdrbf_pin.plant import NATIVE, native_status

    assert pdrbf_pin.native.HAVE_NATIVE is NATIVE
    assert pdrbf_pin.native.native_status() == native_status()


@needs_native
def test_the_abi_guard_compares_every_build_record() -> None:
    """The extension records what the Model layout depends on; any disagreement with the
    installed libraries disables it, naming what differs."""
    from pdrbf_pin import _native

    installed = plant.installed_abi()
    assert plant.abi_mismatch(_native, installed) is None
    for key, other in (
        ("Pinocchio", "9.9.9"),
        ("Eigen SIMD", "SSE, SSE2, AVX, AVX2"),
        ("Eigen", "3.3.7"),
        ("Boost", "1.83"),
        ("collision", not installed["collision"]),
    ):
        message = plant.abi_mismatch(_native, installed | {key: other})
        assert message is not None
        assert message.startswith(f"{key} ")
        assert message.endswith(f"but {other} is installed")
    assert plant.abi_mismatch(_native, installed | {"Eigen": None}) is None  # unknown: skipped
