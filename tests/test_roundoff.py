"""Round-off ensembles: a chaotic run is told apart from a reproducible one."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.experiments import Experiment, run_controller
from pdrbf_pin.metrics import compute_metrics
from pdrbf_pin.roundoff import (
    CHAOS_THRESHOLD,
    Spread,
    initial_offsets,
    roundoff_ensemble,
)
from pdrbf_pin.simulation import simulate

PAPER = REPO / "experiments" / "paper"


def test_spread_is_the_half_range_over_the_mean():
    spread = Spread(np.array([9.0, 10.0, 11.0]))
    assert spread.mean == pytest.approx(10.0, abs=1e-12)
    assert spread.relative == pytest.approx(0.1, abs=1e-12)
    assert spread.chaotic
    assert not Spread(np.array([1.0, 1.0 + 1e-9])).chaotic
    assert Spread(np.zeros(3)).relative == 0.0
    undefined = Spread(np.array([1.0, math.nan]))
    assert not undefined.defined
    assert undefined.relative == math.inf


def test_offsets_are_seeded_distinct_and_bounded():
    offsets = initial_offsets(2, 10, 1e-12, seed=3)
    assert offsets.shape == (10, 2)
    assert np.all(offsets[0] == 0.0)
    assert np.max(np.abs(offsets)) <= 1e-12
    assert len({tuple(row) for row in offsets}) == 10
    np.testing.assert_array_equal(offsets, initial_offsets(2, 10, 1e-12, seed=3))
    with pytest.raises(ConfigError, match="at least 2 members, got 1"):
        initial_offsets(2, 1, 1e-12)
    with pytest.raises(ConfigError, match=r"offset must be positive, got 0\.0"):
        initial_offsets(2, 4, 0.0)


def test_the_step_test_is_reproducible():
    """PD+G on the paper's step test: 1e-12 rad moves no index by more than 1e-9."""
    setup = Experiment.load(PAPER / "step.toml").with_overrides(["duration=6.0"]).build()
    ensemble = roundoff_ensemble(setup, "pdg", members=6)
    assert ensemble.size == 6
    assert not ensemble.chaotic
    _, spread = ensemble.worst()
    assert spread.relative < 1e-9
    # The unperturbed member is the run itself.
    itae = run_controller(setup, "pdg").metrics.index("itae")
    assert ensemble.index("itae").values[0] == pytest.approx(itae, rel=1e-12)


def test_the_1hz_sinusoid_is_chaotic_for_the_proposed_controller():
    """Why round-off ensembles exist: 1e-12 rad changes of q(0) move the proposed
    controller's indices on the 1 Hz sinusoid by far more than the 1 % this toolkit calls
    reproducible, while PD+G on the same test stays put."""
    setup = Experiment.load(PAPER / "sinusoid.toml").build()
    proposed = roundoff_ensemble(setup, "pdg_rbfnn", members=6)
    pdg = roundoff_ensemble(setup, "pdg", members=6)
    _, spread = proposed.worst()
    assert proposed.chaotic
    assert spread.relative > 5 * CHAOS_THRESHOLD
    assert not pdg.chaotic
    assert pdg.worst()[1].relative < 1e-9


def test_unknown_controller_is_refused():
    setup = Experiment.load(PAPER / "step.toml").build()
    with pytest.raises(ConfigError, match="no controller 'pid'"):
        roundoff_ensemble(setup, "pid")


def test_per_run_initial_states_equal_single_runs():
    """simulate with q0 of shape (B, n): each row is the run started there, bit for bit, and
    the streamed metrics use each run's own step amplitude."""
    setup = Experiment.load(PAPER / "step.toml").with_overrides(["duration=2.0"]).build()
    starts = np.array([[0.0, 0.0], [0.1, -0.05], [0.5011, 0.0]])  # the last starts on θ1's target
    arguments = (setup.controller_names[0],)
    batch = simulate(
        [setup.plant] * 3, setup.controller(*arguments), setup.reference, setup.settings, q0=starts
    )
    streamed = simulate(
        [setup.plant] * 3,
        setup.controller(*arguments),
        setup.reference,
        setup.settings,
        q0=starts,
        log="metrics",
    ).metrics()
    for b, start in enumerate(starts):
        single = simulate(
            setup.plant, setup.controller(*arguments), setup.reference, setup.settings, q0=start
        )[0]
        np.testing.assert_array_equal(batch[b].q, single.q)
        logged = compute_metrics(single, step_instants=setup.reference.step_instants())
        for j in range(2):
            for field in ("settling_time_s", "overshoot_pct"):
                ours = getattr(streamed[b].joints[j], field)
                theirs = getattr(logged.joints[j], field)
                assert (ours is None) == (theirs is None), (b, j, field)
                if ours is not None:
                    assert ours == pytest.approx(theirs, rel=1e-9, abs=1e-12)
        assert streamed[b].aggregate.itae == pytest.approx(logged.aggregate.itae, rel=1e-12)
    with pytest.raises(SimulationError, match=r"expected \(2,\) or \(3, 2\) finite values"):
        simulate(
            [setup.plant] * 3,
            setup.controller(*arguments),
            setup.reference,
            setup.settings,
            q0=np.zeros((2, 2)),
        )


def test_run_says_which_controllers_are_chaotic(tmp_path):
    """`pdrbf run --roundoff N`: a verdict per controller on stdout, the ensembles in JSON."""
    out = tmp_path / "sinusoid"
    args = ("run", str(PAPER / "sinusoid.toml"), "--out", str(out), "--no-figures")
    result = pdrbf(*args, "--roundoff", "6")
    assert result.returncode == 0, result.stderr
    assert "round-off (6 runs, q(0) offset by up to 1e-12 rad):" in result.stdout
    assert re.search(r"pdg: reproducible \(indices agree to \de-1\d\)", result.stdout)
    assert re.search(
        r"pdg_rbfnn: chaotic: the value is reproducible only to ±\d+ %", result.stdout
    )
    payload = json.loads(pdrbf(*args, "--force", "--roundoff", "3", "--json").stdout)
    assert payload["roundoff"]["pdg"]["members"] == 3
    assert payload["roundoff"]["pdg"]["chaotic"] is False
    itae = payload["roundoff"]["pdg"]["indices"]["itae"]
    assert itae["members"][0] == pytest.approx(
        payload["controllers"]["pdg"]["aggregate"]["itae"], rel=1e-12
    )


def test_run_refuses_an_ensemble_of_one(tmp_path):
    result = pdrbf(
        "run", str(PAPER / "step.toml"), "--out", str(tmp_path / "x"), "--roundoff", "1"
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "pdrbf: error: --roundoff: a round-off ensemble needs at least 2 runs (0: off), got 1"
    )
    assert not (tmp_path / "x").exists()


def test_member_zero_is_the_single_run_even_with_sensor_noise():
    """Every member sees the single run's noise draw: only q(0) differs."""
    setup = (
        Experiment.load(PAPER / "step.toml")
        .with_overrides(["duration=3.0", "sensing.position_noise=0.001", "sensing.seed=7"])
        .build()
    )
    assert setup.sensing is not None
    assert not setup.sensing.ideal
    ensemble = roundoff_ensemble(setup, "pdg_rbfnn", members=3)
    single = run_controller(setup, "pdg_rbfnn").metrics
    ideal = run_controller(setup.with_overrides(["sensing.position_noise=0.0"]), "pdg_rbfnn")
    assert ideal.metrics.index("ise") != pytest.approx(single.index("ise"), rel=1e-6)
    for key in ("itae", "ise", "iae", "rmse"):
        assert ensemble.index(key).values[0] == pytest.approx(single.index(key), rel=1e-12)
    # The noise dominates a 1e-12 rad offset: had the members drawn their own noise, the
    # spread would be of the noise's size.
    assert ensemble.worst()[1].relative < 1e-6
