"""What the controller measures: joint encoders and velocity estimates, with their flaws.

Per control sample k, for each run, from the plant's true state (q, q̇):

1. Encoder quantisation (``counts_per_revolution`` = N): q_enc = Δ·round(q / Δ), Δ = 2π / N
   (off: q_enc = q).
2. Position noise: q_m = q_enc + σ_q·w, w ~ N(0, 1) per joint and sample.
3. Velocity, by ``velocity``:
   ``"measured"`` (a velocity sensor): q̇_m = q̇ + σ_q̇·w';
   ``"difference"`` (no velocity sensor): the backward difference of the measured position,
   q̇_m[k] = (q_m[k] - q_m[k-1]) / T_c, optionally through a first-order low-pass of cut-off
   f_c: y[k] = y[k-1] + a·(q̇_m[k] - y[k-1]), a = 1 - exp(-2π f_c T_c). At k = 0 the estimate
   is the true initial velocity (the run starts from a known state).

Noise is seeded per run: run b's sequence depends only on its own seed, never on the batch
size or on the other runs. A delay (``delay_samples``) applies to these measurements.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import SimulationError

VELOCITY_SOURCES = ("measured", "difference")
#: Samples of noise drawn at once per run (a block costs one generator call).
_BLOCK = 1024


@dataclass(frozen=True)
class Sensing:
    """The sensors of a run (see the module docstring); the defaults are ideal sensors.

    Attributes:
        position_noise: σ_q [rad], one number or one per joint.
        velocity_noise: σ_q̇ [rad/s] of a measured velocity, one number or one per joint.
        counts_per_revolution: Encoder resolution N [counts/rev]; ``None``: exact positions.
        velocity: ``"measured"`` or ``"difference"``.
        cutoff_hz: f_c [Hz] of the low-pass on the differenced velocity; ``None``: none.
        seed: Seed of run 0's noise; run b uses the b-th child of ``SeedSequence(seed)``
            unless the simulator is given per-run seeds (as a Monte Carlo sweep does).
    """

    position_noise: float | tuple[float, ...] = 0.0
    velocity_noise: float | tuple[float, ...] = 0.0
    counts_per_revolution: int | None = None
    velocity: str = "measured"
    cutoff_hz: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("position_noise", "velocity_noise"):
            values = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if not np.all(np.isfinite(values)) or np.any(values < 0.0):
                raise SimulationError(
                    f"expected standard deviations >= 0, got {values.tolist()}",
                    field=f"sensing.{name}",
                )
        counts = self.counts_per_revolution
        if counts is not None and (
            isinstance(counts, bool) or not isinstance(counts, int) or counts < 1
        ):
            raise SimulationError(
                f"expected a whole number >= 1, got {counts!r}",
                field="sensing.counts_per_revolution",
            )
        if self.velocity not in VELOCITY_SOURCES:
            raise SimulationError(
                f"unknown velocity source {self.velocity!r}; expected one of {VELOCITY_SOURCES}",
                field="sensing.velocity",
            )
        if self.cutoff_hz is not None:
            if self.velocity != "difference":
                raise SimulationError(
                    'a cut-off filters the differenced velocity: set velocity = "difference"',
                    field="sensing.cutoff_hz",
                )
            if not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0.0):
                raise SimulationError(
                    f"expected a frequency > 0 Hz, got {self.cutoff_hz!r}",
                    field="sensing.cutoff_hz",
                )

    @property
    def ideal(self) -> bool:
        """Whether the controller sees the true state."""
        return (
            not np.any(self.position_noise)
            and not np.any(self.velocity_noise)
            and self.counts_per_revolution is None
            and self.velocity == "measured"
        )


class Sensors:
    """The measurements of B runs, sample by sample (see the module docstring).

    Args:
        sensing: What is measured and how.
        batch, n: Runs and joints.
        period: Control period T_c [s].
        seeds: One seed per run (default: children 0 … B-1 of ``SeedSequence(sensing.seed)``).
    """

    def __init__(
        self,
        sensing: Sensing,
        batch: int,
        n: int,
        period: float,
        seeds: Sequence[int | np.random.SeedSequence] | None = None,
    ):
        self.sensing, self.batch, self.n, self.period = sensing, batch, n, period
        self._sigma_q = _per_joint(sensing.position_noise, n, "sensing.position_noise")
        self._sigma_v = _per_joint(sensing.velocity_noise, n, "sensing.velocity_noise")
        if seeds is None:
            children = np.random.SeedSequence(sensing.seed).spawn(batch)
        elif len(seeds) != batch:
            raise SimulationError(f"expected {batch} sensor seeds, got {len(seeds)}")
        else:
            children = [
                seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
                for seed in seeds
            ]
        self._generators = [np.random.default_rng(child) for child in children]
        self._noisy = bool(np.any(self._sigma_q) or np.any(self._sigma_v))
        self._block = np.zeros((batch, 0, 2, n))
        self._used = 0
        counts = sensing.counts_per_revolution
        self._resolution = None if counts is None else 2.0 * math.pi / counts  # Δ [rad]
        self._difference = sensing.velocity == "difference"
        self._smoothing = (
            None
            if sensing.cutoff_hz is None
            else 1.0 - math.exp(-2.0 * math.pi * sensing.cutoff_hz * period)
        )
        self._previous_q = np.zeros((batch, n))
        self._estimate = np.zeros((batch, n))
        self.q, self.v = np.zeros((batch, n)), np.zeros((batch, n))

    def measure(self, k: int, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_m, q̇_m) at sample ``k`` from the true (q, q̇), each ``(B, n)``."""
        measured_q = (
            q if self._resolution is None else self._resolution * np.round(q / self._resolution)
        )
        noise = self._noise() if self._noisy else None
        if noise is not None:
            measured_q = measured_q + self._sigma_q * noise[:, 0]
        if self._difference:
            if k == 0:
                estimate = v.copy()
            else:
                raw = (measured_q - self._previous_q) / self.period
                if self._smoothing is None:
                    estimate = raw
                else:
                    estimate = self._estimate + self._smoothing * (raw - self._estimate)
            self._estimate = estimate
            measured_v = estimate
        else:
            measured_v = v if noise is None else v + self._sigma_v * noise[:, 1]
        self._previous_q = np.array(measured_q)
        np.copyto(self.q, measured_q)
        np.copyto(self.v, measured_v)
        return self.q, self.v

    def _noise(self) -> np.ndarray:
        """Standard normal draws for this sample, ``(B, 2, n)`` (position, velocity)."""
        if self._used == self._block.shape[1]:
            self._block = np.stack(
                [rng.standard_normal((_BLOCK, 2, self.n)) for rng in self._generators]
            )
            self._used = 0
        sample = self._block[:, self._used]
        self._used += 1
        return sample


def _per_joint(values: float | tuple[float, ...], n: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 0:
        return np.full(n, float(array))
    if array.shape != (n,):
        raise SimulationError(
            f"expected one number or {n} (one per joint), got {array.tolist()}", field=name
        )
    return array
