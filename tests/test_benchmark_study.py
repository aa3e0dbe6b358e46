"""``pdrbf benchmark STUDY.toml`` (one file states the comparison) and ``--resume`` (an
interrupted benchmark continues from its checkpoints, with the uninterrupted results)."""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import jsonschema
import pytest
from click.testing import CliRunner, Result
from conftest import REPO

from pdrbf_pin import benchmark as bench
from pdrbf_pin._io import file_sha256
from pdrbf_pin.benchmark import CHECKPOINTS, Protocol, check_benchmark, run_benchmark
from pdrbf_pin.cli import benchmark_command, main
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.schema_docs import STUDY_EXAMPLES, study_schema
from pdrbf_pin.study import PROTOCOL, StudyFile, comparison, read_study

PAPER = REPO / "experiments" / "paper"
STEP = PAPER / "step.toml"
SINUSOID = PAPER / "sinusoid.toml"
PAPER_ARM = REPO / "experiments" / "benchmarks" / "paper_arm.toml"
#: Short runs: what is kept and reused is under test, not the step response.
SHORT = "duration=0.2"
#: The results files a resumed benchmark must reproduce byte for byte.
RESULTS = ("benchmark.json", "table.md", "README.md", "samples.csv", "intervals.png")


def study(tmp_path: Path, body: str = "", *, top: str = "") -> Path:
    """A study file in ``tmp_path`` whose test is the paper's step (named relative to it)."""
    path = tmp_path / "study.toml"
    tests = json.dumps([os.path.relpath(STEP, tmp_path)])
    path.write_text(f"{top}[benchmark]\ntests = {tests}\n{body}", encoding="utf-8")
    return path


def table_tests(tmp_path: Path, *sets: list[str], body: str = "") -> Path:
    """A study file in ``tmp_path`` whose tests are the paper's step, a string first, then
    one table-form test per item of ``sets`` (its own ``set``)."""
    step = os.path.relpath(STEP, tmp_path)
    tests = [json.dumps(step)] + [
        f"{{ file = {json.dumps(step)}, set = {json.dumps(own)} }}" for own in sets
    ]
    path = tmp_path / "study.toml"
    path.write_text(f"[benchmark]\ntests = [{', '.join(tests)}]\n{body}", encoding="utf-8")
    return path


def invoke(*args: str | Path) -> Result:
    return CliRunner().invoke(main, ["benchmark", *map(str, args), "--jobs", "1"])


def same_results(a: Path, b: Path) -> None:
    for name in RESULTS:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_the_shipped_study_states_the_paper_comparison() -> None:
    found = read_study(PAPER_ARM)
    assert found is not None
    assert found.tests() == [
        (PAPER / f"{name}.toml").resolve()
        for name in ("step", "sinusoid", "disturbance", "uncertainty")
    ]
    plan = comparison([PAPER_ARM], {}, ())
    assert plan.controllers == ("pdg", "pidg_2dof", "pdg_rbfnn", "pdg_rbfnn_constant")
    assert (plan.protocol.plants, plan.protocol.seed, plan.protocol.generations) == (30, 1, 10)
    assert plan.settings["plants"] == "study"
    assert plan.settings["params"] == "default"
    setups = plan.setups()
    assert check_benchmark(setups, plan.protocol, plan.reference) == (
        list(plan.controllers),
        "pdg",
    )
    ablation = setups[0].config.controllers["pdg_rbfnn_constant"]
    assert (ablation.type, ablation.basis) == ("pdg_rbfnn", "constant")  # type: ignore[attr-defined]
    assert read_study(STEP) is None  # an experiment file is not a study


def test_the_documented_examples_and_the_shipped_study_are_valid() -> None:
    validator = jsonschema.Draft202012Validator(study_schema())
    shipped = tomllib.loads(PAPER_ARM.read_text(encoding="utf-8"))
    for raw in [*({"benchmark": table} for table in STUDY_EXAMPLES), shipped]:
        StudyFile.model_validate(raw)  # raises on an invalid example
        assert list(validator.iter_errors(raw)) == [], raw


@pytest.mark.parametrize(
    ("body", "extra", "message"),
    [
        ("plantz = 6\n", [], "study.toml: benchmark.plantz: unknown key 'plantz' (did you mean 'plants'?)"),
        ('plants = "many"\n', [], "study.toml: benchmark.plants: expected a whole number, got 'many'"),
        ('boxes = "closed"\n', [], "benchmark.boxes: expected one of 'relative', 'closed-loop', got 'closed' (did you mean 'closed-loop'?)"),
        ("plants = 3\n", [], "study.toml: benchmark.plants: expected at least 6 evaluation plants, got 3"),
        ("plants = 8\n", ["--plants", "3"], "error: --plants: expected at least 6 evaluation plants, got 3"),
        ("generations = 4\n", [], "study.toml: benchmark.generations: the protocol tunes for at least 10"),
        ('reference = "pid"\n', [], "study.toml: benchmark.reference: no controller 'pid'"),
        ('controllers = ["pdg", "pdg_rbfn"]\n', [], "study.toml: benchmark.controllers: no controller 'pdg_rbfn' (did you mean 'pdg_rbfnn'?)"),
        ('vary = {"events.0.mass" = [1.0]}\n', [], "study.toml: benchmark.vary.events.0.mass: expected [LOW, HIGH]"),
        ('vary = {"events.0.mass" = [1.0, 2.0]}\n', [], "study.toml: benchmark.vary.events.0.mass: no event 0"),
        ('set = ["controllers.pdg.kp=big"]\n', [], "study.toml: benchmark.set: controllers.pdg.kp: expected a number or a list of numbers, got 'big' (in step.toml)"),
        ('set = ["duration"]\n', [], "study.toml: benchmark.set: expected KEY=VALUE, got 'duration' (in step.toml)"),
        ('set = ["controllers.pdg.kp=big"]\n', ["--set", "controllers.pdg.kp=[1, 2]", "--no-tune", "--plants", "6"], None),
        ('perturb = 1.5\ntune = false\n', [], "study.toml: benchmark.perturb: "),
        ('objective = "itea"\n', [], "study.toml: benchmark.objective: "),
        ('tests = ["nope.toml"]\n', [], "study.toml: benchmark.tests: nope.toml: file not found"),
    ],
)  # fmt: skip
def test_a_bad_study_is_one_line_naming_the_file_and_key(
    tmp_path: Path, body: str, extra: list[str], message: str | None
) -> None:
    path = study(tmp_path, body)
    if body.startswith("tests"):  # the file's own tests
        path.write_text(f"[benchmark]\n{body}", encoding="utf-8")
    result = invoke(path, "--set", SHORT, "--out", tmp_path / "b", *extra)
    if message is None:  # the file's value is replaced: nothing wrong
        assert result.exit_code == 0, result.output
        return
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert result.output.count("pdrbf: error:") == 1
    assert "Traceback" not in result.output
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('name = "x"\n[benchmark]\ntests = ["a.toml"]\n', "study.toml: name: unknown key; valid keys here: benchmark"),
        ("[benchmark]\nplants = 6\n", "study.toml: benchmark.tests: required key is missing"),
        ("[benchmark]\ntests = []\n", "study.toml: benchmark.tests: list at least one experiment file"),
        ('[benchmark]\ntests = [{ fle = "a.toml" }]\n', "study.toml: benchmark.tests[0].fle: unknown key 'fle' (did you mean 'file'?); valid keys here: file, set"),
        ('[benchmark]\ntests = ["a.toml", { set = ["name=b"] }]\n', "study.toml: benchmark.tests[1].file: required key is missing"),
        ('[benchmark]\ntests = [{ file = "a.toml", set = "name=b" }]\n', "study.toml: benchmark.tests[0].set: expected a list of strings, got 'name=b'"),
        ("[benchmark]\ntests = [3]\n", "study.toml: benchmark.tests[0]: expected a string or a table, got 3"),
    ],
)  # fmt: skip
def test_a_study_file_is_validated_as_a_whole(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "study.toml"
    path.write_text(text, encoding="utf-8")
    result = invoke(path)
    assert result.exit_code == 2
    assert message in result.output


def test_a_tests_own_set_comes_between_the_studys_and_the_command_lines(tmp_path: Path) -> None:
    own = ["name=step_b", "duration=0.4", 'title="test"']
    path = table_tests(
        tmp_path, own, body='set = ["duration=0.3", \'title="study"\', \'description="study"\']\n'
    )
    plan = comparison([path], {"set": ['title="command line"']}, {"set"})
    # What every test gets keeps its meaning: the study's set, then --set.
    assert plan.overrides == ("duration=0.3", 'title="study"', 'description="study"',
                              'title="command line"')  # fmt: skip
    assert plan.test_sets == ((), tuple(own))
    assert plan.test_overrides(1) == (*plan.overrides[:3], *own, plan.overrides[3])
    first, second = (setup.experiment.config for setup in plan.setups())
    assert (first.name, first.duration, first.title, first.description) == (
        "step",
        0.3,
        "command line",
        "study",
    )
    assert (second.name, second.duration, second.title, second.description) == (
        "step_b",
        0.4,  # the test's set over the study's
        "command line",  # --set over the test's set
        "study",
    )
    assert [test["set"] for test in plan.origin["tests"]] == [[], own]
    assert plan.origin["tests"][1]["file"] == str(STEP.resolve())


def test_two_tests_of_one_name_are_refused(tmp_path: Path) -> None:
    plan = comparison([table_tests(tmp_path, ["duration=0.3"])], {}, ())
    with pytest.raises(
        ConfigError,
        match=r"study\.toml: benchmark\.tests: tests 0 and 1 are both named 'step'; give each "
        r"a name= in its set",
    ):
        plan.setups()


@pytest.mark.parametrize(
    ("study_set", "own", "extra", "message"),
    [
        ([], ["name=b", "controllers.pdg.kpp=1"], [], "study.toml: benchmark.tests[1].set: controllers.pdg.kpp: unknown key 'kpp' (did you mean 'kp'?); valid keys here: type, label, kp, kd (in step.toml)"),
        ([], ["name=b", "duration"], [], "study.toml: benchmark.tests[1].set: expected KEY=VALUE, got 'duration' (in step.toml)"),
        (["duration=0.3"], ["name=b", "duration=long"], [], "study.toml: benchmark.tests[1].set: duration: expected a number, got 'long' (in step.toml)"),
        (["duration=long"], ["name=b", "duration=0.3"], [], "study.toml: benchmark.set: duration: expected a number, got 'long' (in step.toml)"),
        ([], ["name=b", "duration=long"], ["duration=0.3"], None),  # --set replaces it
    ],
)  # fmt: skip
def test_a_bad_assignment_of_a_tests_set_is_blamed_on_it(
    tmp_path: Path, study_set: list[str], own: list[str], extra: list[str], message: str | None
) -> None:
    body = f"set = {json.dumps(study_set)}\n" if study_set else ""
    plan = comparison([table_tests(tmp_path, own, body=body)], {"set": extra}, {"set"})
    if message is None:
        assert [setup.name for setup in plan.setups()] == ["step", "b"]
        return
    with pytest.raises(ConfigError) as caught:
        plan.setups()
    assert str(caught.value).endswith(message), str(caught.value)
    assert str(caught.value).startswith(str(tmp_path))


def test_cli_one_file_under_two_conditions(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    step = json.dumps(os.path.relpath(STEP, tmp_path))
    faster = ["name=step_fast", "controllers.pdg.kp=[80.0, 30.0]"]
    path.write_text(
        f'[benchmark]\ntests = [\n    {{ file = {step}, set = ["name=step_slow"] }},\n'
        f"    {{ file = {step}, set = {json.dumps(faster)} }},\n]\n",
        encoding="utf-8",
    )
    out = tmp_path / "bench"
    result = invoke(path, "--no-tune", "--plants", "6", "--set", SHORT, "--out", out)
    assert result.exit_code == 0, result.output
    table = (out / "table.md").read_text()
    for name in ("step_slow", "step_fast"):  # one row per condition
        assert name in table, table
    record = json.loads((out / "benchmark.json").read_text())
    assert record["tests"] == ["step_slow", "step_fast"]
    assert [test["set"] for test in record["origin"]["tests"]] == [["name=step_slow"], faster]
    readme = (out / "README.md").read_text()
    assert f"- Test step_fast (`{STEP.resolve()}`), its own set: `name=step_fast`, " in readme


def test_a_study_file_comes_alone(tmp_path: Path) -> None:
    result = invoke(study(tmp_path), STEP)
    assert result.exit_code == 2
    assert "is a study file: give it alone" in result.output


def test_options_given_replace_the_files_values(tmp_path: Path, monkeypatch) -> None:
    path = study(tmp_path, 'plants = 8\nseed = 2\ntune = false\nset = ["duration=0.3"]\n')
    monkeypatch.chdir(tmp_path)
    result = invoke(path, "--plants", "6", "--set", SHORT)  # --out: results/STUDY
    assert result.exit_code == 0, result.output
    out = tmp_path / "results" / "study"
    record = json.loads((out / "benchmark.json").read_text())
    assert (record["protocol"]["plants"], record["protocol"]["seed"]) == (6, 2)
    assert record["protocol"]["tune"] is False
    assert record["origin"]["study"] == {"file": str(path), "sha256": file_sha256(path)}
    settings = record["origin"]["settings"]
    assert (settings["plants"], settings["seed"], settings["index"]) == (
        "command line",
        "study",
        "default",
    )
    assert settings["set"] == "study, command line"
    # --set is applied after the file's set: the runs were 0.2 s long.
    resolved = json.loads((out / CHECKPOINTS / "protocol.json").read_text())
    assert resolved["resolved_experiments"]["step"]["duration"] == 0.2
    readme = (out / "README.md").read_text()
    assert f"- Study file: `{path}` (SHA-256 {file_sha256(path)})." in readme
    assert "- From the command line: plants, set." in readme
    assert "- From the study file: seed, tune, set, tests." in readme


def test_the_commands_defaults_are_the_protocols() -> None:
    # The study's defaults are the protocol's (one copy); the command's are shown in --help
    # and must say the same.
    for option in benchmark_command.params:
        if option.name in PROTOCOL and PROTOCOL[option.name] not in (None, ()):
            assert option.default == PROTOCOL[option.name], option.name


@pytest.fixture
def tiny(monkeypatch) -> Protocol:
    """A protocol below the stated minimums (2 plants, 1 generation, 2 tuning seeds), which
    ``Protocol.check`` lets through here: what is kept and reused is under test."""
    monkeypatch.setattr(bench, "MIN_PLANTS", 2)
    monkeypatch.setattr(bench, "TUNING_GENERATIONS", 1)
    monkeypatch.setattr(bench, "MIN_TUNING_SEEDS", 2)
    return Protocol(
        plants=2, generations=1, tuning_seeds=2, tuning_plants=1, params=("kp",), seed=4
    )


def test_a_resumed_benchmark_gives_the_uninterrupted_results(
    tmp_path: Path, monkeypatch, tiny: Protocol
) -> None:
    setup = Experiment.load(STEP, ["duration=0.1"]).build()
    run = {"setups": [setup], "protocol": tiny, "batch_size": 1}
    whole = tmp_path / "whole"
    run_benchmark(**run, out_dir=whole)  # type: ignore[arg-type]

    real_tune, real_batch = bench.tune, bench._evaluate_batch
    calls = {"tune": 0, "batch": 0}

    def tune(*args, **kwargs):  # stops in the third search of four
        calls["tune"] += 1
        if calls["tune"] == 3:
            raise KeyboardInterrupt
        return real_tune(*args, **kwargs)

    def evaluate(task):  # stops in the second batch of two
        calls["batch"] += 1
        if calls["batch"] == 2:
            raise KeyboardInterrupt
        return real_batch(task)

    part = tmp_path / "part"
    monkeypatch.setattr(bench, "tune", tune)
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(**run, out_dir=part)  # type: ignore[arg-type]
    assert len(list((part / CHECKPOINTS / "tuning").glob("*.json"))) == 2
    assert not (part / "benchmark.json").exists()

    calls["tune"] = 10  # no more stops: count the searches run again
    monkeypatch.setattr(bench, "_evaluate_batch", evaluate)
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(**run, out_dir=part, resume=True)  # type: ignore[arg-type]
    assert calls["tune"] == 12  # the two searches kept were not run again
    assert len(list((part / CHECKPOINTS / "evaluation").glob("*.json"))) == 1

    monkeypatch.setattr(bench, "_evaluate_batch", real_batch)
    monkeypatch.setattr(bench, "tune", real_tune)
    run_benchmark(**run, out_dir=part, resume=True)  # type: ignore[arg-type]
    same_results(part, whole)
    marker = json.loads((part / ".pdrbf-results.json").read_text())
    assert "digests" in marker  # complete: its files are final


def test_resume_refuses_another_protocol_and_keeps_a_users_files(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    args = [STEP, "--no-tune", "--plants", "6", "--set", SHORT, "--out", out]
    assert invoke(*args).exit_code == 0
    again = invoke(*args)  # hours of tuning are not replaced by a repeated command
    assert again.exit_code == 2
    assert "already holds a benchmark's checkpoints; pass --resume to reuse them" in again.output
    (out / "notes.txt").write_text("mine")
    refusals = [
        (["--resume", "--plants", "7"], "cannot resume: its checkpoints are of another "
         "protocol (plants 6 there, 7 now)"),
        (["--resume", "--set", "duration=0.3"], "(test step's experiment differs at duration)"),
        (["--resume", "--controllers", "pdg_rbfnn,pdg"], "controllers pdg, pdg_rbfnn there, "
         "pdg_rbfnn, pdg now"),
    ]  # fmt: skip
    for extra, message in refusals:
        result = invoke(*args, *extra)
        assert result.exit_code == 2, (extra, result.output)
        assert message in result.output
        assert result.output.count("\n") == 1  # one line, refused before anything ran
    assert invoke(*args, "--resume").exit_code == 0
    assert invoke(*args, "--plants", "7", "--force").exit_code == 0  # starts over
    assert json.loads((out / "benchmark.json").read_text())["protocol"]["plants"] == 7
    assert (out / "notes.txt").read_text() == "mine"  # never deleted


def test_cli_interrupted_then_resumed(tmp_path: Path, monkeypatch) -> None:
    args = [STEP, SINUSOID, "--no-tune", "--plants", "6", "--set", SHORT]
    assert invoke(*args, "--out", tmp_path / "whole").exit_code == 0
    real = bench._evaluate_batch
    calls = []

    def evaluate(task):  # stops in the second test's batch
        calls.append(task)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(bench, "_evaluate_batch", evaluate)
    out = tmp_path / "part"
    result = invoke(*args, "--out", out)
    assert result.exit_code == 130
    assert "pdrbf: interrupted; the finished tuning searches and evaluations are kept" in (
        result.output
    )
    assert "--resume" in result.output
    monkeypatch.setattr(bench, "_evaluate_batch", real)
    assert invoke(*args, "--out", out, "--resume").exit_code == 0
    same_results(out, tmp_path / "whole")


def test_the_notes_tables_are_the_results_own_numbers(tmp_path: Path) -> None:
    """experiments/benchmarks/notes_table.py prints docs/paper-notes.md's rows from a
    results folder: every figure read from benchmark.json (3 significant figures), the
    second reference's ratio from a --resume --reference copy; a missing folder is one line,
    exit status 2."""
    import subprocess
    import sys

    out, against = tmp_path / "bench", tmp_path / "against"
    args = [STEP, "--no-tune", "--plants", "6", "--set", SHORT, "--controllers", "pdg,pdg_rbfnn"]
    assert invoke(*args, "--out", out).exit_code == 0
    assert invoke(*args, "--out", against, "--reference", "pdg_rbfnn").exit_code == 0
    script = REPO / "experiments" / "benchmarks" / "notes_table.py"
    shown = subprocess.run(
        [sys.executable, script, out, "--against", against, "--test", "step=the step",
         "--label", "pdg_rbfnn=the RBFNN"],
        capture_output=True, text=True, check=True,
    ).stdout.splitlines()  # fmt: skip
    results = json.loads((out / "benchmark.json").read_text())
    assert shown[0] == (
        "| test | controller | median ITAE [95 % CI] | p95 | diverged | ratio to PD+G [95 % CI] "
        "| ratio to the RBFNN [95 % CI] | tuning seeds' spread |"
    )
    cell = results["table"]["step/pdg_rbfnn"]
    median, ratio = cell["median"], cell["ratio"]
    other = json.loads((against / "benchmark.json").read_text())["table"]["step/pdg"]["ratio"]
    assert shown[3] == (
        f"| the step | the RBFNN | {median['estimate']:.3g} [{median['low']:.3g}, "
        f"{median['high']:.3g}] | {cell['p95']:.3g} | 0 of 6 | {ratio['estimate']:.3g} "
        f"[{ratio['low']:.3g}, {ratio['high']:.3g}] | – | – |"
    )
    assert shown[2].split(" | ")[6] == (
        f"{other['estimate']:.3g} [{other['low']:.3g}, {other['high']:.3g}]"
    )
    missing = subprocess.run(
        [sys.executable, script, tmp_path / "none"], capture_output=True, text=True, check=False
    )
    assert missing.returncode == 2
    assert missing.stderr.count("\n") == 1
    assert "none/benchmark.json: cannot read a benchmark's results" in missing.stderr
