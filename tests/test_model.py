"""ArmModel against the paper's closed forms (independent check of Pinocchio) and invariants."""

from __future__ import annotations

import numpy as np
import paper_equations as paper
import pytest

from pdrbf_pin.model import ArmModel

STATES = 100
TOL = 1e-10


def _states(seed: int, count: int = STATES) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [
        (rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2))
        for _ in range(count)
    ]


@pytest.mark.parametrize(
    ("arm_name", "params"), [("paper_arm", paper.TABLE1), ("table7_arm", paper.TABLE7)]
)
def test_pinocchio_matches_corrected_closed_forms(request, arm_name, params):
    arm: ArmModel = request.getfixturevalue(arm_name)
    for q, v, _ in _states(1):
        np.testing.assert_allclose(
            arm.mass_matrix(q), paper.inertia_matrix(params, q), rtol=0, atol=TOL
        )
        np.testing.assert_allclose(
            arm.coriolis_matrix(q, v), paper.coriolis_matrix(params, q, v), atol=TOL
        )
        np.testing.assert_allclose(arm.gravity(q), paper.gravity(params, q), atol=TOL)
    np.testing.assert_allclose(arm.B, paper.damping(params), atol=TOL)


def test_printed_eq2_differs_from_rigid_body_by_i2_in_d11(paper_arm):
    """Eq. (2) as printed omits I2 from D11; the difference is exactly I2 at every state."""
    for q, _, _ in _states(2, 20):
        difference = paper_arm.mass_matrix(q) - paper.inertia_matrix(
            paper.TABLE1, q, as_printed=True
        )
        np.testing.assert_allclose(difference, [[paper.TABLE1.i2, 0.0], [0.0, 0.0]], atol=TOL)


def test_forward_and_inverse_dynamics_follow_eq1(paper_arm):
    p = paper.TABLE1
    for q, v, a in _states(3):
        tau = (
            paper.inertia_matrix(p, q) @ a
            + paper.coriolis_matrix(p, q, v) @ v
            + paper.gravity(p, q)
            + paper.damping(p) @ v
        )
        np.testing.assert_allclose(paper_arm.inverse_dynamics(q, v, a), tau, atol=1e-9)
        np.testing.assert_allclose(paper_arm.forward_dynamics(q, v, tau), a, atol=1e-9)


def test_analytic_mass_matrix_derivative(paper_arm):
    for q, v, _ in _states(4):
        np.testing.assert_allclose(
            paper_arm.mass_matrix_derivative(q, v),
            paper.mass_matrix_derivative(paper.TABLE1, q, v),
            atol=TOL,
        )


def test_energy_and_end_effector(paper_arm):
    p = paper.TABLE1
    for q, v, _ in _states(5, 20):
        kinetic = 0.5 * v @ paper.inertia_matrix(p, q) @ v
        assert paper_arm.kinetic_energy(q, v) == pytest.approx(kinetic, abs=TOL)
        height = p.m1 * p.d1 * np.sin(q[0]) + p.m2 * (
            p.l1 * np.sin(q[0]) + p.d2 * np.sin(q[0] + q[1])
        )
        assert paper_arm.potential_energy(q) == pytest.approx(p.g * height, abs=TOL)
        tip = [np.cos(q[0]) + np.cos(q[0] + q[1]), 0.0, np.sin(q[0]) + np.sin(q[0] + q[1])]
        np.testing.assert_allclose(paper_arm.end_effector_position(q), tip, atol=TOL)


def test_gravity_is_the_gradient_of_potential_energy(paper_arm):
    rng = np.random.default_rng(6)
    step = 1e-6
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        gradient = [
            (paper_arm.potential_energy(q + step * e) - paper_arm.potential_energy(q - step * e))
            / (2 * step)
            for e in np.eye(2)
        ]
        np.testing.assert_allclose(paper_arm.gravity(q), gradient, atol=1e-7)


@pytest.mark.parametrize(("name", "dof"), [("ur5", 6), ("panda", 7), ("double_pendulum", 2)])
def test_example_robot_data_arms(name, dof):
    arm = ArmModel.from_robot(name)
    assert arm.n == dof
    rng = np.random.default_rng(7)
    q = arm.sample_configuration(rng)
    v = rng.uniform(-1, 1, dof)
    a = rng.uniform(-1, 1, dof)
    d = arm.mass_matrix(q)
    np.testing.assert_allclose(d, d.T, atol=1e-14)
    assert np.linalg.eigvalsh(d).min() > 0
    tau = arm.inverse_dynamics(q, v, a)
    np.testing.assert_allclose(arm.forward_dynamics(q, v, tau), a, atol=1e-8)
    np.testing.assert_allclose(
        tau, d @ a + arm.coriolis_matrix(q, v) @ v + arm.gravity(q) + arm.B @ v, atol=1e-8
    )


def test_panda_fingers_are_locked():
    arm = ArmModel.from_robot("panda")
    assert all("finger" not in name for name in arm.joint_names)
    assert arm.end_effector == "panda_hand_tcp"
