"""Ctrl-C is held back while numba or llvmlite code is on the stack, and raised after."""

from __future__ import annotations

import signal
import sys
import time
import types

from pdrbf_pin._interrupt import RETRY_INTERVAL, in_compiler, interrupts_outside_compilers


def _compiler_module() -> types.ModuleType:
    """A module that calls itself numba's: its frames count as the compiler's."""
    module = types.ModuleType("numba.pdrbf_test_stand_in")
    source = (
        "import signal, sys, time\n"
        "def frame():\n"
        "    return sys._getframe()\n"
        "def compile_while_interrupted(seconds):\n"
        "    signal.raise_signal(signal.SIGINT)\n"
        "    end = time.monotonic() + seconds\n"
        "    while time.monotonic() < end:\n"
        "        pass\n"
        "    return 'compiled'\n"
    )
    exec(compile(source, "<numba stand-in>", "exec"), module.__dict__)
    return module


def test_frames_are_told_apart():
    compiler = _compiler_module()
    assert in_compiler(compiler.frame())
    assert not in_compiler(sys._getframe())
    assert not in_compiler(None)


def _interrupted(body) -> tuple[bool, list[str]]:
    """Run ``body(events)`` in the block: whether Ctrl-C came, and what ``body`` logged."""
    events: list[str] = []
    try:
        with interrupts_outside_compilers():
            body(events)
    except KeyboardInterrupt:
        return True, events
    return False, events


def test_an_interrupt_in_the_compiler_is_raised_once_it_returns():
    compiler = _compiler_module()

    def body(events: list[str]) -> None:
        events.append(compiler.compile_while_interrupted(4 * RETRY_INTERVAL))
        start = time.monotonic()
        try:
            time.sleep(20 * RETRY_INTERVAL)
        finally:
            events.append(f"waited {time.monotonic() - start:.3f}")

    interrupted, events = _interrupted(body)
    assert interrupted
    # The "compilation" finished although Ctrl-C came at its start, and the interrupt came
    # within about a retry interval of its return.
    assert events[0] == "compiled"
    assert float(events[1].split()[1]) < 5 * RETRY_INTERVAL


def test_an_interrupt_outside_the_compiler_is_immediate():
    def body(events: list[str]) -> None:
        signal.raise_signal(signal.SIGINT)
        events.append("went on")

    assert _interrupted(body) == (True, [])


def test_handlers_are_restored_and_a_held_interrupt_is_not_lost():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGALRM)
    compiler = _compiler_module()

    def body(events: list[str]) -> None:
        events.append(compiler.compile_while_interrupted(0.0))  # ends before any retry

    assert _interrupted(body) == (True, ["compiled"])
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGALRM)) == before
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def test_an_ignored_sigint_is_respected():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupts_outside_compilers():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)  # ignored: nothing happens
    finally:
        signal.signal(signal.SIGINT, previous)
