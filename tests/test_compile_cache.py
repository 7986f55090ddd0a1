"""The CLI's persistent compilation cache: where it lives, how it is turned off, that it fills."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_the_suite_runs_without_the_cache():
    assert os.environ.get(ENV) == "off"  # tests/conftest.py: no user cache is read or written


@pytest.mark.parametrize("command", ["sweep"])
def test_cli_fills_the_cache(tmp_path, command):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'experiment = "ch6-duffing"\ncontroller = "C6"\nhorizon = 0.05\nwindow = [0.0, 0.05]\n'
        '[grid]\n"rfpt.A" = { values = [1e-2, 2e-2] }\n'
    )
    env = {**os.environ, ENV: str(tmp_path / "cache")}
    r = subprocess.run(
        [sys.executable, "-m", "rfpt_jax.cli", command, str(cfg), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert any((tmp_path / "cache").iterdir())  # the compiled sweep was written there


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
