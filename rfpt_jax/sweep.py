"""Batch sweeps: ``jit(vmap(simulate))`` over a parameter grid, in blocks, into zarr.

A sweep config (TOML, see ``sweeps/``)::

    experiment = "ch6-duffing"
    controller = "C6"
    horizon = 20.0              # optional, seconds (default: the experiment's)
    window = [5.0, 20.0]        # optional, metric window (default: [window_start, horizon])
    tolerance = 1e-3            # optional, rms of the primary error that counts as converged
    dt_cycle = 1e-3             # optional; substeps = 2 likewise
    [grid]                      # any parameter path; the product of the axes is swept
    "rfpt.A" = { logspace = [-4, 0, 33] }
    "rfpt.K" = { values = [-1e4, -1e3, -1e2, -1e1] }
    "kinematic.Lambda" = { linspace = [1.0, 10.0, 4] }

``rfpt.A``/``rfpt.B``/``rfpt.K`` name the swept controller's own transform (``rfpt.G2.A`` for
C6); full paths work too.

The grid is cut into rectangular *blocks* (trailing axes whole, at most ``chunk`` points):
each block is one padded batch of the same shape, so the simulation compiles once, and one
zarr chunk, so blocks can be written independently (in any order, by other processes) and a
re-run with the same output directory skips the blocks already marked done.  A batch is
sharded over all local devices when there are several.

Result: ``DIR/results.zarr``, an ``xarray.Dataset`` with one dimension per axis (named by
its path as written in the config), the in-loop metrics as data variables, ``stability`` (see
:mod:`rfpt_jax.stability`) as a string variable, and config, versions, git revision and
timings in ``attrs`` (``attrs["complete"]`` is true only when every block is in).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import subprocess
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import metadata
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from rfpt_jax.params import ParameterPathError, as_arrays, get_path, replace_leaf
from rfpt_jax.stability import DEFAULT_TOLERANCE, classify

#: metric variables of a sweep result (float unless listed in ``BOOL_VARS``)
FLOAT_VARS = (
    "diverged_at",
    "max_abs_dG",
    "noncontractive_fraction",
    "chatter_fraction",
    "gap_final",
    "max_abs_u",
)
BOOL_VARS = ("diverged", "solver_failed", "contractive")
MAX_POINTS = 10**9
#: generous per-point working set of a metrics-only batch member (state, solver stages, carry)
BYTES_PER_POINT = 64 * 1024


class SweepConfigError(ValueError):
    """A sweep config or option that cannot run; the message names the key."""


@dataclass(frozen=True)
class Axis:
    name: str  # as written in the config: the result's dimension name
    path: str  # the full parameter path it sets
    values: np.ndarray


@dataclass(frozen=True)
class SweepConfig:
    experiment: str
    controller: str
    axes: tuple[Axis, ...]
    horizon: float
    window: tuple[float, float]
    tolerance: float
    dt_cycle: float
    substeps: int
    source: Mapping[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def digest(self) -> str:
        """Identity of the computation (a resumed sweep must match it)."""
        text = json.dumps(self.source, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------ config


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SweepConfigError(f"{key}: {value!r} is not a number")
    if not math.isfinite(value):
        raise SweepConfigError(f"{key}: {value!r} is not finite")
    return float(value)


def _axis_values(name: str, spec: Any) -> np.ndarray:
    key = f"grid.{name!r}"
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise SweepConfigError(
            f"{key}: expected exactly one of {{values = [...]}}, {{linspace = [start, stop, n]}}"
            ", {logspace = [start_exp, stop_exp, n]}"
        )
    ((kind, arg),) = spec.items()
    if kind == "values":
        if not isinstance(arg, list) or not arg:
            raise SweepConfigError(f"{key}.values: expected a non-empty list of numbers")
        return np.asarray([_number(v, f"{key}.values") for v in arg], dtype=float)
    if kind in ("linspace", "logspace"):
        if not isinstance(arg, list) or len(arg) != 3:
            raise SweepConfigError(f"{key}.{kind}: expected [start, stop, n]")
        a, b = (_number(v, f"{key}.{kind} bounds") for v in arg[:2])
        n = arg[2]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SweepConfigError(f"{key}.{kind}: n must be a positive integer, got {n!r}")
        fn = np.linspace if kind == "linspace" else np.logspace
        return fn(a, b, n)
    raise SweepConfigError(f"{key}: unknown axis kind {kind!r} (values, linspace, logspace)")


def resolve_path(exp, controller: str, name: str) -> str:
    """``rfpt.A`` -> ``rfpt.G2.A`` for a controller whose transform is G2; checks the path."""
    parts = name.split(".")
    if parts[0] == "rfpt" and len(parts) == 2:
        key = exp.rfpt_key(controller)
        if key is None:
            raise SweepConfigError(
                f"grid.{name!r}: controller {controller} has no RFPT transform to sweep"
            )
        name = f"rfpt.{key}.{parts[1]}"
    try:
        get_path(exp.params, name)
    except ParameterPathError as e:
        raise SweepConfigError(f"grid: {e}") from None
    return name


@dataclass(frozen=True)
class RunSection:
    """The part of a sweep or tune config that says what to simulate and for how long."""

    experiment: str
    controller: str
    horizon: float
    window: tuple[float, float]
    dt_cycle: float
    substeps: int


def parse_run_section(
    source: Mapping[str, Any], error: type[ValueError] = SweepConfigError
) -> RunSection:
    """``experiment``, ``controller``, ``horizon``, ``dt_cycle``, ``substeps``, ``window`` of a
    config (defaults: the experiment's settings); problems raise ``error``."""
    from rfpt_jax.experiments import EXPERIMENTS

    name = source.get("experiment")
    if name not in EXPERIMENTS:
        raise error(
            f"experiment: unknown experiment {name!r}; known: {', '.join(sorted(EXPERIMENTS))}"
        )
    exp = EXPERIMENTS[name]
    controller = source.get("controller")
    if controller not in exp.controllers:
        raise error(
            f"controller: unknown controller {controller!r} for {name}; "
            f"known: {', '.join(exp.controllers)}"
        )
    s = exp.settings
    try:
        horizon = _number(source.get("horizon", s.horizon), "horizon")
        dt = _number(source.get("dt_cycle", s.dt_cycle), "dt_cycle")
    except SweepConfigError as e:
        raise error(str(e)) from None
    for key, value in (("horizon", horizon), ("dt_cycle", dt)):
        if value <= 0:
            raise error(f"{key}: must be positive, got {value}")
    substeps = source.get("substeps", s.substeps)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise error(f"substeps: must be a positive integer, got {substeps!r}")
    window = source.get("window", [min(s.window_start, horizon / 2), horizon])
    if not isinstance(window, list) or len(window) != 2:
        raise error("window: expected [start, end] in seconds")
    try:
        w0, w1 = (_number(v, "window") for v in window)
    except SweepConfigError as e:
        raise error(str(e)) from None
    if not 0 <= w0 < w1 <= horizon:
        raise error(f"window: need 0 <= start < end <= horizon, got [{w0}, {w1}]")
    try:
        replace(s, dt_cycle=dt, horizon=horizon, window_start=w0, substeps=substeps).validate()
    except ValueError as e:
        raise error(str(e)) from None
    return RunSection(name, controller, horizon, (w0, w1), dt, substeps)


def load_toml(path: str | os.PathLike, what: str, error: type[ValueError]) -> dict[str, Any]:
    """A TOML file as a mapping; a missing or malformed file raises ``error``."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{what} {str(p)!r} does not exist")
    try:
        return tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise error(f"{p.name}: malformed TOML: {e}") from None


def parse_config(source: Mapping[str, Any]) -> SweepConfig:
    """Validate a parsed TOML mapping; every problem raises :class:`SweepConfigError`."""
    from rfpt_jax.experiments import EXPERIMENTS

    known = {"experiment", "controller", "horizon", "window", "tolerance", "dt_cycle",
             "substeps", "grid"}  # fmt: skip
    extra = sorted(set(source) - known)
    if extra:
        raise SweepConfigError(f"unknown key {extra[0]!r}; known: {', '.join(sorted(known))}")
    run = parse_run_section(source)
    name, controller, horizon, dt = run.experiment, run.controller, run.horizon, run.dt_cycle
    substeps, (w0, w1) = run.substeps, run.window
    exp = EXPERIMENTS[name]
    tolerance = _number(source.get("tolerance", DEFAULT_TOLERANCE), "tolerance")
    if tolerance <= 0:
        raise SweepConfigError(f"tolerance: must be positive, got {tolerance}")
    grid = source.get("grid")
    if not isinstance(grid, Mapping) or not grid:
        raise SweepConfigError("grid: expected a [grid] table with at least one axis")
    axes = []
    for axis_name, spec in grid.items():
        path = resolve_path(exp, controller, axis_name)
        if any(a.path == path for a in axes):
            raise SweepConfigError(f"grid.{axis_name!r}: sets {path} a second time")
        axes.append(Axis(axis_name, path, _axis_values(axis_name, spec)))
    cfg = SweepConfig(
        experiment=name,
        controller=controller,
        axes=tuple(axes),
        horizon=horizon,
        window=(w0, w1),
        tolerance=tolerance,
        dt_cycle=dt,
        substeps=substeps,
        source=dict(source),
    )
    if cfg.size > MAX_POINTS:
        raise SweepConfigError(f"grid: {cfg.size} points exceed the limit of {MAX_POINTS}")
    return cfg


def load_config(path: str | os.PathLike) -> SweepConfig:
    return parse_config(load_toml(path, "sweep file", SweepConfigError))


# ------------------------------------------------------------------------------ blocks


def block_shape(shape: Sequence[int], chunk: int) -> tuple[int, ...]:
    """Trailing axes whole while they fit in ``chunk`` points, then part of one axis."""
    block = [1] * len(shape)
    room = chunk
    for k in range(len(shape) - 1, -1, -1):
        block[k] = min(shape[k], room)
        if block[k] < shape[k]:
            break
        room //= shape[k]
    return tuple(block)


def blocks(shape: Sequence[int], block: Sequence[int]) -> list[tuple[slice, ...]]:
    """All blocks of the grid in C order, as index slices."""
    starts = [range(0, n, b) for n, b in zip(shape, block, strict=True)]
    return [
        tuple(slice(s, min(s + b, n)) for s, b, n in zip(st, block, shape, strict=True))
        for st in product(*starts)
    ]


def block_id(sl: tuple[slice, ...]) -> str:
    return "_".join(str(s.start) for s in sl)


def check_chunk(chunk: int, n_devices: int) -> None:
    if chunk < 1:
        raise SweepConfigError(f"--chunk: must be a positive integer, got {chunk}")
    if chunk < n_devices:
        raise SweepConfigError(f"--chunk {chunk} is smaller than the {n_devices} devices")
    avail = _available_memory()
    if avail is not None and chunk * BYTES_PER_POINT > avail:
        raise SweepConfigError(
            f"--chunk {chunk} needs about {chunk * BYTES_PER_POINT / 2**30:.1f} GiB, more than "
            f"the {avail / 2**30:.1f} GiB available; use a smaller --chunk"
        )


def _available_memory() -> int | None:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


# ------------------------------------------------------------------------------ compute


def use_all_cpu_cores() -> None:
    """Expose every CPU core as a JAX host device, so a sweep's blocks shard over all cores.

    XLA runs one computation on one CPU thread; split into host devices, a block runs on all
    cores in parallel.  Only effective before JAX's backend starts (it reads ``XLA_FLAGS``
    then) and only when the user has not set the flag; GPU and TPU devices are unaffected.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def batch_function(cfg: SweepConfig, devices: Sequence[Any] | None = None) -> Callable:
    """``f(columns) -> (Metrics, {name: array})`` for a batch (columns: one array per axis).

    The dict holds the experiment's ``final_metrics`` of each point's final state (e.g. the
    stopping distance of ch. 12), empty when it has none.  Compiled once per batch shape;
    with several devices the batch axis is sharded.
    """
    import jax

    from rfpt_jax.experiments import EXPERIMENTS
    from rfpt_jax.experiments.base import run_loop

    exp = EXPERIMENTS[cfg.experiment]
    controller = exp.controllers[cfg.controller]()
    base = as_arrays(exp.params)
    paths = [a.path for a in cfg.axes]
    n_cycles = int(round(cfg.horizon / cfg.dt_cycle))

    def one(values):
        p = base
        for path, v in zip(paths, values, strict=True):
            p = replace_leaf(p, path, v)
        res = run_loop(
            exp,
            controller,
            p,
            dt_cycle=cfg.dt_cycle,
            n_cycles=n_cycles,
            substeps=cfg.substeps,
            window=cfg.window,
        )
        finals = {} if exp.final_metrics is None else exp.final_metrics(res.final_state, p)
        return res.metrics, dict(finals)

    batched = jax.vmap(one)
    if devices is not None and len(devices) > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        mesh = Mesh(np.asarray(devices), ("points",))
        sharding = NamedSharding(mesh, PartitionSpec("points"))
        return jax.jit(batched, in_shardings=(sharding,))
    return jax.jit(batched)


def metrics_to_arrays(
    m, cfg: SweepConfig, error_names: Sequence[str], finals: Mapping[str, Any] | None = None
) -> dict[str, np.ndarray]:
    """Metric arrays of a batch (numpy, flat), the experiment's final-state metrics and the
    stability class."""
    count = np.asarray(m.count)
    has = count > 0
    rms = np.where(has[:, None], np.asarray(m.rms), np.nan)
    mx = np.where(has[:, None], np.asarray(m.max_abs), np.nan)
    out: dict[str, np.ndarray] = {}
    for i, en in enumerate(error_names):
        out[f"rms_{en}"] = rms[:, i]
        out[f"max_abs_{en}"] = mx[:, i]
    safe = np.maximum(count, 1)
    out["diverged"] = np.asarray(m.diverged)
    out["diverged_at"] = np.where(out["diverged"], np.asarray(m.diverged_at), np.nan)
    out["solver_failed"] = np.asarray(m.solver_failures) > 0
    dG = np.asarray(m.max_abs_dG)
    out["max_abs_dG"] = dG
    out["contractive"] = np.nan_to_num(dG, nan=np.inf) < 1.0
    out["noncontractive_fraction"] = np.where(has, np.asarray(m.noncontractive) / safe, np.nan)
    out["chatter_fraction"] = np.where(has, np.asarray(m.chatter) / safe, np.nan)
    out["gap_final"] = np.asarray(m.gap_final)
    out["max_abs_u"] = np.where(has, np.asarray(m.max_abs_u), np.nan)
    for name, v in (finals or {}).items():
        out[name] = np.asarray(v, dtype=float)
    out["stability"] = classify(
        out[f"rms_{error_names[0]}"],
        out["diverged"],
        out["solver_failed"],
        out["gap_final"],
        out["chatter_fraction"],
        tolerance=cfg.tolerance,
    )
    return out


def block_columns(cfg: SweepConfig, sl: tuple[slice, ...], size: int) -> list[np.ndarray]:
    """Flat per-axis values of a block's points in C order, padded to ``size`` points."""
    mesh = np.meshgrid(*[a.values[s] for a, s in zip(cfg.axes, sl, strict=True)], indexing="ij")
    cols = [g.ravel() for g in mesh]
    pad = size - cols[0].size
    return [np.concatenate([c, np.repeat(c[-1:], pad)]) for c in cols]


# ------------------------------------------------------------------------------ storage


def var_names(error_names: Sequence[str], final_names: Sequence[str] = ()) -> list[str]:
    errs = [f"{k}_{en}" for en in error_names for k in ("rms", "max_abs")]
    return errs + list(FLOAT_VARS) + list(final_names) + list(BOOL_VARS) + ["stability"]


def _template(cfg: SweepConfig, exp, block: Sequence[int]):
    import xarray as xr

    dims = [a.name for a in cfg.axes]
    coords = {a.name: (a.name, a.values, {"path": a.path}) for a in cfg.axes}
    data = {}
    for v in var_names(exp.error_names, exp.final_metric_names):
        if v in BOOL_VARS:
            arr = np.zeros(cfg.shape, dtype=bool)
        elif v == "stability":
            arr = np.full(cfg.shape, "", dtype="<U17")
        else:
            arr = np.full(cfg.shape, np.nan)
        data[v] = (dims, arr)
    ds = xr.Dataset(data, coords=coords)
    encoding = {v: {"chunks": tuple(block)} for v in data}
    return ds, encoding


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


@dataclass
class SweepPlan:
    cfg: SweepConfig
    out: Path
    block: tuple[int, ...]
    blocks: list[tuple[slice, ...]]

    @property
    def store(self) -> Path:
        return self.out / "results.zarr"

    @property
    def marks(self) -> Path:
        return self.out / "blocks_done"

    def done(self, sl: tuple[slice, ...]) -> bool:
        return (self.marks / block_id(sl)).exists()

    def pending(self) -> Iterator[tuple[slice, ...]]:
        return (sl for sl in self.blocks if not self.done(sl))


def prepare(cfg: SweepConfig, out: str | os.PathLike, chunk: int) -> SweepPlan:
    """Create (or reopen for resuming) the result store of a sweep."""
    from rfpt_jax.experiments import EXPERIMENTS

    out = Path(out)
    block = block_shape(cfg.shape, chunk)
    plan = SweepPlan(cfg, out, block, blocks(cfg.shape, block))
    meta_path = out / "sweep.json"
    meta = {"digest": cfg.digest(), "block": list(block), "config": cfg.source}
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old.get("digest") != meta["digest"]:
            raise SweepConfigError(f"--out {str(out)!r} holds a different sweep; choose a new DIR")
        if old.get("block") != meta["block"]:
            raise SweepConfigError(
                f"--out {str(out)!r} was started with blocks of {old.get('block')}; resume it "
                f"with the same --chunk"
            )
        if plan.store.exists():
            return plan
    elif out.exists() and any(out.iterdir()):
        raise SweepConfigError(f"--out {str(out)!r} exists and is not a sweep directory")
    out.mkdir(parents=True, exist_ok=True)
    plan.marks.mkdir(exist_ok=True)
    exp = EXPERIMENTS[cfg.experiment]
    ds, encoding = _template(cfg, exp, block)
    ds.attrs.update(
        {
            "complete": False,
            "experiment": cfg.experiment,
            "controller": cfg.controller,
            "config": json.dumps(cfg.source, default=str),
            "tolerance": cfg.tolerance,
            "window": list(cfg.window),
            "horizon": cfg.horizon,
            "dt_cycle": cfg.dt_cycle,
            **provenance(),
        }
    )
    # zarr format 2: fixed-width strings and consolidated metadata are part of its spec
    ds.to_zarr(plan.store, mode="w", encoding=encoding, consolidated=True, zarr_format=2)
    meta_path.write_text(json.dumps(meta, indent=2, default=str))
    return plan


def write_block(plan: SweepPlan, sl: tuple[slice, ...], arrays: Mapping[str, np.ndarray]) -> None:
    """Write one block's region of the store, then mark it done."""
    import xarray as xr

    shape = tuple(s.stop - s.start for s in sl)
    n = math.prod(shape)
    dims = [a.name for a in plan.cfg.axes]
    ds = xr.Dataset({k: (dims, np.asarray(v)[:n].reshape(shape)) for k, v in arrays.items()})
    ds.to_zarr(plan.store, region=dict(zip(dims, sl, strict=True)), consolidated=False)
    (plan.marks / block_id(sl)).touch()


def compute_block(plan: SweepPlan, sl: tuple[slice, ...], fn: Callable, size: int) -> None:
    import jax
    import jax.numpy as jnp

    from rfpt_jax.experiments import EXPERIMENTS

    cols = [jnp.asarray(c) for c in block_columns(plan.cfg, sl, size)]
    metrics, finals = jax.block_until_ready(fn(cols))
    exp = EXPERIMENTS[plan.cfg.experiment]
    arrays = metrics_to_arrays(metrics, plan.cfg, exp.error_names, finals)
    write_block(plan, sl, arrays)


def finalize(plan: SweepPlan, timings: Mapping[str, Any]) -> None:
    """Record timings and mark the store complete once every block is in."""
    import zarr

    if any(True for _ in plan.pending()):
        return
    group = zarr.open_group(str(plan.store), mode="r+")
    group.attrs.update({"complete": True, "timings": json.dumps(dict(timings))})
    zarr.consolidate_metadata(str(plan.store))


def padded_size(block: Sequence[int], n_devices: int) -> int:
    size = math.prod(block)
    return -(-size // n_devices) * n_devices


def run_sweep(
    cfg: SweepConfig,
    out: str | os.PathLike,
    *,
    chunk: int = 4096,
    devices: Sequence[Any] | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> SweepPlan:
    """Run (or resume) a sweep in this process; returns the plan (``plan.store`` is the result).

    ``devices``: shard each batch over these (default: one device).  ``progress(done, total,
    seconds)`` is called after every block.
    """
    n_dev = 1 if devices is None else len(devices)
    check_chunk(chunk, n_dev)
    plan = prepare(cfg, out, chunk)
    size = padded_size(plan.block, n_dev)
    todo = list(plan.pending())
    t0 = time.perf_counter()
    fn = batch_function(cfg, devices)
    compile_s = 0.0
    if todo:
        import jax.numpy as jnp

        cols = [jnp.asarray(c) for c in block_columns(cfg, todo[0], size)]
        fn = fn.lower(cols).compile()
        compile_s = time.perf_counter() - t0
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


# ------------------------------------------------------------------------------ scale-out

_WORKER_FUNCTIONS: dict[tuple[str, int], Callable] = {}


def _dask_task(source: Mapping[str, Any], out: str, block: tuple[int, ...], sl) -> int:
    """One block on a Dask worker: compile once per worker process, compute, write region."""
    from rfpt_jax.precision import enable_x64

    enable_x64()
    cfg = parse_config(source)
    plan = SweepPlan(cfg, Path(out), tuple(block), blocks(cfg.shape, block))
    if plan.done(sl):
        return 0
    size = math.prod(block)
    key = (cfg.digest(), size)
    if key not in _WORKER_FUNCTIONS:
        _WORKER_FUNCTIONS[key] = batch_function(cfg)
    compute_block(plan, sl, _WORKER_FUNCTIONS[key], size)
    return math.prod(s.stop - s.start for s in sl)


def run_sweep_dask(
    cfg: SweepConfig,
    out: str | os.PathLike,
    client,
    *,
    chunk: int = 4096,
    progress: Callable[[int, int, float], None] | None = None,
) -> SweepPlan:
    """Run (or resume) a sweep with each block a task on a Dask ``distributed`` cluster.

    Every worker writes its own block's region of the shared zarr store (blocks are zarr
    chunks, so writes never overlap); the client only plans, waits and finalizes.  Workers
    must see ``out`` (a shared filesystem).
    """
    from distributed import as_completed

    check_chunk(chunk, 1)
    plan = prepare(cfg, out, chunk)
    todo = list(plan.pending())
    t0 = time.perf_counter()
    futures = [
        client.submit(_dask_task, cfg.source, str(plan.out), plan.block, sl, pure=False)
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
