"""PD (eq. 6) and PD+G (eq. 7) as pure functions of one run: the kernels every PD-family law
(PD+G+RBFNN, PID) builds on.

``ints`` slots (offsets into ``reals`` or a run's memory, -1: absent) are shared by the
family; :mod:`pdrbf_pin.laws.rbf` and :mod:`pdrbf_pin.laws.pid` add theirs from
:data:`EXTRA` on.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: ints slots: joints, neurons, then memory offsets (τ_PD, Ĝ, e, ė) and reals offsets (K_p, K_d).
N, NEURONS, TAU_PD, TAU_G, ERROR, RATE, KP, KD, EXTRA = range(9)


@njit(cache=True, inline="always")
def pd_row(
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
    """e = q_d - q, ė = q̇_d - q̇, τ_PD = K_p e + K_d ė (diagonal gains); every array ``(n,)``."""
    for i in range(q.shape[0]):
        error[i] = q_d[i] - q[i]
        error_rate[i] = v_d[i] - v[i]
        tau_pd[i] = kp[i] * error[i] + kd[i] * error_rate[i]


@njit(cache=True, inline="always")
def pd_part(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
) -> np.ndarray:
    """e, ė and τ_PD of one run into its memory; returns the τ_PD view ``(n,)``."""
    n = ints[N]
    tau_pd = memory[ints[TAU_PD] : ints[TAU_PD] + n]
    pd_row(
        q,
        v,
        q_d,
        v_d,
        reals[ints[KP] : ints[KP] + n],
        reals[ints[KD] : ints[KD] + n],
        memory[ints[ERROR] : ints[ERROR] + n],
        memory[ints[RATE] : ints[RATE] + n],
        tau_pd,
    )
    return tau_pd


@njit(cache=True, inline="always")
def add_gravity(ints: np.ndarray, memory: np.ndarray, tau: np.ndarray) -> None:
    """τ += Ĝ (written into the memory by the engine) when the law compensates gravity."""
    gravity = ints[TAU_G]
    if gravity >= 0:
        for i in range(ints[N]):
            tau[i] = tau[i] + memory[gravity + i]


@njit(cache=True, inline="always")
def pd_torque(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    tau: np.ndarray,
) -> None:
    """τ = K_p e + K_d ė (+ Ĝ(q) for PD+G) of one run, into ``tau`` ``(n,)``."""
    tau_pd = pd_part(ints, reals, memory, q, v, q_d, v_d)
    for i in range(ints[N]):
        tau[i] = tau_pd[i]
    add_gravity(ints, memory, tau)
