"""``--controllers a,b``: only these controllers of the file, in this order, for run, sweeps,
tune and view; a wrong name is one line naming the closest."""

from __future__ import annotations

import json

import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment

BASELINES = REPO / "experiments" / "baselines" / "step.toml"
SHORT = ("--set", "duration=0.3", "--set", "reference.step_time=0")


def error_lines(result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("pdrbf: error:")]


def test_run_and_view_only_the_chosen_controllers_in_order(tmp_path):
    done = pdrbf(
        "run", str(BASELINES), *SHORT, "--controllers", "slotine_li, pdg", "--json",
        "--no-figures", "--out", "r", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert list(json.loads(done.stdout)["controllers"]) == ["slotine_li", "pdg"]
    assert sorted(path.stem for path in (tmp_path / "r" / "trajectories").iterdir()) == [
        "pdg",
        "slotine_li",
    ]
    page = pdrbf("view", "r", "--controllers", "pdg", "--html", "page.html", cwd=tmp_path)
    assert page.returncode == 0, page.stderr
    text = (tmp_path / "page.html").read_text()
    assert "<title>baselines_step: PD+G</title>" in text


@pytest.mark.parametrize(
    ("command", "message"),
    [
        (
            ("run", str(BASELINES), "--controllers", "pdg,slotine"),
            "--controllers: no controller 'slotine' (did you mean 'slotine_li'?); the "
            "experiment has pdg, pdg_rbfnn, pidg, adaptive_gravity, slotine_li, ctc",
        ),
        (
            ("sweep", "montecarlo", str(BASELINES), "--count", "2", "--perturb", "0.1",
             "--controllers", "pdg,pdg"),
            "--controllers: a controller is named twice in ['pdg', 'pdg']",
        ),
        (
            ("tune", str(BASELINES), "--params", "kp", "--controllers", ","),
            "--controllers: expected one or more of pdg, pdg_rbfnn, pidg",
        ),
    ],
)  # fmt: skip
def test_a_wrong_choice_is_one_line(tmp_path, command, message):
    result = pdrbf(*command, cwd=tmp_path)
    assert result.returncode == 2
    (line,) = error_lines(result)
    assert message in line, line
    assert "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_sweeps_run_the_chosen_controllers(tmp_path):
    done = pdrbf(
        "sweep", "montecarlo", str(BASELINES), *SHORT, "--count", "2", "--perturb", "0.1",
        "--jobs", "1", "--controllers", "pdg,ctc", "--out", "mc", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    header = (tmp_path / "mc" / "samples.csv").read_text().splitlines()[0]
    assert "ctc.itae" in header
    assert "slotine_li.itae" not in header
    delay = pdrbf(
        "sweep", "delay", str(BASELINES), *SHORT, "--max-ms", "1", "--jobs", "1",
        "--controllers", "pdg", "--json", "--out", "d", cwd=tmp_path,
    )  # fmt: skip
    assert delay.returncode == 0, delay.stderr
    assert list(json.loads(delay.stdout)["controllers"]) == ["pdg"]


def test_with_controllers_names_the_closest():
    experiment = Experiment.load(BASELINES)
    with pytest.raises(ConfigError, match=r"no controller 'slotineli' \(did you mean"):
        experiment.with_controllers(["slotineli"])
    assert list(experiment.with_controllers(["ctc", "pdg"]).config.controllers) == ["ctc", "pdg"]
