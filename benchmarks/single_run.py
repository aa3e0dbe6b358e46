"""Speed of one closed-loop run: the toolkit's engine against a naive reference loop.

One 20 s, 1 kHz, RK4, PD+G+RBFNN (Table 2 gains, Table 3 network) run of the paper's arm on
the staggered-step reference, timed through ``pdrbf_pin.simulation.simulate`` and through a
plain numpy + ``pin.aba`` loop written below with the same maths, in the same process. Both
runs must give the same trajectory (checked to 1e-9 rad). Prints µs per control step (best
of ``--repeat`` runs) and the ratio; the last stdout line is a JSON object.

    python benchmarks/single_run.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from naive import naive_run

from pdrbf_pin.controllers import PAPER_KD, PAPER_KP, RBFNNController
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import native_status
from pdrbf_pin.references import StepReference
from pdrbf_pin.simulation import SimulationSettings, simulate

URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"
DURATION = 20.0  # [s]
PERIOD = 1e-3  # [s]
AMPLITUDE = np.array([0.5, 0.3])  # [rad]
STEP_TIME = np.array([0.0, 5.0])  # [s]


def toolkit_run(arm: ArmModel) -> np.ndarray:
    controller = RBFNNController(arm, PAPER_KP, PAPER_KD)
    reference = StepReference.create(AMPLITUDE, STEP_TIME)
    result = simulate(arm, controller, reference, SimulationSettings(DURATION, PERIOD))
    return result[0].q


def best_of(function: object, arm: ArmModel, repeat: int) -> tuple[float, np.ndarray]:
    times = []
    result = np.empty(0)
    for _ in range(repeat):
        start = time.perf_counter()
        result = function(arm)  # type: ignore[operator]
        times.append(time.perf_counter() - start)
    return min(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    arm = ArmModel.from_urdf(URDF)
    toolkit_run(arm)  # compile the kernels (numba caches them on disk) before timing
    steps = round(DURATION / PERIOD)
    naive_time, naive_q = best_of(
        lambda a: naive_run(a, DURATION, PERIOD, AMPLITUDE, STEP_TIME, PAPER_KP, PAPER_KD),
        arm,
        args.repeat,
    )
    toolkit_time, toolkit_q = best_of(toolkit_run, arm, args.repeat)
    difference = float(np.abs(naive_q - toolkit_q).max())
    if difference > 1e-9:
        raise SystemExit(f"the two loops disagree by {difference:.3e} rad")
    naive_us, toolkit_us = naive_time / steps * 1e6, toolkit_time / steps * 1e6
    print(f"naive loop   : {naive_us:7.2f} µs/step")
    print(f"toolkit      : {toolkit_us:7.2f} µs/step")
    print(f"ratio        : {toolkit_us / naive_us:7.3f}")
    print(f"plant step   : {native_status()}")
    print(f"max |Δq|     : {difference:.2e} rad")
    print(
        json.dumps(
            {
                "toolkit_us_per_step": round(toolkit_us, 3),
                "naive_us_per_step": round(naive_us, 3),
                "ratio": round(toolkit_us / naive_us, 4),
                "max_abs_q_difference": difference,
                "steps": steps,
                "plant_step": native_status(),
            }
        )
    )


if __name__ == "__main__":
    main()
