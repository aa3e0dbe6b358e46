"""The one engine: B runs in lock-step equal B single runs bit for bit, whatever the batch size
and thread count; every signal is kept per run; streamed metrics equal logged ones."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER_URDF

from pdrbf_pin.controllers import (
    PAPER_KD,
    PAPER_KP,
    ComputedTorqueController,
    FilteredRBFController,
    PDGravityController,
    RBFNNController,
)
from pdrbf_pin.controllers.base import Controller
from pdrbf_pin.errors import ResultsError, SimulationError
from pdrbf_pin.metrics import compute_metrics
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import SinusoidReference, StepReference
from pdrbf_pin.simulation import SimulationSettings, StepDisturbance, simulate
from pdrbf_pin.urdf_tools import RandomPerturbation, read_parameters

REFERENCE = StepReference.create([0.5, 0.3], [0.0, 0.4])
DISTURBANCE = StepDisturbance(0.3, (3.0, -2.0))


def sample_plants(arm: ArmModel, count: int, fraction: float = 0.3, seed: int = 0):
    original = read_parameters(PAPER_URDF)
    rng = np.random.default_rng(seed)
    sampler = RandomPerturbation(fraction, include_lengths=True)
    return [arm.perturbed(sampler.sample(original, rng)) for _ in range(count)]


@pytest.fixture(scope="module")
def plants():
    return sample_plants(ArmModel.from_urdf(PAPER_URDF), 64)


class MyPD(Controller):
    """A user's controller, written per run only (no batched law)."""

    kind = "my_pd"

    def __init__(self, n, kp, kd):
        super().__init__(n)
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.integral = np.zeros(n)
        self.signals = {"integral": self.integral}

    def _torque(self, q, v, q_d, v_d, a_d):
        return self.kp * (q_d - q) + self.kd * (v_d - v) + 2.0 * self.integral

    def _adapt(self):
        self.integral += 1e-3 * np.tanh(self.kp)

    def reset(self):
        super().reset()
        self.integral[:] = 0.0


CONTROLLERS = {
    "pdg": lambda arm: PDGravityController(arm, PAPER_KP, PAPER_KD),
    "pdg_rbfnn": lambda arm: RBFNNController(
        arm, PAPER_KP, PAPER_KD, leakage=0.1, error_scale=[0.5, 2.0]
    ),
    "stacked": lambda arm: RBFNNController(arm, PAPER_KP, PAPER_KD, layout="stacked"),
    "ctc": lambda arm: ComputedTorqueController(arm),
    "filtered": lambda arm: FilteredRBFController(arm, [16.0, 20.0], [3.0, 1.0], gamma=5.0),
    "per_run": lambda arm: MyPD(2, PAPER_KP, PAPER_KD),
}


def assert_same_run(batched, single):
    for name in ("t", "q", "v", "tau", "q_d", "disturbance"):
        np.testing.assert_array_equal(getattr(batched, name), getattr(single, name), err_msg=name)
    assert batched.signals.keys() == single.signals.keys()
    for name, values in single.signals.items():
        np.testing.assert_array_equal(batched.signals[name], values, err_msg=name)
    assert batched.adaptation_steps == single.adaptation_steps
    assert (batched.diverged, batched.reason) == (single.diverged, single.reason)
    assert batched.plant == single.plant


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_batch_equals_single_runs_bit_for_bit(paper_arm, plants, kind, integrator):
    settings = SimulationSettings(0.6, control_period=2e-3, plant_step=1e-3, integrator=integrator)
    batch = simulate(
        plants[:4], CONTROLLERS[kind](paper_arm), REFERENCE, settings, disturbance=DISTURBANCE
    )
    assert len(batch) == 4
    for index, plant in enumerate(plants[:4]):
        single = simulate(
            plant, CONTROLLERS[kind](paper_arm), REFERENCE, settings, disturbance=DISTURBANCE
        )
        assert_same_run(batch[index], single[0])


def test_any_batch_size_and_thread_count_gives_the_same_bits(paper_arm, plants):
    # 1100 runs: enough rows for the plant step (128 a thread) and Ĝ (512 a thread) to split.
    settings = SimulationSettings(0.1)
    many = [plants[i % len(plants)] for i in range(1100)]

    def run(count, threads):
        controller = RBFNNController(paper_arm, PAPER_KP, PAPER_KD)
        return simulate(many[:count], controller, REFERENCE, settings, threads=threads)

    reference = run(1100, 1)
    for count, threads in ((1100, 2), (1, 1), (7, 1), (7, 2), (64, 1), (64, 2)):
        result = run(count, threads)
        for index in range(count):
            assert_same_run(result[index], reference[index])


def test_batched_results_keep_every_signal(paper_arm, plants):
    settings = SimulationSettings(0.05)
    result = simulate(plants[:3], CONTROLLERS["pdg_rbfnn"](paper_arm), REFERENCE, settings)
    assert set(result.signals) == {"tau_pd", "tau_g", "tau_nn", "weights"}
    assert result.signals["weights"].shape == (3, 51, 2, 5)
    assert result.q is not None
    assert result.q.shape == (3, 51, 2)
    assert [run.plant for run in result] == [plant.name for plant in plants[:3]]
    # Each plant's own parameters reach its run: the runs differ.
    assert not np.array_equal(result[0].q, result[1].q)


def test_divergence_in_a_batch_matches_single_runs(paper_arm, plants):
    # Table 2's K_d sampled every 10 ms is unstable: some plants diverge, at different times.
    settings = SimulationSettings(3.0, control_period=0.01, plant_step=0.001, max_speed=20.0)
    batch = simulate(plants[:6], CONTROLLERS["pdg_rbfnn"](paper_arm), REFERENCE, settings)
    assert batch.diverged.any()
    for index, plant in enumerate(plants[:6]):
        single = simulate(plant, CONTROLLERS["pdg_rbfnn"](paper_arm), REFERENCE, settings)[0]
        assert_same_run(batch[index], single)
        if single.diverged:
            assert single.adaptation_steps == len(single.t) - 1
            assert np.isnan(batch.q[index, len(single.t) :]).all()


@pytest.mark.parametrize("aggregation", ["sum", "mean", "norm"])
@pytest.mark.parametrize(
    ("reference", "period", "diverging"),
    [
        (REFERENCE, 2e-3, False),
        (SinusoidReference.create([0.3, 0.2], [0.5, 1.0]), 2e-3, False),
        (REFERENCE, 4e-3, True),  # Table 2's K_d sampled every 4 ms: some plants diverge
    ],
)
def test_streamed_metrics_equal_logged_ones(
    paper_arm, plants, reference, period, diverging, aggregation
):
    settings = SimulationSettings(2.0, control_period=period, plant_step=1e-3, max_speed=20.0)
    arguments = (plants[:8], CONTROLLERS["pdg"](paper_arm), reference, settings)
    full = simulate(*arguments, disturbance=DISTURBANCE)
    streamed = simulate(
        *arguments, disturbance=DISTURBANCE, log="metrics", aggregation=aggregation
    )
    assert streamed.q is None
    assert not streamed.signals
    np.testing.assert_array_equal(streamed.last, full.last)
    steps = reference.step_instants()
    for run, metrics in zip(full, streamed.metrics(aggregation=aggregation), strict=True):
        logged = compute_metrics(run, aggregation=aggregation, step_instants=steps)
        for key in ("itae", "ise", "iae", "rmse", "effort", "torque_excess"):
            assert getattr(metrics.aggregate, key) == pytest.approx(
                getattr(logged.aggregate, key), rel=1e-12, abs=0
            )
        for ours, theirs in zip(metrics.joints, logged.joints, strict=True):
            for key in ("itae", "ise", "iae", "rmse", "overshoot_pct"):
                expected = getattr(theirs, key)
                if expected is None:
                    assert getattr(ours, key) is None
                else:
                    assert getattr(ours, key) == pytest.approx(expected, rel=1e-12, abs=1e-300)
            assert ours.settling_time_s == theirs.settling_time_s
    assert streamed.diverged.any() == diverging
    assert not streamed.diverged.all()
    with pytest.raises(ResultsError, match="kept only its metrics"):
        streamed.run(0)


def test_streamed_settling_is_not_vacuous(paper_arm, plants):
    settings = SimulationSettings(8.0, control_period=2e-3, plant_step=1e-3)
    # On the exact model PD+G settles (on a perturbed plant its gravity error may not).
    result = simulate(
        [paper_arm, plants[0]],
        CONTROLLERS["pdg"](paper_arm),
        StepReference.create([0.5, 0.3], [0.0, 4.0]),
        settings,
        log="metrics",
    )
    first = result.metrics()[0].joints[0]
    assert first.settling_time_s is not None
    assert 0.5 < first.settling_time_s < 4.0
    assert first.overshoot_pct is not None
    assert first.overshoot_pct > 1.0


def test_bad_batches_are_rejected(paper_arm):
    panda = ArmModel.from_robot("panda")
    with pytest.raises(SimulationError, match=r"the plants have \[2, 7\] joints"):
        simulate(
            [paper_arm, panda], CONTROLLERS["pdg"](paper_arm), REFERENCE, SimulationSettings(0.1)
        )
    with pytest.raises(SimulationError, match="no plant to simulate"):
        simulate([], CONTROLLERS["pdg"](paper_arm), REFERENCE, SimulationSettings(0.1))
    with pytest.raises(SimulationError, match="unknown log level 'some'"):
        simulate(
            paper_arm,
            CONTROLLERS["pdg"](paper_arm),
            REFERENCE,
            SimulationSettings(0.1),
            log="some",
        )


def test_per_run_torque_of_the_wrong_shape_is_named(paper_arm):
    class Broken(MyPD):
        def _torque(self, q, v, q_d, v_d, a_d):
            return np.zeros(3)

    with pytest.raises(
        SimulationError, match=r"Broken\._torque returned shape \(3,\), expected \(2,\)"
    ):
        simulate(paper_arm, Broken(2, 1.0, 1.0), REFERENCE, SimulationSettings(0.1))
