"""Memory of a batch of rows on the compiled path: what each row adds, against one Data.

For the paper's arm, UR5 and Panda, on numeric Pinocchio (``PDRBF_KERNELS=numeric``: the
path that evaluates through ``pinocchio.Data``): the heap memory a ``ModelBatch`` (the
nominal model of a law: one model on every row) and a ``PlantBatch`` of one arm keep per
row once every row has been evaluated, on 1 and 2 threads, beside the size of one
``pinocchio.Data`` of the arm (what a row cost when each row had its own). Each figure is
glibc's count of the bytes in use (``mallinfo2``) around ``--rows`` rows, divided by the
rows. One JSON line per arm: ``data_kib``, ``model_batch_kib_per_row_1thread``, ...

    python benchmarks/batch_memory.py [--rows 4096]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from pdrbf_pin.model import ArmModel

URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"


class _MallocInfo(ctypes.Structure):
    """glibc's ``struct mallinfo2`` (every field a ``size_t``)."""

    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def heap_kib() -> float:
    """The heap bytes in use (allocated by malloc, in the main arena and mmapped) [KiB]."""
    try:
        mallinfo2 = ctypes.CDLL(None).mallinfo2
    except AttributeError:
        raise SystemExit("batch_memory.py: needs glibc's mallinfo2 (glibc >= 2.33)") from None
    mallinfo2.restype = _MallocInfo
    info = mallinfo2()
    return (info.uordblks + info.hblkhd) / 1024


def kib_per_row(make: Callable[[], object], rows: int) -> float:
    """Heap KiB in use that ``make()`` (which evaluates ``rows`` rows) keeps, per row."""
    before = heap_kib()
    kept = make()
    grown = heap_kib() - before
    del kept
    return grown / rows


def measure(arm: ArmModel, rows: int) -> dict[str, float]:
    from pdrbf_pin.plant import ModelBatch, PlantBatch

    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, (rows, arm.n))
    tau, alive, speed = np.zeros_like(q), np.ones(rows, dtype=bool), np.empty(rows)

    def model_batch(threads: int) -> object:
        model = ModelBatch(arm.model, rows, threads=threads, min_rows_per_thread=1)
        model.gravity(q, np.empty_like(q))
        return model

    def plant_batch(threads: int) -> object:
        damping = np.tile(arm.damping, (rows, 1))
        plant = PlantBatch([arm.model] * rows, damping, threads=threads, min_rows_per_thread=1)
        plant.step(q.copy(), np.zeros_like(q), tau, None, 1e-3, 1, "rk4", alive, speed)
        return plant

    def datas() -> object:
        return [arm.model.createData() for _ in range(rows)]

    figures = {"data_kib": kib_per_row(datas, rows)}
    for threads in (1, 2):
        for name, make in (("model_batch", model_batch), ("plant_batch", plant_batch)):
            figures[f"{name}_kib_per_row_{threads}thread"] = kib_per_row(
                partial(make, threads), rows
            )
    return {key: round(value, 3) for key, value in figures.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=4096)
    args = parser.parse_args()
    os.environ["PDRBF_KERNELS"] = "numeric"
    arms = {
        "paper": ArmModel.from_urdf(URDF),
        "ur5": ArmModel.from_robot("ur5"),
        "panda": ArmModel.from_robot("panda"),
    }
    for name, arm in arms.items():
        print(json.dumps({"arm": name, "n": arm.n, **measure(arm, args.rows)}))


if __name__ == "__main__":
    main()
