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

Determinism. Same inputs, same bits: no randomness and no threads in the loop.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import _kernels
from .controllers.base import ContinuousController, Controller
from .errors import ResultsError, SimulationError
from .model import ArmModel
from .references import Reference

INTEGRATORS = ("rk4", "semi_implicit_euler")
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
        integrator: ``"rk4"`` or ``"semi_implicit_euler"``.
        max_speed: Divergence bound on ‖q̇‖∞ [rad/s].
        delay_samples: Sensor-to-actuator delay, in control samples (≥ 0).
    """

    duration: float
    control_period: float = 1e-3
    plant_step: float | None = None
    integrator: str = "rk4"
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
        if self.integrator not in INTEGRATORS:
            raise SimulationError(
                f"unknown integrator {self.integrator!r}; expected one of {INTEGRATORS}",
                field="integrator",
            )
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
class SimulationResult:
    """Time series at the control rate, ``(K, ...)`` with K = N + 1 samples (fewer if diverged).

    Attributes:
        t: Sample times [s], ``(K,)``.
        q, v: Plant joint positions [rad] and velocities [rad/s], ``(K, n)``.
        q_d, v_d, a_d: Reference at the samples, ``(K, n)``.
        tau: Controller torque [N·m] held from each sample, ``(K, n)``.
        disturbance: τ_dist at the samples [N·m], ``(K, n)``.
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
    def from_npz(cls, path: str | Path) -> SimulationResult:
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
        return cls(**{name: arrays[name] for name in cls._SERIES}, signals=signals, **meta)

    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (``q_1``, ``tau_nn_2``, ``weights_1_3``, ...), each ``(K,)``."""
        columns: dict[str, np.ndarray] = {"t": self.t}
        named = {name: getattr(self, name) for name in self._SERIES if name != "t"}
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


def _initial_state(values: np.ndarray | None, n: int, name: str) -> np.ndarray:
    if values is None:
        return np.zeros(n)
    array = np.asarray(values, dtype=float).copy()
    if array.shape != (n,) or not np.all(np.isfinite(array)):
        raise SimulationError(f"expected {n} finite values, got {array.tolist()}", field=name)
    return array


class _ContinuousStepper:
    """One plant step of [q, q̇, z] for a continuous-time controller (law at every stage)."""

    def __init__(
        self,
        plant: ArmModel,
        controller: ContinuousController,
        reference: Reference,
        h: float,
        rk4: bool,
    ):
        self.model, self.data, self.damping = plant.model, plant.new_data(), plant.damping
        self.controller, self.reference, self.h, self.rk4 = controller, reference, h, rk4

    def _slopes(
        self, t: float, q: np.ndarray, v: np.ndarray, z: np.ndarray, disturbance: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q_d, v_d, a_d = self.reference.at(t)
        tau, z_dot = self.controller.evaluate(q, v, q_d, v_d, a_d, z)
        a = pin.aba(self.model, self.data, q, v, tau + disturbance - self.damping * v)
        return v, a, z_dot

    def advance(self, t: float, q: np.ndarray, v: np.ndarray, disturbance: np.ndarray) -> float:
        """Advance q, q̇ (in place) and the controller's state by one step; return ‖q̇‖∞."""
        h, z = self.h, self.controller.state
        if self.rk4:
            k1 = self._slopes(t, q, v, z, disturbance)
            k2 = self._slopes(
                t + h / 2, q + h / 2 * k1[0], v + h / 2 * k1[1], z + h / 2 * k1[2], disturbance
            )
            k3 = self._slopes(
                t + h / 2, q + h / 2 * k2[0], v + h / 2 * k2[1], z + h / 2 * k2[2], disturbance
            )
            k4 = self._slopes(t + h, q + h * k3[0], v + h * k3[1], z + h * k3[2], disturbance)
            steps = [(k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) * (h / 6) for i in range(3)]
            q += steps[0]
            v += steps[1]
            z += steps[2]
        else:
            _, a, z_dot = self._slopes(t, q, v, z, disturbance)
            v += h * a
            q += h * v
            z += h * z_dot
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and np.all(np.isfinite(z))):
            return math.inf
        return float(np.abs(v).max())


def simulate(
    plant: ArmModel,
    controller: Controller,
    reference: Reference,
    settings: SimulationSettings,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: Disturbance | None = None,
    name: str | None = None,
) -> SimulationResult:
    """Run ``controller`` on ``plant`` tracking ``reference``.

    Args:
        plant: The "real" arm being integrated.
        controller: Sampled once per control period; reset before the run.
        reference: Desired trajectory (``reference.n`` must equal ``plant.n``).
        settings: Timing, integrator, divergence bound, delay.
        q0, v0: Initial state [rad], [rad/s], ``(n,)``; default zero (at rest).
        disturbance: Torque added at the plant input.
        name: Controller label in the result (default ``controller.kind``).
    """
    n = plant.n
    if controller.n != n or reference.n != n:
        raise SimulationError(
            f"the plant has {n} joints, the controller {controller.n}, the reference {reference.n}"
        )
    q = _initial_state(q0, n, "initial.q")
    v = _initial_state(v0, n, "initial.v")
    samples, substeps, h = settings.samples, settings.substeps, settings.step
    times = np.arange(samples + 1) * settings.control_period
    q_d, v_d, a_d = reference.evaluate(times)
    plant_times = (np.arange(samples * substeps + 1) * h).reshape(-1)
    if disturbance is not None:
        torque_disturbance = disturbance.sample(plant_times, n)
    else:
        torque_disturbance = np.zeros((plant_times.shape[0], n))
    has_disturbance = bool(np.any(torque_disturbance))

    controller.reset()
    q_log = np.empty((samples + 1, n))
    v_log = np.empty((samples + 1, n))
    tau_log = np.empty((samples + 1, n))
    signal_items = list(controller.signals.items())
    signal_logs = [np.empty((samples + 1, *value.shape)) for _, value in signal_items]
    sources = [value for _, value in signal_items]

    model, data, damping = plant.model, plant.new_data(), plant.damping
    aba = pin.aba
    stage = _kernels.damped_stage
    rk4 = settings.integrator == "rk4"
    half, full = 0.5 * h, h
    q_stage, tau_eff = np.empty(n), np.empty(n)
    v2, v3, v4 = np.empty(n), np.empty(n), np.empty(n)
    delay = settings.delay_samples
    max_speed = settings.max_speed
    compute, commit = controller.compute, controller.commit
    diverged_reason: str | None = None
    last = samples
    speed = 0.0
    continuous = None
    if isinstance(controller, ContinuousController):
        if delay:
            raise SimulationError(
                "a continuous-time controller cannot run with a delay", field="delay_samples"
            )
        continuous = _ContinuousStepper(plant, controller, reference, h, rk4)

    for k in range(samples + 1):
        q_log[k] = q
        v_log[k] = v
        if delay and k >= delay:
            tau = compute(q_log[k - delay], v_log[k - delay], q_d[k], v_d[k], a_d[k])
        elif delay:
            tau = compute(q_log[0], v_log[0], q_d[k], v_d[k], a_d[k])
        else:
            tau = compute(q, v, q_d[k], v_d[k], a_d[k])
        tau_log[k] = tau
        for log, source in zip(signal_logs, sources, strict=True):
            log[k] = source
        commit()
        if k == samples:
            break
        for sub in range(substeps):
            u = tau + torque_disturbance[k * substeps + sub] if has_disturbance else tau
            if continuous is not None:
                t_sub = float(times[k]) + sub * h
                speed = continuous.advance(t_sub, q, v, torque_disturbance[k * substeps + sub])
            elif rk4:
                stage(q, v, v, v, 0.0, u, damping, q_stage, v2, tau_eff)
                a1 = aba(model, data, q, v, tau_eff)
                stage(q, v, v, a1, half, u, damping, q_stage, v2, tau_eff)
                a2 = aba(model, data, q_stage, v2, tau_eff)
                stage(q, v, v2, a2, half, u, damping, q_stage, v3, tau_eff)
                a3 = aba(model, data, q_stage, v3, tau_eff)
                stage(q, v, v3, a3, full, u, damping, q_stage, v4, tau_eff)
                a4 = aba(model, data, q_stage, v4, tau_eff)
                speed = _kernels.rk4_finish(q, v, v2, v3, v4, a1, a2, a3, a4, h)
            else:
                stage(q, v, v, v, 0.0, u, damping, q_stage, v2, tau_eff)
                speed = _kernels.euler_finish(q, v, aba(model, data, q, v, tau_eff), h)
        if speed > max_speed:  # +inf when the state is not finite
            diverged_reason = (
                f"|q̇| = {speed:.3g} rad/s exceeds max_speed {max_speed:g} rad/s"
                if math.isfinite(speed)
                else "the state is not finite"
            )
            last = k + 1
            q_log[last] = q
            v_log[last] = v
            tau_log[last] = tau
            for log, source in zip(signal_logs, sources, strict=True):
                log[last] = source
            break

    count = last + 1
    return SimulationResult(
        t=times[:count],
        q=q_log[:count],
        v=v_log[:count],
        q_d=q_d[:count],
        v_d=v_d[:count],
        a_d=a_d[:count],
        tau=tau_log[:count],
        disturbance=torque_disturbance[: samples * substeps + 1 : substeps][:count],
        signals={
            name: log[:count] for (name, _), log in zip(signal_items, signal_logs, strict=True)
        },
        controller=name or controller.kind,
        plant=plant.name,
        duration=settings.duration,
        diverged=diverged_reason is not None,
        diverged_at=float(times[last]) if diverged_reason is not None else None,
        reason=diverged_reason,
        adaptation_steps=controller.samples,
    )
