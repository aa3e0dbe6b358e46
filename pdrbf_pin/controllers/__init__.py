"""Controllers, one law per module, sharing :class:`~pdrbf_pin.controllers.base.Controller`."""

from .adaptive import FilteredRBFController
from .base import ContinuousController, Controller, default_joint_gains
from .computed_torque import ComputedTorqueController
from .pd import PAPER_KD, PAPER_KP, PDController, PDGravityController
from .rbf import RBFNNController

#: Controller kinds by the name used in experiment files and output.
CONTROLLER_KINDS: dict[str, type[Controller]] = {
    cls.kind: cls
    for cls in (
        PDController,
        PDGravityController,
        ComputedTorqueController,
        RBFNNController,
        FilteredRBFController,
    )
}

__all__ = [
    "CONTROLLER_KINDS",
    "PAPER_KD",
    "PAPER_KP",
    "ComputedTorqueController",
    "ContinuousController",
    "Controller",
    "FilteredRBFController",
    "PDController",
    "PDGravityController",
    "RBFNNController",
    "default_joint_gains",
]
