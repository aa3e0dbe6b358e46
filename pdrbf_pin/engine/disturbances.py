"""Disturbances at the plant: torques τ_dist(t) [N·m] that depend on time only, added to the
controller's torque at the plant input, sampled at the start of each plant sub-step and held
over it; and spring-dampers on plant frames (:class:`SpringDisturbance`), which depend on the
state and are part of the plant's dynamics, evaluated at every integrator stage. Several act
together as a :class:`Disturbances` (their torques add)."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ..errors import SimulationError
from ..model import ArmModel, frame_named
from ..plant import SpringRows
from ..references import qualified_name


class Disturbance(ABC):
    """A disturbance at the plant: its time-only torque τ_dist(t) [N·m] (:meth:`sample`),
    added to the controller's torque at the plant input, and its state-dependent parts
    (:attr:`springs`, none by default)."""

    @abstractmethod
    def sample(self, times: np.ndarray, n: int) -> np.ndarray:
        """τ_dist at ``times`` ``(T,)``, as ``(T, n)``."""

    @abstractmethod
    def describe(self) -> str:
        """What it is, in a few words with its numbers (reports and READMEs)."""

    @property
    def springs(self) -> tuple[SpringDisturbance, ...]:
        """The spring-dampers among its parts (evaluated by the plant at every stage)."""
        return ()


@dataclass(frozen=True)
class StepDisturbance(Disturbance):
    """τ_dist(t) = amplitude · H(t - time).

    Attributes:
        time: Onset [s].
        amplitude: Per-joint torque [N·m], ``(n,)``.
    """

    time: float
    amplitude: tuple[float, ...]

    def sample(self, times: np.ndarray, n: int) -> np.ndarray:
        if len(self.amplitude) != n:
            raise SimulationError(
                f"expected {n} values (one per joint), got {list(self.amplitude)}",
                field="disturbance.amplitude",
            )
        return (times[:, None] >= self.time) * np.asarray(self.amplitude, dtype=float)

    def describe(self) -> str:
        return f"a step of {_numbers(self.amplitude)} N·m from t = {self.time:g} s"


@dataclass(frozen=True)
class SinusoidDisturbance(Disturbance):
    """τ_dist(t) = amplitude · sin(2π·frequency·t + phase), per joint.

    Attributes:
        amplitude: [N·m], ``(n,)``.
        frequency: [Hz].
        phase: [rad].
    """

    amplitude: tuple[float, ...]
    frequency: float
    phase: float = 0.0

    def sample(self, times: np.ndarray, n: int) -> np.ndarray:
        if len(self.amplitude) != n:
            raise SimulationError(
                f"expected {n} values (one per joint), got {list(self.amplitude)}",
                field="disturbance.amplitude",
            )
        wave = np.sin(2.0 * np.pi * self.frequency * times + self.phase)
        return wave[:, None] * np.asarray(self.amplitude, dtype=float)

    def describe(self) -> str:
        return (
            f"a sinusoid of {_numbers(self.amplitude)} N·m at {self.frequency:g} Hz "
            f"(phase {self.phase:g} rad)"
        )


@dataclass(frozen=True)
class FunctionDisturbance(Disturbance):
    """τ_dist(t) = function(t), a user function returning ``(n,)`` [N·m]."""

    function: Callable[[float], Any]

    def sample(self, times: np.ndarray, n: int) -> np.ndarray:
        values = np.array([np.asarray(self.function(float(t)), dtype=float) for t in times])
        if values.shape != (times.shape[0], n):
            raise SimulationError(
                f"the disturbance function returned shape {values.shape[1:]}, expected ({n},)",
                field="disturbance",
            )
        return values

    def describe(self) -> str:
        return f"the Python function {qualified_name(self.function)}"


@dataclass(frozen=True)
class SpringDisturbance(Disturbance):
    """A Cartesian spring-damper pulling the origin of a plant frame toward a world point:
    F = K ⊙ (p₀ - p(q)) - D ⊙ ṗ [N] (world axes, ṗ = J(q)·q̇ with J the translation rows of
    the frame's Jacobian in LOCAL_WORLD_ALIGNED), felt by the joints as τ = Jᵀ·F. Part of the
    plant's dynamics: evaluated at every integrator stage (:class:`~pdrbf_pin.plant.SpringRows`).
    Its time-only torque (:meth:`sample`) is zero.

    It acts on the whole plant sub-steps that start at t_j with start ≤ t_j < stop (as a step
    disturbance at ``start`` is on from the first sub-step at or after it).

    Attributes:
        frame: A frame of the plant model (a link, joint or URDF frame name).
        stiffness: K [N/m], one number (every world axis) or three (x, y, z), ≥ 0.
        damping: D [N·s/m], one number or three, ≥ 0.
        anchor: p₀ [m] in the world frame, three numbers; ``None``: the frame's position at
            each run's initial configuration (the spring starts relaxed).
        start: [s] from when it acts.
        stop: [s] until when it acts (``None``: the end of the run).
    """

    frame: str
    stiffness: float | tuple[float, ...]
    damping: float | tuple[float, ...] = 0.0
    anchor: tuple[float, ...] | None = None
    start: float = 0.0
    stop: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.frame, str) or not self.frame:
            raise SimulationError(
                f"expected a frame name, got {self.frame!r}", field="disturbance.frame"
            )
        for name in ("stiffness", "damping"):
            _axes(getattr(self, name), name, low=0.0)
        if self.anchor is not None:
            values = np.asarray(self.anchor, dtype=float)
            if values.shape != (3,) or not np.isfinite(values).all():
                raise SimulationError(
                    f"expected 3 finite values (x, y, z) [m], got {_listed(self.anchor)}",
                    field="disturbance.anchor",
                )
        if not math.isfinite(self.start):
            raise SimulationError(
                f"expected a finite time, got {self.start!r}", field="disturbance.start"
            )
        if self.stop is not None and not self.stop > self.start:
            raise SimulationError(
                f"expected a time after start ({self.start:g} s), got {self.stop!r}",
                field="disturbance.stop",
            )

    def sample(self, times: np.ndarray, n: int) -> np.ndarray:
        return np.zeros((times.shape[0], n))

    def describe(self) -> str:
        anchor = "its start" if self.anchor is None else f"{_numbers(self.anchor)} m"
        window = f"from t = {self.start:g} s" + (
            "" if self.stop is None else f" to {self.stop:g} s"
        )
        return (
            f"a spring-damper pulling {self.frame!r} toward {anchor} "
            f"(K = {_numbers(self.stiffness)} N/m, D = {_numbers(self.damping)} N·s/m, "
            f"{window})"
        )

    @property
    def springs(self) -> tuple[SpringDisturbance, ...]:
        return (self,)

    def frame_id(self, plant: ArmModel) -> int:
        """The frame's id in ``plant``'s model (ConfigError naming the closest one)."""
        return frame_named(
            plant.model,
            self.frame,
            field="disturbance.frame",
            owner=plant.name,
            moving_for="a spring there acts on nothing",
        )

    def gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(K [N/m], D [N·s/m]) per world axis, each ``(3,)``."""
        return _axes(self.stiffness, "stiffness", 0.0), _axes(self.damping, "damping", 0.0)

    def joint_matrices(self, plant: ArmModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Its joint-space stiffness JᵀKJ [N·m/rad] and damping JᵀDJ [N·m·s/rad] at q,
        each ``(n, n)`` (the linearisation about a relaxed spring: the term (∂Jᵀ/∂q)·F,
        zero at F = 0, is left out)."""
        data = plant.model.createData()
        jacobian = pin.computeFrameJacobian(
            plant.model, data, np.asarray(q, dtype=float), self.frame_id(plant),
            pin.LOCAL_WORLD_ALIGNED,
        )[:3]  # fmt: skip
        stiffness, damping = self.gains()
        return (
            jacobian.T @ (stiffness[:, None] * jacobian),
            jacobian.T @ (damping[:, None] * jacobian),
        )


@dataclass(frozen=True)
class Disturbances(Disturbance):
    """Several disturbances acting together: their torques add (the time-only ones summed in
    order; each spring evaluated by the plant).

    Attributes:
        parts: The disturbances, in the experiment file's order.
    """

    parts: tuple[Disturbance, ...]

    def sample(self, times: np.ndarray, n: int) -> np.ndarray:
        total = np.zeros((times.shape[0], n))
        for part in self.parts:
            if not isinstance(part, SpringDisturbance):
                total = total + part.sample(times, n)
        return total

    def describe(self) -> str:
        return "; ".join(part.describe() for part in self.parts)

    @property
    def springs(self) -> tuple[SpringDisturbance, ...]:
        return tuple(spring for part in self.parts for spring in part.springs)


def _numbers(values: float | Sequence[float]) -> str:
    """``2`` or ``[0.3, 0]``: a number, or a list of them, as :g prints them."""
    if isinstance(values, int | float):
        return f"{values:g}"
    return "[" + ", ".join(f"{value:g}" for value in values) + "]"


def spring_rows(
    springs: Sequence[SpringDisturbance],
    plants: Sequence[ArmModel],
    q0: np.ndarray,
    plant_times: np.ndarray,
) -> SpringRows | None:
    """The plant's rows of ``springs`` (``None`` when there are none) for the runs of
    ``plants`` starting at ``q0`` ``(B, n)``, over the plant sub-steps starting at
    ``plant_times`` [s] ``(N·m + 1,)``: each spring's window in whole sub-steps, its anchor
    (default: the frame's position at the run's q0)."""
    if not springs:
        return None
    batch, count = len(plants), len(springs)
    frames = np.zeros((batch, count), dtype=np.int64)
    anchor, stiffness, damping = (np.zeros((batch, count, 3)) for _ in range(3))
    for s, spring in enumerate(springs):
        gains = spring.gains()
        for b, plant in enumerate(plants):
            frames[b, s] = spring.frame_id(plant)
            stiffness[b, s], damping[b, s] = gains
            if spring.anchor is not None:
                anchor[b, s] = spring.anchor
            else:
                data = plant.model.createData()
                pin.framesForwardKinematics(plant.model, data, q0[b])
                anchor[b, s] = data.oMf[int(frames[b, s])].translation
    ends = plant_times.shape[0] - 1  # the sub-steps of the run
    steps = np.array(
        [
            (
                min(int(np.searchsorted(plant_times, spring.start, "left")), ends),
                ends
                if spring.stop is None
                else min(int(np.searchsorted(plant_times, spring.stop, "left")), ends),
            )
            for spring in springs
        ],
        dtype=np.int64,
    )
    return SpringRows(frames, anchor, stiffness, damping, steps)


def _axes(value: object, name: str, low: float) -> np.ndarray:
    """One number (every world axis) or three as ``(3,)`` floats ≥ ``low``."""
    try:
        values = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        values = np.array([np.nan])
    if values.shape == ():
        values = np.full(3, float(values))
    if values.shape != (3,):
        raise SimulationError(
            f"expected one number or 3 (x, y, z), got {_listed(value)}",
            field=f"disturbance.{name}",
        )
    if not (np.isfinite(values).all() and np.all(values >= low)):
        raise SimulationError(
            f"expected finite values >= {low:g}, got {_listed(value)}", field=f"disturbance.{name}"
        )
    return values


def _listed(value: object) -> object:
    return list(value) if isinstance(value, tuple | list | np.ndarray) else value
