"""A tune compiles each of its programs once (issue 26): the optimisation step (value,
gradient and update of every start) serves the first evaluation, the redraws, every step and
the final evaluation, and :func:`rfpt_jax.tune.gradient_cost` times that same compiled step
instead of tracing and compiling the gradient a second time; each program traces the closed
loop once."""

from __future__ import annotations

import logging
import re
from collections import Counter

import jax
import pytest

from rfpt_jax import tune
from rfpt_jax.tune import problem as problem_mod

SHORT = {
    "experiment": "ch6-duffing",
    "controller": "C6",
    "horizon": 0.2,
    "window": [0.05, 0.2],
    "params": {
        "rfpt.A": {"init": 5e-3, "bounds": [1e-4, 5e-2]},
        "rfpt.K": {"init": -200.0, "bounds": [-1e4, -10.0]},
    },
    "optimizer": {"name": "adam", "learning_rate": 0.05, "steps": 2},
    "starts": {"n": 2, "seed": 0},
}
#: the tune's own programs: one optimisation step (value, gradient and update of every start),
#: the forward run of the same starts that gradient_cost times against it, the RMS table of
#: tuned.json; gradient_cost times the step itself, so no separate value_and_grad program
PROGRAMS = {"step": 1, "forward_objective": 1, "scenario_rms": 1, "value_and_grad": 0}
COMPILING = re.compile(r"Compiling jit\((\w+)\)")


@pytest.fixture
def loop_traces(monkeypatch):
    """The ``nan_safe_vjp`` flag of every trace of the tune's loop (one entry per trace)."""
    traced = []
    run_loop = problem_mod.run_loop

    def counting(*args, **kwargs):
        traced.append(kwargs["nan_safe_vjp"])
        return run_loop(*args, **kwargs)

    monkeypatch.setattr(problem_mod, "run_loop", counting)
    return traced


def test_a_tune_compiles_each_program_once(loop_traces, tmp_path, caplog):
    cfg = tune.parse_config(SHORT | {"gradient": "forward"})
    with caplog.at_level(logging.WARNING), jax.log_compiles(True):
        summary = tune.tune(cfg, tmp_path / "t", log=None)
    compiled = Counter(
        m.group(1) for r in caplog.records if (m := COMPILING.search(r.getMessage()))
    )
    assert {name: compiled[name] for name in PROGRAMS} == PROGRAMS
    # one trace of the plain loop (forward mode) per compiled program, none for a gradient
    # program of its own
    assert loop_traces == [False] * sum(PROGRAMS.values())
    assert summary["cost"]["starts_timed"] == 2
    assert summary["cost"]["gradient_over_forward"] > 1.0
    assert summary["objective_final"] <= summary["objective_initial"]
