"""Is a number reproducible? Round-off and noise ensembles of one run.

A closed loop can be sensitive to its initial state: offsetting q(0) by 1e-12 rad may move an
index by 20 %. Such a number, printed to four figures, is not a result but one draw.
:func:`roundoff_ensemble` reruns a run of an experiment from initial states that differ by
tiny seeded offsets (default ≤ 1e-12 rad, far below any sensor) in lock-step, and
:class:`RoundoffEnsemble` says how each index is distributed over the members: its median,
its 5 % and 95 % quantiles, and a 95 % interval for the median. A run is *reproducible to
round-off* when every index's 5–95 % spread is at most :data:`SPREAD_THRESHOLD` of its median,
else *sensitive to round-off*; for a sensitive run, :func:`finite_time_lyapunov` estimates how
fast neighbouring trajectories separate. A run with sensor noise also gets a *noise ensemble*
(:func:`noise_ensemble`): the same q(0), one sensor seed per member.

Indices: the aggregate ITAE, ISE, IAE, RMSE, and where the reference has steps each joint's
settling time and overshoot (:mod:`pdrbf_pin.metrics`).

The interval for the median is the order-statistic (binomial) one,
:func:`scipy.stats.quantile_test`: the median lies between the k-th and the (M − k + 1)-th
smallest of M values with a probability given by the binomial law alone, whatever the
distribution (≥ 95 % here), with no resampling and no seed; a bootstrap of a median from 30
members is coarse (the median of a resample takes few distinct values) and its coverage is
only approximate.

What 1e-12 rad can detect: an offset δ grows as δ·e^(λt) while it is small, so it moves an
index by 1 % only once δ·e^(λT) is about 1 % of the motion, i.e. for a finite-time Lyapunov
exponent λ ≳ ln(0.01 / δ) / T ≈ 23 / T (about 1.2 /s over a 20 s run). A weaker
sensitivity passes as reproducible; :data:`DEFAULT_OFFSET` can be raised (``pdrbf run
--roundoff-offset``) to see it while the growth stays linear. The exponent itself does not
depend on δ while the separation stays small.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import quantile_test

from .errors import ConfigError
from .experiments import Experiment, Setup, as_setup
from .experiments.portable import PortableExperiment, portable_setup
from .experiments.runner import batch_metrics, run_on_plants
from .metrics import Metrics
from .names import INDEX_LABELS

#: Relative 5–95 % spread ((q95 − q05) / |median|) beyond which an index is sensitive to
#: round-off (or varies with the noise draw).
SPREAD_THRESHOLD = 0.01
#: Size of the initial-position offsets [rad].
DEFAULT_OFFSET = 1e-12
#: Runs in an ensemble, the unperturbed one included.
DEFAULT_MEMBERS = 30
#: The quantiles reported beside the median (fractions).
QUANTILES = (0.05, 0.95)
#: Confidence of the interval for the median.
MEDIAN_CONFIDENCE = 0.95
#: An overshoot's spread is relative to max(|median|, this) [%]: an overshoot of 0 % is
#: common, and 1e-12 pp of it is no sensitivity.
OVERSHOOT_SCALE = 1.0
#: Members rerun with their trajectories kept for the finite-time Lyapunov exponent (the
#: unperturbed one included).
LYAPUNOV_MEMBERS = 5
#: The growth window of the Lyapunov fit ends where the median separation first reaches this
#: fraction of the unperturbed run's largest ‖(q, q̇)‖ (beyond it the growth saturates).
SATURATION = 0.01
#: The two kinds of ensemble.
KINDS = ("round-off", "noise")


@dataclass(frozen=True)
class Spread:
    """One quantity over an ensemble.

    Attributes:
        values: The members' values (the unperturbed run first), ``(M,)``; NaN where a member
            diverged or the value is undefined (a joint that has not settled).
        scale: The spread is relative to max(|median|, ``scale``) (in the quantity's unit).
    """

    values: np.ndarray
    scale: float = 0.0

    @property
    def defined(self) -> bool:
        """Whether every member has a value."""
        return bool(np.all(np.isfinite(self.values)))

    @property
    def applicable(self) -> bool:
        """Whether some member has a value (a settling time of a joint that never settles in
        any member is not a quantity of this run)."""
        return bool(np.any(np.isfinite(self.values)))

    def _quantile(self, fraction: float) -> float:
        return float(np.quantile(self.values, fraction)) if self.defined else math.nan

    @property
    def median(self) -> float:
        return self._quantile(0.5)

    @property
    def low(self) -> float:
        """The 5 % quantile (:data:`QUANTILES`; NaN when undefined)."""
        return self._quantile(QUANTILES[0])

    @property
    def high(self) -> float:
        """The 95 % quantile (NaN when undefined)."""
        return self._quantile(QUANTILES[1])

    @property
    def width(self) -> float:
        """q95 − q05, in the quantity's unit (NaN when undefined)."""
        return self.high - self.low

    @property
    def median_interval(self) -> tuple[float, float]:
        """A :data:`MEDIAN_CONFIDENCE` interval for the median, from order statistics (NaN
        bounds when undefined, or where too few members bound it)."""
        if not self.defined:
            return (math.nan, math.nan)
        interval = quantile_test(self.values, q=self.median, p=0.5).confidence_interval(
            MEDIAN_CONFIDENCE
        )
        return (float(interval.low), float(interval.high))

    @property
    def relative(self) -> float:
        """(q95 − q05) / max(|median|, scale) (0 for a constant quantity; inf when
        undefined or when a non-zero spread sits on a zero median)."""
        if not self.defined:
            return math.inf
        if self.width == 0.0:
            return 0.0
        size = max(abs(self.median), self.scale)
        return self.width / size if size != 0.0 else math.inf

    @property
    def sensitive(self) -> bool:
        """Whether the spread exceeds :data:`SPREAD_THRESHOLD`."""
        return self.relative > SPREAD_THRESHOLD

    @property
    def decimals(self) -> int | None:
        """Decimals the spread warrants: two digits of q95 − q05, at most four significant
        figures of the median (``None``: no spread, or undefined; print four figures)."""
        if not self.defined or self.width == 0.0:
            return None
        places = 1 - math.floor(math.log10(self.width))
        if self.median != 0.0:
            places = min(places, 3 - math.floor(math.log10(abs(self.median))))
        return max(places, 0)

    def format(self, value: float) -> str:
        """``value`` (the median, a quantile) to the :attr:`decimals` the spread warrants."""
        places = self.decimals
        return f"{value:.4g}" if places is None else f"{value:.{places}f}"

    def describe(self, unit: str = "") -> str:
        """``"84 (5–95 %: 73–95; median in 80–88)"``, to the decimals the spread warrants."""
        low, high = self.median_interval
        median_in = (
            f"; median in {self._range(low, high)}"
            if math.isfinite(low) and math.isfinite(high)
            else ""
        )
        quantiles = self._range(self.low, self.high)
        return f"{self.format(self.median)}{unit} (5–95 %: {quantiles}{unit}{median_in})"

    def _range(self, low: float, high: float) -> str:
        """``"74–100"``; ``"-43 to -5"`` where a dash would read as a minus sign."""
        dash = " to " if low < 0.0 or high < 0.0 else "–"
        return f"{self.format(low)}{dash}{self.format(high)}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: median, 5 % and 95 % quantiles, the median's interval, the relative
        spread, whether sensitive, the members' values (``None`` for what is undefined)."""
        low, high = self.median_interval
        return {
            "median": _finite(self.median),
            "q05": _finite(self.low),
            "q95": _finite(self.high),
            "median_interval": [_finite(low), _finite(high)],
            "median_confidence": MEDIAN_CONFIDENCE,
            "relative_spread": _finite(self.relative),
            "sensitive": self.sensitive,
            "members": [_finite(float(value)) for value in self.values],
        }


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class Lyapunov:
    """A finite-time Lyapunov exponent estimate.

    λ is the least-squares slope of the mean over the perturbed members of ln‖δx(t)‖,
    δx = (q, q̇)_b − (q, q̇)_0 (rad and rad/s, as one vector; the exponent does not depend on
    the norm), over the growth window: from the separation's minimum before saturation to the
    first instant where the median separation reaches :data:`SATURATION` of the unperturbed
    run's largest ‖(q, q̇)‖ (or the run's end). Separations are floored at the round-off
    floor (machine ε times that size).

    Attributes:
        exponent: λ [1/s].
        start, end: The growth window [s].
        members: Members used (the unperturbed one included).
    """

    exponent: float
    start: float
    end: float
    members: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "exponent_per_s": _finite(self.exponent),
            "window_s": [self.start, self.end],
            "members": self.members,
        }

    def describe(self) -> str:
        return (
            f"finite-time Lyapunov exponent ≈ {self.exponent:.2g} /s "
            f"(over {self.start:.3g}–{self.end:.3g} s)"
        )


def finite_time_lyapunov(t: np.ndarray, states: np.ndarray) -> Lyapunov:
    """The exponent of the separation of ``states`` ``(M, K, d)`` (member 0 the reference
    trajectory) sampled at ``t`` ``(K,)`` [s]; see :class:`Lyapunov` for the window rule.

    Raises:
        ConfigError: fewer than 2 members, or fewer than 2 instants.
    """
    if states.ndim != 3 or states.shape[0] < 2 or states.shape[1] < 2:
        raise ConfigError(
            f"a Lyapunov estimate needs (members ≥ 2, instants ≥ 2, d) states, got {states.shape}",
            field="states",
        )
    size = float(np.max(np.linalg.norm(states[0], axis=-1)))
    floor = np.finfo(float).eps * max(size, 1.0)
    separation = np.maximum(np.linalg.norm(states[1:] - states[0], axis=-1), floor)
    logs = np.log(separation).mean(axis=0)
    saturated = np.nonzero(np.median(separation, axis=0) >= SATURATION * size)[0]
    end = int(saturated[0]) if saturated.size else len(t) - 1
    start = int(np.argmin(logs[: end + 1]))
    if end - start < 1:  # saturated from the start: no growth to fit
        return Lyapunov(math.nan, float(t[start]), float(t[end]), states.shape[0])
    slope = np.polyfit(t[start : end + 1], logs[start : end + 1], 1)[0]
    return Lyapunov(float(slope), float(t[start]), float(t[end]), states.shape[0])


@dataclass(frozen=True)
class RoundoffEnsemble:
    """A run and its round-off neighbours (or its noise draws).

    Attributes:
        controller: Controller name in the experiment.
        offset: Size of the offsets of q(0) [rad] (0 for a noise ensemble).
        members: Each member's metrics, the unperturbed run first (diverged members marked).
        kind: ``"round-off"`` (q(0) differs) or ``"noise"`` (the sensor seed differs).
        lyapunov: The finite-time Lyapunov exponent, for a sensitive round-off ensemble
            (``None``: not estimated).
    """

    controller: str
    offset: float
    members: tuple[Metrics, ...]
    kind: str = "round-off"
    lyapunov: Lyapunov | None = None

    @property
    def size(self) -> int:
        return len(self.members)

    @property
    def diverged(self) -> int:
        """Members that diverged."""
        return sum(member.diverged for member in self.members)

    def spread(self, quantity: Callable[[Metrics], float | None], scale: float = 0.0) -> Spread:
        """``quantity`` (a function of one member's metrics) over the members."""
        values = [None if member.diverged else quantity(member) for member in self.members]
        return Spread(np.array([math.nan if value is None else value for value in values]), scale)

    def index(self, key: str) -> Spread:
        """An aggregate index (``"itae"``, ``"ise"``, ``"iae"``, ``"rmse"``) over the members."""
        return self.spread(lambda metrics: metrics.index(key))

    def quantities(self) -> dict[str, Spread]:
        """Every index over the members: the aggregates, then each joint's settling time and
        overshoot where some member has one (keys ``settling_time_s_1``, ``overshoot_pct_1``,
        joints from 1)."""
        out = {key: self.index(key) for key in INDEX_LABELS}
        joints = len(self.members[0].joints)
        for joint in range(joints):
            for field, scale in (("settling_time_s", 0.0), ("overshoot_pct", OVERSHOOT_SCALE)):
                spread = self.spread(_joint_reader(joint, field), scale)
                if spread.applicable:
                    out[f"{field}_{joint + 1}"] = spread
        return out

    def worst(self) -> tuple[str, Spread]:
        """The index that moves most (relatively) among those every member has, and its
        spread (an aggregate index always is one, unless members diverged)."""
        spreads = self.quantities()
        defined = {key: spread for key, spread in spreads.items() if spread.defined} or spreads
        key = max(defined, key=lambda name: defined[name].relative)
        return key, defined[key]

    def partly_defined(self) -> dict[str, int]:
        """The indices that some members have and others not (a joint that settles in some
        runs only), with how many members have them (diverged members aside)."""
        if self.diverged:
            return {}
        return {
            key: int(np.isfinite(spread.values).sum())
            for key, spread in self.quantities().items()
            if not spread.defined
        }

    @property
    def sensitive(self) -> bool:
        """Whether an index's 5–95 % spread exceeds :data:`SPREAD_THRESHOLD`, an index is
        defined in some members only, or some members diverged and others did not."""
        if 0 < self.diverged < self.size:
            return True
        if self.diverged:
            return False
        return bool(self.partly_defined()) or self.worst()[1].sensitive

    @property
    def label(self) -> str:
        """``"reproducible to round-off"`` or ``"sensitive to round-off"`` (a noise ensemble:
        ``"insensitive to the noise draw"`` or ``"varies with the noise draw"``)."""
        if self.kind == "noise":
            return (
                "varies with the noise draw" if self.sensitive else "insensitive to the noise draw"
            )
        return "sensitive to round-off" if self.sensitive else "reproducible to round-off"

    @property
    def who(self) -> str:
        """``"30 runs whose q(0) differs by up to 1e-12 rad"`` (or ``"30 sensor seeds"``)."""
        if self.kind == "noise":
            return f"{self.size} runs with their own sensor-noise seeds (same q(0))"
        return f"{self.size} runs whose q(0) differs by up to {self.offset:g} rad"


def _joint_reader(joint: int, field: str) -> Callable[[Metrics], float | None]:
    """Joint ``joint``'s ``field`` (``settling_time_s``, ``overshoot_pct``) of a run."""

    def read(metrics: Metrics) -> float | None:
        value = getattr(metrics.joints[joint], field)
        return None if value is None else float(value)

    return read


def quantity_label(key: str) -> str:
    """``"ITAE"``, ``"settling time θ1"``, ``"overshoot θ2"`` for a key of
    :meth:`RoundoffEnsemble.quantities`."""
    if key in INDEX_LABELS:
        return INDEX_LABELS[key]
    field, _, joint = key.rpartition("_")
    return f"{'settling time' if field == 'settling_time_s' else 'overshoot'} θ{joint}"


def quantity_unit(key: str) -> str:
    """The unit suffix of a key of :meth:`RoundoffEnsemble.quantities` in text."""
    if key.startswith("settling_time_s"):
        return " s"
    return " %" if key.startswith("overshoot_pct") else ""


def detectable_exponent(offset: float, duration: float) -> float:
    """The smallest finite-time Lyapunov exponent [1/s] that offsets of ``offset`` [rad] reveal
    in a run of ``duration`` [s]: δ·e^(λT) must reach :data:`SPREAD_THRESHOLD` of a motion of
    order 1 rad, so λ ≈ ln(SPREAD_THRESHOLD / δ) / T."""
    return math.log(SPREAD_THRESHOLD / offset) / duration


def initial_offsets(n: int, members: int, offset: float, seed: int = 0) -> np.ndarray:
    """Seeded offsets of q(0), ``(members, n)`` [rad]: zero for the first member, then
    entries drawn uniformly in [-offset, offset] (distinct members, even for n = 1)."""
    _check_members(members)
    if not (offset > 0.0 and math.isfinite(offset)):
        raise ConfigError(f"the offset must be positive, got {offset}", field="offset")
    draws = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(members - 1, n))
    return np.vstack([np.zeros((1, n)), offset * draws])


def _check_members(members: int) -> None:
    if members < 2:
        raise ConfigError(f"an ensemble needs at least 2 members, got {members}", field="members")


def _checked(experiment: Setup | Experiment, controller: str) -> Setup:
    setup = as_setup(experiment)
    if controller not in setup.controller_names:
        raise ConfigError(
            f"no controller {controller!r}; expected one of {list(setup.controller_names)}",
            source=setup.source,
            field="controllers",
        )
    return setup


def _start(setup: Setup) -> np.ndarray:
    return np.zeros(setup.plant.n) if setup.q0 is None else np.asarray(setup.q0, dtype=float)


def roundoff_ensemble(
    experiment: Setup | Experiment,
    controller: str,
    *,
    members: int = DEFAULT_MEMBERS,
    offset: float = DEFAULT_OFFSET,
    seed: int = 0,
    threads: int = 1,
    lyapunov: bool = True,
) -> RoundoffEnsemble:
    """Run ``controller`` of ``experiment`` from ``members`` initial positions q(0) + δ_k
    (δ_0 = 0, the others within ±``offset`` rad per joint, seeded), in one batch with the
    metrics streamed; if it is sensitive and ``lyapunov``, its first
    :data:`LYAPUNOV_MEMBERS` members again with their trajectories kept, for
    :func:`finite_time_lyapunov`.

    The plant, reference, disturbance, actuators and sensing are the experiment's; sensor noise,
    if any, is the single run's draw in every member, so only the initial state differs and
    member 0 is the single run itself.
    """
    setup = _checked(experiment, controller)
    starts = _start(setup) + initial_offsets(setup.plant.n, members, offset, seed)
    batch = run_on_plants(
        setup,
        controller,
        [setup.plant] * members,
        threads=threads,
        samples=[0] * members,  # one noise draw (the single run's): only q(0) differs
        q0=starts,
    )
    ensemble = RoundoffEnsemble(
        controller, offset, tuple(batch_metrics(batch, setup.config.aggregation))
    )
    if not (lyapunov and ensemble.sensitive and ensemble.diverged == 0):
        return ensemble
    kept = min(members, LYAPUNOV_MEMBERS)
    logged = run_on_plants(
        setup,
        controller,
        [setup.plant] * kept,
        threads=threads,
        samples=[0] * kept,
        q0=starts[:kept],
        log="full",
    )
    assert logged.q is not None  # log="full" keeps the trajectories
    assert logged.v is not None
    states = np.concatenate([logged.q, logged.v], axis=-1)
    return RoundoffEnsemble(
        controller,
        offset,
        ensemble.members,
        lyapunov=finite_time_lyapunov(logged.t, states),
    )


def noisy(setup: Setup) -> bool:
    """Whether ``setup``'s sensors draw noise (a noise ensemble then means something)."""
    sensing = setup.sensing
    return sensing is not None and bool(
        np.any(sensing.position_noise) or np.any(sensing.velocity_noise)
    )


def noise_ensemble(
    experiment: Setup | Experiment,
    controller: str,
    *,
    members: int = DEFAULT_MEMBERS,
    threads: int = 1,
) -> RoundoffEnsemble:
    """Run ``controller`` of ``experiment`` ``members`` times from the same q(0), member k
    with the k-th child of the ``[sensing]`` seed (member 0 is the single run), in one batch
    with the metrics streamed.

    Raises:
        ConfigError: the experiment's sensors draw no noise.
    """
    setup = _checked(experiment, controller)
    _check_members(members)
    if not noisy(setup):
        raise ConfigError(
            "a noise ensemble needs sensor noise (sensing.position_noise or "
            "sensing.velocity_noise > 0)",
            source=setup.source,
            field="sensing",
        )
    batch = run_on_plants(
        setup, controller, [setup.plant] * members, threads=threads, samples=range(members)
    )
    return RoundoffEnsemble(
        controller, 0.0, tuple(batch_metrics(batch, setup.config.aggregation)), kind="noise"
    )


@dataclass(frozen=True)
class EnsembleTask:
    """One controller's ensemble, self-contained so that any worker can run it
    (``lyapunov``: whether a sensitive round-off ensemble gets its exponent)."""

    experiment: PortableExperiment
    controller: str
    members: int = DEFAULT_MEMBERS
    offset: float = DEFAULT_OFFSET
    kind: str = "round-off"
    lyapunov: bool = True


def run_ensemble_task(task: EnsembleTask) -> RoundoffEnsemble:
    """A worker's ensemble: the experiment built (once per process), the ensemble run."""
    setup = task.experiment.setup()
    if task.kind == "noise":
        return noise_ensemble(setup, task.controller, members=task.members)
    return roundoff_ensemble(
        setup,
        task.controller,
        members=task.members,
        offset=task.offset,
        lyapunov=task.lyapunov,
    )


def ensemble_tasks(
    setup: Setup,
    *,
    members: int = DEFAULT_MEMBERS,
    offset: float = DEFAULT_OFFSET,
    controllers: Sequence[str] | None = None,
    kind: str = "round-off",
    lyapunov: bool = True,
) -> list[EnsembleTask]:
    """One task per controller of ``setup`` (default all; the same offsets for all); a
    noise ensemble's (``kind="noise"``) only where the sensors draw noise (else none);
    ``lyapunov``: see :func:`roundoff_ensemble`."""
    if kind not in KINDS:
        raise ConfigError(f"unknown ensemble kind {kind!r}; expected one of {KINDS}", field="kind")
    if kind == "noise" and not noisy(setup):
        return []
    portable = portable_setup(setup, f"a {kind} ensemble")
    names = setup.controller_names if controllers is None else controllers
    return [EnsembleTask(portable, name, members, offset, kind, lyapunov) for name in names]


def ensemble_summary(ensemble: RoundoffEnsemble) -> dict[str, Any]:
    """An ensemble as JSON-ready data: per index (:meth:`RoundoffEnsemble.quantities`) the
    members' values, median, quantiles, the median's interval and relative spread (``None``
    where undefined), the label and, where estimated, the Lyapunov exponent."""
    return {
        "kind": ensemble.kind,
        "members": ensemble.size,
        "offset_rad": ensemble.offset,
        "diverged": ensemble.diverged,
        "sensitive": ensemble.sensitive,
        "label": ensemble.label,
        "spread_threshold": SPREAD_THRESHOLD,
        "quantiles": list(QUANTILES),
        "lyapunov": None if ensemble.lyapunov is None else ensemble.lyapunov.to_dict(),
        "indices": {key: spread.to_dict() for key, spread in ensemble.quantities().items()},
    }


def verdict(ensemble: RoundoffEnsemble) -> str:
    """One line: the label; for a sensitive (or noise) ensemble the most-moving index as
    median and quantiles, and the Lyapunov exponent where estimated."""
    if ensemble.diverged:
        return (
            f"{ensemble.label}: {ensemble.diverged} of {ensemble.size} members diverged"
            if ensemble.diverged < ensemble.size
            else f"all {ensemble.size} members diverged"
        )
    key, spread = ensemble.worst()
    if not ensemble.sensitive and ensemble.kind == "round-off":
        return (
            f"{ensemble.label} (every index's 5–95 % spread ≤ {spread.relative:.1g} of its median)"
        )
    text = f"{ensemble.label}: {spread_text(key, spread)}"
    partly = "".join(
        f"; {quantity_label(name)} defined in {count} of {ensemble.size} members only"
        for name, count in ensemble.partly_defined().items()
    )
    text += partly
    return text if ensemble.lyapunov is None else f"{text}; {ensemble.lyapunov.describe()}"


def spread_text(key: str, spread: Spread) -> str:
    """``"ITAE 89 (5–95 %: 74–100; median in 84–95), a 5–95 % spread of 30 %"``."""
    return (
        f"{quantity_label(key)} {spread.describe(quantity_unit(key))}, a 5–95 % spread of "
        f"{100 * spread.relative:.2g} %"
    )
