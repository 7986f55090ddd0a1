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


def _files(store) -> dict[str, bytes]:
    return {
        str(f.relative_to(store)): f.read_bytes() for f in sorted(store.rglob("*")) if f.is_file()
    }


def test_create_store_writes_what_xarray_writes_from_lazy_arrays(tmp_path):
    """The sweep's layout (``arrays.create_store``) byte for byte as ``Dataset.to_zarr`` of
    dask arrays with ``compute=False`` writes it: dimension coordinates with attributes, a
    non-dimension coordinate (an ``[uncertainty]`` draw), an integer index, and float, bool
    and string variables left unwritten."""
    da = pytest.importorskip("dask.array")
    shape, chunks = (3, 2, 4), (1, 2, 4)
    dims = ["rfpt.A", "rfpt.K", "sample"]
    coords = {
        "rfpt.A": ("rfpt.A", np.array([1e-3, 1e-2, 1e10]), {"path": "rfpt.G2.A"}),
        "rfpt.K": ("rfpt.K", np.array([-100.0, 3.5]), {"path": "rfpt.G2.K"}),
        "sample": ("sample", np.arange(4), {"path": "sample"}),
        "plant.alpha2": ("sample", np.array([0.9, 1.1, 1.0, 0.95])),
    }
    variables = {
        "rms_e1": (dims, np.dtype(float), np.nan),
        "diverged": (dims, np.dtype(bool), None),
        "stability": (dims, np.dtype("<U17"), None),
    }
    attrs = {"complete": False, "window": [0.0, 1.0], "config": '{"a": 1}'}
    arrays.create_store(tmp_path / "ours.zarr", coords, variables, chunks, attrs)
    lazy = {
        "rms_e1": (dims, da.full(shape, np.nan, chunks=-1)),
        "diverged": (dims, da.zeros(shape, dtype=bool, chunks=-1)),
        "stability": (dims, da.full(shape, "", dtype="<U17", chunks=-1)),
    }
    ref = xr.Dataset(lazy, coords=coords, attrs=attrs)
    ref.to_zarr(tmp_path / "ref.zarr", mode="w", consolidated=True, zarr_format=2,
                encoding={v: {"chunks": chunks} for v in lazy}, compute=False)  # fmt: skip
    ours, theirs = _files(tmp_path / "ours.zarr"), _files(tmp_path / "ref.zarr")
    assert sorted(ours) == sorted(theirs)
    assert {k for k in ours if ours[k] != theirs[k]} == set()
    back = xr.open_zarr(tmp_path / "ours.zarr", chunks=None).load()
    assert back["plant.alpha2"].dims == ("sample",) and back.stability.values[0, 0, 0] == ""
    assert np.isnan(back.rms_e1.values).all() and not back.diverged.values.any()
