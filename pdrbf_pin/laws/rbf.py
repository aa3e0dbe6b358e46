"""The adaptive RBF compensator (eqs. 8, 10, 12) as pure functions of one run.

Two layouts (see :mod:`pdrbf_pin.controllers.rbf`): ``per_joint`` (centres ``(n, M, 2)``,
γ = -1/(2σ²) ``(n, M)``, W and φ ``(n, M)``) and ``stacked`` (centres ``(M, 2n)``, γ ``(M,)``,
W ``(M, n)``, φ ``(M,)``), every array flat (C order) in ``reals`` or a run's memory.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .pd import ERROR, EXTRA, NEURONS, RATE, TAU_PD, N, pd_torque

#: ints slots of the RBF laws, after the PD family's.
TAU_NN, WEIGHTS, PHI, SCALE, CENTRES, GAMMA, ALPHA, LEAKAGE, SLOTS = range(EXTRA, EXTRA + 9)


@njit(cache=True, inline="always")
def per_joint_network_row(
    error: np.ndarray,
    error_rate: np.ndarray,
    scale: np.ndarray,
    centres: np.ndarray,
    gamma: np.ndarray,
    weights: np.ndarray,
    phi: np.ndarray,
    tau_nn: np.ndarray,
    tau: np.ndarray,
) -> None:
    """Per joint j: x = [e_j / s_e,j, ė_j / s_ė,j], φ_jm = exp(γ_jm ‖x - c_jm‖²),
    τ_NN,j = Σ_m W_jm φ_jm (eqs. 8, 10); τ_j += τ_NN,j.

    Flat shapes: error, error_rate, tau_nn, tau (n,); scale (n·2,); centres (n·M·2,);
    gamma, weights, phi (n·M,).
    """
    n = error.shape[0]
    neurons = gamma.shape[0] // n
    for j in range(n):
        x_e = error[j] / scale[2 * j]
        x_r = error_rate[j] / scale[2 * j + 1]
        total = 0.0
        for m in range(neurons):
            at = j * neurons + m
            de = x_e - centres[2 * at]
            dr = x_r - centres[2 * at + 1]
            value = math.exp(gamma[at] * (de * de + dr * dr))
            phi[at] = value
            total += weights[at] * value
        tau_nn[j] = total
        tau[j] += total


@njit(cache=True, inline="always")
def stacked_network_row(
    error: np.ndarray,
    error_rate: np.ndarray,
    scale: np.ndarray,
    centres: np.ndarray,
    gamma: np.ndarray,
    weights: np.ndarray,
    phi: np.ndarray,
    tau_nn: np.ndarray,
    tau: np.ndarray,
) -> None:
    """One network on x = [e / s_e; ė / s_ė] ∈ R^{2n}: φ_m = exp(γ_m ‖x - c_m‖²),
    τ_NN = Wᵀ φ; τ += τ_NN.

    Flat shapes: error, error_rate, tau_nn, tau (n,); scale (n·2,); centres (M·2n,);
    gamma, phi (M,); weights (M·n,).
    """
    n = error.shape[0]
    for j in range(n):
        tau_nn[j] = 0.0
    for m in range(gamma.shape[0]):
        squared = 0.0
        for k in range(n):
            d = error[k] / scale[2 * k] - centres[m * 2 * n + k]
            squared += d * d
        for k in range(n):
            d = error_rate[k] / scale[2 * k + 1] - centres[m * 2 * n + n + k]
            squared += d * d
        value = math.exp(gamma[m] * squared)
        phi[m] = value
        for j in range(n):
            tau_nn[j] += weights[m * n + j] * value
    for j in range(n):
        tau[j] += tau_nn[j]


@njit(cache=True, inline="always")
def per_joint_update_row(
    weights: np.ndarray, phi: np.ndarray, signal: np.ndarray, alpha: float, leakage: float
) -> None:
    """W_jm += α · (signal_j · φ_jm - leakage · W_jm) (eq. 12 with signal = PD; leakage is
    the σ-modification, 0 in the paper). Flat shapes: weights, phi (n·M,); signal (n,)."""
    n = signal.shape[0]
    neurons = weights.shape[0] // n
    for j in range(n):
        scaled = alpha * signal[j]
        for m in range(neurons):
            at = j * neurons + m
            weights[at] += scaled * phi[at] - alpha * leakage * weights[at]


@njit(cache=True, inline="always")
def stacked_update_row(
    weights: np.ndarray, phi: np.ndarray, signal: np.ndarray, alpha: float, leakage: float
) -> None:
    """W_mj += α · (φ_m · signal_j - leakage · W_mj). Flat shapes: weights (M·n,); phi (M,);
    signal (n,)."""
    n = signal.shape[0]
    for m in range(phi.shape[0]):
        scaled = alpha * phi[m]
        for j in range(n):
            at = m * n + j
            weights[at] += scaled * signal[j] - alpha * leakage * weights[at]


@njit(cache=True, inline="always")
def rbf_torque(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    tau: np.ndarray,
    stacked: bool,
) -> None:
    """τ = K_p e + K_d ė + Ĝ(q) + τ_NN (eq. 13) of one run."""
    pd_torque(ints, reals, memory, q, v, q_d, v_d, tau)
    n, neurons = ints[N], ints[NEURONS]
    size = neurons * n
    phi_size = neurons if stacked else size
    centre_size = size * 2
    gamma_size = neurons if stacked else size
    error = memory[ints[ERROR] : ints[ERROR] + n]
    error_rate = memory[ints[RATE] : ints[RATE] + n]
    scale = reals[ints[SCALE] : ints[SCALE] + 2 * n]
    centres = reals[ints[CENTRES] : ints[CENTRES] + centre_size]
    gamma = reals[ints[GAMMA] : ints[GAMMA] + gamma_size]
    weights = memory[ints[WEIGHTS] : ints[WEIGHTS] + size]
    phi = memory[ints[PHI] : ints[PHI] + phi_size]
    tau_nn = memory[ints[TAU_NN] : ints[TAU_NN] + n]
    if stacked:
        stacked_network_row(error, error_rate, scale, centres, gamma, weights, phi, tau_nn, tau)
    else:
        per_joint_network_row(error, error_rate, scale, centres, gamma, weights, phi, tau_nn, tau)


@njit(cache=True, inline="always")
def rbf_update(ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, stacked: bool) -> None:
    """W ← W + α (τ_PD φ - σ W) (eq. 12, σ-modification σ ≥ 0) of one run."""
    n, neurons = ints[N], ints[NEURONS]
    size = neurons * n
    weights = memory[ints[WEIGHTS] : ints[WEIGHTS] + size]
    signal = memory[ints[TAU_PD] : ints[TAU_PD] + n]
    alpha, leakage = reals[ints[ALPHA]], reals[ints[LEAKAGE]]
    if stacked:
        stacked_update_row(
            weights, memory[ints[PHI] : ints[PHI] + neurons], signal, alpha, leakage
        )
    else:
        per_joint_update_row(weights, memory[ints[PHI] : ints[PHI] + size], signal, alpha, leakage)
