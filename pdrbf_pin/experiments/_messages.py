"""Validation errors of experiment files as one plain line.

A pydantic :class:`~pydantic.ValidationError` is turned into a :class:`ConfigError` that names
the file's dotted key (``controllers.pdg.kp``), says in plain words what was expected (a
number, a list of numbers, one of 'step', 'sinusoid') and what was given, and, for an unknown
key, table or choice, the closest valid one (``unknown key 'durration' (did you mean
'duration'?)``). Pydantic's own vocabulary (``list[float]``, union tags, "Input should be a
valid …") never reaches the user.

The schema is walked from the root model, so tables added to it (and controller types added
to the registry) are described without changes here.
"""

from __future__ import annotations

import types
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from ..controllers import registry
from ..controllers.registry import ControllerSettings
from ..errors import ConfigError, did_you_mean

#: Pydantic error types that mean "a value of the wrong type": their message is what the
#: field expects (described from its annotation) and what was given.
TYPE_ERRORS = frozenset(
    {
        "bool_parsing",
        "bool_type",
        "dict_type",
        "float_parsing",
        "float_type",
        "int_from_float",
        "int_parsing",
        "int_parsing_size",
        "int_type",
        "list_type",
        "literal_error",
        "model_attributes_type",
        "model_type",
        "none_required",
        "string_type",
        "tuple_type",
    }
)
_MISSING = object()


def describe(annotation: Any) -> str:
    """What a value of ``annotation`` is, in plain words: ``a number or a list of numbers``."""
    annotation = _strip(annotation)
    origin = get_origin(annotation)
    if origin in (Union, types.UnionType):
        options = [arg for arg in get_args(annotation) if arg is not type(None)]
        texts = list(dict.fromkeys(describe(arg) for arg in sorted(options, key=_order)))
        return texts[0] if len(texts) == 1 else f"{', '.join(texts[:-1])} or {texts[-1]}"
    if origin is Literal:
        values = [repr(value) for value in get_args(annotation)]
        return values[0] if len(values) == 1 else f"one of {', '.join(values)}"
    if origin in (list, tuple, Sequence):
        args = get_args(annotation)
        return f"a list of {_plural(args[0])}" if args else "a list"
    if origin in (dict, Mapping) or _is_model(annotation):
        return "a table"
    return _SCALARS.get(annotation, "a value of another kind")


_SCALARS: dict[Any, str] = {
    float: "a number",
    int: "a whole number",
    str: "a string",
    bool: "true or false",
}
_PLURALS: dict[Any, str] = {
    float: "numbers",
    int: "whole numbers",
    str: "strings",
    bool: "true/false values",
}


def _plural(annotation: Any) -> str:
    annotation = _strip(annotation)
    if annotation in _PLURALS:
        return _PLURALS[annotation]
    if get_origin(annotation) in (list, tuple, Sequence) and get_args(annotation):
        return f"lists of {_plural(get_args(annotation)[0])}"
    if get_origin(annotation) in (Union, types.UnionType):
        options = [arg for arg in get_args(annotation) if arg is not type(None)]
        return " or ".join(dict.fromkeys(_plural(arg) for arg in options))
    return "tables" if get_origin(annotation) is dict or _is_model(annotation) else "values"


def _order(annotation: Any) -> int:
    """Scalars first, then lists and tables, then fixed choices."""
    annotation = _strip(annotation)
    if get_origin(annotation) is Literal:
        return 2
    return 0 if annotation in _SCALARS else 1


def _strip(annotation: Any) -> Any:
    """``annotation`` without ``Annotated[...]`` wrappers (``SerializeAsAny``, fields)."""
    while get_origin(annotation) is Annotated:
        annotation = get_args(annotation)[0]
    return annotation


def _is_model(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The models an annotation may hold (one, or the members of a union)."""
    annotation = _strip(annotation)
    if _is_model(annotation):
        return [annotation]
    if get_origin(annotation) in (Union, types.UnionType):
        return [arg for arg in map(_strip, get_args(annotation)) if _is_model(arg)]
    return []


def _tags(model: type[BaseModel], discriminator: str) -> tuple[str, ...]:
    field = model.model_fields.get(discriminator)
    if field is None or get_origin(field.annotation) is not Literal:
        return ()
    return tuple(str(value) for value in get_args(field.annotation))


class _Place:
    """Where a pydantic error location points in the schema.

    Attributes:
        key: The file's dotted key, as parts (union and list-index parts dropped).
        annotation: The annotation of the field at ``key`` (``None``: not in the schema).
        container: The model whose field ``key[-1]`` is (or would be, for an unknown key).
        discriminated: The union of models at ``key`` when the error is about its tag.
    """

    def __init__(self, root: type[BaseModel], location: Sequence[int | str]):
        self.key: list[str] = []
        self.container: type[BaseModel] | None = root
        self.annotation: Any = root
        self.unknown = False
        parts = list(location)
        index = 0
        while index < len(parts):
            part = parts[index]
            current = _strip(self.annotation)
            if _is_model(current):
                model: type[BaseModel] = current
                if issubclass(model, ControllerSettings) and str(part) in registry.names():
                    # The registry's union on ``type``: pydantic's location names the type.
                    self.annotation = self.container = registry.get(str(part)).config
                    index += 1
                    continue
                self.container = model
                self.key.append(str(part))
                if str(part) not in model.model_fields:
                    self.unknown, self.annotation = True, None
                    return
                self.annotation = model.model_fields[str(part)].annotation
                index += 1
                continue
            models = _models(current)
            chosen = next(
                (
                    model
                    for model in models
                    if any(str(part) in _tags(model, name) for name in ("kind", "type"))
                ),
                None,
            )
            if chosen is None:  # a plain union's table (``str | StudyTest``): by its name
                chosen = next((model for model in models if model.__name__ == part), None)
            if chosen is not None:  # a union's branch, named by its tag or its model
                self.annotation = chosen
                index += 1
                continue
            branch = _table_branch(current, part)
            if branch is not None:  # a table or a list of tables ([[disturbance]]): which
                if isinstance(part, int) and self.key:
                    self.key[-1] += f"[{part}]"
                self.annotation = branch
                index += 1
                continue
            options = (
                [arg for arg in get_args(current) if arg is not type(None)]
                if get_origin(current) in (Union, types.UnionType)
                else [current]
            )
            single = _strip(options[0]) if len(options) == 1 else None
            if single is not None and get_origin(single) is dict and isinstance(part, str):
                self.key.append(part)
                self.annotation = get_args(single)[1] if get_args(single) else Any
                index += 1
                continue
            # A union branch ("list[float]") or a list index: the field is what is at ``key``.
            return


def _table_branch(annotation: Any, part: int | str) -> Any:
    """Where ``part`` of a location leads in a field that takes a table or a list of tables
    (``[disturbance]`` or ``[[disturbance]]``): the union of tables, the list of them, or,
    from a list and an index, its item; ``None`` elsewhere."""
    origin = get_origin(annotation)
    if isinstance(part, int):
        item = get_args(annotation)[0] if origin is list and get_args(annotation) else None
        return item if item is not None and _models(item) else None
    if origin not in (Union, types.UnionType) or not isinstance(part, str):
        return None
    for option in map(_strip, get_args(annotation)):
        if part.startswith("tagged-union[") and _models(option):
            return option
        listed = get_origin(option) is list and get_args(option)
        if part.startswith("list[") and listed and _models(get_args(option)[0]):
            return option
    return None


def _other_branch(error: Mapping[str, Any]) -> bool:
    """Whether ``error`` only says that the value is not of the union's other branch (a list
    given where a table is also accepted, or the reverse; a table where a string is)."""
    last = error["loc"][-1] if error["loc"] else None
    return isinstance(last, str) and (
        (error["type"] == "list_type" and last.startswith("list[tagged-union["))
        or (error["type"] == "model_attributes_type" and last.startswith("tagged-union["))
        or (
            error["type"] == "string_type"
            and last == "str"
            and isinstance(error.get("input"), Mapping)
        )
    )


def explain(
    exc: ValidationError,
    root: type[BaseModel],
    raw: Mapping[str, Any] | None,
    source: str | Path | None,
) -> ConfigError:
    """One :class:`ConfigError` for ``exc`` (raised validating ``raw`` against ``root``)."""
    errors = exc.errors()
    # A table or a list of tables: the branch the value is not of says nothing about it.
    errors = [error for error in errors if not _other_branch(error)] or errors
    # An unknown key first: a typo in a required key also reports the key as missing.
    chosen = next(
        (error for error in errors if error["type"] == "extra_forbidden"),
        next(
            (error for error in errors if error["type"].startswith("union_tag")),
            errors[0],
        ),
    )
    place = _Place(root, chosen["loc"])
    key = ".".join(place.key) or None
    given = _lookup(raw, place.key)
    if given is _MISSING:
        given = chosen.get("input")
    kind = chosen["type"]
    if kind == "extra_forbidden":
        valid = list(place.container.model_fields) if place.container is not None else []
        what = "table" if isinstance(given, Mapping) else "key"
        word = place.key[-1] if place.key else str(chosen["loc"][-1])
        hint = did_you_mean(word, valid)
        message = f"unknown {what} {word!r}{hint}" if hint else f"unknown {what}"
        if valid:
            message += f"; valid keys here: {', '.join(valid)}"
        return ConfigError(message, source=source, field=key, value=given)
    if kind.startswith("union_tag"):
        discriminator = str(chosen.get("ctx", {}).get("discriminator", "'kind'")).strip("'")
        tags = [tag for model in _models(place.annotation) for tag in _tags(model, discriminator)]
        field = ".".join([*place.key, discriminator])
        expected = ", ".join(repr(tag) for tag in tags)
        if kind == "union_tag_not_found":
            return ConfigError(
                f"required key is missing; expected one of {expected}", source=source, field=field
            )
        tag = chosen.get("ctx", {}).get("tag")
        return ConfigError(
            f"expected one of {expected}, got {tag!r}{did_you_mean(tag, tags)}",
            source=source,
            field=field,
            value=tag,
        )
    if kind == "missing":
        what = "table" if _models(place.annotation) else "key"
        return ConfigError(f"required {what} is missing", source=source, field=key)
    if kind in TYPE_ERRORS and place.annotation is not None and not place.unknown:
        choices = _literals(place.annotation)
        hint = did_you_mean(given, choices) if choices else ""
        return ConfigError(
            f"expected {describe(place.annotation)}, got {given!r}{hint}",
            source=source,
            field=key,
            value=given,
        )
    message = str(chosen["msg"]).removeprefix("Value error, ").removeprefix("Assertion failed, ")
    if message.startswith("Input should be"):
        message = _plain(message)
        if "input" in chosen:
            message = f"{message}, got {given!r}"
    return ConfigError(message, source=source, field=key, value=given)


def _plain(message: str) -> str:
    """Pydantic's "Input should be …" in the toolkit's words ("expected …")."""
    message = message.split(", unable to")[0].split(", got a number")[0]
    return message.replace("Input should be a valid ", "expected a ").replace(
        "Input should be ", "expected "
    )


def _literals(annotation: Any) -> list[str]:
    """The string choices a (union holding a) ``Literal`` annotation accepts."""
    annotation = _strip(annotation)
    if get_origin(annotation) is Literal:
        return [str(value) for value in get_args(annotation)]
    if get_origin(annotation) in (Union, types.UnionType):
        return [value for arg in get_args(annotation) for value in _literals(arg)]
    return []


def _lookup(raw: Mapping[str, Any] | None, key: Sequence[str]) -> Any:
    """The value at ``key`` in the raw table, or ``_MISSING``."""
    node: Any = raw
    for part in key:
        if not isinstance(node, Mapping) or part not in node:
            return _MISSING
        node = node[part]
    return _MISSING if raw is None else node


__all__ = ["describe", "did_you_mean", "explain"]
