"""Figures (matplotlib's object API: no pyplot state, no backend chosen at import)."""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._io import atomic_write_bytes
from .metrics import weight_norm
from .names import label

if TYPE_CHECKING:
    from .simulation import RunResult

#: Characters per line of a figure title (matplotlib's default suptitle size, 12 pt) on a
#: figure 8 in wide; titles of other widths scale with it (:func:`title_width`).
TITLE_WIDTH = 84
#: Characters per line of a figure caption (8 pt) on a figure 8 in wide.
CAPTION_WIDTH = 130
#: Lines a figure title may take; what does not fit goes to the caption.
TITLE_LINES = 2
#: Line colours per controller position (matplotlib's tab10 order).
COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")
#: The display name of each built-in controller ``type``, keyed by the type's name: the
#: table key of the controllers of the toolkit's experiment files (``[controllers.pidg]``).
#: The one mapping of controller keys to names: figures, legends and pages all go through
#: :func:`label`; a table named otherwise (``[controllers.plain]``) is shown by its key.


def _figure(rows: int, width: float = 8.0, height: float = 2.6) -> Any:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height * rows), layout="constrained")
    axes = figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return figure, axes


def save_figure(figure: Any, path: str | Path, dpi: int = 110) -> Path:
    """The figure in the format of ``path``'s suffix (PNG unless ``.svg`` or ``.pdf``),
    written atomically."""
    suffix = Path(path).suffix.lower().lstrip(".")
    buffer = io.BytesIO()
    figure.savefig(buffer, format=suffix if suffix in ("svg", "pdf") else "png", dpi=dpi)
    return atomic_write_bytes(path, buffer.getvalue())


def _run_label(name: str, result: RunResult) -> str:
    """The legend entry of a run: its label, marked when it diverged."""
    return f"{label(name)} (diverged)" if result.diverged else label(name)


def diverged_notes(results: Mapping[str, RunResult]) -> list[str]:
    """One note per diverged run, ``LABEL diverged at t = … s (reason)``, the run named as in
    the legend (:func:`label`): the caption of the figures that show them."""
    from .metrics import divergence_note

    return [
        f"{label(name)} {divergence_note(result.diverged_at, result.reason)}"
        for name, result in results.items()
        if result.diverged
    ]


def title_width(figure: Any, width: int = TITLE_WIDTH) -> int:
    """Characters per line that fit across ``figure`` for a text ``width`` characters per
    line fits on 8 in (the figures' default width)."""
    return max(20, int(width * float(figure.get_figwidth()) / 8.0))


def set_titles(figure: Any, title: str = "", notes: Sequence[str] = ()) -> None:
    """``title`` as the figure's title, wrapped to its width in at most :data:`TITLE_LINES`
    lines, and ``notes`` (detail: divergences, findings) as a caption at its foot, one
    paragraph each, wrapped to the width: a long note never pushes the panels down."""
    lines = textwrap.wrap(title, title_width(figure)) if title else []
    overflow = " ".join(lines[TITLE_LINES:])
    if lines:
        figure.suptitle("\n".join(lines[:TITLE_LINES]))
    paragraphs = [overflow, *notes] if overflow else list(notes)
    caption = [
        line
        for paragraph in paragraphs
        for line in textwrap.wrap(paragraph, title_width(figure, CAPTION_WIDTH))
    ]
    if caption:
        # supxlabel: the caption is laid out by the constrained layout, below the x label.
        figure.supxlabel("\n".join(caption), fontsize=8, ha="left", x=0.01)


@dataclass(frozen=True)
class Event:
    """An instant marked on the time-series figures by a labelled vertical line.

    Attributes:
        time: The instant [s].
        label: The text beside the line (``"step, joint 2"``, ``"disturbance"``).
        joints: Per-joint text appended to ``label`` in joint j's panel (e.g. the
            disturbance torque on that joint), or empty.
    """

    time: float
    label: str
    joints: tuple[str, ...] = ()


#: Marked step instants per figure at most (a reference with more jumps gets none marked).
MAX_STEP_EVENTS = 8


def run_events(
    results: Mapping[str, RunResult], step_instants: Sequence[float] | None = None
) -> list[Event]:
    """The step instants and the disturbance onset of a set of runs (of one experiment).

    Steps are the instants, after the first sample, where a joint's q_d jumps (or
    ``step_instants`` per joint, NaN: none, when given); the onset is the first sample at
    which the disturbance torque, zero before it for at least two samples, becomes nonzero.
    """
    if not results:
        return []
    first = max(results.values(), key=lambda result: len(result.t))
    t = first.t
    if len(t) < 3:
        return []
    by_time: dict[float, list[int]] = {}
    if step_instants is None:
        jumps = np.abs(np.diff(first.q_d, axis=0))
        for joint in range(first.n):
            column = jumps[:, joint]
            threshold = max(1e-9, 20.0 * float(np.median(column)))
            for index in np.nonzero(column > threshold)[0]:
                by_time.setdefault(float(t[index + 1]), []).append(joint)
    else:
        for joint, instant in enumerate(step_instants):
            if np.isfinite(instant) and t[0] < instant <= t[-1]:
                by_time.setdefault(float(instant), []).append(joint)
    events = []
    if len(by_time) <= MAX_STEP_EVENTS:
        for instant, joints in sorted(by_time.items()):
            names = ", ".join(str(joint + 1) for joint in joints)
            events.append(Event(instant, f"step, joint{'s' if len(joints) > 1 else ''} {names}"))
    disturbance = first.disturbance
    if disturbance.size:
        active = np.nonzero(np.any(disturbance != 0.0, axis=1))[0]
        if active.size and active[0] >= 2:
            onset = int(active[0])
            torques = tuple(f"{value:+.3g} N·m" for value in disturbance[onset])
            events.append(Event(float(t[onset]), "disturbance", torques))
    return sorted(events, key=lambda event: event.time)


def _mark_events(axis: Any, joint: int, events: Sequence[Event], span: float) -> None:
    """Each event as a dotted vertical line, labelled just above the panel (outside the
    data); the label of an event followed closely (within a quarter of the time ``span``
    [s]) by another ends at its line, the next one starts at its own."""
    if not events:
        return
    from matplotlib.transforms import blended_transform_factory

    transform = blended_transform_factory(axis.transData, axis.transAxes)
    times = [event.time for event in events]
    near = 0.25 * span
    level = 0
    for index, event in enumerate(events):
        close_before = index > 0 and event.time - times[index - 1] < near
        close_after = index + 1 < len(events) and times[index + 1] - event.time < near
        level = level + 1 if close_before and close_after else 0
        align = "right" if close_after and not close_before else "left"
        if not close_before and not close_after and event.time > times[0] + span - near:
            align = "right"
        text = event.label
        if joint < len(event.joints):
            text = f"{text} {event.joints[joint]}"
        axis.axvline(event.time, color="0.35", lw=0.9, ls=":", zorder=1)
        axis.text(
            event.time,
            1.01 + 0.09 * level,
            f" t = {event.time:g} s: {text} "
            if align == "left"
            else f"{text} (t = {event.time:g} s) ",
            transform=transform,
            fontsize=7,
            color="0.2",
            ha=align,
            va="bottom",
        )


def _per_joint_figure(
    results: Mapping[str, RunResult],
    draw: Callable[[Any, int, str, RunResult, str], None],
    ylabel: str,
    title: str,
    joints: Sequence[int] | None = None,
    before: Callable[[Any, int], None] | None = None,
    events: Sequence[Event] | None = None,
) -> Any:
    """One panel per joint; ``draw(axis, joint, colour, result, name)`` for each run, and
    ``events`` (default: :func:`run_events`) as labelled vertical lines."""
    first = next(iter(results.values()))
    joints = list(range(first.n)) if joints is None else list(joints)
    events = run_events(results) if events is None else events
    span = float(first.t[-1] - first.t[0]) if first.t.size else 0.0
    figure, axes = _figure(len(joints))
    for axis, joint in zip(axes, joints, strict=True):
        if before is not None:
            before(axis, joint)
        _mark_events(axis, joint, events, span)
        for colour, (name, result) in zip(COLOURS, results.items(), strict=False):
            draw(axis, joint, colour, result, name)
        axis.set_ylabel(ylabel.format(joint + 1))
        axis.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    set_titles(figure, title, diverged_notes(results))
    return figure


def tracking_figure(
    results: Mapping[str, RunResult],
    title: str = "",
    joints: Sequence[int] | None = None,
    events: Sequence[Event] | None = None,
) -> Any:
    """Desired vs each controller's angle, one panel per joint (the paper's Figures 5-8).

    ``events`` (default: the step instants and disturbance onset found in the runs, see
    :func:`run_events`) are drawn as labelled vertical lines; ``()`` draws none.
    """
    first = next(iter(results.values()))

    def desired(axis: Any, joint: int) -> None:
        axis.plot(first.t, first.q_d[:, joint], "k--", lw=1.2, label="desired")

    def angle(axis: Any, joint: int, colour: str, result: RunResult, name: str) -> None:
        axis.plot(
            result.t, result.q[:, joint], color=colour, lw=1.1, label=_run_label(name, result)
        )

    return _per_joint_figure(
        results, angle, "θ{} [rad]", title, joints, before=desired, events=events
    )


def error_figure(
    results: Mapping[str, RunResult], title: str = "", events: Sequence[Event] | None = None
) -> Any:
    """Tracking error e = q_d - q per joint and controller (``events``: as
    :func:`tracking_figure`)."""

    def error(axis: Any, joint: int, colour: str, result: RunResult, name: str) -> None:
        axis.plot(
            result.t, result.error[:, joint], color=colour, lw=1.0, label=_run_label(name, result)
        )

    return _per_joint_figure(results, error, "e{} [rad]", title, events=events)


#: The gid of the effort-limit lines of :func:`torque_figure` (one artist per joint panel).
EFFORT_LIMIT_GID = "effort-limit"
#: A joint's torque panel spans its effort limit when the torque reaches this share of it;
#: below, the panel keeps the torque's range (a 200 N·m limit would flatten 10 N·m of
#: torque) and says where the limit lies instead.
LIMIT_IN_RANGE = 0.2


def effort_limits(results: Mapping[str, RunResult]) -> np.ndarray | None:
    """The plant's effort limit per joint [N·m] ``(n,)`` (``inf``: none) of a set of runs of
    one experiment, from the first run that carries one; ``None`` when none does."""
    for result in results.values():
        if result.effort_limit is not None:
            return np.asarray(result.effort_limit, dtype=float)
    return None


def _torque_range(results: Mapping[str, RunResult], joint: int) -> tuple[float, float]:
    """The lowest and highest torque [N·m] a torque panel shows for ``joint`` (τ, τ_NN and
    the applied torque of every run; finite values only)."""
    values = []
    for result in results.values():
        values.append(result.tau[:, joint])
        if "tau_nn" in result.signals:
            values.append(result.signals["tau_nn"][:, joint])
        if result.tau_applied is not None:
            values.append(result.tau_applied[:, joint])
    pooled = np.concatenate(values) if values else np.zeros(0)
    pooled = pooled[np.isfinite(pooled)]
    return (float(pooled.min()), float(pooled.max())) if pooled.size else (0.0, 0.0)


def _draw_effort_limit(axis: Any, bound: float, low: float, high: float) -> None:
    """± ``bound`` [N·m] as dash-dotted lines across ``axis`` (one artist), labelled; the
    panel's range spans them when the torque (from ``low`` to ``high``) comes within
    :data:`LIMIT_IN_RANGE` of the limit, else it keeps the torque's range and the label says
    how far off the limit is."""
    lines = axis.get_yaxis_transform()  # x across the panel, y in N·m
    axis.hlines(
        [bound, -bound],
        0.0,
        1.0,
        transform=lines,
        colors="0.35",
        lw=0.8,
        ls="-.",
        gid=EFFORT_LIMIT_GID,
    )
    peak = max(abs(low), abs(high))
    if peak >= LIMIT_IN_RANGE * bound:
        low, high = min(low, -bound), max(high, bound)
        pad = 0.06 * (high - low)
        axis.set_ylim(low - pad, high + pad)
        axis.text(
            0.005,
            bound,
            f"effort limit ±{bound:g} N·m",
            transform=lines,
            va="top",
            fontsize=7,
            color="0.25",
        )
        return
    pad = 0.06 * (high - low) if high > low else max(1e-3, 0.1 * peak)
    axis.set_ylim(low - pad, high + pad)
    axis.text(
        0.005,
        0.97,
        f"effort limit ±{bound:g} N·m, off the scale (peak |τ| = "
        f"{100.0 * peak / bound:.0f} % of it)",
        transform=axis.transAxes,
        va="top",
        fontsize=7,
        color="0.25",
    )


def torque_figure(
    results: Mapping[str, RunResult], title: str = "", events: Sequence[Event] | None = None
) -> Any:
    """Total torque per controller (solid) and the network's share τ_NN (dotted)
    (``events``: as :func:`tracking_figure`), with ± the effort limit [N·m] on every joint
    that has one (dash-dotted, one :data:`EFFORT_LIMIT_GID` artist per panel; see
    :func:`_draw_effort_limit` for the panel's range)."""

    def torque(axis: Any, joint: int, colour: str, result: RunResult, name: str) -> None:
        axis.plot(
            result.t,
            result.tau[:, joint],
            color=colour,
            lw=1.0,
            label=f"τ {_run_label(name, result)}",
        )
        if "tau_nn" in result.signals:
            network = result.signals["tau_nn"][:, joint]
            axis.plot(result.t, network, color=colour, lw=0.9, ls=":", label=f"τ_NN {label(name)}")
        if result.tau_applied is not None:  # saturated actuators: what the plant received
            axis.plot(
                result.t,
                result.tau_applied[:, joint],
                color=colour,
                lw=1.4,
                ls="--",
                label=f"τ applied {label(name)}",
            )

    figure = _per_joint_figure(results, torque, "τ{} [N·m]", title, events=events)
    limits = effort_limits(results)
    if limits is not None:
        for joint, axis in enumerate(figure.axes[: len(limits)]):
            if np.isfinite(limits[joint]):
                _draw_effort_limit(axis, float(limits[joint]), *_torque_range(results, joint))
    return figure


def weights_figure(results: Mapping[str, RunResult], title: str = "") -> Any:
    """‖W(t)‖_F of each learning run (drift shows as unbounded growth)."""
    figure, axes = _figure(1, height=3.2)
    axis = axes[0]
    for colour, (name, result) in zip(COLOURS, results.items(), strict=False):
        norm = weight_norm(result)
        if norm is not None:
            axis.plot(result.t, norm, color=colour, label=_run_label(name, result))
    return _finish_over_time(figure, axis, "‖W‖ [N·m]", title, results)


def _finish_over_time(
    figure: Any, axis: Any, ylabel: str, title: str, results: Mapping[str, RunResult]
) -> Any:
    """The common end of a one-panel figure over time: labels, grid, legend, title (with
    the diverged runs)."""
    axis.set_xlabel("t [s]")
    axis.set_ylabel(ylabel)
    axis.grid(alpha=0.3)
    axis.legend(loc="best", fontsize=8)
    set_titles(figure, title, diverged_notes(results))
    return figure


def plot_result(result: RunResult, joints: list[int] | None = None) -> Any:
    """One run: tracking, error and torque per joint, in one figure."""
    joints = list(range(result.n)) if joints is None else joints
    figure, axes = _figure(3 * len(joints), height=1.8)
    for index, joint in enumerate(joints):
        track, err, torque = axes[3 * index : 3 * index + 3]
        track.plot(result.t, result.q_d[:, joint], "k--", lw=1, label="desired")
        track.plot(result.t, result.q[:, joint], lw=1, label=label(result.controller))
        track.set_ylabel(f"θ{joint + 1} [rad]")
        err.plot(result.t, result.error[:, joint], lw=1)
        err.set_ylabel(f"e{joint + 1} [rad]")
        torque.plot(result.t, result.tau[:, joint], lw=1)
        torque.set_ylabel(f"τ{joint + 1} [N·m]")
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    for axis in axes:
        axis.grid(alpha=0.3)
    set_titles(figure, "", diverged_notes({result.controller: result}))
    return figure


def save_result_figures(
    results: Mapping[str, RunResult],
    directory: str | Path,
    title: str = "",
    *,
    events: Sequence[Event] | None = None,
    suffix: str = ".png",
) -> list[Path]:
    """The figures of a results directory, from its runs, each written atomically:
    tracking, error and torque, plus weights (runs with an RBF network) and parameters
    (runs that adapt model parameters). ``events``: as :func:`tracking_figure`; ``suffix``:
    ``.png``, ``.svg`` or ``.pdf``."""
    directory = Path(directory)
    events = run_events(results) if events is None else events
    figures = [
        ("tracking", tracking_figure(results, title, events=events)),
        ("error", error_figure(results, title, events=events)),
        ("torque", torque_figure(results, title, events=events)),
    ]
    if any("weights" in result.signals for result in results.values()):
        figures.append(("weights", weights_figure(results, title)))
    if any("theta_error" in result.signals for result in results.values()):
        figures.append(("parameters", parameters_figure(results, title)))
    return [save_figure(figure, directory / f"{name}{suffix}") for name, figure in figures]


def parameters_figure(results: Mapping[str, RunResult], title: str = "") -> Any:
    """‖θ̂(t) − θ‖ / ‖θ‖ of each run that adapts model parameters (θ: the true plant's)."""
    figure, axes = _figure(1, height=3.2)
    axis = axes[0]
    for colour, (name, result) in zip(COLOURS, results.items(), strict=False):
        if "theta_error" in result.signals:
            error = result.signals["theta_error"]
            truth = np.linalg.norm(result.signals["theta_hat"][0] - error[0])
            relative = np.linalg.norm(error, axis=1) / max(float(truth), 1e-300)
            axis.plot(result.t, relative, color=colour, label=_run_label(name, result))
    return _finish_over_time(figure, axis, "‖θ̂ − θ‖ / ‖θ‖", title, results)


def histogram_figure(
    series: Mapping[str, np.ndarray],
    *,
    xlabel: str,
    title: str = "",
    bins: int = 40,
    notes: Sequence[str] = (),
) -> Any:
    """Overlaid histograms of named samples on shared bins, one count per bin (integer
    ticks), each with its median as a labelled dashed line; NaN values (diverged runs) are
    left out and counted in the legend. Where the samples straddle zero, a labelled line
    marks 0. The legend is inside the panel, above the bars (:func:`legend_above_data`);
    ``notes``: the caption's paragraphs (see :func:`set_titles`)."""
    from matplotlib.ticker import MaxNLocator

    figure, axes = _figure(1, height=3.6)
    axis = axes[0]
    finite_all = [values[np.isfinite(values)] for values in series.values()]
    pooled = np.concatenate(finite_all) if finite_all else np.zeros(0)
    edges = np.histogram_bin_edges(pooled, bins=bins) if pooled.size else bins
    colours = COLOURS[1:] if len(series) < len(COLOURS) else COLOURS
    for colour, (name, values), finite in zip(colours, series.items(), finite_all, strict=False):
        left_out = int(values.size - finite.size)
        entry = f"{label(name)}: {finite.size} plants"
        if left_out:
            entry += f" ({left_out} diverged, left out)"
        axis.hist(finite, bins=edges, color=colour, alpha=0.6, label=entry)
        if finite.size:
            median = float(np.median(finite))
            axis.axvline(median, color=colour, ls="--", lw=1.2, label=f"median {median:.3g}")
    if pooled.size and pooled.min() < 0.0 < pooled.max():
        axis.axvline(0.0, color="k", lw=0.9, label="0 (no difference)")
    axis.yaxis.set_major_locator(MaxNLocator(integer=True))
    axis.set_xlabel(xlabel)
    axis.set_ylabel("plants per bin")
    axis.grid(alpha=0.3)
    set_titles(figure, title, notes)
    legend_above_data(figure, axis)
    return figure


def legend_above_data(figure: Any, axis: Any, fontsize: float = 7) -> Any:
    """A legend inside ``axis`` across its top, in as few rows as fit its width, and the
    panel's y range raised so that the legend covers none of the data (for panels whose data
    fill the width: histograms). Entries are laid out column-major in an even number of rows,
    so that consecutive pairs (a sample and its median) stay one above the other. Returns
    the legend."""
    count = len(axis.get_legend_handles_labels()[1])
    legend = None
    frame = box = None
    for rows in range(2, count + 2, 2):
        columns = max(1, math.ceil(count / rows))
        legend = axis.legend(loc="upper center", ncols=columns, fontsize=fontsize)
        # The layout is computed without drawing to measure the legend against the panel.
        figure.draw_without_rendering()
        box, frame = legend.get_window_extent(), axis.get_window_extent()
        if box.width <= 0.98 * frame.width or columns == 1:
            break
    if legend is None or box is None or frame is None:
        return legend
    share = (frame.y1 - box.y0) / max(frame.height, 1e-9)  # of the panel, from its top
    low, high = axis.get_ylim()
    axis.set_ylim(low, low + (high - low) / max(0.25, 1.0 - share - 0.03))
    return legend


def line_figure(
    x: np.ndarray,
    series: Mapping[str, np.ndarray],
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    logy: bool = False,
    missing: str = "diverged",
    notes: Sequence[str] = (),
    marks: Mapping[str, float] | None = None,
    mark: str = "",
) -> Any:
    """A single-panel line plot of several named series against ``x``.

    The x axis spans all of ``x``, also where a series has no value: NaN values are gaps,
    marked ``missing`` (the toolkit's convention: a diverged run) by a cross at the foot of
    the panel, labelled in the legend. ``title``: at most two lines (see :func:`set_titles`);
    ``notes``: the caption's paragraphs. ``marks``: an x value per series name, drawn as a
    dashed vertical line in the series' colour, labelled ``mark`` (a predicted margin).
    """
    from matplotlib.transforms import blended_transform_factory

    figure, axes = _figure(1, height=3.2)
    axis = axes[0]
    x = np.asarray(x, dtype=float)
    marker = "o" if x.size <= 200 else None
    foot = blended_transform_factory(axis.transData, axis.transAxes)
    for offset, (colour, (name, values)) in enumerate(zip(COLOURS, series.items(), strict=False)):
        values = np.asarray(values, dtype=float)
        axis.plot(x, values, color=colour, marker=marker, ms=3, lw=1.2, label=label(name))
        gaps = ~np.isfinite(values)
        if gaps.any():
            axis.plot(
                x[gaps],
                np.full(int(gaps.sum()), 0.03 + 0.04 * offset),
                "x",
                color=colour,
                ms=6,
                mew=1.5,
                transform=foot,
                clip_on=False,
                label=f"{label(name)}: {missing}",
            )
        if marks and name in marks:
            # Interleaved dashes: series marked at the same x all stay visible.
            others = max(1, len(marks) - 1)
            axis.axvline(
                marks[name],
                color=colour,
                ls=(3.0 * list(marks).index(name), (3.0, 3.0 * others)),
                lw=1.2,
                label=f"{label(name)}: {mark}",
            )
    if logy:
        from matplotlib.ticker import FuncFormatter

        axis.set_yscale("log")
        axis.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        positive = [
            value
            for values in series.values()
            for value in np.asarray(values, dtype=float).ravel()
            if np.isfinite(value) and value > 0
        ]
        if positive and max(positive) / min(positive) < 100.0:  # under two decades

            def minor(value: float, _: object) -> str:
                mantissa = value / 10.0 ** np.floor(np.log10(value))
                return f"{value:g}" if round(mantissa) in (2, 3, 5) else ""

            axis.yaxis.set_minor_formatter(FuncFormatter(minor))
    if x.size > 1 and np.all(np.isfinite(x)):
        pad = 0.02 * float(x.max() - x.min())
        axis.set_xlim(float(x.min()) - pad, float(x.max()) + pad)
    axis.set_xlabel(xlabel)
    axis.set_ylabel(ylabel)
    axis.grid(alpha=0.3)
    axis.legend(loc="best", fontsize=8)
    set_titles(figure, title, notes)
    return figure
