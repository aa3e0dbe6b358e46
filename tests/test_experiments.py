"""Experiment files: the paper's four, the scriptable contract, overrides and bad input."""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment, run_experiment, save_run

PAPER = REPO / "experiments" / "paper"
STEP = PAPER / "step.toml"


def short(path=STEP, *extra):
    return Experiment.load(path, ["duration=0.2", *extra])


@pytest.mark.parametrize("name", ["step", "sinusoid", "disturbance", "uncertainty"])
def test_paper_files_validate(name):
    experiment = Experiment.load(PAPER / f"{name}.toml")
    experiment.check()
    assert list(experiment.config.controllers) == ["pdg", "pdg_rbfnn"]


def test_step_amplitudes_are_shared():
    amplitudes = {
        name: tomllib.loads((PAPER / f"{name}.toml").read_text())["reference"]["amplitude"]
        for name in ("step", "disturbance", "uncertainty")
    }
    assert len({tuple(value) for value in amplitudes.values()}) == 1


def test_overrides_parse_toml_and_bare_words():
    experiment = Experiment.load(
        STEP, ["reference.amplitude=[0.5, 0.3]", "plant.robot=double_pendulum", "duration=1"]
    )
    assert experiment.config.reference.amplitude == [0.5, 0.3]
    assert experiment.config.plant.robot == "double_pendulum"
    assert experiment.config.plant.urdf is None
    assert experiment.config.duration == 1.0


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["reference.amplitud=[1, 2]"],
            r"reference.amplitud: unknown key 'amplitud' \(did you mean 'amplitude'\?\); "
            r"valid keys here: kind, amplitude, step_time, initial",
        ),
        (["colour=1"], r"colour: unknown key; valid keys here: name, title"),
        (['duration="long"'], r"duration: expected a number, got 'long'"),
        (
            ["controllers.pdg.kq=1"],
            r"controllers.pdg.kq: unknown key; valid keys here: type, label, kp, kd",
        ),
        (
            ['controllers.pdg.type="lqr"'],
            r"controllers.pdg.type: unknown controller type 'lqr'; expected one of pd, pdg, ctc, pdg_rbfnn, rbfnn_filtered",
        ),
        (["duration=-1"], r"duration: expected a positive number, got -1.0"),
        (
            ["control_period=0.001", "plant_step=0.0003"],
            r"plant_step: control_period 0.001 s is not a whole multiple",
        ),
        (
            ["controllers.pdg.kp=[1, 2, 3]"],
            r"controllers.pdg.kp: expected 2 values \(one per joint\)",
        ),
        (['plant.urdf="nowhere.urdf"'], r"plant: /\S*nowhere.urdf: file not found"),
        (['plant.robot="r2d2"'], r"plant.robot: unknown robot 'r2d2'"),
        (["initial.q=[0.0]"], r"initial.q: expected 2 values \(one per joint\), got \[0.0\]"),
        (
            ["reference.amplitude=[0.1, 0.2, 0.3]", "reference.step_time=[0, 1, 2]"],
            r"reference.amplitude: expected 2 values \(one per joint\), got 3: \[0.1, 0.2, 0.3\]",
        ),
        (["duration"], r"overrides: expected KEY=VALUE, got 'duration'"),
    ],
)
def test_bad_input_names_the_key(overrides, message):
    with pytest.raises(ConfigError, match=r"step\.toml: " + message):
        Experiment.load(STEP, overrides).check()


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match=r"absent\.toml: file not found"):
        Experiment.load(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = = 1")
    with pytest.raises(ConfigError, match=r"bad\.toml: malformed TOML"):
        Experiment.load(bad)


def test_results_directory(tmp_path):
    run = run_experiment(short())
    out = save_run(run, tmp_path / "step")
    names = sorted(path.relative_to(out).as_posix() for path in out.rglob("*") if path.is_file())
    assert names == [
        ".pdrbf-results.json",
        "README.md",
        "experiment.toml",
        "figures/error.png",
        "figures/torque.png",
        "figures/tracking.png",
        "figures/weights.png",
        "inputs/plant.urdf",  # plant and nominal are one file: one copy
        "metrics.json",
        "trajectories/pdg.npz",
        "trajectories/pdg_rbfnn.npz",
    ]
    resolved = Experiment.load(out / "experiment.toml").to_dict()
    original = run.experiment.to_dict()
    copy = out / "inputs" / "plant.urdf"
    assert copy.read_bytes() == Path(original["plant"]["urdf"]).read_bytes()
    for section in ("plant", "nominal"):
        assert resolved[section].pop("urdf") == str(copy)
        assert resolved[section].pop("sha256") == hashlib.sha256(copy.read_bytes()).hexdigest()
        # The meshes are looked for where the original URDF is.
        folder = str(Path(original[section].pop("urdf")).parent)
        assert resolved[section].pop("package_dirs") == [folder]
    assert resolved == original


def test_run_json_contract(tmp_path):
    result = pdrbf(
        "run",
        str(STEP),
        "--out",
        str(tmp_path / "r"),
        "--set",
        "duration=0.5",
        "--json",
        "--no-figures",
    )
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    for name in ("pdg", "pdg_rbfnn"):
        entry = payload["controllers"][name]
        assert set(entry["aggregate"]) >= {"itae", "ise", "iae", "rmse"}
        assert len(entry["joints"]) == 2
        assert set(entry["joints"][0]) >= {
            "itae",
            "ise",
            "iae",
            "rmse",
            "settling_time_s",
            "overshoot_pct",
        }
    assert (tmp_path / "r" / "metrics.json").is_file()


def test_run_reports_divergence(tmp_path):
    result = pdrbf(
        "run",
        str(STEP),
        "--out",
        str(tmp_path / "d"),
        "--no-figures",
        "--set",
        "duration=2.0",
        "--set",
        "control_period=0.01",
        "--set",
        "plant_step=0.001",
    )
    assert result.returncode == 3
    assert "diverged at t = " in result.stdout
    assert "pdrbf: pdg diverged at t = " in result.stderr


def test_run_bad_input_writes_nothing(tmp_path):
    out = tmp_path / "never"
    result = pdrbf("run", str(STEP), "--out", str(out), "--set", "controllers.pdg.kp=[1,2,3]")
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1
    assert "controllers.pdg.kp: expected 2 values" in result.stderr
    assert not out.exists()
