"""PD (eq. 6) and PD with nominal gravity compensation, PD+G (eq. 7), in batched form."""

from __future__ import annotations

from typing import Literal

import numpy as np
from numba import njit

from ..model import ArmModel
from ..plant import ModelBatch
from .base import Controller, gain_vector
from .registry import BuildContext, ControllerSettings, ControllerType, Gains

#: Table 2 of the paper: the tuned PD gains of the 2-DOF arm.
PAPER_KP = (49.8072, 18.4379)  # [N·m/rad]
PAPER_KD = (16.0914, 19.6671)  # [N·m·s/rad]


@njit(cache=True)
def pd_law(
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
    """Per run b: e = q_d - q, ė = q̇_d - q̇, τ_PD = K_p e + K_d ė (diagonal gains).

    Shapes: q, v, error, error_rate, tau_pd ``(B, n)``; q_d, v_d, kp, kd ``(n,)``.
    """
    for b in range(q.shape[0]):
        for i in range(q.shape[1]):
            error[b, i] = q_d[i] - q[b, i]
            error_rate[b, i] = v_d[i] - v[b, i]
            tau_pd[b, i] = kp[i] * error[b, i] + kd[i] * error_rate[b, i]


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

    def _allocate(self, batch: int) -> None:
        shape = (batch, self.n)
        self.error = np.zeros(shape)  # e [rad]
        self.error_rate = np.zeros(shape)  # ė [rad/s]
        self.tau_pd = np.zeros(shape)  # [N·m]
        self.batch_signals = {"tau_pd": self.tau_pd}
        # The kernel's fixed arguments, bound once (the loop then looks up nothing).
        self._pd_arguments = (self.kp, self.kd, self.error, self.error_rate, self.tau_pd)

    def _pd(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray) -> np.ndarray:
        pd_law(q, v, q_d, v_d, *self._pd_arguments)
        return self.tau_pd

    def _torque_batch(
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

    def _allocate(self, batch: int) -> None:
        super()._allocate(batch)
        self._gravity = ModelBatch(self.nominal.model, batch, threads=self.threads)
        self.tau_g = np.zeros((batch, self.n))  # Ĝ(q) [N·m]
        self.batch_signals["tau_g"] = self.tau_g

    def _pdg(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray) -> np.ndarray:
        tau = self._pd(q, v, q_d, v_d)
        self._gravity.gravity(q, self.tau_g)
        return tau + self.tau_g

    def _torque_batch(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        return self._pdg(q, v, q_d, v_d)


# ---------------------------------------------------------------------------- configuration
# The experiment-file tables of these controllers and their builders (see registry.py).


class PDConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "pd"`` (eq. 6) or ``"pdg"`` (eq. 7)."""

    type: Literal["pd", "pdg"]
    kp: Gains = None  # K_p [N·m/rad]; default ω²·D_ii(q0) (default_joint_gains)
    kd: Gains = None  # K_d [N·m·s/rad]; default 2ζω·D_ii(q0)


def build_pd(config: PDConfig, nominal: ArmModel, context: BuildContext) -> Controller:
    """PD (``pd``) or PD+G (``pdg``) on ``nominal``; unset gains from the nominal inertia."""
    kp, kd = context.gains(nominal, config.kp, config.kd)
    if config.type == "pdg":
        return PDGravityController(nominal, kp, kd)
    return PDController(nominal.n, kp, kd)


#: Registered by :mod:`~pdrbf_pin.controllers.registry`, in this order.
CONTROLLER_TYPES = (
    ControllerType("pd", PDConfig, build_pd, "PD, eq. (6)"),
    ControllerType("pdg", PDConfig, build_pd, "PD with nominal gravity compensation, eq. (7)"),
)
