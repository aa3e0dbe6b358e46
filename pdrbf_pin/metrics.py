"""Performance indices of a run: ITAE, ISE, IAE, RMSE (eqs. 37-40), settling time, overshoot.

Quadrature. Integrals over [0, T] use the trapezoidal rule on the control-rate samples
(the logged t_k = k·T_c, k = 0 … N). A step's discontinuity costs the rule O(T_c·A).

Aggregation over joints (the paper prints one number per controller). ``sum`` (default):
ITAE = Σ_j ITAE_j, ISE = Σ_j ISE_j = ∫‖e‖² dt, IAE = Σ_j IAE_j, RMSE = √(ISE / T). ``mean``:
the mean over joints of ITAE, ISE, IAE, and RMSE = √(ISE_mean / T). ``norm``: ITAE = ∫ t‖e‖ dt,
IAE = ∫‖e‖ dt, ISE = ∫‖e‖² dt, RMSE = √(ISE / T). In all three RMSE² · T = ISE, which the
paper's tables satisfy. ``sum`` is the one that reproduces Table 4 best (docs/paper-notes.md,
``pdrbf fit-steps``).

Settling time (steps only). For joint j with a step at s_j to the target r_j = q_d,j(s_j), the
window runs from s_j to the next step instant of any joint (or T). The settling time is the
first time after which |q_j - r_j| stays ≤ 2 % of |A_j| until the window ends, measured from
s_j; ``None`` when the joint has not settled by then.

Overshoot (steps only): 100 · max(0, max over the window of (q_j - r_j)·sign(A_j)) / |A_j| [%].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from .errors import ConfigError

if TYPE_CHECKING:
    from .simulation import RunResult

AGGREGATIONS = ("sum", "mean", "norm")
#: Settling band, as a fraction of the step amplitude.
SETTLING_BAND = 0.02


def _trapezoid(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """∫ values dt along axis 0 by the trapezoidal rule."""
    return np.asarray(np.trapezoid(values, t, axis=0))


# slots: a sweep's batch makes n + 3 of these per run; without a __dict__ each is one object
# for the garbage collector to visit, not two.
@dataclass(frozen=True, slots=True)
class JointMetrics:
    """Indices of one joint. Units: ITAE rad·s², ISE rad²·s, IAE rad·s, RMSE rad."""

    itae: float
    ise: float
    iae: float
    rmse: float
    settling_time_s: float | None = None
    overshoot_pct: float | None = None


@dataclass(frozen=True, slots=True)
class AggregateMetrics:
    """Indices aggregated over joints (see the module docstring for ``aggregation``)."""

    itae: float
    ise: float
    iae: float
    rmse: float
    aggregation: str
    effort: float | None = None  # ∫ Σ_j τ_j² dt [N²·m²·s], the controller's torque
    torque_excess: float | None = None  # ∫ Σ_j max(0, |τ_j| - τmax_j)² dt [N²·m²·s]
    speed_excess: float | None = None  # ∫ Σ_j max(0, |q̇_j| - q̇max_j)² dt [rad²/s]
    range_excess: float | None = None  # ∫ Σ_j (q_j outside [lower_j, upper_j])² dt [rad²·s]


def divergence_note(diverged_at: float | None, reason: str | None) -> str:
    """How a diverged run is shown in every table, figure title and summary:
    ``diverged at t = 0.412 s (|q̇| = 101 rad/s exceeds max_speed 100 rad/s)``."""
    when = "?" if diverged_at is None else f"{diverged_at:.4g}"
    return f"diverged at t = {when} s ({reason or 'unknown reason'})"


@dataclass(frozen=True, slots=True)
class Metrics:
    """Per-joint and aggregate indices of one run.

    A run that diverged is not a result: ``diverged`` is set, with ``diverged_at`` [s] and
    ``reason``. Its indices are still those of the samples before it stopped (so that the
    streamed and the logged computations stay comparable), but everything the toolkit writes
    shows it as diverged: :meth:`to_dict` gives ``null`` for every index, :meth:`index`
    gives ``None``, and tables print :attr:`note` instead of numbers.
    """

    joints: tuple[JointMetrics, ...]
    aggregate: AggregateMetrics
    duration: float
    diverged: bool = False
    diverged_at: float | None = None
    reason: str | None = None

    @property
    def note(self) -> str | None:
        """``"diverged at t = … s (reason)"`` for a diverged run, else ``None``."""
        return divergence_note(self.diverged_at, self.reason) if self.diverged else None

    def index(self, key: str) -> float | None:
        """Aggregate index ``key`` (``itae``, ``ise``, ``iae``, ``rmse``, ...); ``None`` if
        the run diverged (or the index was not computed)."""
        value = None if self.diverged else getattr(self.aggregate, key)
        return None if value is None else float(value)

    def with_divergence(self, diverged_at: float | None, reason: str | None) -> Metrics:
        """These indices marked as those of a run that diverged at ``diverged_at`` [s]."""
        return replace(self, diverged=True, diverged_at=diverged_at, reason=reason)

    def to_dict(self) -> dict[str, Any]:
        aggregate = asdict(self.aggregate)
        joints = [asdict(joint) for joint in self.joints]
        if self.diverged:
            for entry in (aggregate, *joints):
                for key in entry:
                    if key != "aggregation":
                        entry[key] = None
        return {
            "aggregate": aggregate,
            "joints": joints,
            "duration": self.duration,
            "diverged": self.diverged,
            "diverged_at": self.diverged_at,
            "reason": self.reason,
        }


def mark_divergence(
    metrics: Sequence[Metrics],
    t: np.ndarray,
    last: np.ndarray,
    reasons: Sequence[str | None],
) -> list[Metrics]:
    """``metrics`` of B runs with each diverged run marked (``reasons[b]`` not ``None``; it
    stopped at ``t[last[b]]``), as :class:`~pdrbf_pin.simulation.SimulationResult` holds them."""
    return [
        item
        if reason is None or item.diverged
        else item.with_divergence(float(t[int(stop)]), reason)
        for item, stop, reason in zip(metrics, last, reasons, strict=True)
    ]


def integral_indices(t: np.ndarray, error: np.ndarray) -> dict[str, np.ndarray]:
    """Per-joint ITAE, ISE, IAE, RMSE of an error ``(K, n)`` sampled at ``t`` ``(K,)``."""
    absolute = np.abs(error)
    duration = float(t[-1] - t[0])
    ise = _trapezoid(error**2, t)
    return {
        "itae": _trapezoid(t[:, None] * absolute, t),
        "ise": ise,
        "iae": _trapezoid(absolute, t),
        "rmse": np.sqrt(ise / duration),
    }


def check_aggregation(aggregation: str) -> None:
    """Raise a :class:`ConfigError` unless ``aggregation`` is one of :data:`AGGREGATIONS`."""
    if aggregation not in AGGREGATIONS:
        raise ConfigError(
            f"unknown aggregation {aggregation!r}; expected one of {AGGREGATIONS}",
            field="aggregation",
        )


def _aggregate_rows(
    per_joint: np.ndarray, norms: np.ndarray, durations: np.ndarray, aggregation: str
) -> np.ndarray:
    """``(B, 4)`` ITAE, ISE, IAE, RMSE of B runs, aggregated over the joints.

    Args:
        per_joint: ``(B, n, 3)`` each joint's ∫t|e|, ∫e², ∫|e| (the order of ``_INTEGRALS``).
        norms: ``(B, 3)`` ∫t‖e‖, ∫‖e‖², ∫‖e‖ (for ``aggregation = "norm"``).
        durations: ``(B,)`` each run's length [s] (RMSE = √(ISE / duration)).
        aggregation: One of :data:`AGGREGATIONS`.
    """
    if aggregation == "norm":
        values = norms
    elif aggregation == "sum":
        values = per_joint.sum(axis=1)
    else:
        values = per_joint.mean(axis=1)
    return np.column_stack([values, np.sqrt(values[:, 1] / durations)])


def aggregate_indices(
    t: np.ndarray, error: np.ndarray, aggregation: str = "sum"
) -> AggregateMetrics:
    """ITAE, ISE, IAE, RMSE over all joints, aggregated as ``aggregation``."""
    check_aggregation(aggregation)
    duration = float(t[-1] - t[0])
    norm = np.linalg.norm(error, axis=1)
    norms = np.array([[_trapezoid(t * norm, t), _trapezoid(norm**2, t), _trapezoid(norm, t)]])
    per_joint = integral_indices(t, error)
    integrals = np.stack([per_joint[key] for key in _INTEGRALS], axis=-1)[None]
    itae, ise, iae, rmse = _aggregate_rows(integrals, norms, np.array([duration]), aggregation)[0]
    return AggregateMetrics(float(itae), float(ise), float(iae), float(rmse), aggregation)


def step_response(
    t: np.ndarray, q: np.ndarray, q_d: np.ndarray, step_instants: np.ndarray
) -> list[tuple[float | None, float | None]]:
    """(settling time [s], overshoot [%]) per joint; (None, None) where a joint has no step."""
    out: list[tuple[float | None, float | None]] = []
    instants = np.asarray(step_instants, dtype=float)
    for joint, start in enumerate(instants):
        if not math.isfinite(start):
            out.append((None, None))
            continue
        later = instants[np.isfinite(instants) & (instants > start)]
        end = float(later.min()) if later.size else float(t[-1]) + 1.0
        window = (t >= start) & (t < end)
        if not window.any():
            out.append((None, None))
            continue
        first = int(np.argmax(window))
        before = q_d[first - 1, joint] if first > 0 else q[0, joint]
        target = q_d[first, joint]
        amplitude = target - before
        if amplitude == 0.0:
            out.append((None, None))
            continue
        deviation = q[window, joint] - target
        times = t[window]
        outside = np.abs(deviation) > SETTLING_BAND * abs(amplitude)
        if not outside.any():
            settling: float | None = 0.0
        elif outside[-1]:
            settling = None
        else:
            last_outside = int(np.nonzero(outside)[0][-1])
            settling = float(times[last_outside + 1] - start)
        peak = float((deviation * np.sign(amplitude)).max())
        overshoot = 100.0 * max(0.0, peak) / abs(float(amplitude))
        out.append((settling, overshoot))
    return out


def compute_metrics(
    result: RunResult,
    *,
    aggregation: str = "sum",
    step_instants: np.ndarray | None = None,
) -> Metrics:
    """All indices of ``result``; settling/overshoot only where ``step_instants`` are given."""
    t, error = result.t, result.error
    per_joint = integral_indices(t, error)
    steps: list[tuple[float | None, float | None]] = (
        step_response(t, result.q, result.q_d, step_instants)
        if step_instants is not None
        else [(None, None)] * result.n
    )
    joints = _joints(per_joint, steps)
    aggregate = aggregate_indices(t, error, aggregation)
    if result.tau is not None:
        effort, excess = torque_indices(t, result.tau, result.effort_limit)
        aggregate = replace(aggregate, effort=effort, torque_excess=excess)
    if result.speed_limit is not None and result.position_range is not None:
        speed, outside = limit_indices(
            t, result.q, result.v, result.speed_limit, result.position_range
        )
        aggregate = replace(aggregate, speed_excess=speed, range_excess=outside)
    return Metrics(
        joints,
        aggregate,
        float(t[-1] - t[0]),
        diverged=bool(result.diverged),
        diverged_at=result.diverged_at,
        reason=result.reason,
    )


def torque_indices(
    t: np.ndarray, tau: np.ndarray, limits: np.ndarray | None
) -> tuple[float, float]:
    """(∫ Σ τ_j² dt, ∫ Σ max(0, |τ_j| - τmax_j)² dt) of a torque ``(K, n)`` [N·m] sampled at
    ``t``; ``limits`` ``(n,)`` [N·m] (+inf or ``None``: none). The second penalises what the
    actuators cannot give (tuning's torque-aware objectives)."""
    bound = np.full(tau.shape[1], np.inf) if limits is None else np.asarray(limits, float)
    over = np.maximum(np.abs(tau) - bound, 0.0)
    return (
        float(_trapezoid(np.sum(tau * tau, axis=1), t)),
        float(_trapezoid(np.sum(over * over, axis=1), t)),
    )


def limit_indices(
    t: np.ndarray, q: np.ndarray, v: np.ndarray, speeds: np.ndarray, position_range: np.ndarray
) -> tuple[float, float]:
    """(∫ Σ max(0, |q̇_j| - q̇max_j)² dt [rad²/s], ∫ Σ d_j² dt [rad²·s]) of positions ``q`` and
    velocities ``v`` ``(K, n)`` sampled at ``t``, with d_j how far q_j lies outside
    [lower_j, upper_j]: the excess over the URDF's speed limits ``speeds`` [rad/s] ``(n,)``
    and position ranges ``position_range`` [rad] ``(2, n)`` (+inf, ±inf: none; see
    :attr:`~pdrbf_pin.model.ArmModel.speed_limits`), as tuning's objectives weigh them."""
    lower, upper = np.asarray(position_range, float)
    over = np.maximum(np.abs(v) - np.asarray(speeds, float), 0.0)
    outside = np.maximum(q - upper, 0.0) + np.maximum(lower - q, 0.0)
    return (
        float(_trapezoid(np.sum(over * over, axis=1), t)),
        float(_trapezoid(np.sum(outside * outside, axis=1), t)),
    )


#: The share of a run, at its end, over which :func:`weight_drift` measures the growth of ‖W‖.
DRIFT_WINDOW = 0.5


def weight_norm(result: RunResult) -> np.ndarray | None:
    """‖W(t)‖_F [N·m] ``(K,)`` of a learning run's logged weights (``signals["weights"]``,
    output weights of the RBF network: N·m per unit of the dimensionless basis); ``None``:
    the run logs no weights."""
    if "weights" not in result.signals:
        return None
    return np.asarray(np.linalg.norm(result.signals["weights"].reshape(len(result.t), -1), axis=1))


@dataclass(frozen=True)
class WeightDrift:
    """How ‖W(t)‖_F of a learning run ends: the numbers behind "the weights drift".

    Attributes:
        final: ‖W(T)‖_F at the last sample [N·m].
        peak: max over the run of ‖W(t)‖_F [N·m].
        rate: least-squares slope of ‖W(t)‖_F over the last :data:`DRIFT_WINDOW` of the run
            [N·m/s]: near 0 when the weights stay bounded, positive while they drift.
    """

    final: float
    peak: float
    rate: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def weight_drift(result: RunResult, window: float = DRIFT_WINDOW) -> WeightDrift | None:
    """The :class:`WeightDrift` of ``result`` from its logged weights (``None``: it logs
    none, or has fewer than two samples in the window); ``window``: the share of the run, at
    its end, over which the slope is fitted."""
    norm = weight_norm(result)
    if norm is None or norm.size < 2:
        return None
    t = np.asarray(result.t, dtype=float)
    late = (t >= t[-1] - window * (t[-1] - t[0])) & np.isfinite(norm)
    if int(late.sum()) < 2:
        return None
    rate = float(np.polyfit(t[late], norm[late], 1)[0])
    return WeightDrift(final=float(norm[-1]), peak=float(np.nanmax(norm)), rate=rate)


def _joints(
    per_joint: dict[str, np.ndarray], steps: list[tuple[float | None, float | None]]
) -> tuple[JointMetrics, ...]:
    """Per-joint indices from the integrals and each joint's (settling, overshoot)."""
    return tuple(
        JointMetrics(
            itae=float(per_joint["itae"][j]),
            ise=float(per_joint["ise"][j]),
            iae=float(per_joint["iae"][j]),
            rmse=float(per_joint["rmse"][j]),
            settling_time_s=settling,
            overshoot_pct=overshoot,
        )
        for j, (settling, overshoot) in enumerate(steps)
    )


# ---------------------------------------------------------------------------- streamed

#: Streamed integrals, in this order along the last axis: ∫t|e|, ∫e², ∫|e| (per joint), or
#: ∫t‖e‖, ∫‖e‖², ∫‖e‖ (norm).
_INTEGRALS = ("itae", "ise", "iae")


@njit(cache=True, inline="always")
def _add(
    total: np.ndarray, compensation: np.ndarray, index: tuple[int, ...], value: float
) -> None:
    """Neumaier-compensated total[index] += value."""
    t = total[index] + value
    if abs(total[index]) >= abs(value):
        compensation[index] += (total[index] - t) + value
    else:
        compensation[index] += (value - t) + total[index]
    total[index] = t


@njit(cache=True, inline="always")
def stream_sample(
    k: int,
    t_k: float,
    dt: float,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    tau: np.ndarray,
    limits: np.ndarray,
    rows: np.ndarray,
    state: tuple[np.ndarray, ...],
) -> None:
    """Add sample k (time t_k, dt = t_k - t_(k-1)) of the rows listed in ``rows``; ``state``
    is :meth:`MetricsStream.kernel_state`."""
    (
        previous,
        previous_norm,
        totals,
        compensations,
        norm_totals,
        norm_compensations,
        first,
        end,
        target,
        band,
        sign,
        seen,
        any_outside,
        last_outside,
        last_is_outside,
        peak,
        penalty_previous,
        penalty_totals,
        penalty_compensations,
        speed_limits,
        lower,
        upper,
    ) = state
    n = q.shape[1]
    for r in range(rows.shape[0]):
        b = rows[r]
        effort, excess, speeding, outside = 0.0, 0.0, 0.0, 0.0
        for j in range(n):
            effort += tau[b, j] * tau[b, j]
            over = abs(tau[b, j]) - limits[b, j]
            if over > 0.0:
                excess += over * over
            over = abs(v[b, j]) - speed_limits[b, j]
            if over > 0.0:
                speeding += over * over
            beyond = max(q[b, j] - upper[b, j], 0.0) + max(lower[b, j] - q[b, j], 0.0)
            outside += beyond * beyond
        penalty_values = (effort, excess, speeding, outside)
        for i in range(4):
            if k > 0:
                term = dt * (penalty_values[i] + penalty_previous[b, i]) / 2.0
                _add(penalty_totals, penalty_compensations, (b, i), term)
            penalty_previous[b, i] = penalty_values[i]
        squared = 0.0
        for j in range(n):
            error = q_d[j] - q[b, j]
            absolute = abs(error)
            values = (t_k * absolute, error * error, absolute)
            for i in range(3):
                if k > 0:
                    term = dt * (values[i] + previous[b, j, i]) / 2.0
                    _add(totals, compensations, (b, j, i), term)
                previous[b, j, i] = values[i]
            squared += error * error
            if first[j] <= k < end[j]:
                deviation = q[b, j] - target[j]
                outside = abs(deviation) > band[b, j]
                seen[b, j] = True
                last_is_outside[b, j] = outside
                if outside:
                    any_outside[b, j] = True
                    last_outside[b, j] = k
                signed = deviation * sign[b, j]
                if signed > peak[b, j]:
                    peak[b, j] = signed
        norm = math.sqrt(squared)
        norm_values = (t_k * norm, norm * norm, norm)
        for i in range(3):
            if k > 0:
                term = dt * (norm_values[i] + previous_norm[b, i]) / 2.0
                _add(norm_totals, norm_compensations, (b, i), term)
            previous_norm[b, i] = norm_values[i]


class MetricsStream:
    """The indices of B runs accumulated sample by sample, without keeping the trajectories.

    Equal to :func:`compute_metrics` of each run's full log (to round-off: the sums here are
    compensated, numpy's are pairwise), including runs cut short by divergence.

    Args:
        t: The sample times [s], ``(K,)``.
        q_d: The reference at the samples, ``(K, n)``.
        q0: The runs' initial positions [rad], ``(n,)`` or ``(B, n)`` (the "before" value of
            a step at t = 0, hence each run's step amplitude).
        batch: Number of runs B.
        step_instants: Per joint, the step's start [s] (NaN: no step), as
            :meth:`~pdrbf_pin.references.Reference.step_instants`.
        aggregation: As :func:`aggregate_indices`.
        limits: Each run's effort limits [N·m] ``(B, n)`` for the torque excess (+inf: none).
        speed_limits: Each run's speed limits [rad/s] ``(B, n)`` for the speed excess (+inf:
            none).
        position_range: Each run's joint ranges [rad] ``(B, 2, n)`` (lower, upper) for the
            range excess (±inf: none).
    """

    def __init__(
        self,
        t: np.ndarray,
        q_d: np.ndarray,
        q0: np.ndarray,
        batch: int,
        step_instants: np.ndarray | None,
        aggregation: str = "sum",
        limits: np.ndarray | None = None,
        speed_limits: np.ndarray | None = None,
        position_range: np.ndarray | None = None,
    ):
        check_aggregation(aggregation)
        self.t, self.aggregation, self.batch = t, aggregation, batch
        n = q_d.shape[1]
        self.n = n
        self._q_d = q_d
        self._previous = np.zeros((batch, n, 3))
        self._previous_norm = np.zeros((batch, 3))
        self._totals, self._compensations = np.zeros((batch, n, 3)), np.zeros((batch, n, 3))
        self._norm_totals = np.zeros((batch, 3))
        self._norm_compensations = np.zeros((batch, 3))
        count = t.shape[0]
        self._first = np.full(n, count, dtype=np.int64)
        self._end = np.full(n, count, dtype=np.int64)
        self._target = np.zeros(n)
        # Per run: a step at t = 0 starts from each run's own q0.
        self._band, self._sign = np.zeros((batch, n)), np.zeros((batch, n))
        self._steps = np.zeros(n, dtype=bool)
        self._amplitude = np.zeros((batch, n))
        starts = np.broadcast_to(np.asarray(q0, dtype=float), (batch, n))
        self._start = np.full(n, np.nan)
        instants = (
            np.full(n, np.nan) if step_instants is None else np.asarray(step_instants, float)
        )
        for joint, start in enumerate(instants):
            if not math.isfinite(start):
                continue
            later = instants[np.isfinite(instants) & (instants > start)]
            window = (t >= start) & ((t < later.min()) if later.size else True)
            if not window.any():
                continue
            first = int(np.argmax(window))
            before = q_d[first - 1, joint] if first > 0 else starts[:, joint]
            amplitude = q_d[first, joint] - before
            if not np.any(amplitude):
                continue
            self._steps[joint] = True
            self._first[joint] = first
            self._end[joint] = first + int(window[first:].sum())
            self._target[joint] = q_d[first, joint]
            self._band[:, joint] = SETTLING_BAND * np.abs(amplitude)
            self._sign[:, joint] = np.sign(amplitude)
            self._amplitude[:, joint] = amplitude
            self._start[joint] = start
        self._seen = np.zeros((batch, n), dtype=bool)
        self._any_outside = np.zeros((batch, n), dtype=bool)
        self._last_outside = np.zeros((batch, n), dtype=np.int64)
        self._last_is_outside = np.zeros((batch, n), dtype=bool)
        self._peak = np.full((batch, n), -np.inf)
        self._all_rows = np.arange(batch, dtype=np.int64)
        self._limits = (
            np.full((batch, n), np.inf) if limits is None else np.ascontiguousarray(limits, float)
        )
        self._speed_limits = (
            np.full((batch, n), np.inf)
            if speed_limits is None
            else np.ascontiguousarray(speed_limits, float)
        )
        ranges = np.array([[-np.inf], [np.inf]]) if position_range is None else position_range
        ranges = np.broadcast_to(np.asarray(ranges, float), (batch, 2, n))
        self._lower = np.ascontiguousarray(ranges[:, 0])
        self._upper = np.ascontiguousarray(ranges[:, 1])
        # Effort, torque excess, speed excess, range excess (the order of AggregateMetrics).
        self._penalty_previous = np.zeros((batch, 4))
        self._penalty_totals, self._penalty_compensations = (
            np.zeros((batch, 4)),
            np.zeros((batch, 4)),
        )

    def add(
        self,
        k: int,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        rows: np.ndarray | None = None,
    ) -> None:
        """Sample ``k`` of the runs ``rows`` (default all): positions ``q`` [rad], velocities
        ``v`` [rad/s] and the controller's torque ``tau`` [N·m] held from it, each
        ``(B, n)``."""
        dt = float(self.t[k] - self.t[k - 1]) if k > 0 else 0.0
        stream_sample(
            k,
            float(self.t[k]),
            dt,
            q,
            v,
            self._q_d[k],
            tau,
            self._limits,
            self._all_rows if rows is None else rows,
            self.kernel_state(),
        )

    def kernel_state(self) -> tuple[np.ndarray, ...]:
        """The accumulators :func:`stream_sample` updates, in its argument order after
        ``rows`` (the compiled loop calls it with these for each run)."""
        return (
            self._previous,
            self._previous_norm,
            self._totals,
            self._compensations,
            self._norm_totals,
            self._norm_compensations,
            self._first,
            self._end,
            self._target,
            self._band,
            self._sign,
            self._seen,
            self._any_outside,
            self._last_outside,
            self._last_is_outside,
            self._peak,
            self._penalty_previous,
            self._penalty_totals,
            self._penalty_compensations,
            self._speed_limits,
            self._lower,
            self._upper,
        )

    def finish(
        self, last: np.ndarray, reasons: Sequence[str | None] | None = None
    ) -> list[Metrics]:
        """The indices of each run, whose last sample is ``last[b]`` (``(B,)``); runs with a
        ``reasons[b]`` are marked diverged (see :func:`mark_divergence`).

        Computed for all runs at once (a sweep's batches finish thousands of runs), then
        made into one :class:`Metrics` per run."""
        totals = self._totals + self._compensations
        norms = self._norm_totals + self._norm_compensations
        durations = self.t[np.asarray(last)] - self.t[0]
        joint_rmse = np.sqrt(totals[:, :, 1] / durations[:, None])
        # Flat lists, read by offset: a nested tolist() makes B·(n + 1) lists, which the
        # garbage collector then visits (at B = 1024, a large part of this method's cost).
        aggregates = _aggregate_rows(totals, norms, durations, self.aggregation).ravel().tolist()
        penalties = (self._penalty_totals + self._penalty_compensations).ravel().tolist()
        joint_values = np.concatenate([totals, joint_rmse[:, :, None]], axis=-1).ravel().tolist()
        settling, overshoot = self._step_indices()
        n = totals.shape[1]
        out = []
        for b, duration in enumerate(durations.tolist()):
            joints = []
            for j in range(n):
                at = 4 * (b * n + j)
                itae, ise, iae, rmse = joint_values[at : at + 4]
                joints.append(
                    JointMetrics(
                        itae,
                        ise,
                        iae,
                        rmse,
                        settling_time_s=settling[b * n + j],
                        overshoot_pct=overshoot[b * n + j],
                    )
                )
            itae, ise, iae, rmse = aggregates[4 * b : 4 * b + 4]
            effort, excess, speeding, outside = penalties[4 * b : 4 * b + 4]
            aggregate = AggregateMetrics(
                itae,
                ise,
                iae,
                rmse,
                self.aggregation,
                effort=effort,
                torque_excess=excess,
                speed_excess=speeding,
                range_excess=outside,
            )
            out.append(Metrics(tuple(joints), aggregate, duration))
        return out if reasons is None else mark_divergence(out, self.t, last, reasons)

    def _step_indices(self) -> tuple[list[float | None], list[float | None]]:
        """Per run and joint (flat, index b·n + j), the settling time [s] and the overshoot
        [%] (``None``: no step, or it does not settle). A run that starts on the step's target
        has no step (as :func:`compute_metrics` says)."""
        stepped = self._steps[None, :] & self._seen
        amplitude = np.abs(self._amplitude)
        has_step = stepped & (amplitude != 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):  # no step: amplitude 0, masked
            # max(0, peak) as Python's max gives it: +0.0 for a peak of -0.0
            overshoot = 100.0 * np.where(self._peak > 0.0, self._peak, 0.0) / amplitude
        last = np.minimum(self._last_outside + 1, self.t.size - 1)
        settled_at = self.t[last] - self._start[None, :]
        settling = np.where(self._any_outside, settled_at, 0.0)
        settles = has_step & ~(self._any_outside & self._last_is_outside)
        return (
            _masked(settling, settles),
            _masked(overshoot, has_step),
        )


def _masked(values: np.ndarray, keep: np.ndarray) -> list[float | None]:
    """``values`` ``(B, n)`` as one flat list (index b·n + j), ``None`` where ``keep`` is
    false."""
    return [
        value if kept else None
        for value, kept in zip(values.ravel().tolist(), keep.ravel().tolist(), strict=True)
    ]
