"""Computed-torque control with the nominal model: the model-based reference point.

τ = D̂(q)(q̈_d + K_p e + K_d ė) + Ĉ(q, q̇)q̇ + Ĝ(q) + B̂q̇ = RNEA_nominal(q, q̇, a_cmd) + B̂q̇,
with a_cmd = q̈_d + K_p e + K_d ė. With a perfect model the error obeys ë + K_d ė + K_p e = 0
per joint; K_p [1/s²] and K_d [1/s] are accelerations gains, not torque gains.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np

from ..field_meta import about
from ..laws import LawProgram, ProgramBuilder
from ..laws import ctc as law_ctc
from ..laws import pd as law_pd
from ..laws.program import LAW_CTC, SERVICE_INVERSE_DYNAMICS
from ..model import ArmModel
from .base import Controller, ProgrammedController, gain_vector
from .registry import BuildContext, ControllerSettings, ControllerType, Gains

#: Default outer-loop natural frequency [rad/s] and damping ratio.
DEFAULT_OMEGA = 10.0
DEFAULT_ZETA = 1.0


class ComputedTorqueController(ProgrammedController):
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

    def program(self) -> LawProgram:
        n = self.n
        builder = ProgramBuilder(LAW_CTC, law_ctc.SLOTS, (n, 0))
        builder.memory(law_pd.TAU_PD, "a_cmd", (n,), signal=True)  # [rad/s²]
        builder.memory(law_ctc.TAU_MODEL, "tau_model", (n,), signal=True)  # [N·m]
        builder.memory(law_pd.ERROR, "error", (n,))
        builder.memory(law_pd.RATE, "error_rate", (n,))
        builder.real(law_pd.KP, self.kp)
        builder.real(law_pd.KD, self.kd)
        builder.real(law_ctc.DAMPING, self.nominal.damping)  # B̂ [N·m·s/rad]
        builder.request(SERVICE_INVERSE_DYNAMICS, law_ctc.TAU_MODEL, a=law_pd.TAU_PD)
        return builder.build(self.nominal)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        self.a_cmd, self.tau_model = views["a_cmd"], views["tau_model"]

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "kp": self.kp.tolist(), "kd": self.kd.tolist()}


# ---------------------------------------------------------------------------- configuration
# The experiment-file table of this controller and its builder (see registry.py).


class ComputedTorqueConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "ctc"``."""

    type: Literal["ctc"]
    kp: Annotated[Gains, about("outer-loop K_p; default ω² = 100", unit="1/s²")] = None
    kd: Annotated[Gains, about("outer-loop K_d; default 2ζω = 20", unit="1/s")] = None


def build_ctc(
    config: ComputedTorqueConfig, nominal: ArmModel, context: BuildContext
) -> Controller:
    """Computed torque on ``nominal`` (its own defaults for unset gains)."""
    return ComputedTorqueController(nominal, config.kp, config.kd)


#: Registered by :mod:`~pdrbf_pin.controllers.registry`.
CONTROLLER_TYPES = (
    ControllerType("ctc", ComputedTorqueConfig, build_ctc, "computed torque, nominal model"),
)
