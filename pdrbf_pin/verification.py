"""Numerical checks of the properties the paper's stability argument rests on.

Skew-symmetry (eq. 28): N = Ḋ - 2C must satisfy xᵀNx = 0 for every x, i.e. N + Nᵀ = 0, which
for a Christoffel-consistent C is the identity Ḋ = C + Cᵀ. Ḋ is computed independently of C:
by central finite differences of D(q) along q̇, and (for any arm) from Pinocchio's analytical
RNEA derivatives.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .errors import VerificationError
from .model import ArmModel

CoriolisFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]

#: Step along the unit direction of q̇ [rad] of the fourth-order central difference:
#: eps^(1/5) balances its O(h⁴) truncation error against the O(eps/h) rounding error of D(q),
#: leaving an absolute error near 1e-13·‖D‖ (a second-order stencil leaves about 1e-10·‖D‖,
#: too coarse where ‖Ḋ‖ is small).
FD_STEP = float(np.finfo(float).eps ** 0.2)
#: Default pass threshold of every relative residual.
DEFAULT_TOLERANCE = 1e-6
#: Default bound of sampled joint speeds [rad/s] ("realistic size" for these arms).
DEFAULT_SPEED = 2.0
#: Random test vectors x per state for the quadratic form.
PROBES_PER_STATE = 4


def mass_matrix_derivative_fd(
    arm: ArmModel, q: np.ndarray, v: np.ndarray, step: float = FD_STEP
) -> np.ndarray:
    """Ḋ(q, q̇) [kg·m²/s] by a fourth-order central difference of D along q̇, ``(n, n)``.

    Ḋ = dD(q + s·u)/ds · ‖q̇‖ with u = q̇/‖q̇‖, the derivative taken with the 5-point stencil
    (-D(2h) + 8D(h) - 8D(-h) + D(-2h)) / 12h.
    """
    speed = float(np.linalg.norm(v))
    if speed == 0.0:
        return np.zeros((arm.n, arm.n))
    direction = v / speed

    def at(offset: float) -> np.ndarray:
        return arm.mass_matrix(q + offset * step * direction)

    derivative = (-at(2.0) + 8.0 * at(1.0) - 8.0 * at(-1.0) + at(-2.0)) / (12.0 * step)
    return derivative * speed


@dataclass(frozen=True)
class SkewReport:
    """Worst relative residuals over the sampled states.

    Attributes:
        robot: Arm checked.
        samples: States sampled; ``skipped`` of them had ‖Ḋ‖ too small to normalise by.
        quadratic: max |xᵀ(Ḋ - 2C)x| / (‖x‖²·‖Ḋ‖).
        antisymmetry: max ‖N + Nᵀ‖ / ‖Ḋ‖ with N = Ḋ - 2C.
        identity: max ‖Ḋ - (C + Cᵀ)‖ / ‖Ḋ‖.
        analytic_vs_fd: max ‖Ḋ_analytic - Ḋ_fd‖ / ‖Ḋ‖ (agreement of the two Ḋ).
        tolerance: Pass threshold of the first three.
        coriolis: Which C was checked (``"pinocchio"`` or ``"counterexample"``).
    """

    robot: str
    samples: int
    skipped: int
    seed: int
    fd_step: float
    quadratic: float
    antisymmetry: float
    identity: float
    analytic_vs_fd: float
    tolerance: float
    coriolis: str

    @property
    def passed(self) -> bool:
        return max(self.quadratic, self.antisymmetry, self.identity) <= self.tolerance

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "passed": self.passed}


def counterexample_coriolis(arm: ArmModel) -> CoriolisFunction:
    """A valid factorisation C′ with C′(q, q̇) q̇ = C(q, q̇) q̇ that is *not* skew-compatible.

    C′ = C + e₁ wᵀ with w ⊥ q̇, scaled to ‖C‖. For the 2-DOF arm, w ∝ (-q̇₂, q̇₁): the
    family of the issue's C′ = [[-2h q̇₂, -h q̇₂], [h q̇₁, 0]].
    """

    def coriolis(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        c = arm.coriolis_matrix(q, v)
        speed_squared = float(v @ v)
        if speed_squared == 0.0:
            return c
        w = np.ones(arm.n) - v * (float(np.sum(v)) / speed_squared)
        if arm.n == 2:
            w = np.array([-v[1], v[0]])
        scale = np.linalg.norm(c) / max(float(np.linalg.norm(w)), 1e-300)
        extra = np.zeros((arm.n, arm.n))
        extra[0, :] = scale * w
        return c + extra

    return coriolis


def check_skew_symmetry(
    arm: ArmModel,
    *,
    samples: int = 100,
    seed: int = 0,
    speed: float = DEFAULT_SPEED,
    tolerance: float = DEFAULT_TOLERANCE,
    coriolis: CoriolisFunction | None = None,
    label: str = "pinocchio",
) -> SkewReport:
    """Check Ḋ - 2C skew-symmetry at ``samples`` seeded random states.

    Args:
        arm: The arm.
        samples: Number of random states (q uniform within limits clipped to ±π,
            q̇ uniform in ±``speed``).
        seed: Seed of the state sampler.
        speed: Bound of sampled joint speeds [rad/s].
        tolerance: Pass threshold of the relative residuals.
        coriolis: C(q, q̇) to check; default Pinocchio's (:meth:`ArmModel.coriolis_matrix`).
        label: Name of ``coriolis`` in the report.
    """
    if samples < 1:
        raise VerificationError(f"expected at least 1 sample, got {samples}", field="samples")
    if not (math.isfinite(speed) and speed > 0.0):
        raise VerificationError(f"expected a positive speed, got {speed}", field="speed")
    coriolis = coriolis or arm.coriolis_matrix
    rng = np.random.default_rng(seed)
    worst = {"quadratic": 0.0, "antisymmetry": 0.0, "identity": 0.0, "analytic": 0.0}
    skipped = 0
    for _ in range(samples):
        q = arm.sample_configuration(rng)
        v = rng.uniform(-speed, speed, arm.n)
        probes = rng.standard_normal((PROBES_PER_STATE, arm.n))
        d_dot = mass_matrix_derivative_fd(arm, q, v)
        scale = float(np.linalg.norm(d_dot))
        if scale <= 1e-9 * float(np.linalg.norm(arm.mass_matrix(q))):
            skipped += 1
            continue
        c = coriolis(q, v)
        n_matrix = d_dot - 2.0 * c
        quadratic = np.abs(np.einsum("ki,ij,kj->k", probes, n_matrix, probes))
        quadratic /= np.einsum("ki,ki->k", probes, probes) * scale
        worst["quadratic"] = max(worst["quadratic"], float(quadratic.max()))
        worst["antisymmetry"] = max(
            worst["antisymmetry"], float(np.linalg.norm(n_matrix + n_matrix.T)) / scale
        )
        worst["identity"] = max(worst["identity"], float(np.linalg.norm(d_dot - c - c.T)) / scale)
        analytic = arm.mass_matrix_derivative(q, v)
        worst["analytic"] = max(worst["analytic"], float(np.linalg.norm(analytic - d_dot)) / scale)
    return SkewReport(
        robot=arm.name,
        samples=samples,
        skipped=skipped,
        seed=seed,
        fd_step=FD_STEP,
        quadratic=worst["quadratic"],
        antisymmetry=worst["antisymmetry"],
        identity=worst["identity"],
        analytic_vs_fd=worst["analytic"],
        tolerance=tolerance,
        coriolis=label,
    )
