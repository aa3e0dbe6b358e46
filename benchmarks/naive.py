"""The naive reference loop the benchmarks compare against.

The same closed loop as the toolkit (PD+G+RBFNN of the paper, per-joint networks of Table 3,
RK4 with the torque held over the step), written the plain way: numpy arrays and ``pin.aba``
calls, no kernels, no preallocation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from pdrbf_pin.controllers.rbf import PAPER_ALPHA, PAPER_CENTRES
from pdrbf_pin.model import ArmModel


def naive_run(
    arm: ArmModel,
    duration: float,
    period: float,
    amplitude: np.ndarray,
    step_time: np.ndarray,
    kp_gains: Sequence[float],
    kd_gains: Sequence[float],
) -> np.ndarray:
    """q(t) ``(K, n)`` of the staggered-step run, computed plainly."""
    model, data = arm.model, arm.model.createData()
    nominal_data = arm.model.createData()
    n = model.nv
    damping = np.array(model.damping)
    kp, kd = np.array(kp_gains), np.array(kd_gains)
    centres = np.array(PAPER_CENTRES).T  # (M, 2): one row per neuron, (e, ė)
    sigma = np.ones(n)
    weights = np.zeros((n, centres.shape[0]))
    steps = round(duration / period)
    x = np.zeros(2 * n)
    q_log = np.empty((steps + 1, n))

    def f(state: np.ndarray, tau: np.ndarray) -> np.ndarray:
        q, v = state[:n], state[n:]
        return np.concatenate([v, pin.aba(model, data, q, v, tau - damping * v)])

    for k in range(steps + 1):
        t = k * period
        q, v = x[:n], x[n:]
        q_log[k] = q
        q_d = np.where(t >= step_time, amplitude, 0.0)
        v_d = np.zeros(n)
        e, e_dot = q_d - q, v_d - v
        tau_pd = kp * e + kd * e_dot
        gravity = pin.computeGeneralizedGravity(model, nominal_data, q)
        inputs = np.stack([e, e_dot], axis=1)  # (n, 2)
        squared = np.sum((inputs[:, None, :] - centres[None, :, :]) ** 2, axis=2)
        phi = np.exp(-squared / (2.0 * sigma[:, None] ** 2))
        tau = tau_pd + gravity + np.sum(weights * phi, axis=1)
        weights = weights + PAPER_ALPHA * tau_pd[:, None] * phi
        if k == steps:
            break
        k1 = f(x, tau)
        k2 = f(x + 0.5 * period * k1, tau)
        k3 = f(x + 0.5 * period * k2, tau)
        k4 = f(x + period * k3, tau)
        x = x + period / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return q_log
