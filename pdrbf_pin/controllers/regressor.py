"""Linear-in-the-parameters dynamics from Pinocchio: the regressors of the adaptive baselines.

Rigid-body dynamics is linear in the inertial parameters. With θ the 10 dynamic parameters of
every body (Pinocchio's ``Inertia.toDynamicParameters``: [m, m c_x, m c_y, m c_z, I_xx, I_xy,
I_yy, I_xz, I_yz, I_zz], the inertia about the body frame's origin, in the body frame; units
kg, kg·m, kg·m²), Pinocchio's ``computeJointTorqueRegressor(q, v, a)`` gives Y with

    Y(q, v, a) θ = M(q) a + C(q, v) v + G(q)                        (RNEA without damping)

**The Slotine–Li regressor.** The adaptive law of Slotine and Li needs
Y_SL(q, q̇, q̇_r, q̈_r) θ = M(q) q̈_r + C(q, q̇) q̇_r + G(q) with two *different* velocities.
With the Christoffel-symbol C (the one Pinocchio's ``computeCoriolisMatrix`` returns),
[C(q, v) w]_i = Σ_jk Γ_ijk(q) v_j w_k with Γ_ijk symmetric in j, k: B(v, w) = C(q, v) w is a
symmetric bilinear form whose diagonal is the Coriolis term h(v) = C(q, v) v. Polarisation
gives it exactly from h: B(v, w) = ¼ (h(v + w) − h(v − w)). Each h is a regressor at zero
acceleration less the gravity regressor, and the gravity columns cancel in the difference:

    Y_SL(q, q̇, q̇_r, q̈_r) = Y(q, 0, q̈_r) + ¼ [Y(q, q̇ + q̇_r, 0) − Y(q, q̇ − q̇_r, 0)]

(three regressor calls, exact to round-off; ``tests/test_baselines.py`` checks it against
``ArmModel``'s M, C and G to 1e-10 on the paper's arm and UR5). The gravity regressor is
Y_g(q) = Y(q, 0, 0). Viscous damping B q̇ is not in Pinocchio's regressor; when a law adapts
it too, its parameters (one per joint, N·m·s/rad) follow the inertial ones and its regressor
columns are diag(q̇_r).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from ..laws.adaptive import slotine_li_combine

#: Dynamic parameters per body, in Pinocchio's order.
PARAMETERS_PER_BODY = 10
#: Names of the 10 parameters of a body (``Inertia.toDynamicParameters``).
PARAMETER_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
#: Their units.
PARAMETER_UNITS = ("kg", "kg·m", "kg·m", "kg·m", *("kg·m²",) * 6)


def inertial_parameters(model: pin.Model) -> np.ndarray:
    """θ of a model: the 10 dynamic parameters of each body, stacked, ``(10·n,)``."""
    return np.concatenate(
        [np.asarray(model.inertias[i].toDynamicParameters()) for i in range(1, model.njoints)]
    )


def parameter_labels(model: pin.Model, damping: bool = False) -> list[str]:
    """``joint/parameter`` names of θ (then ``joint/b`` for damping), for tables and plots."""
    labels = [
        f"{model.names[i]}/{name}" for i in range(1, model.njoints) for name in PARAMETER_NAMES
    ]
    if damping:
        labels += [f"{model.names[i]}/b" for i in range(1, model.njoints)]
    return labels


def true_parameters(arm: Any, width: int) -> np.ndarray | None:
    """θ of a plant (an :class:`~pdrbf_pin.model.ArmModel`) in a law's layout of ``width``
    parameters: 10·n inertial, or 10·n + n with the joints' damping; ``None`` otherwise.

    For post-processing only (the parameter error of a run): a controller never sees it.
    """
    n = int(arm.model.nv)
    theta = inertial_parameters(arm.model)
    if width == PARAMETERS_PER_BODY * n:
        return theta
    if width == (PARAMETERS_PER_BODY + 1) * n:
        return np.concatenate([theta, np.asarray(arm.damping, dtype=float)])
    return None


class Regressor:
    """Pinocchio's joint-torque regressor of one (nominal) model, with its own data.

    Args:
        model: The model whose kinematics the regressor uses (placements, axes); its inertias
            play no part in Y.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.data = model.createData()
        self.n = int(model.nv)
        self.p = PARAMETERS_PER_BODY * self.n
        self._zero = np.zeros(self.n)

    def torque(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Y(q, v, a), ``(n, 10·n)``: Y θ = M(q) a + C(q, v) v + G(q) (a copy)."""
        return np.array(pin.computeJointTorqueRegressor(self.model, self.data, q, v, a))

    def gravity(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Y_g(q) = Y(q, 0, 0), ``(n, 10·n)``: Y_g θ = G(q)."""
        y = pin.computeJointTorqueRegressor(self.model, self.data, q, self._zero, self._zero)
        if out is None:
            return np.array(y)
        out[...] = y
        return out

    def slotine_li(
        self,
        q: np.ndarray,
        v: np.ndarray,
        v_r: np.ndarray,
        a_r: np.ndarray,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Y_SL(q, q̇, q̇_r, q̈_r), ``(n, 10·n)``: Y_SL θ = M(q) q̈_r + C(q, q̇) q̇_r + G(q),
        by polarisation of the Christoffel term (see the module docstring)."""
        model, data, zero = self.model, self.data, self._zero
        parts = [
            np.array(pin.computeJointTorqueRegressor(model, data, q, velocity, acceleration))
            for velocity, acceleration in ((zero, a_r), (v + v_r, zero), (v - v_r, zero))
        ]
        combined = np.empty((self.n, self.p))
        acceleration, plus, minus = (part.reshape(-1) for part in parts)
        combine: Any = slotine_li_combine
        combine(acceleration, plus, minus, combined.reshape(-1), self.n, self.p)
        if out is None:
            return combined
        out[...] = combined
        return out


def parameter_scales(model: pin.Model) -> np.ndarray:
    """A natural magnitude of each parameter of θ, ``(10·n,)``, for the default Γ.

    Per body of mass m (the bodies' mean mass where a body has none) and length ℓ = max(‖c‖,
    the radius of gyration about the centre of mass, 5 cm): m for the mass, m·ℓ for the first
    moments, m·ℓ² for the inertias. Γ = g·diag(scale²) then adapts every parameter in
    proportion to its own size (θ/scale is dimensionless).
    """
    bodies = [model.inertias[i] for i in range(1, model.njoints)]
    masses = np.array([float(body.mass) for body in bodies])
    fallback = float(masses[masses > 0].mean()) if np.any(masses > 0) else 1.0
    scales = []
    for body, mass in zip(bodies, masses, strict=True):
        mass = mass if mass > 0 else fallback
        gyration = np.sqrt(max(np.trace(np.asarray(body.inertia)), 0.0) / (2.0 * mass))
        length = max(float(np.linalg.norm(body.lever)), float(gyration), 0.05)
        scales.append([mass, *(mass * length,) * 3, *(mass * length**2,) * 6])
    return np.concatenate(scales)


def default_gamma(
    regressors: np.ndarray, shape: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, float]:
    """Γ = g·diag(shape) with g set so that the adaptation's torque-space gain Y Γ Yᵀ has, on
    average over ``regressors``, the trace of ``target``.

    Args:
        regressors: Y at representative states, ``(S, n, p)``.
        shape: The diagonal shape of Γ, ``(p,)`` (e.g. :func:`parameter_scales` squared).
        target: The wanted diagonal of Y Γ Yᵀ, ``(n,)`` [N·m/(rad/s)/s].

    Returns:
        (diag Γ ``(p,)``, g).
    """
    weighted = np.einsum("snp,p,snp->s", regressors, shape, regressors)
    mean = float(np.mean(weighted))
    if not np.isfinite(mean) or mean <= 0.0:
        return np.asarray(shape, dtype=float).copy(), 1.0
    gain = float(np.sum(target)) / mean
    return gain * np.asarray(shape, dtype=float), gain


def reference_states(
    reference: Any, times: np.ndarray, count: int = 50
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q_d, q̇_d, q̈_d) at ``count`` instants spread over ``times``, each ``(count, n)``: the
    representative states over which defaults (Γ, integral limits) are averaged."""
    times = np.asarray(times, dtype=float)
    picked = times[np.linspace(0, len(times) - 1, min(count, len(times))).round().astype(int)]
    q_d, v_d, a_d = reference.evaluate(picked)
    return np.asarray(q_d), np.asarray(v_d), np.asarray(a_d)


def add_parameter_error(result: Any, plant: Any) -> None:
    """Post-processing of a run: the signal ``theta_error`` = θ̂ − θ_plant ``(K, p)`` where the
    run logged ``theta_hat`` in a layout of :func:`true_parameters` (the toolkit's adaptive
    laws, or a user's that follows the convention). The plant's θ is read here, after the
    run, by the runner: the controller never sees it."""
    theta_hat = result.signals.get("theta_hat")
    if theta_hat is None or np.ndim(theta_hat) != 2:
        return
    truth = true_parameters(plant, int(np.shape(theta_hat)[1]))
    if truth is not None:
        result.signals["theta_error"] = np.asarray(theta_hat) - truth


def pseudo_inertia(theta: np.ndarray) -> np.ndarray:
    """The 4×4 pseudo-inertia J = [[½tr(I)𝟙 − I, h], [hᵀ, m]] of bodies' parameters
    ``(..., 10)`` (I about the body origin, h = m c): a body is physical iff J ≻ 0
    (Wensing, Kim & Slotine 2017). Returns ``(..., 4, 4)``."""
    theta = np.asarray(theta, dtype=float)
    m, h = theta[..., 0], theta[..., 1:4]
    ixx, ixy, iyy, ixz, iyz, izz = (theta[..., k] for k in range(4, 10))
    inertia = np.stack(
        [
            np.stack([ixx, ixy, ixz], -1),
            np.stack([ixy, iyy, iyz], -1),
            np.stack([ixz, iyz, izz], -1),
        ],
        -2,
    )
    trace = ixx + iyy + izz
    j = np.zeros((*theta.shape[:-1], 4, 4))
    j[..., :3, :3] = 0.5 * trace[..., None, None] * np.eye(3) - inertia
    j[..., :3, 3] = h
    j[..., 3, :3] = h
    j[..., 3, 3] = m
    return j


def from_pseudo_inertia(j: np.ndarray) -> np.ndarray:
    """The parameters ``(..., 10)`` of pseudo-inertias ``(..., 4, 4)`` (inverse of
    :func:`pseudo_inertia`: I = tr(Σ)𝟙 − Σ)."""
    sigma = j[..., :3, :3]
    inertia = np.trace(sigma, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - sigma
    return np.stack(
        [
            j[..., 3, 3],
            j[..., 0, 3],
            j[..., 1, 3],
            j[..., 2, 3],
            inertia[..., 0, 0],
            inertia[..., 0, 1],
            inertia[..., 1, 1],
            inertia[..., 0, 2],
            inertia[..., 1, 2],
            inertia[..., 2, 2],
        ],
        -1,
    )


#: Smallest eigenvalue kept by :func:`project_physical` [kg·m², kg·m, kg: J's mixed units].
PHYSICAL_FLOOR = 1e-8


def project_physical(theta: np.ndarray, floor: float = PHYSICAL_FLOOR) -> np.ndarray:
    """The bodies' parameters ``(..., 10)`` with each pseudo-inertia's eigenvalues raised to
    at least ``floor`` (the nearest J ⪰ floor·𝟙 in the Frobenius norm), so every body has a
    positive mass and a physical inertia (triangle inequalities included). A heuristic:
    the projection the Lyapunov argument of an adaptive law needs is in Γ⁻¹'s metric."""
    j = pseudo_inertia(theta)
    values, vectors = np.linalg.eigh(j)
    if np.all(values >= floor):
        return np.array(theta, dtype=float)
    clipped = np.maximum(values, floor)
    return from_pseudo_inertia(np.einsum("...ij,...j,...kj->...ik", vectors, clipped, vectors))
