"""Speed of the batched engine with per-run perturbed plants, against the naive loop.

In one process and one run of this script, per control step of a 1 kHz, RK4, PD+G+RBFNN run
on the staggered steps: the naive reference loop (``naive.py``), the toolkit's single-run
engine, and the batched engine at batch sizes 64 and 1024, each run with its own plant
(every inertial parameter, link length and damping perturbed by up to ±20 %). Batched
figures are µs per run-step (wall time / (runs × steps)). Run-step cost does not depend on
the run length, so the naive and single-run loops time 20 s runs and the batches time
``--batch-seconds`` runs. Also for UR5 (6 DOF). Last stdout line: a JSON object.

Also measured, for the record: Pinocchio's ``abaInParallel`` with a ``ModelPool`` (see
``pool_us_per_column``): it evaluates every column with the model of the thread that takes
it, so per-run plants would need one thread per run; with 64 threads on this machine it
costs more per column than a plain loop of ``pin.aba`` calls, which the engine uses.

    python benchmarks/batch.py [--batch-seconds 0.5]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from naive import naive_run

from pdrbf_pin.batch import simulate_batch
from pdrbf_pin.controllers import PAPER_KD, PAPER_KP, RBFNNController, default_joint_gains
from pdrbf_pin.experiments import perturbed_arm
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, simulate
from pdrbf_pin.urdf_tools import Perturbation, RandomPerturbation, read_parameters

URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"
PERIOD = 1e-3  # [s]
SINGLE_SECONDS = 20.0  # [s]


def timed(function: Callable[[], Any]) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def plants(arm: ArmModel, count: int, seed: int = 0) -> list[ArmModel]:
    """``count`` plants drawn by the URDF tool's sampler (±20 %, lengths included)."""
    original = read_parameters(arm.source.urdf)
    sampler = RandomPerturbation(0.2, include_lengths=True)
    rng = np.random.default_rng(seed)
    distinct = [perturbed_arm(arm, Perturbation(sampler.sample(original, rng))) for _ in range(64)]
    return [distinct[i % len(distinct)] for i in range(count)]


def measure(arm: ArmModel, kp: Any, kd: Any, batch_seconds: float) -> dict[str, float]:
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
        start = time.perf_counter()
        simulate_batch(batch, controller(), reference, short)
        elapsed = time.perf_counter() - start
        figures[f"batch{size}_us_per_run_step"] = elapsed / (size * short.samples) * 1e6
    for key in ("single_us_per_step", "batch64_us_per_run_step", "batch1024_us_per_run_step"):
        figures[key.replace("_us_per_step", "_ratio").replace("_us_per_run_step", "_ratio")] = (
            figures[key] / figures["naive_us_per_step"]
        )
    return {key: round(value, 4) for key, value in figures.items()}


def pool_cost(arm: ArmModel, columns: int = 64, repeats: int = 50) -> float:
    """µs per column of ``abaInParallel`` with one thread per column (per-run models)."""
    pool = pin.ModelPool(arm.model, columns)
    rng = np.random.default_rng(0)
    q, v, tau = (rng.uniform(-1, 1, (arm.n, columns)) for _ in range(3))
    out = np.zeros((arm.n, columns))
    elapsed = timed(
        lambda: [pin.abaInParallel(columns, pool, q, v, tau, out) for _ in range(repeats)]
    )
    return round(elapsed / (repeats * columns) * 1e6, 3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-seconds", type=float, default=0.5)
    args = parser.parse_args()
    paper = ArmModel.from_urdf(URDF)
    ur5 = ArmModel.from_robot("ur5")
    ur5_kp, ur5_kd = default_joint_gains(ur5, np.zeros(ur5.n))
    results = {
        "arm2dof": measure(paper, PAPER_KP, PAPER_KD, args.batch_seconds),
        "ur5": measure(ur5, ur5_kp, ur5_kd, args.batch_seconds),
    }
    for name, figures in results.items():
        print(f"{name}:")
        for key, value in figures.items():
            print(f"  {key:30s} {value:10.4f}")
    summary = {**results["arm2dof"], "ur5": results["ur5"], "pool_us_per_column": pool_cost(paper)}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
