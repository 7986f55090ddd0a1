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
cannot be created (read-only home) is skipped silently: it only saves time.  A cache entry
that cannot be read or written (a full disk, a truncated or corrupt file) costs one warning
line (``rfpt: warning: compilation cache ...``, each distinct fault once), the computation is
compiled as if there were no cache, and every entry that no longer decompresses is removed,
so a truncated file left by a full disk does not warn again on the next run.

:func:`gc_paused` is the other half of a fast start: the sweep and ``rfpt run`` trace and
compile with Python's garbage collector paused.
"""

from __future__ import annotations

import gc
import os
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import jax
from jax._src import compilation_cache as _jax_cache

ENV = "RFPT_JAX_CACHE_DIR"
_OFF = {"", "0", "off", "none", "false", "no"}
#: executables that took at least this long to compile are cached (JAX's default is 1 s).
#: Zero: every program, down to the 10-60 ms kernels of a chapter's post-processing, which a
#: 0.1 s threshold compiled again in every process (``rfpt run ch11-traffic``'s 96 small
#: programs: 2.5-3 s of a 23 s warm run; ``docs/engine.md``, round 7 of issue 26)
MIN_COMPILE_S = 0.0


def cache_dir() -> Path | None:
    """The cache directory the CLI uses, or ``None`` when disabled by ``$RFPT_JAX_CACHE_DIR``."""
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "rfpt_jax" / "jax"


#: how JAX's warnings about a cache entry it could not read or write begin
FAULTS = (
    "Error reading persistent compilation cache entry",
    "Error writing persistent compilation cache entry",
)
#: the suffix of JAX's cache entries (and of their access-time files)
ENTRY_SUFFIX, ATIME_SUFFIX = "-cache", "-atime"


def enable_compilation_cache(warn: Callable[[str], None] | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at :func:`cache_dir`; returns it (or ``None``
    when disabled or not creatable).  Call before the first compilation.

    ``warn`` gets one line for each distinct cache fault JAX reports (default: ``stderr``),
    after the entries that no longer decompress have been removed (:func:`remove_damaged`)."""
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
    _report_faults(path, warn)
    return path


#: where cache faults are reported: the cache directory and the ``warn`` of the last call
_REPORT: dict[str, Any] = {}


def _report_faults(path: Path, warn: Callable[[str], None] | None) -> None:
    """Turn JAX's two-line ``UserWarning`` about a cache entry into one ``warn`` line (the
    hook is installed once per process; a later call changes where it reports)."""
    _REPORT.update(path=path, warn=warn or _stderr, seen=set())
    if getattr(warnings.showwarning, "_rfpt_jax", False):
        return
    shown = warnings.showwarning

    def showwarning(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        if not text.startswith(FAULTS) or not _REPORT:
            return shown(message, category, filename, lineno, file, line)
        path = _REPORT["path"]
        removed = remove_damaged(path)
        kind = "reading" if text.startswith(FAULTS[0]) else "writing"
        reason = text.partition("': ")[2].strip().splitlines()
        say = (
            f"compilation cache {str(path)!r}: {kind} an entry failed"
            + (f" ({reason[0]})" if reason else "")
            + "; compiled without it"
            + (
                f"; removed {removed} damaged entr{'y' if removed == 1 else 'ies'}"
                if removed
                else ""
            )
        )
        if say not in _REPORT["seen"]:
            _REPORT["seen"].add(say)
            _REPORT["warn"](say)
        return None

    showwarning._rfpt_jax = True  # type: ignore[attr-defined]
    warnings.showwarning = showwarning


def _stderr(line: str) -> None:
    print(f"rfpt_jax: warning: {line}", file=sys.stderr, flush=True)


def remove_damaged(path: Path) -> int:
    """Remove every entry of the cache in ``path`` that does not decompress (a file truncated
    by a full disk or a killed write), with its access-time file; returns how many."""
    removed = 0
    for entry in path.glob(f"*{ENTRY_SUFFIX}"):
        try:
            _jax_cache.decompress_executable(entry.read_bytes())  # JAX's own reader
        except OSError:
            continue  # unreadable here: not ours to judge
        except Exception:  # noqa: BLE001 - zstd/zlib's errors: the entry is damaged
            for p in (entry, entry.with_name(entry.name[: -len(ENTRY_SUFFIX)] + ATIME_SUFFIX)):
                try:
                    p.unlink()
                except FileNotFoundError:
                    pass
                except OSError:
                    continue
            removed += 1
    return removed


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
