"""Results directories (save and load) and the metrics tables printed and reported."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

from .._io import atomic_write_text, results_directory
from ..errors import MissingResultsError, ResultsError
from ..events import event_records
from ..plots import save_result_figures
from ..simulation import RunResult
from .config import Experiment
from .portable import PortableExperiment
from .runner import ExperimentRun


def save_run(
    run: ExperimentRun,
    out_dir: str | Path,
    *,
    figures: bool = True,
    force: bool = False,
    command: str = "run",
    extra: Mapping[str, str] | None = None,
) -> Path:
    """Write a results directory atomically (built aside, then moved into place).

    Contents: ``experiment.toml`` (resolved; the files it reads copied under ``inputs/`` and
    named relative to it, with their digests: see :mod:`.portable`; a Python reference's
    samples at the control instants as ``inputs/reference.csv``, which its ``[reference]``
    names), ``metrics.json``,
    ``trajectories/NAME.npz``,
    ``figures/*.png``, ``README.md`` (a short report), the files of ``extra`` (name → text)
    and the results marker. ``out_dir`` may be new, empty or an earlier results directory;
    anything else is refused unless ``force`` (see :func:`pdrbf_pin._io.check_output`).
    """
    out_dir = Path(out_dir)
    with results_directory(out_dir, command, force=force) as staging:
        for name, text in (extra or {}).items():
            atomic_write_text(staging / name, text)
        # The URDFs and controller files travel with it: the folder works where it is moved.
        portable = PortableExperiment.of(run.experiment)
        samples = run.reference_samples()
        if samples is not None:  # a Python reference: rerun from its samples, never the file's
            record = run.reference_record()
            portable = portable.with_samples(
                samples,
                {
                    "reference": f"python function {record['function']}",
                    "reference_sha256": record["sha256"],
                },
            )
        portable.write(staging, "experiment.toml")
        payload = run.metrics_dict()
        atomic_write_text(staging / "metrics.json", json.dumps(payload, indent=2) + "\n")
        for name, controller_run in run.runs.items():
            controller_run.result.to_npz(staging / "trajectories" / f"{name}.npz")
        if figures:
            # tracking, error and torque (and weights, parameters for learning runs).
            shown = run.experiment.labels()  # legends in display names
            results = {shown[name]: controller.result for name, controller in run.runs.items()}
            title = run.experiment.config.title or run.experiment.name
            save_result_figures(results, staging / "figures", title)
        atomic_write_text(staging / "README.md", run_summary_markdown(run))
    return out_dir


#: The weight columns of :func:`metrics_table` (runs that log RBF weights), with what each
#: means: printed under the table (:func:`metrics_table_notes`).
WEIGHT_COLUMNS = {
    "‖W(T)‖ [N·m]": "the Frobenius norm of the network's output weights at the end of the run",
    "max ‖W‖ [N·m]": "its largest value over the run",
    "d‖W‖/dt [N·m/s]": (
        "its least-squares slope over the last half of the run: about 0 when the weights "
        "stay bounded, positive while they drift"
    ),
}


def metrics_table(run: ExperimentRun) -> list[list[str]]:
    """Rows of the per-controller metrics table (header first), for printing.

    A diverged run has no numbers (they are not a result): its row says
    ``diverged at t = … s (reason)`` instead. When any run logs RBF weights, the table
    has the :data:`WEIGHT_COLUMNS` (``-`` for a run without weights).
    """
    from ..metrics import weight_drift

    steps = any(
        joint.settling_time_s is not None or joint.overshoot_pct is not None
        for controller_run in run.runs.values()
        for joint in controller_run.metrics.joints
    )
    drifts = {name: weight_drift(item.result) for name, item in run.runs.items()}
    weights = any(drift is not None for drift in drifts.values())
    rows = [["controller", "ITAE", "ISE", "IAE", "RMSE"]]
    if weights:
        rows[0] += list(WEIGHT_COLUMNS)
    if steps:
        rows[0] += ["joint", "settling [s]", "overshoot [%]"]
    for name, controller_run in run.runs.items():
        if controller_run.note is not None:
            rows.append([name, controller_run.note])
            continue
        aggregate = controller_run.metrics.aggregate
        values = (aggregate.itae, aggregate.ise, aggregate.iae, aggregate.rmse)
        head = [name, *(f"{v:.4g}" for v in values)]
        if weights:
            drift = drifts[name]
            head += (
                ["-"] * len(WEIGHT_COLUMNS)
                if drift is None
                else [f"{drift.final:.4g}", f"{drift.peak:.4g}", f"{drift.rate:+.3g}"]
            )
        if not steps:
            rows.append(head)
        for index, joint in enumerate(controller_run.metrics.joints if steps else ()):
            settling = "-" if joint.settling_time_s is None else f"{joint.settling_time_s:.3f}"
            overshoot = "-" if joint.overshoot_pct is None else f"{joint.overshoot_pct:.2f}"
            first = head if index == 0 else [""] * len(head)
            rows.append([*first, f"q{index + 1}", settling, overshoot])
    return rows


def metrics_table_notes(rows: list[list[str]]) -> list[str]:
    """What the less common columns of a :func:`metrics_table` mean, one line each (empty
    when it has none of them)."""
    return [
        f"{column}: {meaning}." for column, meaning in WEIGHT_COLUMNS.items() if column in rows[0]
    ]


def format_table(rows: list[list[str]]) -> str:
    """Plain-text columns. A row shorter than the header has its cells but the last aligned
    with the columns, and its last cell printed as it is (one-cell rows: as they are)."""
    full = [row for row in rows if len(row) == len(rows[0])]
    widths = [max(len(row[i]) for row in full) for i in range(len(rows[0]))]
    lines = []
    for row in rows:
        if len(row) == len(widths):
            cells = list(zip(row, widths, strict=True))
        else:
            cells = [*zip(row[:-1], widths, strict=False), (row[-1], 0)]
        lines.append("  ".join(cell.ljust(width) for cell, width in cells).rstrip())
    return "\n".join(lines)


def run_summary_markdown(run: ExperimentRun) -> str:
    """A short Markdown report of one experiment's results directory."""
    config = run.experiment.config
    table = metrics_table(run)
    lines = [f"# {config.title or config.name}", ""]
    if config.description:
        lines += [config.description, ""]
    lines += [
        f"Duration {config.duration:g} s, control period {config.control_period:g} s, "
        f"integrator {config.integrator}, aggregation over joints: {config.aggregation}.",
        "",
        "```",
        format_table(table),
        "```",
        "",
        *(f"- {line}" for line in metrics_table_notes(table)),
        *([""] if metrics_table_notes(table) else []),
        *(
            f"**{name} {note}: its indices are not a result.**\n"
            for name, note in run.diverged.items()
        ),
        *_reference_lines(run),
        "",
        *_plant_lines(run),
        "Files: `experiment.toml` (resolved; rerun with `pdrbf run experiment.toml`), "
        "`inputs/` (the URDFs and controller files it reads, copied), `metrics.json`, "
        "`trajectories/*.npz`, `figures/*.png`.",
        "",
    ]
    return "\n".join(lines)


def _reference_lines(run: ExperimentRun) -> list[str]:
    """What the reference was: the file's kind, how it was made and its notes (a Cartesian
    path's IK residual), or a Python function with the digest of its samples."""
    record = run.reference_record()
    if record["kind"] == "python":
        return [
            f"Reference: python function {record['function']}, sha256 {record['sha256']} of "
            f"its samples at the control instants (`{record['samples']}`)."
        ]
    made = record.get("derivatives")
    notes = run.reference.notes() if run.reference is not None else []
    return [f"Reference: {record['kind']}" + (f" ({made})." if made else "."), *notes]


def _plant_lines(run: ExperimentRun) -> list[str]:
    """The plant step used and why, saturation, and each controller's limit violations."""
    lines: list[str] = []
    notes = {controller.plant_step for controller in run.runs.values() if controller.plant_step}
    lines += [f"Plant: {note}." for note in sorted(notes)]
    if run.events:
        config = run.experiment.config
        records = event_records(run.events, config.control_period, config.duration)
        lines.append("Events (the controllers' nominal model is not told):")
        for record in records:
            acting = record["applied"]
            when = (
                f"acts from sample {acting['sample']} (t = {acting['at']:g} s)"
                if acting["sample"] is not None
                else "after the end: never acts"
            )
            released = record.get("released")
            if released is not None and released["sample"] is not None:
                when += f", released from sample {released['sample']} (t = {released['at']:g} s)"
            lines.append(f"- {record['description']}: {when}.")
        lines.append("")
    saturation = run.experiment.config.actuators.saturation
    lines.append(
        "Actuators: torque saturated at the effort limits."
        if saturation
        else "Actuators: no saturation (the torque the controller asks for is applied)."
    )
    for name, controller in run.runs.items():
        if controller.limits is not None:
            lines += [f"- {name}: {line}" for line in controller.limits.lines()]
    return [*lines, ""]


def load_results(directory: str | Path) -> tuple[Experiment, dict[str, RunResult]]:
    """A results directory written by :func:`save_run`: its experiment and trajectories.

    Raises:
        MissingResultsError: no such directory or no ``experiment.toml`` (also a
            :class:`FileNotFoundError`).
        ResultsError: no trajectories.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise MissingResultsError("no such results directory", source=directory)
    files = sorted((directory / "trajectories").glob("*.npz"))
    if not files:
        raise ResultsError("no trajectories/*.npz in this results directory", source=directory)
    experiment_file = directory / "experiment.toml"
    if not experiment_file.is_file():
        raise MissingResultsError("no experiment.toml in this results directory", source=directory)
    experiment = Experiment.load(experiment_file)
    runs = {path.stem: RunResult.from_npz(path) for path in files}
    order = [name for name in experiment.config.controllers if name in runs]
    return experiment, {name: runs[name] for name in order + sorted(set(runs) - set(order))}
