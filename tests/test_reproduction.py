"""The reproduction report: comparisons, the amplitude fit, the sensitivity variants."""

from __future__ import annotations

import json
import re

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


def _section(report: str, heading: str) -> str:
    start = report.index(heading)
    end = report.find("\n## ", start + 1)
    return report[start : end if end >= 0 else None]


def _diagnosis(section: str) -> str:
    line = next(line for line in section.splitlines() if line.startswith("**Diagnosis.**"))
    return line.removeprefix("**Diagnosis.**").strip()


def test_every_table_is_followed_by_a_diagnosis_with_numbers(reproduction):
    report = (reproduction.out_dir / "report.md").read_text()
    for number in (4, 5, 6, 8, 9):
        text = _diagnosis(_section(report, f"## Table {number}"))
        # A sentence ends at "." (or ")") before a capital; "(proposed) ITAE" does not.
        sentences = re.split(r"(?<=\.)\s+(?=[A-Z])|(?<=\))\s+(?=[A-Z][a-z])", text)
        assert 2 <= len(sentences) <= 5, (number, sentences)
        assert len(re.findall(r"\d+\.\d+", text)) >= 3, text
    assert "Conclusions: see" not in report


def test_diagnosis_numbers_come_from_the_runs(reproduction):
    """The sentences quote the computed values, not the paper's or typed-in ones."""
    report = (reproduction.out_dir / "report.md").read_text()
    disturbance = reproduction.runs["disturbance"].runs
    itae = disturbance["pdg"].metrics.aggregate.itae
    text = _diagnosis(_section(report, "## Table 6"))
    assert f"the run gives {itae:.4g}" in text
    tau_nn = disturbance["pdg_rbfnn"].result.signals["tau_nn"][-1000:].mean(axis=0)
    assert f"τ_NN ends at [{tau_nn[0]:.3g}, {tau_nn[1]:.3g}] N·m" in text
    uncertainty = reproduction.runs["uncertainty"].runs["pdg"].result
    final = uncertainty.error[uncertainty.t >= uncertainty.t[-1] - 1.0].mean(axis=0)
    assert f"its run ends at [{final[0]:.3g}, {final[1]:.3g}] rad" in report
    # Table 7's plant weighs what the model weighs; its gravity moments are smaller.
    table8 = _diagnosis(_section(report, "## Table 8"))
    assert "weighs as much as the model the controllers use (2 kg in all" in table8
    assert "heavier" not in table8
    assert "θ1 10 % smaller (Ĝ over-compensates), θ2 36 % smaller (Ĝ over-compensates)" in table8


def test_figures_are_described(reproduction):
    report = (reproduction.out_dir / "report.md").read_text()
    sinusoid = _section(report, "## Table 5")
    assert "loses the reference from t ≈" in sinusoid
    assert "the weights drift" in sinusoid
    disturbance = _section(report, "## Table 6")
    assert "pushes it toward the target" in disturbance
    table6 = reproduction.runs["disturbance"].runs["pdg_rbfnn"].metrics.aggregate.itae
    table4 = reproduction.runs["step"].runs["pdg_rbfnn"].metrics.aggregate.itae
    assert ("which is why" in disturbance) is (table6 < table4)
    for number in (5, 6, 7, 8):
        assert f"**What Figure {number} shows.**" in report


def test_table9_names_its_tests_and_units(reproduction):
    report = (reproduction.out_dir / "report.md").read_text()
    table9 = _section(report, "## Table 9")
    assert "| test | index | paper [%] | reproduced [%] | difference [pp] |" in table9
    rows = [line for line in table9.splitlines() if line.startswith("| ") and "ITAE" in line]
    assert [row.split("|")[1].strip() for row in rows] == list(TESTS)
    for number in (4, 5, 6, 8):
        section = _section(report, f"## Table {number}")
        assert "| controller | quantity | paper | reproduced | difference | |" in section
        # Each difference carries its unit: % (relative) or pp (a percentage near zero).
        cells = [
            line.split("|")[5].strip()
            for line in section.splitlines()
            if line.startswith("| PD+G")  # PD+G and PD+G+RBFNN (proposed)
        ]
        assert cells
        assert all(re.fullmatch(r"[+-]\d+\.\d+ (%|pp)|–", cell) for cell in cells)


def test_sensitive_and_reproducible_runs_are_told_apart(reproduction):
    """The 1 Hz sinusoid's proposed run is marked sensitive to round-off, its cells the
    median with its 5–95 % quantiles, its sentence with a positive Lyapunov exponent; the step
    test's values are called reproducible to round-off."""
    report = (reproduction.out_dir / "report.md").read_text()
    sinusoid = _section(report, "## Table 5")
    assert "is **sensitive to round-off** — 30 runs whose q(0) differs by up to 1e-12 rad" in (
        sinusoid
    )
    assert re.search(r"finite-time Lyapunov exponent ≈ \d[\d.]* /s", sinusoid)
    proposed = [row for row in reproduction.comparisons if row.test == "sinusoid"]
    sensitive = [row for row in proposed if row.sensitive]
    assert {row.controller for row in sensitive} == {"pdg_rbfnn"}
    for row in sensitive:
        assert row.spread is not None
        assert re.fullmatch(r"\S+ \(5–95 %: \S+–\S+; median in \S+–\S+\)", row.shown)
        assert f"| {row.shown} |" in sinusoid
        assert row.value == pytest.approx(row.spread.median, rel=1e-12)
    step = _section(report, "## Table 4")
    assert "these values are reproducible to round-off" in step
    assert "sensitive" not in step
    assumptions = _section(report, "## Assumptions")
    assert "- Round-off: every reported run is rerun as 30 runs in lock-step" in assumptions
    summary = json.loads((reproduction.out_dir / "reproduction.json").read_text())
    ensemble = summary["roundoff"]["sinusoid"]["pdg_rbfnn"]
    assert ensemble["sensitive"] is True
    assert ensemble["label"] == "sensitive to round-off"
    assert ensemble["lyapunov"]["exponent_per_s"] > 1.0
    assert summary["roundoff"]["step"]["pdg"]["sensitive"] is False
    assert summary["roundoff"]["step"]["pdg"]["lyapunov"] is None


def test_html_report_is_one_self_contained_file(reproduction):
    page = (reproduction.out_dir / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>")
    assert page.count('src="data:image/png;base64,') == 4
    assert 'src="figure' not in page
    assert "http://" not in page
    assert "https://" not in page
    assert "<table>" in page
    assert "Diagnosis." in page


def test_a_diverged_test_is_reported_as_such(tmp_path):
    """With the sinusoid run at a 50 ms control period (it diverges), its table rows, its
    Table 9 rows and its diagnosis say so, and no number of it appears as a result."""
    folder = tmp_path / "paper"
    folder.mkdir()
    urdf = (REPO / "urdf" / "arm2dof.urdf").resolve()
    table7 = (REPO / "urdf" / "arm2dof_table7.urdf").resolve()
    for test in TESTS:
        text = (PAPER / f"{test}.toml").read_text()
        text = text.replace('"../../urdf/arm2dof.urdf"', f'"{urdf}"')
        text = text.replace('"../../urdf/arm2dof_table7.urdf"', f'"{table7}"')
        if test == "sinusoid":
            text = text.replace("control_period = 0.001", "control_period = 0.05")
        (folder / f"{test}.toml").write_text(text)
    result = reproduce(
        tmp_path / "out", experiments_dir=folder, sensitivity=False, roundoff=3, jobs=1
    )
    assert set(result.runs["sinusoid"].diverged) == {"pdg", "pdg_rbfnn"}
    report = (tmp_path / "out" / "report.md").read_text()
    table5 = _section(report, "## Table 5")
    rows = [
        line
        for line in table5.splitlines()
        if line.startswith("| PD+G")  # PD+G and PD+G+RBFNN (proposed)
    ]
    assert len(rows) == 8
    assert all("diverged at t = " in row and "**≠**" in row for row in rows)
    text = _diagnosis(table5)
    assert text.startswith("0 of 8 values are within 5 % of the paper")
    assert "PD+G and PD+G+RBFNN (proposed) diverged (PD+G diverged at t = " in text
    assert "no value of theirs is a result" in text
    assert (
        "Round-off: every one of 3 runs whose q(0) differs by up to 1e-12 rad diverges too" in text
    )
    assert "sensitive" not in text
    assert "reproducible" not in text
    table9 = _section(report, "## Table 9")
    sinusoid = [line for line in table9.splitlines() if line.startswith("| sinusoid")]
    assert all("diverged at t = " in line for line in sinusoid)
    summary = json.loads((tmp_path / "out" / "reproduction.json").read_text())
    assert all(row["reproduced"] is None for row in summary["tables"]["5"])
