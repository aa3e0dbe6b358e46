"""Outputs a user can trust: the --out / --force rule and the results marker, atomic
replacement, file modes, unwritable outputs, plants that follow their URDF, the progress
display outside a terminal, and the package data of a non-editable install."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
from pathlib import Path

import pytest
from conftest import PAPER_URDF, REPO, pdrbf

from pdrbf_pin._io import (
    MARKER,
    OutputConflictError,
    OutputError,
    OutputExistsError,
    atomic_write_text,
    check_output,
    inspect_output,
    results_directory,
    writes_name,
)
from pdrbf_pin.experiments import Experiment, run_experiment, save_run
from pdrbf_pin.sweeps import montecarlo

STEP = REPO / "experiments" / "paper" / "step.toml"
SHORT = ("--set", "duration=0.3", "--no-figures")


@pytest.fixture
def umask_022():
    previous = os.umask(0o022)
    yield
    os.umask(previous)


@pytest.fixture(scope="module")
def short_run():
    return run_experiment(Experiment.load(STEP, ["duration=0.3"]))


def assert_refused(result, name: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"pdrbf: error: {name}: "), lines[0]
    assert "Traceback" not in result.stderr


def tree(path: Path) -> dict[str, bytes]:
    return {
        str(item.relative_to(path)): item.read_bytes()
        for item in sorted(path.rglob("*"))
        if item.is_file()
    }


# ---------------------------------------------------------------------------- --out, --force


def test_run_out_onto_a_file_leaves_it_intact(tmp_path):
    shutil.copy(REPO / "README.md", tmp_path / "README.md")
    before = (tmp_path / "README.md").read_bytes()
    result = pdrbf("run", str(STEP), *SHORT, "--out", "README.md", cwd=tmp_path)
    assert_refused(result, "README.md")
    assert "is a file, not a results directory" in result.stderr
    assert "pass --force" in result.stderr
    assert (tmp_path / "README.md").read_bytes() == before
    assert os.listdir(tmp_path) == ["README.md"]  # nothing written beside it either


def test_run_out_onto_a_foreign_directory_leaves_it_intact(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("my notes\n")
    result = pdrbf("run", str(STEP), *SHORT, "--out", "mine", cwd=tmp_path)
    assert_refused(result, "mine")
    assert "is a directory pdrbf did not write (it holds notes.txt)" in result.stderr
    assert tree(tmp_path) == {"mine/notes.txt": b"my notes\n"}


def test_rerun_replaces_its_own_results(tmp_path):
    first = pdrbf("run", str(STEP), *SHORT, "--out", "r", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    marker = json.loads((tmp_path / "r" / MARKER).read_text())
    assert marker["command"] == "run"
    assert marker["version"] == "0.1.0"
    assert marker["time"]
    assert set(marker["files"]) == {
        "README.md",
        "experiment.toml",
        "inputs",
        "metrics.json",
        "trajectories",
    }
    second = pdrbf(
        "run", str(STEP), "--set", "duration=0.2", "--no-figures", "--out", "r", cwd=tmp_path
    )
    assert second.returncode == 0, second.stderr
    assert "duration = 0.2" in (tmp_path / "r" / "experiment.toml").read_text()
    assert sorted(os.listdir(tmp_path)) == ["r"]  # no staging or retired folder left


def test_an_empty_directory_is_fine(tmp_path):
    (tmp_path / "empty").mkdir()
    result = pdrbf("run", str(STEP), *SHORT, "--out", "empty", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "empty" / "metrics.json").is_file()


def test_force_writes_beside_foreign_files_and_never_deletes_them(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("my notes\n")
    forced = pdrbf("run", str(STEP), *SHORT, "--out", "mine", "--force", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    assert (tmp_path / "mine" / "notes.txt").read_text() == "my notes\n"
    assert (tmp_path / "mine" / "metrics.json").is_file()
    # Results plus a foreign file: still refused without --force, naming the foreign entry.
    again = pdrbf("run", str(STEP), *SHORT, "--out", "mine", cwd=tmp_path)
    assert_refused(again, "mine")
    assert "holds entries pdrbf did not write (notes.txt)" in again.stderr
    forced = pdrbf("run", str(STEP), *SHORT, "--out", "mine", "--force", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    assert (tmp_path / "mine" / "notes.txt").read_text() == "my notes\n"


def test_force_replaces_a_file(tmp_path):
    (tmp_path / "out").write_text("old\n")
    result = pdrbf("run", str(STEP), *SHORT, "--out", "out", "--force", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "out" / "metrics.json").is_file()


def test_an_interrupted_replacement_leaves_the_old_results(tmp_path, short_run):
    out = save_run(short_run, tmp_path / "r", figures=False)
    before = tree(out)

    def interrupted() -> None:
        with results_directory(out, "run") as staging:
            (staging / "metrics.json").write_text("half")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        interrupted()
    assert tree(out) == before
    assert os.listdir(tmp_path) == ["r"]


def test_library_save_run_follows_the_rule(tmp_path, short_run):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match=r"is a directory pdrbf did not write"):
        save_run(short_run, tmp_path, figures=False)
    assert os.listdir(tmp_path) == ["notes.txt"]
    with pytest.raises(OutputError, match=r"is a directory; expected a file name"):
        check_output(tmp_path, single_file=True)


@pytest.mark.parametrize("command", ["sweep delay", "tune", "perturb --random"])
def test_every_directory_command_refuses_a_foreign_directory(tmp_path, command):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("my notes\n")
    args = {
        "sweep delay": ["sweep", "delay", str(STEP), "--max-ms", "1", "--set", "duration=0.3"],
        "tune": ["tune", str(STEP), "--params", "kp", "--budget", "5", "--set", "duration=0.3"],
        "perturb --random": ["perturb", str(PAPER_URDF), "--random", "0.1", "--count", "2"],
    }[command]
    result = pdrbf(*args, "--out", "mine", cwd=tmp_path)
    assert_refused(result, "mine")
    assert tree(tmp_path) == {"mine/notes.txt": b"my notes\n"}


def test_reproduce_refuses_a_foreign_directory(tmp_path):
    (tmp_path / "paper").mkdir()
    (tmp_path / "paper" / "notes.txt").write_text("my notes\n")
    result = pdrbf("reproduce", "--out", "paper", cwd=tmp_path)
    assert_refused(result, "paper")
    assert tree(tmp_path) == {"paper/notes.txt": b"my notes\n"}


def test_perturb_refuses_to_overwrite_a_urdf_it_did_not_write(tmp_path):
    foreign = tmp_path / "robot.urdf"
    shutil.copy(PAPER_URDF, foreign)  # hand-written: no generated-file header
    before = foreign.read_bytes()
    args = ("perturb", str(PAPER_URDF), "--out", "robot.urdf", "--set", "link1.mass=1.2")
    result = pdrbf(*args, cwd=tmp_path)
    assert_refused(result, "robot.urdf")
    assert "exists and was not written by pdrbf" in result.stderr
    assert foreign.read_bytes() == before
    assert pdrbf(*args, "--force", cwd=tmp_path).returncode == 0
    assert "Generated by `pdrbf perturb`" in foreign.read_text()
    # Its own output it replaces.
    again = pdrbf(*args[:-1], "link1.mass=1.3", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert 'value="1.3"' in foreign.read_text()


def test_perturb_random_replaces_its_own_folder(tmp_path):
    args = ("perturb", str(PAPER_URDF), "--out", "mc", "--random", "0.1", "--seed", "1")
    assert pdrbf(*args, "--count", "3", cwd=tmp_path).returncode == 0
    result = pdrbf(*args, "--count", "2", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert sorted(os.listdir(tmp_path / "mc")) == [
        MARKER,
        "arm2dof_0000.urdf",
        "arm2dof_0001.urdf",
        "manifest.csv",
        "manifest.json",
    ]


# ---------------------------------------------------------------------------- digests


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_into(tmp_path: Path, out: str, *extra: str):
    return pdrbf("run", str(STEP), *SHORT, "--out", out, *extra, cwd=tmp_path)


def test_the_marker_records_a_digest_of_every_file(tmp_path):
    assert run_into(tmp_path, "r").returncode == 0
    out = tmp_path / "r"
    marker = json.loads((out / MARKER).read_text())
    files = {name for name in tree(out) if name != MARKER}
    assert "trajectories/pdg.npz" in files
    assert marker["digests"] == {name: sha256(out / name) for name in sorted(files)}
    # Untouched results are still replaced, with --force or without.
    for extra in ((), ("--force",)):
        again = run_into(tmp_path, "r", *extra)
        assert again.returncode == 0, again.stderr
    assert sorted(os.listdir(tmp_path)) == ["r"]


@pytest.mark.parametrize("force", [(), ("--force",)])
def test_a_results_file_the_user_edited_is_refused(tmp_path, force):
    assert run_into(tmp_path, "r").returncode == 0
    readme = tmp_path / "r" / "README.md"
    readme.write_text(readme.read_text() + "\nMy conclusions.\n")
    before = tree(tmp_path)
    result = run_into(tmp_path, "r", *force)
    assert_refused(result, "r")
    assert "README.md was changed since pdrbf wrote it" in result.stderr
    assert f"does not match the digest recorded in {MARKER}" in result.stderr
    assert "move it away, or choose another --out" in result.stderr
    assert "pass --force" not in result.stderr  # it would not help
    assert tree(tmp_path) == before  # README.md included; nothing left beside it either


@pytest.mark.parametrize("name", ["README.md", "metrics.json"])
@pytest.mark.parametrize("force", [(), ("--force",)])
def test_a_users_own_file_of_a_name_pdrbf_writes_is_refused(tmp_path, name, force):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / name).write_text("mine\n")
    (tmp_path / "mine" / "notes.txt").write_text("my notes\n")
    result = run_into(tmp_path, "mine", *force)
    assert_refused(result, "mine")
    assert f"{name} was not written by pdrbf, and pdrbf writes that name" in result.stderr
    assert "pass --force" not in result.stderr  # it would not help
    assert tree(tmp_path) == {f"mine/{name}": b"mine\n", "mine/notes.txt": b"my notes\n"}


@pytest.mark.parametrize("force", [(), ("--force",)])
def test_a_users_file_inside_a_results_folder_is_refused_and_survives(tmp_path, force):
    assert run_into(tmp_path, "r").returncode == 0
    (tmp_path / "r" / "trajectories" / "mine.npz").write_bytes(b"my data")
    before = tree(tmp_path)
    assert inspect_output(tmp_path / "r").foreign == ("trajectories/mine.npz",)
    result = run_into(tmp_path, "r", *force)
    assert_refused(result, "r")
    assert (
        "trajectories/mine.npz was not written by pdrbf, inside a folder pdrbf replaces"
        in result.stderr
    )
    assert tree(tmp_path) == before


def test_a_marker_without_digests_keeps_the_name_rule(tmp_path):
    """Results written before digests were recorded: the entries the marker lists are the
    toolkit's, whatever they hold now."""
    assert run_into(tmp_path, "r").returncode == 0
    out = tmp_path / "r"
    marker = json.loads((out / MARKER).read_text())
    del marker["digests"]
    (out / MARKER).write_text(json.dumps(marker))
    (out / "README.md").write_text("edited\n")
    (out / "trajectories" / "extra.npz").write_bytes(b"x")
    assert inspect_output(out).state == "results"
    result = run_into(tmp_path, "r")
    assert result.returncode == 0, result.stderr
    assert (out / "README.md").read_text() != "edited\n"
    assert not (out / "trajectories" / "extra.npz").exists()
    assert "digests" in json.loads((out / MARKER).read_text())


def test_library_refusals_of_modified_and_foreign_files(tmp_path, short_run):
    out = save_run(short_run, tmp_path / "r", figures=False)
    (out / "metrics.json").write_text("{}")
    before = tree(tmp_path)
    with pytest.raises(OutputConflictError, match=r"r: metrics\.json was changed since pdrbf"):
        save_run(short_run, out, figures=False, force=True)
    target = inspect_output(out)
    assert (target.state, target.modified) == ("modified", ("metrics.json",))
    assert not target.replaceable()
    assert tree(tmp_path) == before
    # A name the toolkit does not always write is only known to collide once the results are
    # built: still refused then, and the folder left as it was.
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "custom.txt").write_text("mine")
    with (
        pytest.raises(OutputConflictError, match=r"custom\.txt was not written by pdrbf"),
        results_directory(tmp_path / "mine", "run", force=True) as staging,
    ):
        (staging / "custom.txt").write_text("ours")
    assert tree(tmp_path / "mine") == {"custom.txt": b"mine"}
    # An entry of earlier results that the new ones do not have is retired, unless modified.
    with results_directory(tmp_path / "old", "run") as staging:
        (staging / "old.txt").write_text("ours")
    (tmp_path / "old" / "old.txt").write_text("edited")
    before = tree(tmp_path / "old")
    with (
        pytest.raises(OutputConflictError, match=r"old: old\.txt was changed since pdrbf"),
        results_directory(tmp_path / "old", "run", force=True) as staging,
    ):
        (staging / "new.txt").write_text("ours")
    assert tree(tmp_path / "old") == before
    assert sorted(os.listdir(tmp_path)) == ["mine", "old", "r"]


def test_a_montecarlo_folder_is_recorded_once_complete(tmp_path):
    """While a sweep runs its marker has no digests (samples.csv grows, a resume appends to
    it): an interrupted sweep is resumed, not taken for edited; the complete one records
    them, and a summary its user edited is then refused."""
    experiment = Experiment.load(STEP, ["duration=0.3"])
    out = tmp_path / "mc"
    arguments = {"count": 3, "fraction": 0.1, "seed": 1, "batch_size": 1, "out_dir": out}

    def stop(count: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        montecarlo(experiment, progress=stop, **arguments)
    assert "digests" not in json.loads((out / MARKER).read_text())
    assert inspect_output(out).state == "results"
    montecarlo(experiment, resume=True, **arguments)
    marker = json.loads((out / MARKER).read_text())
    files = {name for name in tree(out) if name != MARKER}
    assert marker["digests"] == {name: sha256(out / name) for name in sorted(files)}
    assert inspect_output(out).state == "results"
    montecarlo(experiment, force=True, **arguments)  # untouched: replaced
    (out / "summary.md").write_text("my summary\n")
    before = tree(out)
    for extra in ({"resume": True}, {"force": True}, {}):
        with pytest.raises(OutputConflictError, match=r"summary\.md was changed since pdrbf"):
            montecarlo(experiment, **arguments, **extra)
    assert tree(out) == before


def test_the_names_pdrbf_writes_are_listed(tmp_path):
    """Every top-level entry a command's marker lists is one of WRITTEN_NAMES (what --force
    protects before anything runs), so that list cannot fall behind the commands."""
    experiments = tmp_path / "experiments"
    experiments.mkdir()
    for test in ("step", "sinusoid", "disturbance", "uncertainty"):
        text = (REPO / "experiments" / "paper" / f"{test}.toml").read_text()
        text = text.replace('"../../urdf/', f'"{REPO / "urdf"}/')
        (experiments / f"{test}.toml").write_text(text.replace("duration = ", "duration = 0.3 #"))
    short = ("--set", "duration=0.3")
    commands = {
        "r": ["run", str(STEP), *short],
        "tuned": ["tune", str(STEP), "--params", "kp", "--budget", "5", "--jobs", "1", *short],
        "compared": ["compare", "r", "tuned"],
        "plotted": ["plot", "r", "--format", "svg"],
        "delay": ["sweep", "delay", str(STEP), "--max-ms", "1", *short],
        "mc": [
            "sweep", "montecarlo", str(STEP), "--count", "2", "--perturb", "0.1", "--jobs", "1",
            *short,
        ],
        "urdfs": ["perturb", str(PAPER_URDF), "--random", "0.1", "--count", "2"],
        "bench": ["benchmark", str(STEP), "--plants", "6", "--no-tune", "--jobs", "1", *short],
        "paper": ["reproduce", "--experiments", str(experiments), "--roundoff", "0", "--jobs", "1"],
    }  # fmt: skip
    for out, args in commands.items():
        result = pdrbf(*args, "--out", out, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
    markers = sorted(tmp_path.rglob(MARKER))
    assert len(markers) == len(commands) + 4  # and reproduce's four tests
    for path in markers:
        listed = json.loads(path.read_text())["files"]
        assert listed
        assert [name for name in listed if not writes_name(name)] == [], path
    listed = json.loads((tmp_path / "paper" / MARKER).read_text())["files"]
    assert {"variants", "report.md", "figure5_step.png"} <= set(listed)


# ---------------------------------------------------------------------------- file modes


def modes(path: Path) -> set[tuple[str, int]]:
    items = [path, *path.rglob("*")]
    return {("dir" if p.is_dir() else "file", stat.S_IMODE(p.stat().st_mode)) for p in items}


def test_results_follow_the_umask(tmp_path, umask_022, short_run):
    out = save_run(short_run, tmp_path / "r", figures=True)
    assert modes(out) == {("dir", 0o755), ("file", 0o644)}
    result = pdrbf(
        "sweep", "montecarlo", str(STEP), "--count", "2", "--perturb", "0.1", "--jobs", "1",
        "--set", "duration=0.3", "--out", "mc", cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert modes(tmp_path / "mc") == {("dir", 0o755), ("file", 0o644)}
    urdf = tmp_path / "p.urdf"
    assert (
        pdrbf("perturb", str(PAPER_URDF), "--out", str(urdf), "--set", "link1.mass=2").returncode
        == 0
    )
    assert stat.S_IMODE(urdf.stat().st_mode) == 0o644
    os.umask(0o027)
    atomic_write_text(tmp_path / "x.txt", "x")
    assert stat.S_IMODE((tmp_path / "x.txt").stat().st_mode) == 0o640


def test_perturb_spec_keeps_the_mode_of_the_file_it_regenerates(tmp_path, umask_022):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        f'source = "{PAPER_URDF}"\noutput = "t7.urdf"\nnote = "test"\n[set.link1]\nmass = 1.2\n'
    )
    assert pdrbf("perturb", "--spec", str(spec)).returncode == 0
    output = tmp_path / "t7.urdf"
    assert stat.S_IMODE(output.stat().st_mode) == 0o644
    output.chmod(0o640)
    again = pdrbf("perturb", "--spec", str(spec))
    assert again.returncode == 0, again.stderr
    assert stat.S_IMODE(output.stat().st_mode) == 0o640


# ---------------------------------------------------------------------------- unwritable


@pytest.mark.parametrize(
    ("args", "path"),
    [
        (["run", str(STEP), *SHORT, "--out", "/proc/nope"], "/proc/nope"),
        (["perturb", str(PAPER_URDF), "--out", "/proc/x.urdf", "--set", "link1.mass=1.1"], "/proc/x.urdf"),
        (["perturb", str(PAPER_URDF), "--out", "/proc/nope", "--random", "0.1"], "/proc/nope"),
        (["sweep", "montecarlo", str(STEP), "--count", "2", "--perturb", "0.1", "--set", "duration=0.3", "--out", "/proc/nope"], "/proc/nope"),
        (["sweep", "delay", str(STEP), "--max-ms", "1", "--set", "duration=0.3", "--out", "/proc/nope"], "/proc/nope"),
        (["reproduce", "--out", "/proc/nope"], "/proc/nope"),
    ],
)  # fmt: skip
def test_unwritable_outputs_get_one_line_and_exit_2(tmp_path, args, path):
    result = pdrbf(*args, cwd=tmp_path)
    assert_refused(result, path)
    assert "cannot write" in result.stderr


def test_unwritable_html_page(tmp_path, short_run):
    results = save_run(short_run, tmp_path / "r", figures=False)
    result = pdrbf("view", str(results), "--html", "/proc/x.html")
    assert_refused(result, "/proc/x.html")
    assert "cannot write" in result.stderr


def test_writing_errors_are_toolkit_errors(tmp_path):
    with pytest.raises(OutputError, match=r"^/proc/nope/x\.txt: cannot write \(") as caught:
        atomic_write_text("/proc/nope/x.txt", "x")
    assert isinstance(caught.value, OSError)
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match=r"cannot write: .*file is not a directory"):
        check_output(tmp_path / "file" / "out")


# ---------------------------------------------------------------------------- plants


def test_editing_a_urdf_changes_the_perturbed_plant(tmp_path):
    urdf = tmp_path / "arm.urdf"
    shutil.copy(PAPER_URDF, urdf)
    overrides = [
        f'plant.urdf="{urdf}"',
        "plant.set={link2={mass=1.5}}",
        "plant.scale={link1={mass=2.0}}",
    ]

    def plant() -> dict[str, float]:
        return Experiment.load(STEP, overrides).build().plant.parameters()

    before = plant()
    assert before["link1.mass"] == pytest.approx(2.0)
    assert before["link2.mass"] == pytest.approx(1.5)
    text = urdf.read_text()
    assert text.count('<mass value="1.0"/>') == 2
    urdf.write_text(text.replace('<mass value="1.0"/>', '<mass value="1.25"/>', 1))
    after = plant()
    assert after["link1.mass"] == pytest.approx(2.5)  # the edited mass, scaled
    assert after["link2.mass"] == pytest.approx(1.5)  # still the experiment's value
    assert {k: v for k, v in after.items() if k != "link1.mass"} == pytest.approx(
        {k: v for k, v in before.items() if k != "link1.mass"}
    )


# ---------------------------------------------------------------------------- progress


BARE_WORDS = {"simulating", "plants", "runs"}


def test_no_bare_progress_words_outside_a_terminal(tmp_path):
    runs = [
        pdrbf(
            "sweep", "montecarlo", str(STEP), "--count", "2", "--perturb", "0.1", "--jobs", "1",
            "--set", "duration=0.3", "--out", "mc", cwd=tmp_path,
        ),
        pdrbf(
            "tune", str(STEP), "--params", "kp", "--controller", "pdg", "--budget", "5",
            "--jobs", "1", "--set", "duration=0.3", "--out", "tuned", cwd=tmp_path,
        ),
    ]  # fmt: skip
    for result in runs:
        assert result.returncode == 0, result.stderr
        words = {line.strip() for line in result.stderr.splitlines()}
        assert not words & BARE_WORDS, result.stderr
        assert "[#" not in result.stderr  # no bar fragments either
    tuned = json.loads((tmp_path / "tuned" / MARKER).read_text())
    assert tuned["command"] == "tune"
    assert "tuning.json" in tuned["files"]


# ---------------------------------------------------------------------------- package data


def test_the_commands_defaults_are_package_data():
    from pdrbf_pin.data import paper_experiments_dir, paper_urdf
    from pdrbf_pin.reproduction import default_experiments_dir

    package = Path(__import__("pdrbf_pin").__file__).parent
    assert paper_urdf().is_file()
    assert paper_urdf().resolve().is_relative_to(package.resolve())
    assert default_experiments_dir() == paper_experiments_dir()
    for name in ("step", "sinusoid", "disturbance", "uncertainty"):
        assert (paper_experiments_dir() / f"{name}.toml").is_file()
    # The repository's paths are the same files (links), not copies.
    assert (REPO / "urdf" / "arm2dof.urdf").resolve() == paper_urdf().resolve()
    assert (REPO / "experiments" / "paper").resolve() == paper_experiments_dir().resolve()
