"""The extension itself (pdrbf_pin._native, not the pdrbf_pin.plant facade): its argument
checks, its threads and its C entry points, run by ``.ci/sanitize`` against a build with
AddressSanitizer and UndefinedBehaviorSanitizer.

Not named ``test_*.py``: the normal suite does not collect it (``.ci/sanitize`` runs it with
the sanitized build loaded as ``pdrbf_pin._native``; ``PDRBF_SANITIZED_NATIVE`` names that
build). It also runs on the normal build: ``.venv/bin/python -m pytest tests/native_sanitized.py``.

Every refused argument must be refused before anything is read or written through it: the
sanitizers turn a check that is missing, or comes too late, into a report. Every accepted call
is compared bit for bit with another path (one thread, the facade's numpy fallback, the
Python loop), so that a read of the wrong memory that the sanitizers cannot see (inside an
array, or in the uninstrumented Pinocchio) still fails.
"""

from __future__ import annotations

import ctypes
import os
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pdrbf_pin import plant
from pdrbf_pin.controllers import (
    PAPER_KD,
    PAPER_KP,
    FilteredRBFController,
    PDGravityController,
    RBFNNController,
)
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, simulate
from pdrbf_pin.urdf_tools import RandomPerturbation, read_parameters

PAPER_URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"
SANITIZED = os.environ.get("PDRBF_SANITIZED_NATIVE")

# Under .ci/sanitize the extension must be there (a skip would pass the check vacuously).
pytestmark = pytest.mark.skipif(not plant.NATIVE and not SANITIZED, reason=plant.native_status())


def _integrators() -> dict[str, object]:
    """What PlantBatch.step takes as ``integrator``: the code of pdrbf_pin.integrators
    (``kSemiImplicitEuler = 0``, ``kRk4 = 1`` in _native.cpp), or, from a build that still
    takes names, the name."""
    try:
        from pdrbf_pin import _native
    except ImportError:
        return {}
    if "integrator: str" in (_native.PlantBatch.step.__doc__ or ""):
        return {"rk4": "rk4", "semi_implicit_euler": "semi_implicit_euler"}
    return {"semi_implicit_euler": 0, "rk4": 1}


INTEGRATOR = _integrators()
STEP_ARRAYS = ("q", "v", "tau", "alive", "speed", "disturbance", "applied")
STEP_OUTPUTS = ("q", "v", "speed", "applied")  # written: must be writable, may not overlap
SUBSTEPS = 3


@pytest.fixture(scope="module")
def native():
    from pdrbf_pin import _native

    return _native


@pytest.fixture(scope="module")
def paper() -> ArmModel:
    return ArmModel.from_urdf(PAPER_URDF)


@pytest.fixture(scope="module")
def ur5() -> ArmModel:
    return ArmModel.from_robot("ur5")


@pytest.fixture(scope="module", params=["paper", "ur5"])
def arm(request: pytest.FixtureRequest) -> ArmModel:
    return request.getfixturevalue(request.param)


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


def step_arguments(arm: ArmModel, batch: int, seed: int) -> dict[str, object]:
    """Keyword arguments of PlantBatch.step, every optional array given."""
    rng = np.random.default_rng(seed)
    n = arm.n
    return {
        "q": rng.uniform(-np.pi, np.pi, (batch, n)),
        "v": rng.uniform(-2.0, 2.0, (batch, n)),
        "tau": rng.uniform(-5.0, 5.0, (batch, n)),
        "disturbance": rng.uniform(-1.0, 1.0, (SUBSTEPS, n)),
        "h": 1e-3,
        "substeps": SUBSTEPS,
        "integrator": INTEGRATOR["rk4"],
        "alive": np.ones(batch, dtype=bool),
        "speed": np.full(batch, -1.0),
        "max_speed": np.inf,
        "applied": np.zeros((batch, n)),
    }


def plant_batch(native, arm: ArmModel, batch: int, threads: int = 1, **options):
    damping = np.tile(arm.damping, (batch, 1))
    return native.PlantBatch([arm.model] * batch, damping, threads, **options)


def copied(arguments: dict[str, object]) -> dict[str, object]:
    """The same arguments, every array a fresh copy."""
    return {k: np.copy(v) if isinstance(v, np.ndarray) else v for k, v in arguments.items()}


def snapshot(arguments: dict[str, object]) -> dict[str, np.ndarray]:
    return {k: np.copy(v) for k, v in arguments.items() if isinstance(v, np.ndarray)}


def unchanged(arguments: dict[str, object], before: dict[str, np.ndarray]) -> bool:
    """A refused call wrote nothing."""
    return all(
        np.array_equal(np.asarray(arguments[k]), v, equal_nan=True) for k, v in before.items()
    )


def shape_text(shape: tuple[int, ...]) -> str:
    return re.escape("(" + ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "") + ")")


def strided(array: np.ndarray) -> np.ndarray:
    """A non-contiguous view with array's values, shape and dtype (every other element of a
    twice wider array)."""
    wide = np.zeros((*array.shape[:-1], 2 * array.shape[-1]), dtype=array.dtype)
    view = wide[..., ::2]
    view[...] = array
    assert not view.flags.c_contiguous
    return view


def transposed(array: np.ndarray) -> np.ndarray:
    """A Fortran-ordered copy: the transpose of a C array, same shape and values."""
    view = np.ascontiguousarray(array.T).T
    assert not view.flags.c_contiguous
    return view


_P = ctypes.POINTER(ctypes.c_double)


def pointer(array: np.ndarray | None):
    return None if array is None else array.ctypes.data_as(_P)


# ----------------------------------------------------------------------------- the module


def test_the_sanitized_build_is_the_one_loaded(native) -> None:
    if SANITIZED:
        assert Path(native.__file__).resolve() == Path(SANITIZED).resolve()
    assert pin.__version__ == native.PINOCCHIO_VERSION
    assert {"plant_step_row", "gravity_slot", "inverse_dynamics_slot"} <= set(native.ENTRY_POINTS)
    assert all(isinstance(a, int) and a > 0 for a in native.ENTRY_POINTS.values())


# -------------------------------------------------------------------- PlantBatch: the models


def test_no_models_is_refused(native, paper: ArmModel) -> None:
    with pytest.raises(ValueError, match=r"^models: expected at least one pinocchio\.Model$"):
        native.PlantBatch([], np.zeros((0, paper.n)))
    with pytest.raises(ValueError, match=r"^models: expected at least one pinocchio\.Model$"):
        native.PlantBatch((), np.zeros((0, paper.n)), 2)


def test_models_must_be_models_of_one_size(native, paper: ArmModel, ur5: ArmModel) -> None:
    with pytest.raises(TypeError, match=r"^expected a pinocchio\.Model .*got <class 'str'>"):
        native.PlantBatch([paper.model, "arm"], np.zeros((2, paper.n)))
    with pytest.raises(
        TypeError, match=r"^expected a pinocchio\.Model .*got <class '[\w.]*Data'>$"
    ):
        native.PlantBatch([paper.model.createData()], np.zeros((1, paper.n)))
    with pytest.raises(
        ValueError,
        match=r"^models: every model must have the same nv; model 0 has 2, model 1 has 6$",
    ):
        native.PlantBatch([paper.model, ur5.model], np.zeros((2, paper.n)))
    with pytest.raises(TypeError, match=r"incompatible constructor arguments"):
        native.PlantBatch(paper.model, np.zeros((1, paper.n)))


def test_models_from_a_sequence_that_makes_them(native, paper: ArmModel) -> None:
    """A sequence whose items exist only while they are looked at (each lookup a new Model,
    freed when the caller drops it): the extension must hold each one while it copies it."""

    class Fresh:
        def __len__(self) -> int:
            return 3

        def __getitem__(self, index: int) -> pin.Model:
            if not 0 <= index < 3:
                raise IndexError(index)
            return paper.model.copy()

    damping = np.tile(paper.damping, (3, 1))
    batch = native.PlantBatch(Fresh(), damping)
    want = native.PlantBatch([paper.model] * 3, damping)
    got_args, want_args = step_arguments(paper, 3, seed=1), step_arguments(paper, 3, seed=1)
    assert batch.step(**got_args) == want.step(**want_args)
    for name in STEP_OUTPUTS:
        assert np.array_equal(got_args[name], want_args[name])


def test_threads_and_friction_velocity_are_checked(native, paper: ArmModel) -> None:
    damping = np.zeros((1, paper.n))
    for threads in (0, -3):
        with pytest.raises(
            ValueError, match=rf"^threads: expected a whole number >= 1, got {threads}$"
        ):
            native.PlantBatch([paper.model], damping, threads)
    for velocity in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match=r"^friction_velocity: expected a finite value > 0$"):
            native.PlantBatch([paper.model], damping, friction_velocity=velocity)


# --------------------------------------------------------------- PlantBatch: the constructor


def test_spring_arrays_are_checked_and_stepped(native, paper: ArmModel) -> None:
    """The spring-dampers' arrays (plant.SpringRows): every shape and dtype checked, a frame
    id out of range refused, all five or none; then stepped on two threads, in and out of
    their window."""
    batch, n = 130, paper.n
    tool = paper.model.getFrameId("tool")
    good = {
        "spring_frames": np.full((batch, 2), tool, dtype=np.int64),
        "spring_anchor": np.full((batch, 2, 3), 0.5),
        "spring_stiffness": np.full((batch, 2, 3), 100.0),
        "spring_damping": np.full((batch, 2, 3), 2.0),
        "spring_steps": np.array([[0, 2], [1, 5]], dtype=np.int64),
    }
    damping = np.tile(paper.damping, (batch, 1))
    models = [paper.model] * batch
    for name, value in good.items():
        for bad in (value.tolist(), value.astype(np.float32), value[:1].copy(), value.T):
            with pytest.raises((TypeError, ValueError), match=rf"^{name}: expected"):
                native.PlantBatch(models, damping, 1, **dict(good, **{name: bad}))
        others = {key: item for key, item in good.items() if key != name}
        with pytest.raises(ValueError, match=r"^spring_frames: give the springs' frames"):
            native.PlantBatch(models, damping, 1, **others)
    for frame in (-1, paper.model.nframes):
        frames = good["spring_frames"].copy()
        frames[-1, 1] = frame
        with pytest.raises(ValueError, match=rf"^spring_frames: frame id {frame} of row"):
            native.PlantBatch(models, damping, 1, **dict(good, spring_frames=frames))
    for name in ("spring_stiffness", "spring_damping"):
        with pytest.raises(ValueError, match=rf"^{name}: expected finite values >= 0$"):
            native.PlantBatch(models, damping, 1, **dict(good, **{name: -good[name]}))
    one, two = (native.PlantBatch(models, damping, threads, **good) for threads in (1, 2))
    arguments = step_arguments(paper, batch, 5)
    results = []
    for plants in (one, two):
        call = copied(arguments)
        for first_step in (0, SUBSTEPS, 10 * SUBSTEPS):
            plants.step(**call, first_step=first_step)
        results.append(call)
    for key in ("q", "v", "speed"):
        np.testing.assert_array_equal(results[0][key], results[1][key])
    out = np.empty((batch, n))
    one.accelerations(arguments["q"], arguments["v"], arguments["tau"], arguments["alive"], out, 1)
    assert np.isfinite(out).all()


@pytest.mark.parametrize("name", ["damping", "friction", "effort_limit"])
def test_constructor_arrays_are_checked(native, paper: ArmModel, name: str) -> None:
    batch, n = 3, paper.n
    good = np.full((batch, n), 0.5)
    models = [paper.model] * batch

    def make(value: object):
        damping = value if name == "damping" else good
        options = {} if name == "damping" else {name: value}
        return native.PlantBatch(models, damping, 1, **options)

    make(good)
    prefix = (
        rf"^{name}: expected a C-contiguous float64 array of shape {shape_text((batch, n))}, got "
    )
    for value, kind in [
        (good.tolist(), "list"),
        (tuple(map(tuple, good)), "tuple"),
        (0.5, "float"),
    ]:
        with pytest.raises(
            TypeError, match=rf"^{name}: expected a numpy\.ndarray, got <class '{kind}'>$"
        ):
            make(value)
    for dtype in (np.float32, np.int64, np.bool_, np.dtype(">f8")):
        with pytest.raises(TypeError, match=prefix + "dtype"):
            make(good.astype(dtype))
    for value in (strided(good), transposed(good)):
        with pytest.raises(ValueError, match=prefix + "a strided view$"):
            make(value)
    for shape in [(batch, n + 1), (batch - 1, n), (batch * n,), (1, batch, n)]:
        with pytest.raises(ValueError, match=prefix + "shape"):
            make(np.zeros(shape))
    readonly = good.copy()
    readonly.setflags(write=False)
    make(readonly)  # only read: a read-only array is fine


def test_constructor_copies_its_arrays(native, paper: ArmModel) -> None:
    """The arrays are copied: freeing or changing them later changes nothing."""
    batch, n = 2, paper.n
    arguments = step_arguments(paper, batch, seed=2)
    damping = np.tile(paper.damping, (batch, 1))
    limits = np.full((batch, n), 1.5)
    kept = native.PlantBatch([paper.model] * batch, damping.copy(), effort_limit=limits.copy())
    changed_damping, changed_limits = damping.copy(), limits.copy()
    changing = native.PlantBatch(
        [paper.model] * batch, changed_damping, effort_limit=changed_limits
    )
    changed_damping[...] = 100.0
    changed_limits[...] = 0.0
    del changed_damping, changed_limits
    other = copied(arguments)
    kept.step(**arguments)
    changing.step(**other)
    for name in STEP_OUTPUTS:
        assert np.array_equal(arguments[name], other[name])
    assert np.abs(arguments["applied"]).max() <= 1.5


# ------------------------------------------------------------------- PlantBatch: step's arrays


@pytest.mark.parametrize("name", STEP_ARRAYS)
def test_step_refuses_anything_but_an_ndarray(native, arm: ArmModel, name: str) -> None:
    batch = plant_batch(native, arm, 4)
    arguments = step_arguments(arm, 4, seed=3)
    before = snapshot(arguments)
    for convert, kind in [(np.ndarray.tolist, "list"), (lambda a: a.ravel()[0].item(), r"\w+")]:
        call = dict(arguments, **{name: convert(arguments[name])})
        with pytest.raises(
            TypeError, match=rf"^{name}: expected a numpy\.ndarray, got <class '{kind}'>$"
        ):
            batch.step(**call)
    assert unchanged(arguments, before)


@pytest.mark.parametrize("name", STEP_ARRAYS)
def test_step_refuses_wrong_dtypes(native, arm: ArmModel, name: str) -> None:
    batch = plant_batch(native, arm, 4)
    arguments = step_arguments(arm, 4, seed=4)
    before = snapshot(arguments)
    value = arguments[name]
    expected = "bool" if name == "alive" else "float64"
    wrong = (
        [np.float64, np.uint8, np.int8, np.float32]
        if name == "alive"
        else [np.float32, np.int64, np.bool_, np.complex128, np.dtype(">f8"), object]
    )
    shape = shape_text(value.shape)
    for dtype in wrong:
        call = dict(arguments, **{name: value.astype(dtype)})
        with pytest.raises(
            TypeError,
            match=rf"^{name}: expected a C-contiguous {expected} array of shape {shape}, got dtype ",
        ):
            batch.step(**call)
    assert unchanged(arguments, before)


@pytest.mark.parametrize("name", STEP_ARRAYS)
def test_step_refuses_strided_views(native, arm: ArmModel, name: str) -> None:
    batch = plant_batch(native, arm, 4)
    arguments = step_arguments(arm, 4, seed=5)
    before = snapshot(arguments)
    value = arguments[name]
    views = [strided(value)] + ([transposed(value)] if value.ndim == 2 else [])
    for view in views:
        call = dict(arguments, **{name: view})
        with pytest.raises(
            ValueError, match=rf"^{name}: expected a C-contiguous .* got a strided view$"
        ):
            batch.step(**call)
    assert unchanged(arguments, before)


@pytest.mark.parametrize("name", STEP_ARRAYS)
def test_step_refuses_wrong_shapes(native, arm: ArmModel, name: str) -> None:
    batch = plant_batch(native, arm, 4)
    arguments = step_arguments(arm, 4, seed=6)
    before = snapshot(arguments)
    value = arguments[name]
    shapes = [
        (*value.shape[:-1], value.shape[-1] + 1),
        (value.shape[0] - 1, *value.shape[1:]),
        (value.size,) if value.ndim == 2 else (value.size, 1),
        (0, *value.shape[1:]),
    ]
    for shape in shapes:
        call = dict(arguments, **{name: np.zeros(shape, dtype=value.dtype)})
        with pytest.raises(ValueError, match=rf"^{name}: expected .* got shape "):
            batch.step(**call)
    assert unchanged(arguments, before)


@pytest.mark.parametrize("name", STEP_OUTPUTS)
def test_step_refuses_read_only_outputs(native, paper: ArmModel, name: str) -> None:
    batch = plant_batch(native, paper, 4)
    arguments = step_arguments(paper, 4, seed=7)
    arguments[name].setflags(write=False)
    before = snapshot(arguments)
    with pytest.raises(
        ValueError, match=rf"^{name}: expected a writable array, got a read-only one$"
    ):
        batch.step(**arguments)
    assert unchanged(arguments, before)


def test_step_reads_read_only_inputs(native, paper: ArmModel) -> None:
    batch = plant_batch(native, paper, 4)
    arguments = step_arguments(paper, 4, seed=8)
    want = copied(arguments)
    for name in ("tau", "alive", "disturbance"):
        arguments[name].setflags(write=False)
    batch.step(**arguments)
    batch = plant_batch(native, paper, 4)
    batch.step(**want)
    for name in STEP_OUTPUTS:
        assert np.array_equal(arguments[name], want[name])


def test_step_checks_its_scalars(native, paper: ArmModel) -> None:
    batch = plant_batch(native, paper, 2)
    arguments = step_arguments(paper, 2, seed=9)
    before = snapshot(arguments)
    names = isinstance(INTEGRATOR["rk4"], str)
    cases = [
        ({"integrator": "euler" if names else 2}, r"^integrator: expected .*, got '?(euler|2)'?$"),
        ({"integrator": "" if names else -1}, r"^integrator: expected "),
        ({"h": 0.0}, r"^h: expected a finite step > 0$"),
        ({"h": np.nan}, r"^h: expected a finite step > 0$"),
        ({"h": -np.inf}, r"^h: expected a finite step > 0$"),
        ({"substeps": 0}, r"^substeps: expected a whole number >= 1$"),
    ]
    for change, message in cases:
        with pytest.raises(ValueError, match=message):
            batch.step(**dict(arguments, **change))
    assert unchanged(arguments, before)


# ------------------------------------------------------------------ PlantBatch: shared memory


def overlapping(arguments: dict[str, object], name: str, other: str) -> dict[str, object]:
    """`other` replaced by a C-contiguous array of the right shape and dtype that starts
    inside `name`'s buffer (its last element, or its first if it is the larger)."""
    base, like = arguments[name], arguments[other]
    raw = base.reshape(-1).view(np.uint8)
    need = like.nbytes
    start = raw.size - like.dtype.itemsize if need <= raw.size else 0
    buffer = np.zeros(start + need, dtype=np.uint8)
    buffer[: raw.size] = raw  # the same values, then one buffer: base is a view into it
    view_base = buffer[: raw.size].view(base.dtype).reshape(base.shape)
    view_other = buffer[start : start + need].view(like.dtype).reshape(like.shape)
    assert np.shares_memory(view_base, view_other)
    return dict(arguments, **{name: view_base, other: view_other})


PAIRS = [
    ("q", "v"),
    ("q", "tau"),
    ("q", "alive"),
    ("q", "speed"),
    ("q", "disturbance"),
    ("q", "applied"),
    ("v", "tau"),
    ("v", "alive"),
    ("v", "speed"),
    ("tau", "speed"),
    ("tau", "applied"),
    ("alive", "speed"),
    ("speed", "applied"),
    ("disturbance", "applied"),
]


@pytest.mark.parametrize(("name", "other"), PAIRS)
def test_step_refuses_an_output_sharing_memory(
    native, paper: ArmModel, name: str, other: str
) -> None:
    batch = plant_batch(native, paper, 5)
    arguments = overlapping(step_arguments(paper, 5, seed=10), name, other)
    before = snapshot(arguments)
    with pytest.raises(
        ValueError, match=rf"^{name} and {other} share memory; pass separate arrays$"
    ):
        batch.step(**arguments)
    assert unchanged(arguments, before)


def test_step_refuses_the_same_array_twice(native, paper: ArmModel) -> None:
    batch = plant_batch(native, paper, 4)
    arguments = step_arguments(paper, 4, seed=11)
    with pytest.raises(ValueError, match=r"^q and v share memory"):
        batch.step(**dict(arguments, v=arguments["q"]))
    with pytest.raises(ValueError, match=r"^q and speed share memory"):
        batch.step(**dict(arguments, speed=arguments["q"].reshape(-1)[1 : 1 + 4]))
    with pytest.raises(ValueError, match=r"^tau and applied share memory"):
        batch.step(**dict(arguments, applied=arguments["tau"]))


def test_adjacent_and_read_only_sharing_is_fine(native, paper: ArmModel) -> None:
    """Two halves of one buffer do not overlap (the check is exact at the boundary), and
    inputs that are only read may share memory."""
    rows, n = 4, paper.n
    want = step_arguments(paper, rows, seed=12)
    # disturbance's first row is tau's last, so that both can be views of one buffer.
    want["disturbance"][0] = want["tau"][-1]
    got = copied(want)
    halves = np.concatenate([want["q"].ravel(), want["v"].ravel()])
    got["q"], got["v"] = halves[: rows * n].reshape(rows, n), halves[rows * n :].reshape(rows, n)
    inputs = np.concatenate([want["tau"], want["disturbance"][1:]])
    got["tau"], got["disturbance"] = inputs[:rows], inputs[rows - 1 :]
    assert np.shares_memory(got["tau"], got["disturbance"])
    assert not np.shares_memory(got["q"], got["v"])
    plant_batch(native, paper, rows).step(**got)
    plant_batch(native, paper, rows).step(**want)
    for name in STEP_OUTPUTS:
        assert np.array_equal(got[name], want[name])


def test_unaligned_arrays(native, paper: ArmModel) -> None:
    """A C-contiguous float64 array need not be aligned (a view at an odd byte offset):
    refused, or read and written as an aligned copy would be."""
    rows = 3
    want = step_arguments(paper, rows, seed=24)
    for name in ("q", "tau", "speed"):
        got = copied(want)
        raw = np.zeros(got[name].nbytes + 1, dtype=np.uint8)
        view = raw[1:].view(np.float64).reshape(got[name].shape)
        view[...] = got[name]
        assert not view.flags.aligned
        assert view.flags.c_contiguous
        got[name] = view
        try:
            plant_batch(native, paper, rows).step(**got)
        except ValueError as exc:
            assert str(exc).startswith(f"{name}: "), exc  # noqa: PT017
            continue
        reference = copied(want)
        plant_batch(native, paper, rows).step(**reference)
        for output in STEP_OUTPUTS:
            assert np.array_equal(got[output], reference[output])


# ------------------------------------------------------------ PlantBatch: accelerations


def test_accelerations_arguments(native, paper: ArmModel) -> None:
    rows, n = 3, paper.n
    batch = plant_batch(native, paper, rows)
    rng = np.random.default_rng(13)
    good = {
        "q": rng.normal(size=(rows, n)),
        "v": rng.normal(size=(rows, n)),
        "tau": rng.normal(size=(rows, n)),
        "alive": np.array([True, False, True]),
        "out": np.full((rows, n), 7.0),
    }
    batch.accelerations(**good)
    assert np.array_equal(good["out"][1], [7.0, 7.0])  # a dead row is not written
    data = paper.model.createData()
    for b in (0, 2):
        want = pin.aba(
            paper.model,
            data,
            good["q"][b],
            good["v"][b],
            good["tau"][b] - paper.damping * good["v"][b],
        )
        assert np.array_equal(good["out"][b], want)
    before = snapshot(good)
    for name in good:
        with pytest.raises(
            TypeError, match=rf"^{name}: expected a numpy\.ndarray, got <class 'list'>$"
        ):
            batch.accelerations(**dict(good, **{name: good[name].tolist()}))
        with pytest.raises(
            TypeError, match=rf"^{name}: expected a C-contiguous \w+ array .* got dtype "
        ):
            batch.accelerations(**dict(good, **{name: good[name].astype(np.float32)}))
        with pytest.raises(ValueError, match=rf"^{name}: .* got a strided view$"):
            batch.accelerations(**dict(good, **{name: strided(good[name])}))
    for name in ("q", "v", "tau", "alive"):
        with pytest.raises(ValueError, match=rf"^{name} and out share memory"):
            batch.accelerations(**overlapping(good, name, "out"))
    readonly = good["out"].copy()
    readonly.setflags(write=False)
    with pytest.raises(ValueError, match=r"^out: expected a writable array"):
        batch.accelerations(**dict(good, out=readonly))
    assert unchanged(good, before)


# ------------------------------------------------------------------------------ ModelBatch


def test_model_batch_construction(native, paper: ArmModel) -> None:
    for rows in (0, -1):
        with pytest.raises(
            ValueError, match=rf"^batch: expected a whole number >= 1, got {rows}$"
        ):
            native.ModelBatch(paper.model, rows)
    with pytest.raises(ValueError, match=r"^threads: expected a whole number >= 1, got 0$"):
        native.ModelBatch(paper.model, 2, 0)
    with pytest.raises(TypeError, match=r"^expected a pinocchio\.Model .*got <class 'list'>$"):
        native.ModelBatch([paper.model], 2)
    with pytest.raises(TypeError, match=r"^expected a pinocchio\.Model .*got <class 'NoneType'>$"):
        native.ModelBatch(None, 2)
    empty = native.ModelBatch(pin.Model(), 1, 1)  # what pdrbf_pin.plant's probe builds
    assert (empty.batch, empty.n, empty.nq) == (1, 0, 0)
    empty.gravity(np.zeros((1, 0)), np.zeros((1, 0)))


def model_arguments(arm: ArmModel, rows: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = arm.n
    return {
        "q": rng.uniform(-np.pi, np.pi, (rows, n)),
        "v": rng.uniform(-2.0, 2.0, (rows, n)),
        "a": rng.uniform(-3.0, 3.0, (rows, n)),
        "out": np.full((rows, n), np.nan),
    }


@pytest.mark.parametrize("method", ["gravity", "inverse_dynamics"])
def test_model_batch_arguments(native, arm: ArmModel, method: str) -> None:
    rows, n = 4, arm.n
    batch = native.ModelBatch(arm.model, rows)
    names = ("q", "out") if method == "gravity" else ("q", "v", "a", "out")
    good = {k: v for k, v in model_arguments(arm, rows, seed=14).items() if k in names}
    call = getattr(batch, method)
    call(**good)
    data = arm.model.createData()
    for b in range(rows):
        if method == "gravity":
            want = pin.computeGeneralizedGravity(arm.model, data, good["q"][b])
        else:
            want = pin.rnea(arm.model, data, good["q"][b], good["v"][b], good["a"][b])
        assert np.array_equal(good["out"][b], want)
    good["out"][...] = 7.0  # a sentinel: refused calls leave it
    before = snapshot(good)
    prefix = shape_text((rows, n))
    for name in names:
        value = good[name]
        for wrong, kind in [
            (value.tolist(), "list"),
            (float(value.flat[0]), "float"),
            (None, "NoneType"),
        ]:
            with pytest.raises(
                TypeError, match=rf"^{name}: expected a numpy\.ndarray, got <class '{kind}'>$"
            ):
                call(**dict(good, **{name: wrong}))
        for dtype in (np.float32, np.int64, np.bool_, np.dtype(">f8")):
            with pytest.raises(
                TypeError,
                match=rf"^{name}: expected a C-contiguous float64 array of shape {prefix}, got dtype ",
            ):
                call(**dict(good, **{name: value.astype(dtype)}))
        for view in (strided(value), transposed(value)):
            with pytest.raises(ValueError, match=rf"^{name}: .* got a strided view$"):
                call(**dict(good, **{name: view}))
        for shape in [(rows, n + 1), (rows + 1, n), (rows * n,), (0, n)]:
            with pytest.raises(ValueError, match=rf"^{name}: .* got shape "):
                call(**dict(good, **{name: np.zeros(shape)}))
    for name in names[:-1]:
        with pytest.raises(
            ValueError, match=rf"^{name} and out share memory; pass separate arrays$"
        ):
            call(**overlapping(good, name, "out"))
        with pytest.raises(ValueError, match=rf"^{name} and out share memory"):
            call(**dict(good, out=good[name]))
    readonly = good["out"].copy()
    readonly.setflags(write=False)
    with pytest.raises(ValueError, match=r"^out: expected a writable array, got a read-only one$"):
        call(**dict(good, out=readonly))
    assert unchanged(good, before)
    if method == "inverse_dynamics":  # inputs may share memory: v = a is fine
        same = dict(good, a=good["v"])
        call(**same)
        for b in range(rows):
            want = pin.rnea(arm.model, data, good["q"][b], good["v"][b], good["v"][b])
            assert np.array_equal(same["out"][b], want)


def test_model_batch_regressor(native, arm: ArmModel) -> None:
    """ModelBatch.regressor (where the build has it): out (B, n, 10 n), checked like the rest;
    two threads on 1100 rows, and the regressor_slot entry point, give the same bits."""
    if not hasattr(native.ModelBatch, "regressor"):
        pytest.skip("this build has no ModelBatch.regressor")
    rows, n = 4, arm.n
    batch = native.ModelBatch(arm.model, rows)
    good = model_arguments(arm, rows, seed=25)
    good["out"] = np.full((rows, n, 10 * n), 7.0)
    batch.regressor(**good)
    data = arm.model.createData()
    for b in range(rows):
        want = pin.computeJointTorqueRegressor(
            arm.model, data, good["q"][b], good["v"][b], good["a"][b]
        )
        assert np.array_equal(good["out"][b], want)
    good["out"][...] = 7.0
    before = snapshot(good)
    for name in good:
        value = good[name]
        shape = shape_text(value.shape)
        with pytest.raises(
            TypeError, match=rf"^{name}: expected a numpy\.ndarray, got <class 'list'>$"
        ):
            batch.regressor(**dict(good, **{name: value.tolist()}))
        for dtype in (np.float32, np.int64, np.bool_):
            with pytest.raises(
                TypeError,
                match=rf"^{name}: expected a C-contiguous float64 array of shape {shape}, got dtype ",
            ):
                batch.regressor(**dict(good, **{name: value.astype(dtype)}))
        for view in (
            strided(value),
            np.swapaxes(np.ascontiguousarray(np.swapaxes(value, 0, 1)), 0, 1),
        ):
            with pytest.raises(ValueError, match=rf"^{name}: .* got a strided view$"):
                batch.regressor(**dict(good, **{name: view}))
        with pytest.raises(ValueError, match=rf"^{name}: .* got shape "):
            batch.regressor(
                **dict(good, **{name: np.zeros((*value.shape[:-1], value.shape[-1] + 1))})
            )
    for name in ("q", "v", "a"):
        with pytest.raises(
            ValueError, match=rf"^{name} and out share memory; pass separate arrays$"
        ):
            batch.regressor(**overlapping(good, name, "out"))
    with pytest.raises(ValueError, match=r"^out: .* got shape "):
        batch.regressor(**dict(good, out=np.zeros((rows, n, 10 * n - 1))))
    readonly = good["out"].copy()
    readonly.setflags(write=False)
    with pytest.raises(ValueError, match=r"^out: expected a writable array, got a read-only one$"):
        batch.regressor(**dict(good, out=readonly))
    assert unchanged(good, before)

    if "regressor_slot" in native.ENTRY_POINTS:
        row = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int64, _P, _P, _P, _P)(
            native.ENTRY_POINTS["regressor_slot"]
        )
        got = np.full_like(good["out"], np.nan)
        for b in range(rows):  # slot 0, the only one of a 1-thread batch
            row(batch.address, 0, *(pointer(good[k][b]) for k in ("q", "v", "a")), pointer(got[b]))
        batch.regressor(**good)
        assert np.array_equal(got, good["out"])

    rows = 1100
    values = model_arguments(arm, rows, seed=26)
    results = []
    for threads in (1, 2):
        out = np.full((rows, n, 10 * n), np.nan)
        native.ModelBatch(arm.model, rows, threads).regressor(
            values["q"], values["v"], values["a"], out
        )
        results.append(out)
    assert np.array_equal(results[0], results[1])
    assert np.isfinite(results[0]).all()


# ------------------------------------------------------------------------------- threads


def test_1100_rows_on_two_threads_equal_one_thread(native, paper: ArmModel) -> None:
    """B = 1100 rows: 2 threads take a chunk each (above the 128 rows per thread of a step,
    the 512 of an evaluation), with friction, effort limits, a dead row and a diverging one;
    the same bits as one thread, call after call."""
    rows, n = 1100, paper.n
    models = perturbed_models(paper, rows, seed=15)
    rng = np.random.default_rng(16)
    damping = np.tile(paper.damping, (rows, 1)) * rng.uniform(0.5, 1.5, (rows, 1))
    friction = rng.uniform(0.0, 0.3, (rows, n))
    friction[::3] = 0.0
    limits = np.where(rng.random((rows, n)) < 0.5, np.inf, rng.uniform(1.0, 4.0, (rows, n)))
    batches = [
        native.PlantBatch(models, damping, threads, 0, friction, limits, 5e-2)
        for threads in (1, 2)
    ]
    runs = [step_arguments(paper, rows, seed=17) for _ in batches]
    for arguments in runs:
        arguments["alive"][7] = False
        arguments["v"][11] = 1e6  # diverges
        arguments["max_speed"] = 50.0
    for call in range(4):
        integrator = INTEGRATOR["rk4" if call % 2 == 0 else "semi_implicit_euler"]
        disturbance = None if call == 2 else runs[0]["disturbance"]
        fast = [
            batch.step(**dict(arguments, integrator=integrator, disturbance=disturbance))
            for batch, arguments in zip(batches, runs, strict=True)
        ]
        assert fast[0] == fast[1] >= 1
        for name in STEP_OUTPUTS:
            assert np.array_equal(runs[0][name], runs[1][name], equal_nan=True), (call, name)
    assert np.array_equal(runs[0]["speed"][7], -1.0)  # the dead row: untouched
    outs = [np.full((rows, n), np.nan) for _ in batches]
    for batch, arguments, out in zip(batches, runs, outs, strict=True):
        batch.accelerations(
            arguments["q"], arguments["v"], arguments["tau"], arguments["alive"], out
        )
    assert np.array_equal(outs[0], outs[1], equal_nan=True)

    evaluations = [native.ModelBatch(paper.model, rows, threads) for threads in (1, 2)]
    arguments = model_arguments(paper, rows, seed=18)
    for method in ("gravity", "inverse_dynamics"):
        results = []
        for batch in evaluations:
            out = np.full((rows, n), np.nan)
            if method == "gravity":
                batch.gravity(arguments["q"], out)
            else:
                batch.inverse_dynamics(arguments["q"], arguments["v"], arguments["a"], out)
            results.append(out)
        assert np.array_equal(results[0], results[1])
        assert np.isfinite(results[0]).all()


@pytest.mark.parametrize("threads", [2, 3, 8])
def test_small_batches_on_many_threads(native, ur5: ArmModel, threads: int) -> None:
    """min_rows = 1: every row may be its own thread (more threads than rows, too)."""
    rows = 5
    one = native.PlantBatch(perturbed_models(ur5, rows, seed=19), np.tile(ur5.damping, (rows, 1)))
    many = native.PlantBatch(
        perturbed_models(ur5, rows, seed=19), np.tile(ur5.damping, (rows, 1)), threads, 1
    )
    a, b = step_arguments(ur5, rows, seed=20), step_arguments(ur5, rows, seed=20)
    for _ in range(3):
        assert one.step(**a) == many.step(**b)
    for name in STEP_OUTPUTS:
        assert np.array_equal(a[name], b[name])
    outs = [np.empty((rows, ur5.n)) for _ in range(2)]
    for batch, out in zip(
        (native.ModelBatch(ur5.model, rows), native.ModelBatch(ur5.model, rows, threads, 1)),
        outs,
        strict=True,
    ):
        batch.inverse_dynamics(a["q"], a["v"], a["tau"], out)
    assert np.array_equal(outs[0], outs[1])


# ------------------------------------------------------------- the C entry points (ctypes)


def test_entry_points_called_directly(native, arm: ArmModel) -> None:
    """Each C entry point, as the compiled loop calls it (row views' data pointers), equals
    the batched call on the same row, on either slot of a 2-thread object (each its own Data
    and scratch, shared by every row); a slot out of range makes the row's state (or the
    output) NaN, and nothing is read or written out of bounds."""
    rows, n = 3, arm.n
    entry = native.ENTRY_POINTS
    step_row = ctypes.CFUNCTYPE(
        ctypes.c_double,
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_int64,
        _P,
        _P,
        _P,
        _P,
        ctypes.c_double,
        ctypes.c_int64,
        ctypes.c_int64,
        ctypes.c_int64,
        _P,
    )(entry["plant_step_row"])
    gravity_slot = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int64, _P, _P)(
        entry["gravity_slot"]
    )
    inverse_slot = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int64, _P, _P, _P, _P)(
        entry["inverse_dynamics_slot"]
    )
    limits = np.full((rows, n), 2.0)
    last = arm.model.nframes - 1  # a spring on the last frame, on the sub-steps 1 and 2
    batch = native.PlantBatch(
        [arm.model] * rows,
        np.tile(arm.damping, (rows, 1)),
        threads=2,
        effort_limit=limits,
        spring_frames=np.full((rows, 1), last, dtype=np.int64),
        spring_anchor=np.full((rows, 1, 3), 0.2),
        spring_stiffness=np.full((rows, 1, 3), 50.0),
        spring_damping=np.full((rows, 1, 3), 1.0),
        spring_steps=np.array([[1, 3]], dtype=np.int64),
    )
    for use_disturbance, use_applied, rk4 in [
        (True, True, 1),
        (False, False, 0),
        (True, False, 0),
    ]:
        arguments = step_arguments(arm, rows, seed=21)
        direct = copied(arguments)
        if not use_disturbance:
            arguments["disturbance"] = direct["disturbance"] = None
        arguments["integrator"] = INTEGRATOR["rk4" if rk4 else "semi_implicit_euler"]
        batch.step(**arguments)
        for b in range(rows):
            speed = step_row(
                batch.address,
                b,
                b % 2,
                pointer(direct["q"][b]),
                pointer(direct["v"][b]),
                pointer(direct["tau"][b]),
                pointer(direct["disturbance"]),
                direct["h"],
                SUBSTEPS,
                0,
                rk4,
                pointer(direct["applied"][b]) if use_applied else None,
            )
            assert speed == arguments["speed"][b]
        for name in ("q", "v", "applied") if use_applied else ("q", "v"):
            assert np.array_equal(direct[name], arguments[name]), name
    assert batch.slots == 2  # a 2-thread object of 3 rows
    for slot in (-1, batch.slots):
        q, v, tau = (np.zeros(n) for _ in range(3))
        pointers = (pointer(x) for x in (q, v, tau))
        speed = step_row(batch.address, 0, slot, *pointers, None, 1e-3, 1, 0, 1, None)
        assert speed == np.inf
        assert np.isnan(q).all()
        assert np.isnan(v).all()

    model = native.ModelBatch(arm.model, rows, threads=2)
    values = model_arguments(arm, rows, seed=22)
    for method in ("gravity", "inverse_dynamics"):
        want, got = np.full((rows, n), np.nan), np.full((rows, n), np.nan)
        if method == "gravity":
            model.gravity(values["q"], want)
            for b in range(rows):
                gravity_slot(model.address, b % 2, pointer(values["q"][b]), pointer(got[b]))
        else:
            model.inverse_dynamics(values["q"], values["v"], values["a"], want)
            for b in range(rows):
                inverse_slot(
                    model.address,
                    b % 2,
                    pointer(values["q"][b]),
                    pointer(values["v"][b]),
                    pointer(values["a"][b]),
                    pointer(got[b]),
                )
        assert np.array_equal(got, want), method
    out = np.zeros(n)
    assert model.slots == 2
    for slot in (-1, model.slots):
        gravity_slot(model.address, slot, pointer(values["q"][0]), pointer(out))
        assert np.isnan(out).all()
        out[:] = 0.0


# ----------------------------------------------------------- the compiled loop (numba → C)

REFERENCE = StepReference.create([0.5, 0.3], [0.0, 0.4])


@pytest.fixture(scope="module")
def plants(paper: ArmModel) -> list[ArmModel]:
    original = read_parameters(PAPER_URDF)
    rng = np.random.default_rng(23)
    sampler = RandomPerturbation(0.3, include_lengths=True)
    return [paper.perturbed(sampler.sample(original, rng)) for _ in range(64)]


@pytest.mark.parametrize("kernels", ["generated", "numeric"])
@pytest.mark.parametrize("log", ["full", "metrics"])
@pytest.mark.parametrize("law", ["rbfnn", "pdg", "filtered"])
def test_compiled_loop_equals_python_loop(
    plants: list[ArmModel],
    paper: ArmModel,
    law: str,
    log: str,
    kernels: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The compiled loop calls pdrbf_plant_step_row (or, for the continuous-time law,
    pdrbf_plant_step_law_row, which calls the law's cfunc back at every stage) and
    pdrbf_gravity_slot through ENTRY_POINTS with PlantBatch.address and ModelBatch.address,
    on 2 threads; on the generated kernels (the default: the plant's ABA and the nominal
    model's G) and on numeric Pinocchio."""
    monkeypatch.setenv("PDRBF_KERNELS", kernels)

    def controller():
        if law == "rbfnn":
            return RBFNNController(paper, PAPER_KP, PAPER_KD)
        if law == "filtered":
            return FilteredRBFController(paper, [16.0, 20.0], [3.0, 1.0], gamma=20.0)
        return PDGravityController(paper, PAPER_KP, PAPER_KD)

    settings = SimulationSettings(0.5, 1e-3)
    compiled, python = (
        simulate(plants, controller(), REFERENCE, settings, log=log, threads=2, compiled=flag)
        for flag in (True, False)
    )
    assert compiled.native
    assert python.native
    assert compiled.threads == 2
    assert (compiled.kernels, python.kernels) == (kernels, kernels)
    np.testing.assert_array_equal(compiled.last, python.last)
    np.testing.assert_array_equal(compiled.adaptation_steps, python.adaptation_steps)
    assert compiled.reasons == python.reasons
    if log == "full":
        for name in ("q", "v", "tau"):
            np.testing.assert_array_equal(
                getattr(compiled, name), getattr(python, name), err_msg=name
            )
        assert compiled.signals.keys() == python.signals.keys()
        for name, values in python.signals.items():
            np.testing.assert_array_equal(compiled.signals[name], values, err_msg=name)
    else:
        assert compiled.q is None
    assert compiled.metrics() == python.metrics()


# ------------------------------------------------------------------- the generated kernels


@pytest.fixture(scope="module")
def generated_paper(paper: ArmModel):
    """The paper arm's generated kernels (``PDRBF_KERNEL_CACHE``: .ci/sanitize points it at
    the cache make builds)."""
    from pdrbf_pin import kernels

    with pytest.MonkeyPatch.context() as patch:
        patch.delenv("PDRBF_KERNELS", raising=False)  # the default: generated where it can
        found = kernels.load(paper.model)
    if found.path != "generated":
        pytest.fail(f"the generated kernels are needed here: {found.reason}")
    return found


def test_generated_kernel_arguments_are_checked(native, paper: ArmModel, generated_paper) -> None:
    from pdrbf_pin import kernels

    good = kernels.parameters(paper.model, np.zeros(2))
    damping = np.tile(paper.damping, (3, 1))
    for entry, rows, message in (
        ((1, 2, 3), good[None, :], r"expected the addresses of pdrbf_aba_one"),
        (generated_paper.aba_entry, np.tile(good, (2, 1)), r"shape \(3, 28\)"),
        (generated_paper.aba_entry, np.tile(good, (3, 1))[:, ::2], r"kernel_parameters"),
    ):
        with pytest.raises(ValueError, match=message):
            native.PlantBatch([paper.model] * 3, damping, 1, kernel=entry, kernel_parameters=rows)
    for entry, rows, message in (
        ((1, 2), good[None, :], r"expected the addresses of pdrbf_gravity_one"),
        (generated_paper.model_entry, good[None, :-2], r"shape \(1, 28\)"),
        (generated_paper.model_entry, np.tile(good, (2, 1)), r"shape \(1, 28\)"),
    ):
        with pytest.raises(ValueError, match=message):
            native.ModelBatch(paper.model, 3, 1, kernel=entry, kernel_parameters=rows)


def test_generated_rows_on_two_threads_equal_one_thread_and_the_library(
    native, paper: ArmModel, generated_paper
) -> None:
    """1100 rows of the generated G and RNEA (ModelBatch) and of the plant step's
    accelerations on the generated ABA (PlantBatch), split over 2 threads, against one
    thread and against the kernel library called directly."""
    from pdrbf_pin import kernels

    rows = 1100
    args = model_arguments(paper, rows, seed=31)
    p = kernels.parameters(paper.model, np.zeros(2))
    models = perturbed_models(paper, rows, seed=32)
    p_rows = np.array([kernels.parameters(m, np.zeros(2)) for m in models])
    damping = np.tile(paper.damping, (rows, 1))
    alive = np.ones(rows, dtype=bool)
    results = []
    for threads in (1, 2):
        model = native.ModelBatch(
            paper.model, rows, threads, 64, generated_paper.model_entry, p[None, :]
        )
        g, tau = np.full((rows, 2), np.nan), np.full((rows, 2), np.nan)
        model.gravity(args["q"], g)
        model.inverse_dynamics(args["q"], args["v"], args["a"], tau)
        step = native.PlantBatch(
            models,
            damping,
            threads,
            64,
            kernel=generated_paper.aba_entry,
            kernel_parameters=p_rows,
        )
        ddq = np.full((rows, 2), np.nan)
        step.accelerations(args["q"], args["v"], args["a"], alive, ddq)
        results.append((g, tau, ddq))
    for one, two in zip(*results, strict=True):
        np.testing.assert_array_equal(one, two)
    g, tau, ddq = results[0]
    np.testing.assert_array_equal(g, generated_paper.gravity(args["q"], p))
    np.testing.assert_array_equal(tau, generated_paper.rnea(args["q"], args["v"], args["a"], p))
    effort = args["a"] - damping * args["v"]  # the plant's τ_eff: no friction, no springs
    np.testing.assert_array_equal(ddq, generated_paper.aba(args["q"], args["v"], effort, p_rows))
