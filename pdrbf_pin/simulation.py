"""Closed-loop simulation: a discrete-time controller on a continuous plant.

Timing. The controller is sampled at t_k = k·T_c, k = 0 … N (N = duration / T_c); its torque
is held (zero-order hold) over the plant's sub-steps of h = T_c / m. A learning controller
adapts once per sample (:meth:`Controller.commit`, after that sample's signals are logged), never
inside an integrator stage.

Plant. q̈ = ABA(q, q̇, τ + τ_dist - B q̇) of the *plant* model (which may differ from the
controller's nominal model), integrated by classical RK4 (default) or semi-implicit Euler.
A disturbance torque is evaluated at the start of each plant sub-step and held over it.

Delay. With ``delay_samples = k``, the controller at sample i sees the state measured at
sample i - k (the initial state before that): a sensor-to-actuator delay of k·T_c.

Divergence. A run stops when the state is not finite or ‖q̇‖∞ exceeds ``max_speed``; the
result is kept up to that sample and marked diverged, with the time and the reason.

Batches. B runs, each with its own plant, advance in lock-step: the controller's law runs on
``(B, n)`` arrays (or per run on copies, for a law written per run), the plant step is one
compiled call into Pinocchio for the whole batch (:mod:`pdrbf_pin.plant`). A single run is a
batch of one. A diverged run is frozen at rest and no longer integrated; the others go on.

Determinism. Same inputs, same bits, for any batch size and thread count: each run's
arithmetic is independent of the others' and of the order the threads take them.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from . import integrators
from .controllers.base import ContinuousController, Controller, ProgrammedController
from .errors import ResultsError, SimulationError
from .metrics import Metrics, MetricsStream, compute_metrics
from .model import ArmModel
from .plant import DEFAULT_FRICTION_VELOCITY, PlantBatch
from .references import Reference
from .sensing import Sensing, Sensors

#: Relative slack when checking that the control period is a multiple of the plant step.
PERIOD_TOLERANCE = 1e-9


@dataclass(frozen=True)
class SimulationSettings:
    """Timing and safety settings of a run.

    Attributes:
        duration: Simulated time T [s].
        control_period: T_c [s] between controller samples.
        plant_step: h [s] of the integrator; T_c must be a whole multiple of it.
            ``None`` means h = T_c.
        integrator: A name of :data:`pdrbf_pin.integrators.INTEGRATORS`.
        max_speed: Divergence bound on ‖q̇‖∞ [rad/s].
        delay_samples: Sensor-to-actuator delay, in control samples (≥ 0).
    """

    duration: float
    control_period: float = 1e-3
    plant_step: float | None = None
    integrator: str = integrators.DEFAULT
    max_speed: float = 100.0
    delay_samples: int = 0

    def __post_init__(self) -> None:
        for name in ("duration", "control_period", "max_speed"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise SimulationError(f"expected a positive number, got {value!r}", field=name)
        if self.plant_step is not None and not (
            math.isfinite(self.plant_step) and self.plant_step > 0
        ):
            raise SimulationError(
                f"expected a positive number, got {self.plant_step!r}", field="plant_step"
            )
        ratio = self.control_period / self.step
        if abs(ratio - round(ratio)) > PERIOD_TOLERANCE * ratio or round(ratio) < 1:
            raise SimulationError(
                f"control_period {self.control_period:g} s is not a whole multiple of "
                f"plant_step {self.step:g} s",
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
    def step(self) -> float:
        """Plant integration step h [s]."""
        return self.control_period if self.plant_step is None else self.plant_step

    @property
    def substeps(self) -> int:
        """Plant steps per control period, m."""
        return round(self.control_period / self.step)

    @property
    def samples(self) -> int:
        """Control periods in the run, N (the log holds N + 1 samples)."""
        return round(self.duration / self.control_period)


@dataclass(frozen=True)
class Actuators:
    """The joints' actuators and friction, beyond the rigid-body dynamics.

    Attributes:
        saturation: Clip the torque the plant receives to the effort limits (the controller's
            demanded torque and the applied one are both logged).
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

    saturation: bool = False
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
        urdf = np.array(plant.model.effortLimit, dtype=float)
        return np.where(np.isfinite(urdf) & (urdf > 0.0), urdf, np.inf)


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


@dataclass
class RunResult:
    """One run's time series at the control rate, ``(K, ...)`` with K = N + 1 samples (fewer if
    diverged): the single-run view of a :class:`SimulationResult`.

    Attributes:
        t: Sample times [s], ``(K,)``.
        q, v: Plant joint positions [rad] and velocities [rad/s], ``(K, n)``.
        q_d, v_d, a_d: Reference at the samples, ``(K, n)``.
        tau: Controller torque [N·m] held from each sample, ``(K, n)``.
        disturbance: τ_dist at the samples [N·m], ``(K, n)``.
        tau_applied: The torque the plant received, clipped to ``effort_limit`` [N·m],
            ``(K, n)``; ``None`` without saturation (it is then ``tau``).
        effort_limit: The plant's effort limits [N·m] ``(n,)`` (+inf: none), when known.
        signals: Controller internals (``tau_pd``, ``tau_g``, ``tau_nn``, ``weights``), each
            ``(K, ...)``.
        controller: Controller name; ``plant``: plant description.
        diverged: Whether the run stopped early; ``diverged_at`` [s] and ``reason`` say why.
        adaptation_steps: Learning-law updates performed (one per sample).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    tau: np.ndarray
    disturbance: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    tau_applied: np.ndarray | None = None
    effort_limit: np.ndarray | None = None
    controller: str = ""
    plant: str = ""
    duration: float = 0.0
    diverged: bool = False
    diverged_at: float | None = None
    reason: str | None = None
    adaptation_steps: int = 0

    @property
    def error(self) -> np.ndarray:
        """e = q_d - q [rad], ``(K, n)``."""
        return self.q_d - self.q

    @property
    def n(self) -> int:
        return int(self.q.shape[1])

    # -- export -------------------------------------------------------------------------

    _SERIES = ("t", "q", "v", "q_d", "v_d", "a_d", "tau", "disturbance")

    def to_npz(self, path: str | Path) -> Path:
        """Save every series and the run's status as a compressed ``.npz`` (atomically)."""
        import io

        from ._io import atomic_write_bytes

        arrays = {name: getattr(self, name) for name in self._SERIES}
        arrays.update({f"signal_{name}": value for name, value in self.signals.items()})
        for name in ("tau_applied", "effort_limit"):
            value = getattr(self, name)
            if value is not None:
                arrays[name] = value
        meta = {
            "controller": self.controller,
            "plant": self.plant,
            "duration": self.duration,
            "diverged": self.diverged,
            "diverged_at": self.diverged_at,
            "reason": self.reason,
            "adaptation_steps": self.adaptation_steps,
        }
        import json

        arrays["meta"] = np.array(json.dumps(meta))
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return atomic_write_bytes(path, buffer.getvalue())

    @classmethod
    def from_npz(cls, path: str | Path) -> RunResult:
        """Load a result written by :meth:`to_npz`."""
        import json

        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except FileNotFoundError:
            raise ResultsError("file not found", source=path) from None
        except (OSError, ValueError) as exc:
            raise ResultsError(f"not a trajectory file ({exc})", source=path) from None
        missing = [name for name in (*cls._SERIES, "meta") if name not in arrays]
        if missing:
            raise ResultsError(f"missing series {missing}", source=path)
        meta = json.loads(str(arrays.pop("meta")))
        signals = {
            name[len("signal_") :]: arrays.pop(name)
            for name in list(arrays)
            if name.startswith("signal_")
        }
        return cls(
            **{name: arrays[name] for name in cls._SERIES},
            signals=signals,
            tau_applied=arrays.get("tau_applied"),
            effort_limit=arrays.get("effort_limit"),
            **meta,
        )

    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (``q_1``, ``tau_nn_2``, ``weights_1_3``, ...), each ``(K,)``."""
        columns: dict[str, np.ndarray] = {"t": self.t}
        named = {name: getattr(self, name) for name in self._SERIES if name != "t"}
        if self.tau_applied is not None:
            named["tau_applied"] = self.tau_applied
        named["error"] = self.error
        named.update(self.signals)
        for name, series in named.items():
            flat = series.reshape(series.shape[0], -1)
            indices = np.ndindex(*series.shape[1:])
            for column, index in zip(flat.T, indices, strict=True):
                suffix = "_".join(str(i + 1) for i in index)
                columns[f"{name}_{suffix}"] = column
        return columns

    def to_csv(self, path: str | Path) -> Path:
        """Save :meth:`columns` as CSV (atomically)."""
        from ._io import atomic_write_text

        columns = self.columns()
        header = ",".join(columns)
        table = np.column_stack(list(columns.values()))
        lines = [header, *(",".join(f"{value:.17g}" for value in row) for row in table)]
        return atomic_write_text(path, "\n".join(lines) + "\n")

    def to_pandas(self) -> Any:
        """:meth:`columns` as a ``pandas.DataFrame`` indexed by time (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ResultsError(
                "pandas is not installed; install it with `pip install pandas`"
            ) from None
        columns = self.columns()
        return pd.DataFrame(columns).set_index("t")

    def plot(self, joints: list[int] | None = None) -> Any:
        """A matplotlib figure of q vs q_d, the error and the torque per joint."""
        from .plots import plot_result

        return plot_result(self, joints)


@dataclass
class SimulationResult:
    """B runs in lock-step, at the control rate: the result of :func:`simulate`.

    ``result[i]`` (or :meth:`run`) is run i's :class:`RunResult`. Trajectories are kept with
    ``log="full"``; with ``log="metrics"`` only the streamed :attr:`streamed_metrics` are.

    Attributes:
        t: Sample times [s], ``(K,)``.
        q_d, v_d, a_d: Reference at the samples, ``(K, n)``; ``disturbance``: τ_dist, ``(K, n)``.
        q, v, tau: Per run, ``(B, K, n)`` [rad], [rad/s], [N·m]; NaN after a run's last sample.
            ``None`` with ``log="metrics"``.
        signals: Controller internals per run, each ``(B, K, ...)`` (empty with metrics only).
        last: Index of each run's last sample, ``(B,)`` (K - 1 unless it diverged).
        reasons: Why each run diverged (``None``: it did not).
        adaptation_steps: Learning-law updates performed per run, ``(B,)``.
        controller: Controller name; ``plants``: each run's plant description.
        streamed_metrics: Per run, the indices accumulated during the run (``log="metrics"``).
        native: Whether the compiled plant step ran; ``threads``: its thread count.
    """

    t: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    disturbance: np.ndarray
    q: np.ndarray | None
    v: np.ndarray | None
    tau: np.ndarray | None
    signals: dict[str, np.ndarray]
    last: np.ndarray
    reasons: list[str | None]
    adaptation_steps: np.ndarray
    controller: str
    plants: tuple[str, ...]
    duration: float
    streamed_metrics: list[Metrics] | None = None
    native: bool = False
    threads: int = 1
    tau_applied: np.ndarray | None = None
    effort_limit: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.last.shape[0])

    def __getitem__(self, index: int) -> RunResult:
        return self.run(index)

    def __iter__(self) -> Iterator[RunResult]:
        return (self.run(index) for index in range(len(self)))

    @property
    def diverged(self) -> np.ndarray:
        """Whether each run diverged, ``(B,)``."""
        return np.array([reason is not None for reason in self.reasons])

    def run(self, index: int) -> RunResult:
        """Run ``index`` as a :class:`RunResult` (for metrics, plots, export)."""
        if self.q is None or self.v is None or self.tau is None:
            raise ResultsError(
                "this result kept only its metrics (log='metrics'); simulate with "
                "log='full' for trajectories"
            )
        if not -len(self) <= index < len(self):
            raise IndexError(f"run {index} of {len(self)}")
        index %= len(self)
        count = int(self.last[index]) + 1
        reason = self.reasons[index]
        return RunResult(
            t=self.t[:count],
            q=self.q[index, :count],
            v=self.v[index, :count],
            q_d=self.q_d[:count],
            v_d=self.v_d[:count],
            a_d=self.a_d[:count],
            tau=self.tau[index, :count],
            disturbance=self.disturbance[:count],
            signals={name: log[index, :count] for name, log in self.signals.items()},
            tau_applied=None if self.tau_applied is None else self.tau_applied[index, :count],
            effort_limit=None if self.effort_limit is None else self.effort_limit[index],
            controller=self.controller,
            plant=self.plants[index],
            duration=self.duration,
            diverged=reason is not None,
            diverged_at=float(self.t[count - 1]) if reason is not None else None,
            reason=reason,
            adaptation_steps=int(self.adaptation_steps[index]),
        )

    def metrics(
        self, *, aggregation: str = "sum", step_instants: np.ndarray | None = None
    ) -> list[Metrics]:
        """Each run's indices: the streamed ones, or computed from the kept trajectories."""
        if self.streamed_metrics is not None:
            if self.streamed_metrics and self.streamed_metrics[0].aggregate.aggregation != (
                aggregation
            ):
                raise ResultsError(
                    f"the metrics were streamed with aggregation "
                    f"{self.streamed_metrics[0].aggregate.aggregation!r}, not {aggregation!r}"
                )
            return list(self.streamed_metrics)
        return [
            compute_metrics(run, aggregation=aggregation, step_instants=step_instants)
            for run in self
        ]


def _initial_state(values: np.ndarray | None, batch: int, n: int, name: str) -> np.ndarray:
    """Each run's initial state ``(B, n)`` from ``(n,)`` (shared) or ``(B, n)`` (per run)."""
    if values is None:
        return np.zeros((batch, n))
    array = np.asarray(values, dtype=float)
    if array.shape not in ((n,), (batch, n)) or not np.all(np.isfinite(array)):
        shape = f"({n},) or ({batch}, {n})" if batch > 1 else f"({n},)"
        raise SimulationError(
            f"expected {shape} finite values, got shape {array.shape}: {array.tolist()}",
            field=name,
        )
    return np.broadcast_to(array, (batch, n)).copy()  # C order, writable, the caller's kept


LOG_LEVELS = ("full", "metrics")


@njit(cache=True)
def _log_sample(k: int, sources: tuple[np.ndarray, ...], logs: tuple[np.ndarray, ...]) -> None:
    """logs[i][:, k] = sources[i] for each pair: sources (B, m_i), logs (B, K, m_i)."""
    for i in range(len(sources)):
        source, log = sources[i], logs[i]
        for b in range(source.shape[0]):
            for j in range(source.shape[1]):
                log[b, k, j] = source[b, j]


def _log_sample_numpy(
    k: int, sources: tuple[np.ndarray, ...], logs: tuple[np.ndarray, ...]
) -> None:
    """:func:`_log_sample` for signals the kernel does not take (not float64)."""
    for source, log in zip(sources, logs, strict=True):
        log[:, k] = source


def _flat_log(log: np.ndarray) -> np.ndarray:
    """A (B, K, ...) log as a (B, K, m) view."""
    return log.reshape(log.shape[0], log.shape[1], -1)


class _ContinuousPlant:
    """[q, q̇, z] of B runs advanced together: the law is evaluated at every integrator stage.

    Used for a :class:`ContinuousController`, whose state z is integrated with the plant.
    """

    def __init__(
        self,
        plant: PlantBatch,
        controller: ContinuousController,
        reference: Reference,
        h: float,
        integrator: str,
        limits: np.ndarray | None = None,
    ):
        self.plant, self.controller, self.reference = plant, controller, reference
        self.limits = limits  # effort limits [N·m] (B, n) when the actuators saturate
        self.h, self.integrator = h, integrator
        self._acceleration = np.zeros((plant.batch, plant.n))

    def _slopes(
        self, disturbance: np.ndarray, alive: np.ndarray, x: tuple[np.ndarray, ...]
    ) -> tuple[np.ndarray, ...]:
        q, v, z = (np.ascontiguousarray(part) for part in x[:3])
        q_d, v_d, a_d = self.reference.at(float(x[3]))
        tau, z_dot = self.controller.evaluate_batch(q, v, q_d, v_d, a_d, z)
        if self.limits is not None:
            tau = np.clip(tau, -self.limits, self.limits)
        acceleration = np.zeros_like(v)
        effort = np.ascontiguousarray(tau + disturbance)
        self.plant.accelerations(q, v, effort, alive, acceleration)
        return v, acceleration, z_dot, np.array(1.0)

    def advance(
        self,
        t: float,
        q: np.ndarray,
        v: np.ndarray,
        disturbance: np.ndarray,
        alive: np.ndarray,
        speed: np.ndarray,
    ) -> None:
        """One plant step from time t [s]: q, q̇ and the controller's z in place; ``speed`` out."""
        z = self.controller.batch_state
        integrate = integrators.integrator(self.integrator).step
        new = integrate(
            lambda x: self._slopes(disturbance, alive, x), (q, v, z, np.array(t)), self.h
        )
        for target, value in zip((q, v, z), new[:3], strict=True):
            target[alive] = value[alive]
        self.controller.store_state()
        finite = np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1)
        finite &= np.isfinite(z).all(axis=1)
        with np.errstate(invalid="ignore"):
            fastest = np.abs(v).max(axis=1)
        np.copyto(speed, np.where(finite, fastest, np.inf), where=alive)


def _divergence_reason(speed: float, max_speed: float) -> str:
    """Why a run stopped, from its speed after the step (+inf: a non-finite state)."""
    if math.isfinite(speed):
        return f"|q̇| = {speed:.3g} rad/s exceeds max_speed {max_speed:g} rad/s"
    return "the state is not finite"


def _why_not_compiled(
    controller: Controller,
    dynamics: PlantBatch,
    sensors: Sensors | None,
    stepper: object,
) -> str | None:
    """Why the compiled loop cannot run this simulation (``None``: it can)."""
    if not dynamics.native:
        return "the plant step is the numpy fallback (see pdrbf_pin.plant.native_status())"
    if stepper is not None:
        return "a continuous-time law is integrated with the plant"
    if not isinstance(controller, ProgrammedController):
        return f"{type(controller).__name__} is a Python law (it runs in the Python loop)"
    return controller.python_only()


#: The sensors' parameters of ideal sensing (not read: the compiled loop skips the sensors).
_IDEAL_SENSOR = (False, -1.0, np.zeros(0), np.zeros(0), False, -1.0, 1.0)


def _sensor_blocks(
    sensors: Sensors | None, count: int, batch: int, n: int
) -> Iterator[tuple[int, int, tuple[Any, ...]]]:
    """(first, stop, the compiled loop's sensing arguments) of each block of samples: one
    block of all ``count`` samples for ideal sensors, else one per block of noise (drawn
    when its block starts, as the Python loop draws it)."""
    if sensors is None:
        unused = np.zeros((batch, n))
        yield 0, count, (False, 0, np.zeros((batch, 1, 2, n)), _IDEAL_SENSOR, *(unused,) * 4)
        return
    size = sensors.block
    for first in range(0, count, size):
        noise = sensors.noise_block(first // size)
        yield first, min(first + size, count), (True, first, noise, *sensors.kernel_arguments())


def _run_compiled(
    controller: ProgrammedController,
    dynamics: PlantBatch,
    reference: tuple[np.ndarray, ...],
    disturbance: np.ndarray,
    state: tuple[np.ndarray, np.ndarray, np.ndarray],
    actuators: tuple[bool, np.ndarray],
    settings: SimulationSettings,
    logs: tuple[Any, ...] | None,
    stream: MetricsStream | None,
    outcome: tuple[np.ndarray, np.ndarray, list[str | None]],
    threads: int,
    sensors: Sensors | None,
) -> None:
    """Every sample of every run in one call of :func:`pdrbf_pin.engine.compiled.run` (one
    per block of noise samples with noisy sensors: the noise is numpy's, drawn per run as in
    the Python loop); fills the logs (and their signals) or the stream, and the outcome, in
    place."""
    from . import _native
    from .engine import compiled as compiled_loop

    law = controller.program_in_use
    batch, n = state[0].shape
    entry = _native.ENTRY_POINTS
    model = controller.nominal_rows
    count = reference[0].shape[0]
    full = logs is not None
    if full:
        q_log, v_log, tau_log, applied_log, signal_logs = logs  # type: ignore[misc]
        signal_log = np.full((batch, count, law.signal_width), np.nan)
    else:
        q_log = v_log = tau_log = np.zeros((batch, 0, n))
        applied_log, signal_log = None, np.zeros((batch, 0, law.signal_width))
    metrics = stream or MetricsStream(reference[3][:1], reference[0][:1], state[0], batch, None)
    delay = settings.delay_samples
    last, adaptation, reasons = outcome
    speed_at = np.full(batch, -1.0)  # the speed that stopped a run; < 0: none did
    arguments = (
        (
            entry["plant_step_row"],
            dynamics.address,
            integrators.integrator(settings.integrator).code,
            float(settings.step),
            settings.substeps,
            float(settings.max_speed),
        ),
        (
            entry["gravity_row"],
            entry["inverse_dynamics_row"],
            entry["regressor_row"],
            0 if model is None else model.address,
        ),
        (
            law.kind,
            law.ints,
            law.reals,
            controller.memory,
            float(settings.control_period),
            law.signal_width,
            law.requests,
        ),
        tuple(np.ascontiguousarray(part, dtype=float) for part in reference),
        np.ascontiguousarray(disturbance, dtype=float),
        disturbance.shape[0] > 0,
        (state[0], state[1], np.zeros((batch, n)), state[2]),
        (actuators[0], np.ascontiguousarray(actuators[1], dtype=float)),
        (delay, np.zeros((batch, delay + 1, n)), np.zeros((batch, delay + 1, n))),
        None,  # the sensors, per block below
        (
            full,
            q_log,
            v_log,
            tau_log,
            np.zeros((batch, 0, n)) if applied_log is None else applied_log,
            signal_log,
        ),
        (not full, np.arange(batch, dtype=np.int64).reshape(batch, 1), metrics.kernel_state()),
        (last, adaptation, speed_at),
    )
    for first, stop, sensing in _sensor_blocks(sensors, count, batch, n):
        parts = (*arguments[:9], sensing, *arguments[10:])
        compiled_loop.run(batch, threads, first, stop, parts)
    for b in np.flatnonzero(speed_at >= 0.0).tolist():
        reasons[b] = _divergence_reason(float(speed_at[b]), settings.max_speed)
    if full:
        signal_logs.update(law.views(signal_log))


def simulate(
    plant: ArmModel | Sequence[ArmModel],
    controller: Controller,
    reference: Reference,
    settings: SimulationSettings,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: Disturbance | None = None,
    name: str | None = None,
    log: str = "full",
    aggregation: str = "sum",
    step_instants: np.ndarray | None = None,
    threads: int = 1,
    native: bool | None = None,
    actuators: Actuators | None = None,
    sensing: Sensing | None = None,
    sensing_seeds: Sequence[int | np.random.SeedSequence] | None = None,
    compiled: bool | None = None,
) -> SimulationResult:
    """Run ``controller`` on one plant or on B plants in lock-step, tracking ``reference``.

    A single run is a batch of one: ``simulate(arm, ...)[0]`` is its :class:`RunResult`.

    Args:
        plant: The "real" arm being integrated, or one arm per run (same joint count).
        controller: Its law is run for every run (batched, or per run on copies); it is set
            up for the batch (:meth:`Controller.start`) before the run.
        reference: Desired trajectory (``reference.n`` must equal the plants' n), shared.
        settings: Timing, integrator, divergence bound, delay.
        q0, v0: Initial state [rad], [rad/s]: ``(n,)`` shared, or ``(B, n)`` one per run
            (e.g. a round-off ensemble, :mod:`pdrbf_pin.roundoff`); default zero (at rest).
        disturbance: Torque added at the plant input, shared.
        name: Controller label in the result (default ``controller.kind``).
        log: ``"full"`` keeps every signal of every run; ``"metrics"`` keeps only the
            indices, accumulated during the run (memory independent of the duration).
        aggregation: For ``log="metrics"``: see :func:`~pdrbf_pin.metrics.aggregate_indices`.
        step_instants: For ``log="metrics"``: steps for settling time and overshoot
            (default: the reference's own, :meth:`Reference.step_instants`).
        threads: Threads of the compiled plant step (results do not depend on it).
        native: ``False`` forces the numpy fallback of the plant step; default: compiled
            when available (see :mod:`pdrbf_pin.plant`).
        actuators: Saturation and friction (default: :class:`Actuators`: no saturation, the
            URDFs' friction).
        sensing: What the controller measures (:mod:`pdrbf_pin.sensing`); default ideal.
        sensing_seeds: One noise seed per run (default: from ``sensing.seed``).
        compiled: ``None``: the whole loop in compiled code when it can run it (a built-in
            law, the compiled plant step, ideal sensors), else the Python loop; ``False``: the
            Python loop; ``True``: require the compiled loop (SimulationError saying why not).
            Both give the same bits.
    """
    plants = [plant] if isinstance(plant, ArmModel) else list(plant)
    if not plants:
        raise SimulationError("no plant to simulate")
    if log not in LOG_LEVELS:
        raise SimulationError(f"unknown log level {log!r}; expected one of {LOG_LEVELS}")
    batch, n = len(plants), plants[0].n
    if any(arm.n != n for arm in plants) or controller.n != n or reference.n != n:
        counts = sorted({arm.n for arm in plants})
        plant_text = (
            f"the plant has {n} joints" if len(counts) == 1 else f"the plants have {counts} joints"
        )
        raise SimulationError(
            f"{plant_text}, the controller {controller.n}, the reference {reference.n}"
        )
    if threads < 1:
        raise SimulationError(f"expected at least one thread, got {threads}", field="threads")
    continuous = isinstance(controller, ContinuousController)
    if continuous and settings.delay_samples:
        raise SimulationError(
            "a continuous-time controller cannot run with a delay", field="delay_samples"
        )
    actuators = actuators or Actuators()
    sensors = None
    if sensing is not None and not sensing.ideal:
        if continuous:
            raise SimulationError(
                "a continuous-time controller sees the true state: sensing does not apply",
                field="sensing",
            )
        sensors = Sensors(sensing, batch, n, settings.control_period, sensing_seeds)
    start_q = _initial_state(q0, batch, n, "initial.q")
    start_v = _initial_state(v0, batch, n, "initial.v")
    samples, substeps, h = settings.samples, settings.substeps, settings.step
    count = samples + 1
    times = np.arange(count) * settings.control_period
    q_d, v_d, a_d = reference.evaluate(times)
    plant_times = np.arange(samples * substeps + 1) * h
    if disturbance is not None:
        torque_disturbance = disturbance.sample(plant_times, n)
    else:
        torque_disturbance = np.zeros((plant_times.shape[0], n))
    has_disturbance = bool(np.any(torque_disturbance))

    limits = np.array([actuators.limits(arm) for arm in plants])  # (B, n) [N·m]
    saturation = actuators.saturation and bool(np.isfinite(limits).any())
    dynamics = PlantBatch(
        [arm.model for arm in plants],
        np.array([arm.damping for arm in plants]),
        threads=threads,
        native=native,
        friction=np.array([arm.model.friction for arm in plants]) if actuators.friction else None,
        effort_limit=limits if saturation else None,
        friction_velocity=actuators.friction_velocity,
    )
    applied = np.zeros((batch, n))
    controller.start(batch, threads, settings.control_period)
    q, v = start_q, start_v
    full = log == "full"
    stream = (
        MetricsStream(
            times,
            q_d,
            start_q,
            batch,
            reference.step_instants() if step_instants is None else step_instants,
            aggregation,
            limits,
        )
        if not full
        else None
    )
    q_log = v_log = tau_log = np.zeros((batch, 0, n))
    applied_log = None
    signal_logs: dict[str, np.ndarray] = {}
    if full:
        q_log = np.full((batch, count, n), np.nan)
        v_log, tau_log = np.full_like(q_log, np.nan), np.full_like(q_log, np.nan)
        applied_log = np.full_like(q_log, np.nan) if saturation else None
        signal_logs = {
            key: np.full((batch, count, *value.shape[1:]), np.nan)
            for key, value in controller.batch_signals.items()
        }
    delay = settings.delay_samples
    history_q = np.zeros((delay + 1, batch, n))
    history_v = np.zeros((delay + 1, batch, n))
    alive = np.ones(batch, dtype=bool)
    alive_rows = np.arange(batch, dtype=np.int64)
    last = np.full(batch, samples)
    adaptation = np.full(batch, count)
    reasons: list[str | None] = [None] * batch
    frozen: dict[int, tuple[np.ndarray, ...]] = {}  # a diverged run's last sample
    speed = np.zeros(batch)
    max_speed, integrator = settings.max_speed, settings.integrator
    stepper = (
        _ContinuousPlant(
            dynamics, controller, reference, h, integrator, limits if saturation else None
        )
        if isinstance(controller, ContinuousController)
        else None
    )
    compute, commit = controller._torque_batch, controller.commit
    step = dynamics.step
    signal_items = list(controller.batch_signals.items())
    # Per-sample rows as lists: cheaper to index in the loop than the arrays.
    references = list(zip(q_d, v_d, a_d, strict=True))
    windows = [
        torque_disturbance[k * substeps : (k + 1) * substeps] if has_disturbance else None
        for k in range(samples)
    ]
    # The log as 3-d views (B, K, m), written by one kernel call a sample: the signals'
    # current values as 2-d views (B, m) of the controller's arrays.
    if full:
        logged = [tau_log, *(signal_logs[key] for key, _ in signal_items)]
        sources = tuple(value.reshape(batch, -1) for _, value in signal_items)
        if applied_log is not None:
            logged.append(applied_log)
            sources = (*sources, applied)
        series = tuple(_flat_log(log) for log in logged)
        state_series = (_flat_log(q_log), _flat_log(v_log))
        uniform = all(value.dtype == np.float64 and value.flags.c_contiguous for value in sources)
        log_signals = _log_sample if uniform else _log_sample_numpy

    why_not = _why_not_compiled(controller, dynamics, sensors, stepper)
    if compiled and why_not is not None:
        raise SimulationError(f"the compiled loop cannot run this: {why_not}", field="compiled")
    if compiled is not False and why_not is None:
        _run_compiled(
            controller,  # type: ignore[arg-type]
            dynamics,
            (q_d, v_d, a_d, times),
            torque_disturbance if has_disturbance else np.zeros((0, n)),
            (q, v, applied),
            (saturation, limits),
            settings,
            (q_log, v_log, tau_log, applied_log, signal_logs) if full else None,
            stream,
            (last, adaptation, reasons),
            threads,
            sensors,
        )

    for k in range(count if why_not is not None or compiled is False else 0):
        if full:
            _log_sample(k, (q, v), state_series)
        measured_q, measured_v = (q, v) if sensors is None else sensors.measure(k, q, v)
        if delay:
            slot = k % (delay + 1)
            history_q[slot], history_v[slot] = measured_q, measured_v
            seen = (k - delay) % (delay + 1) if k >= delay else 0
            tau = compute(history_q[seen], history_v[seen], *references[k])
        else:
            tau = compute(measured_q, measured_v, *references[k])
        received = tau
        if saturation:  # the actuators: what the plant receives
            received = np.clip(tau, -limits, limits, out=applied)
        if full:
            log_signals(k, (tau, *sources), series)
        else:
            stream.add(k, q, tau, alive_rows)  # type: ignore[union-attr]
        commit()
        if k == samples:
            break
        window = windows[k]
        if stepper is not None:
            zero = np.zeros(n)
            for sub in range(substeps):
                pushed = zero if window is None else window[sub]
                stepper.advance(float(times[k]) + sub * h, q, v, pushed, alive, speed)
            fast = int(np.count_nonzero(alive & (speed > max_speed)))
        else:
            fast = step(q, v, received, window, h, substeps, integrator, alive, speed, max_speed)
        if fast:  # +inf when the state is not finite
            for b in np.flatnonzero(alive & (speed > max_speed)).tolist():
                reasons[b] = _divergence_reason(float(speed[b]), max_speed)
                last[b], adaptation[b] = k + 1, k + 1
                alive[b] = False
                frozen[b] = (
                    q[b].copy(),
                    v[b].copy(),
                    np.array(tau[b]),
                    np.array(received[b]),
                    *(np.array(value[b]) for _, value in signal_items),
                )
                if stream is not None:
                    stream.add(k + 1, q, tau, np.array([b], dtype=np.int64))
                # No more dynamics for a diverged run: held at rest so its law stays finite.
                q[b], v[b], speed[b] = 0.0, 0.0, 0.0
            alive_rows = np.flatnonzero(alive).astype(np.int64)
            if not alive.any():
                break

    if full:
        for b, values in frozen.items():
            row = int(last[b])
            q_log[b, row], v_log[b, row], tau_log[b, row] = values[:3]
            if applied_log is not None:
                applied_log[b, row] = values[3]
            for (key, _), value in zip(signal_items, values[4:], strict=True):
                signal_logs[key][b, row] = value
            extra = () if applied_log is None else (applied_log,)
            for array in (q_log, v_log, tau_log, *extra, *signal_logs.values()):
                array[b, row + 1 :] = np.nan
    return SimulationResult(
        t=times,
        q_d=q_d,
        v_d=v_d,
        a_d=a_d,
        disturbance=torque_disturbance[::substeps][:count],
        q=q_log if full else None,
        v=v_log if full else None,
        tau=tau_log if full else None,
        signals=signal_logs if full else {},
        last=last,
        reasons=reasons,
        adaptation_steps=adaptation,
        controller=name or controller.kind,
        plants=tuple(arm.name for arm in plants),
        duration=settings.duration,
        streamed_metrics=stream.finish(last, reasons) if stream is not None else None,
        native=dynamics.native,
        threads=threads,
        tau_applied=applied_log if full else None,
        effort_limit=limits,
    )


# ------------------------------------------------------------------- stiff joints: the step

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
    plant: ArmModel,
    settings: SimulationSettings,
    plant_step: float | str | None,
    actuators: Actuators | None = None,
    q0: np.ndarray | None = None,
) -> tuple[SimulationSettings, str]:
    """``settings`` with its plant step resolved, and a line saying which and why.

    ``plant_step = "auto"``: the largest h = T_c / m (m whole) with h·λ ≤ AUTO_MARGIN × the
    integrator's bound, λ the plant's stiffest damping pole. A given step (or ``None``: T_c)
    is kept if h·λ is within the bound, else a :class:`SimulationError` names the joint and
    a step that works, before anything runs.
    """
    pole = damping_pole(plant, actuators, q0)
    bound = integrators.integrator(settings.integrator).stability_limit
    period = settings.control_period
    why = (
        f"the damping pole of joint {pole.joint!r}, λ = {pole.rate:.3g} 1/s"
        if pole.rate > 0.0
        else "no joint damping or friction"
    )
    if plant_step == "auto":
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
    resolved = replace(settings, plant_step=plant_step if isinstance(plant_step, float) else None)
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
