"""What the controller measures: joint encoders and velocity estimates, with their flaws.

Per control sample k, for each run, from the plant's true state (q, q̇):

1. Encoder quantisation (``counts_per_revolution`` = N): q_enc = Δ·round(q / Δ), Δ = 2π / N
   (off: q_enc = q).
2. Position noise: q_m = q_enc + σ_q·w, w ~ N(0, 1) per joint and sample.
3. Velocity, by ``velocity`` (T_c: the control period):

   ``"measured"`` (a velocity sensor): q̇_m = q̇ + σ_q̇·w'.

   ``"difference"``: the backward difference of the measured position,
   q̇_m[k] = (q_m[k] - q_m[k-1]) / T_c, optionally through a first-order low-pass of cut-off
   f_c: y[k] = y[k-1] + a·(q̇_m[k] - y[k-1]), a = 1 - exp(-2π f_c T_c).

   ``"filtered"``: a second-order filtered derivative of q_m,
   H(s) = s·ω² / (s² + 2ζωs + ω²), ω = 2π f_c, ζ = ``damping`` (default 1/√2), discretised
   by Tustin's rule s = (2 / T_c)·(1 - z⁻¹) / (1 + z⁻¹) *without* prewarping
   (:func:`filtered_derivative`) and run as a biquad (direct form II transposed). Without
   prewarping the discrete filter keeps H's slope at s = 0, so a constant velocity is read
   exactly; prewarping at f_c would scale every velocity by x / tan x, x = ω T_c / 2 (0.8 %
   low at 50 Hz, 1 ms). The price is a cut-off moved to (2 / T_c)·atan(ω T_c / 2), the same
   0.8 %.

   ``"alpha-beta"``: an α-β filter on q_m (gains ``alpha``, ``beta``):
   x̂⁻ = x̂ + T_c·v̂, r = q_m - x̂⁻, x̂ = x̂⁻ + α·r, v̂ = v̂ + (β / T_c)·r; q̇_m = v̂.
   From q_m to v̂: H(z) = (β / T_c)·z(z - 1) / (z² - (2 - α - β)·z + (1 - α)), stable for
   0 < α < 2 and 0 < β < 4 - 2α (Jury's conditions on its denominator).

   ``"kalman"``: the steady-state Kalman filter of the constant-velocity model with a white
   acceleration held over each sample (σ_a = ``acceleration_noise``) and a measurement noise
   σ_m² = σ_q² + Δ²/12 (the noise and the quantisation): the α-β filter above with the
   gains of the Riccati equation's fixed point (:func:`kalman_gains`), which depend only on
   the tracking index λ = σ_a T_c² / σ_m (Kalata, 1984).

At k = 0 every velocity is the true initial q̇(0) (the run starts from a known state), and
an estimator's state is that of a run that had been on the ramp q_m(0) + q̇(0)·t for ever:
a run that starts at rest sees no start-up transient.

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

VELOCITY_SOURCES = ("measured", "difference", "filtered", "alpha-beta", "kalman")
#: The kernel's estimator of each velocity source (alpha-beta and kalman differ by gains).
MEASURED, DIFFERENCE, FILTERED, OBSERVER = 0, 1, 2, 3
_ESTIMATORS = {
    "measured": MEASURED,
    "difference": DIFFERENCE,
    "filtered": FILTERED,
    "alpha-beta": OBSERVER,
    "kalman": OBSERVER,
}
#: Values of an estimator's state per joint (previous q_m and y; the biquad's two; x̂ and v̂).
STATE = 2
#: Coefficients of an estimator per joint (a; b0, b1, b2, a1, a2; α, β / T_c).
COEFFICIENTS = 5
#: The damping ζ of ``"filtered"`` unless given: Butterworth's.
DEFAULT_DAMPING = 1.0 / math.sqrt(2.0)
#: Samples of noise drawn at once per run (a block costs one generator call).
_BLOCK = 1024


@dataclass(frozen=True)
class Sensing:
    """The sensors of a run (see the module docstring); the defaults are ideal sensors.

    Attributes:
        position_noise: σ_q [rad], one number or one per joint.
        velocity_noise: σ_q̇ [rad/s] of a measured velocity, one number or one per joint.
        counts_per_revolution: Encoder resolution N [counts/rev]; ``None``: exact positions.
        velocity: One of :data:`VELOCITY_SOURCES`: ``"measured"``, ``"difference"``,
            ``"filtered"``, ``"alpha-beta"`` or ``"kalman"``.
        cutoff_hz: f_c [Hz]: of the low-pass on the differenced velocity (optional), or of
            the filtered derivative (required, below the Nyquist frequency 1 / (2 T_c)).
        damping: ζ [dimensionless] of the filtered derivative; ``None``: 1/√2.
        alpha, beta: The α-β filter's gains [dimensionless].
        acceleration_noise: σ_a [rad/s²] of the Kalman filter's model, one number or one per
            joint.
        seed: Seed of run 0's noise; run b uses the b-th child of ``SeedSequence(seed)``
            unless the simulator is given per-run seeds (as a Monte Carlo sweep does).
    """

    position_noise: float | tuple[float, ...] = 0.0
    velocity_noise: float | tuple[float, ...] = 0.0
    counts_per_revolution: int | None = None
    velocity: str = "measured"
    cutoff_hz: float | None = None
    damping: float | None = None
    alpha: float | None = None
    beta: float | None = None
    acceleration_noise: float | tuple[float, ...] | None = None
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
        if self.velocity != "measured" and np.any(self.velocity_noise):
            # An estimate from the position carries the position's noise, not this one.
            raise SimulationError(
                f"velocity_noise is the noise of a velocity sensor; with velocity = "
                f"{self.velocity!r} the velocity is estimated from the position: set "
                'velocity = "measured" or leave velocity_noise out',
                field="sensing.velocity_noise",
            )
        self._check_filters()
        self._check_observers()

    def _check_filters(self) -> None:
        """``cutoff_hz`` and ``damping``: only where they apply, in range."""
        if self.cutoff_hz is not None:
            if self.velocity not in ("difference", "filtered"):
                raise SimulationError(
                    'a cut-off filters the differenced velocity: set velocity = "difference" '
                    '(a first-order low-pass) or "filtered" (a filtered derivative)',
                    field="sensing.cutoff_hz",
                )
            _check_positive(self.cutoff_hz, "cutoff_hz", "a frequency > 0 Hz")
        elif self.velocity == "filtered":
            raise SimulationError(
                'velocity = "filtered" needs the cut-off f_c of its filter: set cutoff_hz [Hz]',
                field="sensing.cutoff_hz",
            )
        if self.damping is not None:
            if self.velocity != "filtered":
                raise SimulationError(
                    f'damping shapes velocity = "filtered", not {self.velocity!r}',
                    field="sensing.damping",
                )
            _check_positive(self.damping, "damping", "a damping ratio > 0")

    def _check_observers(self) -> None:
        """``alpha``, ``beta`` and ``acceleration_noise``: only where they apply, in range."""
        for name in ("alpha", "beta"):
            given = getattr(self, name) is not None
            if given and self.velocity != "alpha-beta":
                raise SimulationError(
                    f'{name} is a gain of velocity = "alpha-beta", not of {self.velocity!r}',
                    field=f"sensing.{name}",
                )
            if not given and self.velocity == "alpha-beta":
                raise SimulationError(
                    'velocity = "alpha-beta" needs both gains, alpha and beta',
                    field=f"sensing.{name}",
                )
        if self.alpha is not None and self.beta is not None:
            alpha, beta = self.alpha, self.beta
            if not (0.0 < alpha < 2.0 and 0.0 < beta < 4.0 - 2.0 * alpha):
                raise SimulationError(
                    "expected gains in the α-β filter's stability region, 0 < alpha < 2 and "
                    f"0 < beta < 4 - 2·alpha, got alpha = {alpha!r}, beta = {beta!r}",
                    field="sensing.beta" if 0.0 < alpha < 2.0 else "sensing.alpha",
                )
        noise = self.acceleration_noise
        if noise is not None and self.velocity != "kalman":
            raise SimulationError(
                'acceleration_noise is the model of velocity = "kalman", not of '
                f"{self.velocity!r}",
                field="sensing.acceleration_noise",
            )
        if noise is None and self.velocity == "kalman":
            raise SimulationError(
                'velocity = "kalman" needs acceleration_noise: σ_a [rad/s²], its model\'s white '
                "acceleration",
                field="sensing.acceleration_noise",
            )
        if noise is not None:
            values = np.atleast_1d(np.asarray(noise, dtype=float))
            if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
                raise SimulationError(
                    f"expected standard deviations > 0 rad/s², got {values.tolist()}",
                    field="sensing.acceleration_noise",
                )
            if self.counts_per_revolution is None and not np.all(self.position_noise):
                raise SimulationError(
                    'velocity = "kalman" weighs the position\'s noise σ_q² + Δ²/12 (Δ: the '
                    "encoder's step), zero here: set position_noise > 0 or "
                    "counts_per_revolution",
                    field="sensing.position_noise",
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


def _check_positive(value: float, name: str, expected: str) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise SimulationError(f"expected {expected}, got {value!r}", field=f"sensing.{name}")


def filtered_derivative(
    cutoff_hz: float, damping: float, period: float
) -> tuple[np.ndarray, np.ndarray]:
    """(b, a), each (3,) in powers of z⁻¹ with a[0] = 1: H(s) = s·ω² / (s² + 2ζωs + ω²),
    ω = 2π·``cutoff_hz`` [Hz], ζ = ``damping``, by Tustin's rule at ``period`` T_c [s] without
    prewarping (see the module docstring)."""
    from scipy.signal import bilinear

    omega = 2.0 * math.pi * cutoff_hz
    b, a = bilinear([omega**2, 0.0], [1.0, 2.0 * damping * omega, omega**2], fs=1.0 / period)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def kalman_gains(tracking_index: float) -> tuple[float, float]:
    """(α, β) of the steady-state Kalman filter of the constant-velocity model, from the
    tracking index λ = σ_a T_c² / σ_m (dimensionless; see the module docstring).

    The gains depend on λ alone, so the Riccati equation is solved in units where T_c = 1
    and σ_m = 1 (its solution then stays well scaled whatever T_c and σ_m): state (x, v),
    x⁺ = x + v + w/2, v⁺ = v + w with w ~ N(0, λ²), measured x + N(0, 1).
    """
    from scipy.linalg import solve_discrete_are

    transition = np.array([[1.0, 1.0], [0.0, 1.0]])
    observation = np.array([[1.0, 0.0]])
    kick = np.array([[0.5], [1.0]])  # the state's response to a unit acceleration held 1 sample
    process = tracking_index**2 * (kick @ kick.T)
    # The filter's Riccati equation is the controller's, transposed: the prior covariance.
    prior = solve_discrete_are(transition.T, observation.T, process, np.ones((1, 1)))
    gain = prior @ observation.T / (observation @ prior @ observation.T + 1.0)
    return float(gain[0, 0]), float(gain[1, 0])


@njit(cache=True, inline="always")
def sense_row(
    k: int,
    q: np.ndarray,
    v: np.ndarray,
    parameters: tuple[Any, ...],
    state: np.ndarray,
    noise: np.ndarray,
    measured_q: np.ndarray,
    measured_v: np.ndarray,
) -> None:
    """Sample k of one run's sensors (see the module docstring): from the true q, q̇ (n,) into
    ``measured_q``, ``measured_v`` (n,); ``state`` (n, :data:`STATE`) is the run's estimator
    state; ``noise`` (2, n) this sample's standard normal draws (position, velocity).

    ``parameters`` = (noisy, resolution Δ [rad] (≤ 0: exact), σ_q (n,), σ_q̇ (n,),
    estimator (:data:`MEASURED`, :data:`DIFFERENCE`, :data:`FILTERED` or :data:`OBSERVER`),
    its coefficients (n, :data:`COEFFICIENTS`), T_c [s]). The coefficients per joint are
    DIFFERENCE: (a (< 0: no low-pass),), FILTERED: (b0, b1, b2, a1, a2), OBSERVER: (α, β / T_c);
    the state: DIFFERENCE: (q_m[k-1], y[k-1]), FILTERED: the biquad's two, OBSERVER: (x̂, v̂).
    """
    noisy, resolution, sigma_q, sigma_v, estimator, c, period = parameters
    for i in range(q.shape[0]):
        value = q[i] if resolution <= 0.0 else resolution * np.rint(q[i] / resolution)
        if noisy:
            value = value + sigma_q[i] * noise[0, i]
        if estimator == MEASURED:
            rate = v[i] + sigma_v[i] * noise[1, i] if noisy else v[i]
        elif k == 0:
            # The known initial state, and the estimator's state on the ramp
            # value + rate·t (t ≤ 0), whose estimate is rate: no start-up transient.
            rate = v[i]
            if estimator == FILTERED:  # after x[0] = value, x[-1] = value - T·rate, y = rate
                before = value - period * rate
                state[i, 1] = c[i, 2] * value - c[i, 4] * rate
                state[i, 0] = (
                    c[i, 1] * value - c[i, 3] * rate + (c[i, 2] * before - c[i, 4] * rate)
                )
            else:
                state[i, 0] = value
                state[i, 1] = rate
        elif estimator == DIFFERENCE:
            rate = (value - state[i, 0]) / period
            if c[i, 0] >= 0.0:
                rate = state[i, 1] + c[i, 0] * (rate - state[i, 1])
            state[i, 0] = value
            state[i, 1] = rate
        elif estimator == FILTERED:  # the biquad, direct form II transposed
            rate = c[i, 0] * value + state[i, 0]
            state[i, 0] = c[i, 1] * value - c[i, 3] * rate + state[i, 1]
            state[i, 1] = c[i, 2] * value - c[i, 4] * rate
        else:  # OBSERVER: predict with the estimated velocity, correct by the residual
            predicted = state[i, 0] + period * state[i, 1]
            residual = value - predicted
            state[i, 0] = predicted + c[i, 0] * residual
            rate = state[i, 1] + c[i, 1] * residual
            state[i, 1] = rate
        measured_q[i] = value
        measured_v[i] = rate


@njit(cache=True)
def _sense_rows(
    k: int,
    q: np.ndarray,
    v: np.ndarray,
    parameters: tuple[Any, ...],
    state: np.ndarray,
    noise: np.ndarray,
    measured_q: np.ndarray,
    measured_v: np.ndarray,
) -> None:
    """:func:`sense_row` for every run: q, v and the outputs (B, n), the state
    (B, n, :data:`STATE`); noise (B, 2, n)."""
    for b in range(q.shape[0]):
        sense_row(k, q[b], v[b], parameters, state[b], noise[b], measured_q[b], measured_v[b])


#: :func:`sense_row`'s parameters for ideal sensing (of the same types; not read: the compiled
#: loop skips the sensors).
IDEAL_PARAMETERS = (
    False, -1.0, np.zeros(0), np.zeros(0), MEASURED, np.zeros((0, COEFFICIENTS)), 1.0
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
        resolution = -1.0 if counts is None else 2.0 * math.pi / counts  # Δ [rad]
        #: The estimator's coefficients per joint, (n, COEFFICIENTS) (see :func:`sense_row`).
        self.coefficients = _coefficients(sensing, n, float(period), sigma_q, resolution)
        self._parameters = (
            self.noisy,
            resolution,
            sigma_q,
            sigma_v,
            _ESTIMATORS[sensing.velocity],
            self.coefficients,
            float(period),
        )
        self.state = np.zeros((batch, n, STATE))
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
        """(parameters, state, measured_q, measured_v), as :func:`sense_row` takes them (the
        state ``(B, n, STATE)`` and the outputs ``(B, n)``, shared with :meth:`measure`)."""
        return (self._parameters, self.state, self.q, self.v)

    def measure(self, k: int, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_m, q̇_m) at sample ``k`` from the true (q, q̇), each ``(B, n)``."""
        noise = self.noise_block(k // _BLOCK)[:, k % _BLOCK]
        _sense_rows(k, q, v, self._parameters, self.state, noise, self.q, self.v)
        return self.q, self.v


def _coefficients(
    sensing: Sensing, n: int, period: float, sigma_q: np.ndarray, resolution: float
) -> np.ndarray:
    """The estimator's coefficients per joint, (n, COEFFICIENTS), for T_c = ``period`` [s]
    (see :func:`sense_row`)."""
    coefficients = np.zeros((n, COEFFICIENTS))
    if sensing.velocity == "difference":
        coefficients[:, 0] = (
            -1.0
            if sensing.cutoff_hz is None
            else 1.0 - math.exp(-2.0 * math.pi * sensing.cutoff_hz * period)
        )
    elif sensing.velocity == "filtered":
        assert sensing.cutoff_hz is not None  # checked by Sensing
        nyquist = 0.5 / period
        if sensing.cutoff_hz >= nyquist:
            raise SimulationError(
                f"expected a cut-off below the Nyquist frequency 1 / (2 T_c) = {nyquist:g} Hz, "
                f"got {sensing.cutoff_hz!r}",
                field="sensing.cutoff_hz",
            )
        damping = DEFAULT_DAMPING if sensing.damping is None else sensing.damping
        b, a = filtered_derivative(sensing.cutoff_hz, damping, period)
        coefficients[:] = [*b, *a[1:]]
    elif sensing.velocity == "alpha-beta":
        assert sensing.alpha is not None  # checked by Sensing
        assert sensing.beta is not None
        coefficients[:, 0], coefficients[:, 1] = sensing.alpha, sensing.beta / period
    elif sensing.velocity == "kalman":
        assert sensing.acceleration_noise is not None  # checked by Sensing
        sigma_a = _per_joint(sensing.acceleration_noise, n, "sensing.acceleration_noise")
        quantisation = resolution**2 / 12.0 if resolution > 0.0 else 0.0
        sigma_m = np.sqrt(sigma_q**2 + quantisation)
        for i in range(n):
            alpha, beta = kalman_gains(sigma_a[i] * period**2 / sigma_m[i])
            coefficients[i, :2] = alpha, beta / period
    return coefficients


def _per_joint(values: float | tuple[float, ...], n: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 0:
        return np.full(n, float(array))
    if array.shape != (n,):
        raise SimulationError(
            f"expected one number or {n} (one per joint), got {array.tolist()}", field=name
        )
    return array
