"""Computed-torque control with the nominal model: the model-based reference point.

τ = D̂(q)(q̈_d + K_p e + K_d ė) + Ĉ(q, q̇)q̇ + Ĝ(q) + B̂q̇ = RNEA_nominal(q, q̇, a_cmd) + B̂q̇,
with a_cmd = q̈_d + K_p e + K_d ė. With a perfect model the error obeys ë + K_d ė + K_p e = 0
per joint; K_p [1/s²] and K_d [1/s] are accelerations gains, not torque gains.
"""

from __future__ import annotations

import numpy as np

from .._kernels import pd_torque
from ..model import ArmModel
from .base import Controller, gain_vector

#: Default outer-loop natural frequency [rad/s] and damping ratio.
DEFAULT_OMEGA = 10.0
DEFAULT_ZETA = 1.0


class ComputedTorqueController(Controller):
    """Computed torque on the nominal model (see the module docstring).

    Args:
        nominal: The model the controller inverts.
        kp: Outer-loop stiffness [1/s²], ``(n,)`` or one number; default ω² = 100.
        kd: Outer-loop damping [1/s]; default 2ζω = 20.
    """

    kind = "ctc"

    def __init__(self, nominal: ArmModel, kp: object = None, kd: object = None):
        super().__init__(nominal.n)
        n = self.n
        self.kp = gain_vector(DEFAULT_OMEGA**2 if kp is None else kp, n, "kp")
        self.kd = gain_vector(2 * DEFAULT_ZETA * DEFAULT_OMEGA if kd is None else kd, n, "kd")
        self.nominal = nominal
        self.error, self.error_rate = np.zeros(n), np.zeros(n)
        self.a_cmd = np.zeros(n)  # commanded acceleration [rad/s²]
        self.tau_model = np.zeros(n)  # [N·m]
        self.signals = {"a_cmd": self.a_cmd, "tau_model": self.tau_model}

    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        pd_torque(q, v, q_d, v_d, self.kp, self.kd, self.error, self.error_rate, self.a_cmd)
        self.a_cmd += a_d
        self.tau_model[:] = self.nominal.inverse_dynamics(q, v, self.a_cmd)
        return self.tau_model.copy()

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "kp": self.kp.tolist(), "kd": self.kd.tolist()}
