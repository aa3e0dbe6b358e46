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
and ``simulate`` called, but the horizon is long: ``--seconds``).

Beside them, what PD+G+RBFNN's own arithmetic costs with no engine at all, each part
measured alone with its memory hot: ``gravity_us`` (Ĝ, ``loop.py``'s: one batched Pinocchio
call per row) and ``law_alone_us`` (the law's torque and adaptation kernels of one run, in one
compiled loop, on the measurements of a logged run of the same arm, reference and horizon),
and ``bound_over_floor`` = (floor + both) / floor:
the ratio a loop whose engine cost nothing would still have, the floor under
``rbfnn_over_floor``.

One JSON line per dynamics path and arm: ``pd_over_floor``, ``pdg_over_floor``,
``rbfnn_over_floor`` and the µs per run-step of each, ``gravity_us``, ``law_alone_us``,
``bound_over_floor``; UR5's keys prefixed ``ur5_``.

    python benchmarks/loop_parts.py [--repeat 7] [--batch 64] [--seconds 2]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
from loop import PERIOD, add_kernels_option, arms_on_each_path, floor_us, gravity_us, json_line
from numba import njit

from pdrbf_pin.controllers import Controller, PDController, PDGravityController, RBFNNController
from pdrbf_pin.engine.borrow import borrowed
from pdrbf_pin.laws import law_torque, law_update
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


# Not cached on disk: it inlines the package's law kernels, and numba's cache would not see
# them change (the package's own functions are flushed by pdrbf_pin.engine.numba_cache).
@njit
def _law_samples(
    law: tuple[Any, ...], inputs: tuple[np.ndarray, ...], tau: np.ndarray, period: float
) -> float:
    """One run's law alone (torque, then adaptation) on a logged run's ``inputs``: the
    measurements q, v and the reference q_d, v_d, a_d ``(K, n)``, sample after sample;
    ``law``: the program's code, ints, reals and the run's memory. Borrowed views, as the
    compiled loop takes them. Returns the sum of the torques (so that nothing is unused)."""
    kind, ints, reals, memory = law
    ints, reals, memory, tau = borrowed(ints), borrowed(reals), borrowed(memory), borrowed(tau)
    q, v, q_d, v_d, a_d = inputs
    q, v, q_d, v_d, a_d = borrowed(q), borrowed(v), borrowed(q_d), borrowed(v_d), borrowed(a_d)
    total = 0.0
    for k in range(q.shape[0]):
        law_torque(kind, ints, reals, memory, q[k], v[k], q_d[k], v_d[k], a_d[k], tau)
        law_update(kind, ints, reals, memory, period)
        total += tau[0]
    return total


def law_alone_us(
    arm: ArmModel, kp: np.ndarray, kd: np.ndarray, seconds: float, repeat: int
) -> float:
    """µs per control sample of PD+G+RBFNN's torque and adaptation kernels alone, replaying
    the measurements of one logged run of the measured loop's (its Gaussians' cost depends on
    them: an exponential that underflows takes several times as long)."""
    reference = StepReference.create(np.full(arm.n, 0.3), np.linspace(0.0, seconds / 2, arm.n))
    logged = simulate(
        [arm], RBFNNController(arm, kp, kd), reference, SimulationSettings(seconds, PERIOD)
    )
    assert logged.q is not None
    assert logged.v is not None
    law = RBFNNController(arm, kp, kd).program()
    logs = (logged.q[0], logged.v[0], logged.q_d, logged.v_d, logged.a_d)
    inputs = tuple(np.ascontiguousarray(part) for part in logs)

    def run() -> float:
        memory = law.memory(1)[0].copy()  # the run's memory from its start, as the loop's
        start = time.perf_counter()
        _law_samples((law.kind, law.ints, law.reals, memory), inputs, np.zeros(arm.n), PERIOD)
        return time.perf_counter() - start

    run()  # compile
    return min(run() for _ in range(repeat)) / logged.t.shape[0] * 1e6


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
    figures["gravity_us"] = gravity_us(arm, args.repeat)
    figures["law_alone_us"] = law_alone_us(arm, kp, kd, args.seconds, args.repeat)
    figures["bound_over_floor"] = (
        best["floor"] + figures["gravity_us"] + figures["law_alone_us"]
    ) / best["floor"]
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
