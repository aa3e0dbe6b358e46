"""The whole closed loop in compiled code: no Python per control sample.

As MuJoCo's ``rollout``: B runs × N samples in one call (or a few: a call covers at least
:data:`RUN_STEPS_PER_CALL` run-steps, so that Ctrl-C is seen between calls, and noisy sensors
take their noise in blocks of 1024 samples), the GIL released; each thread owns a contiguous
range of whole runs (a persistent pool of worker threads, started on first use), so the
threads share no per-step barrier. Per run and sample, in this order (the stages of
:mod:`pdrbf_pin.engine.run`, the same functions as the Python loop where a stage is a kernel):

    log q, q̇ → sensors (:func:`pdrbf_pin.sensing.sense_row`) → delay → law prepare
    → the law's model requests (Ĝ, RNEA, regressor: Pinocchio through C entry points)
    → law torque (:func:`pdrbf_pin.laws.law_torque`) → actuators (saturation)
    → log τ, signals / stream the metrics (:func:`pdrbf_pin.metrics.stream_sample`)
    → law update (:func:`pdrbf_pin.laws.law_update`)
    → plant sub-steps (RK4 or semi-implicit Euler, Pinocchio's ABA in the extension; the
      plant of the sample's phase, :mod:`pdrbf_pin.events`)
    → monitor (divergence: the run stops there, its last sample logged)

A continuous-time law (:attr:`~pdrbf_pin.laws.LawProgram.state`) is evaluated at every stage
of the plant's integrator instead of being held: the C++ plant step integrates its state with
q and q̇ and calls back, at each stage, into :data:`_STAGE_LAW`, a numba cfunc that serves the
law's model requests and runs its ``rates`` kernel (:func:`pdrbf_pin.laws.law_rates`) on
the stage's state and the reference sampled at the stage's time
(:func:`~pdrbf_pin.engine.run.stage_reference`). The cfunc finds the run's arrays through a
*frame*, a row of int64 addresses and sizes (:data:`FRAME_FIELDS`) the caller fills.

The plant and the model requests are Pinocchio's, called through the extension's C entry
points (:mod:`pdrbf_pin.engine.native_calls`). Every array is allocated by the caller
(:func:`run_compiled`), so the numba functions compile once per signature and are cached on
disk.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor, wait
from typing import Any

import numpy as np
from numba import carray, njit, types
from numba.core import sigutils
from numba.core.ccallback import CFunc

from .. import integrators
from ..controllers.base import ProgrammedController
from ..laws import law_prepare, law_rates, law_torque, law_update
from ..laws.program import (
    MEASURED,
    REQUEST_COLUMNS,
    SERVICE_GRAVITY,
    SERVICE_INVERSE_DYNAMICS,
)
from ..metrics import MetricsStream, stream_sample
from ..sensing import IDEAL_PARAMETERS, STATE, Sensors, sense_row
from . import numba_cache
from .borrow import borrowed
from .native_calls import (
    actuators_row,
    float64_pointer,
    gravity_slot,
    int64_pointer,
    plant_step_law_row,
    plant_step_row,
    state_slot,
)
from .run import PROGRESS_UPDATES, Run, divergence_reason

#: The frame of a run under a continuous-time law: what the stage cfunc reads, in order (each
#: an int64: an address, a size or a code). FIRST is the stage row of the sample's first step.
FRAME_FIELDS = (
    "kind",
    "n",
    "ints",
    "ints_size",
    "reals",
    "reals_size",
    "memory",
    "memory_size",
    "requests",
    "request_count",
    "q_d",
    "v_d",
    "a_d",
    "first",
    "gravity",
    "inverse_dynamics",
    "regressor",
    "model",
    "slot",
    "state_size",
)
(
    F_KIND,
    F_N,
    F_INTS,
    F_INTS_SIZE,
    F_REALS,
    F_REALS_SIZE,
    F_MEMORY,
    F_MEMORY_SIZE,
    F_REQUESTS,
    F_REQUEST_COUNT,
    F_Q_D,
    F_V_D,
    F_A_D,
    F_FIRST,
    F_GRAVITY,
    F_INVERSE_DYNAMICS,
    F_REGRESSOR,
    F_MODEL,
    F_SLOT,
    F_STATE_SIZE,
) = range(len(FRAME_FIELDS))
FRAME_SIZE = len(FRAME_FIELDS)
#: Stage rows of the reference per plant step (see :func:`~pdrbf_pin.engine.run.stage_reference`).
STAGES_PER_STEP = len(integrators.STAGE_NODES)


@njit(cache=True)
def _run_row(
    b: int,
    slot: int,
    first: int,
    stop: int,
    plant: tuple[Any, ...],
    services: tuple[int, int, int, int],
    law: tuple[Any, ...],
    continuous: tuple[Any, ...],
    reference: tuple[np.ndarray, ...],
    disturbance: np.ndarray,
    has_disturbance: bool,
    state: tuple[np.ndarray, ...],
    actuators: tuple[bool, np.ndarray],
    delayed: tuple[Any, ...],
    sensing: tuple[Any, ...],
    logs: tuple[Any, ...],
    stream: tuple[Any, ...],
    outcome: tuple[np.ndarray, ...],
) -> None:
    """Samples first … stop - 1 of run b (all of them: 0 … N, unless the sensors' noise comes
    in blocks), or up to its divergence, on the calling thread's ``slot`` (the plants' and
    the nominal model's Data and scratch it uses, see :mod:`.native_calls`); see the module
    docstring."""
    step_address, law_step_address, actuators_address, plant_addresses, phase = plant[:5]
    integrator, h, substeps, max_speed = plant[5:]
    kind, ints, reals, memory, period, signal_width, requests = law
    varies, state_at, state_size, frames, work, stage_law = continuous
    q_d, v_d, a_d, times = reference
    q, v, tau, applied = state
    saturating, limits = actuators
    delay, history_q, history_v = delayed
    full = logs[0]
    streaming = stream[0]
    last, adaptation, speed_at = outcome
    sensed, noise_start, noise, sensor, sensor_state, measured_q, measured_v = sensing
    if speed_at[b] >= 0.0:  # stopped (diverged) in an earlier block
        return
    # Borrowed views (the caller holds the arrays): the samples' slices count no references.
    ints, reals, requests, limits = (
        borrowed(ints),
        borrowed(reals),
        borrowed(requests),
        borrowed(limits),
    )
    q_d, v_d, a_d, times = borrowed(q_d), borrowed(v_d), borrowed(a_d), borrowed(times)
    q, v, tau, disturbance = borrowed(q), borrowed(v), borrowed(tau), borrowed(disturbance)
    history_q, history_v, noise = borrowed(history_q), borrowed(history_v), borrowed(noise)
    sensor_state = borrowed(sensor_state)
    measured_q, measured_v = borrowed(measured_q), borrowed(measured_v)
    frames, work = borrowed(frames), borrowed(work)
    n = q.shape[1]
    samples = q_d.shape[0] - 1
    q_b, v_b, tau_b = q[b], v[b], tau[b]
    applied_b, memory_b = borrowed(applied)[b], borrowed(memory)[b]
    if varies:  # the stage callback's calls use this thread's slot too
        frames[b, F_SLOT] = slot
    for k in range(first, stop):
        plant_address = plant_addresses[phase[k]]  # the plant of this sample's phase
        if full:
            _log_state(b, k, q_b, v_b, logs)
        # The sensors, then the delay: the law sees the measurement of sample k - delay.
        q_m, v_m = q_b, v_b
        if sensed:
            sense_row(
                k,
                q_b,
                v_b,
                sensor,
                sensor_state[b],
                noise[b, k - noise_start],
                measured_q[b],
                measured_v[b],
            )
            q_m, v_m = measured_q[b], measured_v[b]
        if delay > 0:
            written = k % (delay + 1)
            for i in range(n):
                history_q[b, written, i] = q_m[i]
                history_v[b, written, i] = v_m[i]
            seen = (k - delay) % (delay + 1) if k >= delay else 0
            q_m, v_m = history_q[b, seen], history_v[b, seen]
        law_prepare(kind, ints, reals, memory_b, q_m, v_m, q_d[k], v_d[k], a_d[k])
        if requests.shape[0]:
            _serve(slot, services, requests, memory_b, q_m, v_m)
        law_torque(kind, ints, reals, memory_b, q_m, v_m, q_d[k], v_d[k], a_d[k], tau_b)
        if saturating:  # what the plant receives: its actuators' (C++) saturation
            actuators_row(actuators_address, plant_address, b, tau_b, applied_b)
        if full:
            _log_controls(b, k, tau_b, applied_b, memory_b, signal_width, saturating, logs)
        if streaming:
            _stream(b, k, times, q, v, q_d, tau, limits, stream)
        law_update(kind, ints, reals, memory_b, period)
        if k == samples:
            break
        window = disturbance[k * substeps : (k + 1) * substeps]
        if varies:  # the law at every stage, its state z integrated with q, q̇
            frames[b, F_FIRST] = k * substeps * STAGES_PER_STEP
            speed = plant_step_law_row(
                law_step_address,
                plant_address,
                b,
                slot,
                q_b,
                v_b,
                memory_b[state_at : state_at + state_size],
                work[b],
                window,
                has_disturbance,
                h,
                substeps,
                k * substeps,
                integrator,
                stage_law,
                frames[b],
            )
        else:  # the sample's torque held (already through the actuators when they clip)
            speed = plant_step_row(
                step_address,
                plant_address,
                b,
                slot,
                q_b,
                v_b,
                applied_b if saturating else tau_b,
                window,
                has_disturbance,
                h,
                substeps,
                k * substeps,
                integrator,
                applied_b,
                False,
            )
        if speed > max_speed:  # +inf when the state is not finite
            last[b], adaptation[b], speed_at[b] = k + 1, k + 1, speed
            if full:  # the diverged state, with the controls and signals it ran with
                _log_state(b, k + 1, q_b, v_b, logs)
                _log_controls(b, k + 1, tau_b, applied_b, memory_b, signal_width, saturating, logs)
            if streaming:
                _stream(b, k + 1, times, q, v, q_d, tau, limits, stream)
            return


@njit(cache=True, inline="always")
def _serve(
    slot: int,
    services: tuple[int, int, int, int],
    requests: np.ndarray,
    memory_b: np.ndarray,
    q_m: np.ndarray,
    v_m: np.ndarray,
) -> None:
    """A run's model requests (see :mod:`pdrbf_pin.laws.program`), each one C call into the
    nominal model (with the caller's ``slot``): Ĝ, RNEA or the regressor."""
    gravity_address, rnea_address, regressor_address, model = services
    n = q_m.shape[0]
    for r in range(requests.shape[0]):
        service, q_at, v_at = requests[r, 0], requests[r, 1], requests[r, 2]
        a_at, out_at = requests[r, 3], requests[r, 4]
        q_in = q_m if q_at == MEASURED else memory_b[q_at : q_at + n]
        if service == SERVICE_GRAVITY:
            gravity_slot(gravity_address, model, slot, q_in, memory_b[out_at : out_at + n])
            continue
        v_in = v_m if v_at == MEASURED else memory_b[v_at : v_at + n]
        a_in = memory_b[a_at : a_at + n]
        if service == SERVICE_INVERSE_DYNAMICS:
            state_slot(rnea_address, model, slot, q_in, v_in, a_in, memory_b[out_at : out_at + n])
        else:
            out = memory_b[out_at : out_at + 10 * n * n]
            state_slot(regressor_address, model, slot, q_in, v_in, a_in, out)


def _law_at_stage(context: Any, stage: int, q: Any, v: Any, z: Any, tau: Any, z_rate: Any) -> None:
    """The stage callback of ``pdrbf_plant_step_law_row`` (C signature ``StageLaw`` of
    ``_native.cpp``): τ (n,) and ż (p,) of a continuous-time law at the stage's state, for
    the run whose frame (:data:`FRAME_FIELDS`) ``context`` points to; stage: the step's
    stage row (STAGES_PER_STEP·sub-step + node) after the frame's FIRST."""
    frame = carray(context, FRAME_SIZE, dtype=np.int64)
    n, size = frame[F_N], frame[F_STATE_SIZE]
    kind = frame[F_KIND]
    ints = carray(int64_pointer(frame[F_INTS]), frame[F_INTS_SIZE])
    reals = carray(float64_pointer(frame[F_REALS]), frame[F_REALS_SIZE])
    memory_b = carray(float64_pointer(frame[F_MEMORY]), frame[F_MEMORY_SIZE])
    requests = carray(
        int64_pointer(frame[F_REQUESTS]), (frame[F_REQUEST_COUNT], len(REQUEST_COLUMNS))
    )
    offset = (frame[F_FIRST] + stage) * n * 8  # the reference row, in bytes
    q_d = carray(float64_pointer(frame[F_Q_D] + offset), n)
    v_d = carray(float64_pointer(frame[F_V_D] + offset), n)
    a_d = carray(float64_pointer(frame[F_A_D] + offset), n)
    q_s, v_s = carray(q, n), carray(v, n)
    law_prepare(kind, ints, reals, memory_b, q_s, v_s, q_d, v_d, a_d)
    if requests.shape[0]:
        services = (
            frame[F_GRAVITY],
            frame[F_INVERSE_DYNAMICS],
            frame[F_REGRESSOR],
            frame[F_MODEL],
        )
        _serve(frame[F_SLOT], services, requests, memory_b, q_s, v_s)
    law_rates(
        kind,
        ints,
        reals,
        memory_b,
        carray(z, size),
        q_s,
        v_s,
        q_d,
        v_d,
        a_d,
        carray(tau, n),
        carray(z_rate, size),
    )


_DOUBLES = types.CPointer(types.float64)
#: :func:`_law_at_stage` as a C function (cached on disk like the loop), compiled on its first
#: use (:func:`stage_law_address`), not at import.
_STAGE_LAW = CFunc(
    _law_at_stage,
    sigutils.normalize_signature(
        types.void(types.voidptr, types.int64, _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES)
    ),
    locals={},
    options={},
)
_STAGE_LAW.enable_caching()


def stage_law_address() -> int:
    """The address of the stage callback, compiled (or loaded from the cache) once."""
    if _STAGE_LAW.address is None:
        _STAGE_LAW.compile()
    address = _STAGE_LAW.address
    assert address is not None
    return int(address)


@njit(cache=True, inline="always")
def _log_state(b: int, k: int, q_b: np.ndarray, v_b: np.ndarray, logs: tuple[Any, ...]) -> None:
    """Sample k of run b's state into the full logs."""
    q_log, v_log = logs[1], logs[2]
    for i in range(q_b.shape[0]):
        q_log[b, k, i] = q_b[i]
        v_log[b, k, i] = v_b[i]


@njit(cache=True, inline="always")
def _stream(
    b: int,
    k: int,
    times: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_d: np.ndarray,
    tau: np.ndarray,
    limits: np.ndarray,
    stream: tuple[Any, ...],
) -> None:
    """Sample k of run b into the streamed metrics (the torque held from it)."""
    _, rows, state = stream
    dt = times[k] - times[k - 1] if k > 0 else 0.0
    stream_sample(k, times[k], dt, q, v, q_d[k], tau, limits, rows[b], state)


@njit(cache=True, inline="always")
def _log_controls(
    b: int,
    k: int,
    tau_b: np.ndarray,
    applied_b: np.ndarray,
    memory_b: np.ndarray,
    signal_width: int,
    saturating: bool,
    logs: tuple[Any, ...],
) -> None:
    """Sample k of run b's torque, applied torque and signals into the full logs."""
    _, _, _, tau_log, applied_log, signal_log = logs
    for i in range(tau_b.shape[0]):
        tau_log[b, k, i] = tau_b[i]
        if saturating:
            applied_log[b, k, i] = applied_b[i]
    for i in range(signal_width):
        signal_log[b, k, i] = memory_b[i]


@njit(cache=True, nogil=True)
def _run_rows(begin: int, end: int, slot: int, first: int, stop: int, *arguments: Any) -> None:
    """Samples first … stop - 1 of runs begin … end - 1, one run after the other, without
    the GIL, on ``slot`` (the index of the range among the call's chunks: no other thread
    uses it meanwhile)."""
    for b in range(begin, end):
        _run_row(b, slot, first, stop, *arguments)


class _Pool:
    """The worker threads, started once per process and kept (a fork gets a new pool).

    Thread-safe: several Python threads may run simulations at once. A pool that must grow is
    replaced, never shut down under a caller that still submits to it (its idle threads stay).
    """

    def __init__(self) -> None:
        self._executor: ThreadPoolExecutor | None = None
        self._size = 0
        self._lock = threading.Lock()
        os.register_at_fork(after_in_child=self._forget)

    def _forget(self) -> None:
        self._executor, self._size, self._lock = None, 0, threading.Lock()

    def executor(self, size: int) -> ThreadPoolExecutor:
        with self._lock:
            if self._executor is None or self._size < size:
                self._executor = ThreadPoolExecutor(size, thread_name_prefix="pdrbf-loop")
                self._size = size
            return self._executor


_POOL = _Pool()


def chunks(batch: int, threads: int) -> list[tuple[int, int]]:
    """Contiguous row ranges, one per thread (sizes differ by at most one)."""
    count = max(1, min(threads, batch))
    base, extra = divmod(batch, count)
    bounds, begin = [], 0
    for index in range(count):
        end = begin + base + (1 if index < extra else 0)
        bounds.append((begin, end))
        begin = end
    return bounds


def run_blocks(
    batch: int,
    threads: int,
    first: int,
    stop: int,
    arguments: tuple[Any, ...],
    owners: tuple[object, ...] = (),
) -> None:
    """Samples first … stop - 1 of ``batch`` runs, each thread taking whole runs (results do
    not depend on ``threads``: each run's arithmetic is its own).

    ``owners`` are the objects whose addresses ``arguments`` hold (the plants' and the nominal
    model's compiled rows): the worker threads keep them alive. This returns only when every
    thread is done, also on an error or Ctrl-C (raised then, after the others finished): no
    thread ever runs on into memory the caller has let go.
    """
    ranges = chunks(batch, threads)
    if len(ranges) == 1:
        _run_rows(0, batch, 0, first, stop, *arguments)
        return

    def work(begin: int, end: int, slot: int, keep: tuple[object, ...] = owners) -> None:
        _run_rows(begin, end, slot, first, stop, *arguments)

    pool = _POOL.executor(len(ranges) - 1)
    futures = [
        pool.submit(work, begin, end, slot)
        for slot, (begin, end) in enumerate(ranges[1:], start=1)
    ]
    error: BaseException | None = None
    try:  # the calling thread takes the first range (slot 0)
        _run_rows(ranges[0][0], ranges[0][1], 0, first, stop, *arguments)
    except BaseException as exc:  # re-raised below, once the other threads are done
        error = exc
    pending = set(futures)
    while pending:
        try:
            _, pending = wait(pending)
        except BaseException as exc:  # a Ctrl-C while waiting: keep waiting, then raise it
            error = error or exc
    for future in futures:
        if error is None and future.exception() is not None:
            error = future.exception()
    if error is not None:
        raise error


#: Run-steps (runs × samples) per call of the compiled loop, about a second or two: the loop
#: returns to Python between calls, where Ctrl-C is seen (a call cannot be interrupted).
RUN_STEPS_PER_CALL = 1_000_000


def _sensor_blocks(
    sensors: Sensors | None, count: int, batch: int, n: int, *, reporting: bool = False
) -> Iterator[tuple[int, int, tuple[Any, ...]]]:
    """(first, stop, the loop's sensing arguments) of each block of samples: blocks of at
    least :data:`RUN_STEPS_PER_CALL` run-steps for ideal sensors (all ``count`` samples of a
    single run in one; with ``reporting``, at most 1/:data:`PROGRESS_UPDATES` of the run, so
    that its progress is heard), else one per block of noise (drawn when its block starts, by
    numpy, as the Python loop draws it). The blocks do not change the results."""
    if sensors is None:
        unused = np.zeros((batch, n))
        state = np.zeros((batch, n, STATE))
        sensing = (False, 0, np.zeros((batch, 1, 2, n)), IDEAL_PARAMETERS, state, unused, unused)
        span = max(Sensors.block, -(-RUN_STEPS_PER_CALL // batch))
        if reporting:
            span = min(span, -(-count // PROGRESS_UPDATES))
        for first in range(0, count, span):
            yield first, min(first + span, count), sensing
        return
    size = sensors.block
    for first in range(0, count, size):
        noise = sensors.noise_block(first // size)
        yield first, min(first + size, count), (True, first, noise, *sensors.kernel_arguments())


def _continuous_arguments(
    run: Run, law: Any, model: Any
) -> tuple[tuple[Any, ...], tuple[np.ndarray, ...]]:
    """The loop's arguments for a continuous-time law (placeholders for a discrete one): its
    state's place in the memory, one frame and 5p doubles of scratch per run, the stage
    callback's address; and the arrays the frames point into that the caller must keep
    alive (with ``run`` and ``law``, which own the others)."""
    from .. import _native

    batch = run.batch
    if not law.continuous:
        frames = np.zeros((batch, FRAME_SIZE), np.int64)
        return (False, 0, 0, frames, np.zeros((batch, 0)), 0), ()
    assert run.stages is not None
    if _native.STAGE_NODES != STAGES_PER_STEP:
        raise RuntimeError("pdrbf_pin._native disagrees on the stage nodes: rebuild it")
    memory = run.controller.memory  # type: ignore[attr-defined]
    entry = _native.ENTRY_POINTS
    q_d, v_d, a_d = (np.ascontiguousarray(part, dtype=float) for part in run.stages)
    frames = np.zeros((batch, FRAME_SIZE), dtype=np.int64)
    frames[:, F_KIND], frames[:, F_N] = law.kind, run.n
    frames[:, F_INTS], frames[:, F_INTS_SIZE] = law.ints.ctypes.data, law.ints.shape[0]
    frames[:, F_REALS], frames[:, F_REALS_SIZE] = law.reals.ctypes.data, law.reals.shape[0]
    frames[:, F_MEMORY] = memory.ctypes.data + np.arange(batch) * memory.strides[0]
    frames[:, F_MEMORY_SIZE] = memory.shape[1]
    frames[:, F_REQUESTS] = law.requests.ctypes.data
    frames[:, F_REQUEST_COUNT] = law.requests.shape[0]
    frames[:, F_Q_D], frames[:, F_V_D], frames[:, F_A_D] = (
        part.ctypes.data for part in (q_d, v_d, a_d)
    )
    frames[:, F_GRAVITY] = entry["gravity_slot"]
    frames[:, F_INVERSE_DYNAMICS] = entry["inverse_dynamics_slot"]
    frames[:, F_REGRESSOR] = entry["regressor_slot"]
    frames[:, F_MODEL] = 0 if model is None else model.address
    frames[:, F_SLOT] = 0  # each run's thread's, set when its samples start (_run_row)
    frames[:, F_STATE_SIZE] = law.state[1]
    work = np.zeros((batch, 5 * law.state[1]))
    arguments = (True, law.state[0], law.state[1], frames, work, stage_law_address())
    return arguments, (q_d, v_d, a_d)


def _check_slots(slots: int, objects: tuple[Any, ...]) -> None:
    """Refuse a loop of more threads than an object it calls has slots (see
    :mod:`.native_calls`): an engine error, not an input's."""
    for rows in objects:
        if rows is not None and rows.slots < slots:
            raise RuntimeError(f"{rows!r} has fewer slots than the loop's {slots} threads")


def run_compiled(run: Run) -> None:
    """Every sample of every run of ``run``, in one call of the compiled loop per block of
    samples (one block: all of them, unless the sensors are noisy); fills ``run``'s logs (with
    the law's signals) or its stream, and its outcome, in place."""
    from .. import _native

    numba_cache.ensure_fresh()
    controller = run.controller
    assert isinstance(controller, ProgrammedController)
    law = controller.program_in_use
    batch, n, count, settings = run.batch, run.n, run.count, run.settings
    entry = _native.ENTRY_POINTS
    model = controller.nominal_rows
    logs = run.logs
    if logs is not None:
        signal_log = np.full((batch, count, law.signal_width), np.nan)
        q_log, v_log, tau_log = logs.q, logs.v, logs.tau
        applied_log = np.zeros((batch, 0, n)) if logs.applied is None else logs.applied
    else:
        q_log = v_log = tau_log = applied_log = np.zeros((batch, 0, n))
        signal_log = np.zeros((batch, 0, law.signal_width))
    # The loop takes a stream's accumulators either way (one compiled signature).
    stream = run.stream or MetricsStream(run.times[:1], run.q_d[:1], run.q, batch, None)
    delay = settings.delay_samples
    speed_at = np.full(batch, -1.0)  # the speed that stopped a run; < 0: none did
    continuous, stage_rows = _continuous_arguments(run, law, model)
    arguments = (
        (
            entry["plant_step_row"],
            entry["plant_step_law_row"],
            entry["actuators_row"],
            np.array([plants.address for plants in run.plants], dtype=np.int64),
            np.ascontiguousarray(run.phase, dtype=np.int64),
            integrators.integrator(settings.integrator).code,
            float(settings.step),
            settings.substeps,
            float(settings.max_speed),
        ),
        (
            entry["gravity_slot"],
            entry["inverse_dynamics_slot"],
            entry["regressor_slot"],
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
        continuous,
        tuple(
            np.ascontiguousarray(part, dtype=float)
            for part in (run.q_d, run.v_d, run.a_d, run.times)
        ),
        np.ascontiguousarray(
            run.disturbance if run.has_disturbance else np.zeros((0, n)), dtype=np.float64
        ),
        run.has_disturbance,
        (run.q, run.v, np.zeros((batch, n)), run.applied),
        (run.saturation, np.ascontiguousarray(run.limits, dtype=float)),
        (delay, np.zeros((batch, delay + 1, n)), np.zeros((batch, delay + 1, n))),
    )
    rest = (
        (logs is not None, q_log, v_log, tau_log, applied_log, signal_log),
        (logs is None, np.arange(batch, dtype=np.int64).reshape(batch, 1), stream.kernel_state()),
        (run.last, run.adaptation, speed_at),
    )
    owners = (run.plants, model, law, controller.memory, stage_rows)
    _check_slots(len(chunks(batch, run.threads)), (*run.plants, model))
    blocks = _sensor_blocks(run.sensors, count, batch, n, reporting=run.progress is not None)
    for first, stop, sensing in blocks:
        run_blocks(batch, run.threads, first, stop, (*arguments, sensing, *rest), owners)
        if run.progress is not None:
            run.progress(stop - first)
    controller.samples = int(run.adaptation.max())  # as the Python loop's commits count
    for b in np.flatnonzero(speed_at >= 0.0).tolist():
        run.reasons[b] = divergence_reason(float(speed_at[b]), settings.max_speed)
    if logs is not None:
        logs.signals = law.views(signal_log)
