"""A sweep's verified zarr store: the output directory and its lock, ``sweep.json`` (the
sweep's identity), the store's layout and attributes, and every block written, read back,
marked and verified on resume.

Result: ``DIR/results.zarr``, an ``xarray.Dataset`` with one dimension per axis (named by
its path as written in the config), the in-loop metrics as data variables, ``stability`` (see
:mod:`rfpt_jax.stability`) as a string variable, and config, identity, versions, git revision
and timings in ``attrs`` (``attrs["complete"]`` is true only when every block is in).  Under
``[uncertainty]`` the blocks fill ``DIR/samples.zarr`` (the grid, then ``sample``) and the
complete sweep is reduced into ``DIR/results.zarr``
(:func:`rfpt_jax.sweep.reduction.write_summary`, loaded on first use: with the composite sweeps
of :mod:`rfpt_jax.sweep.atlas` the only parts of a sweep that import xarray).
"""

from __future__ import annotations

import asyncio
import errno
import fcntl
import hashlib
import json
import math
import os
import platform
import shutil
import subprocess
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zarr
import zarr.api.asynchronous as zarr_async
from zarr.core.sync import sync as zarr_sync

from rfpt_jax import sweep as package  # the reduction on first use (rfpt_jax.lazy)
from rfpt_jax.outputs import MARKER, check_target, marker_command, write_json, write_marker
from rfpt_jax.sweep import identity as sweep_identity
from rfpt_jax.sweep.arrays import create_store
from rfpt_jax.sweep.config import SweepConfig, SweepConfigError
from rfpt_jax.sweep.dims import SAMPLE
from rfpt_jax.sweep.engine import block_columns
from rfpt_jax.sweep.geometry import block_id, block_shape, blocks
from rfpt_jax.sweep.markers import MARKS as MARKS
from rfpt_jax.sweep.markers import (
    SUMMARY_MARK,
    is_bool_var,
    mark_path,
    var_names,
    verify_block,
)
from rfpt_jax.sweep.markers import block_record as block_record
from rfpt_jax.sweep.markers import read_block as read_block  # .atlas reads a level with it
from rfpt_jax.sweep.theory import store_band_shares

if TYPE_CHECKING:
    import xarray as xr

#: the dimension of a plan over a list of points (a refinement level)
POINT_DIM = "point"


def _layout(
    cfg: SweepConfig, points: np.ndarray | None = None
) -> tuple[dict[str, tuple], dict[str, tuple]]:
    """The result's layout for :func:`rfpt_jax.sweep.arrays.create_store`: its coordinates
    and its variables (dims, dtype, fill), so setup writes the coordinates and the metadata
    only and its memory does not grow with the grid (the zarr chunks are the blocks); unwritten
    chunks read as the fill values (NaN, False, "").  With ``points`` (flat grid indices) the
    layout is one ``point`` dimension with the indices as its ``index`` coordinate."""

    if points is None:
        dims = [a.name for a in cfg.axes]
        coords: dict[str, tuple] = {
            a.name: (a.name, a.values, {"path": a.path or ""}) for a in cfg.axes
        }
        if cfg.uncertainty is not None:  # the draws, beside the sample index
            coords[SAMPLE] = (SAMPLE, np.arange(cfg.uncertainty.samples), {"path": SAMPLE})
            for j, path in enumerate(cfg.uncertainty.paths):
                coords[path] = (SAMPLE, cfg.uncertainty.draws[:, j])
    else:
        dims = [POINT_DIM]
        coords = {"index": (POINT_DIM, np.asarray(points, dtype=np.int64))}
    variables = {}
    for v in _result_vars(cfg):
        if is_bool_var(v):
            variables[v] = (dims, np.dtype(bool), None)
        elif v == "stability":
            variables[v] = (dims, np.dtype("<U17"), None)
        else:
            variables[v] = (dims, np.dtype(float), np.nan)
    return coords, variables


def provenance() -> dict[str, Any]:
    versions = {}
    for pkg in ("rfpt_jax", "jax", "jaxlib", "diffrax", "equinox", "numpy", "xarray", "zarr"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return {
        "versions": versions,
        "git_revision": rev or "unknown",
        "python": platform.python_version(),
    }


def store_attrs(cfg: SweepConfig, controller: str) -> dict[str, Any]:
    """What a result store's attributes say of the sweep that wrote it (and the software)."""
    return {
        "experiment": cfg.experiment,
        "reference": cfg.reference or "",
        "controller": controller,
        "config": json.dumps(cfg.source, default=str),
        "tolerance": cfg.tolerance,
        "class_errors": list(cfg.class_errors or cfg.exp.classified_on),
        "window": list(cfg.window),
        "horizon": cfg.horizon,
        "dt_cycle": cfg.dt_cycle,
        "identity": json.dumps(cfg.identity, sort_keys=True),
        "identity_digest": cfg.digest(),
        **provenance(),
    }


def _remove_store_temporaries(store: Path) -> None:
    """Half-built copies of ``store`` left by an interrupted build (the caller holds the
    sweep's lock, so none of them is being written)."""
    for stale in store.parent.glob(f"{store.name}.tmp-*"):
        _remove(stale)


def write_store(ds: xr.Dataset, store: Path, **to_zarr: Any) -> None:
    """Write ``ds`` as the zarr store ``store`` through a temporary beside it and one rename,
    so a reader never sees a half-written store (zarr format 2: fixed-width strings and
    consolidated metadata are part of its spec)."""
    with _built(store) as tmp:
        ds.to_zarr(tmp, mode="w", consolidated=True, zarr_format=2, **to_zarr)


@contextmanager
def _built(store: Path) -> Iterator[Path]:
    """A temporary beside ``store`` to build it in (half-built ones of an interrupted build
    removed first), renamed to ``store`` in one step when the block ends without an error."""
    _remove_store_temporaries(store)
    tmp = store.parent / f"{store.name}.tmp-{os.getpid()}"
    yield tmp
    os.replace(tmp, store)


#: the lock file inside a sweep's ``--out`` (its done-markers: :data:`MARKS`)
LOCK = ".lock"


@dataclass
class SweepPlan:
    cfg: SweepConfig
    out: Path
    block: tuple[int, ...]
    blocks: list[tuple[slice, ...]]
    _arrays: dict[str, Any] | None = field(default=None, repr=False, compare=False)
    #: flat indices into ``cfg.shape`` of the points this plan computes (a refinement level),
    #: or ``None`` for the whole grid
    points: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def shape(self) -> tuple[int, ...]:
        """The store's shape: the grid's, or ``(number of points,)``."""
        return self.cfg.shape if self.points is None else (len(self.points),)

    def columns(self, sl: tuple[slice, ...], size: int) -> list[np.ndarray]:
        """The block's per-axis values, padded to ``size`` (:func:`block_columns`)."""
        return block_columns(self.cfg, sl, size, self.points)

    @property
    def store(self) -> Path:
        """The engine's store: ``results.zarr``, or ``samples.zarr`` (one value per grid point
        and sample) under ``[uncertainty]``, reduced into :attr:`result` when complete."""
        return self.out / ("results.zarr" if self.cfg.uncertainty is None else "samples.zarr")

    @property
    def result(self) -> Path:
        """What the sweep's user reads: ``DIR/results.zarr``."""
        return self.out / "results.zarr"

    @property
    def marks(self) -> Path:
        return self.out / MARKS

    def mark(self, sl: tuple[slice, ...]) -> Path:
        return mark_path(self.marks, sl)

    def done(self, sl: tuple[slice, ...]) -> bool:
        return self.mark(sl).exists()

    def pending(self) -> Iterator[tuple[slice, ...]]:
        return (sl for sl in self.blocks if not self.done(sl))

    def arrays(self) -> dict[str, Any]:
        """The store's result arrays as zarr's asynchronous arrays (``zarr.AsyncArray``, in
        the store's variable order), opened once per plan for writing blocks
        (:func:`write_block`; an xarray region write re-reads the metadata of every variable
        and cost 4-8x as much per block)."""
        if self._arrays is None:
            self._arrays = zarr_sync(_open_arrays(self.store, _result_vars(self.cfg)))
        return self._arrays


async def _open_arrays(store: Path, names: Sequence[str]) -> dict[str, Any]:
    group = await zarr_async.open_group(str(store), mode="r+")
    return {v: await group.getitem(v) for v in names}


async def _write_read(
    stored: Mapping[str, Any], sl: tuple[slice, ...], data: Mapping[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Write ``data`` into block ``sl`` of the asynchronous arrays ``stored``, every variable
    at once, then read every variable of ``stored`` back, at once, in ``stored``'s order."""
    await asyncio.gather(*(stored[k].setitem(sl, v) for k, v in data.items()))
    back = await asyncio.gather(*(stored[k].getitem(sl) for k in stored))
    return {k: np.ascontiguousarray(v) for k, v in zip(stored, back, strict=True)}


def read_sweep_meta(
    out: Path, digest: str, identity: Mapping[str, Any] | None = None
) -> dict[str, Any] | None:
    """``OUT/sweep.json`` of a sweep started before (``None``: none yet), refused in one line
    when it is corrupt or names another sweep than ``digest``; the line names what changed
    from its recorded identity to ``identity`` (:func:`rfpt_jax.sweep.identity.differences`)."""
    meta_path = out / "sweep.json"
    if not meta_path.exists():
        return None
    try:
        old = json.loads(meta_path.read_text())
        if not isinstance(old, dict):
            raise ValueError("not a JSON object")
    except (ValueError, OSError) as e:
        raise SweepConfigError(
            f"{str(meta_path)!r} is corrupt ({_reason(e)}); pass --force to discard this "
            "sweep and start afresh"
        ) from None
    if old.get("digest") != digest:
        what = sweep_identity.differences(old.get("identity"), identity) if identity else ""
        raise SweepConfigError(
            f"--out {str(out)!r} holds a different sweep{f' ({what})' if what else ''}; "
            "choose a new DIR, or pass --force to start afresh"
        )
    return old


def _reason(e: BaseException) -> str:
    text = str(e).splitlines()[0] if str(e) else ""
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _result_vars(cfg: SweepConfig) -> list[str]:

    exp = cfg.exp
    return var_names(exp.error_names, exp.final_metric_names, theory=cfg.theory)


@dataclass
class AtlasPlan:
    """The result of a composite sweep (:mod:`rfpt_jax.sweep.atlas`): ``store``
    (``DIR/results.zarr``) and its class counts (over the finest grid, filled points
    included)."""

    cfg: SweepConfig
    out: Path
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def store(self) -> Path:
        return self.out / "results.zarr"


def class_counts(plan: SweepPlan | AtlasPlan) -> dict[str, int]:
    """Points per stability class of a finished sweep, plain or composite: a plain one's
    summed from the block markers (which were verified against the data), so a 10⁷-point
    result is never loaded to count it."""
    if isinstance(plan, AtlasPlan):
        return dict(sorted(plan.counts.items()))
    total: dict[str, int] = {}
    for sl in plan.blocks:
        for c, n in json.loads(plan.mark(sl).read_text())["classes"].items():
            total[c] = total.get(c, 0) + n
    return dict(sorted(total.items()))


def _open_group(store: Path, mode: str = "r"):

    return zarr.open_group(str(store), mode=mode)


def _store_ok(plan: SweepPlan, names: Sequence[str]) -> bool:
    """The store opens and has every result variable with the grid's shape and blocks."""
    try:
        g = _open_group(plan.store)
        return all(
            tuple(g[v].shape) == plan.shape and tuple(g[v].chunks) == plan.block for v in names
        )
    except Exception:  # a missing or bogus store, whatever zarr raises
        return False


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def sweep_directory(
    out: str | os.PathLike, *, force: bool = False, protect: Sequence[str | os.PathLike] = ()
) -> Iterator[Path]:
    """Hold ``out`` for one sweep: check it (see :func:`rfpt_jax.outputs.check_target`),
    create it with its marker, and lock it against a second sweep (``flock`` on ``out/.lock``,
    released when this process ends, even by ``kill -9``).  With ``force`` whatever ``out``
    held is discarded first."""
    target = check_target(out, "sweep", force=force, protect=protect)
    target.mkdir(parents=True, exist_ok=True)
    if marker_command(target) != "sweep":  # first, so a kill from here on leaves it ours
        write_marker(target, "sweep")
    with open(target / LOCK, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "unknown"
            raise SweepConfigError(
                f"--out {str(out)!r} is in use by another sweep (pid {holder}); wait for it to "
                "finish or choose another DIR"
            ) from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        if force:
            for child in target.iterdir():
                if child.name not in (LOCK, MARKER):
                    _remove(child)
        yield target


def prepare(
    cfg: SweepConfig,
    out: str | os.PathLike,
    chunk: int,
    *,
    log: Callable[[str], None] | None = None,
    points: np.ndarray | None = None,
) -> SweepPlan:
    """Create, or reopen and verify for resuming, the result store of a sweep in ``out``
    (which :func:`sweep_directory` holds).  ``points``: compute only these flat indices of
    the grid (a refinement level): the store is then one ``point`` dimension.

    Setup can itself be resumed: ``sweep.json`` (the sweep's identity) is written first, the
    store is built under a temporary name and renamed into place, and a store that is missing
    or does not open is built again with every block pending.  Every block marked done is read
    back and checked against its marker; a missing or corrupt block is recomputed, and the
    store is marked incomplete until it is.
    """
    log = log or (lambda line: None)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shape = cfg.shape if points is None else (len(points),)
    block = block_shape(shape, chunk)
    plan = SweepPlan(cfg, out, block, blocks(shape, block), points=points)
    names = _result_vars(cfg)
    meta_path = out / "sweep.json"
    meta = {"digest": plan_digest(cfg, points), "block": list(block), "config": cfg.source,
            "identity": cfg.identity, "variables": names}  # fmt: skip
    _remove_store_temporaries(plan.store)
    old = read_sweep_meta(out, meta["digest"], cfg.identity)
    if old is not None:
        if old.get("block") != meta["block"]:
            raise SweepConfigError(
                f"--out {str(out)!r} was started with blocks of {old.get('block')}; resume it "
                f"with the same --chunk"
            )
    else:  # new, or setup was interrupted before it named the sweep: nothing here to keep
        for leftover in (plan.store, plan.marks):
            _remove(leftover)
        write_json(meta_path, meta)
    fresh = not _store_ok(plan, names)
    if fresh:
        if plan.marks.is_dir() and any(plan.marks.iterdir()):
            log(f"{str(plan.store)!r} is missing or unreadable: recomputing all blocks")
        _remove(plan.store)
        _remove(plan.marks)
        coords, variables = _layout(cfg, points)
        attrs = {"complete": False, **store_attrs(cfg, cfg.controller)}
        with _built(plan.store) as tmp:
            create_store(tmp, coords, variables, block, attrs)
    if not plan.marks.is_dir():
        if not fresh:  # the data may be there, but nothing vouches for it
            log(f"{str(plan.marks)!r} is missing: recomputing every block")
            _set_attrs(plan, {"complete": False})
        plan.marks.mkdir()
    group = _open_group(plan.store)
    marked = [sl for sl in plan.blocks if plan.done(sl)]
    bad = [sl for sl in marked if not verify_block(plan.mark(sl), group, names, sl)]
    if bad:
        log(
            f"{len(bad)} of {len(marked)} finished block(s) are missing or corrupt in "
            f"{str(plan.store)!r}: recomputing them"
        )
        if group.attrs.get("complete", False):  # before the markers go: never complete
            _set_attrs(plan, {"complete": False})  # while a block is missing
    for sl in bad:
        plan.mark(sl).unlink(missing_ok=True)
    return plan


def plan_digest(cfg: SweepConfig, points: np.ndarray | None = None) -> str:
    """The identity of a plan: the config's digest, the controller it runs (a part of a
    several-controller sweep) and the points it computes (a refinement level)."""
    if points is None and "controllers" not in cfg.source and cfg.refine is None:
        return cfg.digest()  # a plain sweep: as before parts existed
    h = hashlib.sha256(cfg.digest().encode())
    h.update(cfg.controller.encode())
    if points is not None:
        h.update(np.asarray(points, dtype=np.int64).tobytes())
    return h.hexdigest()[:16]


def read_attrs(plan: SweepPlan | AtlasPlan) -> dict[str, Any]:
    """The result store's attributes (config, provenance, ``complete``, ``timings``), plain
    or composite."""
    return dict(_open_group(plan.store).attrs)


def _set_attrs(plan: SweepPlan, attrs: Mapping[str, Any]) -> None:

    group = _open_group(plan.store, mode="r+")
    group.attrs.update(dict(attrs))
    zarr.consolidate_metadata(str(plan.store))


def write_block(plan: SweepPlan, sl: tuple[slice, ...], arrays: Mapping[str, np.ndarray]) -> None:
    """Write one block's region of the store, read it back, and mark it done with a record of
    what was read (see :func:`block_record`).

    The block's variables are written concurrently and then read back concurrently, in one
    call into zarr's I/O loop (``zarr.core.sync.sync``, the loop zarr's synchronous API runs
    on, so it works wherever that API does, under a running notebook loop too).  A write and
    a read per variable through the synchronous API are 34 such calls for the 17 variables of
    a ch. 6 sweep, each handing its chunk to the loop's thread and its compressor and file to
    worker threads in turn: twice the CPU time of the one call (docs/engine.md, "The sweep's
    store")."""
    shape = tuple(s.stop - s.start for s in sl)
    n = math.prod(shape)
    stored = plan.arrays()
    data = {k: np.asarray(v)[:n].reshape(shape) for k, v in arrays.items()}
    back = zarr_sync(_write_read(stored, sl, data))  # read once: compared, then recorded
    for k, v in data.items():
        if not np.array_equal(back[k], v, equal_nan=back[k].dtype.kind == "f"):
            raise OSError(errno.EIO, f"block {block_id(sl)} of {k} did not read back as written",
                          str(plan.store))  # fmt: skip
    write_json(plan.mark(sl), block_record(back))


def finalize(plan: SweepPlan, timings: Mapping[str, Any]) -> None:
    """Mark the store complete once every block is in (each was verified when it was written
    or when the sweep resumed).  A re-run that computed nothing keeps the earlier timings."""
    if any(True for _ in plan.pending()):
        return
    attrs: dict[str, Any] = {"complete": True}
    if timings.get("points_computed", 0) or "timings" not in _open_group(plan.store).attrs:
        attrs["timings"] = json.dumps(dict(timings))
    if plan.cfg.theory and plan.points is None:  # docs/atlas.md; a composite sweep's: .atlas
        shares = store_band_shares(_open_group(plan.store), plan.blocks)
        attrs["theory"] = json.dumps({plan.cfg.controller: shares})
    _set_attrs(plan, attrs)
    if plan.cfg.uncertainty is not None and plan.points is None:  # a level's: .atlas reduces
        package.reduction.write_summary(plan, keep=not timings.get("points_computed", 0))


def summary_mark(directory: Path) -> Path:
    """The done-marker of ``directory/results.zarr`` reduced from ``samples.zarr``."""
    return directory / SUMMARY_MARK
