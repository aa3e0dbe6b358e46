"""Torque disturbances τ_dist(t) [N·m] added to the controller's torque at the plant input,
sampled at the start of each plant sub-step and held over it."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SimulationError


class Disturbance(ABC):
    """A torque τ_dist(t) [N·m] added to the controller's torque at the plant input."""

    @abstractmethod
    def sample(self, times: np.ndarray, n: int) -> np.ndarray:
        """τ_dist at ``times`` ``(T,)``, as ``(T, n)``."""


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
