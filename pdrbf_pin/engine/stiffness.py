"""The plant step for stiff joints: the fastest damping pole of a plant and the step that keeps
an integrator stable on it (``plant_step = "auto"``), with the spring-dampers of the plant's
disturbances (:class:`~pdrbf_pin.engine.disturbances.SpringDisturbance`) when it has some."""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .. import integrators
from ..errors import SimulationError
from ..model import ArmModel
from .disturbances import SpringDisturbance
from .settings import AUTO, Actuators, SimulationSettings

#: Fraction of that bound an automatic plant step keeps to: the poles move with the
#: configuration (16 sampled ones are checked) and with perturbed plants (±20 % inertia).
AUTO_MARGIN = 0.5
#: Configurations sampled (seeded) to find the stiffest damping pole, besides q0.
POLE_CONFIGURATIONS = 16
#: Most plant steps per control period the automatic step takes; a stiffer plant is refused
#: with a line naming the joint (raise friction_velocity, or give plant_step).
AUTO_MAX_SUBSTEPS = 100


@dataclass(frozen=True)
class DampingPole:
    """The fastest decay of a plant's joint damping and friction: q̈ ≈ -D(q)⁻¹ B_eff q̇.

    With spring-dampers on plant frames, the plant linearised at rest about a relaxed spring,
    D q̈ + (B_eff + Σ JᵀD_sJ) q̇ + (Σ JᵀK_sJ) q = 0, has complex poles too: λ is then the
    largest modulus of its poles (gravity's stiffness and the spring's (∂Jᵀ/∂q)·F left out),
    and the bound h·λ applied to it keeps h·pole inside the integrator's region (RK4's and
    semi-implicit Euler's reach as far on the imaginary axis as on the real one).

    Attributes:
        rate: λ [1/s], the largest eigenvalue of D(q)⁻¹ B_eff over the checked configurations,
            with B_eff = diag(b + f / v_s) (friction linearised at rest); with springs, the
            largest modulus of the poles above.
        joint: Name of the joint that dominates it (largest (D⁻¹)_jj (B_eff)_jj; with
            springs, the largest position entry of the pole's mode).
        springs: The frames of the springs included (none: the joints alone).
    """

    rate: float
    joint: str
    springs: tuple[str, ...] = ()


#: The joints' poles found so far, per arm (an ``ArmModel``'s model is not mutated) and per
#: (damping and friction coefficients, q0): ``simulate`` resolves ``plant_step = "auto"`` on
#: every call, and the 17 mass matrices, inverses and eigenvalues cost more than the rest of
#: the setup of a 64-run batch. Entries go with their arm.
_JOINT_POLES: weakref.WeakKeyDictionary[ArmModel, dict[tuple[object, ...], DampingPole]] = (
    weakref.WeakKeyDictionary()
)


def damping_pole(
    plant: ArmModel,
    actuators: Actuators | None = None,
    q0: np.ndarray | None = None,
    springs: Sequence[SpringDisturbance] = (),
) -> DampingPole:
    """The stiffest damping pole of ``plant`` (see :class:`DampingPole`), with ``springs``."""
    actuators = actuators or Actuators()
    coefficients = np.array(plant.damping, dtype=float)
    if actuators.friction:
        coefficients = coefficients + np.array(plant.model.friction) / actuators.friction_velocity
    start = None if q0 is None else np.asarray(q0, float)
    if springs:
        return _spring_pole(plant, coefficients, start, springs)
    key = (coefficients.tobytes(), None if start is None else start.tobytes())
    known = _JOINT_POLES.setdefault(plant, {})
    if key not in known:
        known[key] = _joint_pole(plant, coefficients, start)
    return known[key]


def _configurations(plant: ArmModel, q0: np.ndarray | None) -> list[np.ndarray]:
    """The configurations a pole is checked at: q0 (default zero), then
    :data:`POLE_CONFIGURATIONS` sampled ones (seeded: the same for every call)."""
    rng = np.random.default_rng(0)
    configurations = [np.zeros(plant.n) if q0 is None else q0]
    return configurations + [plant.sample_configuration(rng) for _ in range(POLE_CONFIGURATIONS)]


def _joint_pole(plant: ArmModel, coefficients: np.ndarray, q0: np.ndarray | None) -> DampingPole:
    """:class:`DampingPole` of the joints alone (damping and friction ``coefficients``
    [N·m·s/rad]) over the checked configurations."""
    if not np.any(coefficients):
        return DampingPole(0.0, plant.joint_names[0])
    rate, joint = 0.0, 0
    for q in _configurations(plant, q0):
        inverse = np.linalg.inv(plant.mass_matrix(q))
        # D⁻¹B is similar to B^½ D⁻¹ B^½ (symmetric, PSD): real, non-negative eigenvalues.
        root = np.sqrt(coefficients)
        value = float(np.linalg.eigvalsh(root[:, None] * inverse * root[None, :]).max())
        if value > rate:
            rate, joint = value, int(np.argmax(np.diag(inverse) * coefficients))
    return DampingPole(rate, plant.joint_names[joint])


def _spring_pole(
    plant: ArmModel,
    coefficients: np.ndarray,
    q0: np.ndarray | None,
    springs: Sequence[SpringDisturbance],
) -> DampingPole:
    """:class:`DampingPole` of the joints with ``springs``: the largest |pole| of the
    linearised plant over the checked configurations (q0 and the sampled ones)."""
    n = plant.n
    rate, joint = 0.0, 0
    for q in _configurations(plant, q0):
        stiffness, damping = np.zeros((n, n)), np.diag(coefficients)
        for spring in springs:
            spring_stiffness, spring_damping = spring.joint_matrices(plant, q)
            stiffness, damping = stiffness + spring_stiffness, damping + spring_damping
        inverse = np.linalg.inv(plant.mass_matrix(q))
        # x = (q, q̇): ẋ = [[0, I], [-D⁻¹K, -D⁻¹C]] x.
        system = np.block(
            [[np.zeros((n, n)), np.eye(n)], [-inverse @ stiffness, -inverse @ damping]]
        )
        poles, modes = np.linalg.eig(system)
        fastest = int(np.argmax(np.abs(poles)))
        if abs(poles[fastest]) > rate:
            rate = float(abs(poles[fastest]))
            joint = int(np.argmax(np.abs(modes[:n, fastest])))
    return DampingPole(rate, plant.joint_names[joint], tuple(spring.frame for spring in springs))


def resolve_plant_step(
    plant: ArmModel | Sequence[ArmModel],
    settings: SimulationSettings,
    plant_step: float | str | None = AUTO,
    actuators: Actuators | None = None,
    q0: np.ndarray | None = None,
    springs: Sequence[SpringDisturbance] = (),
) -> tuple[SimulationSettings, str]:
    """``settings`` with its plant step ``plant_step`` (default ``"auto"``) resolved, and a
    line saying which and why.

    ``plant_step = "auto"``: the largest h = T_c / m (m whole) with h·λ ≤ AUTO_MARGIN × the
    integrator's bound, λ the plant's stiffest damping pole. A given step (or ``None``: T_c)
    is kept if h·λ is within the bound, else a :class:`SimulationError` names the joint and
    a step that works, before anything runs. A sequence of plants (the phases of a run with
    events, :func:`pdrbf_pin.events.plant_phases`) is held to its stiffest. ``springs``: the
    plant's spring-dampers (their poles count, see :class:`DampingPole`).
    """
    arms = [plant] if isinstance(plant, ArmModel) else list(plant)
    pole = max(
        (damping_pole(arm, actuators, q0, springs) for arm in arms), key=lambda item: item.rate
    )
    bound = integrators.integrator(settings.integrator).stability_limit
    period = settings.control_period
    if pole.springs:
        frames = ", ".join(repr(frame) for frame in pole.springs)
        why = (
            f"the pole of joint {pole.joint!r} with the spring-damper on {frames}, "
            f"|λ| = {pole.rate:.3g} 1/s"
        )
    elif pole.rate > 0.0:
        why = f"the damping pole of joint {pole.joint!r}, λ = {pole.rate:.3g} 1/s"
    else:
        why = "no joint damping or friction"
    if plant_step == AUTO:
        substeps = max(1, math.ceil(period * pole.rate / (AUTO_MARGIN * bound)))
        if substeps > AUTO_MAX_SUBSTEPS:
            raise SimulationError(
                f"{why}, would need {substeps} plant steps per control period (at most "
                f"{AUTO_MAX_SUBSTEPS} are taken automatically): raise "
                f"actuators.friction_velocity, turn actuators.friction off, or give plant_step",
                field="plant_step",
            )
        resolved = replace(settings, plant_step=None if substeps == 1 else period / substeps)
        note = (
            f"plant step {resolved.step * 1e3:.4g} ms ({substeps} per control period; auto: "
            f"{why}, {settings.integrator} keeps h·λ ≤ {AUTO_MARGIN * bound:.3g})"
        )
        return resolved, note
    resolved = replace(
        settings, plant_step=float(plant_step) if isinstance(plant_step, int | float) else None
    )
    if resolved.step * pole.rate > bound:
        substeps = math.ceil(period * pole.rate / (AUTO_MARGIN * bound))
        raise SimulationError(
            f"plant step {resolved.step * 1e3:.4g} ms is unstable: {why}, needs h ≤ "
            f"{bound / pole.rate * 1e3:.3g} ms with {settings.integrator}; set plant_step = "
            f'{period / substeps:.6g} or "auto"',
            field="plant_step",
        )
    product = resolved.step * pole.rate
    note = f"plant step {resolved.step * 1e3:.4g} ms (as given; {why}, h·λ = {product:.3g})"
    return resolved, note
