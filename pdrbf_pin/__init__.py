"""pdrbf-pin: adaptive PD+G and RBF-network control of robot manipulators, on Pinocchio."""

from .errors import PdrbfError
from .model import ArmModel

__all__ = ["ArmModel", "PdrbfError"]
__version__ = "0.1.0"
