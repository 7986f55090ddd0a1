"""Figures of an experiment run (matplotlib, Agg backend).

* :func:`plot_tracking_errors`: one row per controller, every tracking error ``|e_i|`` over
  time on a log axis, one labelled colour per error (thesis Figs. 6.3/6.6 show ``e1 = x1 -
  y1``; errors span ``1e-5 .. 1``, so the magnitude is drawn logarithmically, with its
  envelope, each error's RMS over the metric window and the window);
* :func:`plot_response_errors`: the same for each component of the response error ``r_d -
  r_obs`` (Figs. 6.5/6.8);
* :func:`plot_response_scatter`: realized against desired response, one panel per run (Figs.
  5.2/5.5: "in the ideal case one single straight line");
* :func:`plot_controls`: every control input over time, one row per run (Fig. 5.7).

Every figure draws every component: each error, response component and input is one labelled
colour.

:func:`write_figures` writes the kinds an experiment names in ``Experiment.figures``.  The
figures themselves are drawn from NumPy in :mod:`rfpt_jax.run_figures` (no JAX there, so a
figure worker forked before JAX is imported draws them: ``rfpt run``) and re-exported here;
this module collects a run's series, with JAX.  For an
experiment with cases every (controller, case) run is one row/panel, keyed ``C/case``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax import drawpool
from rfpt_jax.experiments.base import ControllerRun, Experiment, Settings, run_key, run_params
from rfpt_jax.params import as_arrays
from rfpt_jax.run_figures import (  # the figures themselves: no JAX, for a figure worker
    DPI,
    FIGURES,
    FLOOR,
    PNG,
    TITLE_Y,
    FigureInfo,
    Series,
    Window,
    component_rms,
    layout_rows,
    plot_controls,
    plot_response_errors,
    plot_response_scatter,
    plot_tracking_errors,
    response_components,
)

#: the figures (from :mod:`rfpt_jax.run_figures`) and what collects and writes them
__all__ = [
    "FLOOR",
    "DPI",
    "TITLE_Y",
    "PNG",
    "Series",
    "Window",
    "FigureInfo",
    "FIGURES",
    "layout_rows",
    "response_components",
    "component_rms",
    "plot_tracking_errors",
    "plot_response_errors",
    "plot_response_scatter",
    "plot_controls",
    "tracking_errors",
    "flatten_runs",
    "collect_series",
    "write_figures",
]


def tracking_errors(exp: Experiment, t: Any, states: Any, params: Mapping[str, Any]) -> np.ndarray:
    """``exp.error_fn`` vmapped over saved times and states: shape ``(T, n_errors)``.  Jitted
    once per experiment (one small program, not one XLA kernel per operation of ``error_fn``)."""
    p = as_arrays(params)
    cached = _ERRORS.get(id(exp))
    if cached is None or cached[0] is not exp:  # exp kept: its id stays unique
        cached = (exp, jax.jit(jax.vmap(exp.error_fn, in_axes=(0, 0, None))))
        _ERRORS[id(exp)] = cached
    e = cached[1](jnp.asarray(t), jnp.asarray(states), p)
    return np.asarray(e).reshape(len(t), -1)


#: the jitted :func:`tracking_errors` of each experiment (by id, with the experiment)
_ERRORS: dict[int, tuple[Experiment, Any]] = {}


def flatten_runs(exp: Experiment, runs: Mapping[str, Any]) -> dict[str, ControllerRun]:
    """``{C: run}`` as is; ``{C: {case: run}}`` (an experiment with cases) as ``{"C/case": run}``
    in the order of the experiment's cases."""
    if not exp.cases:
        return dict(runs)
    return {
        run_key(c, case.name): runs[c][case.name]
        for case in exp.cases
        for c in runs
        if case.name in runs[c]
    }


def collect_series(
    exp: Experiment, runs: Mapping[str, Any], params: Mapping[str, Any]
) -> dict[str, Series]:
    """One :class:`Series` per run (the runs must have saved trajectories).

    ``runs`` is ``{C: run}``, or ``{C: {case: run}}`` for an experiment with cases: then the
    series are keyed ``C/case``, labelled with the controller's and the case's labels, and
    their errors use the case's parameters.
    """
    flat = flatten_runs(exp, runs)
    out = {}
    for key, run in flat.items():
        name, _, case = key.partition("/")
        if run.result.trajectory is None:
            raise ValueError(f"controller {key} was run without a saved trajectory")
        tr = jax.device_get(run.result.trajectory)  # numpy from here: no eager XLA kernels
        t = tr.t
        label = exp.labels.get(name, "")
        if case:
            case_label = exp.case(case).label or case
            label = f"{label}, {case_label}" if label else case_label
        errors = run.errors  # computed in the compiled run (base.simulate_controller)
        if errors is None:
            errors = tracking_errors(exp, tr.t, tr.states, run_params(exp, params, case or None))
        out[key] = Series(
            name=key,
            label=label,
            t=t,
            errors=np.asarray(errors).reshape(len(t), -1),
            response_error=(tr.r_d - tr.r_obs).reshape(len(t), -1),
            metrics=run.metrics,
            r_d=tr.r_d.reshape(len(t), -1),
            r_obs=tr.r_obs.reshape(len(t), -1),
            u=tr.u.reshape(len(t), -1),
        )
    return out


def write_figures(
    directory: str | Path,
    exp: Experiment,
    series: Mapping[str, Series],
    settings: Settings,
    pool: drawpool.DrawPool | None = None,
) -> list[Path]:
    """The figures ``exp.figures`` names, as ``EXPERIMENT<suffix>.png`` in ``directory``
    (``tracking``: ``EXPERIMENT.png``, ``response``: ``EXPERIMENT_response.png``, ``scatter``,
    ``control``: ``EXPERIMENT_scatter.png``, ``EXPERIMENT_control.png``).  ``pool``: worker
    processes that draw some of them meanwhile (``rfpt run``'s); every figure is written when
    this returns, and on an exception the workers are stopped first."""
    info, window = FigureInfo.of(exp), Window(tuple(settings.window))
    pool = pool if pool is not None else drawpool.DrawPool(0)  # no workers: drawn here
    out = []
    try:
        for kind in exp.figures:
            suffix, fn = FIGURES[kind]
            plot = globals()[fn]  # looked up at call time (tests patch the module's functions)
            path = Path(directory) / f"{exp.name}{suffix}.png"
            pool.submit(plot, path, info, series, window)
            out.append(path)
        pool.wait()
    except BaseException:
        pool.close(abort=True)  # before the caller removes the directory they write in
        raise
    return out
