"""Speed of one plant step: ``pin.aba`` alone against ``PlantBatch.step``, compiled and numpy.

For the paper's arm (2 DOF) and UR5 (6 DOF): µs per ``pin.aba`` call from Python, then µs per
run-step of ``pdrbf_pin.plant.PlantBatch.step`` (one RK4 plant step of one row: 4 ABA calls;
wall time / (calls × rows), one sub-step per call, as the engine at h = T_c) for B = 1 and
B = 1024 rows, through the compiled extension with 1 and 2 threads and through the numpy
fallback. Best of ``--repeat``. The last stdout line is a JSON object.

    python benchmarks/native_step.py [--repeat 5] [--row-steps 20000]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin

from pdrbf_pin import plant
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import PlantBatch

URDF = Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf"
BATCHES = (1, 1024)
H = 1e-3  # [s]


def best_of(function: Callable[[], None], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def aba_us(arm: ArmModel, calls: int, repeat: int) -> float:
    model, data = arm.model, arm.new_data()
    rng = np.random.default_rng(0)
    q, v, tau = (rng.uniform(-1.0, 1.0, arm.n) for _ in range(3))

    def loop() -> None:
        for _ in range(calls):
            pin.aba(model, data, q, v, tau)

    return best_of(loop, repeat) / calls * 1e6


def step_us(
    arm: ArmModel, batch: int, native: bool, threads: int, row_steps: int, repeat: int
) -> float:
    """µs per run-step; ``row_steps`` rows × calls are timed (at least one call)."""
    rng = np.random.default_rng(1)
    n = arm.n
    plants = PlantBatch(
        [arm.model] * batch, np.tile(arm.damping, (batch, 1)), threads=threads, native=native
    )
    q0 = rng.uniform(-1.0, 1.0, (batch, n))
    v0 = rng.uniform(-1.0, 1.0, (batch, n))
    tau = rng.uniform(-1.0, 1.0, (batch, n))
    alive, speed = np.ones(batch, dtype=bool), np.empty(batch)
    calls = max(1, row_steps // batch)

    def loop() -> None:
        q, v = q0.copy(), v0.copy()
        for _ in range(calls):
            plants.step(q, v, tau, None, H, 1, "rk4", alive, speed)

    loop()  # warm up
    return best_of(loop, repeat) / (calls * batch) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--row-steps", type=int, default=20000, help="rows × calls timed")
    args = parser.parse_args()
    print(plant.native_status())
    arms = {"paper": ArmModel.from_urdf(URDF), "ur5": ArmModel.from_robot("ur5")}
    paths = [("numpy", False, 1)]
    if plant.NATIVE:
        paths = [("native-1", True, 1), ("native-2", True, 2), *paths]
    report: dict[str, dict[str, float]] = {}
    for name, arm in arms.items():
        figures = {"pin.aba": aba_us(arm, args.row_steps, args.repeat)}
        print(f"{name} (n = {arm.n}): pin.aba {figures['pin.aba']:.2f} µs per call")
        for batch in BATCHES:
            for label, native, threads in paths:
                # The numpy fallback costs ~10-50 µs per row-step: time fewer of them.
                row_steps = args.row_steps if native else max(batch, args.row_steps // 10)
                us = step_us(arm, batch, native, threads, row_steps, args.repeat)
                figures[f"{label}/B={batch}"] = us
                print(
                    f"  B = {batch:4d}  {label:8s}  {us:8.3f} µs per RK4 run-step  "
                    f"({us / 4:.3f} µs per ABA)"
                )
        report[name] = figures
    print(json.dumps({"native": plant.NATIVE, "us_per_rk4_run_step": report}))


if __name__ == "__main__":
    main()
