"""Controller types by the name used in experiment files: ``type`` → (config model, builder).

Each controller module owns the experiment-file schema of its controllers (a pydantic model
deriving from :class:`ControllerSettings`) and a builder ``build(config, nominal, context)``
that makes the controller on the nominal model; it lists them in ``CONTROLLER_TYPES``,
registered here first (lazily, in a fixed order). A user's controller plugs into the same
registry::

    class MyConfig(ControllerSettings):
        type: Literal["mine"]
        gain: Annotated[float, about("the gain", unit="N·m/rad")] = 1.0

    register("mine", MyConfig, lambda config, nominal, context: MyController(nominal, ...))

after which ``[controllers.x] type = "mine"`` is valid in any experiment file (the experiment
schema's discriminated union is built from the registry when a file is validated). The
meaning and unit (:func:`pdrbf_pin.field_meta.about`, or pydantic's own ``Field(description=…,
json_schema_extra={"unit": …})``) go into ``pdrbf schema`` and the experiment-file reference;
a field without them is listed with its type and default.
"""

from __future__ import annotations

import functools
import importlib
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import GenericAlias
from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args, get_origin

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from ..field_meta import about
from ..references import Reference

if TYPE_CHECKING:
    from ..model import ArmModel
    from .base import Controller

#: Per-joint numbers in controller tables ([N·m/rad], [rad], ... as each field says).
Vector = list[float]
#: Per-joint gains: a list, one number for every joint, or ``None`` (defaulted by the builder).
Gains = Vector | float | None

#: Modules whose ``CONTROLLER_TYPES`` are registered before any user type, in this order.
BUILTIN_MODULES = (
    "pd",
    "computed_torque",
    "rbf",
    "adaptive",
    "pid",
    "adaptive_gravity",
    "slotine_li",
    "custom",
)


class ControllerSettings(BaseModel):
    """Base of controller tables: strict (unknown keys are errors) and frozen.

    Subclasses declare ``type`` first, as a ``Literal`` of the names they are registered
    under, then their fields, each with its meaning and unit as metadata
    (:func:`pdrbf_pin.field_meta.about`).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)

    type: str
    label: Annotated[
        str | None,
        about(
            "the name figures, legends and pages show (default: the built-in controller's "
            "name, or the table's key)"
        ),
    ] = None


def rectangular(value: Any) -> Any:
    """``value`` if it is a number or a rectangular nest of lists; else ``ValueError`` saying
    it is ragged (for matrix fields of controller tables: centres, widths, weights)."""
    level = [value]
    depth = 0
    while any(isinstance(item, list) for item in level):
        if not all(isinstance(item, list) for item in level):
            raise ValueError(f"ragged: mixes numbers and lists at depth {depth}, got {value!r}")
        lengths = list(dict.fromkeys(len(item) for item in level))
        if len(lengths) > 1:
            what = "rows" if depth == 1 else "matrices" if depth == 0 else "inner rows"
            sizes = " and ".join(map(str, lengths))
            raise ValueError(
                f"ragged: its {what} have {sizes} entries, expected equal lengths; got {value!r}"
            )
        level = [entry for item in level for entry in item]
        depth += 1
    return value


@dataclass(frozen=True)
class BuildContext:
    """What builders may need besides the table and the nominal model, for defaults.

    Attributes:
        q0: Initial joint positions [rad], ``(n,)`` (zeros when the file gives none): the
            configuration of :func:`~pdrbf_pin.controllers.base.default_joint_gains`.
        reference: The experiment's reference (for ``error_scale = "auto"``).
        times: Instants [s] over which defaults sample the reference, ``(T,)``.
        control_period: T_c [s], for laws written in continuous time and applied once per
            sample (an adaptation rate per second becomes T_c times it per sample).
    """

    q0: np.ndarray
    reference: Reference
    times: np.ndarray
    control_period: float = 1e-3

    def gains(self, nominal: ArmModel, kp: object, kd: object) -> tuple[object, object]:
        """(K_p, K_d) with an unset (``None``) one defaulted from the nominal inertia at q0
        (:func:`~pdrbf_pin.controllers.base.default_joint_gains`)."""
        if kp is not None and kd is not None:
            return kp, kd
        from .base import default_joint_gains

        default_kp, default_kd = default_joint_gains(nominal, self.q0)
        return (default_kp if kp is None else kp), (default_kd if kd is None else kd)


#: ``build(config, nominal, context)``: a fresh controller from its validated table.
Builder = Callable[[Any, "ArmModel", BuildContext], "Controller"]
#: ``tunable(config, controller)``: parameter name → current value, for ``pdrbf tune``.
Tunable = Callable[[Any, "Controller"], Mapping[str, object]]


@dataclass(frozen=True)
class ControllerType:
    """One registry entry.

    Attributes:
        name: The ``type`` of experiment files (also the default table key).
        config: The table's pydantic model (a :class:`ControllerSettings`).
        build: Makes the controller (see :data:`Builder`).
        description: One line for listings.
        tunable: The parameters ``pdrbf tune --params`` may search besides the common ones
            (kp, kd, alpha), with their current values; ``None``: the common ones only.
    """

    name: str
    config: type[ControllerSettings]
    build: Builder
    description: str = ""
    tunable: Tunable | None = None


_REGISTRY: dict[str, ControllerType] = {}
_builtins_loaded = False


def _type_names(config: type[ControllerSettings]) -> tuple[str, ...]:
    """The names a config model's ``type: Literal[...]`` accepts (empty if not a Literal)."""
    field = config.model_fields.get("type")
    annotation = None if field is None else field.annotation
    if annotation is None or get_origin(annotation) is not Literal:
        return ()
    return tuple(str(value) for value in get_args(annotation))


def register(
    name: str,
    config: type[ControllerSettings],
    build: Builder,
    *,
    description: str = "",
    replace: bool = False,
    tunable: Tunable | None = None,
) -> ControllerType:
    """Add controller type ``name``: its table model ``config`` and its ``build`` function.

    Raises:
        ValueError: ``name`` is taken (unless ``replace``), or ``config`` is not a
            :class:`ControllerSettings` whose ``type`` is a ``Literal`` accepting ``name``.
    """
    _ensure_builtins()
    if name in _REGISTRY and not replace:
        raise ValueError(f"controller type {name!r} is already registered")
    if not (isinstance(config, type) and issubclass(config, ControllerSettings)):
        raise ValueError(f"the config of {name!r} must derive from ControllerSettings")
    if name not in _type_names(config):
        raise ValueError(
            f"{config.__name__}.type must be a Literal accepting {name!r} (the discriminator)"
        )
    entry = ControllerType(name, config, build, description, tunable)
    _REGISTRY[name] = entry
    _controllers_adapter.cache_clear()
    return entry


def unregister(name: str) -> None:
    """Remove a registered type (a user's; for tests and plug-in reloads)."""
    _REGISTRY.pop(name, None)
    _controllers_adapter.cache_clear()


def _ensure_builtins() -> None:
    """Register the built-in modules' ``CONTROLLER_TYPES`` once, before any other type.

    Lazily, so that the controller modules can import this one (and in a fixed order, that of
    :data:`BUILTIN_MODULES`, whatever order the modules were imported in).
    """
    global _builtins_loaded
    if _builtins_loaded:
        return
    for module_name in BUILTIN_MODULES:
        module = importlib.import_module(f"{__package__}.{module_name}")
        for entry in module.CONTROLLER_TYPES:
            _REGISTRY[entry.name] = entry
    _builtins_loaded = True
    _controllers_adapter.cache_clear()


def registered() -> Mapping[str, ControllerType]:
    """Every registered type by name, built-ins first (a copy)."""
    _ensure_builtins()
    return dict(_REGISTRY)


def names() -> tuple[str, ...]:
    """The registered ``type`` names, built-ins first."""
    _ensure_builtins()
    return tuple(_REGISTRY)


def get(name: str) -> ControllerType:
    """The entry of ``name``. Raises ``KeyError`` when it is not registered."""
    _ensure_builtins()
    return _REGISTRY[name]


def config_union() -> Any:
    """The discriminated union (on ``type``) of every registered config model."""
    _ensure_builtins()
    models = list(dict.fromkeys(entry.config for entry in _REGISTRY.values()))
    union = functools.reduce(operator.or_, models)
    return Annotated[union, Field(discriminator="type")]


@functools.cache
def _controllers_adapter() -> TypeAdapter[dict[str, ControllerSettings]]:
    tables: Any = GenericAlias(dict, (str, config_union()))  # dict[str, the union]
    return TypeAdapter(tables)


def validate_configs(tables: object) -> dict[str, ControllerSettings]:
    """``{name: table}`` validated against the registered union (pydantic errors as usual)."""
    _ensure_builtins()
    return _controllers_adapter().validate_python(tables)


def build(config: ControllerSettings, nominal: ArmModel, context: BuildContext) -> Controller:
    """A fresh controller from its validated table, by its registered builder."""
    entry = get(config.type)
    return entry.build(config, nominal, context)


def tunable_parameters(config: ControllerSettings, controller: Controller) -> dict[str, object]:
    """The parameters of ``controller`` (built from ``config``) that its type declares
    tunable, name → current value (empty when it declares none: the common kp, kd, alpha)."""
    entry = get(config.type)
    return {} if entry.tunable is None else dict(entry.tunable(config, controller))
