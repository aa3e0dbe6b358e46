"""At scale: Monte Carlo sweeps on every executor, gain tuning (the engine: test_engine.py)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.errors import ConfigError
from pdrbf_pin.executors import DaskExecutor, ExecutorError, ProcessExecutor, SerialExecutor
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.simulation import simulate
from pdrbf_pin.sweeps import montecarlo
from pdrbf_pin.tuning import parse_objective, tune
from pdrbf_pin.urdf_tools import RandomPerturbation, read_parameters

STEP = REPO / "experiments" / "paper" / "step.toml"


@pytest.fixture(scope="module")
def short_step():
    return Experiment.load(STEP, ["duration=1.0"])


@pytest.fixture(scope="module")
def reference_table(short_step, tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "serial"
    montecarlo(short_step, count=6, fraction=0.2, seed=7, out_dir=out, batch_size=6)
    return (out / "samples.csv").read_text()


def test_montecarlo_same_table_whatever_the_batching(short_step, reference_table, tmp_path):
    with ProcessExecutor(2) as executor:
        montecarlo(
            short_step,
            count=6,
            fraction=0.2,
            seed=7,
            out_dir=tmp_path,
            batch_size=4,
            executor=executor,
        )
    assert (tmp_path / "samples.csv").read_text() == reference_table


def test_montecarlo_on_a_dask_local_cluster(short_step, reference_table, tmp_path):
    with DaskExecutor("local", workers=2) as executor:
        assert executor.description.startswith("Dask at tcp://127.0.0.1:")
        montecarlo(
            short_step,
            count=6,
            fraction=0.2,
            seed=7,
            out_dir=tmp_path,
            batch_size=2,
            executor=executor,
        )
    assert (tmp_path / "samples.csv").read_text() == reference_table


def test_montecarlo_outputs(short_step, reference_table, tmp_path):
    result = montecarlo(short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, batch_size=3)
    summary = result.summary()
    assert summary["controllers"]["pdg"]["diverged"] == 0
    gain = summary["improvement_pct"]["pdg_rbfnn"]["itae"]
    assert gain["p5"] <= gain["median"] <= gain["p95"]
    assert 0.0 <= gain["fraction_better"] <= 1.0
    assert (tmp_path / "improvement.png").stat().st_size > 5000
    header = reference_table.splitlines()[0].split(",")
    assert header[0] == "sample"
    assert {
        "link1.mass",
        "joint2.origin_x",
        "joint1.damping",
        "pdg.itae",
        "pdg_rbfnn.q1.settling_time_s",
    } <= set(header)


def test_interrupted_montecarlo_keeps_samples_and_resumes(short_step, reference_table, tmp_path):
    calls = []

    def stop_after_first_batch(count):
        calls.append(count)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        montecarlo(
            short_step,
            count=6,
            fraction=0.2,
            seed=7,
            out_dir=tmp_path,
            batch_size=2,
            progress=stop_after_first_batch,
        )
    kept = (tmp_path / "samples.csv").read_text().splitlines()
    assert len(kept) == 3  # header and the first batch's two samples
    with pytest.raises(ConfigError, match=r"already holds samples\.csv; pass --resume"):
        montecarlo(short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, batch_size=2)
    montecarlo(
        short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, batch_size=2, resume=True
    )
    assert (tmp_path / "samples.csv").read_text() == reference_table


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"count": 0}, "--count: expected at least 1 sample, got 0"),
        ({"fraction": 1.5}, r"--perturb: expected a fraction in \(0, 1\), got 1.5"),
        ({"batch_size": 0}, "--batch-size: expected a batch size >= 1"),
    ],
)
def test_montecarlo_bad_input(short_step, tmp_path, kwargs, message):
    arguments = {"count": 2, "fraction": 0.1, "seed": 0, "out_dir": tmp_path / "x", **kwargs}
    with pytest.raises(ConfigError, match=message):
        montecarlo(short_step, **arguments)
    assert not (tmp_path / "x").exists()


def test_unreachable_dask_scheduler_fails_fast():
    import time

    start = time.perf_counter()
    with pytest.raises(
        ExecutorError,
        match=r"--dask: cannot reach the Dask scheduler at tcp://127.0.0.1:9 within 5 s",
    ):
        DaskExecutor("tcp://127.0.0.1:9")
    assert time.perf_counter() - start < 30


def test_cli_montecarlo(tmp_path):
    result = pdrbf(
        "sweep",
        "montecarlo",
        str(STEP),
        "--count",
        "3",
        "--perturb",
        "0.1",
        "--seed",
        "1",
        "--set",
        "duration=0.5",
        "--jobs",
        "1",
        "--out",
        str(tmp_path / "mc"),
    )
    assert result.returncode == 0, result.stderr
    assert "Improvement of pdg_rbfnn over pdg" in result.stdout
    bad = pdrbf(
        "sweep",
        "montecarlo",
        str(STEP),
        "--count",
        "3",
        "--perturb",
        "0",
        "--out",
        str(tmp_path / "bad"),
    )
    assert bad.returncode == 2
    assert "--perturb: expected a fraction in (0, 1), got 0" in bad.stderr


def test_tuning_improves_the_objective(short_step):
    result = tune(
        short_step,
        controller="pdg",
        params=["kp", "kd"],
        budget=48,
        seed=1,
        executor=SerialExecutor(),
    )
    assert result.evaluations == 48
    assert result.best_score < result.initial_score
    assert len(result.best["kp"]) == 2
    assert result.history == sorted(result.history, reverse=True)


@pytest.mark.parametrize(
    ("params", "controller", "message"),
    [
        (["gain"], "pdg", "--params: unknown parameter 'gain'; tunable: kp, kd, alpha"),
        (["alpha"], "pdg", "--params: controller 'pdg' \\(pdg\\) has no alpha"),
        (["kp"], "lqr", "--controller: no controller 'lqr'"),
    ],
)
def test_tuning_bad_input(short_step, params, controller, message):
    with pytest.raises(ConfigError, match=message):
        tune(short_step, controller=controller, params=params, budget=10)


def test_objective_parsing():
    assert parse_objective("itae") == {"itae": 1.0}
    assert parse_objective("itae:1,ise:10") == {"itae": 1.0, "ise": 10.0}
    with pytest.raises(ConfigError, match="--objective: unknown index 'speed'"):
        parse_objective("speed")


def test_robust_tuning_scores_the_mean_over_plants(short_step):
    from pdrbf_pin.tuning import _robust_score

    plants = tuple(
        RandomPerturbation(0.2, include_lengths=True).sample(
            read_parameters(REPO / "urdf/arm2dof.urdf"), np.random.default_rng(s)
        )
        for s in range(3)
    )
    score = _robust_score(short_step, "pdg", {"itae": 1.0}, plants)
    base, nominal = short_step.models()
    singles = []
    for values in plants:
        plant = base.perturbed(values)
        result = simulate(
            plant,
            short_step.controller("pdg", nominal),
            short_step.reference(2),
            short_step.settings(),
        )[0]
        from pdrbf_pin.metrics import aggregate_indices

        singles.append(aggregate_indices(result.t, result.error).itae)
    assert score == pytest.approx(np.mean(singles), rel=1e-10)
    result = tune(short_step, controller="pdg", params=["kp"], budget=24, robust=3, seed=2)
    assert result.best_score <= result.initial_score
    with pytest.raises(ConfigError, match="--robust: expected a number of plants >= 0"):
        tune(short_step, controller="pdg", params=["kp"], budget=24, robust=-1)


def test_montecarlo_runs_controllers_without_a_vectorised_law(tmp_path):
    experiment = Experiment.load(REPO / "experiments/generic/sinusoid.toml", ["duration=0.5"])
    result = montecarlo(experiment, count=2, fraction=0.1, seed=0, out_dir=tmp_path)
    assert result.controllers == ["pdg", "pdg_rbfnn", "ctc"]
    assert all(row["ctc.itae"] > 0 for row in result.rows)
