"""Gradient-based tuning through the closed loop: optax on any parameters of an experiment.

The thesis tunes by trial and error and moves the centre ``zeta`` of the fuzzy-like weights by
a sign rule (ch. 7.1).  Here the closed loop is a differentiable function of its parameters
(:func:`rfpt_jax.loop.simulate`), so a controller is tuned by gradient descent on

    J(theta) = mean over scenarios s of
               [ sum_i w_i mean_window(e_i^2)                (tracking, default w = (1, 0, ...))
                 + effort * mean_window(|u|^2)               (control effort, default 0)
                 + reversal * mean_window(max(0, -<u_{n-1}, u_n>)) ]   (chattering, default 0)

the mean squared tracking error over the metric window (the ``rms^2`` of the primary error),
with optional penalties; a scenario whose run diverges, or has no window samples, has
``J = inf``.  ``theta`` may be any parameter paths of the experiment: scalars (``rfpt.A``,
``rfpt.K``, ``kinematic.Lambda``, ``rfpt.K_vssm``), a ζ schedule (``rfpt.zeta_knots``, the
piecewise-linear knots of :mod:`rfpt_jax.tuning` that replace the sign rule when
``rfpt.zeta_schedule = 1``), or a whole group such as a network's weights (``nn``).

**Coordinates.**  A parameter whose values are all positive (bounds, or without bounds its
initial value) is optimised as ``z = log x``, one that is all negative as ``z = log(-x)``; any
other linearly (``log = false`` forces linear).  Bounds are enforced by projecting ``z`` onto the
box after every step.  The learning rate is in these coordinates (for a log parameter a step of
0.1 is a 10 % change).

**Multi-start.**  ``starts.n`` initial points (the first is the config's ``init``; the others
uniform in the box of ``z`` where there are bounds, else ``init`` plus a normal of ``spread``
in ``z``) are optimised at once: value, gradient and optimiser update are ``vmap`` ped over
the starts (each start has its own optax state).  **Scenarios** (initial states,
disturbances, an experiment's cases) are ``vmap`` ped inside one objective, so one gradient
covers all of them.

**Scale.**  Each start optimises ``J / J(its initial point)`` (when that is finite), so a
learning rate means the same for a ``J`` of 1e-10 (ch. 8) as of 1; ``tuned.json`` and the
loss history report the unscaled ``J``.

**Non-finite values.**  A start whose objective or gradient is not finite (it diverges, or the
loop produced NaN) is stopped at its last finite point and reported (``status``,
``stopped_at_step``) in ``tuned.json``; its gradient is never applied.  If every start is
non-finite at the initial point there is nothing to tune: :class:`TuneConfigError`.

**Memory.**  Reverse mode through ``n`` cycles stores every cycle's residuals unless the loop
is checkpointed: ``checkpoint = "auto"`` (default) runs segments of
``B = min(ceil(sqrt(n)), 32)`` cycles under ``jax.checkpoint`` (``simulate(..., checkpoint=B)``),
so a gradient needs memory for ``O(n / B + B)`` cycles and costs about one extra forward run.
:func:`gradient_cost` reports XLA's temporary memory of the compiled gradient and its wall
time relative to one forward run.

Config (TOML, ``sweeps/tune-*.toml``)::

    experiment = "ch6-duffing"
    controller = "C6"
    horizon = 10.0                 # optional, like a sweep's
    window = [2.0, 10.0]           # optional
    checkpoint = "auto"            # or cycles per segment, 0 = none
    [set]                          # fixed overrides applied first (not tuned)
    "rfpt.B" = 1.0
    [params]                       # tuned: init (number or list), optional bounds, log, size
    "rfpt.A" = { init = 1e-3, bounds = [1e-5, 0.1] }
    "rfpt.K" = { init = -300.0, bounds = [-1e4, -10.0] }
    "rfpt.zeta_knots" = { init = 1.0, bounds = [-3.0, 5.0], size = 21 }
    [objective]                    # optional
    errors = ["e1"]                # default: the experiment's first error
    weights = [1.0]
    effort = 0.0
    reversal = 0.0
    [optimizer]
    name = "adam"                  # adam, adabelief, sgd, rmsprop
    learning_rate = 0.05
    steps = 60
    clip = 1.0                     # optional: clip the gradient's global norm
    [starts]                       # optional
    n = 4
    seed = 0
    spread = 0.1
    [[scenarios]]                  # optional; default one scenario, the base parameters
    name = "nominal"
    [[scenarios]]
    name = "offset"
    case = "disturbed"             # an experiment case's overrides (experiments with cases)
    set = { "initial_state.x1" = 0.5 }
    [heuristic]                    # optional: the configuration to compare with
    "rfpt.zeta_schedule" = 0.0     # (objective_heuristic in tuned.json)

``rfpt.A``-style short paths name the controller's own transform, as in sweeps.
"""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.params import (
    ParameterPathError,
    as_arrays,
    get_node,
    get_path,
    leaf_paths,
    replace_leaf,
    set_path,
)
from rfpt_jax.sweep import RunSection, load_toml, parse_run_section

#: optimisers a config may name (optax constructors taking the learning rate)
OPTIMIZERS = ("adam", "adabelief", "sgd", "rmsprop")
TOP_KEYS = {
    "experiment", "controller", "horizon", "window", "dt_cycle", "substeps", "checkpoint",
    "set", "params", "objective", "optimizer", "starts", "scenarios", "heuristic",
}  # fmt: skip


class TuneConfigError(ValueError):
    """A tune config that cannot run; the message names the key."""


# ------------------------------------------------------------------------------ config


@dataclass(frozen=True)
class ParamSpec:
    """One tuned parameter (or group): its path, initial value and coordinates.

    ``init`` is a pytree of float arrays (a scalar, a vector, or a group's leaves);
    ``space`` is ``"log"`` (``z = log x``), ``"neglog"`` (``z = log(-x)``) or ``"linear"``;
    ``bounds`` are in the parameter's own units (``None``: unbounded).
    """

    name: str  # as written in the config
    path: str  # full parameter path
    init: Any
    space: str
    bounds: tuple[float, float] | None

    def to_z(self, x: Any) -> Any:
        return jax.tree.map(lambda v: _to_z(v, self.space), x)

    def from_z(self, z: Any) -> Any:
        return jax.tree.map(lambda v: _from_z(v, self.space), z)

    def z_bounds(self) -> tuple[float, float] | None:
        if self.bounds is None:
            return None
        to_z = {"log": math.log, "neglog": lambda b: math.log(-b)}.get(self.space, float)
        lo, hi = (to_z(b) for b in self.bounds)
        return (min(lo, hi), max(lo, hi))


def _to_z(v, space):
    if space == "log":
        return jnp.log(v)
    if space == "neglog":
        return jnp.log(-v)
    return v


def _from_z(v, space):
    if space == "log":
        return jnp.exp(v)
    if space == "neglog":
        return -jnp.exp(v)
    return v


@dataclass(frozen=True)
class Scenario:
    name: str
    case: str | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Objective:
    errors: tuple[int, ...]
    weights: tuple[float, ...]
    effort: float = 0.0
    reversal: float = 0.0

    def describe(self, error_names: Sequence[str]) -> str:
        pairs = zip(self.errors, self.weights, strict=True)
        terms = [f"{w:g}*mean(e_{error_names[i]}^2)" for i, w in pairs]
        if self.effort:
            terms.append(f"{self.effort:g}*mean(|u|^2)")
        if self.reversal:
            terms.append(f"{self.reversal:g}*mean(max(0,-<u_(n-1),u_n>))")
        return " + ".join(terms) + " over the window, mean over scenarios; inf if diverged"


@dataclass(frozen=True)
class TuneConfig:
    run: RunSection
    params: tuple[ParamSpec, ...]
    sets: Mapping[str, Any]
    scenarios: tuple[Scenario, ...]
    objective: Objective
    optimizer: str
    learning_rate: float
    steps: int
    clip: float | None
    starts: int
    seed: int
    spread: float
    checkpoint: int
    heuristic: Mapping[str, Any] | None
    source: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n_cycles(self) -> int:
        return int(round(self.run.horizon / self.run.dt_cycle))


def _num(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TuneConfigError(f"{key}: {value!r} is not a number")
    if not math.isfinite(value):
        raise TuneConfigError(f"{key}: {value!r} is not finite")
    return float(value)


def _int(value: Any, key: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise TuneConfigError(f"{key}: expected an integer >= {minimum}, got {value!r}")
    return value


def _table(source: Mapping[str, Any], key: str, known: set[str] | None = None) -> dict:
    t = source.get(key, {})
    if not isinstance(t, Mapping):
        raise TuneConfigError(f"{key}: expected a table")
    if known is not None:
        extra = sorted(set(t) - known)
        if extra:
            raise TuneConfigError(
                f"{key}.{extra[0]}: unknown key; known: {', '.join(sorted(known))}"
            )
    return dict(t)


def _resolve(exp, controller: str, name: str, where: str) -> str:
    """``rfpt.X`` -> the controller's own transform's ``X``; the path (a value or a group)
    must exist."""
    parts = name.split(".")
    if parts[0] == "rfpt" and len(parts) == 2 and controller in exp.rfpt_keys:
        name = f"rfpt.{exp.rfpt_keys[controller]}.{parts[1]}"
    try:
        get_node(exp.params, name)
    except ParameterPathError as e:
        raise TuneConfigError(f"{where}: {e}") from None
    return name


def _overrides(exp, controller: str, table: Mapping[str, Any], where: str) -> dict[str, Any]:
    out = {}
    for name, value in table.items():
        path = _resolve(exp, controller, name, f"{where}.{name!r}")
        try:
            set_path(exp.params, path, value)
        except (ParameterPathError, ValueError) as e:
            raise TuneConfigError(f"{where}.{name!r}: {e}") from None
        out[path] = value
    return out


def _param_spec(exp, controller, base, name: str, spec: Any) -> ParamSpec:
    where = f"params.{name!r}"
    if not isinstance(spec, Mapping):
        raise TuneConfigError(f"{where}: expected a table such as {{ init = 1.0 }}")
    extra = sorted(set(spec) - {"init", "bounds", "log", "size"})
    if extra:
        raise TuneConfigError(f"{where}.{extra[0]}: unknown key; known: bounds, init, log, size")
    path = _resolve(exp, controller, name, where)
    current = get_node(base, path)
    if isinstance(current, Mapping):  # a group (network weights): its leaves, from their values
        if "init" in spec or "size" in spec:
            raise TuneConfigError(f"{where}: a group starts from its current values (no init)")
        init = jax.tree.map(
            lambda v: np.asarray(v, dtype=float), current, is_leaf=lambda v: isinstance(v, list)
        )
    else:
        vector = isinstance(current, list)
        raw = spec.get("init", current)
        size = spec.get("size")
        if size is not None:
            if not vector:
                raise TuneConfigError(f"{where}.size: {path} is a number, not a list")
            size = _int(size, f"{where}.size", 2)
        flat = raw if isinstance(raw, list) else [raw]
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in flat):
            raise TuneConfigError(f"{where}.init: {raw!r} is not a number or list of numbers")
        try:
            arr = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise TuneConfigError(f"{where}.init: {raw!r} is not a number or list") from None
        if arr.dtype == object or not np.all(np.isfinite(arr)):
            raise TuneConfigError(f"{where}.init: {raw!r} must be finite numbers")
        if vector:
            n = size or (arr.size if arr.ndim else len(current))
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            elif arr.ndim != 1 or (size is not None and arr.size != size):
                raise TuneConfigError(f"{where}.init: expected a number or {n} numbers")
        elif arr.ndim != 0:
            raise TuneConfigError(f"{where}.init: {path} is a number, got a list")
        init = arr
    bounds = None
    if "bounds" in spec:
        b = spec["bounds"]
        if not isinstance(b, list) or len(b) != 2:
            raise TuneConfigError(f"{where}.bounds: expected [lower, upper]")
        lo, hi = (_num(v, f"{where}.bounds") for v in b)
        if not lo < hi:
            raise TuneConfigError(f"{where}.bounds: need lower < upper, got [{lo}, {hi}]")
        leaves = jax.tree.leaves(init)
        if any(np.any((v < lo) | (v > hi)) for v in leaves):
            raise TuneConfigError(f"{where}.init lies outside the bounds [{lo}, {hi}]")
        bounds = (lo, hi)
    use_log = spec.get("log", True)
    if not isinstance(use_log, bool):
        raise TuneConfigError(f"{where}.log: expected true or false")
    vals = np.concatenate([np.ravel(v) for v in jax.tree.leaves(init)])
    ref = vals if bounds is None else np.asarray(bounds)
    space = "linear"
    if use_log and np.all(ref > 0) and np.all(vals > 0):
        space = "log"
    elif use_log and np.all(ref < 0) and np.all(vals < 0):
        space = "neglog"
    return ParamSpec(name, path, init, space, bounds)


def parse_config(source: Mapping[str, Any]) -> TuneConfig:
    """Validate a parsed TOML mapping; every problem raises :class:`TuneConfigError`."""
    from rfpt_jax.experiments import EXPERIMENTS

    extra = sorted(set(source) - TOP_KEYS)
    if extra:
        raise TuneConfigError(f"unknown key {extra[0]!r}; known: {', '.join(sorted(TOP_KEYS))}")
    run = parse_run_section(source, TuneConfigError)
    exp = EXPERIMENTS[run.experiment]
    c = run.controller
    sets = _overrides(exp, c, _table(source, "set"), "set")
    base = dict(exp.params)
    for path, value in sets.items():
        base = set_path(base, path, value)
    params_t = _table(source, "params")
    if not params_t:
        raise TuneConfigError("params: expected a [params] table naming what to tune")
    specs: list[ParamSpec] = []
    for name, spec in params_t.items():
        ps = _param_spec(exp, c, base, name, spec)
        for other in specs:
            if (
                ps.path == other.path
                or ps.path.startswith(other.path + ".")
                or (other.path.startswith(ps.path + "."))
            ):
                raise TuneConfigError(f"params.{name!r}: overlaps params.{other.name!r}")
        if ps.path in sets:
            raise TuneConfigError(f"params.{name!r}: is also fixed in [set]")
        specs.append(ps)

    for ps in specs:  # knots after the horizon would get no gradient at all
        if ps.path.endswith(".zeta_knots"):
            t1 = get_node(base, ps.path.rsplit(".", 1)[0] + ".zeta_t1")
            if t1 > run.horizon:
                raise TuneConfigError(
                    f"params.{ps.name!r}: the knots span [0, zeta_t1 = {t1:g}] beyond the "
                    f"horizon {run.horizon:g}; set {ps.path[: -len('knots')]}t1 <= horizon"
                )

    obj_t = _table(source, "objective", {"errors", "weights", "effort", "reversal"})
    names = list(exp.error_names)
    errs = obj_t.get("errors", [names[0]])
    if not isinstance(errs, list) or not errs or any(e not in names for e in errs):
        raise TuneConfigError(f"objective.errors: expected a list of {', '.join(names)}")
    weights = obj_t.get("weights", [1.0] * len(errs))
    if not isinstance(weights, list) or len(weights) != len(errs):
        raise TuneConfigError("objective.weights: expected one weight per error")
    weights = [_num(w, "objective.weights") for w in weights]
    effort = _num(obj_t.get("effort", 0.0), "objective.effort")
    reversal = _num(obj_t.get("reversal", 0.0), "objective.reversal")
    if min(weights + [effort, reversal]) < 0:
        raise TuneConfigError("objective: weights and penalties must be non-negative")
    objective = Objective(tuple(names.index(e) for e in errs), tuple(weights), effort, reversal)

    opt_t = _table(source, "optimizer", {"name", "learning_rate", "steps", "clip"})
    opt_name = opt_t.get("name", "adam")
    if opt_name not in OPTIMIZERS:
        raise TuneConfigError(
            f"optimizer.name: unknown optimizer {opt_name!r}; known: {', '.join(OPTIMIZERS)}"
        )
    lr = _num(opt_t.get("learning_rate", 0.05), "optimizer.learning_rate")
    if lr <= 0:
        raise TuneConfigError(f"optimizer.learning_rate: must be positive, got {lr}")
    steps = _int(opt_t.get("steps", 50), "optimizer.steps", 1)
    clip = opt_t.get("clip")
    if clip is not None:
        clip = _num(clip, "optimizer.clip")
        if clip <= 0:
            raise TuneConfigError(f"optimizer.clip: must be positive, got {clip}")

    st_t = _table(source, "starts", {"n", "seed", "spread"})
    n_starts = _int(st_t.get("n", 1), "starts.n", 1)
    seed = _int(st_t.get("seed", 0), "starts.seed", 0)
    spread = _num(st_t.get("spread", 0.1), "starts.spread")
    if spread < 0:
        raise TuneConfigError(f"starts.spread: must be non-negative, got {spread}")

    sc_list = source.get("scenarios", [{"name": "base"}])
    if not isinstance(sc_list, list) or not sc_list:
        raise TuneConfigError("scenarios: expected one or more [[scenarios]] tables")
    scenarios = []
    known_cases = [k.name for k in exp.cases]
    for i, sc in enumerate(sc_list):
        where = f"scenarios[{i}]"
        if not isinstance(sc, Mapping):
            raise TuneConfigError(f"{where}: expected a table")
        extra = sorted(set(sc) - {"name", "case", "set"})
        if extra:
            raise TuneConfigError(f"{where}.{extra[0]}: unknown key; known: case, name, set")
        case = sc.get("case")
        if case is not None and case not in known_cases:
            raise TuneConfigError(
                f"{where}.case: unknown case {case!r} of {exp.name}; "
                f"known: {', '.join(known_cases) or 'none'}"
            )
        ov = _overrides(exp, c, _table(sc, "set"), f"{where}.set")
        tuned_paths = {p.path for p in specs}
        clash = sorted(set(ov) & tuned_paths)
        if clash:
            raise TuneConfigError(f"{where}.set: {clash[0]} is tuned")
        scenarios.append(Scenario(str(sc.get("name", f"s{i}")), case, ov))

    heuristic = None
    if "heuristic" in source:
        heuristic = _overrides(exp, c, _table(source, "heuristic"), "heuristic")
        if not heuristic:
            raise TuneConfigError("heuristic: expected at least one PATH = VALUE")
        clash = sorted(set(heuristic) & {p.path for p in specs})
        if clash:
            raise TuneConfigError(f"heuristic: {clash[0]} is tuned, so setting it has no effect")

    ck = source.get("checkpoint", "auto")
    n_cycles = int(round(run.horizon / run.dt_cycle))
    if ck == "auto":
        checkpoint = default_checkpoint(n_cycles)
    else:
        checkpoint = _int(ck, "checkpoint", 0)
    return TuneConfig(
        run=run,
        params=tuple(specs),
        sets=sets,
        scenarios=tuple(scenarios),
        objective=objective,
        optimizer=opt_name,
        learning_rate=lr,
        steps=steps,
        clip=clip,
        starts=n_starts,
        seed=seed,
        spread=spread,
        checkpoint=checkpoint,
        heuristic=heuristic,
        source=dict(source),
    )


def load_config(path: Any) -> TuneConfig:
    return parse_config(load_toml(path, "tune file", TuneConfigError))


#: the longest checkpointed segment "auto" picks: on the 2-core CPU a gradient through segments
#: of up to 32 cycles costs about half as much as through 48 or more (scripts/bench_gradient.py,
#: docs/engine.md), for a carry per segment more memory (a few hundred bytes each)
SEGMENT_MAX = 32


def default_checkpoint(n_cycles: int) -> int:
    """Cycles per checkpointed segment, ``min(ceil(sqrt(n)), SEGMENT_MAX)`` (0: no
    checkpointing below 100 cycles)."""
    return 0 if n_cycles < 100 else min(math.isqrt(n_cycles - 1) + 1, SEGMENT_MAX)


# ------------------------------------------------------------------------------ objective


@dataclass(frozen=True)
class Problem:
    """The compiled pieces of a tuning job.

    ``objective(theta)`` and ``scenario_rms(theta)`` take ``theta`` as ``{name: z}`` in the
    optimiser's coordinates; ``natural(theta)`` gives the parameter values.
    """

    config: TuneConfig
    objective: Callable[[Any], jax.Array]
    heuristic_objective: Callable[[Any], jax.Array] | None
    #: ``theta -> (scenarios, errors)`` RMS of every tracking error over the window
    scenario_rms: Callable[[Any], jax.Array]
    heuristic_rms: Callable[[Any], jax.Array] | None
    theta0: dict[str, Any]
    base: dict[str, Any]

    def natural(self, theta: Mapping[str, Any]) -> dict[str, Any]:
        return {p.name: p.from_z(theta[p.name]) for p in self.config.params}

    def tuned_params(self, theta: Mapping[str, Any]) -> dict[str, Any]:
        """The experiment's parameter tree (plain Python numbers/lists) with ``theta`` in."""
        tree = self.base
        for p in self.config.params:
            value = jax.tree.map(lambda v: np.asarray(v).tolist(), p.from_z(theta[p.name]))
            tree = replace_leaf(tree, p.path, value)
        return tree

    def tuned_values(self, theta: Mapping[str, Any]) -> dict[str, Any]:
        """``{full path: value}`` of every tuned leaf (plain numbers/lists)."""
        out: dict[str, Any] = {}
        for p in self.config.params:
            value = jax.tree.map(lambda v: np.asarray(v).tolist(), p.from_z(theta[p.name]))
            if isinstance(value, Mapping):
                for leaf in leaf_paths(value):
                    out[f"{p.path}.{leaf}"] = get_path(value, leaf)
            else:
                out[p.path] = value
        return out

    def scenario_params(self, theta: Mapping[str, Any], k: int, heuristic: bool = False):
        """The full parameter tree of scenario ``k`` at ``theta`` (optionally with the
        heuristic's overrides)."""
        from rfpt_jax.experiments import EXPERIMENTS

        cfg = self.config
        extra = dict(cfg.heuristic or {}) if heuristic else {}
        exp = EXPERIMENTS[cfg.run.experiment]
        return _scenario_tree(exp, self.tuned_params(theta), cfg.scenarios[k], extra)


def _scenario_tree(exp, base: Mapping[str, Any], sc: Scenario, extra: Mapping[str, Any]):
    """``base`` with the scenario's case, its overrides and ``extra`` applied, in that order."""
    from rfpt_jax.experiments.base import case_params

    tree = dict(base)
    if sc.case is not None:
        tree = case_params(tree, exp.case(sc.case))
    for path, value in {**sc.overrides, **extra}.items():
        tree = set_path(tree, path, value)
    return tree


def build_problem(cfg: TuneConfig) -> Problem:
    """The objective (mean over scenarios, ``vmap`` ped) of ``cfg`` as a function of theta."""
    from rfpt_jax.experiments import EXPERIMENTS
    from rfpt_jax.experiments.base import run_loop

    exp = EXPERIMENTS[cfg.run.experiment]
    controller = exp.controllers[cfg.run.controller]()
    base = dict(exp.params)
    for path, value in cfg.sets.items():
        base = set_path(base, path, value)
    for p in cfg.params:  # the tuned values' shapes (a longer ζ schedule) go into the base
        if not isinstance(p.init, Mapping):
            base = set_path(base, p.path, np.asarray(p.init).tolist())

    def stacked(extra):
        trees = [as_arrays(_scenario_tree(exp, base, sc, extra)) for sc in cfg.scenarios]
        return jax.tree.map(lambda *a: jnp.stack(a), *trees)

    scen = stacked({})
    obj = cfg.objective
    run = cfg.run
    n_cycles = cfg.n_cycles

    # only what the objective reads is accumulated: a leaner loop carry, forward and backward
    used = {"sum_sq_u"} if obj.effort else set()
    used |= {"sum_reversal"} if obj.reversal else set()

    def metrics(theta, p):
        for spec in cfg.params:
            p = replace_leaf(p, spec.path, spec.from_z(theta[spec.name]))
        res = run_loop(
            exp,
            controller,
            p,
            dt_cycle=run.dt_cycle,
            n_cycles=n_cycles,
            substeps=run.substeps,
            window=run.window,
            checkpoint=cfg.checkpoint,
            metrics=used,
        )
        return res.metrics

    def one(theta, p):
        m = metrics(theta, p)
        n = jnp.maximum(m.count, 1).astype(float)
        j = sum(w * m.sum_sq[i] for i, w in zip(obj.errors, obj.weights, strict=True)) / n
        if obj.effort:
            j = j + obj.effort * m.sum_sq_u / n
        if obj.reversal:
            j = j + obj.reversal * m.sum_reversal / n
        return jnp.where(m.diverged | (m.count == 0), jnp.inf, j)

    def make(scen_tree):
        def objective(theta):
            return jnp.mean(jax.vmap(one, in_axes=(None, 0))(theta, scen_tree))

        def scenario_rms(theta):
            m = jax.vmap(metrics, in_axes=(None, 0))(theta, scen_tree)
            return jnp.where(m.diverged[:, None], jnp.inf, m.rms)

        return objective, scenario_rms

    objective, rms = make(scen)
    heur = (None, None) if cfg.heuristic is None else make(stacked(cfg.heuristic))
    theta0 = {p.name: p.to_z(jax.tree.map(jnp.asarray, p.init)) for p in cfg.params}
    return Problem(cfg, objective, heur[0], rms, heur[1], theta0, base)


# ------------------------------------------------------------------------------ optimise


def initial_points(cfg: TuneConfig, theta0: Mapping[str, Any]) -> dict[str, Any]:
    """``starts`` points stacked on a leading axis: ``theta0`` first, then random ones."""
    rng = np.random.default_rng(cfg.seed)
    out = {}
    for p in cfg.params:
        zb = p.z_bounds()

        def draw(z0, zb=zb):
            z0 = np.asarray(z0)
            rows = [z0]
            for _ in range(cfg.starts - 1):
                if zb is not None:
                    rows.append(rng.uniform(zb[0], zb[1], size=z0.shape))
                else:
                    rows.append(z0 + cfg.spread * rng.standard_normal(z0.shape))
            return jnp.asarray(np.stack(rows))

        out[p.name] = jax.tree.map(draw, theta0[p.name])
    return out


def make_optimizer(cfg: TuneConfig):
    import optax

    opt = getattr(optax, cfg.optimizer)(cfg.learning_rate)
    if cfg.clip is not None:
        opt = optax.chain(optax.clip_by_global_norm(cfg.clip), opt)
    return opt


def project(cfg: TuneConfig, theta: Mapping[str, Any]) -> dict[str, Any]:
    """``theta`` clipped onto the box of each parameter's bounds (in ``z``)."""
    out = dict(theta)
    for p in cfg.params:
        zb = p.z_bounds()
        if zb is not None:
            out[p.name] = jax.tree.map(lambda z, zb=zb: jnp.clip(z, zb[0], zb[1]), out[p.name])
    return out


@dataclass
class TuneResult:
    """What :func:`optimise` found, per start (leading axis) and overall."""

    history: np.ndarray  # (steps + 1, starts): objective before each step, then the final one
    initial_theta: dict[str, Any]  # the starting points (stacked)
    best_theta: dict[str, Any]  # per start, the point with the lowest finite objective seen
    best_objective: np.ndarray  # (starts,)
    initial_objective: np.ndarray  # (starts,)
    status: list[str]
    stopped_at: list[int | None]
    step_s: float  # wall time of one optimisation step (value, gradient, update), all starts
    compile_s: float


def _finite_tree(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(v), axis=tuple(range(1, v.ndim))) for v in jax.tree.leaves(tree)]
    return jnp.all(jnp.stack(leaves), axis=0)


def optimise(
    problem: Problem, log: Callable[[str], None] | None = None, theta: Any = None
) -> TuneResult:
    """Run the configured optimiser from every start (``vmap`` ped); ``theta`` (stacked
    starts in ``z``) defaults to :func:`initial_points`."""
    cfg = problem.config
    opt = make_optimizer(cfg)
    theta = initial_points(cfg, problem.theta0) if theta is None else theta
    theta_init = jax.tree.map(np.asarray, theta)
    n = jax.tree.leaves(theta)[0].shape[0]
    state = jax.vmap(opt.init)(theta)
    # each start's objective is divided by its value at the start, so that step sizes do not
    # depend on the error's units (Adam's eps = 1e-8 would otherwise swamp a J ~ 1e-10)
    value_and_grad = jax.vmap(jax.value_and_grad(lambda th, sc: problem.objective(th) / sc))

    def step(theta, state, active, scale):
        import optax

        value, grad = value_and_grad(theta, scale)
        value = value * scale
        ok = jnp.isfinite(value) & _finite_tree(grad)
        with jax.numpy_dtype_promotion("standard"):  # optax's int32 step counters
            upd, new_state = jax.vmap(opt.update)(grad, state, theta)
        new_theta = project(cfg, optax.apply_updates(theta, upd))
        go = active & ok

        def pick(new, old):
            shape = (-1,) + (1,) * (new.ndim - 1)
            return jnp.where(jnp.reshape(go, shape), new, old)

        theta_out = jax.tree.map(pick, new_theta, theta)
        state_out = jax.tree.map(pick, new_state, state)
        return value, ok, theta_out, state_out

    t0 = time.perf_counter()
    active = jnp.ones((n,), dtype=bool)
    objective_c = jax.jit(jax.vmap(problem.objective)).lower(theta).compile()
    j0 = np.asarray(objective_c(theta))
    scale = jnp.asarray(np.where(np.isfinite(j0) & (j0 > 0), j0, 1.0))
    step_c = jax.jit(step).lower(theta, state, active, scale).compile()
    compile_s = time.perf_counter() - t0

    history = np.full((cfg.steps + 1, n), np.nan)
    best_obj = np.full(n, np.inf)
    best_theta = jax.tree.map(np.asarray, theta)
    status = ["running"] * n
    stopped: list[int | None] = [None] * n
    t_steps = 0.0
    for k in range(cfg.steps):
        t1 = time.perf_counter()
        value, ok, new_theta, state = jax.block_until_ready(step_c(theta, state, active, scale))
        t_steps += time.perf_counter() - t1
        value, ok = np.asarray(value), np.asarray(ok)
        history[k] = np.where(np.asarray(active), value, np.nan)
        # a finite objective counts even where its gradient is not (the start stops there)
        improved = np.asarray(active) & np.isfinite(value) & (value < best_obj)
        best_obj = np.where(improved, value, best_obj)
        best_theta = _where_rows(improved, theta, best_theta)
        for s in range(n):
            if status[s] == "running" and not ok[s]:
                status[s] = "diverged" if not np.isfinite(value[s]) else "non-finite gradient"
                stopped[s] = k
        active = active & jnp.asarray(ok)
        theta = new_theta
        if log is not None and (k % max(1, cfg.steps // 10) == 0 or k == cfg.steps - 1):
            log(f"step {k:4d}: objective " + " ".join(f"{v:.4e}" for v in history[k]))
        if not bool(np.any(np.asarray(active))):
            break
    final = np.asarray(objective_c(theta))
    history[cfg.steps] = np.where(np.asarray(active), final, np.nan)
    fin = np.asarray(active) & np.isfinite(final) & (final < best_obj)
    best_obj = np.where(fin, final, best_obj)
    best_theta = _where_rows(fin, theta, best_theta)
    status = ["finished" if s == "running" else s for s in status]
    steps_run = max(1, int(np.sum(np.any(np.isfinite(history[:-1]), axis=1))))
    return TuneResult(
        history=history,
        initial_theta=theta_init,
        best_theta=best_theta,
        best_objective=best_obj,
        initial_objective=history[0].copy(),
        status=status,
        stopped_at=stopped,
        step_s=t_steps / steps_run,
        compile_s=compile_s,
    )


def _where_rows(mask: np.ndarray, new: Any, old: Any) -> Any:
    """Per start (leading axis): ``new`` where ``mask``, else ``old`` (numpy)."""
    return jax.tree.map(
        lambda n, o: np.where(mask.reshape((-1,) + (1,) * (o.ndim - 1)), np.asarray(n), o),
        new,
        old,
    )


def start(theta: Mapping[str, Any], s: int) -> dict[str, Any]:
    """Start ``s`` of a stacked ``theta``."""
    return jax.tree.map(lambda v: jnp.asarray(v)[s], dict(theta))


# ------------------------------------------------------------------------------ cost


def gradient_cost(problem: Problem, repeats: int = 3) -> dict[str, Any]:
    """Wall time of one gradient relative to one forward run of the objective, and XLA's
    temporary memory of each (one start, all scenarios), with the checkpoint segment used."""
    theta = problem.theta0
    fwd = jax.jit(problem.objective).lower(theta).compile()
    grad = jax.jit(jax.value_and_grad(problem.objective)).lower(theta).compile()

    def best(f):
        jax.block_until_ready(f(theta))
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(f(theta))
            times.append(time.perf_counter() - t0)
        return min(times)

    tf, tg = best(fwd), best(grad)
    return {
        "forward_s": tf,
        "gradient_s": tg,
        "gradient_over_forward": tg / tf,
        "forward_temp_bytes": _temp_bytes(fwd),
        "gradient_temp_bytes": _temp_bytes(grad),
        "checkpoint_cycles": problem.config.checkpoint,
        "n_cycles": problem.config.n_cycles,
        "scenarios": len(problem.config.scenarios),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _temp_bytes(compiled) -> int | None:
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend reports it
        return None
    return None if m is None else int(m.temp_size_in_bytes)
