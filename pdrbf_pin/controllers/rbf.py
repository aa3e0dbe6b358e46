"""PD+G with an adaptive RBF-network compensator (eqs. 8-13, Table 3).

Per control sample:

1. e = q_d - q, ė = q̇_d - q̇ (exact reference derivative, no finite differences);
2. φ_i(x) = exp(-‖x - c_i‖² / (2σ_i²))                                           (eq. 8)
3. τ_NN = Wᵀ φ(x)                                                               (eq. 10)
4. τ = K_p e + K_d ė + Ĝ(q) + τ_NN                                              (eq. 13)
5. W ← W + α · PD · φ(x), with PD = K_p e + K_d ė (the PD torque)               (eq. 12)
   (optionally with the σ-modification: W ← W + α · (PD · φ(x) - σ W))

The update (5) runs after the torque (4) of the same sample, once per sample: α is a gain
per control sample, so its effect scales with the control rate.

Two network layouts:

``per_joint`` (default): one network per joint j with input x_j = [e_j, ė_j] ∈ R², M neurons,
    centres c_j ∈ R^{M×2}, widths σ_j ∈ R^M and weights W_j ∈ R^M. This is the natural reading
    of Table 3 (a 2×5 centre matrix: row 1 the e-coordinates, row 2 the ė-coordinates of five
    neurons; σ = [1; 1] one width per joint).
``stacked``: one network with input x = [e; ė] ∈ R^{2n}, M neurons, centres ∈ R^{M×2n},
    widths ∈ R^M and weights W ∈ R^{M×n}. A 2×M centre matrix given for this layout is
    expanded by using its first row for every e_j and its second row for every ė_j.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .._kernels import rbf_per_joint, rbf_stacked, rbf_update_per_joint, rbf_update_stacked
from ..errors import ConfigError
from ..model import ArmModel
from .pd import PDGravityController

#: Table 3: Gaussian centres, rows (e, ė), columns neurons.
PAPER_CENTRES = ((1.0, 0.0, 1.0, 0.0, -1.0), (0.0, 1.0, 0.0, -1.0, 1.0))
#: Table 3: Gaussian widths σ, one per joint.
PAPER_WIDTHS = (1.0, 1.0)
#: Table 3: adaptation gain α (per control sample).
PAPER_ALPHA = 0.01

LAYOUTS = ("per_joint", "stacked")


def _array(values: object, name: str) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"expected numbers, got {values!r}", field=name) from None
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"expected finite values, got {array.tolist()}", field=name)
    return array


def per_joint_centres(centres: object, n: int) -> np.ndarray:
    """Centres of the per-joint layout as ``(n, M, 2)`` from ``(2, M)`` or ``(n, 2, M)``."""
    array = _array(centres, "centres")
    if array.ndim == 2 and array.shape[0] == 2:
        return np.broadcast_to(array.T, (n, *array.T.shape)).copy()
    if array.ndim == 3 and array.shape[:2] == (n, 2):
        return np.transpose(array, (0, 2, 1)).copy()
    raise ConfigError(
        f"expected a 2×M matrix or {n}×2×M, got shape {array.shape}", field="centres"
    )


def stacked_centres(centres: object, n: int) -> np.ndarray:
    """Centres of the stacked layout as ``(M, 2n)`` from ``(2n, M)`` or ``(2, M)``."""
    array = _array(centres, "centres")
    if array.ndim == 2 and array.shape[0] == 2 * n:
        return array.T.copy()
    if array.ndim == 2 and array.shape[0] == 2:
        return np.concatenate([np.repeat(array[:1], n, 0), np.repeat(array[1:], n, 0)]).T.copy()
    raise ConfigError(
        f"expected a {2 * n}×M or 2×M matrix, got shape {array.shape}", field="centres"
    )


def _widths(widths: object, shape: tuple[int, ...], name: str = "widths") -> np.ndarray:
    """Widths broadcast to ``shape``: a number, one per joint/neuron, or the full shape."""
    array = _array(widths, name)
    if array.ndim == 1 and len(shape) == 2 and array.shape[0] == shape[0]:
        array = array[:, None]
    try:
        result = np.broadcast_to(array, shape).copy()
    except ValueError:
        raise ConfigError(f"cannot broadcast shape {array.shape} to {shape}", field=name) from None
    if np.any(result <= 0.0):
        raise ConfigError(f"expected positive widths, got {array.tolist()}", field=name)
    return result


class RBFNNController(PDGravityController):
    """PD+G plus the adaptive RBF compensator of the paper (see the module docstring).

    Args:
        nominal: Model used for Ĝ.
        kp, kd: PD gains [N·m/rad], [N·m·s/rad].
        alpha: Adaptation gain α per control sample (dimensionless: W is in N·m).
        centres: See :func:`per_joint_centres` / :func:`stacked_centres`; default Table 3.
        widths: σ > 0; default Table 3 (1 for every neuron).
        layout: ``"per_joint"`` or ``"stacked"``.
        initial_weights: W(0) [N·m], a number or an array of W's shape; default 0.
        leakage: σ ≥ 0 of the σ-modification W ← W + α(PD·φ - σW); 0 is the paper's law.
        error_scale: Per joint (s_e [rad], s_ė [rad/s]) dividing the network's inputs, so that
            Table 3's unit centres cover the expected error range; ``(n, 2)``, ``(2,)`` or a
            number (default 1: the paper's setting).
    """

    kind: ClassVar[str] = "pdg_rbfnn"

    def __init__(
        self,
        nominal: ArmModel,
        kp: object,
        kd: object,
        *,
        alpha: float = PAPER_ALPHA,
        centres: object = PAPER_CENTRES,
        widths: object = 1.0,
        layout: str = "per_joint",
        initial_weights: object = 0.0,
        leakage: float = 0.0,
        error_scale: object = 1.0,
    ):
        super().__init__(nominal, kp, kd)
        if not np.isfinite(leakage) or leakage < 0.0:
            raise ConfigError(f"expected a finite leakage >= 0, got {leakage}", field="leakage")
        self.leakage = float(leakage)  # σ of the σ-modification (0: the paper's law)
        self.error_scale = _widths(error_scale, (self.n, 2), "error_scale")  # [rad, rad/s]
        self._scaled = bool(np.any(self.error_scale != 1.0))
        self._scaled_error, self._scaled_rate = np.zeros(self.n), np.zeros(self.n)
        if layout not in LAYOUTS:
            raise ConfigError(
                f"unknown layout {layout!r}; expected one of {LAYOUTS}", field="layout"
            )
        if not np.isfinite(alpha) or alpha < 0.0:
            raise ConfigError(f"expected a finite alpha >= 0, got {alpha}", field="alpha")
        self.alpha = float(alpha)
        self.layout = layout
        n = self.n
        if layout == "per_joint":
            self.centres = per_joint_centres(centres, n)  # (n, M, 2)
            neurons = self.centres.shape[1]
            self.widths = _widths(widths, (n, neurons))  # (n, M)
            weight_shape: tuple[int, ...] = (n, neurons)
            self._input = np.zeros(0)  # unused: the kernel reads e, ė directly
        else:
            self.centres = stacked_centres(centres, n)  # (M, 2n)
            neurons = self.centres.shape[0]
            self.widths = _widths(widths, (neurons,))  # (M,)
            weight_shape = (neurons, n)
            self._input = np.zeros(2 * n)  # x = [e; ė]
        self.neurons = neurons
        self._gamma = -0.5 / self.widths**2
        initial = _array(initial_weights, "initial_weights")
        try:
            self.initial_weights = np.broadcast_to(initial, weight_shape).copy()
        except ValueError:
            raise ConfigError(
                f"expected a number or shape {weight_shape}, got {initial.shape}",
                field="initial_weights",
            ) from None
        self.weights = self.initial_weights.copy()  # W [N·m]
        self.phi = np.zeros(self.centres.shape[:-1])  # φ(x): (n, M) or (M,)
        self.tau_nn = np.zeros(n)  # [N·m]
        self.signals = {
            "tau_pd": self.tau_pd,
            "tau_g": self.tau_g,
            "tau_nn": self.tau_nn,
            "weights": self.weights,
        }

    def basis(self, error: np.ndarray, error_rate: np.ndarray) -> np.ndarray:
        """φ(x) for e, ė ``(n,)``: ``(n, M)`` (per_joint) or ``(M,)`` (stacked)."""
        phi = np.zeros_like(self.phi)
        self._network(
            np.asarray(error, float), np.asarray(error_rate, float), phi, np.zeros(self.n)
        )
        return phi

    def _network(
        self, error: np.ndarray, error_rate: np.ndarray, phi: np.ndarray, tau_nn: np.ndarray
    ) -> None:
        if self._scaled:  # the network sees [e_j / s_e,j, ė_j / s_ė,j]
            error = np.divide(error, self.error_scale[:, 0], out=self._scaled_error)
            error_rate = np.divide(error_rate, self.error_scale[:, 1], out=self._scaled_rate)
        if self.layout == "per_joint":
            rbf_per_joint(error, error_rate, self.centres, self._gamma, self.weights, phi, tau_nn)
        else:
            self._input[: self.n] = error
            self._input[self.n :] = error_rate
            rbf_stacked(self._input, self.centres, self._gamma, self.weights, phi, tau_nn)

    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        tau = self._pdg(q, v, q_d, v_d)
        self._network(self.error, self.error_rate, self.phi, self.tau_nn)
        tau += self.tau_nn
        return tau

    def _adapt(self) -> None:
        # α·PD(t)·φ(x), PD = K_p e + K_d ė of this sample (eq. 12).
        if self.layout == "per_joint":
            rbf_update_per_joint(self.weights, self.phi, self.tau_pd, self.alpha, self.leakage)
        else:
            rbf_update_stacked(self.weights, self.phi, self.tau_pd, self.alpha, self.leakage)

    def reset(self) -> None:
        super().reset()
        self.weights[...] = self.initial_weights

    def describe(self) -> dict[str, object]:
        return {
            **super().describe(),
            "alpha": self.alpha,
            "layout": self.layout,
            "neurons": self.neurons,
            "leakage": self.leakage,
        }
