"""Results directories side by side (``pdrbf compare``) and their figures redrawn (``pdrbf plot``).

:func:`compare_results` reads the ``metrics.json`` of several results directories written by
``pdrbf run`` (or by ``pdrbf reproduce``, one per test) and puts each controller's aggregate
indices side by side, with the relative difference of each directory to the first,
100·(X − first)/first [%] (positive: a larger error index than the first). A diverged run
is not a result: it has no numbers, and shows as ``diverged at t = … s`` with its reason.
Directories whose runs are not comparable (another duration or aggregation, so that ITAE and
ISE mean something else) are named in :attr:`Comparison.notes`.

:func:`plot_results` redraws a results directory's figures from its saved trajectories (the
figures of ``pdrbf run``), each written atomically.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._io import atomic_write_text, read_marker, record_written, results_directory
from .errors import ConfigError, MissingResultsError, ResultsError
from .metrics import divergence_note

#: The aggregate indices compared, in order, and how they are printed.
INDICES = ("itae", "ise", "iae", "rmse")
INDEX_NAMES = {"itae": "ITAE", "ise": "ISE", "iae": "IAE", "rmse": "RMSE"}


@dataclass(frozen=True)
class RunEntry:
    """One controller's aggregate indices in one results directory.

    Attributes:
        aggregate: Index → value (``None`` for a diverged run: not a result).
        diverged: Whether the run diverged; ``diverged_at`` [s] and ``reason`` say when, why.
    """

    aggregate: Mapping[str, float | None]
    diverged: bool = False
    diverged_at: float | None = None
    reason: str | None = None

    @property
    def note(self) -> str | None:
        """``diverged at t = … s (reason)`` for a diverged run, else ``None``."""
        return divergence_note(self.diverged_at, self.reason) if self.diverged else None

    @property
    def short_note(self) -> str | None:
        """``diverged at t = … s`` (without the reason), else ``None``."""
        if not self.diverged:
            return None
        when = "?" if self.diverged_at is None else f"{self.diverged_at:.4g}"
        return f"diverged at t = {when} s"


@dataclass(frozen=True)
class ResultsEntry:
    """One results directory as compared.

    Attributes:
        directory: Where it is.
        label: Its column heading (its folder's name, or its path where names repeat).
        experiment: The experiment's name.
        duration: The runs' length [s].
        aggregation: How per-joint indices were combined (``sum``, ``mean``, ``norm``).
        runs: Controller name → its indices, in the file's order.
    """

    directory: Path
    label: str
    experiment: str
    duration: float | None
    aggregation: str | None
    runs: Mapping[str, RunEntry]


@dataclass(frozen=True)
class Comparison:
    """Several results directories' aggregate indices, side by side (the first is the base).

    Attributes:
        entries: The directories, in the order given.
        controllers: Every controller name found, in order of first appearance.
        notes: Why some numbers are not comparable (other durations or aggregations).
    """

    entries: tuple[ResultsEntry, ...]
    controllers: tuple[str, ...]
    notes: tuple[str, ...] = field(default=())

    def value(self, entry: int, controller: str, index: str) -> float | None:
        """The index of ``controller`` in directory ``entry`` (``None``: absent or diverged)."""
        run = self.entries[entry].runs.get(controller)
        return None if run is None else run.aggregate.get(index)

    def relative_pct(self, entry: int, controller: str, index: str) -> float | None:
        """100·(X − first)/first [%] for directory ``entry``; ``None`` where either value is
        missing (absent, diverged) or the first is zero."""
        base, value = self.value(0, controller, index), self.value(entry, controller, index)
        if base is None or value is None or base == 0.0:
            return None
        return 100.0 * (value - base) / base

    def cell(self, entry: int, controller: str, index: str) -> str:
        """What the table shows: ``0.1234``, ``0.1300 (+5.35 %)``, ``diverged at t = … s``
        or ``absent``."""
        run = self.entries[entry].runs.get(controller)
        if run is None:
            return "absent"
        if run.diverged:
            return run.short_note or "diverged"
        value = run.aggregate.get(index)
        if value is None:
            return "-"
        text = f"{value:.4g}"
        relative = self.relative_pct(entry, controller, index) if entry else None
        if relative is not None:
            text += f" ({relative:+.2f} %)"
        elif entry and self.value(0, controller, index) is None:
            text += " (no base)"
        return text

    def rows(self) -> list[list[str]]:
        """The table, header first: controller, index, then one column per directory."""
        header = ["controller", "index", *(entry.label for entry in self.entries)]
        rows = [header]
        for controller in self.controllers:
            for position, index in enumerate(INDICES):
                rows.append(
                    [
                        controller if position == 0 else "",
                        INDEX_NAMES[index],
                        *(self.cell(i, controller, index) for i in range(len(self.entries))),
                    ]
                )
        return rows

    def footnotes(self) -> list[str]:
        """The directories (label: path, experiment), why runs diverged, and the notes."""
        lines = [
            f"{entry.label}: {entry.directory} (experiment {entry.experiment}"
            + (f", {entry.duration:g} s" if entry.duration is not None else "")
            + (f", {entry.aggregation} over joints" if entry.aggregation else "")
            + ")"
            for entry in self.entries
        ]
        lines.append(
            f"relative differences: 100·(X − {self.entries[0].label})/{self.entries[0].label} "
            "[%]; positive: a larger index (a larger error) than the first"
        )
        for entry in self.entries:
            for name, run in entry.runs.items():
                if run.diverged:
                    lines.append(f"{entry.label}: {name} {run.note}: its indices are not a result")
        return [*lines, *(f"note: {note}" for note in self.notes)]

    def text(self) -> str:
        """The table as plain columns, then :meth:`footnotes`."""
        return "\n".join([_columns(self.rows()), "", *self.footnotes()])

    def markdown(self) -> str:
        """The table as Markdown, then :meth:`footnotes` as a list."""
        rows = self.rows()
        lines = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
        lines += [
            "| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows[1:]
        ]
        return (
            "\n".join(
                ["# Comparison", "", *lines, "", *(f"- {line}" for line in self.footnotes())]
            )
            + "\n"
        )

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` contract: ``{"directories": [{"path", "label", "experiment",
        "duration", "aggregation"}], "controllers": {NAME: {INDEX: [{"value",
        "relative_pct", "diverged", "diverged_at", "reason"} per directory]}}, "notes"}``;
        an absent controller is ``null``, a diverged run's value ``null``."""
        controllers: dict[str, dict[str, list[dict[str, Any] | None]]] = {}
        for controller in self.controllers:
            per_index: dict[str, list[dict[str, Any] | None]] = {}
            for index in INDICES:
                cells: list[dict[str, Any] | None] = []
                for position, entry in enumerate(self.entries):
                    run = entry.runs.get(controller)
                    if run is None:
                        cells.append(None)
                        continue
                    cells.append(
                        {
                            "value": None if run.diverged else run.aggregate.get(index),
                            "relative_pct": self.relative_pct(position, controller, index),
                            "diverged": run.diverged,
                            "diverged_at": run.diverged_at,
                            "reason": run.reason,
                        }
                    )
                per_index[index] = cells
            controllers[controller] = per_index
        return {
            "directories": [
                {
                    "path": str(entry.directory),
                    "label": entry.label,
                    "experiment": entry.experiment,
                    "duration": entry.duration,
                    "aggregation": entry.aggregation,
                }
                for entry in self.entries
            ],
            "controllers": controllers,
            "notes": list(self.notes),
        }


def _columns(rows: list[list[str]]) -> str:
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join(
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        for row in rows
    )


def _number(value: Any) -> float | None:
    if value is None or isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def read_metrics(
    directory: str | Path,
) -> tuple[str, float | None, str | None, dict[str, RunEntry]]:
    """(experiment, duration [s], aggregation, controller → indices) of a results directory's
    ``metrics.json``.

    Raises:
        MissingResultsError: no such directory (also a :class:`FileNotFoundError`).
        ResultsError: not a directory, no ``metrics.json`` in it, or one that is malformed.
    """
    directory = Path(directory)
    if not directory.exists():
        raise MissingResultsError("no such results directory", source=directory)
    if not directory.is_dir():
        raise ResultsError(
            "not a directory; expected a results directory of `pdrbf run`", source=directory
        )
    path = directory / "metrics.json"
    if not path.is_file():
        what = ""
        marker = read_marker(directory)
        if marker is not None and marker.get("command") not in (None, "run"):
            what = f" (written by `pdrbf {marker['command']}`)"
        raise ResultsError(
            f"no metrics.json{what}: expected a results directory of `pdrbf run` "
            "(or one test of `pdrbf reproduce`)",
            source=directory,
        )
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ResultsError(f"malformed metrics.json ({exc})", source=directory) from None
    controllers = payload.get("controllers") if isinstance(payload, dict) else None
    if not isinstance(controllers, dict) or not controllers:
        raise ResultsError("metrics.json lists no controllers", source=directory)
    runs: dict[str, RunEntry] = {}
    for name, entry in controllers.items():
        aggregate = entry.get("aggregate") if isinstance(entry, dict) else None
        if not isinstance(aggregate, dict):
            raise ResultsError(
                f"metrics.json: controller {name!r} has no aggregate indices", source=directory
            )
        runs[str(name)] = RunEntry(
            aggregate={index: _number(aggregate.get(index)) for index in INDICES},
            diverged=bool(entry.get("diverged", False)),
            diverged_at=_number(entry.get("diverged_at")),
            reason=entry.get("reason") if isinstance(entry.get("reason"), str) else None,
        )
    return (
        str(payload.get("experiment", directory.name)),
        _number(payload.get("duration")),
        payload.get("aggregation") if isinstance(payload.get("aggregation"), str) else None,
        runs,
    )


def _labels(directories: Sequence[Path]) -> list[str]:
    """Folder names, or the paths as given where two folders share a name."""
    names = [directory.resolve().name or str(directory) for directory in directories]
    if len(set(names)) == len(names):
        return names
    return [str(directory) for directory in directories]


def compare_results(directories: Sequence[str | Path]) -> Comparison:
    """The aggregate indices of the results ``directories`` side by side (see the module).

    Raises:
        ConfigError: fewer than two directories.
        MissingResultsError, ResultsError: as :func:`read_metrics`, naming the directory.
    """
    paths = [Path(directory) for directory in directories]
    if len(paths) < 2:
        raise ConfigError(
            f"expected at least two results directories to compare, got {len(paths)}"
        )
    read = [read_metrics(path) for path in paths]
    labels = _labels(paths)
    entries = tuple(
        ResultsEntry(path, label, experiment, duration, aggregation, runs)
        for path, label, (experiment, duration, aggregation, runs) in zip(
            paths, labels, read, strict=True
        )
    )
    controllers = tuple(dict.fromkeys(name for entry in entries for name in entry.runs))
    notes = []
    base = entries[0]
    for key, unit in (("duration", " s"), ("aggregation", "")):
        values = [getattr(entry, key) for entry in entries]
        if len({value for value in values if value is not None}) > 1:
            listed = ", ".join(
                f"{entry.label} {value:g}{unit}"
                if isinstance(value, float)
                else f"{entry.label} {value}"
                for entry, value in zip(entries, values, strict=True)
            )
            notes.append(
                f"the runs differ in {key} ({listed}): their integral indices are not "
                "directly comparable"
            )
    shared = [name for name in controllers if all(name in entry.runs for entry in entries)]
    if not shared:
        notes.append(
            f"no controller is in every directory (the first, {base.label}, has "
            f"{', '.join(base.runs)})"
        )
    return Comparison(entries, controllers, tuple(notes))


def comparison_figure(comparison: Comparison) -> Any:
    """One panel per index: a bar per directory for each controller, labelled with its
    relative difference to the first; a diverged run has no bar but a cross and
    ``diverged at t = … s`` at the foot of the panel; an absent one nothing."""
    import numpy as np
    from matplotlib.figure import Figure
    from matplotlib.transforms import blended_transform_factory

    from .names import label
    from .plots import COLOURS, set_titles

    figure = Figure(figsize=(9.0, 2.3 * len(INDICES) + 0.6), layout="constrained")
    axes = figure.subplots(len(INDICES), 1, sharex=True, squeeze=False)[:, 0]
    count = len(comparison.entries)
    width = 0.8 / count
    positions = np.arange(len(comparison.controllers))
    for axis, index in zip(axes, INDICES, strict=True):
        foot = blended_transform_factory(axis.transData, axis.transAxes)
        values = [
            [comparison.value(i, name, index) for name in comparison.controllers]
            for i in range(count)
        ]
        finite = [value for row in values for value in row if value is not None and value > 0]
        if finite and max(finite) / min(finite) > 50.0:
            axis.set_yscale("log")
        for i, entry in enumerate(comparison.entries):
            colour = COLOURS[i % len(COLOURS)]
            x = positions - 0.4 + width * (i + 0.5)
            heights = [np.nan if value is None else value for value in values[i]]
            axis.bar(
                x,
                heights,
                width * 0.92,
                color=colour,
                label=entry.label if index == INDICES[0] else None,
            )
            for position, name, height in zip(x, comparison.controllers, heights, strict=True):
                run = entry.runs.get(name)
                if run is not None and run.diverged:
                    axis.plot(position, 0.04, "x", color=colour, ms=8, mew=2, transform=foot)
                    axis.text(
                        position,
                        0.1,
                        run.short_note or "diverged",
                        transform=foot,
                        rotation=90,
                        ha="center",
                        va="bottom",
                        fontsize=7,
                    )
                    continue
                relative = comparison.relative_pct(i, name, index) if i else None
                if relative is not None:
                    axis.annotate(
                        f"{relative:+.1f} %",
                        (position, height),
                        xytext=(0, 2),
                        textcoords="offset points",
                        ha="center",
                        va="bottom",
                        fontsize=7,
                    )
        axis.margins(y=0.15)
        axis.set_ylabel(INDEX_NAMES[index])
        axis.grid(alpha=0.3, axis="y")
    axes[-1].set_xticks(positions, [label(name) for name in comparison.controllers])
    axes[0].legend(fontsize=8, loc="best", title="results directory", title_fontsize=8)
    experiments = ", ".join(dict.fromkeys(entry.experiment for entry in comparison.entries))
    set_titles(
        figure,
        f"Aggregate indices ({experiments}); labels: difference to "
        f"{comparison.entries[0].label} [%]",
    )
    return figure


def save_comparison(comparison: Comparison, out_dir: str | Path, *, force: bool = False) -> Path:
    """``compare.md``, ``compare.json`` and ``compare.png`` in the results directory
    ``out_dir``, written atomically (``force``: see :func:`pdrbf_pin._io.check_output`)."""
    from .plots import save_figure

    out_dir = Path(out_dir)
    with results_directory(out_dir, "compare", force=force) as staging:
        atomic_write_text(staging / "compare.md", comparison.markdown())
        atomic_write_text(
            staging / "compare.json", json.dumps(comparison.to_dict(), indent=2) + "\n"
        )
        save_figure(comparison_figure(comparison), staging / "compare.png")
    return out_dir


# ---------------------------------------------------------------------------- plot

#: Formats ``pdrbf plot`` writes.
FORMATS = ("png", "svg", "pdf")


def plot_results(
    directory: str | Path,
    out: str | Path | None = None,
    *,
    fmt: str = "png",
    force: bool = False,
) -> list[Path]:
    """Redraw the figures of the results directory ``directory`` from its trajectories.

    The figures are those of ``pdrbf run`` (tracking, error, torque; weights and parameters
    for learning runs), with the experiment's step instants and disturbance onset marked.
    Written into ``directory/figures`` (each file atomically; other files there are left
    alone) or, with ``out``, into the results directory ``out`` (built aside, then put in
    place; ``force``: see :func:`pdrbf_pin._io.check_output`).

    Raises:
        MissingResultsError, ResultsError: not a results directory with trajectories.
        ConfigError: an unknown ``fmt``.
    """
    import numpy as np

    from .experiments import load_results
    from .plots import run_events, save_result_figures

    if fmt not in FORMATS:
        raise ConfigError(
            f"expected one of {', '.join(FORMATS)}, got {fmt!r}", field="fmt", value=fmt
        )
    directory = Path(directory)
    experiment, runs = load_results(directory)
    first = next(iter(runs.values()))
    steps = experiment.reference(first.n).step_instants()
    events = run_events(runs, steps.tolist() if np.isfinite(steps).any() else None)
    title = experiment.config.title or experiment.name
    suffix = f".{fmt}"
    if out is None:
        paths = save_result_figures(
            runs, directory / "figures", title, events=events, suffix=suffix
        )
        # Recorded in the marker (entry and digests), so that a later run into the directory
        # still sees only its own files, and these redrawn ones as its own.
        record_written(directory, paths)
        return paths
    out = Path(out)
    with results_directory(out, "plot", force=force) as staging:
        written = save_result_figures(runs, staging, title, events=events, suffix=suffix)
    return [out / path.name for path in written]
