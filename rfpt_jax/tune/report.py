"""What ``rfpt tune FILE --out DIR`` writes: ``tuned.json``, ``loss.png``, ``tracking.png`` and
``run.toml``.

* ``tuned.json``: the config, the objective's definition, every tuned parameter (path,
  coordinates, bounds, initial and final value), ``objective_initial`` (the config's initial
  point), ``objective_final`` (the best start's best point), ``objective_heuristic`` (with a
  ``[heuristic]`` table: the same objective under the configuration it names, e.g. the sign
  rule of ch. 7.1), the window RMS of every tracking error per scenario for the initial, tuned
  and heuristic settings, each start's history and status, and the cost of one gradient
  (:func:`rfpt_jax.tune.gradient_cost`);
* ``loss.png``: the objective per optimisation step, one line per start;
* ``tracking.png``: ``|e|`` of every tracking error over time (one panel per error, titled with
  its objective weight) for the initial, tuned and heuristic settings (first scenario), and
  the tuned ζ schedule where one was tuned;
* ``run.toml``: a run config with the tuned values that ``rfpt run DIR/run.toml`` accepts (the
  base parameters and the tuning horizon; scenario overrides are not in it).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rfpt_jax import plotting
from rfpt_jax.experiments.base import Settings, simulate_controller
from rfpt_jax.outputs import finite_or_none
from rfpt_jax.params import get_node
from rfpt_jax.report import tracking_errors
from rfpt_jax.tune.optimise import TuneResult, evaluate_points, start
from rfpt_jax.tune.problem import Problem
from rfpt_jax.tuning import scheduled_zeta


def _floats(x: Any) -> Any:
    """Arrays and numbers as JSON-ready lists/floats (non-finite -> None)."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0:
        return finite_or_none(float(arr))
    return [_floats(v) for v in arr]


def _value(x: Any) -> Any:
    return jax.tree.map(lambda v: _floats(v), x, is_leaf=lambda v: hasattr(v, "shape"))


def summarize(
    problem: Problem, result: TuneResult, cost: Mapping[str, Any], timing: Mapping[str, float]
) -> dict[str, Any]:
    """The content of ``tuned.json``."""

    cfg = problem.config
    exp = cfg.run.experiment
    finite = np.isfinite(result.best_objective)
    best = int(np.argmin(np.where(finite, result.best_objective, np.inf)))
    theta_best = start(result.best_theta, best)
    theta0 = problem.theta0
    nat1 = problem.natural(theta_best)
    params = {
        p.name: {
            "path": p.path,
            "space": p.space,
            "bounds": None if p.bounds is None else list(p.bounds),
            "initial": _value(p.init),  # as written in the config (not exp(log x))
            "final": _value(nat1[p.name]),
        }
        for p in cfg.params
    }
    names = [f"rms_{n}" for n in exp.error_names]

    def rms_table(r):
        return {
            sc.name: {n: finite_or_none(float(v)) for n, v in zip(names, row, strict=True)}
            for sc, row in zip(cfg.scenarios, np.asarray(r), strict=True)
        }

    objh = None
    if problem.evaluate is not None:  # one compiled program (the forward run gradient_cost timed)
        j, r = evaluate_points(problem, result, [theta0, theta_best])
        obj0 = _first_start_objective(result, theta0)
        obj0 = float(j[0]) if obj0 is None else obj0
        rms = {"initial": rms_table(r[0]), "final": rms_table(r[1])}
        if problem.heuristic_evaluate is not None:
            jh, rh = evaluate_points(problem, result, [theta0], heuristic=True)
            objh = float(jh[0])
            rms["heuristic"] = rms_table(rh[0])
    else:  # [uncertainty]: J over the sampled plants, the RMS table at the nominal one
        obj0 = objective_at(problem, result, theta0)
        if problem.heuristic_objective is not None:
            objh = float(jax.jit(problem.heuristic_objective)(theta0))
        rms = {"initial": rms_table(jax.jit(problem.scenario_rms)(theta0)),
               "final": rms_table(jax.jit(problem.scenario_rms)(theta_best))}  # fmt: skip
        if problem.heuristic_rms is not None:
            rms["heuristic"] = rms_table(jax.jit(problem.heuristic_rms)(theta0))
    starts = []
    for s in range(cfg.starts):
        th = start(result.best_theta, s)
        starts.append(
            {
                "initial": {
                    k: _value(v) for k, v in problem.natural(start(result.initial_theta, s)).items()
                },
                "final": {k: _value(v) for k, v in problem.natural(th).items()},
                "objective_initial": finite_or_none(float(result.initial_objective[s])),
                "objective_final": finite_or_none(float(result.best_objective[s])),
                "status": result.status[s],
                "stopped_at_step": result.stopped_at[s],
                "redraws": (result.redraws or [0] * cfg.starts)[s],
            }
        )
    out: dict[str, Any] = {
        "experiment": cfg.run.experiment.name,
        "reference": cfg.run.reference,
        "controller": cfg.run.controller,
        "horizon": cfg.run.horizon,
        "window": list(cfg.run.window),
        "objective": cfg.objective.describe(exp.error_names),
        "objective_initial": finite_or_none(obj0),
        "objective_final": finite_or_none(float(result.best_objective[best])),
        "best_start": best,
        "parameters": params,
        "tracking_rms": rms,
        "optimizer": {
            "name": cfg.optimizer,
            "learning_rate": cfg.learning_rate,
            "steps": cfg.steps,
            "clip": cfg.clip,
        },
        "gradient": {"requested": cfg.gradient, "mode": problem.gradient},
        "starts": starts,
        "history": [[finite_or_none(float(v)) for v in row] for row in result.history],
        "cost": dict(cost),
        "timing_s": {
            "compile": result.compile_s,
            "compile_cpu": result.compile_cpu_s,
            "step": result.step_s,
            **timing,
        },
        "config": cfg.source,
        "run_config": "run.toml",
    }
    if objh is not None:
        out["objective_heuristic"] = finite_or_none(objh)
        out["heuristic"] = dict(cfg.heuristic or {})
    return out


def _first_start_objective(result: TuneResult, theta: Mapping[str, Any]) -> float | None:
    """The run's ``J`` at its first start when that start is ``theta`` (the usual case)."""
    first = start(result.initial_theta, 0)
    pairs = zip(jax.tree.leaves(dict(first)), jax.tree.leaves(dict(theta)), strict=True)
    if all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in pairs):
        return float(result.initial_objective[0])
    return None


def objective_at(problem: Problem, result: TuneResult, theta: Mapping[str, Any]) -> float:
    """``J(theta)``, taken from the run when ``theta`` was its first start (the usual case)."""
    j = _first_start_objective(result, theta)
    return float(jax.jit(problem.objective)(theta)) if j is None else j


def toml_value(v: Any) -> str:
    """A number or (nested) list as TOML."""
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{v!r} cannot be written to a run config")
    return repr(f)


def run_config(problem: Problem, theta: Mapping[str, Any]) -> str:
    """``run.toml``: the experiment, the controller, the tuning horizon and every fixed and
    tuned value, as ``rfpt run FILE`` reads it."""
    cfg = problem.config
    values = {**cfg.sets, **problem.tuned_values(theta)}
    lines = [
        "# written by `rfpt tune`: `rfpt run THIS_FILE --out DIR` runs the tuned controller",
        # the reference another directory resolves too (a file reference is absolute)
        f"experiment = {json.dumps(cfg.run.reference or cfg.run.experiment.name)}",
        f'controllers = ["{cfg.run.controller}"]',
        "",
        "[sim]",
        f"horizon = {cfg.run.horizon!r}",
        f"window_start = {cfg.run.window[0]!r}",
        f"dt_cycle = {cfg.run.dt_cycle!r}",
        f"substeps = {cfg.run.substeps}",
        "",
        "[set]",
    ]
    lines += [f'"{path}" = {toml_value(v)}' for path, v in values.items()]
    return "\n".join(lines) + "\n"


def write_figures(
    out: Path, problem: Problem, result: TuneResult, summary: Mapping[str, Any]
) -> None:

    cfg = problem.config
    exp = cfg.run.experiment
    title = f"rfpt tune {exp.name} {cfg.run.controller}"
    # loss per step
    fig, ax = plotting.subplots(figsize=(7, 4.5))
    h = result.history
    for s in range(h.shape[1]):
        (line,) = ax.plot(
            np.arange(len(h)), h[:, s], lw=1.2, label=f"start {s} ({result.status[s]})"
        )
        if result.stopped_at[s] is not None:  # mark where a stopped start's last value was
            k = result.stopped_at[s]
            ax.plot([k], [h[k, s]], "x", ms=9, mew=2, color=line.get_color())
    if summary.get("objective_heuristic") is not None:
        ax.axhline(summary["objective_heuristic"], color="k", ls="--", lw=1, label="heuristic")
    ax.set_yscale("log")
    ax.set_xlabel("optimisation step")
    ax.set_ylabel("objective J")
    unc = cfg.uncertainty
    if unc is None:
        ax.set_title(f"{title}: objective per step")
    else:
        drawn = "its own" if unc.resample else "the same"
        ax.set_title(f"{title}: objective per step\n(mean over {drawn} {unc.samples} draws of "
                     "the sampled parameters each step)", fontsize=10)  # fmt: skip
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "loss.png", dpi=110)
    plotting.close(fig)
    # before / after tracking
    settings = Settings(cfg.run.dt_cycle, cfg.run.horizon, cfg.run.window[0], cfg.run.substeps)
    best = summary["best_start"]
    theta1 = start(result.best_theta, best)
    runs = [("initial", problem.scenario_params(problem.theta0, 0), "tab:gray")]
    if cfg.heuristic is not None:
        runs.append(("heuristic", problem.scenario_params(problem.theta0, 0, True), "tab:orange"))
    runs.append(("tuned", problem.scenario_params(theta1, 0), "tab:blue"))
    zeta = [p for p in cfg.params if p.path.endswith("zeta_knots")]
    names = list(exp.error_names)
    n_rows = len(names) + (1 if zeta else 0)
    fig, axes = plotting.subplots(n_rows, 1, figsize=(9, 3.2 * n_rows + 1.0), squeeze=False)
    weights = dict(zip(cfg.objective.errors, cfg.objective.weights, strict=True))
    for label, params, color in runs:
        r = simulate_controller(exp, cfg.run.controller, params, settings)
        tr = r.result.trajectory
        e = tracking_errors(exp, tr.t, tr.states, params)
        for i, en in enumerate(names):  # every error, one panel each
            rms = r.metrics.get(f"rms_{en}")
            if r.metrics["diverged"]:
                tag = "diverged"
            else:
                tag = "no window samples" if rms is None else f"window RMS {rms:.3e}"
            axes[i, 0].plot(np.asarray(tr.t), np.abs(e[:, i]), color=color, lw=0.7,
                            label=f"{label}: {tag}")  # fmt: skip
    for i, en in enumerate(names):
        ax = axes[i, 0]
        ax.axvspan(cfg.run.window[0], cfg.run.window[1], color="0.9", zorder=-1)
        ax.set_yscale("log")
        ax.set_xlabel(f"t [{exp.time_unit}]")
        ax.set_ylabel(f"tracking error |{en}|")
        w = weights.get(i)
        role = "not in the objective" if w is None else f"objective weight {w:g}"
        ax.set_title(f"|{en}| ({role})", fontsize=9, loc="left")
        ax.legend(fontsize=7)
    fig.suptitle(
        f"{title}: tracking errors before/after ({cfg.scenarios[0].name}; window shaded)",
        fontsize=10,
    )
    if zeta:
        ax = axes[-1, 0]
        t = np.linspace(0.0, cfg.run.horizon, 500)
        for label, theta, color in (("initial", problem.theta0, "tab:gray"),
                                    ("tuned", theta1, "tab:blue")):  # fmt: skip
            tree = problem.tuned_params(theta)
            group = zeta[0].path.rsplit(".", 1)[0]
            g = {k: np.asarray(v, dtype=float) for k, v in get_node(tree, group).items()}
            ax.plot(t, np.asarray(jax.vmap(lambda tt, g=g: scheduled_zeta(tt, g))(t)),
                    color=color, label=f"{label} ζ schedule")  # fmt: skip
        ax.set_xlabel(f"t [{exp.time_unit}]")
        ax.set_ylabel("ζ")
        ax.set_title("ζ schedule (knots optimised by gradient descent)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=110)
    plotting.close(fig)


def summary_lines(summary: Mapping[str, Any]) -> list[str]:
    """The objective before, under the heuristic and after tuning, one line each."""
    keys = ("objective_initial", "objective_heuristic", "objective_final")
    return [
        f"{k:20s} {'-' if summary[k] is None else f'{summary[k]:.6e}'}"
        for k in keys
        if k in summary
    ]


#: marker colours of the stability classes in the held-out figure
CLASS_COLORS = {
    "converged": "tab:green",
    "bounded": "tab:orange",
    "false_fixed_point": "tab:purple",
    "chattering": "tab:red",
    "diverged": "k",
}


def write_holdout_figure(
    out: Path, problem: Problem, block: Mapping[str, Any], detail: Mapping[str, Any]
) -> None:
    """``holdout.png`` (robust tuning, first scenario): the distribution (ECDF) of the class
    RMS over the held-out draws for each labelled controller, with the tolerance (a diverged
    draw counts as never reaching it), and, per tuned controller, its draws over the first two
    sampled paths (the first path and the class RMS for one path), coloured by their class
    RMS on one scale, the draws of any class but ``converged`` marked by class."""
    cfg = problem.config
    exp = cfg.run.experiment
    sc = cfg.scenarios[0].name
    names = list(exp.error_names)
    on = list(exp.classified_on)
    runs = {label: by[sc] for label, by in detail["runs"].items()}
    tuned = [lb for lb in ("nominal", "robust") if lb in runs]
    fig, axes = plotting.subplots(1, 1 + len(tuned), figsize=(5.2 * (1 + len(tuned)), 4.6))
    axes = np.atleast_1d(axes)
    ax = axes[0]

    def crms(run):
        r = np.stack([np.asarray(run[f"rms_{e}"], dtype=float) for e in on], axis=1)
        r = np.where(np.isnan(r), np.inf, r)  # null in JSON: diverged (inf) or no samples
        return r.max(axis=1)

    for label, run in runs.items():
        r = np.sort(crms(run))
        n = r.size
        res = block["holdout_results"][label][sc]
        ax.step(r[np.isfinite(r)], (np.arange(n) + 1)[np.isfinite(r)] / n, where="post",
                label=f"{label}: p_conv {res['p_converged']:.3f} "
                f"[{res['p_converged_lo']:.2f}, {res['p_converged_hi']:.2f}]")  # fmt: skip
    ax.axvline(block["tolerance"], color="k", ls="--", lw=1, label="tolerance")
    ax.set_xscale("log")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel(f"class RMS over the window (max of {', '.join(on)})")
    ax.set_ylabel("fraction of held-out draws")
    ax.set_title(f"{len(r)} held-out draws (seed {block['holdout_seed']})", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    paths = list(detail["draws"])
    x = np.asarray(detail["draws"][paths[0]])
    logs = {lb: np.log10(crms(runs[lb])) for lb in tuned}
    finite = np.concatenate([v[np.isfinite(v)] for v in logs.values()] or [np.zeros(1)])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    for ax, label in zip(axes[1:], tuned, strict=True):
        cls = np.asarray(runs[label]["class"])
        y = np.asarray(detail["draws"][paths[1]]) if len(paths) > 1 else 10 ** logs[label]
        ok = np.isfinite(logs[label])
        sc_ = ax.scatter(x[ok], y[ok], s=12, c=logs[label][ok], cmap="viridis", vmin=lo,
                         vmax=hi)  # fmt: skip
        fig.colorbar(sc_, ax=ax, label="log10 class RMS")
        for c, color in CLASS_COLORS.items():
            sel = cls == c
            if c != "converged" and sel.any():
                ax.scatter(x[sel], y[sel], s=40, marker="x", color=color,
                           label=f"{c} ({int(sel.sum())})")  # fmt: skip
        n_conv = int(np.sum(cls == "converged"))
        ax.set_xlabel(paths[0])
        ax.set_ylabel(paths[1] if len(paths) > 1 else "class RMS")
        if len(paths) == 1:
            ax.set_yscale("log")
        ax.set_title(
            f"{label} tune: class RMS of each held-out draw\n({n_conv} of {cls.size} "
            "converged; any other class marked x)",
            fontsize=9,
        )
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(
        f"rfpt tune {exp.name} {cfg.run.controller} on held-out draws: {', '.join(runs)} "
        f"({sc}; errors {', '.join(names)})",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out / "holdout.png", dpi=110)
    plotting.close(fig)
