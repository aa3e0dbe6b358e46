"""Closed-loop simulation: a discrete-time controller on a continuous plant.

Timing. The controller is sampled at t_k = k·T_c, k = 0 … N (N = duration / T_c); its torque
is held (zero-order hold) over the plant's sub-steps of h = T_c / m. A learning controller
adapts once per sample (:meth:`Controller.commit`, after that sample's signals are logged), never
inside an integrator stage.

Plant. q̈ = ABA(q, q̇, τ + τ_dist - B q̇) of the *plant* model (which may differ from the
controller's nominal model), integrated by classical RK4 (default) or semi-implicit Euler.
A time-only disturbance torque is evaluated at the start of each plant sub-step and held over
it; a spring-damper on a plant frame (:class:`SpringDisturbance`) depends on the state and is
evaluated with the dynamics at every integrator stage.

Events. A payload picked up or a parameter changed during the run (:mod:`pdrbf_pin.events`)
cuts it into plant phases: one plant batch per phase, and each control sample's phase (from
the first control instant at or after the event) picks the batch that steps it, in both
loops; the controller's nominal model is not told.

Delay. With ``delay_samples = k``, the controller at sample i sees the state measured at
sample i - k (the initial state before that): a sensor-to-actuator delay of k·T_c.

Divergence. A run stops when the state is not finite or ‖q̇‖∞ exceeds ``max_speed``; the
result is kept up to that sample and marked diverged, with the time and the reason.

Batches. B runs, each with its own plant, advance independently: a single run is a batch of
one. For a built-in law the whole loop runs in compiled code, each thread owning whole runs
(:mod:`pdrbf_pin.engine.compiled`); a law written in Python runs in the Python loop
(:mod:`pdrbf_pin.engine.python_loop`), B runs in lock-step per sample. A diverged run stops
there; the others go on.

Determinism. Same inputs, same bits, for any batch size, thread count and loop: each run's
arithmetic is independent of the others' and of the order the threads take them.

This module is the entry (:func:`simulate`); the engine's rooms are :mod:`pdrbf_pin.engine`:
``settings`` (timing, actuators, the defaults), ``disturbances``, ``stiffness`` (the
automatic plant step), ``run`` (the stages' shared state), ``compiled`` and ``python_loop``
(the two loops) and ``results`` (what a simulation returns, with its I/O).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .controllers.base import ContinuousController, Controller
from .engine.compiled import run_compiled
from .engine.disturbances import (
    Disturbance,
    Disturbances,
    FunctionDisturbance,
    SinusoidDisturbance,
    SpringDisturbance,
    StepDisturbance,
    spring_rows,
)
from .engine.python_loop import run_python
from .engine.results import RunResult, SimulationResult
from .engine.run import Logs, Run, stage_reference, why_not_compiled
from .engine.settings import (
    AUTO,
    LOG_LEVELS,
    PERIOD_TOLERANCE,
    Actuators,
    SimulationSettings,
    field_defaults,
)
from .engine.stiffness import (
    AUTO_MARGIN,
    AUTO_MAX_SUBSTEPS,
    POLE_CONFIGURATIONS,
    DampingPole,
    damping_pole,
    resolve_plant_step,
)
from .errors import SimulationError
from .events import Event, PayloadEvent, SetEvent, phase_table, plant_phases
from .events import instants as event_instants
from .metrics import MetricsStream
from .model import ArmModel
from .plant import PlantBatch, per_object
from .references import Reference
from .sensing import Sensing, Sensors

__all__ = [
    "AUTO",
    "AUTO_MARGIN",
    "AUTO_MAX_SUBSTEPS",
    "LOG_LEVELS",
    "PERIOD_TOLERANCE",
    "POLE_CONFIGURATIONS",
    "Actuators",
    "DampingPole",
    "Disturbance",
    "Disturbances",
    "FunctionDisturbance",
    "RunResult",
    "SimulationResult",
    "SimulationSettings",
    "SinusoidDisturbance",
    "SpringDisturbance",
    "StepDisturbance",
    "damping_pole",
    "field_defaults",
    "initial_state",
    "resolve_plant_step",
    "simulate",
]


def initial_state(values: np.ndarray | None, batch: int, n: int, name: str) -> np.ndarray:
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
    events: Sequence[Event] | Sequence[Sequence[Event]] = (),
    progress: Callable[[int], None] | None = None,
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
        disturbance: Torque added at the plant input, shared; a spring-damper's (or a
            :class:`Disturbances`' springs) act in the plant's dynamics.
        name: Controller label in the result (default ``controller.kind``).
        log: ``"full"`` keeps every signal of every run; ``"metrics"`` keeps only the
            indices, accumulated during the run (memory independent of the duration).
        aggregation: For ``log="metrics"``: see :func:`~pdrbf_pin.metrics.aggregate_indices`.
        step_instants: For ``log="metrics"``: steps for settling time and overshoot
            (default: the reference's own, :meth:`Reference.step_instants`).
        threads: Threads the loop may use: the compiled loop splits the runs between them
            (the Python loop's plant step too); results do not depend on it.
        native: ``False`` forces the numpy fallback of the plant step; default: compiled
            when available (see :mod:`pdrbf_pin.plant`).
        actuators: Saturation and friction (default: :class:`Actuators`: saturation at the
            URDFs' effort limits, no friction).
        sensing: What the controller measures (:mod:`pdrbf_pin.sensing`); default ideal.
        sensing_seeds: One noise seed per run (default: from ``sensing.seed``).
        compiled: ``None``: the whole loop in compiled code when it can run it (a built-in
            discrete-time law and the compiled plant step), else the Python loop; ``False``:
            the Python loop; ``True``: require the compiled loop (SimulationError saying why
            not). Both give the same bits.
        events: What happens to the plants during the run (:mod:`pdrbf_pin.events`: a
            payload picked up, a parameter changed), unknown to the controller: one list for
            every run, or one list per run (the same instants in each: a sweep's payload
            masses, say). Each event acts from the first control instant at or after its
            time; the automatic plant step sees every phase's plant.
        progress: Called with the control samples simulated (of every run at once) as the
            run advances, e.g. a progress bar's ``update``; the counts add up to the run's
            K = N + 1 samples.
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
    start_q = initial_state(q0, batch, n, "initial.q")
    start_v = initial_state(v0, batch, n, "initial.v")
    springs = () if disturbance is None else disturbance.springs
    schedules = _per_run(events, batch)
    phases = [plant_phases(arm, schedule) for arm, schedule in zip(plants, schedules, strict=True)]
    if not settings.resolved:  # every phase's plant: a damping doubled at t = 1 s is stiffer
        settings, _ = resolve_plant_step(phases[0], settings, AUTO, actuators, start_q[0], springs)
    samples, substeps, h = settings.samples, settings.substeps, settings.step
    count = samples + 1
    times = settings.control_instants
    q_d, v_d, a_d = reference.evaluate(times)
    plant_times = np.arange(samples * substeps + 1) * h
    if disturbance is not None:
        torque_disturbance = disturbance.sample(plant_times, n)
    else:
        torque_disturbance = np.zeros((plant_times.shape[0], n))

    limits = per_object(plants, actuators.limits)  # (B, n) [N·m]
    speed_limits = per_object(plants, lambda arm: arm.speed_limits)  # (B, n) [rad/s]
    ranges = per_object(plants, lambda arm: arm.position_range)  # (B, 2, n) [rad]
    saturation = actuators.saturation and bool(np.isfinite(limits).any())
    # The springs' anchors are taken on the plants at the start: one set for every phase.
    spring_data = spring_rows(springs, plants, start_q, plant_times)
    batches = tuple(
        PlantBatch(
            [arm.model for arm in arms],
            per_object(arms, lambda arm: arm.damping),
            threads=threads,
            native=native,
            friction=per_object(arms, lambda arm: np.array(arm.model.friction))
            if actuators.friction
            else None,
            effort_limit=limits if saturation else None,
            friction_velocity=actuators.friction_velocity,
            springs=spring_data,
        )
        for arms in zip(*phases, strict=True)  # phase p: run b's plant p, for every b
    )
    dynamics = batches[0]
    controller.start(batch, threads, settings.control_period)
    full = log == "full"
    stream = None
    if not full:
        instants = reference.step_instants() if step_instants is None else step_instants
        stream = MetricsStream(
            times, q_d, start_q, batch, instants, aggregation, limits, speed_limits, ranges
        )
    run = Run(
        settings=settings,
        controller=controller,
        plants=batches,
        phase=phase_table(event_instants(schedules[0]), times, settings.control_period),
        sensors=sensors,
        reference=reference,
        times=times,
        q_d=q_d,
        v_d=v_d,
        a_d=a_d,
        disturbance=torque_disturbance,
        has_disturbance=bool(np.any(torque_disturbance)),
        q=start_q,
        v=start_v,
        applied=np.zeros((batch, n)),
        saturation=saturation,
        limits=limits,
        logs=Logs.empty(batch, count, n, saturation) if full else None,
        stream=stream,
        last=np.full(batch, samples),
        adaptation=np.full(batch, count),
        reasons=[None] * batch,
        threads=threads,
        stages=stage_reference(reference, times, substeps, h) if continuous else None,
        progress=progress,
    )
    why_not = why_not_compiled(run)
    if compiled and why_not is not None:
        raise SimulationError(f"the compiled loop cannot run this: {why_not}", field="compiled")
    if compiled is not False and why_not is None:
        run_compiled(run)
    else:
        run_python(run)
    logs = run.logs
    return SimulationResult(
        t=times,
        q_d=q_d,
        v_d=v_d,
        a_d=a_d,
        disturbance=torque_disturbance[::substeps][:count],
        q=None if logs is None else logs.q,
        v=None if logs is None else logs.v,
        tau=None if logs is None else logs.tau,
        signals={} if logs is None else logs.signals,
        last=run.last,
        reasons=run.reasons,
        adaptation_steps=run.adaptation,
        controller=name or controller.kind,
        plants=tuple(arm.name for arm in plants),
        duration=settings.duration,
        streamed_metrics=None if stream is None else stream.finish(run.last, run.reasons),
        native=dynamics.native,
        threads=threads,
        tau_applied=None if logs is None else logs.applied,
        effort_limit=limits,
        kernels=dynamics.kernels,
        kernels_reason=dynamics.kernels_reason,
        speed_limit=speed_limits,
        position_range=ranges,
    )


def _per_run(events: Sequence[Event] | Sequence[Sequence[Event]], batch: int) -> list[list[Event]]:
    """``events`` as one list per run (a single list is every run's), all at the same
    instants (both loops step one plant batch per phase)."""
    items = list(events)
    schedules: list[list[Event]]
    if all(isinstance(item, PayloadEvent | SetEvent) for item in items):
        schedules = [[item for item in items if isinstance(item, PayloadEvent | SetEvent)]]
        schedules *= batch  # every run's
    else:
        schedules = [list(item) for item in items if not isinstance(item, PayloadEvent | SetEvent)]
        if len(schedules) != len(items) or len(schedules) != batch:
            raise SimulationError(
                f"expected events, or one list of events per run ({batch}), got {len(items)} "
                "items",
                field="events",
            )
    first = event_instants(schedules[0])
    distinct = {id(schedule): schedule for schedule in schedules}  # every run's one list: once
    for schedule in distinct.values():
        for event in schedule:
            if not isinstance(event, PayloadEvent | SetEvent):
                raise SimulationError(
                    f"expected a PayloadEvent or SetEvent, got {type(event).__name__}",
                    field="events",
                )
        if event_instants(schedule) != first:
            raise SimulationError(
                f"every run's events must be at the same instants: "
                f"{first} s and {event_instants(schedule)} s",
                field="events",
            )
    return schedules
