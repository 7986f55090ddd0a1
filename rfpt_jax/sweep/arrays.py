"""A sweep store in xarray's zarr conventions, created and read without xarray, pandas or
dask (issue 26: those three cost about a second of a report that draws four heatmaps, and
1.4 s of CPU of a sweep that only creates its store's layout).

:func:`create_store` writes an empty store's layout (coordinates, fill-valued variables,
attributes) as ``Dataset.to_zarr(compute=False)`` writes it from lazy arrays;
``tests/test_sweep_arrays.py`` compares its metadata and files with xarray's.

:func:`open_store` (:func:`read_store`, then :func:`frame`) reads every array of a zarr
(format 2) store written by xarray: the dimension names from ``_ARRAY_DIMENSIONS``, the
non-dimension coordinates from the ``coordinates`` attributes, and the values decoded as
xarray decodes them (a fill value masks to NaN; the stores hold floats with a NaN fill,
booleans, fixed-width strings and integer indices).  ``tests/test_sweep_arrays.py`` checks
it against ``xarray.open_zarr`` variable by variable.  Selection (:meth:`Frame.sel`,
:meth:`Var.sel`) is by coordinate value, one value per named dimension, as ``Dataset.sel``
with scalars.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr

DIMS_ATTR = "_ARRAY_DIMENSIONS"


class Var:
    """One array with its dimension names (``dims``), attributes and the coordinates of the
    frame it belongs to (for :meth:`sel`).  Shapes: ``values.shape == (len(c) for c in
    dims)``."""

    def __init__(
        self,
        dims: Sequence[str],
        values: Any,
        attrs: Mapping[str, Any] | None = None,
        coords: Mapping[str, Var] | None = None,
    ) -> None:
        self.dims = tuple(dims)
        self.values = np.asarray(values)
        self.attrs = dict(attrs or {})
        self._coords = coords if coords is not None else {}
        if self.values.ndim != len(self.dims):
            raise ValueError(f"{len(self.dims)} dimension names for {self.values.ndim} axes")

    @property
    def shape(self) -> tuple[int, ...]:
        return self.values.shape

    @property
    def ndim(self) -> int:
        return self.values.ndim

    @property
    def size(self) -> int:
        return int(self.values.size)

    @property
    def sizes(self) -> dict[str, int]:
        return dict(zip(self.dims, self.values.shape, strict=True))

    def __float__(self) -> float:
        return float(self.values)

    def __getitem__(self, name: str) -> Var:
        """The coordinate ``name`` (``var["rfpt.A"].values``, as a ``DataArray`` gives it)."""
        return self._coords[name]

    def _like(self, dims: Sequence[str], values: Any) -> Var:
        return Var(dims, values, self.attrs, self._coords)

    def transpose(self, *dims: str) -> Var:
        return self._like(dims, np.transpose(self.values, [self.dims.index(d) for d in dims]))

    def sel(self, sel: Mapping[str, Any] | None = None, **kw: Any) -> Var:
        """The array at one coordinate value of each named dimension (which drops out)."""
        sel = {**(sel or {}), **kw}
        index = tuple(
            _position(self._coords, d, sel[d]) if d in sel else slice(None) for d in self.dims
        )
        return self._like([d for d in self.dims if d not in sel], self.values[index])

    def mean(self, dim: str | Sequence[str]) -> Var:
        dims = [dim] if isinstance(dim, str) else list(dim)
        axes = tuple(self.dims.index(d) for d in dims)
        return self._like([d for d in self.dims if d not in dims], self.values.mean(axis=axes))

    def min(self) -> Any:
        return self.values.min()

    def max(self) -> Any:
        return self.values.max()

    def __eq__(self, other: object) -> Var:  # type: ignore[override]
        return self._like(self.dims, self.values == other)

    __hash__ = None  # type: ignore[assignment]


def _position(coords: Mapping[str, Var], dim: str, value: Any) -> int:
    if dim not in coords:
        raise KeyError(f"no coordinate {dim!r}")
    hits = np.flatnonzero(coords[dim].values == value)
    if len(hits) != 1:
        raise KeyError(f"{value!r} is not a value of {dim!r}")
    return int(hits[0])


class Frame:
    """Named arrays over shared dimensions: data variables, coordinates and the store's
    attributes; ``frame.name`` and ``frame["name"]`` give a :class:`Var`."""

    def __init__(
        self, data: Mapping[str, Var], coords: Mapping[str, Var], attrs: Mapping[str, Any]
    ) -> None:
        self.coords: dict[str, Var] = {}
        self.coords.update(
            {k: Var(v.dims, v.values, v.attrs, self.coords) for k, v in coords.items()}
        )
        self.data = {k: Var(v.dims, v.values, v.attrs, self.coords) for k, v in data.items()}
        self.attrs = dict(attrs)

    @property
    def data_vars(self) -> list[str]:
        return list(self.data)

    @property
    def sizes(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v in (*self.coords.values(), *self.data.values()):
            out.update(zip(v.dims, v.shape, strict=True))
        return out

    def __contains__(self, name: object) -> bool:
        return name in self.data or name in self.coords

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __getitem__(self, name: str) -> Var:
        if name in self.data:
            return self.data[name]
        if name in self.coords:
            return self.coords[name]
        raise KeyError(name)

    def __setitem__(self, name: str, var: Var) -> None:
        self.data[name] = Var(var.dims, var.values, var.attrs, self.coords)

    def __getattr__(self, name: str) -> Var:
        if name.startswith("_") or name in ("data", "coords", "attrs"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None

    def sel(self, sel: Mapping[str, Any]) -> Frame:
        """Every variable and coordinate at one coordinate value of each dimension in ``sel``
        (a selected dimension's coordinate drops out, as with ``Dataset.sel`` of scalars)."""
        data = {
            k: v.sel({d: x for d, x in sel.items() if d in v.dims}) for k, v in self.data.items()
        }
        coords = {
            k: v.sel({d: x for d, x in sel.items() if d in v.dims})
            for k, v in self.coords.items()
            if k not in sel
        }
        return Frame(data, coords, self.attrs)


def _decode(values: np.ndarray, fill: Any) -> np.ndarray:
    """An array's values (as stored) as xarray decodes them: where a numeric array equals its
    fill value, NaN (integers become floats, as xarray's masking makes them)."""
    if fill is None or values.dtype.kind not in "iuf":
        return values
    if values.dtype.kind == "f" and np.isnan(fill):
        return values
    mask = values == fill
    return np.where(mask, np.nan, values) if mask.any() else values


#: an array of :func:`create_store`: ``(dims, values)`` or ``(dims, values, attrs)``
Spec = tuple[Any, ...]


def create_store(
    path: str | Path,
    coords: Mapping[str, Spec],
    variables: Mapping[str, tuple[Sequence[str], np.dtype, Any]],
    chunks: Sequence[int],
    attrs: Mapping[str, Any],
) -> None:
    """Create the zarr (format 2, consolidated) store ``path`` as xarray writes a dataset of
    lazy fill-valued variables with ``compute=False``: each coordinate ``name: (dims, values[,
    attrs])`` stored whole in one chunk; each variable ``name: (dims, dtype, fill)`` of the
    coordinates' shape in ``chunks``, with no chunk written (every element reads as its fill
    value: NaN for floats, ``False``/``""`` where the fill is ``None``); a variable names the
    non-dimension coordinates on its dimensions in ``coordinates``; ``attrs`` are the group's.

    Shapes: a coordinate's ``values`` has one length per name in its ``dims``; every
    variable's dims are dimension coordinates, and ``len(chunks) == len(dims)``."""
    group = zarr.open_group(str(path), mode="w", zarr_format=2)
    sizes: dict[str, int] = {}
    aux: list[tuple[str, tuple[str, ...]]] = []  # non-dimension coordinates, in order
    for name, (dims, values, *rest) in coords.items():
        values = np.asarray(values)
        dims = (dims,) if isinstance(dims, str) else tuple(dims)
        sizes.update(zip(dims, values.shape, strict=True))
        fill = np.nan if values.dtype.kind == "f" else None
        a = group.create_array(name, shape=values.shape, chunks=values.shape or None,
                               dtype=values.dtype, fill_value=fill)  # fmt: skip
        a[...] = values
        a.attrs.update({**(rest[0] if rest else {}), DIMS_ATTR: list(dims)})  # xarray's order
        if dims != (name,):
            aux.append((name, dims))
    for name, (dims, dtype, fill) in variables.items():
        shape = tuple(sizes[d] for d in dims)
        a = group.create_array(name, shape=shape, chunks=tuple(chunks), dtype=dtype,
                               fill_value=fill)  # fmt: skip
        on = " ".join(c for c, cd in aux if set(cd) <= set(dims))
        a.attrs.update({**({"coordinates": on} if on else {}), DIMS_ATTR: list(dims)})
    group.attrs.update(dict(attrs))
    zarr.consolidate_metadata(str(path))


def read_store(store: str | Path) -> tuple[Any, dict[str, np.ndarray]]:
    """``(group, stored)``: the open zarr group of ``store`` (attributes, shapes, chunks) and
    every array in it, whole and as stored (a fill value as it is: what the done-markers of
    :mod:`rfpt_jax.sweep.markers` hash), each chunk read once.  :func:`frame` decodes them and
    :func:`rfpt_jax.sweep.report.check_markers` verifies them, so ``rfpt report`` reads its store
    once."""
    group = zarr.open_group(str(store), mode="r")
    return group, {str(k): np.asarray(group[k][...]) for k in group.array_keys()}


def frame(group: Any, stored: Mapping[str, np.ndarray]) -> Frame:
    """The :class:`Frame` of a store read by :func:`read_store` (its ``group`` and ``stored``
    arrays): dimension names, coordinates, attributes and decoded values."""
    arrays = {k: group[k] for k in stored}
    dims = {k: list(a.attrs.get(DIMS_ATTR, [])) for k, a in arrays.items()}
    coord_names = {d for ds in dims.values() for d in ds} & arrays.keys()
    for a in (*arrays.values(), group):
        coord_names |= set(str(a.attrs.get("coordinates", "")).split()) & arrays.keys()
    data, coords = {}, {}
    for k, a in arrays.items():
        attrs = {n: v for n, v in a.attrs.items() if n not in (DIMS_ATTR, "coordinates")}
        values = _decode(stored[k], a.fill_value)
        (coords if k in coord_names else data)[k] = Var(dims[k], values, attrs)
    attrs = {k: v for k, v in group.attrs.items() if k != "coordinates"}
    return Frame(data, coords, attrs)


def open_store(store: str | Path) -> Frame:
    """Every array of the zarr store ``store`` (written by xarray's ``to_zarr``, format 2)."""
    return frame(*read_store(store))
