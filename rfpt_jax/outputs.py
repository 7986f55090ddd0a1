"""Writing outputs without losing anything: guarded output directories and strict JSON.

Every command that writes a directory (``rfpt run``, ``rfpt tune``, ``rfpt sweep``, ``python -m
rfpt_jax.experiments.ch12_abs.runs run``) goes through this module:

* :func:`check_target` validates ``--out`` *before* any computing.  It refuses, with one
  :class:`OutputError` line, an empty path, the current directory or one of its parents, the
  home directory or one of its parents, a directory holding one of the command's input files
  (``protect``), an existing file, and an existing directory that holds anything but an
  earlier output of the same command.  An output is recognised by the marker file
  :data:`MARKER` (``{"command": ...}``) written into it; ``force=True`` (``--force``) replaces
  any other directory except the dangerous ones above.  It also checks that the target can be
  written, by creating and removing a probe directory where the output will go.
* :func:`atomic_directory` builds the output in a temporary sibling ``OUT.tmp-PID-XXXX`` and
  renames it into place at the end, so an interrupted write never leaves a half-written
  directory under the final name.  An earlier output is moved aside to ``OUT.old-PID-XXXX``
  first and deleted after.  Temporaries of the same target left by a process that no longer
  runs (killed with ``-9``) are removed, and an ``OUT.old-*`` whose replacement never arrived
  is put back.  The new directory has the mode ``mkdir`` gives (the user's umask), not 0700.
* :func:`atomic_file` gives one file the same guarantee (``rfpt report``'s figures and page,
  sweep markers); :func:`write_json` writes strict JSON (non-finite floats as ``null``) through
  it.
"""

from __future__ import annotations

import json
import math
import os
import re
import secrets
import shutil
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import Any

#: marker file that identifies a directory as an output of one ``rfpt`` command
MARKER = ".rfpt-output.json"
_TEMP = re.compile(r"^(?P<name>.+)\.(?P<kind>tmp|old)-(?P<pid>\d+)-[0-9a-f]+$")


class OutputError(ValueError):
    """An output target that must not or cannot be written; the message names the path."""


def finite_or_none(tree: Any) -> Any:
    """JSON-safe copy: non-finite floats become ``None``."""
    if isinstance(tree, Mapping):
        return {k: finite_or_none(v) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [finite_or_none(v) for v in tree]
    if isinstance(tree, float) and not math.isfinite(tree):
        return None
    return tree


@contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary name beside ``path`` to write; it becomes ``path`` on success and is
    removed on any failure, so ``path`` is never half-written."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: str | os.PathLike, data: Any) -> None:
    """``data`` as indented strict JSON (non-finite floats as ``null``), written atomically."""
    text = json.dumps(finite_or_none(data), indent=2, allow_nan=False) + "\n"
    with atomic_file(path) as tmp:
        tmp.write_text(text)


def marker_command(directory: Path) -> str | None:
    """The command whose output ``directory`` holds (by its marker; a sweep directory of an
    earlier version by its ``sweep.json``), or ``None``."""
    try:
        data = json.loads((directory / MARKER).read_text())
        command = data.get("command") if isinstance(data, dict) else None
        if isinstance(command, str):
            return command
    except (OSError, ValueError):
        pass
    if (directory / "sweep.json").is_file():
        return "sweep"
    return None


def write_marker(directory: Path, command: str) -> None:
    try:
        version = metadata.version("rfpt_jax")
    except metadata.PackageNotFoundError:  # pragma: no cover - source tree without install
        version = "unknown"
    write_json(directory / MARKER, {"command": command, "rfpt_jax": version})


def _label(out: str | os.PathLike) -> str:
    return f"--out {str(out)!r}"


def _refuse_dangerous(out: str | os.PathLike, protect: Iterable[str | os.PathLike] = ()) -> Path:
    """The resolved target, unless it is a path no command may ever replace."""
    if not str(out).strip():
        raise OutputError("--out: empty path; name a new directory")
    p = Path(out).expanduser().absolute().resolve()
    cwd = Path.cwd().resolve()
    if p == cwd or p in cwd.parents:
        raise OutputError(
            f"{_label(out)} is the current directory or one of its parents; name a new directory"
        )
    home = Path.home().resolve()
    if p == home or p in home.parents:
        raise OutputError(f"{_label(out)} is your home directory or one of its parents")
    for f in protect:
        fp = Path(f).absolute().resolve()
        if p == fp or p in fp.parents:
            raise OutputError(f"{_label(out)} holds the input file {str(f)!r}; choose another DIR")
    return p


def _probe_writable(target: Path, out: str | os.PathLike) -> None:
    """Create and remove a directory where the output will go (the nearest existing ancestor
    of ``target``, or ``target`` itself when it exists); one line naming the path if not."""
    here = target if target.is_dir() else target.parent
    while not here.exists():
        here = here.parent
    if not here.is_dir():
        raise OutputError(f"{_label(out)}: {str(here)!r} is not a directory")
    probe = here / f".rfpt-probe-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as e:
        raise OutputError(f"{_label(out)}: cannot write in {str(here)!r}: {e.strerror}") from None


def check_target(
    out: str | os.PathLike,
    command: str,
    *,
    force: bool = False,
    protect: Iterable[str | os.PathLike] = (),
) -> Path:
    """Validate an output directory before computing (see the module docstring); returns its
    absolute path.  Raises :class:`OutputError` with one line naming the path."""
    p = _refuse_dangerous(out, protect)
    if p.exists():
        if not p.is_dir():
            raise OutputError(f"{_label(out)} exists and is not a directory")
        holds = marker_command(p)
        if holds != command and any(p.iterdir()) and not force:
            what = f"the output of `rfpt {holds}`" if holds else "files rfpt did not write"
            raise OutputError(
                f"{_label(out)} holds {what}; choose a new directory, or pass --force to replace it"
            )
    _probe_writable(p, out)
    return p


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def clean_stale(target: Path) -> list[Path]:
    """Remove ``target``'s temporaries left by processes that no longer run; an
    ``OUT.old-*`` whose replacement never arrived is renamed back to ``OUT`` first.
    Returns the paths removed or restored."""
    done: list[Path] = []
    try:
        siblings = list(target.parent.iterdir())
    except OSError:
        return done
    for s in siblings:
        m = _TEMP.match(s.name)
        if not m or m["name"] != target.name or _alive(int(m["pid"])):
            continue
        inner = s / target.name
        if m["kind"] == "old" and not target.exists() and inner.is_dir():
            os.replace(inner, target)
        shutil.rmtree(s, ignore_errors=True)
        done.append(s)
    return done


def _sibling(target: Path, kind: str) -> Path:
    return target.parent / f"{target.name}.{kind}-{os.getpid()}-{secrets.token_hex(4)}"


@contextmanager
def atomic_directory(
    out: str | os.PathLike,
    command: str = "run",
    *,
    force: bool = False,
    protect: Iterable[str | os.PathLike] = (),
) -> Iterator[Path]:
    """Yield a fresh temporary sibling of ``out`` to fill; on success it replaces ``out``, on
    any failure (an exception, Ctrl-C) it is removed and ``out`` is left as it was.

    ``out`` is checked with :func:`check_target` first (so even a caller that skipped the early
    check cannot replace a directory that is not its own output).
    """
    target = check_target(out, command, force=force, protect=protect)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(target)
    tmp = _sibling(target, "tmp")
    tmp.mkdir()  # the umask's mode, like any directory the user makes
    try:
        write_marker(tmp, command)
        yield tmp
        if target.exists():
            old = _sibling(target, "old")
            old.mkdir()
            os.replace(target, old / target.name)
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
