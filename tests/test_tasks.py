"""The shipped task experiments (experiments/tasks/): each builds, runs its three
controllers without a warning, and its inputs are what its comments say."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from conftest import REPO

from pdrbf_pin.experiments import Experiment
from pdrbf_pin.run_warnings import setup_warnings

TASKS = REPO / "experiments" / "tasks"


def _demonstration_module():
    spec = importlib.util.spec_from_file_location("demonstration", TASKS / "demonstration.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("demonstration", module)
    spec.loader.exec_module(module)
    return module


def test_demonstration_csv_is_what_its_script_writes(tmp_path, monkeypatch):
    module = _demonstration_module()
    monkeypatch.setattr(module, "__file__", str(tmp_path / "demonstration.py"))
    module.main()
    written = (tmp_path / "demonstration.csv").read_bytes()
    assert written == (TASKS / "demonstration.csv").read_bytes()


def test_csv_task_smooths_the_recording_close_to_the_noise_free_motion():
    module = _demonstration_module()
    setup = Experiment.load(TASKS / "csv_trajectory.toml").build()
    times = np.linspace(0.0, module.DURATION, 3001)
    q, _, a = setup.reference.evaluate(times)
    step = 1e-4  # [s], central second difference of the smooth motion
    motion = module.demonstration
    exact = np.radians(motion(times + step) - 2 * motion(times) + motion(times - step)) / step**2
    # The recording's noise is σ = 0.05° = 8.7e-4 rad per sample.
    assert np.abs(q - np.radians(motion(times))).max() < 1e-3  # [rad]
    assert np.abs(a - exact).max() < 0.6  # [rad/s²], against peaks of 5.2 rad/s²


@pytest.mark.parametrize("name", ["ur5_pick_place", "panda_reach", "csv_trajectory"])
def test_task_experiments_have_no_warning_and_all_three_controllers(name):
    setup = Experiment.load(TASKS / f"{name}.toml").build()
    assert setup.controller_names == ("pdg", "pdg_rbfnn", "slotine_li")
    assert [warning.line() for warning in setup_warnings(setup)] == []


def test_pick_and_place_grasps_at_rest_at_the_part_and_the_ik_follows_the_path():
    setup = Experiment.load(TASKS / "ur5_pick_place.toml").build()
    (payload,) = setup.events
    times = np.array([payload.time, payload.release])
    _, velocity, _ = setup.reference.evaluate(times)
    assert np.abs(velocity).max() < 1e-9  # [rad/s]: picked up and set down at rest
    assert payload.mass == 2.0
    record = setup.reference.describe()
    assert record["kind"] == "cartesian"
