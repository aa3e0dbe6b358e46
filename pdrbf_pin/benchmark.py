"""Benchmark: is controller A better than B on this arm and task, and how sure are we?

Two parts. The statistics (:func:`median_interval`, :func:`paired_ratio`, :func:`win_rate`,
:func:`wilcoxon_p`, :func:`holm`) are functions of per-plant indices paired by plant, built
on scipy.stats. The orchestration (:func:`benchmark`) tunes every controller under one
:class:`Protocol`, then runs every tuned controller on the same held-out plants (as a Monte
Carlo sweep draws them) and writes a results directory.

Statistics (all at :data:`CONFIDENCE`):

* median of a controller's index: percentile bootstrap (:data:`RESAMPLES` resamples,
  seeded) of the median over the plants where it did not diverge;
* paired ratio against the reference: the median over plants of index / reference index,
  with the percentile bootstrap interval of that median (resampling plants keeps the pairs);
* win rate: the share of plants where the controller's index is strictly lower than the
  reference's, among the plants where they differ (ties left out, as the Wilcoxon test
  leaves out zero differences), with the Wilson score interval (scipy.stats.binomtest);
* Wilcoxon signed-rank test (two-sided, paired; zero differences dropped, ``wilcox``);
  where every difference is zero there is no evidence of a difference: p = 1;
* Holm's step-down correction across every p-value of the table.

Divergences are reported apart: a diverged run has no index, so each controller's median
is over its own plants that did not diverge, and the paired statistics are over the plants
where neither the controller nor the reference diverged (the count of each is reported).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ._io import results_directory, toolkit_version
from .errors import ConfigError
from .events import EventRange
from .executors import Executor, SerialExecutor
from .experiments import PlantDraws, Setup, plant_draws
from .experiments.portable import portable_setup
from .run_warnings import TUNING_GENERATIONS
from .sweeps import MonteCarloTask, _digits
from .tuning import (
    BOXES,
    CLOSED_LOOP_UNITS,
    INDICES,
    TUNABLE,
    ClosedLoopBox,
    budget_for,
    plan,
    search_centre,
    search_space,
    tune,
)

#: Confidence level of every interval.
CONFIDENCE = 0.95
#: Bootstrap resamples per interval.
RESAMPLES = 2000
#: Significance level a Holm-corrected p-value is compared with.
ALPHA = 0.05
#: Fewest tuning seeds (independent searches per controller) of the protocol.
MIN_TUNING_SEEDS = 3
#: A controller's tuning is "not converged" when the spread (max - min) / min of its
#: seeds' best scores exceeds this.
CONVERGENCE_SPREAD = 0.05
#: A tuned entry closer to its box's bound than this share of the box's (log) width is
#: reported as at the edge.
EDGE = 0.02
#: Fewest evaluation plants: the smallest two-sided Wilcoxon p-value of n pairs is 2 / 2ⁿ,
#: which falls below 0.05 from n = 6 on (with fewer, no difference could be significant).
MIN_PLANTS = 6
#: The default tuning objective: ITAE [rad·s²] plus the excess over the URDF's limits, each
#: weighted so that an excess held for the whole run costs about as much as a poor ITAE:
#: torque 1e-3 per N²·m²·s (a 30 N·m excess for 1 s: 0.9), speed 1 per rad²/s (1 rad/s over
#: for 1 s: 1), range 10 per rad²·s (0.3 rad past a joint stop for 1 s: 0.9; a joint stop is
#: the hardest limit). ITAE of the paper's 5 s step is of order 0.1 to 1.
OBJECTIVE = "itae,torque_excess:1e-3,speed_excess:1,range_excess:10"
#: What a benchmark results directory holds.
BENCHMARK_FILES = ("benchmark.json", "table.md", "README.md", "samples.csv", "intervals.png")


# ---------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class Interval:
    """An estimate with its :data:`CONFIDENCE` interval [low, high] (NaN: no data)."""

    estimate: float
    low: float
    high: float

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high

    def to_dict(self) -> dict[str, float | None]:
        return {key: _finite(value) for key, value in asdict(self).items()}


NO_INTERVAL = Interval(math.nan, math.nan, math.nan)


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def median_interval(values: np.ndarray, rng: np.random.Generator) -> Interval:
    """The median of ``values`` (finite entries; NaN: a diverged run, left out) with its
    percentile bootstrap interval (``rng`` draws the resamples)."""
    from scipy.stats import bootstrap

    data = np.asarray(values, dtype=float)
    data = data[np.isfinite(data)]
    if data.size == 0:
        return NO_INTERVAL
    median = float(np.median(data))
    if data.size == 1 or np.ptp(data) == 0.0:
        # Every resample has the same median (scipy would call the distribution degenerate).
        return Interval(median, median, median)
    result = bootstrap(
        (data,),
        np.median,
        confidence_level=CONFIDENCE,
        n_resamples=RESAMPLES,
        method="percentile",
        rng=rng,
    )
    low, high = result.confidence_interval
    return Interval(median, float(low), float(high))


def paired_ratio(values: np.ndarray, reference: np.ndarray, rng: np.random.Generator) -> Interval:
    """The median over plants of ``values / reference`` (same plants, same order; plants
    where either is NaN left out) with its bootstrap interval: 1.2 means 20 % worse than
    the reference on the median plant."""
    values, reference = _paired(values, reference)
    return median_interval(values / reference, rng)


def win_rate(values: np.ndarray, reference: np.ndarray) -> tuple[Interval, int]:
    """(share of plants where ``values`` < ``reference`` among those where they differ, with
    its Wilson score interval; the number of ties). No plant differs: NaN."""
    from scipy.stats import binomtest

    values, reference = _paired(values, reference)
    ties = int(np.sum(values == reference))
    trials = values.size - ties
    if trials == 0:
        return NO_INTERVAL, ties
    wins = int(np.sum(values < reference))
    low, high = binomtest(wins, trials).proportion_ci(CONFIDENCE, method="wilson")
    return Interval(wins / trials, float(low), float(high)), ties


def wilcoxon_p(values: np.ndarray, reference: np.ndarray) -> float:
    """Two-sided p-value of the paired Wilcoxon signed-rank test of ``values`` against
    ``reference`` (zero differences dropped). Every difference zero: 1 (the data show no
    difference; scipy would return NaN). No pair: NaN."""
    from scipy.stats import wilcoxon

    values, reference = _paired(values, reference)
    if values.size == 0:
        return math.nan
    if not np.any(values != reference):
        return 1.0
    return float(wilcoxon(values, reference, zero_method="wilcox").pvalue)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given (NaN entries stay NaN and do
    not count): the i-th smallest of m is multiplied by m - i + 1 (i from 1), then made
    non-decreasing in that order and capped at 1."""
    p = np.asarray(p_values, dtype=float)
    adjusted = np.full(p.shape, math.nan)
    kept = np.flatnonzero(np.isfinite(p))
    order = kept[np.argsort(p[kept], kind="stable")]
    m = order.size
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p[index])))
        adjusted[index] = running
    return adjusted.tolist()


def _paired(values: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs where neither entry is NaN (a diverged run)."""
    a, b = np.asarray(values, dtype=float), np.asarray(reference, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples of different shapes {a.shape} and {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    return a[ok], b[ok]


# ---------------------------------------------------------------------------- protocol


@dataclass(frozen=True)
class Protocol:
    """How a benchmark tunes and evaluates (recorded in ``benchmark.json``).

    Attributes:
        plants: Held-out evaluation plants (each test meets the same ones).
        perturb: ±fraction of the plant's parameters drawn per plant (Monte Carlo's draws).
        seed: Root seed: its spawned children draw the tuning plants (child 0), the
            evaluation plants (child 1), the searches' seeds (child 2) and the bootstrap
            resamples (child 3).
        tune: Tune every controller first (else: compare the files' gains as they are).
        generations: Generations of differential evolution, for every controller whatever
            its dimension d: its budget is (1 + G) · 6 · d runs (``budget_for``), so every
            controller gets the same runs per tuned parameter.
        tuning_seeds: Independent searches per controller; the best is kept.
        tuning_plants: Plants of the robust objective (its mean over them), drawn apart
            from the evaluation plants.
        boxes: ``"closed-loop"`` (default): every controller searched in the same
            :class:`~pdrbf_pin.tuning.ClosedLoopBox` (bandwidth, damping, integral rate
            per joint), so that all can reach the same closed loops; ``"relative"``: each
            tuned entry within ×/÷ ``spread`` of the file's value.
        spread: The relative box's factor (and, in the closed-loop box, that of the entries
            without a closed-loop meaning).
        objective: Tuning objective (``tune``'s syntax), penalties included: by default the
            excess over the URDF's torque, speed and position limits (:data:`OBJECTIVE`).
        params: Parameters tuned (None: every one each controller can tune,
            :func:`tuned_params`).
        index: The index compared.
    """

    plants: int = 30
    perturb: float = 0.2
    seed: int = 0
    tune: bool = True
    generations: int = TUNING_GENERATIONS
    tuning_seeds: int = MIN_TUNING_SEEDS
    tuning_plants: int = 5
    boxes: str = "closed-loop"
    spread: float = 5.0
    objective: str = OBJECTIVE
    params: tuple[str, ...] | None = None
    index: str = "itae"
    perturb_only: tuple[str, ...] | None = None
    vary: tuple[EventRange, ...] = ()

    def check(self) -> None:
        """Raise :class:`ConfigError` for a protocol below its stated minimums."""
        if self.plants < MIN_PLANTS:
            raise ConfigError(
                f"expected at least {MIN_PLANTS} evaluation plants, got {self.plants}",
                field="plants",
                value=self.plants,
            )
        if self.index not in INDICES:
            raise ConfigError(
                f"unknown index {self.index!r}; expected {', '.join(INDICES)}",
                field="index",
                value=self.index,
            )
        if not self.tune:
            return
        if self.boxes not in BOXES:
            raise ConfigError(
                f"unknown boxes {self.boxes!r}; expected {', '.join(BOXES)}",
                field="boxes",
                value=self.boxes,
            )
        if self.generations < TUNING_GENERATIONS:
            raise ConfigError(
                f"the protocol tunes for at least {TUNING_GENERATIONS} generations of "
                f"differential evolution, got {self.generations}",
                field="generations",
                value=self.generations,
            )
        if self.tuning_seeds < MIN_TUNING_SEEDS:
            raise ConfigError(
                f"the protocol tunes from at least {MIN_TUNING_SEEDS} seeds (their spread says "
                f"whether the search converged), got {self.tuning_seeds}",
                field="tuning_seeds",
                value=self.tuning_seeds,
            )
        if self.tuning_plants < 1:
            raise ConfigError(
                f"expected at least 1 tuning plant, got {self.tuning_plants}",
                field="tuning_plants",
                value=self.tuning_plants,
            )

    def seeds(self) -> tuple[np.random.SeedSequence, ...]:
        """(tuning plants, evaluation plants, searches, bootstrap) seed sequences."""
        return tuple(np.random.SeedSequence(self.seed).spawn(4))

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["vary"] = {item.key: [item.low, item.high] for item in self.vary}
        out["params"] = None if self.params is None else list(self.params)
        out["perturb_only"] = None if self.perturb_only is None else list(self.perturb_only)
        return out


def _int_seed(sequence: np.random.SeedSequence) -> int:
    """An integer seed for the functions that take one (``tune``), from ``sequence``."""
    return int(sequence.generate_state(1)[0])


@dataclass(frozen=True)
class Tuned:
    """One controller's tuning on one test: every seed's best score and the kept gains."""

    test: str
    controller: str
    box: dict[str, list[list[float]]]
    budget: int
    population: int
    generations: int
    seeds: tuple[int, ...]
    scores: tuple[float, ...]
    initial_score: float
    best: dict[str, list[float]]
    diverged: int
    #: The best gains as ``--set`` assignments (``controllers.NAME.kp=[...]``).
    settings: tuple[str, ...] = ()
    #: The best point in the box's coordinates (``best`` when the box is relative).
    point: dict[str, list[float]] | None = None
    #: The tuned parameters searched relatively inside a closed-loop box.
    relative: tuple[str, ...] = ()

    @property
    def spread(self) -> float:
        """(max - min) / min of the seeds' best scores (inf: a seed found nothing finite)."""
        low, high = min(self.scores), max(self.scores)
        if not math.isfinite(high) or low <= 0.0:
            return math.inf
        return (high - low) / low

    @property
    def converged(self) -> bool:
        return self.spread <= CONVERGENCE_SPREAD

    @property
    def at_edge(self) -> list[str]:
        """The tuned entries (``kp[1]``) whose best value lies within :data:`EDGE` (in log
        space, as the search runs; linearly for a box from 0, as ρ's) of its box's bound: the
        box, not the search, chose it."""
        found = []
        for name, values in (self.best if self.point is None else self.point).items():
            for i, (value, (low, high)) in enumerate(zip(values, self.box[name], strict=True)):
                if low <= 0.0:
                    near = min(value - low, high - value) <= EDGE * (high - low)
                else:
                    near = min(math.log(value / low), math.log(high / value)) <= EDGE * math.log(
                        high / low
                    )
                if near:
                    found.append(f"{name}[{i + 1}]" if len(values) > 1 else name)
        return found

    def to_dict(self) -> dict[str, Any]:
        return {
            "box": self.box,
            "relative": list(self.relative),
            "best_point": self.point,
            "budget": self.budget,
            "population": self.population,
            "generations": self.generations,
            "seeds": list(self.seeds),
            "best_scores": [_finite(score) for score in self.scores],
            "initial_score": _finite(self.initial_score),
            "spread": _finite(self.spread),
            "converged": self.converged,
            "best": self.best,
            "at_edge": self.at_edge,
            "diverged_candidates": self.diverged,
        }


def tuned_params(setup: Setup, controller: str, params: Sequence[str] | None) -> list[str]:
    """The parameters the protocol tunes for ``controller``: ``params``, or every one
    ``pdrbf tune`` can search for it (those of kp, kd, alpha it has, and those its type
    declares: PID's ki and integral_limit, the adaptive laws' lam and rate), so that no
    controller is compared with a gain left at its file's value."""
    if params is not None:
        return list(params)
    from .controllers.registry import tunable_parameters

    declared = tunable_parameters(
        setup.config.controllers[controller], setup.controller(controller)
    )
    own = []
    for name in dict.fromkeys((*TUNABLE, *declared)):
        try:
            search_centre(setup, controller, [name])
        except ConfigError:
            continue
        own.append(name)
    return own


def tune_controller(
    setup: Setup,
    controller: str,
    protocol: Protocol,
    *,
    executor: Executor | None = None,
    progress: Callable[[int], None] | None = None,
) -> Tuned:
    """Tune ``controller`` of ``setup`` under ``protocol``: ``tuning_seeds`` searches of
    ``generations`` generations over the same tuning plants; the best search's gains."""
    params = tuned_params(setup, controller, protocol.params)
    space = search_space(setup, controller, params, boxes=protocol.boxes, spread=protocol.spread)
    dims = space.dims
    budget = budget_for(protocol.generations, dims)
    population, generations = plan(budget, dims)
    plants_seed, _, searches, _ = protocol.seeds()
    seeds = tuple(_int_seed(s) for s in searches.spawn(protocol.tuning_seeds))
    results = [
        tune(
            setup,
            controller=controller,
            params=params,
            objective=protocol.objective,
            budget=budget,
            seed=seed,
            plants_seed=_int_seed(plants_seed),
            spread=protocol.spread,
            robust=protocol.tuning_plants,
            perturb=protocol.perturb,
            executor=executor,
            progress=progress,
            perturb_only=protocol.perturb_only,
            vary=protocol.vary,
            boxes=protocol.boxes,
        )
        for seed in seeds
    ]
    best = min(results, key=lambda result: result.best_score)
    return Tuned(
        test=setup.name,
        controller=controller,
        box=space.box(),
        budget=budget,
        population=population,
        generations=generations,
        seeds=seeds,
        scores=tuple(result.best_score for result in results),
        initial_score=results[0].initial_score,
        best=best.best,
        diverged=sum(result.diverged for result in results),
        settings=tuple(best.overrides()),
        point=best.best_point,
        relative=tuple(space.relative()),
    )


def planned_runs(setups: Sequence[Setup], protocol: Protocol) -> int:
    """The most candidate evaluations and plant runs a benchmark of ``setups`` makes (a
    progress bar's length; a search that converges early makes fewer)."""
    runs = protocol.plants * len(setups)
    if protocol.tune:
        for setup in setups:
            for name in setup.controller_names:
                params = tuned_params(setup, name, protocol.params)
                space = search_space(
                    setup, name, params, boxes=protocol.boxes, spread=protocol.spread
                )
                dims = space.dims
                runs += protocol.tuning_seeds * budget_for(protocol.generations, dims)
    return runs


# ---------------------------------------------------------------------------- evaluation


def _evaluate_batch(task: MonteCarloTask) -> list[dict[str, Any]]:
    """Every controller of the task's experiment on its plants: one row per plant, each
    index of :data:`~pdrbf_pin.tuning.INDICES` (None where the run diverged)."""
    from .experiments import batch_metrics, drawn_plants, run_on_plants

    setup = task.experiment.setup()
    plants, events = drawn_plants(setup, task.draws, task.values, task.varied)
    rows: list[dict[str, Any]] = [
        {"test": setup.name, "plant": sample, **values, **drawn}
        for sample, values, drawn in zip(task.samples, task.values, task.varied, strict=True)
    ]
    for name in setup.controller_names:
        batch = run_on_plants(setup, name, plants, samples=task.samples, events=events)
        for row, metrics in zip(rows, batch_metrics(batch, setup.config.aggregation), strict=True):
            for key in INDICES:
                row[f"{name}.{key}"] = _digits(metrics.index(key))
            row[f"{name}.diverged"] = metrics.diverged
    return rows


def _draws(setup: Setup, protocol: Protocol) -> PlantDraws:
    return plant_draws(
        setup,
        protocol.perturb,
        perturb_only=protocol.perturb_only,
        vary=protocol.vary,
        field="perturb",
    )


def _evaluation_tasks(
    setups: Sequence[Setup], protocol: Protocol, batch_size: int
) -> tuple[list[MonteCarloTask], PlantDraws]:
    _, evaluation, _, _ = protocol.seeds()
    seeds = evaluation.spawn(protocol.plants)
    tasks, draws = [], None
    for setup in setups:
        draws = _draws(setup, protocol)
        original = setup.plant.parameters()
        drawn = [draws.draw(original, s) for s in seeds]
        portable = portable_setup(setup, "a benchmark")
        for start in range(0, protocol.plants, batch_size):
            ids = tuple(range(start, min(start + batch_size, protocol.plants)))
            tasks.append(
                MonteCarloTask(
                    portable,
                    ids,
                    tuple(drawn[i][0] for i in ids),
                    tuple(drawn[i][1] for i in ids),
                    draws,
                )
            )
    assert draws is not None  # at least one setup
    return tasks, draws


# ---------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Cell:
    """One test × controller of the table (index: the protocol's)."""

    test: str
    controller: str
    plants: int
    diverged: int
    median: Interval
    p95: float
    effort: float
    torque_excess: float
    #: Against the reference (None for the reference itself):
    paired: int | None = None
    ratio: Interval | None = None
    win_rate: Interval | None = None
    ties: int | None = None
    p: float | None = None
    p_holm: float | None = None

    @property
    def significant(self) -> bool | None:
        return None if self.p_holm is None or math.isnan(self.p_holm) else self.p_holm < ALPHA

    def to_dict(self) -> dict[str, Any]:
        return {
            "plants": self.plants,
            "diverged": self.diverged,
            "median": self.median.to_dict(),
            "p95": _finite(self.p95),
            "effort_median": _finite(self.effort),
            "torque_excess_median": _finite(self.torque_excess),
            "paired_plants": self.paired,
            "ratio": None if self.ratio is None else self.ratio.to_dict(),
            "win_rate": None if self.win_rate is None else self.win_rate.to_dict(),
            "ties": self.ties,
            "wilcoxon_p": _finite(self.p),
            "holm_p": _finite(self.p_holm),
            "significant": self.significant,
        }


def _percentile(values: np.ndarray, q: float) -> float:
    """The ``q``-th percentile of the runs that did not diverge (NaN: none)."""
    finite = values[np.isfinite(values)]
    return float(np.percentile(finite, q)) if finite.size else math.nan


def table_cells(
    columns: dict[tuple[str, str], dict[str, np.ndarray]],
    *,
    reference: str,
    index: str,
    seed: np.random.SeedSequence,
) -> list[Cell]:
    """The table of per-plant ``columns`` ((test, controller) → index → values by plant,
    NaN where diverged): every statistic, the p-values Holm-corrected across the table."""
    cells = []
    rngs = iter(np.random.default_rng(s) for s in seed.spawn(2 * len(columns)))
    for (test, name), values in columns.items():
        own = values[index]
        cell = Cell(
            test=test,
            controller=name,
            plants=own.size,
            diverged=int(np.sum(~np.isfinite(own))),
            median=median_interval(own, next(rngs)),
            p95=_percentile(own, 95),
            effort=_percentile(values["effort"], 50),
            torque_excess=_percentile(values["torque_excess"], 50),
        )
        ratio_rng = next(rngs)
        if name != reference:
            base = columns[(test, reference)][index]
            rate, ties = win_rate(own, base)
            cell = replace(
                cell,
                paired=int(np.sum(np.isfinite(own) & np.isfinite(base))),
                ratio=paired_ratio(own, base, ratio_rng),
                win_rate=rate,
                ties=ties,
                p=wilcoxon_p(own, base),
            )
        cells.append(cell)
    compared = [i for i, cell in enumerate(cells) if cell.p is not None]
    adjusted = holm([cells[i].p for i in compared])  # type: ignore[misc]
    for i, p in zip(compared, adjusted, strict=True):
        cells[i] = replace(cells[i], p_holm=p)
    return cells


# ---------------------------------------------------------------------------- the command


@dataclass
class Benchmark:
    """A benchmark's protocol, tuning, per-plant rows and table."""

    tests: list[str]
    controllers: list[str]
    reference: str
    protocol: Protocol
    tuning: list[Tuned]
    rows: list[dict[str, Any]]
    cells: list[Cell]
    draws: dict[str, Any] = field(default_factory=dict)

    def cell(self, test: str, controller: str) -> Cell:
        return next(c for c in self.cells if c.test == test and c.controller == controller)

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": "benchmark",
            "version": toolkit_version(),
            "tests": self.tests,
            "controllers": self.controllers,
            "reference": self.reference,
            "protocol": {
                **self.protocol.to_dict(),
                **self.draws,
                "confidence": CONFIDENCE,
                "bootstrap": f"percentile, {RESAMPLES} resamples",
                "win_rate_interval": "Wilson score (ties left out)",
                "test": "Wilcoxon signed-rank, two-sided, paired, zero differences dropped",
                "correction": "Holm, across the table",
                "alpha": ALPHA,
                "convergence_spread": CONVERGENCE_SPREAD,
                "divergences": "left out: medians over each controller's own plants, paired "
                "statistics over the plants where neither diverged",
                "seeds": "SeedSequence(seed).spawn(4): tuning plants, evaluation plants, "
                "searches, bootstrap",
            },
            "tuning": {f"{item.test}/{item.controller}": item.to_dict() for item in self.tuning},
            "table": {f"{cell.test}/{cell.controller}": cell.to_dict() for cell in self.cells},
        }


def check_benchmark(
    setups: Sequence[Setup], protocol: Protocol, reference: str | None = None
) -> tuple[list[str], str]:
    """(the controllers, the reference) of a benchmark of ``setups``, or what
    :func:`benchmark` would refuse, before anything runs.

    Raises:
        ConfigError: a protocol below its minimums, tests with other controllers or the same
            name, an unknown reference, bad draws (``perturb``, ``perturb_only``, ``vary``),
            or fewer than two controllers.
    """
    protocol.check()
    if not setups:
        raise ConfigError("expected at least one experiment file", field="files")
    controllers = list(setups[0].controller_names)
    tests = [setup.name for setup in setups]
    for setup in setups[1:]:
        if list(setup.controller_names) != controllers:
            raise ConfigError(
                f"test {setup.name!r} has controllers {', '.join(setup.controller_names)}, "
                f"the first test {', '.join(controllers)}; choose them with --controllers",
                field="controllers",
            )
    if len(set(tests)) != len(tests):
        raise ConfigError(
            f"two tests have the same name ({', '.join(tests)})", field="files", value=tests
        )
    reference = reference or controllers[0]
    if reference not in controllers:
        raise ConfigError(
            f"no controller {reference!r}; the tests have {', '.join(controllers)}",
            field="reference",
            value=reference,
        )
    if len(controllers) < 2:
        raise ConfigError(
            f"expected at least two controllers to compare, got {', '.join(controllers)}",
            field="controllers",
        )
    for setup in setups:
        portable_setup(setup, "a benchmark")  # a Python reference cannot travel to workers
        _draws(setup, protocol)
    return controllers, reference


def benchmark(
    setups: Sequence[Setup],
    *,
    protocol: Protocol,
    reference: str | None = None,
    executor: Executor | None = None,
    batch_size: int = 64,
    progress: Callable[[int], None] | None = None,
) -> Benchmark:
    """Tune (per ``protocol``) and evaluate every controller of ``setups`` (the tests; each
    has the same controllers) on the same held-out plants; the table against ``reference``
    (default: the first controller).

    Raises:
        ConfigError: what :func:`check_benchmark` refuses.
    """
    controllers, reference = check_benchmark(setups, protocol, reference)
    tests = [setup.name for setup in setups]
    executor = executor or SerialExecutor()
    tuning: list[Tuned] = []
    if protocol.tune:
        tuned_setups = []
        for setup in setups:
            items = [
                tune_controller(setup, name, protocol, executor=executor, progress=progress)
                for name in controllers
            ]
            tuning += items
            tuned_setups.append(
                setup.with_overrides([line for item in items for line in item.settings])
            )
        setups = tuned_setups
    tasks, draws = _evaluation_tasks(setups, protocol, batch_size)
    found: dict[tuple[str, int], dict[str, Any]] = {}
    for _, batch in executor.map_unordered(_evaluate_batch, tasks):
        found.update({(row["test"], row["plant"]): row for row in batch})
        if progress is not None:
            progress(len(batch))
    rows = [found[(test, plant)] for test in tests for plant in range(protocol.plants)]
    columns = {
        (test, name): {
            key: np.array(
                [
                    math.nan if row[f"{name}.{key}"] is None else row[f"{name}.{key}"]
                    for row in rows
                    if row["test"] == test
                ]
            )
            for key in INDICES
        }
        for test in tests
        for name in controllers
    }
    cells = table_cells(
        columns, reference=reference, index=protocol.index, seed=protocol.seeds()[3]
    )
    return Benchmark(tests, controllers, reference, protocol, tuning, rows, cells, draws.to_dict())


def save_benchmark(result: Benchmark, out_dir: str | Path, *, force: bool = False) -> Path:
    """The results directory of ``result`` (:data:`BENCHMARK_FILES`), written atomically
    into a new or empty folder, or over an earlier output of the toolkit (``force``: see
    :func:`pdrbf_pin._io.check_output`). Returns the folder."""
    from ._io import atomic_write_text
    from .plots import save_figure

    out_dir = Path(out_dir)
    with results_directory(out_dir, "benchmark", force=force) as staging:
        record = result.to_dict()
        atomic_write_text(staging / "benchmark.json", json.dumps(record, indent=2) + "\n")
        table = benchmark_markdown(result)
        atomic_write_text(staging / "table.md", table)
        atomic_write_text(staging / "README.md", _readme(result, table))
        atomic_write_text(staging / "samples.csv", _csv(result.rows))
        save_figure(intervals_figure(result), staging / "intervals.png")
    return out_dir


def _csv(rows: list[dict[str, Any]]) -> str:
    names = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=names, lineterminator="\n", restval="")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _interval_text(interval: Interval | None, digits: str = ".4g") -> str:
    if interval is None or math.isnan(interval.estimate):
        return "–"
    return f"{interval.estimate:{digits}} [{interval.low:{digits}}, {interval.high:{digits}}]"


def _number(value: float | None, digits: str = ".4g") -> str:
    return "–" if value is None or math.isnan(value) else f"{value:{digits}}"


def benchmark_markdown(result: Benchmark) -> str:
    """The table, one row per test × controller, with its legend."""
    index = result.protocol.index.upper()
    count = result.protocol.plants
    lines = [
        f"| test | controller | diverged | median {index} [95 % CI] | p95 | ratio to "
        f"{result.reference} [95 % CI] | win rate [95 % CI] | Wilcoxon p | Holm p | effort | "
        "torque excess |",
        "|---|---|---:|---|---:|---|---|---:|---:|---:|---:|",
    ]
    for cell in result.cells:
        rate = cell.win_rate
        win = (
            "–"
            if rate is None or math.isnan(rate.estimate)
            else f"{100 * rate.estimate:.0f} % [{100 * rate.low:.0f}, {100 * rate.high:.0f}]"
        )
        if rate is not None and cell.ties:
            win += f" ({cell.ties} ties)"
        holm_text = _number(cell.p_holm, ".3g") + (" *" if cell.significant else "")
        lines.append(
            f"| {cell.test} | {cell.controller} | {cell.diverged} of {count} | "
            f"{_interval_text(cell.median)} | {_number(cell.p95)} | "
            f"{_interval_text(cell.ratio)} | {win} | {_number(cell.p, '.3g')} | {holm_text} | "
            f"{_number(cell.effort)} | {_number(cell.torque_excess)} |"
        )
    lines += [
        "",
        f"Median and p95 over each controller's plants that did not diverge; ratio: median "
        f"over plants of {index} / {result.reference}'s {index} (< 1: better), on the plants "
        f"where neither diverged; win rate: share of those plants where it is lower (ties "
        f"left out), Wilson interval; Wilcoxon signed-rank p, two-sided, Holm-corrected "
        f"across the table (* : below {ALPHA:g}); effort ∫Στ² dt and torque excess "
        "∫Σmax(0, |τ| - τmax)² dt [N²·m²·s], medians.",
    ]
    for item in result.tuning:
        if item.at_edge:
            lines += [
                "",
                f"At the search box's edge: {', '.join(item.at_edge)} of {item.controller} on "
                f"{item.test} (a wider box may find better).",
            ]
        if not item.converged:
            spread = "inf" if math.isinf(item.spread) else f"{100 * item.spread:.1f} %"
            lines += [
                "",
                f"Not converged: {item.controller} on {item.test} (its {len(item.seeds)} "
                f"seeds' best scores spread {spread} > {100 * CONVERGENCE_SPREAD:g} %).",
            ]
    return "\n".join(lines) + "\n"


def _box_text(protocol: Protocol) -> str:
    """The protocol's search box, in words."""
    if protocol.boxes == "relative":
        return f"- Search box: each entry within ×/÷ {protocol.spread:g} of the file's value:"
    box = ClosedLoopBox()
    return (
        f"- Search box (closed-loop, the same for every controller): per joint a bandwidth "
        f"ω in [{box.omega[0]:g}, {box.omega[1]:g}] rad/s and a damping ratio ζ in "
        f"[{box.zeta[0]:g}, {box.zeta[1]:g}] (K_p = ω²·D_jj(q0), K_d = 2ζω·D_jj(q0); "
        f"Λ = ω / 2ζ), an integral rate ρ in [{box.rho[0]:g}, {box.rho[1]:g}] /s (PID: "
        "K_i = ρ·K_p; the RBFNN: α‖φ(0)‖²/T_c = ρ); entries without a closed-loop meaning "
        f"(marked relative) within ×/÷ {protocol.spread:g} of the file's value:"
    )


def _protocol_text(result: Benchmark) -> list[str]:
    protocol = result.protocol
    drawn = (
        f"every inertial parameter, link length and damping within ±{100 * protocol.perturb:g} %"
        if not protocol.perturb_only
        else f"the parameters matching {', '.join(protocol.perturb_only)} within "
        f"±{100 * protocol.perturb:g} %"
    )
    lines = [
        f"- Evaluation: every controller on the same {protocol.plants} held-out plants per "
        f"test ({drawn}), paired by plant; seed {protocol.seed}, child 1.",
    ]
    if not protocol.tune:
        lines.append("- Tuning: none (the files' gains as they are).")
    else:
        lines += [
            f"- Tuning: differential evolution, {protocol.generations} generations for every "
            "controller (budget (1 + G) · 6 · d runs for d tuned entries: the same runs per "
            f"tuned parameter), {protocol.tuning_seeds} seeds per controller, the best kept; "
            f"'not converged' when their best scores spread more than "
            f"{100 * CONVERGENCE_SPREAD:g} %.",
            f"- Objective: {protocol.objective}, the mean over {protocol.tuning_plants} tuning "
            "plants drawn from seed child 0 (disjoint from the evaluation plants), with the "
            "experiment's own limits, noise and delay; a diverged candidate scores worst.",
            _box_text(protocol),
        ]
        for item in result.tuning:
            boxes = "; ".join(
                f"{name} "
                + ", ".join(f"[{low:.4g}, {high:.4g}]" for low, high in ranges)
                + (f" {CLOSED_LOOP_UNITS[name]}" if CLOSED_LOOP_UNITS.get(name) else "")
                + (" (relative)" if name in item.relative else "")
                for name, ranges in item.box.items()
            )
            lines.append(
                f"  - {item.test}/{item.controller}: {boxes} ({item.budget} runs per seed)"
            )
    lines.append(
        f"- Statistics: {100 * CONFIDENCE:g} % percentile bootstrap ({RESAMPLES} resamples, "
        "seed child 3), Wilson interval of the win rate, Wilcoxon signed-rank test, Holm's "
        "correction across the table; diverged runs left out (counted in the table)."
    )
    return lines


def _readme(result: Benchmark, table: str) -> str:
    return "\n".join(
        [
            f"# Benchmark: {', '.join(result.controllers)} on {', '.join(result.tests)}",
            "",
            f"Reference: {result.reference}. Written by pdrbf {toolkit_version()}.",
            "",
            "## Protocol",
            "",
            *_protocol_text(result),
            "",
            "## Results",
            "",
            table.rstrip("\n"),
            "",
            "## Files",
            "",
            "- `benchmark.json`: the protocol, the tuning (boxes, budgets, seeds, scores, "
            "gains) and every number of the table.",
            "- `table.md`: the table.",
            "- `samples.csv`: each plant's drawn parameters and every controller's indices "
            "(empty where it diverged).",
            "- `intervals.png`: each controller's median and its 95 % interval, per test.",
            "",
        ]
    )


def intervals_figure(result: Benchmark) -> Any:
    """Each controller's median index with its 95 % bootstrap interval, one panel per test
    (log scale)."""
    from matplotlib.figure import Figure

    from .names import label
    from .plots import COLOURS, set_titles

    figure = Figure(
        figsize=(8.0, 1.2 + 0.5 * len(result.controllers) * len(result.tests)),
        layout="constrained",
    )
    axes = figure.subplots(len(result.tests), 1, squeeze=False)[:, 0]
    for axis, test in zip(axes, result.tests, strict=True):
        for row, name in enumerate(result.controllers):
            median = result.cell(test, name).median
            if math.isnan(median.estimate):
                continue
            axis.errorbar(
                [median.estimate],
                [row],
                xerr=[[median.estimate - median.low], [median.high - median.estimate]],
                fmt="o",
                color=COLOURS[row % len(COLOURS)],
                capsize=4,
            )
        axis.set_yticks(
            range(len(result.controllers)), [label(name) for name in result.controllers]
        )
        axis.set_ylim(-0.5, len(result.controllers) - 0.5)
        axis.invert_yaxis()
        axis.set_xscale("log")
        axis.set_title(test, fontsize=9)
        axis.grid(alpha=0.3, axis="x")
    axes[-1].set_xlabel(f"median {result.protocol.index.upper()} (95 % bootstrap interval)")
    set_titles(
        figure,
        f"{result.protocol.plants} held-out plants, ±{100 * result.protocol.perturb:g} %",
    )
    return figure
