"""The whole loop in compiled code (pdrbf_pin.engine.compiled) against the Python loop, bit for
bit: every built-in law with a program, every stage (delay, disturbance, saturation and
friction, sub-steps, both integrators, divergence, streamed metrics), per-run plants, batch
sizes and thread counts.

Why exact equality: both loops call the same law kernels (pdrbf_pin.laws) on the same rows and
the same Pinocchio functions of the extension; only who drives the samples differs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_URDF
from test_engine import MyPD, sample_plants

from pdrbf_pin import plant
from pdrbf_pin.controllers import (
    PAPER_KD,
    PAPER_KP,
    AdaptiveGravityController,
    ComputedTorqueController,
    FilteredRBFController,
    PDController,
    PDGravityController,
    PIDController,
    PIDGravity2DOFController,
    PIDGravityController,
    RBFNNController,
    SlotineLiController,
)
from pdrbf_pin.errors import SimulationError
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import SinusoidReference, StepReference
from pdrbf_pin.sensing import Sensing
from pdrbf_pin.simulation import Actuators, SimulationSettings, StepDisturbance, simulate

pytestmark = pytest.mark.skipif(not plant.NATIVE, reason=plant.native_status())

REFERENCE = StepReference.create([0.5, 0.3], [0.0, 0.4])
LAWS = {
    "pd": lambda arm: PDController(arm.n, PAPER_KP, PAPER_KD),
    "pdg": lambda arm: PDGravityController(arm, PAPER_KP, PAPER_KD),
    "pdg_rbfnn": lambda arm: RBFNNController(arm, PAPER_KP, PAPER_KD, alpha=0.05),
    "sigma": lambda arm: RBFNNController(
        arm, PAPER_KP, PAPER_KD, leakage=0.1, error_scale=[0.5, 2.0], initial_weights=0.3
    ),
    "stacked": lambda arm: RBFNNController(arm, PAPER_KP, PAPER_KD, layout="stacked"),
    "pid": lambda arm: PIDController(arm.n, PAPER_KP, PAPER_KD, [30.0, 10.0], integral_limit=2.0),
    "pidg": lambda arm: PIDGravityController(
        arm, PAPER_KP, PAPER_KD, [30.0, 10.0], integral_limit=[1.0, 0.5]
    ),
    # Setpoint weights, and an effort limit the saturation case's steps reach (the
    # conditional integration holds there).
    "pidg_2dof": lambda arm: PIDGravity2DOFController(
        arm,
        PAPER_KP,
        PAPER_KD,
        [30.0, 10.0],
        integral_limit=[1.0, 0.5],
        setpoint_weight_p=[0.3, 0.8],
        setpoint_weight_d=[0.5, 1.0],
        effort_limit=[6.0, 2.0],
        operating_point=[0.1, -0.2],
    ),
    "rbf_constant": lambda arm: RBFNNController(
        arm, PAPER_KP, PAPER_KD, alpha=0.05, basis="constant", leakage=0.1
    ),
    "ctc": lambda arm: ComputedTorqueController(arm),
    "adaptive_gravity": lambda arm: AdaptiveGravityController(arm, PAPER_KP, PAPER_KD, rate=20.0),
    "slotine_li": lambda arm: SlotineLiController(arm, PAPER_KD, 3.0, rate=10.0),
    "slotine_li_damping": lambda arm: SlotineLiController(
        arm, PAPER_KD, 3.0, rate=10.0, adapt_damping=True, initial_parameters="zero"
    ),
    # Continuous-time: the law at every integrator stage, W integrated with the plant.
    "filtered": lambda arm: FilteredRBFController(arm, [16.0, 20.0], [3.0, 1.0], gamma=20.0),
    "filtered_sigma": lambda arm: FilteredRBFController(
        arm, 10.0, 2.0, gamma=5.0, sigma=0.2, error_scale=[0.5, 2.0], initial_weights=0.1
    ),
}
#: The cases a continuous-time law refuses (it sees the true state at every stage).
REFUSED_BY_CONTINUOUS = {
    "delay": "cannot run with a delay",
    "noisy_sensors": "cannot run with a delay",
    "encoder_difference": "sensing does not apply",
    "encoder_filtered": "sensing does not apply",
    "encoder_alpha_beta": "sensing does not apply",
    "encoder_kalman": "cannot run with a delay",
}
SETTINGS = SimulationSettings(1.0, 2e-3, plant_step=1e-3)
CASES = {
    "plain": {},
    "delay": {"settings": SimulationSettings(1.0, 2e-3, plant_step=1e-3, delay_samples=3)},
    "disturbance": {"disturbance": StepDisturbance(0.3, (3.0, -2.0))},
    "saturation_friction": {
        "actuators": Actuators(saturation=True, effort_limit=(6.0, 2.0), friction=True),
        "q0": np.array([0.2, -0.1]),
    },
    "semi_implicit": {
        "settings": SimulationSettings(
            1.0, 2e-3, plant_step=5e-4, integrator="semi_implicit_euler"
        )
    },
    "diverges": {"settings": SimulationSettings(1.0, 2e-3, plant_step=1e-3, max_speed=0.3)},
    # 2101 samples: three blocks of noise (1024 samples each), a delay on the measurements.
    "noisy_sensors": {
        "settings": SimulationSettings(2.1, 1e-3, delay_samples=2),
        "sensing": Sensing(position_noise=1e-3, velocity_noise=[1e-2, 2e-2], seed=3),
    },
    "encoder_difference": {
        "sensing": Sensing(counts_per_revolution=4096, velocity="difference", cutoff_hz=40.0)
    },
    "encoder_filtered": {
        "sensing": Sensing(
            counts_per_revolution=4096, velocity="filtered", cutoff_hz=40.0, damping=0.8
        )
    },
    "encoder_alpha_beta": {
        "sensing": Sensing(counts_per_revolution=4096, velocity="alpha-beta", alpha=0.5, beta=0.15)
    },
    # Per-joint gains, noise in blocks and a delay.
    "encoder_kalman": {
        "settings": SimulationSettings(2.1, 1e-3, delay_samples=1),
        "sensing": Sensing(
            position_noise=(1e-4, 2e-4),
            counts_per_revolution=4096,
            velocity="kalman",
            acceleration_noise=(100.0, 50.0),
            seed=5,
        ),
    },
}


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel.from_urdf(PAPER_URDF)


@pytest.fixture(scope="module")
def plants(arm):
    return sample_plants(arm, 5, fraction=0.3, seed=4)


def both(plants, law, *, settings=SETTINGS, threads=1, **options):
    """(compiled, Python loop) results of the same simulation."""
    nominal = plants[0]
    return tuple(
        simulate(
            plants,
            law(nominal),
            REFERENCE,
            settings,
            compiled=compiled,
            threads=threads,
            **options,
        )
        for compiled in (True, False)
    )


def assert_identical(compiled, python):
    assert compiled.native
    assert python.native
    np.testing.assert_array_equal(compiled.last, python.last)
    np.testing.assert_array_equal(compiled.adaptation_steps, python.adaptation_steps)
    assert compiled.reasons == python.reasons
    for name in ("q", "v", "tau", "tau_applied"):
        a, b = getattr(compiled, name), getattr(python, name)
        assert (a is None) == (b is None), name
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert compiled.signals.keys() == python.signals.keys()
    for name, values in python.signals.items():
        np.testing.assert_array_equal(compiled.signals[name], values, err_msg=name)
    for ours, theirs in zip(compiled.metrics(), python.metrics(), strict=True):
        assert ours == theirs


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("law", sorted(LAWS))
def test_compiled_loop_equals_python_loop(plants, law, case):
    options = dict(CASES[case])
    if law.startswith("filtered") and case in REFUSED_BY_CONTINUOUS:
        with pytest.raises(SimulationError, match=REFUSED_BY_CONTINUOUS[case]):
            both(plants, LAWS[law], **options)
        return
    compiled, python = both(plants, LAWS[law], **options)
    assert_identical(compiled, python)
    if case == "diverges":
        assert compiled.diverged.any()
    if case == "saturation_friction":
        assert compiled.tau_applied is not None
        assert np.nanmax(np.abs(compiled.tau_applied[:, :, 1])) <= 2.0
        assert np.nanmax(np.abs(compiled.tau[:, :, 1])) > 2.0  # the limit was reached


@pytest.mark.usefixtures("numeric_kernels")
@pytest.mark.parametrize("case", ["plain", "saturation_friction"])
@pytest.mark.parametrize("law", sorted(LAWS))
def test_compiled_loop_equals_the_numpy_fallback(plants, law, case):
    """The Python loop on the numpy plant step (``pin.aba`` per row, no extension in the
    loop) gives the compiled loop's bits too."""
    options = dict(CASES[case])
    settings = SimulationSettings(0.2, 2e-3, plant_step=1e-3)
    compiled = simulate(
        plants, LAWS[law](plants[0]), REFERENCE, settings, compiled=True, **options
    )
    fallback = simulate(plants, LAWS[law](plants[0]), REFERENCE, settings, native=False, **options)
    assert not fallback.native
    np.testing.assert_array_equal(compiled.q, fallback.q)
    np.testing.assert_array_equal(compiled.tau, fallback.tau)
    for name, values in fallback.signals.items():
        np.testing.assert_array_equal(compiled.signals[name], values, err_msg=name)


@pytest.mark.parametrize("law", ["pdg_rbfnn", "pidg", "filtered"])
def test_streamed_metrics_and_threads(plants, law):
    compiled, python = both(plants, LAWS[law], log="metrics", threads=2)
    assert compiled.q is None
    assert python.q is None
    assert compiled.metrics() == python.metrics()
    single = [
        simulate(arm, LAWS[law](plants[0]), REFERENCE, SETTINGS, log="metrics").metrics()[0]
        for arm in plants
    ]
    assert compiled.metrics() == single  # a batch on two threads = the runs one by one


@pytest.mark.parametrize("law", ["pdg_rbfnn", "ctc", "slotine_li", "filtered"])
def test_a_sinusoid_on_ur5_the_same_bits(law):
    ur5 = ArmModel.from_robot("ur5")
    reference = SinusoidReference.create(np.full(6, 0.2), np.full(6, 0.5))
    settings = SimulationSettings(0.3, 1e-3)
    laws = {
        "pdg_rbfnn": lambda: RBFNNController(ur5, 50.0, 10.0),
        "ctc": lambda: ComputedTorqueController(ur5),
        "slotine_li": lambda: SlotineLiController(ur5, 10.0, 3.0, rate=5.0),
        "filtered": lambda: FilteredRBFController(ur5, 10.0, 5.0, gamma=2.0),
    }
    runs = [
        simulate(ur5, laws[law](), reference, settings, compiled=compiled)
        for compiled in (True, False)
    ]
    np.testing.assert_array_equal(runs[0].q, runs[1].q)
    for name, values in runs[1].signals.items():
        np.testing.assert_array_equal(runs[0].signals[name], values, err_msg=name)


def test_the_physical_projection_runs_in_the_python_loop(arm):
    controller = SlotineLiController(arm, PAPER_KD, 3.0, rate=10.0, physical=True)
    with pytest.raises(SimulationError, match=r"projection of θ̂ onto physical bodies"):
        simulate(arm, controller, REFERENCE, SETTINGS, compiled=True)


def test_a_python_law_cannot_be_compiled(arm):
    with pytest.raises(
        SimulationError, match=r"compiled loop cannot run this: MyPD is a Python law"
    ):
        simulate(arm, MyPD(2, PAPER_KP, PAPER_KD), REFERENCE, SETTINGS, compiled=True)
    # ... and runs in the Python loop by default
    assert simulate(arm, MyPD(2, PAPER_KP, PAPER_KD), REFERENCE, SETTINGS).q.shape == (1, 501, 2)


def test_the_engine_gives_the_integrator_its_period(arm):
    """PID steps its integrator by the simulation's T_c, not by a period of its own."""
    for period in (1e-3, 4e-3):
        controller = LAWS["pid"](arm)
        result = simulate(arm, controller, REFERENCE, SimulationSettings(period, period))
        run = result[0]  # two samples, t = 0 and T_c, each adapts once: z = T_c (e_0 + e_1)
        assert run.adaptation_steps == 2
        expected = period * run.error[0] + period * run.error[1]
        np.testing.assert_allclose(controller.integral[0], expected, rtol=1e-12)


def test_a_law_stepped_alone_needs_a_period(arm):
    controller = LAWS["pid"](arm)
    with pytest.raises(SimulationError, match="steps by the control period, which is not set"):
        controller.step(np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2), np.zeros(2))
    controller.start(1, period=1e-3)
    controller.step(np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(controller.integral[0], 1e-3, rtol=1e-15)


def test_a_user_subclass_that_overrides_the_sample_runs_in_python(arm):
    class Louder(PDGravityController):
        def _torque_batch(self, q, v, q_d, v_d, a_d):
            return 2.0 * super()._torque_batch(q, v, q_d, v_d, a_d)

    with pytest.raises(SimulationError, match=r"Louder overrides _torque_batch in Python"):
        simulate(arm, Louder(arm, PAPER_KP, PAPER_KD), REFERENCE, SETTINGS, compiled=True)
    loud = simulate(arm, Louder(arm, PAPER_KP, PAPER_KD), REFERENCE, SETTINGS)
    plain = simulate(arm, PDGravityController(arm, PAPER_KP, PAPER_KD), REFERENCE, SETTINGS)
    np.testing.assert_array_equal(loud.tau[0, 0], 2.0 * plain.tau[0, 0])  # the override ran


def test_a_user_subclass_of_the_continuous_law_runs_in_python(arm):
    class Halved(FilteredRBFController):
        def evaluate_batch(self, q, v, q_d, v_d, a_d, state):
            tau, rate = super().evaluate_batch(q, v, q_d, v_d, a_d, state)
            return tau, 0.5 * rate

    def law(cls):
        return cls(arm, [16.0, 20.0], [3.0, 1.0], gamma=20.0)

    with pytest.raises(SimulationError, match=r"Halved overrides evaluate_batch in Python"):
        simulate(arm, law(Halved), REFERENCE, SETTINGS, compiled=True)
    halved, plain = law(Halved), law(FilteredRBFController)
    simulate(arm, halved, REFERENCE, SETTINGS)
    simulate(arm, plain, REFERENCE, SETTINGS, compiled=True)
    assert np.abs(halved.state).max() > 1e-3  # it learned, and differently: the override ran
    assert not np.allclose(halved.state, plain.state, rtol=0.1)


def test_the_actuators_clip_alike_in_cpp_and_numpy(arm):
    limits = np.array([[6.0, 2.0], [1.0, np.inf]])
    tau = np.array([[7.5, -2.5], [-0.5, 1e9]])
    rows = [
        plant.PlantBatch([arm.model] * 2, np.zeros((2, 2)), native=native, effort_limit=limits)
        for native in (True, False)
    ]
    clipped = [row.actuate(tau, np.empty((2, 2))) for row in rows]
    np.testing.assert_array_equal(clipped[0], [[6.0, -2.0], [-0.5, 1e9]])
    np.testing.assert_array_equal(clipped[0], clipped[1])
    with pytest.raises(
        SimulationError,
        match=r"tau: expected a C-contiguous float64 array of shape \(2, 2\), got .*\(3, 2\)",
    ):
        rows[0].actuate(np.zeros((3, 2)), np.empty((2, 2)))


def test_divergence_streamed_and_the_controller_state_agree(plants):
    settings = CASES["diverges"]["settings"]
    controllers = [LAWS["pdg_rbfnn"](plants[0]) for _ in range(2)]
    runs = [
        simulate(plants, controller, REFERENCE, settings, log="metrics", compiled=compiled)
        for controller, compiled in zip(controllers, (True, False), strict=True)
    ]
    assert runs[0].diverged.any()
    assert runs[0].reasons == runs[1].reasons
    np.testing.assert_array_equal(runs[0].last, runs[1].last)
    assert runs[0].metrics() == runs[1].metrics()
    assert controllers[0].samples == controllers[1].samples > 0
    alive = ~runs[0].diverged  # a diverged run's memory stops there in the compiled loop
    np.testing.assert_array_equal(controllers[0].memory[alive], controllers[1].memory[alive])


def test_the_other_threads_finish_before_an_error_is_raised(monkeypatch):
    """Ctrl-C (or any error) in the calling thread's share waits for the worker threads:
    none runs on into memory the caller has let go."""
    import threading
    import time

    from pdrbf_pin.engine import compiled as loop

    finished = []

    def rows(begin, end, slot, first, stop, *arguments):
        if threading.current_thread() is threading.main_thread():
            raise KeyboardInterrupt
        time.sleep(0.3)
        finished.append((begin, end))

    monkeypatch.setattr(loop, "_run_rows", rows)
    with pytest.raises(KeyboardInterrupt):
        loop.run_blocks(4, 2, 0, 1, ())
    assert finished == [(2, 4)]


def test_stale_kernels_are_flushed_when_a_source_changes(monkeypatch):
    from pdrbf_pin.engine import numba_cache

    monkeypatch.setattr(numba_cache, "_fresh", False)
    monkeypatch.setattr(numba_cache, "digest", lambda: "a different source")
    flushed = []
    functions = numba_cache._cached_functions()
    assert len(functions) > 20
    for function in functions:
        monkeypatch.setattr(
            function._cache, "flush", lambda name=function.__name__: flushed.append(name)
        )
    stamps = [Path(function._cache.cache_path) / numba_cache.STAMP for function in functions]
    saved = {stamp: stamp.read_text() if stamp.is_file() else None for stamp in stamps}
    try:
        assert numba_cache.ensure_fresh()
        assert {"_run_row", "law_torque", "rbf_torque", "stream_sample"} <= set(flushed)
        assert all(stamp.read_text() == "a different source" for stamp in stamps)
        assert not numba_cache.ensure_fresh()  # once per process
    finally:  # the real digest back (or none, as before)
        for stamp, text in saved.items():
            if text is None:
                stamp.unlink(missing_ok=True)
            else:
                stamp.write_text(text)


def test_speed_and_range_excess_streamed_as_the_full_log_computes_them():
    """A run past a narrowed URDF speed limit and joint range: both loops stream the same
    bits, equal to the full log's computation (to round-off: compensated sums here, numpy's
    pairwise ones there)."""
    from pdrbf_pin.metrics import compute_metrics, limit_indices

    tight = ArmModel.from_urdf(PAPER_URDF)
    # The 0.5 rad step of joint 1 crosses its range's top; both joints move faster than 0.5.
    tight.model.upperPositionLimit[0] = 0.3
    tight.model.velocityLimit[:] = 0.5
    law = LAWS["pdg_rbfnn"]
    compiled, python = both([tight], law, log="metrics")
    assert compiled.metrics() == python.metrics()
    streamed = compiled.metrics()[0].aggregate
    full = simulate(tight, law(tight), REFERENCE, SETTINGS).run(0)
    assert full.speed_limit.tolist() == [0.5, 0.5]
    speed, outside = limit_indices(full.t, full.q, full.v, full.speed_limit, full.position_range)
    assert speed > 0.01  # the run violates both
    assert outside > 0.01
    assert streamed.speed_excess == pytest.approx(speed, rel=1e-12)
    assert streamed.range_excess == pytest.approx(outside, rel=1e-12)
    aggregate = compute_metrics(full).aggregate
    assert (aggregate.speed_excess, aggregate.range_excess) == (speed, outside)
