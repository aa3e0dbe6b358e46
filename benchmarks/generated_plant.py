"""The plant step and the whole compiled engine on the generated ABA against numeric Pinocchio.

For the paper's arm (2 DOF) and UR5 (6 DOF), RK4 at 1 kHz, each figure measured with
``PDRBF_KERNELS=generated`` and ``PDRBF_KERNELS=numeric`` alternately in the same process
(:func:`loop.paired`: the best of ``--repeat`` of each side), as ``benchmarks/loop.py``
measures them:

* ``generated_plant_over_numeric``: the RK4 plant step alone (``PlantBatch.step``, all the
  horizon's sub-steps in one call, torque held), B = 1024, 1 thread;
* ``generated_engine_over_numeric``: ``simulate`` of PD+G+RBFNN, the whole loop compiled,
  B = 1024, 1 thread, metrics streamed (the generated side: the plant's ABA and the law's Ĝ
  both generated);
* ``generated_single_over_numeric``: one run of it (``log="full"``), paper arm only;

UR5's keys prefixed ``ur5_``, with the µs per run-step of each side beside the ratios. Prints
one JSON line per arm.

    PDRBF_KERNEL_CACHE=... python benchmarks/generated_plant.py [--repeat 3] [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
from loop import PERIOD, URDF, floor_us, loop_us, paired

from pdrbf_pin.controllers import PAPER_KD, PAPER_KP, default_joint_gains
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import PlantBatch

BATCH = 1024


@contextmanager
def kernels_mode(mode: str) -> Iterator[None]:
    """``PDRBF_KERNELS=mode`` while the block runs."""
    saved = os.environ.get("PDRBF_KERNELS")
    os.environ["PDRBF_KERNELS"] = mode
    try:
        yield
    finally:
        if saved is None:
            del os.environ["PDRBF_KERNELS"]
        else:
            os.environ["PDRBF_KERNELS"] = saved


def on(mode: str, measurement: Callable[[], float]) -> Callable[[], float]:
    """``measurement`` run under ``PDRBF_KERNELS=mode``."""

    def run() -> float:
        with kernels_mode(mode):
            return measurement()

    return run


def ratio(name: str, measurement: Callable[[], float], repeat: int) -> dict[str, float]:
    """``generated_NAME_over_numeric`` and both sides' µs per run-step."""
    generated, numeric = paired(on("generated", measurement), on("numeric", measurement), repeat)
    return {
        f"generated_{name}_over_numeric": generated / numeric,
        f"generated_{name}_us": generated,
        f"numeric_{name}_us": numeric,
    }


def measure(
    arm: ArmModel, gains: tuple[np.ndarray, np.ndarray], args: argparse.Namespace, single: bool
) -> dict[str, float]:
    with kernels_mode("generated"):  # built (or found in the cache) before any timing
        assert PlantBatch([arm.model], arm.damping[None, :]).kernels == "generated"
    sub_steps = round(args.batch_seconds / PERIOD)
    figures = {
        **ratio("plant", lambda: floor_us(arm, BATCH, sub_steps, 1), args.repeat),
        **ratio(
            "engine",
            lambda: loop_us(arm, gains, BATCH, args.batch_seconds, 1, 1),
            args.repeat,
        ),
    }
    if single:
        figures.update(
            ratio("single", lambda: loop_us(arm, gains, 1, args.seconds, 1, 1), args.repeat)
        )
    return {key: round(value, 4) for key, value in figures.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0, help="single run [s]")
    parser.add_argument("--batch-seconds", type=float, default=0.5, help="batched runs [s]")
    args = parser.parse_args()
    paper = ArmModel.from_urdf(URDF)
    ur5 = ArmModel.from_robot("ur5")
    for prefix, arm, gains, single in (
        ("", paper, (np.array(PAPER_KP), np.array(PAPER_KD)), True),
        ("ur5_", ur5, default_joint_gains(ur5, np.zeros(ur5.n)), False),
    ):
        figures = measure(arm, gains, args, single)
        print(json.dumps({f"{prefix}{key}": value for key, value in figures.items()}))


if __name__ == "__main__":
    main()
