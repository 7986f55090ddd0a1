"""Running a sweep in this process: every pending block of a plan (:mod:`.store`) computed by
the batch function (:mod:`.engine`) at the padded batch size (:mod:`.geometry`), written and
verified, then the plan finalized; :func:`run_sweep` is the local runner.

The config (experiment, controller, grid, tolerance) is :mod:`rfpt_jax.sweep.config`; the
result store ``DIR/results.zarr`` and its resume are :mod:`rfpt_jax.sweep.store`.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp

from rfpt_jax import sweep as package  # the atlas on first use (rfpt_jax.lazy)
from rfpt_jax.compile_cache import gc_paused
from rfpt_jax.config import DEFAULTS
from rfpt_jax.sweep.config import SweepConfig, load_config
from rfpt_jax.sweep.engine import batch_function, metrics_to_arrays
from rfpt_jax.sweep.geometry import check_chunk, padded_size
from rfpt_jax.sweep.store import (
    AtlasPlan,
    SweepPlan,
    finalize,
    prepare,
    sweep_directory,
    write_block,
)
from rfpt_jax.usercode import traced


def compute_block(plan: SweepPlan, sl: tuple[slice, ...], fn: Callable, size: int) -> None:

    cols = [jnp.asarray(c) for c in plan.columns(sl, size)]
    metrics, finals = jax.block_until_ready(fn(cols))
    exp = plan.cfg.exp
    arrays = metrics_to_arrays(metrics, plan.cfg, exp.error_names, finals)
    write_block(plan, sl, arrays)


def run_sweep(
    cfg: SweepConfig | str | os.PathLike,
    out: str | os.PathLike,
    *,
    chunk: int = DEFAULTS["sweep.chunk"],
    devices: Sequence[Any] | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> SweepPlan | AtlasPlan:
    """Run (or resume) a sweep in this process; returns the plan (``plan.store`` is the result):
    a composite config (several controllers, refinement, setting axes) runs as parts
    (:func:`rfpt_jax.sweep.atlas.run_composite`) and returns an :class:`AtlasPlan`.

    ``devices``: shard each batch over these (default: one device).  ``progress(done, total,
    seconds)`` is called after every block; ``log(line)`` gets warnings (blocks recomputed).
    ``force``: discard whatever ``out`` holds first.  ``cfg`` is a :class:`SweepConfig` or the
    path of a sweep config file.

    Shapes: the result ``plan.store`` holds one dimension per grid axis (named as in the
    config), every metric of shape ``grid shape``.
    """
    if not isinstance(cfg, SweepConfig):
        cfg = load_config(cfg)
    if cfg.composite:  # parts (the atlas imports xarray, which a plain sweep does not need)
        return package.atlas.run_composite(
            cfg, out, chunk=chunk, devices=devices, progress=progress, force=force, log=log
        )
    n_dev = 1 if devices is None else len(devices)
    check_chunk(chunk, n_dev)
    with sweep_directory(out, force=force):
        return _run_local(cfg, prepare(cfg, out, chunk, log=log), devices, progress)


def _run_local(cfg, plan, devices, progress, compiled: dict | None = None) -> SweepPlan:
    """Compute ``plan``'s pending blocks in this process and finalize it.  ``compiled``: a
    cache of compiled batch functions by (config, controller, batch size), shared by the
    parts of a composite sweep so that levels with the same block size compile once."""
    n_dev = 1 if devices is None else len(devices)
    size = padded_size(plan.block, n_dev)
    todo = list(plan.pending())
    if todo:
        cols = [jnp.asarray(c) for c in plan.columns(todo[0], size)]
    t0 = time.perf_counter()  # compile_s: tracing, lowering and XLA (or the persistent cache)
    key = (cfg.digest(), cfg.controller, size)
    fn = batch_function(cfg, devices)
    compile_s = 0.0
    if todo and compiled is not None and key in compiled:
        fn = compiled[key]
    elif todo:
        with gc_paused(), traced(f"sweep of {cfg.controller}"):
            fn = fn.lower(cols).compile()
        compile_s = time.perf_counter() - t0
        if compiled is not None:
            compiled[key] = fn
    t1 = time.perf_counter()
    for i, sl in enumerate(todo):
        compute_block(plan, sl, fn, size)
        if progress is not None:
            progress(
                len(plan.blocks) - len(todo) + i + 1, len(plan.blocks), time.perf_counter() - t1
            )
    run_s = time.perf_counter() - t1
    n_cycles = int(round(cfg.horizon / cfg.dt_cycle))
    points = sum(math.prod(s.stop - s.start for s in sl) for sl in todo)
    finalize(
        plan,
        {
            "compile_s": compile_s,
            "run_s": run_s,
            "points_computed": points,
            "devices": n_dev,
            "trajectory_cycles_per_s": points * n_cycles / run_s if run_s > 0 else None,
        },
    )
    return plan
