"""Sweeps on a Dask ``distributed`` cluster: each block a task, written by its worker.

Workers receive the config and the experiment's *reference* (:attr:`SweepConfig.reference`:
a registered name, ``package.module:ATTR``, or an absolute ``file.py:ATTR``), so an experiment
from a user's own file runs on a remote scheduler too; they must see the output directory (a
shared file system).  ``distributed`` is the optional extra ``rfpt_jax[dask]``.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rfpt_jax import compile_cache
from rfpt_jax import sweep as package  # the atlas on first use (rfpt_jax.lazy)
from rfpt_jax.sweep.config import SweepConfig, SweepConfigError, parse_config
from rfpt_jax.sweep.engine import batch_function
from rfpt_jax.sweep.geometry import blocks, check_chunk, padded_size
from rfpt_jax.sweep.identity import differences
from rfpt_jax.sweep.run import compute_block
from rfpt_jax.sweep.store import AtlasPlan, SweepPlan, finalize, prepare, sweep_directory
from rfpt_jax.usercode import traced

_WORKER_FUNCTIONS: dict[tuple[str, int], Callable] = {}
#: per worker, the compiled batch function of each (part, batch size)
#: a worker's persistent compilation cache, enabled at its first block that asks for it
_enable_worker_cache = functools.cache(compile_cache.enable_compilation_cache)


def _dask_task(
    source: Mapping[str, Any],
    reference: str,
    out: str,
    block: tuple[int, ...],
    sl,
    controller: str | None = None,
    points: np.ndarray | None = None,
    digest: str | None = None,
    settings: tuple[tuple[str, float | int], ...] = (),
    cache: bool = False,
) -> int:
    """One block on a Dask worker: compile once per worker process, compute, write region.

    The worker resolves the experiment by ``reference`` (a registered name, a module or an
    absolute file reference), never by a name only the client process knows.  ``controller``,
    ``points`` and ``settings``: the part of a composite sweep (:mod:`.atlas`,
    :meth:`SweepConfig.for_part`) the block belongs to.
    ``digest``: the sweep's identity as the client computed it (:meth:`SweepConfig.digest`);
    a worker that resolves another one (an edited file, another installed version) refuses
    the block with one line naming what differs, instead of writing a stranger's numbers.
    ``cache``: the client compiles with JAX's persistent compilation cache (``rfpt sweep``
    does), so the worker does too, in the directory its own environment names
    (:func:`rfpt_jax.compile_cache.cache_dir`): a second sweep's workers, and those of a local
    cluster after an in-process sweep of the same blocks, load the block's program instead of
    compiling it again.  Enabled before the worker's first compile; a worker whose JAX had
    compiled without it keeps compiling without it."""
    if cache:
        _enable_worker_cache()
    cfg = parse_config(source, reference=reference)
    if controller is not None:  # the part's identity: compared with the client's below
        cfg = cfg.for_part(controller, tuple(tuple(s) for s in settings))
    if digest is not None and cfg.digest() != digest:
        meta = Path(out) / "sweep.json"
        try:
            recorded = json.loads(meta.read_text()).get("identity")
        except (OSError, ValueError, AttributeError):
            recorded = None
        what = f" ({differences(recorded, cfg.identity)})" if recorded else ""
        raise SweepConfigError(
            f"a Dask worker resolves a different sweep than the client{what} for "
            f"{reference!r}; give every worker the same experiment and rfpt_jax"
        )
    shape = cfg.shape if points is None else (len(points),)
    plan = SweepPlan(cfg, Path(out), tuple(block), blocks(shape, block), points=points)
    if plan.done(sl):
        return 0
    size = padded_size(block, 1)
    key = (cfg.digest(), cfg.controller, size)  # the levels of a part share it
    if key not in _WORKER_FUNCTIONS:
        _WORKER_FUNCTIONS[key] = batch_function(cfg)
    with traced(f"sweep of {cfg.controller}"):  # (traced at the worker's first block)
        compute_block(plan, sl, _WORKER_FUNCTIONS[key], size)
    return math.prod(s.stop - s.start for s in sl)


def run_sweep_dask(
    cfg: SweepConfig,
    out: str | os.PathLike,
    client,
    *,
    chunk: int = 4096,
    progress: Callable[[int, int, float], None] | None = None,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> SweepPlan | AtlasPlan:
    """Run (or resume) a sweep with each block a task on a Dask ``distributed`` cluster.

    Every worker writes its own block's region of the shared zarr store (blocks are zarr
    chunks, so writes never overlap); the client only plans, waits and finalizes.  Workers
    must see ``out`` (a shared filesystem).  A composite config runs as parts
    (:func:`rfpt_jax.sweep.atlas.run_composite_dask`) and returns an :class:`AtlasPlan`.
    """
    if cfg.composite:
        return package.atlas.run_composite_dask(
            cfg, out, client, chunk=chunk, progress=progress, force=force, log=log
        )
    check_chunk(chunk, 1)
    with sweep_directory(out, force=force):
        return _run_dask(cfg, prepare(cfg, out, chunk, log=log), client, progress)


def check_reference(cfg: SweepConfig) -> None:
    """Dask workers resolve the experiment by its reference: refuse one without."""
    if cfg.reference is None:
        raise SweepConfigError(
            f"experiment {cfg.experiment!r} was registered in this process only; Dask workers "
            "need a reference they can import ('package.module:ATTR' or 'path/to/file.py:ATTR')"
        )


def _run_dask(cfg, plan, client, progress) -> SweepPlan:
    check_reference(cfg)
    from distributed import as_completed  # the optional extra rfpt_jax[dask]

    todo = list(plan.pending())
    t0 = time.perf_counter()
    composite = cfg.composite or "controllers" in cfg.source or cfg.part_settings
    part = cfg.controller if composite else None
    cache = jax.config.jax_compilation_cache_dir is not None
    futures = [
        client.submit(
            _dask_task,
            cfg.source,
            cfg.reference,
            str(plan.out),
            plan.block,
            sl,
            part,
            plan.points,
            cfg.digest(),
            cfg.part_settings,
            cache,
            pure=False,
        )  # fmt: skip
        for sl in todo
    ]
    points = 0
    for i, fut in enumerate(as_completed(futures)):
        points += fut.result()
        if progress is not None:
            done = len(plan.blocks) - len(todo) + i + 1
            progress(done, len(plan.blocks), time.perf_counter() - t0)
    wall = time.perf_counter() - t0
    n_cycles = int(round(cfg.horizon / cfg.dt_cycle))
    finalize(
        plan,
        {
            "wall_s": wall,
            "points_computed": points,
            "workers": len(client.scheduler_info()["workers"]),
            "trajectory_cycles_per_s": points * n_cycles / wall if wall > 0 else None,
        },
    )
    return plan
