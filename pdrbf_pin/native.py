"""Whether the compiled plant step (``pdrbf_pin/_native.cpp``) is the one in use.

A stable public name for a question scripts and CI ask (``python -c "import pdrbf_pin.native
as n; print(n.HAVE_NATIVE)"``); the facade itself, and the flag it reads, live in
:mod:`pdrbf_pin.plant`.
"""

from __future__ import annotations

from .plant import NATIVE as HAVE_NATIVE
from .plant import native_status

__all__ = ["HAVE_NATIVE", "native_status"]
