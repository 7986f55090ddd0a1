"""Command line: ``rfpt list`` and ``rfpt run EXPERIMENT``.

``rfpt run`` simulates every (or the chosen) controller of an experiment and writes, into
``--out`` (default ``runs/EXPERIMENT``):

* ``summary.json``: metrics per controller, the chapter's claims with measured values, the
  parameter tree actually used, settings, labels and wall times;
* ``EXPERIMENT.png`` (tracking error ``e1`` per controller) and ``EXPERIMENT_response.png``
  (response error ``r_d - r_obs`` per controller);
* ``trajectories.npz``: ``C/t``, ``C/states``, ``C/u``, ``C/r_d``, ``C/r``, ``C/r_obs`` and
  ``C/errors`` per controller ``C`` (and ``C/aux``, the controller's diagnostics such as the
  tuning weights and ``zeta``, where it has any), plus ``state_names`` and ``error_names``.

An experiment with cases (e.g. ch5-fhn: with and without disturbance) runs every (controller,
case) pair its cases name (``--cases`` selects cases); runs are then keyed ``C/case`` in the
table, the figures and ``trajectories.npz``, the summary's metrics are
``controllers.<C>.cases.<case>``, and experiments may add figure kinds (``EXPERIMENT_scatter.png``:
realized vs desired response; ``EXPERIMENT_control.png``: the control signal).  A case's
parameter overrides are applied on top of ``--set``.

``rfpt run FILE.toml`` reads a run config instead of an experiment name: ``experiment``,
optional ``controllers = [...]``, ``[sim]`` settings and ``[set]`` parameter values (lists for
list-valued parameters); ``rfpt tune`` writes one (``run.toml``) with the tuned values, and
``--set`` on the command line still applies on top.  ``rfpt sweep``/``rfpt report`` are
described in :mod:`rfpt_jax.sweep`, ``rfpt tune`` in :mod:`rfpt_jax.tune`.

``--out`` is checked before anything is simulated (:func:`rfpt_jax.outputs.check_target`): an
existing directory is replaced only if it holds an earlier output of the same command, or with
``--force``; the current directory, its parents and the config's directory never are.  The
output is built in a temporary sibling directory and renamed into place at the end, so a
failed or interrupted run never leaves a directory that looks complete.  ``--save-every N``
keeps every N-th cycle and ``--no-trajectories`` skips ``trajectories.npz``; a run whose
trajectories cannot fit in memory or on disk is refused before it starts.  Every user mistake
(unknown experiment, parameter path or controller, malformed or non-finite value, bad
settings, an output that must not be replaced) and every file-system problem is reported as
one ``rfpt: error: ...`` line on stderr with exit code 2; Ctrl-C exits with 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rfpt_jax.compile_cache import enable_compilation_cache
from rfpt_jax.outputs import OutputError, atomic_directory, check_target, write_json
from rfpt_jax.precision import enable_x64
from rfpt_jax.resources import available_memory, free_disk
from rfpt_jax.resources import human_bytes as _bytes

if TYPE_CHECKING:
    from rfpt_jax.experiments.base import ControllerRun, Experiment, Settings

PROG = "rfpt"
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
#: seconds to wait for a ``--scheduler`` to answer
SCHEDULER_TIMEOUT_S = 5
#: a run keeps its trajectories in memory until it writes them: refuse a run whose estimate
#: exceeds this share of the available memory
MEMORY_SHARE = 0.5

#: ``--set sim.NAME=VALUE`` keys and whether they are integers.
SIM_KEYS: dict[str, bool] = {
    "dt_cycle": False,
    "substeps": True,
    "window_start": False,
    "horizon": False,
}


class UsageError(Exception):
    """A mistake in the command line; reported as one ``rfpt: error:`` line, exit code 2."""


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """A fully validated ``rfpt run``: nothing here can fail for a user's reason any more."""

    experiment: Experiment
    params: dict[str, Any]
    settings: Settings
    controllers: tuple[str, ...]
    out: Path
    cases: tuple[str, ...] = ()  # selected cases of an experiment with cases (empty: all)
    force: bool = False  # replace --out even when it is not an earlier run's output
    trajectories: bool = True  # write trajectories.npz
    inputs: tuple[str, ...] = ()  # files the run reads (never inside --out)


# --------------------------------------------------------------------------- parsing


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Differentiable RFPT control simulator: reproduce the thesis experiments.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="list the experiments", description="List the experiments.")
    r = sub.add_parser(
        "run",
        help="run an experiment",
        description="Run every controller of an experiment and write summary, figures and "
        "trajectories.",
    )
    r.add_argument(
        "experiment",
        metavar="EXPERIMENT",
        help="experiment name (see `rfpt list`), or a run config FILE.toml (e.g. the run.toml "
        "of `rfpt tune`: experiment, controllers, [sim] settings, [set] parameters)",
    )
    r.add_argument("--out", metavar="DIR", help="output directory (default: runs/EXPERIMENT)")
    r.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a parameter (e.g. rfpt.G2.A=0.02, plant.omega=12.566) or a setting "
        "(sim.dt_cycle, sim.substeps, sim.window_start, sim.horizon); repeatable",
    )
    r.add_argument("--horizon", metavar="SECONDS", help="simulated time in seconds")
    r.add_argument(
        "--controllers",
        metavar="C1,C3,...",
        help="comma-separated controllers to run (default: all)",
    )
    r.add_argument(
        "--cases",
        metavar="CASE,...",
        help="comma-separated cases to run, for experiments with cases (default: all)",
    )
    r.add_argument(
        "--save-every",
        metavar="N",
        help="keep every N-th cycle of the trajectories (figures, trajectories.npz; default 1)",
    )
    r.add_argument(
        "--no-trajectories",
        action="store_true",
        help="do not write trajectories.npz (summary and figures only)",
    )
    _force_option(r)
    sw = sub.add_parser(
        "sweep",
        help="sweep a parameter grid (TOML config) into DIR/results.zarr",
        description="Run jit(vmap(simulate)) over the grid of a sweep config, in blocks; "
        "re-running with the same --out resumes.",
    )
    sw.add_argument("config", metavar="FILE", help="sweep config (TOML, see sweeps/)")
    sw.add_argument("--out", metavar="DIR", required=True, help="output directory")
    sw.add_argument("--chunk", metavar="N", type=int, default=4096, help="points per block")
    _force_option(sw, "discard what DIR holds (another sweep, other files) and start afresh")
    sw.add_argument(
        "--devices",
        metavar="all|N",
        default="all",
        help="shard each block over all (or the first N) local devices (default: all)",
    )
    sw.add_argument(
        "--dask-workers",
        metavar="N",
        type=int,
        help="run blocks as tasks on a local Dask cluster of N worker processes",
    )
    sw.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run blocks as tasks on an existing Dask scheduler (shared filesystem for DIR)",
    )
    tu = sub.add_parser(
        "tune",
        help="tune controller parameters by gradient descent through the loop (TOML config)",
        description="Minimise a tracking objective of the closed loop with optax over the "
        "parameters a tune config names; write tuned.json, loss.png, tracking.png and run.toml.",
    )
    tu.add_argument("config", metavar="FILE", help="tune config (TOML, see sweeps/tune-*.toml)")
    tu.add_argument("--out", metavar="DIR", required=True, help="output directory")
    tu.add_argument("--steps", metavar="N", help="optimisation steps (default: the config's)")
    _force_option(tu)
    rp = sub.add_parser(
        "report",
        help="heatmaps and index.html of a finished sweep",
        description="Write stability.png, log10_rms.png and index.html into a sweep's DIR.",
    )
    rp.add_argument("directory", metavar="DIR", help="directory written by `rfpt sweep`")
    return p


def _force_option(p: argparse.ArgumentParser, text: str | None = None) -> None:
    p.add_argument(
        "--force",
        action="store_true",
        help=text
        or "replace --out even if it holds something other than an earlier output of this "
        "command (never the current directory, a parent of it, or the config's directory)",
    )


def parse_number(text: str, what: str) -> float:
    """``text`` as a finite float, or :class:`UsageError` naming ``what``."""
    try:
        value = float(text.strip())
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise UsageError(f"{what}: {text!r} is not a finite number")
    return value


def parse_assignment(text: str) -> tuple[str, str]:
    """Split ``PATH=VALUE`` at the first ``=``."""
    path, sep, value = text.partition("=")
    path = path.strip()
    if not sep or not path:
        raise UsageError(f"--set {text!r}: expected PATH=VALUE (e.g. rfpt.G2.A=0.02)")
    if not value.strip():
        raise UsageError(f"--set {text!r}: missing value after '='")
    return path, value


def parse_controllers(text: str | None, known: Sequence[str]) -> tuple[str, ...]:
    """The ``--controllers`` list, in the given order without repeats; all if ``None``."""
    if text is None:
        return tuple(known)
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise UsageError("--controllers: no controller named")
    unknown = [c for c in names if c not in known]
    if unknown:
        raise UsageError(
            f"unknown controller {', '.join(map(repr, unknown))}; known: {', '.join(known)}"
        )
    return tuple(dict.fromkeys(names))


def plan_run(args: argparse.Namespace) -> RunPlan:
    """Validate everything a run needs; raise :class:`UsageError` on the first mistake."""
    from rfpt_jax.experiments import EXPERIMENTS
    from rfpt_jax.params import ParameterPathError, set_path

    name, assignments, file_controllers = args.experiment, [], None
    inputs: tuple[str, ...] = ()
    if name.endswith(".toml"):
        name, assignments, file_controllers = load_run_file(name)
        inputs = (args.experiment,)
    if name not in EXPERIMENTS:
        raise UsageError(f"unknown experiment {name!r}; known: {', '.join(sorted(EXPERIMENTS))}")
    exp = EXPERIMENTS[name]

    params: dict[str, Any] = dict(exp.params)
    sim: dict[str, float | int] = {}
    for text in args.sets:
        path, raw = parse_assignment(text)
        where = f"--set {path}"
        assignments.append((path, parse_number(raw, where), raw, where))
    for path, value, raw, where in assignments:
        if path.startswith("sim."):
            key = path[len("sim.") :]
            if key not in SIM_KEYS:
                raise UsageError(
                    f"{where}: unknown setting {path!r}; known: "
                    f"{', '.join('sim.' + k for k in SIM_KEYS)}"
                )
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise UsageError(f"{where}: {raw!r} is not a number")
            if SIM_KEYS[key]:
                if not float(value).is_integer():
                    raise UsageError(f"{where}: {str(raw).strip()!r} is not an integer")
                value = int(value)
            sim[key] = value
            continue
        try:
            params = set_path(params, path, value)
        except ParameterPathError as e:
            raise UsageError(f"{where}: {e}") from None
        except ValueError as e:
            raise UsageError(f"{where}: {e}") from None

    if args.horizon is not None:
        sim["horizon"] = parse_number(args.horizon, "--horizon")
    if getattr(args, "save_every", None) is not None:
        n = parse_number(args.save_every, "--save-every")
        if not n.is_integer() or n < 1:
            raise UsageError(f"--save-every: expected a positive integer, got {args.save_every!r}")
        sim["save_every"] = int(n)
    settings = dataclasses.replace(exp.settings, **sim)
    try:
        settings.validate()
    except ValueError as e:
        raise UsageError(str(e)) from None

    if args.controllers is None and file_controllers is not None:
        args.controllers = ",".join(file_controllers)
    controllers = parse_controllers(args.controllers, list(exp.controllers))
    cases = parse_cases(getattr(args, "cases", None), exp, args.sets)
    from rfpt_jax.experiments.base import planned_runs

    pairs = planned_runs(exp, controllers, cases)
    if not pairs and exp.extend is None:
        raise UsageError("nothing to run: no selected controller runs in the selected cases")

    force = bool(getattr(args, "force", False))
    out = Path(args.out) if args.out is not None else Path("runs") / exp.name
    try:
        check_target(out, "run", force=force, protect=inputs)
    except OutputError as e:
        raise UsageError(str(e)) from None
    trajectories = not getattr(args, "no_trajectories", False)
    check_run_size(exp, params, settings, len(pairs), out, trajectories)
    return RunPlan(exp, params, settings, controllers, out, cases, force, trajectories, inputs)


def trajectory_bytes(exp: Experiment, params: Mapping[str, Any], settings: Settings) -> int:
    """Bytes of one run's saved trajectory (``t``, states, ``u``, ``r_d``, ``r``, ``r_obs``,
    ``|G'|``, the errors), from the plant's dimensions; the controller's diagnostics ``aux``
    are counted as 16 values a sample (the ch. 7 tuning keeps 12)."""
    import jax

    from rfpt_jax.params import as_arrays

    p = as_arrays(params)
    x0 = jax.eval_shape(exp.initial_state, p)
    nx = math.prod(x0.shape)
    nu = len(exp.plant.input_names)
    r = jax.eval_shape(
        lambda p, x: exp.plant.response(0.0, x, jax.numpy.zeros(nu), p["plant"]), p, x0
    )
    nr = math.prod(r.shape)
    per_sample = 8 * (1 + nx + nu + 3 * nr + 1 + len(exp.error_names) + 16)
    return per_sample * (settings.n_cycles // settings.save_every)


def check_run_size(
    exp: Experiment,
    params: Mapping[str, Any],
    settings: Settings,
    n_runs: int,
    out: Path,
    trajectories: bool,
) -> None:
    """Refuse, before computing, a run whose trajectories cannot fit in memory (they are held
    until written, about three copies while writing) or whose ``trajectories.npz`` cannot fit
    on the output's disk; the message names both sizes and the way to shrink them."""
    if not n_runs:  # an experiment of chapter analysis only (plants-gallery)
        return
    per_run = trajectory_bytes(exp, params, settings)
    need = 3 * per_run * n_runs
    avail = available_memory()
    hint = "use --save-every N, a shorter --horizon, or fewer --controllers/--cases"
    if avail is not None and need > MEMORY_SHARE * avail:
        raise UsageError(
            f"{n_runs} run(s) of {settings.n_cycles} cycles would hold about {_bytes(need)} of "
            f"trajectories in memory, more than half of the {_bytes(avail)} available; {hint}"
        )
    if trajectories:
        free = free_disk(out)
        if per_run * n_runs > free:
            raise UsageError(
                f"trajectories.npz would take about {_bytes(per_run * n_runs)}, more than the "
                f"{_bytes(free)} free where --out {str(out)!r} goes; {hint}, or --no-trajectories"
            )


def load_run_file(path: str) -> tuple[str, list[tuple[str, Any, Any, str]], list[str] | None]:
    """A run config (TOML): ``experiment``, optional ``controllers`` (list), ``[sim]``
    settings and ``[set]`` parameters (numbers, or lists for list-valued parameters such as a
    ζ schedule).  Returns the experiment, the assignments and the controllers."""
    from rfpt_jax.sweep import SweepConfigError, load_toml

    try:
        src = load_toml(path, "run file", SweepConfigError)
    except SweepConfigError as e:
        raise UsageError(str(e)) from None
    extra = sorted(set(src) - {"experiment", "controllers", "sim", "set"})
    if extra:
        raise UsageError(f"{path}: unknown key {extra[0]!r}; known: controllers, experiment, "
                         "set, sim")  # fmt: skip
    name = src.get("experiment")
    if not isinstance(name, str):
        raise UsageError(f"{path}: experiment: expected an experiment name")
    controllers = src.get("controllers")
    if controllers is not None and (
        not isinstance(controllers, list) or not all(isinstance(c, str) for c in controllers)
    ):
        raise UsageError(f"{path}: controllers: expected a list of names")
    assignments: list[tuple[str, Any, Any, str]] = []  # (path, value, raw, where)
    for table, prefix in (("sim", "sim."), ("set", "")):
        t = src.get(table, {})
        if not isinstance(t, Mapping):
            raise UsageError(f"{path}: {table}: expected a table")
        for key, value in t.items():
            if isinstance(value, bool):
                raise UsageError(f"{path}: {table}.{key}: {value!r} is not a number")
            if isinstance(value, float) and not math.isfinite(value):
                raise UsageError(f"{path}: {table}.{key}: {value!r} is not a finite number")
            assignments.append((prefix + key, value, value, f"{path}: {table}.{key}"))
    return name, assignments, controllers


def parse_cases(text: str | None, exp: Experiment, sets: Sequence[str]) -> tuple[str, ...]:
    """The ``--cases`` list (empty: all); a ``--set`` that every selected case overrides would
    have no effect and is refused."""
    known = [c.name for c in exp.cases]
    if text is None:
        chosen: tuple[str, ...] = ()
    elif not known:
        raise UsageError(f"--cases: experiment {exp.name!r} has no cases")
    else:
        names = [c.strip() for c in text.split(",") if c.strip()]
        if not names:
            raise UsageError("--cases: no case named")
        unknown = [c for c in names if c not in known]
        if unknown:
            raise UsageError(
                f"unknown case {', '.join(map(repr, unknown))}; known: {', '.join(known)}"
            )
        chosen = tuple(dict.fromkeys(names))
    selected = [exp.case(n) for n in (chosen or known)]
    for text_set in sets:
        path = text_set.partition("=")[0].strip()
        if selected and all(path in c.overrides for c in selected):
            raise UsageError(
                f"--set {path}: every selected case of {exp.name} sets this parameter "
                f"({', '.join(c.name for c in selected)}), so it would have no effect"
            )
    return chosen


# --------------------------------------------------------------------------- output


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3e}"
    return str(v)


def _print_row(cells: Sequence[str], widths: Sequence[int]) -> None:
    parts = [
        c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    ]
    print("  ".join(parts), flush=True)


def write_outputs(
    out: Path,
    exp: Experiment,
    summary: dict[str, Any],
    runs: Mapping[str, ControllerRun],
    params: Mapping[str, Any],
    settings: Settings,
    *,
    force: bool = False,
    trajectories: bool = True,
    protect: Sequence[str] = (),
) -> None:
    """Write summary, figures and (unless ``trajectories=False``) trajectories to ``out``
    atomically (temp dir + rename; see :mod:`rfpt_jax.outputs`)."""
    from rfpt_jax import report

    series = report.collect_series(exp, runs, params)
    flat = report.flatten_runs(exp, runs)
    with atomic_directory(out, "run", force=force, protect=protect) as tmp:
        if exp.extend is not None:  # chapter analysis: adds figures and summary keys
            exp.extend(tmp, summary, params, settings)
        write_json(tmp / "summary.json", summary)
        report.write_figures(tmp, exp, series, settings)
        if trajectories:
            arrays: dict[str, np.ndarray] = {
                "state_names": np.asarray(exp.plant.state_names),
                "error_names": np.asarray(exp.error_names),
            }
            for name, run in flat.items():
                tr = run.result.trajectory
                assert tr is not None
                for field in ("t", "states", "u", "r_d", "r", "r_obs"):
                    arrays[f"{name}/{field}"] = np.asarray(getattr(tr, field))
                arrays[f"{name}/errors"] = series[name].errors
                if tr.aux is not None and tr.aux.shape[-1]:  # controller diagnostics (tuning)
                    arrays[f"{name}/aux"] = np.asarray(tr.aux)
            np.savez(tmp / "trajectories.npz", **arrays)


def execute(plan: RunPlan) -> dict[str, Any]:
    """Simulate the plan's controllers, print the table and claims, write the outputs."""
    from rfpt_jax.experiments.base import (
        nest,
        planned_runs,
        run_key,
        run_params,
        simulate_controller,
        summary,
    )

    exp = plan.experiment
    s = plan.settings
    unit = exp.time_unit
    en = exp.error_names[0]
    pairs = planned_runs(exp, plan.controllers, plan.cases)
    keys = [run_key(c, case) for c, case in pairs]
    n_cases = len({case for _, case in pairs if case is not None})
    print(
        f"{exp.name}: {len(plan.controllers)} controller(s)"
        + (f", {n_cases} case(s), {len(pairs)} run(s)" if exp.cases else "")
        + f", dt_cycle={s.dt_cycle:g} {unit}, "
        f"horizon={s.horizon:g} {unit} ({s.n_cycles} cycles, {s.substeps} substeps), "
        f"window=[{s.window[0]:g}, {s.window[1]:g}] {unit}",
        flush=True,
    )
    head = ["controller", f"rms_{en}", f"max_abs_{en}", "diverged", "compile_s", "run_s"]
    widths = [max([10, *(len(k) for k in keys)])] + [12] * 3 + [9, 9]
    if pairs:  # an experiment may have no controllers (plants-gallery)
        _print_row(head, widths)
    by_pair: dict[tuple[str, str | None], ControllerRun] = {}
    for (ctrl, case), name in zip(pairs, keys, strict=True):
        run = simulate_controller(exp, ctrl, run_params(exp, plan.params, case), s)
        by_pair[(ctrl, case)] = run
        m = run.metrics
        div = _fmt(m["diverged"]) + (
            f" @{m['diverged_at_s']:.3g}s" if m["diverged_at_s"] is not None else ""
        )
        empty = not m["window_samples"]  # diverged before the window: nothing measured
        _print_row(
            [
                name,
                "-" if empty else _fmt(m[f"rms_{en}"]),
                "-" if empty else _fmt(m[f"max_abs_{en}"]),
                div,
                f"{run.compile_s:.2f}",
                f"{run.run_s:.2f}",
            ],
            widths,
        )

    runs = nest(exp, by_pair)
    result = summary(exp, runs, s)
    result["params"] = plan.params
    result["labels"] = {k: v for k, v in exp.labels.items() if k in runs}

    if result["claims"]:
        print("claims:")
        for c in result["claims"]:
            verdict = "HOLDS" if c["holds"] else "FAILS"
            print(f"  [{verdict}] {c['claim']}: measured {_fmt(c['measured'])}")
    total = sum(r.compile_s + r.run_s for r in by_pair.values())
    print(f"simulation wall time: {total:.2f} s", flush=True)

    write_outputs(plan.out, exp, result, runs, plan.params, s, force=plan.force,
                  trajectories=plan.trajectories, protect=plan.inputs)  # fmt: skip
    print(f"wrote {plan.out}")
    return result


# --------------------------------------------------------------------------- entry


def cmd_list() -> int:
    """Print one line per experiment: name and description."""
    from rfpt_jax.experiments import EXPERIMENTS

    width = max(len(n) for n in EXPERIMENTS)
    for name, exp in EXPERIMENTS.items():
        print(f"{name.ljust(width)}  {exp.description}")
    return 0


def _devices(text: str) -> list:
    import jax

    devices = jax.devices()
    if text == "all":
        return devices
    try:
        n = int(text)
    except ValueError:
        raise UsageError(f"--devices: expected 'all' or a number, got {text!r}") from None
    if not 1 <= n <= len(devices):
        raise UsageError(f"--devices {n}: this machine has {len(devices)} device(s)")
    return devices[:n]


def _progress_bar():
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        transient=False,
    )


def _dask_client(args: argparse.Namespace):
    """A Dask client for ``--dask-workers`` or ``--scheduler`` (and the local cluster to close),
    or one line naming the missing extra or the address that does not answer."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UsageError(
            "--dask-workers/--scheduler need the 'distributed' package: "
            "pip install 'rfpt_jax[dask]'"
        ) from None
    if args.scheduler:
        try:
            return Client(args.scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError, ValueError, TypeError) as e:
            reason = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise UsageError(f"--scheduler {args.scheduler!r}: cannot connect: {reason}") from None
    cluster = LocalCluster(n_workers=args.dask_workers, threads_per_worker=1, processes=True)
    return Client(cluster), cluster


def cmd_sweep(args: argparse.Namespace) -> int:
    """``rfpt sweep``: validate everything, then run the blocks with a progress bar."""
    from rfpt_jax import sweep

    sweep.use_all_cpu_cores()
    try:
        cfg = sweep.load_config(args.config)
        if args.dask_workers is not None and args.dask_workers < 1:
            raise UsageError(f"--dask-workers: must be positive, got {args.dask_workers}")
        if args.dask_workers is not None and args.scheduler:
            raise UsageError("--dask-workers and --scheduler exclude each other")
        devices = _devices(args.devices)
        sweep.check_chunk(args.chunk, len(devices))
        check_target(args.out, "sweep", force=args.force, protect=(args.config,))
    except (sweep.SweepConfigError, OutputError) as e:
        raise UsageError(str(e)) from None
    n_cycles = int(round(cfg.horizon / cfg.dt_cycle))
    print(
        f"{cfg.experiment} {cfg.controller}: {cfg.size} points "
        f"({' x '.join(f'{a.name}[{len(a.values)}]' for a in cfg.axes)}), {n_cycles} cycles each",
        flush=True,
    )

    def warn(line: str) -> None:
        print(f"{PROG}: warning: {line}", file=sys.stderr, flush=True)

    client = cluster = None
    if args.dask_workers is not None or args.scheduler:
        client, cluster = _dask_client(args)
    with _progress_bar() as bar:
        task = bar.add_task("blocks", total=None)

        def progress(done: int, total: int, seconds: float) -> None:
            bar.update(task, completed=done, total=total)

        try:
            if client is not None:
                plan = sweep.run_sweep_dask(cfg, args.out, client, chunk=args.chunk,
                                            progress=progress, force=args.force,
                                            log=warn)  # fmt: skip
            else:
                plan = sweep.run_sweep(cfg, args.out, chunk=args.chunk, devices=devices,
                                       progress=progress, force=args.force, log=warn)  # fmt: skip
        except sweep.SweepConfigError as e:
            raise UsageError(str(e)) from None
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
    counts = sweep.class_counts(plan)
    print("classes: " + ", ".join(f"{c} {n}" for c, n in counts.items()))
    print(f"timings: {sweep.read_attrs(plan).get('timings')}")
    print(f"wrote {plan.store}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """``rfpt tune``: validate the config, optimise, write the outputs atomically."""
    import dataclasses as dc
    import time

    from rfpt_jax import tune, tune_report

    try:
        cfg = tune.load_config(args.config)
    except tune.TuneConfigError as e:
        raise UsageError(str(e)) from None
    if args.steps is not None:
        steps = parse_number(args.steps, "--steps")
        if not steps.is_integer() or steps < 1:
            raise UsageError(f"--steps: expected a positive integer, got {args.steps!r}")
        cfg = dc.replace(cfg, steps=int(steps))
    out = Path(args.out)
    try:
        check_target(out, "tune", force=args.force, protect=(args.config,))
    except OutputError as e:
        raise UsageError(str(e)) from None
    t0 = time.perf_counter()
    print(
        f"{cfg.run.experiment} {cfg.run.controller}: tuning "
        f"{', '.join(p.name + ' (' + p.space + ')' for p in cfg.params)}; {cfg.starts} start(s), "
        f"{len(cfg.scenarios)} scenario(s), {cfg.n_cycles} cycles, {cfg.optimizer} x {cfg.steps}"
        f", checkpoint {cfg.checkpoint or 'off'}",
        flush=True,
    )
    problem = tune.build_problem(cfg)
    result = tune.optimise(problem, log=lambda line: print(line, flush=True))
    bad = [s for s, st in enumerate(result.status) if st != "finished"]
    if len(bad) == cfg.starts and all(result.stopped_at[s] == 0 for s in bad):
        raise UsageError(
            f"{args.config}: every start is non-finite at its initial point "
            f"({', '.join(sorted(set(result.status)))}): nothing to tune; nothing written"
        )
    for s in bad:
        print(f"{PROG}: warning: start {s} stopped at step {result.stopped_at[s]}: "
              f"{result.status[s]} (reported in tuned.json)", file=sys.stderr)  # fmt: skip
    cost = tune.gradient_cost(problem)
    summary = tune_report.summarize(problem, result, cost, {"total": time.perf_counter() - t0})
    best = tune.start(result.best_theta, summary["best_start"])
    with atomic_directory(out, "tune", force=args.force, protect=(args.config,)) as tmp:
        write_json(tmp / "tuned.json", summary)
        (tmp / "run.toml").write_text(tune_report.run_config(problem, best))
        tune_report.write_figures(tmp, problem, result, summary)
    tune_report.print_summary(summary)
    print(
        f"gradient {cost['gradient_s']:.3g} s = {cost['gradient_over_forward']:.1f} x forward "
        f"{cost['forward_s']:.3g} s; gradient temp memory {cost['gradient_temp_bytes']} B"
    )
    print(f"wrote {out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from rfpt_jax import sweep_report

    try:
        index = sweep_report.write_report(args.directory)
    except sweep_report.ReportError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {index}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rfpt`` console script; returns the exit code.

    A user's mistake, and a file-system or environment problem the user can fix (a read-only
    or full disk, an unreachable scheduler), is one ``rfpt: error:`` line and exit code 2;
    Ctrl-C is one line and exit code 130.  Neither leaves a half-written output behind.
    """
    enable_x64()  # before any jax array exists: RFPT cancels catastrophically in float32
    enable_compilation_cache()  # a second identical run or sweep skips XLA compilation
    if hasattr(signal, "SIGXFSZ"):  # a file-size limit: EFBIG from write(), not a dead process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:  # argparse usage error (2) or --help (0)
        return e.code if isinstance(e.code, int) else EXIT_USAGE
    try:
        if args.command == "list":
            return cmd_list()
        if args.command == "sweep":
            return cmd_sweep(args)
        if args.command == "report":
            return cmd_report(args)
        if args.command == "tune":
            return cmd_tune(args)
        execute(plan_run(args))
        return 0
    except (UsageError, OutputError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:
        print(f"{PROG}: error: {_os_error(e)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing half-written was left behind", file=sys.stderr)
        return EXIT_INTERRUPTED


def _os_error(e: OSError) -> str:
    """``'/path': No space left on device`` (the path and the system's reason)."""
    where = e.filename if e.filename is not None else None
    reason = e.strerror or str(e) or type(e).__name__
    return f"{str(where)!r}: {reason}" if where is not None else reason


if __name__ == "__main__":
    sys.exit(main())
