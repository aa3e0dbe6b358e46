"""PD with adaptive gravity compensation: Slotine–Li's adaptation restricted to gravity.

Per control sample, with e = q_d − q, ė = q̇_d − q̇ and s = ė + Λe (Λ diagonal, default
K_d⁻¹K_p):

    τ = K_p e + K_d ė + Y_g(q) θ̂                                   (torque)
    θ̂ ← θ̂ + T_c Γ Y_g(q)ᵀ s                                          (after the torque)

Y_g(q) = Y(q, 0, 0) is Pinocchio's joint-torque regressor at zero velocity and acceleration,
so Y_g θ = G(q) for the 10 dynamic parameters per body θ (see :mod:`.regressor`); θ̂(0) is the
nominal model's θ, so the controller starts as PD+G. The update is the Slotine–Li gradient
law θ̂̇ = Γ Y_gᵀ s with the full regressor replaced by the gravity one (the form used for
set-point regulation with uncertain gravity), integrated once per sample by forward Euler —
*not* Tomei's (1991) law, whose update is driven by a normalised position error instead of s.
Only the masses and first moments enter Y_g: the inertias' θ̂ stay at their nominal values.

Sign convention: e = q_d − q (the toolkit's), so s > 0 when the joint lags and θ̂ moves to
push it forward (θ̂̇ = +Γ Yᵀ s; the textbook's −Γ Yᵀ s uses q̃ = q − q_d).

Default Γ = g·diag(σ²), σ the nominal parameter scales (:func:`~.regressor.parameter_scales`),
g set so that the adaptation's integral action Y_g Γ Y_gᵀ has, averaged over the reference's
configurations, the trace of κ·K_d with κ = ``rate`` [1/s] (default: the mean of Λ): the
adaptive term then acts like an integral gain of the PD loop's own time scale.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np

from ..errors import ConfigError
from ..field_meta import about
from ..laws import LawProgram, ProgramBuilder
from ..laws import adaptive as law_adaptive
from ..laws import pd as law_pd
from ..laws.program import LAW_ADAPTIVE_GRAVITY, SERVICE_REGRESSOR
from ..model import ArmModel
from .base import Controller, ProgrammedController, gain_vector
from .registry import BuildContext, ControllerSettings, ControllerType, Gains
from .regressor import (
    PARAMETERS_PER_BODY,
    Regressor,
    default_gamma,
    inertial_parameters,
    parameter_scales,
    project_physical,
    reference_states,
)

#: θ̂(0): the nominal model's parameters, zeros, or given values.
Initial = Literal["nominal", "zero"] | list[float]


def initial_theta(nominal: ArmModel, initial: object, width: int) -> np.ndarray:
    """θ̂(0) ``(width,)`` from ``"nominal"`` (with the nominal damping after the inertial
    parameters when ``width`` has them), ``"zero"`` or values."""
    nominal_theta = inertial_parameters(nominal.model)
    if width > nominal_theta.size:
        nominal_theta = np.concatenate([nominal_theta, nominal.damping])
    if isinstance(initial, str):
        if initial == "nominal":
            return nominal_theta
        if initial == "zero":
            return np.zeros(width)
        raise ConfigError(
            f"expected 'nominal', 'zero' or {width} numbers, got {initial!r}",
            field="initial_parameters",
        )
    values = np.asarray(initial, dtype=float)
    if values.shape != (width,) or not np.all(np.isfinite(values)):
        raise ConfigError(
            f"expected {width} finite numbers (10 per body), got shape {values.shape}",
            field="initial_parameters",
        )
    return values.copy()


def adaptation_gain(
    gamma: object, rate: float | None, lam: np.ndarray, feedback: np.ndarray, regressors: Any
) -> tuple[np.ndarray, float]:
    """diag Γ ``(p,)`` and κ [1/s]: ``gamma`` as given (a number or p numbers, > 0), else the
    default of the module docstring from ``rate`` κ (default mean Λ), the feedback gain
    ``feedback`` (K_d) and ``regressors`` (a function returning Y at representative states
    ``(S, n, p)`` and the parameter scales σ ``(p,)``)."""
    kappa = float(np.mean(lam)) if rate is None else float(rate)
    if not (np.isfinite(kappa) and kappa > 0):
        raise ConfigError(f"expected a rate > 0 [1/s], got {rate}", field="rate")
    if gamma is not None:
        ys, scales = regressors()
        values = np.asarray(gamma, dtype=float)
        if values.ndim == 0:
            values = np.full(scales.shape, float(values))
        if values.shape != scales.shape or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ConfigError(
                f"expected one number or {scales.size} numbers >= 0, got shape {values.shape}",
                field="gamma",
            )
        return values, kappa
    ys, scales = regressors()
    diagonal, _ = default_gamma(ys, scales**2, kappa * feedback)
    return diagonal, kappa


class GradientAdapter(ProgrammedController):
    """The adapter of a law adapting θ̂ by the gradient step (:mod:`pdrbf_pin.laws.adaptive`),
    with the optional projection of θ̂ onto physical bodies after each update (numpy's: a
    projecting law runs in the Python loop)."""

    physical: bool
    theta_hat: np.ndarray

    def _adapt_batch(self) -> None:
        super()._adapt_batch()
        if self.physical:
            keep_physical(self.theta_hat, self.n)

    def python_only(self) -> str | None:
        if self.physical:
            return "the projection of θ̂ onto physical bodies (physical = true) is numpy's"
        return None


class AdaptiveGravityController(GradientAdapter):
    """τ = K_p e + K_d ė + Y_g(q)θ̂, θ̂ ← θ̂ + T_c Γ Y_gᵀ s (see the module docstring).

    Args:
        nominal: The model whose kinematics make Y_g and whose θ is θ̂(0).
        kp: [N·m/rad], kd: [N·m·s/rad]: ``(n,)`` or one number.
        lam: Λ [1/s] of s = ė + Λe; default K_p/K_d per joint.
        rate: κ [1/s] of the default Γ (default mean Λ); ignored when ``gamma`` is given.
        gamma: diag Γ [θ_k²/J], one number or 10·n; default from ``rate``.
        initial_parameters: θ̂(0): ``"nominal"``, ``"zero"`` or 10·n numbers.
        configurations: Joint positions ``(S, n)`` [rad] the default Γ averages over
            (default: zeros).
        physical: After each update, project every body's θ̂ onto physical values (see
            :func:`keep_physical`).
    """

    kind = "adaptive_gravity"

    def __init__(
        self,
        nominal: ArmModel,
        kp: object,
        kd: object,
        *,
        lam: object = None,
        rate: float | None = None,
        gamma: object = None,
        initial_parameters: object = "nominal",
        configurations: object = None,
        physical: bool = False,
    ):
        super().__init__(nominal.n)
        self.physical = bool(physical)
        n = self.n
        self.nominal = nominal
        self.kp = gain_vector(kp, n, "kp")
        self.kd = gain_vector(kd, n, "kd")
        self.lam = gain_vector(self.kp / self.kd if lam is None else lam, n, "lam")
        self._regressor = Regressor(nominal.model)
        self.p = self._regressor.p
        self.initial_parameters = initial_theta(nominal, initial_parameters, self.p)
        points = np.zeros((1, n)) if configurations is None else np.asarray(configurations)

        def regressors() -> tuple[np.ndarray, np.ndarray]:
            ys = np.array([self._regressor.gravity(np.asarray(q, float)) for q in points])
            return ys, parameter_scales(nominal.model)

        self.gamma, self.rate = adaptation_gain(gamma, rate, self.lam, self.kd, regressors)

    def program(self) -> LawProgram:
        n, p = self.n, self.p
        builder = ProgramBuilder(LAW_ADAPTIVE_GRAVITY, law_adaptive.SLOTS, (n, 0))
        builder.memory(law_pd.TAU_PD, "tau_pd", (n,), signal=True)  # K_p e + K_d ė [N·m]
        builder.memory(law_pd.TAU_G, "tau_g", (n,), signal=True)  # Y_g θ̂ [N·m]
        builder.memory(law_adaptive.S, "s", (n,), signal=True)  # ė + Λe [rad/s]
        builder.memory(law_adaptive.THETA, "theta_hat", (p,), self.initial_parameters, signal=True)
        builder.memory(law_pd.ERROR, "error", (n,))
        builder.memory(law_pd.RATE, "error_rate", (n,))
        builder.memory(law_adaptive.Y, "y", (n, p))  # Y_g(q)
        builder.memory(law_adaptive.ZERO, "zero", (n,))
        builder.real(law_pd.KP, self.kp)
        builder.real(law_pd.KD, self.kd)
        builder.real(law_adaptive.LAM, self.lam)
        builder.real(law_adaptive.GAMMA, np.broadcast_to(self.gamma, (p,)))
        builder.integer(law_adaptive.PARAMETERS, p)
        zero = law_adaptive.ZERO
        builder.request(SERVICE_REGRESSOR, law_adaptive.Y, v=zero, a=zero)
        return builder.build(self.nominal, uses_period=True)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        self.tau_pd, self.tau_g, self.s = views["tau_pd"], views["tau_g"], views["s"]
        self.theta_hat = views["theta_hat"]  # θ̂, (B, p)

    def describe(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "kp": self.kp.tolist(),
            "kd": self.kd.tolist(),
            "lam": self.lam.tolist(),
            "rate": self.rate,
            "physical": self.physical,
            "law": "Slotine-Li gradient restricted to gravity: dθ̂/dt = Γ Y_g(q)ᵀ s",
        }


def keep_physical(theta_hat: np.ndarray, n: int) -> None:
    """Project θ̂ ``(B, p)`` in place: each body's 10 parameters onto a positive-definite
    pseudo-inertia (:func:`~.regressor.project_physical`), damping entries (after the 10·n
    inertial ones) onto ≥ 0. A heuristic, optional: off by default."""
    inertial = PARAMETERS_PER_BODY * n
    bodies = theta_hat[:, :inertial].reshape(len(theta_hat), n, PARAMETERS_PER_BODY)
    theta_hat[:, :inertial] = project_physical(bodies).reshape(len(theta_hat), inertial)
    np.maximum(theta_hat[:, inertial:], 0.0, out=theta_hat[:, inertial:])


# ---------------------------------------------------------------------------- configuration
# The experiment-file table of this controller and its builder (see registry.py).


class AdaptiveGravityConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "adaptive_gravity"``."""

    type: Literal["adaptive_gravity"]
    kp: Annotated[Gains, about("K_p; default ω²·D_ii(q0)", unit="N·m/rad")] = None
    kd: Annotated[Gains, about("K_d; default 2ζω·D_ii(q0)", unit="N·m·s/rad")] = None
    lam: Annotated[Gains, about("Λ of s = ė + Λe; default K_p/K_d", unit="1/s")] = None
    rate: Annotated[
        float | None, about("κ: Y_g Γ Y_gᵀ ≈ κ·K_d on average; default mean Λ", unit="1/s")
    ] = None
    gamma: Annotated[
        float | list[float] | None, about("diag Γ, 1 or 10·n; default from rate", unit="θ_k²/J")
    ] = None
    initial_parameters: Annotated[
        Initial, about("θ̂(0): nominal θ, zeros, or 10·n numbers", unit="θ's (kg, kg·m, kg·m²)")
    ] = "nominal"
    physical: Annotated[bool, about("project θ̂ onto physical bodies after each update")] = False


def build_adaptive_gravity(
    config: AdaptiveGravityConfig, nominal: ArmModel, context: BuildContext
) -> Controller:
    """Adaptive gravity compensation on ``nominal``; Γ averaged over the reference."""
    kp, kd = context.gains(nominal, config.kp, config.kd)
    q_d, _, _ = reference_states(context.reference, context.times)
    return AdaptiveGravityController(
        nominal,
        kp,
        kd,
        lam=config.lam,
        rate=config.rate,
        gamma=config.gamma,
        initial_parameters=config.initial_parameters,
        configurations=np.vstack([context.q0[None], q_d]),
        physical=config.physical,
    )


def adaptive_tunable(config: Any, controller: Any) -> dict[str, object]:
    """``pdrbf tune --params`` of the adaptive baselines: lam and rate (besides kp, kd)."""
    return {"lam": controller.lam, "rate": controller.rate}


#: Registered by :mod:`~pdrbf_pin.controllers.registry`.
CONTROLLER_TYPES = (
    ControllerType(
        "adaptive_gravity",
        AdaptiveGravityConfig,
        build_adaptive_gravity,
        "PD + adaptive gravity Y_g(q)θ̂ (Slotine-Li law restricted to gravity)",
        adaptive_tunable,
    ),
)
