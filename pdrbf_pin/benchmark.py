"""Benchmark: is controller A better than B on this arm and task, and how sure are we?

Two parts. The statistics (:func:`median_interval`, :func:`paired_ratio`, :func:`win_rate`,
:func:`wilcoxon_p`, :func:`holm`) are functions of per-plant indices paired by plant, built
on scipy.stats. The orchestration (:func:`benchmark`) tunes every controller under one
:class:`Protocol`, then runs every tuned controller on the same held-out plants (as a Monte
Carlo sweep draws them) and writes a results directory; :func:`run_benchmark` writes it as it
runs (every finished tuning search and evaluation batch, :class:`Checkpoints`), so that an
interrupted benchmark can be resumed with the same results as an uninterrupted one.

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
from collections.abc import Callable, Collection, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from ._io import (
    OutputError,
    OutputExistsError,
    atomic_write_text,
    check_output,
    check_unchanged,
    growing_directory,
    read_marker,
    results_directory,
    toolkit_version,
    writing,
)
from .errors import ConfigError, listing
from .events import EventRange
from .executors import Executor, ExecutorError, SerialExecutor
from .experiments import PlantDraws, Setup, plant_draws
from .experiments.portable import portable_setup
from .run_warnings import TUNING_GENERATIONS
from .sweeps import MonteCarloTask, _differing_keys, _digest, _digits, setup_digests
from .tuning import (
    BOXES,
    CLOSED_LOOP_UNITS,
    INDICES,
    TUNABLE,
    ClosedLoopBox,
    TuneResult,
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
#: The folder of a results directory that holds the benchmark's finished work as it runs
#: (:class:`Checkpoints`), and the record in it of what that work is made of.
CHECKPOINTS = "checkpoints"
CHECKPOINT_RECORD = "protocol.json"
#: What a benchmark results directory holds (:func:`save_benchmark` writes all but
#: :data:`CHECKPOINTS`, :func:`run_benchmark` all).
BENCHMARK_FILES = (
    "benchmark.json",
    "table.md",
    "README.md",
    "samples.csv",
    "intervals.png",
    CHECKPOINTS,
)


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
    checkpoints: Checkpoints | None = None,
) -> Tuned:
    """Tune ``controller`` of ``setup`` under ``protocol``: ``tuning_seeds`` searches of
    ``generations`` generations over the same tuning plants; the best search's gains. A
    search that ``checkpoints`` holds is not run again; one that finishes is added to it."""
    params = tuned_params(setup, controller, protocol.params)
    space = search_space(setup, controller, params, boxes=protocol.boxes, spread=protocol.spread)
    dims = space.dims
    budget = budget_for(protocol.generations, dims)
    population, generations = plan(budget, dims)
    plants_seed, _, searches, _ = protocol.seeds()
    seeds = tuple(_int_seed(s) for s in searches.spawn(protocol.tuning_seeds))
    results = []
    for number, seed in enumerate(seeds):
        found = None if checkpoints is None else checkpoints.search(setup.name, controller, number)
        if found is not None:
            if progress is not None:
                progress(found.evaluations)
            results.append(found)
            continue
        result = tune(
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
        if checkpoints is not None:
            checkpoints.save_search(setup.name, controller, number, seed, result)
        results.append(result)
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
    setups: Sequence[Setup],
    protocol: Protocol,
    batch_size: int,
    done: Collection[tuple[str, int]] = (),
) -> tuple[list[MonteCarloTask], PlantDraws]:
    """The batches of the evaluation plants of every test but those of ``done`` ((test,
    plant) pairs already evaluated), and the draws of the last test. Each plant draws from
    its own seed: its row depends neither on the batching nor on what is left out."""
    _, evaluation, _, _ = protocol.seeds()
    seeds = evaluation.spawn(protocol.plants)
    tasks, draws = [], None
    for setup in setups:
        draws = _draws(setup, protocol)
        original = setup.plant.parameters()
        drawn = [draws.draw(original, s) for s in seeds]
        portable = portable_setup(setup, "a benchmark")
        todo = [i for i in range(protocol.plants) if (setup.name, i) not in done]
        for start in range(0, len(todo), batch_size):
            ids = tuple(todo[start : start + batch_size])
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
    #: Where the comparison's settings came from (the command sets it): ``study`` (the
    #: study file's path and SHA-256, or None), ``settings`` (each setting's
    #: ``"study"``, ``"command line"`` or ``"default"``) and ``tests`` (one per test, in
    #: the order of :attr:`tests`: its ``file`` and its own ``set``, a study's per-test
    #: overrides).
    origin: dict[str, Any] | None = None

    def cell(self, test: str, controller: str) -> Cell:
        return next(c for c in self.cells if c.test == test and c.controller == controller)

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": "benchmark",
            "version": toolkit_version(),
            "tests": self.tests,
            "controllers": self.controllers,
            "reference": self.reference,
            **({} if self.origin is None else {"origin": self.origin}),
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
        # The results and checkpoints are keyed by the experiment's name.
        repeated = next(name for name in tests if tests.count(name) > 1)
        raise ConfigError(
            f"two tests are named {repeated!r} ({', '.join(tests)}): the tests are told apart "
            "by their experiment's name; give each its own (a study file's test may set it: "
            '{ file = ..., set = ["name=..."] })',
            field="files",
            value=tests,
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
    checkpoints: Checkpoints | None = None,
) -> Benchmark:
    """Tune (per ``protocol``) and evaluate every controller of ``setups`` (the tests; each
    has the same controllers) on the same held-out plants; the table against ``reference``
    (default: the first controller). The tuning searches and evaluation batches that
    ``checkpoints`` holds are reused, and each one that finishes is added to it.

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
                tune_controller(
                    setup,
                    name,
                    protocol,
                    executor=executor,
                    progress=progress,
                    checkpoints=checkpoints,
                )
                for name in controllers
            ]
            tuning += items
            tuned_setups.append(
                setup.with_overrides([line for item in items for line in item.settings])
            )
        setups = tuned_setups
    found = {} if checkpoints is None else checkpoints.rows(tests, protocol.plants)
    if progress is not None and found:
        progress(len(found))
    tasks, draws = _evaluation_tasks(setups, protocol, batch_size, set(found))
    for _, batch in executor.map_unordered(_evaluate_batch, tasks):
        if checkpoints is not None:
            checkpoints.save_rows(batch)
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
    """The results directory of ``result`` (:data:`BENCHMARK_FILES` but the checkpoints),
    written atomically into a new or empty folder, or over an earlier output of the toolkit
    (``force``: see :func:`pdrbf_pin._io.check_output`). Returns the folder."""
    out_dir = Path(out_dir)
    with results_directory(out_dir, "benchmark", force=force) as staging:
        _write_benchmark(result, staging)
    return out_dir


def _write_benchmark(result: Benchmark, directory: Path, checkpoints: bool = False) -> None:
    """The files of ``result`` into ``directory``, each written atomically (``checkpoints``:
    the directory keeps them too, as the README says)."""
    from .plots import save_figure

    record = result.to_dict()
    atomic_write_text(directory / "benchmark.json", json.dumps(record, indent=2) + "\n")
    table = benchmark_markdown(result)
    atomic_write_text(directory / "table.md", table)
    atomic_write_text(directory / "README.md", _readme(result, table, checkpoints))
    atomic_write_text(directory / "samples.csv", _csv(result.rows))
    save_figure(intervals_figure(result), directory / "intervals.png")


# ---------------------------------------------------------------------------- checkpoints


def benchmark_record(setups: Sequence[Setup], protocol: Protocol) -> dict[str, Any]:
    """What a benchmark's tuning searches and evaluations are made of (``checkpoints/
    protocol.json``): the protocol, each test's resolved experiment and plant by content
    hash (:func:`~pdrbf_pin.sweeps.setup_digests`: ``--set`` and ``--controllers``
    included), the controllers; ``sha256``: the digest of these, which every checkpoint
    carries. The reference is left out: it changes the table, not what is tuned or run."""
    content = {
        "protocol": protocol.to_dict(),
        "tests": [{"name": setup.name, **setup_digests(setup)} for setup in setups],
        "controllers": list(setups[0].controller_names) if setups else [],
    }
    return {
        "command": "benchmark",
        "version": toolkit_version(),
        **content,
        "sha256": _digest(content),
        "resolved_experiments": {setup.name: setup.experiment.to_dict() for setup in setups},
    }


def _file_part(name: str) -> str:
    """``name`` as part of a file name (any character but letters, digits and ``_.-~``
    %-escaped, so that two names never share a file)."""
    return quote(name, safe="")


class Checkpoints:
    """A benchmark's finished work, kept as it completes in ``DIRECTORY/checkpoints``: one
    JSON file per tuning search (test × controller × tuning seed: ``tuning/TEST.CONTROLLER.
    K.json``, its :class:`~pdrbf_pin.tuning.TuneResult`) and per evaluation batch
    (``evaluation/TEST.FIRST-LAST.json``, its rows), each written atomically (beside, then
    renamed) and carrying the digest of ``record`` (:func:`benchmark_record`). Only entries
    of that digest are reused; floats travel through JSON exactly (``repr``), so a resumed
    benchmark computes what an uninterrupted one does."""

    def __init__(self, directory: str | Path, record: dict[str, Any]):
        self.root = Path(directory) / CHECKPOINTS
        self.record = record
        self.digest = str(record["sha256"])

    def start(self) -> None:
        """Record what the entries are made of (:data:`CHECKPOINT_RECORD`)."""
        text = json.dumps(self.record, indent=2) + "\n"
        atomic_write_text(self.root / CHECKPOINT_RECORD, text)

    def _read(self, path: Path) -> dict[str, Any] | None:
        """The entry at ``path`` when it is one of this benchmark's (else None: it is run
        again; an unreadable entry is not an error, and is never deleted)."""
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("protocol_sha256") != self.digest:
            return None
        return data

    def _write(self, path: Path, entry: dict[str, Any]) -> None:
        atomic_write_text(path, json.dumps({"protocol_sha256": self.digest, **entry}) + "\n")

    def _search_path(self, test: str, controller: str, number: int) -> Path:
        name = f"{_file_part(test)}.{_file_part(controller)}.{number}.json"
        return self.root / "tuning" / name

    def search(self, test: str, controller: str, number: int) -> TuneResult | None:
        """The finished search ``number`` (from 0) of ``controller`` on ``test``, if kept."""
        data = self._read(self._search_path(test, controller, number))
        if data is None or (data.get("test"), data.get("controller"), data.get("search")) != (
            test,
            controller,
            number,
        ):
            return None
        try:
            return TuneResult(**data["result"])
        except (KeyError, TypeError):
            return None

    def save_search(
        self, test: str, controller: str, number: int, seed: int, result: TuneResult
    ) -> None:
        entry = {
            "test": test,
            "controller": controller,
            "search": number,
            "seed": seed,
            "result": asdict(result),
        }
        self._write(self._search_path(test, controller, number), entry)

    def rows(self, tests: Sequence[str], plants: int) -> dict[tuple[str, int], dict[str, Any]]:
        """The evaluated rows kept, by (test, plant), of ``tests`` and plants below
        ``plants``."""
        folder = self.root / "evaluation"
        found: dict[tuple[str, int], dict[str, Any]] = {}
        with writing(folder):  # a folder that cannot be listed
            paths = sorted(folder.glob("*.json")) if folder.is_dir() else []
        for path in paths:
            data = self._read(path)
            batch = None if data is None else data.get("rows")
            for row in batch if isinstance(batch, list) else []:
                if not isinstance(row, dict):
                    continue
                test, plant = row.get("test"), row.get("plant")
                known = isinstance(test, str) and test in tests
                if known and isinstance(plant, int) and 0 <= plant < plants:
                    found[(str(test), plant)] = row
        return found

    def save_rows(self, rows: Sequence[dict[str, Any]]) -> None:
        """One finished evaluation batch (rows of one test)."""
        plants = [int(row["plant"]) for row in rows]
        name = f"{_file_part(str(rows[0]['test']))}.{min(plants)}-{max(plants)}.json"
        self._write(self.root / "evaluation" / name, {"rows": list(rows)})


def _resumable(out_dir: Path) -> bool:
    """Whether ``out_dir`` holds checkpoints that the toolkit's benchmark wrote."""
    marker = read_marker(out_dir)
    return (
        marker is not None
        and marker.get("command") == "benchmark"
        and CHECKPOINTS in marker["files"]
        and (out_dir / CHECKPOINTS / CHECKPOINT_RECORD).is_file()
    )


def check_benchmark_target(
    out_dir: str | Path, record: dict[str, Any], *, resume: bool = False, force: bool = False
) -> str:
    """Where :func:`run_benchmark` writes, before anything runs: ``"in place"`` (a new or
    empty folder, or a benchmark resumed) or ``"aside"`` (a replacement, built beside and
    put in place when complete).

    Raises:
        OutputConflictError: files changed since the toolkit wrote them, or a user's entry
            the results would replace (with ``resume`` and ``force`` too).
        OutputExistsError: checkpoints without ``resume`` or ``force``; data the toolkit
            did not write without ``force``.
        OutputError: ``resume`` where the checkpoints are of another protocol
            (:func:`benchmark_record`), naming what differs.
    """
    out_dir = Path(out_dir)
    # Neither a resume nor a new benchmark replaces a file changed since a complete
    # benchmark recorded its digests; said first, since neither flag would help.
    check_unchanged(out_dir)
    kept = _resumable(out_dir)
    if resume and kept:
        _check_resume(out_dir, record)
        return "in place"
    if kept and not force:
        # Hours of tuning are not thrown away by a command repeated without --resume.
        raise OutputExistsError(
            f"already holds a benchmark's {CHECKPOINTS}; pass --resume to reuse them (or "
            "--force to start over), or choose another --out",
            source=out_dir,
        )
    if check_output(out_dir, force=force).state in ("absent", "empty"):
        return "in place"
    return "aside"


def _check_resume(out_dir: Path, record: dict[str, Any]) -> None:
    """Refuse to resume checkpoints of another protocol than ``record``'s, naming what
    differs."""
    path = out_dir / CHECKPOINTS / CHECKPOINT_RECORD
    try:
        previous = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise OutputError(
            f"cannot resume: unreadable {CHECKPOINTS}/{CHECKPOINT_RECORD} ({exc})", source=out_dir
        ) from exc
    if not isinstance(previous, dict):
        raise OutputError(
            f"cannot resume: unreadable {CHECKPOINTS}/{CHECKPOINT_RECORD}", source=out_dir
        )
    if previous.get("sha256") == record["sha256"]:
        return
    differences = []
    before, now = previous.get("protocol") or {}, record["protocol"]
    for key in now:
        if before.get(key) != now[key]:
            old, new = json.dumps(before.get(key)), json.dumps(now[key])
            differences.append(f"{key} {old} there, {new} now")
    old_tests, new_tests = previous.get("tests") or [], record["tests"]
    old_names = [str(test.get("name")) for test in old_tests if isinstance(test, dict)]
    new_names = [test["name"] for test in new_tests]
    if old_names != new_names:
        differences.append(f"tests {', '.join(old_names)} there, {', '.join(new_names)} now")
    else:
        resolved = previous.get("resolved_experiments") or {}
        for was, test in zip(old_tests, new_tests, strict=True):
            name = test["name"]
            if was.get("experiment_sha256") != test["experiment_sha256"]:
                now_resolved = record["resolved_experiments"][name]
                keys = _differing_keys(resolved.get(name, {}), now_resolved)
                where = f" at {listing(keys)}" if keys else ""
                differences.append(f"test {name}'s experiment differs{where}")
            if was.get("plant_sha256") != test["plant_sha256"]:
                differences.append(f"test {name}'s plant parameters differ (its URDF changed)")
            if was.get("kernels") != test["kernels"]:
                differences.append(
                    f"test {name}'s dynamics {was.get('kernels')} there, {test['kernels']} now "
                    "(PDRBF_KERNELS)"
                )
    old_controllers = [str(name) for name in previous.get("controllers") or []]
    if old_controllers != record["controllers"]:
        differences.append(
            f"controllers {', '.join(old_controllers)} there, {', '.join(record['controllers'])} "
            "now"
        )
    raise OutputError(
        "cannot resume: its checkpoints are of another protocol ("
        + ("; ".join(differences) or "its record differs")
        + "); choose another --out, or pass --force without --resume to start over",
        source=out_dir,
    )


def run_benchmark(
    setups: Sequence[Setup],
    *,
    protocol: Protocol,
    out_dir: str | Path,
    reference: str | None = None,
    executor: Executor | None = None,
    batch_size: int = 64,
    progress: Callable[[int], None] | None = None,
    resume: bool = False,
    force: bool = False,
    origin: dict[str, Any] | None = None,
) -> Benchmark:
    """:func:`benchmark` into the results directory ``out_dir``, kept as it runs: each
    finished tuning search and evaluation batch goes into its ``checkpoints`` folder
    (:class:`Checkpoints`) as it completes, then the results (:func:`save_benchmark`'s
    files) when all is done. An interrupted benchmark keeps them: ``resume`` reuses those of
    the same protocol and runs the rest, and its results are those of an uninterrupted run,
    bit for bit. ``origin``: :attr:`Benchmark.origin`.

    A new benchmark goes into a new or empty folder; one that replaces an earlier output
    (``force``, or the toolkit's results without checkpoints) is built aside and put in
    place when complete, as :func:`save_benchmark` does (interrupted, it leaves nothing to
    resume).

    Raises:
        ConfigError: what :func:`check_benchmark` refuses.
        OutputError: what :func:`check_benchmark_target` refuses.
        ExecutorError: the executor failed (the finished work is kept, to resume).
    """
    check_benchmark(setups, protocol, reference)
    record = benchmark_record(setups, protocol)
    final_dir = Path(out_dir)
    where = check_benchmark_target(final_dir, record, resume=resume, force=force)
    with growing_directory(
        final_dir, "benchmark", BENCHMARK_FILES, in_place=where == "in place", force=force
    ) as directory:
        checkpoints = Checkpoints(directory, record)
        checkpoints.start()
        try:
            result = benchmark(
                setups,
                protocol=protocol,
                reference=reference,
                executor=executor,
                batch_size=batch_size,
                progress=progress,
                checkpoints=checkpoints,
            )
        except ExecutorError as exc:
            if directory != final_dir:  # a replacement built aside: nothing to resume
                raise
            raise ExecutorError(
                f"{exc.message}; the finished tuning searches and evaluations are kept in "
                f"{CHECKPOINTS}: resume the benchmark to complete it",
                source=final_dir,
                field=exc.field,
            ) from exc
        result.origin = origin
        _write_benchmark(result, directory, checkpoints=True)
    return result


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


#: Where :attr:`Benchmark.origin` says a setting came from, and how the README says it.
FROM_STUDY, FROM_OPTION, FROM_DEFAULT = "study", "command line", "default"
ORIGINS = {FROM_STUDY: "the study file", FROM_OPTION: "the command line", FROM_DEFAULT: "defaults"}


def _origin_text(result: Benchmark) -> list[str]:
    """Where the settings came from, in words (none when the command did not say)."""
    if result.origin is None:
        return []
    study = result.origin.get("study")
    lines = []
    if study:
        lines.append(f"- Study file: `{study['file']}` (SHA-256 {study['sha256']}).")
    settings: dict[str, str] = result.origin.get("settings", {})
    for where, words in ORIGINS.items():
        # A setting given in both (``set``, ``vary``) is listed under both.
        names = [name for name, origin in settings.items() if where in origin.split(", ")]
        if names:
            lines.append(f"- From {words}: {', '.join(names)}.")
    tests: list[dict[str, Any]] = result.origin.get("tests", [])
    for name, test in zip(result.tests, tests, strict=False):
        if test.get("set"):
            assignments = ", ".join(f"`{item}`" for item in test["set"])
            lines.append(f"- Test {name} (`{test['file']}`), its own set: {assignments}.")
    return lines


def _readme(result: Benchmark, table: str, checkpoints: bool = False) -> str:
    origin = _origin_text(result)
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
            *(["## Where the settings came from", "", *origin, ""] if origin else []),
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
            *(
                [
                    f"- `{CHECKPOINTS}/`: each finished tuning search and evaluation batch as "
                    f"it completed, with the digest of what it is made of "
                    f"(`{CHECKPOINT_RECORD}`); `--resume` reuses them."
                ]
                if checkpoints
                else []
            ),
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
