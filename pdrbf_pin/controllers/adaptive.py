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

import numpy as np
import pinocchio as pin

from ..errors import ConfigError
from ..model import ArmModel
from .base import ContinuousController, gain_vector
from .rbf import PAPER_CENTRES, _widths, per_joint_centres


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
        self._data = nominal.new_data()
        initial = np.broadcast_to(np.asarray(initial_weights, dtype=float), (n, self.neurons))
        self.initial_state = initial.reshape(-1).copy()
        self.state = self.initial_state.copy()  # W, flattened (n·M,) [N·m]
        self.tau_pd = np.zeros(n)  # K_d s [N·m]
        self.tau_g = np.zeros(n)
        self.tau_nn = np.zeros(n)
        self.s = np.zeros(n)  # filtered error [rad/s]
        self.weights = self.state.reshape(n, self.neurons)  # a view, logged
        self.signals = {
            "tau_pd": self.tau_pd,
            "tau_g": self.tau_g,
            "tau_nn": self.tau_nn,
            "s": self.s,
            "weights": self.weights,
        }

    def basis(self, error: np.ndarray, error_rate: np.ndarray) -> np.ndarray:
        """φ(x) per joint, ``(n, M)``."""
        x = np.stack([error / self.error_scale[:, 0], error_rate / self.error_scale[:, 1]], 1)
        squared = np.sum((x[:, None, :] - self.centres) ** 2, axis=2)
        return np.exp(squared * self._neg_half_inv_sq)

    def evaluate(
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
        phi = self.basis(error, error_rate)
        weights = state.reshape(self.n, self.neurons)
        tau_nn = np.einsum("jm,jm->j", weights, phi)
        tau_g = pin.computeGeneralizedGravity(self.nominal.model, self._data, q)
        self.s[:], self.tau_pd[:], self.tau_g[:], self.tau_nn[:] = s, self.kd * s, tau_g, tau_nn
        weight_rate = self.gamma * (phi * s[:, None] - self.sigma * weights)
        return self.kd * s + tau_g + tau_nn, weight_rate.reshape(-1)

    def reset(self) -> None:
        super().reset()
        self.state[:] = self.initial_state

    def describe(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "kd": self.kd.tolist(),
            "lambda": self.lam.tolist(),
            "gamma": self.gamma,
            "sigma": self.sigma,
        }
