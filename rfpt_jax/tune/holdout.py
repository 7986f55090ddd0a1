"""Tuned controllers on held-out sampled plants: the probability of convergence and the RMS
quantiles that robust tuning is judged by (issue 27; ``docs/uncertainty.md``).

Each labelled point ``theta`` (the initial, the nominally tuned and the robustly tuned
controller) runs on every held-out draw of every scenario, ``vmap`` ped, with the metrics a
sweep classifies by (:mod:`rfpt_jax.stability`, the experiment's ``class_errors``, the
section's ``tolerance``).  Per scenario it reports ``p_<class>`` with the 95 % Wilson interval
of ``p_converged`` (:func:`rfpt_jax.uncertainty.wilson`) and ``rms_<e>_q05/_q50/_q95`` over
the draws that did not diverge (NaN where all did), and keeps every draw's class and RMS, so
that any held-out sample can be rerun with ``rfpt run DIR/run.toml --set PATH=VALUE``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.experiments.base import run_loop
from rfpt_jax.loop import window_rms
from rfpt_jax.params import as_arrays, replace_leaf
from rfpt_jax.stability import CLASSES, classify_metrics
from rfpt_jax.tune.optimise import TuneResult, start
from rfpt_jax.tune.problem import Problem
from rfpt_jax.uncertainty import QUANTILES, wilson

#: what a held-out run accumulates besides the base metrics (what
#: :func:`rfpt_jax.stability.classify_metrics` reads)
METRICS = frozenset({"gap_final", "chatter"})


def _runner(problem: Problem):
    """``jit((params, draws) -> metrics)``: one scenario's tree, ``vmap`` ped over the draws."""
    cfg = problem.config
    exp = cfg.run.experiment
    controller = exp.controllers[cfg.run.controller]()
    paths = cfg.uncertainty.paths

    def one(p, row):
        for j, path in enumerate(paths):
            p = replace_leaf(p, path, row[j])
        return run_loop(
            exp,
            controller,
            p,
            dt_cycle=cfg.run.dt_cycle,
            n_cycles=cfg.n_cycles,
            substeps=cfg.run.substeps,
            window=cfg.run.window,
            metrics=METRICS,
            nan_safe_vjp=False,
            carry_from_params=True,  # vmap over the draws traces the loop's body once
        ).metrics

    return jax.jit(lambda p, draws: jax.vmap(lambda row: one(p, row))(draws))


def _classes(m, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """``(class per draw, RMS per draw and error)`` of vmapped metrics (numpy)."""
    exp = problem.config.run.experiment
    m = type(m)(*(np.asarray(v) for v in m))
    rms = window_rms(m.sum_sq, m.count, m.diverged, xp=np)
    cls = classify_metrics(
        m, rms, exp.error_names, exp.classified_on, tolerance=problem.config.uncertainty.tolerance
    )
    return cls, rms


def summarize_draws(cls: np.ndarray, rms: np.ndarray, error_names: list[str]) -> dict[str, Any]:
    """``p_<class>`` of every class, ``p_converged_lo``/``_hi`` (Wilson, 95 %), ``n`` and
    ``rms_<e>_qNN`` over the draws that did not diverge (NaN where all did)."""
    n = int(cls.size)
    out: dict[str, Any] = {"n": n}
    for c in CLASSES:
        out[f"p_{c}"] = float(np.sum(cls == c)) / n
    lo, hi = wilson(np.sum(cls == "converged"), n)
    out["p_converged_lo"], out["p_converged_hi"] = float(lo), float(hi)
    kept = cls != "diverged"
    for i, e in enumerate(error_names):
        vals = rms[kept, i]
        for q in QUANTILES:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                v = float(np.nanquantile(vals, q)) if vals.size else float("nan")
            out[f"rms_{e}_q{round(q * 100):02d}"] = v
    return out


def evaluate(
    problem: Problem, thetas: Mapping[str, Any], draws: np.ndarray
) -> dict[str, dict[str, Any]]:
    """For every label of ``thetas`` (``{name: z}`` points of ``problem``) and every scenario:
    the summary of :func:`summarize_draws` on the held-out ``draws`` (``(n, paths)``) and each
    draw's ``class`` and ``rms_<e>``.  ``{label: {scenario: {...}}}``."""
    cfg = problem.config
    names = list(cfg.run.experiment.error_names)
    run = _runner(problem)
    d = jnp.asarray(draws, dtype=float)
    out: dict[str, dict[str, Any]] = {}
    for label, theta in thetas.items():
        out[label] = {}
        for k, sc in enumerate(cfg.scenarios):
            p = as_arrays(problem.scenario_params(theta, k))
            cls, rms = _classes(run(p, d), problem)
            entry = summarize_draws(cls, rms, names)
            entry["class"] = cls.tolist()
            for i, e in enumerate(names):
                entry[f"rms_{e}"] = rms[:, i].tolist()
            out[label][sc.name] = entry
    return out


def best_start(result: TuneResult) -> int:
    """The start with the lowest finite objective (0 when none is finite)."""
    obj = np.asarray(result.best_objective, dtype=float)
    return int(np.argmin(np.where(np.isfinite(obj), obj, np.inf)))


def compare(
    problem: Problem, result: TuneResult, nominal: tuple[Problem, TuneResult] | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The held-out comparison of a robust tune: ``(block of tuned.json, holdout.json)``.

    The labels are ``initial`` (the config's ``init``), ``robust`` (the best start of
    ``result``) and, given the ``(problem, result)`` of the same tune without
    ``[uncertainty]``, ``nominal`` (its best start).  ``tuned.json`` gets the summaries and
    where the draws came from; ``holdout.json`` every draw and every run's class and RMS."""
    unc = problem.config.uncertainty
    draws = unc.held_out()
    thetas = {"initial": problem.theta0, "robust": start(result.best_theta, best_start(result))}
    block: dict[str, Any] = {**unc.record()}
    if nominal is not None:
        nprob, nres = nominal
        b = best_start(nres)
        theta = start(nres.best_theta, b)
        thetas["nominal"] = theta
        block["nominal_tune"] = {
            "parameters": {k: np.asarray(v).tolist() for k, v in nprob.natural(theta).items()},
            "objective_final": float(nres.best_objective[b]),
            "status": list(nres.status),
        }
    runs = evaluate(problem, thetas, draws)
    per = ("class",) + tuple(f"rms_{e}" for e in problem.config.run.experiment.error_names)
    block["holdout_results"] = {
        label: {sc: {k: v for k, v in e.items() if k not in per} for sc, e in by.items()}
        for label, by in runs.items()
    }
    detail = {
        "draws": {path: draws[:, j].tolist() for j, path in enumerate(unc.paths)},
        "seed": unc.holdout_seed,
        "tolerance": unc.tolerance,
        "runs": {
            label: {sc: {k: e[k] for k in per} for sc, e in by.items()}
            for label, by in runs.items()
        },
    }
    return block, detail


def summary_lines(block: Mapping[str, Any]) -> list[str]:
    """One line per label and scenario: ``p_converged`` with its interval, RMS quantiles."""
    lines = [f"held-out: {block['holdout']} draws, seed {block['holdout_seed']}, "
             f"converged = class RMS <= {block['tolerance']:g}"]  # fmt: skip
    for label, by in block["holdout_results"].items():
        for sc, e in by.items():
            qs = " ".join(f"{k[4:]}={_num(v)}" for k, v in e.items() if k.startswith("rms_"))
            lines.append(
                f"  {label:8s} {sc}: p_converged {e['p_converged']:.3f} "
                f"[{e['p_converged_lo']:.3f}, {e['p_converged_hi']:.3f}]; RMS {qs}"
            )
    return lines


def _num(v: float) -> str:
    return "nan" if not np.isfinite(v) else f"{v:.3e}"
