"""Speed of the engine on batches with per-run perturbed plants, against the naive loop.

In one process and one run of this script, per control step of a 1 kHz, RK4, PD+G+RBFNN run
on staggered steps: the naive reference loop (``naive.py``), one run of the engine, and
batches of 64 and 1024 runs, each run with its own plant (every inertial parameter, link
length and damping perturbed by up to ±20 %, made in memory), streaming their metrics as a
sweep does. Batched figures are µs per run-step (wall time / (runs × steps)), with the
compiled plant step on ``--threads`` threads and on one. Run-step cost does not depend on
the run length, so the naive and single-run loops time 20 s runs and the batches time
``--batch-seconds`` runs. Also for UR5 (6 DOF), under ``ur5_*`` keys. Last stdout line: a
JSON object.

    python benchmarks/batch.py [--batch-seconds 0.5] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from naive import naive_run

from pdrbf_pin.controllers import PAPER_KD, PAPER_KP, RBFNNController, default_joint_gains
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import native_status
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, simulate
from pdrbf_pin.urdf_tools import RandomPerturbation

URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"
PERIOD = 1e-3  # [s]
SINGLE_SECONDS = 20.0  # [s]


def timed(function: Callable[[], Any]) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def plants(arm: ArmModel, count: int, seed: int = 0) -> list[ArmModel]:
    """``count`` plants drawn by the URDF tool's sampler (±20 %, lengths included)."""
    original = arm.parameters()
    sampler = RandomPerturbation(0.2, include_lengths=True)
    rng = np.random.default_rng(seed)
    return [arm.perturbed(sampler.sample(original, rng)) for _ in range(count)]


def measure(
    arm: ArmModel, kp: Any, kd: Any, batch_seconds: float, threads: int
) -> dict[str, float]:
    n = arm.n
    amplitude, step_time = np.full(n, 0.3), np.linspace(0.0, 5.0, n)
    reference = StepReference.create(amplitude, step_time)

    def controller() -> RBFNNController:
        return RBFNNController(arm, kp, kd)

    steps = round(SINGLE_SECONDS / PERIOD)
    simulate(arm, controller(), reference, SimulationSettings(0.01))  # compile the kernels
    naive = timed(lambda: naive_run(arm, SINGLE_SECONDS, PERIOD, amplitude, step_time, kp, kd))
    single = timed(
        lambda: simulate(arm, controller(), reference, SimulationSettings(SINGLE_SECONDS))
    )
    figures = {
        "naive_us_per_step": naive / steps * 1e6,
        "single_us_per_step": single / steps * 1e6,
    }
    short = SimulationSettings(batch_seconds)
    for size in (64, 1024):
        batch = plants(arm, size)
        for count, suffix in ((threads, ""), (1, "_1thread")):

            def run(batch: list[ArmModel] = batch, count: int = count) -> None:
                simulate(batch, controller(), reference, short, log="metrics", threads=count)

            figures[f"batch{size}{suffix}_us_per_run_step"] = (
                timed(run) / (size * short.samples) * 1e6
            )
    for key in ("single_us_per_step", "batch64_us_per_run_step", "batch1024_us_per_run_step"):
        ratio = key.replace("_us_per_step", "_ratio").replace("_us_per_run_step", "_ratio")
        figures[ratio] = figures[key] / figures["naive_us_per_step"]
    return {key: round(value, 4) for key, value in figures.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-seconds", type=float, default=0.5)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    paper = ArmModel.from_urdf(URDF)
    ur5 = ArmModel.from_robot("ur5")
    ur5_kp, ur5_kd = default_joint_gains(ur5, np.zeros(ur5.n))
    results = {
        "arm2dof": measure(paper, PAPER_KP, PAPER_KD, args.batch_seconds, args.threads),
        "ur5": measure(ur5, ur5_kp, ur5_kd, args.batch_seconds, args.threads),
    }
    print(f"plant step: {native_status()}; batches on {args.threads} thread(s) and on 1")
    for name, figures in results.items():
        print(f"{name}:")
        for key, value in figures.items():
            print(f"  {key:36s} {value:10.4f}")
    summary = {
        **results["arm2dof"],
        **{f"ur5_{key}": value for key, value in results["ur5"].items()},
        "threads": args.threads,
        "plant_step": native_status(),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
