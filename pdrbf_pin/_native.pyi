"""Types of the compiled extension (pdrbf_pin/_native.cpp); use pdrbf_pin.plant instead."""

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

PINOCCHIO_VERSION: str
EIGEN_VERSION: str
EIGEN_SIMD: str
BOOST_VERSION: int
WITH_COLLISION: bool
#: Addresses of the C entry points the compiled loop calls (pdrbf_pin.engine.native_calls).
ENTRY_POINTS: dict[str, int]
#: Stage rows per plant step of a continuous-time law's callback (integrators.STAGE_NODES).
STAGE_NODES: int

class PlantBatch:
    def __init__(
        self,
        models: Sequence[pin.Model],
        damping: np.ndarray,
        threads: int = 1,
        min_rows: int = 0,
        friction: np.ndarray | None = None,
        effort_limit: np.ndarray | None = None,
        friction_velocity: float = ...,
        spring_frames: np.ndarray | None = None,
        spring_anchor: np.ndarray | None = None,
        spring_stiffness: np.ndarray | None = None,
        spring_damping: np.ndarray | None = None,
        spring_steps: np.ndarray | None = None,
        kernel: tuple[int, int] | None = None,
        kernel_parameters: np.ndarray | None = None,
    ) -> None: ...
    @property
    def batch(self) -> int: ...
    @property
    def generated(self) -> bool: ...
    @property
    def n(self) -> int: ...
    @property
    def threads(self) -> int: ...
    @property
    def slots(self) -> int: ...
    @property
    def address(self) -> int: ...
    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        disturbance: np.ndarray | None,
        h: float,
        substeps: int,
        integrator: int,
        alive: np.ndarray,
        speed: np.ndarray,
        max_speed: float = ...,
        applied: np.ndarray | None = None,
        first_step: int = 0,
    ) -> int: ...
    def actuate(self, tau: np.ndarray, out: np.ndarray) -> None: ...
    def accelerations(
        self,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        alive: np.ndarray,
        out: np.ndarray,
        step: int = 0,
    ) -> None: ...

class ModelBatch:
    def __init__(
        self,
        model: pin.Model,
        batch: int,
        threads: int = 1,
        min_rows: int = 0,
        kernel: tuple[int, int, int] | None = None,
        kernel_parameters: np.ndarray | None = None,
    ) -> None: ...
    @property
    def batch(self) -> int: ...
    @property
    def generated(self) -> bool: ...
    @property
    def n(self) -> int: ...
    @property
    def nq(self) -> int: ...
    @property
    def threads(self) -> int: ...
    @property
    def slots(self) -> int: ...
    @property
    def address(self) -> int: ...
    def gravity(self, q: np.ndarray, out: np.ndarray) -> None: ...
    def inverse_dynamics(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, out: np.ndarray
    ) -> None: ...
    def regressor(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, out: np.ndarray) -> None: ...
