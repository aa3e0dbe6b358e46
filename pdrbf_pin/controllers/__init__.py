"""Controllers, one law per module, sharing :class:`~pdrbf_pin.controllers.base.Controller`."""

from .base import Controller
from .pd import PAPER_KD, PAPER_KP, PDController, PDGravityController
from .rbf import RBFNNController

#: Controller kinds by the name used in experiment files and output.
CONTROLLER_KINDS: dict[str, type[Controller]] = {
    cls.kind: cls for cls in (PDController, PDGravityController, RBFNNController)
}

__all__ = [
    "CONTROLLER_KINDS",
    "PAPER_KD",
    "PAPER_KP",
    "Controller",
    "PDController",
    "PDGravityController",
    "RBFNNController",
]
