"""References made from data: joint waypoints, a table of samples (CSV), an end-effector path.

Each is a piecewise polynomial of scipy.interpolate (:class:`SplineReference`), so q̇_d and
q̈_d are its analytic derivatives, never finite differences. Before its first time q_d holds
its first value, after its last time its last value (q̇_d = q̈_d = 0 there), as Robotics
Toolbox's ``jtraj`` and Drake's ``PiecewisePolynomial`` hold their ends.

* :func:`waypoint_reference`: joint waypoints, each segment a quintic (``jtraj`` per segment:
  the given velocities, zero accelerations at the waypoints; ``BPoly.from_derivatives``) or
  one cubic spline through all of them with stated end conditions (``CubicSpline``).
* :func:`read_samples` and :func:`sample_reference`: a CSV file of ``t, q1..qn`` (optional
  ``qd1..qdn``, ``qdd1..qddn``): a Hermite spline through the given derivatives, else an
  interpolating (``CubicSpline``) or smoothing (``make_smoothing_spline``, a stated λ)
  spline; :func:`samples_csv` writes that format.
* :func:`cartesian_reference`: end-effector waypoints (position, optional orientation) along
  minimum-jerk straight lines (``ctraj``), damped-least-squares IK on Pinocchio's kinematics
  at a fine grid, clamped to the joint limits; the joint samples splined.
"""

from __future__ import annotations

import csv
import functools
import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.interpolate import BPoly, CubicSpline, make_smoothing_spline

from .errors import ConfigError, MissingFileError, did_you_mean, listing
from .model import ArmModel, frame_named
from .references import Reference, Trajectory

#: End conditions of a cubic spline (scipy's ``bc_type``): zero end velocities, zero end
#: accelerations, or a continuous third derivative at the second and last-but-one knots.
BOUNDARIES = ("clamped", "natural", "not-a-knot")
#: Interpolations of joint waypoints.
INTERPOLATIONS = ("quintic", "cubic-spline")


@dataclass(frozen=True, eq=False)
class SplineReference(Reference):
    """q_d(t) = spline(t) on [start, end], held outside it (zero derivatives there).

    Attributes:
        spline: A scipy piecewise polynomial (``PPoly``, ``BPoly`` or ``BSpline``) of
            ``(n,)`` values [rad] over times [s], with ``derivative(nu)``.
        start, end: The interval it covers [s].
        record: How it was made (its :meth:`describe`), e.g. the smoothing of a CSV file.
        remarks: Its :meth:`notes` (e.g. the IK residual of a Cartesian path).
    """

    spline: Any
    start: float
    end: float
    record: Mapping[str, Any] = field(default_factory=dict)
    remarks: tuple[str, ...] = ()

    @functools.cached_property
    def _derivatives(self) -> tuple[Any, Any]:
        return self.spline.derivative(1), self.spline.derivative(2)

    @property
    def n(self) -> int:
        return int(np.shape(self.spline(self.start))[0])

    def evaluate(self, times: np.ndarray) -> Trajectory:
        times = np.asarray(times, dtype=float)
        inside = ((times >= self.start) & (times <= self.end))[:, None]
        clipped = np.clip(times, self.start, self.end)
        velocity, acceleration = self._derivatives
        q = np.asarray(self.spline(clipped), dtype=float)
        v = np.where(inside, velocity(clipped), 0.0)
        a = np.where(inside, acceleration(clipped), 0.0)
        return q, v, a

    def describe(self) -> dict[str, Any]:
        return dict(self.record)

    def notes(self) -> list[str]:
        return list(self.remarks)


def _increasing(times: Sequence[float], name: str) -> np.ndarray:
    """``times`` [s] as an array: two or more, finite, >= 0, strictly increasing."""
    array = np.asarray(times, dtype=float)
    if array.ndim != 1 or array.shape[0] < 2:
        raise ConfigError(f"expected two or more times, got {list(times)}", field=name)
    if not np.all(np.isfinite(array)) or array[0] < 0.0:
        raise ConfigError(f"expected finite times >= 0, got {array.tolist()}", field=name)
    for index in range(1, array.shape[0]):
        if array[index] <= array[index - 1]:
            raise ConfigError(
                f"times must increase strictly: {array[index]:g} s (waypoint {index}) is not "
                f"after {array[index - 1]:g} s",
                field=name,
            )
    return array


def _rows(values: Sequence[Sequence[float]], count: int, width: int, name: str) -> np.ndarray:
    """``values`` as a ``(count, width)`` array of finite numbers, naming the row at fault."""
    if len(values) != count:
        raise ConfigError(
            f"expected {count} rows (one per waypoint time), got {len(values)}", field=name
        )
    for index, row in enumerate(values):
        if len(row) != width or not all(math.isfinite(float(x)) for x in row):
            raise ConfigError(
                f"expected {width} finite values, got {list(row)}", field=f"{name}[{index}]"
            )
    return np.asarray(values, dtype=float).reshape(count, width)


def quintic(times: np.ndarray, values: np.ndarray, velocities: np.ndarray | None = None) -> Any:
    """Per segment the quintic through ``values`` ``(m, d)`` at ``times`` ``(m,)`` [s], with
    ``velocities`` ``(m, d)`` (default zero) and zero accelerations at the knots: the
    minimum-jerk rest-to-rest segment when the velocities are zero (Robotics Toolbox's
    ``jtraj``, per segment). A ``BPoly``."""
    speeds = np.zeros_like(values) if velocities is None else velocities
    knots = np.stack([values, speeds, np.zeros_like(values)], axis=1)  # (m, 3, d)
    return BPoly.from_derivatives(times, knots)


def waypoint_reference(
    times: Sequence[float],
    positions: Sequence[Sequence[float]],
    n: int,
    *,
    velocities: Sequence[Sequence[float]] | None = None,
    interpolation: str = "quintic",
    boundary: str = "clamped",
) -> SplineReference:
    """Joint waypoints: ``positions`` [rad] (one row of ``n`` per time) at ``times`` [s].

    ``interpolation = "quintic"``: per segment a quintic with ``velocities`` [rad/s] at the
    waypoints (zero where not given) and zero accelerations (:func:`quintic`);
    ``"cubic-spline"``: one cubic spline through every waypoint with end condition
    ``boundary`` (:data:`BOUNDARIES`). Before the first time q_d holds the first waypoint,
    after the last the last one.
    """
    instants = _increasing(times, "reference.times")
    count = instants.shape[0]
    points = _rows(positions, count, n, "reference.positions")
    if interpolation == "quintic":
        speeds = (
            None if velocities is None else _rows(velocities, count, n, "reference.velocities")
        )
        spline = quintic(instants, points, speeds)
        how = "per segment quintic, zero accelerations at the waypoints"
        record: dict[str, Any] = {"kind": "waypoints", "interpolation": interpolation}
    else:
        if velocities is not None:
            raise ConfigError(
                'velocities apply to interpolation = "quintic" (a cubic spline takes its end '
                "conditions from boundary)",
                field="reference.velocities",
            )
        spline = CubicSpline(instants, points, bc_type=boundary, axis=0)
        how = f"one cubic spline, {boundary} ends"
        record = {"kind": "waypoints", "interpolation": interpolation, "boundary": boundary}
    record["derivatives"] = how
    return SplineReference(spline, float(instants[0]), float(instants[-1]), record)


# -- samples (CSV) -----------------------------------------------------------------------------

#: Accepted units of each column family and their factor to SI (rad, rad/s, rad/s², s).
UNITS: dict[str, dict[str, float]] = {
    "t": {"s": 1.0, "ms": 1e-3},
    "q": {"rad": 1.0, "deg": math.pi / 180.0},
    "qd": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
    "qdd": {
        "rad/s^2": 1.0,
        "rad/s²": 1.0,
        "deg/s^2": math.pi / 180.0,
        "deg/s²": math.pi / 180.0,
    },
}
#: The unit a column family has for the file's ``units`` (angles in rad or deg).
_FAMILY_UNIT = {"t": "{}", "q": "{}", "qd": "{}/s", "qdd": "{}/s^2"}
_HEADER_CELL = re.compile(r"^\s*([^\[\]]*?)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")


@dataclass(frozen=True)
class Samples:
    """A trajectory sampled in a file, in SI units.

    Attributes:
        source: The file it was read from.
        t: Times [s], ``(K,)``, strictly increasing.
        q: Positions [rad], ``(K, n)``.
        v: Velocities [rad/s], ``(K, n)``, or ``None`` (not in the file).
        a: Accelerations [rad/s²], ``(K, n)``, or ``None``.
        units: The unit each column was read in, by column name.
    """

    source: str
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray | None
    a: np.ndarray | None
    units: dict[str, str]


def _columns(
    header: list[str], joints: Sequence[str], units: str, path: Path, line: int
) -> tuple[dict[str, tuple[int, float]], dict[str, str]]:
    """Each role (``t``, ``q1``, ``qd1``, ...) → (column index, factor to SI), and the units
    read, from the header row."""
    n = len(joints)
    aliases = {"t": "t", "time": "t"}
    for j, name in enumerate(joints, start=1):
        aliases.update({f"q{j}": f"q{j}", name: f"q{j}", f"qd{j}": f"qd{j}", f"qdd{j}": f"qdd{j}"})
    roles: dict[str, tuple[int, float]] = {}
    read: dict[str, str] = {}
    for index, cell in enumerate(header):
        match = _HEADER_CELL.match(cell)
        name, unit = (match.group(1), match.group(2)) if match else (cell.strip(), None)
        role = aliases.get(name)
        if role is None:
            raise ConfigError(
                f"row {line}: unknown column {name!r}{did_you_mean(name, aliases)}; expected t, "
                f"q1..q{n} (or {listing(list(joints))}), optional qd1..qd{n} and qdd1..qdd{n}",
                source=path,
            )
        if role in roles:
            raise ConfigError(f"row {line}: column {name!r} is given twice", source=path)
        family = role.rstrip("0123456789")
        given = unit if unit else ("s" if family == "t" else _FAMILY_UNIT[family].format(units))
        factors = UNITS[family]
        if given not in factors:
            raise ConfigError(
                f"row {line}: column {name!r} has unit {given!r}; expected one of "
                f"{', '.join(factors)}",
                source=path,
            )
        roles[role] = (index, factors[given])
        read[name] = given
    if "t" not in roles:
        raise ConfigError(f"row {line}: no time column 't'", source=path)
    for family in ("q", "qd", "qdd"):
        present = [j for j in range(1, n + 1) if f"{family}{j}" in roles]
        if family == "q" and len(present) < n:
            missing = next(j for j in range(1, n + 1) if j not in present)
            raise ConfigError(
                f"row {line}: no column for joint {missing} ({f'q{missing}'!r} or "
                f"{joints[missing - 1]!r}); the arm has {n} joints",
                source=path,
            )
        if 0 < len(present) < n:
            raise ConfigError(
                f"row {line}: {family} columns for {len(present)} of {n} joints; give "
                f"{family}1..{family}{n} or none",
                source=path,
            )
    if "qdd1" in roles and "qd1" not in roles:
        raise ConfigError(
            f"row {line}: acceleration columns need the velocity columns qd1..qd{n}", source=path
        )
    return roles, read


def read_samples(path: str | Path, joints: Sequence[str], units: str = "rad") -> Samples:
    """The samples of a CSV file: a header row naming the columns, then one row per instant.

    Columns: ``t`` [s], ``q1..qn`` (or the joint names) and optionally ``qd1..qdn`` and
    ``qdd1..qddn``, in any order; a unit in brackets in the header (``t [ms]``, ``q1 [deg]``,
    ``qd1 [deg/s]``) wins over ``units`` (``"rad"`` or ``"deg"``: the angles' unit where
    the header gives none). Blank lines and lines starting with ``#`` are skipped; a row is
    named by its line in the file.

    Raises:
        MissingFileError: no such file.
        ConfigError: one line naming the file and the row: a row with too few or too many
            values, a value that is not a number or not finite, a time not after the one
            before, an unknown or missing column.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise MissingFileError("file not found", source=path) from exc
    lines = [
        (number, line)
        for number, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise ConfigError("no header row", source=path)
    parsed = list(csv.reader(line for _, line in lines))
    header_line, header = lines[0][0], parsed[0]
    roles, read = _columns(header, joints, units, path, header_line)
    values = np.empty((len(parsed) - 1, len(header)))
    names = [_HEADER_CELL.match(cell).group(1) or cell for cell in header]  # type: ignore[union-attr]
    for row, ((number, _), cells) in enumerate(zip(lines[1:], parsed[1:], strict=True)):
        if len(cells) != len(header):
            raise ConfigError(
                f"row {number}: {len(cells)} values, the header has {len(header)} columns",
                source=path,
            )
        for column, cell in enumerate(cells):
            try:
                value = float(cell)
            except ValueError:
                raise ConfigError(
                    f"row {number}: column {names[column]!r}: {cell.strip()!r} is not a number",
                    source=path,
                ) from None
            if not math.isfinite(value):
                raise ConfigError(
                    f"row {number}: column {names[column]!r} is {cell.strip()} (expected a "
                    "finite number)",
                    source=path,
                )
            values[row, column] = value
        time = roles["t"][0]
        if row and values[row, time] <= values[row - 1, time]:
            raise ConfigError(
                f"row {number}: t = {cells[time].strip()} is not after the previous row's "
                f"{values[row - 1, time]:g} (times must increase strictly)",
                source=path,
            )
    if values.shape[0] < 2:
        raise ConfigError(
            f"expected two or more rows of samples, got {values.shape[0]}", source=path
        )
    n = len(joints)

    def family(prefix: str) -> np.ndarray | None:
        if f"{prefix}1" not in roles:
            return None
        picks = [roles[f"{prefix}{j}"] for j in range(1, n + 1)]
        return np.stack([values[:, index] * factor for index, factor in picks], axis=1)

    index, factor = roles["t"]
    q = family("q")
    assert q is not None  # every joint's position column was checked above
    return Samples(str(path), values[:, index] * factor, q, family("qd"), family("qdd"), read)


def sample_reference(
    samples: Samples, *, smoothing: float = 0.0, boundary: str = "not-a-knot"
) -> SplineReference:
    """The reference through ``samples``: with velocities (and accelerations) a Hermite
    spline through them (cubic, or quintic with accelerations: q_d hits every sample);
    positions only, an interpolating cubic spline with end condition ``boundary`` when
    ``smoothing`` is 0, else ``make_smoothing_spline`` with λ = ``smoothing``
    [rad²·s³, the weight of ∫ q̈² against the squared residuals]."""
    t, q = samples.t, samples.q
    record: dict[str, Any] = {"kind": "csv", "file": samples.source, "units": samples.units}
    if samples.v is not None:
        given = [q, samples.v] if samples.a is None else [q, samples.v, samples.a]
        spline = BPoly.from_derivatives(t, np.stack(given, axis=1))
        degree = "cubic" if samples.a is None else "quintic"
        record["derivatives"] = f"{degree} Hermite spline through the file's derivatives"
    elif smoothing == 0.0:
        spline = CubicSpline(t, q, bc_type=boundary, axis=0)
        record["derivatives"] = f"interpolating cubic spline, {boundary} ends"
        record["smoothing"] = 0.0
    else:
        try:
            spline = make_smoothing_spline(t, q, lam=smoothing, axis=0)
        except ValueError as exc:  # too few samples for the smoothing spline
            raise ConfigError(
                f"cannot smooth these samples: {exc}", field="reference.smoothing"
            ) from exc
        record["derivatives"] = f"cubic smoothing spline, λ = {smoothing:g}"
        record["smoothing"] = smoothing
    return SplineReference(spline, float(t[0]), float(t[-1]), record)


def samples_csv(times: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> str:
    """The CSV text of sampled q, q̇, q̈ (each ``(T, n)``) at ``times`` ``(T,)`` [s], in the
    format :func:`read_samples` reads (every float exactly, as ``repr`` writes it)."""
    n = q.shape[1]
    header = ["t [s]"]
    header += [f"q{j} [rad]" for j in range(1, n + 1)]
    header += [f"qd{j} [rad/s]" for j in range(1, n + 1)]
    header += [f"qdd{j} [rad/s^2]" for j in range(1, n + 1)]
    table = np.column_stack([times, q, v, a])
    rows = [",".join(header)] + [",".join(repr(float(x)) for x in row) for row in table]
    return "\n".join(rows) + "\n"


# -- Cartesian paths ---------------------------------------------------------------------------

#: Damped-least-squares iterations per IK sample (warm-started from the previous one), and for
#: the first sample (from the initial state, possibly far away).
IK_ITERATIONS = 100
IK_FIRST_ITERATIONS = 2000
#: An IK sample stops iterating when its error (m and rad together) is below this.
IK_CONVERGED = 1e-12
#: Random starts (seeded, within the joint limits) tried when the first sample's IK stalls
#: at the initial state.
IK_RESTARTS = 8
IK_SEED = 0


@dataclass(frozen=True)
class IkSolution:
    """Joint samples along a path and how far each is from its target.

    Attributes:
        q: ``(K, n)`` [rad].
        position_residual: ``(K,)`` [m], the frame origin's distance from its target.
        orientation_residual: ``(K,)`` [rad], the rotation angle between the frame and its
            target (zero without orientations).
    """

    q: np.ndarray
    position_residual: np.ndarray
    orientation_residual: np.ndarray


def _ik_sample(
    arm: ArmModel,
    data: Any,
    frame: int,
    q: np.ndarray,
    target: pin.SE3,
    oriented: bool,
    damping: float,
    iterations: int,
) -> tuple[np.ndarray, float, float]:
    """One damped-least-squares IK solve from ``q``: the joint values (within the joint
    limits) and the position [m] and orientation [rad] residuals."""
    model = arm.model
    lower, upper = arm.lower_limits, arm.upper_limits
    bounded = np.isfinite(lower) & np.isfinite(upper) & (upper > lower)
    for _ in range(iterations + 1):
        pin.forwardKinematics(model, data, q)
        placement = pin.updateFramePlacement(model, data, frame)
        if oriented:
            # The pose error in the frame, and its Jacobian (Pinocchio's IK example).
            offset = placement.actInv(target)
            error = np.array(pin.log6(offset).vector)
            jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
            jacobian = -pin.Jlog6(offset.inverse()) @ jacobian
        else:
            error = np.array(placement.translation - target.translation)
            jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
            jacobian = jacobian[:3]
        if np.linalg.norm(error) < IK_CONVERGED:
            break
        rows = jacobian.shape[0]
        step = -jacobian.T @ np.linalg.solve(
            jacobian @ jacobian.T + damping**2 * np.eye(rows), error
        )
        q = pin.integrate(model, q, step)
        q = np.where(bounded, np.clip(q, lower, upper), q)
    pin.forwardKinematics(model, data, q)
    placement = pin.updateFramePlacement(model, data, frame)
    position = float(np.linalg.norm(placement.translation - target.translation))
    angle = float(np.linalg.norm(pin.log3(placement.rotation.T @ target.rotation)))
    return q, position, angle if oriented else 0.0


def _first_sample(
    arm: ArmModel,
    data: Any,
    frame: int,
    q_start: np.ndarray,
    target: pin.SE3,
    oriented: bool,
    damping: float,
    tolerance: float,
    orientation_tolerance: float,
) -> tuple[np.ndarray, float, float]:
    """The IK of the path's first point from ``q_start``; where it stalls there (a start at
    a singularity, such as a stretched arm), from :data:`IK_RESTARTS` seeded random
    configurations within the limits in turn: the first within the tolerances, else the
    closest."""
    best = _ik_sample(arm, data, frame, q_start, target, oriented, damping, IK_FIRST_ITERATIONS)
    rng = np.random.default_rng(IK_SEED)
    for _ in range(IK_RESTARTS):
        if best[1] <= tolerance and best[2] <= orientation_tolerance:
            break
        seed = arm.sample_configuration(rng)
        tried = _ik_sample(arm, data, frame, seed, target, oriented, damping, IK_FIRST_ITERATIONS)
        if tried[1] + tried[2] < best[1] + best[2]:
            best = tried
    return best


def frame_id(arm: ArmModel, frame: str) -> int:
    """The Pinocchio frame ``frame`` of ``arm`` (ConfigError naming the closest one)."""
    return frame_named(arm.model, frame, field="reference.frame", owner="the arm")


def cartesian_reference(
    arm: ArmModel,
    frame: str,
    times: Sequence[float],
    positions: Sequence[Sequence[float]],
    *,
    orientations: Sequence[Sequence[float]] | None = None,
    q_start: np.ndarray | None = None,
    ik_step: float = 0.01,
    tolerance: float = 1e-3,
    orientation_tolerance: float = 1e-3,
    damping: float = 1e-2,
) -> SplineReference:
    """Frame ``frame`` of ``arm`` through ``positions`` [m] (world frame; with
    ``orientations``, roll-pitch-yaw [rad] as in URDF: R = Rz(yaw)·Ry(pitch)·Rx(roll)) at
    ``times`` [s], as a joint reference.

    The path between waypoints is a straight line (the orientation the shortest rotation)
    travelled with minimum jerk (:func:`quintic`, at rest at each waypoint: Robotics
    Toolbox's ``ctraj`` with a minimum-jerk time scaling). It is sampled every ``ik_step``
    at most, each waypoint a sample; damped least squares (damping λ) solves the IK of each
    sample from the previous one (the first from ``q_start``, default q = 0, or, where it
    stalls there, from seeded random configurations: :func:`_first_sample`), clamped to the
    joint limits; position only without orientations. The joint samples are joined by a
    clamped cubic spline (at rest at the ends). Its :meth:`~SplineReference.notes` and
    :meth:`~SplineReference.describe` give the largest residuals.

    Raises:
        ConfigError: an unknown frame, malformed waypoints, or a waypoint (or a point of the
            path) whose IK residual exceeds ``tolerance`` [m] or ``orientation_tolerance``
            [rad] (named, with its residual).
    """
    instants = _increasing(times, "reference.times")
    count = instants.shape[0]
    points = _rows(positions, count, 3, "reference.positions")
    oriented = orientations is not None
    angles = (
        None if orientations is None else _rows(orientations, count, 3, "reference.orientations")
    )
    for name, value in (("ik_step", ik_step), ("tolerance", tolerance), ("damping", damping)):
        if not value > 0.0:
            raise ConfigError(f"expected a number > 0, got {value}", field=f"reference.{name}")
    frame_index = frame_id(arm, frame)
    rotations = (
        [np.eye(3)] * count
        if angles is None
        else [np.array(pin.rpy.rpyToMatrix(*row)) for row in angles]
    )
    # Per segment as many equal pieces as ik_step needs; each waypoint is a sample.
    grid_parts = [
        np.linspace(a, b, max(2, math.ceil((b - a) / ik_step) + 1))[:-1]
        for a, b in itertools.pairwise(instants)
    ]
    grid = np.concatenate([*grid_parts, instants[-1:]])
    path = _Path(instants, points, rotations)
    data = arm.new_data()
    q = np.zeros(arm.n) if q_start is None else np.asarray(q_start, dtype=float).copy()
    joints = np.empty((grid.shape[0], arm.n))
    position_residual = np.empty(grid.shape[0])
    orientation_residual = np.empty(grid.shape[0])
    targets = path.targets(grid)
    q, position_residual[0], orientation_residual[0] = _first_sample(
        arm, data, frame_index, q, targets[0], oriented, damping, tolerance, orientation_tolerance
    )
    joints[0] = q
    for index, target in enumerate(targets[1:], start=1):
        q, position_residual[index], orientation_residual[index] = _ik_sample(
            arm, data, frame_index, q, target, oriented, damping, IK_ITERATIONS
        )
        joints[index] = q
    _check_reach(
        grid, instants, points, position_residual, orientation_residual if oriented else None,
        frame, tolerance, orientation_tolerance,
    )  # fmt: skip
    spline = CubicSpline(grid, joints, bc_type="clamped", axis=0)
    # Between the samples the spline, not the IK, places the frame: its distance from the
    # path halfway between samples is the residual of the splined trajectory.
    middle = 0.5 * (grid[:-1] + grid[1:])
    between = 0.0
    for q_mid, target in zip(spline(middle), path.targets(middle), strict=True):
        pin.forwardKinematics(arm.model, data, q_mid)
        placement = pin.updateFramePlacement(arm.model, data, frame_index)
        between = max(between, float(np.linalg.norm(placement.translation - target.translation)))
    worst_position = float(position_residual.max())
    worst_orientation = float(orientation_residual.max()) if oriented else None
    record: dict[str, Any] = {
        "kind": "cartesian",
        "frame": frame,
        "ik_samples": int(grid.shape[0]),
        "ik_residual_m": worst_position,
        "spline_residual_m": between,
        "derivatives": "clamped cubic spline through the IK samples",
    }
    remark = (
        f"cartesian reference: IK of frame {frame!r} at {grid.shape[0]} samples, largest "
        f"residual {worst_position:.3g} m"
    )
    tail = f"; the spline between samples is within {between:.3g} m of the path"
    if worst_orientation is not None:
        record["ik_residual_rad"] = worst_orientation
        remark += f", {worst_orientation:.3g} rad"
    remark += tail
    return SplineReference(spline, float(grid[0]), float(grid[-1]), record, (remark,))


@dataclass(frozen=True)
class _Path:
    """Straight lines between waypoints ``points`` ``(m, 3)`` [m] at ``instants`` [s], the
    orientation turning by the shortest rotation between ``rotations``, each travelled with
    minimum jerk (at rest at every waypoint)."""

    instants: np.ndarray
    points: np.ndarray
    rotations: list[np.ndarray]

    def targets(self, times: np.ndarray) -> list[pin.SE3]:
        """The frame's target placement at each of ``times`` [s]."""
        count = self.instants.shape[0]
        # The progress along the path: waypoint index k + s, s ∈ [0, 1] minimum jerk in time.
        progress = quintic(self.instants, np.arange(count, dtype=float)[:, None])(
            np.clip(times, self.instants[0], self.instants[-1])
        )[:, 0]
        out = []
        for where in progress:
            segment = min(int(where), count - 2)
            s = float(np.clip(where - segment, 0.0, 1.0))
            first, second = self.points[segment], self.points[segment + 1]
            start, end = self.rotations[segment], self.rotations[segment + 1]
            rotation = start @ pin.exp3(s * pin.log3(start.T @ end))
            out.append(pin.SE3(rotation, first + s * (second - first)))
        return out


def _check_reach(
    grid: np.ndarray,
    instants: np.ndarray,
    points: np.ndarray,
    position: np.ndarray,
    orientation: np.ndarray | None,
    frame: str,
    tolerance: float,
    orientation_tolerance: float,
) -> None:
    """Refuse the first waypoint, else the first point of the path, whose IK residual is
    beyond the tolerances (``orientation``: ``None`` for a position-only path)."""
    beyond = position > tolerance
    if orientation is not None:
        beyond |= orientation > orientation_tolerance
    if not beyond.any():
        return
    at_waypoint = np.isin(grid, instants)
    waypoints = np.flatnonzero(beyond & at_waypoint)
    index = int(waypoints[0]) if waypoints.size else int(np.flatnonzero(beyond)[0])
    residual, allowed = f"{position[index]:.3g} m", f"tolerance {tolerance:g} m"
    if orientation is not None:
        residual += f", {orientation[index]:.3g} rad"
        allowed += f", {orientation_tolerance:g} rad"
    if waypoints.size:
        number = int(np.searchsorted(instants, grid[index]))
        raise ConfigError(
            f"waypoint {number} ({', '.join(f'{x:g}' for x in points[number])} m at "
            f"t = {grid[index]:g} s) is out of reach of frame {frame!r} within the joint "
            f"limits: the IK stops {residual} from it ({allowed})",
            field="reference.positions",
        )
    segment = int(np.searchsorted(instants, grid[index])) - 1
    raise ConfigError(
        f"the path from waypoint {segment} to {segment + 1} leaves the reach of frame {frame!r} "
        f"within the joint limits at t = {grid[index]:.3g} s: the IK stops {residual} from it "
        f"({allowed})",
        field="reference.positions",
    )
