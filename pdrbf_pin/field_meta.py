"""Units and meanings of the experiment files' fields, as pydantic field metadata.

A field of an experiment table (:mod:`pdrbf_pin.experiments.config`) or of a controller
table (:class:`~pdrbf_pin.controllers.registry.ControllerSettings`) says what it means and
its unit where it is declared::

    duration: Annotated[float, about("length of the run", unit="s")]

pydantic carries both into the JSON Schema (``description``, and ``unit`` beside it), which
``pdrbf schema`` prints and ``docs/experiment-files.md`` is generated from
(:mod:`pdrbf_pin.schema_docs`). Plain pydantic does the same:
``Field(description="…", json_schema_extra={"unit": "s"})``; a field with neither is still
documented (its type and default).
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

#: The JSON Schema keyword that carries a field's unit (beside ``description``).
UNIT = "unit"
#: The unit of a pure number.
DIMENSIONLESS = "dimensionless"


def about(description: str = "", *, unit: str | None = None) -> Any:
    """A pydantic ``Field`` (for ``Annotated[type, about(...)]``) with the field's meaning
    and, for a quantity, its unit (SI, angles in rad; :data:`DIMENSIONLESS` for a pure
    number)."""
    return Field(
        description=description or None,
        json_schema_extra={UNIT: unit} if unit is not None else None,
    )
