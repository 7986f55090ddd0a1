"""``rfpt run`` for experiments with cases (ch5-chua, ch5-fhn-noise): summary schema
``controllers.<C>.cases.<case>``, run keys ``C/case`` in the table and ``trajectories.npz``,
the extra figures, ``--cases``, and the mistakes that exit with code 2."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from rfpt_jax import cli
from rfpt_jax.experiments.registry import get

PNG = b"\x89PNG\r\n\x1a\n"
SHORT = ["--horizon", "0.5", "--set", "sim.window_start=0"]


@pytest.fixture(scope="module")
def chua_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("chua") / "run"
    assert cli.main(["run", "ch5-chua", "--out", str(out), *SHORT]) == 0
    return out


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def test_summary_has_cases(chua_run):
    s = _summary(chua_run)
    assert s["experiment"] == "ch5-chua"
    assert list(s["cases"]) == ["Lambda=2", "Lambda=10"]
    assert s["cases"]["Lambda=2"] == {
        "label": "Lambda = 2/s",
        "overrides": {"kinematic.Lambda": 2.0},
        "controllers": ["C1", "C2"],
    }
    for c in ("C1", "C2"):
        for case in ("Lambda=2", "Lambda=10"):
            m = s["controllers"][c]["cases"][case]
            assert m["window_samples"] == 50 and not m["diverged"]
            assert 0 < m["rms_e_vC2"] <= m["max_abs_e_vC2"]
    # the cases really differ: the gain acts
    assert (
        s["controllers"]["C1"]["cases"]["Lambda=10"]["rms_e_vC2"]
        != s["controllers"]["C1"]["cases"]["Lambda=2"]["rms_e_vC2"]
    )
    assert s["params"]["kinematic"]["Lambda"] == 2.0  # the base parameters
    # every declared claim of the experiment (4 of ch. 5.3's text, then Figs. 5.5-5.6's
    # "reduced considerably", which states two things, Fig. 5.6's caption, the second
    # statement of "If Λ is increased ...", and ch. 5.4's), each evaluated once, in order
    declared = [c.quote for c in get("ch5-chua").claims]
    assert len(declared) == 9
    assert [c["quote"] for c in s["claims"]] == declared


def test_figures_and_trajectories(chua_run):
    for suffix in ("", "_response", "_scatter", "_control"):
        path = chua_run / f"ch5-chua{suffix}.png"
        assert path.read_bytes()[:8] == PNG and path.stat().st_size > 5000
    with np.load(chua_run / "trajectories.npz") as z:
        for key in ("C1/Lambda=2", "C2/Lambda=2", "C1/Lambda=10", "C2/Lambda=10"):
            assert z[f"{key}/t"].shape == (50,)
            states = z[f"{key}/states"]
            np.testing.assert_allclose(z[f"{key}/errors"][:, 0], states[:, 2] - states[:, 5])


def test_cases_and_controllers_select(tmp_path, capsys):
    out = tmp_path / "one"
    argv = ["run", "ch5-chua", "--out", str(out), *SHORT, "--cases", "Lambda=10"]
    assert cli.main([*argv, "--controllers", "C1", "--set", "plant.Gs=0.7"]) == 0
    s = _summary(out)
    assert list(s["controllers"]) == ["C1"]
    assert list(s["controllers"]["C1"]["cases"]) == ["Lambda=10"]
    assert list(s["cases"]) == ["Lambda=10"]
    assert s["params"]["plant"]["Gs"] == 0.7
    assert s["claims"] == []  # every claim compares two runs that were not both made
    text = capsys.readouterr().out
    assert "C1/Lambda=10" in text and "1 case(s), 1 run(s)" in text


def test_noise_experiment_plans_the_six_thesis_cases_in_order():
    from rfpt_jax.experiments import base, get

    exp = get("ch5-fhn-noise")
    assert base.planned_runs(exp) == [
        ("C1", "clean"),
        ("C2", "clean"),
        ("C2", "noise"),
        ("C2", "F1"),
        ("C2", "noise-F1"),
        ("C2", "noise-F2"),
    ]
    assert base.planned_runs(exp, ("C1",), ("noise",)) == []
    p = base.run_params(exp, exp.params, "noise-F2")
    assert p["sensing"] == {**exp.params["sensing"], "noise": 1.0, "beta": 0.5}
    assert exp.params["sensing"]["noise"] == 0.0  # run_params does not touch the base
    for e in (exp, get("ch5-fhn"), get("ch5-chua")):  # every override names a parameter
        for case in e.cases:
            base.case_params(e.params, case)


BAD = [
    (["run", "ch5-chua", "--cases", "Lambda=3"], "Lambda=3"),
    (["run", "ch5-chua", "--cases", ","], "no case"),
    (["run", "ch6-duffing", "--cases", "clean"], "has no cases"),
    (["run", "ch5-chua", "--set", "kinematic.Lambda=3"], "kinematic.Lambda"),
    (["run", "ch5-fhn-noise", "--controllers", "C1", "--cases", "noise"], "nothing to run"),
    (["run", "ch5-fhn", "--set", "plant.disturbance=1"], "plant.disturbance"),
]


@pytest.mark.parametrize(("argv", "names"), BAD, ids=[" ".join(a[1:]) for a, _ in BAD])
def test_bad_case_input_is_one_line_exit_2(argv, names, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("rfpt: error: ") and names in err[0]
    assert not out.exists() and os.listdir(tmp_path) == []


def test_set_on_a_path_no_case_overrides_acts_in_every_case(tmp_path):
    out = tmp_path / "ok"
    argv = ["run", "ch5-chua", "--out", str(out), *SHORT, "--controllers", "C2"]
    assert cli.main([*argv, "--set", "rfpt.G2.A=2e-4"]) == 0
    assert _summary(out)["params"]["rfpt"]["G2"]["A"] == 2e-4


def test_ch6_still_writes_exactly_its_two_figures(tmp_path):
    out = tmp_path / "ch6"
    argv = ["run", "ch6-duffing", "--out", str(out), "--horizon", "0.02", "--controllers", "C3"]
    argv += ["--set", "sim.window_start=0"]
    assert cli.main(argv) == 0
    assert sorted(os.listdir(out)) == [
        ".rfpt-output.json",  # the marker that lets a later run replace this output
        "ch6-duffing.png",
        "ch6-duffing_response.png",
        "summary.json",
        "trajectories.npz",
    ]
    s = _summary(out)
    assert "cases" not in s and "rms_e1" in s["controllers"]["C3"]
