"""Interrupts kept through CasADi calls: a Ctrl-C is raised after the call, never lost.

CasADi turns a ``KeyboardInterrupt`` raised during a solve into a failed solve, and its
argument conversion (SWIG's overload resolution) swallows one raised while it converts a
numeric argument of a Function call, which then returns as if nothing happened. So every
numeric CasADi call that can take long runs under :func:`_deferred_interrupts`: the
signal's Python handler runs as usual, its ``KeyboardInterrupt`` is kept and raised once
the call returns (:func:`evaluate` for a Function call).
"""

from __future__ import annotations

import contextlib
import functools
import signal
import threading
from collections.abc import Iterator

INTERRUPT_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""Signals whose Python handlers are deferred during a CasADi call."""
_PENDING: list[BaseException] = []
"""The ``KeyboardInterrupt`` of a signal received during the current call, not raised yet."""


def _defer(handler, signum, frame) -> None:
    """Signal handler during a solve: run ``handler``; keep its ``KeyboardInterrupt``.

    A second signal while one is pending is handled at once (CasADi then aborts the
    solve); the first is raised after the solve all the same.
    """
    if _PENDING:
        handler(signum, frame)
        return
    try:
        handler(signum, frame)
    except KeyboardInterrupt as err:
        _PENDING.append(err)


@contextlib.contextmanager
def _deferred_interrupts() -> Iterator[None]:
    """Defer the :data:`INTERRUPT_SIGNALS` during a solve; raise their interrupt after it.

    CasADi turns a ``KeyboardInterrupt`` raised during a solve into a failed solve
    (IPOPT's ``NonIpopt_Exception_Thrown`` or ``User_Requested_Stop``) and does not
    raise it. Here each Python handler runs as usual but its ``KeyboardInterrupt`` is
    kept; the iteration callback then stops IPOPT (within :data:`CALLBACK_STEP`
    iterations) and the interrupt is raised when the solver returns. Handlers are
    Python's only in the main thread; elsewhere, and for ignored or default signals,
    nothing changes.

    Raises:
        KeyboardInterrupt: a signal's handler raised it during the solve.
    """
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for signum in INTERRUPT_SIGNALS:
            handler = signal.getsignal(signum)
            if callable(handler):
                previous[signum] = handler
                signal.signal(signum, functools.partial(_defer, handler))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        pending = _PENDING[:1]
        _PENDING.clear()  # (also when the solve raised: the next solve starts clean)
    if pending:
        raise pending[0]


def evaluate(function, *args):
    """``function(*args)`` (a CasADi Function call) with its interrupts kept and raised after."""
    with _deferred_interrupts():
        return function(*args)
