"""Batched plant dynamics for the simulation engine: Pinocchio's ABA, RNEA and generalized
gravity on B rows, in a compiled extension when one is installed, else in numpy.

:class:`PlantBatch` steps B plants (one ``pinocchio.Model`` each, same ``nv``) in lock-step;
:class:`ModelBatch` evaluates one model (e.g. a controller's nominal model) on B rows. The
compiled path keeps one ``pinocchio.Data`` per thread and distinct model, shared by the rows
that thread evaluates one after another, so that a batch of one arm does not grow with B
(``benchmarks/batch_memory.py``); the numpy fallback keeps one per row. Both run in
``pdrbf_pin._native`` (C++, built against the installed ``pin`` wheel, linked to
``libpinocchio_default``) when it loads, else in numpy with ``pin.aba`` per row. The two
give the same bits: the same Pinocchio algorithms (ABA in the LOCAL convention,
``pin.aba``'s default) and the same element-wise arithmetic, in the same order, as
:func:`rk4` and :func:`semi_implicit_euler` here. The compiled path splits rows across
``threads`` (contiguous chunks, GIL released); results do not depend on the count.

Plant step (per row, per sub-step s, torque held): u = τ + τ_dist[s] and
τ_eff(q', v') = u - b ⊙ v' + Σ J'ᵀF' (viscous damping b [N·m·s/rad]; the spring-dampers of
:class:`SpringRows` acting on sub-step s, at each stage's state); q̈ = ABA(q', v', τ_eff).

``PDRBF_NATIVE=0`` in the environment forces the numpy fallback. :func:`native_status` says
which path is in use, and why.

The ABA of the compiled path is, by default, the arm's generated kernel
(:mod:`pdrbf_pin.kernels`, built on first use), called at every stage with the same τ_eff (its
own damping input zero: the damping is in τ_eff already); Pinocchio's numeric one where the
kernel cannot be had or is not wanted (``kernels="numeric"`` or ``PDRBF_KERNELS=numeric``).
The two agree to round-off, not bit for bit. :attr:`PlantBatch.kernels` and
:attr:`PlantBatch.kernels_reason` say which, and why; :class:`ModelBatch` chooses its G and
RNEA by the same rule. The numpy fallback is always numeric.

Arguments of the per-step methods must be numpy arrays of exactly the documented shape,
dtype float64 (``alive``: bool) and C-contiguous; outputs must be writable and share no
memory with another argument. Anything else raises :class:`SimulationError` (nothing is
converted or copied silently). Models are copied at construction: later changes to the
``pinocchio.Model`` objects are not seen. Shapes: B rows, n = nv joints; SI units.
"""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import pinocchio as pin

from .errors import SimulationError
from .integrators import Slopes, State, rk4, semi_implicit_euler
from .integrators import integrator as integrator_named
from .kernels import Kernels, tree_text
from .kernels import load as load_kernels
from .kernels import mode as kernel_mode
from .kernels import parameters as parameters_of

__all__ = [
    "NATIVE",
    "ModelBatch",
    "PlantBatch",
    "SpringRows",
    "native_status",
    "plant_kernels",
    "rk4",
    "semi_implicit_euler",
]


# ------------------------------------------------------------------------- the extension


def installed_abi() -> dict[str, object]:
    """What the installed libraries give the layout of ``pinocchio.Model`` objects: Pinocchio's
    version, Eigen's vectorisation (as eigenpy reports it) and version (the ``cmeel-eigen``
    distribution, when installed), Boost's version (``cmeel-boost``) and collision support."""
    import importlib.metadata

    import eigenpy

    def distribution(name: str) -> str | None:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            return None

    boost = distribution("cmeel-boost")
    return {
        "Pinocchio": pin.__version__,
        "Eigen SIMD": str(eigenpy.SimdInstructionSetsInUse()),
        "Eigen": distribution("cmeel-eigen"),
        "Boost": None if boost is None else ".".join(boost.split(".")[:2]),
        "collision": bool(pin.WITH_COLLISION),
    }


def abi_mismatch(extension: object, installed: dict[str, object] | None = None) -> str | None:
    """``"<what> X, but Y is installed"`` for the first build-time record of ``extension``
    (``pdrbf_pin._native``) that the installed libraries contradict, or ``None``."""
    installed = installed_abi() if installed is None else installed
    boost = int(getattr(extension, "BOOST_VERSION", 0))
    built = {
        "Pinocchio": getattr(extension, "PINOCCHIO_VERSION", None),
        "Eigen SIMD": getattr(extension, "EIGEN_SIMD", None),
        "Eigen": getattr(extension, "EIGEN_VERSION", None),
        "Boost": f"{boost // 100000}.{boost // 100 % 1000}" if boost else None,
        "collision": getattr(extension, "WITH_COLLISION", None),
    }
    for key, value in built.items():
        have = installed.get(key)
        if value is not None and have is not None and value != have:
            return f"{key} {value}, but {have} is installed"
    return None


def _probe_native() -> str | None:
    """Why the compiled extension cannot be used, or ``None`` when it can."""
    if os.environ.get("PDRBF_NATIVE", "").strip() == "0":
        return "PDRBF_NATIVE=0 in the environment"
    if importlib.util.find_spec(f"{__package__}._native") is None:
        return "pdrbf_pin._native is not built (reinstall pdrbf-pin with a C++ compiler)"
    try:
        from . import _native
    except ImportError as exc:
        return f"pdrbf_pin._native cannot be loaded ({' '.join(str(exc).split())})"
    mismatch = abi_mismatch(_native)
    if mismatch is not None:
        return f"pdrbf_pin._native was built for {mismatch}: reinstall pdrbf-pin"
    try:  # the extension reads pinocchio.Model objects through Pinocchio's own converters
        _native.ModelBatch(pin.Model(), 1, 1)
    except (TypeError, ValueError) as exc:
        return f"pdrbf_pin._native cannot read pinocchio.Model objects ({exc})"
    return None


_NATIVE_REASON = _probe_native()

#: True when the compiled extension is loaded and in use by default.
NATIVE: bool = _NATIVE_REASON is None


def native_status() -> str:
    """One line: ``compiled extension (Pinocchio X.Y.Z)`` or ``numpy fallback: <reason>``."""
    if NATIVE:
        return f"compiled extension (Pinocchio {pin.__version__})"
    return f"numpy fallback: {_NATIVE_REASON}"


def _use_native(native: bool | None) -> bool:
    if native is None:
        return NATIVE
    if native and not NATIVE:
        raise SimulationError(
            f"the compiled extension is not available: {_NATIVE_REASON}", field="native"
        )
    return bool(native)


#: Default velocity scale v_s [rad/s] of the regularised Coulomb friction f·tanh(v / v_s).
DEFAULT_FRICTION_VELOCITY = 1e-2


#: The joint torque of a row at a stage: (u, q, v) ↦ τ_eff [N·m], each ``(n,)``.
JointTorque = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _plant_slopes(
    model: pin.Model, data: pin.Data, joint_torque: JointTorque, u: np.ndarray
) -> Slopes:
    """(q, v) ↦ (v, ABA(q, v, joint_torque(u, q, v)))."""

    def slopes(state: State) -> State:
        q, v = state
        return v, pin.aba(model, data, q, v, joint_torque(u, q, v))

    return slopes


@dataclass(frozen=True)
class SpringRows:
    """S Cartesian spring-dampers on plant frames, per row: on row b, spring s pulls the origin
    of frame ``frames[b, s]`` toward the world point ``anchor[b, s]`` with the force
    F = K ⊙ (p₀ - p(q)) - D ⊙ ṗ [N] (world axes; ṗ = J(q)·q̇, J the translation rows of the
    frame's Jacobian in LOCAL_WORLD_ALIGNED), felt by the joints as τ = Jᵀ·F, at every
    integrator stage (part of the plant's dynamics, not held). A caller that builds several
    rows per run repeats a run's rows (``np.repeat`` on axis 0).

    Attributes:
        frames: Frame ids in each row's model, int64 ``(B, S)``.
        anchor: p₀ [m], ``(B, S, 3)``.
        stiffness: K [N/m] per world axis (≥ 0), ``(B, S, 3)``.
        damping: D [N·s/m] per world axis (≥ 0), ``(B, S, 3)``.
        steps: Spring s acts on the plant sub-steps j (counted from the run's start, the
            ``first_step`` of :meth:`PlantBatch.step`) with ``steps[s, 0] <= j < steps[s, 1]``,
            int64 ``(S, 2)``.
    """

    frames: np.ndarray
    anchor: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    steps: np.ndarray

    def __post_init__(self) -> None:
        frames = np.asarray(self.frames)
        if frames.ndim != 2 or frames.dtype.kind not in "iu":
            raise SimulationError(
                f"expected frame ids of shape (B, S), got {frames.dtype.name} of shape "
                f"{_shape_text(frames.shape)}",
                field="springs.frames",
            )
        batch, count = frames.shape
        object.__setattr__(self, "frames", _frozen(frames, np.int64))
        for name, low in (("anchor", -math.inf), ("stiffness", 0.0), ("damping", 0.0)):
            values = _frozen(getattr(self, name), np.float64)
            if values.shape != (batch, count, 3):
                raise SimulationError(
                    f"expected shape {_shape_text((batch, count, 3))}, got "
                    f"{_shape_text(values.shape)}",
                    field=f"springs.{name}",
                )
            if not (np.isfinite(values).all() and np.all(values >= low)):
                expected = "finite values" if low == -math.inf else "finite values >= 0"
                raise SimulationError(f"expected {expected}", field=f"springs.{name}")
            object.__setattr__(self, name, values)
        steps = _frozen(self.steps, np.int64)
        if steps.shape != (count, 2):
            raise SimulationError(
                f"expected shape {_shape_text((count, 2))}, got {_shape_text(steps.shape)}",
                field="springs.steps",
            )
        object.__setattr__(self, "steps", steps)

    @property
    def count(self) -> int:
        """S, the springs per row."""
        return int(self.frames.shape[1])


def _frozen(values: object, dtype: type) -> np.ndarray:
    """A read-only C-contiguous copy of ``values`` as ``dtype``."""
    array: np.ndarray = np.array(values, dtype=dtype, order="C")
    array.setflags(write=False)
    return array


def _spring_torque(
    model: pin.Model, data: pin.Data, springs: SpringRows, row: int
) -> Callable[[np.ndarray, np.ndarray, np.ndarray, int], np.ndarray]:
    """(effort, q, v, step) ↦ effort + Σ Jᵀ·F over the springs of ``row`` acting on plant
    sub-step ``step``: the arithmetic of ``PlantBatch::add_springs`` in C++, in its order
    (element-wise, no matrix products: their summation order is BLAS's)."""
    n = model.nv

    def add(effort: np.ndarray, q: np.ndarray, v: np.ndarray, step: int) -> np.ndarray:
        for s in range(springs.count):
            if not springs.steps[s, 0] <= step < springs.steps[s, 1]:
                continue
            frame = int(springs.frames[row, s])
            jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
            position = data.oMf[frame].translation
            rate = jacobian[:3, 0] * v[0]
            for j in range(1, n):
                rate = rate + jacobian[:3, j] * v[j]
            force = springs.stiffness[row, s] * (springs.anchor[row, s] - position)
            force = force - springs.damping[row, s] * rate
            effort = effort + (
                jacobian[0] * force[0] + jacobian[1] * force[1] + jacobian[2] * force[2]
            )
        return effort

    return add


def _joint_rows(
    values: np.ndarray | None, shape: tuple[int, int], name: str, default: float
) -> np.ndarray:
    """Per-run, per-joint values ``shape`` (``default`` everywhere when None), read-only."""
    if values is None:
        rows = np.full(shape, default)
    else:
        try:
            rows = np.array(values, dtype=np.float64, order="C")
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"expected numbers ({exc})", field=name) from None
        if rows.shape != shape:
            raise SimulationError(
                f"expected shape {_shape_text(shape)}, got {_shape_text(rows.shape)}", field=name
            )
        if np.isnan(rows).any() or np.any(rows < 0.0):
            raise SimulationError("expected values >= 0", field=name)
    rows.setflags(write=False)
    return rows


def _row_speed(q: np.ndarray, v: np.ndarray) -> float:
    """max|v|, or +inf when q or v holds a NaN or an infinity."""
    if not (np.isfinite(q).all() and np.isfinite(v).all()):
        return math.inf
    return float(np.abs(v).max(initial=0.0))


# -------------------------------------------------------------------------- the arguments

_F64 = np.dtype(np.float64)
_BOOL = np.dtype(np.bool_)


def _shape_text(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(str(extent) for extent in shape) + (",)" if len(shape) == 1 else ")")


def _check(
    array: object,
    name: str,
    shape: tuple[int, ...],
    *,
    writable: bool = False,
    dtype: np.dtype = _F64,
) -> None:
    """Raise SimulationError unless ``array`` is a C-contiguous ``dtype`` array of ``shape``."""
    if (
        type(array) is np.ndarray
        and (array.dtype is dtype or array.dtype == dtype)
        and array.shape == shape
        and array.flags.c_contiguous
        and array.flags.aligned
        and (array.flags.writeable or not writable)
    ):
        return
    expected = f"a C-contiguous {dtype.name} array of shape {_shape_text(shape)}"
    if not isinstance(array, np.ndarray):
        got = type(array).__name__
    elif array.dtype != dtype or array.shape != shape:
        got = f"a {array.dtype.name} array of shape {_shape_text(array.shape)}"
    elif not array.flags.c_contiguous:
        got = "a non-contiguous (strided) view"
    elif not array.flags.aligned:
        got = "an unaligned one"
    else:
        expected, got = "a writable array", "a read-only one"
    raise SimulationError(f"expected {expected}, got {got}", field=name)


def _check_separate(outputs: Sequence[tuple[str, np.ndarray]], arrays: dict[str, object]) -> None:
    """Outputs must share no memory with any other argument (the compiled path checks too)."""
    for name, out in outputs:
        for other_name, other in arrays.items():
            if (
                other_name != name
                and isinstance(other, np.ndarray)
                and np.may_share_memory(out, other)
            ):
                raise SimulationError(
                    f"{name} and {other_name} share memory; pass separate arrays", field=name
                )


def _check_threads(threads: object) -> int:
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise SimulationError(f"expected a whole number >= 1, got {threads!r}", field="threads")
    return threads


def _check_step(h: object, substeps: object, integrator: object) -> None:
    if isinstance(h, bool) or not isinstance(h, int | float) or not (math.isfinite(h) and h > 0):
        raise SimulationError(f"expected a finite step > 0 [s], got {h!r}", field="h")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise SimulationError(f"expected a whole number >= 1, got {substeps!r}", field="substeps")
    integrator_named(integrator)


def _check_first_step(step: object) -> int:
    if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < 0:
        raise SimulationError(f"expected a whole number >= 0, got {step!r}", field="first_step")
    return int(step)


def _check_model(model: object, where: str, field: str) -> pin.Model:
    if not isinstance(model, pin.Model):
        raise SimulationError(
            f"{where} is a {type(model).__name__}, expected a pinocchio.Model", field=field
        )
    return model


# ------------------------------------------------------------------------------- classes


_Compiled = TypeVar("_Compiled")


def _compiled(compiled: _Compiled | None) -> _Compiled:
    """A batch's compiled object, or the error of asking the numpy fallback for one."""
    if compiled is None:
        raise SimulationError("the numpy fallback has no compiled object", field="native")
    return compiled


class PlantBatch:
    """B plants (one pin.Model each, same nv) stepped in lock-step.

    Args:
        models: One ``pinocchio.Model`` per row (copied), all with the same ``nv`` and with
            ``nq == nv``.
        damping: Viscous joint damping [N·m·s/rad], ``(B, n)`` (copied).
        threads: Worker threads of the compiled path (rows split in contiguous chunks);
            the numpy fallback runs on the calling thread.
        min_rows_per_thread: Least rows a thread takes (default: 128 for a plant step,
            512 for one evaluation; starting a thread costs more than a few rows of work).
            Results never depend on it or on ``threads``.
        native: ``None``: the compiled extension when :data:`NATIVE`; ``False``: force the
            numpy fallback; ``True``: require the extension (SimulationError if absent).
        springs: Spring-dampers on plant frames (:class:`SpringRows`, B rows), part of the
            dynamics at every stage; ``None``: none.
        kernels: The ABA of the compiled path: ``"generated"`` (the arm's generated kernel;
            SimulationError when it cannot be had), ``"numeric"`` (Pinocchio's), or ``None``:
            ``PDRBF_KERNELS``: generated where it can be had (:func:`plant_kernels`).

    Attributes:
        batch: B. n: joints (``nv``). native: whether the compiled path is used.
        threads: As given. springs: As given.
        kernels: ``"generated"`` or ``"numeric"``: the ABA in use. kernels_reason: Why the
            numeric one (``""`` on the generated one).
    """

    def __init__(
        self,
        models: Sequence[pin.Model],
        damping: np.ndarray,
        *,
        threads: int = 1,
        native: bool | None = None,
        min_rows_per_thread: int | None = None,
        friction: np.ndarray | None = None,
        effort_limit: np.ndarray | None = None,
        friction_velocity: float = DEFAULT_FRICTION_VELOCITY,
        springs: SpringRows | None = None,
        kernels: str | None = None,
    ):
        models = [_check_model(model, f"model {i}", "models") for i, model in enumerate(models)]
        if not models:
            raise SimulationError("expected at least one pinocchio.Model", field="models")
        n = int(models[0].nv)
        for i, model in enumerate(models):
            if model.nv != n:
                raise SimulationError(
                    f"every model must have the same nv: model 0 has {n}, model {i} has "
                    f"{model.nv}",
                    field="models",
                )
            if model.nq != model.nv:
                raise SimulationError(
                    f"model {i} has nq = {model.nq} != nv = {model.nv}; the plant integrates "
                    "q += h·v",
                    field="models",
                )
        try:
            damping_rows = np.array(damping, dtype=np.float64, order="C")
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"expected numbers ({exc})", field="damping") from None
        if damping_rows.shape != (len(models), n):
            raise SimulationError(
                f"expected finite values of shape {_shape_text((len(models), n))}, got shape "
                f"{_shape_text(damping_rows.shape)}",
                field="damping",
            )
        if not np.isfinite(damping_rows).all():
            raise SimulationError(
                "expected finite values, got a NaN or an infinity", field="damping"
            )
        self.batch: int = len(models)
        self.n: int = n
        self.threads: int = _check_threads(threads)
        self.native: bool = _use_native(native)
        self._shape, self._rows = (self.batch, n), (self.batch,)
        self._damping = damping_rows
        self._damping.setflags(write=False)
        self._friction = _joint_rows(friction, (self.batch, n), "friction", 0.0)
        self._limit = _joint_rows(effort_limit, (self.batch, n), "effort_limit", math.inf)
        if np.any(self._limit <= 0.0):
            raise SimulationError("expected limits > 0 (inf: none)", field="effort_limit")
        if not (math.isfinite(friction_velocity) and friction_velocity > 0.0):
            raise SimulationError(
                f"expected a finite value > 0, got {friction_velocity!r}",
                field="friction_velocity",
            )
        self.friction_velocity = float(friction_velocity)
        self.saturates = bool(np.isfinite(self._limit).any())
        if springs is not None and springs.count == 0:
            springs = None
        if springs is not None:
            if springs.frames.shape[0] != self.batch:
                raise SimulationError(
                    f"expected {self.batch} rows, got {springs.frames.shape[0]}",
                    field="springs.frames",
                )
            for b, model in enumerate(models):
                bad = springs.frames[b][
                    (springs.frames[b] < 0) | (springs.frames[b] >= model.nframes)
                ]
                if bad.size:
                    raise SimulationError(
                        f"frame id {int(bad[0])} of row {b} is not a frame of its model (it has "
                        f"{model.nframes})",
                        field="springs.frames",
                    )
        self.springs: SpringRows | None = springs
        self.kernels, self.kernels_reason = "numeric", "the numpy fallback calls Pinocchio"
        kernel: tuple[int, int] | None = None
        kernel_parameters: np.ndarray | None = None
        if self.native:
            from . import _native

            generated, self.kernels_reason = plant_kernels(models, kernels)
            if generated is not None:
                self.kernels = "generated"
                kernel = generated.aba_entry
                # The damping is in τ_eff, as for the numeric ABA: the kernel's own is zero.
                zero = np.zeros(n)
                kernel_parameters = per_object(models, lambda model: parameters_of(model, zero))
            try:
                self._compiled: _native.PlantBatch | None = _native.PlantBatch(
                    models,
                    damping_rows,
                    self.threads,
                    min_rows_per_thread or 0,
                    self._friction,
                    self._limit,
                    self.friction_velocity,
                    spring_frames=None if springs is None else springs.frames,
                    spring_anchor=None if springs is None else springs.anchor,
                    spring_stiffness=None if springs is None else springs.stiffness,
                    spring_damping=None if springs is None else springs.damping,
                    spring_steps=None if springs is None else springs.steps,
                    kernel=kernel,
                    kernel_parameters=kernel_parameters,
                )
            except (TypeError, ValueError) as exc:
                raise SimulationError(str(exc), field="models") from None
            self._models: list[pin.Model] = []
            self._datas: list[pin.Data] = []
        else:
            self._compiled = None
            self._models = [model.copy() for model in models]
            self._datas = [model.createData() for model in self._models]
        self._springs = (
            []
            if springs is None or self.native
            else [
                _spring_torque(model, data, springs, b)
                for b, (model, data) in enumerate(zip(self._models, self._datas, strict=True))
            ]
        )

    @property
    def damping(self) -> np.ndarray:
        """Viscous damping [N·m·s/rad], ``(B, n)`` (read-only)."""
        return self._damping

    @property
    def address(self) -> int:
        """The compiled object's address, for the compiled loop's calls into it (native only;
        valid while this object lives)."""
        return int(_compiled(self._compiled).address)

    @property
    def slots(self) -> int:
        """The compiled object's slots: the threads that may call into it at once, each
        with its own ``pinocchio.Data`` and scratch (native only)."""
        return int(_compiled(self._compiled).slots)

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        disturbance: np.ndarray | None,
        h: float,
        substeps: int,
        integrator: str,
        alive: np.ndarray,
        speed: np.ndarray,
        max_speed: float = math.inf,
        applied: np.ndarray | None = None,
        first_step: int = 0,
    ) -> int:
        """Advance the alive rows of q, v (B, n) in place by `substeps` plant steps of h [s],
        with the torque tau (B, n) [N·m] held (zero-order hold). disturbance: None or
        (substeps, n), shared by all rows: sub-step s uses u = tau + disturbance[s].
        integrator 'rk4' or 'semi_implicit_euler'. speed (B,) float64 out: for each alive row,
        max|v| after the last sub-step, or +inf when q or v holds a non-finite value. Rows with
        alive[b] False are untouched.

        The plant receives tau clipped to the effort limits (if any); ``applied`` (B, n), if
        given, receives that clipped torque for the alive rows. Joint torque in the dynamics:
        u - b ⊙ v - f ⊙ tanh(v / v_s) (viscous damping and regularised Coulomb friction).

        ``first_step``: the run's index of the first of these sub-steps (sub-step s is
        first_step + s), for the windows of the springs (:class:`SpringRows`).

        Returns the number of alive rows whose speed exceeds ``max_speed`` [rad/s] (a
        non-finite state counts, for any finite ``max_speed``)."""
        if self._compiled is not None:
            # The extension checks every argument itself (dtype, shape, contiguity, overlap);
            # only when it refuses one do the checks below run, to name it as the fallback does.
            try:
                return self._compiled.step(
                    q,
                    v,
                    tau,
                    disturbance,
                    h,
                    substeps,
                    integrator_named(integrator).code,
                    alive,
                    speed,
                    max_speed,
                    applied,
                    _check_first_step(first_step),
                )
            except (ValueError, TypeError, RuntimeError) as exc:  # RuntimeError: C++
                self._check_step_arguments(
                    q, v, tau, disturbance, h, substeps, integrator, alive, speed
                )
                raise SimulationError(str(exc)) from None
        self._check_step_arguments(q, v, tau, disturbance, h, substeps, integrator, alive, speed)
        arrays = {"q": q, "v": v, "tau": tau, "disturbance": disturbance, "alive": alive}
        _check_separate((("q", q), ("v", v), ("speed", speed)), {**arrays, "speed": speed})
        stepper = integrator_named(integrator).step
        h = float(h)
        first_step = _check_first_step(first_step)
        for b in np.flatnonzero(alive):
            model, data, tau_b = self._models[b], self._datas[b], tau[b]
            if self.saturates or applied is not None:
                tau_b = self._actuate_row(int(b), tau_b)
                if applied is not None:
                    applied[b] = tau_b
            state: State = (q[b], v[b])
            for s in range(substeps):
                u = tau_b if disturbance is None else tau_b + disturbance[s]
                joint_torque = self._joint_torque(b, first_step + s)
                state = stepper(_plant_slopes(model, data, joint_torque, u), state, h)
            q[b], v[b] = state
            speed[b] = _row_speed(q[b], v[b])
        return int(np.count_nonzero(alive & (speed > max_speed)))

    def _check_step_arguments(
        self,
        q: object,
        v: object,
        tau: object,
        disturbance: object,
        h: object,
        substeps: object,
        integrator: object,
        alive: object,
        speed: object,
    ) -> None:
        shape, rows = self._shape, self._rows
        _check_step(h, substeps, integrator)
        _check(q, "q", shape, writable=True)
        _check(v, "v", shape, writable=True)
        _check(tau, "tau", shape)
        if disturbance is not None:
            _check(disturbance, "disturbance", (substeps, self.n))  # type: ignore[arg-type]
        _check(alive, "alive", rows, dtype=_BOOL)
        _check(speed, "speed", rows, writable=True)

    def actuate(self, tau: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The actuators: ``out`` (B, n) = tau (B, n) [N·m] clipped to the effort limits (what
        :meth:`step` applies; ``out`` may be ``tau``). Returns ``out``."""
        shape = (self.batch, self.n)
        if self._compiled is not None:
            try:
                self._compiled.actuate(tau, out)
                return out
            except (ValueError, TypeError) as exc:
                _check(tau, "tau", shape)
                _check(out, "out", shape, writable=True)
                raise SimulationError(str(exc)) from None
        _check(tau, "tau", shape)
        _check(out, "out", shape, writable=True)
        for b in range(self.batch):
            out[b] = self._actuate_row(b, tau[b])
        return out

    def _actuate_row(self, b: int, tau: np.ndarray) -> np.ndarray:
        """Row b's actuators, as ``PlantBatch::actuate`` in C++ (the fallback's copy)."""
        return np.minimum(np.maximum(tau, -self._limit[b]), self._limit[b])

    def accelerations(
        self,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        alive: np.ndarray,
        out: np.ndarray,
        step: int = 0,
    ) -> None:
        """out[b] = ABA(model_b, q[b], v[b], τ_eff) for alive rows (B, n), τ_eff the joint
        torque of :meth:`step` with u = tau[b], the springs as on plant sub-step ``step``."""
        if self._compiled is not None:
            try:
                self._compiled.accelerations(q, v, tau, alive, out, _check_first_step(step))
                return
            except (ValueError, TypeError, RuntimeError) as exc:  # RuntimeError: C++
                shape = (self.batch, self.n)
                _check(q, "q", shape)
                _check(v, "v", shape)
                _check(tau, "tau", shape)
                _check(alive, "alive", (self.batch,), dtype=_BOOL)
                _check(out, "out", shape, writable=True)
                raise SimulationError(str(exc)) from None
        shape = (self.batch, self.n)
        _check(q, "q", shape)
        _check(v, "v", shape)
        _check(tau, "tau", shape)
        _check(alive, "alive", (self.batch,), dtype=_BOOL)
        _check(out, "out", shape, writable=True)
        _check_separate((("out", out),), {"q": q, "v": v, "tau": tau, "alive": alive})
        step = _check_first_step(step)
        for b in np.flatnonzero(alive):
            effort = self._joint_torque(b, step)(tau[b], q[b], v[b])
            out[b] = pin.aba(self._models[b], self._datas[b], q[b], v[b], effort)

    def _joint_torque(self, row: int | np.integer, step: int) -> JointTorque:
        """(u, q, v) ↦ u - b ⊙ v - f ⊙ tanh(v / v_s) + Σ Jᵀ·F of run ``row`` on plant
        sub-step ``step`` (the compiled path's order; the friction term only on joints with
        f ≠ 0, the springs only when there are some)."""
        damping, friction = self._damping[row], self._friction[row]
        rubbing = np.flatnonzero(friction)
        scale = self.friction_velocity
        springs = self._springs[row] if self._springs else None

        def joint_torque(u: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
            effort = u - damping * v
            if rubbing.size:
                effort[rubbing] -= friction[rubbing] * np.tanh(v[rubbing] / scale)
            if springs is not None:
                effort = springs(effort, q, v, step)
            return effort

        return joint_torque

    def __repr__(self) -> str:
        path = "native" if self.native else "numpy"
        return (
            f"PlantBatch(batch={self.batch}, n={self.n}, threads={self.threads}, {path}, "
            f"{self.kernels} ABA)"
        )


#: A batch's row item (a pinocchio.Model, an ArmModel).
T = TypeVar("T")


def per_object(items: Sequence[T], value: Callable[[T], np.ndarray]) -> np.ndarray:
    """``value(item)`` of every item, stacked ``(B, ...)`` float64: computed once per distinct
    object (the rows of a batch often share one model or one arm, and each value converts
    Pinocchio's vectors)."""
    rows: dict[int, np.ndarray] = {}
    for item in items:
        if id(item) not in rows:
            rows[id(item)] = np.asarray(value(item), dtype=np.float64)
    return np.array([rows[id(item)] for item in items], dtype=np.float64)


def plant_kernels(
    models: Sequence[pin.Model], asked: str | None = None
) -> tuple[Kernels | None, str]:
    """The generated kernel that serves every row of ``models`` and ``""``, or ``None`` and
    why the numeric path. ``asked``: ``"generated"`` (a failure is a SimulationError),
    ``"numeric"``, or ``None``: ``PDRBF_KERNELS`` (``auto``, the default: the generated
    kernel where it can be had, built on first use, else numeric with the reason;
    ``generated``: a failure is a SimulationError; ``numeric``)."""
    required = asked == "generated"
    if asked is None:
        wanted = kernel_mode()
        if wanted == "numeric":
            return None, "PDRBF_KERNELS=numeric"
        required = wanted == "generated"
    elif asked == "numeric":
        return None, "kernels='numeric' asked for"
    elif asked != "generated":
        raise SimulationError(
            f"expected 'generated', 'numeric' or None, got {asked!r}", field="kernels"
        )
    first = models[0]
    if any(model.nq != model.nv for model in models):
        if required:
            raise SimulationError(
                "generated kernels asked for but the model has nq != nv", field="kernels"
            )
        return None, "the model has nq != nv (the generated kernels need nq == nv)"
    text, seen = tree_text(first), {id(first)}
    for i, model in enumerate(models):
        if id(model) not in seen:
            seen.add(id(model))
            if tree_text(model) != text:
                raise SimulationError(
                    f"model {i}'s kinematic tree differs from model 0's: one generated kernel "
                    "cannot serve them",
                    field="kernels",
                )
    found = load_kernels(first, text=text)
    if found.path != "generated":
        if required:
            raise SimulationError(
                f"generated kernels asked for but unavailable: {found.reason}", field="kernels"
            )
        return None, found.reason
    return found, ""


def dynamics_path(model: pin.Model) -> str:
    """``"generated"`` or ``"numeric"``: the dynamics a simulation of ``model`` runs on in
    this process (the compiled extension and ``PDRBF_KERNELS`` decide; see
    :func:`plant_kernels`)."""
    if not NATIVE:
        return "numeric"
    return "numeric" if plant_kernels([model])[0] is None else "generated"


class ModelBatch:
    """One model (e.g. a controller's nominal model) evaluated on B rows (one Data per thread
    on the compiled path, per row on the numpy fallback's).

    Args:
        model: The ``pinocchio.Model`` (copied).
        batch: B, the number of rows of every call.
        threads, native: As for :class:`PlantBatch`.
        kernels: G and RNEA of the compiled path: as :class:`PlantBatch`'s ``kernels``
            (the joint-torque regressor is always Pinocchio's numeric one).

    Attributes:
        batch: B. n: ``nv``. nq: ``nq`` (q is ``(B, nq)``). native, threads: as given.
        kernels, kernels_reason: As :class:`PlantBatch`'s, for G and RNEA.
    """

    def __init__(
        self,
        model: pin.Model,
        batch: int,
        *,
        threads: int = 1,
        native: bool | None = None,
        min_rows_per_thread: int | None = None,
        kernels: str | None = None,
    ):
        model = _check_model(model, "the model", "model")
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise SimulationError(f"expected a whole number >= 1, got {batch!r}", field="batch")
        self.batch: int = batch
        self.n: int = int(model.nv)
        self.nq: int = int(model.nq)
        self.threads: int = _check_threads(threads)
        self.native: bool = _use_native(native)
        self.kernels, self.kernels_reason = "numeric", "the numpy fallback calls Pinocchio"
        if self.native:
            from . import _native

            generated, self.kernels_reason = plant_kernels([model], kernels)
            kernel: tuple[int, int, int] | None = None
            kernel_parameters: np.ndarray | None = None
            if generated is not None:
                self.kernels = "generated"
                kernel = generated.model_entry
                # This batch's RNEA has no damping: the kernel's is zero.
                kernel_parameters = parameters_of(model, np.zeros(self.n)).reshape(1, -1)
            try:
                self._compiled: _native.ModelBatch | None = _native.ModelBatch(
                    model,
                    batch,
                    self.threads,
                    min_rows_per_thread or 0,
                    kernel=kernel,
                    kernel_parameters=kernel_parameters,
                )
            except (TypeError, ValueError) as exc:
                raise SimulationError(str(exc), field="model") from None
            self._datas: list[pin.Data] = []
        else:
            self._compiled = None
            self._model = model.copy()
            self._datas = [self._model.createData() for _ in range(batch)]

    @property
    def address(self) -> int:
        """The compiled object's address (see :attr:`PlantBatch.address`)."""
        return int(_compiled(self._compiled).address)

    @property
    def slots(self) -> int:
        """The compiled object's slots (see :attr:`PlantBatch.slots`)."""
        return int(_compiled(self._compiled).slots)

    def gravity(self, q: np.ndarray, out: np.ndarray) -> None:
        """out[b] = G(q[b]) [N·m] (``computeGeneralizedGravity``), ``(B, n)``."""
        if self._compiled is not None:
            try:
                self._compiled.gravity(q, out)
                return
            except (ValueError, TypeError, RuntimeError) as exc:  # RuntimeError: C++
                _check(q, "q", (self.batch, self.nq))
                _check(out, "out", (self.batch, self.n), writable=True)
                raise SimulationError(str(exc)) from None
        _check(q, "q", (self.batch, self.nq))
        _check(out, "out", (self.batch, self.n), writable=True)
        _check_separate((("out", out),), {"q": q})
        for b, data in enumerate(self._datas):
            out[b] = pin.computeGeneralizedGravity(self._model, data, q[b])

    def inverse_dynamics(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, out: np.ndarray
    ) -> None:
        """out[b] = RNEA(q[b], v[b], a[b]) [N·m] (no damping), ``(B, n)``."""
        if self._compiled is not None:
            try:
                self._compiled.inverse_dynamics(q, v, a, out)
                return
            except (ValueError, TypeError, RuntimeError) as exc:  # RuntimeError: C++
                _check(q, "q", (self.batch, self.nq))
                _check(v, "v", (self.batch, self.n))
                _check(a, "a", (self.batch, self.n))
                _check(out, "out", (self.batch, self.n), writable=True)
                raise SimulationError(str(exc)) from None
        _check(q, "q", (self.batch, self.nq))
        _check(v, "v", (self.batch, self.n))
        _check(a, "a", (self.batch, self.n))
        _check(out, "out", (self.batch, self.n), writable=True)
        _check_separate((("out", out),), {"q": q, "v": v, "a": a})
        for b, data in enumerate(self._datas):
            out[b] = pin.rnea(self._model, data, q[b], v[b], a[b])

    def regressor(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, out: np.ndarray) -> None:
        """out[b] = Y(q[b], v[b], a[b]), Pinocchio's joint-torque regressor ``(B, n, 10·n)``:
        Y θ = RNEA(q, v, a) (no damping) with θ the bodies' dynamic parameters."""
        shape, wide = (self.batch, self.n), (self.batch, self.n, 10 * self.n)
        if self._compiled is not None:
            try:
                self._compiled.regressor(q, v, a, out)
                return
            except (ValueError, TypeError, RuntimeError) as exc:  # RuntimeError: C++
                _check(q, "q", (self.batch, self.nq))
                _check(v, "v", shape)
                _check(a, "a", shape)
                _check(out, "out", wide, writable=True)
                raise SimulationError(str(exc)) from None
        _check(q, "q", (self.batch, self.nq))
        _check(v, "v", shape)
        _check(a, "a", shape)
        _check(out, "out", wide, writable=True)
        _check_separate((("out", out),), {"q": q, "v": v, "a": a})
        for b, data in enumerate(self._datas):
            out[b] = pin.computeJointTorqueRegressor(self._model, data, q[b], v[b], a[b])

    def __repr__(self) -> str:
        path = "native" if self.native else "numpy"
        return (
            f"ModelBatch(batch={self.batch}, n={self.n}, threads={self.threads}, {path}, "
            f"{self.kernels} G and RNEA)"
        )
