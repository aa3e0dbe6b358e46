"""Beyond the paper: any arm, computed torque, the proof's continuous controller and the
σ-modification, the bound and energy checks along runs, the delay sweep."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.controllers import (
    ComputedTorqueController,
    FilteredRBFController,
    PDGravityController,
    RBFNNController,
    default_joint_gains,
)
from pdrbf_pin.controllers.base import ContinuousController
from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.experiments import Experiment, run_experiment, save_run
from pdrbf_pin.references import SinusoidReference, StepReference
from pdrbf_pin.simulation import SimulationSettings, simulate
from pdrbf_pin.sweeps import delay_sweep

GENERIC = REPO / "experiments" / "generic" / "sinusoid.toml"
PAPER = REPO / "experiments" / "paper"


def test_default_gains_follow_the_mass_matrix(paper_arm):
    kp, kd = default_joint_gains(paper_arm, np.zeros(2))
    inertia = np.diag(paper_arm.mass_matrix(np.zeros(2)))
    np.testing.assert_allclose(kp, 100.0 * inertia)
    np.testing.assert_allclose(kd, 20.0 * inertia)


@pytest.mark.parametrize(
    ("robot", "dof"), [(None, 2), ("double_pendulum", 2), ("ur5", 6), ("panda", 7)]
)
def test_generic_file_runs_on_any_arm(robot, dof):
    overrides = ["duration=2.0"] + (
        [f"plant.robot={robot}", f"nominal.robot={robot}"] if robot else []
    )
    run = run_experiment(Experiment.load(GENERIC, overrides))
    assert set(run.runs) == {"pdg", "pdg_rbfnn", "ctc"}
    for controller_run in run.runs.values():
        assert not controller_run.result.diverged
        assert controller_run.result.q.shape[1] == dof
    itae = {name: r.metrics.aggregate.itae for name, r in run.runs.items()}
    assert itae["ctc"] < itae["pdg"]  # an exact model tracks better than PD+G


def test_gains_of_the_wrong_size_for_the_arm():
    arm = ["--set", "plant.robot=ur5", "--set", "nominal.robot=ur5", "--set", "initial={}"]
    reference = ["--set", "reference.amplitude=0.1", "--set", "reference.step_time=0.0"]
    result = pdrbf(
        "run",
        str(PAPER / "step.toml"),
        *arm,
        *reference,
        "--no-figures",
        "--out",
        "/tmp/never-written",
    )
    assert result.returncode == 2
    assert (
        "controllers.pdg.kp: expected 6 values (one per joint) or one number, got [49.8072, 18.4379]"
        in result.stderr
    )


def test_negative_delay_is_rejected():
    with pytest.raises(ConfigError, match="delay_samples: expected a whole number >= 0, got -2"):
        Experiment.load(PAPER / "step.toml", ["delay_samples=-2"]).check()


def test_computed_torque_with_an_exact_model_tracks_exactly(paper_arm):
    reference = SinusoidReference.create([0.5, 0.5], [1.0, 1.0], [0.0, np.pi / 2])
    q0, v0, _ = reference.at(0.0)
    errors = []
    for period in (1e-3, 5e-4):
        settings = SimulationSettings(2.0, control_period=period)
        result = simulate(
            paper_arm, ComputedTorqueController(paper_arm), reference, settings, q0=q0, v0=v0
        )[0]
        errors.append(np.abs(result.error).max())
    # Only the zero-order hold separates it from exact tracking: the error is O(T_c).
    assert errors[0] < 1e-3
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.05)
    settings = SimulationSettings(2.0, control_period=1e-3)
    pdg = simulate(
        paper_arm, PDGravityController(paper_arm, 49.8, 16.1), reference, settings, q0=q0, v0=v0
    )[0]
    assert np.abs(pdg.error).max() > 0.1


def test_filtered_controller_law(paper_arm):
    controller = FilteredRBFController(
        paper_arm, [16.0, 20.0], [3.0, 1.0], gamma=5.0, sigma=0.1, initial_weights=0.2
    )
    q, v = np.array([0.1, -0.2]), np.array([0.3, 0.1])
    q_d, v_d = np.array([0.4, 0.2]), np.array([0.0, 0.5])
    tau, weight_rate = controller.evaluate(q, v, q_d, v_d, np.zeros(2), controller.state)
    e, e_dot = q_d - q, v_d - v
    s = e_dot + np.array([3.0, 1.0]) * e
    phi = controller.basis(e, e_dot)
    weights = np.full((2, 5), 0.2)
    np.testing.assert_allclose(
        tau, np.array([16.0, 20.0]) * s + paper_arm.gravity(q) + (weights * phi).sum(1), rtol=1e-13
    )
    np.testing.assert_allclose(
        weight_rate.reshape(2, 5), 5.0 * (phi * s[:, None] - 0.1 * weights), rtol=1e-13
    )


class Clock(ContinuousController):
    """ż = 1: its state must equal the elapsed time exactly, whatever the integrator."""

    kind = "clock"

    def __init__(self, n):
        super().__init__(n)
        self.state = np.zeros(1)

    def evaluate(self, q, v, q_d, v_d, a_d, state):
        return np.zeros(self.n), np.ones(1)

    def reset(self):
        super().reset()
        self.state[:] = 0.0


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
def test_continuous_state_is_integrated_with_the_plant(paper_arm, integrator):
    clock = Clock(2)
    settings = SimulationSettings(
        0.5, control_period=0.01, plant_step=0.002, integrator=integrator
    )
    simulate(paper_arm, clock, StepReference.create([0.0, 0.0], [0.0, 0.0]), settings)[0]
    assert clock.state[0] == pytest.approx(0.5, abs=1e-12)


def test_continuous_weights_converge_at_fourth_order(paper_arm):
    reference = SinusoidReference.create([0.3, 0.3], [0.5, 0.5])

    def final_weights(h):
        controller = FilteredRBFController(paper_arm, [16.0, 20.0], [3.0, 1.0], gamma=20.0)
        settings = SimulationSettings(1.0, control_period=0.001, plant_step=h)
        simulate(paper_arm, controller, reference, settings)[0]
        return controller.state.copy()

    # Steps well inside RK4's stability region (K_d·(D⁻¹)₂₂ ≈ 540 s⁻¹ for joint 2).
    coarse, fine, finest = final_weights(0.001), final_weights(0.0005), final_weights(0.00025)
    ratio = np.linalg.norm(coarse - fine) / np.linalg.norm(fine - finest)
    # Observed order log2(ratio) ≈ 4.5 here, tending to RK4's 4. Weights held per control
    # sample would not converge with the plant step at all (ratio ≈ 1).
    assert 3.5 < np.log2(ratio) < 5.0


def test_continuous_controller_refuses_a_delay(paper_arm):
    controller = FilteredRBFController(paper_arm, 10.0, 1.0)
    with pytest.raises(
        SimulationError,
        match="delay_samples: a continuous-time controller cannot run with a delay",
    ):
        simulate(
            paper_arm,
            controller,
            StepReference.create([0.1, 0.1], [0.0, 0.0]),
            SimulationSettings(0.1, delay_samples=2),
        )[0]


@pytest.fixture(scope="module")
def sigma_run():
    return run_experiment(
        Experiment.load(REPO / "experiments/robustness/sigma_modification.toml", ["duration=8.0"])
    )


def test_sigma_modification_stops_weight_drift(sigma_run):
    """Plain eq. (30): ‖W‖ keeps growing under a persistent disturbance; σ-mod: bounded."""
    run = sigma_run
    norms = {}
    for name, controller_run in run.runs.items():
        weights = controller_run.result.signals["weights"]
        norms[name] = np.linalg.norm(weights.reshape(weights.shape[0], -1), axis=1)
    t = run.runs["plain"].result.t
    early, late = (t >= 2.0) & (t < 4.0), (t >= 6.0) & (t <= 8.0)
    plain, sigma = norms["plain"], norms["sigma_mod"]
    assert plain[late].max() > 1.6 * plain[early].max()  # the plain law drifts
    assert sigma[late].max() < 1.05 * sigma[early].max()  # σ-modification: no growth
    assert sigma.max() < 0.5 * plain[-1]


def test_sigma_modification_table_shows_the_weight_drift(sigma_run, tmp_path):
    """The table the experiment's title promises: ‖W(T)‖, max ‖W‖ and the late slope of ‖W‖
    per run, computed from the logged weights, in the printed table, README and JSON."""
    from pdrbf_pin.experiments import format_table, metrics_table, metrics_table_notes

    rows = metrics_table(sigma_run)
    header = rows[0]
    columns = ["‖W(T)‖ [N·m]", "max ‖W‖ [N·m]", "d‖W‖/dt [N·m/s]"]
    assert header[5:8] == columns
    shown = {row[0]: dict(zip(header, row, strict=True)) for row in rows[1:]}
    for name, controller_run in sigma_run.runs.items():
        result = controller_run.result
        weights = result.signals["weights"]
        norm = np.linalg.norm(weights.reshape(len(result.t), -1), axis=1)
        late = result.t >= result.t[-1] / 2
        slope = np.polyfit(result.t[late], norm[late], 1)[0]
        assert float(shown[name]["‖W(T)‖ [N·m]"]) == pytest.approx(norm[-1], rel=1e-3)
        assert float(shown[name]["max ‖W‖ [N·m]"]) == pytest.approx(norm.max(), rel=1e-3)
        assert float(shown[name]["d‖W‖/dt [N·m/s]"]) == pytest.approx(slope, rel=1e-2, abs=1e-5)
    plain, sigma = (float(shown[n]["d‖W‖/dt [N·m/s]"]) for n in ("plain", "sigma_mod"))
    assert plain > 0.1  # the plain law drifts: ‖W‖ still grows at the end [N·m/s]
    assert abs(sigma) < 0.1 * plain  # the σ-modification holds it
    notes = metrics_table_notes(rows)
    assert [note.split(":")[0] for note in notes] == columns  # each column is explained
    save_run(sigma_run, tmp_path / "sigma", figures=False)
    readme = (tmp_path / "sigma" / "README.md").read_text()
    assert format_table(rows) in readme
    assert all(f"- {note}" in readme for note in notes)
    payload = json.loads((tmp_path / "sigma" / "metrics.json").read_text())
    drift = payload["controllers"]["plain"]["weight_norm"]
    assert drift["rate"] == pytest.approx(plain, rel=1e-2)


def test_discrete_leakage_bounds_weights(paper_arm):
    reference = StepReference.create([0.0, 0.0], [0.0, 0.0], [0.5, 0.3])
    from pdrbf_pin.simulation import SinusoidDisturbance

    def run(leakage):
        controller = RBFNNController(paper_arm, [49.8, 18.4], [16.1, 19.7], leakage=leakage)
        result = simulate(
            paper_arm,
            controller,
            reference,
            SimulationSettings(6.0),
            q0=np.array([0.5, 0.3]),
            disturbance=SinusoidDisturbance((3.0, 1.0), 2.0),
        )[0]
        return np.linalg.norm(result.signals["weights"].reshape(len(result.t), -1), axis=1)

    plain, leaky = run(0.0), run(5.0)
    assert leaky[-1] < plain[-1]


@pytest.fixture(scope="module")
def step_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("beyond") / "step"
    save_run(run_experiment(Experiment.load(PAPER / "step.toml")), out, figures=False)
    return out


def test_verify_energy_cli(step_results):
    result = pdrbf("verify", "energy", str(step_results), "--json")
    assert result.returncode == 0, result.stderr
    reports = json.loads(result.stdout)
    for report in reports.values():
        assert report["relative_residual"] < 1e-6
        assert report["dissipated"] > 0


def test_verify_energy_detects_a_broken_log(step_results, tmp_path):
    import shutil

    from pdrbf_pin.simulation import RunResult

    broken = tmp_path / "broken"
    shutil.copytree(step_results, broken)
    run = RunResult.from_npz(broken / "trajectories" / "pdg.npz")
    run.tau = run.tau * 1.1  # the logged torque no longer matches what moved the arm
    run.to_npz(broken / "trajectories" / "pdg.npz")
    result = pdrbf("verify", "energy", str(broken))
    assert result.returncode == 1
    assert "pdg: " in result.stdout
    assert "FAIL" in result.stdout


def test_verify_bound_cli(step_results):
    result = pdrbf("verify", "bound", str(step_results), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)["pdg_rbfnn"]
    assert report["s_holds"] is True
    assert 0 < report["fit_r2"] <= 1
    assert report["s_final_max"] < report["s_bound"]
    assert (step_results / "figures" / "bound_pdg_rbfnn.png").is_file()


def test_verify_bound_needs_a_learning_run(step_results):
    result = pdrbf("verify", "bound", str(step_results), "--controller", "pdg")
    assert result.returncode == 2
    assert "controller 'pdg' has no RBF network" in result.stderr


def test_delay_sweep_margins():
    sweep = delay_sweep(Experiment.load(PAPER / "step.toml"), max_ms=5.0, jobs=2)
    assert sweep.margin_ms("pdg") == 2.0
    assert sweep.margin_ms("pdg_rbfnn") == 1.0
    assert sweep.diverged["pdg"][-1]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--max-ms", "-1"], "--max-ms: expected a delay >= 0 ms, got -1"),
        (
            ["--max-ms", "5", "--step-ms", "1.5"],
            "--step-ms: the step 1.5 ms is not a whole number of control periods",
        ),
        (["--max-ms", "5", "--threshold", "0.5"], "--threshold: expected a threshold >= 1"),
    ],
)
def test_delay_sweep_bad_input(args, message, tmp_path):
    result = pdrbf("sweep", "delay", str(PAPER / "step.toml"), "--out", str(tmp_path / "d"), *args)
    assert result.returncode == 2
    assert message in result.stderr
    assert not (tmp_path / "d").exists()


def test_payload_experiments_hide_the_payload_from_the_controller():
    for robot, link, mass in (("ur5", "ee_link", 2.0), ("panda", "panda_hand", 2.73)):
        experiment = Experiment.load(
            REPO / f"experiments/robots/{robot}_payload.toml", ["duration=1.0"]
        )
        plant, nominal = experiment.models()
        assert plant.n == nominal.n
        total_plant = sum(inertia.mass for inertia in plant.model.inertias)
        total_nominal = sum(inertia.mass for inertia in nominal.model.inertias)
        assert total_plant - total_nominal == pytest.approx(2.0, abs=1e-9), (robot, link, mass)
        run = run_experiment(experiment)
        assert not any(r.result.diverged for r in run.runs.values())
