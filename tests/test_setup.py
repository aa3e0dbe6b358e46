"""Build once: an experiment is validated once and built once into a Setup; the registry."""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REPO, pdrbf

from pdrbf_pin.cli import main
from pdrbf_pin.controllers import PDGravityController, registry
from pdrbf_pin.controllers.registry import BuildContext, ControllerSettings, Gains
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.executors import SerialExecutor
from pdrbf_pin.experiments import Experiment, ExperimentConfig, Setup, run_experiments
from pdrbf_pin.model import ArmModel

PAPER = REPO / "experiments" / "paper"


@pytest.fixture
def counts(monkeypatch):
    """Counts of ArmModel constructions (every loader goes through from_urdf) and of
    experiment validations."""
    seen = {"models": 0, "validations": 0}
    from_urdf = ArmModel.from_urdf.__func__
    validate = ExperimentConfig.model_validate.__func__

    def counting_from_urdf(cls, *args, **kwargs):
        seen["models"] += 1
        return from_urdf(cls, *args, **kwargs)

    def counting_validate(cls, *args, **kwargs):
        seen["validations"] += 1
        return validate(cls, *args, **kwargs)

    monkeypatch.setattr(ArmModel, "from_urdf", classmethod(counting_from_urdf))
    monkeypatch.setattr(ExperimentConfig, "model_validate", classmethod(counting_validate))
    return seen


def test_pdrbf_run_loads_each_model_once_and_validates_once(counts, tmp_path):
    """uncertainty.toml: plant (Table 7) and nominal (Table 1), two controllers."""
    result = CliRunner().invoke(
        main,
        [
            "run",
            str(PAPER / "uncertainty.toml"),
            "--set",
            "duration=0.2",
            "--out",
            str(tmp_path / "r"),
            "--no-figures",
        ],
    )
    assert result.exit_code == 0, result.output
    assert counts == {"models": 2, "validations": 1}


def test_equal_sources_share_one_model(counts):
    setup = Experiment.load(PAPER / "step.toml").build()
    assert setup.plant is setup.nominal
    assert counts["models"] == 1
    variant = setup.with_overrides(["delay_samples=2"])
    assert variant.plant is setup.plant
    assert counts["models"] == 1


def test_setup_fields():
    setup = Experiment.load(PAPER / "uncertainty.toml", ["duration=0.5"]).build()
    assert isinstance(setup, Setup)
    assert setup.plant.n == setup.nominal.n == setup.reference.n == 2
    assert setup.plant is not setup.nominal
    assert setup.settings.duration == 0.5
    assert setup.disturbance is None
    np.testing.assert_array_equal(setup.q0, [0.0, 0.0])
    np.testing.assert_array_equal(setup.step_instants, [0.0, 5.0])
    assert setup.controller_names == ("pdg", "pdg_rbfnn")
    first, second = setup.controller("pdg"), setup.controller("pdg")
    assert isinstance(first, PDGravityController)
    assert first is not second
    with pytest.raises(ConfigError, match="no controller 'lqr'; the file has pdg, pdg_rbfnn"):
        setup.controller("lqr")
    only = setup.with_controllers(["pdg_rbfnn"])
    assert only.controller_names == ("pdg_rbfnn",)
    assert only.plant is setup.plant


def test_sinusoid_setup_has_no_step_instants():
    setup = Experiment.load(PAPER / "sinusoid.toml").build()
    assert setup.step_instants is None
    assert setup.q0 is None or setup.q0.shape == (2,)


def test_serial_and_process_runs_agree():
    experiment = Experiment.load(PAPER / "step.toml", ["duration=0.3"])
    setup = experiment.build()
    serial = run_experiments([setup], executor=SerialExecutor())[0]
    parallel = run_experiments([experiment], jobs=2)[0]
    for name in setup.controller_names:
        np.testing.assert_array_equal(serial.runs[name].result.q, parallel.runs[name].result.q)
        assert serial.runs[name].metrics.aggregate == parallel.runs[name].metrics.aggregate


def test_registry_lists_the_built_in_types_in_order():
    assert registry.names()[:5] == ("pd", "pdg", "ctc", "pdg_rbfnn", "rbfnn_filtered")
    entry = registry.get("pdg_rbfnn")
    # The fields every table has (type, label), then the type's own.
    assert list(entry.config.model_fields)[:4] == ["type", "label", "kp", "kd"]


class DoubledConfig(ControllerSettings):
    type: Literal["doubled_pdg"]
    kp: Gains = None  # [N·m/rad], doubled
    kd: Gains = None  # [N·m·s/rad]


def _build_doubled(config: DoubledConfig, nominal: ArmModel, context: BuildContext):
    kp = 2.0 * np.asarray(config.kp if config.kp is not None else 10.0)
    return PDGravityController(nominal, kp, 5.0 if config.kd is None else config.kd)


@pytest.fixture
def doubled():
    registry.register("doubled_pdg", DoubledConfig, _build_doubled)
    yield
    registry.unregister("doubled_pdg")


def test_a_user_type_plugs_into_experiment_files(doubled, tmp_path):
    experiment = Experiment.load(
        PAPER / "step.toml",
        ["duration=0.2", "controllers.mine.type=doubled_pdg", "controllers.mine.kp=3.0"],
    )
    setup = experiment.build()
    assert setup.controller_names == ("pdg", "pdg_rbfnn", "mine")
    np.testing.assert_array_equal(setup.controller("mine").kp, [6.0, 6.0])
    assert Experiment.from_dict(experiment.to_dict()).config == experiment.config
    with pytest.raises(
        ConfigError,
        match=r"controllers.mine.kq: unknown key; valid keys here: type, label, kp, kd$",
    ):
        Experiment.load(
            PAPER / "step.toml", ["controllers.mine.type=doubled_pdg", "controllers.mine.kq=1"]
        )


def test_register_checks_its_arguments():
    with pytest.raises(ValueError, match="already registered"):
        registry.register("pdg", DoubledConfig, _build_doubled)
    with pytest.raises(ValueError, match="must be a Literal accepting 'other'"):
        registry.register("other", DoubledConfig, _build_doubled)


@pytest.mark.parametrize("command", ["run", "reproduce"])
def test_run_and_reproduce_take_dask(command, tmp_path):
    out = tmp_path / "out"
    args = [str(PAPER / "step.toml")] if command == "run" else []
    result = pdrbf(command, *args, "--out", str(out), "--dask", "tcp://127.0.0.1:9")
    assert result.returncode == 2
    assert "--dask: cannot reach the Dask scheduler at tcp://127.0.0.1:9" in result.stderr
    assert not out.exists()


def test_run_on_a_dask_local_cluster_matches_serial(tmp_path):
    import json

    base = [str(PAPER / "step.toml"), "--set", "duration=0.3", "--json", "--no-figures"]
    serial = pdrbf("run", *base, "--out", str(tmp_path / "a"))
    dask = pdrbf("run", *base, "--out", str(tmp_path / "b"), "--dask", "local", "--jobs", "2")
    assert serial.returncode == dask.returncode == 0, dask.stderr
    assert json.loads(serial.stdout)["controllers"] == json.loads(dask.stdout)["controllers"]
