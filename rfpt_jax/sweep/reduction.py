"""The reduction of an ``[uncertainty]`` sweep over its samples (issue #27): the per-sample
store ``DIR/samples.zarr`` into ``DIR/results.zarr`` (``p_<class>`` with Wilson intervals, RMS
quantiles).  It works on ``xarray.Dataset`` objects, so it imports xarray (and pandas), as
only :mod:`rfpt_jax.sweep.atlas` does besides; a plain sweep loads neither (issue 26,
``docs/engine.md``)."""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr

from rfpt_jax.outputs import write_json
from rfpt_jax.stability import CLASSES
from rfpt_jax.sweep.dims import SAMPLE
from rfpt_jax.sweep.markers import check_store, store_record
from rfpt_jax.sweep.store import SweepPlan, _open_group, _remove, summary_mark, write_store
from rfpt_jax.sweep.uncertainty import QUANTILES, Uncertainty, wilson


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


def write_summary(plan: SweepPlan, *, keep: bool = False) -> None:
    """``DIR/results.zarr`` of a complete ``[uncertainty]`` sweep: ``samples.zarr`` reduced
    over ``sample`` (:func:`summarize`), with its attributes and
    the ``[uncertainty]`` section; written through a temporary and one rename, then marked
    done in ``DIR/results_done.json`` (:func:`rfpt_jax.sweep.markers.store_record`: every
    array, the draws included).  ``keep``: a summary that matches its marker is kept (a
    resume that computed nothing); one that does not is reduced again."""
    mark = summary_mark(plan.out)
    if keep and check_store(plan.result, mark) is None:
        return
    cfg = plan.cfg
    samples = xr.open_zarr(plan.store).load()
    ds = summarize(samples, cfg.uncertainty, cfg.exp.error_names)
    ds.attrs.update(samples.attrs)
    ds.attrs["samples"] = cfg.uncertainty.samples
    ds.attrs["seed"] = cfg.uncertainty.seed
    ds.attrs["level"] = cfg.uncertainty.level
    ds.attrs["uncertainty"] = json.dumps(cfg.source["uncertainty"], default=str)
    ds.attrs["sampled_paths"] = list(cfg.uncertainty.paths)  # the config's order
    mark.unlink(missing_ok=True)  # never a marker beside a store it did not record
    _remove(plan.result)  # a resumed sweep's earlier summary (os.replace keeps no directory)
    write_store(ds, plan.result)
    write_json(mark, store_record(_open_group(plan.result)))
