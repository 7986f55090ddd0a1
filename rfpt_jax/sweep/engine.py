"""The batch a sweep computes: ``jit(vmap(simulate))`` of one block's points (sharded over the
local devices when there are several), and its metrics as the store's arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from rfpt_jax.experiments.base import run_loop
from rfpt_jax.loop import window_rms
from rfpt_jax.params import as_arrays, replace_leaf
from rfpt_jax.stability import classify_metrics
from rfpt_jax.sweep.config import MISMATCH, SweepConfig
from rfpt_jax.sweep.mismatch import apply_mismatch
from rfpt_jax.sweep.theory import linearized
from rfpt_jax.sweep.uncertainty import SAMPLE

#: the in-loop metrics a sweep stores (``metrics_to_arrays``); the tune's penalties are not
SWEEP_METRICS = frozenset(
    {
        "max_abs",
        "max_abs_dG",
        "noncontractive",
        "max_rho_dG",
        "rho_noncontractive",
        "chatter",
        "gap_final",
        "max_abs_u",
    }
)


def batch_function(
    cfg: SweepConfig, devices: Sequence[Any] | None = None, *, split_state: bool = True
) -> Callable:
    """``f(columns) -> (Metrics, {name: array})`` for a batch (columns: one array per axis).

    ``split_state`` (default) runs the engine's per-component layout (:func:`rfpt_jax.simulate`):
    under a wide batch every component is a contiguous array, and a plant's
    ``exogenous_states`` (a master) are integrated once per batch: 1.6-2.2x faster than the
    vector layout on ch. 6 (256-4096 points).  The two agree to rounding, not to the bit
    (XLA:CPU forms FMAs as its fusion allows); on the README's ch. 6 G2 sweep 2 of 450 points
    change class, each a point whose class the vector layout itself changes when the initial
    state moves by one ulp (``tests/test_sweep.py``).  ``split_state=False`` gives the vector
    layout, bit-identical to the sweeps before issue 14.  Either layout is bit-identical
    across batch widths that are multiples of :data:`LANES` points per device (what
    :func:`padded_size` gives) and across device counts.

    The dict holds the experiment's ``final_metrics`` of each point's final state (e.g. the
    stopping distance of ch. 12), empty when it has none, and with ``cfg.theory`` the
    linearized estimate's ``theory_max_abs_dG`` (a second run of the same loop whose ``dG`` is
    the estimate, :func:`rfpt_jax.sweep.theory.linearized`).  Compiled once per batch shape;
    with several devices the batch axis is sharded.

    An axis with ``path = None`` (``rfpt.*`` of a controller without a transform) is not
    applied; the ``sample`` axis of ``[uncertainty]`` (:mod:`rfpt_jax.sweep.uncertainty`)
    sets each sampled path to the sample's draw, after the grid's axes; ``mismatch`` is
    applied last (:mod:`rfpt_jax.sweep.mismatch`), so it moves the model relative to the
    sampled plant.
    """

    exp = cfg.exp
    controller = exp.controllers[cfg.controller]()
    theory = linearized(exp, cfg.controller, controller) if cfg.theory else None
    base = as_arrays(exp.params)
    paths = [a.path for a in cfg.axes]
    n_cycles = int(round(cfg.horizon / cfg.dt_cycle))
    unc = cfg.uncertainty
    draws = None if unc is None else jnp.asarray(unc.draws, dtype=float)  # (samples, paths)

    def loop(ctl, p, metrics):
        return run_loop(
            exp,
            ctl,
            p,
            dt_cycle=cfg.dt_cycle,
            n_cycles=n_cycles,
            substeps=cfg.substeps,
            window=cfg.window,
            metrics=metrics,
            split_state=split_state,
            nan_safe_vjp=False,  # a sweep never differentiates: ~0.15 s less tracing
            split_window=True,  # no window metrics before the window (docs/engine.md)
        )

    def one(values):
        p = base
        mismatch = sample = None
        for path, v in zip(paths, values, strict=True):
            if path == MISMATCH:
                mismatch = v
            elif path == SAMPLE:
                sample = v
            elif path is not None:
                p = replace_leaf(p, path, v)
        if sample is not None:  # common random numbers: sample j is row j at every point
            row = draws[jnp.asarray(sample).astype(jnp.int32)]
            for j, path in enumerate(unc.paths):
                p = replace_leaf(p, path, row[j])
        if mismatch is not None:
            p = apply_mismatch(p, cfg.mismatch_pairs, mismatch)
        res = loop(controller, p, SWEEP_METRICS)
        finals = {} if exp.final_metrics is None else dict(exp.final_metrics(res.final_state, p))
        if cfg.theory:
            finals["theory_max_abs_dG"] = (
                jnp.asarray(jnp.nan)
                if theory is None
                else loop(theory, p, {"max_abs_dG"}).metrics.max_abs_dG
            )
        return res.metrics, finals

    batched = jax.vmap(one)
    if devices is not None and len(devices) > 1:
        mesh = Mesh(np.asarray(devices), ("points",))
        sharding = NamedSharding(mesh, PartitionSpec("points"))
        return jax.jit(batched, in_shardings=(sharding,))
    return jax.jit(batched)


def metrics_to_arrays(
    m, cfg: SweepConfig, error_names: Sequence[str], finals: Mapping[str, Any] | None = None
) -> dict[str, np.ndarray]:
    """Metric arrays of a batch (numpy, flat), the experiment's final-state metrics and the
    stability class.  Computed in numpy: ``Metrics.rms`` in ``jax.numpy`` would compile a
    handful of small XLA kernels on a sweep's first block (about 0.3 s on 2 cores).

    The RMS follows :attr:`rfpt_jax.loop.Metrics.rms`: ``inf`` for a point that diverged
    (before or inside the window), ``NaN`` for one without window samples; the class is
    decided on the largest RMS of ``cfg.class_errors``."""
    m = type(m)(*(np.asarray(v) for v in m))
    count = m.count
    has = count > 0
    rms = window_rms(m.sum_sq, count, m.diverged, xp=np)
    mx = np.where(has[:, None], m.max_abs, np.nan)
    out: dict[str, np.ndarray] = {}
    for i, en in enumerate(error_names):
        out[f"rms_{en}"] = rms[:, i]
        out[f"max_abs_{en}"] = mx[:, i]
    safe = np.maximum(count, 1)
    out["diverged"] = m.diverged
    out["diverged_at"] = np.where(m.diverged, m.diverged_at, np.nan)
    out["solver_failed"] = m.solver_failures > 0
    out["max_abs_dG"] = m.max_abs_dG
    out["contractive"] = np.nan_to_num(m.max_abs_dG, nan=np.inf) < 1.0
    out["noncontractive_fraction"] = np.where(has, m.noncontractive / safe, np.nan)
    out["max_rho_dG"] = m.max_rho_dG
    out["rho_contractive"] = np.nan_to_num(m.max_rho_dG, nan=np.inf) < 1.0
    out["rho_noncontractive_fraction"] = np.where(has, m.rho_noncontractive / safe, np.nan)
    out["chatter_fraction"] = np.where(has, m.chatter / safe, np.nan)
    out["gap_final"] = m.gap_final
    out["max_abs_u"] = np.where(has, m.max_abs_u, np.nan)
    for name, v in (finals or {}).items():
        out[name] = np.asarray(v, dtype=float)
    if "theory_max_abs_dG" in out:
        out["theory_contractive"] = np.nan_to_num(out["theory_max_abs_dG"], nan=np.inf) < 1.0
    chosen = cfg.class_errors or tuple(error_names)
    out["stability"] = classify_metrics(m, rms, error_names, chosen, tolerance=cfg.tolerance)
    return out


def block_columns(
    cfg: SweepConfig, sl: tuple[slice, ...], size: int, points: np.ndarray | None = None
) -> list[np.ndarray]:
    """Flat per-axis values of a block's points in C order, padded to ``size`` points.

    ``points``: the plan's list of flat grid indices (a refinement level, :mod:`.refine`);
    then ``sl`` is a slice of that list."""
    if points is None:
        mesh = np.meshgrid(*[a.values[s] for a, s in zip(cfg.axes, sl, strict=True)], indexing="ij")
        cols = [g.ravel() for g in mesh]
    else:
        index = np.unravel_index(points[sl[0]], cfg.shape)
        cols = [a.values[i] for a, i in zip(cfg.axes, index, strict=True)]
    pad = size - cols[0].size
    return [np.concatenate([c, np.repeat(c[-1:], pad)]) for c in cols]
