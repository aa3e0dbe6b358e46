"""A built-in law as data: its parameters and its per-run memory, laid out flat.

A law is three pure functions over explicit arrays (see :mod:`pdrbf_pin.laws`):

* ``init``: :attr:`LawProgram.initial`, one run's memory at t = 0 (the engine repeats it for
  B runs: ``memory (B, w)``);
* ``torque(ints, reals, memory[b], q_m, v_m, q_d, v_d, a_d, tau)``: the torque of this sample
  from the measurement and the reference; writes its signals into ``memory[b]``;
* ``update(ints, reals, memory[b], period)``: the adaptation after the sample, with the
  engine's control period T_c [s].

``memory[b]`` is laid out as [signals | state | scratch]: its first :attr:`signal_width`
entries are the logged signals (τ_PD, Ĝ, τ_NN, W, ...), named by :attr:`signals`. A law that
needs the nominal gravity Ĝ(q_m) names where in the memory the engine writes it before the
torque (:attr:`gravity_offset`); the engine computes it with Pinocchio (one C call per run in
the compiled loop, :class:`~pdrbf_pin.plant.ModelBatch` in the Python loop), so the law itself
stays pure arithmetic.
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
        gravity_offset: Where the engine writes Ĝ(q_m) [N·m] ``(n,)`` before the torque;
            -1: the law needs no gravity.
        nominal: The model Ĝ comes from (``ArmModel``), when ``gravity_offset >= 0``.
        uses_period: Whether the update steps by the control period T_c.
    """

    kind: int
    ints: np.ndarray
    reals: np.ndarray
    initial: np.ndarray
    signals: tuple[Signal, ...]
    gravity_offset: int = -1
    nominal: Any = None
    uses_period: bool = False

    @property
    def width(self) -> int:
        """w, the memory per run."""
        return int(self.initial.shape[0])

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
    memory; -1 when the law has no such part), so that the kernels read every offset from
    ``ints`` and the layout exists once, here. Signals come first in the memory, in the order
    they are added.
    """

    def __init__(self, kind: int, slots: int, sizes: tuple[int, ...]):
        self.kind = kind
        self._ints = np.full(slots, -1, dtype=np.int64)
        self._ints[: len(sizes)] = sizes
        self._reals: list[np.ndarray] = []
        self._real_size = 0
        self._parts: list[tuple[int, str, tuple[int, ...], np.ndarray | None, bool]] = []

    def real(self, slot: int, values: object) -> None:
        """Parameters (any shape, flattened C-order) at ``ints[slot]``."""
        array = np.asarray(values, dtype=float).ravel()
        self._ints[slot] = self._real_size
        self._reals.append(array)
        self._real_size += array.shape[0]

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
        self._parts.append((slot, name, shape, values, signal))

    def build(
        self, nominal: Any = None, gravity_slot: int | None = None, *, uses_period: bool = False
    ) -> LawProgram:
        """The program; ``gravity_slot`` names the memory part the engine fills with Ĝ;
        ``uses_period``: the update steps by T_c."""
        ordered = [part for part in self._parts if part[4]]
        ordered += [part for part in self._parts if not part[4]]
        chunks, signals, offset = [], [], 0
        for slot, name, shape, initial, is_signal in ordered:
            size = int(np.prod(shape))
            chunks.append(np.zeros(size) if initial is None else initial.ravel())
            self._ints[slot] = offset
            if is_signal:
                signals.append(Signal(name, shape, offset))
            offset += size
        gravity = -1 if gravity_slot is None else int(self._ints[gravity_slot])
        return LawProgram(
            kind=self.kind,
            ints=self._ints.copy(),
            reals=np.concatenate(self._reals) if self._reals else np.zeros(0),
            initial=np.concatenate(chunks) if chunks else np.zeros(0),
            signals=tuple(signals),
            gravity_offset=gravity,
            nominal=nominal,
            uses_period=uses_period,
        )
