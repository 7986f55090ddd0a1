"""Gradient-based tuning through the closed loop: ``rfpt tune CONFIG --out DIR``, or
``rfpt_jax.tune(CONFIG, out=DIR)`` (this package is callable: it runs :func:`tune`).

Parts: :mod:`.config` (the config), :mod:`.problem` (the objective), :mod:`.gradient`
(forward or reverse mode), :mod:`.optimise` (the optimiser, multi-start, gradient cost),
:mod:`.report` (``tuned.json``, figures, ``run.toml``), :mod:`.sampling` (``[uncertainty]``:
the sampled plants of each step) and :mod:`.holdout` (the tuned controllers on held-out draws).

Optax on any parameters of an experiment.

The thesis tunes by trial and error and moves the centre ``zeta`` of the fuzzy-like weights by
a sign rule (ch. 7.1).  Here the closed loop is a differentiable function of its parameters
(:func:`rfpt_jax.loop.simulate`), so a controller is tuned by gradient descent on

    J(theta) = mean over scenarios s of
               [ sum_i w_i mean_window(e_i^2)                (tracking, default w = (1, 0, ...))
                 + effort * mean_window(|u|^2)               (control effort, default 0)
                 + reversal * mean_window(max(0, -<u_{n-1}, u_n>)) ]   (chattering, default 0)

the mean squared tracking error over the metric window (the ``rms^2`` of the primary error),
with optional penalties; a scenario whose run diverges, or has no window samples, has
``J = inf``.  ``theta`` may be any parameter paths of the experiment: scalars (``rfpt.A``,
``rfpt.K``, ``kinematic.Lambda``, ``rfpt.K_vssm``), a ζ schedule (``rfpt.zeta_knots``, the
piecewise-linear knots of :mod:`rfpt_jax.tuning` that replace the sign rule when
``rfpt.zeta_schedule = 1``), or a whole group such as a network's weights (``nn``).

**Coordinates.**  A parameter whose values are all positive (bounds, or without bounds its
initial value) is optimised as ``z = log x``, one that is all negative as ``z = log(-x)``; any
other linearly (``log = false`` forces linear).  Bounds are enforced by projecting ``z`` onto the
box after every step.  The learning rate is in these coordinates (for a log parameter a step of
0.1 is a 10 % change).

**Multi-start.**  ``starts.n`` initial points (the first is the config's ``init``; the others
uniform in the box of ``z`` where there are bounds, else ``init`` plus a normal of ``spread``
in ``z``) are optimised at once: value, gradient and optimiser update are ``vmap`` ped over
the starts (each start has its own optax state).  **Scenarios** (initial states,
disturbances, an experiment's cases) are ``vmap`` ped inside one objective, so one gradient
covers all of them.

**Scale.**  Each start optimises ``J / J(its initial point)`` (when that is finite), so a
learning rate means the same for a ``J`` of 1e-10 (ch. 8) as of 1; ``tuned.json`` and the
loss history report the unscaled ``J``.

**Non-finite values.**  A random start whose objective or gradient is not finite at its drawn
point is redrawn from the same distribution (up to 20 times, ``redraws`` in ``tuned.json``;
the config's ``init`` never is).  A start whose objective or gradient is not finite (it
diverges, or the loop produced NaN) is stopped at its last finite point and reported
(``status``, ``stopped_at_step``) in ``tuned.json``; its gradient is never applied.  If every
start is non-finite at the initial point there is nothing to tune: :class:`TuneConfigError`.

**Gradient mode.**  ``gradient = "auto"`` (default) takes forward-mode sensitivities
(``jax.jvp`` carried through the loop, ``vmap`` ped over the tuned scalars, the primal computed
once; :mod:`.gradient`) for up to ``FORWARD_MAX_PARAMS`` tuned scalars, reverse mode above (a
network's weights); ``"forward"`` or ``"reverse"`` forces one.  Forward mode stores nothing per
cycle.

**Memory.**  Reverse mode through ``n`` cycles stores every cycle's residuals unless the loop
is checkpointed: ``checkpoint = "auto"`` (default) runs segments of
``B = min(ceil(sqrt(n)), 32)`` cycles under ``jax.checkpoint`` (``simulate(..., checkpoint=B)``),
so a gradient needs memory for ``O(n / B + B)`` cycles and costs about one extra forward run.
:func:`gradient_cost` reports XLA's temporary memory of the compiled gradient and its wall
time relative to one forward run.

Config (TOML, ``sweeps/tune-*.toml``)::

    experiment = "ch6-duffing"      # a name, package.module:ATTR or file.py:ATTR (relative
    controller = "C6"               # to this file)
    horizon = 10.0                 # optional, like a sweep's
    window = [2.0, 10.0]           # optional
    gradient = "auto"              # "forward" (few parameters), "reverse" (many), "auto"
    checkpoint = "auto"            # reverse mode: cycles per segment, 0 = none
    [set]                          # fixed overrides applied first (not tuned)
    "rfpt.B" = 1.0
    [params]                       # tuned: init (number or list), optional bounds, log, size
    "rfpt.A" = { init = 1e-3, bounds = [1e-5, 0.1] }
    "rfpt.K" = { init = -300.0, bounds = [-1e4, -10.0] }
    "rfpt.zeta_knots" = { init = 1.0, bounds = [-3.0, 5.0], size = 21 }
    [objective]                    # optional
    errors = ["e1"]                # default: the experiment's first error
    weights = [1.0]
    effort = 0.0
    reversal = 0.0
    [optimizer]
    name = "adam"                  # adam, adabelief, sgd, rmsprop
    learning_rate = 0.05
    steps = 60
    clip = 1.0                     # optional: clip the gradient's global norm
    [starts]                       # optional
    n = 4
    seed = 0
    spread = 0.1
    [[scenarios]]                  # optional; default one scenario, the base parameters
    name = "nominal"
    [[scenarios]]
    name = "offset"
    case = "disturbed"             # an experiment case's overrides (experiments with cases)
    set = { "initial_state.x1" = 0.5 }
    [heuristic]                    # optional: the configuration to compare with
    "rfpt.zeta_schedule" = 0.0     # (objective_heuristic in tuned.json)
    [uncertainty]                  # optional: robust tuning, J averaged over sampled plants
    samples = 16                   # (:mod:`.sampling`, :mod:`.holdout`, docs/uncertainty.md)
    seed = 1
    resample = true
    holdout = 256
    "plant.beta2" = { relative = 0.3 }

``rfpt.A``-style short paths name the controller's own transform, as in sweeps.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rfpt_jax.outputs import atomic_directory, check_target, write_json
from rfpt_jax.tune import holdout, report
from rfpt_jax.tune.config import OPTIMIZERS as OPTIMIZERS
from rfpt_jax.tune.config import Objective as Objective
from rfpt_jax.tune.config import ParamSpec as ParamSpec
from rfpt_jax.tune.config import Scenario as Scenario
from rfpt_jax.tune.config import TuneConfig as TuneConfig
from rfpt_jax.tune.config import TuneConfigError as TuneConfigError
from rfpt_jax.tune.config import default_checkpoint as default_checkpoint
from rfpt_jax.tune.config import load_config as load_config
from rfpt_jax.tune.config import parse_config as parse_config
from rfpt_jax.tune.optimise import TuneResult as TuneResult
from rfpt_jax.tune.optimise import gradient_cost as gradient_cost
from rfpt_jax.tune.optimise import initial_points as initial_points
from rfpt_jax.tune.optimise import make_optimizer as make_optimizer
from rfpt_jax.tune.optimise import optimise as optimise
from rfpt_jax.tune.optimise import project as project
from rfpt_jax.tune.optimise import start as start
from rfpt_jax.tune.problem import Problem as Problem
from rfpt_jax.tune.problem import build_problem as build_problem


def tune(
    config: TuneConfig | str | os.PathLike,
    out: str | os.PathLike,
    *,
    steps: int | None = None,
    force: bool = False,
    log: Callable[[str], None] | None = print,
    warn: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Tune what ``config`` (a :class:`TuneConfig` or a config file) names and write
    ``tuned.json``, ``loss.png``, ``tracking.png`` and ``run.toml`` (with ``[uncertainty]``
    also ``holdout.json`` and ``holdout.png``, after the same tune without it) into ``out``
    (checked before any work; replaced only if it holds an earlier tune, or with ``force``).
    Returns the content of ``tuned.json``.  ``log`` gets progress lines, ``warn`` stopped starts.

    Shapes: each tuned parameter keeps its shape in the experiment's tree (a scalar, a ζ
    schedule ``(n,)``, a group of arrays); starts are stacked on a leading axis.
    """
    protect: tuple[str, ...] = ()
    if not isinstance(config, TuneConfig):
        protect = (str(config),)
        config = load_config(config)
    cfg = config if steps is None else dataclasses.replace(config, steps=int(steps))
    check_target(out, "tune", force=force, protect=protect)
    say = log or (lambda line: None)
    t0 = time.perf_counter()
    say(
        f"{cfg.run.experiment.name} {cfg.run.controller}: tuning "
        f"{', '.join(p.name + ' (' + p.space + ')' for p in cfg.params)}; {cfg.starts} start(s), "
        f"{len(cfg.scenarios)} scenario(s), {cfg.n_cycles} cycles, {cfg.optimizer} x {cfg.steps}"
        f", {cfg.gradient_mode} mode"
        + (f", checkpoint {cfg.checkpoint or 'off'}" if cfg.gradient_mode == "reverse" else "")
    )
    problem = build_problem(cfg)
    unc = cfg.uncertainty
    if unc is not None:
        say(
            f"robust: the objective is the mean over {unc.samples} draws of "
            f"{', '.join(unc.paths)} (seed {unc.seed}, "
            + ("new draws every step)" if unc.resample else "the same draws every step)")
        )
    result = optimise(problem, log=say)
    bad = [s for s, st in enumerate(result.status) if st != "finished"]
    if len(bad) == cfg.starts and all(result.stopped_at[s] == 0 for s in bad):
        where = protect[0] if protect else "tune"
        raise TuneConfigError(
            f"{where}: every start is non-finite at its initial point "
            f"({', '.join(sorted(set(result.status)))}): nothing to tune; nothing written"
        )
    for s in bad:
        (warn or say)(
            f"start {s} stopped at step {result.stopped_at[s]}: {result.status[s]} "
            "(reported in tuned.json)"
        )
    cost = gradient_cost(problem, result=result)
    detail = None
    if unc is not None:
        nominal = None
        if unc.nominal:
            say("nominal tune (the same config without [uncertainty]), to compare with:")
            nproblem = build_problem(dataclasses.replace(cfg, uncertainty=None))
            nominal = (nproblem, optimise(nproblem, log=say))
        block, detail = holdout.compare(problem, result, nominal)
    summary = report.summarize(problem, result, cost, {"total": time.perf_counter() - t0})
    if detail is not None:
        summary["uncertainty"] = block
    best = start(result.best_theta, summary["best_start"])
    with atomic_directory(out, "tune", force=force, protect=protect) as tmp:
        write_json(Path(tmp) / "tuned.json", summary)
        (Path(tmp) / "run.toml").write_text(report.run_config(problem, best))
        report.write_figures(Path(tmp), problem, result, summary)
        if detail is not None:
            write_json(Path(tmp) / "holdout.json", detail)
            report.write_holdout_figure(Path(tmp), problem, block, detail)
    for line in report.summary_lines(summary):
        say(line)
    if detail is not None:
        for line in holdout.summary_lines(block):
            say(line)
    say(
        f"gradient ({cost['gradient_mode']} mode) {cost['gradient_s']:.3g} s = "
        f"{cost['gradient_over_forward']:.1f} x forward "
        f"{cost['forward_s']:.3g} s; gradient temp memory {cost['gradient_temp_bytes']} B"
    )
    return summary


class _CallableModule(types.ModuleType):
    """``rfpt_jax.tune`` is this package and, called, :func:`tune` (the public API names both)."""

    def __call__(self, *args: Any, **kwargs: Any) -> dict[str, Any]:
        return tune(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
