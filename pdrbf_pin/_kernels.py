"""Compiled arithmetic of the simulation hot path (numba).

Only element-wise vector arithmetic lives here: the integrator's stage combinations and the
RBF network's basis and update. All dynamics stay in Pinocchio, called between kernels.
Each kernel writes into arrays its caller owns, so the hot loop allocates nothing; one call
replaces the five to ten small numpy operations it fuses (each costs about as much as the
whole kernel call, see benchmarks/single_run.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def damped_stage(
    q: np.ndarray,
    v: np.ndarray,
    dq: np.ndarray,
    dv: np.ndarray,
    c: float,
    tau: np.ndarray,
    damping: np.ndarray,
    q_out: np.ndarray,
    v_out: np.ndarray,
    tau_out: np.ndarray,
) -> None:
    """q_out = q + c·dq, v_out = v + c·dv, tau_out = tau - damping ⊙ v_out."""
    for i in range(q.shape[0]):
        q_out[i] = q[i] + c * dq[i]
        v_out[i] = v[i] + c * dv[i]
        tau_out[i] = tau[i] - damping[i] * v_out[i]


@njit(cache=True)
def rk4_finish(
    q: np.ndarray,
    v: np.ndarray,
    v2: np.ndarray,
    v3: np.ndarray,
    v4: np.ndarray,
    a1: np.ndarray,
    a2: np.ndarray,
    a3: np.ndarray,
    a4: np.ndarray,
    h: float,
) -> float:
    """The RK4 update of (q, v) in place, from the four stage slopes.

    Returns:
        ‖q̇‖∞ after the step, or +inf if the new state holds a NaN or an infinity.
    """
    sixth = h / 6.0
    speed = 0.0
    for i in range(q.shape[0]):
        q[i] += sixth * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i])
        v[i] += sixth * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i])
        speed = _speed(speed, q[i], v[i])
    return speed


@njit(cache=True)
def _speed(speed: float, q: float, v: float) -> float:
    """Running max of |v|, forced to +inf by a non-finite q or v."""
    if not (math.isfinite(q) and math.isfinite(v)):
        return math.inf
    return max(speed, abs(v))


@njit(cache=True)
def euler_finish(q: np.ndarray, v: np.ndarray, a: np.ndarray, h: float) -> float:
    """Semi-implicit (symplectic) Euler in place: v += h·a, then q += h·v.

    Returns:
        ‖q̇‖∞ after the step, or +inf if the new state is not finite.
    """
    speed = 0.0
    for i in range(q.shape[0]):
        v[i] += h * a[i]
        q[i] += h * v[i]
        speed = _speed(speed, q[i], v[i])
    return speed


@njit(cache=True)
def pd_torque(
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    error: np.ndarray,
    error_rate: np.ndarray,
    tau_pd: np.ndarray,
) -> None:
    """e = q_d - q, ė = q̇_d - q̇, τ_PD = K_p e + K_d ė (diagonal gains)."""
    for i in range(q.shape[0]):
        error[i] = q_d[i] - q[i]
        error_rate[i] = v_d[i] - v[i]
        tau_pd[i] = kp[i] * error[i] + kd[i] * error_rate[i]


@njit(cache=True)
def rbf_per_joint(
    error: np.ndarray,
    error_rate: np.ndarray,
    centres: np.ndarray,
    gamma: np.ndarray,
    weights: np.ndarray,
    phi: np.ndarray,
    tau_nn: np.ndarray,
) -> None:
    """Per-joint networks: φ_jm = exp(γ_jm ‖[e_j, ė_j] - c_jm‖²), τ_NN,j = Σ_m W_jm φ_jm.

    Shapes: centres (n, M, 2), gamma = -1/(2σ²) (n, M), weights and phi (n, M).
    """
    for j in range(centres.shape[0]):
        total = 0.0
        for m in range(centres.shape[1]):
            de = error[j] - centres[j, m, 0]
            dr = error_rate[j] - centres[j, m, 1]
            value = math.exp(gamma[j, m] * (de * de + dr * dr))
            phi[j, m] = value
            total += weights[j, m] * value
        tau_nn[j] = total


@njit(cache=True)
def rbf_stacked(
    x: np.ndarray,
    centres: np.ndarray,
    gamma: np.ndarray,
    weights: np.ndarray,
    phi: np.ndarray,
    tau_nn: np.ndarray,
) -> None:
    """One network on x = [e; ė]: φ_m = exp(γ_m ‖x - c_m‖²), τ_NN = Wᵀφ.

    Shapes: x (2n,), centres (M, 2n), gamma (M,), weights (M, n), phi (M,), tau_nn (n,).
    """
    tau_nn[:] = 0.0
    for m in range(centres.shape[0]):
        squared = 0.0
        for k in range(x.shape[0]):
            d = x[k] - centres[m, k]
            squared += d * d
        value = math.exp(gamma[m] * squared)
        phi[m] = value
        for j in range(weights.shape[1]):
            tau_nn[j] += weights[m, j] * value


@njit(cache=True)
def rbf_update_per_joint(
    weights: np.ndarray, phi: np.ndarray, signal: np.ndarray, alpha: float, leakage: float
) -> None:
    """W_jm += α · (signal_j · φ_jm - leakage · W_jm) (eq. 12 with signal = PD; leakage is
    the σ-modification, 0 in the paper)."""
    for j in range(weights.shape[0]):
        scaled = alpha * signal[j]
        for m in range(weights.shape[1]):
            weights[j, m] += scaled * phi[j, m] - alpha * leakage * weights[j, m]


@njit(cache=True)
def rbf_update_stacked(
    weights: np.ndarray, phi: np.ndarray, signal: np.ndarray, alpha: float, leakage: float
) -> None:
    """W_mj += α · (φ_m · signal_j - leakage · W_mj) (eq. 12 with signal = PD)."""
    for m in range(weights.shape[0]):
        scaled = alpha * phi[m]
        for j in range(weights.shape[1]):
            weights[m, j] += scaled * signal[j] - alpha * leakage * weights[m, j]
