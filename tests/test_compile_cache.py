"""The CLI's persistent compilation cache: where it lives, how it is turned off, that it fills,
and that its faults are one line and leave no damaged entry (issue 25)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
from jax._src.compilation_cache import decompress_executable

from rfpt_jax.compile_cache import ENV, cache_dir


def test_cache_dir_resolution(monkeypatch, tmp_path):
    monkeypatch.setenv(ENV, str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    for off in ("off", "0", "", "None"):
        monkeypatch.setenv(ENV, off)
        assert cache_dir() is None
    monkeypatch.delenv(ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "rfpt_jax" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == Path.home() / ".cache" / "rfpt_jax" / "jax"


def test_the_suite_compiles_into_a_fresh_cache_of_its_own():
    """tests/conftest.py: one temporary cache per test run, never a user's; the in-process
    tests and the CLI processes they start share it."""
    path = cache_dir()
    assert path is not None and path.name.startswith("rfpt-jax-test-cache-"), path
    assert Path(tempfile.gettempdir()) in path.parents
    assert path != Path.home() / ".cache" / "rfpt_jax" / "jax"
    assert jax.config.jax_compilation_cache_dir == str(path)


def test_cli_fills_the_cache_and_a_truncated_entry_is_one_line_and_replaced(tmp_path):
    """A sweep fills the cache; entries cut short (a full disk) cost the next sweep one warning
    line, and are removed and written again (every entry decompresses afterwards)."""
    env = {**os.environ, ENV: str(tmp_path / "cache")}
    argv = [sys.executable, "-m", "rfpt_jax.cli", "sweep", str(_sweep_config(tmp_path))]
    run = lambda out: subprocess.run([*argv, "--out", str(tmp_path / out)], capture_output=True,  # noqa: E731
                                     text=True, env=env, timeout=600)  # fmt: skip
    r = run("a")
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr
    entries = list((tmp_path / "cache").glob("*-cache"))
    assert entries  # the compiled sweep was written there
    for e in entries:
        e.write_bytes(e.read_bytes()[: len(e.read_bytes()) // 2])
    r = run("b")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rfpt: warning: compilation cache "), lines
    assert "reading an entry failed" in lines[0] and "damaged entr" in lines[0]
    for e in (tmp_path / "cache").glob("*-cache"):
        decompress_executable(e.read_bytes())  # none is left damaged


#: a process that enables the cache, compiles one tiny program and says whether it was loaded
_TINY = """
import jax, jax.monitoring
hits = []
jax.monitoring.register_event_listener(
    lambda event, **kw: hits.append(event) if event.endswith("/cache_hits") else None
)
from rfpt_jax import compile_cache
compile_cache.enable_compilation_cache()
print(float(jax.jit(lambda x: 3.0 * x + 1.0)(2.0)), len(hits))
"""


def test_a_program_that_compiles_in_milliseconds_is_cached_too(tmp_path):
    """``MIN_COMPILE_S = 0``: a program far below JAX's 1 s (and the former 0.1 s) threshold,
    such as a chapter's post-processing kernels, is written by the first process and loaded by
    the second instead of compiled again."""
    env = {**os.environ, ENV: str(tmp_path / "c")}
    run = lambda: subprocess.run([sys.executable, "-c", _TINY], capture_output=True, text=True,  # noqa: E731
                                 env=env, timeout=300, check=True).stdout.split()  # fmt: skip
    assert run() == ["7.0", "0"]
    assert "jit__lambda" in [p.name.split("-")[0] for p in (tmp_path / "c").glob("*-cache")]
    assert run() == ["7.0", "1"]


def test_gc_paused_restores_the_collector():
    import gc

    from rfpt_jax.compile_cache import gc_paused

    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()  # a caller's choice is kept
    finally:
        gc.enable()


def _sweep_config(tmp_path: Path) -> Path:
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'experiment = "ch6-duffing"\ncontroller = "C6"\nhorizon = 0.05\nwindow = [0.0, 0.05]\n'
        '[grid]\n"rfpt.A" = { values = [1e-2, 2e-2] }\n'
    )
    return cfg


def test_a_cache_fault_is_one_line_and_damaged_entries_are_removed(tmp_path, monkeypatch):
    import warnings

    from rfpt_jax import compile_cache

    monkeypatch.setenv(ENV, str(tmp_path / "c"))
    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)
    said: list[str] = []
    path = compile_cache.enable_compilation_cache(warn=said.append)
    try:
        (path / "abc-cache").write_bytes(b"\x28\xb5\x2f\xfd truncated")  # a zstd frame cut short
        (path / "abc-atime").write_bytes(b"12345678")
        (path / "other-file").write_text("not an entry")
        for _ in range(2):  # the same fault twice: one line
            warnings.warn(
                "Error writing persistent compilation cache entry for 'jit_run': "
                "OSError: [Errno 28] No space left on device",
                stacklevel=1,
            )
    finally:
        monkeypatch.setattr(compile_cache, "_REPORT", {})
        import jax

        jax.config.update("jax_compilation_cache_dir", None)
    assert said == [
        f"compilation cache {str(path)!r}: writing an entry failed (OSError: [Errno 28] No "
        "space left on device); compiled without it; removed 1 damaged entry"
    ]
    assert sorted(p.name for p in path.iterdir()) == ["other-file"]
