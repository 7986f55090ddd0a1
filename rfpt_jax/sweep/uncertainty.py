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
:func:`summarize` reduces it over ``sample`` into ``DIR/results.zarr``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from rfpt_jax.config import ConfigError, number
from rfpt_jax.stability import CLASSES
from rfpt_jax.uncertainty import KINDS as KINDS
from rfpt_jax.uncertainty import MAX_SAMPLES as MAX_SAMPLES
from rfpt_jax.uncertainty import QUANTILES as QUANTILES
from rfpt_jax.uncertainty import Z95 as Z95
from rfpt_jax.uncertainty import Distribution, draw, generator, parse_section
from rfpt_jax.uncertainty import wilson as wilson

#: the name of the sample dimension (and of its index axis in the engine's grid)
SAMPLE = "sample"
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


# ------------------------------------------------------------------------------ results


def summarize(samples: Any, unc: Uncertainty, error_names: Sequence[str]) -> Any:
    """Reduce a per-sample result (an ``xarray.Dataset`` with a ``sample`` dimension) over
    the samples: ``p_<class>`` for every class of :data:`rfpt_jax.stability.CLASSES` with its
    95 % Wilson interval ``p_<class>_lo``/``_hi``, ``n_samples``, and for every error
    ``rms_<e>_q05``/``_q50``/``_q95`` over the samples that did not diverge (NaN where all
    did).  The draws are coordinates on ``sample``; with ``keep_samples`` the per-sample
    variables are kept as they are (with the ``sample`` dimension)."""
    n = samples.sizes[SAMPLE]
    cls = samples["stability"]
    grid_dims = [d for d in cls.dims if d != SAMPLE]
    out = {}
    for c in CLASSES:
        k = (cls == c).sum(SAMPLE)
        lo, hi = wilson(k.values, n)
        out[f"p_{c}"] = (grid_dims, k.values / n)
        out[f"p_{c}_lo"] = (grid_dims, lo)
        out[f"p_{c}_hi"] = (grid_dims, hi)
    axis = cls.dims.index(SAMPLE)
    kept = ~(cls == "diverged").values
    for e in error_names:
        rms = np.where(kept, samples[f"rms_{e}"].values, np.nan)
        with np.errstate(all="ignore"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN: every sample diverged
                q = np.nanquantile(rms, QUANTILES, axis=axis)
        for qv, arr in zip(QUANTILES, q, strict=True):
            out[f"rms_{e}_q{round(qv * 100):02d}"] = (grid_dims, arr)
    coords = {d: samples[d] for d in grid_dims}
    coords[SAMPLE] = samples[SAMPLE]
    for j, path in enumerate(unc.paths):
        coords[path] = (SAMPLE, unc.draws[:, j], {"distribution": unc.distributions[j].describe()})
    ds = xr.Dataset(out, coords=coords)
    ds["n_samples"] = n
    if unc.keep_samples:
        ds = xr.merge([ds, samples.drop_vars(unc.paths, errors="ignore")])
    return ds


def sample_sets(ds: Any, j: int) -> list[str]:
    """The ``rfpt run --set`` arguments that rerun sample ``j`` of a result: one
    ``path=value`` per sampled path, the value exact (``repr`` of the float64)."""
    paths = [c for c in ds.coords if c != SAMPLE and ds.coords[c].dims == (SAMPLE,)]
    return [f"{p}={float(ds.coords[p].values[j])!r}" for p in paths]
