"""At scale: Monte Carlo sweeps on every executor, gain tuning (the engine: test_engine.py)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO, free_port, pdrbf

from pdrbf_pin._io import OutputError, OutputExistsError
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
    with pytest.raises(OutputExistsError, match=r"already holds samples\.csv; pass --resume"):
        montecarlo(short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, batch_size=2)
    assert (tmp_path / "samples.csv").read_text().splitlines() == kept
    montecarlo(
        short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, batch_size=2, resume=True
    )
    assert (tmp_path / "samples.csv").read_text() == reference_table


def interrupted_sweep(experiment, out_dir, **kwargs):
    """A sweep of 6 samples stopped (Ctrl-C) after its first batch of 2."""

    def stop(count):
        raise KeyboardInterrupt

    arguments = {"count": 6, "fraction": 0.2, "seed": 7, "batch_size": 2, **kwargs}
    with pytest.raises(KeyboardInterrupt):
        montecarlo(experiment, out_dir=out_dir, progress=stop, **arguments)
    return (out_dir / "samples.csv").read_text()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"seed": 8}, r"cannot resume: seed 7 in the sweep, 8 now$"),
        ({"fraction": 0.3}, r"cannot resume: perturbation ±20 % in the sweep, ±30 % now$"),
        ({"count": 4}, r"cannot resume: count 6 in the sweep, 4 now \(a count may only grow\)"),
        (
            {"experiment": ["duration=0.5"]},
            r"cannot resume: experiment differs at duration \(1\.0 in the sweep, 0\.5 now\)$",
        ),
        (
            {"experiment": ["duration=1.0", "controllers.pdg.kp=[40.0, 20.0]"]},
            r"experiment differs at controllers\.pdg\.kp \(\[49\.8072, 18\.4379\] in the sweep",
        ),
        (
            {"controllers": ["pdg"]},
            r"cannot resume: controllers pdg, pdg_rbfnn in the sweep, pdg now$",
        ),
    ],
)
def test_resume_with_other_settings_is_refused(short_step, tmp_path, change, message):
    kept = interrupted_sweep(short_step, tmp_path)
    experiment = short_step
    if "experiment" in change:
        experiment = Experiment.load(STEP, change["experiment"])
    if "controllers" in change:
        experiment = short_step.with_controllers(change["controllers"])
    arguments = {"count": 6, "fraction": 0.2, "seed": 7, "batch_size": 2}
    arguments.update({k: v for k, v in change.items() if k in arguments})
    with pytest.raises(OutputError, match=message):
        montecarlo(experiment, out_dir=tmp_path, resume=True, **arguments)
    assert (tmp_path / "samples.csv").read_text() == kept  # never truncated


def test_resume_on_other_dynamics_is_refused(short_step, tmp_path, monkeypatch, kernel_cache):
    """Generated kernels and numeric Pinocchio agree to round-off, not bit for bit: one table
    never mixes them."""
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")
    kept = interrupted_sweep(short_step, tmp_path)
    monkeypatch.setenv("PDRBF_KERNELS", "generated")
    with pytest.raises(OutputError, match=r"dynamics numeric in the sweep, generated now"):
        montecarlo(short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, resume=True)
    assert (tmp_path / "samples.csv").read_text() == kept


def test_resume_after_the_urdf_changed_is_refused(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text((REPO / "urdf/arm2dof.urdf").read_text())
    experiment = Experiment.load(STEP, ["duration=1.0", f'plant.urdf="{urdf}"'])
    kept = interrupted_sweep(experiment, tmp_path / "mc")
    urdf.write_text(urdf.read_text().replace('<mass value="1.0"/>', '<mass value="1.1"/>', 1))
    edited = Experiment.load(STEP, ["duration=1.0", f'plant.urdf="{urdf}"'])
    with pytest.raises(OutputError, match=r"the plant's parameters differ \(its URDF changed\)"):
        montecarlo(edited, count=6, fraction=0.2, seed=7, out_dir=tmp_path / "mc", resume=True)
    assert (tmp_path / "mc" / "samples.csv").read_text() == kept


def test_resume_with_the_same_settings_completes_and_a_larger_count_extends(
    short_step, reference_table, tmp_path
):
    interrupted_sweep(short_step, tmp_path, count=4)
    montecarlo(short_step, count=4, fraction=0.2, seed=7, out_dir=tmp_path, resume=True)
    four = (tmp_path / "samples.csv").read_text().splitlines()
    assert four == reference_table.splitlines()[:5]
    result = montecarlo(
        short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, batch_size=3, resume=True
    )
    assert (tmp_path / "samples.csv").read_text() == reference_table
    assert result.summary()["count"] == 6
    record = json.loads((tmp_path / "sweep.json").read_text())
    assert (record["count"], record["seed"], record["perturbation"]) == (6, 7, 0.2)
    assert record["controllers"] == ["pdg", "pdg_rbfnn"]


def test_a_sweep_without_sweep_json_is_not_resumed(short_step, tmp_path):
    kept = interrupted_sweep(short_step, tmp_path)
    (tmp_path / "sweep.json").unlink()
    with pytest.raises(OutputError, match=r"cannot resume: no sweep\.json"):
        montecarlo(short_step, count=6, fraction=0.2, seed=7, out_dir=tmp_path, resume=True)
    assert (tmp_path / "samples.csv").read_text() == kept


def test_cli_resume_refusal_is_one_line(tmp_path):
    common = ("sweep", "montecarlo", str(STEP), "--count", "3", "--perturb", "0.1")
    common += ("--set", "duration=0.3", "--jobs", "1", "--out", "mc")
    assert pdrbf(*common, "--seed", "1", cwd=tmp_path).returncode == 0
    before = (tmp_path / "mc" / "samples.csv").read_text()
    refused = pdrbf(*common, "--seed", "2", "--resume", cwd=tmp_path)
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines() == [
        "pdrbf: error: mc: cannot resume: seed 1 in the sweep, 2 now"
    ]
    again = pdrbf(*common, "--seed", "1", cwd=tmp_path)  # an existing table: --resume or not
    assert again.returncode == 2
    assert "already holds samples.csv; pass --resume" in again.stderr
    assert (tmp_path / "mc" / "samples.csv").read_text() == before
    replaced = pdrbf(*common, "--seed", "2", "--force", cwd=tmp_path)
    assert replaced.returncode == 0, replaced.stderr
    assert json.loads((tmp_path / "mc" / "sweep.json").read_text())["seed"] == 2


@contextlib.contextmanager
def deadline(seconds: int):
    """Fail (TimeoutError) instead of hanging when the block takes over ``seconds``."""

    def expired(signum, frame):
        raise TimeoutError(f"over {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_montecarlo_survives_the_loss_of_a_dask_worker(short_step, reference_table, tmp_path):
    killed = []
    with deadline(180), DaskExecutor("local", workers=2) as executor:
        pids = executor._client.run(os.getpid)
        assert len(pids) == 2

        def kill_a_worker(count):
            if not killed:  # after the first batch, the others queued or running
                victim = sorted(pids.values())[0]
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

        montecarlo(
            short_step,
            count=6,
            fraction=0.2,
            seed=7,
            out_dir=tmp_path,
            batch_size=1,
            executor=executor,
            progress=kill_a_worker,
        )
    assert killed
    assert (tmp_path / "samples.csv").read_text() == reference_table


def test_a_vanished_dask_scheduler_gives_one_line_and_keeps_the_samples(reference_table, tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    python = [sys.executable, "-m"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen(
        [*python, "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
         str(port), "--no-dashboard"], **quiet,
    )  # fmt: skip
    worker = subprocess.Popen(
        [*python, "distributed.cli.dask_worker", address, "--nthreads", "1", "--nworkers",
         "1", "--no-dashboard", "--no-nanny"], **quiet,
    )  # fmt: skip
    sweep = None
    try:
        with deadline(180):
            sweep = subprocess.Popen(
                [*python, "pdrbf_pin.cli", "sweep", "montecarlo", str(STEP), "--count", "24",
                 "--perturb", "0.2", "--seed", "7", "--set", "duration=1.0", "--batch-size",
                 "1", "--dask", address, "--out", "mc"],
                cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            table = tmp_path / "mc" / "samples.csv"
            while not (table.is_file() and len(table.read_text().splitlines()) >= 2):
                assert sweep.poll() is None, sweep.communicate()
                time.sleep(0.02)
            worker.send_signal(signal.SIGSTOP)  # no more results, then no scheduler
            scheduler.kill()
            _, stderr = sweep.communicate(timeout=120)
    finally:
        for process in (sweep, scheduler, worker):
            if process is not None:
                process.kill()
                process.wait()
    assert sweep.returncode == 2, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("pdrbf: error:")]
    assert len(errors) == 1, stderr
    assert re.fullmatch(
        rf"pdrbf: error: mc: (--dask: )?lost the Dask scheduler at {address} \(\w+\); the "
        r"(\d+) finished samples of 24 are kept in samples\.csv: resume the sweep to complete it",
        errors[0],
    ), errors[0]
    assert all(line.startswith(("pdrbf:", "24 plants")) for line in stderr.splitlines()), stderr
    kept = (tmp_path / "mc" / "samples.csv").read_text().splitlines()
    assert 2 <= len(kept) < 25
    reference = reference_table.splitlines()
    assert kept[0] == reference[0]
    for line in kept[1:]:  # in the order they finished
        sample = int(line.split(",", 1)[0])
        if sample < 6:
            assert line == reference[1 + sample]
    resumed = pdrbf(
        "sweep", "montecarlo", str(STEP), "--count", "6", "--perturb", "0.2", "--seed", "7",
        "--set", "duration=1.0", "--jobs", "1", "--out", "mc", "--resume", cwd=tmp_path,
    )  # fmt: skip
    assert resumed.returncode == 2  # a count may only grow: 24 it is
    resumed = pdrbf(
        "sweep", "montecarlo", str(STEP), "--count", "24", "--perturb", "0.2", "--seed", "7",
        "--set", "duration=1.0", "--jobs", "2", "--out", "mc", "--resume", cwd=tmp_path,
    )  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    table = (tmp_path / "mc" / "samples.csv").read_text().splitlines()
    assert len(table) == 25
    assert table[:7] == reference_table.splitlines()


def test_cli_unreachable_dask_scheduler_is_one_line(tmp_path):
    result = pdrbf(
        "sweep", "montecarlo", str(STEP), "--count", "2", "--perturb", "0.1",
        "--set", "duration=0.3", "--dask", "tcp://127.0.0.1:9", "--out", "mc", cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 2
    # The 0.3 s run warns that the second step never comes (and, on the numeric path, a note
    # says so); the error is one line.
    lines = [
        x
        for x in result.stderr.strip().splitlines()
        if not x.startswith(("pdrbf: warning:", "pdrbf: note:"))
    ]
    assert len(lines) == 1, result.stderr
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in lines[0]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"count": 0}, "count: expected at least 1 sample, got 0"),
        ({"fraction": 1.5}, r"fraction: expected a fraction in \(0, 1\), got 1.5"),
        ({"batch_size": 0}, "batch_size: expected a batch size >= 1"),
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
        (["gain"], "pdg", "params: unknown parameter 'gain'; tunable: kp, kd, alpha"),
        (["alpha"], "pdg", "params: controller 'pdg' \\(pdg\\) has no alpha"),
        (["kp"], "lqr", "controller: no controller 'lqr'"),
    ],
)
def test_tuning_bad_input(short_step, params, controller, message):
    with pytest.raises(ConfigError, match=message):
        tune(short_step, controller=controller, params=params, budget=10)


def test_objective_parsing():
    assert parse_objective("itae") == {"itae": 1.0}
    assert parse_objective("itae:1,ise:10") == {"itae": 1.0, "ise": 10.0}
    with pytest.raises(ConfigError, match="objective: unknown index 'speed'"):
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
    with pytest.raises(ConfigError, match="robust: expected a number of plants >= 0"):
        tune(short_step, controller="pdg", params=["kp"], budget=24, robust=-1)


def test_montecarlo_runs_controllers_without_a_vectorised_law(tmp_path):
    experiment = Experiment.load(REPO / "experiments/generic/sinusoid.toml", ["duration=0.5"])
    result = montecarlo(experiment, count=2, fraction=0.1, seed=0, out_dir=tmp_path)
    assert result.controllers == ["pdg", "pdg_rbfnn", "ctc"]
    assert all(row["ctc.itae"] > 0 for row in result.rows)
