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

**Two-degree-of-freedom PID+G** (``pidg_2dof``): setpoint weights b (P) and c (D) in [0, 1]
per joint act on the reference only, so that the feedback (and the disturbance rejection) is
that of PID+G while the response to the reference is softened:

    τ = Ĝ(q) + K_p (b (q_d − q̄) − (q − q̄)) + K_d (c q̇_d − q̇) + K_i z

q̄ is the operating point (the initial configuration q0 of an experiment file): the weights act
on the reference's departure from it, as deviation variables do in a process loop; with
absolute angles an arm at rest at q0 ≠ 0 with b < 1 would be pushed away from q0 at t = 0.
b = c = 1 is PID+G, bit for bit. **Conditional integration**: z_i holds (no step) while the
unsaturated demand |τ_i| exceeds the effort limit τ̄_i and e_i has τ_i's sign, i.e. while
integrating would only push the demand further past what the actuator gives; otherwise z
steps and is clamped as above (the clamp stays: it also bounds a slow windup below the limit).
The rule is on saturation rather than on an error band because with b < 1 the integral is
what brings the arm to a new setpoint: an integrator stopped for large |e| would stall the
step it has to drive.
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
from .registry import BuildContext, ControllerSettings, ControllerType, Gains, Vector
from .regressor import reference_states

#: Default integral gain K_i = KI_FACTOR · K_p² / K_d.
KI_FACTOR = 0.4
#: Floor of the default integral limit, as a share of K_p [N·m per rad of K_p].
LIMIT_FLOOR = 0.1
#: Default setpoint weights of ``pidg_2dof``: b (P), c (D); see :class:`PID2DOFConfig`.
DEFAULT_WEIGHT_P = 0.5
DEFAULT_WEIGHT_D = 1.0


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


class PIDGravity2DOFController(PIDGravityController):
    """Two-degree-of-freedom PID+G with conditional integration (see the module docstring).

    Args:
        nominal, kp, kd, ki, integral_limit: As :class:`PIDGravityController`.
        setpoint_weight_p: b ∈ [0, 1] per joint, the share of the reference in the P term
            (dimensionless).
        setpoint_weight_d: c ∈ [0, 1] per joint, the share of q̇_d in the D term.
        effort_limit: τ̄ [N·m] > 0 per joint (``inf``: none) past which the integrator holds;
            default the nominal URDF's effort limits.
        operating_point: q̄ [rad] ``(n,)``, where the setpoint weights are anchored; default
            0.
    """

    kind = "pidg_2dof"

    def __init__(
        self,
        nominal: ArmModel,
        kp: object,
        kd: object,
        ki: object,
        *,
        integral_limit: object,
        setpoint_weight_p: object = DEFAULT_WEIGHT_P,
        setpoint_weight_d: object = DEFAULT_WEIGHT_D,
        effort_limit: object = None,
        operating_point: object = 0.0,
    ):
        super().__init__(nominal, kp, kd, ki, integral_limit=integral_limit)
        n = self.n
        self.setpoint_weight_p = _unit_interval(setpoint_weight_p, n, "setpoint_weight_p")
        self.setpoint_weight_d = _unit_interval(setpoint_weight_d, n, "setpoint_weight_d")
        limit = np.asarray(nominal.effort_limits if effort_limit is None else effort_limit, float)
        limit = np.full(n, float(limit)) if limit.ndim == 0 else limit
        if limit.shape != (n,) or not np.all(limit > 0.0):  # NaN fails too; inf: no limit
            raise ConfigError(
                f"expected {n} limits > 0 (one per joint, inf: none) or one number, "
                f"got {limit.tolist()}",
                field="effort_limit",
            )
        self.effort_limit = limit  # τ̄ [N·m]
        self.operating_point = gain_vector(operating_point, n, "operating_point", positive=False)

    def _builder(self, code: int, slots: int, neurons: int = 0) -> ProgramBuilder:
        builder = super()._builder(code, slots, neurons)
        builder.real(law_pid.P_REST, self.kp * (1.0 - self.setpoint_weight_p))  # [N·m/rad]
        builder.real(law_pid.D_REST, self.kd * (1.0 - self.setpoint_weight_d))  # [N·m·s/rad]
        builder.real(law_pid.ANCHOR, self.operating_point)
        builder.real(law_pid.EFFORT, self.effort_limit)
        builder.memory(law_pid.DEMAND, "demand", (self.n,))  # unsaturated τ [N·m]
        return builder

    def describe(self) -> dict[str, object]:
        return {
            **super().describe(),
            "setpoint_weight_p": self.setpoint_weight_p.tolist(),
            "setpoint_weight_d": self.setpoint_weight_d.tolist(),
            "effort_limit": self.effort_limit.tolist(),
            "operating_point": self.operating_point.tolist(),
            "anti_windup": "conditional integration at the effort limit, and clamping",
        }


def _unit_interval(values: object, n: int, name: str) -> np.ndarray:
    """A setpoint weight per joint, ``(n,)``, each in [0, 1]."""
    array = gain_vector(values, n, name, positive=False)
    if np.any((array < 0.0) | (array > 1.0)):
        raise ConfigError(f"expected weights in [0, 1], got {array.tolist()}", field=name)
    return array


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


def _pid_gains(
    config: PIDConfig | PID2DOFConfig, nominal: ArmModel, context: BuildContext
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K_p, K_d, K_i) of a PID table, each ``(n,)``: unset ones from the nominal inertia."""
    n = nominal.n
    kp_value, kd_value = context.gains(nominal, config.kp, config.kd)
    kp, kd = gain_vector(kp_value, n, "kp"), gain_vector(kd_value, n, "kd")
    ki = gain_vector(KI_FACTOR * kp**2 / kd if config.ki is None else config.ki, n, "ki")
    return kp, kd, ki


def build_pid(config: PIDConfig, nominal: ArmModel, context: BuildContext) -> Controller:
    """PID (``pid``) or PID+G (``pidg``) on ``nominal``; unset values from the nominal model."""
    kp, kd, ki = _pid_gains(config, nominal, context)
    limit: object = config.integral_limit
    if limit is None:
        limit = np.maximum(gravity_bound(nominal, context), LIMIT_FLOOR * kp)
    if config.type == "pidg":
        return PIDGravityController(nominal, kp, kd, ki, integral_limit=limit)
    return PIDController(nominal.n, kp, kd, ki, integral_limit=limit)


class PID2DOFConfig(PIDConfig):
    """``[controllers.NAME]`` of ``type = "pidg_2dof"``: two-degree-of-freedom PID+G,
    τ = Ĝ(q) + K_p(b(q_d − q0) − (q − q0)) + K_d(c q̇_d − q̇) + K_i z, with conditional
    integration: z holds while the unsaturated |τ| exceeds τ̄ and e has τ's sign, and is
    clamped as ``pidg``'s otherwise (the gains' defaults as ``pidg``'s).

    Default weights b = 0.5, c = 1. On a step (q̇_d = 0 on its plateaus) a joint's response to
    the reference has the zero s = −K_i/(b K_p); with the default gains (K_i = 0.4 K_p²/K_d,
    ω = 10 rad/s, ζ = 1: dominant poles −3.1 ± 2.2j, |s| = 3.8 rad/s) b = 1 (PID+G) puts it at
    −2 rad/s, slower than the poles (overshoot), b = 0 (I-PD) removes it and leaves the slow
    poles alone; b = 0.5 puts it at −4 rad/s, just beyond them. c = 1 keeps K_d q̇_d, the
    velocity feed-forward of a moving reference (no effect on a step's plateaus).
    """

    type: Literal["pidg_2dof"]  # type: ignore[assignment]
    integral_limit: Annotated[
        Gains,
        about(
            "τ̄_I, |K_i z| ≤ τ̄_I; default max |Ĝ_i| + K_p(1 − b)·max |q_d − q0| (≥ 0.1·K_p)",
            unit="N·m",
        ),
    ] = None
    setpoint_weight_p: Annotated[
        Vector | float,
        about("b ∈ [0, 1], the reference's share in the P term", unit="dimensionless"),
    ] = DEFAULT_WEIGHT_P
    setpoint_weight_d: Annotated[
        Vector | float, about("c ∈ [0, 1], the share of q̇_d in the D term", unit="dimensionless")
    ] = DEFAULT_WEIGHT_D
    effort_limit: Annotated[
        Gains,
        about(
            "τ̄: the integrator holds while |τ| > τ̄ and e has τ's sign; default the nominal "
            "URDF's effort limits",
            unit="N·m",
        ),
    ] = None


def build_pid_2dof(config: PID2DOFConfig, nominal: ArmModel, context: BuildContext) -> Controller:
    """``pidg_2dof`` on ``nominal``, anchored at the experiment's q0; unset values from the
    nominal model (the integral limit also covers the share of the reference the P term
    leaves to the integrator)."""
    kp, kd, ki = _pid_gains(config, nominal, context)
    weight_p = _unit_interval(config.setpoint_weight_p, nominal.n, "setpoint_weight_p")
    limit: object = config.integral_limit
    if limit is None:
        q_d, _, _ = context.reference.evaluate(context.times)
        departure = np.max(np.abs(np.asarray(q_d) - context.q0), axis=0)
        needed = gravity_bound(nominal, context) + kp * (1.0 - weight_p) * departure
        limit = np.maximum(needed, LIMIT_FLOOR * kp)
    return PIDGravity2DOFController(
        nominal,
        kp,
        kd,
        ki,
        integral_limit=limit,
        setpoint_weight_p=weight_p,
        setpoint_weight_d=config.setpoint_weight_d,
        effort_limit=config.effort_limit,
        operating_point=context.q0,
    )


def pid_tunable(config: PIDConfig, controller: Any) -> dict[str, object]:
    """``pdrbf tune --params`` of PID: ki and integral_limit (besides kp, kd)."""
    return {"ki": controller.ki, "integral_limit": controller.integral_limit}


#: Registered by :mod:`~pdrbf_pin.controllers.registry`, in this order.
CONTROLLER_TYPES = (
    ControllerType("pid", PIDConfig, build_pid, "PID, clamped integrator", pid_tunable),
    ControllerType(
        "pidg", PIDConfig, build_pid, "PID + nominal gravity, clamped integrator", pid_tunable
    ),
    ControllerType(
        "pidg_2dof",
        PID2DOFConfig,
        build_pid_2dof,
        "two-degree-of-freedom PID + nominal gravity, conditional integration",
        pid_tunable,
    ),
)
