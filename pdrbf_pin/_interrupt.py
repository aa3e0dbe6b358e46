"""Ctrl-C that never lands inside numba's compiler.

Python raises ``KeyboardInterrupt`` at the next bytecode of the main thread, wherever that
is. When the kernels are compiled (a fresh install, a new numba cache), that is often inside
numba or llvmlite, and there the interrupt is either swallowed (llvmlite calls back into
Python through ctypes, which reports and drops any exception raised in a callback: the
command then runs on as if Ctrl-C had not been pressed) or turns into an unrelated error
(``AttributeError: 'ValueRef' object has no attribute '_as_parameter_'``). Both break the
promise that Ctrl-C stops a command cleanly with exit 130 and, for a sweep, a resumable table.

:func:`interrupts_outside_compilers` installs a SIGINT handler that raises ``KeyboardInterrupt``
as Python's does, unless a numba or llvmlite frame is on the stack: then it retries every
:data:`RETRY_INTERVAL` seconds (a one-shot SIGALRM timer) until the compiler has returned.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

#: Top-level packages in whose frames an interrupt is held back.
COMPILER_PACKAGES = frozenset({"numba", "llvmlite"})
#: How often a held-back interrupt is retried [s].
RETRY_INTERVAL = 0.05


def in_compiler(frame: FrameType | None) -> bool:
    """Whether ``frame`` or one of its callers runs code of :data:`COMPILER_PACKAGES`."""
    while frame is not None:
        module = frame.f_globals.get("__name__", "")
        if isinstance(module, str) and module.partition(".")[0] in COMPILER_PACKAGES:
            return True
        frame = frame.f_back
    return False


@contextlib.contextmanager
def interrupts_outside_compilers() -> Iterator[None]:
    """Within the block, Ctrl-C raises ``KeyboardInterrupt`` only outside numba and llvmlite
    (an interrupt still held back when the block ends is raised there).

    Does nothing off the main thread, where SIGINT was not Python's default handler (an
    ignored or custom SIGINT is respected), or where SIGALRM is already in use.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous_interrupt = signal.getsignal(signal.SIGINT)
    previous_alarm = signal.getsignal(signal.SIGALRM)
    if previous_interrupt is not signal.default_int_handler or previous_alarm not in (
        signal.SIG_DFL,
        None,
    ):
        yield
        return
    held = False

    def interrupt(signum: int, frame: FrameType | None) -> None:
        nonlocal held
        if in_compiler(frame):
            held = True
            signal.setitimer(signal.ITIMER_REAL, RETRY_INTERVAL)  # again once it has returned
            return
        held = False
        raise KeyboardInterrupt

    signal.signal(signal.SIGALRM, interrupt)
    signal.signal(signal.SIGINT, interrupt)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)  # before SIGALRM's default (exit) is back
        signal.signal(signal.SIGINT, previous_interrupt)
        signal.signal(signal.SIGALRM, previous_alarm)
    if held:
        raise KeyboardInterrupt
