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
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .errors import ConfigError
from .simulation import SimulationResult

AGGREGATIONS = ("sum", "mean", "norm")
#: Settling band, as a fraction of the step amplitude.
SETTLING_BAND = 0.02


def _trapezoid(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """∫ values dt along axis 0 by the trapezoidal rule."""
    return np.asarray(np.trapezoid(values, t, axis=0))


@dataclass(frozen=True)
class JointMetrics:
    """Indices of one joint. Units: ITAE rad·s², ISE rad²·s, IAE rad·s, RMSE rad."""

    itae: float
    ise: float
    iae: float
    rmse: float
    settling_time_s: float | None = None
    overshoot_pct: float | None = None


@dataclass(frozen=True)
class AggregateMetrics:
    """Indices aggregated over joints (see the module docstring for ``aggregation``)."""

    itae: float
    ise: float
    iae: float
    rmse: float
    aggregation: str


@dataclass(frozen=True)
class Metrics:
    """Per-joint and aggregate indices of one run."""

    joints: tuple[JointMetrics, ...]
    aggregate: AggregateMetrics
    duration: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "aggregate": asdict(self.aggregate),
            "joints": [asdict(joint) for joint in self.joints],
            "duration": self.duration,
        }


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


def aggregate_indices(
    t: np.ndarray, error: np.ndarray, aggregation: str = "sum"
) -> AggregateMetrics:
    """ITAE, ISE, IAE, RMSE over all joints, aggregated as ``aggregation``."""
    if aggregation not in AGGREGATIONS:
        raise ConfigError(
            f"unknown aggregation {aggregation!r}; expected one of {AGGREGATIONS}",
            field="aggregation",
        )
    duration = float(t[-1] - t[0])
    if aggregation == "norm":
        norm = np.linalg.norm(error, axis=1)
        ise = float(_trapezoid(norm**2, t))
        itae = float(_trapezoid(t * norm, t))
        iae = float(_trapezoid(norm, t))
    else:
        per_joint = integral_indices(t, error)
        reduce = np.sum if aggregation == "sum" else np.mean
        itae, ise, iae = (float(reduce(per_joint[key])) for key in ("itae", "ise", "iae"))
    return AggregateMetrics(itae, ise, iae, math.sqrt(ise / duration), aggregation)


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
    result: SimulationResult,
    *,
    aggregation: str = "sum",
    step_instants: np.ndarray | None = None,
) -> Metrics:
    """All indices of ``result``; settling/overshoot only where ``step_instants`` are given."""
    t, error = result.t, result.error
    per_joint = integral_indices(t, error)
    steps = (
        step_response(t, result.q, result.q_d, step_instants)
        if step_instants is not None
        else [(None, None)] * result.n
    )
    joints = tuple(
        JointMetrics(
            itae=float(per_joint["itae"][j]),
            ise=float(per_joint["ise"][j]),
            iae=float(per_joint["iae"][j]),
            rmse=float(per_joint["rmse"][j]),
            settling_time_s=steps[j][0],
            overshoot_pct=steps[j][1],
        )
        for j in range(result.n)
    )
    return Metrics(joints, aggregate_indices(t, error, aggregation), float(t[-1] - t[0]))
