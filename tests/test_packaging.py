"""Packaging: plants/ installs as rfpt_jax.plants, never as a top-level ``plants``."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_package_list_covers_every_package():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "rfpt_jax").rglob("__init__.py")
    } | {"rfpt_jax.plants"}
    assert listed == found
    assert cfg["package-dir"] == {"rfpt_jax.plants": "plants"}


def test_no_top_level_plants_installed(tmp_path):
    # a user's own plants/ folder next to their script must not break rfpt_jax
    (tmp_path / "plants").mkdir()
    (tmp_path / "plants" / "__init__.py").write_text("raise ImportError('the user one')\n")
    code = (
        "import importlib.util, sys; sys.path.remove('') if '' in sys.path else None; "
        "assert importlib.util.find_spec('plants') is None, 'top-level plants installed'; "
        "sys.path.insert(0, '.'); "
        "import rfpt_jax.plants.duffing as d; print(d.__name__)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "rfpt_jax.plants.duffing"
