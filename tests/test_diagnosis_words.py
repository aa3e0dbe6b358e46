"""The report's qualitative words follow the data: heavier/lighter, over-/under-compensates,
lags/leads, each from a computed comparison, "about the same" within the stated threshold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdrbf_pin.diagnosis import (
    SAME_WITHIN,
    gravity_comparison,
    gravity_rest,
    mass_comparison,
    phase_delay,
    relation,
)

#: Table 2's PD+G gains [N·m/rad] and the paper files' final step target [rad].
KP = np.array([49.8072, 18.4379])
TARGET = np.array([0.5011, 0.2970])


def _scaled(arm, factor):
    """The paper arm with both link masses × ``factor`` (COMs kept)."""
    return arm.perturbed({"link1.mass": factor, "link2.mass": factor})


def test_relation_picks_no_side_within_its_threshold():
    assert relation(1.0, 1.0) == 0
    assert relation(1.0 + 0.9 * SAME_WITHIN, 1.0) == 0
    assert relation(1.0 + 1.1 * SAME_WITHIN, 1.0) == 1
    assert relation(1.0, 1.0 + 1.1 * SAME_WITHIN) == -1
    assert relation(0.0, 0.0) == 0
    assert relation(1.04, 1.0, 0.05) == 0  # another comparison's own threshold
    with pytest.raises(ValueError, match="no relation between nan and 1"):
        relation(math.nan, 1.0)


@pytest.mark.parametrize(
    ("factor", "mass", "moment", "compensates"),
    [
        (1.3, "is heavier than", "30 % larger", "under-compensates"),
        (0.7, "is lighter than", "30 % smaller", "over-compensates"),
    ],
)
def test_a_heavier_plant_is_under_compensated_a_lighter_one_over(
    paper_arm, factor, mass, moment, compensates
):
    plant = _scaled(paper_arm, factor)
    words = mass_comparison(plant, paper_arm)
    total = 2.0 * factor
    assert words == f"{mass} the model the controllers use ({total:g} kg against 2 kg)"
    rest = gravity_rest(plant, paper_arm, KP, TARGET)
    assert rest is not None
    # Link masses × f with the COMs kept scale every gravity moment by f.
    np.testing.assert_allclose(rest.plant, factor * rest.model, rtol=1e-12)
    text = gravity_comparison(rest)
    assert text == f"θ1 {moment} (Ĝ {compensates}), θ2 {moment} (Ĝ {compensates})"
    # Under-compensated, the arm sags below its target (e = q_d − q > 0); over, it rests above.
    assert np.all(np.sign(rest.error) == (1.0 if factor > 1.0 else -1.0))


def test_the_table7_plant_weighs_the_same_and_is_over_compensated(paper_arm, table7_arm):
    """Table 7 moves mass outward on link 1 and inward on link 2, 2 kg in all either way: the
    plant is not heavier, and its gravity moments at the rest are smaller than the model's."""
    assert mass_comparison(table7_arm, paper_arm) == (
        "weighs as much as the model the controllers use (2 kg in all, distributed "
        "differently over its links)"
    )
    rest = gravity_rest(table7_arm, paper_arm, KP, TARGET)
    assert rest is not None
    smaller = 1.0 - np.abs(rest.plant) / np.abs(rest.model)
    assert np.all(smaller > SAME_WITHIN)
    expected = ", ".join(
        f"θ{j + 1} {100 * smaller[j]:.2g} % smaller (Ĝ over-compensates)" for j in range(2)
    )
    assert gravity_comparison(rest) == expected
    assert expected.startswith("θ1 10 % smaller")
    assert "θ2 36 % smaller" in expected


def test_a_plant_within_the_threshold_is_about_the_same(paper_arm):
    plant = _scaled(paper_arm, 1.005)
    assert mass_comparison(plant, paper_arm) == (
        "weighs about as much as the model the controllers use (2.01 kg against 2 kg, +0.5 %)"
    )
    rest = gravity_rest(plant, paper_arm, KP, TARGET)
    assert rest is not None
    assert gravity_comparison(rest) == (
        "θ1 about the same (+0.5 %: Ĝ about matches G), θ2 about the same (+0.5 %: Ĝ about "
        "matches G)"
    )


def test_the_mismatch_is_taken_where_the_steady_error_solves_it(paper_arm, table7_arm):
    """K_p e = G − Ĝ at q = q_d − e to round-off; at q_d (the old evaluation point) the same
    numbers disagree by 8-11 %."""
    rest = gravity_rest(table7_arm, paper_arm, KP, TARGET)
    assert rest is not None
    np.testing.assert_allclose(KP * rest.error, rest.mismatch, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(rest.position, TARGET - rest.error, rtol=0, atol=0)
    np.testing.assert_allclose(rest.plant, table7_arm.gravity(rest.position), rtol=1e-15)
    at_target = table7_arm.gravity(TARGET) - paper_arm.gravity(TARGET)
    gap = np.abs(at_target / (KP * rest.error) - 1.0)
    assert np.all((gap > 0.07) & (gap < 0.12)), gap


@pytest.mark.parametrize(("delay", "seen"), [(0.1, 0.1), (-0.05, -0.05), (0.0, 0.0), (0.7, -0.3)])
@pytest.mark.parametrize("duration", [6.0, 4.3])
def test_phase_delay_says_lags_and_leads(delay, seen, duration):
    """A 1 Hz sinusoid delayed by ``delay`` [s] is seen ``seen`` s late: its delay modulo the
    period, within ±half of it, whether or not the run spans whole periods."""
    t = np.arange(0.0, duration, 1e-3)  # [s]
    reference = 0.5 * np.sin(2.0 * np.pi * t)
    response = 0.4 * np.sin(2.0 * np.pi * (t - delay)) + 0.1
    assert phase_delay(t, reference, response, 0.5) == pytest.approx(seen, abs=1e-3)
