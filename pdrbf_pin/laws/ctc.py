"""Computed torque on the nominal model as pure functions of one run (see
:mod:`pdrbf_pin.controllers.computed_torque`): a_cmd = q̈_d + K_p e + K_d ė, then
τ = RNEA(q, q̇, a_cmd) + B̂ q̇, the RNEA a model request of the engine."""

from __future__ import annotations

import numpy as np
from numba import njit

from .pd import EXTRA, N, pd_part

#: ints slots of computed torque, after the PD family's (whose τ_PD slot holds a_cmd): RNEA's
#: output in the memory, the nominal damping B̂ in the parameters.
TAU_MODEL, DAMPING, SLOTS = range(EXTRA, EXTRA + 3)


@njit(cache=True, inline="always")
def ctc_prepare(
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
) -> None:
    """a_cmd = K_p e + K_d ė + q̈_d [rad/s²], the input of the RNEA request."""
    a_cmd = pd_part(ints, reals, memory, q, v, q_d, v_d)
    for i in range(ints[N]):
        a_cmd[i] = a_cmd[i] + a_d[i]


@njit(cache=True, inline="always")
def ctc_torque(
    ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, v: np.ndarray, tau: np.ndarray
) -> None:
    """τ = RNEA(q, q̇, a_cmd) + B̂ q̇ (the RNEA written into the memory by the engine)."""
    n = ints[N]
    model = memory[ints[TAU_MODEL] : ints[TAU_MODEL] + n]
    damping = reals[ints[DAMPING] : ints[DAMPING] + n]
    for i in range(n):
        model[i] = model[i] + damping[i] * v[i]
        tau[i] = model[i]
