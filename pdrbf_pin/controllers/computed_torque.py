"""Computed-torque control with the nominal model: the model-based reference point.

τ = D̂(q)(q̈_d + K_p e + K_d ė) + Ĉ(q, q̇)q̇ + Ĝ(q) + B̂q̇ = RNEA_nominal(q, q̇, a_cmd) + B̂q̇,
with a_cmd = q̈_d + K_p e + K_d ė. With a perfect model the error obeys ë + K_d ė + K_p e = 0
per joint; K_p [1/s²] and K_d [1/s] are accelerations gains, not torque gains.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..model import ArmModel
from ..plant import ModelBatch
from .base import Controller, gain_vector
from .pd import pd_law
from .registry import BuildContext, ControllerSettings, ControllerType, Gains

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

    def _allocate(self, batch: int) -> None:
        shape = (batch, self.n)
        self.error, self.error_rate = np.zeros(shape), np.zeros(shape)
        self.a_cmd = np.zeros(shape)  # commanded acceleration [rad/s²]
        self.tau_model = np.zeros(shape)  # [N·m]
        self._model = ModelBatch(self.nominal.model, batch, threads=self.threads)
        self.batch_signals = {"a_cmd": self.a_cmd, "tau_model": self.tau_model}

    def _torque_batch(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        pd_law(q, v, q_d, v_d, self.kp, self.kd, self.error, self.error_rate, self.a_cmd)
        self.a_cmd += a_d
        self._model.inverse_dynamics(q, v, self.a_cmd, self.tau_model)
        self.tau_model += self.nominal.damping * v  # RNEA + B̂q̇
        return self.tau_model.copy()

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "kp": self.kp.tolist(), "kd": self.kd.tolist()}


# ---------------------------------------------------------------------------- configuration
# The experiment-file table of this controller and its builder (see registry.py).


class ComputedTorqueConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "ctc"``."""

    type: Literal["ctc"]
    kp: Gains = None  # outer-loop K_p [1/s²]; default ω² = 100
    kd: Gains = None  # outer-loop K_d [1/s]; default 2ζω = 20


def build_ctc(
    config: ComputedTorqueConfig, nominal: ArmModel, context: BuildContext
) -> Controller:
    """Computed torque on ``nominal`` (its own defaults for unset gains)."""
    return ComputedTorqueController(nominal, config.kp, config.kd)


#: Registered by :mod:`~pdrbf_pin.controllers.registry`.
CONTROLLER_TYPES = (
    ControllerType("ctc", ComputedTorqueConfig, build_ctc, "computed torque, nominal model"),
)
