"""Desired joint trajectories q_d(t) with exact derivatives q̇_d(t), q̈_d(t).

Every reference evaluates on an array of times at once (``(T,)`` → three ``(T, n)`` arrays),
so a simulator can tabulate it before its loop. Units: rad, rad/s, rad/s²; times in s.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ConfigError

Trajectory = tuple[np.ndarray, np.ndarray, np.ndarray]


def _vector(values: object, n: int | None, name: str) -> np.ndarray:
    array = np.atleast_1d(np.asarray(values, dtype=float))
    if array.ndim != 1 or (n is not None and array.shape[0] != n):
        expected = f"{n} values" if n is not None else "a list of numbers"
        raise ConfigError(f"expected {expected}, got {array.tolist()}", field=name)
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"expected finite values, got {array.tolist()}", field=name)
    return array


class Reference(ABC):
    """A desired trajectory for ``n`` joints."""

    @property
    @abstractmethod
    def n(self) -> int:
        """Number of joints."""

    @abstractmethod
    def evaluate(self, times: np.ndarray) -> Trajectory:
        """(q_d, q̇_d, q̈_d) at ``times`` ``(T,)`` [s], each ``(T, n)``."""

    def at(self, t: float) -> Trajectory:
        """(q_d, q̇_d, q̈_d) at one time, each ``(n,)``."""
        q, v, a = self.evaluate(np.array([t], dtype=float))
        return q[0], v[0], a[0]

    def step_instants(self) -> np.ndarray:
        """Per joint, the instant [s] its step starts (NaN where the reference has none)."""
        return np.full(self.n, np.nan)

    def describe(self) -> dict[str, Any]:
        """What the reference is, for a run's metadata: ``{"kind": ...}`` and how it was
        made. A reference written in Python is ``kind = "python"`` with its qualified name
        (never one of the file's kinds)."""
        return {"kind": "python", "function": qualified_name(type(self))}

    def notes(self) -> list[str]:
        """What a user should know about how the reference was made (one line each; the
        command line prints them as notes)."""
        return []


def qualified_name(item: object) -> str:
    """``module.qualname`` of a function or class (``repr`` of anything else)."""
    name = getattr(item, "__qualname__", None)
    module = getattr(item, "__module__", None)
    return f"{module}.{name}" if name and module else repr(item)


@dataclass(frozen=True, eq=False)
class StepReference(Reference):
    """Staggered steps: q_d,j(t) = initial_j + amplitude_j · H(t - step_time_j).

    H(0) = 1: a step at t = 0 is active from the first sample. Between steps the derivatives
    are exactly zero (the Dirac at the step instant is not represented).

    Attributes:
        amplitude: Step heights [rad], ``(n,)``.
        step_time: Step instants [s], ``(n,)``.
        initial: Value before the step [rad], ``(n,)``.
    """

    amplitude: np.ndarray
    step_time: np.ndarray
    initial: np.ndarray

    @classmethod
    def create(
        cls, amplitude: object, step_time: object, initial: object | None = None
    ) -> StepReference:
        amp = _vector(amplitude, None, "reference.amplitude")
        times = _vector(step_time, amp.shape[0], "reference.step_time")
        start = _vector(
            np.zeros_like(amp) if initial is None else initial, amp.shape[0], "reference.initial"
        )
        return cls(amp, times, start)

    @property
    def n(self) -> int:
        return int(self.amplitude.shape[0])

    def evaluate(self, times: np.ndarray) -> Trajectory:
        active = times[:, None] >= self.step_time[None, :]
        q = self.initial + self.amplitude * active
        zeros = np.zeros_like(q)
        return q, zeros, zeros.copy()

    def step_instants(self) -> np.ndarray:
        return self.step_time.copy()

    def describe(self) -> dict[str, Any]:
        return {"kind": "step"}


@dataclass(frozen=True, eq=False)
class SinusoidReference(Reference):
    """q_d,j(t) = offset_j + amplitude_j · sin(2π f_j t + phase_j).

    Attributes:
        amplitude: [rad], ``(n,)``.
        frequency: f [Hz], ``(n,)``.
        phase: [rad], ``(n,)``.
        offset: [rad], ``(n,)``.
    """

    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray
    offset: np.ndarray

    @classmethod
    def create(
        cls,
        amplitude: object,
        frequency: object,
        phase: object | None = None,
        offset: object | None = None,
    ) -> SinusoidReference:
        amp = _vector(amplitude, None, "reference.amplitude")
        n = amp.shape[0]
        zeros = np.zeros(n)
        return cls(
            amp,
            _vector(frequency, n, "reference.frequency"),
            _vector(zeros if phase is None else phase, n, "reference.phase"),
            _vector(zeros if offset is None else offset, n, "reference.offset"),
        )

    @property
    def n(self) -> int:
        return int(self.amplitude.shape[0])

    def evaluate(self, times: np.ndarray) -> Trajectory:
        omega = 2.0 * np.pi * self.frequency
        angle = times[:, None] * omega + self.phase
        sine, cosine = np.sin(angle), np.cos(angle)
        q = self.offset + self.amplitude * sine
        v = self.amplitude * omega * cosine
        a = -self.amplitude * omega**2 * sine
        return q, v, a

    def describe(self) -> dict[str, Any]:
        return {"kind": "sinusoid"}


@dataclass(frozen=True, eq=False)
class FunctionReference(Reference):
    """A user trajectory: ``function(times)`` returns (q_d, q̇_d, q̈_d), each ``(T, n)``.

    The caller owns the exactness of the derivatives; :func:`check_derivatives` tests them.
    """

    joints: int
    function: Callable[[np.ndarray], Trajectory]

    @property
    def n(self) -> int:
        return self.joints

    def evaluate(self, times: np.ndarray) -> Trajectory:
        q, v, a = self.function(times)
        shape = (times.shape[0], self.n)
        for name, array in (("q_d", q), ("qd_d", v), ("qdd_d", a)):
            if np.shape(array) != shape:
                raise ConfigError(f"{name} has shape {np.shape(array)}, expected {shape}")
        return np.asarray(q, float), np.asarray(v, float), np.asarray(a, float)

    def describe(self) -> dict[str, Any]:
        return {"kind": "python", "function": qualified_name(self.function)}


def check_derivatives(reference: Reference, times: np.ndarray, step: float = 1e-6) -> float:
    """Largest |central difference - stated derivative| over ``times`` (q̇_d and q̈_d)."""
    q_plus, v_plus, _ = reference.evaluate(times + step)
    q_minus, v_minus, _ = reference.evaluate(times - step)
    _, v, a = reference.evaluate(times)
    return float(
        max(
            np.abs((q_plus - q_minus) / (2 * step) - v).max(),
            np.abs((v_plus - v_minus) / (2 * step) - a).max(),
        )
    )
