"""A tune compiles each of its programs once (issue 26): the optimisation step (value,
gradient and update of every start) serves the first evaluation, the redraws, every step and
the final evaluation, and :func:`rfpt_jax.tune.gradient_cost` times that same compiled step
instead of tracing and compiling the gradient a second time; one evaluation program (J and the
RMS table of stacked points) is both the forward run it times against and the report's every
J and RMS; each program traces the closed loop once, and the host-side bookkeeping (starts,
redraws, optimiser state, the report's metrics) compiles no XLA kernel per operation."""

from __future__ import annotations

import dataclasses
import logging
import math
import re
import sys
from collections import Counter

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from rfpt_jax import tune
from rfpt_jax.tune import problem as problem_mod

#: the module (``rfpt_jax.tune.optimise`` is also the name of its function)
optimise_mod = sys.modules["rfpt_jax.tune.optimise"]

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
#: the tune's own programs: one optimisation step (value, gradient and update of every start)
#: and one evaluation (J and RMS of stacked points: the forward run gradient_cost times against
#: the step, and the RMS table of tuned.json); gradient_cost times the step itself, so no
#: separate value_and_grad, forward_objective or scenario_rms program
PROGRAMS = {
    "step": 1,
    "evaluate": 1,
    "forward_objective": 0,
    "scenario_rms": 0,
    "value_and_grad": 0,
}
#: everything else a tune may compile, each at most once: the optimiser's initial state
#: (``init_fn``), the tracking figure's saved run (``run``) and its errors (``error_fn``), and
#: single conversions of the parameters (to the optimiser's coordinates and back; the
#: config's values as arrays).  An XLA kernel per host-side operation (a slice per start, a
#: scatter per redraw, the RMS of a figure's run) would add names or repeats here
OTHERS = {"init_fn", "run", "error_fn", "log", "negative", "exp", "convert_element_type", "stage"}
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
    others = {name: n for name, n in compiled.items() if name not in PROGRAMS}
    assert set(others) <= OTHERS, sorted(set(others) - OTHERS)
    assert max(others.values()) == 1, others
    # one trace of the plain loop (forward mode) per compiled program, none for a gradient
    # program of its own
    assert loop_traces == [False] * sum(PROGRAMS.values())
    assert summary["cost"]["starts_timed"] == 2
    assert summary["cost"]["gradient_over_forward"] > 1.0
    assert summary["objective_final"] <= summary["objective_initial"]


def test_the_tune_keeps_the_numbers_of_a_per_start_reference(monkeypatch):
    """What makes the tune compile faster changes no number: its optimisation (the loop's
    carry seeded from the parameters, starts batched in one step program) and its evaluation
    program (J and the RMS table of stacked points) against an independent reference built
    without either: the loop without the seeded carry, one start at a time, ``jax.jacfwd`` of
    the plain objective (not :mod:`rfpt_jax.tune.gradient`), optax stepped in Python.  J at
    every step, the best point of each start and its RMS table agree to 1e-9 (a seeded value
    leaking into the carry, a start's row mixed with another's, the wrong error or scenario
    would be off by far more)."""
    cfg = tune.parse_config(SHORT | {"gradient": "forward"})
    cfg = dataclasses.replace(cfg, steps=4)
    pr = tune.build_problem(cfg)
    z0 = {k: np.asarray(v) for k, v in pr.theta0.items()}
    other = {"rfpt.A": math.log(2e-3), "rfpt.K": math.log(500.0)}
    points = {k: np.asarray([z0[k], other[k]]) for k in z0}
    r = tune.optimise(pr, theta=points)
    best = [tune.start(r.best_theta, s) for s in range(2)]
    j_eval, rms_eval = optimise_mod.evaluate_points(pr, r, best)

    run_loop = problem_mod.run_loop
    monkeypatch.setattr(
        problem_mod,
        "run_loop",
        lambda *a, **k: run_loop(*a, **(k | {"carry_from_params": False})),
    )
    ref = tune.build_problem(cfg)
    f = jax.jit(ref.forward_objective)
    grad = jax.jit(jax.jacfwd(ref.forward_objective))
    rms = jax.jit(ref.scenario_rms)
    opt = tune.make_optimizer(cfg)
    for s in range(2):
        theta = {k: jnp.asarray(v[s]) for k, v in points.items()}
        scale = float(f(theta))
        state = opt.init(theta)
        seen = []
        for _ in range(cfg.steps):
            seen.append((float(f(theta)), theta))
            g = jax.tree.map(lambda v, c=scale: v / c, grad(theta))
            with jax.numpy_dtype_promotion("standard"):  # optax's int32 step counters
                upd, state = opt.update(g, state, theta)
            theta = tune.project(cfg, optax.apply_updates(theta, upd))
        seen.append((float(f(theta)), theta))
        np.testing.assert_allclose(r.history[:, s], [v for v, _ in seen], rtol=1e-9)
        j_best, theta_best = min(seen, key=lambda vt: vt[0])
        assert r.best_objective[s] == pytest.approx(j_best, rel=1e-9)
        for k in theta_best:
            assert float(best[s][k]) == pytest.approx(float(theta_best[k]), rel=1e-9)
        assert j_eval[s] == pytest.approx(j_best, rel=1e-9)
        np.testing.assert_allclose(rms_eval[s], np.asarray(rms(theta_best)), rtol=1e-9)
    # two distinct paths (K = -200 and -500 at the start), each compared with its own
    assert abs(float(best[0]["rfpt.K"]) - float(best[1]["rfpt.K"])) > 0.5
    assert np.all(np.isfinite(r.history)) and r.status == ["finished"] * 2
