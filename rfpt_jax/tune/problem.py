"""The objective of a tuning job as a function of the tuned parameters (in the optimiser's
coordinates), ``vmap`` ped over the scenarios (and, under ``[uncertainty]``, over the sampled
plants of a step), and its gradient in the config's mode (:mod:`rfpt_jax.tune.gradient`):
:func:`build_problem`."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.experiments.base import case_params, run_loop
from rfpt_jax.params import as_arrays, get_path, leaf_paths, replace_leaf, set_path
from rfpt_jax.tune.config import Scenario, TuneConfig, TuneConfigError
from rfpt_jax.tune.gradient import value_and_grad


@dataclass(frozen=True)
class Problem:
    """The compiled pieces of a tuning job.

    ``objective(theta)`` and ``scenario_rms(theta)`` take ``theta`` as ``{name: z}`` in the
    optimiser's coordinates; ``natural(theta)`` gives the parameter values.  ``objective`` is
    the loop the gradient goes through: in reverse mode checkpointed and with the NaN-safe VJP
    (``jax.grad`` of it is safe), in forward mode the plain loop, for ``jax.jvp``.  Under
    ``[uncertainty]`` it is the mean over the sampled plants of step 0 (:attr:`draws0`);
    :attr:`sampled_objective` takes any step's draws.
    """

    config: TuneConfig
    objective: Callable[[Any], jax.Array]
    heuristic_objective: Callable[[Any], jax.Array] | None
    #: ``theta -> (scenarios, errors)`` RMS of every tracking error over the window
    scenario_rms: Callable[[Any], jax.Array]
    heuristic_rms: Callable[[Any], jax.Array] | None
    theta0: dict[str, Any]
    base: dict[str, Any]
    #: ``"forward"`` or ``"reverse"``: how :meth:`value_and_grad` differentiates ``objective``
    gradient: str = "reverse"
    plain_objective: Callable[[Any], jax.Array] | None = None
    #: ``(theta, draws) -> J`` averaged over the sampled plants ``draws`` (``(N, paths)``, the
    #: paths of ``config.uncertainty``); ``None`` without ``[uncertainty]``
    sampled_objective: Callable[[Any, Any], jax.Array] | None = None
    #: the training draws of step 0, which ``objective`` (one argument) averages over
    draws0: np.ndarray | None = None
    #: without ``[uncertainty]``: stacked ``theta`` (leading axis: points) ->
    #: ``(J (points,), RMS (points, scenarios, errors))`` from one plain loop per point and
    #: scenario, so that the tune's forward run, its RMS table and any ``J`` it reports are one
    #: compiled program (:func:`rfpt_jax.tune.optimise.evaluator`)
    evaluate: Callable[[Any], tuple[jax.Array, jax.Array]] | None = None
    #: the same under the heuristic's overrides (``None`` without ``[heuristic]``)
    heuristic_evaluate: Callable[[Any], tuple[jax.Array, jax.Array]] | None = None

    def value_and_grad(
        self, theta: Any, scale: Any = 1.0, draws: Any = None
    ) -> tuple[jax.Array, Any]:
        """``(J / scale, d(J / scale)/d theta)`` of ``objective`` in ``gradient`` mode; under
        ``[uncertainty]`` ``J`` is the mean over the sampled plants ``draws`` (``(N, paths)``,
        default :attr:`draws0`), which are not differentiated."""
        if self.sampled_objective is None or draws is None:
            f = lambda th, sc: self.objective(th) / sc  # noqa: E731
            return value_and_grad(f, self.gradient)(theta, scale)
        g = lambda th, sc, d: self.sampled_objective(th, d) / sc  # noqa: E731
        return value_and_grad(g, self.gradient)(theta, scale, draws)

    def forward_objective(self, theta: Any) -> jax.Array:
        """``J(theta)`` through the plain loop (no checkpointing, no custom VJP): the forward
        run that :func:`rfpt_jax.tune.gradient_cost` counts in."""
        return (self.plain_objective or self.objective)(theta)

    def natural(self, theta: Mapping[str, Any]) -> dict[str, Any]:
        return {p.name: p.from_z(theta[p.name]) for p in self.config.params}

    def tuned_params(self, theta: Mapping[str, Any]) -> dict[str, Any]:
        """The experiment's parameter tree (plain Python numbers/lists) with ``theta`` in."""
        tree = self.base
        for p in self.config.params:
            value = jax.tree.map(lambda v: np.asarray(v).tolist(), p.from_z(theta[p.name]))
            tree = replace_leaf(tree, p.path, value)
        return tree

    def tuned_values(self, theta: Mapping[str, Any]) -> dict[str, Any]:
        """``{full path: value}`` of every tuned leaf (plain numbers/lists)."""
        out: dict[str, Any] = {}
        for p in self.config.params:
            value = jax.tree.map(lambda v: np.asarray(v).tolist(), p.from_z(theta[p.name]))
            if isinstance(value, Mapping):
                for leaf in leaf_paths(value):
                    out[f"{p.path}.{leaf}"] = get_path(value, leaf)
            else:
                out[p.path] = value
        return out

    def scenario_params(self, theta: Mapping[str, Any], k: int, heuristic: bool = False):
        """The full parameter tree of scenario ``k`` at ``theta`` (optionally with the
        heuristic's overrides)."""

        cfg = self.config
        extra = dict(cfg.heuristic or {}) if heuristic else {}
        exp = cfg.run.experiment
        return _scenario_tree(exp, self.tuned_params(theta), cfg.scenarios[k], extra)


def _scenario_tree(exp, base: Mapping[str, Any], sc: Scenario, extra: Mapping[str, Any]):
    """``base`` with the scenario's case, its overrides and ``extra`` applied, in that order."""

    tree = dict(base)
    if sc.case is not None:
        tree = case_params(tree, exp.case(sc.case))
    for path, value in {**sc.overrides, **extra}.items():
        tree = set_path(tree, path, value)
    return tree


def build_problem(cfg: TuneConfig) -> Problem:
    """The objective (mean over scenarios, ``vmap`` ped) of ``cfg`` as a function of theta,
    and its gradient in ``cfg.gradient_mode``."""

    exp = cfg.run.experiment
    controller = exp.controllers[cfg.run.controller]()
    base = dict(exp.params)
    for path, value in cfg.sets.items():
        base = set_path(base, path, value)
    for p in cfg.params:  # the tuned values' shapes (a longer ζ schedule) go into the base
        if not isinstance(p.init, Mapping):
            base = set_path(base, p.path, np.asarray(p.init).tolist())

    def stacked(extra):
        trees = [as_arrays(_scenario_tree(exp, base, sc, extra)) for sc in cfg.scenarios]
        return jax.tree.map(lambda *a: np.stack(a), *trees)  # host arrays: no kernel

    scen = stacked({})
    obj = cfg.objective
    run = cfg.run
    n_cycles = cfg.n_cycles

    # only what the objective reads is accumulated: a leaner loop carry, forward and backward
    used = {"sum_sq_u"} if obj.effort else set()
    used |= {"sum_reversal"} if obj.reversal else set()

    mode = cfg.gradient_mode
    unc = cfg.uncertainty
    draws0 = None if unc is None else next(unc.training(TuneConfigError))

    def sampled(p, row):
        """``p`` with the sampled paths set to one draw (after the scenario's overrides)."""
        for j, path in enumerate(unc.paths):
            p = replace_leaf(p, path, row[j])
        return p

    def metrics(theta, p, differentiable=True):
        for spec in cfg.params:
            p = replace_leaf(p, spec.path, spec.from_z(theta[spec.name]))
        # reverse mode: segments under jax.checkpoint and the NaN-safe custom VJP; forward mode
        # stores nothing per cycle and has no use for either (a custom VJP has no JVP; the
        # loop's select keeps a diverged cycle's tangents out, see rfpt_jax.tune.gradient)
        reverse = differentiable and mode == "reverse"
        res = run_loop(
            exp,
            controller,
            p,
            dt_cycle=run.dt_cycle,
            n_cycles=n_cycles,
            substeps=run.substeps,
            window=run.window,
            checkpoint=cfg.checkpoint if reverse else 0,
            metrics=used,
            nan_safe_vjp=reverse,
            # the loop's vmap/jvp rules then trace its body once each (rfpt_jax.loop)
            carry_from_params=True,
        )
        return res.metrics

    def one(theta, p, differentiable=True):
        return window_objective(metrics(theta, p, differentiable))

    def window_objective(m):
        """``J`` of one scenario's (unbatched) window metrics."""
        n = jnp.maximum(m.count, 1).astype(float)
        j = sum(w * m.sum_sq[i] for i, w in zip(obj.errors, obj.weights, strict=True)) / n
        if obj.effort:
            j = j + obj.effort * m.sum_sq_u / n
        if obj.reversal:
            j = j + obj.reversal * m.sum_reversal / n
        return jnp.where(m.diverged | (m.count == 0), jnp.inf, j)

    def make(scen_tree):
        def objective(theta, differentiable=True, draws=None):
            def scenario(p):
                if draws is None:
                    return one(theta, p, differentiable)
                # the mean over the sampled plants (inf if any diverges), vmapped
                return jnp.mean(
                    jax.vmap(lambda row: one(theta, sampled(p, row), differentiable))(draws)
                )

            return jnp.mean(jax.vmap(scenario)(scen_tree))

        def scenario_rms(theta):
            m = jax.vmap(lambda p: metrics(theta, p, differentiable=False))(scen_tree)
            return jnp.where(m.diverged[:, None], jnp.inf, m.rms)

        def evaluate(theta):
            # J and every tracking RMS per scenario from one plain loop per scenario (the
            # objective at the nominal plant: only without [uncertainty])
            m = jax.vmap(lambda p: metrics(theta, p, differentiable=False))(scen_tree)
            j = jnp.mean(jax.vmap(window_objective)(m))
            return j, jnp.where(m.diverged[:, None], jnp.inf, m.rms)

        return objective, scenario_rms, evaluate

    objective, rms, evaluate = make(scen)
    heur = (None, None, None) if cfg.heuristic is None else make(stacked(cfg.heuristic))
    d0 = None if draws0 is None else jnp.asarray(draws0)
    heur_objective = None if heur[0] is None else lambda theta: heur[0](theta, False, d0)
    theta0 = {p.name: p.to_z(jax.tree.map(jnp.asarray, p.init)) for p in cfg.params}
    return Problem(
        cfg,
        lambda theta: objective(theta, draws=d0),
        heur_objective,
        rms,
        heur[1],
        theta0,
        base,
        gradient=mode,
        plain_objective=lambda theta: objective(theta, differentiable=False, draws=d0),
        sampled_objective=None if unc is None else lambda theta, d: objective(theta, draws=d),
        draws0=draws0,
        evaluate=jax.vmap(evaluate) if unc is None else None,
        heuristic_evaluate=None if unc is not None or heur[2] is None else jax.vmap(heur[2]),
    )
