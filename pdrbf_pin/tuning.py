"""Gain tuning by differential evolution (scipy), evaluations spread over an executor.

Two search boxes (``boxes``):

* ``relative`` (``pdrbf tune``'s default): in log space around the experiment's own values,
  each tuned entry is base · exp(x) with x ∈ [-ln f, ln f] (f = ``spread``, default 5), so
  gains stay positive and every decade is searched alike.
* ``closed-loop`` (``pdrbf benchmark``'s default): one box, in closed-loop terms, for every
  controller (:class:`ClosedLoopBox`), so that every controller can reach the same closed
  loops: per joint a bandwidth ω [rad/s] and a damping ratio ζ (K_p = ω²·D_jj(q0),
  K_d = 2ζω·D_jj(q0), the rule of the default gains; a law on s = ė + Λe gets K_d and
  Λ = K_p / K_d = ω / 2ζ) and an integral rate ρ [1/s] (PID: K_i = ρ·K_p per joint; the
  per-sample RBFNN: its equivalent integral rate α‖φ(0)‖² / T_c = ρ, one for all joints).
  ω and ζ are searched in log space, ρ linearly from 0. Entries without a closed-loop meaning
  (PID's integral_limit, the adaptive laws' rate κ, a custom type's parameters, and kp, kd or
  Λ tuned without their partner) stay relative (×/÷ ``spread``), and the box says so.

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

The file's own gains are the first member of the population (their score is the initial
score); in the closed-loop box, gains it cannot reach (outside it) are scored apart, one run
more.

The objective is one aggregate index (``itae``) or a weighted sum (``itae:1,ise:10``) of the
chosen controller's run — or, for robust gains (``robust = N``), its mean over N plants drawn
by the Monte Carlo sampler (fixed seeds, so every candidate meets the same plants), run
together by the batched engine.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .controllers.base import DEFAULT_OMEGA, joint_gains, joint_inertias
from .controllers.rbf import RBFNNController
from .controllers.registry import tunable_parameters
from .errors import ConfigError
from .events import EventRange
from .experiments import Experiment, PlantDraws, Setup, as_setup, plant_draws, run_controller
from .experiments.portable import PortableExperiment, portable_setup
from .metrics import Metrics

TUNABLE = ("kp", "kd", "alpha")
#: Indices an objective may weigh: tracking (ITAE, ISE, IAE, RMSE), torque: ``effort``
#: ∫Στ² dt [N²·m²·s] and ``torque_excess`` ∫Σmax(0, |τ| - τmax)² dt (what the actuators cannot
#: give), and the URDF's other limits: ``speed_excess`` ∫Σmax(0, |q̇| - q̇max)² dt [rad²/s] and
#: ``range_excess`` ∫Σ(distance of q outside [q_lower, q_upper])² dt [rad²·s], so that tuning
#: cannot "win" by asking the arm for what it cannot do, e.g.
#: ``--objective itae,torque_excess:1e-3`` or ``itae,effort:1e-6``.
INDICES = (
    "itae",
    "ise",
    "iae",
    "rmse",
    "effort",
    "torque_excess",
    "speed_excess",
    "range_excess",
)
#: The search boxes (see the module docstring).
BOXES = ("relative", "closed-loop")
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
    #: The search box (:meth:`SearchSpace.to_dict`) and the best point in its coordinates.
    space: dict[str, Any] = field(default_factory=dict)
    best_point: dict[str, list[float]] = field(default_factory=dict)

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
            **self.space,
            "best_point": self.best_point,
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


@dataclass(frozen=True)
class ClosedLoopBox:
    """The closed-loop search box, one for every controller and joint (``boxes =
    "closed-loop"``): bandwidth ω [rad/s], damping ratio ζ [-], integral rate ρ [1/s].

    Defaults: ω from 0.2× to 5× the default gains' 10 rad/s; ζ from 0.2 (below the 0.29 of
    the paper's untuned RBFNN's equivalent PID on joint 1) to 2 (overdamped); ρ from 0 (no
    integral) to 50 /s, three times the paper's RBFNN's K_I = α‖φ(0)‖²/T_c ≈ 16 /s (its
    high end is past a joint's stability, ρ < 2ζω: the search meets divergence there).
    """

    omega: tuple[float, float] = (0.2 * DEFAULT_OMEGA, 5.0 * DEFAULT_OMEGA)
    zeta: tuple[float, float] = (0.2, 2.0)
    rho: tuple[float, float] = (0.0, 50.0)

    def to_dict(self) -> dict[str, list[float]]:
        return {"omega": list(self.omega), "zeta": list(self.zeta), "rho": list(self.rho)}


#: Units of the closed-loop coordinates.
CLOSED_LOOP_UNITS = {"omega": "rad/s", "zeta": "", "rho": "1/s"}


@dataclass(frozen=True)
class Coordinate:
    """One dimension x of the search: the value ``centre · exp(x)`` (``log``) or ``x``
    (linear), x ∈ [low, high].

    Attributes:
        name: ``omega``, ``zeta``, ``rho`` (closed-loop) or a tuned parameter (relative).
        entry: Which entry of it (joint, or the parameter's index); ``None``: one for all.
    """

    name: str
    entry: int | None
    low: float
    high: float
    centre: float = 1.0
    log: bool = True

    def value(self, x: float) -> float:
        return self.centre * math.exp(x) if self.log else float(x)

    def point(self, value: float) -> float:
        """The x of ``value`` (the inverse of :meth:`value`; the centre itself is 0, a zero
        one included)."""
        if not self.log:
            return float(value)
        return 0.0 if value == self.centre else math.log(value / self.centre)

    @property
    def bounds(self) -> tuple[float, float]:
        """[lowest, highest] value."""
        return self.value(self.low), self.value(self.high)


@dataclass(frozen=True)
class SearchSpace:
    """What the differential evolution searches (``coordinates``) and how a point maps to
    the tuned parameters' values (:meth:`gains`).

    Attributes:
        kind: One of :data:`BOXES`.
        coordinates: The search's dimensions, in order.
        base: The file's values of the tuned parameters.
        inertia: D_jj(q0) [kg·m²] ``(n,)`` of the nominal model (closed-loop).
        integral_per_alpha: The RBFNN's K_I / α [1/s] (closed-loop, when α is tuned).
        file_kp: The controller's K_p [N·m/rad] (for K_i = ρ·K_p when kp is not tuned).
    """

    kind: str
    coordinates: tuple[Coordinate, ...]
    base: dict[str, list[float]]
    inertia: tuple[float, ...] = ()
    integral_per_alpha: float | None = None
    file_kp: tuple[float, ...] = ()

    @property
    def dims(self) -> int:
        return len(self.coordinates)

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return [(c.low, c.high) for c in self.coordinates]

    def values(self, x: Sequence[float] | np.ndarray) -> dict[str, list[float]]:
        """The coordinates' values at ``x``, by name (the box's units)."""
        out: dict[str, list[float]] = {}
        for coordinate, value in zip(self.coordinates, x, strict=True):
            out.setdefault(coordinate.name, []).append(coordinate.value(float(value)))
        return out

    def box(self) -> dict[str, list[list[float]]]:
        """[lowest, highest] of every coordinate, by name (the box's units)."""
        out: dict[str, list[list[float]]] = {}
        for coordinate in self.coordinates:
            out.setdefault(coordinate.name, []).append(list(coordinate.bounds))
        return out

    def gains(self, x: Sequence[float] | np.ndarray) -> dict[str, list[float]]:
        """The tuned parameters' values at ``x``, in the order of ``base``."""
        values = self.values(x)
        mapped: dict[str, np.ndarray] = {}
        if "omega" in values:
            inertia = np.asarray(self.inertia)
            omega = np.asarray(values["omega"])
            zeta = np.asarray(values["zeta"]) if "zeta" in values else np.ones_like(omega)
            mapped["kp"], mapped["kd"] = joint_gains(inertia, omega, zeta)
            mapped["lam"] = mapped["kp"] / mapped["kd"]  # Λ = K_p / K_d, as the defaults
        if "rho" in values:
            rho = np.asarray(values["rho"])
            if "alpha" in self.base:
                assert self.integral_per_alpha is not None
                mapped["alpha"] = rho / self.integral_per_alpha
            else:
                mapped["ki"] = rho * mapped.get("kp", np.asarray(self.file_kp))
        return {
            name: [float(v) for v in mapped[name]] if name in mapped else values[name]
            for name in self.base
        }

    def origin(self) -> np.ndarray:
        """The x of the file's own values (possibly outside the box)."""
        base = self.base
        known: dict[str, np.ndarray] = {}
        if "omega" in {c.name for c in self.coordinates}:
            inertia = np.asarray(self.inertia)
            if "kp" in base:
                kp = np.asarray(base["kp"])
                known["omega"] = np.sqrt(kp / inertia)
                if "kd" in base:
                    known["zeta"] = np.asarray(base["kd"]) / (2.0 * np.sqrt(kp * inertia))
            else:  # K_d and Λ: K_d·Λ = ω²·D, Λ = ω / 2ζ
                kd, lam = np.asarray(base["kd"]), np.asarray(base["lam"])
                known["omega"] = np.sqrt(kd * lam / inertia)
                known["zeta"] = known["omega"] / (2.0 * lam)
        if "alpha" in base and self.integral_per_alpha is not None:
            known["rho"] = np.asarray(base["alpha"]) * self.integral_per_alpha
        elif "ki" in base:
            kp = np.asarray(base.get("kp", self.file_kp))
            known["rho"] = np.asarray(base["ki"]) / kp
        point = []
        for coordinate in self.coordinates:
            source = known[coordinate.name] if coordinate.name in known else base[coordinate.name]
            index = coordinate.entry or 0
            point.append(coordinate.point(float(source[index])))
        return np.array(point)

    def inside(self, x: np.ndarray) -> bool:
        return all(c.low <= value <= c.high for c, value in zip(self.coordinates, x, strict=True))

    def relative(self) -> list[str]:
        """The tuned parameters searched ×/÷ ``spread`` in a closed-loop box (no closed-loop
        meaning)."""
        if self.kind != "closed-loop":
            return []
        return [name for name in self.base if name in {c.name for c in self.coordinates}]

    def lines(self) -> list[str]:
        """The box, one line per coordinate (``omega [2, 50] rad/s``, per entry)."""
        out = []
        for name, ranges in self.box().items():
            unit = CLOSED_LOOP_UNITS.get(name, "")
            shown = ", ".join(f"[{low:.4g}, {high:.4g}]" for low, high in ranges)
            note = "" if self.kind == "relative" or name in CLOSED_LOOP_UNITS else " (relative)"
            out.append(f"{name} {shown}{' ' + unit if unit else ''}{note}")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"boxes": self.kind, "box": self.box(), "relative": self.relative()}


def search_space(
    setup: Setup,
    controller: str,
    params: Sequence[str],
    *,
    boxes: str = "relative",
    spread: float = 5.0,
    box: ClosedLoopBox | None = None,
) -> SearchSpace:
    """The search of ``params`` of ``controller`` in ``boxes`` (see the module docstring).

    Raises:
        ConfigError: an unknown ``boxes``, or a parameter the controller cannot tune.
    """
    if boxes not in BOXES:
        raise ConfigError(
            f"unknown boxes {boxes!r}; expected {', '.join(BOXES)}", field="boxes", value=boxes
        )
    base = search_centre(setup, controller, params)
    bound = math.log(spread)

    def relative(name: str) -> list[Coordinate]:
        return [Coordinate(name, i, -bound, bound, v) for i, v in enumerate(base[name])]

    if boxes == "relative":
        return SearchSpace(boxes, tuple(c for name in base for c in relative(name)), base)
    box = box or ClosedLoopBox()
    built = setup.controller(controller)
    n = setup.nominal.n
    per_joint = {name for name in base if len(base[name]) == n}
    pairs = ({"kp", "kd"}, {"kd", "lam"})
    shaped = next((pair for pair in pairs if pair <= per_joint), None)
    if shaped is None and "kp" in per_joint:
        shaped = {"kp"}  # K_p alone: ω only
    closed = set(shaped or ())
    integral_per_alpha = None
    if "alpha" in base and isinstance(built, RBFNNController):
        integral_per_alpha = built.integral_rate_per_alpha(setup.context.control_period)
        closed.add("alpha")
    elif "ki" in per_joint:
        closed.add("ki")
    if shaped and shaped != {"kp"}:
        closed |= {"lam"} & set(base)  # Λ = K_p / K_d of the same ω, ζ
    coordinates: list[Coordinate] = []
    if shaped:
        low, high = box.omega
        coordinates += [Coordinate("omega", j, math.log(low), math.log(high)) for j in range(n)]
        if shaped != {"kp"}:
            low, high = box.zeta
            coordinates += [Coordinate("zeta", j, math.log(low), math.log(high)) for j in range(n)]
    if "alpha" in closed:
        coordinates.append(Coordinate("rho", None, *box.rho, log=False))
    elif "ki" in closed:
        coordinates += [Coordinate("rho", j, *box.rho, log=False) for j in range(n)]
    for name in base:
        if name not in closed:
            coordinates += relative(name)
    kp = getattr(built, "kp", None)
    return SearchSpace(
        boxes,
        tuple(coordinates),
        base,
        inertia=tuple(float(v) for v in joint_inertias(setup.nominal, setup.context.q0)),
        integral_per_alpha=integral_per_alpha,
        file_kp=() if kp is None else tuple(float(v) for v in np.atleast_1d(kp)),
    )


def _score(
    x: np.ndarray,
    *,
    experiment: PortableExperiment,
    controller: str,
    space: SearchSpace,
    weights: dict[str, float],
    plants: tuple[dict[str, float], ...] = (),
    varied: tuple[dict[str, float], ...] = (),
    draws: PlantDraws | None = None,
) -> float:
    overrides = [
        f"controllers.{controller}.{name}={_toml(values)}"
        for name, values in space.gains(x).items()
    ]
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
    boxes: str = "relative",
    box: ClosedLoopBox | None = None,
) -> TuneResult:
    """Minimise ``objective`` over ``params`` of ``controller`` with at most ``budget`` runs.

    ``boxes``: ``"relative"`` (each entry ×/÷ ``spread`` of the file's value) or
    ``"closed-loop"`` (``box``, default :class:`ClosedLoopBox`); see the module docstring.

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
    # Refuses a Python reference, which cannot travel; its dynamics are every worker's.
    portable = portable_setup(setup, "tuning")
    only = replace(
        PortableExperiment.of(setup.experiment.with_controllers([controller])),
        dynamics=portable.dynamics,
    )
    space = search_space(setup, controller, params, boxes=boxes, spread=spread, box=box)
    base, dims = space.base, space.dims
    score = functools.partial(
        _score,
        experiment=only,
        controller=controller,
        space=space,
        weights=weights,
        plants=plants,
        varied=varied,
        draws=draws,
    )
    population, generations = plan(budget, dims)
    bounds = np.array(space.bounds)
    init = _latin_hypercube(population, dims, bounds, seed)
    origin = space.origin()
    # The file's own gains: their score is the initial score (when the box holds them).
    inside = space.inside(origin)
    init[0] = np.clip(origin, bounds[:, 0], bounds[:, 1])
    history: list[float] = []
    evaluations = diverged = 0
    initial_score: float | None = None

    def counted_map(function: Callable[[Any], float], members_in: Any) -> list[float]:
        nonlocal evaluations, diverged, initial_score
        members = list(members_in)
        results = list(
            executor.map(function, members) if executor is not None else map(function, members)
        )
        if initial_score is None and inside and members and np.allclose(members[0], origin):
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
        space.bounds,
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
    x = origin if math.isinf(best_score) else solution.x
    best = base if math.isinf(best_score) else space.gains(x)
    if initial_score is None:  # the file's gains are outside the box: scored apart
        initial_score = score(origin)
        evaluations += 1
        diverged += initial_score >= DIVERGED_PENALTY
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
        space=space.to_dict(),
        best_point=space.values(x),
    )


def _latin_hypercube(count: int, dims: int, bounds: np.ndarray, seed: int) -> np.ndarray:
    """``count`` points in the box ``bounds`` ``(dims, 2)``, one per stratum along each
    axis."""
    rng = np.random.default_rng(seed)
    strata = np.column_stack([rng.permutation(count) for _ in range(dims)])
    unit = (strata + rng.random((count, dims))) / count
    return bounds[:, 0] + (bounds[:, 1] - bounds[:, 0]) * unit
