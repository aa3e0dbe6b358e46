"""Numerical checks of the properties the paper's stability argument rests on.

Skew-symmetry (eq. 28): N = Ḋ - 2C must satisfy xᵀNx = 0 for every x, i.e. N + Nᵀ = 0, which
for a Christoffel-consistent C is the identity Ḋ = C + Cᵀ. Ḋ is computed independently of C:
by central finite differences of D(q) along q̇, and (for any arm) from Pinocchio's analytical
RNEA derivatives.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .errors import VerificationError
from .model import ArmModel

CoriolisFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]

#: Step along the unit direction of q̇ [rad] of the fourth-order central difference:
#: eps^(1/5) balances its O(h⁴) truncation error against the O(eps/h) rounding error of D(q),
#: leaving an absolute error near 1e-13·‖D‖ (a second-order stencil leaves about 1e-10·‖D‖,
#: too coarse where ‖Ḋ‖ is small).
FD_STEP = float(np.finfo(float).eps ** 0.2)
#: Default pass threshold of every relative residual.
DEFAULT_TOLERANCE = 1e-6
#: Default bound of sampled joint speeds [rad/s] ("realistic size" for these arms).
DEFAULT_SPEED = 2.0
#: Random test vectors x per state for the quadratic form.
PROBES_PER_STATE = 4


def mass_matrix_derivative_fd(
    arm: ArmModel, q: np.ndarray, v: np.ndarray, step: float = FD_STEP
) -> np.ndarray:
    """Ḋ(q, q̇) [kg·m²/s] by a fourth-order central difference of D along q̇, ``(n, n)``.

    Ḋ = dD(q + s·u)/ds · ‖q̇‖ with u = q̇/‖q̇‖, the derivative taken with the 5-point stencil
    (-D(2h) + 8D(h) - 8D(-h) + D(-2h)) / 12h.
    """
    speed = float(np.linalg.norm(v))
    if speed == 0.0:
        return np.zeros((arm.n, arm.n))
    direction = v / speed

    def at(offset: float) -> np.ndarray:
        return arm.mass_matrix(q + offset * step * direction)

    derivative = (-at(2.0) + 8.0 * at(1.0) - 8.0 * at(-1.0) + at(-2.0)) / (12.0 * step)
    return derivative * speed


@dataclass(frozen=True)
class SkewReport:
    """Worst relative residuals over the sampled states.

    Attributes:
        robot: Arm checked.
        samples: States sampled; ``skipped`` of them had ‖Ḋ‖ too small to normalise by.
        quadratic: max |xᵀ(Ḋ - 2C)x| / (‖x‖²·‖Ḋ‖).
        antisymmetry: max ‖N + Nᵀ‖ / ‖Ḋ‖ with N = Ḋ - 2C.
        identity: max ‖Ḋ - (C + Cᵀ)‖ / ‖Ḋ‖.
        analytic_vs_fd: max ‖Ḋ_analytic - Ḋ_fd‖ / ‖Ḋ‖ (agreement of the two Ḋ).
        tolerance: Pass threshold of the first three.
        coriolis: Which C was checked (``"pinocchio"`` or ``"counterexample"``).
        speed: Bound of the sampled joint speeds [rad/s].
    """

    robot: str
    samples: int
    skipped: int
    seed: int
    fd_step: float
    quadratic: float
    antisymmetry: float
    identity: float
    analytic_vs_fd: float
    tolerance: float
    coriolis: str
    speed: float = DEFAULT_SPEED

    @property
    def passed(self) -> bool:
        return max(self.quadratic, self.antisymmetry, self.identity) <= self.tolerance

    @property
    def symbol(self) -> str:
        """The name of the C checked in :func:`skew_lines`: ``C`` (Pinocchio's), ``C′``
        (any other, e.g. the counterexample)."""
        return "C" if self.coriolis == "pinocchio" else "C′"

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "passed": self.passed}


def counterexample_coriolis(arm: ArmModel) -> CoriolisFunction:
    """A valid factorisation C′ with C′(q, q̇) q̇ = C(q, q̇) q̇ that is *not* skew-compatible.

    C′ = C + e₁ wᵀ with w ⊥ q̇, scaled to ‖C‖. For the 2-DOF arm, w ∝ (-q̇₂, q̇₁): the
    family of the textbook counterexample C′ = [[-2h q̇₂, -h q̇₂], [h q̇₁, 0]].
    """

    def coriolis(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        c = arm.coriolis_matrix(q, v)
        speed_squared = float(v @ v)
        if speed_squared == 0.0:
            return c
        w = np.ones(arm.n) - v * (float(np.sum(v)) / speed_squared)
        if arm.n == 2:
            w = np.array([-v[1], v[0]])
        scale = np.linalg.norm(c) / max(float(np.linalg.norm(w)), 1e-300)
        extra = np.zeros((arm.n, arm.n))
        extra[0, :] = scale * w
        return c + extra

    return coriolis


def check_skew_symmetry(
    arm: ArmModel,
    *,
    samples: int = 100,
    seed: int = 0,
    speed: float = DEFAULT_SPEED,
    tolerance: float = DEFAULT_TOLERANCE,
    coriolis: CoriolisFunction | None = None,
    label: str = "pinocchio",
) -> SkewReport:
    """Check Ḋ - 2C skew-symmetry at ``samples`` seeded random states.

    Args:
        arm: The arm.
        samples: Number of random states (q uniform within limits clipped to ±π,
            q̇ uniform in ±``speed``).
        seed: Seed of the state sampler.
        speed: Bound of sampled joint speeds [rad/s].
        tolerance: Pass threshold of the relative residuals.
        coriolis: C(q, q̇) to check; default Pinocchio's (:meth:`ArmModel.coriolis_matrix`).
        label: Name of ``coriolis`` in the report.
    """
    if samples < 1:
        raise VerificationError(f"expected at least 1 sample, got {samples}", field="samples")
    if not (math.isfinite(speed) and speed > 0.0):
        raise VerificationError(f"expected a positive speed, got {speed}", field="speed")
    coriolis = coriolis or arm.coriolis_matrix
    rng = np.random.default_rng(seed)
    worst = {"quadratic": 0.0, "antisymmetry": 0.0, "identity": 0.0, "analytic": 0.0}
    skipped = 0
    for _ in range(samples):
        q = arm.sample_configuration(rng)
        v = rng.uniform(-speed, speed, arm.n)
        probes = rng.standard_normal((PROBES_PER_STATE, arm.n))
        d_dot = mass_matrix_derivative_fd(arm, q, v)
        scale = float(np.linalg.norm(d_dot))
        if scale <= 1e-9 * float(np.linalg.norm(arm.mass_matrix(q))):
            skipped += 1
            continue
        c = coriolis(q, v)
        n_matrix = d_dot - 2.0 * c
        quadratic = np.abs(np.einsum("ki,ij,kj->k", probes, n_matrix, probes))
        quadratic /= np.einsum("ki,ki->k", probes, probes) * scale
        worst["quadratic"] = max(worst["quadratic"], float(quadratic.max()))
        worst["antisymmetry"] = max(
            worst["antisymmetry"], float(np.linalg.norm(n_matrix + n_matrix.T)) / scale
        )
        worst["identity"] = max(worst["identity"], float(np.linalg.norm(d_dot - c - c.T)) / scale)
        analytic = arm.mass_matrix_derivative(q, v)
        worst["analytic"] = max(worst["analytic"], float(np.linalg.norm(analytic - d_dot)) / scale)
    return SkewReport(
        robot=arm.name,
        samples=samples,
        skipped=skipped,
        seed=seed,
        fd_step=FD_STEP,
        quadratic=worst["quadratic"],
        antisymmetry=worst["antisymmetry"],
        identity=worst["identity"],
        analytic_vs_fd=worst["analytic"],
        tolerance=tolerance,
        coriolis=label,
        speed=speed,
    )


#: Each symbol :func:`skew_lines` prints, with its meaning and unit (the ``where:`` block
#: that ends its output).
SKEW_SYMBOLS = {
    "q, q̇": "a sampled state: joint positions [rad] (uniform within the joint limits, clipped "
    "to ±π) and velocities [rad/s] (uniform within ±the speed bound)",
    "D": "the joint-space mass matrix D(q) [kg·m²]",
    "Ḋ": "dD/dt = (∂D/∂q)·q̇ [kg·m²/s], by the finite difference Ḋ_fd (independent of C)",
    "Ḋ_fd": "Ḋ by a 4th-order central difference of D(q) along q̇/‖q̇‖, times ‖q̇‖",
    "h": "the step of that difference [rad]: ε_mach^(1/5) (ε_mach the float64 machine epsilon), "
    "which balances its truncation and rounding errors",
    "Ḋ_analytic": "Ḋ from Pinocchio's analytical derivatives of the dynamics (checks Ḋ_fd)",
    "C": "Pinocchio's Coriolis matrix C(q, q̇) [kg·m²/s] (Christoffel symbols of D)",
    "C′": "the counterexample C + e₁wᵀ [kg·m²/s]: C′q̇ = Cq̇ (the same Coriolis torque), "
    "though Ḋ - 2C′ is not skew-symmetric",
    "e₁, w": "the first unit vector; a vector ⊥ q̇ (so that e₁wᵀq̇ = 0), scaled to ‖C‖",
    "N": "Ḋ - 2C (Ḋ - 2C′ in C′'s rows) [kg·m²/s]: skew-symmetric exactly when N + Nᵀ = 0, "
    "i.e. xᵀNx = 0 for every x (eq. 28)",
    "x": f"a random vector, standard normal ({PROBES_PER_STATE} per state)",
    "ᵀ": "transpose",
    "‖·‖, |·|": "Frobenius norm of a matrix, Euclidean norm of a vector; absolute value",
    "max": "the largest value over the sampled states (and the vectors x); every ratio is "
    "relative, without unit; PASS: the first three within the tolerance",
}


def _shown_width(text: str) -> int:
    """Columns ``text`` takes in a terminal (combining marks, as in q̇, take none)."""
    import unicodedata

    return sum(not unicodedata.combining(char) for char in text)


def _aligned(pairs: Sequence[tuple[str, str]], gap: str) -> list[str]:
    """``left``, padded to the widest left (as shown), ``gap``, ``right``, per pair."""
    width = max(_shown_width(left) for left, _ in pairs)
    return [f"{left}{' ' * (width - _shown_width(left))}{gap}{right}" for left, right in pairs]


def skew_lines(arm: ArmModel, reports: Sequence[SkewReport]) -> list[str]:
    """The text of ``pdrbf verify skew``: the states sampled, each report's verdict and
    worst residuals, and a ``where:`` block defining every symbol printed
    (:data:`SKEW_SYMBOLS`; C′ only when a report checks a C other than Pinocchio's)."""
    first = reports[0]
    lines = [
        f"{arm.name}: {arm.n} DOF, {first.samples} states q, q̇ (seed {first.seed}, "
        f"|q̇| ≤ {first.speed:g} rad/s), Ḋ by 4th-order central differences "
        f"(step h = {first.fd_step:.2e} rad)"
    ]
    for item in reports:
        c = item.symbol
        what = "Pinocchio's" if c == "C" else f"C + e₁wᵀ (the {item.coriolis})"
        verdict = "PASS" if item.passed else "FAIL"
        lines.append(f"  {c} = {what}, N = Ḋ-2{c}: {verdict} (tolerance {item.tolerance:g})")
        rows = [
            (f"    max |xᵀ(Ḋ-2{c})x|/(‖x‖²‖Ḋ‖)", item.quadratic),
            ("    max ‖N+Nᵀ‖/‖Ḋ‖", item.antisymmetry),
            (f"    max ‖Ḋ-({c}+{c}ᵀ)‖/‖Ḋ‖", item.identity),
            ("    max ‖Ḋ_analytic-Ḋ_fd‖/‖Ḋ‖", item.analytic_vs_fd),
        ]
        lines += _aligned([(formula, f"{value:.3e}") for formula, value in rows], " = ")
    others = [item for item in reports if item.symbol != "C"]
    for item in others:
        lines.append(
            f"  {item.coriolis} rejected: C′q̇ = Cq̇ (the same Coriolis torque), yet Ḋ-2C′ is "
            "not skew-symmetric: the proof (eqs. 27-28) needs Pinocchio's C"
            if not item.passed
            else f"  {item.coriolis} NOT rejected: Ḋ-2C′ passed as skew-symmetric"
        )
    symbols = dict(SKEW_SYMBOLS)
    if not others:
        del symbols["C′"], symbols["e₁, w"]
        symbols["N"] = symbols["N"].replace(" (Ḋ - 2C′ in C′'s rows)", "")
    lines.append("where:")
    lines += _aligned([(f"  {symbol}", meaning) for symbol, meaning in symbols.items()], "  ")
    return lines


# ---------------------------------------------------------------------------- along runs


@dataclass(frozen=True)
class EnergyReport:
    """Mechanical energy balance of one run: ΔE = W_τ + W_dist - W_damping.

    Attributes:
        delta_energy: E(T) - E(0) [J], E = kinetic + potential energy of the plant.
        work_torque: Σ_k τ_kᵀ(q_k+1 - q_k) [J]: exact work of a zero-order-held torque.
        work_disturbance: ∫ q̇ᵀτ_dist dt [J] (trapezoidal; τ_dist is held per sample).
        dissipated: ∫ q̇ᵀBq̇ dt [J] (trapezoidal).
        relative_residual: |ΔE - (W_τ + W_dist - dissipated)| / (|W_τ| + |W_dist| + dissipated).
        tolerance: Pass threshold of ``relative_residual``.
    """

    controller: str
    delta_energy: float
    work_torque: float
    work_disturbance: float
    dissipated: float
    relative_residual: float
    tolerance: float

    @property
    def passed(self) -> bool:
        return self.relative_residual <= self.tolerance

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "passed": self.passed}


def energy_balance(result: Any, plant: ArmModel, tolerance: float = 1e-4) -> EnergyReport:
    """Check that the integrator conserves energy up to the work done on the plant.

    The torque work uses the held torque exactly (Σ τ_kᵀ Δq_k); the simulator holds a sampled
    controller's torque over each period, so only integration error remains. For a
    continuous-time controller the logged torque is sampled, and the check is approximate.
    """
    q, v, t = result.q, result.v, result.t
    if q.shape[0] < 2:
        raise VerificationError("the run has fewer than two samples", field="trajectory")
    energy = np.array(
        [
            plant.kinetic_energy(qk, vk) + plant.potential_energy(qk)
            for qk, vk in zip(q, v, strict=True)
        ]
    )
    increments = np.diff(q, axis=0)
    work_torque = float(np.einsum("ki,ki->", result.tau[:-1], increments))
    work_disturbance = float(np.einsum("ki,ki->", result.disturbance[:-1], increments))
    dissipated = float(np.trapezoid(np.einsum("ki,i,ki->k", v, plant.damping, v), t))
    delta = float(energy[-1] - energy[0])
    flow = abs(work_torque) + abs(work_disturbance) + dissipated
    residual = abs(delta - (work_torque + work_disturbance - dissipated)) / max(flow, 1e-12)
    return EnergyReport(
        result.controller, delta, work_torque, work_disturbance, dissipated, residual, tolerance
    )


@dataclass(frozen=True)
class BoundReport:
    """The ultimate bound of eqs. (22)-(36) evaluated along a run.

    Attributes:
        epsilon_bar: max_t ‖ε(t)‖ [N·m], the residual of the best fit Δ ≈ W*ᵀφ.
        fit_r2: Share of Δ's variance the best RBF fit explains.
        s_bound: ε̄ / λmin(K_d) [rad/s] (eq. 35).
        e_bound: ε̄ / (λmin(K_d) λmin(Λ)) [rad] (eq. 36).
        s_final_max: max ‖s(t)‖ over the last ``window`` of the run [rad/s].
        e_final_max: max ‖e(t)‖ over that window [rad].
        inside_fraction: Share of all samples with ‖s‖ ≤ s_bound.
        window: The "ultimately" window, as a fraction of the run at its end.
    """

    controller: str
    epsilon_bar: float
    fit_r2: float
    s_bound: float
    e_bound: float
    s_final_max: float
    e_final_max: float
    inside_fraction: float
    window: float
    lambda_min_kd: float
    lambda_min_lambda: float

    @property
    def s_holds(self) -> bool:
        return self.s_final_max <= self.s_bound

    @property
    def e_holds(self) -> bool:
        return self.e_final_max <= self.e_bound

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "s_holds": self.s_holds, "e_holds": self.e_holds}


def lumped_uncertainty(
    result: Any, plant: ArmModel, nominal: ArmModel, lam: np.ndarray
) -> np.ndarray:
    """Δ(t) of eq. (22) along the run, ``(K, n)`` [N·m], from the true plant.

    Δ = D q̈_d + DΛė + C(q̇_d + Λe) + [G - Ĝ] + Bq̇ + τ_d, with D, C, G, B of the plant, Ĝ of the
    nominal model, and τ_d = -τ_dist (eq. (1) puts τ_d on the left; the simulator adds τ_dist
    to the input).
    """
    error, error_rate = result.q_d - result.q, result.v_d - result.v
    out = np.empty_like(result.q)
    for k, (q, v) in enumerate(zip(result.q, result.v, strict=True)):
        inertia = plant.mass_matrix(q)
        coriolis = plant.coriolis_matrix(q, v)
        out[k] = (
            inertia @ (result.a_d[k] + lam * error_rate[k])
            + coriolis @ (result.v_d[k] + lam * error[k])
            + plant.gravity(q)
            - nominal.gravity(q)
            + plant.damping * v
            - result.disturbance[k]
        )
    return out


def ultimate_bound(
    result: Any,
    plant: ArmModel,
    nominal: ArmModel,
    *,
    kd: np.ndarray,
    lam: np.ndarray,
    basis: Callable[[np.ndarray, np.ndarray], np.ndarray],
    window: float = 0.5,
) -> BoundReport:
    """Evaluate eqs. (22)-(36) along ``result``.

    Δ(t) is fitted per joint by least squares on the controller's own basis φ_j(x_j(t))
    (block-diagonal W*, as the per-joint networks); ε(t) is the fit's residual.

    Args:
        kd: K_d [N·m·s/rad] ``(n,)``; lam: Λ [1/s] ``(n,)``.
        basis: φ(e, ė) → ``(n, M)``.
        window: Final share of the run over which "ultimately" is judged.
    """
    if not 0.0 < window <= 1.0:
        raise VerificationError(f"expected a window in (0, 1], got {window}", field="window")
    delta = lumped_uncertainty(result, plant, nominal, lam)
    error, error_rate = result.q_d - result.q, result.v_d - result.v
    phi = np.array([basis(e, ed) for e, ed in zip(error, error_rate, strict=True)])  # (K, n, M)
    fitted = np.empty_like(delta)
    for joint in range(delta.shape[1]):
        weights, *_ = np.linalg.lstsq(phi[:, joint, :], delta[:, joint], rcond=None)
        fitted[:, joint] = phi[:, joint, :] @ weights
    residual = delta - fitted
    epsilon = np.linalg.norm(residual, axis=1)
    variance = float(np.sum((delta - delta.mean(axis=0)) ** 2))
    r2 = 1.0 - float(np.sum(residual**2)) / variance if variance > 0 else 1.0
    s = error_rate + lam * error
    s_norm, e_norm = np.linalg.norm(s, axis=1), np.linalg.norm(error, axis=1)
    epsilon_bar = float(epsilon.max())
    lambda_kd, lambda_lam = float(np.min(kd)), float(np.min(lam))
    s_bound = epsilon_bar / lambda_kd
    e_bound = s_bound / lambda_lam
    final = result.t >= result.t[-1] - window * (result.t[-1] - result.t[0])
    return BoundReport(
        controller=result.controller,
        epsilon_bar=epsilon_bar,
        fit_r2=r2,
        s_bound=s_bound,
        e_bound=e_bound,
        s_final_max=float(s_norm[final].max()),
        e_final_max=float(e_norm[final].max()),
        inside_fraction=float(np.mean(s_norm <= s_bound)),
        window=window,
        lambda_min_kd=lambda_kd,
        lambda_min_lambda=lambda_lam,
    )
