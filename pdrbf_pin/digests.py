"""The recorded SHA-256 of the files an experiment reads (a URDF, a custom controller's
``.py``), and the checks against it.

Kept below both :mod:`pdrbf_pin.controllers` (a custom controller checks its class file) and
:mod:`pdrbf_pin.experiments` (the portable form records and checks every file), so that
neither has to import the other for it.
"""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

from ._io import file_sha256
from .errors import ConfigError, MissingFileError


def sha256_bytes(data: bytes) -> str:
    """The SHA-256 of ``data``, hexadecimal."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    """The SHA-256 of the file at ``path``, hexadecimal.

    Raises:
        MissingFileError: no such file.
    """
    try:
        return file_sha256(Path(path))
    except FileNotFoundError as exc:
        raise MissingFileError("file not found", source=path) from exc


def check_digest(path: str | Path, expected: str | None, *, field: str) -> None:
    """Refuse a file whose content is not the one recorded (``expected``; ``None``: no
    record, nothing to check).

    Raises:
        ConfigError: the file changed since its digest was recorded.
    """
    if expected is None:
        return
    actual = sha256_file(path)
    if actual != expected:
        raise ConfigError(
            f"{path} does not match its recorded SHA-256 (recorded {expected[:12]}…, the file "
            f"has {actual[:12]}…): it changed since the experiment was written",
            field=field,
        )


def module_file(module: str) -> Path | None:
    """The file of an importable module, or ``None`` (not found, or not from a file)."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    origin = getattr(spec, "origin", None)
    return Path(origin) if origin and Path(origin).is_file() else None
