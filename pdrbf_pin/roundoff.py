"""Is a number reproducible? Round-off ensembles of one run.

A closed loop can be chaotic: offsetting q(0) by 1e-15 rad may move an index by 10 %. Such a
number, printed to four figures, is not a result but one draw. :func:`roundoff_ensemble`
reruns a run of an experiment from initial states that differ by tiny seeded offsets (default
≤ 1e-12 rad, far below any sensor) in lock-step, and :class:`RoundoffEnsemble` says by how much
each index moves: a relative half-range above :data:`CHAOS_THRESHOLD` marks the run chaotic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ConfigError
from .experiments import Experiment, Setup, as_setup
from .experiments.portable import PortableExperiment, portable_setup
from .experiments.runner import batch_metrics, run_on_plants
from .metrics import Metrics

#: Relative half-range beyond which an index is called chaotic (not reproducible).
CHAOS_THRESHOLD = 0.01
#: Size of the initial-position offsets [rad].
DEFAULT_OFFSET = 1e-12
#: Runs in an ensemble, the unperturbed one included.
DEFAULT_MEMBERS = 10


@dataclass(frozen=True)
class Spread:
    """One quantity over an ensemble.

    Attributes:
        values: The members' values (the unperturbed run first), ``(M,)``; NaN where a member
            diverged or the value is undefined.
    """

    values: np.ndarray

    @property
    def defined(self) -> bool:
        """Whether every member has a value."""
        return bool(np.all(np.isfinite(self.values)))

    @property
    def mean(self) -> float:
        return float(np.mean(self.values)) if self.defined else math.nan

    @property
    def low(self) -> float:
        return float(np.min(self.values)) if self.defined else math.nan

    @property
    def high(self) -> float:
        return float(np.max(self.values)) if self.defined else math.nan

    @property
    def half_range(self) -> float:
        """(high − low) / 2, in the quantity's unit (NaN when undefined)."""
        return (self.high - self.low) / 2.0

    @property
    def relative(self) -> float:
        """Half-range over |mean| (0 for an all-zero quantity; inf when undefined)."""
        if not self.defined:
            return math.inf
        if self.half_range == 0.0:
            return 0.0
        return self.half_range / abs(self.mean) if self.mean != 0.0 else math.inf

    @property
    def chaotic(self) -> bool:
        return self.relative > CHAOS_THRESHOLD

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: mean, low, high, relative half-range, chaotic, the members' values
        (``None`` for what is undefined)."""
        return {
            "mean": _finite(self.mean),
            "low": _finite(self.low),
            "high": _finite(self.high),
            "relative_half_range": _finite(self.relative),
            "chaotic": self.chaotic,
            "members": [_finite(float(value)) for value in self.values],
        }


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class RoundoffEnsemble:
    """A run and its round-off neighbours.

    Attributes:
        controller: Controller name in the experiment.
        offset: Size of the offsets of q(0) [rad].
        members: Each member's metrics, the unperturbed run first (diverged members marked).
    """

    controller: str
    offset: float
    members: tuple[Metrics, ...]

    @property
    def size(self) -> int:
        return len(self.members)

    @property
    def diverged(self) -> int:
        """Members that diverged."""
        return sum(member.diverged for member in self.members)

    def spread(self, quantity: Callable[[Metrics], float | None]) -> Spread:
        """``quantity`` (a function of one member's metrics) over the members."""
        values = [None if member.diverged else quantity(member) for member in self.members]
        return Spread(np.array([math.nan if value is None else value for value in values]))

    def index(self, key: str) -> Spread:
        """An aggregate index (``"itae"``, ``"ise"``, ``"iae"``, ``"rmse"``) over the members."""
        return self.spread(lambda metrics: metrics.index(key))

    def worst(self, keys: tuple[str, ...] = ("itae", "ise", "iae", "rmse")) -> tuple[str, Spread]:
        """The aggregate index that moves most, and its spread."""
        spreads = {key: self.index(key) for key in keys}
        key = max(spreads, key=lambda name: spreads[name].relative)
        return key, spreads[key]

    @property
    def chaotic(self) -> bool:
        """Whether an aggregate index moves by more than :data:`CHAOS_THRESHOLD`, or some
        members diverged and others did not."""
        if 0 < self.diverged < self.size:
            return True
        return self.diverged == 0 and self.worst()[1].chaotic


def initial_offsets(n: int, members: int, offset: float, seed: int = 0) -> np.ndarray:
    """Seeded offsets of q(0), ``(members, n)`` [rad]: zero for the first member, then
    entries drawn uniformly in [-offset, offset] (distinct members, even for n = 1)."""
    if members < 2:
        raise ConfigError(f"an ensemble needs at least 2 members, got {members}", field="members")
    if not (offset > 0.0 and math.isfinite(offset)):
        raise ConfigError(f"the offset must be positive, got {offset}", field="offset")
    draws = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(members - 1, n))
    return np.vstack([np.zeros((1, n)), offset * draws])


def roundoff_ensemble(
    experiment: Setup | Experiment,
    controller: str,
    *,
    members: int = DEFAULT_MEMBERS,
    offset: float = DEFAULT_OFFSET,
    seed: int = 0,
    threads: int = 1,
) -> RoundoffEnsemble:
    """Run ``controller`` of ``experiment`` from ``members`` initial positions q(0) + δ_k
    (δ_0 = 0, the others within ±``offset`` rad per joint, seeded), in one batch with the
    metrics streamed.

    The plant, reference, disturbance, actuators and sensing are the experiment's; sensor noise,
    if any, is the single run's draw in every member, so only the initial state differs and
    member 0 is the single run itself.
    """
    setup = as_setup(experiment)
    if controller not in setup.controller_names:
        raise ConfigError(
            f"no controller {controller!r}; expected one of {list(setup.controller_names)}",
            source=setup.source,
            field="controllers",
        )
    n = setup.plant.n
    start = np.zeros(n) if setup.q0 is None else np.asarray(setup.q0, dtype=float)
    batch = run_on_plants(
        setup,
        controller,
        [setup.plant] * members,
        threads=threads,
        samples=[0] * members,  # one noise draw (the single run's): only q(0) differs
        q0=start + initial_offsets(n, members, offset, seed),
    )
    return RoundoffEnsemble(
        controller, offset, tuple(batch_metrics(batch, setup.config.aggregation))
    )


@dataclass(frozen=True)
class EnsembleTask:
    """One controller's ensemble, self-contained so that any worker can run it."""

    experiment: PortableExperiment
    controller: str
    members: int = DEFAULT_MEMBERS
    offset: float = DEFAULT_OFFSET


def run_ensemble_task(task: EnsembleTask) -> RoundoffEnsemble:
    """A worker's ensemble: the experiment built (once per process), the ensemble run."""
    return roundoff_ensemble(
        task.experiment.setup(), task.controller, members=task.members, offset=task.offset
    )


def ensemble_tasks(
    setup: Setup,
    *,
    members: int = DEFAULT_MEMBERS,
    offset: float = DEFAULT_OFFSET,
    controllers: Sequence[str] | None = None,
) -> list[EnsembleTask]:
    """One task per controller of ``setup`` (default all; the same offsets for all)."""
    portable = portable_setup(setup, "a round-off ensemble")
    names = setup.controller_names if controllers is None else controllers
    return [EnsembleTask(portable, name, members, offset) for name in names]


def ensemble_summary(ensemble: RoundoffEnsemble) -> dict[str, Any]:
    """An ensemble as JSON-ready data: per aggregate index the members' values, mean, range
    and relative half-range (``None`` where undefined), and the verdict."""

    indices = {key: ensemble.index(key).to_dict() for key in ("itae", "ise", "iae", "rmse")}
    return {
        "members": ensemble.size,
        "offset_rad": ensemble.offset,
        "diverged": ensemble.diverged,
        "chaotic": ensemble.chaotic,
        "indices": indices,
    }


def verdict(ensemble: RoundoffEnsemble) -> str:
    """One line: reproducible (to how much), or chaotic (to how much, and the range)."""
    if ensemble.diverged:
        return f"{ensemble.diverged} of {ensemble.size} round-off neighbours diverged"
    key, spread = ensemble.worst()
    if spread.chaotic:
        return (
            f"chaotic: the value is reproducible only to ±{100 * spread.relative:.2g} % "
            f"({key.upper()} {spread.low:.4g}–{spread.high:.4g})"
        )
    return f"reproducible (indices agree to {spread.relative:.1g})"
