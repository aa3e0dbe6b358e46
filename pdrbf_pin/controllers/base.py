"""The common base of discrete-time joint controllers, for one run or B runs in lock-step.

A controller is sampled once per control period by the simulator, which holds its torque over
the plant's integration sub-steps (zero-order hold). A sample has two halves, both concrete
here: :meth:`Controller.compute` returns the torque and :meth:`Controller.commit` lets the
controller adapt once and counts the sample. :meth:`Controller.step` does both. The simulator
calls ``compute``, logs the signals (so a logged W is the one that produced that sample's
torque), then ``commit``: an adaptive law therefore runs once per sample, never inside an
integrator stage.

A law is written once, in one of two forms (template methods of :class:`Controller`):

* **batched** (the built-in laws): :meth:`Controller._allocate` makes the state of B runs
  (arrays with a leading run axis, set to their initial values) and declares
  :attr:`Controller.batch_signals`; :meth:`Controller._torque_batch` maps states ``(B, n)`` to
  torques ``(B, n)``; :meth:`Controller._adapt_batch` adapts every run. A single run is a
  batch of one (``step(q, v, ...)`` with ``(n,)`` vectors).
* **per run** (the simplest form, e.g. a user's controller): :meth:`Controller._torque` maps
  one state ``(n,)`` to a torque ``(n,)`` and fills :attr:`Controller.signals`;
  :meth:`Controller._adapt` adapts. For B runs the simulator runs B independent copies of
  the controller, row by row: slower than a batched law, but the same engine and results.
"""

from __future__ import annotations

import copy
from typing import ClassVar, cast

import numpy as np

from ..engine import numba_cache
from ..errors import ConfigError, SimulationError
from ..laws import LawProgram, prepare_rows, rates_rows, torque_rows, update_rows
from ..laws.program import MEASURED, SERVICE_GRAVITY, SERVICE_INVERSE_DYNAMICS
from ..plant import ModelBatch

#: Natural frequency [rad/s] and damping ratio of the default joint gains.
DEFAULT_OMEGA = 10.0
DEFAULT_ZETA = 1.0


def default_joint_gains(
    nominal: object, q0: np.ndarray, omega: float = DEFAULT_OMEGA, zeta: float = DEFAULT_ZETA
) -> tuple[np.ndarray, np.ndarray]:
    """PD gains for an arm given none: K_p,i = ω²·D_ii(q0), K_d,i = 2ζω·D_ii(q0).

    Each joint, seen alone with its diagonal inertia, then behaves as a second-order system of
    natural frequency ω [rad/s] and damping ratio ζ (defaults 10 rad/s, 1). Returns
    (K_p [N·m/rad], K_d [N·m·s/rad]), each ``(n,)``.
    """
    return joint_gains(joint_inertias(nominal, q0), omega, zeta)


def joint_inertias(nominal: object, q0: np.ndarray) -> np.ndarray:
    """D_ii(q0) [kg·m²], ``(n,)``: each joint's inertia with the others held, the scale of
    :func:`joint_gains`."""
    return np.diag(nominal.mass_matrix(q0))  # type: ignore[attr-defined]


def joint_gains(
    inertia: np.ndarray, omega: float | np.ndarray, zeta: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """K_p = ω²·D_ii, K_d = 2ζω·D_ii per joint: the rule of :func:`default_joint_gains`, for
    inertias D_ii [kg·m²] ``(n,)`` and a bandwidth ω [rad/s] and damping ratio ζ, each one
    number or one per joint (the closed-loop search boxes of :mod:`pdrbf_pin.tuning`)."""
    return omega**2 * inertia, 2.0 * zeta * omega * inertia


def filtered_error_gains(
    nominal: object, q0: np.ndarray, kd: object, lam: object
) -> tuple[object, object]:
    """K_d and Λ of a law on s = ė + Λe, the ones not given (``None``) from
    :func:`default_joint_gains`: K_d as there, Λ = K_p / K_d (so K_d·Λ is the default K_p)."""
    if kd is not None and lam is not None:
        return kd, lam
    default_kp, default_kd = default_joint_gains(nominal, q0)
    return (
        default_kd if kd is None else kd,
        default_kp / default_kd if lam is None else lam,
    )


def gain_vector(values: object, n: int, name: str, *, positive: bool = True) -> np.ndarray:
    """A per-joint gain as an ``(n,)`` array; a scalar is broadcast to every joint."""
    array = np.asarray(values, dtype=float)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise ConfigError(
            f"expected {n} values (one per joint) or one number, "
            f"got {np.asarray(values).tolist()}",
            field=name,
        )
    if not np.all(np.isfinite(array)) or (positive and np.any(array <= 0.0)):
        kind = "positive" if positive else "finite"
        raise ConfigError(f"expected {kind} values, got {array.tolist()}", field=name)
    return array


class Controller:
    """A discrete-time joint-torque controller for an ``n``-joint arm (see the module docstring).

    Attributes:
        kind: Name used in experiment files (``pd``, ``pdg``, ``pdg_rbfnn``, ...).
        n: Number of joints.
        batch: Runs the controller is set up for (:meth:`start`); 0 before the first use.
        samples: Control samples taken since the last :meth:`reset` (= adaptation steps).
        control_period: T_c [s], given by the simulator when it starts the runs
            (:meth:`start`); a law that steps by time reads it (no law has a period of its
            own). ``None`` until then.
        batch_signals: Name → current value of each logged internal signal, ``(B, ...)``.
        signals: The same for one run, ``(...)``: a per-run law fills it; for a batched law it
            is the first run's view of :attr:`batch_signals`.
    """

    kind: ClassVar[str] = ""

    def __init__(self, n: int):
        self.n = n
        self.control_period: float | None = None
        self.samples = 0
        self.batch = 0
        self.threads = 1
        self._batched = False
        self.batch_signals: dict[str, np.ndarray] = {}
        self._signals: dict[str, np.ndarray] = {}
        self._rows: list[Controller] = []
        self._torques = np.zeros((0, n))

    # -- which form the law is written in --------------------------------------------------

    @classmethod
    def is_batched(cls) -> bool:
        """Whether the class writes its law in batched form (:meth:`_torque_batch`)."""
        return cls._torque_batch is not Controller._torque_batch

    @property
    def signals(self) -> dict[str, np.ndarray]:
        if self.is_batched():
            self._ready()
            return {name: value[0] for name, value in self.batch_signals.items()}
        return self._signals

    @signals.setter
    def signals(self, value: dict[str, np.ndarray]) -> None:
        self._signals = value

    # -- the simulator's interface ---------------------------------------------------------

    def start(self, batch: int, threads: int = 1, period: float | None = None) -> None:
        """Set up ``batch`` runs at their initial state (weights, counters).

        ``threads``: threads a batched law may use for its model evaluations (e.g. Ĝ);
        results do not depend on it. ``period``: the control period T_c [s] the simulator
        samples the law at; a law that integrates or adapts over time steps by it (the
        engine always gives it; ``None`` keeps the one already set).
        """
        if batch < 1:
            raise SimulationError(f"expected at least one run, got {batch}")
        if period is not None:
            if not (np.isfinite(period) and period > 0):
                raise SimulationError(
                    f"expected a control period > 0 s, got {period}", field="control_period"
                )
            self.control_period = float(period)
        self.batch, self.threads = batch, threads
        self._batched = self.is_batched()
        self.samples = 0
        self._torques = np.zeros((batch, self.n))
        if self.is_batched():
            self._allocate(batch)
            return
        self._rows = []
        self.reset()
        if batch == 1:
            self._rows = [self]
        else:  # independent copies; models (read-only) are shared, not copied
            memo = {id(value): value for value in vars(self).values() if _is_model(value)}
            self._rows = [copy.deepcopy(self, memo=dict(memo)) for _ in range(batch)]
        self.batch_signals = {
            name: np.zeros((batch, *np.shape(value))) for name, value in self._signals.items()
        }
        self._gather_signals()

    def compute(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        """The torque [N·m] of this sample, without adapting (see :meth:`step`).

        ``q``, ``v`` are ``(n,)`` for one run (the controller becomes a batch of one) or
        ``(B, n)`` for the B runs set up by :meth:`start`; the reference ``q_d``, ``v_d``,
        ``a_d`` is ``(n,)``, shared by the runs. Returns ``(n,)`` or ``(B, n)``.
        """
        if np.ndim(q) == 1:
            self._ensure(1)
            tau = self._torque_batch(
                np.asarray(q, float)[None], np.asarray(v, float)[None], q_d, v_d, a_d
            )
            return np.array(tau[0])
        if np.shape(q) != (self.batch, self.n):
            raise SimulationError(
                f"expected states of shape ({self.batch}, {self.n}), got {np.shape(q)}"
            )
        return self._torque_batch(q, v, q_d, v_d, a_d)

    def commit(self) -> None:
        """Close the sample: adapt once (after :meth:`compute`) and count it."""
        self._adapt_batch()
        self.samples += 1

    def step(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        """One control sample: the torque [N·m] to hold until the next sample.

        Args:
            q, v: Measured joint positions [rad] and velocities [rad/s], ``(n,)`` or ``(B, n)``.
            q_d, v_d, a_d: Reference position, velocity, acceleration at this sample, ``(n,)``.
        """
        tau = self.compute(q, v, q_d, v_d, a_d)
        self.commit()
        return tau

    def reset(self) -> None:
        """Return to the initial state (weights, counters).

        A batched law restarts every run it is set up for. A per-run law that keeps state of its
        own overrides this (calling ``super().reset()``); :meth:`start` calls it before copying.
        """
        if self.is_batched():
            self.start(self.batch or 1, self.threads, self.control_period)
        else:
            self.samples = 0

    def describe(self) -> dict[str, object]:
        """Parameters, for the resolved experiment and the report."""
        return {"kind": self.kind}

    # -- the batched form (override these three for a batched law) --------------------------

    def _allocate(self, batch: int) -> None:
        """Make the state of ``batch`` runs at its initial value and :attr:`batch_signals`."""

    def _torque_batch(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        """Torques ``(B, n)`` for states ``(B, n)``; updates :attr:`batch_signals`.

        This default runs a per-run law (:meth:`_torque`) on each run's own copy.
        """
        out = self._torques
        for index, row in enumerate(self._rows):
            tau = np.asarray(row._torque(q[index], v[index], q_d, v_d, a_d), dtype=float)
            if tau.shape != (self.n,):
                raise SimulationError(
                    f"{_origin(type(self))}._torque returned shape {tau.shape}, "
                    f"expected ({self.n},)"
                )
            out[index] = tau
        self._gather_signals()
        return out.copy()

    def _adapt_batch(self) -> None:
        """Adapt every run once (default: each run's copy of a per-run law adapts)."""
        if self._batched:
            return
        for row in self._rows:
            row._adapt()
            if row is not self:
                row.samples += 1

    # -- the per-run form ------------------------------------------------------------------

    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        """The torque ``(n,)`` of one run at this sample; also updates :attr:`signals`."""
        raise NotImplementedError(
            f"{type(self).__name__} implements neither _torque nor _torque_batch"
        )

    def _adapt(self) -> None:
        """Update one run's learned parameters once per sample, after :meth:`_torque`."""

    # -- helpers ---------------------------------------------------------------------------

    def _ensure(self, batch: int) -> None:
        if self.batch != batch:
            self.start(batch)

    def _ready(self) -> None:
        """Set up one run if nothing has been set up yet (for single-run inspection)."""
        if self.batch == 0:
            self.start(1)

    def _gather_signals(self) -> None:
        for name, log in self.batch_signals.items():
            for index, row in enumerate(self._rows):
                log[index] = row._signals[name]


def required_period(controller: Controller) -> float:
    """The controller's T_c [s], or a SimulationError saying how to give it."""
    if controller.control_period is None:
        raise SimulationError(
            f"{type(controller).__name__} steps by the control period, which is not set: run "
            "it through simulate (which gives it) or call start(batch, period=T_c) first",
            field="control_period",
        )
    return controller.control_period


class ProgrammedController(Controller):
    """A built-in law run from its :class:`~pdrbf_pin.laws.LawProgram`: the adapter.

    A subclass builds the program (:meth:`program`); its state is then ``memory (B, w)``, of
    which :attr:`batch_signals` and the attributes a subclass binds (:meth:`_bind`) are views.
    The Python loop calls the law's kernels for every run (:func:`~pdrbf_pin.laws.torque_rows`);
    the compiled loop of :mod:`pdrbf_pin.engine` runs the same kernels, without Python per
    sample, from :meth:`program`.
    """

    memory: np.ndarray

    def program(self) -> LawProgram:
        """The law's parameters and memory layout (see :mod:`pdrbf_pin.laws.program`)."""
        raise NotImplementedError(f"{type(self).__name__} builds no program")

    def _bind(self, views: dict[str, np.ndarray]) -> None:
        """Name the memory's parts on the controller (a subclass's attributes)."""

    def _part(self, slot: int, shape: tuple[int, ...]) -> np.ndarray:
        """The memory part at ``ints[slot]`` of every run, as a ``(B, *shape)`` view."""
        offset, size = int(self._law.ints[slot]), int(np.prod(shape))
        return self.memory[:, offset : offset + size].reshape(-1, *shape)

    def python_only(self) -> str | None:
        """Why this law, as configured, needs the Python loop (``None``: the compiled loop
        runs it): a step of the adapter that is numpy's, not a kernel."""
        return None

    @property
    def program_in_use(self) -> LawProgram:
        """The program the runs set up by :meth:`start` use (their memory's layout)."""
        self._ready()
        return self._law

    @property
    def nominal_rows(self) -> ModelBatch | None:
        """The nominal model's rows the law's requests evaluate (``None``: it has none)."""
        self._ready()
        return self._model

    def _allocate(self, batch: int) -> None:
        numba_cache.ensure_fresh()  # the kernels inline one another's code: see there
        law = self.program()
        self._law = law
        self.memory = law.memory(batch)
        self.batch_signals = law.views(self.memory)
        self._model: ModelBatch | None = None
        if law.requests.shape[0]:
            self._model = ModelBatch(law.nominal.model, batch, threads=self.threads)
        self._bind(self.batch_signals)

    def _serve(self, q: np.ndarray, v: np.ndarray) -> None:
        """The law's model requests for every run (the compiled loop makes the same calls)."""
        model, memory, n = self._model, self.memory, self.n
        assert model is not None
        measured = {0: q, 1: v}

        def part(column: int, offset: int) -> np.ndarray:
            if offset == MEASURED:
                return np.ascontiguousarray(measured[column])
            return np.ascontiguousarray(memory[:, offset : offset + n])

        for service, q_at, v_at, a_at, out_at in self._law.requests.tolist():
            if service == SERVICE_GRAVITY:
                out = np.empty((q.shape[0], n))
                model.gravity(part(0, q_at), out)
            elif service == SERVICE_INVERSE_DYNAMICS:
                out = np.empty((q.shape[0], n))
                model.inverse_dynamics(part(0, q_at), part(1, v_at), part(2, a_at), out)
            else:
                out = np.empty((q.shape[0], n, 10 * n))
                model.regressor(part(0, q_at), part(1, v_at), part(2, a_at), out)
            memory[:, out_at : out_at + out[0].size] = out.reshape(q.shape[0], -1)

    def _prepare(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> None:
        """Every run's ``prepare``, then its model requests."""
        law = self._law
        prepare_rows(law.kind, law.ints, law.reals, self.memory, q, v, q_d, v_d, a_d)
        if self._model is not None:
            self._serve(q, v)

    def _torque_batch(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        law = self._law
        self._prepare(q, v, q_d, v_d, a_d)
        tau = np.empty((q.shape[0], self.n))
        torque_rows(law.kind, law.ints, law.reals, self.memory, q, v, q_d, v_d, a_d, tau)
        return tau

    def _adapt_batch(self) -> None:
        law = self._law
        period = required_period(self) if law.uses_period else 0.0
        update_rows(law.kind, law.ints, law.reals, self.memory, period)


def _origin(cls: type) -> str:
    """``file.py:Class`` of a controller class (its module's name when it has no file)."""
    import sys

    module = sys.modules.get(cls.__module__)
    where = getattr(module, "__file__", None) or cls.__module__
    return f"{where}:{cls.__name__}"


def _is_model(value: object) -> bool:
    """Whether ``value`` is a (read-only, shareable) robot model."""
    from ..model import ArmModel

    return isinstance(value, ArmModel)


class ContinuousController(Controller):
    """A controller with a continuous-time internal state z (e.g. adaptive weights Ẇ = ...).

    The simulator integrates [q, q̇, z] together with the plant's integrator, evaluating the
    law at every integrator stage (no zero-order hold): the continuous law is integrated
    correctly alongside the plant. :meth:`compute` (used for logging at the samples) evaluates
    the law at the current state.

    Batched form: :meth:`_allocate` sets :attr:`batch_state` ``(B, p)``, and
    :meth:`evaluate_batch` maps it to (τ ``(B, n)``, ż ``(B, p)``). Per-run form: own
    :attr:`state` ``(p,)`` and implement :meth:`evaluate`.
    """

    batch_state: np.ndarray

    def evaluate(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        state: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(τ [N·m] ``(n,)``, ż ``(p,)``) at this state; also updates :attr:`signals`."""
        if not self.is_batched():
            raise NotImplementedError(f"{type(self).__name__} implements no evaluate")
        self._ensure(1)
        tau, rate = self.evaluate_batch(
            np.asarray(q, float)[None],
            np.asarray(v, float)[None],
            q_d,
            v_d,
            a_d,
            np.asarray(state, float)[None],
        )
        return np.array(tau[0]), np.array(rate[0])

    def evaluate_batch(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        state: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(τ ``(B, n)``, ż ``(B, p)``) for states ``(B, n)`` and z ``(B, p)``.

        This default evaluates a per-run law (:meth:`evaluate`) on each run's own copy.
        """
        torques = self._torques
        rates = np.zeros_like(state)
        for index, row in enumerate(self._continuous_rows()):
            tau, rate = row.evaluate(q[index], v[index], q_d, v_d, a_d, state[index])
            torques[index], rates[index] = tau, rate
        self._gather_signals()
        return torques, rates

    def start(self, batch: int, threads: int = 1, period: float | None = None) -> None:
        super().start(batch, threads, period)
        if not self.is_batched():
            rows = self._continuous_rows()
            self.batch_state = np.array([row.state for row in rows], dtype=float)

    def store_state(self) -> None:
        """Copy :attr:`batch_state` back into each run's own ``state`` (per-run laws)."""
        if not self.is_batched():
            for index, row in enumerate(self._continuous_rows()):
                row.state[...] = self.batch_state[index]

    def _continuous_rows(self) -> list[ContinuousController]:
        return cast(list[ContinuousController], self._rows)

    @classmethod
    def is_batched(cls) -> bool:
        return cls.evaluate_batch is not ContinuousController.evaluate_batch

    def _torque_batch(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        tau, _ = self.evaluate_batch(q, v, q_d, v_d, a_d, self.batch_state)
        return tau

    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        tau, _ = self.evaluate(q, v, q_d, v_d, a_d, self.state)
        return tau

    @property
    def state(self) -> np.ndarray:
        """z of the (first) run, ``(p,)``; a per-run law assigns its own."""
        if self.is_batched():
            self._ready()
            return self.batch_state[0]
        return self._state

    @state.setter
    def state(self, value: np.ndarray) -> None:
        self._state = value


class ProgrammedContinuousController(ProgrammedController, ContinuousController):
    """A built-in continuous-time law run from its program (the adapter; see
    :class:`ProgrammedController`): its state z (:attr:`batch_state`) is the program's state
    part of the memory, integrated with the plant's.

    At a control sample the law's torque (for the log and the metrics) comes from the
    program's ``torque`` at z; at each integrator stage from its ``rates``
    (:func:`~pdrbf_pin.laws.rates_rows` here; the C++ plant step calls the same kernel in the
    compiled loop).
    """

    def _allocate(self, batch: int) -> None:
        super()._allocate(batch)
        offset, size = self._law.state
        self.batch_state = self.memory[:, offset : offset + size]  # a view: z (B, p)

    def evaluate_batch(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        state: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        law = self._law
        q, v = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float)
        self._prepare(q, v, q_d, v_d, a_d)
        tau = np.empty((q.shape[0], self.n))
        rate = np.empty((q.shape[0], law.state[1]))
        z = np.ascontiguousarray(state, dtype=float)
        rates_rows(law.kind, law.ints, law.reals, self.memory, z, q, v, q_d, v_d, a_d, tau, rate)
        return tau, rate
