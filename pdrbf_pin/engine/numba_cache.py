"""Keeps numba's on-disk cache of the compiled loop and the laws' kernels in step with the
sources they inline.

numba checks a cached function against its own source file only, but the compiled loop
(:mod:`pdrbf_pin.engine.compiled`) and the laws' dispatch (:mod:`pdrbf_pin.laws`) inline kernels
from other files (``laws/*.py``, :mod:`pdrbf_pin.sensing`, :mod:`pdrbf_pin.metrics`) and call the
extension's C entry points with a fixed signature. So before their first use in a process,
:func:`ensure_fresh` digests all of those sources and the extension's entry points, and when
the digest differs from the one stamped beside the cache, flushes the cached functions of
those modules (numba then compiles them anew and caches them again) and stamps the new digest.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
from pathlib import Path
from types import ModuleType

#: The modules whose numba functions inline one another's code or call the extension.
MODULES = (
    "pdrbf_pin.laws",
    "pdrbf_pin.laws.program",
    "pdrbf_pin.laws.pd",
    "pdrbf_pin.laws.rbf",
    "pdrbf_pin.laws.pid",
    "pdrbf_pin.laws.ctc",
    "pdrbf_pin.laws.adaptive",
    "pdrbf_pin.laws.filtered",
    "pdrbf_pin.sensing",
    "pdrbf_pin.metrics",
    "pdrbf_pin.engine.native_calls",
    "pdrbf_pin.engine.borrow",
    "pdrbf_pin.engine.compiled",
)
STAMP = "pdrbf-kernels.sha256"

_fresh = False


def _modules() -> list[ModuleType]:
    return [importlib.import_module(name) for name in MODULES]


def digest() -> str:
    """SHA-256 of the modules' sources and of the extension's entry points (if built)."""
    hasher = hashlib.sha256()
    for module in _modules():
        hasher.update(Path(inspect.getfile(module)).read_bytes())
    try:
        from .. import _native

        hasher.update(repr(sorted(_native.ENTRY_POINTS)).encode())
        hasher.update(repr(_native.STAGE_NODES).encode())
        hasher.update(_native.PINOCCHIO_VERSION.encode())
    except ImportError:
        hasher.update(b"no extension")
    return hasher.hexdigest()


def _cached_functions() -> list[object]:
    """The modules' own cached numba functions: their dispatchers (``py_func``) and cfuncs
    (``__wrapped__``)."""
    return [
        value
        for module in _modules()
        for value in vars(module).values()
        if getattr(value, "_cache", None) is not None
        and getattr(
            getattr(value, "py_func", None) or getattr(value, "__wrapped__", None),
            "__module__",
            None,
        )
        == module.__name__
    ]


def ensure_fresh() -> bool:
    """Flush the cached kernels once per process if their sources changed; True if it did."""
    global _fresh
    if _fresh:
        return False
    _fresh = True
    functions = _cached_functions()
    paths = {Path(function._cache.cache_path) for function in functions}  # type: ignore[attr-defined]
    wanted = digest()
    stamps = [path / STAMP for path in paths]
    if all(stamp.is_file() and stamp.read_text() == wanted for stamp in stamps):
        return False
    for function in functions:
        function._cache.flush()  # type: ignore[attr-defined]
    for stamp in stamps:
        try:
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(wanted)
        except OSError:
            pass  # a read-only cache: numba itself then caches elsewhere or not at all
    return True
