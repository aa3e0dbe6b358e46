"""Gain tuning by differential evolution (scipy), evaluations spread over an executor.

The search runs in log space around the experiment's own values: each tuned entry is
base · exp(x) with x ∈ [-ln f, ln f] (f = ``spread``, default 5), so gains stay positive and
every decade is searched alike. A run that diverges scores ``DIVERGED_PENALTY``.

The objective is one aggregate index (``itae``) or a weighted sum (``itae:1,ise:10``) of the
chosen controller's run — or, for robust gains (``robust = N``), its mean over N plants drawn
by the Monte Carlo sampler (fixed seeds, so every candidate meets the same plants), run
together by the batched engine.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .experiments import Experiment, Setup, as_setup, run_controller

TUNABLE = ("kp", "kd", "alpha")
INDICES = ("itae", "ise", "iae", "rmse")
DIVERGED_PENALTY = 1e6
#: Population size per dimension (scipy's ``popsize``).
POPSIZE = 6


def parse_objective(text: str) -> dict[str, float]:
    """``"itae"`` → {itae: 1}; ``"itae:1,ise:10"`` → weights."""
    weights: dict[str, float] = {}
    for part in text.split(","):
        name, _, weight = part.strip().partition(":")
        if name not in INDICES:
            raise ConfigError(
                f"unknown index {name!r}; expected {', '.join(INDICES)}", field="--objective"
            )
        try:
            weights[name] = float(weight) if weight else 1.0
        except ValueError:
            raise ConfigError(
                f"weight of {name}: expected a number, got {weight!r}", field="--objective"
            ) from None
    return weights


@dataclass
class TuneResult:
    """Best parameters, their score and the search's history."""

    controller: str
    objective: dict[str, float]
    initial: dict[str, list[float]]
    best: dict[str, list[float]]
    best_score: float
    initial_score: float
    history: list[float] = field(default_factory=list)
    evaluations: int = 0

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
            "initial_score": self.initial_score,
            "best": self.best,
            "best_score": self.best_score,
            "history": self.history,
            "evaluations": self.evaluations,
        }


def _toml(values: list[float]) -> str:
    return repr(values[0]) if len(values) == 1 else "[" + ", ".join(repr(v) for v in values) + "]"


def _base_values(setup: Setup, controller: str, params: Sequence[str]) -> dict[str, list[float]]:
    built = setup.controller(controller)
    values: dict[str, list[float]] = {}
    for name in params:
        if name not in TUNABLE:
            raise ConfigError(
                f"unknown parameter {name!r}; tunable: {', '.join(TUNABLE)}", field="--params"
            )
        current = getattr(built, name, None)
        if current is None:
            raise ConfigError(
                f"controller {controller!r} ({built.kind}) has no {name}", field="--params"
            )
        values[name] = [float(v) for v in np.atleast_1d(current)]
    return values


@functools.lru_cache(maxsize=4)
def _worker_setup(raw: str, source: str | None) -> Setup:
    """The experiment (JSON) built once per process: candidates reuse its loaded models."""
    experiment = Experiment.from_dict(json.loads(raw), source=Path(source) if source else None)
    return experiment.build()


def _score(
    x: np.ndarray,
    *,
    raw: str,
    source: str | None,
    controller: str,
    base: dict[str, list[float]],
    weights: dict[str, float],
    plants: tuple[dict[str, float], ...] = (),
) -> float:
    overrides, offset = [], 0
    for name, values in base.items():
        scaled = [v * math.exp(x[offset + i]) for i, v in enumerate(values)]
        offset += len(values)
        overrides.append(f"controllers.{controller}.{name}={_toml(scaled)}")
    candidate = _worker_setup(raw, source).with_overrides(overrides)
    if plants:
        return _robust_score(candidate, controller, weights, plants)
    run = run_controller(candidate, controller)
    if run.result.diverged:
        return DIVERGED_PENALTY
    aggregate = run.metrics.aggregate
    return float(sum(weight * getattr(aggregate, key) for key, weight in weights.items()))


def _robust_score(
    experiment: Setup | Experiment,
    controller: str,
    weights: dict[str, float],
    plants: tuple[dict[str, float], ...],
) -> float:
    """Mean objective over ``plants`` (perturbed parameter values), run as one batch."""
    from .experiments import run_on_plants

    setup = as_setup(experiment)
    arms = [setup.plant.perturbed(dict(values)) for values in plants]
    batch = run_on_plants(setup, controller, arms)
    if batch.diverged.any():
        return DIVERGED_PENALTY
    scores = [
        sum(weight * getattr(metrics.aggregate, key) for key, weight in weights.items())
        for metrics in batch.metrics(aggregation=setup.config.aggregation)
    ]
    return float(np.mean(scores))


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
) -> TuneResult:
    """Minimise ``objective`` over ``params`` of ``controller`` with about ``budget`` runs.

    With ``robust = N > 0`` each evaluation is the mean over N plants perturbed by ±``perturb``
    (drawn once, from ``seed``).
    """
    from scipy.optimize import differential_evolution

    setup = as_setup(experiment)
    if controller not in setup.config.controllers:
        names = ", ".join(setup.controller_names)
        raise ConfigError(
            f"no controller {controller!r}; the file has {names}", field="--controller"
        )
    if budget < 1:
        raise ConfigError(f"expected a budget >= 1, got {budget}", field="--budget")
    if not (math.isfinite(spread) and spread > 1.0):
        raise ConfigError(f"expected a spread > 1, got {spread:g}", field="--spread")
    weights = parse_objective(objective)
    if robust < 0:
        raise ConfigError(f"expected a number of plants >= 0, got {robust}", field="--robust")
    plants: tuple[dict[str, float], ...] = ()
    if robust:
        from .urdf_tools import RandomPerturbation

        if not 0.0 < perturb < 1.0:
            raise ConfigError(f"expected a fraction in (0, 1), got {perturb:g}", field="--perturb")
        sampler = RandomPerturbation(perturb, include_lengths=True)
        original = setup.plant.parameters()
        seeds = np.random.SeedSequence(seed).spawn(robust)
        plants = tuple(sampler.sample(original, np.random.default_rng(s)) for s in seeds)
    only = json.dumps(setup.experiment.with_controllers([controller]).to_dict())
    base = _base_values(setup, controller, params)
    dims = sum(len(values) for values in base.values())
    score = functools.partial(
        _score,
        raw=only,
        source=str(setup.source) if setup.source else None,
        controller=controller,
        base=base,
        weights=weights,
        plants=plants,
    )
    per_generation = POPSIZE * dims
    generations = max(1, budget // per_generation - 1)
    history: list[float] = []
    evaluations = 0

    def counted_map(function: Callable[[Any], float], population: Any) -> list[float]:
        nonlocal evaluations
        members = list(population)
        results = (
            executor.map(function, members)
            if executor is not None
            else list(map(function, members))
        )
        evaluations += len(members)
        if progress is not None:
            progress(len(members))
        return list(results)

    def record(intermediate_result: Any) -> None:
        history.append(float(intermediate_result.fun))

    bound = math.log(spread)
    solution = differential_evolution(
        score,
        [(-bound, bound)] * dims,
        popsize=POPSIZE,
        maxiter=generations,
        seed=seed,
        polish=False,
        updating="deferred",
        workers=counted_map,
        callback=record,
        tol=1e-6,
    )
    best, offset = {}, 0
    for name, values in base.items():
        best[name] = [v * math.exp(solution.x[offset + i]) for i, v in enumerate(values)]
        offset += len(values)
    return TuneResult(
        controller=controller,
        objective=weights,
        initial=base,
        best=best,
        best_score=float(solution.fun),
        initial_score=score(np.zeros(dims)),
        history=history,
        evaluations=evaluations,
    )
