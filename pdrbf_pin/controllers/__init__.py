"""Controllers, one law per module, sharing :class:`~pdrbf_pin.controllers.base.Controller`."""

from .adaptive import FilteredRBFController
from .adaptive_gravity import AdaptiveGravityController
from .base import ContinuousController, Controller, default_joint_gains
from .computed_torque import ComputedTorqueController
from .pd import PAPER_KD, PAPER_KP, PDController, PDGravityController
from .pid import PIDController, PIDGravity2DOFController, PIDGravityController
from .rbf import RBFNNController
from .slotine_li import SlotineLiController

#: Controller kinds by the name used in experiment files and output.
CONTROLLER_KINDS: dict[str, type[Controller]] = {
    cls.kind: cls
    for cls in (
        PDController,
        PDGravityController,
        ComputedTorqueController,
        RBFNNController,
        FilteredRBFController,
        PIDController,
        PIDGravity2DOFController,
        PIDGravityController,
        AdaptiveGravityController,
        SlotineLiController,
    )
}

__all__ = [
    "CONTROLLER_KINDS",
    "PAPER_KD",
    "PAPER_KP",
    "AdaptiveGravityController",
    "ComputedTorqueController",
    "ContinuousController",
    "Controller",
    "FilteredRBFController",
    "PDController",
    "PDGravityController",
    "PIDController",
    "PIDGravity2DOFController",
    "PIDGravityController",
    "RBFNNController",
    "SlotineLiController",
    "default_joint_gains",
]
