"""The plant's integrators, one registry entry each: name, order, stability bound, the numpy
stepper of the fallback and the code of the compiled plant step.

Each integrator exists twice, by design: once in C++ (``step_row`` of
``pdrbf_pin/_native.cpp``, the compiled plant step, selected by :attr:`Integrator.code`) and
once here in numpy (:attr:`Integrator.step`, used by the numpy fallback and by the
continuous-time laws' joint integration), with the same operations in the same order, so both
give the same bits (``tests/test_native.py``). Nothing else integrates the plant. The file
schema's choices (``integrator = "..."``) are :data:`NAMES`, and ``plant_step = "auto"``
takes :attr:`Integrator.stability_limit`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import SimulationError

State = tuple[np.ndarray, ...]
Slopes = Callable[[State], State]

#: The distinct times within a step at which an integrator evaluates its slopes, as fractions
#: of the step h: a continuous-time law's reference is sampled there, at index
#: ``len(STAGE_NODES)·sub-step + node`` (``kStageNodes`` in ``_native.cpp``).
STAGE_NODES: tuple[float, ...] = (0.0, 0.5, 1.0)


def rk4(slopes: Slopes, state: State, h: float) -> State:
    """One classical Runge-Kutta step of x' = slopes(x) over h [s], for a tuple of arrays.

    In this order (the compiled plant step does the same)::

        k1 = slopes(x)
        k2 = slopes(x + half*k1);  k3 = slopes(x + half*k2);  k4 = slopes(x + h*k3)
        x + sixth*(k1 + 2.0*(k2 + k3) + k4)        half = 0.5*h, sixth = h/6.0

    element-wise per array of the tuple. A time-varying right-hand side can carry the time
    as one more 0-d array in ``state`` with slope ``1.0`` (stages at t, t + h/2, t + h).

    Returns:
        The new state (new arrays; ``state`` is not modified).
    """
    half, sixth = 0.5 * h, h / 6.0
    k1 = slopes(state)
    k2 = slopes(tuple(x + half * k for x, k in zip(state, k1, strict=True)))
    k3 = slopes(tuple(x + half * k for x, k in zip(state, k2, strict=True)))
    k4 = slopes(tuple(x + h * k for x, k in zip(state, k3, strict=True)))
    return tuple(
        x + sixth * (a + 2.0 * (b + c) + d)
        for x, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
    )


def semi_implicit_euler(slopes: Slopes, state: State, h: float) -> State:
    """One semi-implicit (symplectic) Euler step of a mechanical state ``(q, v, *others)``.

    With ``(_, a, *rates) = slopes(state)``: v⁺ = v + h·a, then q⁺ = q + h·v⁺ (the new
    velocity); any further arrays (e.g. a controller's state) take an explicit Euler step,
    x⁺ = x + h·ẋ. The first slope (q̇ = v) is not used.

    Returns:
        The new state (new arrays; ``state`` is not modified).
    """
    if len(state) < 2:
        raise SimulationError(
            f"expected a state (q, v, ...), got {len(state)} array(s)", field="state"
        )
    rates = slopes(state)
    v = state[1] + h * rates[1]
    q = state[0] + h * v
    others = tuple(x + h * k for x, k in zip(state[2:], rates[2:], strict=True))
    return (q, v, *others)


@dataclass(frozen=True)
class Integrator:
    """One fixed-step integrator of the plant.

    Attributes:
        name: Its name in experiment files and settings.
        order: Order of accuracy.
        stability_limit: h·λ bound on a real pole -λ (a damped joint) [-]: RK4's stability
            interval on the negative real axis is [-2.785, 0]; semi-implicit Euler's
            velocity update needs hλ ≤ 2.
        step: The numpy stepper ``(slopes, state, h) -> state``.
        code: The compiled plant step's code for it (``_native.cpp``'s ``Integrator``).
        stages: For each of its slope evaluations in turn, the index in :data:`STAGE_NODES`
            of that stage's time.
        description: One line for the documentation.
    """

    name: str
    order: int
    stability_limit: float
    step: Callable[[Slopes, State, float], State]
    code: int
    stages: tuple[int, ...]
    description: str


#: The integrators, by name.
INTEGRATORS: dict[str, Integrator] = {
    entry.name: entry
    for entry in (
        Integrator("rk4", 4, 2.785, rk4, 1, (0, 1, 1, 2), "classical Runge-Kutta, 4 ABA per step"),
        Integrator(
            "semi_implicit_euler",
            1,
            2.0,
            semi_implicit_euler,
            0,
            (0,),
            "semi-implicit (symplectic) Euler, 1 ABA per step",
        ),
    )
}
#: Their names, in order (the file schema's choices).
NAMES: tuple[str, ...] = tuple(INTEGRATORS)
#: The default integrator.
DEFAULT = "rk4"


def integrator(name: object, field: str = "integrator") -> Integrator:
    """The entry named ``name``, or a SimulationError listing the choices."""
    entry = INTEGRATORS.get(name) if isinstance(name, str) else None
    if entry is None:
        raise SimulationError(f"unknown integrator {name!r}; expected one of {NAMES}", field=field)
    return entry
