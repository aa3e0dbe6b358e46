"""PID and PID+G with a clamped integrator, and the two-degree-of-freedom PID+G, as pure
functions of one run (see :mod:`pdrbf_pin.controllers.pid` for the laws and their defaults).

The three are one law: the parts of the two-degree-of-freedom form (the setpoint weights, the
conditional integration) are present in its program only (their ``ints`` slots are -1 in the
others'), so that with weights 1 and no effort limit it is PID+G arithmetic for arithmetic.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .pd import ERROR, EXTRA, N, add_gravity, pd_part

#: ints slots of the PID laws, after the PD family's: τ_I and z in the memory, K_i and z̄ in
#: the parameters; of the two-degree-of-freedom form: K_p(1 − b), K_d(1 − c) and the
#: operating point q̄ in the parameters, the unsaturated demand τ in the memory, the effort
#: limit τ̄ in the parameters.
TAU_I, INTEGRAL, KI, BOUND, P_REST, D_REST, ANCHOR, DEMAND, EFFORT, SLOTS = range(
    EXTRA, EXTRA + 10
)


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
    """τ = K_p e + K_d ė + K_i z (+ Ĝ(q) for PID+G) of one run; with setpoint weights,
    τ_PD = K_p(b(q_d − q̄) − (q − q̄)) + K_d(c q̇_d − q̇), written as τ_PD − K_p(1 − b)(q_d − q̄)
    − K_d(1 − c) q̇_d (exactly τ_PD when b = c = 1)."""
    n = ints[N]
    tau_pd = pd_part(ints, reals, memory, q, v, q_d, v_d)
    if ints[P_REST] >= 0:
        p_rest, d_rest = (
            reals[ints[P_REST] : ints[P_REST] + n],
            reals[ints[D_REST] : ints[D_REST] + n],
        )
        anchor = reals[ints[ANCHOR] : ints[ANCHOR] + n]
        for i in range(n):
            tau_pd[i] = tau_pd[i] - (p_rest[i] * (q_d[i] - anchor[i]) + d_rest[i] * v_d[i])
    ki, integral = reals[ints[KI] : ints[KI] + n], memory[ints[INTEGRAL] : ints[INTEGRAL] + n]
    tau_i = memory[ints[TAU_I] : ints[TAU_I] + n]
    for i in range(n):
        tau_i[i] = ki[i] * integral[i]
        tau[i] = tau_pd[i] + tau_i[i]
    add_gravity(ints, memory, tau)
    if ints[DEMAND] >= 0:  # the conditional integration's input: τ before the actuators
        demand = memory[ints[DEMAND] : ints[DEMAND] + n]
        for i in range(n):
            demand[i] = tau[i]


@njit(cache=True, inline="always")
def pid_update(ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, period: float) -> None:
    """z ← clip(z + T_c e, -z̄, z̄) of one run (forward Euler, anti-windup by clamping); in
    the two-degree-of-freedom form z_i holds instead while |τ_i| > τ̄_i and e_i has the sign
    of τ_i (τ the unsaturated demand: integrating would push it further past the limit)."""
    n = ints[N]
    integral = memory[ints[INTEGRAL] : ints[INTEGRAL] + n]
    error, bound = memory[ints[ERROR] : ints[ERROR] + n], reals[ints[BOUND] : ints[BOUND] + n]
    conditional = ints[DEMAND] >= 0
    for i in range(n):
        if conditional:
            demand, limit = memory[ints[DEMAND] + i], reals[ints[EFFORT] + i]
            if (demand > limit and error[i] > 0.0) or (demand < -limit and error[i] < 0.0):
                continue
        value = integral[i] + period * error[i]
        # np.clip's order: the lower bound first, then the upper one.
        low = -bound[i]
        value = low if value < low else value
        integral[i] = bound[i] if value > bound[i] else value
