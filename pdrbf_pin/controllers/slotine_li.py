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

from typing import Literal

import numpy as np

from ..errors import ConfigError
from ..model import ArmModel
from .adaptive_gravity import (
    Initial,
    adaptation_gain,
    adaptive_tunable,
    gradient_step,
    initial_theta,
)
from .base import Controller, filtered_error_gains, gain_vector
from .registry import BuildContext, ControllerSettings, ControllerType, Gains
from .regressor import Regressor, parameter_scales, reference_states

#: Floor of the damping parameters' scale σ_b, as a share of K_D.
DAMPING_SCALE = 0.05


class SlotineLiController(Controller):
    """The Slotine–Li adaptive law (see the module docstring).

    Args:
        nominal: The model whose kinematics make Y and whose θ is θ̂(0).
        kd: K_D [N·m·s/rad], ``(n,)`` or one number.
        lam: Λ [1/s], ``(n,)`` or one number.
        rate: κ [1/s] of the default Γ (default mean Λ); ignored when ``gamma`` is given.
        gamma: diag Γ [θ_k²/J], one number or one per parameter; default from ``rate``.
        period: T_c [s].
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
        period: float = 1e-3,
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
        if not (np.isfinite(period) and period > 0):
            raise ConfigError(f"expected a period > 0 s, got {period}", field="control_period")
        self.period = float(period)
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

    def _allocate(self, batch: int) -> None:
        shape = (batch, self.n)
        self.s = np.zeros(shape)  # ė + Λe [rad/s]
        self.v_r, self.a_r = np.zeros(shape), np.zeros(shape)
        self.tau_fb = np.zeros(shape)  # K_D s [N·m]
        self.tau_model = np.zeros(shape)  # Y θ̂ (+ B̂ q̇_r) [N·m]
        self.theta_hat = np.repeat(self.initial_parameters[None], batch, axis=0)  # (B, p)
        self._y = np.zeros((batch, self.n, self.p))
        self.batch_signals = {
            "tau_fb": self.tau_fb,
            "tau_model": self.tau_model,
            "s": self.s,
            "theta_hat": self.theta_hat,
        }

    def _torque_batch(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        error = q_d - q
        np.multiply(self.lam, error, out=self.v_r)
        self.v_r += v_d  # q̇_r = q̇_d + Λe
        np.multiply(self.lam, v_d - v, out=self.a_r)
        self.a_r += a_d  # q̈_r = q̈_d + Λė
        np.subtract(self.v_r, v, out=self.s)  # s = q̇_r − q̇
        for b in range(q.shape[0]):
            self._fill(self._y[b], q[b], v[b], self.v_r[b], self.a_r[b])
        np.einsum("bnp,bp->bn", self._y, self.theta_hat, out=self.tau_model)
        if not self.adapt_damping:
            self.tau_model += self.nominal.damping * self.v_r
        np.multiply(self.kd, self.s, out=self.tau_fb)
        return self.tau_model + self.tau_fb

    def _adapt_batch(self) -> None:
        gradient_step(self.theta_hat, self._y, self.s, self.period * self.gamma, self.physical)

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
    kd: Gains = None  # K_D [N·m·s/rad]; default 2ζω·D_ii(q0)
    lam: Gains = None  # Λ [1/s]; default ω/(2ζ) = K_p/K_d of the default gains
    rate: float | None = None  # κ [1/s]: Y Γ Yᵀ ≈ κ·K_D on average; default mean Λ
    gamma: float | list[float] | None = None  # diag Γ [θ_k²/J]; default from rate
    adapt_damping: bool = False  # adapt the joints' viscous damping too
    initial_parameters: Initial = "nominal"  # θ̂(0): nominal θ, zeros, or the numbers
    physical: bool = False  # project θ̂ onto physical bodies after each update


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
        period=context.control_period,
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
