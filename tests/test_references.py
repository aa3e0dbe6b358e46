"""References: values and exact derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from pdrbf_pin.errors import ConfigError
from pdrbf_pin.references import SinusoidReference, StepReference, check_derivatives

TIMES = np.linspace(0.0, 3.0, 301)


def test_sinusoid_values_and_derivatives():
    reference = SinusoidReference.create([0.5, 0.5], [1.0, 1.0], [0.0, np.pi / 2])
    q, _, _ = reference.evaluate(TIMES)
    np.testing.assert_allclose(q[:, 0], 0.5 * np.sin(2 * np.pi * TIMES), atol=1e-15)
    np.testing.assert_allclose(q[:, 1], 0.5 * np.cos(2 * np.pi * TIMES), atol=1e-15)
    assert check_derivatives(reference, TIMES) < 1e-6


def test_step_is_on_from_its_instant():
    reference = StepReference.create([0.5, 0.3], [0.0, 5.0])
    q, v, a = reference.evaluate(np.array([0.0, 4.999, 5.0, 6.0]))
    np.testing.assert_array_equal(q, [[0.5, 0.0], [0.5, 0.0], [0.5, 0.3], [0.5, 0.3]])
    assert not v.any()
    assert not a.any()
    np.testing.assert_array_equal(reference.step_instants(), [0.0, 5.0])


def test_mismatched_lengths():
    with pytest.raises(ConfigError, match=r"reference.step_time: expected 2 values, got \[0.0\]"):
        StepReference.create([0.5, 0.3], [0.0])


def test_non_finite_values():
    with pytest.raises(ConfigError, match=r"reference.frequency: expected finite values"):
        SinusoidReference.create([0.5], [float("inf")])
