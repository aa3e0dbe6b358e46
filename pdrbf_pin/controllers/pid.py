"""PID and PID with nominal gravity compensation (PID+G), with a clamped integrator.

Per control sample, with e = q_d − q and ė = q̇_d − q̇ (diagonal gains, per joint):

    τ = K_p e + K_d ė + K_i z  (+ Ĝ(q) for ``pidg``)
    z ← clip(z + T_c e, −z̄, z̄),   z̄ = τ̄_I / K_i                  (after the torque)

z ≈ ∫e dt [rad·s] is integrated once per sample (forward Euler, T_c the control period), after
that sample's torque. **Anti-windup by clamping**: the integrator state is clipped so that the
integral torque K_i z never exceeds the limit τ̄_I [N·m] per joint; at its bound the
integrator stops (it resumes as soon as e changes sign). The default limit is the largest
nominal gravity torque of the joint over the reference and 64 random configurations (what an
integral may have to supply), at least 0.1 rad·K_p.

Default K_i = 0.4 K_p²/K_d [N·m/(rad·s)]: the integral zero sits at 0.4·K_p/K_d. With the
default PD gains (ω = 10 rad/s, ζ = 1) a joint alone is s³ + 20 s² + 100 s + 200 (÷ D_ii):
poles −13.8 and −3.1 ± 2.2j rad/s.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np

from ..errors import ConfigError
from ..field_meta import about
from ..laws import LawProgram, ProgramBuilder
from ..laws import pid as law_pid
from ..laws.program import LAW_PID, LAW_PIDG
from ..model import ArmModel
from .base import Controller, gain_vector
from .pd import PDController, with_gravity
from .registry import BuildContext, ControllerSettings, ControllerType, Gains
from .regressor import reference_states

#: Default integral gain K_i = KI_FACTOR · K_p² / K_d.
KI_FACTOR = 0.4
#: Floor of the default integral limit, as a share of K_p [N·m per rad of K_p].
LIMIT_FLOOR = 0.1


class PIDController(PDController):
    """τ = K_p e + K_d ė + K_i ∫e with a clamped integrator (see the module docstring).

    Args:
        n: Number of joints.
        kp: [N·m/rad], kd: [N·m·s/rad], ki: [N·m/(rad·s)]: ``(n,)`` or one number.
        integral_limit: τ̄_I [N·m] ≥ 0 per joint, the bound of |K_i z|.

    The integrator steps by the control period the simulator gives (:meth:`Controller.start`).
    """

    kind = "pid"

    def __init__(self, n: int, kp: object, kd: object, ki: object, *, integral_limit: object):
        super().__init__(n, kp, kd)
        self.ki = gain_vector(ki, n, "ki")
        self.integral_limit = gain_vector(integral_limit, n, "integral_limit", positive=False)
        if np.any(self.integral_limit < 0):
            raise ConfigError(
                f"expected limits >= 0, got {self.integral_limit.tolist()}", field="integral_limit"
            )
        self._bound = self.integral_limit / self.ki  # z̄ [rad·s]

    def _builder(self, code: int, slots: int, neurons: int = 0) -> ProgramBuilder:
        builder = super()._builder(code, slots, neurons)
        builder.memory(law_pid.TAU_I, "tau_i", (self.n,), signal=True)  # K_i z [N·m]
        builder.memory(law_pid.INTEGRAL, "integral", (self.n,))  # z [rad·s]
        builder.real(law_pid.KI, self.ki)
        builder.real(law_pid.BOUND, self._bound)
        return builder

    def program(self) -> LawProgram:
        return self._builder(LAW_PID, law_pid.SLOTS).build(uses_period=True)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        super()._bind(views)
        self.tau_i = views["tau_i"]
        self.integral = self._part(law_pid.INTEGRAL, (self.n,))  # z [rad·s]

    def describe(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "kp": self.kp.tolist(),
            "kd": self.kd.tolist(),
            "ki": self.ki.tolist(),
            "integral_limit": self.integral_limit.tolist(),
            "anti_windup": "clamping",
        }


class PIDGravityController(PIDController):
    """PID plus the nominal gravity torque Ĝ(q) (PID+G); arguments as :class:`PIDController`
    with the nominal model first."""

    kind = "pidg"

    def __init__(
        self, nominal: ArmModel, kp: object, kd: object, ki: object, *, integral_limit: object
    ):
        super().__init__(nominal.n, kp, kd, ki, integral_limit=integral_limit)
        self.nominal = nominal

    def _builder(self, code: int, slots: int, neurons: int = 0) -> ProgramBuilder:
        return with_gravity(super()._builder(code, slots, neurons), self.n)

    def program(self) -> LawProgram:
        builder = self._builder(LAW_PIDG, law_pid.SLOTS)
        return builder.build(self.nominal, uses_period=True)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        super()._bind(views)
        self.tau_g = views["tau_g"]


def gravity_bound(nominal: ArmModel, context: BuildContext, samples: int = 64) -> np.ndarray:
    """max |Ĝ_i(q)| [N·m] per joint over q0, the reference and ``samples`` random
    configurations within the joint limits (seeded: the same every time)."""
    q_d, _, _ = reference_states(context.reference, context.times)
    rng = np.random.default_rng(0)
    random = [nominal.sample_configuration(rng) for _ in range(samples)]
    configurations = [context.q0, *q_d, *random]
    return np.max(np.abs([nominal.gravity(q) for q in configurations]), axis=0)


# ---------------------------------------------------------------------------- configuration
# The experiment-file tables of these controllers and their builders (see registry.py).


class PIDConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "pid"`` or ``"pidg"`` (PID, PID+G)."""

    type: Literal["pid", "pidg"]
    kp: Annotated[Gains, about("K_p; default ω²·D_ii(q0)", unit="N·m/rad")] = None
    kd: Annotated[Gains, about("K_d; default 2ζω·D_ii(q0)", unit="N·m·s/rad")] = None
    ki: Annotated[Gains, about("K_i; default 0.4·K_p²/K_d", unit="N·m/(rad·s)")] = None
    integral_limit: Annotated[
        Gains, about("τ̄_I, |K_i z| ≤ τ̄_I; default max |Ĝ_i| (≥ 0.1·K_p)", unit="N·m")
    ] = None


def build_pid(config: PIDConfig, nominal: ArmModel, context: BuildContext) -> Controller:
    """PID (``pid``) or PID+G (``pidg``) on ``nominal``; unset values from the nominal model."""
    n = nominal.n
    kp_value, kd_value = context.gains(nominal, config.kp, config.kd)
    kp, kd = gain_vector(kp_value, n, "kp"), gain_vector(kd_value, n, "kd")
    ki: object = KI_FACTOR * kp**2 / kd if config.ki is None else config.ki
    limit: object = config.integral_limit
    if limit is None:
        limit = np.maximum(gravity_bound(nominal, context), LIMIT_FLOOR * kp)
    if config.type == "pidg":
        return PIDGravityController(nominal, kp, kd, ki, integral_limit=limit)
    return PIDController(n, kp, kd, ki, integral_limit=limit)


def pid_tunable(config: PIDConfig, controller: Any) -> dict[str, object]:
    """``pdrbf tune --params`` of PID: ki and integral_limit (besides kp, kd)."""
    return {"ki": controller.ki, "integral_limit": controller.integral_limit}


#: Registered by :mod:`~pdrbf_pin.controllers.registry`, in this order.
CONTROLLER_TYPES = (
    ControllerType("pid", PIDConfig, build_pid, "PID, clamped integrator", pid_tunable),
    ControllerType(
        "pidg", PIDConfig, build_pid, "PID + nominal gravity, clamped integrator", pid_tunable
    ),
)
