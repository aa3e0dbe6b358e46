"""Borrowed array views for the compiled loop's inner code: no reference counting per slice.

numba counts references to an array's memory with atomic operations (``lock`` instructions,
each some 20 cycles): every view a kernel takes of a part of a run's memory, a reference row
or a parameter vector increments and decrements the count, and the compiled loop takes a
dozen such views per control sample. Borrowing them took ``benchmarks/loop.py``'s
``single_over_floor`` on the paper arm from 1.52 (commit ``6446caa``) to 1.23 (``4f225a7``).
A borrowed view (:func:`borrowed`) is the same array without the count: its slices cost
nothing. It is valid only while its owner is alive, which for the compiled loop's arguments
is the whole call (the caller holds them).
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir  # type: ignore[import-untyped]
from numba import types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.extending import intrinsic


def _borrowed(typingctx: Any, array: Any) -> Any:
    """``array`` without its memory's reference count (see the module docstring)."""
    if not isinstance(array, types.Array):
        raise TypingError(f"expected an array, got {array}")

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        source = cgutils.create_struct_proxy(sig.args[0])(context, builder, value=args[0])
        view = cgutils.create_struct_proxy(sig.return_type)(context, builder)
        for name in ("data", "shape", "strides", "itemsize", "nitems"):
            setattr(view, name, getattr(source, name))
        view.meminfo = ir.Constant(view.meminfo.type, None)
        view.parent = ir.Constant(view.parent.type, None)
        return view._getvalue()

    return array(array), codegen


#: The intrinsic (callable from numba only); see :func:`_borrowed`.
borrowed: Any = intrinsic(_borrowed)
