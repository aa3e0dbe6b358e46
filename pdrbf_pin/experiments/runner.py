"""Running experiments: every controller of each setup, on one executor.

Runs go to an :class:`~pdrbf_pin.executors.Executor` (local processes, Dask, or this
process). In this process they use the setups already built; a worker receives the
experiment as a dict and rebuilds it once per task.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..executors import Executor, SerialExecutor, make_executor
from ..metrics import Metrics, compute_metrics
from ..model import ArmModel
from ..simulation import RunResult, SimulationResult, simulate
from .config import Experiment, Setup, as_setup


@dataclass
class ControllerRun:
    """One controller's run of an experiment."""

    name: str
    result: RunResult
    metrics: Metrics


@dataclass
class ExperimentRun:
    """Every controller's run of one experiment, in the file's order."""

    experiment: Experiment
    runs: dict[str, ControllerRun] = field(default_factory=dict)

    def metrics_dict(self) -> dict[str, Any]:
        """The ``--json`` contract: ``{"controllers": {NAME: {"aggregate", "joints"}}, ...}``."""
        controllers = {}
        for name, run in self.runs.items():
            entry = run.metrics.to_dict()
            entry["diverged"] = run.result.diverged
            entry["diverged_at"] = run.result.diverged_at
            entry["reason"] = run.result.reason
            entry["adaptation_steps"] = run.result.adaptation_steps
            controllers[name] = entry
        return {
            "experiment": self.experiment.name,
            "aggregation": self.experiment.config.aggregation,
            "duration": self.experiment.config.duration,
            "controllers": controllers,
            "improvement_pct": improvement(self),
        }


def improvement(run: ExperimentRun) -> dict[str, dict[str, float]]:
    """Per controller after the first: 100·(baseline - controller)/baseline per aggregate index.

    The baseline is the first controller of the file (PD+G in the paper's files), as in
    the paper's Table 9.
    """
    names = list(run.runs)
    if len(names) < 2:
        return {}
    base = run.runs[names[0]].metrics.aggregate
    out: dict[str, dict[str, float]] = {}
    for name in names[1:]:
        other = run.runs[name].metrics.aggregate
        out[name] = {
            key: 100.0 * (getattr(base, key) - getattr(other, key)) / getattr(base, key)
            for key in ("itae", "ise", "iae", "rmse")
        }
    return out


def run_controller(setup: Setup | Experiment, name: str) -> ControllerRun:
    """Run a fresh controller ``name`` of ``setup`` (an experiment is built first)."""
    setup = as_setup(setup)
    plant, reference, settings = setup.plant, setup.reference, setup.settings
    q0, v0 = setup.q0, setup.v0
    controller = setup.controller(name)
    result = simulate(
        plant,
        controller,
        reference,
        settings,
        q0=q0,
        v0=v0,
        disturbance=setup.disturbance,
        name=name,
    )[0]
    metrics = compute_metrics(
        result, aggregation=setup.config.aggregation, step_instants=setup.step_instants
    )
    return ControllerRun(name, result, metrics)


def run_on_plants(
    setup: Setup, name: str, plants: Sequence[ArmModel], *, threads: int = 1
) -> SimulationResult:
    """Controller ``name`` of ``setup`` on every plant of ``plants`` in lock-step, with the
    metrics streamed (no trajectories kept): the run of a Monte Carlo batch or a robust score."""
    return simulate(
        list(plants),
        setup.controller(name),
        setup.reference,
        setup.settings,
        q0=setup.q0,
        v0=setup.v0,
        disturbance=setup.disturbance,
        name=name,
        log="metrics",
        aggregation=setup.config.aggregation,
        step_instants=setup.step_instants,
        threads=threads,
    )


@dataclass(frozen=True)
class ControllerTask:
    """One controller of one experiment, self-contained so that any worker can run it."""

    experiment: dict[str, Any]
    source: str | None
    name: str


def run_task(task: ControllerTask) -> ControllerRun:
    """A worker's run: rebuild the experiment (once for this task), run the controller."""
    experiment = Experiment.from_dict(
        task.experiment, source=Path(task.source) if task.source else None
    )
    return run_controller(experiment.build(), task.name)


def run_experiments(
    experiments: Sequence[Experiment | Setup],
    *,
    jobs: int = 1,
    executor: Executor | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[ExperimentRun]:
    """Run every controller of every experiment.

    Args:
        experiments: Setups, or experiments (built here, before any run: bad input fails
            first).
        jobs: Worker processes when no ``executor`` is given; 1 runs in this process.
        executor: Where to run (see :func:`~pdrbf_pin.executors.make_executor`); a
            :class:`~pdrbf_pin.executors.SerialExecutor` runs on the built setups directly.
        progress: Called with 1 after each finished run.
    """
    setups = [as_setup(item) for item in experiments]
    pairs = [
        (index, name) for index, setup in enumerate(setups) for name in setup.controller_names
    ]
    own = executor is None
    if executor is None:
        executor = SerialExecutor() if jobs <= 1 or len(pairs) <= 1 else make_executor(jobs)
    results: list[ControllerRun | None] = [None] * len(pairs)
    try:
        if isinstance(executor, SerialExecutor):
            for position, (index, name) in enumerate(pairs):
                results[position] = run_controller(setups[index], name)
                if progress is not None:
                    progress(1)
        else:
            raws = [setup.experiment.to_dict() for setup in setups]
            tasks = [
                ControllerTask(
                    raws[index], str(setups[index].source) if setups[index].source else None, name
                )
                for index, name in pairs
            ]
            for position, run in executor.map_unordered(run_task, tasks):
                results[position] = run
                if progress is not None:
                    progress(1)
    finally:
        if own:
            executor.close()
    runs = [ExperimentRun(setup.experiment) for setup in setups]
    for (index, name), run in zip(pairs, results, strict=True):
        assert run is not None
        runs[index].runs[name] = run
    return runs


def run_experiment(
    experiment: Experiment | Setup, *, jobs: int = 1, executor: Executor | None = None
) -> ExperimentRun:
    """Run every controller of one experiment (see :func:`run_experiments`)."""
    return run_experiments([experiment], jobs=jobs, executor=executor)[0]
