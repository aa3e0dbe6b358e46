"""Bring your own controller: ``type = "custom"`` through every command."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_URDF, REPO, pdrbf

from pdrbf_pin.controllers import Controller
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment, load_results, run_controller
from pdrbf_pin.tuning import search_centre

#: The example of docs/controllers.md, exactly as written there.
ISSUE_EXAMPLE = """\
import numpy as np
from pdrbf_pin.controllers import Controller

class MyPD(Controller):
    kind = "my_pd"
    def __init__(self, nominal, kp, kd):
        super().__init__(nominal.n)
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
    def _torque(self, q, v, q_d, v_d, a_d):
        return self.kp * (q_d - q) + self.kd * (v_d - v)
"""

EXPERIMENT = f"""\
name = "mine"
duration = 1.0
[plant]
urdf = "{PAPER_URDF}"
[nominal]
urdf = "{PAPER_URDF}"
[reference]
kind = "step"
amplitude = [0.5, 0.3]
step_time = [0.0, 0.5]
[controllers.pdg]
kp = [49.8072, 18.4379]
kd = [16.0914, 19.6671]
[controllers.mine]
type = "custom"
class = "my_controllers.py:MyPD"
kp = [49.8072, 18.4379]
kd = [16.0914, 19.6671]
"""

BAD = """\
import numpy as np
from pdrbf_pin.controllers import Controller

class NotAController:
    pass

class ThreeTorques(Controller):
    def __init__(self, nominal, kp=1.0):
        super().__init__(nominal.n)
    def _torque(self, q, v, q_d, v_d, a_d):
        return np.zeros(3)

class NotFinite(Controller):
    def __init__(self, nominal, kp=1.0):
        super().__init__(nominal.n)
    def _torque(self, q, v, q_d, v_d, a_d):
        return np.full(q.shape, np.nan)

class Refuses(Controller):
    def __init__(self, nominal, kp=1.0):
        super().__init__(nominal.n)
        raise ValueError("kp must be positive")
"""


@pytest.fixture
def user_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "my_controllers.py").write_text(ISSUE_EXAMPLE, encoding="utf-8")
    (folder / "bad.py").write_text(BAD, encoding="utf-8")
    (folder / "broken_import.py").write_text("import no_such_module_xyz\n", encoding="utf-8")
    (folder / "mine.toml").write_text(EXPERIMENT, encoding="utf-8")
    return folder


def test_the_guide_example_through_every_command(user_dir, tmp_path):
    """run, sweep montecarlo, sweep delay, tune --params kp,kd, verify energy, view."""
    file = str(user_dir / "mine.toml")
    out = tmp_path / "run"
    done = pdrbf("run", file, "--out", str(out), "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"importing MyPD from file {user_dir / 'my_controllers.py'}" in done.stderr
    payload = json.loads(done.stdout)
    assert set(payload["controllers"]) == {"pdg", "mine"}
    # The results directory carries a copy of the file (it reruns where it is moved).
    experiment, runs = load_results(out)
    assert experiment.config.controllers["mine"].class_ == f"{out}/inputs/my_controllers.py:MyPD"
    copied = (out / "inputs" / "my_controllers.py").read_bytes()
    assert copied == (user_dir / "my_controllers.py").read_bytes()
    assert runs["mine"].q.shape == (1001, 2)

    done = pdrbf("verify", "energy", str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "mine: ΔE" in done.stdout

    done = pdrbf("view", str(out), "--html", str(tmp_path / "page.html"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "page.html").stat().st_size > 1000

    mc = tmp_path / "mc"
    done = pdrbf(
        "sweep", "montecarlo", file, "--count", "3", "--perturb", "0.2", "--jobs", "1",
        "--set", "duration=0.3", "--out", str(mc), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "Improvement of mine over pdg" in done.stdout

    done = pdrbf(
        "sweep", "delay", file, "--max-ms", "2", "--jobs", "1", "--set", "duration=0.3",
        "--out", str(tmp_path / "delay"), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "mine: tolerates delays up to" in done.stdout

    done = pdrbf(
        "tune", file, "--controller", "mine", "--params", "kp,kd", "--budget", "10",
        "--jobs", "1", "--set", "duration=0.3", "--out", str(tmp_path / "tuned"), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    tuning = json.loads((tmp_path / "tuned" / "tuning.json").read_text())
    assert set(tuning["best"]) == {"kp", "kd"}
    assert len(tuning["best"]["kp"]) == 2


def test_the_shipped_example_runs():
    setup = Experiment.load(
        REPO / "experiments" / "examples" / "custom_controller.toml", ["duration=0.5"]
    ).build()
    assert setup.controller_names == ("pdg", "mine", "learner")
    runs = {name: run_controller(setup, name) for name in setup.controller_names}
    # MyPD with Table 2's gains is PD: no gravity compensation, a larger error than PD+G.
    assert runs["mine"].metrics.aggregate.itae > runs["pdg"].metrics.aggregate.itae
    learner = runs["learner"].result
    assert learner.signals["bias"].shape == (501, 2)
    assert learner.adaptation_steps == 501  # one per sample
    assert np.abs(learner.signals["bias"][-1]).max() > 0.0


def test_a_batched_user_law_is_used_for_batches_and_matches_the_per_run_one(tmp_path):
    from pdrbf_pin.simulation import simulate

    examples = REPO / "experiments" / "examples"
    base = [
        "duration=0.3",
        "controllers.batched.type=custom",
        f"controllers.batched.class={examples / 'more_controllers.py'}:BatchedPDGLearnedBias",
        "controllers.batched.kp=[49.8072, 18.4379]",
        "controllers.batched.kd=[16.0914, 19.6671]",
        "controllers.batched.rate=2.0",
    ]
    setup = Experiment.load(examples / "custom_controller.toml", base).build()
    batched, per_run = setup.controller("batched"), setup.controller("learner")
    assert type(batched).is_batched()
    assert not type(per_run).is_batched()
    plants = [setup.plant, setup.plant.perturbed({"link2.mass": 1.2})]
    a = simulate(plants, batched, setup.reference, setup.settings)
    b = simulate(plants, per_run, setup.reference, setup.settings)
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.signals["bias"], b.signals["bias"], rtol=0, atol=1e-12)


def test_tuning_finds_parameters_by_constructor_keyword(user_dir):
    setup = Experiment.load(user_dir / "mine.toml").build()
    values = search_centre(setup, "mine", ["kp", "kd"])
    assert values == {"kp": [49.8072, 18.4379], "kd": [16.0914, 19.6671]}
    examples = REPO / "experiments" / "examples" / "custom_controller.toml"
    learner = Experiment.load(examples, ["duration=0.1"]).build()
    assert search_centre(learner, "learner", ["rate"]) == {"rate": [2.0]}
    assert search_centre(learner, "learner", ["period"]) == {"period": [0.001]}
    with pytest.raises(ConfigError, match=r"unknown parameter 'gain'; tunable: .*rate, period"):
        search_centre(learner, "learner", ["gain"])


def test_class_paths_resolve_against_the_file_or_the_working_directory(user_dir, monkeypatch):
    monkeypatch.chdir(user_dir.parent)
    experiment = Experiment.load(
        user_dir / "mine.toml", ["controllers.other.type=custom",
                                 "controllers.other.class=study/bad.py:ThreeTorques"]
    )  # fmt: skip
    config = experiment.config.controllers
    assert config["mine"].class_ == f"{user_dir}/my_controllers.py:MyPD"
    assert config["other"].class_ == f"{user_dir}/bad.py:ThreeTorques"
    # Importable modules are left as they are.
    module = Experiment.load(
        user_dir / "mine.toml",
        ["controllers.mine.class=pdrbf_pin.controllers.pd:PDController"],
    )
    assert module.config.controllers["mine"].class_ == "pdrbf_pin.controllers.pd:PDController"


@pytest.mark.parametrize(
    ("file", "spec", "extra", "message"),
    [
        ("mine", "missing.py:MyPD", [], r"missing.py:MyPD: no such file .*missing.py$"),
        (
            "mine",
            "broken_import.py:X",
            [],
            r"broken_import.py:X: importing .*broken_import.py failed: ModuleNotFoundError: "
            r"No module named 'no_such_module_xyz' \(line 1 of broken_import.py\)",
        ),
        ("mine", "no_such_package_xyz.laws:X", [], r"importing module no_such_package_xyz.laws"),
        (
            "mine",
            "my_controllers.py:MyPID",
            [],
            r"my_controllers.py has no MyPID; it defines MyPD$",
        ),
        ("bad", "bad.py:NotAController", [], r"NotAController is a class that does not derive"),
        ("bad", "bad.py:np", [], r"np is a module that does not derive from"),
        ("mine", "my_controllers.py:MyPD", ["controllers.mine.kq=1"], r"unexpected keyword 'kq'"),
        ("mine", "bad.py:ThreeTorques", [], r"unexpected keyword 'kd'; ThreeTorques takes kp$"),
        ("bad", "bad.py:ThreeTorques", [], r"ThreeTorques returned a torque of shape \(3,\), exp"),
        (
            "bad",
            "bad.py:NotFinite",
            [],
            r"NotFinite returned a non-finite torque \[nan, nan\] at t",
        ),
        ("bad", "bad.py:Refuses", [], r"raised ValueError: kp must be positive \(line 22 of bad"),
        ("bad", "no_colon", [], r"controllers.mine.class: expected 'file.py:Class' or"),
    ],
)
def test_bad_classes_are_one_line_naming_file_class_and_problem(
    user_dir, file, spec, extra, message
):
    # bad.toml: MyPD's table with kp = 1.0 and no kd (the bad classes take kp only).
    text = EXPERIMENT.replace("kd = [16.0914, 19.6671]\n", "", 2).replace(
        "[controllers.pdg]\n", "[controllers.pdg]\nkd = [16.0914, 19.6671]\n"
    )
    (user_dir / "bad.toml").write_text(text.replace("kp = [49.8072, 18.4379]\n", "kp = 1.0\n"))
    experiment_file = user_dir / f"{file}.toml"
    # A path given with --set is relative to the working directory: make it absolute here.
    where = str(user_dir / spec) if ".py:" in spec else spec
    with pytest.raises(ConfigError, match=message) as caught:
        Experiment.load(experiment_file, [f"controllers.mine.class={where}", *extra]).build()
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith(f"{experiment_file}: controllers.mine")


def test_the_cli_says_it_in_one_line_with_exit_2(user_dir, tmp_path):
    done = pdrbf(
        "run", str(user_dir / "mine.toml"), "--set", f"controllers.mine.class={user_dir}/bad.py:NotAController",
        "--out", str(tmp_path / "r"), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 2
    errors = [line for line in done.stderr.splitlines() if line.startswith("pdrbf: error")]
    assert len(errors) == 1
    assert "bad.py:NotAController" in errors[0]
    assert "does not derive from" in errors[0]


def test_the_controller_never_sees_the_plant(user_dir):
    """The constructor gets the nominal model; the plant's θ only enters post-processing."""
    seen: list[object] = []

    class Spy(Controller):
        def __init__(self, nominal, **kwargs):
            super().__init__(nominal.n)
            seen.append(nominal)

        def _torque(self, q, v, q_d, v_d, a_d):
            return np.zeros(self.n)

    import sys
    import types

    module = types.ModuleType("spy_module_for_test")
    module.Spy = Spy  # type: ignore[attr-defined]
    sys.modules["spy_module_for_test"] = module
    try:
        text = EXPERIMENT.replace(
            f'[plant]\nurdf = "{PAPER_URDF}"',
            f'[plant]\nurdf = "{REPO / "urdf" / "arm2dof_table7.urdf"}"',
        )
        (user_dir / "spy.toml").write_text(textwrap.dedent(text))
        setup = Experiment.load(
            user_dir / "spy.toml", ["controllers.mine.class=spy_module_for_test:Spy"]
        ).build()
        setup.controller("mine")
        assert seen
        assert all(model is setup.nominal for model in seen)
        assert setup.nominal is not setup.plant
    finally:
        del sys.modules["spy_module_for_test"]
