"""The reproduction report: comparisons, the amplitude fit, the sensitivity variants."""

from __future__ import annotations

import json

import pytest
from conftest import REPO

from pdrbf_pin.experiments import Experiment, run_experiment
from pdrbf_pin.paper import TABLE4, TABLE5
from pdrbf_pin.reproduction import (
    TESTS,
    Comparison,
    compare_table,
    fit_step_amplitudes,
    reproduce,
    variants_for,
)

PAPER = REPO / "experiments" / "paper"


@pytest.mark.parametrize(
    ("paper", "ours", "flagged"),
    [
        (1.0, 1.04, False),
        (1.0, 0.951, False),
        (1.0, 1.06, True),
        (0.0, 0.04, False),
        (0.0, 0.07, True),
        (1.0, None, True),
    ],
)
def test_flagging(paper, ours, flagged):
    assert Comparison(4, "step", "pdg", "ITAE", paper, ours).flagged is flagged


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    return reproduce(out, sensitivity=False, jobs=2)


def test_report_has_every_table_and_figure(reproduction):
    out = reproduction.out_dir
    report = (out / "report.md").read_text()
    for number in (4, 5, 6, 8, 9):
        assert f"## Table {number}" in report
    assert "## Assumptions" in report
    for number, test in ((5, "step"), (6, "sinusoid"), (7, "disturbance"), (8, "uncertainty")):
        assert (out / f"figure{number}_{test}.png").stat().st_size > 10_000
        assert (out / test / "metrics.json").is_file()
    summary = json.loads((out / "reproduction.json").read_text())
    assert len(summary["tables"]["9"]) == 16


def test_reproduced_values_are_computed_not_copied(reproduction):
    step = reproduction.runs["step"]
    rows = {
        (row.controller, row.quantity): row for row in reproduction.comparisons if row.table == 4
    }
    ours = step.runs["pdg_rbfnn"].metrics.aggregate.itae
    assert rows[("pdg_rbfnn", "ITAE")].ours == ours
    assert rows[("pdg_rbfnn", "ITAE")].paper == TABLE4.aggregate["pdg_rbfnn"]["itae"]
    sinusoid = {
        (row.controller, row.quantity): row for row in reproduction.comparisons if row.table == 5
    }
    assert sinusoid[("pdg", "ITAE")].ours != TABLE5.aggregate["pdg"]["itae"]


def test_step_test_reproduces_table4_pdg_row(reproduction):
    """The fitted amplitudes put the PD+G row within 1 % and most of Table 4 within 5 %."""
    rows = [row for row in reproduction.comparisons if row.table == 4]
    pdg = [row for row in rows if row.controller == "pdg" and row.relative_difference is not None]
    assert all(abs(row.relative_difference) < 0.01 for row in pdg[:4])
    assert sum(not row.flagged for row in rows) >= 12


def test_fit_recovers_the_file_amplitudes():
    experiment = Experiment.load(PAPER / "step.toml")
    fit = fit_step_amplitudes(experiment, start=[0.45, 0.35])
    assert fit.amplitude == pytest.approx(experiment.config.reference.amplitude, abs=2e-3)
    assert fit.residual_rms < 0.005


@pytest.mark.parametrize("test", TESTS)
def test_variants_are_valid_experiments(tmp_path, test):
    experiment = Experiment.load(PAPER / f"{test}.toml")
    for variant in variants_for(test, experiment, {}):
        if variant.overrides:
            experiment.with_overrides(variant.overrides).check()


def test_sinusoid_diagnosis_slow_sine_started_on_the_reference():
    """Under θ_d = 0.5 sin t started on the reference, the PD+G row of Table 5 is within 8 %."""
    experiment = Experiment.load(PAPER / "sinusoid.toml")
    variant = next(
        v
        for v in variants_for("sinusoid", experiment, {})
        if "starting on the reference" in v.label
    )
    run = run_experiment(experiment.with_overrides(variant.overrides))
    rows = [row for row in compare_table(run, TABLE5) if row.controller == "pdg"]
    assert all(abs(row.relative_difference) < 0.08 for row in rows), [
        (r.quantity, r.relative_difference) for r in rows
    ]
