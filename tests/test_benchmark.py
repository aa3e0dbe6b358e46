"""``pdrbf benchmark``: the paired statistics (coverage of a known difference, the null of
two identical controllers, Holm, Wilcoxon's zero differences) and the command end to end."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REPO

from pdrbf_pin.benchmark import (
    BENCHMARK_FILES,
    Protocol,
    Tuned,
    benchmark,
    holm,
    median_interval,
    paired_ratio,
    save_benchmark,
    tuned_params,
    wilcoxon_p,
    win_rate,
)
from pdrbf_pin.cli import main
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.tuning import budget_for, search_space

STEP = str(REPO / "experiments" / "paper" / "step.toml")
#: Short runs: the statistics, not the step response, are under test.
SHORT = "duration=0.3"


def _known_shift(rng: np.random.Generator, plants: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) paired by plant: B = A · 1.2 · exp(N(0, 0.1)), so the median of B / A is 1.2."""
    a = np.exp(rng.normal(0.0, 0.5, plants))
    return a, a * 1.2 * np.exp(rng.normal(0.0, 0.1, plants))


def test_ratio_interval_covers_a_known_shift() -> None:
    hits, significant = 0, 0
    for repetition in range(100):
        rng = np.random.default_rng(repetition)
        a, b = _known_shift(rng)
        hits += paired_ratio(b, a, rng).contains(1.2)
        significant += wilcoxon_p(b, a) < 0.05
    # A 95 % interval misses in about 5 of 100; 90 leaves room for the percentile
    # bootstrap's small-sample undercoverage, not for a wrong interval (e.g. 50 % ones).
    assert hits >= 90
    assert significant == 100


def test_no_shift_is_rarely_significant() -> None:
    # B = A · exp(N(0, 0.1)): no difference in the median. A 5 % test rejects about 10 of
    # 200 times (more than 20: P < 0.2 %); the ratio's interval covers 1 about 190 of 200.
    rejected, covered = 0, 0
    for repetition in range(200):
        rng = np.random.default_rng(500 + repetition)
        a = np.exp(rng.normal(0.0, 0.5, 30))
        b = a * np.exp(rng.normal(0.0, 0.1, 30))
        rejected += wilcoxon_p(b, a) < 0.05
        covered += paired_ratio(b, a, rng).contains(1.0)
    assert rejected <= 20
    assert covered >= 180


def test_median_interval_covers_the_population_median() -> None:
    # Lognormal(0, 0.5): population median 1.
    hits = sum(
        median_interval(np.exp(np.random.default_rng(k).normal(0.0, 0.5, 30)), rng).contains(1.0)
        for k, rng in ((k, np.random.default_rng(1000 + k)) for k in range(100))
    )
    assert hits >= 90


def test_holm_matches_a_hand_computed_case() -> None:
    # Sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04; made
    # non-decreasing: 0.02, 0.03, 0.06, 0.06. NaN (no test) stays NaN and does not count.
    adjusted = holm([0.01, 0.04, math.nan, 0.03, 0.005])
    assert adjusted[2] != adjusted[2]
    assert [adjusted[i] for i in (0, 1, 3, 4)] == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])  # capped at 1


def test_wilcoxon_with_zero_differences() -> None:
    from scipy.stats import wilcoxon

    # Beyond 50 pairs scipy uses the normal approximation, whose variance is 0 when every
    # difference is: alone it gives no p-value.
    a = np.linspace(1.0, 2.0, 60)
    with pytest.warns(RuntimeWarning):
        assert math.isnan(wilcoxon(a, a.copy()).pvalue)
    assert wilcoxon_p(a, a.copy()) == 1.0
    assert wilcoxon_p(a[:10], a[:10].copy()) == 1.0
    # Zeros dropped ("wilcox"): the same p as the nonzero differences alone.
    a = a[:10]
    b = a.copy()
    b[:7] += np.linspace(0.1, 0.7, 7)
    assert wilcoxon_p(b, a) == pytest.approx(wilcoxon(b[:7], a[:7]).pvalue)
    assert math.isnan(wilcoxon_p(np.full(3, np.nan), a[:3]))


def test_win_rate_wilson_interval_leaves_ties_out() -> None:
    reference = np.ones(12)
    values = np.array([0.5] * 7 + [2.0] * 3 + [1.0] * 2)  # 7 wins, 3 losses, 2 ties
    rate, ties = win_rate(values, reference)
    assert ties == 2
    # Wilson's score interval of 7 of 10 at 95 %, by hand: 0.6445 ± 0.2477.
    assert (rate.estimate, rate.low, rate.high) == pytest.approx((0.7, 0.3968, 0.8922), abs=1e-4)
    assert math.isnan(win_rate(reference, reference)[0].estimate)


def test_diverged_plants_are_left_out_of_the_pairs() -> None:
    rng = np.random.default_rng(0)
    a, b = _known_shift(rng, 12)
    b_diverged = b.copy()
    b_diverged[[0, 5]] = np.nan
    kept = np.ones(12, dtype=bool)
    kept[[0, 5]] = False
    assert paired_ratio(b_diverged, a, np.random.default_rng(1)) == paired_ratio(
        b[kept], a[kept], np.random.default_rng(1)
    )
    assert wilcoxon_p(b_diverged, a) == wilcoxon_p(b[kept], a[kept])


def test_two_identical_controllers_differ_in_nothing() -> None:
    # The same table twice under two names, on 30 plants: every pair is equal.
    copy = [
        "controllers.pdg_copy.type=pdg",
        "controllers.pdg_copy.kp=[49.8072, 18.4379]",
        "controllers.pdg_copy.kd=[16.0914, 19.6671]",
    ]
    setup = Experiment.load(STEP, [SHORT, *copy]).with_controllers(["pdg", "pdg_copy"]).build()
    result = benchmark([setup], protocol=Protocol(plants=30, tune=False, seed=3))
    cell = result.cell("step", "pdg_copy")
    assert cell.ratio is not None
    assert cell.ratio.contains(1.0)
    assert cell.p_holm == 1.0
    assert cell.significant is False
    assert cell.ties == 30


def test_holm_runs_across_the_tests() -> None:
    setups = [
        Experiment.load(str(REPO / "experiments" / "paper" / f"{test}.toml"), [SHORT]).build()
        for test in ("step", "sinusoid")
    ]
    result = benchmark(setups, protocol=Protocol(plants=6, tune=False))
    cells = [result.cell(test, "pdg_rbfnn") for test in ("step", "sinusoid")]
    assert [cell.p_holm for cell in cells] == holm([cell.p for cell in cells])
    assert cells[0].p_holm != cells[0].p  # corrected for two comparisons
    assert result.cell("step", "pdg").p_holm is None  # the reference is not compared


def test_a_protocol_below_its_minimums_is_refused() -> None:
    setup = Experiment.load(STEP, [SHORT]).build()
    with pytest.raises(
        ConfigError, match="at least 10 generations of differential evolution, got 5"
    ):
        benchmark([setup], protocol=Protocol(plants=6, generations=5))
    with pytest.raises(ConfigError, match=r"at least 3 seeds .* got 2"):
        benchmark([setup], protocol=Protocol(plants=6, tuning_seeds=2))
    with pytest.raises(ConfigError, match="at least 6 evaluation plants, got 3"):
        benchmark([setup], protocol=Protocol(plants=3, tune=False))
    with pytest.raises(ConfigError, match="no controller 'pid'; the tests have pdg, pdg_rbfnn"):
        benchmark([setup], protocol=Protocol(plants=6, tune=False), reference="pid")


def test_every_controller_tunes_every_gain_it_has() -> None:
    setup = Experiment.load(STEP, [SHORT, "controllers.pidg.type=pidg"]).build()
    assert tuned_params(setup, "pdg", None) == ["kp", "kd"]
    assert tuned_params(setup, "pdg_rbfnn", None) == ["kp", "kd", "alpha"]
    assert tuned_params(setup, "pidg", None) == ["kp", "kd", "ki", "integral_limit"]
    assert tuned_params(setup, "pidg", ["kp"]) == ["kp"]


def test_searches_of_other_seeds_meet_the_same_tuning_plants() -> None:
    from pdrbf_pin.tuning import tune

    setup = Experiment.load(STEP, ["duration=0.2"]).build()

    def initial(seed: int, plants_seed: int | None) -> float:
        arguments = {"controller": "pdg", "params": ["kp"], "budget": 5, "robust": 2}
        return tune(setup, **arguments, seed=seed, plants_seed=plants_seed).initial_score

    # The file's gains on the same plants score the same whatever the search's seed.
    assert initial(1, 7) == initial(2, 7)
    assert initial(1, None) != initial(2, None)


def test_a_best_value_at_its_box_edge_is_reported() -> None:
    # Box [1, 100]: 2 % of its log width is a factor 100^0.02 = 1.096 from either bound.
    def tuned(best: list[float]) -> Tuned:
        return Tuned("t", "c", {"kp": [[1.0, 100.0]] * len(best)}, 0, 0, 0, (), (1.0,), 1.0,
                     {"kp": best}, 0)  # fmt: skip

    assert tuned([1.09, 10.0, 95.0]).at_edge == ["kp[1]", "kp[3]"]
    assert tuned([1.1]).at_edge == []


def test_a_tuned_benchmark_follows_the_protocol(tmp_path) -> None:
    setup = Experiment.load(STEP, ["duration=0.2"]).build()
    protocol = Protocol(plants=6, params=("kp",), tuning_plants=1, seed=2)
    result = benchmark([setup], protocol=protocol)
    for item in result.tuning:
        # 2 entries of kp: a population of 12 for 10 generations, for each of 3 seeds.
        assert (item.budget, item.population, item.generations) == (budget_for(10, 2), 12, 10)
        assert len(item.scores) == 3 == len(set(item.seeds))
        assert max(item.scores) <= item.initial_score
        # The closed-loop box (the default): kp searched as each joint's bandwidth.
        assert item.box["omega"][0] == pytest.approx([2.0, 50.0])
        assert item.point is not None
        omega = np.array(item.point["omega"])
        assert item.best["kp"] == pytest.approx(omega**2 * [2.54, 0.27])  # ω²·D_jj(q0)
    save_benchmark(result, tmp_path / "bench")
    record = json.loads((tmp_path / "bench" / "benchmark.json").read_text())
    assert record["protocol"]["generations"] == 10
    assert set(record["tuning"]) == {"step/pdg", "step/pdg_rbfnn"}
    # The tuned gains are what the held-out plants met: not the file's.
    untuned = benchmark([setup], protocol=Protocol(plants=6, tune=False, seed=2))
    assert result.cell("step", "pdg").median != untuned.cell("step", "pdg").median
    readme = (tmp_path / "bench" / "README.md").read_text()
    assert "10 generations for every controller" in readme
    assert "omega [2, 50], [2, 50] rad/s" in readme
    assert "ζ in [0.2, 2]" in readme
    assert "speed_excess:1,range_excess:10" in readme
    relative = replace(protocol, boxes="relative")
    assert search_space(setup, "pdg", ["kp"], boxes=relative.boxes).box()["kp"][
        0
    ] == pytest.approx([49.8072 / 5, 49.8072 * 5])


def test_cli_writes_the_results_directory(tmp_path) -> None:
    out = tmp_path / "bench"
    args = ["benchmark", STEP, "--plants", "6", "--no-tune", "--set", SHORT, "--jobs", "1"]
    result = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "| step | pdg_rbfnn | 0 of 6 |" in result.output
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*BENCHMARK_FILES, ".pdrbf-results.json"]
    )
    record = json.loads((out / "benchmark.json").read_text())
    cell = record["table"]["step/pdg_rbfnn"]
    assert cell["ratio"]["low"] <= cell["ratio"]["estimate"] <= cell["ratio"]["high"]
    assert record["table"]["step/pdg"]["ratio"] is None  # the reference
    assert (out / "samples.csv").read_text().count("\n") == 7  # header + 6 plants
    # The same command again, with the same seed: the same numbers.
    again = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "again")])
    assert again.exit_code == 0, again.output
    assert (
        json.loads((tmp_path / "again" / "benchmark.json").read_text())["table"] == record["table"]
    )


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--plants", "3"], "--plants: expected at least 6 evaluation plants, got 3"),
        (["--generations", "4"], "--generations: the protocol tunes for at least 10"),
        (["--reference", "nope"], "--reference: no controller 'nope'"),
        (["--index", "speed"], "--index: unknown index 'speed'"),
        (["--no-tune", "--perturb", "1.5"], "--perturb: "),
    ],
)
def test_cli_bad_input_is_one_line(tmp_path, extra: list[str], message: str) -> None:
    args = ["benchmark", STEP, "--set", SHORT, "--jobs", "1", "--out", str(tmp_path / "b")]
    result = CliRunner().invoke(main, [*args, *extra])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert "warning" not in result.output  # refused before the setup's checks, and any run
    assert not (tmp_path / "b").exists()
