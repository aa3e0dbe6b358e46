"""Exception hierarchy of the toolkit.

Every error the toolkit raises on purpose is a :class:`PdrbfError`. Each carries typed data
that locates the problem — :attr:`~PdrbfError.source` (the file, robot name or other origin),
:attr:`~PdrbfError.field` (the parameter or key at fault, as the library names it: ``count``,
``controllers.pdg.kp``; never a command-line flag) and :attr:`~PdrbfError.value` (the
offending value, where there is one) — so that callers can act on it, and its ``str`` is one
line that a command-line user can read without a traceback. The ``pdrbf`` command maps
parameter names to its flags.

Each class also derives from the matching built-in exception, so that library users can
catch them the usual way: bad values are :class:`ValueError` (:class:`ConfigError`,
:class:`ModelError`, ...), a missing file is also a :class:`FileNotFoundError`
(:class:`MissingFileError`, :class:`MissingResultsError`), an unknown robot a
:class:`LookupError`. Errors re-raised with more context keep the original as their
``__cause__``.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

#: ``value`` when an error has no offending value.
_NO_VALUE: Any = None


class PdrbfError(Exception):
    """Base class of the toolkit's errors.

    Attributes:
        message: What is wrong, without the location.
        source: File, robot name or other origin of the problem, or ``None``.
        field: Parameter, element or key at fault (the library's name), or ``None``.
        value: The offending value, or ``None`` when there is none.
    """

    def __init__(
        self,
        message: str,
        *,
        source: str | Path | None = None,
        field: str | None = None,
        value: Any = _NO_VALUE,
    ):
        self.message = message
        self.source = None if source is None else str(source)
        self.field = field
        self.value = value
        super().__init__(self._one_line())

    @property
    def parameter(self) -> str | None:
        """The parameter (or key) at fault: :attr:`field` under the name the API uses."""
        return self.field

    def _one_line(self) -> str:
        where = ": ".join(part for part in (self.source, self.field) if part)
        text = f"{where}: {self.message}" if where else self.message
        return " ".join(text.split())

    def __reduce__(self) -> tuple[Any, ...]:
        # Keep the typed data when the error crosses a process boundary (executors).
        return (
            _rebuild,
            (type(self), self.message, self.source, self.field, self.value),
            self.__dict__,
        )


def _rebuild(
    cls: type[PdrbfError], message: str, source: str | None, field: str | None, value: Any
) -> PdrbfError:
    return cls(message, source=source, field=field, value=value)


class ModelError(PdrbfError, ValueError):
    """A robot description cannot be loaded or is not an arm the toolkit supports."""


class UrdfError(ModelError):
    """A URDF file is missing, malformed, or holds physically invalid values."""


class UnknownRobotError(ModelError, LookupError):
    """A robot name that example-robot-data (as used here) does not provide."""


class PerturbationError(PdrbfError, ValueError):
    """A perturbation specification names an unknown element or an invalid value."""


class ConfigError(PdrbfError, ValueError):
    """An experiment file, an override or an argument has an unknown key, a wrong type or a
    bad value."""


class MissingFileError(ConfigError, FileNotFoundError):
    """A file the toolkit was asked to read does not exist."""


class SimulationError(PdrbfError, ValueError):
    """A simulation was asked for with inconsistent settings."""


class ResultsError(PdrbfError, ValueError):
    """A results directory is missing or lacks the signals an operation needs."""


class MissingResultsError(ResultsError, FileNotFoundError):
    """A results directory (or a file it should hold) does not exist."""


class VerificationError(PdrbfError, ValueError):
    """A verification was asked for with invalid settings (not a failed check)."""


def did_you_mean(word: object, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the choice closest to ``word``, or ``""`` (for every
    error line that names a wrong key, type or name)."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def listing(names: Sequence[str], limit: int = 3) -> str:
    """``"a, b, c and 2 more"``: the first ``limit`` of ``names`` (for every error or warning
    line that names several things)."""
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")
