"""How a reproduced value is judged against the published one, shared by the reproduction
(:mod:`pdrbf_pin.reproduction`, which computes the comparisons) and its diagnoses
(:mod:`pdrbf_pin.diagnosis`, which explains them): kept below both so that neither imports the
other for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, TypeVar

#: Relative difference beyond which a value is flagged as not reproduced (a fraction: 0.05 is
#: 5 %).
FLAG_THRESHOLD = 0.05


class _Agreement(Protocol):
    """What :func:`closest_variant` reads of a variant's agreement with a table."""

    @property
    def diverged(self) -> tuple[str, ...]: ...

    @property
    def within(self) -> int: ...

    @property
    def worst(self) -> float: ...


_Row = TypeVar("_Row", bound=_Agreement)


def closest_variant(rows: Sequence[_Row]) -> _Row | None:
    """The variant closest to the table among those that did not diverge (None: all did):
    the most values within :data:`FLAG_THRESHOLD`, then the smallest largest difference."""
    candidates = [row for row in rows if not row.diverged]
    return min(candidates, key=lambda row: (-row.within, row.worst), default=None)
