"""Sweep configs: what a sweep simulates and over which grid (:mod:`rfpt_jax.sweep`).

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

``experiment`` is a name, ``package.module:ATTR`` or ``path/to/file.py:ATTR`` relative to the
config file (:func:`rfpt_jax.config.run_section`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rfpt_jax.config import (
    DEFAULTS,
    ConfigError,
    load_toml,
    number,
    only_keys,
    run_section,
    short_path,
)
from rfpt_jax.experiments.base import Experiment

#: the largest grid a config may ask for
MAX_POINTS = 10**9
KEYS = {
    "experiment",
    "controller",
    "horizon",
    "window",
    "tolerance",
    "dt_cycle",
    "substeps",
    "grid",
}


class SweepConfigError(ConfigError):
    """A sweep config or option that cannot run; the message names the key."""


@dataclass(frozen=True)
class Axis:
    name: str  # as written in the config: the result's dimension name
    path: str  # the full parameter path it sets
    values: np.ndarray


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep config.  ``experiment`` is the experiment's name (what results and
    messages show), ``exp`` the experiment itself, resolved once, and ``reference`` what a
    Dask worker resolves it by (``None``: registered in this process only)."""

    experiment: str
    controller: str
    axes: tuple[Axis, ...]
    horizon: float
    window: tuple[float, float]
    tolerance: float
    dt_cycle: float
    substeps: int
    source: Mapping[str, Any] = field(default_factory=dict)
    exp: Experiment | None = field(default=None, compare=False, repr=False)
    reference: str | None = None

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
        return np.asarray([number(v, f"{key}.values", SweepConfigError) for v in arg], dtype=float)
    if kind in ("linspace", "logspace"):
        if not isinstance(arg, list) or len(arg) != 3:
            raise SweepConfigError(f"{key}.{kind}: expected [start, stop, n]")
        a, b = (number(v, f"{key}.{kind} bounds", SweepConfigError) for v in arg[:2])
        n = arg[2]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SweepConfigError(f"{key}.{kind}: n must be a positive integer, got {n!r}")
        fn = np.linspace if kind == "linspace" else np.logspace
        with np.errstate(over="ignore"):
            values = fn(a, b, n)
        if not np.all(np.isfinite(values)) or (kind == "logspace" and not np.all(values > 0)):
            raise SweepConfigError(
                f"{key}.{kind}: {arg!r} gives values that are not finite positive numbers "
                "(10**exponent overflows or underflows float64)"
            )
        return values
    raise SweepConfigError(f"{key}: unknown axis kind {kind!r} (values, linspace, logspace)")


def parse_config(
    source: Mapping[str, Any],
    relative_to: str | os.PathLike | None = None,
    *,
    reference: str | None = None,
) -> SweepConfig:
    """Validate a parsed TOML mapping; every problem raises :class:`SweepConfigError`.

    ``relative_to``: the directory a file reference is relative to (the config's);
    ``reference``: resolve the experiment by this reference instead (a Dask worker's).
    """
    only_keys(source, KEYS, SweepConfigError)
    src = dict(source) if reference is None else {**source, "experiment": reference}
    run = run_section(src, relative_to, SweepConfigError)
    exp = run.experiment
    tolerance = number(
        source.get("tolerance", DEFAULTS["sweep.tolerance"]), "tolerance", SweepConfigError
    )
    if tolerance <= 0:
        raise SweepConfigError(f"tolerance: must be positive, got {tolerance}")
    grid = source.get("grid")
    if not isinstance(grid, Mapping) or not grid:
        raise SweepConfigError("grid: expected a [grid] table with at least one axis")
    axes: list[Axis] = []
    for axis_name, spec in grid.items():
        where = f"grid.{axis_name!r}"
        path = short_path(
            exp, run.controller, axis_name, where, SweepConfigError, leaf=True, require_key=True
        )
        if any(a.path == path for a in axes):
            raise SweepConfigError(f"{where}: sets {path} a second time")
        axes.append(Axis(axis_name, path, _axis_values(axis_name, spec)))
    cfg = SweepConfig(
        experiment=exp.name,
        controller=run.controller,
        axes=tuple(axes),
        horizon=run.horizon,
        window=run.window,
        tolerance=tolerance,
        dt_cycle=run.dt_cycle,
        substeps=run.substeps,
        source=dict(source),
        exp=exp,
        reference=run.reference if reference is None else reference,
    )
    if cfg.size > MAX_POINTS:
        raise SweepConfigError(f"grid: {cfg.size} points exceed the limit of {MAX_POINTS}")
    return cfg


def load_config(path: str | os.PathLike) -> SweepConfig:
    """A sweep config file; its experiment reference is relative to the file's directory."""
    source = load_toml(path, "sweep file", SweepConfigError)
    return parse_config(source, Path(path).resolve().parent)
