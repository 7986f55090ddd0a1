"""Parameter uncertainty in a sweep: ``[uncertainty]``, its draws, and what is stored per point.

A sweep config may add (``docs/uncertainty.md``)::

    [uncertainty]
    samples = 64                 # N, the draws per grid point
    seed = 1                     # numpy PCG64 seed of the draws
    keep_samples = false         # also store every sample's metrics in results.zarr
    level = 0.95                 # the probability the report's contour and robust area use
    "plant.alpha2" = { relative = 0.3 }          # uniform within +-30 % of the experiment's value
    "plant.beta2" = { normal = [1.0, 0.1], truncate = [0.5, 1.5] }
    "initial_state.x1" = { uniform = [-1.0, 1.0] }
    "sensing.sigma" = { lognormal = [-7.0, 0.5] }  # exp(N(mu, sigma))

Any leaf path of the experiment's parameters may be sampled (``plant.*``, ``model.*``,
``initial_state.*``, noise parameters), except one a ``[grid]`` axis sets.  The ``N`` draws
are made once (common random numbers): sample ``j`` is the same plant at every grid point.
The engine runs them as one more axis of the grid, ``sample`` (last, values ``0 .. N-1``), so
``points x samples`` closed loops go through the same ``jit(vmap(simulate))`` blocks as a plain
sweep's points; the per-sample store ``DIR/samples.zarr`` is what resume verifies, and
:func:`rfpt_jax.sweep.reduction.summarize` reduces it over ``sample`` into
``DIR/results.zarr``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rfpt_jax.config import ConfigError, number
from rfpt_jax.sweep.dims import SAMPLE as SAMPLE
from rfpt_jax.uncertainty import KINDS as KINDS
from rfpt_jax.uncertainty import MAX_SAMPLES as MAX_SAMPLES
from rfpt_jax.uncertainty import QUANTILES as QUANTILES
from rfpt_jax.uncertainty import Z95 as Z95
from rfpt_jax.uncertainty import Distribution, draw, generator, parse_section
from rfpt_jax.uncertainty import wilson as wilson

#: the default ``level``: the probability of convergence a report contours
DEFAULT_LEVEL = 0.95
OPTIONS = ("samples", "seed", "keep_samples", "level")


@dataclass(frozen=True)
class Uncertainty:
    """A validated ``[uncertainty]``: ``samples`` draws of every path of ``distributions``,
    ``draws`` of shape ``(samples, len(paths))`` in the config's path order."""

    samples: int
    seed: int
    distributions: tuple[Distribution, ...]
    draws: np.ndarray
    keep_samples: bool = False
    level: float = DEFAULT_LEVEL

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(d.path for d in self.distributions)


def parse_uncertainty(
    section: Any,
    params: Mapping[str, Any],
    resolve: Any,
    taken: Sequence[str],
    error: type[ConfigError],
) -> Uncertainty | None:
    """``[uncertainty]`` of a config (``None`` when absent); every mistake raises ``error``
    (the distributions: :func:`rfpt_jax.uncertainty.parse_section`).

    ``resolve(name, where) -> path``: the config's own path resolution (short ``rfpt.*``
    names); ``taken``: the paths the grid sets, which may not be sampled as well."""
    if section is None:
        return None
    clash = "is a [grid] axis too; sample it or sweep it"
    samples, seed, dists = parse_section(section, params, resolve, taken, error, OPTIONS, clash)
    keep = section.get("keep_samples", False)
    if not isinstance(keep, bool):
        raise error(f"uncertainty.keep_samples: expected true or false, got {keep!r}")
    level = number(section.get("level", DEFAULT_LEVEL), "uncertainty.level", error)
    if not 0 < level < 1:
        raise error(f"uncertainty.level: expected a probability in (0, 1), got {level}")
    draws = draw(dists, samples, generator(seed), error)
    return Uncertainty(samples, seed, dists, draws, keep, level)


def sample_sets(ds: Any, j: int) -> list[str]:
    """The ``rfpt run --set`` arguments that rerun sample ``j`` of a result: one
    ``path=value`` per sampled path, the value exact (``repr`` of the float64)."""
    paths = [c for c in ds.coords if c != SAMPLE and ds.coords[c].dims == (SAMPLE,)]
    return [f"{p}={float(ds.coords[p].values[j])!r}" for p in paths]
