"""PD (eq. 6) and PD with nominal gravity compensation, PD+G (eq. 7): the adapters of
:mod:`pdrbf_pin.laws.pd` (the laws' maths) with their experiment-file tables."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np

from ..field_meta import about
from ..laws import LawProgram, ProgramBuilder
from ..laws import pd as law_pd
from ..laws.program import LAW_PD, LAW_PDG, SERVICE_GRAVITY
from ..model import ArmModel
from .base import Controller, ProgrammedController, gain_vector
from .registry import BuildContext, ControllerSettings, ControllerType, Gains

#: Table 2 of the paper: the tuned PD gains of the 2-DOF arm.
PAPER_KP = (49.8072, 18.4379)  # [N·m/rad]
PAPER_KD = (16.0914, 19.6671)  # [N·m·s/rad]


def with_gravity(builder: ProgramBuilder, n: int) -> ProgramBuilder:
    """A PD-family program with Ĝ(q_m) [N·m] added to its torque: the signal ``tau_g``,
    filled by a gravity request of the engine."""
    builder.memory(law_pd.TAU_G, "tau_g", (n,), signal=True)
    builder.request(SERVICE_GRAVITY, law_pd.TAU_G)
    return builder


class PDController(ProgrammedController):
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

    def _builder(self, code: int, slots: int, neurons: int = 0) -> ProgramBuilder:
        """The PD part of the program: K_p, K_d; τ_PD (a signal), e, ė."""
        builder = ProgramBuilder(code, slots, (self.n, neurons))
        n = self.n
        builder.real(law_pd.KP, self.kp)
        builder.real(law_pd.KD, self.kd)
        builder.memory(law_pd.TAU_PD, "tau_pd", (n,), signal=True)
        builder.memory(law_pd.ERROR, "error", (n,))
        builder.memory(law_pd.RATE, "error_rate", (n,))
        return builder

    def program(self) -> LawProgram:
        return self._builder(LAW_PD, law_pd.EXTRA).build()

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        self.error = self._part(law_pd.ERROR, (self.n,))  # e [rad]
        self.error_rate = self._part(law_pd.RATE, (self.n,))  # ė [rad/s]
        self.tau_pd = views["tau_pd"]  # [N·m]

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

    def _builder(self, code: int, slots: int, neurons: int = 0) -> ProgramBuilder:
        return with_gravity(super()._builder(code, slots, neurons), self.n)

    def program(self) -> LawProgram:
        return self._builder(LAW_PDG, law_pd.EXTRA).build(self.nominal)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        super()._bind(views)
        self.tau_g = views["tau_g"]


# ---------------------------------------------------------------------------- configuration
# The experiment-file tables of these controllers and their builders (see registry.py).


class PDConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "pd"`` (eq. 6) or ``"pdg"`` (eq. 7)."""

    type: Literal["pd", "pdg"]
    kp: Annotated[
        Gains, about("K_p; default ω²·D_ii(q0) (default_joint_gains)", unit="N·m/rad")
    ] = None
    kd: Annotated[Gains, about("K_d; default 2ζω·D_ii(q0)", unit="N·m·s/rad")] = None


def build_pd(config: PDConfig, nominal: ArmModel, context: BuildContext) -> Controller:
    """PD (``pd``) or PD+G (``pdg``) on ``nominal``; unset gains from the nominal inertia."""
    kp, kd = context.gains(nominal, config.kp, config.kd)
    if config.type == "pdg":
        return PDGravityController(nominal, kp, kd)
    return PDController(nominal.n, kp, kd)


__all__ = ["PAPER_KD", "PAPER_KP", "PDController", "PDGravityController", "with_gravity"]

#: Registered by :mod:`~pdrbf_pin.controllers.registry`, in this order.
CONTROLLER_TYPES = (
    ControllerType("pd", PDConfig, build_pd, "PD, eq. (6)"),
    ControllerType("pdg", PDConfig, build_pd, "PD with nominal gravity compensation, eq. (7)"),
)
