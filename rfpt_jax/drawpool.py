"""Figures drawn on every core by forked worker processes (issue 26).

Matplotlib draws in Python with the GIL held, so threads cannot draw two figures at once;
processes can.  :class:`DrawPool` forks its workers while the process is single-threaded and
has not imported JAX; a command creates it early (``rfpt report`` before reading its store,
``rfpt run`` before importing JAX) and hands it its figures.  No matplotlib here: forking
before the heavy imports is the point.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.reduction
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from typing import Any

from rfpt_jax import interrupts, lazy

#: most worker processes :class:`DrawPool` forks by default
MAX_DRAW_WORKERS = 4


def draw_workers() -> int:
    """Worker processes for a command's figures: one per CPU core, at most
    :data:`MAX_DRAW_WORKERS` (the command's own process draws too)."""
    return min(os.cpu_count() or 1, MAX_DRAW_WORKERS)


class DrawPool:
    """Figures drawn by forked worker processes while this process draws others (issue 26).

    Matplotlib draws in Python, holding the GIL, so threads cannot draw two figures at once;
    processes can.  ``DrawPool(n)`` forks ``n`` workers at once, while this process is still
    single-threaded (a fork copies only the calling thread: with another thread running, such
    as zarr's event loop, or JAX imported, nothing is forked and every figure is drawn here,
    one after another).  Forked, a worker starts with everything imported.
    ``submit(fn, *args, **kwargs)`` hands the call (a module-level function that writes its
    figure, as ``savefig`` would) to an idle worker, or makes it here when every worker is
    busy; :meth:`wait` returns once every job is done and raises a worker's failure as the
    same exception (an ``OSError`` of a full disk stays one, for the CLI's one line), its
    traceback in the worker as a note.  The pixels are those of drawing in this process: the
    worker is a copy of it.  ``preload``: a module each worker imports first, with the modules
    it loads on first use (its ``PRELOAD``, :func:`rfpt_jax.lazy.now`): ``rfpt run`` forks
    before importing JAX, and its workers import the figures' module and matplotlib meanwhile;
    a worker takes jobs once it has.

    Workers start with SIGINT blocked (forked inside :func:`rfpt_jax.interrupts.deferred`), so
    Ctrl-C reaches this process only; leaving the ``with`` block on an exception stops them
    (:meth:`close`): SIGTERM for a worker that draws, which it turns into ``SystemExit`` so that
    the figure it is writing removes its temporary file (:func:`rfpt_jax.outputs.atomic_file`),
    SIGKILL for the others.  ``n = 0``, or a platform without ``fork``: everything is drawn
    here."""

    def __init__(self, workers: int, preload: str | None = None) -> None:
        self._workers: list[tuple[Any, Any]] = []  # (process, connection)
        self._busy: list[str | None] = []  # None (idle), "preload" or "draw"
        self.elsewhere = 0  # jobs a worker drew
        if workers <= 0 or not _forkable():
            return
        ctx = multiprocessing.get_context("fork")
        try:
            self._fork(ctx, workers, preload)
        except BaseException:  # Ctrl-C pressed while forking is raised as the block ends
            self.close(abort=True)
            raise

    def _fork(self, ctx: Any, workers: int, preload: str | None) -> None:
        # with ``preload``, at most one worker per core but one imports at a time: worker i
        # waits until worker i - lanes is ready (it closes the write end of its ``turn`` pipe,
        # or dies), so the imports leave a core to the command's own (``rfpt run`` imports
        # JAX meanwhile; on 2 cores the workers import one after another)
        lanes = max(1, (os.cpu_count() or 1) - 1)
        turns = [os.pipe() for _ in range(workers - lanes)] if preload else []
        try:
            with interrupts.deferred():  # the workers inherit the blocked SIGINT
                for i in range(workers):
                    mine, theirs = ctx.Pipe()
                    # the worker closes its copies of this process's ends (its own and the
                    # earlier workers') and of the turn pipes but its own two, so each sees
                    # the end of its pipe when this process (or the worker it waits for) is gone
                    ours = [conn for _, conn in self._workers] + [mine]
                    wait_for = turns[i - lanes][0] if turns and i >= lanes else None
                    done = turns[i][1] if i < len(turns) else None
                    others = [fd for pair in turns for fd in pair if fd not in (wait_for, done)]
                    proc = ctx.Process(
                        target=_serve,
                        args=(theirs, ours, preload, (wait_for, done, others)),
                        daemon=True,
                    )
                    proc.start()
                    theirs.close()
                    self._workers.append((proc, mine))
                    self._busy.append("preload" if preload else None)
        finally:
            for pair in turns:
                for fd in pair:
                    os.close(fd)

    @property
    def size(self) -> int:
        """The number of worker processes (0: every figure is drawn here)."""
        return len(self._workers)

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        """``fn(*args, **kwargs)`` on an idle worker, or here (now) when none is idle."""
        self._collect(block=False)
        for i, busy in enumerate(self._busy):
            if busy is None:
                self._workers[i][1].send((fn, args, kwargs))
                self._busy[i] = "draw"
                self.elsewhere += 1
                return
        fn(*args, **kwargs)

    def wait(self) -> None:
        """Return once every submitted job is done; a worker's failure is raised here."""
        self._collect(block=True)

    def _collect(self, block: bool) -> None:
        for i, (proc, conn) in enumerate(self._workers):
            if self._busy[i] is None or not (block or conn.poll()):
                continue
            try:
                failure = conn.recv()
            except EOFError:
                raise RuntimeError(
                    f"a figure worker process died (exit code {proc.exitcode})"
                ) from None
            self._busy[i] = None
            if failure is not None:
                error, text = failure
                error.add_note(f"raised in a figure worker process:\n{text}")
                raise error

    def close(self, abort: bool = False) -> None:
        """End the workers: after their jobs, or (``abort``) at once: SIGTERM for one that
        draws (its figure removes its temporary file), SIGKILL for the others (one may be
        inside an import, which a Python exception must not interrupt)."""
        for (proc, conn), busy in zip(self._workers, self._busy, strict=True):
            if abort and proc.is_alive():
                (proc.terminate if busy == "draw" else proc.kill)()
            else:
                try:
                    conn.send(None)
                except OSError:
                    pass
        for proc, conn in self._workers:
            proc.join()
            conn.close()
        self._workers, self._busy = [], []

    def __enter__(self) -> DrawPool:
        return self

    def __exit__(self, kind: Any, value: Any, tb: Any) -> None:
        self.close(abort=kind is not None)


def _forkable() -> bool:
    """Whether this process may fork figure workers: the platform has ``fork``, no other
    Python thread runs, and JAX is not imported (XLA's threads are not Python threads, so
    ``threading`` would not see them)."""
    return (
        "fork" in multiprocessing.get_all_start_methods()
        and threading.active_count() == 1
        and "jax" not in sys.modules
    )


def _terminated(signum: int, frame: Any) -> None:
    sys.exit(128 + signum)  # SystemExit: the figure being written removes its temporary file


def _serve(
    conn: Any,
    ours: list[Any],
    preload: str | None,
    turn: tuple[int | None, int | None, list[int]],
) -> None:
    """A :class:`DrawPool` worker: close its copies of the pool's ends (``ours``), import
    ``preload`` (then answer ``None``: ready), run each ``(fn, args, kwargs)`` it is sent and
    answer ``None`` or ``(exception, traceback)``, until ``None`` or the end of the pipe.
    ``turn = (wait_for, done, others)``: the read end to wait on before importing (EOF: the
    worker it waits for is ready or gone; ``None``: none), the write end to close once
    imported (``None``: no worker waits for this one), and the other workers' turn
    descriptors, closed at once."""
    signal.signal(signal.SIGTERM, _terminated)
    for other in ours:
        other.close()
    wait_for, done, others = turn
    for fd in others:
        os.close(fd)
    if preload:
        if wait_for is not None:
            while os.read(wait_for, 1):  # nothing is written: EOF when the one before is ready
                pass
            os.close(wait_for)
        try:
            lazy.now(preload)
        except Exception:  # noqa: BLE001  (the job that needs it fails, and says why)
            pass
        if done is not None:
            os.close(done)
        if not _answer(conn, None):
            return
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        fn, args, kwargs = job
        try:
            fn(*args, **kwargs)
        except Exception as e:  # noqa: BLE001  (sent back and raised there, as it was)
            text = traceback.format_exc()
            answer: Any = (e, text)
            try:
                multiprocessing.reduction.ForkingPickler.dumps(answer)
            except Exception:  # noqa: BLE001  (an exception that does not pickle)
                answer = (RuntimeError(f"{type(e).__name__}: {e}"), text)
        else:
            answer = None
        if not _answer(conn, answer):
            return


def _answer(conn: Any, message: Any) -> bool:
    """Send ``message`` to the pool; ``False`` when the pool's process is gone (the worker then
    ends quietly: nothing is left to draw for)."""
    try:
        conn.send(message)
    except OSError:  # BrokenPipeError: the command ended (Ctrl-C, an error, kill -9)
        return False
    return True
