"""Faults: nothing a user had is lost, nothing that is not there is reported.

Output directories (``rfpt run``/``tune``/``sweep --out``), verified resume of sweeps (deleted
store, deleted or corrupt chunks, missing markers, corrupt ``sweep.json``), kills with ``-9``
during setup, compute and writing, Ctrl-C, concurrent sweeps, read-only and full file
systems, memory and size checks before work starts, and the smaller points of issue 17.
Kills and interrupts run ``rfpt`` in a child process that patches one function to signal
itself at the chosen moment, so the fault lands exactly there.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from rfpt_jax import cli, outputs, sweep
from rfpt_jax.experiments import runner
from rfpt_jax.outputs import MARKER

EXP = "ch6-duffing"
SHORT = ["--horizon", "0.2", "--set", "sim.window_start=0.1", "--controllers", "C3"]

# 12 points in 3 blocks of 4 (chunk 4), 100 cycles each: classes of every kind but chattering
SWEEP = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 0.1
window = [0.05, 0.1]
[grid]
"rfpt.A" = { logspace = [-4, 0, 3] }
"rfpt.K" = { values = [-1e4, -1e3, -1e2, 1e10] }
"""
CHUNK = ["--chunk", "4"]


def _write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return err


def _child(tmp: Path, prelude: str, argv: list[str], **kw) -> subprocess.CompletedProcess:
    """``rfpt argv`` in a child process after ``prelude`` (which patches the fault in).

    The child sets SIGINT's disposition itself: a test suite started with SIGINT ignored (a
    script's background job, ``nohup ... &``) would hand that on, and a child that ignores
    SIGINT, as every Python program started that way does, is not interrupted by it."""
    code = (
        "import signal\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
        + textwrap.dedent(prelude)
        + f"\nfrom rfpt_jax import cli\nraise SystemExit(cli.main({argv!r}))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code], cwd=tmp, capture_output=True, text=True, timeout=300, **kw
    )


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep run once, undisturbed: classes and RMS to compare every recovery with."""
    d = tmp_path_factory.mktemp("ref")
    cfg = _write(d / "s.toml", SWEEP)
    assert cli.main(["sweep", str(cfg), "--out", str(d / "S"), *CHUNK]) == 0
    ds = xr.open_zarr(d / "S" / "results.zarr").load()
    assert ds.attrs["complete"]
    assert set(np.unique(ds.stability.values)) >= {"diverged", "false_fixed_point"}
    return d, ds


def _same(store: Path, ref) -> None:
    ds = xr.open_zarr(store).load()
    assert ds.attrs["complete"]
    np.testing.assert_array_equal(ds.stability.values, ref.stability.values)
    np.testing.assert_array_equal(ds.rms_e1.values, ref.rms_e1.values)


def _copy_sweep(reference, tmp_path) -> tuple[Path, Path]:
    d, _ = reference
    shutil.copytree(d / "S", tmp_path / "S")
    return _write(tmp_path / "s.toml", SWEEP), tmp_path / "S"


# ------------------------------------------------------------------------ output directories


def test_run_refuses_a_directory_of_user_files(tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    (d / "keep").write_text("x")
    assert cli.main(["run", EXP, *SHORT, "--out", str(d)]) == 2
    assert "--force" in _err(capsys)
    assert (d / "keep").read_text() == "x"
    assert sorted(os.listdir(tmp_path)) == ["d"]


@pytest.mark.parametrize("out", [".", "..", "", "sub/.."])
def test_run_never_touches_the_current_directory_or_a_parent(tmp_path, monkeypatch, capsys, out):
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep").write_text("x")
    assert cli.main(["run", EXP, *SHORT, "--out", out, "--force"]) == 2
    err = _err(capsys)
    assert "current directory" in err or "empty path" in err
    assert sorted(os.listdir(tmp_path)) == ["keep", "sub"]


def test_tune_empty_out_keeps_the_config(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    src = Path(__file__).parents[1] / "sweeps" / "tune-ch6-duffing.toml"
    (tmp_path / "t.toml").write_text(src.read_text())
    for out in ("", "."):
        assert cli.main(["tune", "t.toml", "--out", out, "--steps", "1"]) == 2
        assert _err(capsys)
    assert sorted(os.listdir(tmp_path)) == ["t.toml"]


def test_out_holding_the_config_is_refused(tmp_path, capsys):
    cfg = _write(tmp_path / "s.toml", SWEEP)
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path), "--force"]) == 2
    assert "input file" in _err(capsys)
    run_file = tmp_path / "conf" / "r.toml"
    run_file.parent.mkdir()
    run_file.write_text(
        'experiment = "ch6-duffing"\ncontrollers = ["C3"]\n'
        "[sim]\nhorizon = 0.2\nwindow_start = 0.1\n"
    )
    assert cli.main(["run", str(run_file), "--out", str(run_file.parent), "--force"]) == 2
    assert "input file" in _err(capsys)
    assert run_file.exists()


def test_run_into_a_sweep_directory_is_refused(reference, tmp_path, capsys):
    _, s = _copy_sweep(reference, tmp_path)
    before = sorted(p.name for p in s.iterdir())
    assert cli.main(["run", EXP, *SHORT, "--out", str(s)]) == 2
    assert "rfpt sweep" in _err(capsys)
    assert sorted(p.name for p in s.iterdir()) == before
    _same(s / "results.zarr", reference[1])


def test_sweep_into_a_run_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "r"
    assert cli.main(["run", EXP, *SHORT, "--out", str(out)]) == 0
    cfg = _write(tmp_path / "s.toml", SWEEP)
    assert cli.main(["sweep", str(cfg), "--out", str(out)]) == 2
    assert "rfpt run" in _err(capsys)
    assert (out / "summary.json").exists()


def test_output_mode_follows_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert cli.main(["run", EXP, *SHORT, "--out", str(tmp_path / "o")]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == 0o755
    assert json.loads((tmp_path / "o" / MARKER).read_text())["command"] == "run"


def test_stale_temporaries_are_cleaned_and_an_orphaned_old_output_restored(tmp_path):
    dead = _dead_pid()
    out = tmp_path / "o"
    tmp = tmp_path / f"o.tmp-{dead}-abcd"
    tmp.mkdir()
    (tmp / "half.png").write_text("half")
    old = tmp_path / f"o.old-{dead}-ef01"  # killed between the two renames of a replacement
    (old / "o").mkdir(parents=True)
    outputs.write_marker(old / "o", "run")
    (old / "o" / "summary.json").write_text("{}")
    alive = tmp_path / f"o.tmp-{os.getppid()}-beef"  # a running process's: left alone
    alive.mkdir()
    assert sorted(outputs.clean_stale(out)) == sorted([tmp, old])
    assert not tmp.exists() and not old.exists() and alive.exists()
    assert (out / "summary.json").read_text() == "{}"  # the earlier output is back
    alive.rmdir()


def test_a_file_that_fails_half_way_leaves_the_old_one(tmp_path):
    f = tmp_path / "index.html"
    f.write_text("old page")
    with pytest.raises(OSError), outputs.atomic_file(f) as tmp:
        tmp.write_text("half a new pa")
        raise OSError(28, "No space left on device")
    assert f.read_text() == "old page"
    assert os.listdir(tmp_path) == ["index.html"]
    outputs.write_json(f, {"x": float("nan")})
    assert json.loads(f.read_text()) == {"x": None}


def test_killed_while_writing_leaves_nothing_under_the_final_name(tmp_path):
    prelude = """
        import os, signal
        import numpy as np
        np.savez = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
    """
    r = _child(tmp_path, prelude, ["run", EXP, *SHORT, "--out", "o"])
    assert r.returncode == -signal.SIGKILL
    assert not (tmp_path / "o").exists()
    (stale,) = tmp_path.glob("o.tmp-*")
    assert (stale / "summary.json").exists()  # it was killed half-way through writing
    assert cli.main(["run", EXP, *SHORT, "--out", str(tmp_path / "o")]) == 0
    assert sorted(os.listdir(tmp_path)) == ["o"]  # the stale temporary is gone


def test_ctrl_c_is_one_line_exit_130_and_leaves_nothing(tmp_path):
    prelude = """
        import os, signal
        from rfpt_jax import report
        def interrupt(*a, **k):
            os.kill(os.getpid(), signal.SIGINT)
        report.write_figures = interrupt
    """
    r = _child(tmp_path, prelude, ["run", EXP, *SHORT, "--out", "o"])
    assert r.returncode == 130
    assert r.stderr.strip().splitlines() == [
        "rfpt: interrupted; nothing half-written was left behind"
    ]
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------ file systems


@contextlib.contextmanager
def _mounted_tmpfs(where: Path, options: str):
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                       capture_output=True)  # fmt: skip
    try:
        yield r.returncode == 0
    finally:
        if r.returncode == 0:
            subprocess.run(["umount", str(where)], capture_output=True)


@contextlib.contextmanager
def _read_only_dir(tmp_path: Path):
    """A directory nobody can write in: mode 0555 for a normal user; a read-only tmpfs for root
    (who ignores modes), or ``/sys``, which refuses new entries even to root."""
    ro = tmp_path / "ro"
    if os.geteuid() != 0:
        ro.mkdir()
        ro.chmod(0o555)
        try:
            yield ro
        finally:
            ro.chmod(0o755)
        return
    with _mounted_tmpfs(ro, "ro,size=64k") as ok:
        yield ro if ok else Path("/sys")


@pytest.mark.parametrize("command", ["run", "tune", "sweep"])
def test_read_only_out_is_one_line_before_any_computing(tmp_path, capsys, command):
    cfg = _write(tmp_path / "s.toml", SWEEP)
    tune_cfg = Path(__file__).parents[1] / "sweeps" / "tune-ch6-duffing.toml"
    with _read_only_dir(tmp_path) as ro:
        out = str(ro / "o")
        argv = {
            "run": ["run", EXP, *SHORT, "--out", out],
            "tune": ["tune", str(tune_cfg), "--out", out, "--steps", "1"],
            "sweep": ["sweep", str(cfg), "--out", out],
        }[command]
        assert cli.main(argv) == 2
        captured = capsys.readouterr()
        assert "cannot write" in captured.err and str(ro) in captured.err
        assert "Traceback" not in captured.err
        assert "cycles" not in captured.out  # refused before the run started


def test_full_disk_is_one_line_and_leaves_nothing(tmp_path):
    """``ulimit -f``: writing the figures fails with EFBIG (SIGXFSZ is ignored)."""
    code = (
        "import resource; resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))\n"
        "from rfpt_jax import cli\n"
        f"raise SystemExit(cli.main({['run', EXP, *SHORT, '--out', 'o']!r}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert r.returncode == 2
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("rfpt: error:") and "File too large" in line
    assert os.listdir(tmp_path) == []


def test_no_space_left_on_a_small_tmpfs(tmp_path, capsys):
    if os.geteuid() != 0:  # the monkeypatched writer below covers the same path without root
        pytest.skip("mounting a tmpfs needs root")
    with _mounted_tmpfs(tmp_path / "small", "size=16k") as ok:
        if not ok:
            pytest.skip("this machine refuses tmpfs mounts")
        out = tmp_path / "small" / "o"
        assert cli.main(["run", EXP, *SHORT, "--out", str(out)]) == 2  # refused before work
        assert "trajectories.npz would take" in _err(capsys)
        assert cli.main(["run", EXP, *SHORT, "--no-trajectories", "--out", str(out)]) == 2
        err = _err(capsys)
        assert "No space left on device" in err
        assert os.listdir(tmp_path / "small") == []


def test_a_writer_failing_with_enospc_is_one_line(tmp_path, monkeypatch, capsys):
    import errno

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "o"))

    monkeypatch.setattr(np, "savez", full)
    assert cli.main(["run", EXP, *SHORT, "--out", str(tmp_path / "o")]) == 2
    assert "No space left on device" in _err(capsys)
    assert os.listdir(tmp_path) == []


def test_sweep_out_is_an_existing_file(tmp_path, capsys):
    cfg = _write(tmp_path / "s.toml", SWEEP)
    (tmp_path / "f").write_text("mine")
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "f")]) == 2
    assert "not a directory" in _err(capsys)
    assert (tmp_path / "f").read_text() == "mine"


def test_bad_scheduler_address_is_one_line(tmp_path, capsys):
    cfg = _write(tmp_path / "s.toml", SWEEP)
    for address in ("not-an-address", "tcp://127.0.0.1:1"):
        assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "S"), "--scheduler",
                         address]) == 2  # fmt: skip
        err = _err(capsys)
        assert err.startswith("rfpt: error: --scheduler") and address in err


# ------------------------------------------------------------------------ verified resume


@pytest.mark.parametrize(
    "removed,warning",
    [("results.zarr", "recomputing all blocks"), ("blocks_done", "blocks_done' is missing")],
)
def test_deleted_store_or_markers_are_recomputed_not_trusted(
    reference, tmp_path, capsys, removed, warning
):
    cfg, s = _copy_sweep(reference, tmp_path)
    shutil.rmtree(s / removed)
    assert cli.main(["sweep", str(cfg), "--out", str(s), *CHUNK]) == 0
    assert warning in capsys.readouterr().err
    _same(s / "results.zarr", reference[1])
    ds = xr.open_zarr(s / "results.zarr")
    assert json.loads(ds.attrs["timings"])["points_computed"] == 12  # every block again


@pytest.mark.parametrize("damage", ["delete", "corrupt"])
def test_damaged_chunk_is_recomputed(reference, tmp_path, capsys, damage):
    cfg, s = _copy_sweep(reference, tmp_path)
    chunk = s / "results.zarr" / "stability" / "1.0"
    if damage == "delete":
        chunk.unlink()
    else:
        chunk.write_bytes(b"\x00garbage" * 8)
    assert cli.main(["sweep", str(cfg), "--out", str(s), *CHUNK]) == 0
    err = capsys.readouterr().err
    assert "1 of 3 finished block(s) are missing or corrupt" in err
    _same(s / "results.zarr", reference[1])
    ds = xr.open_zarr(s / "results.zarr")
    assert json.loads(ds.attrs["timings"])["points_computed"] == 4  # only that block


def test_report_refuses_damaged_stores(reference, tmp_path, capsys):
    _, s = _copy_sweep(reference, tmp_path)
    (s / "results.zarr" / "stability" / "2.0").unlink()  # classes missing, store "complete"
    assert cli.main(["report", str(s)]) == 2
    assert "2_0 (stability differs from its marker)" in _err(capsys)
    (s / "results.zarr" / "rms_e1" / "0.0").write_bytes(b"garbage")
    assert cli.main(["report", str(s)]) == 2
    assert "not a readable sweep result" in _err(capsys)
    bogus = tmp_path / "B" / "results.zarr"
    bogus.mkdir(parents=True)
    (bogus / ".zgroup").write_text("not json")
    assert cli.main(["report", str(tmp_path / "B")]) == 2
    assert "not a readable sweep result" in _err(capsys)


def _drawn(s: Path) -> list[Path]:
    return sorted(s.glob("*.png")) + sorted(s.glob("index.html"))


def test_report_verifies_every_block_against_its_marker(reference, tmp_path, capsys):
    """Issue 25 case 8: a deleted RMS chunk (which reads as NaN, the store still "complete")
    is refused in one line naming the block and the variable, and nothing is drawn; the
    intact store reports, and so does one whose sweep.json predates the recorded order."""
    _, s = _copy_sweep(reference, tmp_path)
    assert cli.main(["report", str(s)]) == 0
    capsys.readouterr()
    for p in _drawn(s):
        p.unlink()
    meta = json.loads((s / "sweep.json").read_text())
    assert meta["variables"][:4] == ["rms_e1", "max_abs_e1", "rms_e2", "max_abs_e2"]
    del meta["variables"]  # a sweep started before the order was recorded: derived
    (s / "sweep.json").write_text(json.dumps(meta))
    assert cli.main(["report", str(s)]) == 0
    capsys.readouterr()
    for p in _drawn(s):
        p.unlink()
    (s / "results.zarr" / "rms_e1" / "1.0").unlink()
    assert cli.main(["report", str(s)]) == 2
    err = _err(capsys)
    assert "\n" not in err and err.startswith("rfpt: error: ")
    assert "1 block(s) do not match" in err and "1_0 (rms_e1 differs from its marker)" in err
    assert _drawn(s) == []
    (s / "blocks_done" / "0_0").unlink()  # a lost marker is damage too
    assert cli.main(["report", str(s)]) == 2
    assert "0_0 (no done-marker), 1_0 (rms_e1" in _err(capsys)
    assert _drawn(s) == []


def test_corrupt_sweep_json_is_one_line_and_force_starts_afresh(reference, tmp_path, capsys):
    cfg, s = _copy_sweep(reference, tmp_path)
    (s / "sweep.json").write_text("{")
    assert cli.main(["sweep", str(cfg), "--out", str(s), *CHUNK]) == 2
    err = _err(capsys)
    assert "sweep.json" in err and "--force" in err
    assert cli.main(["sweep", str(cfg), "--out", str(s), *CHUNK, "--force"]) == 0
    _same(s / "results.zarr", reference[1])


def test_rerun_of_a_complete_sweep_keeps_its_timings(reference, tmp_path):
    cfg, s = _copy_sweep(reference, tmp_path)
    before = xr.open_zarr(s / "results.zarr").attrs["timings"]
    assert cli.main(["sweep", str(cfg), "--out", str(s), *CHUNK]) == 0
    assert xr.open_zarr(s / "results.zarr").attrs["timings"] == before
    assert json.loads(before)["points_computed"] == 12


@pytest.mark.parametrize(
    "where,patch",
    [
        # setup: after sweep.json, before the store is in place
        ("setup", "store.zarr.consolidate_metadata = kill"),  # in create_store
        # compute: the second block's simulation
        (
            "compute",
            "sweep.compute_block = lambda *a, _n=[], _f=sweep.compute_block: "
            "(_f(*a), _n.append(1)) if len(_n) < 1 else kill()",
        ),  # fmt: skip
        # writing: the second block's data is in the store, its marker is not
        (
            "write",
            "store.block_record = lambda *a, _n=[], _f=store.block_record: "
            "_f(*a) if _n.append(1) or len(_n) < 2 else kill()",
        ),  # fmt: skip
    ],
)
def test_kill_9_then_resume_gives_the_undisturbed_result(reference, tmp_path, where, patch):
    cfg = _write(tmp_path / "s.toml", SWEEP)
    prelude = f"""
        import os, signal
        from rfpt_jax.sweep import run as sweep  # where the blocks are computed
        from rfpt_jax.sweep import store  # where they are stored
        def kill(*a, **k):
            os.kill(os.getpid(), signal.SIGKILL)
        {patch}
    """
    r = _child(tmp_path, prelude, ["sweep", "s.toml", "--out", "S", *CHUNK])
    assert r.returncode == -signal.SIGKILL, r.stderr
    store = tmp_path / "S" / "results.zarr"
    if store.exists():
        assert not xr.open_zarr(store).attrs["complete"]
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "S"), *CHUNK]) == 0
    _same(store, reference[1])
    assert not list((tmp_path / "S").glob("results.zarr.tmp-*"))


def test_ctrl_c_during_a_sweep_then_resume(reference, tmp_path):
    prelude = """
        import os, signal
        from rfpt_jax.sweep import run as sweep  # where the blocks are computed
        _f = sweep.compute_block
        def compute(plan, sl, *a, _n=[0]):
            _n[0] += 1
            if _n[0] == 2:
                os.kill(os.getpid(), signal.SIGINT)
            return _f(plan, sl, *a)
        sweep.compute_block = compute
    """
    r = _child(tmp_path, prelude, ["sweep", str(_write(tmp_path / "s.toml", SWEEP)), "--out",
                                   "S", *CHUNK])  # fmt: skip
    assert r.returncode == 130
    assert r.stderr.strip().splitlines()[-1].startswith("rfpt: interrupted")
    assert "Traceback" not in r.stderr
    assert not xr.open_zarr(tmp_path / "S" / "results.zarr").attrs["complete"]
    assert cli.main(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "S"),
                     *CHUNK]) == 0  # fmt: skip
    _same(tmp_path / "S" / "results.zarr", reference[1])


def test_a_second_sweep_on_a_directory_in_use_is_refused(tmp_path, capsys):
    cfg = _write(tmp_path / "s.toml", SWEEP)
    with sweep.sweep_directory(tmp_path / "S"):
        assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "S"), *CHUNK]) == 2
        err = _err(capsys)
        assert f"in use by another sweep (pid {os.getpid()})" in err
    assert not (tmp_path / "S" / "results.zarr").exists()
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "S"), *CHUNK]) == 0
    assert _err(capsys) == ""  # a fresh sweep has nothing to warn about


def test_sweep_setup_memory_does_not_grow_with_the_grid(tmp_path):
    """A 10M-point grid: the store's layout is written lazily and points are generated per
    block, so setup allocates a few MB, not the ~1.3 GB a dense template took."""
    cfg = sweep.parse_config(
        {
            "experiment": "ch6-duffing",
            "controller": "C6",
            "horizon": 0.001,
            "window": [0.0, 0.001],
            "grid": {
                "rfpt.A": {"logspace": [-4, 0, 4000]},
                "rfpt.K": {"linspace": [-1e4, -10, 2500]},
            },
        }
    )
    assert cfg.size == 10_000_000
    from rfpt_jax.experiments import EXPERIMENTS  # noqa: F401 - imports are not setup memory

    tracemalloc.start()
    with sweep.sweep_directory(tmp_path / "S"):
        plan = sweep.prepare(cfg, tmp_path / "S", 4096)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 64 * 2**20, peak  # measured: 2.5 MB alone, 22 MB inside the test suite
    assert len(plan.blocks) == 4000  # one row of 2500 points per block
    cols = sweep.block_columns(cfg, plan.blocks[7], 2500)
    np.testing.assert_allclose(cols[0], cfg.axes[0].values[7])
    np.testing.assert_allclose(cols[1], cfg.axes[1].values)


# ------------------------------------------------------------------------ sizes and sanity


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--horizon", "1e7"], "more than the limit of 1e+08"),
        (["--set", "sim.dt_cycle=1e-12"], "more than the limit of 1e+08"),
        (["--horizon", "0.2", "--save-every", "3"], "does not divide"),
        (["--horizon", "0.2", "--save-every", "0"], "--save-every"),
    ],
)
def test_run_sizes_are_checked_before_work(tmp_path, capsys, argv, needle):
    assert cli.main(["run", EXP, *argv, "--out", str(tmp_path / "o")]) == 2
    assert needle in _err(capsys)
    assert os.listdir(tmp_path) == []


def test_run_that_cannot_fit_in_memory_names_the_sizes(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "available_memory", lambda: 2**30)  # the run's size check
    # 6 controllers x 2e6 samples x 200 B x 3 copies = 7.2 GB > half of 1 GiB
    assert cli.main(["run", EXP, "--horizon", "2000", "--out", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert "GiB of trajectories in memory" in err and "1.0 GiB available" in err
    assert "--save-every" in err
    monkeypatch.setattr(runner, "free_disk", lambda path: 1000)
    monkeypatch.setattr(runner, "available_memory", lambda: 2**40)
    assert cli.main(["run", EXP, *SHORT, "--out", str(tmp_path / "o")]) == 2
    assert "trajectories.npz would take" in _err(capsys)
    assert os.listdir(tmp_path) == []


def test_no_trajectories_and_save_every(tmp_path):
    assert cli.main(["run", EXP, *SHORT, "--no-trajectories", "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "summary.json").exists()
    assert not (tmp_path / "a" / "trajectories.npz").exists()
    assert cli.main(["run", EXP, *SHORT, "--save-every", "10", "--out", str(tmp_path / "b")]) == 0
    with np.load(tmp_path / "b" / "trajectories.npz") as z:
        np.testing.assert_allclose(z["C3/t"], np.arange(20) * 0.01, atol=1e-12)


def test_logspace_that_overflows_is_refused(tmp_path, capsys):
    cfg = _write(tmp_path / "s.toml", SWEEP.replace("[-4, 0, 3]", "[-4, 400, 3]"))
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "S")]) == 2
    assert "not finite positive numbers" in _err(capsys)
    assert not (tmp_path / "S").exists()


def test_tune_init_true_is_not_a_number(tmp_path, capsys):
    src = (Path(__file__).parents[1] / "sweeps" / "tune-ch6-duffing.toml").read_text()
    text = src.replace("init = 1e-2", "init = true", 1)
    assert text != src
    cfg = _write(tmp_path / "t.toml", text)
    assert cli.main(["tune", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "init: True is not a number" in _err(capsys)


def test_run_file_errors_name_the_file_not_set(tmp_path, capsys):
    f = _write(tmp_path / "r.toml", 'experiment = "ch6-duffing"\n[set]\n"plant.nope" = 1.0\n')
    assert cli.main(["run", str(f), "--out", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert f"{f}: set.plant.nope" in err and "--set" not in err
    f = _write(tmp_path / "r.toml", 'experiment = "ch6-duffing"\n[sim]\nsubsteps = 1.5\n')
    assert cli.main(["run", str(f), "--out", str(tmp_path / "o")]) == 2
    assert f"{f}: sim.substeps" in _err(capsys)


# ------------------------------------------------------------------ sweep identity (issue 25)

ARM_SWEEP = """
experiment = "my_arm.py:EXPERIMENT"
controller = "RFPT"
horizon = 0.1
window = [0.05, 0.1]
[grid]
"rfpt.A" = { logspace = [-6, -2, 4] }
"rfpt.K" = { values = [-1e5, -1e4] }
"""


def _reload_file_experiments(monkeypatch) -> None:
    """Forget the file experiments this process imported, as a new ``rfpt`` process would."""
    from rfpt_jax.experiments import registry

    monkeypatch.setattr(registry, "_LOADED", {})
    monkeypatch.setattr(registry, "_SOURCES", {})
    for name in [m for m in sys.modules if m.startswith("_rfpt_user_my_arm")]:
        monkeypatch.delitem(sys.modules, name)


def test_a_sweep_knows_its_experiment(tmp_path, capsys, monkeypatch):
    """Interrupted after 2 of 4 blocks, the arm's J edited in its file: the resume is refused
    with one line naming the change, and so is rerunning the complete sweep after an edit;
    --force gives the fresh result.  The identity is in sweep.json and the store's attrs, and
    a Dask worker that resolves another identity refuses its block."""
    from rfpt_jax.sweep import run as sweep_run
    from rfpt_jax.sweep import scaleout

    arm = tmp_path / "my_arm.py"
    text = (Path(__file__).resolve().parents[1] / "examples" / "robot_arm.py").read_text()
    assert text.count('"plant": {"J": 1.2,') == 1
    arm.write_text(text)
    cfg = _write(tmp_path / "arm.toml", ARM_SWEEP)
    out = tmp_path / "S"
    argv = ["sweep", str(cfg), "--out", str(out), "--chunk", "2"]
    compute = sweep_run.compute_block

    calls: list = []

    def interrupted(plan, sl, *a):
        calls.append(sl)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return compute(plan, sl, *a)

    monkeypatch.setattr(sweep_run, "compute_block", interrupted)
    assert cli.main(argv) == 130
    monkeypatch.setattr(sweep_run, "compute_block", compute)
    capsys.readouterr()
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["identity"]["parameters"]["plant.J"] == 1.2
    assert meta["identity"]["experiment"]["source"]["file"] == str(arm)
    held = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    assert len(list((out / "blocks_done").iterdir())) == 2

    arm.write_text(text.replace('"plant": {"J": 1.2,', '"plant": {"J": 3.0,'))
    _reload_file_experiments(monkeypatch)
    assert cli.main(argv) == 2
    (line,) = _err(capsys).splitlines()
    assert "plant.J 1.2 -> 3.0" in line and "my_arm.py" in line and "--force" in line, line
    assert {p: p.read_bytes() for p in held} == held  # nothing touched

    assert cli.main([*argv, "--force"]) == 0
    fresh = tmp_path / "F"
    assert cli.main(["sweep", str(cfg), "--out", str(fresh), "--chunk", "2"]) == 0
    forced = xr.open_zarr(out / "results.zarr").load()
    assert forced.attrs["complete"]
    assert json.loads(forced.attrs["identity"])["parameters"]["plant.J"] == 3.0
    assert forced.attrs["identity_digest"] == json.loads((out / "sweep.json").read_text())["digest"]
    for v in ("stability", "rms_e", "diverged"):
        np.testing.assert_array_equal(forced[v].values, xr.open_zarr(fresh / "results.zarr")[v])
    _reload_file_experiments(monkeypatch)
    assert cli.main(argv) == 0  # the same identity in a new process: nothing recomputed
    again = xr.open_zarr(out / "results.zarr")
    assert again.attrs["timings"] == forced.attrs["timings"]

    # rerunning the complete sweep after an edit: refused, also for the file alone
    for edited, named in [
        (text, "plant.J 3.0 -> 1.2"),
        (text.replace('"plant": {"J": 1.2,', '"plant": {"J": 3.0,') + "\n# a comment\n",
         f"the experiment's file {str(arm)!r} changed"),
    ]:  # fmt: skip
        arm.write_text(edited)
        _reload_file_experiments(monkeypatch)
        complete = {p: p.read_bytes() for p in (out / "results.zarr").rglob("*") if p.is_file()}
        assert cli.main(argv) == 2
        (line,) = _err(capsys).splitlines()
        assert named in line, line
        assert {p: p.read_bytes() for p in complete} == complete

    # a Dask worker checks the identity it computes under (here: the edited file's)
    source = sweep.load_config(cfg).source
    sl = (slice(0, 2), slice(0, 1))
    with pytest.raises(sweep.SweepConfigError, match=r"a Dask worker resolves a different sweep"):
        scaleout._dask_task(source, f"{arm}:EXPERIMENT", str(out), (2, 1), sl,
                            digest=meta["digest"])  # fmt: skip
