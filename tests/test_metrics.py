"""Metrics against closed forms (eqs. 37-40), aggregation, settling time and overshoot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdrbf_pin.errors import ConfigError
from pdrbf_pin.metrics import aggregate_indices, integral_indices, step_response

RATE = 2.0  # a [1/s]
T = 5.0  # [s]
t = np.linspace(0.0, T, 50_001)


def test_exponential_error_closed_forms():
    error = np.exp(-RATE * t)[:, None]
    indices = integral_indices(t, error)
    decay = math.exp(-RATE * T)
    iae = (1 - decay) / RATE
    ise = (1 - decay**2) / (2 * RATE)
    itae = (1 - decay * (1 + RATE * T)) / RATE**2
    assert indices["iae"][0] == pytest.approx(iae, rel=1e-6)
    assert indices["ise"][0] == pytest.approx(ise, rel=1e-6)
    assert indices["itae"][0] == pytest.approx(itae, rel=1e-6)
    assert indices["rmse"][0] == pytest.approx(math.sqrt(ise / T), rel=1e-6)


def test_aggregations():
    error = np.column_stack([np.exp(-RATE * t), 2 * np.exp(-RATE * t)])
    per_joint = integral_indices(t, error)
    total = aggregate_indices(t, error, "sum")
    mean = aggregate_indices(t, error, "mean")
    norm = aggregate_indices(t, error, "norm")
    assert total.iae == pytest.approx(per_joint["iae"].sum(), rel=1e-12)
    assert mean.ise == pytest.approx(per_joint["ise"].mean(), rel=1e-12)
    # ‖e‖ = √5·e^(-at): IAE_norm = √5 · IAE of e^(-at); ISE_norm = ISE_sum.
    assert norm.iae == pytest.approx(math.sqrt(5) * per_joint["iae"][0], rel=1e-9)
    assert norm.ise == pytest.approx(total.ise, rel=1e-9)
    for aggregate in (total, mean, norm):
        assert aggregate.rmse**2 * T == pytest.approx(aggregate.ise, rel=1e-12)


def test_unknown_aggregation():
    with pytest.raises(ConfigError, match="aggregation: unknown aggregation 'max'"):
        aggregate_indices(t, np.zeros((t.size, 1)), "max")


def test_second_order_step_overshoot_and_settling():
    zeta, omega = 0.3, 4.0
    damped = omega * math.sqrt(1 - zeta**2)
    time = np.linspace(0, 10, 100_001)
    response = 1 - np.exp(-zeta * omega * time) * (
        np.cos(damped * time) + zeta / math.sqrt(1 - zeta**2) * np.sin(damped * time)
    )
    q = 0.4 * response[:, None]
    q_d = np.full_like(q, 0.4)
    ((settling, overshoot),) = step_response(time, q, q_d, np.array([0.0]))
    assert overshoot == pytest.approx(
        100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-4
    )
    outside = np.abs(response - 1) > 0.02
    expected = time[np.nonzero(outside)[0][-1] + 1]
    assert settling == pytest.approx(expected, abs=1e-9)


def test_settling_window_ends_at_the_next_step():
    time = np.linspace(0, 10, 1001)
    q = np.column_stack([np.where(time < 1, 0.0, 1.0), np.zeros_like(time)])
    q[time >= 5, 0] = 0.5  # joint 1 knocked out of its band by joint 2's step at 5 s
    q_d = np.column_stack([np.ones_like(time), np.where(time >= 5, 1.0, 0.0)])
    (settling_1, _), (settling_2, _) = step_response(time, q, q_d, np.array([0.0, 5.0]))
    assert settling_1 == pytest.approx(1.0)
    assert settling_2 is None  # joint 2 never reaches its target
