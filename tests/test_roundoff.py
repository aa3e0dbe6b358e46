"""Round-off and noise ensembles: a sensitive run is told apart from a reproducible one."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from conftest import REPO, pdrbf
from scipy.stats import binom

from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.experiments import Experiment, run_controller
from pdrbf_pin.experiments.runner import run_on_plants
from pdrbf_pin.metrics import AggregateMetrics, JointMetrics, Metrics, compute_metrics
from pdrbf_pin.roundoff import (
    DEFAULT_MEMBERS,
    OVERSHOOT_SCALE,
    SPREAD_THRESHOLD,
    RoundoffEnsemble,
    Spread,
    ensemble_tasks,
    finite_time_lyapunov,
    initial_offsets,
    noise_ensemble,
    roundoff_ensemble,
    verdict,
)
from pdrbf_pin.simulation import simulate

PAPER = REPO / "experiments" / "paper"


def test_spread_is_median_and_quantiles_with_an_order_statistic_interval():
    values = np.arange(1.0, 31.0)  # 30 members: 1, 2, …, 30
    spread = Spread(values)
    assert spread.median == pytest.approx(15.5, abs=1e-12)
    assert spread.low == pytest.approx(np.quantile(values, 0.05), abs=1e-12)
    assert spread.high == pytest.approx(np.quantile(values, 0.95), abs=1e-12)
    assert spread.relative == pytest.approx((spread.high - spread.low) / 15.5, abs=1e-12)
    assert spread.sensitive
    # Binomial(30, 1/2): P(B ≤ 9) ≈ 0.021 ≤ 0.025 < P(B ≤ 10): the 10th and 21st smallest.
    assert spread.median_interval == (10.0, 21.0)
    # A spread of 26: two of its digits, so no decimals.
    assert spread.describe() == "16 (5–95 %: 2–29; median in 10–21)"
    assert Spread(values / 100).describe(" s") == (
        "0.15 s (5–95 %: 0.02–0.29 s; median in 0.10–0.21)"
    )
    assert not Spread(np.array([1.0, 1.0 + 1e-9])).sensitive
    assert Spread(np.zeros(3)).relative == 0.0
    # An overshoot of 0 % in one member and 1e-13 % in another is no sensitivity.
    assert not Spread(np.array([0.0, 1e-13, 0.0]), scale=OVERSHOOT_SCALE).sensitive
    undefined = Spread(np.array([1.0, math.nan]))
    assert not undefined.defined
    assert undefined.applicable
    assert undefined.relative == math.inf
    assert not Spread(np.array([math.nan, math.nan])).applicable


def test_the_median_interval_covers_the_true_median():
    """Coverage of the 95 % interval for the median of 30 members, over 2000 seeded samples
    of a skewed law (lognormal: median 1). The order-statistic interval's coverage is
    1 − 2·P(B ≤ 9) ≈ 0.957 for B ~ Binomial(30, 1/2), whatever the law; 2000 repetitions
    estimate it to ±0.0045 (one standard error), so the tolerance is three of them."""
    rng = np.random.default_rng(20)
    covered = 0
    repetitions = 2000
    for _ in range(repetitions):
        low, high = Spread(rng.lognormal(0.0, 1.0, size=30)).median_interval
        covered += low <= 1.0 <= high
    exact = 1.0 - 2.0 * binom.cdf(9, 30, 0.5)
    assert exact >= 0.95
    assert covered / repetitions == pytest.approx(exact, abs=3 * 0.0045)


def test_lyapunov_fit_recovers_a_known_exponent():
    """Separations that first contract (e^(−2t)) from 1e-12, then grow as e^(5t) until they
    saturate at 1: the growth window starts at the minimum and ends at saturation, and the
    fitted slope is 5 /s to 2 % (the window's ends bend the line a little)."""
    t = np.linspace(0.0, 10.0, 2001)
    growth = np.where(t < 2.0, np.exp(-2.0 * t), np.exp(-4.0) * np.exp(5.0 * (t - 2.0)))
    separation = 1e-12 * growth / (1.0 + 1e-12 * growth)  # saturates at 1
    reference = np.column_stack([np.sin(t), np.cos(t)])  # largest ‖x_0‖ = 1
    directions = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    states = np.stack(
        [reference, *[reference + separation[:, None] * d for d in directions]], axis=0
    )
    estimate = finite_time_lyapunov(t, states)
    assert estimate.exponent == pytest.approx(5.0, rel=0.02)
    assert estimate.start == pytest.approx(2.0, abs=0.01)
    # Saturation: the median separation reaches SATURATION = 1 % of max ‖x_0‖.
    assert estimate.end == pytest.approx(2.0 + (math.log(0.01 / 1e-12) + 4.0) / 5.0, abs=0.01)
    with pytest.raises(ConfigError, match="needs"):
        finite_time_lyapunov(t, states[:1])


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
    """The proposed controller on the paper's step test: 30 runs 1e-12 rad apart agree to
    round-off in every index, settling times and overshoots included."""
    setup = Experiment.load(PAPER / "step.toml").with_overrides(["duration=6.0"]).build()
    ensemble = roundoff_ensemble(setup, "pdg_rbfnn")
    assert ensemble.size == DEFAULT_MEMBERS == 30
    assert not ensemble.sensitive
    assert ensemble.label == "reproducible to round-off"
    assert ensemble.lyapunov is None  # estimated for sensitive runs only
    quantities = ensemble.quantities()
    assert {"settling_time_s_1", "overshoot_pct_1"} <= set(quantities)
    single = run_controller(setup, "pdg_rbfnn").metrics
    for key in ("itae", "ise", "iae", "rmse"):
        spread = quantities[key]
        # The unperturbed member is the run itself; the quantiles equal it to round-off.
        assert spread.values[0] == pytest.approx(single.index(key), rel=1e-12)
        for value in (spread.low, spread.median, spread.high, *spread.median_interval):
            assert value == pytest.approx(single.index(key), rel=1e-9)
    settling = single.joints[0].settling_time_s
    assert quantities["settling_time_s_1"].median == pytest.approx(settling, abs=1e-12)
    assert verdict(ensemble).startswith("reproducible to round-off (every index's 5–95 %")


def test_the_1hz_sinusoid_is_sensitive_for_the_proposed_controller():
    """Why round-off ensembles exist: 1e-12 rad changes of q(0) move the proposed
    controller's indices on the 1 Hz sinusoid by far more than the 1 % this toolkit calls
    reproducible (the separation grows from t ≈ 9 s: 12 s suffice), while PD+G on the same
    test stays put. Neighbouring runs separate exponentially: the fitted exponent is
    positive (≈ 8 /s; asserted above 1 /s, far from the contraction of a stable run)."""
    setup = Experiment.load(PAPER / "sinusoid.toml").with_overrides(["duration=12.0"]).build()
    proposed = roundoff_ensemble(setup, "pdg_rbfnn")
    pdg = roundoff_ensemble(setup, "pdg")
    _, spread = proposed.worst()
    assert proposed.sensitive
    assert proposed.label == "sensitive to round-off"
    assert spread.relative > 5 * SPREAD_THRESHOLD
    assert proposed.lyapunov is not None
    assert proposed.lyapunov.exponent > 1.0
    assert proposed.lyapunov.start < proposed.lyapunov.end <= 12.0
    assert re.fullmatch(
        r"sensitive to round-off: \w+ [\d.]+ \(5–95 %: [\d.]+–[\d.]+; median in [\d.]+–[\d.]+\), "
        r"a 5–95 % spread of [\d.]+ %; finite-time Lyapunov exponent ≈ [\d.]+ /s \(over .+ s\)",
        verdict(proposed),
    )
    assert not pdg.sensitive
    assert pdg.worst()[1].relative < 1e-9


def test_a_noise_ensemble_changes_only_the_seed():
    """Member k of a noise ensemble is the run with the k-th child of the sensing seed, from
    the same q(0); member 0 is the single run; the draws differ."""
    setup = (
        Experiment.load(PAPER / "step.toml")
        .with_overrides(["duration=2.0", "sensing.position_noise=0.001", "sensing.seed=7"])
        .build()
    )
    ensemble = noise_ensemble(setup, "pdg", members=4)
    assert ensemble.kind == "noise"
    assert ensemble.offset == 0.0
    assert ensemble.lyapunov is None
    single = run_controller(setup, "pdg").metrics  # indices from its full log
    assert ensemble.members[0].index("ise") == pytest.approx(single.index("ise"), rel=1e-12)
    for k in range(4):
        alone = run_on_plants(setup, "pdg", [setup.plant], samples=[k]).metrics()[0]
        assert ensemble.members[k].aggregate == alone.aggregate  # same q(0), seed k
    assert len({member.aggregate.ise for member in ensemble.members}) == 4
    assert ensemble.label in ("insensitive to the noise draw", "varies with the noise draw")
    assert verdict(ensemble).startswith(ensemble.label + ": ")
    ideal = Experiment.load(PAPER / "step.toml").build()
    assert ensemble_tasks(ideal, kind="noise") == []
    with pytest.raises(ConfigError, match="a noise ensemble needs sensor noise"):
        noise_ensemble(ideal, "pdg")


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


def test_run_says_which_controllers_are_sensitive(tmp_path):
    """`pdrbf run --roundoff N`: a label per controller on stdout (quantiles and the
    Lyapunov exponent for a sensitive one), the ensembles in JSON."""
    out = tmp_path / "sinusoid"
    args = ("run", str(PAPER / "sinusoid.toml"), "--out", str(out), "--no-figures")
    result = pdrbf(*args, "--set", "duration=12.0", "--roundoff", "30")
    assert result.returncode == 0, result.stderr
    assert "round-off ensemble (30 runs whose q(0) differs by up to 1e-12 rad):" in result.stdout
    assert re.search(
        r"pdg: reproducible to round-off \(every index's 5–95 % spread ≤ \de-1\d of its "
        r"median\)",
        result.stdout,
    )
    assert re.search(
        r"pdg_rbfnn: sensitive to round-off: \w+ [\d.]+ \(5–95 %: .*finite-time Lyapunov "
        r"exponent ≈ [\d.]+ /s",
        result.stdout,
    )
    assert "noise ensemble" not in result.stdout  # ideal sensors
    payload = json.loads(pdrbf(*args, "--force", "--roundoff", "3", "--json").stdout)
    summary = payload["roundoff"]["pdg"]
    assert summary["members"] == 3
    assert summary["sensitive"] is False
    assert summary["label"] == "reproducible to round-off"
    itae = summary["indices"]["itae"]
    assert itae["members"][0] == pytest.approx(
        payload["controllers"]["pdg"]["aggregate"]["itae"], rel=1e-12
    )
    assert itae["q05"] <= itae["median"] <= itae["q95"]
    assert "noise" not in payload


def test_run_adds_a_noise_ensemble_for_noisy_sensors(tmp_path):
    args = (
        "run", str(PAPER / "step.toml"), "--out", str(tmp_path / "x"), "--no-figures",
        "--set", "duration=2.0", "--set", "sensing.position_noise=0.001",
        "--controllers", "pdg", "--roundoff", "4", "--roundoff-offset", "1e-9",
    )  # fmt: skip
    result = pdrbf(*args)
    assert result.returncode == 0, result.stderr
    assert "round-off ensemble (4 runs whose q(0) differs by up to 1e-09 rad):" in result.stdout
    assert "noise ensemble (4 runs with their own sensor-noise seeds (same q(0))):" in (
        result.stdout
    )
    assert re.search(r"  pdg: (insensitive to|varies with) the noise draw: ", result.stdout)
    payload = json.loads(pdrbf(*args, "--force", "--json").stdout)
    assert payload["noise"]["pdg"]["kind"] == "noise"
    assert payload["roundoff"]["pdg"]["offset_rad"] == 1e-9


def test_reproduce_default_members_is_the_library_default():
    from pdrbf_pin.cli import reproduce_command

    option = next(item for item in reproduce_command.params if item.name == "roundoff")
    assert option.default == DEFAULT_MEMBERS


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


def _member(itae: float, settling: float | None, overshoot: float) -> Metrics:
    joint = JointMetrics(itae, 1.0, 1.0, 1.0, settling, overshoot)
    return Metrics((joint,), AggregateMetrics(itae, 1.0, 1.0, 1.0, "sum"), 1.0)


def test_settling_time_and_overshoot_count():
    """An ensemble whose aggregates agree is still sensitive when a joint settles in some
    members only, or its overshoot moves; an overshoot of 0 % against 1e-13 % is not."""
    steady = RoundoffEnsemble("x", 1e-12, tuple(_member(2.0, 1.0, 0.0) for _ in range(3)))
    assert not steady.sensitive
    assert set(steady.quantities()) == {
        "itae", "ise", "iae", "rmse", "settling_time_s_1", "overshoot_pct_1"
    }  # fmt: skip
    unsettled = RoundoffEnsemble(
        "x", 1e-12, (_member(2.0, 1.0, 0.0), _member(2.0, None, 0.0), _member(2.0, 1.0, 1e-13))
    )
    assert unsettled.partly_defined() == {"settling_time_s_1": 2}
    assert unsettled.sensitive
    assert "settling time θ1 defined in 2 of 3 members only" in verdict(unsettled)
    overshoot = RoundoffEnsemble(
        "x", 1e-12, (_member(2.0, 1.0, 4.0), _member(2.0, 1.0, 5.0), _member(2.0, 1.0, 4.5))
    )
    assert overshoot.sensitive
    assert overshoot.worst()[0] == "overshoot_pct_1"
    assert verdict(overshoot).startswith(
        "sensitive to round-off: overshoot θ1 4.50 % (5–95 %: 4.05–4.95 %), a 5–95 % spread"
    )  # 3 members bound no 95 % interval for the median: none shown
