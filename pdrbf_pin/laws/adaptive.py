"""The regressor-based adaptive laws as pure functions of one run: adaptive gravity
compensation and Slotine–Li (see :mod:`pdrbf_pin.controllers.adaptive_gravity` and
:mod:`pdrbf_pin.controllers.slotine_li` for the laws, their defaults and their references).

Both use Pinocchio's joint-torque regressor Y(q, v, a) (n, 10n) through model requests, store
every regressor row-major and flat, and adapt by the same gradient step θ̂ ← θ̂ + T_c·Γ·Yᵀs
(:func:`gradient_row`). The projection onto physical parameters (optional) is numpy's, in the
adapter: a law that projects runs in the Python loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .pd import ERROR, EXTRA, KD, RATE, TAU_G, N, pd_part

#: ints slots of both laws, after the PD family's. Memory: s, θ̂, Y (n·p), a zero vector, and
#: for Slotine–Li q̇_r, q̈_r, q̇ ± q̇_r, the three regressors, τ_fb, τ_model. Parameters: Λ,
#: Γ (p,), the nominal damping B̂. Integers: p, whether B̂ is adapted (0 or 1).
(
    S,
    THETA,
    Y,
    ZERO,
    V_R,
    A_R,
    V_PLUS,
    V_MINUS,
    Y_ACCELERATION,
    Y_PLUS,
    Y_MINUS,
    TAU_FB,
    TAU_MODEL,
    LAM,
    GAMMA,
    DAMPING,
    PARAMETERS,
    ADAPT_DAMPING,
    SLOTS,
) = range(EXTRA, EXTRA + 19)


@njit(cache=True, inline="always")
def regressor_torque(y: np.ndarray, theta: np.ndarray, out: np.ndarray) -> None:
    """out = Y θ̂ for Y (n·p,) row-major, θ̂ (p,), out (n,)."""
    p = theta.shape[0]
    for i in range(out.shape[0]):
        total = 0.0
        for k in range(p):
            total += y[i * p + k] * theta[k]
        out[i] = total


@njit(cache=True, inline="always")
def gradient_row(
    theta: np.ndarray, y: np.ndarray, s: np.ndarray, gamma: np.ndarray, period: float
) -> None:
    """θ̂_k ← θ̂_k + (T_c Γ_k) Σ_i Y_ik s_i, the gradient law of one run: θ̂, Γ (p,), Y (n·p,)
    row-major, s (n,)."""
    p = theta.shape[0]
    for k in range(p):
        total = 0.0
        for i in range(s.shape[0]):
            total += y[i * p + k] * s[i]
        theta[k] = theta[k] + (period * gamma[k]) * total


@njit(cache=True, inline="always")
def slotine_li_combine(
    y_acceleration: np.ndarray,
    y_plus: np.ndarray,
    y_minus: np.ndarray,
    out: np.ndarray,
    n: int,
    stride: int,
) -> None:
    """Y_SL = Y(q, 0, q̈_r) + ¼ [Y(q, q̇ + q̇_r, 0) − Y(q, q̇ − q̇_r, 0)], element-wise in that
    order (see :mod:`pdrbf_pin.controllers.regressor`): the three inputs (n·10n,) row-major,
    into the first 10n columns of ``out``, row-major with ``stride`` entries per row."""
    width = 10 * n
    for i in range(n):
        for k in range(width):
            at = i * width + k
            value = y_acceleration[at] + 0.25 * y_plus[at]
            out[i * stride + k] = value - 0.25 * y_minus[at]


@njit(cache=True, inline="always")
def adaptive_gravity_torque(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    tau: np.ndarray,
) -> None:
    """τ = K_p e + K_d ė + Y_g(q) θ̂, s = ė + Λe (Y_g = Y(q, 0, 0), a request)."""
    n, p = ints[N], ints[PARAMETERS]
    tau_pd = pd_part(ints, reals, memory, q, v, q_d, v_d)
    error = memory[ints[ERROR] : ints[ERROR] + n]
    rate = memory[ints[RATE] : ints[RATE] + n]
    s = memory[ints[S] : ints[S] + n]
    lam = reals[ints[LAM] : ints[LAM] + n]
    tau_g = memory[ints[TAU_G] : ints[TAU_G] + n]
    for i in range(n):
        s[i] = lam[i] * error[i] + rate[i]
    regressor_torque(
        memory[ints[Y] : ints[Y] + n * p], memory[ints[THETA] : ints[THETA] + p], tau_g
    )
    for i in range(n):
        tau[i] = tau_pd[i] + tau_g[i]


@njit(cache=True, inline="always")
def slotine_li_prepare(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
) -> None:
    """q̇_r = q̇_d + Λe, q̈_r = q̈_d + Λė, s = q̇_r − q̇ and q̇ ± q̇_r, the requests' inputs."""
    n = ints[N]
    lam = reals[ints[LAM] : ints[LAM] + n]
    v_r, a_r = memory[ints[V_R] : ints[V_R] + n], memory[ints[A_R] : ints[A_R] + n]
    s = memory[ints[S] : ints[S] + n]
    plus, minus = (
        memory[ints[V_PLUS] : ints[V_PLUS] + n],
        memory[ints[V_MINUS] : ints[V_MINUS] + n],
    )
    for i in range(n):
        v_r[i] = lam[i] * (q_d[i] - q[i]) + v_d[i]
        a_r[i] = lam[i] * (v_d[i] - v[i]) + a_d[i]
        s[i] = v_r[i] - v[i]
        plus[i] = v[i] + v_r[i]
        minus[i] = v[i] - v_r[i]


@njit(cache=True, inline="always")
def slotine_li_torque(
    ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, tau: np.ndarray
) -> None:
    """τ = Y_SL θ̂ (+ B̂ q̇_r unless B̂ is adapted) + K_D s."""
    n, p = ints[N], ints[PARAMETERS]
    width = 10 * n
    y = memory[ints[Y] : ints[Y] + n * p]
    slotine_li_combine(
        memory[ints[Y_ACCELERATION] : ints[Y_ACCELERATION] + n * width],
        memory[ints[Y_PLUS] : ints[Y_PLUS] + n * width],
        memory[ints[Y_MINUS] : ints[Y_MINUS] + n * width],
        y,
        n,
        p,
    )
    v_r = memory[ints[V_R] : ints[V_R] + n]
    if ints[ADAPT_DAMPING]:
        for i in range(n):
            y[i * p + width + i] = v_r[i]
    model = memory[ints[TAU_MODEL] : ints[TAU_MODEL] + n]
    regressor_torque(y, memory[ints[THETA] : ints[THETA] + p], model)
    if not ints[ADAPT_DAMPING]:
        damping = reals[ints[DAMPING] : ints[DAMPING] + n]
        for i in range(n):
            model[i] = model[i] + damping[i] * v_r[i]
    kd = reals[ints[KD] : ints[KD] + n]
    s = memory[ints[S] : ints[S] + n]
    feedback = memory[ints[TAU_FB] : ints[TAU_FB] + n]
    for i in range(n):
        feedback[i] = kd[i] * s[i]
        tau[i] = model[i] + feedback[i]


@njit(cache=True, inline="always")
def gradient_update(
    ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, period: float
) -> None:
    """θ̂ ← θ̂ + T_c Γ Yᵀ s of one run (both laws)."""
    n, p = ints[N], ints[PARAMETERS]
    gradient_row(
        memory[ints[THETA] : ints[THETA] + p],
        memory[ints[Y] : ints[Y] + n * p],
        memory[ints[S] : ints[S] + n],
        reals[ints[GAMMA] : ints[GAMMA] + p],
        period,
    )
