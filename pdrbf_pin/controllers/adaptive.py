"""The controller the paper's stability proof analyses (eqs. 15, 24-33), in continuous time.

    s = ė + Λe                                   (eq. 15, filtered tracking error)
    τ = K_d s + Ĝ(q) + Wᵀφ(x),  x_j = [e_j, ė_j]   (the law substituted in eq. 24)
    Ẇ = Γ φ(x) sᵀ - σ Γ W                         (eq. 30; σ = 0 is the paper's law, σ > 0 the
                                                  σ-modification that keeps W bounded)

One network per joint (Table 3's centres), so W is block-diagonal: Ẇ_j = Γ(φ_j s_j - σW_j).
The weights are a continuous state, integrated with the plant (see ContinuousController); the
law's maths is :mod:`pdrbf_pin.laws.filtered`.

Note that K_d s = K_d ė + K_d Λ e: with Λ = K_d⁻¹K_p the torque equals the paper's PD+G+NN
law (13); only the learning law differs (eq. 30 uses s, eq. 12 uses the PD torque, per sample).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, field_validator

from ..errors import ConfigError
from ..field_meta import about
from ..laws import LawProgram, ProgramBuilder
from ..laws import filtered as law_filtered
from ..laws import pd as law_pd
from ..laws import rbf as law_rbf
from ..laws.program import LAW_FILTERED_RBF
from ..laws.rbf import per_joint_network_row
from ..model import ArmModel
from .base import Controller, ProgrammedContinuousController, filtered_error_gains, gain_vector
from .pd import with_gravity
from .rbf import (
    PAPER_CENTRES,
    Centres,
    ErrorScale,
    _widths,
    paper_centres,
    per_joint_centres,
    resolve_error_scale,
)
from .registry import BuildContext, ControllerSettings, ControllerType, Gains, rectangular


class FilteredRBFController(ProgrammedContinuousController):
    """τ = K_d s + Ĝ + Wᵀφ with Ẇ = Γ(φsᵀ - σW) (see the module docstring).

    Args:
        nominal: Model for Ĝ.
        kd: K_d [N·m·s/rad], ``(n,)`` or a number.
        lam: Λ [1/s], ``(n,)`` or a number (diagonal).
        gamma: Γ [N·m/(rad/s)/s per unit φ], the learning rate (a number > 0).
        sigma: σ ≥ 0 [1/s·(1/Γ)], the σ-modification's leakage.
        centres, widths, error_scale: As :class:`~pdrbf_pin.controllers.rbf.RBFNNController`.
        initial_weights: W(0) [N·m], a number or ``(n, M)``.
    """

    kind = "rbfnn_filtered"

    def __init__(
        self,
        nominal: ArmModel,
        kd: object,
        lam: object,
        *,
        gamma: float = 10.0,
        sigma: float = 0.0,
        centres: object = PAPER_CENTRES,
        widths: object = 1.0,
        error_scale: object = 1.0,
        initial_weights: object = 0.0,
    ):
        super().__init__(nominal.n)
        n = self.n
        self.kd = gain_vector(kd, n, "kd")
        self.lam = gain_vector(lam, n, "lambda")
        for name, value, lowest in (("gamma", gamma, 1e-300), ("sigma", sigma, 0.0)):
            if not np.isfinite(value) or value < lowest:
                raise ConfigError(
                    f"expected a finite {name} >= {lowest:g}, got {value}", field=name
                )
        self.gamma, self.sigma = float(gamma), float(sigma)
        self.centres = per_joint_centres(centres, n)  # (n, M, 2)
        self.neurons = self.centres.shape[1]
        self._neg_half_inv_sq = -0.5 / _widths(widths, (n, self.neurons)) ** 2
        self.error_scale = _widths(error_scale, (n, 2), "error_scale")
        self.nominal = nominal
        initial = np.broadcast_to(np.asarray(initial_weights, dtype=float), (n, self.neurons))
        self.initial_state = initial.reshape(-1).copy()  # W, flattened (n·M,) [N·m]

    def program(self) -> LawProgram:
        n, shape = self.n, (self.n, self.neurons)
        builder = ProgramBuilder(LAW_FILTERED_RBF, law_filtered.FILTERED_SLOTS, (n, self.neurons))
        builder.real(law_pd.KD, self.kd)
        builder.real(law_filtered.LAMBDA, self.lam)
        builder.memory(law_pd.TAU_PD, "tau_pd", (n,), signal=True)  # K_d s [N·m]
        with_gravity(builder, n)
        builder.memory(law_rbf.TAU_NN, "tau_nn", (n,), signal=True)  # [N·m]
        builder.memory(law_filtered.FILTERED, "s", (n,), signal=True)  # [rad/s]
        builder.memory(law_rbf.WEIGHTS, "weights", shape, self.initial_state, signal=True)
        builder.memory(law_pd.ERROR, "error", (n,))
        builder.memory(law_pd.RATE, "error_rate", (n,))
        builder.memory(law_rbf.PHI, "phi", shape)
        builder.memory(law_filtered.WEIGHT_RATE, "weight_rate", shape)
        builder.real(law_rbf.SCALE, self.error_scale)
        builder.real(law_rbf.CENTRES, self.centres)
        builder.real(law_rbf.GAMMA, self._neg_half_inv_sq)
        builder.real(law_filtered.LEARNING, self.gamma)
        builder.real(law_rbf.LEAKAGE, self.sigma)
        return builder.build(self.nominal, state=law_rbf.WEIGHTS)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        self.tau_pd, self.tau_g, self.tau_nn = views["tau_pd"], views["tau_g"], views["tau_nn"]
        self.s = views["s"]  # filtered error [rad/s]
        self.phi = self._part(law_rbf.PHI, (self.n, self.neurons))

    def basis(self, error: np.ndarray, error_rate: np.ndarray) -> np.ndarray:
        """φ(x) per joint, ``(n, M)``."""
        phi = np.zeros((self.n, self.neurons))
        per_joint_network_row(
            np.asarray(error, float),
            np.asarray(error_rate, float),
            self.error_scale.ravel(),
            self.centres.ravel(),
            self._neg_half_inv_sq.ravel(),
            np.zeros(phi.size),
            phi.reshape(-1),
            np.zeros(self.n),
            np.zeros(self.n),
        )
        return phi

    def describe(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "kd": self.kd.tolist(),
            "lambda": self.lam.tolist(),
            "gamma": self.gamma,
            "sigma": self.sigma,
        }


# ---------------------------------------------------------------------------- configuration
# The experiment-file table of this controller and its builder (see registry.py).


class FilteredRBFConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "rbfnn_filtered"`` (eqs. 15, 24-33)."""

    type: Literal["rbfnn_filtered"]
    kd: Annotated[Gains, about("K_d; default 2ζω·D_ii(q0)", unit="N·m·s/rad")] = None
    lam: Annotated[
        list[float] | float | None, about("Λ; default K_p/K_d of the default gains", unit="1/s")
    ] = None
    gamma: Annotated[float, about("Γ, learning rate", unit="N·m/(rad/s)/s per unit φ")] = 10.0
    sigma: Annotated[
        float, about("σ-modification leakage; 0 = the paper's law", unit="1/s per unit Γ")
    ] = 0.0
    centres: Annotated[Centres, about("(scaled e, ė)", unit="dimensionless")] = Field(
        default_factory=paper_centres
    )
    widths: Annotated[
        list[float] | float | list[list[float]], about("(scaled units)", unit="dimensionless")
    ] = 1.0
    error_scale: Annotated[
        ErrorScale, about('per joint; "auto": expected error range', unit="rad, rad/s")
    ] = "auto"
    initial_weights: Annotated[float | list[list[float]], about("W(0)", unit="N·m")] = 0.0

    @field_validator("centres", "widths", "initial_weights")
    @classmethod
    def _rectangular(cls, value: object) -> object:
        return rectangular(value)


def build_filtered_rbf(
    config: FilteredRBFConfig, nominal: ArmModel, context: BuildContext
) -> Controller:
    """The proof's controller on ``nominal``; unset K_d and Λ from the default gains."""
    kd, lam = filtered_error_gains(nominal, context.q0, config.kd, config.lam)
    return FilteredRBFController(
        nominal,
        kd,
        lam,
        gamma=config.gamma,
        sigma=config.sigma,
        centres=config.centres,
        widths=config.widths,
        error_scale=resolve_error_scale(config.error_scale, context),
        initial_weights=config.initial_weights,
    )


#: Registered by :mod:`~pdrbf_pin.controllers.registry`.
CONTROLLER_TYPES = (
    ControllerType(
        "rbfnn_filtered", FilteredRBFConfig, build_filtered_rbf, "K_d s + Ĝ + Wᵀφ, eq. (30)"
    ),
)
