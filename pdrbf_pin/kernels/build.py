"""Building and caching the generated kernels: the tracer once per toolchain, a kernel once
per kinematic tree.

Two kinds of cache entry live under :func:`cache_root` (``PDRBF_KERNEL_CACHE``, else
platformdirs' user cache directory, which honours ``XDG_CACHE_HOME``):

- ``tracer-<key>/tracer``: ``tracer.cpp`` compiled against the ``pin`` wheel's Pinocchio
  (its cmeel prefix) and the ``casadi`` wheel's headers and ``libcasadi``; ``<key>`` digests
  the source, both versions and the compiler's. Built once (minutes: Pinocchio's templates
  on ``casadi::SX``).
- ``kernel-<digest>/kernel.so``: the C that the tracer emits for one tree, plus
  :data:`WRAPPER`, compiled with the system ``gcc`` (about a second for a 7-DOF arm). The
  digest covers the canonical tree (:func:`canonical_tree`) and the tracer's key.

Every entry is written in a scratch folder beside it and renamed into place, so a reader never
sees half an entry, and two processes (Dask workers) building the same entry both end with a
whole one. An entry is used only when it loads and names its own digest
(``pdrbf_kernel_digest``); anything else is removed and rebuilt.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

#: Progress lines for the caller to show (the library prints nothing).
Progress = Callable[[str], None]

TRACER_SOURCE = Path(__file__).with_name("tracer.cpp")

#: The compile definitions of Pinocchio's CMake target that the headers need (setup.py's
#: DEFINES, less the template instantiation: the tracer instantiates on casadi::SX itself).
TRACER_DEFINES = (
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
)

#: Per-row and batched entry points around CasADi's generated functions (``casadi_int`` is
#: ``long long``, as the tracer asks). ``p_stride`` is the distance between rows' parameter
#: vectors: ``count`` for one vector a row, 0 for one vector shared by all rows.
WRAPPER = r"""
#include <stddef.h>
typedef long long int pdrbf_int;
#define PDRBF_DECLARE(f) \
  int f(const double **arg, double **res, pdrbf_int *iw, double *w, int mem); \
  int f##_work(pdrbf_int *sz_arg, pdrbf_int *sz_res, pdrbf_int *sz_iw, pdrbf_int *sz_w);
PDRBF_DECLARE(pdrbf_aba)
PDRBF_DECLARE(pdrbf_rnea)
PDRBF_DECLARE(pdrbf_gravity)

const char *pdrbf_kernel_digest(void) { return PDRBF_KERNEL_DIGEST; }
int pdrbf_kernel_sizes(pdrbf_int *n, pdrbf_int *count) {
  *n = PDRBF_KERNEL_N; *count = PDRBF_KERNEL_COUNT; return 0;
}

/* One evaluation of f on the inputs ins[0..k) (k <= 4) into out: CasADi's work arrays on the
   stack (an SX function needs no memory object, hence mem = 0). */
#define PDRBF_ONE(f, k) \
  { pdrbf_int sz_arg, sz_res, sz_iw, sz_w; f##_work(&sz_arg, &sz_res, &sz_iw, &sz_w); \
    const double *arg[sz_arg > 4 ? sz_arg : 4]; double *res[sz_res > 1 ? sz_res : 1]; \
    pdrbf_int iw[sz_iw > 0 ? sz_iw : 1]; double w[sz_w > 0 ? sz_w : 1]; \
    for (int i = 0; i < k; ++i) arg[i] = ins[i]; \
    res[0] = out; return f(arg, res, iw, w, 0); }

/* ddq = ABA(q, v, tau - b v); tau = RNEA(q, v, a) + b v; g = G(q): (n,) each, p (count,). */
int pdrbf_aba_one(const double *q, const double *v, const double *tau, const double *p,
                  double *out) { const double *ins[4] = {q, v, tau, p}; PDRBF_ONE(pdrbf_aba, 4) }
int pdrbf_rnea_one(const double *q, const double *v, const double *a, const double *p,
                   double *out) { const double *ins[4] = {q, v, a, p}; PDRBF_ONE(pdrbf_rnea, 4) }
int pdrbf_gravity_one(const double *q, const double *p, double *out) {
  const double *ins[2] = {q, p}; PDRBF_ONE(pdrbf_gravity, 2) }

/* The same over rows (C order, (rows, n)); p advances by p_stride a row. */
int pdrbf_aba_rows(pdrbf_int rows, const double *q, const double *v, const double *tau,
                   const double *p, pdrbf_int p_stride, double *out) {
  const pdrbf_int n = PDRBF_KERNEL_N;
  for (pdrbf_int b = 0; b < rows; ++b)
    if (pdrbf_aba_one(q + b * n, v + b * n, tau + b * n, p + b * p_stride, out + b * n)) return 1;
  return 0;
}
int pdrbf_rnea_rows(pdrbf_int rows, const double *q, const double *v, const double *a,
                    const double *p, pdrbf_int p_stride, double *out) {
  const pdrbf_int n = PDRBF_KERNEL_N;
  for (pdrbf_int b = 0; b < rows; ++b)
    if (pdrbf_rnea_one(q + b * n, v + b * n, a + b * n, p + b * p_stride, out + b * n)) return 1;
  return 0;
}
int pdrbf_gravity_rows(pdrbf_int rows, const double *q, const double *p, pdrbf_int p_stride,
                       double *out) {
  const pdrbf_int n = PDRBF_KERNEL_N;
  for (pdrbf_int b = 0; b < rows; ++b)
    if (pdrbf_gravity_one(q + b * n, p + b * p_stride, out + b * n)) return 1;
  return 0;
}
"""

#: Flags of the kernel's C: element-wise arithmetic exactly as CasADi wrote it (no FMA
#: contraction, as the extension is built: setup.py; no -ffast-math), at -O3 and without
#: errno from the maths library (sin and cos of one angle become one sincos, sqrt an
#: instruction: the same IEEE results; about 15 % off UR5's ABA, benchmarks/kernels.py).
KERNEL_FLAGS = ("-O3", "-fno-math-errno", "-fPIC", "-shared", "-ffp-contract=off")


class BuildFailure(Exception):
    """A step of the build that did not work, with one line saying which and why (the
    kernels then fall back to the numeric path; never shown as a traceback)."""


# ----------------------------------------------------------------------------- the tree


def canonical_tree(model: pin.Model) -> pin.Model:
    """What the generated code bakes in, and nothing else: ``model``'s joints (types and
    axes), parents, placements' rotations, gravity and armature, with zero inertias and
    joint-origin translations (inputs of the kernels) and neutral names and limits.

    Its text serialisation is both the tracer's input and what :func:`tree_digest` hashes, so
    the digest can never describe another tree than the code.
    """
    tree = pin.Model()
    tree.gravity = pin.Motion(model.gravity.vector.copy())
    for joint in range(1, model.njoints):
        placement = pin.SE3(model.jointPlacements[joint].rotation.copy(), np.zeros(3))
        tree.addJoint(int(model.parents[joint]), model.joints[joint], placement, f"j{joint}")
    tree.armature = np.array(model.armature, dtype=float).copy()
    return tree


def versions() -> dict[str, str]:
    """The releases a cache entry depends on: Pinocchio, CasADi (``""`` when absent), gcc
    (a copy of what :func:`_found_versions` found once in this process: asking the compiler
    is a subprocess, too slow for every plant batch)."""
    return dict(_found_versions())


@functools.cache
def _found_versions() -> dict[str, str]:
    try:
        casadi = importlib.metadata.version("casadi")
    except importlib.metadata.PackageNotFoundError:
        casadi = ""
    return {"pinocchio": str(pin.__version__), "casadi": casadi, "gcc": _compiler_version()}


def _compiler_version() -> str:
    compiler = shutil.which("g++")
    if compiler is None:
        return ""
    try:
        out = subprocess.run(
            [compiler, "--version"], capture_output=True, text=True, check=True, timeout=30
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.splitlines()[0] if out.stdout else ""


def _digest(*parts: str | bytes) -> str:
    sha = hashlib.sha256()
    for part in parts:
        sha.update(part.encode() if isinstance(part, str) else part)
        sha.update(b"\0")
    return sha.hexdigest()[:24]


def tracer_key(found: dict[str, str]) -> str:
    """Digest of the tracer's source and the releases it is built from."""
    return _tracer_key(tuple(sorted(found.items())))


@functools.cache
def _tracer_key(found: tuple[tuple[str, str], ...]) -> str:
    # Once per process and set of releases: every plant batch asks, and the source is the
    # installed package's.
    return _digest(TRACER_SOURCE.read_bytes(), *(f"{k}={v}" for k, v in found))


def tree_digest(
    model: pin.Model, found: dict[str, str] | None = None, *, text: str | None = None
) -> str:
    """Digest of ``model``'s canonical tree, the tracer and :data:`WRAPPER`: the name of its
    kernel in the cache. ``text``: the tree's text (:func:`tree_text`) when already made."""
    found = versions() if found is None else found
    text = tree_text(model) if text is None else text
    return _digest(text, tracer_key(found), WRAPPER, " ".join(KERNEL_FLAGS))


def tree_text(model: pin.Model) -> str:
    """What one kernel bakes in, as text: two models with the same text share a kernel."""
    return str(canonical_tree(model).saveToString())


# ----------------------------------------------------------------------------- toolchain


@dataclass(frozen=True)
class Toolchain:
    """Where the tracer's headers and libraries are.

    Attributes:
        cxx: The C++ compiler (``g++``), which also compiles the kernels' C.
        pinocchio: The ``pin`` wheel's cmeel prefix (``include/``, ``lib/``; Eigen's headers
            in ``include/eigen3``).
        casadi: The ``casadi`` wheel's package folder (``include/``, ``libcasadi.so``).
    """

    cxx: str
    pinocchio: Path
    casadi: Path


def find_toolchain() -> Toolchain:
    """The compiler, Pinocchio's and CasADi's files; :class:`BuildFailure` names what is
    missing."""
    cxx = shutil.which("g++")
    if cxx is None:
        raise BuildFailure("no C++ compiler (g++) on PATH")
    origin = Path(pin.__file__).resolve()
    prefix = next((p for p in origin.parents if p.name == "cmeel.prefix"), None)
    if prefix is None or not (prefix / "include/pinocchio/autodiff/casadi.hpp").is_file():
        raise BuildFailure(f"no Pinocchio headers beside {origin} (the pin wheel's cmeel prefix)")
    if not (prefix / "include/eigen3/Eigen/Core").is_file():
        raise BuildFailure(f"no Eigen headers in {prefix / 'include/eigen3'} (cmeel-eigen)")
    spec = importlib.util.find_spec("casadi")
    if spec is None or spec.origin is None:
        raise BuildFailure("CasADi is not installed (pip install casadi)")
    casadi = Path(spec.origin).resolve().parent
    if (
        not (casadi / "include/casadi/casadi.hpp").is_file()
        or not (casadi / "libcasadi.so").exists()
    ):
        raise BuildFailure(f"the casadi package in {casadi} ships no C++ headers or libcasadi")
    return Toolchain(cxx, prefix, casadi)


# ----------------------------------------------------------------------------- the cache


def cache_root() -> Path:
    """``PDRBF_KERNEL_CACHE``, else ``<user cache dir>/pdrbf-pin/kernels``."""
    override = os.environ.get("PDRBF_KERNEL_CACHE")
    if override:
        return Path(override)
    import platformdirs

    return Path(platformdirs.user_cache_dir("pdrbf-pin")) / "kernels"


def _run(command: list[str], what: str, *, cwd: Path | None = None) -> None:
    try:
        subprocess.run(command, capture_output=True, text=True, check=True, cwd=cwd)
    except OSError as exc:
        raise BuildFailure(f"{what}: {exc}") from None
    except subprocess.CalledProcessError as exc:
        lines = [line for line in (exc.stderr or "").splitlines() if "error" in line.lower()]
        detail = lines[0].strip() if lines else f"exit status {exc.returncode}"
        raise BuildFailure(f"{what} failed: {detail}") from None


def _publish(scratch: Path, entry: Path) -> None:
    """Rename the finished ``scratch`` folder to ``entry``; a concurrent builder's whole entry,
    already there, is kept."""
    try:
        scratch.rename(entry)
    except OSError:
        if not entry.is_dir():
            raise
        shutil.rmtree(scratch, ignore_errors=True)


def failure_marker(found: dict[str, str]) -> Path:
    """The file that records why this toolchain's tracer could not be built: with the
    generated kernels on by default, every process would otherwise spend minutes failing
    again. ``pdrbf kernels`` removes it and tries again."""
    return cache_root() / f"tracer-{tracer_key(found)}.failed"


def tracer(toolchain: Toolchain, found: dict[str, str], progress: Progress | None) -> Path:
    """The tracer's executable, built into the cache when missing (a failure is recorded:
    :func:`failure_marker`)."""
    root = cache_root()
    entry = root / f"tracer-{tracer_key(found)}"
    executable = entry / "tracer"
    if executable.is_file() and os.access(executable, os.X_OK):
        return executable
    marker = failure_marker(found)
    if marker.is_file():
        raise BuildFailure(
            f"{marker.read_text().strip()} (an earlier try; `pdrbf kernels` tries again)"
        )
    shutil.rmtree(entry, ignore_errors=True)
    root.mkdir(parents=True, exist_ok=True)
    if progress is not None:
        progress(
            "building the kernel tracer (Pinocchio on casadi::SX; once per Pinocchio and "
            "CasADi release, a few minutes)"
        )
    scratch = Path(tempfile.mkdtemp(prefix="tracer-", dir=root))
    lib = toolchain.pinocchio / "lib"
    try:
        _compile_tracer(toolchain, scratch, lib)
    except BuildFailure as failure:
        shutil.rmtree(scratch, ignore_errors=True)
        marker.write_text(f"{failure}\n")
        raise
    _publish(scratch, entry)
    return executable


def _compile_tracer(toolchain: Toolchain, scratch: Path, lib: Path) -> None:
    _run(
        [
            toolchain.cxx,
            "-std=c++17",
            "-O1",
            *TRACER_DEFINES,
            "-Wno-deprecated-declarations",
            f"-I{toolchain.pinocchio / 'include'}",
            f"-I{toolchain.pinocchio / 'include/eigen3'}",
            f"-I{toolchain.casadi / 'include'}",
            str(TRACER_SOURCE),
            "-o",
            str(scratch / "tracer"),
            f"-L{lib}",
            f"-L{toolchain.casadi}",
            "-lpinocchio_default",
            "-lboost_serialization",
            "-lcasadi",
            f"-Wl,-rpath,{lib}",
            f"-Wl,-rpath,{toolchain.casadi}",
        ],
        "compiling the kernel tracer",
    )


def kernel_path(digest: str) -> Path:
    """Where the kernel of a tree with this digest lives in the cache."""
    return cache_root() / f"kernel-{digest}" / "kernel.so"


def build_kernel(
    model: pin.Model, digest: str, found: dict[str, str], progress: Progress | None
) -> Path:
    """Trace ``model``'s canonical tree, compile its C and publish it under ``digest``."""
    toolchain = find_toolchain()
    executable = tracer(toolchain, found, progress)
    root = cache_root()
    entry = kernel_path(digest).parent
    shutil.rmtree(entry, ignore_errors=True)
    if progress is not None:
        progress(f"generating the dynamics kernels for this arm's tree ({model.nv} joints)")
    scratch = Path(tempfile.mkdtemp(prefix="kernel-", dir=root))
    (scratch / "tree.txt").write_text(canonical_tree(model).saveToString())
    _run([str(executable), "tree.txt", "generated.c"], "tracing the tree", cwd=scratch)
    bodies = model.njoints - 1
    defines = (
        f'#define PDRBF_KERNEL_DIGEST "{digest}"\n'
        f"#define PDRBF_KERNEL_N {model.nv}\n"
        f"#define PDRBF_KERNEL_COUNT {bodies * 13 + model.nv}\n"
    )
    (scratch / "wrapper.c").write_text(defines + WRAPPER)
    cc = shutil.which("gcc") or toolchain.cxx
    _run(
        [cc, "-x", "c", *KERNEL_FLAGS, "generated.c", "wrapper.c", "-o", "kernel.so", "-lm"],
        "compiling the generated kernels",
        cwd=scratch,
    )
    _publish(scratch, entry)
    return kernel_path(digest)
