"""Figures (matplotlib's object API: no pyplot state, no backend chosen at import)."""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._io import atomic_write_bytes

if TYPE_CHECKING:
    from .experiments import ExperimentRun
    from .simulation import RunResult

#: Line colours per controller position (matplotlib's tab10 order).
COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")
LABELS = {"pd": "PD", "pdg": "PD+G", "pdg_rbfnn": "PD+G+RBFNN (proposed)"}


def _figure(rows: int, width: float = 8.0, height: float = 2.6) -> Any:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height * rows), layout="constrained")
    axes = figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return figure, axes


def save_figure(figure: Any, path: str | Path, dpi: int = 110) -> Path:
    """PNG, written atomically."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    return atomic_write_bytes(path, buffer.getvalue())


def label(name: str) -> str:
    return LABELS.get(name, name)


def _per_joint_figure(
    results: Mapping[str, RunResult],
    draw: Callable[[Any, int, str, RunResult, str], None],
    ylabel: str,
    title: str,
    joints: Sequence[int] | None = None,
    before: Callable[[Any, int], None] | None = None,
) -> Any:
    """One panel per joint; ``draw(axis, joint, colour, result, name)`` for each run."""
    first = next(iter(results.values()))
    joints = list(range(first.n)) if joints is None else list(joints)
    figure, axes = _figure(len(joints))
    for axis, joint in zip(axes, joints, strict=True):
        if before is not None:
            before(axis, joint)
        for colour, (name, result) in zip(COLOURS, results.items(), strict=False):
            draw(axis, joint, colour, result, name)
        axis.set_ylabel(ylabel.format(joint + 1))
        axis.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    if title:
        figure.suptitle(title)
    return figure


def tracking_figure(
    results: Mapping[str, RunResult], title: str = "", joints: Sequence[int] | None = None
) -> Any:
    """Desired vs each controller's angle, one panel per joint (the paper's Figures 5-8)."""
    first = next(iter(results.values()))

    def desired(axis: Any, joint: int) -> None:
        axis.plot(first.t, first.q_d[:, joint], "k--", lw=1.2, label="desired")

    def angle(axis: Any, joint: int, colour: str, result: RunResult, name: str) -> None:
        axis.plot(result.t, result.q[:, joint], color=colour, lw=1.1, label=label(name))

    return _per_joint_figure(results, angle, "θ{} [rad]", title, joints, before=desired)


def error_figure(results: Mapping[str, RunResult], title: str = "") -> Any:
    """Tracking error e = q_d - q per joint and controller."""

    def error(axis: Any, joint: int, colour: str, result: RunResult, name: str) -> None:
        axis.plot(result.t, result.error[:, joint], color=colour, lw=1.0, label=label(name))

    return _per_joint_figure(results, error, "e{} [rad]", title)


def torque_figure(results: Mapping[str, RunResult], title: str = "") -> Any:
    """Total torque per controller (solid) and the network's share τ_NN (dotted)."""

    def torque(axis: Any, joint: int, colour: str, result: RunResult, name: str) -> None:
        axis.plot(result.t, result.tau[:, joint], color=colour, lw=1.0, label=f"τ {label(name)}")
        if "tau_nn" in result.signals:
            network = result.signals["tau_nn"][:, joint]
            axis.plot(result.t, network, color=colour, lw=0.9, ls=":", label=f"τ_NN {label(name)}")

    return _per_joint_figure(results, torque, "τ{} [N·m]", title)


def weights_figure(results: Mapping[str, RunResult], title: str = "") -> Any:
    """‖W(t)‖_F of each learning run (drift shows as unbounded growth)."""
    figure, axes = _figure(1, height=3.2)
    axis = axes[0]
    for colour, (name, result) in zip(COLOURS, results.items(), strict=False):
        if "weights" in result.signals:
            weights = result.signals["weights"].reshape(len(result.t), -1)
            axis.plot(result.t, np.linalg.norm(weights, axis=1), color=colour, label=label(name))
    axis.set_xlabel("t [s]")
    axis.set_ylabel("‖W‖ [N·m]")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    if title:
        figure.suptitle(title)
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
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    for axis in axes:
        axis.grid(alpha=0.3)
    return figure


def save_experiment_figures(run: ExperimentRun, directory: str | Path) -> list[Path]:
    """tracking.png, error.png and torque.png of an experiment's runs."""
    directory = Path(directory)
    results = {name: controller_run.result for name, controller_run in run.runs.items()}
    title = run.experiment.config.title or run.experiment.name
    paths = [
        save_figure(tracking_figure(results, title), directory / "tracking.png"),
        save_figure(error_figure(results, title), directory / "error.png"),
        save_figure(torque_figure(results, title), directory / "torque.png"),
    ]
    if any("weights" in result.signals for result in results.values()):
        paths.append(save_figure(weights_figure(results, title), directory / "weights.png"))
    return paths


def histogram_figure(
    series: Mapping[str, np.ndarray], *, xlabel: str, title: str = "", bins: int = 40
) -> Any:
    """Overlaid histograms of named samples (NaN values are left out)."""
    figure, axes = _figure(1, height=3.2)
    axis = axes[0]
    for colour, (name, values) in zip(COLOURS[1:], series.items(), strict=False):
        finite = values[np.isfinite(values)]
        axis.hist(finite, bins=bins, color=colour, alpha=0.7, label=label(name))
        if finite.size:
            axis.axvline(float(np.median(finite)), color=colour, ls="--", lw=1)
    axis.set_xlabel(xlabel)
    axis.set_ylabel("plants")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    if title:
        figure.suptitle(title)
    return figure


def line_figure(
    x: np.ndarray,
    series: Mapping[str, np.ndarray],
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    logy: bool = False,
) -> Any:
    """A single-panel line plot of several named series against ``x``."""
    figure, axes = _figure(1, height=3.2)
    axis = axes[0]
    for colour, (name, values) in zip(COLOURS, series.items(), strict=False):
        axis.plot(x, values, color=colour, marker="o", ms=3, lw=1.2, label=label(name))
    if logy:
        axis.set_yscale("log")
    axis.set_xlabel(xlabel)
    axis.set_ylabel(ylabel)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    if title:
        figure.suptitle(title)
    return figure
