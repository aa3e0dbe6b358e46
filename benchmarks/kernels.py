"""Generated kernels (pdrbf_pin.kernels) for every arm: first-use generation time, agreement
with numeric Pinocchio, size on disk, and the speed of the generated ABA.

For the paper's arm, its Table 7 variant and every arm of ``pdrbf robots``: the kernel built
in a fresh cache (the tracer copied from the user's cache, built there first when missing:
minutes, once per Pinocchio and CasADi release), seconds to trace and compile it (an arm
whose tree an earlier one has finds its kernel cached), its size, and the largest relative
disagreement (‖·‖∞ per row over ‖numeric‖∞) in ddq, τ and G at 100 seeded states. Then, same
run, paper arm and UR5, B = 1024 rows, one thread: µs per row of the generated ABA (one call
over the rows, one parameter vector a row) over the compiled extension's numeric ABA
(``PlantBatch.accelerations`` with ``kernels="numeric"``: one ``pinocchio::aba`` a row). That
is the ABA alone; ``benchmarks/generated_plant.py`` measures the plant step and the engine.
JSON lines on stdout.

    python benchmarks/kernels.py [--arms arm2dof,ur5] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pdrbf_pin import kernels
from pdrbf_pin.kernels import build
from pdrbf_pin.model import ROBOTS, ArmModel
from pdrbf_pin.plant import PlantBatch

URDF = Path(__file__).resolve().parent.parent / "urdf"
STATES = 100
BATCH = 1024


def arm_named(name: str) -> ArmModel:
    if name in ("arm2dof", "arm2dof_table7"):
        return ArmModel.from_urdf(URDF / f"{name}.urdf")
    return ArmModel.from_robot(name)


def relative(actual: np.ndarray, expected: np.ndarray) -> float:
    scale = np.maximum(np.abs(expected).max(axis=1), 1e-300)
    return float((np.abs(actual - expected).max(axis=1) / scale).max())


def agreement(arm: ArmModel, found: kernels.Kernels) -> dict[str, float]:
    rng = np.random.default_rng(18)
    q = np.array([arm.sample_configuration(rng) for _ in range(STATES)])
    v, u = rng.uniform(-2.0, 2.0, q.shape), rng.uniform(-10.0, 10.0, q.shape)
    p = kernels.parameters(arm.model, arm.damping)
    rows = range(STATES)
    return {
        "ddq": relative(
            found.aba(q, v, u, p), np.array([arm.forward_dynamics(q[i], v[i], u[i]) for i in rows])
        ),
        "tau": relative(
            found.rnea(q, v, u, p),
            np.array([arm.inverse_dynamics(q[i], v[i], u[i]) for i in rows]),
        ),
        "g": relative(found.gravity(q, p), np.array([arm.gravity(q[i]) for i in rows])),
    }


def best_of(function: Callable[[], None], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def aba_ratio(arm: ArmModel, found: kernels.Kernels, repeat: int) -> dict[str, float]:
    """µs per row of the generated and the numeric ABA, B rows, one thread."""
    rng = np.random.default_rng(1)
    q, v, u = (rng.uniform(-1.0, 1.0, (BATCH, arm.n)) for _ in range(3))
    p = np.tile(kernels.parameters(arm.model, arm.damping), (BATCH, 1))
    plants = PlantBatch(
        [arm.model] * BATCH, np.tile(arm.damping, (BATCH, 1)), threads=1, kernels="numeric"
    )
    alive, out = np.ones(BATCH, dtype=bool), np.empty((BATCH, arm.n))
    calls = 20

    def generated() -> None:
        for _ in range(calls):
            found.aba(q, v, u, p)

    def numeric() -> None:
        for _ in range(calls):
            plants.accelerations(q, v, u, alive, out)

    generated_s, numeric_s = best_of(generated, repeat), best_of(numeric, repeat)
    per_row = 1e6 / (calls * BATCH)
    return {"generated_us": generated_s * per_row, "numeric_us": numeric_s * per_row}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", default="", help="comma-separated; default: all")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    names = args.arms.split(",") if args.arms else ["arm2dof", "arm2dof_table7", *ROBOTS]
    user_cache = build.cache_root()
    # The tracer once, in the user's cache (reused by every later process).
    kernels.load(arm_named("arm2dof").model)
    with tempfile.TemporaryDirectory() as scratch:
        for tracer in user_cache.glob("tracer-*"):
            shutil.copytree(tracer, Path(scratch) / tracer.name)
        os.environ["PDRBF_KERNEL_CACHE"] = scratch
        found_by_name: dict[str, kernels.Kernels] = {}
        for name in names:
            arm = arm_named(name)
            kernels._loaded.clear()  # time this process's first use of each tree
            # Arms of one tree (UR3, UR5 and UR10 differ in lengths and masses only) share a
            # kernel: the later ones find it in the cache.
            cached = build.kernel_path(build.tree_digest(arm.model)).is_file()
            start = time.perf_counter()
            found = kernels.load(arm.model)
            seconds = time.perf_counter() - start
            entry = build.kernel_path(found.digest).parent
            size = sum(f.stat().st_size for f in entry.iterdir()) if entry.is_dir() else 0
            so = entry / "kernel.so"
            line = {
                "arm": name,
                "n": arm.n,
                "path": found.path,
                "reason": found.reason,
                "cached": cached,
                "generation_s": round(seconds, 2),
                "entry_bytes": size,
                "kernel_so_bytes": so.stat().st_size if so.is_file() else 0,
                "relative_error": agreement(arm, found),
            }
            print(json.dumps(line), flush=True)
            found_by_name[name] = found
        for name, key in (
            ("arm2dof", "generated_aba_over_numeric"),
            ("ur5", "ur5_generated_aba_over_numeric"),
        ):
            if name not in found_by_name or found_by_name[name].path != "generated":
                continue
            figures = aba_ratio(arm_named(name), found_by_name[name], args.repeat)
            print(
                json.dumps(
                    {
                        "arm": name,
                        "batch": BATCH,
                        "threads": 1,
                        **{k: round(v, 4) for k, v in figures.items()},
                        key: round(figures["generated_us"] / figures["numeric_us"], 3),
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
