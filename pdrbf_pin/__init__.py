"""pdrbf-pin: adaptive PD+G and RBF-network control of robot manipulators, on Pinocchio."""

from ._version import __version__
from .errors import PdrbfError
from .model import ArmModel

__all__ = ["ArmModel", "PdrbfError", "__version__"]
