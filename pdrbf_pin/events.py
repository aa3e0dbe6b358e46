"""Events during a run: a payload picked up (and released), a plant parameter changed.

"The arm picks up 2 kg at t = 5 s": the plant changes during the run while the controllers'
nominal model is not told. Two kinds:

* :class:`PayloadEvent`: from ``time`` on, a rigid body (mass, centre of mass and rotational
  inertia, in a plant frame's axes) is attached to that frame: its spatial inertia, moved to
  the frame's parent joint by the frame's placement, is added to that body's
  (``model.inertias[joint] += frame.placement.act(payload)``); from ``release`` on it is gone.
* :class:`SetEvent`: from ``time`` on, plant parameters (the flat names of
  :meth:`ArmModel.parameters <pdrbf_pin.model.ArmModel.parameters>`) take new values or
  factors, as the plant's own ``set`` / ``scale`` tables
  (:class:`~pdrbf_pin.urdf_tools.Perturbation`): ``joint2.damping`` ×2, say.

Phases. The instants at which something changes (event times and releases, distinct,
sorted) cut a run into P = 1 + (their number) *phases*, each with a fixed plant
(:func:`plant_phases`): the arm's own parameters with every ``set`` event that has happened,
in time order (a ``scale`` acts on the value at that moment), then every payload attached
and not yet released on top (a payload is an object held, not a change of the link: a later
``set`` of the link's mass does not change it, and a release takes off exactly what was put
on). The engine steps phase p's plant over the control periods that start in it.

Timing. An event acts from the first control instant t_k ≥ its time: the torque of sample k
is computed on the state at t_k, then the plant step from t_k to t_(k+1) is phase p's
(:func:`phase_table`). A time between two control instants acts from the next one
(``pdrbf run`` warns, ``event-timing``).
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ConfigError, SimulationError, UrdfError, did_you_mean, listing
from .model import ArmModel, check_inertia, frame_named
from .urdf_tools import Perturbation

#: Slack, in control periods, when an event time is compared with the control instants (the
#: instants k·T_c are rounded; an event at 0.3 s is on the instant k = 300 of T_c = 1 ms).
INSTANT_TOLERANCE = 1e-9

#: The order of the six inertia values of a payload (the URDF ``<inertia>`` attributes).
INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _finite(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SimulationError(f"expected a finite number, got {value!r}", field=name, value=value)
    return float(value)


def _check_time(time: object, name: str = "time") -> float:
    number = _finite(time, name)
    if number < 0.0:
        raise SimulationError(f"expected a time >= 0 s, got {number:g}", field=name, value=time)
    return number


@dataclass(frozen=True)
class PayloadEvent:
    """A payload attached to a plant frame from ``time`` on (released at ``release``).

    Attributes:
        time: When it is picked up [s] (≥ 0).
        frame: A frame of the plant (a link, or a joint's frame) that moves with a joint.
        mass: Its mass [kg] (> 0).
        com: Its centre of mass in the frame [m], ``(3,)``.
        inertia: Its rotational inertia about the centre of mass, in the frame's axes
            [kg·m²]: ``(ixx, ixy, ixz, iyy, iyz, izz)``; all zero (the default) is a point
            mass, anything else must be positive-definite and a rigid body's (triangle
            inequality).
        release: When it is let go [s] (> ``time``), or ``None``: held to the end.
    """

    time: float
    frame: str
    mass: float
    com: tuple[float, ...] = (0.0, 0.0, 0.0)
    inertia: tuple[float, ...] = (0.0,) * 6
    release: float | None = None
    kind: str = field(default="payload", init=False)

    def __post_init__(self) -> None:
        _check_time(self.time)
        mass = _finite(self.mass, "mass")
        if mass <= 0.0:
            raise SimulationError(
                f"expected a mass > 0 kg, got {mass:g}", field="mass", value=self.mass
            )
        if len(self.com) != 3:
            raise SimulationError(f"expected 3 numbers, got {list(self.com)}", field="com")
        for axis, value in zip("xyz", self.com, strict=True):
            _finite(value, f"com ({axis})")
        if len(self.inertia) != 6:
            raise SimulationError(
                f"expected 6 numbers ({', '.join(INERTIA_KEYS)}), got {list(self.inertia)}",
                field="inertia",
            )
        for key, value in zip(INERTIA_KEYS, self.inertia, strict=True):
            _finite(value, f"inertia ({key})")
        tensor = self.rotational_inertia()
        if np.any(tensor):
            try:
                check_inertia(tensor, "inertia", "payload")
            except UrdfError as exc:
                raise SimulationError(
                    f"{exc.message} (zero is a point mass)", field="inertia"
                ) from None
        if self.release is not None:
            release = _check_time(self.release, "release")
            if release <= self.time:
                raise SimulationError(
                    f"expected a release after the pick-up at t = {self.time:g} s, got "
                    f"{release:g} s",
                    field="release",
                    value=self.release,
                )

    def rotational_inertia(self) -> np.ndarray:
        """The 3×3 tensor [kg·m²] about the centre of mass, in the frame's axes."""
        ixx, ixy, ixz, iyy, iyz, izz = (float(value) for value in self.inertia)
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])

    def instants(self) -> tuple[float, ...]:
        """When it changes the plant [s]: the pick-up, and the release if any."""
        return (self.time,) if self.release is None else (self.time, self.release)

    def held_at(self, time: float) -> bool:
        """Whether the payload is attached at ``time`` [s]."""
        return self.time <= time and (self.release is None or time < self.release)

    def attach(self, model: pin.Model) -> None:
        """Add the payload's inertia to ``model`` (in place) at the joint that moves its
        frame (:class:`~pdrbf_pin.errors.SimulationError` naming the frames when ``frame``
        is not one, or is fixed to the base)."""
        frame_id = frame_index(model, self.frame)
        frame = model.frames[frame_id]
        com = np.array(self.com, dtype=float)
        payload = pin.Inertia(float(self.mass), com, self.rotational_inertia())
        joint = int(frame.parentJoint)
        model.inertias[joint] = model.inertias[joint] + frame.placement.act(payload)

    def describe(self) -> str:
        """One line: what is attached where (the README's and the warnings' wording)."""
        held = f", released at t = {self.release:g} s" if self.release is not None else ""
        return f"payload {self.mass:g} kg on {self.frame} at t = {self.time:g} s{held}"


@dataclass(frozen=True)
class SetEvent:
    """Plant parameters changed from ``time`` on: values set, then factors applied (the
    plant's ``set`` / ``scale`` syntax, :class:`~pdrbf_pin.urdf_tools.Perturbation`), on the
    parameters as they are at that moment.

    Attributes:
        time: When [s] (≥ 0).
        perturbation: The flat names (``joint2.damping``) and their values or factors.
    """

    time: float
    perturbation: Perturbation
    kind: str = field(default="set", init=False)

    def __post_init__(self) -> None:
        _check_time(self.time)
        if not (self.perturbation.values or self.perturbation.scales):
            raise SimulationError("expected a set or a scale table", field="set")

    @classmethod
    def from_tables(
        cls,
        time: float,
        values: Mapping[str, Any] | None = None,
        scales: Mapping[str, Any] | None = None,
    ) -> SetEvent:
        """From ``set`` / ``scale`` tables as in the plant's (``{joint2 = {damping = 0.4}}``)."""
        return cls(time, Perturbation.from_tables(values, scales))

    def instants(self) -> tuple[float, ...]:
        return (self.time,)

    def apply(self, arm: ArmModel) -> ArmModel:
        """``arm`` with this event's values and factors (on ``arm``'s values)."""
        values = self.perturbation.resolve(arm.parameters())
        return arm.perturbed(values, name=arm.name)

    def describe(self) -> str:
        changes = [f"{key} = {value:g}" for key, value in self.perturbation.values.items()]
        changes += [f"{key} ×{factor:g}" for key, factor in self.perturbation.scales.items()]
        return f"set {', '.join(changes)} at t = {self.time:g} s"


Event = PayloadEvent | SetEvent


def frame_index(model: pin.Model, name: str) -> int:
    """The id of the plant frame ``name``, which must move with a joint."""
    return frame_named(
        model, name, field="frame", owner="the plant", moving_for="a payload there moves nothing"
    )


def instants(events: Sequence[Event]) -> tuple[float, ...]:
    """The distinct instants [s] at which ``events`` change the plant, sorted: phase p ≥ 1
    starts at ``instants[p - 1]``."""
    return tuple(sorted({moment for event in events for moment in event.instants()}))


def plant_at(arm: ArmModel, events: Sequence[Event], time: float) -> ArmModel:
    """The plant at ``time`` [s]: ``arm`` with every ``set`` event up to then (in time order;
    equal times in the given order), then the payloads held then (see the module
    docstring); ``arm`` itself when no event has acted."""
    current = arm
    changes = [event for event in events if isinstance(event, SetEvent) and event.time <= time]
    for event in sorted(changes, key=lambda event: event.time):  # stable: file order at ties
        current = event.apply(current)
    held = [e for e in events if isinstance(e, PayloadEvent) and e.held_at(time)]
    if not held:
        return current
    model = current.model.copy()
    for payload in held:
        payload.attach(model)
    mass = sum(payload.mass for payload in held)
    name = f"{current.name} + {mass:g} kg"
    return ArmModel(model, current.source, current.end_effector, name=name)


def plant_phases(arm: ArmModel, events: Sequence[Event]) -> list[ArmModel]:
    """The plant of each phase: ``arm`` (phase 0), then :func:`plant_at` each of
    :func:`instants` (one arm, ``[arm]``, without events)."""
    if not events:
        return [arm]
    return [arm, *(plant_at(arm, events, moment) for moment in instants(events))]


def phase_table(moments: Sequence[float], times: np.ndarray, period: float) -> np.ndarray:
    """The phase of each control sample ``(K,)`` int64: how many of ``moments`` [s] are at
    or before t_k (within :data:`INSTANT_TOLERANCE` periods), so an event acts from the
    first control instant t_k ≥ its time."""
    slack = INSTANT_TOLERANCE * period
    return np.searchsorted(np.asarray(moments, float), times + slack, side="right").astype(
        np.int64
    )


def first_sample(time: float, period: float) -> int:
    """The first control sample k with t_k = k·T_c ≥ ``time`` [s] (within the tolerance)."""
    return max(0, math.ceil(time / period - INSTANT_TOLERANCE))


def on_instant(time: float, period: float) -> bool:
    """Whether ``time`` [s] is a control instant k·T_c (within the tolerance)."""
    ratio = time / period
    return abs(ratio - round(ratio)) <= INSTANT_TOLERANCE * max(1.0, ratio)


def event_records(events: Sequence[Event], period: float, duration: float) -> list[dict[str, Any]]:
    """What ``metrics.json`` and the README say of each event: its kind, parameters, time and
    the control sample (and instant) it acts from (``null`` when at or after the end)."""
    samples = round(duration / period)

    def acting(time: float) -> dict[str, Any]:
        k = first_sample(time, period)
        return (
            {"sample": k, "at": k * period}
            if k <= samples and time < duration
            else {
                "sample": None,
                "at": None,
            }
        )

    records: list[dict[str, Any]] = []
    for event in events:
        record: dict[str, Any] = {"kind": event.kind, "time": event.time}
        if isinstance(event, PayloadEvent):
            record.update(
                frame=event.frame,
                mass=event.mass,
                com=list(event.com),
                inertia=list(event.inertia),
                release=event.release,
            )
        else:
            record.update(
                set=dict(event.perturbation.values), scale=dict(event.perturbation.scales)
            )
        record["applied"] = acting(event.time)
        if isinstance(event, PayloadEvent) and event.release is not None:
            record["released"] = acting(event.release)
        record["description"] = event.describe()
        records.append(record)
    return records


# ---------------------------------------------------------------- what a sweep varies


@dataclass(frozen=True)
class EventRange:
    """One event parameter drawn per plant, uniformly in [low, high]: ``events.I.mass`` of a
    payload, or ``events.I.set.ELEMENT.PARAM`` / ``events.I.scale.ELEMENT.PARAM`` of a
    ``set`` event's entry (one it has). Times are not varied: the runs of a batch change
    plant at the same samples (one plant batch per phase)."""

    key: str
    low: float
    high: float

    @classmethod
    def parse(cls, text: str, *, field: str = "vary") -> EventRange:
        """``events.0.mass=1:3`` (``KEY=LOW:HIGH``)."""
        key, sep, bounds = text.partition("=")
        low, colon, high = bounds.partition(":")
        try:
            if not (sep and colon):
                raise ValueError
            return cls(key.strip(), float(low), float(high))
        except ValueError:
            raise ConfigError(
                f"expected KEY=LOW:HIGH (events.0.mass=1:3), got {text!r}", field=field, value=text
            ) from None

    def check(self, events: Sequence[Event], *, field: str = "vary") -> None:
        """Raise :class:`~pdrbf_pin.errors.ConfigError` unless this names a parameter of
        ``events`` and a range it can take."""
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ConfigError(
                f"expected finite LOW <= HIGH, got {self.low:g}:{self.high:g}",
                field=f"{field} {self.key}",
                value=self.key,
            )
        event, _ = self._target(events, field)
        if isinstance(event, PayloadEvent) and self.low <= 0.0:
            raise ConfigError(
                f"expected masses > 0 kg, got {self.low:g}:{self.high:g}",
                field=f"{field} {self.key}",
                value=self.key,
            )

    def _target(self, events: Sequence[Event], field: str) -> tuple[Event, str]:
        parts = self.key.split(".", 2)
        where = f"{field} {self.key}"
        if len(parts) < 3 or parts[0] != "events" or not parts[1].isdigit():
            raise ConfigError(
                "expected events.I.mass or events.I.set.ELEMENT.PARAM (I: the event's index, "
                "from 0)",
                field=where,
                value=self.key,
            )
        index, name = int(parts[1]), parts[2]
        if index >= len(events):
            raise ConfigError(
                f"no event {index}: the experiment has {len(events)}",
                field=where,
                value=self.key,
            )
        event = events[index]
        if isinstance(event, PayloadEvent):
            if name != "mass":
                raise ConfigError(
                    f"event {index} is a payload: its varied parameter is mass",
                    field=where,
                    value=self.key,
                )
            return event, name
        known = [f"set.{key}" for key in event.perturbation.values]
        known += [f"scale.{key}" for key in event.perturbation.scales]
        if name not in known:
            raise ConfigError(
                f"event {index} has no {name}{did_you_mean(name, known)}; it has "
                f"{listing(known, 8)}",
                field=where,
                value=self.key,
            )
        return event, name

    def applied(self, events: Sequence[Event], value: float) -> tuple[Event, ...]:
        """``events`` with this parameter at ``value``."""
        event, name = self._target(events, "vary")
        if isinstance(event, PayloadEvent):
            changed: Event = replace(event, mass=value)
        else:
            table, key = name.split(".", 1)
            values, scales = dict(event.perturbation.values), dict(event.perturbation.scales)
            (values if table == "set" else scales)[key] = value
            changed = replace(event, perturbation=Perturbation(values, scales))
        index = int(self.key.split(".")[1])
        return (*events[:index], changed, *events[index + 1 :])


def draw_events(ranges: Sequence[EventRange], rng: np.random.Generator) -> dict[str, float]:
    """One value per range, uniform in [low, high], from ``rng`` (in the order given)."""
    return {item.key: float(rng.uniform(item.low, item.high)) for item in ranges}


def with_values(
    events: Sequence[Event], ranges: Sequence[EventRange], values: Mapping[str, float]
) -> tuple[Event, ...]:
    """``events`` with the drawn ``values`` (by range key) in place."""
    changed = tuple(events)
    for item in ranges:
        changed = item.applied(changed, values[item.key])
    return changed


def check_patterns(patterns: Sequence[str], names: Sequence[str], *, field: str) -> None:
    """Raise :class:`~pdrbf_pin.errors.ConfigError` for a pattern (fnmatch glob: ``*.mass``,
    ``ee_link.*``) that matches none of ``names``, naming the closest ones."""
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(name, pattern) for name in names):
            stem = pattern.replace("*", "").replace("?", "").strip(".")
            close = [name for name in names if stem and stem in name][:6] or names[:6]
            raise ConfigError(
                f"{pattern!r} matches no perturbed parameter{did_you_mean(pattern, names)}; "
                f"they are named like {listing(list(close), 6)}",
                field=field,
                value=pattern,
            )
