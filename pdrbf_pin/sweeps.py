"""Sweeps: many runs of one experiment with one setting varied.

Delay sweep (the paper's future work): a sensor-to-actuator delay of k control samples, for
k·T_c from 0 to a maximum, for every controller of the file. A controller *tolerates* a delay
when its run does not diverge and its aggregate ITAE stays within ``threshold`` × its
delay-free ITAE; its margin is the largest delay below the first one it does not tolerate.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._io import (
    OutputError,
    OutputExistsError,
    atomic_write_text,
    check_output,
    check_unchanged,
    growing_directory,
    toolkit_version,
    writing,
)
from .analysis import analyse
from .controllers import ContinuousController
from .errors import ConfigError, listing
from .events import EventRange
from .executors import Executor
from .experiments import Experiment, PlantDraws, Setup, as_setup, plant_draws, run_experiments
from .experiments.portable import PortableExperiment, portable_setup
from .plant import dynamics_path


@dataclass
class DelaySweep:
    """ITAE against delay per controller (NaN where a run diverged: not a result).

    ``notes[name][i]`` is ``"diverged at t = … s (reason)"`` where the run at delay i
    diverged, else ``None``. ``predicted_ms[name]``: the smallest delay [ms], a whole
    number of samples up to the largest swept, at which the loop linearised at the target is
    unstable (:mod:`pdrbf_pin.analysis`; ``None``: none, or a law it does not analyse).
    """

    experiment: str
    delays_ms: np.ndarray
    itae: dict[str, np.ndarray] = field(default_factory=dict)
    diverged: dict[str, np.ndarray] = field(default_factory=dict)
    threshold: float = 2.0
    skipped: dict[str, str] = field(default_factory=dict)
    notes: dict[str, list[str | None]] = field(default_factory=dict)
    diverged_at: dict[str, list[float | None]] = field(default_factory=dict)
    reasons: dict[str, list[str | None]] = field(default_factory=dict)
    #: Display names by controller key (:meth:`Experiment.labels`).
    labels: dict[str, str] = field(default_factory=dict)
    predicted_ms: dict[str, float | None] = field(default_factory=dict)

    def first_divergence(self, name: str) -> tuple[float, str] | None:
        """(delay [ms], note) of the smallest delay at which ``name`` diverged, or ``None``."""
        hits = np.nonzero(self.diverged[name])[0]
        if not hits.size:
            return None
        index = int(hits[0])
        return float(self.delays_ms[index]), str(self.notes[name][index])

    def margin_ms(self, name: str) -> float | None:
        """Largest tolerated delay before the first untolerated one (None: even 0 fails)."""
        base = self.itae[name][0]
        tolerated = ~self.diverged[name] & (self.itae[name] <= self.threshold * base)
        if not tolerated[0]:
            return None
        failing = np.nonzero(~tolerated)[0]
        last = (failing[0] - 1) if failing.size else len(tolerated) - 1
        return float(self.delays_ms[last])

    def to_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment,
            "threshold": self.threshold,
            "delays_ms": self.delays_ms.tolist(),
            "controllers": {
                name: {
                    "itae": [None if math.isnan(v) else v for v in self.itae[name].tolist()],
                    "diverged": self.diverged[name].tolist(),
                    "diverged_at": self.diverged_at.get(name, []),
                    "reason": self.reasons.get(name, []),
                    "margin_ms": self.margin_ms(name),
                    "predicted_unstable_ms": self.predicted_ms.get(name),
                }
                for name in self.itae
            },
            "skipped": self.skipped,
        }


def delay_sweep(
    experiment: Setup | Experiment,
    *,
    max_ms: float,
    step_ms: float | None = None,
    threshold: float = 2.0,
    jobs: int = 2,
    executor: Executor | None = None,
    progress: Callable[[int], None] | None = None,
) -> DelaySweep:
    """Run every controller at delays 0, step, 2·step, … ≤ ``max_ms`` (default step: T_c).

    The variants share the setup's loaded models; with an ``executor`` (or ``jobs`` > 1)
    each run is rebuilt in its worker.
    """
    setup = as_setup(experiment)
    period_ms = setup.config.control_period * 1e3
    step_ms = period_ms if step_ms is None else step_ms
    for name, value in (("max_ms", max_ms), ("step_ms", step_ms)):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"expected a delay >= 0 ms, got {value:g}", field=name, value=value)
    if step_ms <= 0:
        raise ConfigError(
            f"expected a step > 0 ms, got {step_ms:g}", field="step_ms", value=step_ms
        )
    if not (math.isfinite(threshold) and threshold >= 1.0):
        raise ConfigError(
            f"expected a threshold >= 1, got {threshold:g}", field="threshold", value=threshold
        )
    ratio = step_ms / period_ms
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"the step {step_ms:g} ms is not a whole number of control periods ({period_ms:g} ms)",
            field="step_ms",
            value=step_ms,
        )
    steps = math.floor(max_ms / step_ms + 1e-9)
    samples = [k * round(ratio) for k in range(steps + 1)]
    kept, skipped = [], {}
    for name in setup.controller_names:
        if isinstance(setup.controller(name), ContinuousController):
            skipped[name] = "continuous-time controller: a sample delay does not apply"
        else:
            kept.append(name)
    variants = [
        setup.with_overrides([f"delay_samples={k}"]).with_controllers(kept) for k in samples
    ]
    runs = run_experiments(variants, jobs=jobs, executor=executor, progress=progress)
    sweep = DelaySweep(
        setup.name,
        np.array(samples) * period_ms,
        threshold=threshold,
        skipped=skipped,
        labels=setup.experiment.labels(),
    )
    for name in kept:
        metrics = [run.runs[name].metrics for run in runs]
        itae = [item.index("itae") for item in metrics]
        sweep.itae[name] = np.array([math.nan if v is None else v for v in itae])
        sweep.diverged[name] = np.array([item.diverged for item in metrics], dtype=bool)
        sweep.notes[name] = [item.note for item in metrics]
        sweep.diverged_at[name] = [item.diverged_at for item in metrics]
        sweep.reasons[name] = [item.reason for item in metrics]
    predicted = analyse(setup, names=kept, max_delay=samples[-1])
    for name, item in predicted.controllers.items():
        unstable = item.unstable_delay
        sweep.predicted_ms[name] = None if unstable is None else unstable * period_ms
    return sweep


def save_delay_sweep(sweep: DelaySweep, out_dir: str | Path, *, force: bool = False) -> Path:
    """``delay_sweep.json`` and ``delay_sweep.png`` (ITAE against delay) in the results
    directory ``out_dir``, written atomically (``force``: see
    :func:`pdrbf_pin._io.check_output`). Returns the figure's path."""
    from ._io import results_directory

    out_dir = Path(out_dir)
    with results_directory(out_dir, "sweep delay", force=force) as staging:
        figure = _write_delay_sweep(sweep, staging)
    return out_dir / figure.name


def _write_delay_sweep(sweep: DelaySweep, out_dir: str | Path) -> Path:
    """The files of :func:`save_delay_sweep`, in the folder ``out_dir``."""
    import json

    from ._io import atomic_write_text
    from .plots import save_figure

    out_dir = Path(out_dir)
    atomic_write_text(out_dir / "delay_sweep.json", json.dumps(sweep.to_dict(), indent=2) + "\n")
    figure = delay_sweep_figure(sweep)
    return save_figure(figure, out_dir / "delay_sweep.png")


def delay_sweep_figure(sweep: DelaySweep) -> Any:
    """ITAE against delay [ms] per controller (log scale; gaps and crosses: diverged), the
    predicted unstable delay of the linearised loop as a dashed line, the first divergence
    of each controller, when and why, in the caption."""
    from .names import label
    from .plots import line_figure

    # The title names the figure; when and why each controller first diverged is detail,
    # in the caption (one paragraph per controller).
    notes = []
    for name in sweep.itae:
        first = sweep.first_divergence(name)
        if first is not None:
            notes.append(f"{label(name, sweep.labels)} from {first[0]:g} ms: {first[1]}")
    return line_figure(
        sweep.delays_ms,
        {label(name, sweep.labels): values for name, values in sweep.itae.items()},
        xlabel="sensor-to-actuator delay [ms]",
        ylabel="ITAE (aggregate)",
        title=f"{sweep.experiment}: ITAE against delay (gaps: diverged)",
        logy=True,
        notes=notes,
        marks={
            label(name, sweep.labels): value
            for name, value in sweep.predicted_ms.items()
            if value is not None
        },
        mark="predicted unstable (linearised)",
    )


# ---------------------------------------------------------------------------- Monte Carlo

#: Significant digits of the metrics written to the per-sample table: enough for any use,
#: and few enough that the table does not depend on how runs were batched (vectorised
#: reductions may round the last bit differently for different batch sizes).
TABLE_DIGITS = 12
METRIC_KEYS = ("itae", "ise", "iae", "rmse")
#: Diverged samples listed (sample, time, reason) in a Monte Carlo summary, per controller.
DIVERGED_EXAMPLES = 5


@dataclass(frozen=True)
class MonteCarloTask:
    """One batch of samples, self-contained so that any worker can run it: each sample's
    parameter values and drawn event values (``varied``, by range key)."""

    experiment: PortableExperiment
    samples: tuple[int, ...]
    values: tuple[dict[str, float], ...]
    varied: tuple[dict[str, float], ...]
    draws: PlantDraws


def _run_montecarlo_batch(task: MonteCarloTask) -> list[dict[str, Any]]:
    from .experiments import batch_metrics, drawn_plants, run_on_plants

    setup = task.experiment.setup()
    varied = task.varied
    plants, events = drawn_plants(setup, task.draws, task.values, varied)
    steps = setup.step_instants
    rows: list[dict[str, Any]] = [
        {"sample": sample, **values, **drawn}
        for sample, values, drawn in zip(task.samples, task.values, varied, strict=True)
    ]
    aggregation = setup.config.aggregation
    for name in setup.controller_names:
        batch = run_on_plants(setup, name, plants, samples=task.samples, events=events)
        for row, metrics in zip(rows, batch_metrics(batch, aggregation), strict=True):
            # A diverged run's indices are not a result: empty cells (null).
            for key in METRIC_KEYS:
                row[f"{name}.{key}"] = _digits(metrics.index(key))
            for joint, values in enumerate(metrics.joints, start=1):
                if steps is not None:
                    settling, overshoot = values.settling_time_s, values.overshoot_pct
                    if metrics.diverged:
                        settling = overshoot = None
                    row[f"{name}.q{joint}.settling_time_s"] = _digits(settling)
                    row[f"{name}.q{joint}.overshoot_pct"] = _digits(overshoot)
            row[f"{name}.diverged"] = metrics.diverged
            row[f"{name}.diverged_at"] = _digits(metrics.diverged_at)
            row[f"{name}.reason"] = metrics.reason
    return rows


def _digits(value: float | None) -> float | None:
    return None if value is None else float(f"{value:.{TABLE_DIGITS}g}")


@dataclass
class MonteCarlo:
    """A Monte Carlo sweep's table and summary."""

    experiment: str
    count: int
    fraction: float
    seed: int
    controllers: list[str]
    rows: list[dict[str, Any]]
    #: Display names by controller key (:meth:`Experiment.labels`; missing: the built-in
    #: name or the key).
    labels: dict[str, str] = field(default_factory=dict)
    #: What else was drawn: ``perturb_only`` and the event ranges (:meth:`PlantDraws.to_dict`).
    draws: dict[str, Any] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return np.array([np.nan if row[name] is None else float(row[name]) for row in self.rows])

    def summary(self) -> dict[str, Any]:
        """Median and 5th/95th percentiles of each metric and improvement, divergences."""
        out: dict[str, Any] = {
            "experiment": self.experiment,
            "count": self.count,
            "perturbation": self.fraction,
            "seed": self.seed,
            **self.draws,
            "controllers": {},
            "improvement_pct": {},
        }
        for name in self.controllers:
            diverged = self.column(f"{name}.diverged").astype(bool)
            entry: dict[str, Any] = {
                "runs": len(self.rows),
                "diverged": int(diverged.sum()),
                "diverged_samples": [
                    {
                        "sample": row["sample"],
                        "diverged_at": row.get(f"{name}.diverged_at"),
                        "reason": row.get(f"{name}.reason"),
                    }
                    for row in self.rows
                    if row[f"{name}.diverged"]
                ][:DIVERGED_EXAMPLES],
            }
            for key in METRIC_KEYS:
                entry[key] = _percentiles(self.column(f"{name}.{key}")[~diverged])
            out["controllers"][name] = entry
        base = self.controllers[0]
        for name in self.controllers[1:]:
            ok = ~(
                self.column(f"{base}.diverged").astype(bool)
                | self.column(f"{name}.diverged").astype(bool)
            )
            entry = {"plants": int(ok.sum())}
            for key in METRIC_KEYS:
                before, after = self.column(f"{base}.{key}")[ok], self.column(f"{name}.{key}")[ok]
                gain = 100.0 * (before - after) / before
                entry[key] = {
                    **_percentiles(gain),
                    "fraction_better": float(np.mean(after < before)) if after.size else None,
                }
            out["improvement_pct"][name] = entry
        return out


def _percentiles(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {"median": None, "p5": None, "p95": None}
    p5, median, p95 = np.percentile(values, [5, 50, 95])
    return {"median": float(median), "p5": float(p5), "p95": float(p95)}


def montecarlo(
    experiment: Setup | Experiment,
    *,
    count: int,
    fraction: float,
    seed: int,
    out_dir: str | Path,
    executor: Any = None,
    batch_size: int = 64,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[int], None] | None = None,
    perturb_only: Sequence[str] | None = None,
    vary: Sequence[EventRange] = (),
) -> MonteCarlo:
    """Run every controller on ``count`` randomly perturbed plants; write the table.

    Each plant perturbs every inertial parameter, link length (joint origin) and damping of
    the experiment's plant uniformly by up to ±``fraction`` (the URDF tool's sampler, which
    keeps inertias physical), or only those matching ``perturb_only`` (fnmatch globs over the
    flat names; default: the file's ``[montecarlo] perturb_only``), and draws the event
    parameters of ``vary`` (and the file's ``[montecarlo] vary``) uniformly in their ranges
    (:func:`~pdrbf_pin.experiments.plant_draws`; ``fraction`` 0: the events only). Sample i
    draws from its own seed, spawned from ``seed``: the table (a column per parameter and
    varied event parameter) depends on neither the batching nor the executor.

    ``out_dir/samples.csv`` grows as batches finish (an interrupted sweep keeps them; pass
    ``resume=True`` to run only the missing samples); at the end it is rewritten in sample
    order, with ``summary.json``, ``summary.md`` and ``improvement.png`` beside it.

    ``out_dir/sweep.json``, written when the sweep starts, records what the table is made of
    (the resolved experiment and the plant's parameters, by content hash; the perturbation,
    seed, count and controllers): a resume with other settings is refused, naming what
    differs (a larger ``count`` extends the sweep). A new sweep goes into a new or empty
    folder; one that would replace an earlier output is built aside and put in place when it
    is complete (see :func:`pdrbf_pin._io.results_directory`; ``force`` as there).

    Raises:
        OutputExistsError: ``out_dir`` holds a table (without ``resume``) or other data.
        OutputConflictError: ``out_dir`` holds files changed since the toolkit wrote them
            (with ``resume`` too), or a user's entry the sweep would replace.
        OutputError: a resume with other settings, or an unwritable ``out_dir``.
        ExecutorError: the executor failed (the samples finished so far are kept).
    """
    if count < 1:
        raise ConfigError(f"expected at least 1 sample, got {count}", field="count", value=count)
    if batch_size < 1:
        raise ConfigError(
            f"expected a batch size >= 1, got {batch_size}", field="batch_size", value=batch_size
        )
    setup = as_setup(experiment)
    portable_setup(setup, "a Monte Carlo sweep")  # refused before any folder is made
    draws = plant_draws(setup, fraction, perturb_only=perturb_only, vary=vary)
    final_dir = Path(out_dir)
    record = _sweep_record(setup, count=count, fraction=fraction, seed=seed, draws=draws)
    with _sweep_directory(final_dir, record, resume=resume, force=force) as out_dir:
        return _montecarlo(
            setup, record, draws, out_dir, final_dir, executor, batch_size, progress
        )


def _montecarlo(
    setup: Setup,
    record: dict[str, Any],
    draws: PlantDraws,
    out_dir: Path,
    final_dir: Path,
    executor: Any,
    batch_size: int,
    progress: Callable[[int], None] | None,
) -> MonteCarlo:
    """The sweep of :func:`montecarlo`, in the folder ``out_dir`` (``final_dir`` or a new
    folder beside it)."""
    import csv

    from .executors import ExecutorError, SerialExecutor

    count, fraction, seed = record["count"], record["perturbation"], record["seed"]
    table = out_dir / "samples.csv"
    original = setup.plant.parameters()
    seeds = np.random.SeedSequence(seed).spawn(count)
    drawn = [draws.draw(original, s) for s in seeds]
    values = [parameters for parameters, _ in drawn]
    varied = [events for _, events in drawn]
    done: dict[int, dict[str, Any]] = {}
    if table.exists():
        with table.open(newline="") as stream:
            for row in csv.DictReader(stream):
                done[int(row["sample"])] = row
    todo = [i for i in range(count) if i not in done]
    portable = portable_setup(setup, "a Monte Carlo sweep")
    tasks = [
        MonteCarloTask(
            portable,
            tuple(ids),
            tuple(values[i] for i in ids),
            tuple(varied[i] for i in ids),
            draws,
        )
        for ids in (todo[i : i + batch_size] for i in range(0, len(todo), batch_size))
    ]
    executor = executor or SerialExecutor()
    rows: dict[int, dict[str, Any]] = {}
    writer: Any = None
    with writing(table):
        stream = table.open("a", newline="")
    try:
        with stream:
            for _, batch_rows in executor.map_unordered(_run_montecarlo_batch, tasks):
                with writing(table):
                    if writer is None:
                        writer = csv.DictWriter(
                            stream, fieldnames=list(batch_rows[0]), lineterminator="\n"
                        )
                        if not done:
                            writer.writeheader()
                    writer.writerows(batch_rows)
                    stream.flush()
                rows.update({row["sample"]: row for row in batch_rows})
                if progress is not None:
                    progress(len(batch_rows))
    except ExecutorError as exc:
        if out_dir != final_dir:  # a replacement built aside: nothing to resume
            raise
        kept = len(done) + len(rows)
        raise ExecutorError(
            f"{exc.message}; the {kept} finished samples of {count} are kept in samples.csv: "
            "resume the sweep to complete it",
            source=final_dir,
            field=exc.field,
        ) from exc
    all_rows = [_parsed(done[i]) if i in done else rows[i] for i in range(count)]
    result = MonteCarlo(
        setup.name,
        count,
        fraction,
        seed,
        list(setup.controller_names),
        all_rows,
        setup.experiment.labels(),
        draws.to_dict(),
    )
    _write_montecarlo(result, out_dir)
    return result


#: What a Monte Carlo results directory holds (its marker lists them from the start).
MONTECARLO_FILES = ("samples.csv", "sweep.json", "summary.json", "summary.md", "improvement.png")


def _digest(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode("utf-8")).hexdigest()


def setup_digests(setup: Setup) -> dict[str, str]:
    """What a run of ``setup`` is made of, by content: ``experiment_sha256`` (the resolved
    experiment, overrides and controllers included), ``plant_sha256`` (the plant's and
    the nominal model's parameters: an edited URDF changes it) and ``kernels``, the
    dynamics it runs on here (``"generated"`` or ``"numeric"``: they agree to round-off,
    not bit for bit, so a resumed table must not mix them)."""
    plants = {"plant": setup.plant.parameters(), "nominal": setup.nominal.parameters()}
    return {
        "experiment_sha256": _digest(setup.experiment.to_dict()),
        "plant_sha256": _digest(plants),
        "kernels": dynamics_path(setup.plant.model),
    }


def _sweep_record(
    setup: Setup, *, count: int, fraction: float, seed: int, draws: PlantDraws
) -> dict[str, Any]:
    """What a Monte Carlo table is made of (``sweep.json``)."""
    experiment = setup.experiment.to_dict()
    return {
        "command": "sweep montecarlo",
        "version": toolkit_version(),
        "experiment": setup.name,
        **setup_digests(setup),
        "perturbation": fraction,
        **draws.to_dict(),
        "seed": seed,
        "count": count,
        "controllers": list(setup.controller_names),
        "resolved_experiment": experiment,
    }


@contextlib.contextmanager
def _sweep_directory(
    out_dir: Path, record: dict[str, Any], *, resume: bool, force: bool
) -> Iterator[Path]:
    """The folder a sweep writes: ``out_dir`` itself (new, empty, or resumed), else a new
    folder beside it that replaces it when the sweep is complete; ``sweep.json`` is written
    when the sweep starts."""
    where = _sweep_target(out_dir, record, resume=resume, force=force)
    with growing_directory(
        out_dir, "sweep montecarlo", MONTECARLO_FILES, in_place=where == "in place", force=force
    ) as directory:
        atomic_write_text(directory / "sweep.json", json.dumps(record, indent=2) + "\n")
        yield directory


def _sweep_target(out_dir: Path, record: dict[str, Any], *, resume: bool, force: bool) -> str:
    """Where a sweep writes: ``"in place"`` (a new or empty folder, or a resumed sweep) or
    ``"aside"`` (a replacement, built beside); refuses what :func:`montecarlo` refuses."""
    table = out_dir / "samples.csv"
    # Neither a resume (it rewrites the sweep's files in place) nor a new sweep replaces a
    # file changed since a complete sweep recorded its digests; said first, since neither
    # --resume nor --force would help.
    check_unchanged(out_dir)
    if resume and table.exists():
        _check_resume(out_dir, record)
        return "in place"
    if table.exists() and not force:
        raise OutputExistsError(
            "already holds samples.csv; pass --resume to complete that sweep (or --force to "
            "replace it), or choose another --out",
            source=out_dir,
        )
    if check_output(out_dir, force=force).state in ("absent", "empty"):
        return "in place"
    return "aside"


def check_montecarlo_target(
    experiment: Setup | Experiment,
    *,
    count: int,
    fraction: float,
    seed: int,
    out_dir: str | Path,
    resume: bool = False,
    force: bool = False,
    perturb_only: Sequence[str] | None = None,
    vary: Sequence[EventRange] = (),
) -> None:
    """Raise what :func:`montecarlo` would raise about ``out_dir`` (an existing table, other
    settings on resume, data the toolkit did not write) or its draws, before anything runs."""
    setup = as_setup(experiment)
    draws = plant_draws(setup, fraction, perturb_only=perturb_only, vary=vary)
    record = _sweep_record(setup, count=count, fraction=fraction, seed=seed, draws=draws)
    _sweep_target(Path(out_dir), record, resume=resume, force=force)


def _check_resume(out_dir: Path, record: dict[str, Any]) -> None:
    """Refuse to resume a table made with other settings than ``record``'s."""
    try:
        previous = json.loads((out_dir / "sweep.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise OutputError(
            "cannot resume: no sweep.json says how its samples.csv was made; start the sweep "
            "in another folder",
            source=out_dir,
        ) from None
    except (OSError, ValueError) as exc:
        raise OutputError(f"cannot resume: unreadable sweep.json ({exc})", source=out_dir) from exc
    if not isinstance(previous, dict):
        raise OutputError("cannot resume: unreadable sweep.json", source=out_dir)
    differences = []
    before, now = list(previous.get("controllers", [])), record["controllers"]
    if before != now:
        differences.append(f"controllers {', '.join(before)} in the sweep, {', '.join(now)} now")
    if previous.get("experiment_sha256") != record["experiment_sha256"]:
        keys = _differing_keys(
            previous.get("resolved_experiment", {}), record["resolved_experiment"]
        )
        keys = [key for key in keys if not key.startswith("controllers.") or before == now]
        if keys or before == now:
            differences.append(
                "experiment differs"
                + (f" at {_listing_changes(keys, previous, record)}" if keys else "")
            )
    if previous.get("plant_sha256") != record["plant_sha256"]:
        differences.append("the plant's parameters differ (its URDF changed)")
    if previous.get("kernels", record["kernels"]) != record["kernels"]:
        differences.append(
            f"dynamics {previous.get('kernels')} in the sweep, {record['kernels']} now "
            "(PDRBF_KERNELS)"
        )
    if previous.get("perturbation") != record["perturbation"]:
        differences.append(
            f"perturbation ±{100 * float(previous.get('perturbation', 0)):g} % in the sweep, "
            f"±{100 * record['perturbation']:g} % now"
        )
    for key, what in (("perturb_only", "perturb_only"), ("vary", "varied event ranges")):
        old, new = previous.get(key) or None, record[key] or None
        if old != new:
            differences.append(f"{what} {json.dumps(old)} in the sweep, {json.dumps(new)} now")
    if previous.get("seed") != record["seed"]:
        differences.append(f"seed {previous.get('seed')} in the sweep, {record['seed']} now")
    if int(previous.get("count", 0)) > record["count"]:
        differences.append(
            f"count {previous.get('count')} in the sweep, {record['count']} now (a count may "
            "only grow)"
        )
    if differences:
        raise OutputError("cannot resume: " + "; ".join(differences), source=out_dir)


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict) and data:
        out: dict[str, Any] = {}
        for key, value in data.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): data}


def _differing_keys(before: Any, now: Any) -> list[str]:
    old, new = _flat(before), _flat(now)
    return sorted(key for key in old.keys() | new.keys() if old.get(key) != new.get(key))


def _listing_changes(keys: list[str], previous: dict[str, Any], record: dict[str, Any]) -> str:
    old, new = _flat(previous.get("resolved_experiment", {})), _flat(record["resolved_experiment"])

    def shown(value: Any) -> str:
        text = "(none)" if value is None else json.dumps(value)
        return text if len(text) <= 40 else text[:37] + "..."

    return listing(
        [f"{key} ({shown(old.get(key))} in the sweep, {shown(new.get(key))} now)" for key in keys]
    )


def _parsed(row: dict[str, str]) -> dict[str, Any]:
    """A row read back from the CSV, typed as it was written."""
    out: dict[str, Any] = {}
    for key, text in row.items():
        if key == "sample":
            out[key] = int(text)
        elif key.endswith(".diverged"):
            out[key] = text == "True"
        elif key.endswith(".reason"):
            out[key] = text or None
        else:
            out[key] = None if text == "" else float(text)
    return out


def _write_montecarlo(result: MonteCarlo, out_dir: Path) -> None:
    import csv
    import io
    import json

    from ._io import atomic_write_text
    from .plots import save_figure

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(result.rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(result.rows)
    atomic_write_text(out_dir / "samples.csv", buffer.getvalue())
    summary = result.summary()
    atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out_dir / "summary.md", montecarlo_markdown(summary))
    if len(result.controllers) > 1:
        save_figure(improvement_figure(result), out_dir / "improvement.png")


def improvement_figure(result: MonteCarlo) -> Any:
    """Histograms of each controller's ITAE improvement [%] over the first one, per plant
    (needs at least two controllers); the divergences, by controller, in the caption."""
    from .names import label
    from .plots import histogram_figure

    base = result.controllers[0]
    series = {}
    for name in result.controllers[1:]:
        before, after = result.column(f"{base}.itae"), result.column(f"{name}.itae")
        series[label(name, result.labels)] = 100.0 * (before - after) / before
    title = f"{result.experiment}: {result.count} plants, ±{100 * result.fraction:g} %"
    counts = {
        name: int(result.column(f"{name}.diverged").astype(bool).sum())
        for name in result.controllers
    }
    notes = []
    if any(counts.values()):
        diverged = ", ".join(
            f"{label(name, result.labels)} {count}" for name, count in counts.items() if count
        )
        notes.append(f"diverged (left out): {diverged} of {result.count} plants")
    xlabel = f"ITAE improvement over {label(base, result.labels)} [%]"
    return histogram_figure(series, xlabel=xlabel, title=title, notes=notes)


def montecarlo_markdown(summary: dict[str, Any]) -> str:
    """The summary as a short Markdown report."""

    def fmt(stats: dict[str, float | None]) -> str:
        if stats["median"] is None:
            return "–"
        return f"{stats['median']:.4g} [{stats['p5']:.4g}, {stats['p95']:.4g}]"

    from .metrics import divergence_note

    count = summary["count"]
    lines = [
        f"# Monte Carlo: {summary['experiment']}",
        "",
        f"{count} plants, {_drawn_text(summary)} (seed {summary['seed']}). "
        "Values: median [5th, 95th percentile] over the runs that did not diverge (a "
        "diverged run has no indices).",
        "",
        "| controller | diverged | ITAE | ISE | IAE | RMSE |",
        "|---|---:|---|---|---|---|",
    ]
    for name, entry in summary["controllers"].items():
        cells = " | ".join(fmt(entry[key]) for key in METRIC_KEYS)
        lines.append(f"| {name} | {entry['diverged']} of {count} | {cells} |")
    for name, entry in summary["controllers"].items():
        examples = entry.get("diverged_samples", [])
        if not entry["diverged"]:
            continue
        shown = "; ".join(
            f"sample {item['sample']} {divergence_note(item['diverged_at'], item['reason'])}"
            for item in examples
        )
        more = f" (first {len(examples)})" if entry["diverged"] > len(examples) else ""
        lines += ["", f"{name} diverged on {entry['diverged']} of {count} plants{more}: {shown}."]
    for name, entry in summary["improvement_pct"].items():
        plants = entry.get("plants", count)
        lines += [
            "",
            f"Improvement of {name} over {next(iter(summary['controllers']))} [%], on the "
            f"{plants} plants where neither diverged:",
            "",
            "| index | median [p5, p95] | share of plants where better |",
            "|---|---|---:|",
        ]
        for key in METRIC_KEYS:
            fraction = entry[key]["fraction_better"]
            better = "–" if fraction is None else f"{100 * fraction:.1f} %"
            lines.append(f"| {key.upper()} | {fmt(entry[key])} | {better} |")
    return "\n".join(lines) + "\n"


def _drawn_text(summary: dict[str, Any]) -> str:
    """What each plant drew, in words (the summary's first sentence)."""
    fraction, only = summary["perturbation"], summary.get("perturb_only")
    parts = []
    if fraction > 0.0:
        which = (
            f"the parameters matching {', '.join(only)}"
            if only
            else "every inertial parameter, link length and damping"
        )
        parts.append(f"{which} drawn uniformly within ±{100 * fraction:g} %")
    parts += [
        f"{key} uniform in [{low:g}, {high:g}]"
        for key, (low, high) in (summary.get("vary") or {}).items()
    ]
    return "; ".join(parts)
