"""A user's code, contained (issue 25, cases 3-8 and the smaller points of 9).

Every case runs the command a user would (``rfpt run/sweep/tune/list/report``) and checks the
exit code, the one line it prints, and that nothing the user wrote was touched: the user's
experiment file and a file of theirs beside it keep their bytes, and no ``--out`` appears.
"""

from __future__ import annotations

import json
import math
import textwrap
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from rfpt_jax import cli, sweep
from rfpt_jax.experiments import ENTRY_POINT_GROUP, base, get, registry
from rfpt_jax.experiments.ledger import run_ledger
from rfpt_jax.sweep import atlas, load_config

# A SISO arm (the robot-arm example's plant) whose inverse returns a 0-d scalar, which the
# docs allow; ``make(plant, name)`` builds its experiment with one controller of each builder.
ARM = textwrap.dedent(
    """
    import jax.numpy as jnp
    import rfpt_jax as rj

    class Arm(rj.AbstractPlant):
        state_names = ("q", "q_d")
        input_names = ("u",)

        def vector_field(self, t, x, u, p):
            q, q_d = x
            return jnp.stack([q_d, (u[0] - p["b"] * q_d - p["mgl"] * jnp.sin(q)) / p["J"]])

        def response(self, t, x, u, p):
            return self.vector_field(t, x, u, p)[1]

        def inverse(self, t, x, r, m):
            r = jnp.reshape(r, ()) if SCALAR else r
            return m["J"] * r + m["b"] * x[1] + m["mgl"] * jnp.sin(x[0])

    def tracking(meas, params):
        t = meas.t
        return rj.Tracking(q_n=0.5 * jnp.sin(t), q_d_n=0.5 * jnp.cos(t),
                           q_dd_n=-0.5 * jnp.sin(t), q=meas.x[0], q_d=meas.x[1])

    def error_fn(t, x, params):
        return jnp.stack([0.5 * jnp.sin(t) - x[0], 0.5 * jnp.cos(t) - x[1]])

    def make(plant=None, name="arm"):
        plant = plant or Arm()
        g = {"A": 1e-4, "B": 1.0, "K": -1e4}
        return rj.Experiment(
            name=name,
            plant=plant,
            params={"plant": {"J": 1.2, "b": 0.4, "mgl": 8.0},
                    "model": {"J": 0.8, "b": 0.0, "mgl": 5.0},
                    "kinematic": {"Lambda": 4.0}, "rfpt": {"G2": dict(g), "G1": dict(g)},
                    "mrac": {"gain": 0.5}, "initial_state": {"q": 0.0, "q_d": 0.0}},
            settings=rj.Settings(dt_cycle=1e-3, horizon=0.05, window_start=0.02),
            controllers={
                "PD": lambda: rj.inverse_dynamics(plant, rj.pd, tracking),
                "G2": lambda: rj.response_rfpt(plant, rj.pd, tracking, rj.g2(), key="G2"),
                "G1": lambda: rj.force_rfpt(plant, rj.pd, tracking, rj.g1(), key="G1"),
                "MRAC": lambda: rj.fixed_point_mrac(plant, rj.pd, tracking),
            },
            error_fn=error_fn,
            error_names=("e", "e_d"),
        )
    """
)

BROKEN = textwrap.dedent(
    """
    import sys

    import rfpt_jax as rj
    from user_arm import Arm, make

    def raises():
        raise RuntimeError("no payload")

    def needs(x):
        return make()

    def invalid():  # no initial state
        return rj.Experiment(name="bad", plant=Arm(), params={}, settings=None,
                             controllers={}, error_fn=None, error_names=("e",))

    def exits():
        sys.exit(0)

    class Boom(Arm):
        def vector_field(self, t, x, u, p):
            return 1 / 0

    class Known(Arm):
        known_params = ("omega",)

    class ModelList(Arm):
        model_parameters = ["J"]

    BOOM = make(Boom(), "boom")

    def known():
        return make(Known(), "known")

    def model_list():
        return make(ModelList(), "model-list")

    def shadow():
        return make(name="ch6-duffing")
    """
)


@pytest.fixture
def user(tmp_path, monkeypatch):
    """A user's directory: ``arm.py`` (0-d inverse), ``user_arm.py`` (its module),
    ``broken.py``, ``exits.py`` (``sys.exit`` at import), ``notes.txt``; returns a function
    that checks none of it was touched."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(registry, "_LOADED", {})
    (tmp_path / "arm.py").write_text("SCALAR = True\n" + ARM + "EXPERIMENT = make()\n")
    (tmp_path / "user_arm.py").write_text("SCALAR = False\n" + ARM)
    (tmp_path / "broken.py").write_text(BROKEN)
    (tmp_path / "exits.py").write_text("import sys\nsys.exit(0)\n")
    (tmp_path / "notes.txt").write_text("mine\n")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def untouched(*made: str) -> None:
        now = {p.name for p in tmp_path.iterdir() if p.name != "__pycache__"}
        assert now == set(before) | set(made)
        for name, data in before.items():
            assert (tmp_path / name).read_bytes() == data

    return untouched


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def _configs(ref: str) -> dict[str, list[str]]:
    """``rfpt run/sweep/tune`` argv for the experiment reference ``ref`` (configs written)."""
    Path("s.toml").write_text(
        f'experiment = "{ref}"\ncontroller = "G2"\nhorizon = 0.02\nwindow = [0.01, 0.02]\n'
        '[grid]\n"rfpt.A" = { values = [1e-4, 2e-4] }\n'
    )
    Path("t.toml").write_text(
        f'experiment = "{ref}"\ncontroller = "G2"\nhorizon = 0.02\nwindow = [0.01, 0.02]\n'
        '[params]\n"rfpt.A" = { init = 1e-4, bounds = [1e-6, 2e-4] }\n'
        "[optimizer]\nsteps = 1\n"
    )
    return {
        "run": ["run", ref, "--out", "o"],
        "sweep": ["sweep", "s.toml", "--out", "o"],
        "tune": ["tune", "t.toml", "--out", "o"],
    }


# ------------------------------------------------------------------------ case 3


def test_divergence_in_the_first_cycle_is_diverged_at_its_time(tmp_path, capsys):
    argv = ["run", "ch6-duffing", "--controllers", "C6", "--horizon", "0.1"]
    argv += ["--set", "sim.window_start=0.05", "--set", "initial_state.x1=1e9"]
    (tmp_path / "notes.txt").write_text("mine\n")
    assert cli.main([*argv, "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out.splitlines()
    row = next(line for line in out if line.startswith("C6"))
    cells = row.split()
    at = cells.index("yes")  # every error: RMS inf, no maximum; then "yes @0s", "diverged"
    assert set(cells[1:at]) == {"inf", "-"} and cells[at + 1 : at + 3] == ["@0s", "diverged"]
    m = json.loads((tmp_path / "o" / "summary.json").read_text())["controllers"]["C6"]
    assert m["diverged"] and m["diverged_at_s"] == 0.0 and m["stability"] == "diverged"
    assert m["window_samples"] == 0 and m["rms_e1"] is None and m["max_abs_e1"] is None
    assert m["chattering"]["episodes"] == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "o"]
    assert (tmp_path / "notes.txt").read_text() == "mine\n"


# ------------------------------------------------------------------------ cases 4 and 5


@pytest.mark.parametrize("command", ["run", "sweep", "tune"])
@pytest.mark.parametrize(
    ("ref", "says"),
    [
        ("exits.py:EXPERIMENT", "exits.py called sys.exit(0)"),
        ("broken.py:raises", "calling raises() failed: RuntimeError: no payload"),
        ("broken.py:needs", "calling needs() failed: TypeError: needs() missing 1 required"),
        (
            "broken.py:invalid",
            "calling invalid() failed: ValueError: experiment 'bad': no initial_state function",
        ),  # fmt: skip
        ("broken.py:exits", "calling exits() called sys.exit(0)"),
    ],
)
def test_user_code_that_exits_or_raises_is_one_line_exit_2(user, capsys, command, ref, says):
    argv = _configs(ref)[command]
    assert cli.main(argv) == 2
    err = _one_line(capsys)
    assert err.startswith("rfpt: error: ") and says in err
    user("s.toml", "t.toml")  # no --out, nothing of the user's changed


def test_ctrl_c_and_other_base_exceptions_at_import(user, capsys, tmp_path):
    (tmp_path / "ctrl_c.py").write_text("raise KeyboardInterrupt\n")
    (tmp_path / "base_exc.py").write_text("raise GeneratorExit('odd')\n")
    assert cli.main(["run", "ctrl_c.py:EXPERIMENT", "--out", "o"]) == 130  # Ctrl-C stays Ctrl-C
    assert _one_line(capsys) == "rfpt: interrupted; nothing half-written was left behind"
    assert cli.main(["run", "base_exc.py:EXPERIMENT", "--out", "o"]) == 2
    assert "importing" in _one_line(capsys) and not (tmp_path / "o").exists()


def _plugins(tmp_path: Path, monkeypatch, entries: dict[str, str]) -> None:
    dist = tmp_path / "plugins-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: plugins\nVersion: 0.1\n")
    lines = "".join(f"{name} = {target}\n" for name, target in entries.items())
    (dist / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{lines}")
    monkeypatch.syspath_prepend(str(tmp_path))


def test_rfpt_list_lists_every_plugin_and_marks_the_broken(user, tmp_path, monkeypatch, capsys):
    (tmp_path / "plug_ok.py").write_text(
        "SCALAR = False\n" + ARM + "EXPERIMENT = make(name='ok')\n"
    )
    (tmp_path / "plug_exit.py").write_text("import sys\nsys.exit(0)\n")
    (tmp_path / "plug_bad.py").write_text("from broken import raises, needs\n")
    entries = {"p-exit": "plug_exit:EXPERIMENT", "p-raises": "plug_bad:raises",
               "p-needs": "plug_bad:needs", "ok": "plug_ok:EXPERIMENT"}  # fmt: skip
    _plugins(tmp_path, monkeypatch, entries)
    assert cli.main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    listed = {line.split()[0]: line for line in lines}
    assert list(listed)[-4:] == list(entries)  # every one, after the thesis's
    assert "called sys.exit(0)" in listed["p-exit"]
    assert "RuntimeError: no payload" in listed["p-raises"]
    assert "missing 1 required positional argument" in listed["p-needs"]
    assert all("does not load" in listed[n] for n in ("p-exit", "p-raises", "p-needs"))
    assert "does not load" not in listed["ok"]


def test_the_ledger_skips_a_broken_plugin_with_one_line(user, tmp_path, monkeypatch):
    (tmp_path / "plug_exit.py").write_text("import sys\nsys.exit(0)\n")
    _plugins(tmp_path, monkeypatch, {"p-exit": "plug_exit:EXPERIMENT"})
    said: list[str] = []
    records, times = run_ledger(["p-exit"], tmp_path / "L", log=said.append)
    assert records == [] and times == {}
    assert said == [
        "skipped p-exit: experiment reference 'p-exit': importing plug_exit called sys.exit(0)"
    ]
    assert not (tmp_path / "L").exists()


# ------------------------------------------------------------------------ case 6


def test_a_0d_inverse_runs_every_controller_as_a_1d_one(user, tmp_path, capsys):
    """G2, G1 and MRAC (PD always took it) with a 0-d inverse: the numbers of a (1,) one."""
    rfpt = ["G2", "G1", "MRAC"]
    argv = ["run", "arm.py:EXPERIMENT", "--out", "o", "--no-trajectories"]
    assert cli.main([*argv, "--controllers", ",".join(rfpt)]) == 0
    assert "Traceback" not in capsys.readouterr().err
    got = json.loads((tmp_path / "o" / "summary.json").read_text())["controllers"]
    (tmp_path / "arm1.py").write_text("SCALAR = False\n" + ARM + "EXPERIMENT = make()\n")
    exp = get("arm1.py:EXPERIMENT")
    for name in rfpt:  # the same loop with a (1,) inverse: the same numbers
        want = base.simulate_controller(exp, name, exp.params, exp.settings).metrics
        assert got[name]["rms_e"] == want["rms_e"] and math.isfinite(want["rms_e"])
        assert got[name]["max_abs_dG"] == want["max_abs_dG"]
    user("o", "arm1.py")


# ------------------------------------------------------------------------ case 9: user code


@pytest.mark.parametrize(
    ("command", "ref", "says"),
    [
        (
            "run",
            "broken.py:BOOM",
            "the experiment's code raised ZeroDivisionError: division by zero (broken.py:",
        ),  # fmt: skip
        ("sweep", "broken.py:BOOM", "ZeroDivisionError: division by zero (broken.py:"),
        ("tune", "broken.py:BOOM", "ZeroDivisionError: division by zero (broken.py:"),
        ("run", "broken.py:known", "Known.known_params names 'omega', not in params['plant']"),
        ("run", "broken.py:model_list", "ModelList.model_parameters must be a mapping"),
        ("run", "broken.py:NOPE", f"{'broken.py'} has no 'NOPE'"),
        ("run", "broken.py:shadow", "its name 'ch6-duffing' is already taken"),
    ],
)
def test_faults_in_user_code_are_one_line(user, capsys, command, ref, says):
    argv = _configs(ref)[command]
    assert cli.main(argv) == 2
    err = _one_line(capsys)
    assert says in err and "_rfpt_user_" not in err
    assert not Path("runs").exists()  # a shadowing name never reaches runs/ch6-duffing
    if command == "sweep" and Path("o").exists():  # traced at compile: a resumable, unfinished
        assert not (Path("o") / "results.zarr").exists() or not xr.open_zarr(
            "o/results.zarr"
        ).attrs.get("complete")
        user("s.toml", "t.toml", "o")
    else:
        user("s.toml", "t.toml")


def test_an_experiment_object_and_its_module_keep_their_name():
    assert get("rfpt_jax.experiments.ch6_duffing:EXPERIMENT") is get("ch6-duffing")


# ------------------------------------------------------------------------ case 7


def _refined(tmp_path: Path, base: int, levels: int, a: float = -3, k: float = -1e3) -> Path:
    cfg = tmp_path / f"r{base}-{levels}.toml"
    cfg.write_text(
        'experiment = "ch6-duffing"\ncontroller = "C6"\nhorizon = 0.01\nwindow = [0.0, 0.01]\n'
        f'[grid]\n"rfpt.A" = {{ logspace = [-4, {a}, {base}] }}\n'
        f'"rfpt.K" = {{ linspace = [-1e4, {k}, {base}] }}\n[refine]\nlevels = {levels}\n'
    )
    return cfg


def test_a_refined_sweep_too_large_to_assemble_is_refused_first(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(atlas, "available_memory", lambda: 8 * 2**30)
    (tmp_path / "notes.txt").write_text("mine\n")
    cfg = _refined(tmp_path, 3, 12)  # 8193 x 8193 points, 9 of them computed at level 0
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = _one_line(capsys)
    assert "the finest grid 8193 x 8193 (12 refine levels) has 67125249 points" in err
    assert "more than half of the 8.0 GiB available" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", cfg.name]


def test_the_assembly_estimate_bounds_the_measured_peak(tmp_path):
    # 257 x 257 points, 4 computed (the corners agree, nothing is split: as the case)
    cfg = load_config(_refined(tmp_path, 2, 8, a=-3.99, k=-0.99e4))
    sweep.run_sweep(cfg, tmp_path / "o", chunk=4)
    tracemalloc.start()  # the rerun verifies the levels and assembles, computing nothing
    try:
        sweep.run_sweep(cfg, tmp_path / "o", chunk=4)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    need = atlas.assembly_bytes(cfg)
    assert peak <= need <= 4 * peak, (peak, need)  # an upper bound, and not a wild one


# ------------------------------------------------------------------------ theory attrs


SWEEP = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 0.02
window = [0.01, 0.02]
[grid]
"rfpt.A" = { logspace = [-4, 0, 3] }
"rfpt.K" = { values = [-1e4, -1e3, -1e2, 1e10] }
"""


def test_plain_theory_sweep_stores_the_band_shares(tmp_path):
    (tmp_path / "t.toml").write_text(SWEEP.replace("[grid]", "theory = true\n[grid]"))
    plan = sweep.run_sweep(load_config(tmp_path / "t.toml"), tmp_path / "o", chunk=4)
    ds = xr.open_zarr(plan.store).load()
    shares = json.loads(ds.attrs["theory"])["C6"]
    conv = ds.stability.values == "converged"
    band = ds.theory_contractive.values
    assert shares["converged_points"] == int(conv.sum())
    assert shares["band_points"] == int(band.sum())
    both = int((conv & band).sum())
    assert shares["band_converged"] == (both / band.sum() if band.sum() else None)
    assert np.isfinite(ds.theory_max_abs_dG.values).any()


# ------------------------------------------------------------------------ case 9: the rest


def test_a_tune_window_without_samples_is_refused_not_diverged(tmp_path, capsys):
    cfg = tmp_path / "t.toml"
    cfg.write_text(
        'experiment = "ch6-duffing"\ncontroller = "C6"\nhorizon = 0.1\n'
        'window = [0.0503, 0.0507]\n[params]\n"rfpt.A" = { init = 1e-2, bounds = [1e-4, 5e-2] }\n'
    )
    assert cli.main(["tune", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = _one_line(capsys)
    assert "window: [0.0503, 0.0507] holds no cycle of the loop" in err and "diverged" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.toml"]


def test_a_swallowed_ctrl_c_is_raised_again():
    """A KeyboardInterrupt raised in a gc callback (where JAX's ``_xla_gc_callback`` runs) is
    dropped by Python; inside ``interrupts.delivered`` it arrives in ordinary code instead."""
    import gc
    import signal
    import time

    from rfpt_jax import interrupts

    fired = []

    def callback(phase, info):
        if phase == "start" and not fired:
            fired.append(True)
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    gc.callbacks.append(callback)
    try:
        with pytest.raises(KeyboardInterrupt), interrupts.delivered():
            gc.collect()  # swallowed here ...
            time.sleep(5)  # ... and raised here, 50 ms later
        assert fired
    finally:
        gc.callbacks.remove(callback)
        signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_inside_deferred_waits_for_the_block_to_end():
    """``interrupts.deferred`` (around JAX's import at a command's start, where an interrupt in
    jaxlib's nanobind initialisation aborts the process): in a fresh process, SIGINT sent inside
    the block raises nothing there, and raises ``KeyboardInterrupt`` as the block ends, also
    with JAX imported inside it."""
    import subprocess
    import sys

    code = (
        "import os, signal, time\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from rfpt_jax import interrupts\n"
        "reached = []\n"
        "try:\n"
        "    with interrupts.deferred():\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "        time.sleep(0.2)  # an undeferred SIGINT raises here\n"
        "        import jax.numpy\n"
        "        reached.append('inside')\n"
        "    reached.append('after')\n"
        "except KeyboardInterrupt:\n"
        "    reached.append('interrupted')\n"
        "print(reached, signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set()))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[0] == "['inside', 'interrupted'] False"


TUNE = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 0.3
window = [0.1, 0.3]
[params]
"rfpt.A" = { init = 1e-2, bounds = [1e-4, 5e-2] }
[optimizer]
steps = 100000
"""


def test_ctrl_c_at_random_times_of_a_tune_is_exit_130(tmp_path):
    """Three interrupts at random moments of ``rfpt tune`` (parsing, compiling, the steps), in a
    child that runs the console script's code once the package is imported: each is one line
    and exit 130 (never a traceback, a crash at shutdown or a finished tune), and leaves no
    output.  The tune's 100 000 steps take minutes, so it is still running at the latest
    interrupt (6 s); with 400 steps and the run's compilation cache warm it had finished at
    5.75 s."""
    import random
    import signal
    import subprocess
    import sys
    import time

    (tmp_path / "t.toml").write_text(TUNE)
    code = (
        "import signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from rfpt_jax import cli\nprint('ready', flush=True)\n"
        "sys.argv = ['rfpt', 'tune', 't.toml', '--out', 'o']\ncli.console()\n"
    )
    rng = random.Random()
    for _ in range(3):
        delay = rng.uniform(0.0, 6.0)
        p = subprocess.Popen([sys.executable, "-c", code], cwd=tmp_path, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
        assert p.stdout.readline().strip() == "ready"
        time.sleep(delay)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 130, (delay, err)
        assert err.strip().splitlines() == [
            "rfpt: interrupted; nothing half-written was left behind"
        ], (delay, err)
        assert sorted(q.name for q in tmp_path.iterdir()) == ["t.toml"], delay
