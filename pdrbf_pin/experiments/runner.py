"""Running experiments: every controller of each setup, on one executor.

Runs go to an :class:`~pdrbf_pin.executors.Executor` (local processes, Dask, or this
process). In this process they use the setups already built; a worker receives the
experiment as a dict and rebuilds it once per task.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..controllers.regressor import add_parameter_error
from ..digests import sha256_bytes
from ..errors import ConfigError
from ..events import (
    Event,
    EventRange,
    check_patterns,
    draw_events,
    event_records,
    with_values,
)
from ..executors import Executor, SerialExecutor, make_executor
from ..limits import LimitReport, limit_report
from ..metrics import Metrics, compute_metrics, mark_divergence, weight_drift
from ..model import ArmModel
from ..references import Reference, qualified_name
from ..simulation import RunResult, SimulationResult, simulate
from ..trajectories import samples_csv
from ..urdf_tools import RandomPerturbation
from .config import Experiment, Setup, as_setup
from .portable import PortableExperiment


@dataclass
class ControllerRun:
    """One controller's run of an experiment."""

    name: str
    result: RunResult
    metrics: Metrics
    limits: LimitReport | None = None
    plant_step: str = ""
    #: The plant step's ABA, ``"generated"`` or ``"numeric"``, and why the numeric one
    #: (:attr:`~pdrbf_pin.simulation.SimulationResult.kernels`).
    kernels: str = "numeric"
    kernels_reason: str = ""

    @property
    def diverged(self) -> bool:
        """Whether the run diverged (its metrics are then not a result)."""
        return self.metrics.diverged

    @property
    def note(self) -> str | None:
        """``"diverged at t = … s (reason)"``, or ``None`` when the run did not diverge."""
        return self.metrics.note


@dataclass
class ExperimentRun:
    """Every controller's run of one experiment, in the file's order.

    Attributes:
        experiment: The experiment that ran.
        runs: Each controller's run, by name.
        reference: The reference tracked (``None``: the file's, not kept).
        python_reference: Whether ``reference`` is a Python one, not the file's
            (:attr:`Setup.python_reference`): a results directory records it by its samples.
    """

    experiment: Experiment
    runs: dict[str, ControllerRun] = field(default_factory=dict)
    reference: Reference | None = None
    python_reference: bool = False

    def reference_samples(self) -> str | None:
        """A Python reference's samples at the control instants, as CSV
        (:func:`~pdrbf_pin.trajectories.samples_csv`); ``None`` for the file's reference."""
        if not self.python_reference or self.reference is None:
            return None
        times = self.experiment.settings().control_instants
        return samples_csv(times, *self.reference.evaluate(times))

    def reference_record(self) -> dict[str, Any]:
        """How the reference was made (:meth:`Reference.describe`; the file's kind when it
        was not kept). A Python reference is ``kind = "python"`` with its qualified name and
        the SHA-256 of its samples at the control instants (:meth:`reference_samples`)."""
        if self.reference is None:
            return {"kind": self.experiment.config.reference.kind}
        record = self.reference.describe()
        samples = self.reference_samples()
        if samples is not None:
            record = {
                "kind": "python",
                "function": record.get("function", qualified_name(type(self.reference))),
                "sha256": sha256_bytes(samples.encode("utf-8")),
                "samples": "inputs/reference.csv",
            }
        return record

    #: What happened to the plant during the runs (the setup's ``[[events]]``).
    events: tuple[Event, ...] = ()

    @property
    def diverged(self) -> dict[str, str]:
        """The controllers whose run diverged, each with its note (``diverged at t = …``)."""
        return {name: str(run.note) for name, run in self.runs.items() if run.diverged}

    def metrics_dict(self) -> dict[str, Any]:
        """The ``--json`` contract: ``{"controllers": {NAME: {"aggregate", "joints",
        "diverged", "diverged_at", "reason"}}, ...}``; every index of a diverged run is
        ``null``."""
        controllers = {}
        for name, run in self.runs.items():
            entry = run.metrics.to_dict()
            entry["adaptation_steps"] = run.result.adaptation_steps
            drift = weight_drift(run.result)
            if drift is not None:  # a learning run: how its weights end (see WeightDrift)
                entry["weight_norm"] = drift.to_dict()
            if run.limits is not None:
                entry["limits"] = run.limits.to_dict()
            entry["plant_step"] = run.plant_step
            entry["kernels"] = run.kernels
            if run.kernels_reason:
                entry["kernels_reason"] = run.kernels_reason
            controllers[name] = entry
        out = {
            "experiment": self.experiment.name,
            "aggregation": self.experiment.config.aggregation,
            "duration": self.experiment.config.duration,
            "reference": self.reference_record(),
            "controllers": controllers,
            "improvement_pct": improvement(self),
        }
        if self.events:  # what happened to the plant, when, from which sample
            config = self.experiment.config
            out["events"] = event_records(self.events, config.control_period, config.duration)
        return out


def improvement(run: ExperimentRun) -> dict[str, dict[str, float | None]]:
    """Per controller after the first: 100·(baseline - controller)/baseline per aggregate index.

    The baseline is the first controller of the file (PD+G in the paper's files), as in
    the paper's Table 9. ``None`` where either run diverged.
    """
    names = list(run.runs)
    if len(names) < 2:
        return {}
    base = run.runs[names[0]].metrics
    out: dict[str, dict[str, float | None]] = {}
    for name in names[1:]:
        other = run.runs[name].metrics
        entry: dict[str, float | None] = {}
        for key in ("itae", "ise", "iae", "rmse"):
            before, after = base.index(key), other.index(key)
            entry[key] = (
                None if before is None or after is None else 100.0 * (before - after) / before
            )
        out[name] = entry
    return out


def run_controller(
    setup: Setup | Experiment, name: str, *, progress: Callable[[int], None] | None = None
) -> ControllerRun:
    """Run a fresh controller ``name`` of ``setup`` (an experiment is built first);
    ``progress`` hears of the control samples as they are simulated (see
    :func:`~pdrbf_pin.simulation.simulate`)."""
    setup = as_setup(setup)
    plant, reference, settings = setup.plant, setup.reference, setup.settings
    q0, v0 = setup.q0, setup.v0
    controller = setup.controller(name)
    batch = simulate(
        plant,
        controller,
        reference,
        settings,
        q0=q0,
        v0=v0,
        disturbance=setup.disturbance,
        name=name,
        actuators=setup.actuators,
        sensing=setup.sensing,
        events=setup.events,
        progress=progress,
    )
    result = batch[0]
    add_parameter_error(result, plant)  # θ̂ − θ of the true plant, after the run
    metrics = compute_metrics(
        result, aggregation=setup.config.aggregation, step_instants=setup.step_instants
    )
    return ControllerRun(
        name,
        result,
        metrics,
        limit_report(result, plant),
        setup.step_note,
        batch.kernels,
        batch.kernels_reason,
    )


def run_on_plants(
    setup: Setup,
    name: str,
    plants: Sequence[ArmModel],
    *,
    threads: int = 1,
    samples: Sequence[int] | None = None,
    q0: np.ndarray | None = None,
    events: Sequence[Sequence[Event]] | None = None,
    log: str = "metrics",
) -> SimulationResult:
    """Controller ``name`` of ``setup`` on every plant of ``plants`` in lock-step, with the
    metrics streamed (no trajectories kept; ``log="full"``: kept too): the run of a Monte
    Carlo batch, a robust score or a round-off ensemble.

    ``samples``: each run's sample index, which seeds its sensor noise (child i of the
    ``[sensing]`` seed), so a run's noise does not depend on the batch it ran in.
    ``q0``: initial positions [rad], ``(B, n)`` one per run (default: the setup's).
    ``events``: one list per run (a sweep's drawn payload masses; default: the setup's).
    """
    seeds = None
    if setup.sensing is not None:
        indices = range(len(plants)) if samples is None else samples
        root = np.random.SeedSequence(setup.sensing.seed)
        seeds = [np.random.SeedSequence(root.entropy, spawn_key=(i,)) for i in indices]
    return simulate(
        list(plants),
        setup.controller(name),
        setup.reference,
        setup.settings,
        q0=setup.q0 if q0 is None else q0,
        v0=setup.v0,
        disturbance=setup.disturbance,
        name=name,
        log=log,
        aggregation=setup.config.aggregation,
        step_instants=setup.step_instants,
        threads=threads,
        actuators=setup.actuators,
        sensing=setup.sensing,
        sensing_seeds=seeds,
        events=setup.events if events is None else events,
    )


@dataclass(frozen=True)
class PlantDraws:
    """What each plant of a Monte Carlo sweep or a robust tuning is drawn with: its
    parameters perturbed by ±``fraction`` (those matching ``only``, or all: the URDF tool's
    sampler, :class:`~pdrbf_pin.urdf_tools.RandomPerturbation`, with link lengths), then the
    event parameters of ``ranges``, each uniform, from the same generator (the plant's own
    seed: a table does not depend on the batching). ``fraction`` 0 perturbs no parameter
    (only the events vary)."""

    fraction: float
    only: tuple[str, ...] = ()
    ranges: tuple[EventRange, ...] = ()

    def draw(
        self, original: dict[str, float], seed: np.random.SeedSequence
    ) -> tuple[dict[str, float], dict[str, float]]:
        """(parameter values, event values by range key) of the plant of ``seed``."""
        rng = np.random.default_rng(seed)
        values = {}
        if self.fraction > 0.0:
            sampler = RandomPerturbation(self.fraction, include_lengths=True, only=self.only)
            values = sampler.sample(original, rng)
        return values, draw_events(self.ranges, rng)

    def to_dict(self) -> dict[str, Any]:
        """What ``sweep.json`` and ``tuning.json`` record (beside the fraction)."""
        return {
            "perturb_only": list(self.only) or None,
            "vary": {item.key: [item.low, item.high] for item in self.ranges},
        }


def plant_draws(
    setup: Setup,
    fraction: float,
    *,
    perturb_only: Sequence[str] | None = None,
    vary: Sequence[EventRange] = (),
    field: str = "fraction",
) -> PlantDraws:
    """The draws of ``setup``'s sweep: ``perturb_only`` (default: the file's
    ``[montecarlo] perturb_only``) and the file's ``[montecarlo] vary`` with ``vary`` on top
    (same key: replaced), each checked against the plant's parameters and events.

    Raises:
        ConfigError: a fraction outside [0, 1) (0 only with something to vary), a pattern
            that matches no perturbed parameter (naming close ones), a range that names no
            event parameter.
    """
    table = setup.config.montecarlo
    if perturb_only is None:
        perturb_only = table.perturb_only if table is not None else None
    only = tuple(perturb_only or ())
    ranges = {item.key: item for item in (table.ranges() if table is not None else ())}
    ranges.update({item.key: item for item in vary})
    if not (0.0 <= fraction < 1.0) or (fraction == 0.0 and not ranges):
        zero = " (0 perturbs no parameter: only with event ranges to vary)" * (fraction == 0)
        raise ConfigError(
            f"expected a fraction in (0, 1), got {fraction:g}{zero}",
            field=field,
            value=fraction,
        )
    for item in ranges.values():
        item.check(setup.events, field="vary")
    if only:
        if fraction == 0.0:
            raise ConfigError(
                "perturb_only needs a fraction > 0 to perturb them", field="perturb_only"
            )
        sampler = RandomPerturbation(fraction, include_lengths=True)
        check_patterns(only, sampler.perturbable(setup.plant.parameters()), field="perturb_only")
    return PlantDraws(fraction, only, tuple(ranges.values()))


def drawn_plants(
    setup: Setup,
    draws: PlantDraws,
    values: Sequence[Mapping[str, float]],
    varied: Sequence[Mapping[str, float]],
) -> tuple[list[ArmModel], list[tuple[Event, ...]]]:
    """The plants and their events of drawn ``values`` and ``varied`` event values."""
    plants = [setup.plant.perturbed(dict(item)) if item else setup.plant for item in values]
    events = [with_values(setup.events, draws.ranges, item) for item in varied]
    return plants, events


def batch_metrics(batch: SimulationResult, aggregation: str = "sum") -> list[Metrics]:
    """Each run's indices of a :func:`run_on_plants` batch, diverged runs marked as such
    (their :meth:`~pdrbf_pin.metrics.Metrics.index` is ``None``)."""
    return mark_divergence(
        batch.metrics(aggregation=aggregation), batch.t, batch.last, batch.reasons
    )


@dataclass(frozen=True)
class ControllerTask:
    """One controller of one experiment, self-contained so that any worker can run it: the
    experiment carries its files (a worker never reads the client's)."""

    experiment: PortableExperiment
    name: str


def run_task(task: ControllerTask) -> ControllerRun:
    """A worker's run: the experiment built (once per process), the controller run."""
    return run_controller(task.experiment.setup(), task.name)


def run_experiments(
    experiments: Sequence[Experiment | Setup],
    *,
    jobs: int = 1,
    executor: Executor | None = None,
    progress: Callable[[int], None] | None = None,
    samples: Callable[[int], None] | None = None,
) -> list[ExperimentRun]:
    """Run every controller of every experiment.

    Args:
        experiments: Setups, or experiments (built here, before any run: bad input fails
            first).
        jobs: Worker processes when no ``executor`` is given; 1 runs in this process.
        executor: Where to run (see :func:`~pdrbf_pin.executors.make_executor`); a
            :class:`~pdrbf_pin.executors.SerialExecutor` runs on the built setups directly.
        progress: Called with 1 after each finished run.
        samples: Called with control samples simulated: as they are, for runs in this
            process; with a run's K samples when it finishes, for a run on a worker (a
            progress bar of :func:`sample_count` steps).
    """
    setups = [as_setup(item) for item in experiments]
    pairs = [
        (index, name) for index, setup in enumerate(setups) for name in setup.controller_names
    ]
    own = executor is None
    if any(setup.python_reference for setup in setups):
        # A Python reference's function does not travel to workers: run here, on the setups.
        own, executor = True, SerialExecutor()
    if executor is None:
        executor = SerialExecutor() if jobs <= 1 or len(pairs) <= 1 else make_executor(jobs)
    results: list[ControllerRun | None] = [None] * len(pairs)
    try:
        if isinstance(executor, SerialExecutor):
            for position, (index, name) in enumerate(pairs):
                results[position] = run_controller(setups[index], name, progress=samples)
                if progress is not None:
                    progress(1)
        else:
            portables = [PortableExperiment.of(setup.experiment) for setup in setups]
            tasks = [ControllerTask(portables[index], name) for index, name in pairs]
            for position, run in executor.map_unordered(run_task, tasks):
                results[position] = run
                if samples is not None:
                    samples(setups[pairs[position][0]].settings.samples + 1)
                if progress is not None:
                    progress(1)
    finally:
        if own:
            executor.close()
    runs = [
        ExperimentRun(
            setup.experiment,
            reference=setup.reference,
            python_reference=setup.python_reference,
            events=setup.events,
        )
        for setup in setups
    ]
    for (index, name), run in zip(pairs, results, strict=True):
        assert run is not None
        runs[index].runs[name] = run
    return runs


def run_experiment(
    experiment: Experiment | Setup,
    *,
    jobs: int = 1,
    executor: Executor | None = None,
    progress: Callable[[int], None] | None = None,
    samples: Callable[[int], None] | None = None,
) -> ExperimentRun:
    """Run every controller of one experiment (see :func:`run_experiments`)."""
    return run_experiments(
        [experiment], jobs=jobs, executor=executor, progress=progress, samples=samples
    )[0]


def sample_count(setup: Setup, runs: int = 1) -> int:
    """The control samples of ``runs`` runs of ``setup`` (K = N + 1 each): the length of a
    progress bar fed by ``samples`` (:func:`run_experiments`)."""
    return runs * (setup.settings.samples + 1)
