"""Tune configs (see :mod:`rfpt_jax.tune` for the format): what is tuned, against which
objective, with which optimiser, from how many starts, over which scenarios."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.config import (
    ConfigError,
    RunSection,
    integer,
    load_toml,
    number,
    only_keys,
    run_section,
    short_path,
    table,
)
from rfpt_jax.params import ParameterPathError, get_node, set_path
from rfpt_jax.tune.gradient import MODES, resolve_mode
from rfpt_jax.tune.sampling import TuneUncertainty, parse_tune_uncertainty

#: optimisers a config may name (optax constructors taking the learning rate)
OPTIMIZERS = ("adam", "adabelief", "sgd", "rmsprop")
TOP_KEYS = {
    "experiment", "controller", "horizon", "window", "dt_cycle", "substeps", "checkpoint",
    "set", "params", "objective", "optimizer", "starts", "scenarios", "heuristic", "gradient",
    "uncertainty",
}  # fmt: skip


class TuneConfigError(ConfigError):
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
    #: ``"auto"``, ``"forward"`` or ``"reverse"`` (:mod:`rfpt_jax.tune.gradient`)
    gradient: str = "auto"
    #: ``[uncertainty]``: the objective is averaged over sampled plants (:mod:`.sampling`)
    uncertainty: TuneUncertainty | None = None

    @property
    def n_cycles(self) -> int:
        return int(round(self.run.horizon / self.run.dt_cycle))

    @property
    def n_params(self) -> int:
        """The number of tuned scalars (every element of every tuned array)."""
        return sum(int(np.size(v)) for p in self.params for v in jax.tree.leaves(p.init))

    @property
    def gradient_mode(self) -> str:
        """``"forward"`` or ``"reverse"``: the ``gradient`` key, ``"auto"`` resolved by the
        number of tuned scalars (:func:`rfpt_jax.tune.gradient.resolve_mode`)."""
        return resolve_mode(self.gradient, self.n_params)


def _num(value: Any, key: str) -> float:
    return number(value, key, TuneConfigError)


def _int(value: Any, key: str, minimum: int) -> int:
    return integer(value, key, minimum, TuneConfigError)


def _table(source: Mapping[str, Any], key: str, known: set[str] | None = None) -> dict:
    return table(source, key, known, TuneConfigError)


def _resolve(exp, controller: str, name: str, where: str) -> str:
    """``rfpt.X`` -> the controller's own transform's ``X``; the path (a value or a group)
    must exist."""
    return short_path(exp, controller, name, where, TuneConfigError)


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


def parse_config(
    source: Mapping[str, Any], relative_to: str | os.PathLike | None = None
) -> TuneConfig:
    """Validate a parsed TOML mapping; every problem raises :class:`TuneConfigError`.
    ``relative_to``: the directory a file reference is relative to (the config's)."""
    only_keys(source, TOP_KEYS, TuneConfigError)
    run = run_section(source, relative_to, TuneConfigError)
    exp = run.experiment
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

    taken = [p.path for p in specs] + [p for sc in scenarios for p in sc.overrides]
    taken += list(heuristic or {})

    def leaf(name: str, where: str) -> str:
        return short_path(exp, c, name, where, TuneConfigError, leaf=True, require_key=True)

    uncertainty = parse_tune_uncertainty(
        source.get("uncertainty"), base, leaf, taken, TuneConfigError
    )
    gradient = source.get("gradient", "auto")
    if gradient not in MODES:
        raise TuneConfigError(
            f"gradient: expected one of {', '.join(repr(m) for m in MODES)}, got {gradient!r}"
        )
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
        gradient=gradient,
        uncertainty=uncertainty,
    )


def load_config(path: Any) -> TuneConfig:
    """A tune config file; its experiment reference is relative to the file's directory."""
    return parse_config(load_toml(path, "tune file", TuneConfigError), Path(path).resolve().parent)


#: the longest checkpointed segment "auto" picks: on the 2-core CPU a gradient through segments
#: of up to 32 cycles costs about half as much as through 48 or more (scripts/bench_gradient.py,
#: docs/engine.md), for a carry per segment more memory (a few hundred bytes each)
SEGMENT_MAX = 32


def default_checkpoint(n_cycles: int) -> int:
    """Cycles per checkpointed segment (0: no checkpointing below 100 cycles).

    The target is ``B = min(ceil(sqrt(n)), SEGMENT_MAX)``; the segment is the largest divisor
    of ``n`` in ``[ceil(B / 2), B]``, and ``B`` itself only when no such divisor exists (a prime
    ``n``).  A segment that divides ``n`` leaves no remainder cycles after the last segment:
    those run in a loop of their own (:func:`rfpt_jax.loop.simulate`), a second copy of the
    cycle, of its transpose and of its inner loops in the gradient's program, which took
    a third to a half of its compile (``docs/engine.md``, round 7 of issue 26).  The memory,
    ``O(n / B + B)`` carries, stays within a few percent."""
    if n_cycles < 100:
        return 0
    target = min(math.isqrt(n_cycles - 1) + 1, SEGMENT_MAX)
    for b in range(target, (target + 1) // 2 - 1, -1):
        if n_cycles % b == 0:
            return b
    return target
