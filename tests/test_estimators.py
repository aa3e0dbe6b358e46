"""The velocity estimators of pdrbf_pin.sensing against their transfer functions.

Each estimator is driven through :class:`~pdrbf_pin.sensing.Sensors` with sampled sinusoids
q = sin(ωt) of known frequencies (one run per frequency, T_c = 1 ms); after the transient,
least squares on sin(ωt), cos(ωt) give the phasor Z of the estimated velocity per unit of
q's, which is compared with the analytic transfer function H from q_m to q̇_m: the gain
|Z| / |H| within a relative ``rtol`` and the phase ∠(Z / H) within ``rtol`` rad.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import REPO
from scipy.linalg import solve_discrete_are
from scipy.signal import freqz

from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.sensing import Sensing, Sensors, filtered_derivative, kalman_gains

PERIOD = 1e-3  # T_c [s]
#: [Hz]: well below the Nyquist frequency (500 Hz), where the claims hold (see
#: test_the_filtered_derivative_follows_its_continuous_transfer_function).
FREQUENCIES = np.array([0.5, 5.0, 20.0])
#: A resolution fine enough for a linear test (Δ ≈ 6e-12 rad), for the Kalman filter whose
#: gains weigh the quantisation Δ²/12.
FINE_COUNTS = 2**40


def response(sensing: Sensing, frequencies=FREQUENCIES, settle=1.0, duration=5.0):
    """Z per frequency [Hz]: the phasor of q̇_m per unit phasor of q = sin(ωt), fitted over
    ``settle`` … ``duration`` [s] (whole periods of every frequency)."""
    omega = 2.0 * np.pi * np.asarray(frequencies)
    sensors = Sensors(sensing, len(omega), 1, PERIOD)
    times = np.arange(round(duration / PERIOD) + 1) * PERIOD
    estimates = np.empty((len(times), len(omega)))
    for k, t in enumerate(times):
        q, v = np.sin(omega * t)[:, None], (omega * np.cos(omega * t))[:, None]
        estimates[k] = sensors.measure(k, q, v)[1][:, 0]
    late = times >= settle
    phasors = []
    for b, w in enumerate(omega):
        basis = np.column_stack([np.sin(w * times[late]), np.cos(w * times[late])])
        (c_sin, c_cos), *_ = np.linalg.lstsq(basis, estimates[late, b], rcond=None)
        phasors.append(c_sin + 1j * c_cos)  # Im(Z·e^{jωt}) = Re Z·sin ωt + Im Z·cos ωt
    return np.array(phasors)


def assert_matches(measured, expected, rtol):
    gain = np.abs(measured) / np.abs(expected) - 1.0
    phase = np.angle(measured / expected)
    assert np.all(np.abs(gain) < rtol), f"gain off by {gain}"
    assert np.all(np.abs(phase) < rtol), f"phase off by {phase} rad"


def alpha_beta_transfer(alpha, beta, frequencies=FREQUENCIES):
    """H(z) = (β / T)·z(z - 1) / (z² - (2 - α - β)·z + (1 - α)) at z = e^{jωT}: the
    z-transform of x̂[k] = (1 - α)(x̂ + T v̂)[k-1] + α q[k],
    v̂[k] = v̂[k-1] + (β / T)(q[k] - (x̂ + T v̂)[k-1])."""
    z = np.exp(1j * 2.0 * np.pi * np.asarray(frequencies) * PERIOD)
    return (beta / PERIOD) * z * (z - 1.0) / (z**2 - (2.0 - alpha - beta) * z + (1.0 - alpha))


# ------------------------------------------------------------------ the frequency responses


@pytest.mark.parametrize(("cutoff", "damping"), [(50.0, None), (30.0, 1.0)])
def test_the_filtered_derivative_follows_its_continuous_transfer_function(cutoff, damping):
    """Within 1 % of H(jω) = jω·ω_c² / (ω_c² - ω² + 2jζω_c ω) at 0.5, 5, 20 Hz (Tustin's
    warp grows as (ωT)²: at 50 Hz the phase is 1.2 % off), and the biquad equals its own
    discrete transfer function to 1e-9."""
    zeta = 1.0 / math.sqrt(2.0) if damping is None else damping
    measured = response(Sensing(velocity="filtered", cutoff_hz=cutoff, damping=damping))
    s, w_c = 1j * 2.0 * np.pi * FREQUENCIES, 2.0 * np.pi * cutoff
    assert_matches(measured, s * w_c**2 / (s**2 + 2.0 * zeta * w_c * s + w_c**2), 0.01)
    b, a = filtered_derivative(cutoff, zeta, PERIOD)
    _, discrete = freqz(b, a, worN=2.0 * np.pi * FREQUENCIES * PERIOD)
    assert_matches(measured, discrete, 1e-9)


@pytest.mark.parametrize(("alpha", "beta"), [(0.5, 0.15), (1.2, 1.0)])
def test_the_alpha_beta_filter_follows_its_transfer_function(alpha, beta):
    measured = response(Sensing(velocity="alpha-beta", alpha=alpha, beta=beta))
    assert_matches(measured, alpha_beta_transfer(alpha, beta), 1e-9)


def test_the_kalman_filter_is_the_alpha_beta_filter_of_its_gains():
    resolution = 2.0 * math.pi / FINE_COUNTS
    sigma_m = resolution / math.sqrt(12.0)
    tracking_index = 0.2
    sensing = Sensing(
        counts_per_revolution=FINE_COUNTS,
        velocity="kalman",
        acceleration_noise=tracking_index * sigma_m / PERIOD**2,
    )
    alpha, beta = kalata_gains(tracking_index)
    assert_matches(response(sensing), alpha_beta_transfer(alpha, beta), 1e-6)


# ------------------------------------------------------------------------ the Kalman gains


def kalata_gains(tracking_index):
    """Kalata's closed form (1984) for the α-β filter of the white-acceleration model."""
    r = (4.0 + tracking_index - math.sqrt(8.0 * tracking_index + tracking_index**2)) / 4.0
    alpha = 1.0 - r**2
    return alpha, 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(1.0 - alpha)


def riccati_gains(sigma_a, sigma_m, period):
    """(α, β) from scipy's solution of the filter's Riccati equation in physical units."""
    transition = np.array([[1.0, period], [0.0, 1.0]])
    observation = np.array([[1.0, 0.0]])
    kick = np.array([[period**2 / 2.0], [period]])
    prior = solve_discrete_are(
        transition.T, observation.T, sigma_a**2 * kick @ kick.T, np.array([[sigma_m**2]])
    )
    gain = prior @ observation.T / (observation @ prior @ observation.T + sigma_m**2)
    return gain[0, 0], period * gain[1, 0]


@pytest.mark.parametrize("tracking_index", [1e-3, 0.2, 5.0])
def test_the_kalman_gains_are_kalatas(tracking_index):
    np.testing.assert_allclose(
        kalman_gains(tracking_index), kalata_gains(tracking_index), rtol=1e-9
    )


def test_the_kalman_gains_per_joint_weigh_noise_and_quantisation():
    """σ_m² = σ_q² + Δ²/12 per joint, against the Riccati equation in physical units."""
    counts, sigma_q, sigma_a = 4096, np.array([1e-4, 1e-3]), np.array([100.0, 30.0])
    sensing = Sensing(
        position_noise=tuple(sigma_q),
        counts_per_revolution=counts,
        velocity="kalman",
        acceleration_noise=tuple(sigma_a),
    )
    sensors = Sensors(sensing, 1, 2, PERIOD)
    sigma_m = np.sqrt(sigma_q**2 + (2.0 * math.pi / counts) ** 2 / 12.0)
    for i in range(2):
        alpha, beta = riccati_gains(sigma_a[i], sigma_m[i], PERIOD)
        np.testing.assert_allclose(
            sensors.coefficients[i, :2], [alpha, beta / PERIOD], rtol=1e-8, err_msg=f"joint {i}"
        )
    assert sensors.coefficients[0, 0] > sensors.coefficients[1, 0]  # less noise: more gain


# ----------------------------------------------------------------- start and quantisation

ESTIMATORS = {
    "difference": Sensing(counts_per_revolution=4096, velocity="difference", cutoff_hz=40.0),
    "filtered": Sensing(counts_per_revolution=4096, velocity="filtered", cutoff_hz=50.0),
    "alpha-beta": Sensing(counts_per_revolution=4096, velocity="alpha-beta", alpha=0.5, beta=0.15),
    "kalman": Sensing(counts_per_revolution=4096, velocity="kalman", acceleration_noise=100.0),
}


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_no_start_up_transient(name):
    """At rest on a quantised position every estimate is 0; on a ramp (a fine encoder: the
    Kalman filter needs a measurement noise) it is the ramp's velocity from the first sample
    on, where a 4096-count encoder's step alone would be 1.5 rad/s."""
    at_rest = Sensors(ESTIMATORS[name], 1, 2, PERIOD)
    q = np.array([[0.3001, -1.2]])
    for k in range(50):
        np.testing.assert_allclose(at_rest.measure(k, q, np.zeros((1, 2)))[1], 0.0, atol=1e-12)
    ramp = Sensors(replace(ESTIMATORS[name], counts_per_revolution=FINE_COUNTS), 1, 2, PERIOD)
    velocity = np.array([[0.8, -2.5]])
    for k in range(50):
        estimate = ramp.measure(k, q + velocity * k * PERIOD, velocity)[1]
        np.testing.assert_allclose(estimate, velocity, rtol=0, atol=1e-7, err_msg=f"sample {k}")


def test_the_estimators_beat_the_difference_on_a_4096_count_encoder():
    """q = 0.5·sin(2π t) through a 4096-count encoder: the RMS velocity error after 0.5 s."""
    omega, times = 2.0 * math.pi, np.arange(3001) * PERIOD
    errors = {}
    for name, sensing in ESTIMATORS.items():
        plain = replace(sensing, cutoff_hz=None) if name == "difference" else sensing
        sensors = Sensors(plain, 1, 1, PERIOD)
        squares = []
        for k, t in enumerate(times):
            q, v = 0.5 * math.sin(omega * t), 0.5 * omega * math.cos(omega * t)
            estimate = sensors.measure(k, np.array([[q]]), np.array([[v]]))[1][0, 0]
            if t >= 0.5:
                squares.append((estimate - v) ** 2)
        errors[name] = math.sqrt(np.mean(squares))
    assert errors["difference"] > 0.3, errors  # about Δ / (T_c·√6) = 0.63 rad/s
    for name in ("filtered", "alpha-beta", "kalman"):
        assert errors[name] < errors["difference"] / 5.0, (name, errors)


# -------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"velocity": "observer"}, r"sensing\.velocity: unknown velocity source 'observer'"),
        (
            {"velocity": "difference", "velocity_noise": 0.01},
            r"sensing\.velocity_noise: velocity_noise is the noise of a velocity sensor; with "
            r"velocity = 'difference' the velocity is estimated from the position",
        ),
        (
            {"velocity": "filtered"},
            r'sensing\.cutoff_hz: velocity = "filtered" needs the cut-off f_c of its filter',
        ),
        (
            {"velocity": "alpha-beta", "alpha": 0.5, "beta": 0.1, "cutoff_hz": 40.0},
            r"sensing\.cutoff_hz: a cut-off filters the differenced velocity",
        ),
        (
            {"velocity": "difference", "damping": 0.7},
            r"sensing\.damping: damping shapes velocity = \"filtered\", not 'difference'",
        ),
        (
            {"velocity": "filtered", "cutoff_hz": 50.0, "damping": 0.0},
            r"sensing\.damping: expected a damping ratio > 0, got 0\.0",
        ),
        (
            {"velocity": "difference", "alpha": 0.5},
            r"sensing\.alpha: alpha is a gain of velocity = \"alpha-beta\", not of 'difference'",
        ),
        (
            {"velocity": "alpha-beta", "alpha": 0.5},
            r'sensing\.beta: velocity = "alpha-beta" needs both gains, alpha and beta',
        ),
        (
            {"velocity": "alpha-beta", "alpha": 0.5, "beta": 3.0},
            r"sensing\.beta: expected gains in the α-β filter's stability region, 0 < alpha < 2 "
            r"and 0 < beta < 4 - 2·alpha, got alpha = 0\.5, beta = 3\.0",
        ),
        (
            {"velocity": "alpha-beta", "alpha": 2.0, "beta": 0.1},
            r"sensing\.alpha: expected gains in the α-β filter's stability region",
        ),
        (
            {"velocity": "kalman", "counts_per_revolution": 4096},
            r'sensing\.acceleration_noise: velocity = "kalman" needs acceleration_noise',
        ),
        (
            {"velocity": "filtered", "cutoff_hz": 50.0, "acceleration_noise": 1.0},
            r"sensing\.acceleration_noise: acceleration_noise is the model of velocity = "
            r"\"kalman\", not of 'filtered'",
        ),
        (
            {"velocity": "kalman", "counts_per_revolution": 4096, "acceleration_noise": 0.0},
            r"sensing\.acceleration_noise: expected standard deviations > 0 rad/s², got \[0\.0\]",
        ),
        (
            {"velocity": "kalman", "position_noise": (1e-3, 0.0), "acceleration_noise": 1.0},
            r"sensing\.position_noise: velocity = \"kalman\" weighs the position's noise "
            r"σ_q² \+ Δ²/12 .*zero here: set position_noise > 0 or counts_per_revolution",
        ),
    ],
)
def test_bad_estimators_are_rejected(options, message):
    with pytest.raises(SimulationError, match=message):
        Sensing(**options)


def test_a_cutoff_above_nyquist_and_a_wrong_count_of_joints_are_rejected():
    filtered = Sensing(velocity="filtered", cutoff_hz=500.0)
    with pytest.raises(
        SimulationError,
        match=r"sensing\.cutoff_hz: expected a cut-off below the Nyquist frequency "
        r"1 / \(2 T_c\) = 500 Hz, got 500\.0",
    ):
        Sensors(filtered, 1, 2, PERIOD)
    Sensors(filtered, 1, 2, PERIOD / 2)  # 1000 Hz
    kalman = Sensing(position_noise=1e-3, velocity="kalman", acceleration_noise=(1.0, 2.0, 3.0))
    with pytest.raises(
        SimulationError,
        match=r"sensing\.acceleration_noise: expected one number or 2 \(one per joint\)",
    ):
        Sensors(kalman, 1, 2, PERIOD)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ['sensing.velocity="filtered"', "sensing.cutoff_hz=700.0"],
            r"sensing\.cutoff_hz: expected a cut-off below the Nyquist frequency",
        ),
        (
            ['sensing.velocity="kalman"', "sensing.acceleration_noise=[1.0, 2.0, 3.0]"],
            r"sensing\.acceleration_noise: expected one number or 2 \(one per joint\)",
        ),
        (['sensing.velocity="kalman"'], r"sensing\.acceleration_noise: velocity = \"kalman\""),
    ],
)
def test_an_experiment_file_names_the_field_before_any_run(overrides, message):
    counts = ["sensing.counts_per_revolution=4096"]
    experiment = Experiment.load(REPO / "experiments" / "paper" / "step.toml", counts + overrides)
    with pytest.raises(ConfigError, match=r"step\.toml: " + message):
        experiment.check()
