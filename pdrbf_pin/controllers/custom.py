"""A user's controller class named in an experiment file (``type = "custom"``).

::

    [controllers.mine]
    type = "custom"
    class = "my_controllers.py:MyPD"     # a file (relative to the experiment file) : class
    # class = "my_package.laws:MyPD"     # or an importable module : class
    kp = [50.0, 20.0]                    # every other key: a keyword argument of the class
    kd = [15.0, 20.0]

builds ``MyPD(nominal, kp=[50.0, 20.0], kd=[15.0, 20.0])``: the nominal model first, then the
table's other keys as keyword arguments, with their TOML values (numbers, lists, strings,
tables) as they are. The class must derive from :class:`~pdrbf_pin.controllers.Controller`
(see docs/controllers.md for the contract).

Naming a class runs its file's code, as a test's ``conftest.py`` does: ``pdrbf run`` says on
stderr which file it imports. A file is imported once per process as a module of its own
(``pdrbf_user.<stem>_<hash>``); it is not put on ``sys.path``, so a file that imports its
siblings belongs in a package (``class = "package.module:Class"``).

Relative file paths are resolved when the experiment is read (against the experiment file's
folder, or the working directory for ``--set``). Results directories and cluster tasks carry
the file's content with its digest (:mod:`pdrbf_pin.experiments.portable`), checked before
the file is imported.

Every problem — a file or module that does not import, no such class, a class that is not a
``Controller``, a keyword the constructor does not take or a missing one, a constructor that
raises, a first torque of the wrong shape or not finite — is a
:class:`~pdrbf_pin.errors.ConfigError` naming the file, the class and the problem (one line,
exit status 2 from the CLI). The first torque is checked when the experiment is built, on a
copy of the controller at the initial state and the reference at t = 0.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import importlib.util
import inspect
import sys
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import ConfigDict, Field

from ..digests import check_digest, module_file
from ..errors import ConfigError, PdrbfError
from ..field_meta import about
from ..model import ArmModel
from .base import Controller
from .registry import BuildContext, ControllerSettings, ControllerType

#: Prefix of the module names files are imported under.
MODULE_PREFIX = "pdrbf_user"


class CustomConfig(ControllerSettings):
    """``[controllers.NAME]`` of ``type = "custom"``: ``class`` and free keyword arguments."""

    model_config = ConfigDict(
        extra="allow", frozen=True, strict=False, populate_by_name=True, serialize_by_alias=True
    )

    type: Literal["custom"]
    class_: Annotated[
        str, about('"file.py:Class" (a file relative to the experiment file) or "module:Class"')
    ] = Field(alias="class")
    sha256: Annotated[
        str | None,
        about(
            "the class file's (or module file's) SHA-256 (hex), as a results directory records it"
        ),
    ] = None

    @property
    def keywords(self) -> dict[str, Any]:
        """The constructor's keyword arguments: every key besides ``type`` and ``class``."""
        return dict(self.model_extra or {})


# ---------------------------------------------------------------------------- class specs


def split_spec(spec: str) -> tuple[str, str, bool]:
    """(``file or module``, ``class``, is a file) of ``"where:Class"``.

    Raises:
        ConfigError: no ``:`` or an empty part.
    """
    where, sep, name = spec.rpartition(":")
    if not sep or not where or not name:
        raise ConfigError(
            f"expected 'file.py:Class' or 'package.module:Class', got {spec!r}", field="class"
        )
    is_file = where.endswith(".py") or "/" in where or "\\" in where
    return where, name, is_file


def resolve_class_path(spec: object, base: Path) -> object:
    """``spec`` with a relative file made absolute against ``base`` (other values as given)."""
    if not isinstance(spec, str) or ":" not in spec:
        return spec
    where, name, is_file = split_spec(spec)
    if not is_file or Path(where).is_absolute():
        return spec
    return f"{(base / where).resolve()}:{name}"


def resolve_table_paths(controllers: object, base: Path) -> None:
    """Make the ``class`` file of every custom table of ``controllers`` absolute, in place."""
    if not isinstance(controllers, dict):
        return
    for table in controllers.values():
        if isinstance(table, dict) and table.get("type") == "custom" and "class" in table:
            table["class"] = resolve_class_path(table["class"], base)


def imports(controllers: Mapping[str, Any]) -> list[str]:
    """One line per custom controller of a validated experiment: which file or module it
    imports (for the CLI to say on stderr before building)."""
    lines = []
    for name, config in controllers.items():
        if isinstance(config, CustomConfig) and ":" in config.class_.strip(":"):
            where, class_name, is_file = split_spec(config.class_)
            kind = "file" if is_file else "module"
            lines.append(
                f"controllers.{name}: importing {class_name} from {kind} {where} (runs its code)"
            )
    return lines


def _describe_exception(exc: BaseException, path: Path | None = None) -> str:
    """``Type: message``, with the line of ``path`` (the user's file) where it was raised."""
    text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if path is None or isinstance(exc, SyntaxError):  # a SyntaxError names its line
        return text
    line, tb = None, exc.__traceback__
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename) == path:
            line = tb.tb_lineno
        tb = tb.tb_next
    return f"{text} (line {line} of {path.name})" if line is not None else text


def _file_of(cls: type) -> Path | None:
    module = sys.modules.get(cls.__module__)
    where = getattr(module, "__file__", None)
    return Path(where) if where else None


def _import_file(path: Path, spec: str) -> ModuleType:
    if not path.is_file():
        raise ConfigError(f"{spec}: no such file {path}", field="class")
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    module_name = f"{MODULE_PREFIX}.{path.stem}_{digest}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    if MODULE_PREFIX not in sys.modules:
        package = ModuleType(MODULE_PREFIX)
        package.__path__ = []
        sys.modules[MODULE_PREFIX] = package
    loader_spec = importlib.util.spec_from_file_location(module_name, path)
    if loader_spec is None or loader_spec.loader is None:
        raise ConfigError(f"{spec}: cannot import {path} (not a Python file)", field="class")
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[module_name] = module
    try:
        loader_spec.loader.exec_module(module)
    except BaseException as exc:  # the user's code: report whatever it raised, in one line
        del sys.modules[module_name]
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise ConfigError(
            f"{spec}: importing {path} failed: {_describe_exception(exc, path)}", field="class"
        ) from None
    return module


def load_class(spec: str) -> type[Controller]:
    """The :class:`Controller` subclass named by ``spec`` (``file.py:Class`` with an absolute
    or working-directory-relative file, or ``module:Class``), importing it once.

    Raises:
        ConfigError: see the module docstring.
    """
    where, name, is_file = split_spec(spec)
    if is_file:
        module = _import_file(Path(where).resolve(), spec)
    else:
        try:
            module = importlib.import_module(where)
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt):
                raise
            raise ConfigError(
                f"{spec}: importing module {where} failed: {_describe_exception(exc)}",
                field="class",
            ) from None
    if not hasattr(module, name):
        classes = sorted(
            key
            for key, value in vars(module).items()
            if isinstance(value, type)
            and issubclass(value, Controller)
            and value is not Controller
        )
        known = f"; it defines {', '.join(classes)}" if classes else ""
        raise ConfigError(f"{spec}: {where} has no {name}{known}", field="class")
    cls = getattr(module, name)
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        what = "a class" if isinstance(cls, type) else f"a {type(cls).__name__}"
        raise ConfigError(
            f"{spec}: {name} is {what} that does not derive from pdrbf_pin.controllers.Controller",
            field="class",
        )
    return cls


def _keywords(cls: type) -> dict[str, inspect.Parameter]:
    """The constructor's parameters after the nominal model, by name."""
    try:
        parameters = list(inspect.signature(cls).parameters.values())
    except (TypeError, ValueError):
        return {}
    named = [
        p
        for p in parameters
        if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    ]
    if named and named[0].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD:
        named = named[1:]  # the nominal model
    return {p.name: p for p in named}


def _bind(cls: type, spec: str, nominal: ArmModel, keywords: dict[str, Any]) -> None:
    """Check ``cls(nominal, **keywords)`` against the signature, naming what is wrong."""
    try:
        signature = inspect.signature(cls)
    except (TypeError, ValueError):
        return
    try:
        signature.bind(nominal, **keywords)
    except TypeError as exc:
        accepted = _keywords(cls)
        takes = f"; {cls.__name__} takes {', '.join(accepted)}" if accepted else ""
        given = set(keywords)
        unknown = [key for key in keywords if key not in accepted]
        has_var = any(
            p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values()
        )
        missing = [
            key
            for key, p in accepted.items()
            if p.default is inspect.Parameter.empty and key not in given
        ]
        if unknown and not has_var:
            problem = f"unexpected keyword {', '.join(map(repr, unknown))}"
        elif missing:
            problem = f"missing keyword {', '.join(map(repr, missing))}"
        else:
            problem = str(exc)
        raise ConfigError(f"{spec}: {problem}{takes}", field=None) from None


def _probe(controller: Controller, spec: str, context: BuildContext) -> None:
    """The first torque of a copy of ``controller``: shape ``(n,)`` and finite."""
    n = controller.n
    shared = {
        id(value): value for value in vars(controller).values() if isinstance(value, ArmModel)
    }
    probe = copy.deepcopy(controller, memo=dict(shared))
    q_d, v_d, a_d = context.reference.at(0.0)
    q0 = np.asarray(context.q0, dtype=float)
    name = type(controller).__name__
    try:
        if probe.is_batched():
            tau = np.asarray(probe.compute(q0, np.zeros(n), q_d, v_d, a_d), dtype=float)
        else:  # the per-run law itself, so that its shape is checked here
            probe.start(1)
            tau = np.asarray(probe._torque(q0, np.zeros(n), q_d, v_d, a_d), dtype=float)
    except PdrbfError as exc:
        raise ConfigError(f"{spec}: at t = 0: {exc}") from None
    except Exception as exc:
        raise ConfigError(
            f"{spec}: computing the torque at t = 0 raised "
            f"{_describe_exception(exc, _file_of(type(controller)))}"
        ) from None
    if tau.shape != (n,):
        raise ConfigError(
            f"{spec}: {name} returned a torque of shape {tau.shape}, expected ({n},)"
        )
    if not np.all(np.isfinite(tau)):
        raise ConfigError(f"{spec}: {name} returned a non-finite torque {tau.tolist()} at t = 0")


def _check_class_digest(spec: str, expected: str) -> None:
    """Refuse a class file (or module file) whose content is not the one recorded."""
    where, _, is_file = split_spec(spec)
    path = Path(where) if is_file else module_file(where)
    if path is None:
        raise ConfigError(f"{spec}: module {where} is not importable from a file", field="class")
    try:
        check_digest(path, expected, field="sha256")
    except ConfigError as exc:
        raise ConfigError(f"{spec}: {exc.message}", field="sha256") from None


def build_custom(config: CustomConfig, nominal: ArmModel, context: BuildContext) -> Controller:
    """``Class(nominal, **keywords)`` from the table, checked (see the module docstring)."""
    spec = config.class_
    if config.sha256 is not None:
        _check_class_digest(spec, config.sha256)
    cls: Any = load_class(spec)
    keywords = config.keywords
    _bind(cls, spec, nominal, keywords)
    try:
        controller = cls(nominal, **keywords)
    except PdrbfError:
        raise
    except Exception as exc:
        raise ConfigError(
            f"{spec}: {cls.__name__}(nominal, ...) raised "
            f"{_describe_exception(exc, _file_of(cls))}"
        ) from None
    if not isinstance(controller, Controller):
        raise ConfigError(f"{spec}: {cls.__name__}(...) did not return a Controller")
    if getattr(controller, "n", None) != nominal.n:
        raise ConfigError(
            f"{spec}: {cls.__name__} is set up for n = {getattr(controller, 'n', None)} joints, "
            f"the nominal model has {nominal.n} (call super().__init__(nominal.n))"
        )
    _probe(controller, spec, context)
    return controller


def _numeric(value: object) -> bool:
    if isinstance(value, bool) or value is None:
        return False
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return array.ndim <= 1 and array.size > 0 and bool(np.all(np.isfinite(array)))


def custom_tunable(config: CustomConfig, controller: Controller) -> dict[str, object]:
    """``pdrbf tune --params``: the constructor's numeric keywords, valued from the table, else
    the built controller's attribute of that name, else the constructor's default."""
    values: dict[str, object] = {}
    table = config.keywords
    for name, parameter in _keywords(type(controller)).items():
        for candidate in (
            table.get(name),
            getattr(controller, name, None),
            None if parameter.default is inspect.Parameter.empty else parameter.default,
        ):
            if _numeric(candidate):
                values[name] = candidate
                break
    return values


#: Registered by :mod:`~pdrbf_pin.controllers.registry`.
CONTROLLER_TYPES = (
    ControllerType(
        "custom", CustomConfig, build_custom, "a user's Controller class", custom_tunable
    ),
)
