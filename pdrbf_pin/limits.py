"""What a run asked of the arm against its URDF limits: effort, joint range, joint speed.

With saturation on, the plant never receives more than the effort limit (the report then
says how often the actuators were saturated); with it off, the report says by how much the
controller's torque exceeded the limit. Joint positions and velocities are not limited by the
simulation (no joint stops): their violations are reported (first time, joint, how far).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .model import ArmModel
from .simulation import RunResult


@dataclass(frozen=True)
class LimitViolation:
    """The worst excess of one joint over one limit.

    Attributes:
        joint: Joint name.
        limit: The limit (N·m, rad or rad/s).
        peak: The largest |value| (or, for positions, the farthest value outside the range).
        excess: peak - limit, in the limit's unit; ``ratio``: peak / limit (effort, speed).
        first_time_s: When the limit was first exceeded [s].
        fraction: Share of the samples beyond the limit.
    """

    joint: str
    limit: float
    peak: float
    excess: float
    ratio: float | None
    first_time_s: float
    fraction: float


@dataclass(frozen=True)
class LimitReport:
    """A run's limit violations (empty lists: none), and whether the torque was saturated."""

    saturated: bool
    effort: list[LimitViolation]
    position: list[LimitViolation]
    velocity: list[LimitViolation]

    def to_dict(self) -> dict[str, Any]:
        return {
            "saturated": self.saturated,
            "effort": [asdict(item) for item in self.effort],
            "position": [asdict(item) for item in self.position],
            "velocity": [asdict(item) for item in self.velocity],
        }

    def lines(self) -> list[str]:
        """One line per violation, for summaries."""
        out = []
        word = "saturated at" if self.saturated else "exceeded"
        for item in self.effort:
            out.append(
                f"torque {word} the {item.limit:g} N·m limit of {item.joint} from "
                f"t = {item.first_time_s:.3g} s ({100 * item.fraction:.1f} % of samples; "
                f"demand peak {item.peak:.4g} N·m, {item.ratio:.2f}× the limit)"
            )
        for item in self.position:
            out.append(
                f"{item.joint} left its range from t = {item.first_time_s:.3g} s, by up to "
                f"{item.excess:.3g} rad ({100 * item.fraction:.1f} % of samples)"
            )
        for item in self.velocity:
            out.append(
                f"{item.joint} exceeded its {item.limit:g} rad/s speed limit from "
                f"t = {item.first_time_s:.3g} s (peak {item.peak:.4g} rad/s)"
            )
        return out


def _excess(
    t: np.ndarray, values: np.ndarray, limit: float, joint: str, lower: float | None = None
) -> LimitViolation | None:
    """The violation of |values| ≤ limit (or lower ≤ values ≤ limit), if any."""
    finite = np.isfinite(values)
    if lower is None:
        beyond = finite & (np.abs(values) > limit)
        peak = float(np.abs(values[finite]).max()) if finite.any() else 0.0
        excess, ratio = peak - limit, peak / limit
    else:
        beyond = finite & ((values > limit) | (values < lower))
        high = float(values[finite].max() - limit) if finite.any() else 0.0
        low = float(lower - values[finite].min()) if finite.any() else 0.0
        excess, ratio = max(high, low), None
        peak = limit + high if high >= low else lower - low
    if not beyond.any():
        return None
    first = int(np.argmax(beyond))
    return LimitViolation(joint, limit, peak, excess, ratio, float(t[first]), float(beyond.mean()))


def limit_report(run: RunResult, plant: ArmModel) -> LimitReport:
    """The limit violations of ``run`` on ``plant`` (URDF limits; +inf or 0: none)."""
    names = plant.joint_names
    effort_limits = (
        run.effort_limit
        if run.effort_limit is not None
        else np.array(plant.model.effortLimit, dtype=float)
    )
    effort = []
    for j, name in enumerate(names):
        limit = float(effort_limits[j])
        if np.isfinite(limit) and limit > 0.0:
            item = _excess(run.t, run.tau[:, j], limit, name)
            if item is not None:
                effort.append(item)
    position = []
    lower, upper = plant.lower_limits, plant.upper_limits
    for j, name in enumerate(names):
        if np.isfinite(lower[j]) and np.isfinite(upper[j]) and upper[j] > lower[j]:
            item = _excess(run.t, run.q[:, j], float(upper[j]), name, float(lower[j]))
            if item is not None:
                position.append(item)
    velocity = []
    speeds = np.array(plant.model.velocityLimit, dtype=float)
    for j, name in enumerate(names):
        if np.isfinite(speeds[j]) and speeds[j] > 0.0:
            item = _excess(run.t, run.v[:, j], float(speeds[j]), name)
            if item is not None:
                velocity.append(item)
    return LimitReport(run.tau_applied is not None, effort, position, velocity)


@dataclass(frozen=True)
class ReferenceDemand:
    """The worst instant at which a desired trajectory asks a joint for more than a limit.

    Attributes:
        joint: Joint name.
        quantity: ``"position"`` [rad], ``"velocity"`` [rad/s] or ``"torque"`` [N·m].
        value: What the reference needs there (signed for a position, else |value|).
        time_s: When [s].
        limit: The speed or effort limit; for a position, the range's upper end.
        lower: For a position, the range's lower end; else ``None``.
    """

    joint: str
    quantity: str
    value: float
    time_s: float
    limit: float
    lower: float | None = None

    def line(self) -> str:
        """``reference needs 351 N·m at joint 'shoulder_lift' at t = 1.20 s; its limit is
        150 N·m``."""
        where = f"at joint {self.joint!r} at t = {self.time_s:.2f} s"
        if self.lower is not None:
            return (
                f"reference needs {self.value:.3g} rad {where}; its range is "
                f"[{self.lower:.3g}, {self.limit:.3g}] rad"
            )
        unit = "rad/s" if self.quantity == "velocity" else "N·m"
        return (
            f"reference needs {self.value:.3g} {unit} {where}; its limit is {self.limit:g} {unit}"
        )


def reference_demands(
    times: np.ndarray,
    trajectory: tuple[np.ndarray, np.ndarray, np.ndarray],
    plant: ArmModel,
    nominal: ArmModel,
    effort_limits: np.ndarray,
) -> list[ReferenceDemand]:
    """What the desired trajectory (q_d, q̇_d, q̈_d), each ``(T, n)`` at ``times`` ``(T,)``
    [s], needs beyond the plant URDF's position range and speed limits and beyond
    ``effort_limits`` [N·m] ``(n,)`` (+inf: none): the torque is the nominal model's inverse
    dynamics, RNEA + B q̇ (:meth:`ArmModel.inverse_dynamics`). One item per violated joint
    and quantity, at its worst instant: positions, then speeds, then torques, each in joint
    order."""
    q_d, v_d, a_d = trajectory
    names = plant.joint_names
    out: list[ReferenceDemand] = []
    lower, upper = plant.lower_limits, plant.upper_limits
    for j, name in enumerate(names):
        if np.isfinite(lower[j]) and np.isfinite(upper[j]) and upper[j] > lower[j]:
            beyond = np.maximum(q_d[:, j] - upper[j], lower[j] - q_d[:, j])
            worst = int(np.argmax(beyond))
            if beyond[worst] > 0.0:
                out.append(
                    ReferenceDemand(
                        name, "position", float(q_d[worst, j]), float(times[worst]),
                        float(upper[j]), float(lower[j]),
                    )
                )  # fmt: skip
    torque = np.array(
        [nominal.inverse_dynamics(*sample) for sample in zip(q_d, v_d, a_d, strict=True)]
    )
    speeds = np.array(plant.model.velocityLimit, dtype=float)
    for quantity, values, limits in (("velocity", v_d, speeds), ("torque", torque, effort_limits)):
        for j, name in enumerate(names):
            limit = float(limits[j])
            if not (np.isfinite(limit) and limit > 0.0):
                continue
            worst = int(np.argmax(np.abs(values[:, j])))
            if abs(values[worst, j]) > limit:
                out.append(
                    ReferenceDemand(
                        name, quantity, float(abs(values[worst, j])), float(times[worst]), limit
                    )
                )
    return out
