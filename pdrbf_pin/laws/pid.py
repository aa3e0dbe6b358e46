"""PID and PID+G with a clamped integrator as pure functions of one run (see
:mod:`pdrbf_pin.controllers.pid` for the law and its defaults)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .pd import ERROR, EXTRA, N, add_gravity, pd_part

#: ints slots of the PID laws, after the PD family's: τ_I and z in the memory, K_i and z̄ in
#: the parameters.
TAU_I, INTEGRAL, KI, BOUND, SLOTS = range(EXTRA, EXTRA + 5)


@njit(cache=True, inline="always")
def pid_torque(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    tau: np.ndarray,
) -> None:
    """τ = K_p e + K_d ė + K_i z (+ Ĝ(q) for PID+G) of one run."""
    n = ints[N]
    tau_pd = pd_part(ints, reals, memory, q, v, q_d, v_d)
    ki, integral = reals[ints[KI] : ints[KI] + n], memory[ints[INTEGRAL] : ints[INTEGRAL] + n]
    tau_i = memory[ints[TAU_I] : ints[TAU_I] + n]
    for i in range(n):
        tau_i[i] = ki[i] * integral[i]
        tau[i] = tau_pd[i] + tau_i[i]
    add_gravity(ints, memory, tau)


@njit(cache=True, inline="always")
def pid_update(ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, period: float) -> None:
    """z ← clip(z + T_c e, -z̄, z̄) of one run (forward Euler, anti-windup by clamping)."""
    n = ints[N]
    integral = memory[ints[INTEGRAL] : ints[INTEGRAL] + n]
    error, bound = memory[ints[ERROR] : ints[ERROR] + n], reals[ints[BOUND] : ints[BOUND] + n]
    for i in range(n):
        value = integral[i] + period * error[i]
        # np.clip's order: the lower bound first, then the upper one.
        low = -bound[i]
        value = low if value < low else value
        integral[i] = bound[i] if value > bound[i] else value
