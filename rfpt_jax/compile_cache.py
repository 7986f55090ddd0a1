"""JAX's persistent compilation cache in a user cache directory, enabled by the ``rfpt`` CLI.

A second ``rfpt run`` or ``rfpt sweep`` with the same shapes (same experiment, controller,
horizon, block size, devices and versions) then loads its compiled XLA executables instead of
compiling them again.  The directory is, in this order:

* ``$RFPT_JAX_CACHE_DIR`` when set (``off``, ``0``, ``none`` or the empty string disable the
  cache);
* ``$XDG_CACHE_HOME/rfpt_jax/jax`` when ``XDG_CACHE_HOME`` is set;
* ``~/.cache/rfpt_jax/jax``.

JAX keys each entry by the computation, the compile options, the devices and the jax/jaxlib
versions, so a stale entry is never used; deleting the directory is always safe.  A cache that
cannot be created (read-only home) is skipped silently: it only saves time.

:func:`gc_paused` is the other half of a fast start: the sweep and ``rfpt run`` trace and
compile with Python's garbage collector paused.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import jax

ENV = "RFPT_JAX_CACHE_DIR"
_OFF = {"", "0", "off", "none", "false", "no"}
#: executables that took at least this long to compile are cached (JAX's default is 1 s)
MIN_COMPILE_S = 0.1


def cache_dir() -> Path | None:
    """The cache directory the CLI uses, or ``None`` when disabled by ``$RFPT_JAX_CACHE_DIR``."""
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "rfpt_jax" / "jax"


def enable_compilation_cache() -> Path | None:
    """Point JAX's persistent compilation cache at :func:`cache_dir`; returns it (or ``None``
    when disabled or not creatable).  Call before the first compilation."""
    path = cache_dir()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


@contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off while JAX traces, lowers and compiles a loop.

    Tracing creates some 10^5 small objects, and the collections they trigger took a third of
    a cached sweep's start-up (tracing the README's G2 sweep: 0.40 s -> 0.28 s).  Memory is
    still freed by reference counting; cycles are collected once the collector is back on."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
