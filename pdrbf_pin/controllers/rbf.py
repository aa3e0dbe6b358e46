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

The linear ablation (``basis = "constant"``): one neuron with φ ≡ 1 (γ = 0: the same kernels,
exp(0) = 1 exactly), so W_j is a per-joint adaptive bias, W ← W + α·PD, the integral of α·PD
per sample. Near e = 0 the Gaussian network is this plus the variation of φ with x: the
ablation shows what the Gaussian basis adds beyond an integral action.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator

from ..errors import ConfigError
from ..field_meta import about
from ..laws import LawProgram
from ..laws import rbf as law_rbf
from ..laws.program import LAW_RBF_PER_JOINT, LAW_RBF_STACKED
from ..laws.rbf import per_joint_network_row, stacked_network_row
from ..model import ArmModel
from ..references import Reference
from .base import Controller
from .pd import PDGravityController
from .registry import BuildContext, ControllerSettings, ControllerType, Gains, rectangular

#: Table 3: Gaussian centres, rows (e, ė), columns neurons.
PAPER_CENTRES = ((1.0, 0.0, 1.0, 0.0, -1.0), (0.0, 1.0, 0.0, -1.0, 1.0))
#: Table 3: Gaussian widths σ, one per joint.
PAPER_WIDTHS = (1.0, 1.0)
#: Table 3: adaptation gain α (per control sample).
PAPER_ALPHA = 0.01

LAYOUTS = ("per_joint", "stacked")
#: The network's basis: Gaussians (eq. 8), or one constant neuron φ ≡ 1 (the linear ablation).
BASES = ("gaussian", "constant")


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
        basis: ``"gaussian"`` (eq. 8) or ``"constant"``: one neuron φ ≡ 1 per joint
            (per_joint) or one shared (stacked), without centres or widths (the linear
            ablation; see the module docstring).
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
        centres: object = None,
        widths: object = None,
        layout: str = "per_joint",
        basis: str = "gaussian",
        initial_weights: object = 0.0,
        leakage: float = 0.0,
        error_scale: object = 1.0,
    ):
        super().__init__(nominal, kp, kd)
        if not np.isfinite(leakage) or leakage < 0.0:
            raise ConfigError(f"expected a finite leakage >= 0, got {leakage}", field="leakage")
        self.leakage = float(leakage)  # σ of the σ-modification (0: the paper's law)
        self.error_scale = _widths(error_scale, (self.n, 2), "error_scale")  # [rad, rad/s]
        if layout not in LAYOUTS:
            raise ConfigError(
                f"unknown layout {layout!r}; expected one of {LAYOUTS}", field="layout"
            )
        if not np.isfinite(alpha) or alpha < 0.0:
            raise ConfigError(f"expected a finite alpha >= 0, got {alpha}", field="alpha")
        self.alpha = float(alpha)
        self.layout = layout
        if basis not in BASES:
            raise ConfigError(f"unknown basis {basis!r}; expected one of {BASES}", field="basis")
        self.basis_kind = basis
        n = self.n
        if basis == "constant":
            for name, value in (("centres", centres), ("widths", widths)):
                if value is not None:
                    raise ConfigError(
                        "a constant basis has no centres or widths: leave them out", field=name
                    )
            # One neuron at the origin of infinite width (γ = 0 below): φ = exp(0) = 1.
            centres = np.zeros((n, 2, 1)) if layout == "per_joint" else np.zeros((2 * n, 1))
            widths = 1.0
        centres = PAPER_CENTRES if centres is None else centres
        widths = 1.0 if widths is None else widths
        if layout == "per_joint":
            self.centres = per_joint_centres(centres, n)  # (n, M, 2)
            neurons = self.centres.shape[1]
            self.widths = _widths(widths, (n, neurons))  # (n, M)
            weight_shape: tuple[int, ...] = (n, neurons)
        else:
            self.centres = stacked_centres(centres, n)  # (M, 2n)
            neurons = self.centres.shape[0]
            self.widths = _widths(widths, (neurons,))  # (M,)
            weight_shape = (neurons, n)
        self.neurons = neurons
        if basis == "constant":
            self.widths = np.full_like(self.widths, np.inf)
        self._gamma = -0.5 / self.widths**2 if basis == "gaussian" else np.zeros_like(self.widths)
        initial = _array(initial_weights, "initial_weights")
        try:
            self.initial_weights = np.broadcast_to(initial, weight_shape).copy()
        except ValueError:
            raise ConfigError(
                f"expected a number or shape {weight_shape}, got {initial.shape}",
                field="initial_weights",
            ) from None

    def program(self) -> LawProgram:
        stacked = self.layout == "stacked"
        builder = self._builder(
            LAW_RBF_STACKED if stacked else LAW_RBF_PER_JOINT, law_rbf.SLOTS, self.neurons
        )
        builder.memory(law_rbf.TAU_NN, "tau_nn", (self.n,), signal=True)  # [N·m]
        shape = self.initial_weights.shape
        builder.memory(law_rbf.WEIGHTS, "weights", shape, self.initial_weights, signal=True)
        builder.memory(law_rbf.PHI, "phi", self.centres.shape[:-1])  # φ(x)
        builder.real(law_rbf.SCALE, self.error_scale)
        builder.real(law_rbf.CENTRES, self.centres)
        builder.real(law_rbf.GAMMA, self._gamma)
        builder.real(law_rbf.ALPHA, self.alpha)
        builder.real(law_rbf.LEAKAGE, self.leakage)
        return builder.build(self.nominal)

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        super()._bind(views)
        self.tau_nn = views["tau_nn"]
        self.batch_weights = views["weights"]  # W [N·m], (B, n, M) or (B, M, n)
        self.phi = self._part(law_rbf.PHI, self.centres.shape[:-1])  # φ(x)

    @property
    def weights(self) -> np.ndarray:
        """W [N·m] of the (first) run: ``(n, M)`` per joint or ``(M, n)`` stacked."""
        self._ready()
        return self.batch_weights[0]

    def basis(self, error: np.ndarray, error_rate: np.ndarray) -> np.ndarray:
        """φ(x) for e, ė ``(n,)``: ``(n, M)`` (per_joint) or ``(M,)`` (stacked)."""
        phi = np.zeros(self.centres.shape[:-1])
        network = stacked_network_row if self.layout == "stacked" else per_joint_network_row
        network(
            np.asarray(error, float),
            np.asarray(error_rate, float),
            self.error_scale.ravel(),
            self.centres.ravel(),
            self._gamma.ravel(),
            np.zeros(self.initial_weights.size),
            phi.reshape(-1),
            np.zeros(self.n),
            np.zeros(self.n),
        )
        return phi

    def integral_rate_per_alpha(self, control_period: float) -> float:
        """K_I / α [1/s]: near e = 0 the update W ← W + α·PD·φ(0) integrates the PD torque at
        the rate K_I = α‖φ(0)‖² / T_c (``control_period`` T_c [s]), so that the network acts
        as a PID with K_p' = K_p + K_I·K_d, K_i' = K_I·K_p. ‖φ(0)‖² is the mean over the
        joints' networks (per_joint) or the one network's (stacked)."""
        zero = np.zeros(self.n)
        phi = self.basis(zero, zero)
        squared = np.sum(phi * phi, axis=-1)  # (n,) per joint, () stacked
        return float(np.mean(squared)) / control_period

    def describe(self) -> dict[str, object]:
        return {
            **super().describe(),
            "alpha": self.alpha,
            "layout": self.layout,
            "basis": self.basis_kind,
            "neurons": self.neurons,
            "leakage": self.leakage,
        }


# ---------------------------------------------------------------------------- configuration
# The experiment-file table of this controller and its builder (see registry.py).


#: Centres as in Table 3: ``(2, M)`` rows (e, ė) or per joint ``(n, 2, M)`` (``(2n, M)``
#: for the stacked layout); entries in units of the error scale ([rad], [rad/s] unscaled).
Centres = list[list[float]] | list[list[list[float]]]
#: Per joint (s_e [rad], s_ė [rad/s]): a number, ``[s_e, s_ė]``, ``(n, 2)``, or ``"auto"``.
ErrorScale = float | list[float] | list[list[float]] | Literal["auto"]


def expected_error_scale(reference: Reference, q0: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``error_scale = "auto"``: per joint (s_e [rad], s_ė [rad/s]), ``(n, 2)``.

    s_e = max(max_t |q_d(t) - q0|, 0.05 rad): the largest error the joint can see (its
    distance to the reference); s_ė = max(max_t |q̇_d(t)|, 2 s⁻¹ · s_e). Table 3's unit
    centres then span the expected error range of each joint.
    """
    q_d, v_d, _ = reference.evaluate(times)
    error = np.maximum(np.abs(q_d - q0).max(axis=0), 0.05)
    rate = np.maximum(np.abs(v_d).max(axis=0), 2.0 * error)
    return np.column_stack([error, rate])


def resolve_error_scale(value: Any, context: BuildContext) -> Any:
    """``value``, or :func:`expected_error_scale` over the context's reference for "auto"."""
    if isinstance(value, str) and value == "auto":
        return expected_error_scale(context.reference, context.q0, context.times)
    return value


def paper_centres() -> Centres:
    """Table 3's centres as nested lists (the tables' default)."""
    return [list(row) for row in PAPER_CENTRES]


class RBFNNConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "pdg_rbfnn"`` (eqs. 8-13)."""

    type: Literal["pdg_rbfnn"]
    kp: Annotated[Gains, about("K_p; default ω²·D_ii(q0)", unit="N·m/rad")] = None
    kd: Annotated[Gains, about("K_d; default 2ζω·D_ii(q0)", unit="N·m·s/rad")] = None
    alpha: Annotated[
        float, about("α, adaptation gain per control sample", unit="dimensionless")
    ] = PAPER_ALPHA
    centres: Annotated[Centres, about("(scaled e, ė)", unit="dimensionless")] = Field(
        default_factory=paper_centres
    )
    widths: Annotated[
        list[float] | float | list[list[float]], about("σ (scaled units)", unit="dimensionless")
    ] = 1.0
    layout: Annotated[
        Literal["per_joint", "stacked"],
        about(
            "`per_joint`: one network per joint on x_j = [e_j, ė_j]; `stacked`: one network on x "
            "= [e; ė]"
        ),
    ] = "per_joint"
    basis: Annotated[
        Literal["gaussian", "constant"],
        about(
            "`gaussian`: eq. 8; `constant`: one neuron φ ≡ 1 (an adaptive bias W, the linear "
            "ablation; no centres or widths)"
        ),
    ] = "gaussian"
    initial_weights: Annotated[float | list[list[float]], about("W(0)", unit="N·m")] = 0.0
    leakage: Annotated[
        float, about("σ-modification; 0 = the paper's law", unit="dimensionless")
    ] = 0.0
    error_scale: Annotated[
        ErrorScale, about('per joint; "auto": expected error range', unit="rad, rad/s")
    ] = "auto"

    @field_validator("centres", "widths", "initial_weights")
    @classmethod
    def _rectangular(cls, value: object) -> object:
        return rectangular(value)


def build_rbfnn(config: RBFNNConfig, nominal: ArmModel, context: BuildContext) -> Controller:
    """PD+G+RBFNN on ``nominal``; unset gains from the nominal inertia at q0."""
    kp, kd = context.gains(nominal, config.kp, config.kd)
    # A constant basis refuses centres and widths other than the defaults (a table may come
    # back with every field set: a resolved experiment's, say).
    defaults = RBFNNConfig.model_fields
    given = {
        name
        for name in ("centres", "widths")
        if config.basis == "gaussian"
        or getattr(config, name) != defaults[name].get_default(call_default_factory=True)
    }
    return RBFNNController(
        nominal,
        kp,
        kd,
        alpha=config.alpha,
        centres=config.centres if "centres" in given else None,
        widths=config.widths if "widths" in given else None,
        layout=config.layout,
        basis=config.basis,
        initial_weights=config.initial_weights,
        leakage=config.leakage,
        error_scale=resolve_error_scale(config.error_scale, context),
    )


#: Registered by :mod:`~pdrbf_pin.controllers.registry`.
CONTROLLER_TYPES = (
    ControllerType("pdg_rbfnn", RBFNNConfig, build_rbfnn, "PD+G + adaptive RBF network"),
)
