"""Command line: ``rfpt list``, ``run``, ``sweep``, ``report``, ``tune``: it parses and prints,
the work is the library's (:func:`rfpt_jax.experiments.runner.run_experiment`,
:func:`rfpt_jax.sweep.run_sweep`, :func:`rfpt_jax.tune.tune`).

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

``EXPERIMENT`` is a registered name (``rfpt list``), ``package.module:ATTR`` or
``path/to/file.py:ATTR`` (relative to the current directory).  ``rfpt run FILE.toml`` reads a
run config instead: ``experiment`` (a reference relative to the file),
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

A command imports only what it uses (:mod:`rfpt_jax.lazy`; ``docs/engine.md`` lists what):
``--help``, ``list`` and ``report`` no JAX (``list`` reads the thesis's experiments from the
registry's static metadata), ``run`` no sweep, atlas or tune code.
"""

from __future__ import annotations

import argparse
import gc
import os
import signal
import socket
import sys
from collections.abc import Sequence

from rfpt_jax import interrupts, lazy
from rfpt_jax.errors import ConfigError, ReportError, ShapeError
from rfpt_jax.experiments.registry import ExperimentError, info, names
from rfpt_jax.outputs import OutputError, check_target
from rfpt_jax.usercode import UserCodeError

# imported by the commands that use them, on first use
jax = lazy.load("jax")
rich_progress = lazy.load("rich.progress")
compile_cache = lazy.load("rfpt_jax.compile_cache")
precision = lazy.load("rfpt_jax.precision")
runner = lazy.load("rfpt_jax.experiments.runner")
sweep = lazy.load("rfpt_jax.sweep")
sweep_report = lazy.load("rfpt_jax.sweep.report")
drawpool = lazy.load("rfpt_jax.drawpool")
tune = lazy.load("rfpt_jax.tune")

PROG = "rfpt"
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
#: seconds to wait for a ``--scheduler`` to answer
SCHEDULER_TIMEOUT_S = 5


class UsageError(Exception):
    """A mistake in the command line; reported as one ``rfpt: error:`` line, exit code 2."""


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


# --------------------------------------------------------------------------- commands


def cmd_list() -> int:
    """Print one line per experiment: name and description (the thesis's, this process's,
    then those installed packages register through the ``rfpt_jax.experiments`` entry points)."""
    known = names()
    width = max(len(n) for n in known)
    for name in known:
        try:
            text = info(name).description
        except ExperimentError as e:
            text = f"(does not load: {e})"
        print(f"{name.ljust(width)}  {text}")
    return 0


def _start_jax() -> None:
    """What every command that simulates sets first: float64 (importing rfpt_jax did already;
    kept for a caller that turned it off) and the persistent compilation cache (a second
    identical run or sweep skips XLA compilation).  JAX is first imported here, with Ctrl-C
    deferred to the end of it (:func:`rfpt_jax.interrupts.deferred`: an interrupt inside
    jaxlib's initialisation aborts the process)."""
    with interrupts.deferred():
        precision.enable_x64()
        compile_cache.enable_compilation_cache(warn=_warn)  # faults: one warning line


#: the module ``rfpt run``'s figure workers import (with matplotlib) while the run imports JAX
#: and computes
RUN_FIGURES = "rfpt_jax.run_figures"


def cmd_run(args: argparse.Namespace) -> int:
    """``rfpt run``: everything is validated before anything is simulated or written.  Its
    figures are drawn by workers forked first, before JAX is imported, one per core: the run's
    own process then never imports matplotlib, and draws a figure itself only when every
    worker is busy or not yet ready."""
    with drawpool.DrawPool(drawpool.draw_workers(), preload=RUN_FIGURES) as pool:
        _start_jax()
        _run(args, pool)
    return 0


def _run(args: argparse.Namespace, pool: drawpool.DrawPool) -> None:
    runner.run_experiment(
        args.experiment,
        out=runner.DEFAULT_OUT if args.out is None else args.out,
        sets=args.sets,
        horizon=args.horizon,
        save_every=args.save_every,
        controllers=args.controllers,
        cases=args.cases,
        force=args.force,
        trajectories=not args.no_trajectories,
        log=lambda line: print(line, flush=True),
        pool=pool,
    )


def _devices(text: str) -> list:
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
    return rich_progress.Progress(
        "[progress.description]{task.description}",
        rich_progress.BarColumn(),
        rich_progress.MofNCompleteColumn(),
        rich_progress.TimeElapsedColumn(),
        transient=False,
    )


def _check_reachable(address: str) -> None:
    """A ``tcp://HOST:PORT`` (or ``HOST:PORT``) scheduler must accept a TCP connection within
    :data:`SCHEDULER_TIMEOUT_S`; checked with a plain socket before Dask starts its own event
    loop (which, on a loaded machine, can itself take longer than the timeout)."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme != "tcp":  # tls://, inproc://, ucx://: left to Dask
        return
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"--scheduler {address!r}: expected tcp://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), SCHEDULER_TIMEOUT_S).close()
    except OSError as e:
        reason = e.strerror or str(e) or type(e).__name__
        raise UsageError(f"--scheduler {address!r}: cannot connect: {reason}") from None


def _dask_client(args: argparse.Namespace):
    """A Dask client for ``--dask-workers`` or ``--scheduler`` (and the local cluster to close),
    or one line naming the missing extra or the address that does not answer."""
    try:
        from distributed import Client, LocalCluster  # the optional extra rfpt_jax[dask]
    except ImportError:
        raise UsageError(
            "--dask-workers/--scheduler need the 'distributed' package: "
            "pip install 'rfpt_jax[dask]'"
        ) from None
    if args.scheduler:
        _check_reachable(args.scheduler)
        try:
            return Client(args.scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError, ValueError, TypeError) as e:
            reason = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise UsageError(f"--scheduler {args.scheduler!r}: cannot connect: {reason}") from None
    cluster = LocalCluster(n_workers=args.dask_workers, threads_per_worker=1, processes=True)
    return Client(cluster), cluster


def _warn(line: str) -> None:
    print(f"{PROG}: warning: {line}", file=sys.stderr, flush=True)


def cmd_sweep(args: argparse.Namespace) -> int:
    """``rfpt sweep``: validate everything, then run the blocks with a progress bar."""
    sweep.use_all_cpu_cores()  # before JAX's backend starts
    _start_jax()
    cfg = sweep.load_config(args.config)
    if args.dask_workers is not None and args.dask_workers < 1:
        raise UsageError(f"--dask-workers: must be positive, got {args.dask_workers}")
    if args.dask_workers is not None and args.scheduler:
        raise UsageError("--dask-workers and --scheduler exclude each other")
    devices = _devices(args.devices)
    sweep.check_chunk(args.chunk, len(devices))
    check_target(args.out, "sweep", force=args.force, protect=(args.config,))
    n_cycles = sorted({cfg.for_part(c, s).n_cycles for c, s in cfg.parts()})
    cycles = f"{n_cycles[0]}" if len(n_cycles) == 1 else f"{n_cycles[0]} to {n_cycles[-1]}"
    who = ", ".join(cfg.controllers or (cfg.controller,))
    refined = "" if cfg.refine is None else f", refined {cfg.refine.levels} levels"
    print(
        f"{cfg.experiment} {who}: {cfg.size * len(cfg.controllers or (1,))} points "
        f"({' x '.join(f'{a.name}[{len(a.values)}]' for a in cfg.axes)}{refined}), "
        f"{cycles} cycles each",
        flush=True,
    )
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
                                            log=_warn)  # fmt: skip
            else:
                plan = sweep.run_sweep(cfg, args.out, chunk=args.chunk, devices=devices,
                                       progress=progress, force=args.force, log=_warn)  # fmt: skip
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
    counts = sweep.class_counts(plan)
    over = "" if cfg.uncertainty is None else " (over grid points x samples)"
    print(f"classes{over}: " + ", ".join(f"{c} {n}" for c, n in counts.items()))
    print(f"timings: {sweep.read_attrs(plan).get('timings')}")
    print(f"wrote {getattr(plan, 'result', plan.store)}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """``rfpt tune``: validate the config and --out, optimise, write the outputs atomically."""
    _start_jax()
    steps = None
    if args.steps is not None:
        n = runner.parse_number(args.steps, "--steps")
        if not n.is_integer() or n < 1:
            raise UsageError(f"--steps: expected a positive integer, got {args.steps!r}")
        steps = int(n)
    tune.tune(
        args.config,
        args.out,
        steps=steps,
        force=args.force,
        log=lambda line: print(line, flush=True),
        warn=_warn,
    )
    print(f"wrote {args.out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``rfpt report``: the heatmaps drawn on every core, by workers forked with the report's
    modules imported and before the store is read (zarr's thread would then keep them off)."""
    write = sweep_report.write_report
    with drawpool.DrawPool(drawpool.draw_workers()) as pool:
        index = write(args.directory, pool=pool)
    print(f"wrote {index}")
    return 0


COMMANDS = {"list": lambda args: cmd_list(), "run": cmd_run, "sweep": cmd_sweep,
            "tune": cmd_tune, "report": cmd_report}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rfpt`` command; returns the exit code.

    A user's mistake (a bad option, config, reference or shape), and a file-system or
    environment problem the user can fix (a read-only or full disk, an unreachable scheduler),
    is one ``rfpt: error:`` line and exit code 2; Ctrl-C, in any phase from parsing the command
    line on, is one line and exit code 130.  Neither leaves a half-written output behind.
    """
    try:
        with interrupts.delivered():  # a Ctrl-C Python swallows (a gc callback) is raised again
            return _main(argv)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing half-written was left behind", file=sys.stderr)
        return EXIT_INTERRUPTED


def console() -> None:
    """The ``rfpt`` console script: :func:`main` on ``sys.argv``.  After Ctrl-C (the outputs
    already cleaned up) the process ends at once with 130: JAX's compile and dispatch threads,
    interrupted mid-work, can crash the interpreter's shutdown (a segfault, -11).

    The heap is frozen (``gc.freeze``) before the exit, so the interpreter's finalization skips
    its full garbage collections over everything the command imported: 0.5 s of a short
    ``rfpt run`` and 0.9 s of the README sweep (``docs/engine.md``, round 5).  The exit hooks
    still run; what the collections would have freed, the exit frees."""
    code = main()
    gc.freeze()
    if code == EXIT_INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def _main(argv: Sequence[str] | None) -> int:
    if hasattr(signal, "SIGXFSZ"):  # a file-size limit: EFBIG from write(), not a dead process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:  # argparse usage error (2) or --help (0)
        return e.code if isinstance(e.code, int) else EXIT_USAGE
    try:
        return COMMANDS[args.command](args)
    except (UsageError, ConfigError, OutputError, ShapeError, ReportError, UserCodeError,
            ExperimentError) as e:  # fmt: skip
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:
        print(f"{PROG}: error: {_os_error(e)}", file=sys.stderr)
        return EXIT_USAGE


def _os_error(e: OSError) -> str:
    """``'/path': No space left on device`` (the path and the system's reason)."""
    where = e.filename if e.filename is not None else None
    reason = e.strerror or str(e) or type(e).__name__
    return f"{str(where)!r}: {reason}" if where is not None else reason


if __name__ == "__main__":
    console()
