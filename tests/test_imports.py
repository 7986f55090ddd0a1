"""Imports follow the command (issue 26): ``rfpt --help``, ``rfpt list`` and ``rfpt report``
import no JAX, optax, diffrax or tune code; ``rfpt run`` no sweep, atlas or tune code;
``import rfpt_jax`` imports no JAX and its flat namespace loads each name on first use."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

import rfpt_jax
from rfpt_jax.experiments import registry

#: what a command that needs no simulation must not import
NO_JAX = ("jax", "jaxlib", "optax", "diffrax", "equinox", "rfpt_jax.tune", "rfpt_jax.loop")
#: what ``rfpt run`` must not import
NO_JOBS = ("rfpt_jax.sweep", "rfpt_jax.tune", "optax", "xarray", "zarr", "dask")


def _modules_after(code: str) -> set[str]:
    """The modules ``code`` leaves in ``sys.modules`` of a fresh interpreter."""
    script = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))\n"
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def _cli(*argv: str) -> str:
    return textwrap.dedent(
        f"""
        import contextlib, io
        from rfpt_jax.cli import main
        with contextlib.redirect_stdout(io.StringIO()):
            rc = main({list(argv)!r})
        assert rc == 0, rc
        """
    )


def _loaded(mods: set[str], names) -> list[str]:
    return sorted(m for m in mods if any(m == n or m.startswith(n + ".") for n in names))


def test_import_rfpt_jax_imports_no_jax():
    mods = _modules_after("import rfpt_jax, rfpt_jax.experiments, rfpt_jax.sweep")
    assert _loaded(mods, NO_JAX) == []
    assert "rfpt_jax.experiments.base" not in mods


@pytest.mark.parametrize("argv", [("--help",), ("list",)])
def test_help_and_list_import_no_jax(argv):
    code = _cli(*argv) if argv != ("--help",) else _cli(*argv).replace("== 0", "in (0, None)")
    mods = _modules_after(code)
    assert _loaded(mods, NO_JAX) == []
    assert _loaded(mods, ("matplotlib", "xarray", "numpy", "rfpt_jax.sweep")) == []


def test_report_imports_no_jax(tmp_path):
    from rfpt_jax import sweep

    cfg = sweep.parse_config(
        {"experiment": "ch6-duffing", "controller": "C6", "horizon": 0.05,
         "window": [0.0, 0.05], "grid": {"rfpt.A": {"values": [1e-3, 1e-2]}}}
    )  # fmt: skip
    sweep.run_sweep(cfg, tmp_path / "s")
    mods = _modules_after(_cli("report", str(tmp_path / "s")))
    assert (tmp_path / "s" / "stability.png").is_file()
    assert _loaded(mods, NO_JAX) == []
    assert "rfpt_jax.experiments.ch6_duffing" not in mods  # static metadata, no chapter
    # the store is read with zarr into numpy (rfpt_jax.sweep.arrays), the figures drawn
    # without pyplot
    assert _loaded(mods, ("xarray", "pandas", "dask", "matplotlib.pyplot")) == []


def test_a_plain_sweep_imports_no_xarray_pandas_or_dask(tmp_path):
    """The store's layout is created with zarr (:func:`rfpt_jax.sweep.arrays.create_store`);
    xarray is the reduction's and the atlas's, which a plain sweep never loads."""
    (tmp_path / "s.toml").write_text(
        'experiment = "ch6-duffing"\ncontroller = "C6"\nhorizon = 0.05\nwindow = [0.0, 0.05]\n'
        '[grid]\n"rfpt.A" = { values = [1e-3, 1e-2] }\n'
    )
    mods = _modules_after(_cli("sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")))
    assert (tmp_path / "o" / "results.zarr").is_dir()
    assert _loaded(mods, ("xarray", "pandas", "dask", "optax", "rfpt_jax.tune")) == []
    assert _loaded(mods, ("rfpt_jax.sweep.atlas", "rfpt_jax.sweep.reduction")) == []
    assert "jax" in mods and "zarr" in mods


def test_run_imports_no_sweep_or_tune(tmp_path):
    out = tmp_path / "run"
    argv = ("run", "ch6-duffing", "--horizon", "0.02", "--set", "sim.window_start=0",
            "--controllers", "C6", "--out", str(out))  # fmt: skip
    mods = _modules_after(_cli(*argv, "--no-trajectories"))
    assert (out / "summary.json").is_file()
    assert _loaded(mods, NO_JOBS) == []
    assert "jax" in mods  # it did simulate


def test_flat_namespace_resolves_every_name_to_its_module():
    for name in rfpt_jax.__all__:
        assert getattr(rfpt_jax, name) is not None, name
    assert set(rfpt_jax.__all__) <= set(dir(rfpt_jax))
    assert rfpt_jax.simulate is rfpt_jax.loop.simulate
    assert rfpt_jax.ConfigError is rfpt_jax.config.ConfigError
    assert rfpt_jax.run_sweep is rfpt_jax.sweep.run_sweep
    assert callable(rfpt_jax.tune) and rfpt_jax.tune.tune is not rfpt_jax.tune
    from rfpt_jax import experiments, sweep

    for pkg in (experiments, sweep):
        for name in pkg.__all__:
            assert getattr(pkg, name) is not None, (pkg.__name__, name)
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        rfpt_jax.nonexistent  # noqa: B018


def test_static_metadata_matches_the_experiments():
    """``rfpt list`` and ``rfpt report`` read the thesis's experiments from static metadata;
    it must say what building each experiment says."""
    assert list(registry.BUILTIN_INFO) == list(registry.BUILTIN_NAMES)
    for name, (_, info) in registry.BUILTIN_INFO.items():
        built = registry.ExperimentInfo.of(registry.get(name))
        assert info == built, name
    assert registry.info("ch12-abs").sweep_heatmaps == ("ratio_to_limit", "stop_distance_m")
