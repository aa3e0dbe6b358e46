"""Progress during a run: the engine reports the control samples it simulates, in both loops,
without changing a bit of the results."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO

from pdrbf_pin.engine.run import PROGRESS_UPDATES
from pdrbf_pin.executors import make_executor
from pdrbf_pin.experiments import Experiment, run_experiment, sample_count
from pdrbf_pin.simulation import simulate

STEP = REPO / "experiments" / "paper" / "step.toml"


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("noisy", [False, True])
def test_progress_adds_up_to_the_run_and_changes_no_bit(compiled, noisy):
    overrides = ["duration=3.0"]
    if noisy:  # the compiled loop's blocks are then the noise's, 1024 samples each
        overrides += ["sensing.position_noise=1e-4"]
    setup = Experiment.load(STEP, overrides).build()
    counts: list[int] = []

    def run(progress):
        return simulate(
            [setup.plant, setup.plant],
            setup.controller("pdg_rbfnn"),
            setup.reference,
            setup.settings,
            sensing=setup.sensing,
            compiled=compiled,
            progress=progress,
        )

    quiet, heard = run(None), run(counts.append)
    assert sum(counts) == setup.settings.samples + 1
    expected = 3 if noisy and compiled else PROGRESS_UPDATES  # 3001 samples: 3 noise blocks
    assert len(counts) >= expected
    for a, b in zip(quiet, heard, strict=True):
        assert np.array_equal(a.q, b.q)
        assert np.array_equal(a.tau, b.tau)


def test_a_run_on_workers_reports_each_run_when_it_ends():
    setup = Experiment.load(STEP, ["duration=0.5"]).build()
    counts: list[int] = []
    with make_executor(2) as executor:
        run_experiment(setup, executor=executor, samples=counts.append)
    assert counts == [setup.settings.samples + 1] * 2
    assert sum(counts) == sample_count(setup, len(setup.controller_names))
