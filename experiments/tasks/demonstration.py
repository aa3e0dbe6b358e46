"""Writes demonstration.csv, the joint trajectory that csv_trajectory.toml tracks.

It stands for a recorded demonstration of the paper's 2-DOF arm: 100 samples per second for
6 s, angles in degrees, with the recording's noise (Gaussian, σ = 0.05°, seeded) on a smooth
motion, so the experiment's smoothing spline has something to smooth. Rerun it to regenerate
the file bit for bit: ``python experiments/tasks/demonstration.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

RATE = 100.0  # [samples/s]
DURATION = 6.0  # [s]
NOISE = 0.05  # [deg], the recording's σ
SEED = 7


def demonstration(times: np.ndarray) -> np.ndarray:
    """The smooth motion [deg], ``(T, 2)``: out and back on the shoulder, a swing on the
    elbow, starting and ending at rest at q = 0."""
    ramp = 0.5 * (1.0 - np.cos(2.0 * np.pi * times / DURATION))  # 0 → 1 → 0, at rest at ends
    shoulder = 40.0 * ramp
    elbow = 30.0 * ramp * np.sin(2.0 * np.pi * 0.5 * times)
    return np.stack([shoulder, elbow], axis=1)


def main() -> None:
    times = np.arange(round(DURATION * RATE) + 1) / RATE
    rng = np.random.default_rng(SEED)
    angles = demonstration(times) + NOISE * rng.standard_normal((times.size, 2))
    lines = ["t [s],q1 [deg],q2 [deg]"]
    lines += [f"{t:.2f},{a:.4f},{b:.4f}" for t, (a, b) in zip(times, angles, strict=True)]
    Path(__file__).with_name("demonstration.csv").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
