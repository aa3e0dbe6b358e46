"""The controller the paper's stability proof analyses (eqs. 15, 24-33), in continuous time.

    s = ė + Λe                                   (eq. 15, filtered tracking error)
    τ = K_d s + Ĝ(q) + Wᵀφ(x),  x_j = [e_j, ė_j]   (the law substituted in eq. 24)
    Ẇ = Γ φ(x) sᵀ - σ Γ W                         (eq. 30; σ = 0 is the paper's law, σ > 0 the
                                                  σ-modification that keeps W bounded)

One network per joint (Table 3's centres), so W is block-diagonal: Ẇ_j = Γ(φ_j s_j - σW_j).
The weights are a continuous state, integrated with the plant (see ContinuousController).

Note that K_d s = K_d ė + K_d Λ e: with Λ = K_d⁻¹K_p the torque equals the paper's PD+G+NN
law (13); only the learning law differs (eq. 30 uses s, eq. 12 uses the PD torque, per sample).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from ..errors import ConfigError
from ..laws.rbf import per_joint_network
from ..model import ArmModel
from ..plant import ModelBatch
from .base import ContinuousController, Controller, filtered_error_gains, gain_vector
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


class FilteredRBFController(ContinuousController):
    """τ = K_d s + Ĝ + Wᵀφ with Ẇ = Γ(φsᵀ - σW) (see the module docstring).

    Args:
        nominal: Model for Ĝ.
        kd: K_d [N·m·s/rad], ``(n,)`` or a number.
        lam: Λ [1/s], ``(n,)`` or a number (diagonal).
        gamma: Γ [N·m/(rad/s)/s per unit φ], the learning rate (a number > 0).
        sigma: σ ≥ 0 [1/s·(1/Γ)], the σ-modification's leakage.
        centres, widths, error_scale: As :class:`~pdrbf_pin.controllers.rbf.RBFNNController`.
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

    def _allocate(self, batch: int) -> None:
        shape = (batch, self.n)
        self.batch_state = np.repeat(self.initial_state[None], batch, axis=0)  # (B, n·M)
        self.tau_pd = np.zeros(shape)  # K_d s [N·m]
        self.tau_g = np.zeros(shape)
        self.tau_nn = np.zeros(shape)
        self.s = np.zeros(shape)  # filtered error [rad/s]
        self.phi = np.zeros((batch, self.n, self.neurons))
        self._gravity = ModelBatch(self.nominal.model, batch, threads=self.threads)
        self.batch_signals = {
            "tau_pd": self.tau_pd,
            "tau_g": self.tau_g,
            "tau_nn": self.tau_nn,
            "s": self.s,
            "weights": self.batch_state.reshape(batch, self.n, self.neurons),  # a view
        }

    def basis(self, error: np.ndarray, error_rate: np.ndarray) -> np.ndarray:
        """φ(x) per joint, ``(n, M)``."""
        phi = np.zeros((1, self.n, self.neurons))
        per_joint_network(
            np.asarray(error, float)[None],
            np.asarray(error_rate, float)[None],
            self.error_scale,
            self.centres,
            self._neg_half_inv_sq,
            np.zeros((1, self.n, self.neurons)),
            phi,
            np.zeros((1, self.n)),
            np.zeros((1, self.n)),
        )
        return phi[0]

    def evaluate_batch(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        state: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        error, error_rate = q_d - q, v_d - v
        s = error_rate + self.lam * error
        weights = state.reshape(state.shape[0], self.n, self.neurons)
        self._gravity.gravity(q, self.tau_g)
        self.s[...] = s
        np.multiply(self.kd, s, out=self.tau_pd)
        tau = self.tau_pd + self.tau_g
        per_joint_network(  # τ_NN, and τ = K_d s + Ĝ + τ_NN
            error,
            error_rate,
            self.error_scale,
            self.centres,
            self._neg_half_inv_sq,
            weights,
            self.phi,
            self.tau_nn,
            tau,
        )
        weight_rate = self.gamma * (self.phi * s[:, :, None] - self.sigma * weights)
        return tau, weight_rate.reshape(state.shape[0], -1)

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
    kd: Gains = None  # K_d [N·m·s/rad]; default 2ζω·D_ii(q0)
    lam: list[float] | float | None = None  # Λ [1/s]; default K_p/K_d of the default gains
    gamma: float = 10.0  # Γ, learning rate [N·m/(rad/s)/s per unit φ]
    sigma: float = 0.0  # σ-modification leakage [1/s per unit Γ]; 0 = the paper's law
    centres: Centres = Field(default_factory=paper_centres)  # [-] (scaled e, ė)
    widths: list[float] | float | list[list[float]] = 1.0  # [-] (scaled units)
    error_scale: ErrorScale = "auto"  # [rad, rad/s] per joint; "auto": expected error range
    initial_weights: float | list[list[float]] = 0.0  # W(0) [N·m]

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
