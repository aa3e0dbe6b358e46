"""The built-in laws as pure functions over explicit arrays: the one copy of each law's maths.

Each law is a :class:`~pdrbf_pin.laws.program.LawProgram` (its parameters and its per-run
memory, flat) and the kernels of one run, ``prepare``, ``torque`` and ``update`` (see
:mod:`pdrbf_pin.laws.program`). :func:`law_torque` and :func:`law_update` dispatch on the
program's code: the compiled loop (:mod:`pdrbf_pin.engine.compiled`) calls them for its run
at every sample; the Python loop calls :func:`torque_rows` / :func:`update_rows`, which call
the same functions for each run. The ``Controller`` classes of :mod:`pdrbf_pin.controllers`
are the adapters that build the programs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .adaptive import (
    adaptive_gravity_torque,
    gradient_update,
    slotine_li_prepare,
    slotine_li_torque,
)
from .ctc import ctc_prepare, ctc_torque
from .filtered import filtered_rbf_rates, filtered_rbf_torque
from .pd import pd_torque
from .pid import pid_torque, pid_update
from .program import (
    LAW_ADAPTIVE_GRAVITY,
    LAW_CTC,
    LAW_FILTERED_RBF,
    LAW_PD,
    LAW_PDG,
    LAW_PID,
    LAW_PIDG,
    LAW_RBF_PER_JOINT,
    LAW_RBF_STACKED,
    LAW_SLOTINE_LI,
    LawProgram,
    ProgramBuilder,
    Signal,
)
from .rbf import rbf_torque, rbf_update

__all__ = [
    "LawProgram",
    "ProgramBuilder",
    "Signal",
    "law_prepare",
    "law_rates",
    "law_torque",
    "law_update",
    "prepare_rows",
    "rates_rows",
    "torque_rows",
    "update_rows",
]


@njit(cache=True, inline="always")
def law_torque(
    kind: int,
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
    tau: np.ndarray,
) -> None:
    """One run's torque ``tau`` (n,) [N·m] from its measurement q, v (n,) and the reference
    q_d, v_d, a_d (n,); ``memory`` (w,) is the run's."""
    if kind in (LAW_PD, LAW_PDG):
        pd_torque(ints, reals, memory, q, v, q_d, v_d, tau)
    elif kind in (LAW_RBF_PER_JOINT, LAW_RBF_STACKED):
        rbf_torque(ints, reals, memory, q, v, q_d, v_d, tau, kind == LAW_RBF_STACKED)
    elif kind in (LAW_PID, LAW_PIDG):
        pid_torque(ints, reals, memory, q, v, q_d, v_d, tau)
    elif kind == LAW_CTC:
        ctc_torque(ints, reals, memory, v, tau)
    elif kind == LAW_ADAPTIVE_GRAVITY:
        adaptive_gravity_torque(ints, reals, memory, q, v, q_d, v_d, tau)
    elif kind == LAW_SLOTINE_LI:
        slotine_li_torque(ints, reals, memory, tau)
    elif kind == LAW_FILTERED_RBF:
        filtered_rbf_torque(ints, reals, memory, q, v, q_d, v_d, tau)


@njit(cache=True, inline="always")
def law_rates(
    kind: int,
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    z: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
    tau: np.ndarray,
    z_rate: np.ndarray,
) -> None:
    """A continuous-time law at an integrator stage: τ (n,) [N·m] and ż (p,) at the state
    q, v (n,), z (p,) and the reference there; its model requests already served."""
    if kind == LAW_FILTERED_RBF:
        filtered_rbf_rates(ints, reals, memory, z, q, v, q_d, v_d, tau, z_rate)


@njit(cache=True, inline="always")
def law_prepare(
    kind: int,
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
) -> None:
    """One run's inputs of its model requests (laws without requests on computed inputs do
    nothing here)."""
    if kind == LAW_CTC:
        ctc_prepare(ints, reals, memory, q, v, q_d, v_d, a_d)
    elif kind == LAW_SLOTINE_LI:
        slotine_li_prepare(ints, reals, memory, q, v, q_d, v_d, a_d)


@njit(cache=True, inline="always")
def law_update(
    kind: int, ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, period: float
) -> None:
    """One run's adaptation after its sample, T_c = ``period`` [s]."""
    if kind in (LAW_RBF_PER_JOINT, LAW_RBF_STACKED):
        rbf_update(ints, reals, memory, kind == LAW_RBF_STACKED)
    elif kind in (LAW_PID, LAW_PIDG):
        pid_update(ints, reals, memory, period)
    elif kind in (LAW_ADAPTIVE_GRAVITY, LAW_SLOTINE_LI):
        gradient_update(ints, reals, memory, period)


@njit(cache=True, inline="always")
def torque_rows(
    kind: int,
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
    tau: np.ndarray,
) -> None:
    """:func:`law_torque` for each run: memory (B, w), q, v, tau (B, n); the reference (n,)."""
    for b in range(q.shape[0]):
        law_torque(kind, ints, reals, memory[b], q[b], v[b], q_d, v_d, a_d, tau[b])


@njit(cache=True, inline="always")
def rates_rows(
    kind: int,
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    z: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
    tau: np.ndarray,
    z_rate: np.ndarray,
) -> None:
    """:func:`law_rates` for each run: memory (B, w), z, z_rate (B, p), q, v, tau (B, n);
    the reference (n,)."""
    for b in range(q.shape[0]):
        law_rates(kind, ints, reals, memory[b], z[b], q[b], v[b], q_d, v_d, a_d, tau[b], z_rate[b])


@njit(cache=True, inline="always")
def prepare_rows(
    kind: int,
    ints: np.ndarray,
    reals: np.ndarray,
    memory: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
) -> None:
    """:func:`law_prepare` for each run: memory (B, w), q, v (B, n); the reference (n,)."""
    for b in range(q.shape[0]):
        law_prepare(kind, ints, reals, memory[b], q[b], v[b], q_d, v_d, a_d)


@njit(cache=True, inline="always")
def update_rows(
    kind: int, ints: np.ndarray, reals: np.ndarray, memory: np.ndarray, period: float
) -> None:
    """:func:`law_update` for each run of memory (B, w)."""
    for b in range(memory.shape[0]):
        law_update(kind, ints, reals, memory[b], period)
