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
from typing import Any

import numpy as np
from numba import njit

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


@njit(cache=True, inline="always")
def sense_row(
    k: int,
    q: np.ndarray,
    v: np.ndarray,
    parameters: tuple[Any, ...],
    previous_q: np.ndarray,
    estimate: np.ndarray,
    noise: np.ndarray,
    measured_q: np.ndarray,
    measured_v: np.ndarray,
) -> None:
    """Sample k of one run's sensors (see the module docstring): from the true q, q̇ (n,) into
    ``measured_q``, ``measured_v`` (n,); ``previous_q``, ``estimate`` (n,) are the run's
    sensor state; ``noise`` (2, n) this sample's standard normal draws (position, velocity).

    ``parameters`` = (noisy, resolution Δ [rad] (≤ 0: exact), σ_q (n,), σ_q̇ (n,),
    difference, smoothing a (< 0: no low-pass), T_c [s]).
    """
    noisy, resolution, sigma_q, sigma_v, difference, smoothing, period = parameters
    for i in range(q.shape[0]):
        value = q[i] if resolution <= 0.0 else resolution * np.rint(q[i] / resolution)
        if noisy:
            value = value + sigma_q[i] * noise[0, i]
        if difference:
            if k == 0:
                rate = v[i]
            else:
                rate = (value - previous_q[i]) / period
                if smoothing >= 0.0:
                    rate = estimate[i] + smoothing * (rate - estimate[i])
            estimate[i] = rate
        else:
            rate = v[i] + sigma_v[i] * noise[1, i] if noisy else v[i]
        previous_q[i] = value
        measured_q[i] = value
        measured_v[i] = rate


@njit(cache=True)
def _sense_rows(
    k: int,
    q: np.ndarray,
    v: np.ndarray,
    parameters: tuple[Any, ...],
    previous_q: np.ndarray,
    estimate: np.ndarray,
    noise: np.ndarray,
    measured_q: np.ndarray,
    measured_v: np.ndarray,
) -> None:
    """:func:`sense_row` for every run: q, v, the state and the outputs (B, n); noise
    (B, 2, n)."""
    for b in range(q.shape[0]):
        sense_row(
            k, q[b], v[b], parameters, previous_q[b], estimate[b], noise[b], measured_q[b],
            measured_v[b],
        )  # fmt: skip


class Sensors:
    """The measurements of B runs, sample by sample (see the module docstring).

    The arithmetic is :func:`sense_row`'s, for the Python loop (:meth:`measure`) and the
    compiled loop (which takes :meth:`kernel_arguments` and the noise of each
    :meth:`noise_block`) alike.

    Args:
        sensing: What is measured and how.
        batch, n: Runs and joints.
        period: Control period T_c [s].
        seeds: One seed per run (default: children 0 … B-1 of ``SeedSequence(sensing.seed)``).
    """

    #: Samples of noise per block: the compiled loop runs one block of samples per call.
    block = _BLOCK

    def __init__(
        self,
        sensing: Sensing,
        batch: int,
        n: int,
        period: float,
        seeds: Sequence[int | np.random.SeedSequence] | None = None,
    ):
        self.sensing, self.batch, self.n, self.period = sensing, batch, n, period
        sigma_q = _per_joint(sensing.position_noise, n, "sensing.position_noise")
        sigma_v = _per_joint(sensing.velocity_noise, n, "sensing.velocity_noise")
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
        self.noisy = bool(np.any(sigma_q) or np.any(sigma_v))
        counts = sensing.counts_per_revolution
        smoothing = (
            -1.0
            if sensing.cutoff_hz is None
            else 1.0 - math.exp(-2.0 * math.pi * sensing.cutoff_hz * period)
        )
        self._parameters = (
            self.noisy,
            -1.0 if counts is None else 2.0 * math.pi / counts,  # Δ [rad]
            sigma_q,
            sigma_v,
            sensing.velocity == "difference",
            smoothing,
            float(period),
        )
        self.previous_q = np.zeros((batch, n))
        self.estimate = np.zeros((batch, n))
        self.q, self.v = np.zeros((batch, n)), np.zeros((batch, n))
        self._noise = np.zeros((batch, _BLOCK, 2, n))
        self._block_index = -1

    def noise_block(self, index: int) -> np.ndarray:
        """The standard normal draws of samples [index·block, (index + 1)·block) of every
        run, ``(B, block, 2, n)`` (zeros without noise); blocks are drawn in order, once."""
        if self.noisy and index != self._block_index:
            if index != self._block_index + 1:
                raise SimulationError(f"noise block {index} after {self._block_index}")
            self._noise = np.stack(
                [rng.standard_normal((_BLOCK, 2, self.n)) for rng in self._generators]
            )
            self._block_index = index
        return self._noise

    def kernel_arguments(self) -> tuple[Any, ...]:
        """(parameters, previous_q, estimate, measured_q, measured_v), as :func:`sense_row`
        takes them (the state and outputs ``(B, n)``, shared with :meth:`measure`)."""
        return (self._parameters, self.previous_q, self.estimate, self.q, self.v)

    def measure(self, k: int, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_m, q̇_m) at sample ``k`` from the true (q, q̇), each ``(B, n)``."""
        noise = self.noise_block(k // _BLOCK)[:, k % _BLOCK]
        _sense_rows(
            k, q, v, self._parameters, self.previous_q, self.estimate, noise, self.q, self.v
        )
        return self.q, self.v


def _per_joint(values: float | tuple[float, ...], n: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 0:
        return np.full(n, float(array))
    if array.shape != (n,):
        raise SimulationError(
            f"expected one number or {n} (one per joint), got {array.tolist()}", field=name
        )
    return array
