"""Where a compiled loop's run-step goes beyond the plant step: the law's share, law by law.

For the paper's arm and UR5 (RK4 at 1 kHz, staggered steps, ``log="metrics"``), B runs on
one thread, the loop of three controllers that add one part each to the one before:

* **PD**: the engine alone (the sample's bookkeeping, the actuators, the plant call, the
  streamed metrics) and a law of a few multiply-adds;
* **PD+G**: plus the nominal model's Ĝ(q), a Pinocchio call per sample;
* **PD+G+RBFNN**: plus the network (M Gaussians per joint) and its adaptation,

each against the plant step alone (``loop.py``'s floor: the horizon's sub-steps in one call,
torque held). The floor and the three loops are measured in turn, ``--repeat`` rounds, and
the best of each is kept; the simulation's fixed cost is left out (the controller is built
and ``simulate`` called, but the horizon is long: ``--seconds``). One JSON line per
dynamics path and arm: ``pd_over_floor``, ``pdg_over_floor``, ``rbfnn_over_floor`` and the
µs per run-step of each; UR5's keys prefixed ``ur5_``.

    python benchmarks/loop_parts.py [--repeat 7] [--batch 64] [--seconds 2]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial

import numpy as np
from loop import PERIOD, add_kernels_option, arms_on_each_path, floor_us, json_line

from pdrbf_pin.controllers import Controller, PDController, PDGravityController, RBFNNController
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, simulate

#: The controllers measured, each one part more than the one before.
LAWS: dict[str, Callable[[ArmModel, np.ndarray, np.ndarray], Controller]] = {
    "pd": lambda arm, kp, kd: PDController(arm.n, kp, kd),
    "pdg": PDGravityController,
    "rbfnn": RBFNNController,
}


def law_seconds(
    arm: ArmModel, law: Callable[[], Controller], batch: int, seconds: float
) -> Callable[[], float]:
    """A timed ``simulate`` of ``batch`` copies of the arm under a fresh ``law()``."""
    reference = StepReference.create(np.full(arm.n, 0.3), np.linspace(0.0, seconds / 2, arm.n))
    settings = SimulationSettings(seconds, PERIOD)

    def run() -> float:
        controller = law()
        start = time.perf_counter()
        result = simulate([arm] * batch, controller, reference, settings, log="metrics")
        elapsed = time.perf_counter() - start
        assert not result.diverged.any(), "a benchmark run diverged"
        return elapsed

    run()  # compile (numba caches on disk)
    return run


def measure(
    arm: ArmModel, kp: np.ndarray, kd: np.ndarray, args: argparse.Namespace
) -> dict[str, float]:
    steps = round(args.seconds / PERIOD)
    run_steps = args.batch * steps
    timed = {
        name: law_seconds(arm, partial(make, arm, kp, kd), args.batch, args.seconds)
        for name, make in LAWS.items()
    }
    best = {name: float("inf") for name in ("floor", *timed)}
    for _ in range(args.repeat):  # in turn, so that a slow spell weighs on every side
        best["floor"] = min(best["floor"], floor_us(arm, args.batch, steps, 1))
        for name, run in timed.items():
            best[name] = min(best[name], run() / run_steps * 1e6)
    figures: dict[str, float] = {"floor_us_per_run_step": best["floor"]}
    for name in timed:
        figures[f"{name}_us_per_run_step"] = best[name]
        figures[f"{name}_over_floor"] = best[name] / best["floor"]
    return {key: round(value, 4) for key, value in figures.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--batch", type=int, default=64, help="runs B")
    parser.add_argument("--seconds", type=float, default=2.0, help="horizon [s]")
    add_kernels_option(parser)
    args = parser.parse_args()
    for path, prefix, arm, (kp, kd) in arms_on_each_path(args.kernels):
        print(json_line(path, prefix, measure(arm, kp, kd, args)))


if __name__ == "__main__":
    main()
