"""Sampled-data analysis: each controller's discrete closed loop linearised at the target.

The loop of one control period, as the engine runs it (:mod:`pdrbf_pin.engine.run`): the law
sees the measurement y_k = (q_m, q̇_m) of ``d`` samples ago, gives τ_k and updates its memory
m; the plant integrates T_c with τ_k held. Linearised at an equilibrium (x*, m*, τ*):

    x_{k+1} = A_p·x_k + B_p·τ_k               (the plant step: ZOH, its sub-steps)
    τ_k     = C_m·m_k + C_u·u_k               (the law's torque)
    m_{k+1} = U_m·m_k + U_u·u_k               (the law's update after the sample)
    u_k     = y_{k-d},  y_k = x_k + N·n_k      (the delay buffer; n_k the position noise)

with x = (q, q̇). Each block is a central finite difference of the engine's own pieces: the
plant step is :class:`~pdrbf_pin.plant.PlantBatch` (Pinocchio's ABA, the run's integrator and
sub-steps), the law is its kernels through the adapter (``compute`` then ``commit``, the
Python loop's calls, which give the compiled loop's bits), each evaluated once for all the
perturbed states as one batch. From these blocks the loop with any delay d is assembled
(state (x, m, y_{k-1} … y_{k-d})), so one linearisation gives every delay.

Equilibrium. q* near the final setpoint q_d(T), held (q̇_d = q̈_d = 0; a moving reference is
linearised at its last position), q̇* = 0, m* the law's memory there: the fixed point of the
loop found by :func:`scipy.optimize.least_squares` from (q_d(T), 0, the initial memory). A
law with exact gravity compensation has q* = q_d(T); a PD without it settles short.

Memory. Only the memory entries that act (on τ or on the next memory) are state; the rest
(logged signals such as τ_PD, model outputs) are rewritten every sample. Of those, only the
directions the measurement reaches (the Krylov space of (U_m, U_u)) can ever move, and only
the ones among them that act on the torque (of (U_mᵀ, C_mᵀ)) matter: the law's minimal
part. An adaptive law's weights orthogonal to its regressor at the target (W ⊥ φ(x*))
neither move nor act, marginal modes |λ| = 1 of the equilibrium set: they are counted
(``neutral``) and left out; the rest of its weights act as an integral state and stay in.

Outputs. The eigenvalues of the loop at the experiment's delay; the predicted delay margin
(the smallest d with spectral radius ≥ 1, searched d = 0, 1, … up to a cap); the
noise-to-torque gain: RMS τ_j [N·m] per unit RMS white position noise [rad] on joint i,
from the stationary covariance (:func:`scipy.linalg.solve_discrete_lyapunov`).

Not modelled: the actuators' saturation (inactive at an equilibrium inside the limits; a note
says when it is not), disturbances, a velocity estimator (the velocity is taken as measured;
a note says when the file estimates it) and quantisation. Continuous-time laws (their state
is integrated with the plant) and laws written in Python (their state is theirs) are skipped
with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from .controllers import ContinuousController
from .controllers.base import Controller, ProgrammedController
from .errors import ConfigError
from .events import plant_phases
from .experiments import Experiment, Setup, as_setup
from .model import ArmModel
from .plant import PlantBatch
from .simulation import AUTO, SimulationSettings, resolve_plant_step

#: Relative step of the central differences: the truncation error grows as h², the
#: round-off as ε/h; their sum is smallest near h = ε^(1/3) ≈ 6e-6 (relative to max(1, |x|)),
#: where both are ~ε^(2/3) ≈ 4e-11 of the derivative's scale.
FD_STEP = float(np.finfo(float).eps ** (1.0 / 3.0))
#: Relative singular value below which a finite-difference block counts as rank-deficient:
#: well above the differences' error (~1e-10 of their scale, see FD_STEP), well below any
#: direction that acts (an RBF neuron two widths from the target still weighs e^-4 ≈ 0.02).
RANK_TOLERANCE = 1e-7
#: |1 - |λ|| below which an eigenvalue is reported as marginal.
MARGINAL = 1e-6
#: Default cap of the delay-margin search [control samples].
DEFAULT_MAX_DELAY = 100


@dataclass(frozen=True)
class Linearisation:
    """One law's loop linearised at its equilibrium (see the module docstring).

    Attributes:
        period: T_c [s].
        q, torque: The equilibrium q* [rad] and τ* [N·m], ``(n,)``.
        plant_a, plant_b: A_p ``(2n, 2n)``, B_p ``(2n, n)`` [per N·m] of the plant step.
        torque_memory, torque_input: C_m ``(n, s)``, C_u ``(n, 2n)`` [N·m/rad, N·m·s/rad].
        memory_memory, memory_input: U_m ``(s, s)``, U_u ``(s, 2n)``.
        neutral: Memory directions the measurement never reaches (left out, |λ| = 1).
    """

    period: float
    q: np.ndarray
    torque: np.ndarray
    plant_a: np.ndarray
    plant_b: np.ndarray
    torque_memory: np.ndarray
    torque_input: np.ndarray
    memory_memory: np.ndarray
    memory_input: np.ndarray
    neutral: int

    @property
    def n(self) -> int:
        return int(self.q.shape[0])

    def loop(self, delay: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, E, C, D) of the loop with a ``delay``-sample measurement delay: state
        (x, m, y_{k-1}, …, y_{k-d}), X' = A·X + E·n, τ = C·X + D·n, n the position noise
        [rad] ``(n,)`` (E, D map it into the measurement)."""
        n, s = self.n, self.memory_memory.shape[0]
        y = 2 * n
        size = y + s + y * delay
        a, e = np.zeros((size, size)), np.zeros((size, n))
        c, d = np.zeros((n, size)), np.zeros((n, n))
        noise = np.vstack([np.eye(n), np.zeros((n, n))])  # N: into q_m only
        ap, bp = self.plant_a, self.plant_b
        cm, cu, um, uu = (
            self.torque_memory,
            self.torque_input,
            self.memory_memory,
            self.memory_input,
        )
        x, m = slice(0, y), slice(y, y + s)
        seen = slice(size - y, size) if delay else x  # where u_k = y_{k-d} is held
        a[x, x] = ap
        a[x, m] = bp @ cm
        a[x, seen] += bp @ cu
        a[m, m] = um
        a[m, seen] += uu
        c[:, m] = cm
        c[:, seen] += cu
        if delay:
            first = slice(y + s, y + s + y)
            a[first, x] = np.eye(y)  # y_{k-1}' = x_k (+ noise)
            for i in range(1, delay):
                a[y + s + i * y : y + s + (i + 1) * y, y + s + (i - 1) * y : y + s + i * y] = (
                    np.eye(y)
                )
            e[first] = noise
        else:
            e[x] = bp @ cu @ noise
            e[m] = uu @ noise
            d = cu @ noise
        return a, e, c, d

    def spectral_radius(self, delay: int) -> float:
        """max |λ| of the loop with ``delay`` samples."""
        return float(np.max(np.abs(np.linalg.eigvals(self.loop(delay)[0]))))

    def unstable_delay(self, max_delay: int) -> int | None:
        """The smallest d ≤ ``max_delay`` [samples] with spectral radius ≥ 1 (``None``: none)."""
        for delay in range(max_delay + 1):
            if self.spectral_radius(delay) >= 1.0:
                return delay
        return None

    def noise_gain(self, delay: int) -> np.ndarray:
        """G ``(n, n)`` [N·m/rad]: G[j, i] the RMS of τ_j per unit RMS white position noise on
        joint i, in steady state (+inf where the loop is not asymptotically stable)."""
        a, e, c, d = self.loop(delay)
        gain = np.full((self.n, self.n), math.inf)
        if np.max(np.abs(np.linalg.eigvals(a))) >= 1.0:
            return gain
        for i in range(self.n):
            covariance = scipy.linalg.solve_discrete_lyapunov(a, np.outer(e[:, i], e[:, i]))
            torque = c @ covariance @ c.T + np.outer(d[:, i], d[:, i])
            gain[:, i] = np.sqrt(np.maximum(np.diag(torque), 0.0))
        return gain


def _krylov(matrix: np.ndarray, start: np.ndarray) -> np.ndarray:
    """An orthonormal basis ``(p, r)`` of span{S, A·S, A²·S, …} for A ``matrix (p, p)`` and S
    ``start (p, k)``; singular values below :data:`RANK_TOLERANCE` of the largest count as 0."""
    size = matrix.shape[0]
    if start.size == 0 or not np.any(start):
        return np.zeros((size, 0))
    basis = scipy.linalg.orth(start, rcond=RANK_TOLERANCE)
    while basis.shape[1] < size:
        grown = scipy.linalg.orth(np.hstack([basis, matrix @ basis]), rcond=RANK_TOLERANCE)
        if grown.shape[1] == basis.shape[1]:
            break
        basis = grown
    return basis


def central_jacobian(
    function: Callable[[np.ndarray], np.ndarray], x: np.ndarray, step: float = FD_STEP
) -> np.ndarray:
    """∂f/∂x ``(m, p)`` at ``x (p,)`` by central differences, the 2p perturbed points as one
    batch: ``function`` maps ``(B, p)`` to ``(B, m)``. The step is ``step``·max(1, |x_i|)."""
    size = x.shape[0]
    steps = step * np.maximum(1.0, np.abs(x))
    points = np.repeat(x[None], 2 * size, axis=0)
    points[np.arange(size), np.arange(size)] += steps
    points[size + np.arange(size), np.arange(size)] -= steps
    values = function(points)
    return ((values[:size] - values[size:]) / (2.0 * steps[:, None])).T


class _Pieces:
    """The engine's plant step and one law's sample, as batched maps of explicit states."""

    def __init__(
        self,
        plant: ArmModel,
        settings: SimulationSettings,
        setup: Setup,
        controller: ProgrammedController,
        target: np.ndarray,
    ):
        self.plant, self.settings, self.setup = plant, settings, setup
        self.controller, self.target = controller, target
        self.n = plant.n
        controller.start(1, 1, settings.control_period)
        self.initial = controller.program_in_use.initial.copy()

    def plant_step(self, state: np.ndarray) -> np.ndarray:
        """(q, q̇, τ) ``(B, 3n)`` → (q, q̇) ``(B, 2n)`` one control period later."""
        n, batch, settings = self.n, state.shape[0], self.settings
        actuators = self.setup.actuators
        plants = PlantBatch(
            [self.plant.model] * batch,
            np.repeat(self.plant.damping[None], batch, axis=0),
            friction=np.repeat(self.plant.model.friction[None], batch, axis=0)
            if actuators.friction
            else None,
            friction_velocity=actuators.friction_velocity,
        )
        q, v = np.ascontiguousarray(state[:, :n]), np.ascontiguousarray(state[:, n : 2 * n])
        tau = np.ascontiguousarray(state[:, 2 * n :])
        alive, speed = np.ones(batch, dtype=bool), np.zeros(batch)
        plants.step(
            q, v, tau, None, settings.step, settings.substeps, settings.integrator, alive, speed
        )
        return np.hstack([q, v])

    def law_sample(self, state: np.ndarray) -> np.ndarray:
        """(memory, q_m, q̇_m) ``(B, w + 2n)`` → (τ, memory after the update) ``(B, n + w)``."""
        n, batch, width = self.n, state.shape[0], self.initial.shape[0]
        controller = self.controller
        controller.start(batch, 1, self.settings.control_period)
        controller.memory[...] = state[:, :width]
        q = np.ascontiguousarray(state[:, width : width + n])
        v = np.ascontiguousarray(state[:, width + n :])
        zero = np.zeros(n)
        tau = controller.compute(q, v, self.target, zero, zero)
        controller.commit()
        return np.hstack([tau, controller.memory])

    def loop_step(self, live: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """(q, q̇, m[live]) ``(B, 2n + s)`` → the same one period later (no delay)."""
        n = self.n

        def step(state: np.ndarray) -> np.ndarray:
            memory = np.repeat(self.initial[None], state.shape[0], axis=0)
            memory[:, live] = state[:, 2 * n :]
            sample = self.law_sample(np.hstack([memory, state[:, : 2 * n]]))
            tau, after = sample[:, :n], sample[:, n:]
            moved = self.plant_step(np.hstack([state[:, : 2 * n], tau]))
            return np.hstack([moved, after[:, live]])

        return step


def linearise(
    setup: Setup, controller: ProgrammedController, step: float = FD_STEP
) -> tuple[Linearisation, list[str]]:
    """``controller``'s loop in ``setup`` linearised at its equilibrium near the final
    setpoint, and notes on what the linearisation leaves out. ``step``: the differences'
    relative step (see :data:`FD_STEP`)."""
    notes: list[str] = []
    settings = setup.settings
    plant = plant_phases(setup.plant, setup.events)[-1]  # the plant after every event
    if not settings.resolved:  # as simulate resolves it, from the file's start
        start = np.zeros(plant.n) if setup.q0 is None else np.asarray(setup.q0, dtype=float)
        phases = plant_phases(setup.plant, setup.events)
        settings, _ = resolve_plant_step(phases, settings, AUTO, setup.actuators, start)
    end = np.array([settings.duration])
    q_d, v_d, _ = (values[0] for values in setup.reference.evaluate(end))
    if np.any(np.abs(v_d) > 1e-9):
        notes.append(
            f"the reference still moves at t = {settings.duration:g} s: linearised at its "
            "last position, held"
        )
    if setup.disturbance is not None:
        notes.append(f"the disturbance ({setup.disturbance.describe()}) is left out")
    sensing = setup.sensing
    if sensing is not None and sensing.velocity != "measured":
        notes.append(
            f"velocity {sensing.velocity!r} is estimated in the runs; the analysis takes it "
            "as measured"
        )
    pieces = _Pieces(plant, settings, setup, controller, np.ascontiguousarray(q_d))
    n, width = plant.n, pieces.initial.shape[0]

    # The memory entries that act: a perturbation of any other is rewritten before it is read
    # and changes no output bit (its difference column is exactly 0).
    at_target = np.concatenate([pieces.initial, q_d, np.zeros(n)])
    law = central_jacobian(pieces.law_sample, at_target, step)
    live = np.flatnonzero(np.any(law[:, :width] != 0.0, axis=0))

    loop = pieces.loop_step(live)
    start = np.concatenate([q_d, np.zeros(n), pieces.initial[live]])
    solution = scipy.optimize.least_squares(
        lambda z: loop(z[None])[0] - z,
        start,
        jac=lambda z: central_jacobian(loop, z, step) - np.eye(z.shape[0]),
        method="lm",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
    )
    equilibrium = solution.x
    q, memory = equilibrium[:n], pieces.initial.copy()
    memory[live] = equilibrium[2 * n :]
    if np.max(np.abs(solution.fun)) > 1e-9 * max(1.0, float(np.max(np.abs(equilibrium)))):
        notes.append(
            f"no equilibrium found near the target (residual {np.max(np.abs(solution.fun)):.2g})"
            ": linearised at the closest point"
        )

    law = central_jacobian(pieces.law_sample, np.concatenate([memory, q, np.zeros(n)]), step)
    torque = pieces.law_sample(np.concatenate([memory, q, np.zeros(n)])[None])[0, :n]
    torque_rows, memory_rows = law[:n], law[n + live]
    cm, cu = torque_rows[:, live], torque_rows[:, width:]
    um, uu = memory_rows[:, live], memory_rows[:, width:]
    # Only the memory directions the measurement reaches (the Krylov space of (U_m, U_u))
    # and, of those, the ones that act on the torque (of (U_mᵀ, C_mᵀ) there) are the law's
    # state: an orthonormal basis V, the memory then m* + V·m_r (the Kalman decomposition's
    # minimal part; the rest neither moves nor acts).
    reached = _krylov(um, uu)
    acting = reached @ _krylov(reached.T @ um.T @ reached, (cm @ reached).T)
    plant_jacobian = central_jacobian(
        pieces.plant_step, np.concatenate([q, np.zeros(n), torque]), step
    )
    limits = np.array(setup.actuators.limits(plant))
    if setup.actuators.saturation and np.any(np.abs(torque) >= limits):
        notes.append("the equilibrium torque is at the actuators' limits (saturation ignored)")
    result = Linearisation(
        period=settings.control_period,
        q=q,
        torque=torque,
        plant_a=plant_jacobian[:, : 2 * n],
        plant_b=plant_jacobian[:, 2 * n :],
        torque_memory=cm @ acting,
        torque_input=cu,
        memory_memory=acting.T @ um @ acting,
        memory_input=acting.T @ uu,
        neutral=int(live.shape[0] - acting.shape[1]),
    )
    return result, notes


@dataclass(frozen=True)
class ControllerAnalysis:
    """One controller's sampled-data analysis (see the module docstring).

    Attributes:
        name, kind: The controller's key in the file and its law.
        delay: The experiment's delay [control samples], at which ``eigenvalues`` and
            ``noise_gain`` are taken.
        linearisation: The blocks, at the equilibrium.
        eigenvalues: Of the loop at ``delay``, complex, by decreasing modulus.
        unstable_delay: The smallest delay [samples] ≤ ``max_delay`` with spectral radius
            ≥ 1 (``None``: stable up to the cap).
        max_delay: The search's cap [samples].
        noise_gain: G ``(n, n)`` [N·m/rad], G[j, i]: RMS τ_j per unit RMS position noise on
            joint i (+inf: not asymptotically stable).
        notes: What the linearisation leaves out or assumes.
    """

    name: str
    kind: str
    delay: int
    linearisation: Linearisation
    eigenvalues: np.ndarray
    unstable_delay: int | None
    max_delay: int
    noise_gain: np.ndarray
    notes: tuple[str, ...] = ()

    @property
    def period(self) -> float:
        return self.linearisation.period

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.eigenvalues)))

    @property
    def margin(self) -> int | None:
        """The largest stable delay [samples] below the first unstable one (``None``:
        unstable without delay; ``max_delay`` when stable up to the cap)."""
        if self.unstable_delay is None:
            return self.max_delay
        return None if self.unstable_delay == 0 else self.unstable_delay - 1

    @property
    def total_noise_gain(self) -> np.ndarray:
        """RMS τ_j [N·m] per unit RMS independent position noise [rad] on every joint."""
        return np.sqrt(np.sum(self.noise_gain**2, axis=1))

    def modes(self) -> list[dict[str, float]]:
        """Each eigenvalue's modulus, time constant T_c / -ln|λ| [s] (inf: marginal or
        unstable; 0: λ = 0) and frequency |arg λ| / (2π T_c) [Hz]."""
        rows = []
        for value in self.eigenvalues.tolist():
            modulus = abs(value)
            if modulus == 0.0:
                constant = 0.0
            elif modulus >= 1.0 - MARGINAL:
                constant = math.inf
            else:
                constant = -self.period / math.log(modulus)
            rows.append(
                {
                    "real": value.real,
                    "imag": value.imag,
                    "modulus": modulus,
                    "time_constant_s": constant,
                    "frequency_hz": abs(math.atan2(value.imag, value.real))
                    / (2 * math.pi * self.period),
                    "marginal": abs(1.0 - modulus) < MARGINAL,
                }
            )
        return rows

    def slowest_fastest(self) -> tuple[dict[str, float] | None, dict[str, float] | None]:
        """The slowest decaying mode and the fastest non-zero one (``None``: none)."""
        decaying = [row for row in self.modes() if 0.0 < row["time_constant_s"] < math.inf]
        if not decaying:
            return None, None
        ordered = sorted(decaying, key=lambda row: row["time_constant_s"])
        return ordered[-1], ordered[0]

    def to_dict(self) -> dict[str, Any]:
        slowest, fastest = self.slowest_fastest()
        lin = self.linearisation

        def finite(values: np.ndarray) -> Any:
            return [[None if not math.isfinite(v) else v for v in row] for row in values.tolist()]

        return {
            "kind": self.kind,
            "control_period_s": self.period,
            "delay_samples": self.delay,
            "equilibrium_q_rad": lin.q.tolist(),
            "equilibrium_torque_nm": lin.torque.tolist(),
            "states": int(self.eigenvalues.shape[0]),
            "neutral_memory_directions": lin.neutral,
            "spectral_radius": self.spectral_radius,
            "marginal": sum(row["marginal"] for row in self.modes()),
            "slowest_mode": _finite_row(slowest),
            "fastest_mode": _finite_row(fastest),
            "eigenvalues": [_finite_row(row) for row in self.modes()],
            "unstable_delay_samples": self.unstable_delay,
            "margin_samples": self.margin,
            "margin_ms": None if self.margin is None else self.margin * self.period * 1e3,
            "max_delay_samples": self.max_delay,
            "noise_gain_nm_per_rad": finite(self.noise_gain),
            "total_noise_gain_nm_per_rad": [
                None if not math.isfinite(v) else v for v in self.total_noise_gain.tolist()
            ],
            "notes": list(self.notes),
        }


def _finite_row(row: dict[str, float] | None) -> dict[str, Any] | None:
    """A mode's row with infinities as ``None`` (JSON)."""
    if row is None:
        return None
    return {
        key: None if isinstance(value, float) and not math.isfinite(value) else value
        for key, value in row.items()
    }


@dataclass
class Analysis:
    """Every analysed controller of an experiment, and the skipped ones with why."""

    experiment: str
    controllers: dict[str, ControllerAnalysis] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment,
            "controllers": {name: item.to_dict() for name, item in self.controllers.items()},
            "skipped": self.skipped,
        }


def why_not_analysed(controller: Controller) -> str | None:
    """Why ``controller`` is not analysed (``None``: it is)."""
    if isinstance(controller, ContinuousController):
        return "continuous-time law: its state is integrated with the plant, not sampled"
    if not isinstance(controller, ProgrammedController):
        return f"{type(controller).__name__} is a Python law: its state is its own"
    return None


def analyse(
    experiment: Setup | Experiment,
    *,
    names: Sequence[str] | None = None,
    max_delay: int = DEFAULT_MAX_DELAY,
) -> Analysis:
    """Each controller of the experiment (or of ``names``) linearised at its equilibrium:
    eigenvalues, predicted delay margin (searched up to ``max_delay`` samples) and
    noise-to-torque gain (see the module docstring)."""
    if isinstance(max_delay, bool) or not isinstance(max_delay, int) or max_delay < 0:
        raise ConfigError(
            f"expected a whole number of samples >= 0, got {max_delay!r}",
            field="max_delay",
            value=max_delay,
        )
    setup = as_setup(experiment)
    result = Analysis(setup.name)
    delay = setup.settings.delay_samples
    for name in setup.controller_names if names is None else names:
        controller = setup.controller(name)
        why = why_not_analysed(controller)
        if why is not None:
            result.skipped[name] = why
            continue
        assert isinstance(controller, ProgrammedController)
        lin, notes = linearise(setup, controller)
        eigenvalues = np.linalg.eigvals(lin.loop(delay)[0])
        result.controllers[name] = ControllerAnalysis(
            name=name,
            kind=controller.kind,
            delay=delay,
            linearisation=lin,
            eigenvalues=eigenvalues[np.argsort(-np.abs(eigenvalues), kind="stable")],
            unstable_delay=lin.unstable_delay(max_delay),
            max_delay=max_delay,
            noise_gain=lin.noise_gain(delay),
            notes=tuple(notes),
        )
    return result
