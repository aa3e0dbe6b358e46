"""Markdown tables of a JSON Schema's objects, for files written in TOML.

One row per key: its type in words (``list of numbers or number``; ``null`` branches left
out, as TOML has no null), its unit (the ``unit`` keyword beside ``description``, see
:mod:`pdrbf_pin.field_meta`; ``?`` for a number without one), its default and an example as
TOML, and its meaning. :mod:`pdrbf_pin.schema_docs` renders the experiment-file reference
with it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .field_meta import DIMENSIONLESS, UNIT


@dataclass(frozen=True)
class FieldDoc:
    """One key of an experiment-file table, as documented."""

    key: str
    type: str
    unit: str
    default: str
    example: str
    description: str
    required: bool
    numeric: bool
    has_unit: bool
    has_example: bool


def _branches(node: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The alternatives of a ``anyOf`` / ``oneOf`` node without ``null`` (TOML has none), or
    the node itself."""
    for keyword in ("anyOf", "oneOf"):
        if keyword in node:
            return [branch for branch in node[keyword] if branch.get("type") != "null"]
    return [node]


def type_text(node: Mapping[str, Any]) -> str:
    """A field's type in words, from its JSON Schema: ``number``, ``list of numbers``,
    ``"rk4" or "…"``, ``table``..."""
    branches = _branches(node)
    if branches != [node]:
        return " or ".join(dict.fromkeys(type_text(branch) for branch in branches))
    if "const" in node:
        return json.dumps(node["const"], ensure_ascii=False)
    if "enum" in node:
        return " or ".join(json.dumps(value, ensure_ascii=False) for value in node["enum"])
    if "$ref" in node:
        return "table"
    kind = node.get("type")
    if kind == "array":
        item = node.get("items", {})
        if item.get("type") == "array":
            if item.get("items", {}).get("type") == "array":
                return "list of matrices of numbers"
            return "matrix (list of rows) of numbers"
        return f"list of {_plural(type_text(item))}"
    if kind == "object":
        values = node.get("additionalProperties")
        return f"table of {_plural(type_text(values))}" if isinstance(values, dict) else "table"
    names = {"number": "number", "integer": "integer", "boolean": "boolean", "string": "string"}
    return names.get(str(kind), "any TOML value")


def _plural(text: str) -> str:
    words = {"number": "numbers", "integer": "integers", "string": "strings"}
    if text in words:
        return words[text]
    if " or " in text:
        return "(" + text + ")"
    if text.startswith("table of "):
        return "tables of " + text[len("table of ") :]
    return text


def _is_numeric(node: Mapping[str, Any]) -> bool:
    """Whether a value of this type can be a number (so that it has a unit)."""
    if node.get("type") in ("number", "integer"):
        return True
    children = [*node.get("anyOf", ()), *node.get("oneOf", ())]
    if isinstance(node.get("items"), dict):
        children.append(node["items"])
    if isinstance(node.get("additionalProperties"), dict):
        children.append(node["additionalProperties"])
    return any(_is_numeric(child) for child in children)


def toml_value(value: Any) -> str:
    """``value`` as an inline TOML value (``[0.5, 0.3]``, ``{mass = 2.0}``, ``"rk4"``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, Mapping):
        if not value:
            return "{}"
        items = ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }"
    if isinstance(value, Sequence):
        return "[" + ", ".join(toml_value(item) for item in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


_UNSET = object()


def _default_text(
    key: str, node: Mapping[str, Any], subtables: Mapping[str, str], required: bool
) -> str:
    if required:
        return "*required*"
    default = node.get("default", None)
    if default is None:
        return "unset"
    if key in subtables and ("$ref" in node or "oneOf" in node):
        if isinstance(default, dict) and list(default) == ["kind"]:
            return f"`kind = {toml_value(default['kind'])}`"
        return "all defaults"
    return f"`{toml_value(default)}`"


def field_docs(
    definition: Mapping[str, Any],
    *,
    examples: Sequence[Mapping[str, Any]] = (),
    subtables: Mapping[str, str] | None = None,
    defaults: Mapping[str, str] | None = None,
    descriptions: Mapping[str, str] | None = None,
) -> list[FieldDoc]:
    """The keys of a JSON Schema object ``definition``, in its order.

    Args:
        definition: The object's schema (``properties``, ``required``; each property's
            ``description``, ``unit`` and ``default``).
        examples: Example tables; the first that holds a key gives its example (else the
            default).
        subtables: Keys documented as tables of their own: key → their anchor.
        defaults: Key → the default's text, for keys whose default the schema cannot say
            (they count as optional).
        descriptions: Key → the meaning of a key whose schema has no ``description``.
    """
    subtables = subtables or {}
    defaults = defaults or {}
    descriptions = descriptions or {}
    needed = set(definition.get("required", ()))
    out = []
    for key, node in definition.get("properties", {}).items():
        numeric = _is_numeric(node) and key not in subtables
        unit = node.get(UNIT) if numeric else None
        required = key in needed and key not in defaults
        description = node.get("description", "") or descriptions.get(key, "")
        default = node.get("default", _UNSET) if not required else _UNSET
        example = next((table[key] for table in examples if key in table), _UNSET)
        if example is _UNSET and default is not None:
            example = default
        has_example = example is not _UNSET or key in subtables
        if key in subtables:
            example_text = f"[below](#{subtables[key]})"
        elif example is _UNSET:
            example_text = ""
        else:
            example_text = f"`{toml_value(example)}`"
        out.append(
            FieldDoc(
                key=key,
                type="table" if key in subtables else type_text(node),
                unit=(unit or "?") if numeric else "",
                default=defaults.get(key) or _default_text(key, node, subtables, required),
                example=example_text,
                description=description,
                required=required,
                numeric=numeric,
                has_unit=unit is not None,
                has_example=has_example,
            )
        )
    return out


# ---------------------------------------------------------------------------- Markdown


def rst_to_markdown(text: str) -> str:
    """Sphinx inline markup as Markdown: ``x`` → `x`, :role:`~a.b` → `b`, :role:`a.b` → `a.b`."""
    text = re.sub(r":[a-z]+:`~?([^`]*\.)?([^`.]+)`", lambda m: f"`{m.group(2)}`", text)
    return text.replace("``", "`")


def _cell(text: str) -> str:
    text = text.replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;")
    return " ".join(text.split())


def markdown_table(docs: Iterable[FieldDoc]) -> list[str]:
    """The Markdown table of ``docs``: key, type, unit, default, example, meaning."""
    rows = [
        "| key | type | unit | default | example | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for doc in docs:
        unit = "dimensionless" if doc.unit == DIMENSIONLESS else doc.unit
        cells = (f"`{doc.key}`", doc.type, unit or "—", doc.default, doc.example or "—",
                 doc.description)  # fmt: skip
        rows.append("| " + " | ".join(_cell(cell) for cell in cells) + " |")
    return rows
