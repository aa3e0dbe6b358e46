"""The stability proof's continuous-time law (eqs. 15, 24-33) as pure functions of one run.

    s = ė + Λe,   τ = K_d s + Ĝ(q) + τ_NN,   τ_NN,j = Σ_m W_jm φ_jm(x_j),  x_j = [e_j, ė_j]
    Ẇ_jm = Γ (φ_jm s_j - σ W_jm)

The weights W (n·M,) are a continuous state z, integrated with the plant at every integrator
stage (the C++ plant step calls :func:`filtered_rbf_rates` through a cfunc in the compiled
loop; the Python loop calls it through :func:`pdrbf_pin.laws.rates_rows`). The network is the
per-joint one of :mod:`pdrbf_pin.laws.rbf`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .pd import ERROR, KD, NEURONS, RATE, TAU_G, TAU_PD, N
from .rbf import CENTRES, GAMMA, LEAKAGE, PHI, SCALE, SLOTS, TAU_NN, WEIGHTS, per_joint_network_row

#: ints slots of this law, after the RBF laws' (their ALPHA slot unused): Λ and Γ in
#: ``reals``; s and a scratch Ẇ (the sample's, not integrated) in the memory.
LAMBDA, LEARNING, FILTERED, WEIGHT_RATE, FILTERED_SLOTS = range(SLOTS, SLOTS + 5)


@njit(cache=True, inline="always")
def filtered_rbf_rates(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    weights: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    tau: np.ndarray,
    weight_rate: np.ndarray,
) -> None:
    """τ (n,) [N·m] and Ẇ (n·M,) at the state (q, v, W); Ĝ(q) already in the memory.

    Writes e, ė, s, K_d s, τ_NN and φ into the run's memory (its signals).
    """
    n, neurons = ints[N], ints[NEURONS]
    error = memory[ints[ERROR] : ints[ERROR] + n]
    error_rate = memory[ints[RATE] : ints[RATE] + n]
    s = memory[ints[FILTERED] : ints[FILTERED] + n]
    tau_pd = memory[ints[TAU_PD] : ints[TAU_PD] + n]
    tau_g = memory[ints[TAU_G] : ints[TAU_G] + n]
    kd = reals[ints[KD] : ints[KD] + n]
    lam = reals[ints[LAMBDA] : ints[LAMBDA] + n]
    for i in range(n):
        error[i] = q_d[i] - q[i]
        error_rate[i] = v_d[i] - v[i]
        s[i] = error_rate[i] + lam[i] * error[i]
        tau_pd[i] = kd[i] * s[i]
        tau[i] = tau_pd[i] + tau_g[i]
    size = n * neurons
    phi = memory[ints[PHI] : ints[PHI] + size]
    per_joint_network_row(
        error,
        error_rate,
        reals[ints[SCALE] : ints[SCALE] + 2 * n],
        reals[ints[CENTRES] : ints[CENTRES] + 2 * size],
        reals[ints[GAMMA] : ints[GAMMA] + size],
        weights,
        phi,
        memory[ints[TAU_NN] : ints[TAU_NN] + n],
        tau,
    )
    learning, leakage = reals[ints[LEARNING]], reals[ints[LEAKAGE]]
    for j in range(n):
        for m in range(neurons):
            at = j * neurons + m
            weight_rate[at] = learning * (phi[at] * s[j] - leakage * weights[at])


@njit(cache=True, inline="always")
def filtered_rbf_torque(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    tau: np.ndarray,
) -> None:
    """τ at a control sample (for the log), with the run's current weights."""
    size = ints[N] * ints[NEURONS]
    weights = memory[ints[WEIGHTS] : ints[WEIGHTS] + size]
    rate = memory[ints[WEIGHT_RATE] : ints[WEIGHT_RATE] + size]
    filtered_rbf_rates(ints, reals, memory, weights, q, v, q_d, v_d, tau, rate)
