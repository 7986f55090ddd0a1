"""Ctrl-C that is never lost: a ``KeyboardInterrupt`` Python swallows is raised again.

Python cannot raise an exception out of a garbage-collector callback, a ``__del__`` or a weakref
callback: a ``KeyboardInterrupt`` that lands there is printed as "Exception ignored in ..." and
dropped, and the command runs on to its end (JAX's ``_xla_gc_callback`` runs at every
collection, so ``rfpt tune`` lost about one Ctrl-C in eight).  Inside :func:`delivered`, such a
swallowed interrupt is not printed; SIGINT is sent to the process again :data:`RETRY_S` later,
when the main thread is back in ordinary code, where it raises as usual.

A ``KeyboardInterrupt`` raised inside a C++ extension's call back into Python is worse: under
nanobind it becomes a C++ exception nobody catches, and the process aborts (-6).  JAX's import
does that (jaxlib creates its enums through Python), so a Ctrl-C in the first half second of
``rfpt tune`` could kill it.  Inside :func:`deferred`, SIGINT is blocked for the main thread and
delivered when the block ends, where it raises as usual.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

#: seconds after a swallowed ``KeyboardInterrupt`` at which SIGINT is sent again
RETRY_S = 0.05


def _resend() -> None:
    os.kill(os.getpid(), signal.SIGINT)


@contextlib.contextmanager
def delivered() -> Iterator[None]:
    """Within the block, a ``KeyboardInterrupt`` raised where Python can only report it
    (``sys.unraisablehook``) is raised again in the main thread instead of being dropped."""
    previous = sys.unraisablehook

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            threading.Timer(RETRY_S, _resend).start()
            return
        previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Within the block, SIGINT waits: it is blocked for this thread (``pthread_sigmask``) and
    a Ctrl-C pressed meanwhile raises ``KeyboardInterrupt`` as the block ends.  For code that
    must not be interrupted half-way, such as importing JAX at a command's start, while the
    main thread is the process's only one (a thread started before the block would take the
    signal instead; threads started inside inherit the mask, so SIGINT keeps coming to the
    main thread afterwards).  Outside the main thread, or without ``pthread_sigmask``, it does
    nothing."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(
        signal, "pthread_sigmask"
    ):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
