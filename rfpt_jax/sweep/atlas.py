"""Sweeps made of parts (issue #16): one per controller (``controllers = [...]``) and, within
each, one per refinement level (``[refine]``), assembled into ``DIR/results.zarr``.

Every part is an ordinary plan of :mod:`rfpt_jax.sweep.store` in its own directory under
``DIR/parts/<controller>/`` (a dense grid) or ``DIR/parts/<controller>/levels/L<k>/`` (the new
points of refinement level ``k``, a one-dimensional ``point`` store): its blocks run locally,
sharded, or as Dask tasks, and are written, read back, marked and verified on resume exactly
as a plain sweep's.  A level's points follow from the levels before it
(:mod:`rfpt_jax.sweep.refine`), so a resumed sweep derives them again from the verified data;
a level directory whose recorded points differ is derived state and is rebuilt.

``DIR/results.zarr`` is assembled from the parts after every run (it is derived, cheap, and
removed while parts are pending): the finest grid, a ``controller`` dimension (last) when
several are swept, a boolean ``computed`` for refined sweeps, and in ``attrs`` the config,
``complete``, the summed ``timings``, ``computed_fraction`` and, with ``theory = true``, the
band's shares (:func:`rfpt_jax.sweep.theory.band_shares`).  A config without ``controllers``
and ``[refine]`` runs exactly as before (:func:`rfpt_jax.sweep.run.run_sweep`).

Under ``[uncertainty]`` (issue #27, ``docs/uncertainty.md``) every part runs on the same
draws: a dense part's ``samples.zarr`` is reduced into its own ``results.zarr``; a refined
part's levels compute every sample of their new grid points and split cells on the corners'
``p_converged`` (:func:`rfpt_jax.sweep.refine.split_cells_p`).  The assembled reduction is
marked as a whole in ``DIR/results_done.json`` (:func:`rfpt_jax.sweep.markers.store_record`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from rfpt_jax.config import DEFAULTS
from rfpt_jax.outputs import write_json
from rfpt_jax.resources import available_memory, human_bytes
from rfpt_jax.stability import CLASSES
from rfpt_jax.sweep import geometry, markers, refine, run, scaleout, store
from rfpt_jax.sweep.config import (
    CONTROLLER_DIM,
    SweepConfig,
    SweepConfigError,
    setting_value,
)
from rfpt_jax.sweep.dims import SAMPLE, SETTING_AXES
from rfpt_jax.sweep.reduction import summarize
from rfpt_jax.sweep.store import AtlasPlan
from rfpt_jax.sweep.theory import band_shares
from rfpt_jax.sweep.uncertainty import wilson

PARTS = "parts"
LEVELS = "levels"

#: the assembly of ``DIR/results.zarr`` holds every variable on the finest grid about this many
#: times at once (the levels' values, their gathered copy, the store's encoding), plus
#: :data:`ASSEMBLY_INDEX_BYTES` a point of indices
ASSEMBLY_COPIES = 3
ASSEMBLY_INDEX_BYTES = 16
#: a composite sweep whose assembly would need more than this share of the available memory
#: is refused before it starts (the compiled loop and the levels' data need the rest)
MEMORY_SHARE = 0.5
#: bytes a point of the ``stability`` class takes (``<U17``)
_CLASS_BYTES = 4 * 17

#: ``runner(cfg, plan)`` computes a prepared plan's pending blocks and finalizes it
Runner = Callable[[SweepConfig, store.SweepPlan], Any]


def run_composite(
    cfg: SweepConfig,
    out: str | os.PathLike,
    *,
    chunk: int = DEFAULTS["sweep.chunk"],
    devices: Sequence[Any] | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> AtlasPlan:
    """A composite config (several controllers, refinement, setting axes) as parts, run in
    this process (:func:`rfpt_jax.sweep.run.run_sweep` hands it here)."""
    geometry.check_chunk(chunk, 1 if devices is None else len(devices))
    check_assembly(cfg)
    compiled: dict = {}  # levels of one block size compile once
    with store.sweep_directory(out, force=force):
        return run_parts(
            cfg,
            Path(out),
            chunk,
            lambda c, plan: run._run_local(c, plan, devices, progress, compiled),
            log,
        )


def run_composite_dask(
    cfg: SweepConfig,
    out: str | os.PathLike,
    client,
    *,
    chunk: int = DEFAULTS["sweep.chunk"],
    progress: Callable[[int, int, float], None] | None = None,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> store.SweepPlan | AtlasPlan:
    """A composite config's parts (as in :func:`run_composite`) with each level's blocks as
    Dask tasks (:func:`rfpt_jax.sweep.scaleout.run_sweep_dask` hands it here)."""
    geometry.check_chunk(chunk, 1)
    check_assembly(cfg)
    scaleout.check_reference(cfg)
    with store.sweep_directory(out, force=force):
        return run_parts(
            cfg,
            Path(out),
            chunk,
            lambda c, plan: scaleout._run_dask(c, plan, client, progress),
            log,
        )


def assembly_bytes(cfg: SweepConfig) -> int:
    """Bytes the assembly of a composite sweep's ``results.zarr`` holds in memory: every
    variable (and ``computed``) on the finest grid (``cfg.size`` points, refined axes at their
    finest spacing) for every controller, :data:`ASSEMBLY_COPIES` times, plus indices."""
    per_point = 1  # computed
    for v in store._result_vars(cfg):
        per_point += 1 if markers.is_bool_var(v) else _CLASS_BYTES if v == "stability" else 8
    n = len(cfg.controllers or (cfg.controller,))
    return cfg.size * n * (ASSEMBLY_COPIES * per_point + ASSEMBLY_INDEX_BYTES)


def check_assembly(cfg: SweepConfig) -> None:
    """Refuse, before anything is computed or written, a composite sweep whose assembly cannot
    fit in memory (the check of ``--chunk`` for a block,
    :func:`rfpt_jax.sweep.geometry.check_chunk`, made for the finest grid); the message names
    both sizes and what shrinks them."""
    need, avail = assembly_bytes(cfg), available_memory()
    if avail is None or need <= MEMORY_SHARE * avail:
        return
    n = len(cfg.controllers or (cfg.controller,))
    grid = " x ".join(str(len(a.values)) for a in cfg.axes)
    levels = "" if cfg.refine is None else f" ({cfg.refine.levels} refine levels)"
    raise SweepConfigError(
        f"the finest grid {grid}{levels} has {cfg.size} points"
        + (f" for each of {n} controllers" if n > 1 else "")
        + f"; assembling results.zarr would hold about {human_bytes(need)} in memory, more than "
        f"half of the {human_bytes(avail)} available; use fewer refine.levels or a smaller grid"
    )


def _claim(cfg: SweepConfig, out: Path, chunk: int) -> None:
    """``DIR/sweep.json``: the composite sweep's identity (as a plain sweep's)."""
    meta_path = out / "sweep.json"
    meta = {"digest": cfg.digest(), "chunk": chunk, "parts": True, "config": cfg.source,
            "identity": cfg.identity, "variables": assembled_vars(cfg)}  # fmt: skip
    old = store.read_sweep_meta(out, meta["digest"], cfg.identity)
    if old is not None:
        if old.get("chunk") != chunk:
            raise SweepConfigError(
                f"--out {str(out)!r} was started with --chunk {old.get('chunk')}; resume it "
                "with the same --chunk"
            )
    else:
        for leftover in (out / "results.zarr", out / store.MARKS, out / PARTS):
            store._remove(leftover)
        write_json(meta_path, meta)


def run_parts(
    cfg: SweepConfig, out: Path, chunk: int, runner: Runner, log: Callable[[str], None] | None
) -> AtlasPlan:
    """Run (or resume) every part of ``cfg`` in ``out`` (held by
    :func:`rfpt_jax.sweep.store.sweep_directory`) and assemble ``out/results.zarr``."""
    log = log or (lambda line: None)
    _claim(cfg, out, chunk)
    for derived in (out / "results.zarr", out / store.MARKS, store.summary_mark(out)):
        store._remove(derived)  # from the parts; rebuilt below
    names = cfg.controllers or (cfg.controller,)
    parts, timings = [], {}
    for controller, settings in cfg.parts():
        name = part_name(controller, settings)
        ds, t = _run_controller(cfg.for_part(controller, settings), out / PARTS / name, chunk,
                                runner, log)  # fmt: skip
        parts.append(ds)
        timings[name] = t
    unc = cfg.uncertainty
    ds = _assemble(cfg, parts, names)
    ds.attrs = _attrs(cfg, ds, names, timings)
    store.write_store(ds, out / "results.zarr")
    _mark_assembly(cfg, out)
    return AtlasPlan(cfg, out, _counts(ds, unc))


def _counts(ds: xr.Dataset, unc) -> dict[str, int]:
    """Closed loops per class: points of the grid, or grid points x samples of a reduced
    ``[uncertainty]`` result (``p_<class> x N``)."""
    if unc is None or "stability" in ds:
        classes, counts = np.unique(ds.stability.values, return_counts=True)
        return {str(c): int(n) for c, n in zip(classes, counts, strict=True)}
    out = {}
    for c in CLASSES:
        n = int(np.rint(ds[f"p_{c}"].values * unc.samples).sum())
        if n:
            out[c] = n
    return out


def part_name(controller: str, settings: tuple[tuple[str, float | int], ...]) -> str:
    """The directory name of a part under ``DIR/parts/``: the controller, then each setting
    (``C6,sim.dt_cycle=0.002``)."""
    return controller + "".join(f",{path}={value!r}" for path, value in settings)


def _assemble(cfg: SweepConfig, parts: list[xr.Dataset], names: Sequence[str]) -> xr.Dataset:
    """The parts (in the order of :meth:`SweepConfig.parts`) as one dataset: each setting
    axis a dimension where the config's ``[grid]`` has it (its coordinate in the setting's
    units), the ``controller`` dimension last where several are swept (a kept ``sample``
    dimension of reduced ``[uncertainty]`` parts before it)."""
    setting_axes = cfg.setting_axes
    if not setting_axes and not cfg.controllers:
        return parts[0]
    unc = cfg.uncertainty
    if unc is not None:  # reduced parts: the same draws (coordinates), n_samples scalar
        parts = [p.drop_vars("n_samples") for p in parts]
    dims = [CONTROLLER_DIM] if cfg.controllers else []
    dims += [a.name for a in setting_axes]
    shape = [len(names)] if cfg.controllers else []
    shape += [len(a.values) for a in setting_axes]
    nested: Any = parts
    for n in reversed(shape[1:]):  # the flat C-order list as nested lists of that shape
        nested = [nested[i : i + n] for i in range(0, len(nested), n)]
    ds = xr.combine_nested(nested, concat_dim=dims, coords="minimal", compat="override")
    coords: dict[str, Any] = {CONTROLLER_DIM: list(names)} if cfg.controllers else {}
    for a in setting_axes:
        values = [setting_value(a.path, v) for v in a.values]
        coords[a.name] = (a.name, values, {"path": a.path, "units": SETTING_AXES[a.path][1]})
    ds = ds.assign_coords(coords)
    last = [CONTROLLER_DIM] if cfg.controllers else []
    grid = [a.name for a in cfg.grid_axes]
    ds = ds.transpose(*grid, ..., *last)  # the config's axis order, sample, controller last
    if unc is not None:
        ds["n_samples"] = unc.samples
    return ds


def assembled_vars(cfg: SweepConfig) -> list[str]:
    """The variables of the assembled ``results.zarr`` in the order its marker hashes them
    (recorded in ``DIR/sweep.json``)."""
    return store._result_vars(cfg) + (["computed"] if cfg.refine is not None else [])


def _mark_assembly(cfg: SweepConfig, out: Path) -> None:
    """``DIR/blocks_done/0_0…``: one done-marker for the whole assembled ``results.zarr``,
    recorded from the store as read back, so ``rfpt report`` verifies the assembly as it does
    a plain sweep's blocks (:mod:`rfpt_jax.sweep.markers`)."""
    group = store._open_group(out / "results.zarr")
    if cfg.uncertainty is not None:  # a reduced result: every array, as a plain one's
        write_json(store.summary_mark(out), markers.store_record(group))
        return
    names = assembled_vars(cfg)
    whole = tuple(slice(0, n) for n in group[names[0]].shape)
    (out / store.MARKS).mkdir(exist_ok=True)
    record = markers.block_record(markers.read_block(group, names, whole))
    write_json(markers.mark_path(out / store.MARKS, whole), record)


def _attrs(cfg: SweepConfig, ds, names, timings: dict[str, Any]) -> dict[str, Any]:
    total: dict[str, Any] = {"points_computed": 0, "run_s": 0.0, "compile_s": 0.0, "parts": {}}
    for name, t in timings.items():
        total["parts"][name] = t
        for level in t["levels"]:
            total["points_computed"] += int(level.get("points_computed", 0))
            total["run_s"] += float(level.get("run_s", level.get("wall_s", 0.0)) or 0.0)
            total["compile_s"] += float(level.get("compile_s", 0.0) or 0.0)
    attrs: dict[str, Any] = {
        "complete": True,
        **store.store_attrs(cfg, ", ".join(names)),
        "controllers": list(names),
        "timings": json.dumps(total),
    }
    for a in cfg.setting_axes:  # a swept setting: its values, not the unused default
        attrs[SETTING_AXES[a.path][0]] = [setting_value(a.path, v) for v in a.values]
    if "computed" in ds:
        attrs["refine_levels"] = cfg.refine.levels
        attrs["refine_threshold"] = cfg.refine.threshold
        attrs["computed_fraction"] = float(ds.computed.values.mean())
    if cfg.uncertainty is not None:
        attrs["samples"] = cfg.uncertainty.samples
        attrs["seed"] = cfg.uncertainty.seed
        attrs["level"] = cfg.uncertainty.level
        attrs["uncertainty"] = json.dumps(cfg.source["uncertainty"], default=str)
        attrs["sampled_paths"] = list(cfg.uncertainty.paths)
    elif cfg.theory:  # (an [uncertainty] part's samples.zarr holds its own shares)
        per = {}
        for name in names:
            sub = ds.sel({CONTROLLER_DIM: name}) if cfg.controllers else ds
            per[name] = band_shares(sub.stability.values, sub.theory_contractive.values)
        attrs["theory"] = json.dumps(per)
    return attrs


def _level_timings(plan: store.SweepPlan, points: int) -> dict[str, Any]:
    t = json.loads(store.read_attrs(plan).get("timings", "{}"))
    t["points"] = points
    return t


def _run_controller(
    cfg: SweepConfig, out: Path, chunk: int, runner: Runner, log: Callable[[str], None]
) -> tuple[xr.Dataset, dict[str, Any]]:
    """One controller's part: a dense plan, or the refinement levels; its dataset on the
    finest grid and its timings (one entry per level)."""
    out.mkdir(parents=True, exist_ok=True)
    if cfg.refine is None:
        plan = store.prepare(cfg, out, chunk, log=log)
        runner(cfg, plan)
        ds = xr.open_zarr(plan.result).load()  # under [uncertainty]: the part's reduction
        return ds, {"levels": [_level_timings(plan, cfg.size)]}
    return _run_levels(cfg, out, chunk, runner, log)


def _run_levels(cfg, out, chunk, runner, log):
    """The refinement levels of one controller (:mod:`.refine`) and its dataset on the finest
    grid.  Under ``[uncertainty]`` a level computes every sample of its grid points, a cell
    splits on its corners' ``p_converged`` (:func:`rfpt_jax.sweep.refine.split_cells_p`) and
    the result is the reduction of the filled per-sample grid."""
    unc = cfg.uncertainty
    n = 1 if unc is None else unc.samples  # closed loops per grid point
    shape = cfg.shape if unc is None else cfg.shape[:-1]  # the refined grid
    levels = cfg.refine.levels
    names = store._result_vars(cfg)
    flat: dict[str, np.ndarray] = {}  # (grid points, n) of every variable
    known = np.zeros(shape, dtype=bool)
    primary = next(v for v in names if v.startswith("rms_"))
    splits: list[np.ndarray] = []
    timings: list[dict[str, Any]] = []
    points = refine.base_points(shape, levels)
    # blocks of at most the base level's size: levels at least that large share its batch
    # shape, so in one process they compile once
    chunk = min(chunk, int(points.size) * n)
    active = None
    for level in range(levels + 1):
        if level > 0:
            step = refine.level_step(levels, level)
            if active is None:
                cells = ((shape[0] - 1) // step, (shape[1] - 1) // step, *shape[2:])
                active = np.ones(cells, dtype=bool)
            if unc is None:
                stab = flat["stability"].reshape(shape)
                with np.errstate(divide="ignore", invalid="ignore"):
                    lrms = np.log10(flat[primary].reshape(shape))
                split = refine.split_cells(stab, lrms, active, step, cfg.refine.threshold)
            else:
                k = (flat["stability"] == "converged").sum(axis=1).reshape(shape)
                lo, hi = wilson(k, n)
                split = refine.split_cells_p(k / n, lo, hi, active, step, unc.level)
            splits.append(split)
            points = refine.new_points(split, step, known)
            active = refine.children(split)
            if points.size == 0:
                break
        # the engine's flat indices into cfg.shape: every sample of every new grid point
        engine = (points[:, None] * n + np.arange(n)[None, :]).ravel()
        d = out / LEVELS / f"L{level}"
        _discard_stale(d, store.plan_digest(cfg, engine), log)
        plan = store.prepare(cfg, d, chunk, log=log, points=engine)
        runner(cfg, plan)
        data = store.read_block(store._open_group(plan.store), names, (slice(None),))
        for v in names:
            if v not in flat:
                fill = False if markers.is_bool_var(v) else ("" if v == "stability" else np.nan)
                dtype = data[v].dtype
                flat[v] = np.full((math.prod(shape), n), fill, dtype=dtype)
            flat[v][points] = data[v].reshape(len(points), n)
        known.flat[points] = True
        timings.append(_level_timings(plan, int(engine.size)))
    src = refine.fill_source(shape, levels, splits, known)
    dims = [a.name for a in cfg.grid_axes]
    coords = {a.name: (a.name, a.values, {"path": a.path or ""}) for a in cfg.grid_axes}
    if unc is None:
        data_vars = {v: (dims, flat[v][src, 0]) for v in names}
        data_vars["computed"] = (dims, known)
        return xr.Dataset(data_vars, coords=coords), {"levels": timings}
    coords[SAMPLE] = (SAMPLE, np.arange(n), {"path": SAMPLE})
    samples = xr.Dataset({v: ([*dims, SAMPLE], flat[v][src]) for v in names}, coords=coords)
    ds = summarize(samples, unc, cfg.exp.error_names)
    ds["computed"] = (dims, known)
    return ds, {"levels": timings}


def _discard_stale(directory: Path, digest: str, log: Callable[[str], None]) -> None:
    """A level directory that computed other points (earlier levels changed) is rebuilt."""
    meta = directory / "sweep.json"
    if not meta.exists():
        return
    try:
        same = json.loads(meta.read_text()).get("digest") == digest
    except (ValueError, OSError, AttributeError):
        same = False
    if not same:
        log(f"{str(directory)!r} was derived from other data: recomputing that level")
        shutil.rmtree(directory)
