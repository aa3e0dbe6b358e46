"""Sweeps: many runs of one experiment with one setting varied.

Delay sweep (the paper's future work): a sensor-to-actuator delay of k control samples, for
k·T_c from 0 to a maximum, for every controller of the file. A controller *tolerates* a delay
when its run does not diverge and its aggregate ITAE stays within ``threshold`` × its
delay-free ITAE; its margin is the largest delay below the first one it does not tolerate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controllers import ContinuousController
from .errors import ConfigError
from .executors import Executor
from .experiments import Experiment, Setup, as_setup, run_experiments


@dataclass
class DelaySweep:
    """ITAE against delay per controller (NaN where a run diverged)."""

    experiment: str
    delays_ms: np.ndarray
    itae: dict[str, np.ndarray] = field(default_factory=dict)
    diverged: dict[str, np.ndarray] = field(default_factory=dict)
    threshold: float = 2.0
    skipped: dict[str, str] = field(default_factory=dict)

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
                    "margin_ms": self.margin_ms(name),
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
    for name, value in (("--max-ms", max_ms), ("--step-ms", step_ms)):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"expected a delay >= 0 ms, got {value:g}", field=name)
    if step_ms <= 0:
        raise ConfigError(f"expected a step > 0 ms, got {step_ms:g}", field="--step-ms")
    if not (math.isfinite(threshold) and threshold >= 1.0):
        raise ConfigError(f"expected a threshold >= 1, got {threshold:g}", field="--threshold")
    ratio = step_ms / period_ms
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"the step {step_ms:g} ms is not a whole number of control periods ({period_ms:g} ms)",
            field="--step-ms",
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
        setup.name, np.array(samples) * period_ms, threshold=threshold, skipped=skipped
    )
    for name in kept:
        sweep.itae[name] = np.array(
            [
                math.nan
                if run.runs[name].result.diverged
                else run.runs[name].metrics.aggregate.itae
                for run in runs
            ]
        )
        sweep.diverged[name] = np.array([run.runs[name].result.diverged for run in runs])
    return sweep


def save_delay_sweep(sweep: DelaySweep, out_dir: str | Path) -> Path:
    """``delay_sweep.json`` and ``delay_sweep.png`` (ITAE against delay) in ``out_dir``."""
    import json

    from ._io import atomic_write_text
    from .plots import line_figure, save_figure

    out_dir = Path(out_dir)
    atomic_write_text(out_dir / "delay_sweep.json", json.dumps(sweep.to_dict(), indent=2) + "\n")
    figure = line_figure(
        sweep.delays_ms,
        sweep.itae,
        xlabel="sensor-to-actuator delay [ms]",
        ylabel="ITAE (aggregate)",
        title=f"{sweep.experiment}: ITAE against delay (gaps: diverged)",
        logy=True,
    )
    return save_figure(figure, out_dir / "delay_sweep.png")


# ---------------------------------------------------------------------------- Monte Carlo

#: Significant digits of the metrics written to the per-sample table: enough for any use,
#: and few enough that the table does not depend on how runs were batched (vectorised
#: reductions may round the last bit differently for different batch sizes).
TABLE_DIGITS = 12
METRIC_KEYS = ("itae", "ise", "iae", "rmse")


@dataclass(frozen=True)
class MonteCarloTask:
    """One batch of samples, self-contained so that any worker can run it."""

    experiment: dict[str, Any]
    source: str | None
    samples: tuple[int, ...]
    values: tuple[dict[str, float], ...]


def _run_montecarlo_batch(task: MonteCarloTask) -> list[dict[str, Any]]:
    from .experiments import run_on_plants

    setup = Experiment.from_dict(
        task.experiment, source=Path(task.source) if task.source else None
    ).build()
    plants = [setup.plant.perturbed(dict(values)) for values in task.values]
    steps = setup.step_instants
    rows: list[dict[str, Any]] = [
        {"sample": sample, **values}
        for sample, values in zip(task.samples, task.values, strict=True)
    ]
    aggregation = setup.config.aggregation
    for name in setup.controller_names:
        batch = run_on_plants(setup, name, plants)
        for row, metrics, diverged in zip(
            rows, batch.metrics(aggregation=aggregation), batch.diverged, strict=True
        ):
            for key in METRIC_KEYS:
                row[f"{name}.{key}"] = _digits(getattr(metrics.aggregate, key))
            for joint, values in enumerate(metrics.joints, start=1):
                if steps is not None:
                    row[f"{name}.q{joint}.settling_time_s"] = _digits(values.settling_time_s)
                    row[f"{name}.q{joint}.overshoot_pct"] = _digits(values.overshoot_pct)
            row[f"{name}.diverged"] = bool(diverged)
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

    def column(self, name: str) -> np.ndarray:
        return np.array([np.nan if row[name] is None else float(row[name]) for row in self.rows])

    def summary(self) -> dict[str, Any]:
        """Median and 5th/95th percentiles of each metric and improvement, divergences."""
        out: dict[str, Any] = {
            "experiment": self.experiment,
            "count": self.count,
            "perturbation": self.fraction,
            "seed": self.seed,
            "controllers": {},
            "improvement_pct": {},
        }
        for name in self.controllers:
            diverged = self.column(f"{name}.diverged").astype(bool)
            entry: dict[str, Any] = {"diverged": int(diverged.sum())}
            for key in METRIC_KEYS:
                entry[key] = _percentiles(self.column(f"{name}.{key}")[~diverged])
            out["controllers"][name] = entry
        base = self.controllers[0]
        for name in self.controllers[1:]:
            ok = ~(
                self.column(f"{base}.diverged").astype(bool)
                | self.column(f"{name}.diverged").astype(bool)
            )
            entry = {}
            for key in METRIC_KEYS:
                before, after = self.column(f"{base}.{key}")[ok], self.column(f"{name}.{key}")[ok]
                gain = 100.0 * (before - after) / before
                entry[key] = {
                    **_percentiles(gain),
                    "fraction_better": float(np.mean(after < before)),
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
    progress: Callable[[int], None] | None = None,
) -> MonteCarlo:
    """Run every controller on ``count`` randomly perturbed plants; write the table.

    Each plant perturbs every inertial parameter, link length (joint origin) and damping of
    the experiment's plant uniformly by up to ±``fraction`` (the URDF tool's sampler, which
    keeps inertias physical). Sample i draws from its own seed, spawned from ``seed``: the
    table depends on neither the batching nor the executor.

    ``out_dir/samples.csv`` grows as batches finish (an interrupted sweep keeps them; pass
    ``resume=True`` to run only the missing samples); at the end it is rewritten in sample
    order, with ``summary.json``, ``summary.md`` and ``improvement.png`` beside it.
    """
    import csv

    from .executors import SerialExecutor
    from .urdf_tools import RandomPerturbation

    if count < 1:
        raise ConfigError(f"expected at least 1 sample, got {count}", field="--count")
    if not 0.0 < fraction < 1.0:
        raise ConfigError(f"expected a fraction in (0, 1), got {fraction:g}", field="--perturb")
    if batch_size < 1:
        raise ConfigError(f"expected a batch size >= 1, got {batch_size}", field="--batch-size")
    setup = as_setup(experiment)
    out_dir = Path(out_dir)
    table = out_dir / "samples.csv"
    if table.exists() and not resume:
        raise ConfigError(
            "already holds samples.csv; pass --resume or another --out", source=out_dir
        )
    original = setup.plant.parameters()
    sampler = RandomPerturbation(fraction, include_lengths=True)
    seeds = np.random.SeedSequence(seed).spawn(count)
    values = [sampler.sample(original, np.random.default_rng(s)) for s in seeds]
    done: dict[int, dict[str, Any]] = {}
    if table.exists():
        with table.open(newline="") as stream:
            for row in csv.DictReader(stream):
                done[int(row["sample"])] = row
    todo = [i for i in range(count) if i not in done]
    raw, source = setup.experiment.to_dict(), str(setup.source) if setup.source else None
    tasks = [
        MonteCarloTask(raw, source, tuple(ids), tuple(values[i] for i in ids))
        for ids in (todo[i : i + batch_size] for i in range(0, len(todo), batch_size))
    ]
    out_dir.mkdir(parents=True, exist_ok=True)
    executor = executor or SerialExecutor()
    rows: dict[int, dict[str, Any]] = {}
    writer: Any = None
    with table.open("a", newline="") as stream:
        for _, batch_rows in executor.map_unordered(_run_montecarlo_batch, tasks):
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
    all_rows = [_parsed(done[i]) if i in done else rows[i] for i in range(count)]
    result = MonteCarlo(setup.name, count, fraction, seed, list(setup.controller_names), all_rows)
    _write_montecarlo(result, out_dir)
    return result


def _parsed(row: dict[str, str]) -> dict[str, Any]:
    """A row read back from the CSV, typed as it was written."""
    out: dict[str, Any] = {}
    for key, text in row.items():
        if key == "sample":
            out[key] = int(text)
        elif key.endswith(".diverged"):
            out[key] = text == "True"
        else:
            out[key] = None if text == "" else float(text)
    return out


def _write_montecarlo(result: MonteCarlo, out_dir: Path) -> None:
    import csv
    import io
    import json

    from ._io import atomic_write_text
    from .plots import histogram_figure, save_figure

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(result.rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(result.rows)
    atomic_write_text(out_dir / "samples.csv", buffer.getvalue())
    summary = result.summary()
    atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out_dir / "summary.md", montecarlo_markdown(summary))
    if len(result.controllers) > 1:
        base = result.controllers[0]
        series = {}
        for name in result.controllers[1:]:
            before, after = result.column(f"{base}.itae"), result.column(f"{name}.itae")
            series[name] = 100.0 * (before - after) / before
        figure = histogram_figure(
            series,
            xlabel=f"ITAE improvement over {base} [%]",
            title=f"{result.experiment}: {result.count} plants, ±{100 * result.fraction:g} %",
        )
        save_figure(figure, out_dir / "improvement.png")


def montecarlo_markdown(summary: dict[str, Any]) -> str:
    """The summary as a short Markdown report."""

    def fmt(stats: dict[str, float | None]) -> str:
        if stats["median"] is None:
            return "–"
        return f"{stats['median']:.4g} [{stats['p5']:.4g}, {stats['p95']:.4g}]"

    lines = [
        f"# Monte Carlo: {summary['experiment']}",
        "",
        f"{summary['count']} plants, every inertial parameter, link length and damping drawn "
        f"uniformly within ±{100 * summary['perturbation']:g} % (seed {summary['seed']}). "
        "Values: median [5th, 95th percentile] over the runs that did not diverge.",
        "",
        "| controller | diverged | ITAE | ISE | IAE | RMSE |",
        "|---|---:|---|---|---|---|",
    ]
    for name, entry in summary["controllers"].items():
        cells = " | ".join(fmt(entry[key]) for key in METRIC_KEYS)
        lines.append(f"| {name} | {entry['diverged']} | {cells} |")
    for name, entry in summary["improvement_pct"].items():
        lines += [
            "",
            f"Improvement of {name} over {next(iter(summary['controllers']))} [%]:",
            "",
            "| index | median [p5, p95] | share of plants where better |",
            "|---|---|---:|",
        ]
        for key in METRIC_KEYS:
            better = 100 * entry[key]["fraction_better"]
            lines.append(f"| {key.upper()} | {fmt(entry[key])} | {better:.1f} % |")
    return "\n".join(lines) + "\n"
