"""Exception hierarchy of the toolkit.

Every error the toolkit raises on purpose is a :class:`PdrbfError`. Each carries the data that
locates the problem (file, field, value) so that callers can act on it, and its ``str`` is one
line that a command-line user can read without a traceback.
"""

from __future__ import annotations

from pathlib import Path


class PdrbfError(Exception):
    """Base class of the toolkit's errors.

    Attributes:
        source: File, robot name or other origin of the problem, or ``None``.
        field: Element, key or argument at fault, or ``None``.
    """

    def __init__(
        self, message: str, *, source: str | Path | None = None, field: str | None = None
    ):
        self.message = message
        self.source = None if source is None else str(source)
        self.field = field
        super().__init__(self._one_line())

    def _one_line(self) -> str:
        where = ": ".join(part for part in (self.source, self.field) if part)
        text = f"{where}: {self.message}" if where else self.message
        return " ".join(text.split())


class ModelError(PdrbfError):
    """A robot description cannot be loaded or is not an arm the toolkit supports."""


class UrdfError(ModelError):
    """A URDF file is missing, malformed, or holds physically invalid values."""


class UnknownRobotError(ModelError):
    """A robot name that example-robot-data (as used here) does not provide."""


class PerturbationError(PdrbfError):
    """A perturbation specification names an unknown element or an invalid value."""


class ConfigError(PdrbfError):
    """An experiment file or an override has an unknown key, a wrong type or a bad value."""


class SimulationError(PdrbfError):
    """A simulation was asked for with inconsistent settings."""


class ResultsError(PdrbfError):
    """A results directory is missing or lacks the signals an operation needs."""


class VerificationError(PdrbfError):
    """A verification was asked for with invalid settings (not a failed check)."""
