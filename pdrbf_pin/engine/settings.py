"""The engine's settings: timing and safety (:class:`SimulationSettings`) and the actuators
(:class:`Actuators`), each default held once here; the experiment files' schema
(:mod:`pdrbf_pin.experiments.config`) takes its defaults from :func:`field_defaults`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .. import integrators
from ..errors import SimulationError
from ..model import ArmModel
from ..plant import DEFAULT_FRICTION_VELOCITY

#: ``plant_step`` chosen from the plant's stiffness (see :func:`resolve_plant_step`).
AUTO = "auto"
#: What a simulation keeps: every signal of every run, or only the streamed metrics.
LOG_LEVELS = ("full", "metrics")

#: Relative slack when checking that the control period is a multiple of the plant step.
PERIOD_TOLERANCE = 1e-9


@dataclass(frozen=True)
class SimulationSettings:
    """Timing and safety settings of a run.

    Attributes:
        duration: Simulated time T [s].
        control_period: T_c [s] between controller samples.
        plant_step: h [s] of the integrator; T_c must be a whole multiple of it.
            ``None`` means h = T_c; ``"auto"`` (the default) the largest h = T_c / m that
            keeps the plant's stiffest damping pole stable (:func:`resolve_plant_step`,
            which :func:`~pdrbf_pin.simulation.simulate` applies for its first plant).
        integrator: A name of :data:`pdrbf_pin.integrators.INTEGRATORS`.
        max_speed: Divergence bound on ‖q̇‖∞ [rad/s].
        delay_samples: Sensor-to-actuator delay, in control samples (≥ 0).
    """

    duration: float
    control_period: float = 1e-3
    plant_step: float | str | None = AUTO
    integrator: str = integrators.DEFAULT
    max_speed: float = 100.0
    delay_samples: int = 0

    def __post_init__(self) -> None:
        for name in ("duration", "control_period", "max_speed"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise SimulationError(f"expected a positive number, got {value!r}", field=name)
        step = self.plant_step
        if step is not None and step != AUTO:
            if not (isinstance(step, int | float) and math.isfinite(step) and step > 0):
                raise SimulationError(
                    f'expected a positive number, "auto" or none, got {step!r}',
                    field="plant_step",
                )
            ratio = self.control_period / step
            if abs(ratio - round(ratio)) > PERIOD_TOLERANCE * ratio or round(ratio) < 1:
                raise SimulationError(
                    f"control_period {self.control_period:g} s is not a whole multiple of "
                    f"plant_step {step:g} s",
                    field="plant_step",
                )
        integrators.integrator(self.integrator)
        if not isinstance(self.delay_samples, int) or self.delay_samples < 0:
            raise SimulationError(
                f"expected a whole number >= 0, got {self.delay_samples!r}", field="delay_samples"
            )
        samples = self.duration / self.control_period
        if abs(samples - round(samples)) > PERIOD_TOLERANCE * samples:
            raise SimulationError(
                f"duration {self.duration:g} s is not a whole number of control periods "
                f"({self.control_period:g} s)",
                field="duration",
            )

    @property
    def resolved(self) -> bool:
        """Whether the plant step is known (not ``"auto"``, which needs the plant)."""
        return self.plant_step != AUTO

    @property
    def step(self) -> float:
        """Plant integration step h [s] (SimulationError while it is ``"auto"``)."""
        if self.plant_step == AUTO:
            raise SimulationError(
                'plant_step = "auto" is resolved for a plant first (resolve_plant_step, '
                "which simulate applies)",
                field="plant_step",
            )
        return self.control_period if self.plant_step is None else float(self.plant_step)

    @property
    def substeps(self) -> int:
        """Plant steps per control period, m."""
        return round(self.control_period / self.step)

    @property
    def samples(self) -> int:
        """Control periods in the run, N (the log holds N + 1 samples)."""
        return round(self.duration / self.control_period)

    @property
    def control_instants(self) -> np.ndarray:
        """The controller's sample instants t_k = k·T_c [s], k = 0 … N, ``(N + 1,)``: where
        a run tabulates its reference."""
        return np.arange(self.samples + 1) * self.control_period


@dataclass(frozen=True)
class Actuators:
    """The joints' actuators and friction, beyond the rigid-body dynamics.

    Attributes:
        saturation: Clip the torque the plant receives to the effort limits (the controller's
            demanded torque and the applied one are both logged); on by default.
        effort_limit: Per-joint limits [N·m]; ``None``: each plant's URDF ``<limit effort>``
            (a missing or non-positive limit means none).
        friction: Simulate each plant's URDF ``<dynamics friction>`` f [N·m] as Coulomb
            friction, regularised: τ_f = f·tanh(q̇ / v_s). A joint held by |τ| < f creeps at
            |q̇| ≤ v_s·atanh(|τ| / f) (the model's tolerance: 0.55 v_s at |τ| = f/2); for
            |q̇| ≫ v_s the friction is f·sign(q̇). Off by default: near rest it acts as a
            damping f/v_s, stiff on light links (xarm7's wrist with its URDF's 1 N·m would need
            a 2 µs step at v_s = 0.01 rad/s); the automatic plant step accounts for it.
        friction_velocity: v_s [rad/s].
    """

    saturation: bool = True
    effort_limit: tuple[float, ...] | None = None
    friction: bool = False
    friction_velocity: float = DEFAULT_FRICTION_VELOCITY

    def limits(self, plant: ArmModel) -> np.ndarray:
        """The effort limits [N·m] of ``plant``, ``(n,)`` (+inf: none)."""
        if self.effort_limit is not None:
            limits = np.asarray(self.effort_limit, dtype=float)
            if limits.shape != (plant.n,) or not np.all(limits > 0.0):
                raise SimulationError(
                    f"expected {plant.n} limits > 0 (one per joint), got {limits.tolist()}",
                    field="plant.effort_limit",
                )
            return limits
        return plant.effort_limits


def field_defaults(cls: type) -> dict[str, Any]:
    """The default of each field of a settings dataclass (the schema's defaults)."""
    return {item.name: item.default for item in fields(cls)}
