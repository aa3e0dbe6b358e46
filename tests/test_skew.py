"""Skew-symmetry of Ḋ - 2C: Pinocchio's C passes, a valid but incompatible C′ fails."""

from __future__ import annotations

import re

import numpy as np
import paper_equations as paper
import pytest

from pdrbf_pin.errors import VerificationError
from pdrbf_pin.model import ArmModel
from pdrbf_pin.verification import (
    check_skew_symmetry,
    counterexample_coriolis,
    mass_matrix_derivative_fd,
)


def test_finite_difference_derivative_matches_closed_form(paper_arm):
    rng = np.random.default_rng(0)
    for _ in range(50):
        q, v = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-2, 2, 2)
        exact = paper.mass_matrix_derivative(paper.TABLE1, q, v)
        np.testing.assert_allclose(mass_matrix_derivative_fd(paper_arm, q, v), exact, atol=1e-9)


@pytest.mark.parametrize("robot", ["ur5", "panda", "double_pendulum"])
def test_pinocchio_coriolis_is_skew_compatible(robot):
    report = check_skew_symmetry(ArmModel.from_robot(robot), samples=30, seed=1)
    assert report.passed
    assert report.quadratic < 1e-7
    assert report.identity < 1e-7
    assert report.analytic_vs_fd < 1e-7


def test_paper_arm_residuals(paper_arm):
    report = check_skew_symmetry(paper_arm, samples=100, seed=0)
    assert report.passed
    # Relative to ‖Ḋ‖, which is small where sin θ2 · q̇2 is: the finite-difference rounding
    # (about 1e-13·‖D‖) then shows up near 1e-8 at worst.
    assert max(report.quadratic, report.antisymmetry, report.identity) < 1e-7


def test_the_counterexample_is_rejected(paper_arm):
    """The counterexample C′: same C′q̇ as C, but Ḋ - 2C′ is not skew-symmetric."""
    p = paper.TABLE1

    def c_prime(q, v):
        return paper.counterexample_coriolis(p, q, v)

    rng = np.random.default_rng(3)
    for _ in range(20):
        q, v = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-2, 2, 2)
        np.testing.assert_allclose(
            c_prime(q, v) @ v, paper_arm.coriolis_matrix(q, v) @ v, atol=1e-12
        )
    report = check_skew_symmetry(paper_arm, samples=50, seed=0, coriolis=c_prime, label="c_prime")
    assert not report.passed
    assert report.antisymmetry > 0.1


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_generic_counterexample_is_rejected(robot):
    arm = ArmModel.from_robot(robot)
    c_prime = counterexample_coriolis(arm)
    rng = np.random.default_rng(4)
    q, v = arm.sample_configuration(rng), rng.uniform(-1, 1, arm.n)
    np.testing.assert_allclose(c_prime(q, v) @ v, arm.coriolis_matrix(q, v) @ v, atol=1e-10)
    assert not check_skew_symmetry(arm, samples=10, coriolis=c_prime).passed


def test_zero_samples_is_an_error(paper_arm):
    with pytest.raises(VerificationError, match="samples: expected at least 1 sample, got 0"):
        check_skew_symmetry(paper_arm, samples=0)


def skew_output(*args: str) -> str:
    from click.testing import CliRunner

    from pdrbf_pin.cli import main

    result = CliRunner().invoke(main, ["verify", "skew", "--samples", "10", *args])
    assert result.exit_code == 0, result.output
    return result.output


#: Numbers as printed (7.024e-09, 1e-06, 7.40e-04): not symbols.
NUMBER = re.compile(r"\d+(?:\.\d+)?(?:e[+-]?\d+)?")
#: A mathematical symbol: one letter (with a dot, prime, subscript digit or ``_word``), not
#: part of a word; or the transpose mark.
SYMBOL = re.compile(r"(?<![A-Za-z'])[A-Za-zḊ]\u0307?(?:[′₁]|(?:_[a-z]+)?(?![A-Za-z'′₁]))|ᵀ")


def printed_symbols(lines: list[str]) -> set[str]:
    """The symbols of the verdict and residual lines (words, numbers, units and ``max``
    aside)."""
    found = set()
    for line in lines:
        text = re.sub(r"max |4th-order|rad/s", " ", line)
        text = NUMBER.sub(" ", text)
        found.update(SYMBOL.findall(text))
    return found


def definitions(lines: list[str]) -> dict[str, str]:
    """``where:`` block: symbol → meaning (``q, q̇`` defines both)."""
    block = lines[lines.index("where:") + 1 :]
    out = {}
    for line in block:
        assert line.startswith("  "), line
        key, meaning = re.split(r"\s{2,}", line.strip(), maxsplit=1)
        for symbol in key.split(", "):
            out[symbol] = meaning
    return out


@pytest.mark.parametrize("args", [(), ("--demo-counterexample",)])
def test_verify_skew_defines_every_symbol_it_prints(args):
    lines = skew_output(*args).splitlines()
    defined = definitions(lines)
    body = lines[: lines.index("where:")]
    symbols = printed_symbols(body)
    assert {"Ḋ", "C", "N", "x", "Ḋ_fd", "Ḋ_analytic", "q", "q̇", "h"} <= symbols
    assert symbols - set(defined) == set(), symbols - set(defined)
    assert all(meaning.strip() for meaning in defined.values())
    if "‖" in "\n".join(body):
        assert "‖·‖" in defined
    assert ("C′" in defined) == bool(args)  # C′ is defined where it is printed, only


def test_demo_counterexample_says_what_n_and_c_prime_are():
    lines = skew_output("--demo-counterexample").splitlines()
    headers = [line for line in lines if line.startswith("  C") and ": " in line]
    assert headers[0].startswith("  C = Pinocchio's, N = Ḋ-2C: PASS")
    assert headers[1].startswith("  C′ = C + e₁wᵀ (the counterexample), N = Ḋ-2C′: FAIL")
    defined = definitions(lines)
    assert defined["N"].startswith("Ḋ - 2C (Ḋ - 2C′ in C′'s rows) [kg·m²/s]")
    assert "C′q̇ = Cq̇" in defined["C′"]
    assert {"e₁", "w"} <= set(defined)
    assert any(line.startswith("  counterexample rejected: C′q̇ = Cq̇") for line in lines)
