"""One simulation's stages and buffers, as :func:`~pdrbf_pin.simulation.simulate` builds them
and either loop runs them (:mod:`~pdrbf_pin.engine.compiled`, the whole loop in compiled
code; :mod:`~pdrbf_pin.engine.python_loop`, for laws written in Python).

The stages of a sample, in order: sensor → delay → law (its model requests, torque, signals)
→ actuator (saturation) → logger / metrics stream → law update → plant sub-steps → monitor
(divergence).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .. import integrators
from ..controllers.base import Controller, ProgrammedController
from ..metrics import MetricsStream
from ..plant import PlantBatch
from ..references import Reference
from ..sensing import Sensors
from .settings import SimulationSettings

#: The least number of progress calls over a run that reports its progress (a bar that moves).
PROGRESS_UPDATES = 50


@dataclass
class Logs:
    """The full log of B runs at the control rate: each ``(B, K, ...)``, NaN after a run's
    last sample.

    Attributes:
        q, v: Plant positions [rad] and velocities [rad/s].
        tau: The controller's torque [N·m]; ``applied``: what the plant received (with
            saturation; else ``None``).
        signals: The law's signals by name (the loop that runs fills it).
    """

    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    applied: np.ndarray | None
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def empty(cls, batch: int, count: int, n: int, saturation: bool) -> Logs:
        q = np.full((batch, count, n), np.nan)
        applied = np.full_like(q, np.nan) if saturation else None
        return cls(q, np.full_like(q, np.nan), np.full_like(q, np.nan), applied)


@dataclass
class Run:
    """Everything the loops share (see the module docstring); arrays are written in place.

    Attributes:
        settings: Timing (with the plant step resolved), integrator, divergence, delay.
        controller: The law, set up for the B runs with the engine's control period.
        plants: The B plants' compiled (or numpy) step, one batch per plant phase (see
            :mod:`pdrbf_pin.events`; one without events); ``phase``: the phase of each
            control sample ``(K,)`` int64, whose batch steps the plant from that sample on.
        sensors: What the law measures (``None``: the true state).
        reference: The desired trajectory; ``times`` [s] ``(K,)`` and ``q_d``, ``v_d``,
            ``a_d`` ``(K, n)`` its samples.
        disturbance: τ_dist at every plant sub-step [N·m] ``(N·m + 1, n)``;
            ``has_disturbance``: whether any is non-zero.
        q, v: The plants' state [rad], [rad/s] ``(B, n)``; ``applied``: the saturated torque.
        saturation: Whether the actuators clip to ``limits`` [N·m] ``(B, n)``.
        logs: The full log, or ``None`` (metrics only, into ``stream``).
        last, adaptation: Each run's last sample and adaptation count ``(B,)``;
            ``reasons``: why a run diverged (``None``: it did not).
        threads: Threads the loop may use (results do not depend on it).
        stages: A continuous-time law's reference at every integrator stage (see
            :func:`stage_reference`); ``None`` for a discrete-time law.
        progress: Called with the number of control samples just simulated (of every run
            at once) as the run advances, about :data:`PROGRESS_UPDATES` times over it (with
            noisy sensors, the compiled loop's once per block of noise); ``None``: never.
    """

    settings: SimulationSettings
    controller: Controller
    plants: tuple[PlantBatch, ...]
    phase: np.ndarray
    sensors: Sensors | None
    reference: Reference
    times: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    disturbance: np.ndarray
    has_disturbance: bool
    q: np.ndarray
    v: np.ndarray
    applied: np.ndarray
    saturation: bool
    limits: np.ndarray
    logs: Logs | None
    stream: MetricsStream | None
    last: np.ndarray
    adaptation: np.ndarray
    reasons: list[str | None]
    threads: int
    stages: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    progress: Callable[[int], None] | None = None

    @property
    def plant(self) -> PlantBatch:
        """The first phase's plants (all phases take the same path: compiled or numpy)."""
        return self.plants[0]

    @property
    def batch(self) -> int:
        return int(self.q.shape[0])

    @property
    def n(self) -> int:
        return int(self.q.shape[1])

    @property
    def count(self) -> int:
        """K = N + 1 samples."""
        return int(self.times.shape[0])


def stage_reference(
    reference: Reference, times: np.ndarray, substeps: int, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q_d, q̇_d, q̈_d) at every stage time of every plant step, each ``(N·m·S, n)`` for N
    samples, m sub-steps of h [s] and the S = ``len(integrators.STAGE_NODES)`` stage times of
    a step: row ``(k·m + sub)·S + node`` is at t_k + sub·h + STAGE_NODES[node]·h [s], where
    both loops evaluate a continuous-time law (the same rows, so the same bits)."""
    starts = times[:-1, None] + np.arange(substeps)[None, :] * h  # (N, m)
    nodes = np.asarray(integrators.STAGE_NODES) * h
    q_d, v_d, a_d = reference.evaluate((starts[:, :, None] + nodes).ravel())
    return q_d, v_d, a_d


def divergence_reason(speed: float, max_speed: float) -> str:
    """Why a run stopped, from its speed after the step (+inf: a non-finite state)."""
    if math.isfinite(speed):
        return f"|q̇| = {speed:.3g} rad/s exceeds max_speed {max_speed:g} rad/s"
    return "the state is not finite"


def why_not_compiled(run: Run) -> str | None:
    """Why the compiled loop cannot run ``run`` (``None``: it can)."""
    if not run.plant.native:
        return "the plant step is the numpy fallback (see pdrbf_pin.plant.native_status())"
    if not isinstance(run.controller, ProgrammedController):
        return f"{type(run.controller).__name__} is a Python law (it runs in the Python loop)"
    overridden = _overridden_outside_the_toolkit(type(run.controller))
    if overridden:
        return f"{type(run.controller).__name__} overrides {', '.join(overridden)} in Python"
    return run.controller.python_only()


#: The sample's methods a built-in law's adapter may not have replaced by a user's subclass
#: for the compiled loop to run it (it runs the law's kernels, not these methods).
_SAMPLE_METHODS = (
    "compute",
    "commit",
    "step",
    "_torque_batch",
    "_adapt_batch",
    "_torque",
    "evaluate",
    "evaluate_batch",
)


def _overridden_outside_the_toolkit(cls: type) -> list[str]:
    """The sample methods of ``cls`` defined by a class outside ``pdrbf_pin``."""
    names = []
    for name in _SAMPLE_METHODS:
        owner = next((klass for klass in cls.__mro__ if name in vars(klass)), None)
        if owner is not None and not owner.__module__.startswith("pdrbf_pin."):
            names.append(name)
    return names
