"""One runner for every experiment: ``rfpt run`` and :func:`run_experiment`.

:func:`plan_run` validates everything a run needs before anything is simulated (the
experiment by reference, ``--set`` values, settings, controllers, cases, the output directory
and whether the trajectories fit in memory and on disk); :func:`execute` simulates every
(controller, case) pair with :func:`rfpt_jax.experiments.base.simulate_controllers`, reports the
table and the claims, and writes ``summary.json``, the figures and ``trajectories.npz``
atomically (:mod:`rfpt_jax.outputs`).  ``rfpt run FILE.toml`` reads a run config:
``experiment``, optional ``controllers``, ``[sim]`` settings and ``[set]`` parameters.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rfpt_jax import drawpool, report
from rfpt_jax.config import ConfigError, load_toml
from rfpt_jax.experiments.base import (
    ControllerRun,
    Experiment,
    Settings,
    case_settings,
    nest,
    planned_runs,
    run_key,
    run_params,
    simulate_controllers,
    summary,
)
from rfpt_jax.experiments.registry import ExperimentError, resolve
from rfpt_jax.outputs import OutputError, atomic_directory, check_target, write_json
from rfpt_jax.params import ParameterPathError, as_arrays, set_path
from rfpt_jax.resources import available_memory, free_disk
from rfpt_jax.resources import human_bytes as _bytes
from rfpt_jax.usercode import traced


class RunError(ConfigError):
    """A run that cannot start (a user's mistake); the message is one line."""


class _DefaultOut:
    """The type of :data:`DEFAULT_OUT`."""

    def __repr__(self) -> str:
        return "DEFAULT_OUT"


#: ``out=DEFAULT_OUT``: write into ``runs/<experiment name>`` (what ``rfpt run`` does without
#: ``--out``); ``out=None`` writes nothing
DEFAULT_OUT = _DefaultOut()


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


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """A fully validated ``rfpt run``: nothing here can fail for a user's reason any more."""

    experiment: Experiment
    params: dict[str, Any]
    settings: Settings
    controllers: tuple[str, ...]
    out: Path | None  # None: nothing is written
    cases: tuple[str, ...] = ()  # selected cases of an experiment with cases (empty: all)
    force: bool = False  # replace --out even when it is not an earlier run's output
    trajectories: bool = True  # write trajectories.npz
    inputs: tuple[str, ...] = ()  # files the run reads (never inside --out)


def parse_number(text: str, what: str) -> float:
    """``text`` as a finite float, or :class:`RunError` naming ``what``."""
    try:
        value = float(text.strip())
    except ValueError:
        raise RunError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise RunError(f"{what}: {text!r} is not a finite number")
    return value


def parse_assignment(text: str) -> tuple[str, str]:
    """Split ``PATH=VALUE`` at the first ``=``."""
    path, sep, value = text.partition("=")
    path = path.strip()
    if not sep or not path:
        raise RunError(f"--set {text!r}: expected PATH=VALUE (e.g. rfpt.G2.A=0.02)")
    if not value.strip():
        raise RunError(f"--set {text!r}: missing value after '='")
    return path, value


def _pick(text: str, known: Sequence[str], what: str) -> tuple[str, ...]:
    """The names of a comma-separated ``--{what}s`` list, in order without repeats; each must
    be one of ``known``."""
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise RunError(f"--{what}s: no {what} named")
    unknown = [c for c in names if c not in known]
    if unknown:
        raise RunError(f"unknown {what} {', '.join(map(repr, unknown))}; known: {', '.join(known)}")
    return tuple(dict.fromkeys(names))


def parse_controllers(text: str | None, known: Sequence[str]) -> tuple[str, ...]:
    """The ``--controllers`` list, in the given order without repeats; all if ``None``."""
    return tuple(known) if text is None else _pick(text, known, "controller")


def plan_run(
    experiment: str | Experiment,
    *,
    sets: Sequence[str] = (),
    horizon: str | float | None = None,
    save_every: str | int | None = None,
    controllers: str | Sequence[str] | None = None,
    cases: str | Sequence[str] | None = None,
    out: str | os.PathLike | _DefaultOut | None = None,
    force: bool = False,
    trajectories: bool = True,
) -> RunPlan:
    """Validate everything a run needs; raise :class:`RunError` on the first mistake.

    ``experiment``: an :class:`Experiment`, a reference (a name, ``package.module:ATTR``,
    ``path/to/file.py:ATTR`` relative to the current directory) or a run config ``FILE.toml``;
    ``sets``: ``"PATH=VALUE"`` strings (``sim.dt_cycle=...`` for settings); ``controllers`` and
    ``cases``: names (or one comma-separated string); ``out``: the output directory,
    :data:`DEFAULT_OUT` for ``runs/NAME``, or ``None`` to write nothing (the summary is only
    returned).
    """
    name, assignments, file_controllers = experiment, [], None
    inputs: tuple[str, ...] = ()
    relative_to = None  # a file reference on the command line: relative to the current directory
    if isinstance(name, str) and name.endswith(".toml"):
        name, assignments, file_controllers = load_run_file(name)
        inputs = (experiment,)
        relative_to = Path(experiment).resolve().parent
    try:
        exp = resolve(name, relative_to=relative_to)  # shapes checked: before compiling
    except ExperimentError as e:
        raise RunError(str(e)) from None
    controllers = _names(controllers)
    cases = _names(cases)

    params: dict[str, Any] = dict(exp.params)
    sim: dict[str, float | int] = {}
    for text in sets:
        path, raw = parse_assignment(text)
        where = f"--set {path}"
        assignments.append((path, parse_number(raw, where), raw, where))
    for path, value, raw, where in assignments:
        if path.startswith("sim."):
            key = path[len("sim.") :]
            if key not in SIM_KEYS:
                raise RunError(
                    f"{where}: unknown setting {path!r}; known: "
                    f"{', '.join('sim.' + k for k in SIM_KEYS)}"
                )
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise RunError(f"{where}: {raw!r} is not a number")
            if SIM_KEYS[key]:
                if not float(value).is_integer():
                    raise RunError(f"{where}: {str(raw).strip()!r} is not an integer")
                value = int(value)
            sim[key] = value
            continue
        try:
            params = set_path(params, path, value)
        except ParameterPathError as e:
            raise RunError(f"{where}: {e}") from None
        except ValueError as e:
            raise RunError(f"{where}: {e}") from None

    if horizon is not None:
        sim["horizon"] = parse_number(str(horizon), "--horizon")
    if save_every is not None:
        n = parse_number(str(save_every), "--save-every")
        if not n.is_integer() or n < 1:
            raise RunError(f"--save-every: expected a positive integer, got {save_every!r}")
        sim["save_every"] = int(n)
    settings = dataclasses.replace(exp.settings, **sim)
    try:
        settings.validate()
    except ValueError as e:
        raise RunError(str(e)) from None

    if controllers is None and file_controllers is not None:
        controllers = ",".join(file_controllers)
    controllers = parse_controllers(controllers, list(exp.controllers))
    cases = parse_cases(cases, exp, sets)

    pairs = planned_runs(exp, controllers, cases)
    if not pairs and exp.extend is None:
        raise RunError("nothing to run: no selected controller runs in the selected cases")

    if isinstance(out, _DefaultOut):
        out = Path("runs") / exp.name
    elif out is not None:
        out = Path(out)
    if out is not None:
        try:
            check_target(out, "run", force=force, protect=inputs)
        except OutputError as e:
            raise RunError(str(e)) from None
    check_run_size(exp, params, settings, len(pairs), out, trajectories and out is not None)
    return RunPlan(exp, params, settings, controllers, out, cases, force, trajectories, inputs)


def trajectory_bytes(exp: Experiment, params: Mapping[str, Any], settings: Settings) -> int:
    """Bytes of one run's saved trajectory (``t``, states, ``u``, ``r_d``, ``r``, ``r_obs``,
    ``|G'|``, the errors), from the plant's dimensions; the controller's diagnostics ``aux``
    are counted as 16 values a sample (the ch. 7 tuning keeps 12)."""

    p = as_arrays(params)
    nu = len(exp.plant.input_names)
    with traced("the experiment's initial state and plant response"):
        x0 = jax.eval_shape(exp.initial_state, p)
        r = jax.eval_shape(
            lambda p, x: exp.plant.response(0.0, x, jax.numpy.zeros(nu), p["plant"]), p, x0
        )
    nx = math.prod(x0.shape)
    nr = math.prod(r.shape)
    per_sample = 8 * (1 + nx + nu + 3 * nr + 1 + len(exp.error_names) + 16)
    return per_sample * (settings.n_cycles // settings.save_every)


def check_run_size(
    exp: Experiment,
    params: Mapping[str, Any],
    settings: Settings,
    n_runs: int,
    out: Path | None,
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
        raise RunError(
            f"{n_runs} run(s) of {settings.n_cycles} cycles would hold about {_bytes(need)} of "
            f"trajectories in memory, more than half of the {_bytes(avail)} available; {hint}"
        )
    if trajectories and out is not None:
        free = free_disk(out)
        if per_run * n_runs > free:
            raise RunError(
                f"trajectories.npz would take about {_bytes(per_run * n_runs)}, more than the "
                f"{_bytes(free)} free where --out {str(out)!r} goes; {hint}, or --no-trajectories"
            )


def load_run_file(path: str) -> tuple[str, list[tuple[str, Any, Any, str]], list[str] | None]:
    """A run config (TOML): ``experiment``, optional ``controllers`` (list), ``[sim]``
    settings and ``[set]`` parameters (numbers, or lists for list-valued parameters such as a
    ζ schedule).  Returns the experiment, the assignments and the controllers."""
    src = load_toml(path, "run file", RunError)
    extra = sorted(set(src) - {"experiment", "controllers", "sim", "set"})
    if extra:
        raise RunError(f"{path}: unknown key {extra[0]!r}; known: controllers, experiment, "
                         "set, sim")  # fmt: skip
    name = src.get("experiment")
    if not isinstance(name, str):
        raise RunError(f"{path}: experiment: expected an experiment name")
    controllers = src.get("controllers")
    if controllers is not None and (
        not isinstance(controllers, list) or not all(isinstance(c, str) for c in controllers)
    ):
        raise RunError(f"{path}: controllers: expected a list of names")
    assignments: list[tuple[str, Any, Any, str]] = []  # (path, value, raw, where)
    for table, prefix in (("sim", "sim."), ("set", "")):
        t = src.get(table, {})
        if not isinstance(t, Mapping):
            raise RunError(f"{path}: {table}: expected a table")
        for key, value in t.items():
            if isinstance(value, bool):
                raise RunError(f"{path}: {table}.{key}: {value!r} is not a number")
            if isinstance(value, float) and not math.isfinite(value):
                raise RunError(f"{path}: {table}.{key}: {value!r} is not a finite number")
            assignments.append((prefix + key, value, value, f"{path}: {table}.{key}"))
    return name, assignments, controllers


def parse_cases(text: str | None, exp: Experiment, sets: Sequence[str]) -> tuple[str, ...]:
    """The ``--cases`` list (empty: all); a ``--set`` that every selected case overrides would
    have no effect and is refused."""
    known = [c.name for c in exp.cases]
    if text is None:
        chosen: tuple[str, ...] = ()
    elif not known:
        raise RunError(f"--cases: experiment {exp.name!r} has no cases")
    else:
        chosen = _pick(text, known, "case")
    selected = [exp.case(n) for n in (chosen or known)]
    for text_set in sets:
        path = text_set.partition("=")[0].strip()
        if selected and all(path in c.overrides for c in selected):
            raise RunError(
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


def _row(cells: Sequence[str], widths: Sequence[int]) -> str:
    parts = [
        c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    ]
    return "  ".join(parts)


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
    pool: drawpool.DrawPool | None = None,
) -> None:
    """Write summary, figures and (unless ``trajectories=False``) trajectories to ``out``
    atomically (temp dir + rename; see :mod:`rfpt_jax.outputs`); ``pool``: worker processes
    that draw figures meanwhile."""

    series = report.collect_series(exp, runs, params)
    flat = report.flatten_runs(exp, runs)
    with atomic_directory(out, "run", force=force, protect=protect) as tmp:
        if exp.extend is not None:  # chapter analysis: adds figures and summary keys
            exp.extend(tmp, summary, params, settings)
        write_json(tmp / "summary.json", summary)
        report.write_figures(tmp, exp, series, settings, pool=pool)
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


def execute(
    plan: RunPlan,
    log: Callable[[str], None] | None = print,
    pool: drawpool.DrawPool | None = None,
) -> dict[str, Any]:
    """Simulate the plan's controllers, report the table and claims to ``log`` line by line,
    write the outputs (``pool``: worker processes that draw figures meanwhile, forked before
    JAX was imported: ``rfpt run``'s); returns the summary (``summary.json``'s content)."""
    say = log or (lambda line: None)
    exp = plan.experiment
    s = plan.settings
    unit = exp.time_unit
    pairs = planned_runs(exp, plan.controllers, plan.cases)
    keys = [run_key(c, case) for c, case in pairs]
    n_cases = len({case for _, case in pairs if case is not None})
    say(
        f"{exp.name}: {len(plan.controllers)} controller(s)"
        + (f", {n_cases} case(s), {len(pairs)} run(s)" if exp.cases else "")
        + f", dt_cycle={s.dt_cycle:g} {unit}, "
        f"horizon={s.horizon:g} {unit} ({s.n_cycles} cycles, {s.substeps} substeps), "
        f"window=[{s.window[0]:g}, {s.window[1]:g}] {unit}"
    )
    # every error of the plant, in error_names order (the first is not "the" error)
    err_cols = [f"{k}_{en}" for en in exp.error_names for k in ("rms", "max_abs")]
    head = ["controller", *err_cols, "diverged", "stability", "compile_s", "run_s"]
    widths = [max([10, *(len(k) for k in keys)])]
    widths += [max(10, len(c)) for c in err_cols] + [12, 17, 9, 9]
    if pairs:  # an experiment may have no controllers (plants-gallery)
        say(
            f"stability: converged means max RMS of ({', '.join(exp.classified_on)}) over the "
            f"window <= {exp.tolerance:g}; rms inf: diverged, -: no window samples"
        )
        say(_row(head, widths))
    by_pair: dict[tuple[str, str | None], ControllerRun] = {}
    jobs = [(ctrl, run_params(exp, plan.params, case), case_settings(exp, s, case))
            for ctrl, case in pairs]  # fmt: skip
    t0 = time.perf_counter()
    runs_done = simulate_controllers(exp, jobs)  # compiled in turn, run on every core
    for (ctrl, case), name, run in zip(pairs, keys, runs_done, strict=True):
        by_pair[(ctrl, case)] = run
        m = run.metrics
        div = _fmt(m["diverged"]) + (
            f" @{m['diverged_at_s']:.3g}s" if m["diverged_at_s"] is not None else ""
        )
        cells = [
            name,
            *(_fmt(m[c]) for c in err_cols),  # inf: diverged; "-": no window samples
            div,
            m["stability"],
            f"{run.compile_s:.2f}",
            f"{run.run_s:.2f}",
        ]
        say(_row(cells, widths))

    runs = nest(exp, by_pair)
    result = summary(exp, runs, s)
    result["params"] = plan.params
    result["labels"] = {k: v for k, v in exp.labels.items() if k in runs}

    if result["claims"]:
        say("claims:")
        for c in result["claims"]:
            verdict = "HOLDS" if c["holds"] else "FAILS"
            say(f"  [{verdict}] {c['claim']}: measured {_fmt(c['measured'])}")
    say(f"simulation wall time: {time.perf_counter() - t0:.2f} s")

    if plan.out is None:  # nothing written; chapter analysis still adds its summary keys
        if exp.extend is not None:
            with tempfile.TemporaryDirectory(prefix="rfpt-run-") as tmp:
                exp.extend(Path(tmp), result, plan.params, s)
        return result
    write_outputs(plan.out, exp, result, runs, plan.params, s, force=plan.force,
                  trajectories=plan.trajectories, protect=plan.inputs, pool=pool)  # fmt: skip
    say(f"wrote {plan.out}")
    return result


def _names(value: str | Sequence[str] | None) -> str | None:
    """Names as the comma-separated text the parsers take (``None`` stays ``None``)."""
    return value if value is None or isinstance(value, str) else ",".join(value)


def run_experiment(
    experiment: str | Experiment,
    *,
    out: str | os.PathLike | _DefaultOut | None = None,
    sets: Sequence[str] = (),
    horizon: str | float | None = None,
    save_every: str | int | None = None,
    controllers: str | Sequence[str] | None = None,
    cases: str | Sequence[str] | None = None,
    force: bool = False,
    trajectories: bool = True,
    log: Callable[[str], None] | None = print,
    pool: drawpool.DrawPool | None = None,
) -> dict[str, Any]:
    """Run an experiment as ``rfpt run`` does and return its summary (``summary.json``).

    Arguments as :func:`plan_run`; ``log`` gets the table, the claims and the paths (``None``:
    quiet); ``pool``: a :class:`rfpt_jax.drawpool.DrawPool` whose workers draw figures
    meanwhile.  ``out``: the output directory; ``None`` (the default) writes nothing and only
    returns the summary (an experiment's ``extend`` analysis runs in a temporary directory that
    is removed); :data:`DEFAULT_OUT` is ``rfpt run``'s ``runs/NAME``.  A mistake raises
    :class:`RunError` (a function of the experiment returning the wrong shape:
    :class:`~rfpt_jax.signals.ShapeError`) before anything is compiled or written.

    Shapes: the summary's ``controllers.<C>`` (or ``controllers.<C>.cases.<case>``) hold
    numbers: ``rms_<e>`` and ``max_abs_<e>`` for every error name, ``stability`` a class name.
    """
    plan = plan_run(
        experiment,
        sets=sets,
        horizon=horizon,
        save_every=save_every,
        controllers=controllers,
        cases=cases,
        out=out,
        force=force,
        trajectories=trajectories,
    )
    return execute(plan, log=log, pool=pool)
