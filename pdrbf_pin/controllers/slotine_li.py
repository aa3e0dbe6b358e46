"""The Slotine–Li adaptive controller on Pinocchio's regressor (Slotine & Li, 1987).

Per control sample, with e = q_d − q, ė = q̇_d − q̇ (the toolkit's sign) and Λ, K_D diagonal:

    q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,   s = q̇_r − q̇ = ė + Λe
    τ = Y(q, q̇, q̇_r, q̈_r) θ̂ + B̂ q̇_r + K_D s                         (torque)
    θ̂ ← θ̂ + T_c Γ Yᵀ s                                               (after the torque)

Y θ = M(q) q̈_r + C(q, q̇) q̇_r + G(q) is the Slotine–Li regressor over the 10 dynamic
parameters of every body (Pinocchio's order, see :mod:`.regressor`), built exactly from
``computeJointTorqueRegressor`` by polarisation of the Christoffel term. θ̂(0) is the nominal
model's θ: with θ̂ frozen the law is PD (K_D s = K_D Λ e + K_D ė) plus the nominal model's
feedforward. B̂ q̇_r is the nominal viscous damping (the URDF's); with ``adapt_damping`` the
damping coefficients join θ̂ instead (regressor columns diag(q̇_r)).

Sign convention: the textbook's q̃ = q − q_d gives s_tb = −s, τ = Yθ̂ − K_D s_tb and
θ̂̇ = −Γ Yᵀ s_tb; with e = q_d − q these read τ = Yθ̂ + K_D s, θ̂̇ = +Γ Yᵀ s. For the plant
M q̈ + C q̇ + G + B q̇ = τ the closed loop is M ṡ + (C + B + K_D) s = −Y θ̃ + (B − B̂) q̇_r
with θ̃ = θ − θ̂, and V = ½ sᵀMs + ½ θ̃ᵀΓ⁻¹θ̃ gives V̇ = −sᵀ(K_D + B)s (skew-symmetry of
Ṁ − 2C) when B̂ = B: s → 0, hence e → 0, for the continuous law. The law here is applied
once per sample (forward Euler on θ̂, zero-order hold on τ), as every law of the toolkit.

Default K_D and Λ come from the default PD gains (K_D = 2ζω·D_ii(q0), Λ = ω/(2ζ)); with
Table 2's gains give ``kd = K_d``, ``lam = K_p/K_d`` and K_D s is their PD torque. Default Γ
is g·diag(σ²) with g such that the adaptation's integral action Y Γ Yᵀ has, averaged over
the reference (q = q_d, q̇ = q̇_r = q̇_d, q̈_r = q̈_d) and q0 at rest, the trace of κ·K_D,
κ = ``rate`` [1/s] (default: mean Λ).

Kinematics are the nominal model's: a plant whose link lengths differ (as in the ±20 % Monte
Carlo) is outside the parametrisation, and no θ̂ makes the model exact.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np

from ..field_meta import about
from ..laws import LawProgram, ProgramBuilder
from ..laws import adaptive as law_adaptive
from ..laws import pd as law_pd
from ..laws.program import LAW_SLOTINE_LI, SERVICE_REGRESSOR
from ..model import ArmModel
from .adaptive_gravity import (
    GradientAdapter,
    Initial,
    adaptation_gain,
    adaptive_tunable,
    initial_theta,
)
from .base import Controller, filtered_error_gains, gain_vector
from .registry import BuildContext, ControllerSettings, ControllerType, Gains
from .regressor import Regressor, parameter_scales, reference_states

#: Floor of the damping parameters' scale σ_b, as a share of K_D.
DAMPING_SCALE = 0.05


class SlotineLiController(GradientAdapter):
    """The Slotine–Li adaptive law (see the module docstring).

    Args:
        nominal: The model whose kinematics make Y and whose θ is θ̂(0).
        kd: K_D [N·m·s/rad], ``(n,)`` or one number.
        lam: Λ [1/s], ``(n,)`` or one number.
        rate: κ [1/s] of the default Γ (default mean Λ); ignored when ``gamma`` is given.
        gamma: diag Γ [θ_k²/J], one number or one per parameter; default from ``rate``.
        adapt_damping: Adapt the joints' viscous damping too (θ̂ gets n more entries).
        initial_parameters: θ̂(0): ``"nominal"``, ``"zero"`` or the numbers.
        states: (q, q̇, q̈) ``(S, n)`` each, the reference states the default Γ averages
            over (default: at rest at q = 0).
        physical: After each update, project every body's θ̂ onto physical values (and the
            damping onto ≥ 0; see :func:`~.adaptive_gravity.keep_physical`).
    """

    kind = "slotine_li"

    def __init__(
        self,
        nominal: ArmModel,
        kd: object,
        lam: object,
        *,
        rate: float | None = None,
        gamma: object = None,
        adapt_damping: bool = False,
        initial_parameters: object = "nominal",
        states: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        physical: bool = False,
    ):
        super().__init__(nominal.n)
        self.physical = bool(physical)
        n = self.n
        self.nominal = nominal
        self.kd = gain_vector(kd, n, "kd")
        self.lam = gain_vector(lam, n, "lam")
        self.adapt_damping = bool(adapt_damping)
        self._regressor = Regressor(nominal.model)
        self.inertial = self._regressor.p  # 10·n
        self.p = self.inertial + (n if self.adapt_damping else 0)
        self.initial_parameters = initial_theta(nominal, initial_parameters, self.p)
        if states is None:
            zeros = np.zeros((1, n))
            states = (zeros, zeros, zeros)
        points = tuple(np.atleast_2d(np.asarray(part, dtype=float)) for part in states)

        def regressors() -> tuple[np.ndarray, np.ndarray]:
            ys = np.zeros((len(points[0]), n, self.p))
            for index, (q, v, a) in enumerate(zip(*points, strict=True)):
                self._fill(ys[index], q, v, v, a)
            scales = parameter_scales(nominal.model)
            if self.adapt_damping:
                floor = DAMPING_SCALE * self.kd
                scales = np.concatenate([scales, np.maximum(nominal.damping, floor)])
            return ys, scales

        self._diagonal = (np.arange(n), self.inertial + np.arange(n))  # damping columns
        self.gamma, self.rate = adaptation_gain(gamma, rate, self.lam, self.kd, regressors)

    def _fill(
        self, out: np.ndarray, q: np.ndarray, v: np.ndarray, v_r: np.ndarray, a_r: np.ndarray
    ) -> None:
        """The full regressor of one run into ``out`` ``(n, p)``."""
        self._regressor.slotine_li(q, v, v_r, a_r, out[:, : self.inertial])
        if self.adapt_damping:
            out[self._diagonal] = v_r

    def regressor(
        self, q: np.ndarray, v: np.ndarray, v_r: np.ndarray, a_r: np.ndarray
    ) -> np.ndarray:
        """Y(q, q̇, q̇_r, q̈_r) ``(n, p)`` of this law (with the damping columns if adapted)."""
        out = np.zeros((self.n, self.p))
        self._fill(out, *(np.asarray(x, dtype=float) for x in (q, v, v_r, a_r)))
        return out

    def program(self) -> LawProgram:
        n, p = self.n, self.p
        width = 10 * n
        builder = ProgramBuilder(LAW_SLOTINE_LI, law_adaptive.SLOTS, (n, 0))
        builder.memory(law_adaptive.TAU_FB, "tau_fb", (n,), signal=True)  # K_D s [N·m]
        # Y θ̂ (+ B̂ q̇_r) [N·m]
        builder.memory(law_adaptive.TAU_MODEL, "tau_model", (n,), signal=True)
        builder.memory(law_adaptive.S, "s", (n,), signal=True)  # ė + Λe [rad/s]
        builder.memory(law_adaptive.THETA, "theta_hat", (p,), self.initial_parameters, signal=True)
        for slot, name in (
            (law_adaptive.V_R, "v_r"),  # q̇_r [rad/s]
            (law_adaptive.A_R, "a_r"),  # q̈_r [rad/s²]
            (law_adaptive.V_PLUS, "v_plus"),  # q̇ + q̇_r
            (law_adaptive.V_MINUS, "v_minus"),  # q̇ − q̇_r
            (law_adaptive.ZERO, "zero"),
        ):
            builder.memory(slot, name, (n,))
        builder.memory(law_adaptive.Y, "y", (n, p))  # Y_SL, damping columns included
        for slot, name in (
            (law_adaptive.Y_ACCELERATION, "y_acceleration"),  # Y(q, 0, q̈_r)
            (law_adaptive.Y_PLUS, "y_plus"),  # Y(q, q̇ + q̇_r, 0)
            (law_adaptive.Y_MINUS, "y_minus"),  # Y(q, q̇ − q̇_r, 0)
        ):
            builder.memory(slot, name, (n, width))
        builder.real(law_pd.KD, self.kd)
        builder.real(law_adaptive.LAM, self.lam)
        builder.real(law_adaptive.GAMMA, np.broadcast_to(self.gamma, (p,)))
        builder.real(law_adaptive.DAMPING, self.nominal.damping)  # B̂ [N·m·s/rad]
        builder.integer(law_adaptive.PARAMETERS, p)
        builder.integer(law_adaptive.ADAPT_DAMPING, int(self.adapt_damping))
        zero = law_adaptive.ZERO
        builder.request(SERVICE_REGRESSOR, law_adaptive.Y_ACCELERATION, v=zero, a=law_adaptive.A_R)
        builder.request(SERVICE_REGRESSOR, law_adaptive.Y_PLUS, v=law_adaptive.V_PLUS, a=zero)
        builder.request(SERVICE_REGRESSOR, law_adaptive.Y_MINUS, v=law_adaptive.V_MINUS, a=zero)
        return builder.build(self.nominal, uses_period=True)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        self.tau_fb, self.tau_model, self.s = views["tau_fb"], views["tau_model"], views["s"]
        self.theta_hat = views["theta_hat"]  # θ̂, (B, p)

    def describe(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "kd": self.kd.tolist(),
            "lam": self.lam.tolist(),
            "rate": self.rate,
            "adapt_damping": self.adapt_damping,
            "physical": self.physical,
            "parameters": self.p,
        }


# ---------------------------------------------------------------------------- configuration
# The experiment-file table of this controller and its builder (see registry.py).


class SlotineLiConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "slotine_li"``."""

    type: Literal["slotine_li"]
    kd: Annotated[Gains, about("K_D; default 2ζω·D_ii(q0)", unit="N·m·s/rad")] = None
    lam: Annotated[
        Gains, about("Λ; default ω/(2ζ) = K_p/K_d of the default gains", unit="1/s")
    ] = None
    rate: Annotated[
        float | None, about("κ: Y Γ Yᵀ ≈ κ·K_D on average; default mean Λ", unit="1/s")
    ] = None
    gamma: Annotated[
        float | list[float] | None, about("diag Γ; default from rate", unit="θ_k²/J")
    ] = None
    adapt_damping: Annotated[bool, about("adapt the joints' viscous damping too")] = False
    initial_parameters: Annotated[
        Initial,
        about("θ̂(0): nominal θ, zeros, or the numbers", unit="θ's (kg, kg·m, kg·m², N·m·s/rad)"),
    ] = "nominal"
    physical: Annotated[bool, about("project θ̂ onto physical bodies after each update")] = False


def build_slotine_li(
    config: SlotineLiConfig, nominal: ArmModel, context: BuildContext
) -> Controller:
    """Slotine–Li on ``nominal``; unset K_D, Λ from the default gains, Γ over the reference."""
    kd, lam = filtered_error_gains(nominal, context.q0, config.kd, config.lam)
    q_d, v_d, a_d = reference_states(context.reference, context.times)
    q0 = context.q0[None]
    zero = np.zeros_like(q0)
    states = (np.vstack([q0, q_d]), np.vstack([zero, v_d]), np.vstack([zero, a_d]))
    return SlotineLiController(
        nominal,
        kd,
        lam,
        rate=config.rate,
        gamma=config.gamma,
        adapt_damping=config.adapt_damping,
        initial_parameters=config.initial_parameters,
        states=states,
        physical=config.physical,
    )


#: Registered by :mod:`~pdrbf_pin.controllers.registry`.
CONTROLLER_TYPES = (
    ControllerType(
        "slotine_li",
        SlotineLiConfig,
        build_slotine_li,
        "Slotine-Li adaptive control, Y(q, q̇, q̇_r, q̈_r)θ̂ + K_D s",
        adaptive_tunable,
    ),
)
