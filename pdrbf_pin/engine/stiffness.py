"""The plant step for stiff joints: the fastest damping pole of a plant and the step that keeps
an integrator stable on it (``plant_step = "auto"``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .. import integrators
from ..errors import SimulationError
from ..model import ArmModel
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

    Attributes:
        rate: λ [1/s], the largest eigenvalue of D(q)⁻¹ B_eff over the checked configurations,
            with B_eff = diag(b + f / v_s) (friction linearised at rest).
        joint: Name of the joint that dominates it (largest (D⁻¹)_jj (B_eff)_jj).
    """

    rate: float
    joint: str


def damping_pole(
    plant: ArmModel, actuators: Actuators | None = None, q0: np.ndarray | None = None
) -> DampingPole:
    """The stiffest damping pole of ``plant`` (see :class:`DampingPole`)."""
    actuators = actuators or Actuators()
    coefficients = np.array(plant.damping, dtype=float)
    if actuators.friction:
        coefficients = coefficients + np.array(plant.model.friction) / actuators.friction_velocity
    if not np.any(coefficients):
        return DampingPole(0.0, plant.joint_names[0])
    rng = np.random.default_rng(0)
    configurations = [np.zeros(plant.n) if q0 is None else np.asarray(q0, float)]
    configurations += [plant.sample_configuration(rng) for _ in range(POLE_CONFIGURATIONS)]
    rate, joint = 0.0, 0
    for q in configurations:
        inverse = np.linalg.inv(plant.mass_matrix(q))
        # D⁻¹B is similar to B^½ D⁻¹ B^½ (symmetric, PSD): real, non-negative eigenvalues.
        root = np.sqrt(coefficients)
        value = float(np.linalg.eigvalsh(root[:, None] * inverse * root[None, :]).max())
        if value > rate:
            rate, joint = value, int(np.argmax(np.diag(inverse) * coefficients))
    return DampingPole(rate, plant.joint_names[joint])


def resolve_plant_step(
    plant: ArmModel | Sequence[ArmModel],
    settings: SimulationSettings,
    plant_step: float | str | None = AUTO,
    actuators: Actuators | None = None,
    q0: np.ndarray | None = None,
) -> tuple[SimulationSettings, str]:
    """``settings`` with its plant step ``plant_step`` (default ``"auto"``) resolved, and a
    line saying which and why.

    ``plant_step = "auto"``: the largest h = T_c / m (m whole) with h·λ ≤ AUTO_MARGIN × the
    integrator's bound, λ the plant's stiffest damping pole. A given step (or ``None``: T_c)
    is kept if h·λ is within the bound, else a :class:`SimulationError` names the joint and
    a step that works, before anything runs. A sequence of plants (the phases of a run with
    events, :func:`pdrbf_pin.events.plant_phases`) is held to its stiffest.
    """
    arms = [plant] if isinstance(plant, ArmModel) else list(plant)
    pole = max((damping_pole(arm, actuators, q0) for arm in arms), key=lambda item: item.rate)
    bound = integrators.integrator(settings.integrator).stability_limit
    period = settings.control_period
    why = (
        f"the damping pole of joint {pole.joint!r}, λ = {pole.rate:.3g} 1/s"
        if pole.rate > 0.0
        else "no joint damping or friction"
    )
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
