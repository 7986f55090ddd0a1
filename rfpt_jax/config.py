"""One TOML reader, one error type and the defaults of every command (python-control's
``config.py``: dotted ``command.key`` defaults in one place).

Every config a command reads (a run file, a sweep config, a tune config) goes through
:func:`load_toml` and the checks below; a problem is one :class:`ConfigError` whose message
names the key (``optimizer.steps: expected an integer >= 1, got 0``).  :func:`run_section`
reads what every config shares (``experiment``, ``controller``, ``horizon``, ``dt_cycle``,
``substeps``, ``window``) and resolves the experiment *once*: a name, ``package.module:ATTR``
or ``path/to/file.py:ATTR`` relative to the config file's directory.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rfpt_jax.errors import ConfigError as ConfigError
from rfpt_jax.experiments.base import Experiment
from rfpt_jax.experiments.registry import ExperimentError, canonical, resolve
from rfpt_jax.params import ParameterPathError, get_node, get_path
from rfpt_jax.stability import DEFAULT_TOLERANCE

#: every command's defaults, by dotted key
DEFAULTS: dict[str, Any] = {
    "sweep.chunk": 4096,
    "sweep.tolerance": DEFAULT_TOLERANCE,
    "tune.checkpoint": "auto",
    "tune.optimizer.name": "adam",
    "tune.optimizer.learning_rate": 0.05,
    "tune.optimizer.steps": 50,
    "tune.starts.n": 1,
    "tune.starts.seed": 0,
    "tune.starts.spread": 0.1,
}


def load_toml(path: str | os.PathLike, what: str, error: type[ConfigError] = ConfigError):
    """A TOML file as a mapping; a missing or malformed file raises ``error``."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{what} {str(p)!r} does not exist")
    try:
        return tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise error(f"{p.name}: malformed TOML: {e}") from None
    except OSError as e:
        raise error(f"{what} {str(p)!r}: {e.strerror or e}") from None


def number(value: Any, key: str, error: type[ConfigError] = ConfigError) -> float:
    """``value`` as a finite float (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"{key}: {value!r} is not a number")
    if not math.isfinite(value):
        raise error(f"{key}: {value!r} is not finite")
    return float(value)


def integer(value: Any, key: str, minimum: int, error: type[ConfigError] = ConfigError) -> int:
    """``value`` as an int of at least ``minimum`` (not a bool, not a float)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise error(f"{key}: expected an integer >= {minimum}, got {value!r}")
    return value


def table(
    source: Mapping[str, Any],
    key: str,
    known: set[str] | None = None,
    error: type[ConfigError] = ConfigError,
) -> dict[str, Any]:
    """The sub-table ``source[key]`` (empty when absent), with only ``known`` keys."""
    t = source.get(key, {})
    if not isinstance(t, Mapping):
        raise error(f"{key}: expected a table")
    if known is not None:
        extra = sorted(set(t) - known)
        if extra:
            raise error(f"{key}.{extra[0]}: unknown key; known: {', '.join(sorted(known))}")
    return dict(t)


def only_keys(source: Mapping[str, Any], known: set[str], error: type[ConfigError]) -> None:
    """Refuse a top-level key outside ``known``."""
    extra = sorted(set(source) - known)
    if extra:
        raise error(f"unknown key {extra[0]!r}; known: {', '.join(sorted(known))}")


def experiment(
    ref: Any, relative_to: str | os.PathLike | None, error: type[ConfigError] = ConfigError
) -> tuple[Experiment, str | None]:
    """The experiment ``ref`` names, and the reference another process resolves it by
    (``None`` for a name registered with an object in this process only)."""
    if not isinstance(ref, str):
        raise error(f"experiment: expected a name or reference, got {ref!r}")
    try:
        exp = resolve(ref, relative_to=relative_to)  # shapes checked: before compiling
    except ExperimentError as e:
        raise error(f"experiment: {e}") from None
    try:
        return exp, canonical(ref, relative_to=relative_to)
    except ExperimentError:
        return exp, None


def short_path(
    exp: Experiment,
    controller: str,
    name: str,
    where: str,
    error: type[ConfigError] = ConfigError,
    *,
    leaf: bool = False,
    require_key: bool = False,
) -> str:
    """``rfpt.A`` -> ``rfpt.<the controller's key>.A`` (:meth:`Experiment.rfpt_key`); the
    path must exist in the experiment's parameters (a value with ``leaf``, else a value or a
    group).  ``require_key``: ``rfpt.X`` for a controller without a transform is an error."""
    parts = name.split(".")
    if parts[0] == "rfpt" and len(parts) == 2:
        key = exp.rfpt_key(controller)
        if key is None and require_key:
            raise error(f"{where}: controller {controller} has no RFPT transform to set")
        if key is not None:
            name = f"rfpt.{key}.{parts[1]}"
    try:
        (get_path if leaf else get_node)(exp.params, name)
    except ParameterPathError as e:
        raise error(f"{where}: {e}") from None
    return name


@dataclasses.dataclass(frozen=True)
class RunSection:
    """What a sweep or tune config says to simulate and for how long."""

    experiment: Experiment
    #: a reference to ``experiment`` that another process (a Dask worker) can resolve
    #: (``None``: registered in this process only)
    reference: str | None
    controller: str
    horizon: float
    window: tuple[float, float]
    dt_cycle: float
    substeps: int

    @property
    def n_cycles(self) -> int:
        return int(round(self.horizon / self.dt_cycle))


def _check_window_samples(w0: float, w1: float, dt: float, n: int, error) -> None:
    """The window must hold a cycle of the loop (its samples are at ``k * dt_cycle``,
    ``k = 0 .. n - 1``, :func:`rfpt_jax.loop.simulate`): without one, every point's objective
    and RMS would be undefined, which is a mistake in the config, not a divergence."""
    k = max(0, math.floor(w0 / dt))
    while k * dt < w0:
        k += 1
    if k >= n or k * dt > w1:
        raise error(
            f"window: [{w0:g}, {w1:g}] holds no cycle of the loop (cycles every dt_cycle "
            f"{dt:g} from 0 to {(n - 1) * dt:g}); widen it"
        )


def run_section(
    source: Mapping[str, Any],
    relative_to: str | os.PathLike | None = None,
    error: type[ConfigError] = ConfigError,
) -> RunSection:
    """``experiment`` (resolved relative to ``relative_to``), ``controller``, ``horizon``,
    ``dt_cycle``, ``substeps`` and ``window`` (defaults: the experiment's settings)."""
    exp, ref = experiment(source.get("experiment"), relative_to, error)
    controller = source.get("controller")
    if controller not in exp.controllers:
        raise error(
            f"controller: unknown controller {controller!r} for {exp.name}; "
            f"known: {', '.join(exp.controllers)}"
        )
    s = exp.settings
    horizon = number(source.get("horizon", s.horizon), "horizon", error)
    dt = number(source.get("dt_cycle", s.dt_cycle), "dt_cycle", error)
    for key, value in (("horizon", horizon), ("dt_cycle", dt)):
        if value <= 0:
            raise error(f"{key}: must be positive, got {value}")
    substeps = source.get("substeps", s.substeps)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise error(f"substeps: must be a positive integer, got {substeps!r}")
    window = source.get("window", [min(s.window_start, horizon / 2), horizon])
    if not isinstance(window, list) or len(window) != 2:
        raise error("window: expected [start, end] in seconds")
    w0, w1 = (number(v, "window", error) for v in window)
    if not 0 <= w0 < w1 <= horizon:
        raise error(f"window: need 0 <= start < end <= horizon, got [{w0}, {w1}]")
    check_settings(exp, horizon, (w0, w1), dt, substeps, error)
    return RunSection(exp, ref, controller, horizon, (w0, w1), dt, substeps)


def check_settings(
    exp: Experiment,
    horizon: float,
    window: tuple[float, float],
    dt_cycle: float,
    substeps: int,
    error: type[ConfigError] = ConfigError,
    where: str = "",
) -> None:
    """Refuse, in one line, settings ``rfpt run --set sim.*`` would refuse (a horizon that is
    not a whole number of cycles, too many cycles, :meth:`Settings.validate`) or whose
    ``window`` holds no cycle of the loop; ``where`` prefixes the message (a sweep axis)."""
    w0, w1 = window
    try:
        dataclasses.replace(
            exp.settings, dt_cycle=dt_cycle, horizon=horizon, window_start=w0, substeps=substeps
        ).validate()
        _check_window_samples(w0, w1, dt_cycle, int(round(horizon / dt_cycle)), error)
    except (ValueError, ConfigError) as e:
        raise error(f"{where}{e}") from None
