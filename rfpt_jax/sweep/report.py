"""Heatmap reports of a finished sweep: ``rfpt report DIR``.

Writes into ``DIR``: ``stability.png`` (the class of every point), ``log10_rms.png``
(``log10`` of the window RMS the class is decided on: the largest over the sweep's
``class_errors``) and, for a plant with several errors, ``log10_rms_<e>.png`` for each error,
all over the first two axes and faceted over the others, with the measured contraction
boundary ``|G'| = 1`` (the edge of the region where the spectral radius of the iteration's
Jacobian stays below 1 at every window cycle, ``rho_contractive``) drawn as a dashed line,
and, where it differs (a vector iteration), the edge of the induced 2-norm's region
(``contractive``) dotted;
diverged points (RMS ``inf``) are grey and points without window samples (``NaN``) white on
the RMS maps, each with a legend entry; and ``index.html`` that shows them with the config,
the class rule, class counts, timings and versions.

Atlas sweeps (issue #16, ``docs/atlas.md``) add: the predicted band of ch. 4.2
(``theory_contractive``, :mod:`rfpt_jax.sweep.theory`) drawn as magenta lines over the maps,
with its shares of the converged region on the page; the refinement mesh (the computed points
as small dots) on ``stability.png`` of a refined sweep; and, for a sweep with a ``mismatch``
axis, ``stable_area.png``: the share of converged points of the plane of the first two axes
against ``mismatch``, one curve per controller (the maps are faceted by ``mismatch`` and
``controller`` like any further axis).  On log-spaced axes (and on the refined grid, which is
uniform in the axes' own spacing) the share of grid points is the share of the plane's area on
log axes.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from rfpt_jax import drawpool, plotting
from rfpt_jax.errors import ReportError as ReportError
from rfpt_jax.experiments.registry import ExperimentError, info
from rfpt_jax.outputs import atomic_file
from rfpt_jax.stability import CLASSES
from rfpt_jax.sweep import arrays, basin, markers
from rfpt_jax.sweep.dims import CONTROLLER_DIM, MISMATCH, SAMPLE, SETTING_AXES

CLASS_COLORS = {
    "converged": "#1a9850",
    "bounded": "#fee08b",
    "false_fixed_point": "#8c510a",
    "chattering": "#d73027",
    "diverged": "#404040",
}


def _share(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f} %"


def _fmt(v: Any) -> str:
    return str(v) if isinstance(v, str | np.str_) else f"{v:.3g}"


def _label(labels, dim: str, v: Any) -> str:
    """A value's tick label: the experiment's name for it, else the number (or string)."""
    if isinstance(v, str | np.str_):
        return str(v)
    return labels.get(dim, {}).get(float(v), _fmt(v))


def _facets(ds) -> list[dict[str, Any]]:
    dims = list(ds.stability.dims)
    rest = dims[2:]
    return [dict(zip(rest, combo, strict=True)) for combo in product(*(ds[d].values for d in rest))]


def _ticks(da, dim, labels) -> list[str]:
    return [_label(labels, dim, v) for v in da[dim].values]


def _dim_name(ds, dim: str) -> str:
    """An axis's label: its name, and its coordinate's units where it has some
    (``sim.dt_cycle (s)``)."""
    units = ds[dim].attrs.get("units", "") if dim in ds.coords else ""
    return f"{dim} ({units})" if units and units != "1" else dim


def _axes_labels(ax, xs, ys, dims: Sequence[str], sel: Mapping[str, Any], labels) -> None:
    """A heatmap panel's ticks (at most about 9 per axis), axis names (``dims``: as
    :func:`_dim_name` gives them) and facet title."""
    step = max(1, len(xs) // 9)
    ax.set_xticks(range(0, len(xs), step), xs[::step], rotation=45, ha="right", fontsize=8)
    ystep = max(1, len(ys) // 9)
    ax.set_yticks(range(0, len(ys), ystep), ys[::ystep], fontsize=8)
    ax.set_xlabel(dims[0])
    if len(dims) > 1:
        ax.set_ylabel(dims[1])
    facet = [f"{k} = {_label(labels or {}, k, v)}" for k, v in sel.items()]
    ax.set_title(", ".join(facet) or " ", fontsize=9)


def _panel_2d(da, dims, labels=None):
    """``(values, x labels, y labels)`` with x = first axis, y = second axis (or one row);
    ``labels`` names the values of categorical axes (``{"plant.road": {0.0: "dry"}}``)."""
    labels = labels or {}
    arr = np.asarray(da.transpose(*dims).values)
    xs = _ticks(da, dims[0], labels)
    ys = _ticks(da, dims[1], labels) if len(dims) > 1 else [""]
    return (arr.T if arr.ndim == 2 else arr[None, :]), xs, ys


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 3)
    return -(-n // cols), cols


#: the measured contraction boundary's variable and legend label, by preference: the spectral
#: radius of the iteration's Jacobian (the local convergence condition), else (a store written
#: before issue 24) its induced 2-norm
BOUNDARIES = (
    ("rho_contractive", "measured |G'| = 1 (spectral radius)"),
    ("contractive", "measured |G'| = 1 (induced 2-norm)"),
)


#: the induced 2-norm's edge, drawn beside the spectral radius's where the two differ (a
#: vector iteration; for a scalar one they are the same)
NORM_COLOR = "#2166ac"
NORM_LABEL = "measured ||G'||_2 = 1 (induced 2-norm)"


def boundary_var(ds) -> tuple[str, str]:
    """``(variable, label)`` of the contour :func:`_heatmaps` draws (:data:`BOUNDARIES`)."""
    return next((v, label) for v, label in BOUNDARIES if v in ds)


def _heatmaps(ds, var: str, path: Path, title: str, *, log: bool = True, labels=None) -> None:
    dims = list(ds.stability.dims)[:2]
    contour_var, contour_label = boundary_var(ds)
    facets = _facets(ds)
    rows, cols = _grid(len(facets))
    nx = ds.sizes[dims[0]]
    fig, axes = plotting.subplots(
        rows,
        cols,
        figsize=(min(7.0, max(4.5, 0.2 * nx + 2.5)) * cols, 3.4 * rows + 0.6),
        squeeze=False,
        layout="constrained",
    )
    codes = {c: i for i, c in enumerate(CLASSES)}
    cmap = ListedColormap([CLASS_COLORS[c] for c in CLASSES])
    norm = BoundaryNorm(np.arange(len(CLASSES) + 1) - 0.5, len(CLASSES))
    image = None
    drew_boundary = drew_band = drew_mesh = drew_div = drew_blank = drew_norm = False
    for ax, sel in zip(axes.flat, facets, strict=False):
        sub = ds.sel(sel) if sel else ds
        if var == "stability":
            names, xs, ys = _panel_2d(sub.stability, dims, labels)
            z = np.vectorize(lambda s: codes.get(s, np.nan), otypes=[float])(names)
            image = ax.imshow(z, origin="lower", aspect="auto", cmap=cmap, norm=norm)
        else:
            vals, xs, ys = _panel_2d(sub[var], dims, labels)
            vals = np.asarray(vals, dtype=float)
            # a diverged point (RMS inf) is drawn in the class map's grey; a point without a
            # finite value (no window samples, NaN) stays white: both have a legend entry
            div, _, _ = _panel_2d(sub.diverged, dims, labels)
            div = np.asarray(div, dtype=bool)
            vals = np.where(np.isfinite(vals), vals, np.nan)
            z = np.log10(np.where(vals > 0, vals, np.nan)) if log else vals
            image = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis_r")
            if np.isfinite(z).any():
                image.set_clim(np.nanmin(z), np.nanmax(z))
            if div.any():
                drew_div = True
                grey = ListedColormap([CLASS_COLORS["diverged"]])
                ax.imshow(np.where(div, 1.0, np.nan), origin="lower", aspect="auto", cmap=grey)
            drew_blank |= bool((~np.isfinite(z) & ~div).any())
        contractive, _, _ = _panel_2d(sub[contour_var], dims, labels)
        c = np.asarray(contractive, dtype=float)
        if c.shape[0] > 1 and c.shape[1] > 1 and 0 < c.mean() < 1:
            drew_boundary = True
            ax.contour(c, levels=[0.5], colors="white", linewidths=2.2)
            ax.contour(c, levels=[0.5], colors="black", linewidths=1.0, linestyles="--")
        if contour_var == "rho_contractive":  # a vector iteration: the 2-norm's edge too
            norm2 = np.asarray(_panel_2d(sub.contractive, dims, labels)[0], dtype=float)
            if (norm2 != c).any() and min(c.shape) > 1 and 0 < norm2.mean() < 1:
                drew_norm = True
                ax.contour(norm2, levels=[0.5], colors="white", linewidths=2.2)
                ax.contour(norm2, levels=[0.5], colors=NORM_COLOR, linewidths=1.1,
                           linestyles=":")  # fmt: skip
        if "theory_contractive" in sub:
            band, _, _ = _panel_2d(sub.theory_contractive, dims, labels)
            b = np.asarray(band, dtype=float)
            if b.shape[0] > 1 and b.shape[1] > 1 and 0 < b.mean() < 1:
                drew_band = True
                ax.contour(b, levels=[0.5], colors="white", linewidths=2.4)
                ax.contour(b, levels=[0.5], colors="#c51b7d", linewidths=1.3)
        if var == "stability" and "computed" in sub:
            comp, _, _ = _panel_2d(sub.computed, dims, labels)
            yy, xx = np.nonzero(np.asarray(comp, dtype=bool))
            ax.plot(xx, yy, ls="", marker=".", ms=1.2, color="black", alpha=0.45)
            drew_mesh = True
        _axes_labels(ax, xs, ys, [_dim_name(ds, d) for d in dims], sel, labels)
    for ax in list(axes.flat)[len(facets) :]:
        ax.set_visible(False)
    boundary = [Line2D([], [], color="black", ls="--", label=contour_label)]
    boundary = boundary if drew_boundary else []
    if drew_norm:
        boundary.append(Line2D([], [], color=NORM_COLOR, ls=":", label=NORM_LABEL))
    if drew_band:
        boundary.append(
            Line2D([], [], color="#c51b7d", label="theory |1 + A B (r+K) f'| = 1 (ch. 4.2)")
        )
    if drew_mesh:
        boundary.append(
            Line2D([], [], ls="", marker=".", color="black", label="computed (refinement mesh)")
        )
    if var == "stability":
        handles = [Patch(color=CLASS_COLORS[c], label=c) for c in CLASSES] + boundary
        fig.legend(handles=handles, loc="outside lower center", ncol=6, fontsize=8, frameon=False)
    else:
        fig.colorbar(image, ax=axes, shrink=0.8, label=f"log10 {var}" if log else var)
        if drew_div:
            boundary.append(Patch(color=CLASS_COLORS["diverged"], label="diverged (RMS inf)"))
        if drew_blank:
            boundary.append(
                Patch(facecolor="white", edgecolor="0.5", label="blank: no finite value "
                      "(no window samples)")
            )  # fmt: skip
        if boundary:
            fig.legend(handles=boundary, loc="outside lower center", fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    with atomic_file(path) as tmp:  # a killed report leaves no half-written figure
        plotting.save_tight(fig, tmp, 110)
    plotting.close(fig)


def stable_area(ds, dim: str = MISMATCH) -> dict[str, np.ndarray]:
    """``{controller: share of converged points of the other axes}`` against the coordinate
    ``dim`` (``mismatch``, or a swept setting such as ``sim.dt_cycle``): the share of the
    first two axes' plane where they are the others.  Shapes: each ``(n_dim,)``."""
    conv = ds.stability == "converged"
    dims = list(ds.stability.dims)
    plane = [d for d in dims if d not in (dim, CONTROLLER_DIM)]
    share = conv.mean(dim=plane)
    if CONTROLLER_DIM in share.dims:
        return {
            str(c): np.asarray(share.sel({CONTROLLER_DIM: c}).values, dtype=float)
            for c in ds[CONTROLLER_DIM].values
        }
    return {str(ds.attrs["controller"]): np.asarray(share.values, dtype=float)}


def _stable_area_section(
    ds, directory: Path, who: str, dim: str, what: str, name: str, column: str,
    note: str = "", alt: str | None = None,
) -> str:  # fmt: skip
    """The converged share against ``dim`` as ``DIR/name.png`` (:func:`_stable_area_figure`)
    and the page's section: a heading, ``note``, the figure and a table of the share per value
    of ``dim`` (rows) and controller (columns)."""
    areas = _stable_area_figure(
        ds, directory / f"{name}.png", f"{who}: stable area against {what}", dim
    )
    rows = "".join(
        f"<tr><td>{_fmt(v)}</td>"
        + "".join(f"<td>{100 * a[i]:.1f} %</td>" for a in areas.values())
        + "</tr>"
        for i, v in enumerate(ds[dim].values)
    )
    head = "".join(f"<th>{html.escape(c)}</th>" for c in areas)
    alt = f"stable area against {what}" if alt is None else alt
    return (
        f"<h2>Stable area against {html.escape(what)}</h2>{note}"
        f'<img src="{name}.png" alt="{alt}">'
        f"<table><tr><th>{html.escape(column)}</th>{head}</tr>{rows}</table>"
    )


def _stable_area_figure(ds, path: Path, title: str, dim: str = MISMATCH) -> dict[str, np.ndarray]:
    """The converged share against ``dim`` (:func:`stable_area`), one curve per controller;
    a setting axis (``sim.dt_cycle``) on a log scale when its values span a decade."""
    areas = stable_area(ds, dim)
    m = ds[dim].values
    fig, ax = plotting.subplots(figsize=(6.0, 4.0), layout="constrained")
    for c, a in areas.items():
        ax.plot(m, 100 * a, marker="o", ms=3.5, label=c)
    if dim == MISMATCH:
        ax.axvline(1.0, color="grey", lw=0.8, ls=":", label="experiment's model (mismatch = 1)")
        ax.set_xlabel("mismatch (0: true model, 1: the experiment's model)")
    else:
        ax.set_xlabel(_dim_name(ds, dim))
        if m.min() > 0 and m.max() >= 10 * m.min():
            ax.set_xscale("log")
    dims = [d for d in ds.stability.dims if d not in (dim, CONTROLLER_DIM)][:2]
    ax.set_ylabel(f"converged share of {' x '.join(dims)} (%)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    with atomic_file(path) as tmp:
        plotting.save_tight(fig, tmp, 110)
    plotting.close(fig)
    return areas


def stored_errors(ds, exp) -> tuple[list[str], list[str]]:
    """The store's errors (in the experiment's order where it still resolves; the store's
    variables come back in alphabetical order) and those its classes were decided on (the
    store's ``class_errors`` attribute; a store written before issue 24 decided on the
    experiment's first error)."""
    stored = [v[4:] for v in ds.data_vars if v.startswith("rms_")]
    if exp is not None and all(e in stored for e in exp.error_names):
        stored = list(exp.error_names)
    chosen = ds.attrs.get("class_errors")
    if not chosen:
        chosen = [stored[0]]
    return stored, [str(e) for e in chosen]


def _plan_dirs(directory: Path, meta: Mapping[str, Any]) -> list[Path]:
    """The directories of a sweep's plans, each with its ``sweep.json``, store and markers:
    ``directory`` itself, or a composite sweep's parts and their refinement levels
    (:mod:`rfpt_jax.sweep.atlas`)."""
    if not meta.get("parts"):
        return [directory]
    parts = sorted(p for p in (directory / "parts").glob("*") if p.is_dir())
    levels = [lv for p in parts for lv in sorted((p / "levels").glob("L*"), key=_level_no)]
    return [p for p in parts if (p / "sweep.json").exists()] + levels


def _level_no(path: Path) -> int:
    return int(path.name[1:]) if path.name[1:].isdigit() else -1


def _read_meta(directory: Path) -> dict[str, Any]:
    path = directory / "sweep.json"
    try:
        meta = json.loads(path.read_text())
        if not isinstance(meta, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:
        raise ReportError(
            f"{str(path)!r} is missing or corrupt ({type(e).__name__}), so the store's blocks "
            "cannot be verified; re-run `rfpt sweep` with the same --out (or --force)"
        ) from None
    return meta


def _marked_vars(directory: Path, meta: Mapping[str, Any], group) -> list[str]:
    """The variables in the order the markers hashed them: ``sweep.json``'s ``variables``, or
    for a sweep started before issue 25 recorded them, :func:`markers.var_names` of the
    store's variables where that order is unambiguous (one error, at most one final metric;
    several errors in the order of the experiment's static info)."""
    if meta.get("variables"):
        return [str(v) for v in meta["variables"]]
    arrays = {str(k): group[k].attrs for k in group.array_keys()}
    coords = {d for a in arrays.values() for d in a.get("_ARRAY_DIMENSIONS", [])}
    coords |= {c for a in arrays.values() for c in str(a.get("coordinates", "")).split()}
    stored = [k for k in arrays if k not in coords]
    errors = sorted(v[4:] for v in stored if v.startswith("rms_"))
    if len(errors) > 1:
        try:
            order = info(meta["config"]["experiment"])
            errors = list(order.error_names) if set(order.error_names) == set(errors) else []
        except (ExperimentError, KeyError, TypeError):
            errors = []
    theory = "theory_contractive" in stored
    base = set(markers.var_names(errors, theory=theory))
    finals = [v for v in stored if v not in base and not v.startswith(("rms_", "max_abs_"))]
    names = markers.var_names(errors, finals, theory=theory)
    if not errors or len(finals) > 1 or set(names) != set(stored):
        raise ReportError(
            f"{str(directory)!r} was marked before rfpt recorded the variable order of its "
            "done-markers, and the order cannot be derived; re-run `rfpt sweep` with --force"
        )
    return names


#: ``(group, stored)`` of a store read whole (:func:`rfpt_jax.sweep.arrays.read_store`)
Read = tuple[Any, Mapping[str, np.ndarray]]


def check_markers(directory: Path, read: Read | None = None) -> None:
    """Verify every block of the sweep in ``directory`` against its done-marker, as the
    sweep's resume does (:func:`rfpt_jax.sweep.markers.damaged_blocks`): the store of a plain
    sweep, ``samples.zarr`` of an ``[uncertainty]`` sweep, every part and refinement level of
    a composite one.  A damaged store is refused in one line naming the blocks.  ``read``:
    ``directory/results.zarr`` as :func:`rfpt_jax.sweep.arrays.read_store` read it (the
    report's one read of its store), verified on those arrays instead of read again."""
    meta = _read_meta(directory)
    uncertain = isinstance(meta.get("config"), dict) and "uncertainty" in meta["config"]
    if uncertain:  # the reduced (or assembled) results.zarr: one marker over every array
        _check_summary(directory, read)
    elif meta.get("parts"):  # the assembly: one marker over the whole store
        if not meta.get("variables"):
            raise ReportError(
                f"{str(directory / 'results.zarr')!r} was assembled before rfpt marked its "
                "assembly; re-run `rfpt sweep` with the same --out to assemble and mark it"
            )
        _check_store(directory / "results.zarr", directory, meta, whole=True, read=read)
    for d in _plan_dirs(directory, meta):
        sub = _read_meta(d) if d != directory else meta
        config = sub.get("config") if isinstance(sub.get("config"), dict) else {}
        store = d / ("samples.zarr" if "uncertainty" in config else "results.zarr")
        _check_store(store, d, sub, read=read if store == directory / "results.zarr" else None)
        if "uncertainty" in config and d != directory and d.parent.name != "levels":
            _check_summary(d)  # a part's own reduction


def _check_summary(d: Path, read: Read | None = None) -> None:
    """Refuse ``d/results.zarr`` of an ``[uncertainty]`` sweep in one line unless it matches
    its done-marker ``d/results_done.json`` (:func:`rfpt_jax.sweep.markers.check_store`;
    ``read``: that store already read, :func:`check_markers`)."""
    store = d / "results.zarr"
    what = markers.check_store(store, d / markers.SUMMARY_MARK, read[1] if read else None)
    if what is not None:
        raise ReportError(
            f"{str(store)!r} does not match its done-marker ({what}); re-run `rfpt sweep` "
            "with the same --out to reduce it again"
        )


def _check_store(
    store: Path, d: Path, meta: Mapping[str, Any], *, whole: bool = False,
    read: Read | None = None,
) -> None:  # fmt: skip
    """Refuse ``store`` (a plan's, in ``d``) in one line if a block differs from its marker;
    ``whole``: one block, the whole store (a composite sweep's assembly); ``read``: the store
    already read (:func:`check_markers`)."""
    try:
        group, stored = read if read is not None else (zarr.open_group(str(store), mode="r"), None)
        names = _marked_vars(d, meta, group)
        block = group[names[0]].shape if whole else meta.get("block")
        bad = markers.damaged_blocks(
            store, d / markers.MARKS, names, block, group=group, stored=stored
        )
    except ReportError:
        raise
    except Exception as e:  # a store or array that does not open
        text = str(e).splitlines()[0] if str(e) else ""
        raise ReportError(
            f"{str(store)!r} cannot be verified ({type(e).__name__}"
            f"{': ' + text if text else ''}); re-run `rfpt sweep` with the same --out to "
            "recompute what is damaged"
        ) from None
    if bad:
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        raise ReportError(
            f"{str(store)!r} is damaged: {len(bad)} block(s) do not match their "
            f"done-markers ({', '.join(bad[:5])}{more}); re-run `rfpt sweep` with the same "
            "--out to recompute them"
        )


def _settings_text(value: Any) -> str:
    """A setting's attribute on the page: one number, or a swept setting's values."""
    if isinstance(value, list | tuple):
        return "swept: " + ", ".join(f"{float(v):g}" for v in value)
    return f"{float(value):g}"


def write_report(directory: str | Path, pool: drawpool.DrawPool | None = None) -> Path:
    """Write the heatmaps and ``index.html`` of the sweep in ``directory``; returns the page.

    ``pool``: worker processes that draw some of the heatmaps meanwhile (``rfpt report``
    passes one; :class:`rfpt_jax.drawpool.DrawPool`, forked before the store is read, while
    the process is single-threaded); ``None`` draws every figure here."""
    directory = Path(directory)
    pool = pool if pool is not None else drawpool.DrawPool(0)  # no workers: drawn here
    store = directory / "results.zarr"
    if not store.exists():
        raise ReportError(f"{str(directory)!r} holds no sweep (no results.zarr)")
    try:
        read = arrays.read_store(store)  # every chunk once, verified and decoded from memory
        ds = arrays.frame(*read)  # numpy arrays: no xarray, pandas or dask imported
        for key in ("experiment", "controller", "window", "config", "horizon", "tolerance"):
            if key not in ds.attrs:
                raise KeyError(f"attribute {key!r} missing")
        if "samples" in ds.attrs:  # [uncertainty]: probabilities per grid point
            if "p_converged" not in ds:
                raise KeyError("no p_converged variable")
        elif "stability" not in ds or not any(v.startswith("rms_") for v in ds.data_vars):
            raise KeyError("no stability or rms_ variable")
    except Exception as e:  # a bogus store: whatever zarr, blosc or xarray raise
        text = str(e).splitlines()[0] if str(e) else ""
        raise ReportError(
            f"{str(store)!r} is not a readable sweep result ({type(e).__name__}"
            f"{': ' + text if text else ''}); re-run `rfpt sweep` with the same --out to "
            "recompute what is damaged"
        ) from None
    if not ds.attrs.get("complete", False):
        raise ReportError(
            f"the sweep in {str(directory)!r} is incomplete; re-run `rfpt sweep` to finish it"
        )
    check_markers(directory, read)
    if "samples" in ds.attrs:
        return _uncertainty_report(ds, directory)
    missing = int((ds.stability.values == "").sum())
    if missing:
        raise ReportError(
            f"{missing} of {ds.stability.size} points in {str(store)!r} have no stability class "
            "(the store was damaged); re-run `rfpt sweep` with the same --out to recompute them"
        )
    try:  # the experiment's axis labels and extra heatmaps, where it still resolves (static
        # metadata for the thesis's experiments: no JAX, no chapter module imported)
        exp = info(ds.attrs.get("reference") or ds.attrs["experiment"])
    except ExperimentError:
        exp = None
    labels = dict(exp.axis_labels) if exp is not None else {}
    extra = [v for v in (exp.sweep_heatmaps if exp is not None else ()) if v in ds]
    errors, class_errors = stored_errors(ds, exp)
    who = f"{ds.attrs['experiment']} {ds.attrs['controller']}"
    w = ds.attrs["window"]
    over = f"over [{w[0]:g}, {w[1]:g}] s"
    title = f"{who}: stability class"
    pool.submit(_heatmaps, ds, "stability", directory / "stability.png", title, labels=labels)
    # log10_rms.png: what the class is decided on (the largest RMS of the class errors);
    # log10_rms_<e>.png: each error of a plant with several
    if len(class_errors) == 1:
        var, what = f"rms_{class_errors[0]}", f"RMS of {class_errors[0]}"
    else:
        var, what = "max_rms", f"max RMS of ({', '.join(class_errors)})"
        first = ds[f"rms_{class_errors[0]}"]
        stacked = np.stack([ds[f"rms_{e}"].transpose(*first.dims).values for e in class_errors])
        # NaN-skipping, as xarray's max: a point is NaN only where every error is
        ds["max_rms"] = arrays.Var(first.dims, np.fmax.reduce(stacked, axis=0))
    main = f"{who}: log10 {what} {over}"
    pool.submit(_heatmaps, ds, var, directory / "log10_rms.png", main, labels=labels)
    per_error = [e for e in errors if len(errors) > 1]
    copies = []
    for e in per_error:
        title, path = f"{who}: log10 RMS of {e} {over}", directory / f"log10_rms_{e}.png"
        if (f"rms_{e}", title) == (var, main):  # the same figure as log10_rms.png: a copy
            copies.append(path)
        else:
            pool.submit(_heatmaps, ds, f"rms_{e}", path, title, labels=labels)
    contour_var, contour_label = boundary_var(ds)
    norm = "spectral radius" if contour_var == "rho_contractive" else "induced 2-norm"
    for v in extra:
        pool.submit(
            _heatmaps, ds, v, directory / f"{v}.png", f"{who}: {v}", log=False, labels=labels
        )
    pool.wait()  # every heatmap written (log10_rms.png before its copies)
    for path in copies:
        with atomic_file(path) as tmp:
            tmp.write_bytes((directory / "log10_rms.png").read_bytes())
    atlas = ""
    if MISMATCH in ds.stability.dims and ds.stability.ndim >= 3:
        atlas += _stable_area_section(
            ds,
            directory,
            who,
            MISMATCH,
            "model mismatch",
            "stable_area",
            "mismatch",
            alt="stable area",
        )
    if "theory" in ds.attrs:
        shares = json.loads(ds.attrs["theory"])
        rows_t = "".join(
            f"<tr><td>{html.escape(c)}</td><td>{s['converged_points']}</td>"
            f"<td>{s['band_points']}</td><td>{_share(s['converged_in_band'])}</td>"
            f"<td>{_share(s['band_converged'])}</td></tr>"
            for c, s in shares.items()
        )
        atlas += (
            "<h2>Theory band (ch. 4.2)</h2><p>Magenta: the edge of the band where the "
            "linearized |G'| = |1 + A B (r + K) f'| stays below 1 over the window, f' the true "
            "response's sensitivity along the run.</p><table><tr><th>controller</th>"
            "<th>converged</th><th>band</th><th>converged in band</th><th>band converged</th>"
            f"</tr>{rows_t}</table>"
        )
    if "computed_fraction" in ds.attrs:
        atlas += (
            f"<p>Refined {ds.attrs['refine_levels']} levels: "
            f"{100 * ds.attrs['computed_fraction']:.1f} % of the points computed; the dots on "
            "the class map are the computed points.</p>"
        )
    for dim in (d for d in ds.stability.dims if d in SETTING_AXES and ds.sizes[d] > 1):
        note = (
            f"<p>Each value of {dim} ran as a part of its own (its own scan length), over the "
            "same horizon and window in seconds.</p>"
        )
        atlas += _stable_area_section(
            ds, directory, who, dim, dim, f"stable_area_{SETTING_AXES[dim][0]}",
            _dim_name(ds, dim), note=note,
        )  # fmt: skip
    classes, counts = np.unique(ds.stability.values, return_counts=True)
    rows = "".join(
        f"<tr><td>{html.escape(str(c))}</td><td>{n}</td></tr>"
        for c, n in zip(classes, counts, strict=True)
    )
    config = json.dumps(json.loads(ds.attrs["config"]), indent=2)
    timings = ds.attrs.get("timings", "{}")
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(who)} sweep</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto}}
img{{max-width:100%}} td,th{{padding:2px 10px;text-align:left}}
pre{{background:#f4f4f4;padding:1em}}
</style></head><body>
<h1>{html.escape(who)}: sweep of {", ".join(html.escape(d) for d in ds.stability.dims)}</h1>
<p>{int(np.prod(ds.stability.shape))} closed loops, horizon {ds.attrs["horizon"]:g} s,
dt_cycle {_settings_text(ds.attrs["dt_cycle"])} s, metric window [{w[0]:g}, {
        w[1]:g}] s, converged means
{html.escape(what)} &le; {ds.attrs["tolerance"]:g} (the class is decided on
{html.escape(", ".join(class_errors))} of the errors {html.escape(", ".join(errors))}).
The dashed line is the measured contraction boundary, {html.escape(contour_label)}: inside it
the {norm} of the iteration's Jacobian G' stays below 1 at every cycle of the window (where
drawn, the dotted line is the same edge for its induced 2-norm, a sufficient condition; for a
scalar iteration the two are one).</p>
<h2>Stability class</h2><img src="stability.png" alt="stability classes">
<h2>Tracking error</h2><img src="log10_rms.png" alt="log10 rms">
{
        "".join(
            f'<h3>{html.escape(e)}</h3><img src="log10_rms_{e}.png" alt="log10 rms {e}">'
            for e in per_error
        )
    }
{"".join(f'<h2>{html.escape(v)}</h2><img src="{v}.png" alt="{html.escape(v)}">' for v in extra)}
{atlas}
<h2>Class counts</h2><table><tr><th>class</th><th>points</th></tr>{rows}</table>
<h2>Config</h2><pre>{html.escape(config)}</pre>
<h2>Run</h2><pre>timings: {html.escape(str(timings))}
git revision: {html.escape(str(ds.attrs.get("git_revision")))}
versions: {html.escape(json.dumps(ds.attrs.get("versions", {})))}</pre>
</body></html>
"""
    index = directory / "index.html"
    with atomic_file(index) as tmp:
        tmp.write_text(page)
    return index


# ------------------------------------------------------------------------------ uncertainty


def _probability_maps(ds, path: Path, title: str, level: float, labels) -> None:
    """``p_converged`` over the first two grid axes, faceted over the others (``controller``
    among them), with the ``level`` contour of ``p`` (solid) and of its Wilson lower bound
    (dashed: ``p >= level`` with 95 % confidence)."""
    p = ds.p_converged
    grid = [d for d in p.dims if d != CONTROLLER_DIM]  # the controller is always a facet
    dims, rest = grid[:2], grid[2:] + [d for d in p.dims if d == CONTROLLER_DIM]
    facets = [dict(zip(rest, v, strict=True)) for v in product(*(p[d].values for d in rest))]
    rows, cols = _grid(len(facets))
    fig, axes = plotting.subplots(
        rows, cols, figsize=(5.2 * cols, 3.8 * rows + 0.6), squeeze=False, layout="constrained"
    )
    image = None
    drew = set()
    for ax, sel in zip(axes.flat, facets, strict=False):
        sub = ds.sel(sel) if sel else ds
        z, xs, ys = _panel_2d(sub.p_converged, dims, labels)
        z = np.asarray(z, dtype=float)
        image = ax.imshow(z, origin="lower", aspect="auto", cmap="RdYlGn", vmin=0.0, vmax=1.0)
        lo, _, _ = _panel_2d(sub.p_converged_lo, dims, labels)
        if z.shape[0] > 1 and z.shape[1] > 1:
            for field, style in ((z, "-"), (np.asarray(lo, dtype=float), "--")):
                if np.nanmin(field) < level < np.nanmax(field):
                    drew.add(style)
                    ax.contour(field, levels=[level], colors="white", linewidths=2.4)
                    ax.contour(field, levels=[level], colors="black", linewidths=1.1,
                               linestyles=style)  # fmt: skip
        _axes_labels(ax, xs, ys, [_dim_name(ds, d) for d in dims], sel, labels)
    for ax in list(axes.flat)[len(facets) :]:
        ax.set_visible(False)
    fig.colorbar(image, ax=axes, shrink=0.8, label="p_converged")
    handles = [
        Line2D([], [], color="black", ls=style, label=text)
        for style, text in (
            ("-", f"p = {level:g}"),
            ("--", f"Wilson 95 % lower bound = {level:g}"),
        )
        if style in drew
    ]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    with atomic_file(path) as tmp:
        plotting.save_tight(fig, tmp, 110)
    plotting.close(fig)


def robust_area(ds, level: float) -> tuple[np.ndarray, np.ndarray]:
    """``(n, share)``: the share of grid points with ``p_converged >= level`` estimated from
    the first ``n`` samples, ``n = 1, 2, 4, ..., N`` (needs the kept per-sample ``stability``).
    Shapes: both ``(k,)``."""
    conv = np.asarray(ds.stability.values == "converged")
    axis = ds.stability.dims.index(SAMPLE)
    total = conv.shape[axis]
    ns = sorted({min(2**k, total) for k in range(int(np.ceil(np.log2(total))) + 1)})
    share = [
        float((np.take(conv, range(n), axis=axis).mean(axis=axis) >= level).mean()) for n in ns
    ]
    return np.asarray(ns), np.asarray(share)


def robust_areas(ds, level: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(n, {controller: share})``: :func:`robust_area` of each controller's plane (one entry
    named by the store's ``controller`` attribute for a sweep of one)."""
    if CONTROLLER_DIM not in ds.stability.dims:
        ns, share = robust_area(ds, level)
        return ns, {str(ds.attrs["controller"]): share}
    out = {}
    for c in ds[CONTROLLER_DIM].values:
        ns, out[str(c)] = robust_area(ds.sel({CONTROLLER_DIM: c}), level)
    return ns, out


def _p_share(ds, level: float) -> dict[str, float]:
    """``{controller: share of grid points with p_converged >= level}``."""
    p = ds.p_converged
    if CONTROLLER_DIM not in p.dims:
        return {str(ds.attrs["controller"]): float((p.values >= level).mean())}
    return {
        str(c): float((p.sel({CONTROLLER_DIM: c}).values >= level).mean())
        for c in p[CONTROLLER_DIM].values
    }


#: a grid of at most this many points (per controller) gets a table of its p_converged
P_TABLE_POINTS = 16


def _p_table(ds) -> str:
    """An HTML table of ``p_converged`` with its Wilson interval at every grid point and
    controller, for a small grid (:data:`P_TABLE_POINTS`); empty otherwise."""
    p = ds.p_converged
    grid = [d for d in p.dims if d != CONTROLLER_DIM]
    names = list(p[CONTROLLER_DIM].values) if CONTROLLER_DIM in p.dims else [None]
    points = list(product(*(p[d].values for d in grid)))
    if len(points) > P_TABLE_POINTS:
        return ""
    head = "".join(f"<th>{html.escape(d)}</th>" for d in grid)
    head += "".join(
        f"<th>{html.escape(str(ds.attrs['controller'] if c is None else c))}</th>" for c in names
    )
    rows = ""
    for pt in points:
        sel = dict(zip(grid, pt, strict=True))
        cells = "".join(f"<td>{_fmt(v)}</td>" for v in pt)
        for c in names:
            one = sel if c is None else {**sel, CONTROLLER_DIM: c}
            v, lo, hi = (float(ds[f"p_converged{x}"].sel(one)) for x in ("", "_lo", "_hi"))
            cells += f"<td>{v:.3f} [{lo:.3f}, {hi:.3f}]</td>"
        rows += f"<tr>{cells}</tr>"
    return f"<h2>p_converged [95 % Wilson interval]</h2><table><tr>{head}</tr>{rows}</table>"


def _robust_area_figure(ns, shares, path: Path, title: str, level: float) -> None:
    fig, ax = plotting.subplots(figsize=(6.0, 4.0), layout="constrained")
    for i, (name, share) in enumerate(shares.items()):  # shrinking markers: overlaps show
        ax.semilogx(ns, 100 * share, marker="osD^v"[i % 5], ms=max(3.0, 9.0 - 2.0 * i),
                    ls=("-", "--", ":", "-.")[i % 4], base=2, label=name)  # fmt: skip
    if len(shares) > 1:
        ax.legend(title="controller", fontsize=8)
    ax.set_xlabel("samples N (the first N of the stored draws)")
    ax.set_ylabel(f"share of grid points with p_converged >= {level:g} (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    with atomic_file(path) as tmp:
        plotting.save_tight(fig, tmp, 110)
    plotting.close(fig)


def _uncertainty_report(ds, directory: Path) -> Path:
    """``p_converged.png``, ``robust_area.png`` (with ``keep_samples``) and ``index.html`` of
    a sweep under ``[uncertainty]`` (``docs/uncertainty.md``)."""
    try:
        exp = info(ds.attrs.get("reference") or ds.attrs["experiment"])
    except ExperimentError:
        exp = None
    labels = dict(exp.axis_labels) if exp is not None else {}
    level = float(ds.attrs.get("level", 0.95))
    n = int(ds.attrs["samples"])
    who = f"{ds.attrs['experiment']} {ds.attrs['controller']}"
    _probability_maps(
        ds, directory / "p_converged.png",
        f"{who}: probability of convergence over {n} draws", level, labels,
    )  # fmt: skip
    area = ""
    if "stability" in ds and SAMPLE in ds.stability.dims:
        ns, shares = robust_areas(ds, level)
        _robust_area_figure(
            ns, shares, directory / "robust_area.png",
            f"{who}: robust area (p_converged >= {level:g}) against N", level,
        )  # fmt: skip
        head = "".join(f"<th>{html.escape(c)}</th>" for c in shares)
        rows_a = "".join(
            f"<tr><td>{k}</td>"
            + "".join(f"<td>{100 * s[i]:.1f} %</td>" for s in shares.values())
            + "</tr>"
            for i, k in enumerate(ns)
        )
        area = (
            '<h2>Robust area against N</h2><img src="robust_area.png" alt="robust area">'
            f"<table><tr><th>N</th>{head}</tr>{rows_a}</table>"
        )
        if basin.has_basin(ds):
            chosen = basin.basin_figure(
                ds, directory / "basin.png",
                f"{who}: basin of the sampled initial states ({n} samples)", CLASS_COLORS,
                labels,
            )  # fmt: skip
            area += (
                "<h2>Basin of the sampled initial states</h2><p>Every sample at its sampled "
                f"{' and '.join(html.escape(p) for p in basin.basin_paths(ds)[:2])}, coloured "
                f"by its class; {len(chosen)} facet(s): "
                + ("every grid point" if basin.whole_grid(ds) else
                   "the grid point of the largest p_converged")
                + ' of each controller.</p><img src="basin.png" alt="basin">'
            )  # fmt: skip
    area = _p_table(ds) + area
    shares_p = _p_share(ds, level)
    share_text = "; ".join(f"{html.escape(c)}: {100 * v:.1f} %" for c, v in shares_p.items())
    draws = [c for c in ds.coords if c != SAMPLE and ds.coords[c].dims == (SAMPLE,)]
    rows_d = "".join(
        f"<tr><td>{html.escape(c)}</td>"
        f"<td>{html.escape(str(ds.coords[c].attrs.get('distribution', '')))}</td>"
        f"<td>{_fmt(float(ds.coords[c].min()))}</td><td>{_fmt(float(ds.coords[c].max()))}</td></tr>"
        for c in draws
    )
    config = json.dumps(json.loads(ds.attrs["config"]), indent=2)
    w = ds.attrs["window"]
    n_points = int(ds.p_converged.size // max(1, ds.sizes.get(CONTROLLER_DIM, 1)))
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(who)} uncertainty sweep</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto}}
img{{max-width:100%}} td,th{{padding:2px 10px;text-align:left}}
pre{{background:#f4f4f4;padding:1em}}
</style></head><body>
<h1>{html.escape(who)}: probability of convergence</h1>
<p>{n} draws of the sampled parameters (seed {ds.attrs.get("seed")}, the same draws at every
grid point and for every controller) at each of {n_points} grid points, horizon
{ds.attrs["horizon"]:g} s, window
[{w[0]:g}, {w[1]:g}] s, converged: class RMS &le; {ds.attrs["tolerance"]:g}.
Share of the grid points with p_converged &ge; {level:g}: {share_text}.</p>
<h2>p_converged</h2><img src="p_converged.png" alt="p_converged">
{area}
<h2>Sampled parameters</h2><table><tr><th>path</th><th>distribution</th><th>min</th>
<th>max</th></tr>{rows_d}</table>
<h2>Config</h2><pre>{html.escape(config)}</pre>
</body></html>
"""
    index = directory / "index.html"
    with atomic_file(index) as tmp:
        tmp.write_text(page)
    return index
