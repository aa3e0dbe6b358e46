"""`pdrbf compare` (results side by side), `pdrbf plot` (figures redrawn from trajectories),
and what the figures mark: step instants, disturbance onset, diverged sweep points, counts."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import REPO, pdrbf

from pdrbf_pin._io import check_output, read_marker
from pdrbf_pin.compare import compare_results, plot_results
from pdrbf_pin.errors import ConfigError, MissingResultsError, ResultsError
from pdrbf_pin.experiments import Experiment, load_results, run_experiment, save_run
from pdrbf_pin.plots import (
    Event,
    histogram_figure,
    line_figure,
    run_events,
    tracking_figure,
)

STEP = REPO / "experiments" / "paper" / "step.toml"
DISTURBANCE = REPO / "experiments" / "paper" / "disturbance.toml"
SHORT = ["duration=1.0", "reference.step_time=[0.0, 0.5]"]


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    """Three results directories: the step test, a heavier plant, one whose runs diverge."""
    root = tmp_path_factory.mktemp("results")
    variants = {
        "base": SHORT,
        "heavy": [*SHORT, f"plant.urdf={REPO / 'urdf' / 'arm2dof_table7.urdf'}"],
        "delayed": [*SHORT, "delay_samples=3"],
    }
    out = {}
    for name, overrides in variants.items():
        run = run_experiment(Experiment.load(STEP, overrides))
        out[name] = save_run(run, root / name, figures=False)
    return out


def assert_one_line_exit_2(result, text: str) -> None:
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("pdrbf: error: "), lines[0]
    assert text in lines[0], lines[0]
    assert "Traceback" not in result.stderr


# ---------------------------------------------------------------------------- compare


def test_compare_puts_indices_side_by_side_with_relative_differences(dirs):
    comparison = compare_results([dirs["base"], dirs["heavy"], dirs["delayed"]])
    assert comparison.controllers == ("pdg", "pdg_rbfnn")
    base = json.loads((dirs["base"] / "metrics.json").read_text())
    heavy = json.loads((dirs["heavy"] / "metrics.json").read_text())
    itae0 = base["controllers"]["pdg"]["aggregate"]["itae"]
    itae1 = heavy["controllers"]["pdg"]["aggregate"]["itae"]
    assert comparison.value(1, "pdg", "itae") == itae1
    assert comparison.relative_pct(1, "pdg", "itae") == pytest.approx(
        100 * (itae1 - itae0) / itae0
    )
    assert comparison.cell(1, "pdg", "itae").endswith(f"({100 * (itae1 - itae0) / itae0:+.2f} %)")
    # The delayed runs diverged: no numbers, "diverged at t = … s".
    assert comparison.value(2, "pdg", "itae") is None
    assert comparison.relative_pct(2, "pdg", "itae") is None
    assert comparison.cell(2, "pdg", "ise").startswith("diverged at t = ")
    text = comparison.text()
    assert "diverged at t = " in text
    assert "its indices are not a result" in text
    assert "relative differences: 100·(X − base)/base [%]" in text
    payload = comparison.to_dict()
    cell = payload["controllers"]["pdg"]["itae"][2]
    assert cell["value"] is None
    assert cell["diverged"]
    assert cell["diverged_at"] > 0
    assert payload["controllers"]["pdg"]["itae"][0]["relative_pct"] == 0.0


def test_compare_notes_runs_that_are_not_comparable(dirs, tmp_path):
    longer = save_run(
        run_experiment(Experiment.load(STEP, ["duration=1.5"])), tmp_path / "longer", figures=False
    )
    comparison = compare_results([dirs["base"], longer])
    assert any("differ in duration" in note for note in comparison.notes), comparison.notes


def test_compare_cli_table_json_and_files(dirs, tmp_path):
    result = pdrbf("compare", str(dirs["base"]), str(dirs["delayed"]))
    assert result.returncode == 0, result.stderr
    assert "controller  index  base" in result.stdout
    assert "diverged at t = " in result.stdout
    result = pdrbf("compare", str(dirs["base"]), str(dirs["heavy"]), "--json")
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    assert [entry["label"] for entry in payload["directories"]] == ["base", "heavy"]
    out = tmp_path / "cmp"
    result = pdrbf("compare", str(dirs["base"]), str(dirs["heavy"]), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert {"compare.md", "compare.json", "compare.png"} <= {p.name for p in out.iterdir()}
    assert (out / "compare.png").read_bytes().startswith(b"\x89PNG")


def test_compare_refuses_bad_directories(dirs, tmp_path):
    with pytest.raises(MissingResultsError, match="no such results directory"):
        compare_results([dirs["base"], tmp_path / "nowhere"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ResultsError, match=r"no metrics\.json: expected a results directory"):
        compare_results([dirs["base"], empty])
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metrics.json").write_text("{not json")
    with pytest.raises(ResultsError, match=r"malformed metrics\.json"):
        compare_results([dirs["base"], broken])
    with pytest.raises(ConfigError, match="at least two results directories"):
        compare_results([dirs["base"]])
    assert_one_line_exit_2(
        pdrbf("compare", str(dirs["base"]), str(tmp_path / "nowhere")), "no such results"
    )
    assert_one_line_exit_2(pdrbf("compare", str(dirs["base"]), str(empty)), "no metrics.json")
    assert_one_line_exit_2(pdrbf("compare", str(dirs["base"])), "at least two")


# ---------------------------------------------------------------------------- plot


def test_plot_redraws_the_figures_of_a_results_directory(dirs, tmp_path):
    directory = tmp_path / "r"
    shutil.copytree(dirs["base"], directory)
    result = pdrbf("plot", str(directory))
    assert result.returncode == 0, result.stderr
    names = {path.name for path in (directory / "figures").iterdir()}
    assert {"tracking.png", "error.png", "torque.png", "weights.png"} <= names
    # The marker lists the new folder, so a rerun into the directory is still allowed.
    assert "figures" in read_marker(directory)["files"]
    assert check_output(directory).replaceable()
    out = tmp_path / "svg"
    result = pdrbf("plot", str(directory), "--out", str(out), "--format", "svg")
    assert result.returncode == 0, result.stderr
    assert (out / "tracking.svg").read_text().lstrip().startswith("<?xml")


def test_plot_refuses_bad_directories(tmp_path):
    with pytest.raises(MissingResultsError, match="no such results directory"):
        plot_results(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="no trajectories"):
        plot_results(tmp_path / "empty")
    assert_one_line_exit_2(pdrbf("plot", str(tmp_path / "nowhere")), "no such results")
    assert_one_line_exit_2(pdrbf("plot", str(tmp_path / "empty")), "no trajectories")


# ---------------------------------------------------------------------------- figures


def test_step_instants_and_the_disturbance_onset_are_marked(dirs):
    _, runs = load_results(dirs["base"])
    events = run_events(runs)
    assert [(event.time, event.label) for event in events] == [(0.5, "step, joint 2")]
    assert run_events(runs, [0.0, 0.5]) == events  # the same, given (t = 0 is not marked)
    run = run_experiment(Experiment.load(DISTURBANCE, [*SHORT, "disturbance.time=0.7"]))
    results = {name: item.result for name, item in run.runs.items()}
    onset = [event for event in run_events(results) if event.label == "disturbance"]
    assert [event.time for event in onset] == [pytest.approx(0.7)]
    assert onset[0].joints == ("+3 N·m", "+3 N·m")
    figure = tracking_figure(results, "d")
    texts = [text.get_text() for text in figure.axes[0].texts]
    assert any("disturbance +3 N·m" in text for text in texts), texts
    assert any("step, joint 2" in text for text in texts), texts
    assert len(tracking_figure(results, "d", events=()).axes[0].texts) == 0
    custom = tracking_figure(results, "d", events=[Event(0.2, "valve opens")])
    assert any("valve opens" in text.get_text() for text in custom.axes[1].texts)


def test_a_sinusoid_has_no_step_marks():
    t = np.linspace(0.0, 2.0, 2001)
    assert not run_events({"x": _fake_run(t, np.sin(2 * np.pi * t))})


def _fake_run(t, q_d):
    from pdrbf_pin.simulation import RunResult

    q_d = np.column_stack([q_d, q_d])
    zeros = np.zeros_like(q_d)
    return RunResult(t, q_d, zeros, q_d, zeros, zeros, zeros, zeros.copy())


def test_histograms_count_whole_plants_and_say_what_was_left_out():
    values = np.array([1.0, 2.0, 2.5, np.nan, -1.0])
    figure = histogram_figure({"pdg_rbfnn": values}, xlabel="ITAE improvement [%]")
    axis = figure.axes[0]
    figure.canvas.draw()
    ticks = axis.get_yticks()
    assert np.allclose(ticks, np.round(ticks)), ticks
    assert figure.legends == []  # the legend is the panel's, inside it
    labels = [text.get_text() for text in axis.get_legend().get_texts()]
    assert labels[0] == "PD+G+RBFNN (proposed): 4 plants (1 diverged, left out)"
    assert any(text.startswith("median 1.5") for text in labels), labels
    assert "0 (no difference)" in labels


def test_line_figures_span_the_requested_range_and_mark_missing_points():
    x = np.arange(0.0, 11.0)
    itae = np.where(x < 4, 2.0 + x, np.nan)
    figure = line_figure(x, {"pdg": itae}, xlabel="delay [ms]", ylabel="ITAE", logy=True)
    axis = figure.axes[0]
    low, high = axis.get_xlim()
    assert low <= 0.0
    assert high >= 10.0
    labels = axis.get_legend_handles_labels()[1]
    assert labels == ["PD+G", "PD+G: diverged"]
    crosses = axis.get_lines()[1]
    assert list(crosses.get_xdata()) == [4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
