"""Sweep configs: what a sweep simulates and over which grid (:mod:`rfpt_jax.sweep`).

A sweep config (TOML, see ``sweeps/``)::

    experiment = "ch6-duffing"
    controller = "C6"
    horizon = 20.0              # optional, seconds (default: the experiment's)
    window = [5.0, 20.0]        # optional, metric window (default: [window_start, horizon])
    tolerance = 1e-3            # optional, rms that counts as converged
    class_errors = ["e1"]       # optional: the errors the class is decided on (default: the
                                # experiment's class_errors, else all; the largest RMS counts)
    dt_cycle = 1e-3             # optional; substeps = 2 likewise
    [grid]                      # any parameter path; the product of the axes is swept
    "rfpt.A" = { logspace = [-4, 0, 33] }
    "rfpt.K" = { values = [-1e4, -1e3, -1e2, -1e1] }
    "kinematic.Lambda" = { linspace = [1.0, 10.0, 4] }

``rfpt.A``/``rfpt.B``/``rfpt.K`` name the swept controller's own transform (``rfpt.G2.A`` for
C6); full paths work too.

The stability atlas (issue #16, ``docs/atlas.md``) adds:

* ``{ logspace = [1, 4, 17], negate = true }``: a negative log axis (``-10 ... -1e4``);
* ``controllers = ["C3", "C6"]`` instead of ``controller``: a ``controller`` dimension (last);
  an ``rfpt.*`` axis leaves a controller without a transform unchanged;
* the axis ``mismatch`` (:mod:`rfpt_jax.sweep.mismatch`): model error, 0 = true model;
* ``theory = true``: the linearized contraction estimate of ch. 4.2 per point
  (:mod:`rfpt_jax.sweep.theory`);
* ``[refine] levels = L`` (and ``threshold``): adaptive refinement of the first two axes
  (:mod:`rfpt_jax.sweep.refine`); the result has ``(n - 1) 2^L + 1`` points on each.

The settings ``sim.dt_cycle`` (seconds) and ``sim.substeps`` may be ``[grid]`` axes (issue #27,
``docs/sweeps.md``): each value changes the scan's shape (``horizon / dt_cycle`` cycles, the
integrator's substeps), so each value runs as a part of its own, as controllers do
(:meth:`SweepConfig.parts`); ``horizon`` and ``window`` stay fixed in seconds, and a value the
horizon is not a whole number of cycles of is refused.

Parameter uncertainty (issue #27, ``docs/uncertainty.md``): ``[uncertainty]`` with
``samples = N``, ``seed`` and one distribution per parameter path
(:mod:`rfpt_jax.sweep.uncertainty`); the engine runs the draws as a last grid axis ``sample``
(with ``controllers`` and ``[refine]`` too: every part on the same draws).

``experiment`` is a name, ``package.module:ATTR`` or ``path/to/file.py:ATTR`` relative to the
config file (:func:`rfpt_jax.config.run_section`).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rfpt_jax.config import (
    DEFAULTS,
    check_settings,
    load_toml,
    number,
    only_keys,
    run_section,
    short_path,
)
from rfpt_jax.errors import SweepConfigError as SweepConfigError
from rfpt_jax.experiments.base import Experiment
from rfpt_jax.sweep import identity as sweep_identity
from rfpt_jax.sweep.dims import CONTROLLER_DIM as CONTROLLER_DIM
from rfpt_jax.sweep.dims import MISMATCH as MISMATCH
from rfpt_jax.sweep.dims import SETTING_AXES
from rfpt_jax.sweep.mismatch import model_pairs
from rfpt_jax.sweep.uncertainty import SAMPLE, Uncertainty, parse_uncertainty

#: the largest grid a config may ask for
MAX_POINTS = 10**9
KEYS = {
    "experiment",
    "controller",
    "horizon",
    "window",
    "tolerance",
    "class_errors",
    "dt_cycle",
    "substeps",
    "grid",
    "controllers",
    "theory",
    "refine",
    "uncertainty",
}
#: default ``[refine] threshold``: split a cell whose corners' log10 RMS spread exceeds it
REFINE_THRESHOLD = 1.0
REFINE_KEYS = {"levels", "threshold"}


@dataclass(frozen=True)
class Axis:
    """A grid axis.  ``path``: the full parameter path it sets for the config's controller
    (``None``: an ``rfpt.*`` axis of a controller without a transform, which it leaves
    unchanged; ``"mismatch"``: the model-error axis).  ``kind``/``spec``: how the config wrote
    it (``"linspace"``/``"logspace"`` with ``(start, stop, n)``, or ``"values"``), kept so that
    refinement knows the base grid."""

    name: str  # as written in the config: the result's dimension name
    path: str | None
    values: np.ndarray
    kind: str = "values"
    spec: tuple[float, float, int] | None = None
    negate: bool = False


@dataclass(frozen=True)
class Refine:
    """``[refine]``: ``levels`` of splitting over the first two axes, ``threshold`` the
    spread of ``log10`` RMS (decades) among a cell's corners that splits it."""

    levels: int
    threshold: float = REFINE_THRESHOLD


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
    #: ``controllers = [...]`` of the config (a ``controller`` dimension), else ``None``
    controllers: tuple[str, ...] | None = None
    theory: bool = False
    refine: Refine | None = None
    #: ``(model parameter, plant parameter)`` pairs a ``mismatch`` axis moves
    mismatch_pairs: tuple[tuple[str, str], ...] = ()
    #: ``[uncertainty]``: then the last axis is ``sample`` (the draws' index)
    uncertainty: Uncertainty | None = None
    #: the errors the stability class is decided on (the largest of their window RMS):
    #: ``class_errors`` of the config, else the experiment's (:attr:`Experiment.classified_on`)
    class_errors: tuple[str, ...] = ()
    #: what the result depends on (:func:`rfpt_jax.sweep.identity.identity`), computed once
    #: when the config is parsed (the experiment's source as it was loaded)
    identity: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)
    #: a part of a sweep over settings (:meth:`for_part`): ``(("sim.dt_cycle", 0.002), ...)``
    part_settings: tuple[tuple[str, float | int], ...] = ()

    @property
    def composite(self) -> bool:
        """Run as parts (one per controller, setting value and refinement level, :mod:`.atlas`)."""
        return self.controllers is not None or self.refine is not None or bool(self.setting_axes)

    @property
    def setting_axes(self) -> tuple[Axis, ...]:
        """The ``sim.dt_cycle``/``sim.substeps`` axes (:data:`.dims.SETTING_AXES`)."""
        return tuple(a for a in self.axes if a.path in SETTING_AXES)

    def parts(self) -> list[tuple[str, tuple[tuple[str, float | int], ...]]]:
        """``(controller, settings)`` of every part of the sweep in C order over
        ``(controller, *setting axes)``: the controllers (or the one), each with every
        combination of the setting axes' values (``()`` where there are none)."""
        names = self.controllers or (self.controller,)
        settings = [
            [(a.path, setting_value(a.path, v)) for v in a.values] for a in self.setting_axes
        ]
        return [(c, tuple(combo)) for c in names for combo in itertools.product(*settings)]

    def for_part(
        self, controller: str, settings: tuple[tuple[str, float | int], ...] = ()
    ) -> SweepConfig:
        """The part of ``controller`` at the setting values ``settings`` (:meth:`parts`): the
        grid without the setting axes, ``dt_cycle``/``substeps`` set, and an identity whose
        settings are the part's (so its plan's digest is its own)."""
        sub = self.for_controller(controller) if self.controllers else self
        if not settings:
            return sub
        values = {SETTING_AXES[path][0]: v for path, v in settings}
        ident = dict(self.identity)
        if ident:
            ident["settings"] = {**ident["settings"], **values}
        axes = tuple(a for a in sub.axes if a.path not in SETTING_AXES)
        return replace(sub, axes=axes, identity=ident, part_settings=tuple(settings), **values)

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        """The config's ``[grid]`` axes, without the ``sample`` axis of ``[uncertainty]``."""
        return self.axes if self.uncertainty is None else self.axes[:-1]

    @property
    def shape(self) -> tuple[int, ...]:
        """The engine's grid shape (the finest grid of a refined sweep, then ``sample`` under
        ``[uncertainty]``), without ``controller``."""
        return tuple(len(a.values) for a in self.axes)

    @property
    def result_shape(self) -> tuple[int, ...]:
        """The result's shape: the grid's, then ``controller`` where several are swept."""
        extra = () if self.controllers is None else (len(self.controllers),)
        return self.shape + extra

    def for_controller(self, controller: str) -> SweepConfig:
        """The same grid for one controller alone (no ``controller`` dimension): ``rfpt.*``
        axes are resolved for it (``path = None`` where it has no transform)."""
        axes = tuple(
            a
            if a.path == SAMPLE  # the draws' index: the same for every controller
            else replace(a, path=_path(self.exp, controller, a.name, f"grid.{a.name!r}"))
            for a in self.axes
        )
        return replace(self, controller=controller, controllers=None, axes=axes)

    @property
    def n_cycles(self) -> int:
        """Cycles a point simulates: ``horizon / dt_cycle`` (a whole number, checked)."""
        return int(round(self.horizon / self.dt_cycle))

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def digest(self) -> str:
        """Identity of the computation (a resumed sweep must match it): the digest of
        :attr:`identity` (config, settings, parameters, the experiment's source)."""
        if not self.identity:
            return sweep_identity.digest(sweep_identity.identity(self))
        return sweep_identity.digest(self.identity)


# ------------------------------------------------------------------------------ config


def _axis(name: str, path: str | None, spec: Any, refine_levels: int | None) -> Axis:
    """The axis ``name = spec``; ``refine_levels``: this axis is refined (its values are the
    finest grid's)."""
    key = f"grid.{name!r}"
    if not isinstance(spec, Mapping):
        raise SweepConfigError(f"{key}: expected a table such as {{ logspace = [-4, 0, 17] }}")
    negate = spec.get("negate", False)
    if not isinstance(negate, bool):
        raise SweepConfigError(f"{key}.negate: expected true or false, got {negate!r}")
    body = {k: v for k, v in spec.items() if k != "negate"}
    values = _axis_values(name, body)
    ((kind, arg),) = body.items()
    if "negate" in spec and kind != "logspace":
        raise SweepConfigError(f"{key}: negate applies to a logspace axis only, not {kind}")
    triple = None
    if kind in ("linspace", "logspace"):
        triple = (float(arg[0]), float(arg[1]), int(arg[2]))
    if refine_levels is not None:
        if triple is None:
            raise SweepConfigError(
                f"{key}: a refined axis (the first two of [grid]) must be linspace or logspace,"
                " not values"
            )
        if triple[2] < 2:
            raise SweepConfigError(f"{key}: a refined axis needs at least 2 points")
        n_fine = (triple[2] - 1) * 2**refine_levels + 1
        values = _axis_values(name, {kind: [arg[0], arg[1], n_fine]})
    if negate:
        values = -values
    return Axis(name, path, values, kind, triple, negate)


def _axis_values(name: str, spec: Any) -> np.ndarray:
    key = f"grid.{name!r}"
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise SweepConfigError(
            f"{key}: expected exactly one of {{values = [...]}}, {{linspace = [start, stop, n]}}"
            ", {logspace = [start_exp, stop_exp, n]} (and negate = true for a logspace)"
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
    controllers = None
    if "controllers" in source:
        if "controller" in source:
            raise SweepConfigError("controller and controllers exclude each other; give one")
        listed = source["controllers"]
        if (
            not isinstance(listed, list)
            or not listed
            or not all(isinstance(c, str) for c in listed)
        ):
            raise SweepConfigError("controllers: expected a non-empty list of controller names")
        if len(set(listed)) != len(listed):
            raise SweepConfigError(f"controllers: {listed!r} names a controller twice")
        controllers = tuple(listed)
        src["controller"] = controllers[0]
    run = run_section(src, relative_to, SweepConfigError)
    exp = run.experiment
    for c in controllers or ():
        if c not in exp.controllers:
            raise SweepConfigError(
                f"controllers: unknown controller {c!r} for {exp.name}; "
                f"known: {', '.join(exp.controllers)}"
            )
    theory = source.get("theory", False)
    if not isinstance(theory, bool):
        raise SweepConfigError(f"theory: expected true or false, got {theory!r}")
    refine = _refine(source.get("refine"))
    tolerance = number(
        source.get("tolerance", DEFAULTS["sweep.tolerance"]), "tolerance", SweepConfigError
    )
    if tolerance <= 0:
        raise SweepConfigError(f"tolerance: must be positive, got {tolerance}")
    class_errors = _class_errors(source.get("class_errors"), exp)
    grid = source.get("grid")
    if not isinstance(grid, Mapping) or not grid:
        raise SweepConfigError("grid: expected a [grid] table with at least one axis")
    if refine is not None and len(grid) < 2:
        raise SweepConfigError("refine: needs at least two [grid] axes (it refines the first two)")
    axes: list[Axis] = []
    pairs: tuple[tuple[str, str], ...] = ()
    for k, (axis_name, spec) in enumerate(grid.items()):
        where = f"grid.{axis_name!r}"
        if axis_name == CONTROLLER_DIM:
            raise SweepConfigError(f"{where}: sweep controllers with controllers = [...]")
        if axis_name == MISMATCH:
            pairs = model_pairs(exp)
            if not pairs:
                raise SweepConfigError(
                    f"{where}: experiment {exp.name} has no approximate-model parameter with a "
                    "true counterpart to mismatch"
                )
        levels = refine.levels if refine is not None and k < 2 else None
        if axis_name in SETTING_AXES:
            axes.append(_setting_axis(axis_name, spec, source, run, levels))
            continue
        for c in controllers or ():  # every controller must resolve it
            _path(exp, c, axis_name, where)
        path = _path(exp, run.controller, axis_name, where, require_key=controllers is None)
        if path is not None and any(a.path == path for a in axes):
            raise SweepConfigError(f"{where}: sets {path} a second time")
        axes.append(_axis(axis_name, path, spec, levels))
    if all(a.path in SETTING_AXES for a in axes):  # every part would be a grid of no axis
        raise SweepConfigError(
            f"grid: {', '.join(a.name for a in axes)} needs a parameter axis beside it (each "
            "value runs as a part over the other axes); add one, e.g. a one-value "
            '"rfpt.A" = { values = [0.01] }'
        )
    unc = _uncertainty(source.get("uncertainty"), exp, run.controller, axes, controllers)
    if unc is not None:
        axes.append(Axis(SAMPLE, SAMPLE, np.arange(unc.samples, dtype=float)))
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
        controllers=controllers,
        theory=theory,
        refine=refine,
        mismatch_pairs=pairs,
        uncertainty=unc,
        class_errors=class_errors,
    )
    if cfg.size > MAX_POINTS:
        what = "grid points x samples" if unc is not None else "points"
        raise SweepConfigError(f"grid: {cfg.size} {what} exceed the limit of {MAX_POINTS}")
    return replace(cfg, identity=sweep_identity.identity(cfg))


def setting_value(path: str, value: float) -> float | int:
    """A setting axis's value as the setting takes it (``substeps`` an int)."""
    return int(value) if SETTING_AXES[path][0] == "substeps" else float(value)


def _setting_axis(name: str, spec: Any, source: Mapping[str, Any], run, levels) -> Axis:
    """The axis ``sim.dt_cycle`` or ``sim.substeps`` (:data:`SETTING_AXES`): each value is
    checked as ``rfpt run --set`` checks it, with the config's ``horizon`` and ``window``
    (seconds); a horizon that is not a whole number of cycles (to 1e-9) is refused, not
    rounded, so that every part simulates the same seconds."""
    where = f"grid.{name!r}"
    key = SETTING_AXES[name][0]
    if key in source:
        raise SweepConfigError(f"{where}: the config sets {key} too; give one of the two")
    if levels is not None:
        raise SweepConfigError(
            f"{where}: a setting axis runs as parts and cannot be refined; put it after the "
            "first two [grid] axes"
        )
    axis = _axis(name, name, spec, None)
    if axis.negate:
        raise SweepConfigError(f"{where}: {key} must be positive; negate does not apply")
    if len(np.unique(axis.values)) != len(axis.values):
        raise SweepConfigError(f"{where}: {axis.values.tolist()!r} names a value twice")
    for v in axis.values:
        if key == "substeps" and not (v >= 1 and float(v).is_integer()):
            raise SweepConfigError(f"{where}: substeps must be positive integers, got {v:g}")
        if key == "dt_cycle" and not v > 0:
            raise SweepConfigError(f"{where}: dt_cycle must be positive seconds, got {v:g}")
        dt = v if key == "dt_cycle" else run.dt_cycle
        substeps = int(v) if key == "substeps" else run.substeps
        check_settings(run.experiment, run.horizon, run.window, float(dt), substeps,
                       SweepConfigError, f"{where} = {v:g}: ")  # fmt: skip
    return axis


def _path(
    exp: Experiment, controller: str, name: str, where: str, *, require_key: bool = False
) -> str | None:
    """The full parameter path of axis ``name`` for ``controller``: ``mismatch`` or a setting
    (``sim.dt_cycle``) itself, ``None`` for an ``rfpt.*`` axis of a controller without a
    transform (unless ``require_key``)."""
    if name == MISMATCH or name in SETTING_AXES:  # not parameters
        return name
    parts = name.split(".")
    if parts[0] == "rfpt" and len(parts) == 2 and exp.rfpt_key(controller) is None:
        if require_key:
            raise SweepConfigError(f"{where}: controller {controller} has no RFPT transform to set")
        return None
    return short_path(
        exp, controller, name, where, SweepConfigError, leaf=True, require_key=require_key
    )


def _uncertainty(
    section: Any,
    exp: Experiment,
    controller: str,
    axes: list[Axis],
    controllers: tuple[str, ...] | None = None,
):
    """``[uncertainty]`` resolved against the experiment (:mod:`.uncertainty`).  With several
    controllers every one sees the same draws of the same paths, so a controller's own
    transform (``rfpt.A``) is not sampled."""
    if section is not None and isinstance(exp.params.get(SAMPLE), Mapping):
        raise SweepConfigError(f"uncertainty: {exp.name} has a parameter group {SAMPLE!r}")
    if any(a.name == SAMPLE for a in axes):
        raise SweepConfigError(f"grid.{SAMPLE!r}: the name of the [uncertainty] dimension")

    def resolve(name: str, where: str) -> str:
        if name in (MISMATCH, SAMPLE, CONTROLLER_DIM):
            raise SweepConfigError(f"{where}: not a parameter path")
        if controllers is not None and name.split(".")[0] == "rfpt" and name.count(".") == 1:
            raise SweepConfigError(
                f"{where}: names each controller's own transform; with controllers = [...] "
                "sample plant, model or initial-state paths (or sweep one controller)"
            )
        return short_path(exp, controller, name, where, SweepConfigError, leaf=True,
                          require_key=True)  # fmt: skip

    taken = [a.path for a in axes if a.path is not None]
    return parse_uncertainty(section, exp.params, resolve, taken, SweepConfigError)


def _class_errors(value: Any, exp: Experiment) -> tuple[str, ...]:
    """``class_errors = [...]`` of a config (each one of the experiment's errors), or the
    experiment's own choice."""
    if value is None:
        return exp.classified_on
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise SweepConfigError(
            f"class_errors: expected a non-empty list of error names of {exp.name} "
            f"({', '.join(exp.error_names)})"
        )
    unknown = [v for v in value if v not in exp.error_names]
    if unknown:
        raise SweepConfigError(
            f"class_errors: unknown error {unknown[0]!r} of {exp.name}; known: "
            f"{', '.join(exp.error_names)}"
        )
    return tuple(dict.fromkeys(value))


def _refine(section: Any) -> Refine | None:
    if section is None:
        return None
    if not isinstance(section, Mapping):
        raise SweepConfigError("refine: expected a [refine] table with levels = L")
    extra = sorted(set(section) - REFINE_KEYS)
    if extra:
        raise SweepConfigError(f"refine.{extra[0]}: unknown key; known: levels, threshold")
    levels = section.get("levels")
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 0:
        raise SweepConfigError(f"refine.levels: expected an integer >= 0, got {levels!r}")
    if levels > 12:
        raise SweepConfigError(f"refine.levels: {levels} levels is more than 12")
    threshold = number(section.get("threshold", REFINE_THRESHOLD), "refine.threshold",
                       SweepConfigError)  # fmt: skip
    if threshold <= 0:
        raise SweepConfigError(f"refine.threshold: must be positive, got {threshold}")
    return Refine(levels, threshold)


def load_config(path: str | os.PathLike) -> SweepConfig:
    """A sweep config file; its experiment reference is relative to the file's directory."""
    source = load_toml(path, "sweep file", SweepConfigError)
    return parse_config(source, Path(path).resolve().parent)
