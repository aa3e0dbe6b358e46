"""PD (eq. 6) and PD with nominal gravity compensation, PD+G (eq. 7)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._kernels import pd_torque
from ..model import ArmModel
from .base import Controller, gain_vector

#: Table 2 of the paper: the tuned PD gains of the 2-DOF arm.
PAPER_KP = (49.8072, 18.4379)  # [N·m/rad]
PAPER_KD = (16.0914, 19.6671)  # [N·m·s/rad]


class PDController(Controller):
    """τ = K_p e + K_d ė with e = q_d - q, ė = q̇_d - q̇ (eq. 6); K_p, K_d diagonal.

    Args:
        n: Number of joints.
        kp: Proportional gains [N·m/rad], ``(n,)`` or one number.
        kd: Derivative gains [N·m·s/rad], ``(n,)`` or one number.
    """

    kind = "pd"

    def __init__(self, n: int, kp: object, kd: object):
        super().__init__(n)
        self.kp = gain_vector(kp, n, "kp")
        self.kd = gain_vector(kd, n, "kd")
        self.error = np.zeros(n)  # e [rad]
        self.error_rate = np.zeros(n)  # ė [rad/s]
        self.tau_pd = np.zeros(n)  # [N·m]
        self.signals = {"tau_pd": self.tau_pd}

    def _pd(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray) -> np.ndarray:
        pd_torque(q, v, q_d, v_d, self.kp, self.kd, self.error, self.error_rate, self.tau_pd)
        return self.tau_pd

    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        return self._pd(q, v, q_d, v_d).copy()

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "kp": self.kp.tolist(), "kd": self.kd.tolist()}


class PDGravityController(PDController):
    """τ = K_p e + K_d ė + Ĝ(q) (eq. 7), Ĝ from the *nominal* model by Pinocchio.

    Args:
        nominal: The model the controller believes in (not the plant).
        kp, kd: As :class:`PDController`.
    """

    kind = "pdg"

    def __init__(self, nominal: ArmModel, kp: object, kd: object):
        super().__init__(nominal.n, kp, kd)
        self.nominal = nominal
        self._model = nominal.model
        self._data = nominal.new_data()
        self.tau_g = np.zeros(self.n)  # Ĝ(q) [N·m]
        self.signals = {"tau_pd": self.tau_pd, "tau_g": self.tau_g}

    def _pdg(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray) -> np.ndarray:
        tau = self._pd(q, v, q_d, v_d)
        self.tau_g[:] = pin.computeGeneralizedGravity(self._model, self._data, q)
        return tau + self.tau_g

    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        return self._pdg(q, v, q_d, v_d)
