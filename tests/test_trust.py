"""A failed run never looks like a good one: diverged runs, exit codes, error messages, the
typed errors of the library, and tuning's budget."""

from __future__ import annotations

import json
import math
import os
import pickle
import signal
import subprocess
import sys
import time

import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.errors import (
    ConfigError,
    MissingFileError,
    MissingResultsError,
    ModelError,
    PdrbfError,
    ResultsError,
)
from pdrbf_pin.experiments import Experiment, load_results, run_experiment
from pdrbf_pin.experiments.results import format_table, metrics_table
from pdrbf_pin.reproduction import (
    TABLE4,
    Comparison,
    Reproduction,
    SensitivityRow,
    Variant,
    _sensitivity_section,
    compare_table,
)
from pdrbf_pin.sweeps import delay_sweep, montecarlo
from pdrbf_pin.tuning import DIVERGED_PENALTY, MIN_POPULATION, plan, tune

STEP = REPO / "experiments" / "paper" / "step.toml"
GENERIC = REPO / "experiments" / "generic" / "sinusoid.toml"
#: T_c = 50 ms: every controller of the step test diverges within 0.1 s.
DIVERGING = ["duration=1.0", "control_period=0.05"]
#: T_c = 4 ms on perturbed plants: some diverge, some do not.
FRAGILE = ["duration=2.0", "control_period=0.004", "plant_step=0.001", "max_speed=20"]


# ---------------------------------------------------------------------------- diverged runs


def test_diverged_run_exits_3_with_null_metrics(tmp_path):
    out = tmp_path / "r"
    result = pdrbf(
        "run",
        str(STEP),
        "--out",
        str(out),
        "--no-figures",
        "--json",
        *(item for value in DIVERGING for item in ("--set", value)),
    )
    assert result.returncode == 3, result.stderr
    payload = json.loads(result.stdout)
    lines = result.stderr.strip().splitlines()
    assert len([line for line in lines if "diverged at t = " in line]) == 2
    for name in ("pdg", "pdg_rbfnn"):
        entry = payload["controllers"][name]
        assert entry["diverged"] is True
        assert entry["diverged_at"] < 1.0
        assert "exceeds max_speed" in entry["reason"]
        assert all(entry["aggregate"][key] is None for key in ("itae", "ise", "iae", "rmse"))
        assert all(value is None for joint in entry["joints"] for value in joint.values())
        assert any(f"pdrbf: {name} diverged at t = " in line for line in lines)
    assert payload["improvement_pct"]["pdg_rbfnn"] == dict.fromkeys(("itae", "ise", "iae", "rmse"))
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["controllers"]["pdg"]["aggregate"]["itae"] is None
    summary = (out / "README.md").read_text()
    assert "pdg diverged at t = " in summary
    # The tables print the note instead of numbers.
    text = pdrbf(
        "run",
        str(STEP),
        "--out",
        str(tmp_path / "t"),
        "--no-figures",
        "--set",
        DIVERGING[0],
        "--set",
        DIVERGING[1],
    )
    assert text.returncode == 3
    rows = [line for line in text.stdout.splitlines() if line.startswith("pdg ")]
    assert len(rows) == 1
    assert "diverged at t = " in rows[0]
    assert "(|q̇| = " in rows[0]


def test_a_run_that_does_not_diverge_exits_0(tmp_path):
    result = pdrbf(
        "run", str(STEP), "--out", str(tmp_path / "r"), "--no-figures", "--set", "duration=0.3"
    )
    assert result.returncode == 0, result.stderr
    assert "diverged" not in result.stderr


def test_metrics_table_and_figure_titles_say_diverged():
    run = run_experiment(Experiment.load(STEP, DIVERGING))
    table = format_table(metrics_table(run))
    assert "0.0" not in table.split("\n", 1)[1]  # no index of a diverged run is shown
    note = run.runs["pdg"].note
    assert note is not None
    assert note.startswith("diverged at t = ")
    from pdrbf_pin.plots import tracking_figure

    results = {name: item.result for name, item in run.runs.items()}
    figure = tracking_figure(results, "step")
    assert figure._suptitle.get_text() == "step"  # the title stays short: the note is below
    caption = figure._supxlabel.get_text()
    assert caption.startswith("PD+G diverged at t = ")  # named as in the legend


def test_loaded_results_keep_the_divergence(tmp_path):
    from pdrbf_pin.experiments import save_run

    run = run_experiment(Experiment.load(STEP, DIVERGING))
    save_run(run, tmp_path / "d", figures=False)
    _, results = load_results(tmp_path / "d")
    assert results["pdg"].diverged
    assert results["pdg"].reason


def test_montecarlo_counts_diverged_runs_and_leaves_their_metrics_null(tmp_path):
    result = montecarlo(
        Experiment.load(STEP, FRAGILE), count=6, fraction=0.2, seed=1, out_dir=tmp_path / "mc"
    )
    diverged = [row for row in result.rows if row["pdg.diverged"]]
    assert diverged
    assert len(diverged) < len(result.rows)
    for row in diverged:
        assert row["pdg.itae"] is None
        assert row["pdg.rmse"] is None
        assert row["pdg.q1.settling_time_s"] is None
        assert 0 < row["pdg.diverged_at"] < 2.0
        assert "max_speed" in row["pdg.reason"]
    summary = json.loads((tmp_path / "mc" / "summary.json").read_text())
    entry = summary["controllers"]["pdg"]
    assert entry["diverged"] == len(diverged)
    assert entry["runs"] == 6
    assert entry["diverged_samples"][0]["sample"] == diverged[0]["sample"]
    markdown = (tmp_path / "mc" / "summary.md").read_text()
    assert f"| pdg | {len(diverged)} of 6 |" in markdown
    assert f"sample {diverged[0]['sample']} diverged at t = " in markdown
    # The table reads back (resume) with the divergence columns typed as written.
    from pdrbf_pin.sweeps import _parsed

    text = (tmp_path / "mc" / "samples.csv").read_text().splitlines()
    header = text[0].split(",")
    assert {"pdg.diverged_at", "pdg.reason"} <= set(header)
    import csv

    back = [_parsed(row) for row in csv.DictReader((tmp_path / "mc" / "samples.csv").open())]
    assert back == result.rows


def test_delay_sweep_json_has_null_itae_and_the_reason(tmp_path):
    sweep = delay_sweep(Experiment.load(STEP, ["duration=1.0"]), max_ms=8, step_ms=4, jobs=1)
    payload = sweep.to_dict()["controllers"]["pdg"]
    assert payload["diverged"] == [False, True, True]
    assert payload["itae"][0] > 0
    assert payload["itae"][1:] == [None, None]
    assert payload["diverged_at"][0] is None
    assert payload["diverged_at"][1] > 0
    assert "max_speed" in payload["reason"][1]
    delay, note = sweep.first_divergence("pdg")
    assert delay == 4.0
    assert note.startswith("diverged at t = ")


def test_report_rows_of_diverged_variants_are_not_results():
    run = run_experiment(Experiment.load(STEP, DIVERGING))
    rows = compare_table(run, TABLE4)
    assert all(row.ours is None and row.flagged for row in rows)
    assert all(row.note and row.shown.startswith("diverged at t = ") for row in rows)

    def comparisons(value: float | None, note: str | None = None) -> tuple[Comparison, ...]:
        return tuple(
            Comparison(4, "step", controller, "ITAE", 1.0, value, note)
            for controller in ("pdg", "pdg_rbfnn")
        )

    good = SensitivityRow("step", Variant("c", "close"), comparisons(1.2))
    # Partial indices that would look best: the variant diverged, so they are not shown.
    bad = SensitivityRow(
        "step",
        Variant("control period", "T_c = 10 ms"),
        comparisons(None, "diverged at t = 0.3 s (|q̇| = 120 rad/s)"),
        ("pdg", "pdg_rbfnn"),
        ("pdg diverged at t = 0.3 s (|q̇| = 120 rad/s)",),
    )
    report = Reproduction(run, list(comparisons(1.5)), [], {}, {"step": [bad, good]})
    text = "\n".join(_sensitivity_section(report))
    assert "closest: close (0/2 within 5 %); 1 diverged variant left out" in text
    line = next(line for line in text.splitlines() if "T_c = 10 ms" in line)
    # The reason's bars are escaped: the Markdown table keeps its columns.
    note = r"diverged at t = 0.3 s (\|q̇\| = 120 rad/s)"
    assert (
        line
        == f"| control period | T_c = 10 ms (diverged: pdg, pdg_rbfnn) | 0/2 | – | {note} | {note} |"
    )
    only = Reproduction(run, list(comparisons(1.5)), [], {}, {"step": [bad]})
    assert "closest: none (every variant diverged)" in "\n".join(_sensitivity_section(only))


# ---------------------------------------------------------------------------- tuning


def test_tuning_scores_diverged_candidates_as_worst_and_counts_them():
    setup = Experiment.load(STEP, ["duration=1.0", *FRAGILE[1:3]]).build()
    result = tune(setup, controller="pdg", params=["kd"], budget=20, spread=20, seed=0)
    assert 0 < result.diverged < result.evaluations <= 20
    assert math.isfinite(result.best_score)
    assert result.best_score < DIVERGED_PENALTY
    assert all(math.isfinite(value) for value in result.history)


def test_tuning_when_every_candidate_diverges_says_so():
    setup = Experiment.load(STEP, DIVERGING).build()
    result = tune(setup, controller="pdg", params=["kd"], budget=10)
    assert result.all_diverged
    assert result.diverged == result.evaluations == 10
    assert result.best == result.initial
    payload = result.to_dict()
    assert payload["best_score"] is None
    assert payload["initial_score"] is None
    assert payload["all_diverged"] is True


def test_tune_cli_exits_3_when_everything_diverged(tmp_path):
    result = pdrbf(
        "tune",
        str(STEP),
        "--params",
        "kd",
        "--controller",
        "pdg",
        "--budget",
        "5",
        "--jobs",
        "1",
        "--out",
        str(tmp_path / "t"),
        "--set",
        DIVERGING[0],
        "--set",
        DIVERGING[1],
    )
    assert result.returncode == 3
    assert "every one of the 5 candidates of pdg diverged" in result.stderr
    assert json.loads((tmp_path / "t" / "tuning.json").read_text())["best_score"] is None


@pytest.mark.parametrize(("budget", "dims"), [(5, 2), (7, 4), (10, 4), (48, 4), (100, 1)])
def test_tuning_plan_fits_the_budget(budget, dims):
    population, generations = plan(budget, dims)
    assert population >= MIN_POPULATION
    assert population * (1 + generations) <= budget


@pytest.mark.parametrize("budget", [5, 10, 13])
def test_tuning_runs_at_most_its_budget(budget):
    setup = Experiment.load(STEP, ["duration=0.3"]).build()
    calls = []
    result = tune(
        setup, controller="pdg", params=["kp", "kd"], budget=budget, progress=calls.append
    )
    assert result.evaluations == sum(calls) <= budget  # the initial score is one of them
    assert result.best_score <= result.initial_score


def test_tuning_budget_below_one_population_is_refused():
    setup = Experiment.load(STEP, ["duration=0.3"]).build()
    with pytest.raises(ConfigError, match=r"budget: expected a budget >= 5") as caught:
        tune(setup, controller="pdg", params=["kp"], budget=4)
    assert caught.value.field == "budget"
    assert caught.value.value == 4


def test_robust_tuning_of_a_per_run_law():
    setup = Experiment.load(GENERIC, ["duration=0.5"]).build()
    result = tune(setup, controller="ctc", params=["kp"], budget=10, robust=2, seed=0)
    assert result.evaluations <= 10
    assert result.diverged == 0
    assert result.best_score <= result.initial_score


# ---------------------------------------------------------------------------- exit codes


def test_help_lists_the_exit_codes():
    result = pdrbf("--help")
    assert result.returncode == 0
    for text in (
        "Exit codes:",
        "1    a check failed",
        "2    bad input",
        "3    a run diverged",
        "130  interrupted",
    ):
        assert text in result.stdout


@pytest.mark.parametrize("cache", ["warm", "cold"])
def test_ctrl_c_exits_130_with_a_resume_hint(tmp_path, cache):
    """Ctrl-C stops a sweep cleanly, also while numba compiles its kernels (a cold cache:
    llvmlite's ctypes callbacks used to swallow the interrupt, or turn it into an
    AttributeError)."""
    out = tmp_path / "mc"
    env = dict(os.environ)
    if cache == "cold":
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pdrbf_pin.cli",
            "sweep",
            "montecarlo",
            str(STEP),
            "--count",
            "100000",
            "--perturb",
            "0.1",
            "--jobs",
            "1",
            "--batch-size",
            "2",
            "--set",
            "duration=1.0",
            "--out",
            str(out),
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "samples.csv").exists():
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no sample within 120 s"
            time.sleep(0.1)
        process.send_signal(signal.SIGINT)
        # Cold, the interrupt is seen once numba finishes compiling the loop it is in: 50 s
        # on an idle 2-core machine, more when it is loaded.
        _, stderr = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 130, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("pdrbf: interrupted; ")
    assert "--resume" in last
    assert "Traceback" not in stderr
    assert "Exception ignored" not in stderr


# ---------------------------------------------------------------------------- messages


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda t: t.__setitem__("durration", t.pop("duration")),
            r"durration: unknown key 'durration' \(did you mean 'duration'\?\)",
        ),
        (
            lambda t: t.__setitem__("plnat", t.pop("plant")),
            r"plnat: unknown table 'plnat' \(did you mean 'plant'\?\)",
        ),
        (
            lambda t: t["controllers"]["pdg"].__setitem__(
                "kpp", t["controllers"]["pdg"].pop("kp")
            ),
            r"controllers.pdg.kpp: unknown key 'kpp' \(did you mean 'kp'\?\); valid keys here: "
            r"type, label, kp, kd",
        ),
        (
            lambda t: t["controllers"].__setitem__("pdgg", t["controllers"].pop("pdg")),
            r"controllers.pdgg.type: unknown controller type 'pdgg' \(did you mean 'pdg'\?\)",
        ),
        (
            lambda t: t["reference"].__setitem__("kind", "stepp"),
            r"reference.kind: expected one of 'step', 'sinusoid', 'waypoints', 'csv', 'cartesian', got 'stepp' "
            r"\(did you mean 'step'\?\)$",
        ),
        (
            lambda t: t["reference"].pop("kind"),
            r"reference.kind: required key is missing; expected one of 'step', 'sinusoid', 'waypoints', 'csv',"
            r" 'cartesian'$",
        ),
    ],
)
def test_a_typo_names_itself(tmp_path, change, message):
    import tomllib

    import tomli_w

    raw = tomllib.loads(STEP.read_text())
    change(raw)
    path = tmp_path / "typo.toml"
    urdf = (STEP.parent / "../../urdf").resolve()
    path.write_text(tomli_w.dumps(raw).replace("../../urdf", str(urdf)))
    with pytest.raises(ConfigError, match=r"typo\.toml: " + message):
        Experiment.load(path).build()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ('reference.amplitude="big"', "expected a number or a list of numbers, got 'big'"),
        ('reference.amplitude=[1, "a"]', "expected a number or a list of numbers, got [1, 'a']"),
        ('duration="long"', "expected a number, got 'long'"),
        ("delay_samples=1.5", "expected a whole number, got 1.5"),
        (
            'integrator="rk5"',
            "expected one of 'rk4', 'semi_implicit_euler', got 'rk5' (did you mean 'rk4'?)",
        ),
        ('controllers.pdg_rbfnn.layout="stack"', "(did you mean 'stacked'?)"),
        (
            'controllers.pdg_rbfnn.error_scale="autox"',
            "expected a number, a list of numbers, a list of lists of numbers or 'auto', got "
            "'autox' (did you mean 'auto'?)",
        ),
        ("plant=3", "plant: expected a table, got 3"),
        ('initial.q=[0, "a"]', "initial.q: expected a list of numbers, got [0, 'a']"),
        (
            "controllers.pdg_rbfnn.centres=[[1, 0, 1, 0, -1], [0, 1, 0, -1]]",
            "controllers.pdg_rbfnn.centres: ragged: its rows have 5 and 4 entries",
        ),
        ("controllers.pdg_rbfnn.widths=[[1, 2], [3]]", "widths: ragged: its rows have 2 and 1"),
    ],
)
def test_errors_speak_plainly(override, message):
    with pytest.raises(ConfigError) as caught:
        Experiment.load(STEP, [override]).build()
    text = str(caught.value)
    assert message in text
    for internal in ("list[float]", "Input should", "Input tag", "found using", "literal["):
        assert internal not in text


def test_the_cli_shows_the_typo_in_one_line(tmp_path):
    result = pdrbf(
        "run", str(STEP), "--out", str(tmp_path / "x"), "--set", "controllers.pdg.kpp=1"
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"pdrbf: error: {STEP}: controllers.pdg.kpp: unknown key 'kpp' (did you mean 'kp'?); "
        "valid keys here: type, label, kp, kd"
    ]


# ---------------------------------------------------------------------------- typed errors


def test_error_classes_derive_from_the_builtins():
    assert issubclass(ConfigError, ValueError)
    assert issubclass(ModelError, ValueError)
    assert issubclass(MissingFileError, ConfigError)
    assert issubclass(MissingFileError, OSError)
    assert issubclass(MissingResultsError, ResultsError)
    with pytest.raises(FileNotFoundError, match=r"absent\.toml: file not found") as caught:
        Experiment.load(REPO / "absent.toml")
    assert isinstance(caught.value.__cause__, FileNotFoundError)
    with pytest.raises(FileNotFoundError, match="no such results directory"):
        load_results(REPO / "no-such-results")
    with pytest.raises(ValueError, match="duration"):
        Experiment.load(STEP, ['duration="long"'])


def test_library_errors_keep_their_cause_and_typed_data():
    from pydantic import ValidationError

    with pytest.raises(ConfigError) as caught:
        Experiment.load(STEP, ['duration="long"'])
    error = caught.value
    assert (error.field, error.value, error.source) == ("duration", "long", str(STEP))
    assert isinstance(error.__cause__, ValidationError)
    with pytest.raises(ConfigError) as built:
        Experiment.load(STEP, ["controllers.pdg.kp=[1, 2, 3]"]).build()
    assert isinstance(built.value.__cause__, PdrbfError)
    copy = pickle.loads(pickle.dumps(error))  # across processes (executors), data kept
    assert (type(copy), copy.field, copy.value, str(copy)) == (
        ConfigError,
        "duration",
        "long",
        str(error),
    )


def test_library_errors_name_parameters_and_the_cli_names_flags(tmp_path):
    with pytest.raises(ConfigError) as caught:
        montecarlo(Experiment.load(STEP), count=0, fraction=0.1, seed=0, out_dir=tmp_path / "x")
    assert (caught.value.field, caught.value.value) == ("count", 0)
    assert not str(caught.value).startswith("--")
    with pytest.raises(ConfigError) as fraction:
        montecarlo(Experiment.load(STEP), count=2, fraction=2.0, seed=0, out_dir=tmp_path / "x")
    assert fraction.value.field == "fraction"
    result = pdrbf(
        "sweep",
        "montecarlo",
        str(STEP),
        "--count",
        "2",
        "--perturb",
        "2",
        "--out",
        str(tmp_path / "y"),
    )
    assert result.returncode == 2
    assert "pdrbf: error: --perturb: expected a fraction in (0, 1), got 2" in result.stderr
    result = pdrbf("run", str(STEP), "--out", str(tmp_path / "z"), "--set", "duration")
    assert f"{STEP}: --set: expected KEY=VALUE, got 'duration'" in result.stderr
    with pytest.raises(ConfigError) as delay:
        delay_sweep(Experiment.load(STEP), max_ms=-1)
    assert delay.value.field == "max_ms"
