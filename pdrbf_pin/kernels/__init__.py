"""Pinocchio's own ABA, RNEA and generalized gravity as straight-line C for one arm's tree.

Pinocchio's templated algorithms, instantiated on ``casadi::SX`` (its
``pinocchio/autodiff/casadi.hpp``), are traced once per kinematic tree and emitted as C by
``casadi::CodeGenerator``, which the system compiler turns into a shared object cached on disk
(:mod:`pdrbf_pin.kernels.build` says where and how). The physics stays Pinocchio's: nothing
here writes a dynamics formula. What perturbation changes is an input, so one kernel serves
every perturbed plant of an arm: the parameter vector ``p`` of :func:`parameters`, ``(13 nb +
n,)``: for each body its 10 dynamic parameters (``pin.Inertia.toDynamicParameters``: m [kg],
m c [kg·m], the inertia at the joint frame [kg·m²]) and its joint-origin translation [m], then
the viscous damping b [N·m·s/rad].

:func:`load` always gives a result: the generated kernels, or, without a compiler or CasADi,
after a failed build or under ``PDRBF_KERNELS=numeric``, the same three functions computed by
numeric Pinocchio, with :attr:`Kernels.reason` saying why (for the caller to say once; the
library prints nothing). ``PDRBF_KERNELS=generated`` makes a failure to build an error
instead.

Shapes: joint arrays ``(rows, n)``, C order; parameters ``(count,)`` (shared by all rows) or
``(rows, count)``.
"""

from __future__ import annotations

import ctypes
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pinocchio as pin

from ..errors import ConfigError, SimulationError
from .build import (
    BuildFailure,
    Progress,
    build_kernel,
    kernel_path,
    tree_digest,
    tree_text,
    versions,
)

FloatArray = np.ndarray

#: Parameters per body in :func:`parameters`: 10 dynamic parameters and a translation.
PER_BODY = 13
#: Values of ``PDRBF_KERNELS``.
MODES = ("auto", "generated", "numeric")

Path_ = Literal["generated", "numeric"]


def parameters(model: pin.Model, damping: FloatArray) -> FloatArray:
    """The kernels' parameter vector of ``model`` with viscous ``damping`` [N·m·s/rad],
    ``(13 nb + n,)``."""
    rows = [
        np.concatenate(
            [
                np.asarray(model.inertias[j].toDynamicParameters(), dtype=float),
                np.asarray(model.jointPlacements[j].translation, dtype=float),
            ]
        )
        for j in range(1, model.njoints)
    ]
    return np.concatenate([*rows, np.asarray(damping, dtype=float).reshape(-1)])


def mode() -> str:
    """``PDRBF_KERNELS`` (default ``auto``), checked."""
    value = os.environ.get("PDRBF_KERNELS", "auto").strip().lower() or "auto"
    if value not in MODES:
        raise ConfigError(
            f"expected one of {', '.join(MODES)}, got {value!r}", field="PDRBF_KERNELS"
        )
    return value


@dataclass(frozen=True)
class Kernels:
    """ddq, τ and G of one tree, over rows of states, each row with its parameter vector.

    Attributes:
        path: ``"generated"`` (the compiled kernel) or ``"numeric"`` (Pinocchio's numeric
            algorithms).
        reason: Why the numeric path is in use; ``""`` on the generated one.
        n: Joints.
        count: Length of the parameter vector.
        digest: The tree's digest (the cache entry's name).
    """

    path: Path_
    reason: str
    n: int
    count: int
    digest: str
    _tree: pin.Model = field(repr=False)
    _library: ctypes.CDLL | None = field(default=None, repr=False)

    # -- inputs -----------------------------------------------------------------------------

    def _rows(self, name: str, value: FloatArray) -> FloatArray:
        array = np.ascontiguousarray(value, dtype=float)
        if array.ndim == 1:
            array = array.reshape(1, -1)
        if array.ndim != 2 or array.shape[1] != self.n:
            raise SimulationError(
                f"expected shape (rows, {self.n}), got {np.shape(value)}", field=name
            )
        return array

    def _parameters(self, p: FloatArray, rows: int) -> tuple[FloatArray, int]:
        array = np.ascontiguousarray(p, dtype=float)
        if array.shape == (self.count,):
            return array, 0
        if array.shape == (rows, self.count):
            return array, self.count
        raise SimulationError(
            f"expected shape ({self.count},) or ({rows}, {self.count}), got {np.shape(p)}",
            field="p",
        )

    @property
    def aba_entry(self) -> tuple[int, int]:
        """The addresses of the library's ``pdrbf_aba_one`` and ``pdrbf_kernel_sizes``, for
        the extension's plant step (``pdrbf_pin._native.PlantBatch(kernel=...)``); valid while
        this process lives (a loaded kernel is never unloaded). Generated path only."""
        return self._addresses("pdrbf_aba_one", "pdrbf_kernel_sizes")  # type: ignore[return-value]

    @property
    def model_entry(self) -> tuple[int, int, int]:
        """The addresses of ``pdrbf_gravity_one``, ``pdrbf_rnea_one`` and
        ``pdrbf_kernel_sizes``, for the extension's model batch
        (``pdrbf_pin._native.ModelBatch(kernel=...)``); as :attr:`aba_entry`."""
        return self._addresses(  # type: ignore[return-value]
            "pdrbf_gravity_one", "pdrbf_rnea_one", "pdrbf_kernel_sizes"
        )

    def _addresses(self, *names: str) -> tuple[int, ...]:
        if self._library is None:
            raise SimulationError("the numeric path has no generated kernel", field="kernels")
        return tuple(
            int(ctypes.cast(getattr(self._library, name), ctypes.c_void_p).value or 0)
            for name in names
        )

    # -- the three functions ----------------------------------------------------------------

    def aba(self, q: FloatArray, v: FloatArray, tau: FloatArray, p: FloatArray) -> FloatArray:
        """q̈ [rad/s²] = ABA(q, q̇, τ - b∘q̇) (``ArmModel.forward_dynamics``), ``(rows, n)``."""
        return self._call("aba", [q, v, tau], p)

    def rnea(self, q: FloatArray, v: FloatArray, a: FloatArray, p: FloatArray) -> FloatArray:
        """τ [N·m] = RNEA(q, q̇, q̈) + b∘q̇ (``ArmModel.inverse_dynamics``), ``(rows, n)``."""
        return self._call("rnea", [q, v, a], p)

    def gravity(self, q: FloatArray, p: FloatArray) -> FloatArray:
        """G(q) [N·m] (``ArmModel.gravity``), ``(rows, n)``."""
        return self._call("gravity", [q], p)

    def _call(self, name: str, joint_inputs: list[FloatArray], p: FloatArray) -> FloatArray:
        labels = {"aba": ("q", "v", "tau"), "rnea": ("q", "v", "a"), "gravity": ("q",)}[name]
        arrays = [self._rows(label, x) for label, x in zip(labels, joint_inputs, strict=True)]
        rows = arrays[0].shape[0]
        if any(a.shape[0] != rows for a in arrays):
            raise SimulationError(
                f"expected {rows} rows in each of {', '.join(labels)}", field=labels[-1]
            )
        params, stride = self._parameters(p, rows)
        out = np.empty((rows, self.n))
        if self._library is not None:
            pointers = [a.ctypes.data_as(_DOUBLE_P) for a in arrays]
            status = getattr(self._library, f"pdrbf_{name}_rows")(
                ctypes.c_longlong(rows),
                *pointers,
                params.ctypes.data_as(_DOUBLE_P),
                ctypes.c_longlong(stride),
                out.ctypes.data_as(_DOUBLE_P),
            )
            if status != 0:
                raise SimulationError(f"the generated {name} kernel failed (status {status})")
            return out
        model = self._tree.copy()
        data = model.createData()
        for row in range(rows):
            vector = params if stride == 0 else params[row]
            if row == 0 or stride:
                _apply(model, vector)
            damping = vector[self.count - self.n :]
            out[row] = _numeric(name, model, data, [a[row] for a in arrays], damping)
        return out


_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def _apply(model: pin.Model, vector: FloatArray) -> None:
    """Write a parameter vector's inertias and joint-origin translations into ``model``."""
    for j in range(1, model.njoints):
        start = (j - 1) * PER_BODY
        model.inertias[j] = pin.Inertia.FromDynamicParameters(vector[start : start + 10])
        placement = model.jointPlacements[j]
        model.jointPlacements[j] = pin.SE3(placement.rotation, vector[start + 10 : start + 13])


def _numeric(
    name: str, model: pin.Model, data: pin.Data, inputs: list[FloatArray], damping: FloatArray
) -> FloatArray:
    """One row of ``name`` by numeric Pinocchio, as ``ArmModel`` computes it."""
    if name == "aba":
        q, v, tau = inputs
        return np.array(pin.aba(model, data, q, v, tau - damping * v))
    if name == "rnea":
        q, v, a = inputs
        return np.array(pin.rnea(model, data, q, v, a)) + damping * v
    return np.array(pin.computeGeneralizedGravity(model, data, inputs[0]))


_loaded: dict[str, Kernels] = {}
_lock = threading.Lock()


def _open(path: os.PathLike[str] | str, digest: str) -> ctypes.CDLL | None:
    """The kernel library at ``path`` if it loads and names ``digest``; else ``None``.

    The file's bytes are checked for the digest before it is loaded: a process keeps the
    mapping of a library it once loaded under a path, so a stale entry loaded there would
    hide the rebuilt one.
    """
    try:
        if digest.encode() not in Path(path).read_bytes():
            return None
        library = ctypes.CDLL(os.fspath(path))
        library.pdrbf_kernel_digest.restype = ctypes.c_char_p
        if library.pdrbf_kernel_digest() != digest.encode():
            return None
    except (OSError, AttributeError):
        return None
    return library


def load(
    model: pin.Model, *, progress: Progress | None = None, text: str | None = None
) -> Kernels:
    """The kernels of ``model``'s tree: from this process's table, from the cache, or built
    now (``progress`` receives a line before each slow step); the numeric path when that is
    asked for or cannot be had (see the module's docstring). ``text``: the tree's
    :func:`tree_text`, when the caller has made it already."""
    wanted = mode()
    tree = model.copy()
    n, count = int(model.nv), (model.njoints - 1) * PER_BODY + int(model.nv)
    if wanted == "numeric":
        return Kernels("numeric", "PDRBF_KERNELS=numeric", n, count, "", tree)
    found = versions()
    digest = tree_digest(model, found, text=text)
    with _lock:
        if digest in _loaded:
            return _loaded[digest]
        reason = ""
        library = _open(kernel_path(digest), digest)
        if library is None:
            try:
                library = _open(build_kernel(model, digest, found, progress), digest)
                if library is None:
                    reason = "the freshly built kernel does not load"
            except BuildFailure as failure:
                reason = str(failure)
            except OSError as exc:
                reason = f"the kernel cache is not writable ({exc})"
        if library is None:
            if wanted == "generated":
                raise SimulationError(
                    f"generated kernels asked for but unavailable: {reason}",
                    field="PDRBF_KERNELS",
                )
            kernels = Kernels("numeric", reason, n, count, digest, tree)
        else:
            kernels = Kernels("generated", "", n, count, digest, tree, library)
        _loaded[digest] = kernels
        return kernels


__all__ = ["MODES", "PER_BODY", "Kernels", "load", "mode", "parameters", "tree_text"]
