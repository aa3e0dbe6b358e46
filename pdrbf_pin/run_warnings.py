"""What a run did that is legal but probably not meant: warnings for the terminal.

A results directory already records every limit violation (README, ``metrics.json``); these
are the same facts, and the setup's, said where a user sees them: one line per controller
and kind on stderr, in ``--json`` under ``"warnings"``, and an error (exit 2, nothing
written) under ``--strict``. The kinds, :data:`KINDS`:

* ``torque-limit``: with saturation off, a controller asked for more than an effort limit.
* ``joint-range``: a joint left its URDF range (the simulation has no joint stops).
* ``joint-speed``: a joint exceeded its URDF speed limit.
* ``start-range``: the initial state is outside a joint's range.
* ``friction-off``: the plant's URDF gives ``<dynamics friction>``, which is not simulated.
* ``after-end``: a step or an event is timed at or after the end of the run.
* ``event-timing``: an ``[[events]]`` time is between two control instants (it acts from
  the next one).
* ``tuning-budget``: a tuning budget too small for :data:`TUNING_GENERATIONS` generations.
* ``reference-limit``: the desired trajectory itself needs more than a joint's URDF range,
  speed limit or effort limit (its torque: the nominal model's inverse dynamics), checked
  at the control instants before anything runs; one line per joint and quantity, at its
  worst instant.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import listing
from .events import first_sample, on_instant

if TYPE_CHECKING:
    from .experiments.config import Setup
    from .experiments.runner import ExperimentRun
    from .limits import LimitViolation

#: Every warning kind, with what it means (the closing line of ``--help``, the docs).
KINDS: dict[str, str] = {
    "torque-limit": "a controller asked for more than an effort limit, with saturation off",
    "joint-range": "a joint left its URDF range",
    "joint-speed": "a joint exceeded its URDF speed limit",
    "start-range": "the initial state is outside a joint's range",
    "friction-off": "the plant's URDF friction is not simulated",
    "after-end": "a step or event is timed at or after the end of the run",
    "event-timing": "an event is timed between control instants (it acts from the next one)",
    "tuning-budget": "the tuning budget allows too few generations",
    "reference-limit": "the reference needs more than a joint's range, speed or effort limit",
}
#: Generations of differential evolution a tuning protocol should run at least: below it, a
#: search is little more than its random first population (``tuning-budget``).
TUNING_GENERATIONS = 10


@dataclass(frozen=True)
class RunWarning:
    """One warning: its kind (a key of :data:`KINDS`), the controller it is about (``None``:
    the experiment), and the sentence."""

    kind: str
    message: str
    controller: str | None = None

    def line(self) -> str:
        """The stderr line, without the ``pdrbf: warning:`` prefix the CLI adds."""
        about = f"{self.controller}: " if self.controller else ""
        return f"{about}{self.message} [{self.kind}]"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def setup_warnings(setup: Setup) -> list[RunWarning]:
    """What is wrong with ``setup`` before anything runs: the start outside the joint range,
    URDF friction that is not simulated, steps or events after the end, a reference beyond
    the limits (:func:`reference_warnings`)."""
    config = setup.config
    plant = setup.plant
    warnings: list[RunWarning] = []
    q0 = np.zeros(plant.n) if setup.q0 is None else setup.q0  # no initial.q: at q = 0
    lower, upper = plant.lower_limits, plant.upper_limits
    outside = [
        f"{name} (q = {q:.4g} rad, range [{low:.4g}, {high:.4g}])"
        for name, q, low, high in zip(plant.joint_names, q0, lower, upper, strict=True)
        if np.isfinite(low) and np.isfinite(high) and high > low and not low <= q <= high
    ]
    if outside:
        warnings.append(
            RunWarning(
                "start-range",
                f"the initial state is outside the range of {len(outside)} joint"
                f"{'s' if len(outside) > 1 else ''}: {listing(outside)} (initial.q)",
            )
        )
    friction = np.asarray(plant.model.friction, dtype=float)
    if not setup.actuators.friction and np.any(friction > 0.0):
        joints = [name for name, f in zip(plant.joint_names, friction, strict=True) if f > 0.0]
        warnings.append(
            RunWarning(
                "friction-off",
                f"the plant has joint friction (<dynamics friction>) at {listing(joints)} (up to "
                f"{friction.max():.4g} N·m), which is not simulated; set "
                "actuators.friction = true to simulate it",
            )
        )
    duration = config.duration
    late = []
    if setup.step_instants is not None:
        for name, instant in zip(plant.joint_names, setup.step_instants, strict=True):
            if instant >= duration:
                late.append(f"{name}'s step at t = {instant:g} s (reference.step_time)")
    listed = isinstance(config.disturbance, list)  # [[disturbance]] tables, or one table
    for index, table in enumerate(config.disturbance if listed else [config.disturbance]):
        where = f"disturbance[{index}]" if listed else "disturbance"
        for key in ("time", "start"):  # a step's onset, a spring's start
            moment = getattr(table, key, None)
            if moment is not None and moment >= duration:
                late.append(f"the disturbance at t = {moment:g} s ({where}.{key})")
    period = config.control_period
    off_instant = []
    for index, event in enumerate(setup.events):
        for key, moment in zip(("time", "release"), event.instants(), strict=False):
            where = f"events.{index}.{key}"
            if moment >= duration:
                late.append(f"event {index}'s {key} at t = {moment:g} s ({where})")
            elif not on_instant(moment, period):
                acting = first_sample(moment, period) * period
                off_instant.append(f"{where} = {moment:g} s acts from t = {acting:g} s")
    if off_instant:
        warnings.append(
            RunWarning(
                "event-timing",
                f"{listing(off_instant)}: an event acts from the first control instant at or "
                f"after its time (control_period {period:g} s)",
            )
        )
    if late:
        warnings.append(
            RunWarning(
                "after-end",
                f"{listing(late)} never happen{'s' if len(late) == 1 else ''}: the run ends at "
                f"t = {duration:g} s (duration)",
            )
        )
    return warnings + reference_warnings(setup)


def reference_warnings(setup: Setup) -> list[RunWarning]:
    """``reference-limit``: one warning per joint and quantity (position, speed, torque)
    that the reference needs beyond the plant's URDF limits or the effort limits the run
    uses (``[actuators]``), at the control instants
    (:func:`pdrbf_pin.limits.reference_demands`)."""
    from .limits import reference_demands

    times = setup.settings.control_instants
    demands = reference_demands(
        times,
        setup.reference.evaluate(times),
        setup.plant,
        setup.nominal,
        setup.actuators.limits(setup.plant),
    )
    return [RunWarning("reference-limit", demand.line()) for demand in demands]


def _worst(items: Sequence[LimitViolation], key: str) -> LimitViolation:
    return max(items, key=lambda item: getattr(item, key))


def run_warnings(run: ExperimentRun) -> list[RunWarning]:
    """One warning per controller and limit kind that its run exceeded (torque demand with
    saturation off, joint range, speed); a diverged run's limits are not a result, and its
    divergence is reported on its own."""
    warnings: list[RunWarning] = []
    for name, controller_run in run.runs.items():
        limits = controller_run.limits
        if limits is None or controller_run.diverged:
            continue
        joints = "joint" if len(limits.effort) == 1 else "joints"
        if limits.effort and not limits.saturated:
            worst = _worst(limits.effort, "ratio")
            warnings.append(
                RunWarning(
                    "torque-limit",
                    f"the torque demand exceeded the effort limit of {len(limits.effort)} "
                    f"{joints} (worst {worst.joint}: {worst.peak:.4g} N·m, {worst.ratio:.2f}× "
                    f"its {worst.limit:g} N·m, from t = {worst.first_time_s:.3g} s) and "
                    "saturation is off (actuators.saturation)",
                    name,
                )
            )
        if limits.position:
            worst = _worst(limits.position, "excess")
            count = len(limits.position)
            warnings.append(
                RunWarning(
                    "joint-range",
                    f"{count} joint{'s' if count > 1 else ''} left the URDF range (worst "
                    f"{worst.joint}: {worst.excess:.3g} rad past it, from "
                    f"t = {worst.first_time_s:.3g} s)",
                    name,
                )
            )
        if limits.velocity:
            worst = _worst(limits.velocity, "ratio")
            first = min(item.first_time_s for item in limits.velocity)
            count = len(limits.velocity)
            warnings.append(
                RunWarning(
                    "joint-speed",
                    f"{count} joint{'s' if count > 1 else ''} exceeded the URDF speed limit "
                    f"from t = {first:.3g} s (worst {worst.joint}: {worst.peak:.4g} rad/s, "
                    f"{worst.ratio:.2f}× its {worst.limit:g} rad/s)",
                    name,
                )
            )
    return warnings


def tuning_warnings(
    controller: str,
    budget: int,
    base: dict[str, list[float]],
    spread: float,
    population: int,
    generations: int,
    searched: tuple[int, Sequence[str]] | None = None,
) -> list[RunWarning]:
    """``tuning-budget`` when ``budget`` gives fewer than :data:`TUNING_GENERATIONS`
    generations of differential evolution (``population`` and ``generations``: what
    :func:`pdrbf_pin.tuning.plan` made of it); the bounds searched are named (``searched``:
    the search's dimensions and its box's lines, :meth:`~pdrbf_pin.tuning.SearchSpace.lines`;
    default each entry of ``base`` ×/÷ ``spread``)."""
    from .tuning import budget_for

    if generations >= TUNING_GENERATIONS:
        return []
    if searched is None:
        dims = sum(len(values) for values in base.values())
        box = "; ".join(
            f"{key} in " + ", ".join(f"[{v / spread:.3g}, {v * spread:.3g}]" for v in values)
            for key, values in base.items()
        )
    else:
        dims, box = searched[0], "; ".join(searched[1])
    plural = "" if generations == 1 else "s"
    return [
        RunWarning(
            "tuning-budget",
            f"--budget {budget} allows {generations} generation{plural} of a population of "
            f"{population} for {dims} parameters (fewer than {TUNING_GENERATIONS}; "
            f"--budget {budget_for(TUNING_GENERATIONS, dims)} gives {TUNING_GENERATIONS}); "
            f"searched: {box}",
            controller,
        )
    ]
