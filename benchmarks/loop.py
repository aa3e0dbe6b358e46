"""Speed of the compiled closed loop against its floor, the plant step alone.

For the paper's arm (2 DOF) and UR5 (6 DOF), PD+G+RBFNN, RK4 at 1 kHz (one plant step per
control sample), staggered steps:

* **floor**: µs per run-step of the compiled plant step alone (``PlantBatch.step`` with all
  the horizon's sub-steps in one call, torque held: 4 ABA calls and the RK4 arithmetic per
  run-step, no law, no Python per step), on 1 thread, for B = 1, 64 and 1024; also, as
  ``benchmarks/native_step.py`` measures it (one ``PlantBatch.step`` call from Python per
  step: the per-call floor, Python's call included), ``native_step_us``;
* **Ĝ**: µs per row of the nominal gravity (``gravity_us``), a Pinocchio call of PD+G's law;
* **loop**: µs per run-step of ``simulate`` (the whole loop compiled: law, adaptation, Ĝ,
  plant, monitor, streamed metrics), for a single run (``log="full"``) and for B = 64 and
  B = 1024 (``log="metrics"``, as sweeps run) on 1 thread, and B = 1024 on 2 threads.

Each figure is measured on each dynamics path (``--kernels``: numeric Pinocchio, the floor
the figures were first defined against, and the generated kernels, the default), the floor
and the loop on the same path; one JSON line per path and arm, ``"dynamics"`` naming the
path: ``single_over_floor``, ``batch64_1thread_over_floor``,
``batch1024_1thread_over_floor`` (loop / floor at the same B), the same three over
``native_step.py``'s figure (``..._over_native_step``), ``batch1024_2thread_speedup``
(1-thread time / 2-thread time), ``floor1024_2thread_speedup``, the same for the plant step
alone (what two threads of this machine give to work that shares nothing: the ceiling of
the loop's), and ``batch64_setup_ms``, the fixed cost of one ``simulate``
call of 64 runs (a horizon of one sample: building the plants' and the nominal model's rows,
the metrics); UR5's keys prefixed ``ur5_``. Each ratio's two sides are measured alternately,
``--repeat`` times each, and the best of each side is kept, so that a slow spell of a shared
machine weighs on both sides alike.

    python benchmarks/loop.py [--repeat 5] [--seconds 20] [--batch-seconds 0.5]
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from native_step import best_of, step_us

from pdrbf_pin.controllers import PAPER_KD, PAPER_KP, RBFNNController, default_joint_gains
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import ModelBatch, PlantBatch, native_status
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, simulate

URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"
PERIOD = 1e-3  # [s]


def paired(
    first: Callable[[], float], second: Callable[[], float], repeat: int
) -> tuple[float, float]:
    """The best of ``repeat`` runs of each of two measurements, taken alternately."""
    firsts, seconds = [], []
    for _ in range(repeat):
        firsts.append(first())
        seconds.append(second())
    return min(firsts), min(seconds)


def floor_us(arm: ArmModel, batch: int, steps: int, repeat: int, threads: int = 1) -> float:
    """µs per run-step of the plant step alone: ``steps`` RK4 sub-steps in one call."""
    plants = PlantBatch([arm.model] * batch, np.tile(arm.damping, (batch, 1)), threads=threads)
    rng = np.random.default_rng(0)
    q0, tau = rng.uniform(-0.5, 0.5, (batch, arm.n)), rng.uniform(-1.0, 1.0, (batch, arm.n))
    alive, speed = np.ones(batch, dtype=bool), np.empty(batch)

    def run() -> None:
        q, v = q0.copy(), np.zeros_like(q0)
        plants.step(q, v, tau, None, PERIOD, steps, "rk4", alive, speed)

    run()
    return best_of(run, repeat) / (batch * steps) * 1e6


def loop_us(
    arm: ArmModel,
    gains: tuple[np.ndarray, np.ndarray],
    batch: int,
    seconds: float,
    threads: int,
    repeat: int,
) -> float:
    """µs per run-step of ``simulate`` on ``batch`` copies of the arm."""
    reference = StepReference.create(np.full(arm.n, 0.3), np.linspace(0.0, seconds / 2, arm.n))
    settings = SimulationSettings(seconds, PERIOD)
    log = "full" if batch == 1 else "metrics"

    def run() -> None:
        controller = RBFNNController(arm, *gains)
        result = simulate([arm] * batch, controller, reference, settings, log=log, threads=threads)
        assert not result.diverged.any(), "a benchmark run diverged"

    run()  # compile (numba caches on disk)
    return best_of(run, repeat) / (batch * settings.samples) * 1e6


def gravity_us(arm: ArmModel, repeat: int, batch: int = 1024, calls: int = 50) -> float:
    """µs per row of Ĝ(q) (``ModelBatch.gravity``, one call for ``batch`` rows): the part of
    PD+G's work that is a Pinocchio call."""
    model = ModelBatch(arm.model, batch)
    q = np.random.default_rng(2).uniform(-1.0, 1.0, (batch, arm.n))
    out = np.empty((batch, arm.n))

    def run() -> None:
        for _ in range(calls):
            model.gravity(q, out)

    run()
    return best_of(run, repeat) / (calls * batch) * 1e6


def measure(
    arm: ArmModel, gains: tuple[np.ndarray, np.ndarray], args: argparse.Namespace
) -> dict[str, float]:
    steps = round(args.seconds / PERIOD)
    batch_steps = round(args.batch_seconds / PERIOD)
    floor: dict[int, float] = {}
    loop: dict[int, float] = {}
    for batch in (1, 64, 1024):
        seconds = args.seconds if batch == 1 else args.batch_seconds
        sub_steps = steps if batch == 1 else batch_steps

        def plant_alone(b: int = batch, m: int = sub_steps) -> float:
            return floor_us(arm, b, m, 1)

        def whole_loop(b: int = batch, s: float = seconds) -> float:
            return loop_us(arm, gains, b, s, 1, 1)

        floor[batch], loop[batch] = paired(plant_alone, whole_loop, args.repeat)
    per_call = {batch: step_us(arm, batch, True, 1, 20000, args.repeat) for batch in (1, 64, 1024)}
    single, b64, b1024 = loop[1], loop[64], loop[1024]
    b1024_1, b1024_2 = paired(
        lambda: loop_us(arm, gains, 1024, args.batch_seconds, 1, 1),
        lambda: loop_us(arm, gains, 1024, args.batch_seconds, 2, 1),
        args.repeat,
    )
    floor1024_1, floor1024_2 = paired(
        lambda: floor_us(arm, 1024, batch_steps, 1),
        lambda: floor_us(arm, 1024, batch_steps, 1, threads=2),
        args.repeat,
    )
    setup = loop_us(arm, gains, 64, PERIOD, 1, args.repeat) * 64 * 1e-3  # µs/run-step → ms
    figures = {
        "floor_us_per_run_step": floor[1],
        "single_us_per_step": single,
        "batch1024_1thread_us_per_run_step": b1024,
        "batch1024_2thread_us_per_run_step": b1024_2,
        "single_over_floor": single / floor[1],
        "batch64_1thread_over_floor": b64 / floor[64],
        "batch1024_1thread_over_floor": b1024 / floor[1024],
        "native_step_us": per_call[1],
        "gravity_us": gravity_us(arm, args.repeat),
        "single_over_native_step": single / per_call[1],
        "batch64_1thread_over_native_step": b64 / per_call[64],
        "batch1024_1thread_over_native_step": b1024 / per_call[1024],
        "batch1024_2thread_speedup": b1024_1 / b1024_2,
        "floor1024_2thread_speedup": floor1024_1 / floor1024_2,
        "batch64_setup_ms": setup,
    }
    return {key: round(value, 4) for key, value in figures.items()}


def add_kernels_option(parser: argparse.ArgumentParser) -> None:
    """``--kernels``: the dynamics paths measured (see :func:`arms_on_each_path`)."""
    parser.add_argument(
        "--kernels",
        default="numeric,generated",
        help="the dynamics paths measured, each with its own floor (PDRBF_KERNELS values)",
    )


def arms_on_each_path(
    kernels: str,
) -> Iterator[tuple[str, str, ArmModel, tuple[np.ndarray, np.ndarray]]]:
    """(path, key prefix, arm, (K_p, K_d)) for the paper arm and UR5 on each dynamics path of
    ``kernels`` (comma-separated ``PDRBF_KERNELS`` values), the variable set meanwhile."""
    paper = ArmModel.from_urdf(URDF)
    ur5 = ArmModel.from_robot("ur5")
    ur5_gains = default_joint_gains(ur5, np.zeros(ur5.n))
    for path in kernels.split(","):
        os.environ["PDRBF_KERNELS"] = path
        yield path, "", paper, (np.array(PAPER_KP), np.array(PAPER_KD))
        yield path, "ur5_", ur5, ur5_gains


def json_line(path: str, prefix: str, figures: dict[str, float]) -> str:
    """One output line: the dynamics path, then the figures' keys with the arm's prefix."""
    return json.dumps({"dynamics": path, **{f"{prefix}{k}": v for k, v in figures.items()}})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=20.0, help="single run [s]")
    parser.add_argument("--batch-seconds", type=float, default=0.5, help="batched runs [s]")
    add_kernels_option(parser)
    args = parser.parse_args()
    print(f"plant step: {native_status()}")
    for path, prefix, arm, gains in arms_on_each_path(args.kernels):
        print(json_line(path, prefix, measure(arm, gains, args)))


if __name__ == "__main__":
    main()
