"""Gain tuning by differential evolution (scipy), evaluations spread over an executor.

The search runs in log space around the experiment's own values: each tuned entry is
base · exp(x) with x ∈ [-ln f, ln f] (f = ``spread``, default 5), so gains stay positive and
every decade is searched alike.

A run that diverged is not a result: its candidate scores :data:`DIVERGED_PENALTY`, a finite
number (differential evolution needs one) larger than any other score (finite scores are
capped at :data:`MAX_SCORE`), so it is never the best unless every candidate diverged — then
:class:`TuneResult` says so (``all_diverged``; best and initial scores ``inf``, JSON
``null``) and keeps the initial gains. Diverged candidates are counted (``diverged``).

Budget: at most ``budget`` runs (candidate evaluations; a robust evaluation of N plants
counts as one). The population has S = clamp(POPSIZE · dims, 5, budget // 2) members
(differential evolution's smallest is 5), the first being the file's own gains (its score is
the initial score: no extra run), and it evolves for budget // S - 1 generations; the search
may stop earlier when it converges. A budget under 10 evaluates one population of ``budget``
members (a random search); under 5 is an error.

The objective is one aggregate index (``itae``) or a weighted sum (``itae:1,ise:10``) of the
chosen controller's run — or, for robust gains (``robust = N``), its mean over N plants drawn
by the Monte Carlo sampler (fixed seeds, so every candidate meets the same plants), run
together by the batched engine.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controllers.registry import tunable_parameters
from .errors import ConfigError
from .events import EventRange
from .experiments import Experiment, PlantDraws, Setup, as_setup, plant_draws, run_controller
from .experiments.portable import PortableExperiment, portable_setup
from .metrics import Metrics

TUNABLE = ("kp", "kd", "alpha")
#: Indices an objective may weigh: tracking (ITAE, ISE, IAE, RMSE), and torque: ``effort``
#: ∫Στ² dt [N²·m²·s] and ``torque_excess`` ∫Σmax(0, |τ| - τmax)² dt (what the actuators cannot
#: give), so that tuning cannot "win" by raising gains past the actuators, e.g.
#: ``--objective itae,torque_excess:1e-3`` or ``itae,effort:1e-6``.
INDICES = ("itae", "ise", "iae", "rmse", "effort", "torque_excess")
#: Score of a candidate whose run diverged (or whose objective is not finite): larger than
#: any score a run that did not diverge can get (those are capped at :data:`MAX_SCORE`).
DIVERGED_PENALTY = 1e30
#: Cap of the scores of runs that did not diverge (far beyond any physical ITAE).
MAX_SCORE = 1e29
#: Population size per dimension (scipy's ``popsize``), within the budget.
POPSIZE = 6
#: Differential evolution's smallest population.
MIN_POPULATION = 5


def plan(budget: int, dims: int) -> tuple[int, int]:
    """(population size, generations) for at most ``budget`` evaluations of ``dims``
    parameters: population · (1 + generations) ≤ budget (see the module docstring)."""
    if budget < MIN_POPULATION:
        raise ConfigError(
            f"expected a budget >= {MIN_POPULATION} (the smallest population), got {budget}",
            field="budget",
            value=budget,
        )
    if budget < 2 * MIN_POPULATION:
        return budget, 0
    population = min(max(POPSIZE * dims, MIN_POPULATION), budget // 2)
    return population, budget // population - 1


def budget_for(generations: int, dims: int) -> int:
    """The smallest budget that :func:`plan` turns into ``generations`` generations of the
    full population (POPSIZE · ``dims`` members, at least 5) for ``dims`` parameters."""
    return max(POPSIZE * dims, MIN_POPULATION) * (generations + 1)


def _weighted(metrics: Metrics, weights: dict[str, float]) -> float:
    """The objective of one run: the weighted indices, or the penalty when it diverged."""
    if metrics.diverged:
        return DIVERGED_PENALTY
    value = 0.0
    for key, weight in weights.items():
        index = getattr(metrics.aggregate, key)
        if index is None:
            raise ConfigError(f"the runs do not compute {key}", field="objective", value=key)
        value += weight * float(index)
    return min(value, MAX_SCORE) if math.isfinite(value) else DIVERGED_PENALTY


def parse_objective(text: str) -> dict[str, float]:
    """``"itae"`` → {itae: 1}; ``"itae:1,ise:10"`` → weights."""
    weights: dict[str, float] = {}
    for part in text.split(","):
        name, _, weight = part.strip().partition(":")
        if name not in INDICES:
            raise ConfigError(
                f"unknown index {name!r}; expected {', '.join(INDICES)}",
                field="objective",
                value=text,
            )
        try:
            weights[name] = float(weight) if weight else 1.0
        except ValueError as exc:
            raise ConfigError(
                f"weight of {name}: expected a number, got {weight!r}",
                field="objective",
                value=text,
            ) from exc
    return weights


@dataclass
class TuneResult:
    """Best parameters, their score and the search's history.

    Scores of diverged runs are ``inf`` here (``null`` in :meth:`to_dict`); ``diverged``
    counts the candidates that diverged, out of ``evaluations``.
    """

    controller: str
    objective: dict[str, float]
    initial: dict[str, list[float]]
    best: dict[str, list[float]]
    best_score: float
    initial_score: float
    history: list[float] = field(default_factory=list)
    evaluations: int = 0
    diverged: int = 0
    population: int = 0
    generations: int = 0

    @property
    def all_diverged(self) -> bool:
        """Every candidate diverged: the best gains are the initial ones, not a result."""
        return math.isinf(self.best_score)

    def overrides(self) -> list[str]:
        return [
            f"controllers.{self.controller}.{name}={_toml(values)}"
            for name, values in self.best.items()
        ]

    def to_dict(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "objective": self.objective,
            "initial": self.initial,
            "initial_score": _finite(self.initial_score),
            "best": self.best,
            "best_score": _finite(self.best_score),
            "all_diverged": self.all_diverged,
            "history": [_finite(value) for value in self.history],
            "evaluations": self.evaluations,
            "diverged": self.diverged,
            "population": self.population,
            "generations": self.generations,
        }


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _shown(score: float) -> float:
    """A score as reported: ``inf`` for the penalty of a diverged run."""
    return math.inf if score >= DIVERGED_PENALTY else score


def _toml(values: list[float]) -> str:
    return repr(values[0]) if len(values) == 1 else "[" + ", ".join(repr(v) for v in values) + "]"


def search_centre(setup: Setup, controller: str, params: Sequence[str]) -> dict[str, list[float]]:
    """The values of ``params`` of ``controller`` that the search is centred on (each entry
    is searched within ×/÷ ``spread`` of its value), by parameter.

    Raises:
        ConfigError: a parameter the controller does not have or cannot tune.
    """
    built = setup.controller(controller)
    # A type may declare more (PID's ki, a custom class's constructor keywords).
    own = tunable_parameters(setup.config.controllers[controller], built)
    values: dict[str, list[float]] = {}
    for name in params:
        if name not in TUNABLE and name not in own:
            known = ", ".join(dict.fromkeys((*TUNABLE, *own)))
            raise ConfigError(
                f"unknown parameter {name!r}; tunable: {known}",
                field="params",
                value=name,
            )
        current: Any = own[name] if name in own else getattr(built, name, None)
        if current is None:
            raise ConfigError(
                f"controller {controller!r} ({built.kind}) has no {name}",
                field="params",
                value=name,
            )
        values[name] = [float(v) for v in np.atleast_1d(current)]
    return values


def _score(
    x: np.ndarray,
    *,
    experiment: PortableExperiment,
    controller: str,
    base: dict[str, list[float]],
    weights: dict[str, float],
    plants: tuple[dict[str, float], ...] = (),
    varied: tuple[dict[str, float], ...] = (),
    draws: PlantDraws | None = None,
) -> float:
    overrides, offset = [], 0
    for name, values in base.items():
        scaled = [v * math.exp(x[offset + i]) for i, v in enumerate(values)]
        offset += len(values)
        overrides.append(f"controllers.{controller}.{name}={_toml(scaled)}")
    # Built once per process (candidates reuse its loaded models).
    candidate = experiment.setup().with_overrides(overrides)
    if plants:
        return _robust_score(candidate, controller, weights, plants, varied, draws)
    return _weighted(run_controller(candidate, controller).metrics, weights)


def _robust_score(
    experiment: Setup | Experiment,
    controller: str,
    weights: dict[str, float],
    plants: tuple[dict[str, float], ...],
    varied: tuple[dict[str, float], ...] = (),
    draws: PlantDraws | None = None,
) -> float:
    """Mean objective over ``plants`` (perturbed parameter values; with ``draws``, each
    plant's drawn event values ``varied``), run as one batch; the penalty when any of them
    diverged."""
    from .experiments import batch_metrics, drawn_plants, run_on_plants

    setup = as_setup(experiment)
    draws = draws or PlantDraws(0.0)
    arms, events = drawn_plants(setup, draws, plants, varied or tuple({} for _ in plants))
    batch = run_on_plants(setup, controller, arms, events=events)
    scores = [
        _weighted(metrics, weights) for metrics in batch_metrics(batch, setup.config.aggregation)
    ]
    if max(scores) >= DIVERGED_PENALTY:
        return DIVERGED_PENALTY
    return min(float(np.mean(scores)), MAX_SCORE)


def tune(
    experiment: Setup | Experiment,
    *,
    controller: str,
    params: Sequence[str],
    objective: str = "itae",
    budget: int = 200,
    seed: int = 0,
    spread: float = 5.0,
    robust: int = 0,
    perturb: float = 0.2,
    executor: Any = None,
    progress: Callable[[int], None] | None = None,
    perturb_only: Sequence[str] | None = None,
    vary: Sequence[EventRange] = (),
    plants_seed: int | None = None,
) -> TuneResult:
    """Minimise ``objective`` over ``params`` of ``controller`` with at most ``budget`` runs.

    With ``robust = N > 0`` each evaluation is the mean over N plants perturbed by ±``perturb``
    (drawn once, from ``plants_seed``, default ``seed``: several searches, each with its own
    ``seed``, may then meet the same plants; only the parameters of ``perturb_only``, and the event
    parameters of ``vary`` drawn too, as a Monte Carlo sweep draws them:
    :func:`~pdrbf_pin.experiments.plant_draws`). See the module docstring for the budget and
    for diverged candidates.
    """
    from scipy.optimize import differential_evolution

    setup = as_setup(experiment)
    if controller not in setup.config.controllers:
        names = ", ".join(setup.controller_names)
        raise ConfigError(
            f"no controller {controller!r}; the file has {names}",
            field="controller",
            value=controller,
        )
    if not (math.isfinite(spread) and spread > 1.0):
        raise ConfigError(f"expected a spread > 1, got {spread:g}", field="spread", value=spread)
    weights = parse_objective(objective)
    if robust < 0:
        raise ConfigError(
            f"expected a number of plants >= 0, got {robust}", field="robust", value=robust
        )
    plants: tuple[dict[str, float], ...] = ()
    varied: tuple[dict[str, float], ...] = ()
    draws = None
    if robust:
        draws = plant_draws(setup, perturb, perturb_only=perturb_only, vary=vary, field="perturb")
        original = setup.plant.parameters()
        seeds = np.random.SeedSequence(seed if plants_seed is None else plants_seed).spawn(robust)
        drawn = [draws.draw(original, s) for s in seeds]
        plants = tuple(values for values, _ in drawn)
        varied = tuple(events for _, events in drawn)
    portable_setup(setup, "tuning")  # refuses a Python reference, which cannot travel
    only = PortableExperiment.of(setup.experiment.with_controllers([controller]))
    base = search_centre(setup, controller, params)
    dims = sum(len(values) for values in base.values())
    score = functools.partial(
        _score,
        experiment=only,
        controller=controller,
        base=base,
        weights=weights,
        plants=plants,
        varied=varied,
        draws=draws,
    )
    population, generations = plan(budget, dims)
    bound = math.log(spread)
    init = _latin_hypercube(population, dims, bound, seed)
    init[0] = 0.0  # the file's own gains: their score is the initial score
    history: list[float] = []
    evaluations = diverged = 0
    initial_score: float | None = None

    def counted_map(function: Callable[[Any], float], members_in: Any) -> list[float]:
        nonlocal evaluations, diverged, initial_score
        members = list(members_in)
        results = list(
            executor.map(function, members) if executor is not None else map(function, members)
        )
        if initial_score is None and members and not np.any(members[0]):
            initial_score = float(results[0])
        evaluations += len(members)
        diverged += sum(value >= DIVERGED_PENALTY for value in results)
        if progress is not None:
            progress(len(members))
        return results

    def record(intermediate_result: Any) -> None:
        history.append(_shown(float(intermediate_result.fun)))

    solution = differential_evolution(
        score,
        [(-bound, bound)] * dims,
        init=init,
        maxiter=generations,
        seed=seed,
        polish=False,
        updating="deferred",
        workers=counted_map,
        callback=record,
        tol=1e-6,
    )
    best_score = _shown(float(solution.fun))
    x = np.zeros(dims) if math.isinf(best_score) else solution.x
    best, offset = {}, 0
    for name, values in base.items():
        best[name] = [v * math.exp(x[offset + i]) for i, v in enumerate(values)]
        offset += len(values)
    if initial_score is None:  # not met in the population (cannot happen with init[0] = 0)
        initial_score = score(np.zeros(dims))
        evaluations += 1
    return TuneResult(
        controller=controller,
        objective=weights,
        initial=base,
        best=best,
        best_score=best_score,
        initial_score=_shown(initial_score),
        history=history,
        evaluations=evaluations,
        diverged=diverged,
        population=population,
        generations=generations,
    )


def _latin_hypercube(count: int, dims: int, bound: float, seed: int) -> np.ndarray:
    """``count`` points in [-bound, bound]^dims, one per stratum along each axis."""
    rng = np.random.default_rng(seed)
    strata = np.column_stack([rng.permutation(count) for _ in range(dims)])
    unit = (strata + rng.random((count, dims))) / count
    return -bound + 2.0 * bound * unit
