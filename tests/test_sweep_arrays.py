"""``rfpt report`` reads a store without xarray (:mod:`rfpt_jax.sweep.arrays`): every variable,
coordinate and attribute must come back as ``xarray.open_zarr`` decodes it, for a plain sweep
and for an ``[uncertainty]`` sweep (its draws are non-dimension coordinates on ``sample``)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from rfpt_jax import sweep
from rfpt_jax.sweep import arrays

GRID = {"rfpt.A": {"values": [1e-3, 1e-2, 1e10]}, "rfpt.K": {"values": [-100.0, 1e10]}}
PLAIN = {"experiment": "ch6-duffing", "controller": "C6", "horizon": 0.05,
         "window": [0.0, 0.05], "grid": GRID}  # fmt: skip
UNCERTAIN = PLAIN | {
    "uncertainty": {
        "samples": 3,
        "seed": 1,
        "keep_samples": True,
        "plant.alpha2": {"relative": 0.3},
    }  # fmt: skip
}


def _same(a, b) -> None:
    assert a.dims == b.dims
    assert a.values.dtype == b.values.dtype
    np.testing.assert_array_equal(a.values, b.values)
    assert dict(a.attrs) == dict(b.attrs)


@pytest.mark.parametrize("src", [PLAIN, UNCERTAIN], ids=["plain", "uncertainty"])
def test_a_store_reads_as_xarray_reads_it(src, tmp_path):
    plan = sweep.run_sweep(sweep.parse_config(src), tmp_path / "s")
    store = tmp_path / "s" / "results.zarr"
    ref = xr.open_zarr(store, chunks=None).load()
    ds = arrays.open_store(store)
    assert ds.data_vars == list(ref.data_vars)
    assert sorted(ds.coords) == sorted(ref.coords)
    assert ds.attrs == ref.attrs
    assert ds.sizes == dict(ref.sizes)
    for name in [*ref.data_vars, *ref.coords]:
        _same(ds[name], ref[name].variable)
    assert plan.store.exists()
    # a facet, a mean and a comparison as the report takes them
    sel = {"rfpt.K": 1e10}
    var = "p_converged" if "samples" in ref.attrs else "rms_e1"
    _same(ds.sel(sel)[var], ref.sel(sel)[var].variable)
    conv = ds.stability == "converged"
    expect = (ref.stability == "converged").mean(dim=["rfpt.A"])
    _same(conv.mean(dim=["rfpt.A"]), expect.variable)
    with pytest.raises(KeyError, match="not a value"):
        ds.sel({"rfpt.K": 7.0})
