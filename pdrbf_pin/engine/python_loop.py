"""The loop driven from Python, for laws written in Python (a user's per-run or batched law)
and the continuous-time laws, whose state is integrated with the plant at every integrator
stage: the same stages as the compiled loop (:mod:`pdrbf_pin.engine.run`), one Python
iteration per control sample, the plant one compiled (or numpy) call per sample. A built-in
law gives the compiled loop's bits here too (the same kernels, ``tests/test_compiled_loop.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import integrators
from ..controllers.base import ContinuousController
from ..plant import PlantBatch
from .run import PROGRESS_UPDATES, Run, divergence_reason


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

    Used for a :class:`ContinuousController`, whose state z is integrated with the plant by
    the numpy stepper of the integrator (:mod:`pdrbf_pin.integrators`); the reference at each
    stage is the row of :func:`~pdrbf_pin.engine.run.stage_reference` the compiled loop reads.
    """

    def __init__(
        self,
        plant: PlantBatch,
        controller: ContinuousController,
        stages: tuple[np.ndarray, np.ndarray, np.ndarray],
        h: float,
        integrator: str,
        saturation: bool,
    ):
        self.plant, self.controller, self.stages = plant, controller, stages
        self.saturation = saturation  # whether the plant's actuators clip the law's torque
        self.h, self.integrator = h, integrators.integrator(integrator)
        self._evaluations = 0  # the slope evaluations of the current step

    def _slopes(
        self,
        step: int,
        disturbance: np.ndarray,
        alive: np.ndarray,
        x: tuple[np.ndarray, ...],
    ) -> tuple[np.ndarray, ...]:
        q, v, z = (np.ascontiguousarray(part) for part in x)
        row = step * len(integrators.STAGE_NODES) + self.integrator.stages[self._evaluations]
        self._evaluations += 1
        q_d, v_d, a_d = (values[row] for values in self.stages)
        tau, z_dot = self.controller.evaluate_batch(q, v, q_d, v_d, a_d, z)
        if self.saturation:
            tau = self.plant.actuate(np.ascontiguousarray(tau, dtype=float), np.empty_like(q))
        acceleration = np.zeros_like(v)
        effort = np.ascontiguousarray(tau + disturbance)
        self.plant.accelerations(q, v, effort, alive, acceleration, step)
        return v, acceleration, z_dot

    def advance(
        self,
        step: int,
        q: np.ndarray,
        v: np.ndarray,
        disturbance: np.ndarray,
        alive: np.ndarray,
        speed: np.ndarray,
    ) -> None:
        """Plant step number ``step`` (k·m + sub): q, q̇ and the controller's z in place;
        ``speed`` out."""
        z = self.controller.batch_state
        self._evaluations = 0
        new = self.integrator.step(
            lambda x: self._slopes(step, disturbance, alive, x), (q, v, z), self.h
        )
        for target, value in zip((q, v, z), new, strict=True):
            target[alive] = value[alive]
        self.controller.store_state()
        finite = np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1)
        finite &= np.isfinite(z).all(axis=1)
        with np.errstate(invalid="ignore"):
            fastest = np.abs(v).max(axis=1)
        np.copyto(speed, np.where(finite, fastest, np.inf), where=alive)


def run_python(run: Run) -> None:
    """Every sample of every run, driven from Python: the law's own (batched or per-run)
    code, the plant one compiled (or numpy) call per sample. Fills ``run`` in place."""
    controller, settings, stream, logs = run.controller, run.settings, run.stream, run.logs
    batch, n, count = run.batch, run.n, run.count
    samples, substeps, h = settings.samples, settings.substeps, settings.step
    q, v, applied, sensors = run.q, run.v, run.applied, run.sensors
    saturation, last, adaptation, reasons = run.saturation, run.last, run.adaptation, run.reasons
    delay = settings.delay_samples
    history_q = np.zeros((delay + 1, batch, n))
    history_v = np.zeros((delay + 1, batch, n))
    alive = np.ones(batch, dtype=bool)
    alive_rows = np.arange(batch, dtype=np.int64)
    frozen: dict[int, tuple[np.ndarray, ...]] = {}  # a diverged run's last sample
    speed = np.zeros(batch)
    max_speed, integrator = settings.max_speed, settings.integrator
    stepper = None
    no_disturbance = np.zeros(n)
    if isinstance(controller, ContinuousController):
        assert run.stages is not None
        stepper = _ContinuousPlant(run.plant, controller, run.stages, h, integrator, saturation)
    compute, commit = controller._torque_batch, controller.commit
    plants, phase = run.plants, run.phase.tolist()
    signal_items = list(controller.batch_signals.items())
    # Per-sample rows as lists: cheaper to index in the loop than the arrays.
    references = list(zip(run.q_d, run.v_d, run.a_d, strict=True))
    windows = [
        run.disturbance[k * substeps : (k + 1) * substeps] if run.has_disturbance else None
        for k in range(samples)
    ]
    # The log as 3-d views (B, K, m), written by one kernel call a sample: the signals'
    # current values as 2-d views (B, m) of the controller's arrays.
    if logs is not None:
        logs.signals = {
            key: np.full((batch, count, *value.shape[1:]), np.nan) for key, value in signal_items
        }
        logged = [logs.tau, *(logs.signals[key] for key, _ in signal_items)]
        sources = tuple(value.reshape(batch, -1) for _, value in signal_items)
        if logs.applied is not None:
            logged.append(logs.applied)
            sources = (*sources, applied)
        series = tuple(_flat_log(log) for log in logged)
        state_series = (_flat_log(logs.q), _flat_log(logs.v))
        uniform = all(value.dtype == np.float64 and value.flags.c_contiguous for value in sources)
        log_signals = _log_sample if uniform else _log_sample_numpy

    # Every `report` samples (and at the end), the progress callback hears of them.
    report = max(1, -(-count // PROGRESS_UPDATES)) if run.progress is not None else count + 1
    reported = 0
    for k in range(count):
        if k - reported >= report:
            run.progress(k - reported)  # type: ignore[misc]
            reported = k
        plant = plants[phase[k]]  # the plant of this sample's phase (events)
        if logs is not None:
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
            received = plant.actuate(np.ascontiguousarray(tau, dtype=float), applied)
        if logs is not None:
            log_signals(k, (tau, *sources), series)
        else:
            stream.add(k, q, v, tau, alive_rows)  # type: ignore[union-attr]
        commit()
        if k == samples:
            break
        window = windows[k]
        if stepper is not None:
            stepper.plant = plant
            for sub in range(substeps):
                pushed = no_disturbance if window is None else window[sub]
                stepper.advance(k * substeps + sub, q, v, pushed, alive, speed)
            fast = int(np.count_nonzero(alive & (speed > max_speed)))
        else:
            fast = plant.step(
                q,
                v,
                received,
                window,
                h,
                substeps,
                integrator,
                alive,
                speed,
                max_speed,
                first_step=k * substeps,
            )
        if fast:  # +inf when the state is not finite
            for b in np.flatnonzero(alive & (speed > max_speed)).tolist():
                reasons[b] = divergence_reason(float(speed[b]), max_speed)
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
                    stream.add(k + 1, q, v, tau, np.array([b], dtype=np.int64))
                # No more dynamics for a diverged run: held at rest so its law stays finite.
                q[b], v[b], speed[b] = 0.0, 0.0, 0.0
            alive_rows = np.flatnonzero(alive).astype(np.int64)
            if not alive.any():
                break
    if run.progress is not None:  # the rest (all of it when every run diverged early)
        run.progress(count - reported)

    if logs is not None:
        for b, values in frozen.items():
            row = int(last[b])
            logs.q[b, row], logs.v[b, row], logs.tau[b, row] = values[:3]
            if logs.applied is not None:
                logs.applied[b, row] = values[3]
            for (key, _), value in zip(signal_items, values[4:], strict=True):
                logs.signals[key][b, row] = value
            extra = () if logs.applied is None else (logs.applied,)
            for array in (logs.q, logs.v, logs.tau, *extra, *logs.signals.values()):
                array[b, row + 1 :] = np.nan
