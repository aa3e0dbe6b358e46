"""The paper's closed-form dynamics, eqs. (2)-(5), as printed and as corrected.

Written here, in the tests only, as an independent check of Pinocchio (the package never uses
them). See docs/paper-notes.md for the one printed term that differs from rigid-body dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PaperParameters:
    """Table 1 (nominal) or Table 7 (perturbed) values, SI units."""

    m1: float = 1.0  # [kg]
    m2: float = 1.0  # [kg]
    l1: float = 1.0  # [m]
    d1: float = 0.5  # [m]
    d2: float = 0.5  # [m]
    i1: float = 0.02  # [kg·m²]
    i2: float = 0.02  # [kg·m²]
    b1: float = 0.05  # [N·m·s/rad]
    b2: float = 0.05  # [N·m·s/rad]
    g: float = 9.81  # [m/s²]


TABLE1 = PaperParameters()
TABLE7 = PaperParameters(
    m1=1.2, m2=0.8, l1=0.9, d1=0.6, d2=0.4, i1=0.025, i2=0.015, b1=0.035, b2=0.025
)


def inertia_matrix(p: PaperParameters, q: np.ndarray, *, as_printed: bool = False) -> np.ndarray:
    """Eq. (2). ``as_printed`` omits I2 from D11, as the paper prints it."""
    c2 = np.cos(q[1])
    d12 = p.m2 * (p.d2**2 + p.l1 * p.d2 * c2) + p.i2
    d11 = p.m1 * p.d1**2 + p.i1 + p.m2 * (p.l1**2 + p.d2**2 + 2 * p.l1 * p.d2 * c2)
    if not as_printed:
        d11 += p.i2
    return np.array([[d11, d12], [d12, p.m2 * p.d2**2 + p.i2]])


def coriolis_matrix(p: PaperParameters, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Eq. (3)."""
    h = p.m2 * p.l1 * p.d2 * np.sin(q[1])
    return np.array([[-h * v[1], -h * (v[0] + v[1])], [h * v[0], 0.0]])


def gravity(p: PaperParameters, q: np.ndarray) -> np.ndarray:
    """Eq. (4)."""
    c12 = np.cos(q[0] + q[1])
    return np.array(
        [
            p.g * (p.m1 * p.d1 + p.m2 * p.l1) * np.cos(q[0]) + p.m2 * p.d2 * p.g * c12,
            p.m2 * p.d2 * p.g * c12,
        ]
    )


def damping(p: PaperParameters) -> np.ndarray:
    """Eq. (5)."""
    return np.diag([p.b1, p.b2])


def mass_matrix_derivative(p: PaperParameters, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Time derivative of the corrected eq. (2)."""
    h = p.m2 * p.l1 * p.d2 * np.sin(q[1]) * v[1]
    return np.array([[-2 * h, -h], [-h, 0.0]])


def counterexample_coriolis(p: PaperParameters, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C′ = [[-2h q̇2, -h q̇2], [h q̇1, 0]]: C′q̇ = Cq̇, yet Ḋ - 2C′ is not skew-symmetric."""
    h = p.m2 * p.l1 * p.d2 * np.sin(q[1])
    return np.array([[-2 * h * v[1], -h * v[1]], [h * v[0], 0.0]])
