"""The reproduction report: the paper's four tests, side by side with Tables 4, 5, 6, 8, 9.

``reproduce()`` runs ``experiments/paper/*.toml``, compares every published number with the
computed one (relative difference, flagged beyond 5 %; Table 9's percentages and published
percentages near zero by their difference in percentage points), and, for each test that
does not reproduce, runs a sensitivity study over the choices the paper leaves open. A
variant that brings a test within 5 % is reported as a *diagnosis*; it never replaces the
as-printed result.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._io import atomic_write_text
from .agreement import FLAG_THRESHOLD, closest_variant
from .controllers.rbf import PAPER_ALPHA
from .engine.disturbances import StepDisturbance
from .errors import ConfigError
from .executors import Executor, SerialExecutor, make_executor
from .experiments import (
    Experiment,
    ExperimentRun,
    Setup,
    as_setup,
    improvement,
    run_controller,
    run_experiments,
    save_run,
    step_amplitudes,
)
from .metrics import Metrics, aggregate_indices
from .model import ArmModel
from .names import INDEX_LABELS, label
from .paper import FIGURES, INDICES, RESULT_TABLES, TABLE4, TABLE9, PaperTable
from .references import StepReference
from .report_glossary import (
    equations,
    glossary,
    parameter_tables,
    tests_table,
)
from .roundoff import (
    DEFAULT_MEMBERS,
    MEDIAN_CONFIDENCE,
    SPREAD_THRESHOLD,
    EnsembleTask,
    RoundoffEnsemble,
    Spread,
    detectable_exponent,
    ensemble_summary,
    ensemble_tasks,
    run_ensemble_task,
    verdict,
)

#: For published values near zero (an overshoot of 0.00 % or 0.07 %), the absolute difference
#: flagged instead, in the value's unit (percentage points for a percentage): 5 % of such a
#: value is below the paper's printed resolution, so a relative difference says nothing.
ZERO_TOLERANCE = 0.05
#: Table 9's improvements are percentages: compared by their difference in percentage points,
#: flagged beyond this. With PD+G's and the proposed index each within FLAG_THRESHOLD of the
#: paper, 100·(1 − P/B) may move by up to 200·FLAG_THRESHOLD·P/B pp: 5 pp at P/B = 0.5.
POINTS_TOLERANCE = 5.0
TESTS = ("step", "sinusoid", "disturbance", "uncertainty")
TABLE_OF = {table.experiment: table.number for table in RESULT_TABLES}


def default_experiments_dir() -> Path:
    """``experiments/paper``, shipped in the package (:mod:`pdrbf_pin.data`)."""
    from .data import paper_experiments_dir

    return paper_experiments_dir()


@dataclass(frozen=True)
class Comparison:
    """One published value next to the computed one.

    ``ours`` is ``None`` where the run diverged (``note`` then says when and why) or the
    value is undefined; such a value is flagged.
    """

    table: int
    test: str
    controller: str
    quantity: str
    paper: float
    ours: float | None
    note: str | None = None
    #: The value over the run's round-off ensemble (``None``: not measured).
    spread: Spread | None = None
    #: Whether the values are percentages compared by their difference in percentage points
    #: (Table 9's improvements), not relatively.
    points: bool = False

    @property
    def sensitive(self) -> bool:
        """Whether the value is sensitive to round-off: its 5–95 % spread over the round-off
        ensemble exceeds :data:`~pdrbf_pin.roundoff.SPREAD_THRESHOLD` of its median."""
        return self.note is None and self.spread is not None and self.spread.sensitive

    @property
    def value(self) -> float | None:
        """What the comparison uses: the ensemble's median for a value sensitive to
        round-off, else ``ours``."""
        if self.sensitive and self.spread is not None and self.spread.defined:
            return self.spread.median
        return self.ours

    @property
    def shown(self) -> str:
        """The reproduced value as a table cell: the divergence note for a diverged run, the
        median with its 5–95 % quantiles (and the median's interval) for a value sensitive to
        round-off, to the figures its spread warrants."""
        if self.note is not None:
            return self.note
        if self.sensitive and self.spread is not None:
            if not self.spread.defined:
                return f"{_fmt(self.ours)} (some round-off neighbours diverged)"
            return self.spread.describe()
        return _fmt(self.ours)

    @property
    def percent(self) -> bool:
        """Whether the values are percentages (an overshoot, a Table 9 improvement)."""
        return self.points or self.quantity.endswith("[%]")

    @property
    def absolute(self) -> bool:
        """Whether the value is compared by its absolute difference: Table 9's percentages,
        a published zero, or a published percentage near zero (5 % of it is less than
        :data:`ZERO_TOLERANCE`); every other value relatively."""
        if self.points or self.paper == 0.0:
            return True
        return self.percent and abs(self.paper) * FLAG_THRESHOLD < ZERO_TOLERANCE

    @property
    def tolerance(self) -> float:
        """The absolute difference flagged, in the value's unit (pp for percentages); only
        where :attr:`absolute`."""
        return POINTS_TOLERANCE if self.points else ZERO_TOLERANCE

    @property
    def difference(self) -> float | None:
        """reproduced − paper, in the value's unit (``None``: no reproduced value)."""
        value = self.value
        return None if value is None else value - self.paper

    @property
    def relative_difference(self) -> float | None:
        """(reproduced − paper) / |paper|; ``None`` where compared absolutely."""
        value = self.value
        if value is None or self.absolute:
            return None
        return (value - self.paper) / abs(self.paper)

    @property
    def shown_difference(self) -> str:
        """The difference as a cell: ``+2.8 %`` (relative) or ``-0.07 pp`` (absolute; the
        value's unit when it is not a percentage), ``–`` without a value."""
        difference = self.difference
        if difference is None or not math.isfinite(difference):
            return "–"
        relative = self.relative_difference
        if relative is not None:
            return f"{100 * relative:+.1f} %"
        match = re.match(r"^.* \[(.+)\]$", self.quantity)
        unit = match.group(1) if match else "(abs.)"
        return f"{difference:+.2f} pp" if self.percent else f"{difference:+.3g} {unit}"

    @property
    def severity(self) -> float:
        """The difference as a multiple of what is flagged (> 1: flagged); ``inf`` without a
        value."""
        difference = self.difference
        if difference is None or not math.isfinite(difference):
            return math.inf
        relative = self.relative_difference
        if relative is not None:
            return abs(relative) / FLAG_THRESHOLD
        return abs(difference) / self.tolerance

    @property
    def flagged(self) -> bool:
        difference = self.difference
        if difference is None or not math.isfinite(difference):
            return True
        relative = self.relative_difference
        if relative is not None:
            return abs(relative) > FLAG_THRESHOLD
        return abs(difference) > self.tolerance


Quantity = Callable[[Metrics], float | None]


def table_quantities(table: PaperTable) -> list[tuple[str, str, float, Quantity]]:
    """Every published value of ``table`` as (controller, quantity label, paper value, how to
    read it from a run's metrics): the aggregate indices, then the per-joint rows."""
    out: list[tuple[str, str, float, Quantity]] = []
    for controller, published in table.aggregate.items():
        for index in INDICES:
            out.append((controller, INDEX_LABELS[index], published[index], _index_reader(index)))
    for controller, joints in table.joints.items():
        for joint, (settling, overshoot) in enumerate(joints):
            out.append(
                (controller, f"θ{joint + 1} settling time [s]", settling, _settling_reader(joint))
            )
            out.append(
                (controller, f"θ{joint + 1} overshoot [%]", overshoot, _overshoot_reader(joint))
            )
    return out


def _index_reader(index: str) -> Quantity:
    return lambda metrics: metrics.index(index)


def _settling_reader(joint: int) -> Quantity:
    return lambda metrics: None if metrics.diverged else metrics.joints[joint].settling_time_s


def _overshoot_reader(joint: int) -> Quantity:
    return lambda metrics: None if metrics.diverged else metrics.joints[joint].overshoot_pct


def compare_table(
    run: ExperimentRun,
    table: PaperTable,
    ensembles: Mapping[str, RoundoffEnsemble] | None = None,
) -> list[Comparison]:
    """Every value of a results table against ``run`` (aggregates, then per-joint rows);
    with ``ensembles`` (controller → its round-off ensemble), each value's spread."""
    rows: list[Comparison] = []
    for controller, quantity, paper, read in table_quantities(table):
        controller_run = run.runs.get(controller)
        ensemble = None if ensembles is None else ensembles.get(controller)
        rows.append(
            Comparison(
                table.number,
                table.experiment,
                controller,
                quantity,
                paper,
                None if controller_run is None else read(controller_run.metrics),
                None if controller_run is None else controller_run.note,
                None if ensemble is None else ensemble.spread(read),
            )
        )
    return rows


def compare_improvements(
    runs: Mapping[str, ExperimentRun],
    ensembles: Mapping[str, Mapping[str, RoundoffEnsemble]] | None = None,
) -> list[Comparison]:
    """Table 9: % improvement of the proposed controller over PD+G, per test; with
    ``ensembles``, the improvement of each pair of round-off neighbours (same offsets)."""
    rows = []
    for test, published in TABLE9.items():
        computed = improvement(runs[test]).get("pdg_rbfnn", {}) if test in runs else {}
        notes = runs[test].diverged if test in runs else {}
        note = "; ".join(f"{name} {text}" for name, text in notes.items()) or None
        pair = None if ensembles is None else ensembles.get(test)
        for index in INDICES:
            spread = None
            if pair is not None and {"pdg", "pdg_rbfnn"} <= set(pair):
                base = pair["pdg"].index(index).values
                proposed = pair["pdg_rbfnn"].index(index).values
                spread = Spread(100.0 * (base - proposed) / base)
            rows.append(
                Comparison(
                    9,
                    test,
                    "pdg_rbfnn",
                    INDEX_LABELS[index],
                    published[index],
                    computed.get(index),
                    note,
                    spread,
                    points=True,
                )
            )
    return rows


# ---------------------------------------------------------------------------- amplitude fit


@dataclass(frozen=True)
class StepFit:
    """Least-squares fit of the step amplitudes to Table 4's PD+G row.

    Attributes:
        amplitude: Fitted amplitudes [rad], rounded to :data:`AMPLITUDE_DECIMALS` (what an
            experiment file is given).
        aggregation: Joint aggregation used for the indices.
        residual_rms: RMS of log(ours / paper) over ITAE, ISE, IAE, at ``amplitude``.
        relative: Index → relative difference (fraction) at ``amplitude``.
        evaluations: Simulations run.
        optimum: The least-squares optimum before rounding [rad].
    """

    amplitude: tuple[float, ...]
    aggregation: str
    residual_rms: float
    relative: dict[str, float]
    evaluations: int
    optimum: tuple[float, ...] = ()


FIT_INDICES = ("itae", "ise", "iae")
#: Log-residual of a trial run that diverged (a factor e^10 from the table).
DIVERGED_RESIDUAL = 10.0
#: Decimals of the fitted amplitudes [rad] as printed and written to an experiment file; the
#: fit's residual is that of the amplitudes so rounded, so that `pdrbf fit-steps` and the
#: report (which runs the file) print the same percentages.
AMPLITUDE_DECIMALS = 4


def table4_residual(metrics: Metrics, controller: str = "pdg") -> dict[str, float]:
    """The one computation of the step fit's residual, shared by the fit, `pdrbf fit-steps`
    and the report: per fitted index the relative difference from Table 4's ``controller``
    row (fraction), and ``rms_log`` = RMS of log(ours / paper) over them; ``inf`` throughout
    when the run diverged."""
    if metrics.diverged:
        return {**dict.fromkeys(FIT_INDICES, math.inf), "rms_log": math.inf}
    published = TABLE4.aggregate[controller]
    relative = {key: getattr(metrics.aggregate, key) / published[key] - 1.0 for key in FIT_INDICES}
    logs = [math.log1p(value) for value in relative.values()]
    return {**relative, "rms_log": float(np.sqrt(np.mean(np.square(logs))))}


def fit_summary(residual: Mapping[str, float]) -> str:
    """``ITAE -0.04 %, ISE -0.05 %, IAE +0.09 %; RMS log-residual 0.0006``: how the report
    and `pdrbf fit-steps` both print a :func:`table4_residual`."""
    relative = ", ".join(f"{key.upper()} {100 * residual[key]:+.2f} %" for key in FIT_INDICES)
    return f"{relative}; RMS log-residual {residual['rms_log']:.4f}"


def _amplitude_setup(
    setup: Setup, amplitude: Sequence[float] | np.ndarray, aggregation: str
) -> Setup:
    values = ", ".join(f"{a:.17g}" for a in amplitude)
    return setup.with_overrides(
        [f"reference.amplitude=[{values}]", f'aggregation="{aggregation}"']
    )


def step_residual(
    setup: Setup,
    amplitude: Sequence[float] | np.ndarray | None = None,
    *,
    aggregation: str | None = None,
    controller: str = "pdg",
) -> dict[str, float]:
    """:func:`table4_residual` of one run of ``controller`` at ``amplitude`` [rad] (default:
    the setup's own) under ``aggregation`` (default: the setup's)."""
    chosen = np.asarray(
        step_amplitudes(setup.config) if amplitude is None else amplitude, dtype=float
    )
    trial = _amplitude_setup(setup, chosen, aggregation or setup.config.aggregation)
    return table4_residual(run_controller(trial, controller).metrics, controller)


def _fit_residuals(
    setup: Setup,
    amplitude: Sequence[float] | np.ndarray,
    aggregation: str,
    controller: str,
) -> np.ndarray:
    residual = step_residual(setup, amplitude, aggregation=aggregation, controller=controller)
    if not math.isfinite(residual["rms_log"]):  # not a result: as far as the fit can see
        return np.full(len(FIT_INDICES), DIVERGED_RESIDUAL)
    return np.array([math.log1p(residual[key]) for key in FIT_INDICES])


def fit_step_amplitudes(
    experiment: Setup | Experiment,
    *,
    aggregation: str = "sum",
    start: Sequence[float] | None = None,
    controller: str = "pdg",
) -> StepFit:
    """Fit ``reference.amplitude`` so the ``controller`` run matches Table 4 (that row only).

    Minimises Σ log(index / published)² over ITAE, ISE and IAE (RMSE follows from ISE) with
    scipy's trust-region least squares, amplitudes bounded to [0.01, 3] rad. The result is
    rounded to :data:`AMPLITUDE_DECIMALS` and its residual is that of the rounded amplitudes
    (:func:`step_residual`, as the report computes it).
    """
    from scipy.optimize import least_squares

    setup = as_setup(experiment)
    reference = setup.config.reference
    if reference.kind != "step":
        raise ConfigError(
            "the amplitude fit needs a step reference",
            source=setup.source,
            field="reference.kind",
        )
    if controller not in setup.config.controllers:
        raise ConfigError(
            f"no controller {controller!r} to fit", source=setup.source, field="controllers"
        )
    x0 = np.asarray(start if start is not None else reference.amplitude, dtype=float)
    evaluations = 0

    def residuals(x: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        return _fit_residuals(setup, x, aggregation, controller)

    solution = least_squares(
        residuals, x0, bounds=(0.01, 3.0), diff_step=1e-4, xtol=1e-10, ftol=1e-12
    )
    rounded = tuple(round(float(a), AMPLITUDE_DECIMALS) for a in solution.x)
    final = step_residual(setup, rounded, aggregation=aggregation, controller=controller)
    return StepFit(
        amplitude=rounded,
        aggregation=aggregation,
        residual_rms=final["rms_log"],
        relative={key: final[key] for key in FIT_INDICES},
        evaluations=evaluations + 1,
        optimum=tuple(float(a) for a in solution.x),
    )


def fit_residual(run: ExperimentRun, controller: str = "pdg") -> dict[str, float]:
    """:func:`table4_residual` of a step run's ``controller`` (the report's fit section)."""
    return table4_residual(run.runs[controller].metrics, controller)


# ---------------------------------------------------------------------------- sensitivity


@dataclass(frozen=True)
class Variant:
    """One alternative reading of a choice the paper leaves open.

    Attributes:
        choice: The open choice (e.g. "network layout").
        label: This alternative.
        overrides: ``--set`` assignments applied to the test's file.
        aggregation: Recompute the indices with this aggregation instead (no new run).
    """

    choice: str
    label: str
    overrides: tuple[str, ...] = ()
    aggregation: str | None = None


def variants_for(
    test: str, experiment: Experiment, variant_urdfs: dict[str, Path]
) -> list[Variant]:
    """The sensitivity study's alternatives for one test."""
    config = experiment.config
    rbf = "controllers.pdg_rbfnn"
    alpha = getattr(config.controllers.get("pdg_rbfnn"), "alpha", PAPER_ALPHA)
    per_second = alpha * config.control_period
    out = [
        Variant(
            "network layout",
            "one stacked network on [e; ė]",
            (f'{rbf}.layout="stacked"', f"{rbf}.widths=1.0"),
        ),
        Variant("adaptation rate", "α × 10 (0.1)", (f"{rbf}.alpha=0.1",)),
        Variant("adaptation rate", "α / 10 (0.001)", (f"{rbf}.alpha=0.001",)),
        Variant(
            "adaptation rate",
            f"α per second, not per sample (α·T_c = {per_second:g} per sample)",
            (f"{rbf}.alpha={per_second!r}",),
        ),
        Variant("control period", "T_c = 0.1 ms (α per sample kept)", ("control_period=0.0001",)),
        Variant("control period", "T_c = 10 ms", ("control_period=0.01", "plant_step=0.001")),
        Variant("integrator step", "RK4, plant step 0.1 ms", ("plant_step=0.0001",)),
        Variant(
            "integrator step", "semi-implicit Euler, 1 ms", ('integrator="semi_implicit_euler"',)
        ),
        Variant("metric aggregation", "mean over joints", aggregation="mean"),
        Variant("metric aggregation", "norm of the error vector", aggregation="norm"),
    ]
    printed = variant_urdfs.get("printed_eq2" if test != "uncertainty" else "printed_eq2_table7")
    nominal_printed = variant_urdfs.get("printed_eq2")
    if printed is not None and nominal_printed is not None:
        out.append(
            Variant(
                "printed eq. (2) vs rigid-body dynamics",
                "plant with D11 as printed (no I2)",
                (f'plant.urdf="{printed}"', f'nominal.urdf="{nominal_printed}"'),
            )
        )
    if config.reference.kind == "step":
        amplitude = np.asarray(config.reference.amplitude)
        for factor in (0.8, 1.2):
            values = ", ".join(f"{a * factor:.6g}" for a in amplitude)
            out.append(
                Variant(
                    "step amplitudes",
                    f"amplitudes × {factor:g}",
                    (f"reference.amplitude=[{values}]",),
                )
            )
    if test != "step":
        out.append(Variant("run length", "15 s (as the step test)", ("duration=15.0",)))
    if test == "sinusoid":
        slow = "reference.frequency=[0.15915494309189535, 0.15915494309189535]"
        out += [
            Variant("reference frequency", "0.5 Hz", ("reference.frequency=[0.5, 0.5]",)),
            Variant("reference frequency", "1/(2π) Hz (θ_d = 0.5 sin t)", (slow,)),
            Variant("reference amplitude", "0.25 rad", ("reference.amplitude=[0.25, 0.25]",)),
            Variant(
                "initial state",
                "start on the reference (q = q_d(0), q̇ = q̇_d(0))",
                _start_on_reference(experiment),
            ),
            Variant(
                "reference frequency and initial state",
                "θ_d = 0.5 sin t, starting on the reference",
                (slow, *_start_on_reference(experiment.with_overrides([slow]))),
            ),
        ]
    if test in ("disturbance", "uncertainty"):
        out.append(
            Variant(
                "reference of the test",
                "sinusoid of eqs. (41)-(42) instead of the steps",
                (
                    'reference={kind="sinusoid", amplitude=[0.5, 0.5], frequency=[1.0, 1.0], '
                    "phase=[0.0, 1.5707963267948966]}",
                ),
            )
        )
    if test == "disturbance":
        out.append(
            Variant(
                "disturbance sign",
                "τ_d on the left of eq. (1): plant input τ - τ_d",
                ("disturbance.amplitude=[-3.0, -3.0]",),
            )
        )
    return out


def _start_on_reference(experiment: Experiment) -> tuple[str, ...]:
    q_d, v_d, _ = experiment.reference().at(0.0)
    q = ", ".join(f"{value:.17g}" for value in q_d)
    v = ", ".join(f"{value:.17g}" for value in v_d)
    return (f"initial.q=[{q}]", f"initial.v=[{v}]")


@dataclass(frozen=True)
class SensitivityRow:
    """A variant's agreement with the test's table."""

    test: str
    variant: Variant
    comparisons: tuple[Comparison, ...]
    diverged: tuple[str, ...] = ()
    #: Per diverged controller: ``"NAME diverged at t = … s (reason)"``.
    notes: tuple[str, ...] = ()

    @property
    def within(self) -> int:
        return sum(not row.flagged for row in self.comparisons)

    @property
    def worst(self) -> float:
        """Largest relative difference; ``inf`` when a run diverged (not a result)."""
        if self.diverged:
            return math.inf
        return _worst(self.comparisons)

    @property
    def reproduces(self) -> bool:
        return self.within == len(self.comparisons) and not self.diverged

    @property
    def roundoff(self) -> float | None:
        """Largest relative 5–95 % spread of the ITAEs over their round-off ensembles
        (``None``: not measured)."""
        spreads = [
            row.spread.relative
            for row in self.comparisons
            if row.spread is not None and row.quantity == "ITAE"
        ]
        return max(spreads) if spreads else None


def _variant_ensembles(
    planned: Sequence[tuple[str, Variant]],
    setups: Mapping[str, Setup],
    ensembles: Mapping[str, Mapping[str, RoundoffEnsemble]],
    members: int,
    executor: Executor,
    on_more: Callable[[int], None] | None,
    progress: Callable[[int], None] | None,
) -> dict[int, dict[str, RoundoffEnsemble]]:
    """Round-off ensembles, by position in ``planned``, of the variants' runs of the
    controllers whose own run is sensitive to round-off (such a variant is one draw too)."""
    sensitive = {
        test: [name for name, item in pair.items() if item.sensitive]
        for test, pair in ensembles.items()
    }
    tasks: list[tuple[int, EnsembleTask, int]] = []
    for position, (test, variant) in enumerate(planned):
        names = sensitive.get(test)
        if not names or not members:
            continue
        overrides = variant.overrides or (f'aggregation="{variant.aggregation}"',)
        setup = setups[test].with_overrides(list(overrides))
        cost = setup.settings.samples * setup.settings.substeps
        # A variant is a diagnosis: its spread is shown, not its Lyapunov exponent.
        for task in ensemble_tasks(setup, members=members, controllers=names, lyapunov=False):
            tasks.append((position, task, cost))
    tasks.sort(key=lambda item: -item[2])  # longest first: the workers finish together
    if on_more is not None and tasks:
        on_more(len(tasks))
    out: dict[int, dict[str, RoundoffEnsemble]] = {}
    jobs = [task for _, task, _ in tasks]
    for index, ensemble in executor.map_unordered(run_ensemble_task, jobs):
        out.setdefault(tasks[index][0], {})[ensemble.controller] = ensemble
        if progress is not None:
            progress(1)
    return out


def _with_aggregation(run: ExperimentRun, aggregation: str) -> ExperimentRun:
    """The same runs with indices recomputed under another joint aggregation."""
    from dataclasses import replace

    changed = ExperimentRun(run.experiment, events=run.events)
    for name, controller_run in run.runs.items():
        result = controller_run.result
        aggregate = aggregate_indices(result.t, result.error, aggregation)
        metrics = replace(controller_run.metrics, aggregate=aggregate)
        changed.runs[name] = replace(controller_run, metrics=metrics)
    return changed


# ---------------------------------------------------------------------------- the report


@dataclass
class Reproduction:
    """Everything the report shows."""

    runs: dict[str, ExperimentRun]
    comparisons: list[Comparison]
    improvements: list[Comparison]
    fit: dict[str, float]
    sensitivity: dict[str, list[SensitivityRow]] = field(default_factory=dict)
    out_dir: Path = Path()
    #: Test → controller → its round-off ensemble (empty: not measured).
    ensembles: dict[str, dict[str, RoundoffEnsemble]] = field(default_factory=dict)
    #: Test → the setup it ran (models, gains, reference), for the diagnosis.
    setups: dict[str, Setup] = field(default_factory=dict)

    def test_reproduces(self, test: str) -> bool:
        return not any(row.flagged for row in self.comparisons if row.test == test)

    def summary_lines(self) -> list[str]:
        """One line per table (how many values are *ok*), per diverged or sensitive run and
        per test of the sensitivity study."""
        lines = []
        for table in RESULT_TABLES:
            rows = [row for row in self.comparisons if row.table == table.number]
            within = sum(not row.flagged for row in rows)
            count = f"{within}/{len(rows)}"
            lines.append(f"Table {table.number} ({table.experiment}): {count} values ok")
        within = sum(not row.flagged for row in self.improvements)
        lines.append(
            f"Table 9 (improvement %): {within}/{len(self.improvements)} values within "
            f"{POINTS_TOLERANCE:g} pp"
        )
        for test, run in self.runs.items():
            for name, note in run.diverged.items():
                lines.append(f"{test}: {name} {note}; its values are not a result")
        for test, ensembles in self.ensembles.items():
            for name, ensemble in ensembles.items():
                if ensemble.sensitive or ensemble.diverged:
                    lines.append(
                        f"{test}: {label(name)}: {verdict(ensemble)} "
                        f"({ensemble.size} runs, q(0) moved by up to {ensemble.offset:g} rad)"
                    )
        for test, variant_rows in self.sensitivity.items():
            fixes = [row.variant.label for row in variant_rows if row.reproduces]
            lines.append(
                f"  {test} (sensitivity study): no single variant brings every value within "
                f"{100 * FLAG_THRESHOLD:g} %"
                if not fixes
                else f"  {test} (sensitivity study): every value ok under {'; '.join(fixes)} "
                "(diagnosis only)"
            )
        return lines


def _variant_urdfs(out_dir: Path) -> dict[str, Path]:
    """URDFs emulating the printed eq. (2) (D11 without I2), written under ``out_dir``."""
    from .data import data_path
    from .urdf_tools import Perturbation, perturb_urdf, read_parameters

    root = data_path("urdf")
    made = {}
    for key, source in (
        ("printed_eq2", root / "arm2dof.urdf"),
        ("printed_eq2_table7", root / "arm2dof_table7.urdf"),
    ):
        if not source.is_file():
            continue
        values = read_parameters(source)
        # D11 = m1 d1² + I1 + … + I2 in rigid-body dynamics; the print drops I2. Lowering link 1's
        # axis inertia by I2 reproduces the printed D11 exactly, and leaves D12, D22, C, G as
        # they are. A positive floor keeps the tensor valid where I1 = I2.
        axis = max(values["link1.iyy"] - values["link2.iyy"], 1e-9)
        tensor = {"iyy": axis, "izz": axis, "ixx": min(values["link1.ixx"], axis)}
        target = out_dir / "variants" / f"arm2dof_{key}.urdf"
        perturb_urdf(
            source,
            target,
            Perturbation.from_tables({"link1": tensor}),
            note="printed eq. (2) emulation",
        )
        made[key] = target
    return made


def reproduce(
    out_dir: str | Path,
    *,
    experiments_dir: str | Path | None = None,
    jobs: int = 2,
    executor: Executor | None = None,
    sensitivity: bool = True,
    roundoff: int = DEFAULT_MEMBERS,
    progress: Callable[[int], None] | None = None,
    on_total: Callable[[int], None] | None = None,
    on_more: Callable[[int], None] | None = None,
) -> Reproduction:
    """Run the four tests, compare with the paper, study sensitivity, write ``out_dir``.

    Args:
        out_dir: Results folder (``report.md``, one results directory per test, figures).
        experiments_dir: Folder of ``step.toml`` … ``uncertainty.toml``.
        jobs: Worker processes (when no ``executor`` is given).
        executor: Where the runs go (see :func:`~pdrbf_pin.executors.make_executor`).
        sensitivity: Whether to run the sensitivity study for tests that do not reproduce.
        roundoff: Members of each reported run's round-off ensemble (q(0) offset by up to
            1e-12 rad, :mod:`pdrbf_pin.roundoff`); 0 skips them. The paper's tests have
            ideal sensors: no noise ensembles.
        progress: Called with 1 after each finished run (an ensemble counts as one).
        on_total: Called once the number of runs is known (before they start).
        on_more: Called with the number of runs added later (the round-off ensembles of the
            sensitivity variants of a test found sensitive to round-off).
    """
    if roundoff == 1 or roundoff < 0:
        raise ConfigError(
            f"a round-off ensemble needs at least 2 runs (0 skips it), got {roundoff}",
            field="roundoff",
        )
    out_dir = Path(out_dir)
    folder = Path(experiments_dir) if experiments_dir is not None else default_experiments_dir()
    experiments = {test: Experiment.load(folder / f"{test}.toml") for test in TESTS}
    models: dict[str, ArmModel] = {}  # the four tests share their models
    setups = {test: experiments[test].build(models=models) for test in TESTS}
    out_dir.mkdir(parents=True, exist_ok=True)
    variant_urdfs = _variant_urdfs(out_dir) if sensitivity else {}
    candidates = (
        {test: variants_for(test, experiments[test], variant_urdfs) for test in TESTS}
        if sensitivity
        else {}
    )
    base_count = sum(len(e.config.controllers) for e in experiments.values())
    variant_count = sum(
        len(experiments[test].config.controllers)
        for test, variants in candidates.items()
        for v in variants
        if v.overrides
    )
    tasks = (
        [
            (test, task)
            for test, setup in setups.items()
            for task in ensemble_tasks(setup, members=roundoff)
        ]
        if roundoff
        else []
    )
    if on_total is not None:
        on_total(base_count + variant_count + len(tasks))
    own = executor is None
    if executor is None:
        executor = SerialExecutor() if jobs <= 1 else make_executor(jobs)
    try:
        result = _reproduce(
            experiments,
            setups,
            candidates,
            tasks,
            out_dir,
            executor,
            sensitivity,
            progress,
            roundoff,
            on_more,
        )
    finally:
        if own:
            executor.close()
    _write(result, experiments)
    return result


def _reproduce(
    experiments: dict[str, Experiment],
    setups: dict[str, Setup],
    candidates: dict[str, list[Variant]],
    tasks: list[tuple[str, EnsembleTask]],
    out_dir: Path,
    executor: Executor,
    sensitivity: bool,
    progress: Callable[[int], None] | None,
    members: int = 0,
    on_more: Callable[[int], None] | None = None,
) -> Reproduction:
    base_runs = dict(
        zip(
            TESTS,
            run_experiments(list(setups.values()), executor=executor, progress=progress),
            strict=True,
        )
    )
    ensembles: dict[str, dict[str, RoundoffEnsemble]] = {}
    jobs = [task for _, task in tasks]
    for position, ensemble in executor.map_unordered(run_ensemble_task, jobs):
        ensembles.setdefault(tasks[position][0], {})[ensemble.controller] = ensemble
        if progress is not None:
            progress(1)
    comparisons = [
        row
        for table in RESULT_TABLES
        for row in compare_table(
            base_runs[table.experiment], table, ensembles.get(table.experiment)
        )
    ]
    result = Reproduction(
        runs=base_runs,
        comparisons=comparisons,
        improvements=compare_improvements(base_runs, ensembles),
        fit=fit_residual(base_runs["step"]),
        out_dir=out_dir,
        ensembles=ensembles,
        setups=setups,
    )
    studied = [test for test in TESTS if not result.test_reproduces(test)] if sensitivity else []
    tables = {table.experiment: table for table in RESULT_TABLES}
    planned = [(test, variant) for test in studied for variant in candidates[test]]
    to_run = [
        (test, variant, setups[test].with_overrides(variant.overrides))
        for test, variant in planned
        if variant.overrides
    ]
    variant_runs = (
        iter(run_experiments([item[2] for item in to_run], executor=executor, progress=progress))
        if to_run
        else iter(())
    )
    variant_ensembles = _variant_ensembles(
        planned, setups, ensembles, members, executor, on_more, progress
    )
    for position, (test, variant) in enumerate(planned):
        run = (
            next(variant_runs)
            if variant.overrides
            else _with_aggregation(base_runs[test], str(variant.aggregation))
        )
        rows = tuple(compare_table(run, tables[test], variant_ensembles.get(position)))
        notes = run.diverged
        result.sensitivity.setdefault(test, []).append(
            SensitivityRow(
                test,
                variant,
                rows,
                tuple(notes),
                tuple(f"{name} {note}" for name, note in notes.items()),
            )
        )
    return result


def _fmt(value: float | None, digits: int = 4) -> str:
    if value is None:
        return "–"
    if not math.isfinite(value):
        return str(value)
    return f"{value:.{digits}g}"


def _comparison_table(rows: Sequence[Comparison], *, by_test: bool = False) -> list[str]:
    """A Markdown table of ``rows``; ``by_test`` names each row's test (Table 9)."""
    head = (
        "| test | index | paper [%] | reproduced [%] | difference [pp] | |"
        if by_test
        else ("| controller | quantity | paper | reproduced | difference | |")
    )
    lines = [head, "|---|---|---:|---:|---:|---|"]
    for row in rows:
        diff = row.shown_difference
        if by_test:  # the header carries the unit
            diff = diff.removesuffix(" pp")
        flag = "**≠**" if row.flagged else "ok"
        if row.sensitive:
            flag += " (sensitive to round-off)"
        first = row.test if by_test else label(row.controller)
        lines.append(
            f"| {first} | {row.quantity} | {_fmt(row.paper)} | {_cell(row.shown)} | {diff} | "
            f"{flag} |"
        )
    return lines


def _vec(values: Sequence[float] | np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in values) + "]"


def assumptions(
    experiments: dict[str, Experiment], fit: dict[str, float], setups: Mapping[str, Setup]
) -> list[str]:
    """Every choice the paper leaves open, with the value used (read from the setups)."""
    first = setups["step"]
    steps = first.reference
    amplitude, instants = (
        (_vec(steps.amplitude), _vec(steps.step_time))
        if isinstance(steps, StepReference)
        else ("?", "?")
    )
    gravity = float(np.linalg.norm(first.nominal.model.gravity.linear))
    others = ", ".join(
        f"{test} {setup.settings.duration:g} s" for test, setup in setups.items() if test != "step"
    )
    initial = {
        (_vec(np.zeros(s.plant.n) if s.q0 is None else s.q0),
         _vec(np.zeros(s.plant.n) if s.v0 is None else s.v0))
        for s in setups.values()
    }  # fmt: skip
    starts = "; ".join(f"q(0) = {q} rad, q̇(0) = {v} rad/s" for q, v in sorted(initial))
    period_ms = ", ".join(
        sorted({f"{1e3 * s.settings.control_period:g}" for s in setups.values()})
    )
    saturated = [test for test, s in setups.items() if s.actuators.saturation]
    friction = [test for test, s in setups.items() if s.actuators.friction]
    sensed = [test for test, s in setups.items() if s.sensing is not None]
    effort = _vec(first.plant.model.effortLimit)
    coulomb = _vec(first.plant.model.friction)
    aggregations = ", ".join(sorted({s.config.aggregation for s in setups.values()}))
    out = [
        "Dynamics: rigid-body dynamics of the URDFs (*Parameters used*) by Pinocchio. Eq. (2) "
        "as printed omits I2 from D11; the simulation uses the rigid-body D11 "
        "(docs/paper-notes.md).",
        f"Joint axes: θ = 0 horizontal, positive angles lift the arm; g = {gravity:g} m/s² "
        "(eq. (4)). The links' out-of-plane inertias do not enter planar motion.",
        f"Step amplitudes: {amplitude} rad at t = {instants} s, fitted "
        f"to Table 4's PD+G row (RMS log-residual {fit['rms_log']:.3g}).",
        f"Run lengths: step test {first.settings.duration:g} s (RMSE²·T = ISE in Table 4); "
        f"{others}.",
        f"Initial state: {starts} (the paper does not say).",
    ]
    disturbed = setups.get("disturbance")
    if disturbed is not None and isinstance(disturbed.disturbance, StepDisturbance):
        d = disturbed.disturbance
        out.append(
            f"Disturbance test: τ_d = {_vec(d.amplitude)} N·m added to the controller's torque "
            f"from t = {d.time:g} s (eq. (1))."
        )
    uncertain = setups.get("uncertainty")
    if uncertain is not None:
        out.append(
            f"Model-uncertainty test: the plant is `{uncertain.plant.source.urdf.name}` "
            f"(Table 7); the controllers keep `{uncertain.nominal.source.urdf.name}` (their Ĝ "
            "is Table 1's)."
        )
    out += [
        f"Controller: discrete, sampled every {period_ms} ms, torque held between samples; "
        f"the plant integrated by `{first.settings.integrator}`, {first.step_note}.",
        "Actuators: "
        + (f"torque saturation in {', '.join(saturated)}" if saturated else "no torque saturation")
        + f" (the URDF's effort limits are {effort} N·m), "
        + (f"Coulomb friction in {', '.join(friction)}" if friction else "no Coulomb friction")
        + f" (the URDF's friction is {coulomb} N·m); "
        + (
            f"sensor models in {', '.join(sensed)}."
            if sensed
            else "ideal sensors (the controller sees the true q, q̇)."
        ),
        f"Indices: aggregation `{aggregations}` over the joints (*Glossary*); `sum` is the "
        "one that fits Table 4 (`pdrbf fit-steps --aggregation all`).",
    ]
    return out


def _roundoff_assumption(result: Reproduction) -> list[str]:
    """How the round-off ensembles were made, and what "sensitive to round-off" means (none:
    not run)."""
    sample = next((item for pair in result.ensembles.values() for item in pair.values()), None)
    if sample is None:
        return ["Round-off: not measured (`--roundoff 0`): single runs only."]
    longest = max(setup.settings.duration for setup in result.setups.values())
    return [
        f"Round-off: every reported run is rerun as {sample.size} runs in lock-step, from q(0) "
        f"and from q(0) + δ with δ drawn uniformly in ±{sample.offset:g} rad per joint "
        "(seeded). Each index (ITAE, ISE, IAE, RMSE, each joint's settling time and overshoot) "
        "is summarised by its median and 5 % and 95 % quantiles over those runs, with a "
        f"{100 * MEDIAN_CONFIDENCE:g} % order-statistic interval for the median; a run whose "
        f"every index has a 5–95 % spread within {100 * SPREAD_THRESHOLD:g} % of its median is "
        "*reproducible to round-off*, else *sensitive to round-off*: its values are shown as "
        "median (5–95 %: quantiles; median in interval), to the figures the spread warrants "
        "(its comparison uses the median), with a finite-time Lyapunov exponent. Offsets of "
        f"{sample.offset:g} rad reveal only an exponent above about ln({SPREAD_THRESHOLD:g}/δ)/T "
        f"(≈ {detectable_exponent(sample.offset, longest):.2g} /s over the {longest:g} s "
        "runs); a weaker sensitivity passes as reproducible."
    ]


def _table_section(result: Reproduction, table: PaperTable) -> list[str]:
    from .diagnosis import figure_paragraph, table_paragraph

    test = table.experiment
    rows = [row for row in result.comparisons if row.table == table.number]
    number = FIGURES[test]
    lines = [f"## Table {table.number}: {table.caption}", "", *_comparison_table(rows), ""]
    for name, note in result.runs[test].diverged.items():
        lines.append(f"- **{name} {note}**: its values are not a result.")
    lines += ["", f"**Diagnosis.** {' '.join(table_paragraph(result, test))}", ""]
    shows = figure_paragraph(result, test)
    return [
        *lines,
        f"![Figure {number}](figure{number}_{test}.png)",
        "",
        *([f"**What Figure {number} shows.** {' '.join(shows)}", ""] if shows else []),
        # Plain text, not a link: the page must stand alone when copied without the folder.
        f"Run details and the other figures (error, torque, weights) are in the results "
        f"folder beside `report.md`: `{test}/README.md` (not part of this page).",
        "",
    ]


def _fit_section(result: Reproduction, experiments: dict[str, Experiment]) -> list[str]:
    fit = result.fit
    if not math.isfinite(fit["rms_log"]):
        return [
            "## Step amplitudes (fit to Table 4, PD+G row only)",
            "",
            f"The PD+G run of the step test {result.runs['step'].diverged.get('pdg', 'diverged')}"
            ": no residual.",
            "",
        ]
    amplitude = _vec(step_amplitudes(experiments["step"].config))
    return [
        "## Step amplitudes (fit to Table 4, PD+G row only)",
        "",
        "The paper does not print the step amplitudes; the step file's were fitted to Table "
        "4's PD+G row (least squares on log ITAE, ISE, IAE). Amplitudes used: "
        f"{amplitude} rad. Relative difference of the PD+G row at these values: "
        f"{fit_summary(fit)}. `pdrbf fit-steps` refits them, and prints these same numbers "
        "for the file's amplitudes (one computation for both).",
        "",
    ]


def _worst(rows: Sequence[Comparison]) -> float:
    """Largest relative difference; ``inf`` when a value is missing or a run diverged."""
    if any(r.note is not None for r in rows):
        return math.inf
    values = [abs(r.relative_difference) for r in rows if r.relative_difference is not None]
    return max(values, default=math.inf)


def _sensitivity_section(result: Reproduction) -> list[str]:
    if not result.sensitivity:
        return []
    lines = [
        "## Sensitivity study (diagnosis only)",
        "",
        "For each test that does not reproduce, each alternative reading of an open choice is",
        "run (both controllers) and compared with the published table. *within* counts the",
        "values that are *ok* (*Glossary*); *worst* is the largest relative difference, in %.",
        "A variant that reproduces a table hints at what the authors did; it does not replace",
        "the as-printed result above. Where a controller's own run is sensitive to round-off,",
        "its run of every variant is a round-off ensemble too: *round-off* is the larger",
        "relative 5–95 % spread of the ITAEs so measured, and sensitive values are shown as",
        "median (5–95 % quantiles).",
        "",
    ]
    for test, rows in result.sensitivity.items():
        base = [row for row in result.comparisons if row.test == test]
        measured = any(row.roundoff is not None for row in rows)
        extra = (" round-off [%] |", "---:|") if measured else ("", "")
        lines += [
            f"### {test} (Table {TABLE_OF[test]})",
            "",
            f"| choice | variant | within {100 * FLAG_THRESHOLD:g} % | worst rel. diff. [%] | "
            f"{label('pdg')} ITAE | {label('pdg_rbfnn')} ITAE |" + extra[0],
            "|---|---|---:|---:|---:|---:|" + extra[1],
            _sensitivity_row("(as in the file)", "—", base, measured),
        ]
        for row in rows:
            note = f" (diverged: {', '.join(row.diverged)})" if row.diverged else ""
            shown = f"{row.variant.label}{note}"
            lines.append(_sensitivity_row(row.variant.choice, shown, row.comparisons, measured))
        fixes = [row.variant.label for row in rows if row.reproduces]
        verdict = (
            f"within {100 * FLAG_THRESHOLD:g} % under {'; '.join(fixes)}"
            if fixes
            else "no single variant reproduces the table"
        )
        best = closest_variant(rows)
        closest = (
            "none (every variant diverged)"
            if best is None
            else f"{best.variant.label} ({best.within}/{len(best.comparisons)} within "
            f"{100 * FLAG_THRESHOLD:g} %)"
        )
        skipped = sum(bool(row.diverged) for row in rows)
        plural = "variant" if skipped == 1 else "variants"
        left_out = f"; {skipped} diverged {plural} left out" if skipped and best else ""
        lines += ["", f"Verdict: {verdict}; closest: {closest}{left_out}.", ""]
    return lines


def _sensitivity_row(
    choice: str, label: str, rows: Sequence[Comparison], roundoff: bool = False
) -> str:
    within = sum(not row.flagged for row in rows)
    worst = _worst(rows)
    line = (
        f"| {choice} | {label} | {within}/{len(rows)} | "
        f"{_fmt(100 * worst, 3) if math.isfinite(worst) else '–'} | "
        f"{_cell(_itae(rows, 'pdg'))} | {_cell(_itae(rows, 'pdg_rbfnn'))} |"
    )
    return line + f" {_roundoff_cell(rows)} |" if roundoff else line


def _roundoff_cell(rows: Sequence[Comparison]) -> str:
    """The larger relative 5–95 % spread of the ITAEs [%], marked when sensitive."""
    spreads = [row.spread for row in rows if row.spread is not None and row.quantity == "ITAE"]
    if not spreads or any(row.note is not None for row in rows):
        return "–"
    worst = max(spread.relative for spread in spreads)
    if not math.isfinite(worst):
        return "neighbours diverged"
    sensitive = " (sensitive)" if any(spread.sensitive for spread in spreads) else ""
    return f"{_fmt(100 * worst, 2)}{sensitive}"


def _cell(text: str) -> str:
    """``text`` safe in a Markdown table cell (a reason such as ``|q̇| = …`` has bars)."""
    return text.replace("|", "\\|")


def _comparison_json(row: Comparison) -> dict[str, Any]:
    return {
        "test": row.test,
        "controller": row.controller,
        "quantity": row.quantity,
        "paper": row.paper,
        "reproduced": row.ours,
        "relative_difference": row.relative_difference,
        # reproduced − paper in the value's unit (pp for percentages), and how it was judged.
        "difference": row.difference,
        "compared": "absolute" if row.absolute else "relative",
        "tolerance": row.tolerance if row.absolute else FLAG_THRESHOLD,
        "flagged": row.flagged,
        "diverged": row.note,
        "roundoff": None if row.spread is None else row.spread.to_dict(),
    }


def _write(result: Reproduction, experiments: dict[str, Experiment]) -> None:
    from .plots import save_figure, tracking_figure

    out = result.out_dir
    for test, run in result.runs.items():
        save_run(run, out / test)
        results = {name: controller_run.result for name, controller_run in run.runs.items()}
        title = f"Figure {FIGURES[test]} (reproduced): {run.experiment.config.title}"
        save_figure(tracking_figure(results, title), out / f"figure{FIGURES[test]}_{test}.png")
    tolerances = {
        "flag_threshold": FLAG_THRESHOLD,
        "zero_tolerance": ZERO_TOLERANCE,
        "points_tolerance": POINTS_TOLERANCE,
        "spread_threshold": SPREAD_THRESHOLD,
    }
    tests = ", ".join(TESTS)
    source = result.setups["step"].source if "step" in result.setups else None
    folder = (
        "experiments/paper"
        if source is None or source.parent.resolve() == default_experiments_dir().resolve()
        else str(source.parent)
    )
    lines = [
        "# Reproduction of the paper's Tables 4, 5, 6, 8, 9 and Figures 5-8",
        "",
        f"Generated by `pdrbf reproduce` from the experiment files of the paper's four tests "
        f"({tests}; `{folder}/*.toml`). Each table puts the value the paper prints "
        "(*paper*, `pdrbf_pin/paper.py`) beside the one computed here from the runs "
        f"(*reproduced*); a value is *ok* when it differs by at most {100 * FLAG_THRESHOLD:g} % "
        f"(a percentage near zero: {ZERO_TOLERANCE:g} percentage points; Table 9: "
        f"{POINTS_TOLERANCE:g} pp), else flagged **≠**. The names, indices, units and words "
        "of the tables: [Glossary](#glossary); the arms, gains and network the runs used: "
        "[Parameters used](#parameters-used); the equations cited: "
        "[Equations cited](#equations-cited).",
        "",
        *glossary(result.setups, **tolerances),
        "## Summary",
        "",
        *[f"- {line.strip()}" for line in result.summary_lines()],
        "",
        *parameter_tables(result.setups),
        *tests_table(result.setups, TABLE_OF),
        *equations(result.setups),
        "## Assumptions",
        "",
        *[f"- {item}" for item in assumptions(experiments, result.fit, result.setups)],
        *[f"- {item}" for item in _roundoff_assumption(result)],
        "",
    ]
    for table in RESULT_TABLES:
        lines += _table_section(result, table)
    from .diagnosis import improvement_paragraph

    improvements = improvement_paragraph(result)
    lines += [
        "## Table 9: % improvement of the proposed controller over PD+G",
        "",
        "Improvement = 100·(PD+G − proposed)/PD+G of each aggregate index, per test; "
        "*difference* = reproduced − paper in percentage points (pp), flagged beyond "
        f"{POINTS_TOLERANCE:g} pp.",
        "",
        *_comparison_table(result.improvements, by_test=True),
        "",
        *([f"**Diagnosis.** {' '.join(improvements)}", ""] if improvements else []),
        *_fit_section(result, experiments),
        *_sensitivity_section(result),
        "The long form of these diagnoses, with the derivations: `docs/paper-notes.md`.",
        "",
    ]
    text = "\n".join(lines)
    atomic_write_text(out / "report.md", text)
    from .report_html import markdown_page

    atomic_write_text(
        out / "report.html", markdown_page(text, out, title="pdrbf-pin: reproduction report")
    )
    summary = {
        "tables": {
            str(number): [
                _comparison_json(row)
                for row in [*result.comparisons, *result.improvements]
                if row.table == number
            ]
            for number in (4, 5, 6, 8, 9)
        },
        "fit": {
            key: (value if math.isfinite(value) else None) for key, value in result.fit.items()
        },
        "roundoff": {
            test: {name: ensemble_summary(ensemble) for name, ensemble in ensembles.items()}
            for test, ensembles in result.ensembles.items()
        },
        "sensitivity": {
            test: [
                {
                    "choice": row.variant.choice,
                    "variant": row.variant.label,
                    "overrides": list(row.variant.overrides),
                    "aggregation": row.variant.aggregation,
                    "within": row.within,
                    "total": len(row.comparisons),
                    "worst": row.worst if math.isfinite(row.worst) else None,
                    "diverged": list(row.diverged),
                    "divergence": list(row.notes),
                    "values": [_comparison_json(item) for item in row.comparisons],
                }
                for row in rows
            ]
            for test, rows in result.sensitivity.items()
        },
    }
    atomic_write_text(out / "reproduction.json", json.dumps(summary, indent=2) + "\n")


def _itae(rows: Sequence[Comparison], controller: str) -> str:
    """The ITAE cell of ``controller``: its value, or its divergence note."""
    row = next(
        (row for row in rows if row.controller == controller and row.quantity == "ITAE"), None
    )
    return "–" if row is None else row.shown
