"""A built-in law as data: its parameters and its per-run memory, laid out flat.

A law is pure functions over explicit arrays (see :mod:`pdrbf_pin.laws`):

* ``init``: :attr:`LawProgram.initial`, one run's memory at t = 0 (the engine repeats it for
  B runs: ``memory (B, w)``);
* ``prepare(ints, reals, memory[b], q_m, v_m, q_d, v_d, a_d)`` (optional): the inputs of the
  law's model requests (below) from the measurement and the reference;
* ``torque(ints, reals, memory[b], q_m, v_m, q_d, v_d, a_d, tau)``: the torque of this sample
  from the measurement and the reference; writes its signals into ``memory[b]``;
* ``update(ints, reals, memory[b], period)``: the adaptation after the sample, with the
  engine's control period T_c [s];
* or, for a continuous-time law, ``rates(ints, reals, memory[b], z, q, v, q_d, v_d, a_d, tau,
  z_rate)``: τ and ż at an integrator stage's state. Its state z is a part of the memory
  (:attr:`LawProgram.state`), which the plant's integrator advances with q and q̇.

``memory[b]`` is laid out as [signals | state | scratch]: its first :attr:`signal_width`
entries are the logged signals (τ_PD, Ĝ, τ_NN, W, ...), named by :attr:`signals`.

Model requests. A law that needs its nominal model (Ĝ(q), RNEA, the regressor Y) lists
requests (:attr:`LawProgram.requests`): which Pinocchio function, on which inputs (the
measurement, or parts of the memory that ``prepare`` wrote), into which part of the memory.
The engine evaluates them between ``prepare`` and ``torque`` (one C call per run and request
in the compiled loop, :class:`~pdrbf_pin.plant.ModelBatch` in the Python loop), so the law's
kernels stay pure arithmetic and the dynamics stay Pinocchio's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: The law codes the compiled dispatcher (:func:`pdrbf_pin.laws.law_torque`) switches on.
LAW_PD = 0
LAW_PDG = 1
LAW_RBF_PER_JOINT = 2
LAW_RBF_STACKED = 3
LAW_PID = 4
LAW_PIDG = 5
LAW_CTC = 6
LAW_ADAPTIVE_GRAVITY = 7
LAW_SLOTINE_LI = 8
LAW_FILTERED_RBF = 9

#: The model services of a request: Ĝ(q) (n,), RNEA(q, v, a) (n,), regressor Y(q, v, a)
#: (n·10n,), all of the nominal model, without damping.
SERVICE_GRAVITY = 0
SERVICE_INVERSE_DYNAMICS = 1
SERVICE_REGRESSOR = 2
#: A request's input that is the measurement (q_m or v_m) rather than a memory part.
MEASURED = -1
#: The columns of :attr:`LawProgram.requests`.
REQUEST_COLUMNS = ("service", "q", "v", "a", "out")


@dataclass(frozen=True)
class Signal:
    """One logged signal: ``memory[b, offset : offset + prod(shape)]`` as ``shape``."""

    name: str
    shape: tuple[int, ...]
    offset: int

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


@dataclass(frozen=True, eq=False)
class LawProgram:
    """A built-in law in the form both engine loops run (see the module docstring).

    Attributes:
        kind: The law's code (``LAW_*``).
        ints: Integer sizes, ``(i,)`` int64 (n, M, ...).
        reals: Parameters, ``(r,)`` float64 (gains, centres, widths, ...), in the law's units.
        initial: One run's memory at t = 0, ``(w,)`` float64.
        signals: The logged signals, in order, laid out from offset 0.
        requests: The model requests, ``(R, 5)`` int64 rows of :data:`REQUEST_COLUMNS`:
            service, then the memory offsets of q, v, a (:data:`MEASURED`: the measurement;
            :data:`MEASURED` (-1) also where Ĝ has no v or a) and of the output.
        nominal: The model the requests evaluate (``ArmModel``), when there are any.
        uses_period: Whether the update steps by the control period T_c.
        state: (offset, size) in the memory of a continuous-time law's state z; size 0: the
            law is discrete-time.
    """

    kind: int
    ints: np.ndarray
    reals: np.ndarray
    initial: np.ndarray
    signals: tuple[Signal, ...]
    requests: np.ndarray
    nominal: Any = None
    uses_period: bool = False
    state: tuple[int, int] = (0, 0)

    @property
    def continuous(self) -> bool:
        """Whether the law is continuous-time (its state integrated with the plant)."""
        return self.state[1] > 0

    @property
    def signal_width(self) -> int:
        """The first entries of a run's memory that hold its signals."""
        return sum(signal.size for signal in self.signals)

    def memory(self, batch: int) -> np.ndarray:
        """B runs' memory at t = 0, ``(B, w)``."""
        return np.repeat(self.initial[None], batch, axis=0)

    def views(self, memory: np.ndarray) -> dict[str, np.ndarray]:
        """Each signal of ``memory (B, w)`` (or a log ``(B, K, w)``) as ``(..., *shape)``."""
        lead = memory.shape[:-1]
        return {
            signal.name: memory[..., signal.offset : signal.offset + signal.size].reshape(
                *lead, *signal.shape
            )
            for signal in self.signals
        }


class ProgramBuilder:
    """Lays out a law's parameters and memory, and records each part's offset in ``ints``.

    ``ints[slot]`` is the offset of the part named by that slot (in ``reals`` or in the
    memory; -1 when the law has no such part), or an integer parameter (:meth:`integer`), so
    that the kernels read every offset from ``ints`` and the layout exists once, here. Signals
    come first in the memory, in the order they are added.
    """

    def __init__(self, kind: int, slots: int, sizes: tuple[int, ...]):
        self.kind = kind
        self._ints = np.full(slots, -1, dtype=np.int64)
        self._ints[: len(sizes)] = sizes
        self._reals: list[np.ndarray] = []
        self._real_size = 0
        self._parts: list[tuple[int, str, tuple[int, ...], np.ndarray | None, bool]] = []
        self._requests: list[tuple[int, int | None, int | None, int | None, int]] = []

    def real(self, slot: int, values: object) -> None:
        """Parameters (any shape, flattened C-order) at ``ints[slot]``."""
        array = np.asarray(values, dtype=float).ravel()
        self._ints[slot] = self._real_size
        self._reals.append(array)
        self._real_size += array.shape[0]

    def integer(self, slot: int, value: int) -> None:
        """An integer parameter (a size, a switch) at ``ints[slot]``."""
        self._ints[slot] = int(value)

    def memory(
        self,
        slot: int,
        name: str,
        shape: tuple[int, ...],
        initial: object = None,
        *,
        signal: bool = False,
    ) -> None:
        """A part of each run's memory (zeros unless ``initial``) at ``ints[slot]``."""
        values = None if initial is None else np.asarray(initial, dtype=float)
        if values is not None and values.size != int(np.prod(shape)):
            raise ValueError(f"{name}: {values.size} initial values for shape {shape}")
        self._parts.append((slot, name, shape, values, signal))

    def request(
        self,
        service: int,
        out: int,
        q: int | None = None,
        v: int | None = None,
        a: int | None = None,
    ) -> None:
        """A model request into the memory part at slot ``out``; its inputs are memory parts
        at slots ``q``, ``v``, ``a`` (``None``: the measured q_m, v_m; a is unused by Ĝ and
        required by the others)."""
        if service != SERVICE_GRAVITY and a is None:
            raise ValueError("RNEA and the regressor need an acceleration part (a)")
        self._requests.append((service, q, v, a, out))

    def build(
        self, nominal: Any = None, *, uses_period: bool = False, state: int | None = None
    ) -> LawProgram:
        """The program; ``nominal``: the model of its requests; ``uses_period``: the update
        steps by T_c; ``state``: the slot of the memory part that is a continuous-time law's
        state z."""
        ordered = [part for part in self._parts if part[4]]
        ordered += [part for part in self._parts if not part[4]]
        chunks, signals, offset = [], [], 0
        state_part = (0, 0)
        for slot, name, shape, initial, is_signal in ordered:
            size = int(np.prod(shape))
            if slot == state:
                state_part = (offset, size)
            chunks.append(np.zeros(size) if initial is None else initial.ravel())
            self._ints[slot] = offset
            if is_signal:
                signals.append(Signal(name, shape, offset))
            offset += size
        ints = self._ints

        def at(slot: int | None) -> int:
            return MEASURED if slot is None else int(ints[slot])

        requests = np.array(
            [(service, at(q), at(v), at(a), at(out)) for service, q, v, a, out in self._requests],
            dtype=np.int64,
        ).reshape(-1, len(REQUEST_COLUMNS))
        return LawProgram(
            kind=self.kind,
            ints=self._ints.copy(),
            reals=np.concatenate(self._reals) if self._reals else np.zeros(0),
            initial=np.concatenate(chunks) if chunks else np.zeros(0),
            signals=tuple(signals),
            requests=requests,
            nominal=nominal,
            uses_period=uses_period,
            state=state_part,
        )
