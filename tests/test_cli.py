"""The ``rfpt`` command line: outputs of ``rfpt run``, bad input, atomic writes, ``rfpt list``."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import shutil
import subprocess
import sys

import fresh
import numpy as np
import pytest

from rfpt_jax import cli, report
from rfpt_jax.experiments import get
from rfpt_jax.experiments.base import simulate_controller

EXP = "ch6-duffing"
HORIZON = 0.2
SHORT = ["--horizon", str(HORIZON), "--set", "sim.window_start=0"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TRAJ_FIELDS = ("t", "states", "u", "r_d", "r", "r_obs")


def _finite_numbers(tree, where="summary"):
    """Every number in a JSON tree is finite (bools and ``None`` allowed)."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            _finite_numbers(v, f"{where}.{k}")
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            _finite_numbers(v, f"{where}[{i}]")
    elif isinstance(tree, int | float) and not isinstance(tree, bool):
        assert math.isfinite(tree), where


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    """One short run of every controller (default parameters)."""
    out = tmp_path_factory.mktemp("base") / "run"
    rc = cli.main(["run", EXP, "--out", str(out), *SHORT])
    assert rc == 0
    return out


def _summary(out):
    with open(out / "summary.json") as f:
        return json.load(f)


def test_summary_schema_and_finite_numbers(base_run):
    s = _summary(base_run)
    exp = get(EXP)
    for key in ("experiment", "window", "settings", "controllers", "claims", "timing_s"):
        assert key in s
    assert {"params", "labels"} <= set(s)
    assert s["experiment"] == EXP
    assert s["window"] == [0.0, HORIZON]
    assert s["settings"]["horizon"] == HORIZON
    assert s["settings"]["dt_cycle"] == exp.settings.dt_cycle
    assert set(s["controllers"]) == set(exp.controllers)
    assert s["params"] == json.loads(json.dumps(exp.params))
    assert s["labels"] == dict(exp.labels)
    n = round(HORIZON / exp.settings.dt_cycle)
    for name, m in s["controllers"].items():
        for en in exp.error_names:
            assert math.isfinite(m[f"rms_{en}"]) and m[f"rms_{en}"] >= 0, name
            assert m[f"max_abs_{en}"] >= m[f"rms_{en}"], name
        assert m["diverged"] is False
        assert m["window_samples"] == n
        assert m["rms_response_error"] is not None and math.isfinite(m["rms_response_error"])
        assert set(s["timing_s"][name]) == {"compile", "run"}
    assert len(s["claims"]) == len(exp.claims)
    for c in s["claims"]:
        assert {
            "claim",
            "measured",
            "holds",
            "kind",
            "quote",
            "source",
            "rule",
            "rule_reason",
        } <= set(c)
        assert c["kind"] in ("thesis", "check")
        assert isinstance(c["holds"], bool)
    _finite_numbers(s)


def test_figures_are_pngs(base_run):
    for name in (f"{EXP}.png", f"{EXP}_response.png"):
        path = base_run / name
        assert path.stat().st_size > 1000
        assert path.read_bytes()[:8] == PNG_MAGIC


def test_trajectories_npz(base_run):
    exp = get(EXP)
    n = round(HORIZON / exp.settings.dt_cycle)
    with np.load(base_run / "trajectories.npz") as z:
        assert list(z["state_names"]) == list(exp.plant.state_names)
        for c in exp.controllers:
            for f in TRAJ_FIELDS:
                assert f"{c}/{f}" in z.files
                assert z[f"{c}/{f}"].shape[0] == n
                assert np.all(np.isfinite(z[f"{c}/{f}"]))
            assert z[f"{c}/states"].shape == (n, len(exp.plant.state_names))
            np.testing.assert_allclose(z[f"{c}/t"], np.arange(n) * exp.settings.dt_cycle)
            # the saved tracking error is exp.error_fn of the saved states: e1 = x1 - y1
            states = z[f"{c}/states"]
            np.testing.assert_allclose(z[f"{c}/errors"][:, 0], states[:, 0] - states[:, 2])


def test_no_temporary_directories_left(base_run):
    assert sorted(os.listdir(base_run.parent)) == ["run"]


def test_set_changes_metrics_and_params(base_run, tmp_path, capsys):
    out = tmp_path / "g2"
    rc = cli.main(["run", EXP, "--out", str(out), *SHORT, "--set", "rfpt.G2.A=0.02"])
    assert rc == 0
    s, base = _summary(out), _summary(base_run)
    assert s["params"]["rfpt"]["G2"]["A"] == 0.02
    assert base["params"]["rfpt"]["G2"]["A"] == 0.01
    assert s["controllers"]["C6"]["rms_e1"] != base["controllers"]["C6"]["rms_e1"]
    # controllers that do not read G2 are untouched
    assert s["controllers"]["C3"] == base["controllers"]["C3"]
    text = capsys.readouterr().out
    assert "rms_e1" in text and "C6" in text and "claims:" in text


def test_controllers_subset_and_settings(tmp_path, capsys):
    out = tmp_path / "sub"
    argv = ["run", EXP, "--out", str(out), "--horizon", "0.1", "--controllers", "C6,C3,C6"]
    for setting in ("sim.dt_cycle=0.002", "sim.substeps=3", "sim.window_start=0"):
        argv += ["--set", setting]
    assert cli.main(argv) == 0
    s = _summary(out)
    assert list(s["controllers"]) == ["C6", "C3"]
    assert s["settings"] == {
        "dt_cycle": 0.002,
        "horizon": 0.1,
        "substeps": 3,
        "window_start": 0,
        "save_every": 1,
    }
    # only the claim comparing C3 and C6 can be evaluated
    assert [c["claim"].split()[0] for c in s["claims"]] == ["C6"]
    with np.load(out / "trajectories.npz") as z:
        assert z["C6/t"].shape == (50,)
        assert not any(k.startswith("C1/") for k in z.files)
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("C6 ") for line in lines)
    assert any(line.startswith("C3 ") for line in lines)


def test_existing_output_is_replaced(tmp_path):
    """An earlier run's output (recognised by its marker) is replaced; a directory of the
    user's is refused, and replaced only with --force."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    argv = ["run", EXP, "--out", str(out), *SHORT, "--controllers", "C3"]
    assert cli.main(argv) == 2
    assert (out / "stale.txt").read_text() == "old"
    assert cli.main([*argv, "--force"]) == 0
    assert not (out / "stale.txt").exists()
    assert (out / "summary.json").exists()
    (out / "summary.json").write_text("{}")
    assert cli.main(argv) == 0  # its own earlier output: replaced without --force
    assert json.loads((out / "summary.json").read_text())["controllers"]
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_failure_leaves_no_output(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("plotting failed")

    monkeypatch.setattr(report, "plot_response_errors", boom)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="plotting failed"):
        cli.main(["run", EXP, "--out", str(out), *SHORT, "--controllers", "C3"])
    assert os.listdir(tmp_path) == []


BAD = [
    (["run", "no-such-experiment"], "no-such-experiment"),
    (["run", EXP, "--set", "rfpt.G9.A=1"], "rfpt.G9.A"),
    (["run", EXP, "--set", "plant.nope=1"], "plant.nope"),
    (["run", EXP, "--set", "rfpt.G2=1"], "rfpt.G2"),
    (["run", EXP, "--set", "rfpt.G2.A=abc"], "abc"),
    (["run", EXP, "--set", "rfpt.G2.A=nan"], "nan"),
    (["run", EXP, "--set", "rfpt.G2.A=inf"], "inf"),
    (["run", EXP, "--set", "rfpt.G2.A=-1e999"], "-1e999"),
    (["run", EXP, "--set", "rfpt.G2.A"], "PATH=VALUE"),
    (["run", EXP, "--set", "=0.02"], "PATH=VALUE"),
    (["run", EXP, "--set", "rfpt.G2.A="], "missing value"),
    (["run", EXP, "--horizon", "0"], "horizon"),
    (["run", EXP, "--horizon", "-1"], "horizon"),
    (["run", EXP, "--horizon", "soon"], "horizon"),
    (["run", EXP, "--horizon", "1e-5"], "shorter than one cycle"),
    (["run", EXP, "--set", "sim.dt_cycle=0"], "dt_cycle"),
    (["run", EXP, "--set", "sim.dt_cycle=-0.001"], "dt_cycle"),
    (["run", EXP, "--set", "sim.substeps=0"], "substeps"),
    (["run", EXP, "--set", "sim.substeps=1.5"], "not an integer"),
    (["run", EXP, "--set", "sim.window_start=-1"], "window_start"),
    (["run", EXP, "--horizon", "1", "--set", "sim.window_start=2"], "window_start"),
    (["run", EXP, "--set", "sim.solver=1"], "sim.solver"),
    (["run", EXP, "--controllers", "C9"], "C9"),
    (["run", EXP, "--controllers", "C3,c6"], "c6"),
    (["run", EXP, "--controllers", ","], "controller"),
]


@pytest.mark.parametrize(("argv", "names"), BAD, ids=[" ".join(a[2:]) or a[1] for a, _ in BAD])
def test_bad_input_is_one_line_exit_2(argv, names, tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli.main([*argv, "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("rfpt: error: ")
    assert names in lines[0]
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert not out.exists()
    assert os.listdir(tmp_path) == []


def test_out_is_a_file(tmp_path, capsys):
    out = tmp_path / "file"
    out.write_text("not a directory")
    assert cli.main(["run", EXP, "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("rfpt: error: ")
    assert out.read_text() == "not a directory"


@pytest.mark.parametrize("argv", [[], ["run"], ["frobnicate"], ["run", EXP, "--bogus"]])
def test_argparse_usage_errors_exit_2(argv, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: rfpt")
    assert "error:" in err


def test_help_exits_0(capsys):
    assert cli.main(["run", "--help"]) == 0
    assert "--controllers" in capsys.readouterr().out


def test_list_in_process(capsys):
    assert cli.main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    from rfpt_jax.experiments import EXPERIMENTS

    assert [line.split()[0] for line in lines] == list(EXPERIMENTS)  # one line each
    assert any(line.startswith(EXP) and get(EXP).description in line for line in lines)


def test_list_console_script():
    script = shutil.which("rfpt")
    cmd = [script, "list"] if script else [sys.executable, "-m", "rfpt_jax.cli", "list"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert EXP in proc.stdout


def test_python_m_bad_input_exit_2(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "rfpt_jax.cli", "run", EXP, "--out", str(out)]
    proc = subprocess.run(
        [*cmd, "--set", "rfpt.G2.A=x"], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("rfpt: error: ") and proc.stderr.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize("argv", [["list"], ["run", EXP, "--set", "rfpt.G2.A=x"]])
def test_the_console_script_freezes_the_heap_before_the_interpreter_exits(argv, tmp_path):
    """``console`` freezes the heap (``gc.freeze``) once the command is done, on success and on
    a one-line error alike, so the interpreter's exit skips its full garbage collections over
    the imported JAX, diffrax and matplotlib objects (issue 26: about 0.5 s of a 10 s ``rfpt
    run``).  An exit hook registered before the command runs after it: it sees the frozen heap
    (more than a thousand objects; 0 without the freeze)."""
    full = ["rfpt", *argv, *(["--out", str(tmp_path / "o")] if argv[0] == "run" else [])]
    code = (
        "import atexit, gc, sys\n"
        "atexit.register(lambda: print('frozen', gc.get_freeze_count()))\n"
        "from rfpt_jax.cli import console\n"
        f"sys.argv = {full!r}\n"
        "console()\n"
    )
    proc = fresh.python(code)
    assert proc.returncode == (0 if argv == ["list"] else 2), proc.stderr
    frozen = [line for line in proc.stdout.splitlines() if line.startswith("frozen ")]
    assert len(frozen) == 1 and int(frozen[0].split()[1]) > 1000, proc.stdout[-300:]


def test_rfpt_runs_figures_drawn_by_a_worker_forked_before_jax_are_the_same(base_run, tmp_path):
    """``rfpt run`` forks its figure workers before importing JAX (``drawpool.DrawPool`` with
    ``rfpt_jax.run_figures`` preloaded, one per core, issue 26): in a fresh process, once both
    workers are ready, they draw both figures, the run's own process never imports
    matplotlib, and every PNG is byte for byte the one drawn in one process (``base_run``,
    drawn here: this process has JAX imported, so its pools never fork)."""
    out = tmp_path / "run"
    code = (
        "import sys\n"
        "from rfpt_jax import drawpool\n"
        "with drawpool.DrawPool(2, preload='rfpt_jax.run_figures') as pool:\n"
        "    assert pool.size == 2\n"
        "    pool.wait()  # both workers ready\n"
        "    from rfpt_jax.experiments import runner\n"
        f"    runner.run_experiment({EXP!r}, out={str(out)!r}, horizon={HORIZON},\n"
        "                          sets=['sim.window_start=0'], log=None, pool=pool)\n"
        "print('matplotlib', 'matplotlib' in sys.modules, 'elsewhere', pool.elsewhere)\n"
    )
    proc = fresh.python(code, timeout=300)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert proc.stdout.split()[-4:] == ["matplotlib", "False", "elsewhere", "2"], proc.stdout
    pngs = sorted(p.name for p in base_run.glob("*.png"))
    assert len(pngs) == 2
    for name in pngs:
        assert (out / name).read_bytes() == (base_run / name).read_bytes(), name


def test_a_figure_jobs_arguments_unpickle_without_jax(base_run):
    """What ``write_figures`` hands a figure worker (the figure's function, ``FigureInfo``, the
    series, ``Window``) unpickles in a fresh interpreter without importing JAX or the
    experiments: the worker of ``rfpt run`` never imported them (``Settings`` would)."""
    exp = get(EXP)
    settings = dataclasses.replace(exp.settings, horizon=HORIZON, window_start=0.0)
    run = simulate_controller(exp, "C6", exp.params, settings)
    series = report.collect_series(exp, {"C6": run}, exp.params)
    job = (report.plot_tracking_errors, (report.FigureInfo.of(exp), series,
                                         report.Window(tuple(settings.window))))  # fmt: skip
    code = (
        "import pickle, sys\n"
        "fn, (info, series, window) = pickle.loads(sys.stdin.buffer.read())\n"
        "print(sorted(m for m in ('jax', 'rfpt_jax.experiments') if m in sys.modules),\n"
        "      fn.__name__, info.name, window.window)\n"
    )
    proc = fresh.python(code, input=pickle.dumps(job), text=False)
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout.decode().split() == [
        "[]",
        "plot_tracking_errors",
        EXP,
        "(0.0,",
        f"{HORIZON})",
    ]
