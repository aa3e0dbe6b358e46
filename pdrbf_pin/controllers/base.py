"""The common base of discrete-time joint controllers.

A controller is sampled once per control period by the simulator, which holds its torque over
the plant's integration sub-steps (zero-order hold). A sample has two halves, both concrete
here: :meth:`Controller.compute` returns the torque (subclasses implement ``_torque``) and
:meth:`Controller.commit` lets the controller adapt once (``_adapt``) and counts the sample.
:meth:`Controller.step` does both. The simulator calls ``compute``, logs the signals (so a
logged W is the one that produced that sample's torque), then ``commit``: an adaptive law
therefore runs once per sample, never inside an integrator stage.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from ..errors import ConfigError

#: Natural frequency [rad/s] and damping ratio of the default joint gains.
DEFAULT_OMEGA = 10.0
DEFAULT_ZETA = 1.0


def default_joint_gains(
    nominal: object, q0: np.ndarray, omega: float = DEFAULT_OMEGA, zeta: float = DEFAULT_ZETA
) -> tuple[np.ndarray, np.ndarray]:
    """PD gains for an arm given none: K_p,i = ω²·D_ii(q0), K_d,i = 2ζω·D_ii(q0).

    Each joint, seen alone with its diagonal inertia, then behaves as a second-order system of
    natural frequency ω [rad/s] and damping ratio ζ (defaults 10 rad/s, 1). Returns
    (K_p [N·m/rad], K_d [N·m·s/rad]), each ``(n,)``.
    """
    inertia = np.diag(nominal.mass_matrix(q0))  # type: ignore[attr-defined]
    return omega**2 * inertia, 2.0 * zeta * omega * inertia


def gain_vector(values: object, n: int, name: str, *, positive: bool = True) -> np.ndarray:
    """A per-joint gain as an ``(n,)`` array; a scalar is broadcast to every joint."""
    array = np.asarray(values, dtype=float)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise ConfigError(
            f"expected {n} values (one per joint) or one number, "
            f"got {np.asarray(values).tolist()}",
            field=name,
        )
    if not np.all(np.isfinite(array)) or (positive and np.any(array <= 0.0)):
        kind = "positive" if positive else "finite"
        raise ConfigError(f"expected {kind} values, got {array.tolist()}", field=name)
    return array


class Controller(ABC):
    """A discrete-time joint-torque controller for an ``n``-joint arm.

    Subclasses implement :meth:`_torque` (and :meth:`_adapt` if they learn), and fill the
    arrays of :attr:`signals` (their internal torques and weights) when computing.

    Attributes:
        kind: Name used in experiment files (``pd``, ``pdg``, ``pdg_rbfnn``, ...).
        n: Number of joints.
        samples: Control samples taken since the last :meth:`reset` (= adaptation steps).
        signals: Name → current value of each logged internal signal.
    """

    kind: ClassVar[str] = ""

    def __init__(self, n: int):
        self.n = n
        self.samples = 0
        self.signals: dict[str, np.ndarray] = {}

    def step(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        """One control sample: the torque [N·m] ``(n,)`` to hold until the next sample.

        Args:
            q, v: Measured joint positions [rad] and velocities [rad/s].
            q_d, v_d, a_d: Reference position, velocity, acceleration at this sample.
        """
        tau = self.compute(q, v, q_d, v_d, a_d)
        self.commit()
        return tau

    def compute(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        """The torque [N·m] ``(n,)`` of this sample, without adapting (see :meth:`step`)."""
        return self._torque(q, v, q_d, v_d, a_d)

    def commit(self) -> None:
        """Close the sample: adapt once (after :meth:`compute`) and count it."""
        self._adapt()
        self.samples += 1

    @abstractmethod
    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        """The torque of this sample; also updates :attr:`signals`."""

    def _adapt(self) -> None:  # noqa: B027 (a hook: non-learning controllers keep it empty)
        """Update learned parameters once per sample, after :meth:`_torque` (default: none)."""

    def reset(self) -> None:
        """Return to the initial state (weights, counters)."""
        self.samples = 0

    def describe(self) -> dict[str, object]:
        """Parameters, for the resolved experiment and the report."""
        return {"kind": self.kind}


class ContinuousController(Controller):
    """A controller with a continuous-time internal state z (e.g. adaptive weights Ẇ = ...).

    The simulator integrates [q, q̇, z] together with the plant's integrator, evaluating the
    law at every integrator stage (no zero-order hold): the continuous law is integrated
    correctly alongside the plant. :meth:`compute` (used for logging at the samples) evaluates
    the law at the current state.

    Subclasses implement :meth:`evaluate` and own :attr:`state` (a flat ``(p,)`` array).
    """

    state: np.ndarray

    @abstractmethod
    def evaluate(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        state: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(τ [N·m] ``(n,)``, ż ``(p,)``) at this state; also updates :attr:`signals`."""

    def _torque(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        tau, _ = self.evaluate(q, v, q_d, v_d, a_d, self.state)
        return tau
