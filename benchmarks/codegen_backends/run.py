"""CasADi against CppADCodeGen as the code generator of pdrbf_pin.kernels, measured.

For each backend: the one-off build of its C++ tracer (Pinocchio's templates on the backend's
scalar), and for each arm (the paper's 2-DOF arm, UR5, Panda): the time to trace the arm's
canonical tree and emit C, the time to compile that C with the kernels' own gcc flags, the
sizes of the C source and of the shared object, the largest relative error against numeric
Pinocchio (``ArmModel.forward_dynamics``, ``inverse_dynamics``, ``gravity``) at 100 seeded
states, and µs per row of ABA, RNEA and G over B = 1024 rows (one call over the rows, one
parameter vector a row, one thread, best of 5, the backends interleaved). JSON lines on
stdout.

The CasADi side is pdrbf_pin's own: ``pdrbf_pin/kernels/tracer.cpp`` compiled by
``build._compile_tracer`` and the commands of ``build.build_kernel`` (tracer, then ``gcc``
with ``build.KERNEL_FLAGS`` on its C and ``build.WRAPPER``). The CppADCodeGen side is
``tracer_cppadcg.cpp`` beside this file, whose plain C functions :data:`CG_WRAPPER` wraps in
the same entry points (``pdrbf_aba_rows`` ...), compiled by the same command. CppAD and
CppADCodeGen headers: ``--cppad-prefix`` (default ``$CPPADCG_PREFIX``, else
``/tmp/cgpkgs/cmeel.prefix``: ``pip install --target /tmp/cgpkgs cmeel-cppad
cmeel-cppadcodegen``, README.md).

    PYTHONPATH=. python benchmarks/codegen_backends/run.py [--work DIR] [--arms arm2dof,ur5]

``--work DIR`` keeps everything there (default: a temporary folder, removed); tracers already
in DIR are reused and their build time reported as null.
"""

from __future__ import annotations

import argparse
import ctypes
import datetime
import importlib.metadata
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdrbf_pin import kernels
from pdrbf_pin.kernels import build
from pdrbf_pin.model import ArmModel

HERE = Path(__file__).resolve().parent
URDF = HERE.parent.parent / "urdf"
CPPADCG_TRACER = HERE / "tracer_cppadcg.cpp"
ARMS = ("arm2dof", "ur5", "panda")
STATES = 100
BATCH = 1024
CALLS = 20

#: build.WRAPPER's loops over rows, shared verbatim by the CppADCodeGen kernel.
_ROWS = build.WRAPPER[build.WRAPPER.index("/* The same over rows") :]

#: The entry points of build.WRAPPER around tracer_cppadcg's plain C functions.
CG_WRAPPER = (
    r"""
#include <stddef.h>
typedef long long int pdrbf_int;
void pdrbf_cg_aba(const double *q, const double *v, const double *u, const double *p,
                  double *y);
void pdrbf_cg_rnea(const double *q, const double *v, const double *u, const double *p,
                   double *y);
void pdrbf_cg_gravity(const double *q, const double *p, double *y);

const char *pdrbf_kernel_digest(void) { return PDRBF_KERNEL_DIGEST; }
int pdrbf_kernel_sizes(pdrbf_int *n, pdrbf_int *count) {
  *n = PDRBF_KERNEL_N; *count = PDRBF_KERNEL_COUNT; return 0;
}

int pdrbf_aba_one(const double *q, const double *v, const double *tau, const double *p,
                  double *out) { pdrbf_cg_aba(q, v, tau, p, out); return 0; }
int pdrbf_rnea_one(const double *q, const double *v, const double *a, const double *p,
                   double *out) { pdrbf_cg_rnea(q, v, a, p, out); return 0; }
int pdrbf_gravity_one(const double *q, const double *p, double *out) {
  pdrbf_cg_gravity(q, p, out); return 0; }

"""
    + _ROWS
)


@dataclass(frozen=True)
class Backend:
    """One code generator: its tracer (built by ``build_tracer``), extra tracer arguments
    and the wrapper compiled with its C."""

    name: str
    build_tracer: Callable[[Path], Path]
    tracer_args: tuple[str, ...]
    wrapper: str


def run(command: list[str], what: str, *, cwd: Path | None = None) -> str:
    done = subprocess.run(command, capture_output=True, text=True, cwd=cwd)
    if done.returncode != 0:
        raise SystemExit(f"{what} failed ({done.returncode}):\n{done.stderr[-4000:]}")
    return done.stdout.strip()


def casadi_tracer(folder: Path) -> Path:
    """pdrbf_pin's own tracer, compiled as ``build.tracer`` does."""
    toolchain = build.find_toolchain()
    build._compile_tracer(toolchain, folder, toolchain.pinocchio / "lib")
    return folder / "tracer"


def cppadcg_tracer(prefix: Path) -> Callable[[Path], Path]:
    def compile_it(folder: Path) -> Path:
        if not (prefix / "include/cppad/cg.hpp").is_file():
            raise SystemExit(f"no CppADCodeGen headers in {prefix / 'include'} (README.md)")
        toolchain = build.find_toolchain()
        pin_lib, cg_lib = toolchain.pinocchio / "lib", prefix / "lib"
        executable = folder / "tracer_cppadcg"
        run(
            [
                toolchain.cxx,
                "-std=c++17",
                "-O1",
                *build.TRACER_DEFINES,
                "-Wno-deprecated-declarations",
                f"-I{toolchain.pinocchio / 'include'}",
                f"-I{toolchain.pinocchio / 'include/eigen3'}",
                f"-I{prefix / 'include'}",
                str(CPPADCG_TRACER),
                "-o",
                str(executable),
                f"-L{pin_lib}",
                f"-L{cg_lib}",
                "-lpinocchio_default",
                "-lboost_serialization",
                "-lcppad_lib",  # CppAD's check_for_nan needs its temp_file
                f"-Wl,-rpath,{pin_lib}",
                f"-Wl,-rpath,{cg_lib}",
            ],
            "compiling the CppADCodeGen tracer",
        )
        return executable

    return compile_it


def tracer(backend: Backend, work: Path) -> tuple[Path, float | None]:
    """The backend's tracer in ``work`` (reused when there) and the seconds its build took."""
    folder = work / f"tracer-{backend.name.split('_')[0]}"
    found = [f for f in (folder / "tracer", folder / "tracer_cppadcg") if f.is_file()]
    if found:
        return found[0], None
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    executable = backend.build_tracer(folder)
    return executable, time.perf_counter() - start


# ----------------------------------------------------------------------------- one kernel


@dataclass
class Kernel:
    """One backend's kernel of one arm: the library behind pdrbf_pin's own row calls (both
    backends export the same ``pdrbf_*_rows`` entry points) and its JSON line."""

    backend: str
    functions: kernels.Kernels
    line: dict

    def call(self, name: str, arrays: list[np.ndarray], p: np.ndarray) -> np.ndarray:
        if name == "gravity":
            return self.functions.gravity(arrays[0], p)
        method = self.functions.aba if name == "aba" else self.functions.rnea
        return method(arrays[0], arrays[1], arrays[2], p)


def make_kernel(backend: Backend, executable: Path, arm: ArmModel, folder: Path) -> Kernel:
    """Trace ``arm``'s canonical tree, compile it as ``build.build_kernel`` does, load it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "tree.txt").write_text(build.canonical_tree(arm.model).saveToString())
    start = time.perf_counter()
    says = run(
        [str(executable), "tree.txt", "generated.c", *backend.tracer_args], "tracing", cwd=folder
    )
    traced = time.perf_counter()
    n, count = arm.n, (arm.model.njoints - 1) * kernels.PER_BODY + arm.n
    digest = f"{backend.name}-{folder.parent.name}"
    defines = (
        f'#define PDRBF_KERNEL_DIGEST "{digest}"\n'
        f"#define PDRBF_KERNEL_N {n}\n"
        f"#define PDRBF_KERNEL_COUNT {count}\n"
    )
    (folder / "wrapper.c").write_text(defines + backend.wrapper)
    cc = shutil.which("gcc") or "cc"
    command = [cc, "-x", "c", *build.KERNEL_FLAGS, "generated.c", "wrapper.c"]
    run([*command, "-o", "kernel.so", "-lm"], "compiling the kernel", cwd=folder)
    compiled = time.perf_counter()
    library = ctypes.CDLL(os.fspath(folder / "kernel.so"))
    line = {
        "what": "kernel",
        "arm": folder.parent.name,
        "n": n,
        "backend": backend.name,
        "trace_s": round(traced - start, 3),
        "compile_s": round(compiled - traced, 3),
        "generation_s": round(compiled - start, 3),
        "c_bytes": (folder / "generated.c").stat().st_size,
        "so_bytes": (folder / "kernel.so").stat().st_size,
        "tracer_says": says,
    }
    functions = kernels.Kernels("generated", "", n, count, "", arm.model.copy(), library)
    return Kernel(backend.name, functions, line)


# ----------------------------------------------------------------------------- measures


def arm_named(name: str) -> ArmModel:
    if name.startswith("arm2dof"):
        return ArmModel.from_urdf(URDF / f"{name}.urdf")
    return ArmModel.from_robot(name)


def relative(actual: np.ndarray, expected: np.ndarray) -> float:
    """Largest over rows of ‖actual - expected‖∞ / ‖expected‖∞ (benchmarks/kernels.py's)."""
    scale = np.maximum(np.abs(expected).max(axis=1), 1e-300)
    return float((np.abs(actual - expected).max(axis=1) / scale).max())


def agreement(arm: ArmModel, kernel: Kernel) -> dict[str, float]:
    """Against numeric Pinocchio at STATES seeded states (benchmarks/kernels.py's states)."""
    rng = np.random.default_rng(18)
    q = np.array([arm.sample_configuration(rng) for _ in range(STATES)])
    v, u = rng.uniform(-2.0, 2.0, q.shape), rng.uniform(-10.0, 10.0, q.shape)
    p = kernels.parameters(arm.model, arm.damping)
    rows = range(STATES)
    ddq = np.array([arm.forward_dynamics(q[i], v[i], u[i]) for i in rows])
    tau = np.array([arm.inverse_dynamics(q[i], v[i], u[i]) for i in rows])
    g = np.array([arm.gravity(q[i]) for i in rows])
    return {
        "ddq": relative(kernel.call("aba", [q, v, u], p), ddq),
        "tau": relative(kernel.call("rnea", [q, v, u], p), tau),
        "g": relative(kernel.call("gravity", [q], p), g),
    }


def speeds(arm: ArmModel, found: list[Kernel], repeat: int) -> dict[str, dict[str, float]]:
    """µs per row of each function of each kernel: BATCH rows, one parameter vector a row,
    best of ``repeat`` rounds of CALLS calls; the kernels take turns within a round."""
    rng = np.random.default_rng(1)
    q, v, u = (rng.uniform(-1.0, 1.0, (BATCH, arm.n)) for _ in range(3))
    p = np.tile(kernels.parameters(arm.model, arm.damping), (BATCH, 1))
    inputs = {"aba": [q, v, u], "rnea": [q, v, u], "gravity": [q]}
    best = {k.backend: dict.fromkeys(inputs, float("inf")) for k in found}
    for _ in range(repeat):
        for name, arrays in inputs.items():
            for kernel in found:
                kernel.call(name, arrays, p)  # warm
                start = time.perf_counter()
                for _ in range(CALLS):
                    kernel.call(name, arrays, p)
                seconds = time.perf_counter() - start
                best[kernel.backend][name] = min(best[kernel.backend][name], seconds)
    per_row = 1e6 / (CALLS * BATCH)
    return {b: {k: round(s * per_row, 4) for k, s in t.items()} for b, t in best.items()}


def environment(prefix: Path) -> dict:
    def version(package: str) -> str:
        try:
            return importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            return ""

    def quoted(path: Path, key: str) -> str:
        """The first quoted string on a line of ``path`` that names ``key`` ("" if none)."""
        lines = path.read_text().splitlines() if path.is_file() else []
        return next((t.split('"')[1] for t in lines if key in t and '"' in t), "")

    cppad = quoted(prefix / "include/cppad/configure.hpp", "CPPAD_PACKAGE_STRING")
    cppadcg = quoted(prefix / "include/cppad/cg/configure.hpp", "CPPAD_CG_VERSION")
    cpu = ""
    if Path("/proc/cpuinfo").is_file():
        for text in Path("/proc/cpuinfo").read_text().splitlines():
            if text.startswith("model name"):
                cpu = text.split(":", 1)[1].strip()
                break
    return {
        "what": "environment",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} {platform.machine()}, {cpu}, {os.cpu_count()} cores",
        "load_average": [round(x, 2) for x in os.getloadavg()],
        **build.versions(),
        "pin": version("pin"),
        "cppad": cppad,
        "cppadcodegen": cppadcg,
        "cppad_prefix": str(prefix),
        "kernel_flags": " ".join(build.KERNEL_FLAGS),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", default=",".join(ARMS), help="comma-separated")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--work", type=Path, default=None, help="keep the builds here")
    parser.add_argument(
        "--cppad-prefix",
        type=Path,
        default=Path(os.environ.get("CPPADCG_PREFIX", "/tmp/cgpkgs/cmeel.prefix")),
        help="the prefix with include/cppad/cg.hpp and lib/libcppad_lib.so",
    )
    args = parser.parse_args()
    print(json.dumps(environment(args.cppad_prefix)), flush=True)
    backends = [
        Backend("casadi", casadi_tracer, (), build.WRAPPER),
        Backend("cppadcg", cppadcg_tracer(args.cppad_prefix), (), CG_WRAPPER),
        Backend(
            "cppadcg_noopt", cppadcg_tracer(args.cppad_prefix), ("--no-optimize",), CG_WRAPPER
        ),
    ]
    scratch = None
    if args.work is None:
        scratch = tempfile.TemporaryDirectory(prefix="codegen-backends-")
        work = Path(scratch.name)
    else:
        work = args.work.resolve()
        work.mkdir(parents=True, exist_ok=True)
    try:
        executables = {}
        for backend in backends:  # one at a time: the compiles are serial
            executable, seconds = tracer(backend, work)
            executables[backend.name] = executable
            if backend.name != "cppadcg_noopt":  # the same tracer as cppadcg's
                built = None if seconds is None else round(seconds, 1)
                line = {"what": "tracer", "backend": backend.name, "build_s": built}
                print(json.dumps({**line, "reused": seconds is None}), flush=True)
        for name in args.arms.split(","):
            arm = arm_named(name)
            found = []
            for backend in backends:
                kernel = make_kernel(
                    backend, executables[backend.name], arm, work / name / backend.name
                )
                errors = agreement(arm, kernel)
                kernel.line["relative_error"] = errors
                kernel.line["max_relative_error"] = max(errors.values())
                found.append(kernel)
            timing = speeds(arm, found, args.repeat)
            for kernel in found:
                print(
                    json.dumps({**kernel.line, "us_per_row": timing[kernel.backend]}), flush=True
                )
            casadi = timing["casadi"]
            ratios = {
                f"{b}_over_casadi": {k: round(t[k] / casadi[k], 3) for k in t}
                for b, t in timing.items()
                if b != "casadi"
            }
            print(
                json.dumps({"what": "ratio", "arm": name, "batch": BATCH, "threads": 1, **ratios}),
                flush=True,
            )
    finally:
        if scratch is not None:
            scratch.cleanup()


if __name__ == "__main__":
    main()
