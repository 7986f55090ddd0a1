"""The basin picture of an ``[uncertainty]`` sweep over initial states (issue #27, report
item 5; ``docs/uncertainty.md``): every kept sample drawn at its two sampled
``initial_state.*`` coordinates, coloured by its stability class.

Basin stability (the share of initial states from which the loop reaches the target) is
``p_converged`` of such a sweep; the picture shows *where* in the initial-state plane the
basin lies.  It needs ``keep_samples = true`` (the per-sample ``stability``) and at least two
sampled ``initial_state.*`` paths (the first two in the config's order are the axes; a third
one varies unseen).

Which grid points are drawn (the issue leaves it open): every grid point when the grid has at
most :data:`MAX_POINTS` of them, one facet per grid point and controller; otherwise, for each
controller, the grid point with the largest ``p_converged`` (the first in C order on a tie),
named in the facet's title.  No JAX: it reads the stored result only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.lines import Line2D

from rfpt_jax import plotting
from rfpt_jax.outputs import atomic_file
from rfpt_jax.stability import CLASSES
from rfpt_jax.sweep.dims import CONTROLLER_DIM, SAMPLE

PREFIX = "initial_state."
#: a grid of at most this many points is drawn whole (one facet per point and controller)
MAX_POINTS = 4


def basin_paths(ds) -> list[str]:
    """The sampled ``initial_state.*`` paths of a result (the draws are coordinates on
    ``sample``) in the config's order (``attrs["sampled_paths"]``; a store read back lists
    its coordinates alphabetically, which is the order for a store without it)."""
    order = [str(c) for c in ds.attrs.get("sampled_paths", ())]
    stored = sorted(str(c) for c in ds.coords if ds.coords[c].dims == (SAMPLE,))
    ordered = [c for c in order if c in stored] + [c for c in stored if c not in order]
    return [c for c in ordered if c.startswith(PREFIX)]


def has_basin(ds) -> bool:
    """A basin picture can be drawn: kept per-sample classes and two initial-state paths."""
    return "stability" in ds and SAMPLE in ds.stability.dims and len(basin_paths(ds)) >= 2


def whole_grid(ds) -> bool:
    """Every grid point is drawn (at most :data:`MAX_POINTS`), else each controller's best."""
    p = ds.p_converged
    return math.prod(p.sizes[d] for d in p.dims if d != CONTROLLER_DIM) <= MAX_POINTS


def facets(ds) -> list[dict[str, Any]]:
    """The selections (``{dim: value}``, the controller among them) the picture draws, as
    the module docstring says; each selects one grid point of one controller."""
    p = ds.p_converged
    grid = [d for d in p.dims if d != CONTROLLER_DIM]
    names = list(p[CONTROLLER_DIM].values) if CONTROLLER_DIM in p.dims else [None]
    whole = whole_grid(ds)
    out = []
    for c in names:
        sub = p if c is None else p.sel({CONTROLLER_DIM: c})
        if whole:
            points = list(product(*(sub[d].values for d in grid)))
        else:
            flat = np.nan_to_num(np.asarray(sub.transpose(*grid).values), nan=-1.0)
            idx = np.unravel_index(int(np.argmax(flat)), flat.shape)
            points = [tuple(sub[d].values[i] for d, i in zip(grid, idx, strict=True))]
        for pt in points:
            sel = dict(zip(grid, pt, strict=True))
            if c is not None:
                sel[CONTROLLER_DIM] = c
            out.append(sel)
    return out


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float | np.floating) else str(v)


def basin_figure(
    ds, path: Path, title: str, colors: Mapping[str, str], labels: Mapping[str, str]
) -> list[dict[str, Any]]:
    """Write the basin picture of ``ds`` (a reduced result with kept samples, :func:`has_basin`)
    to ``path``; returns the facets drawn.  ``colors``: a colour per class; ``labels``: axis
    labels by path (default: the path)."""
    x_path, y_path = basin_paths(ds)[:2]
    x = np.asarray(ds.coords[x_path].values, dtype=float)
    y = np.asarray(ds.coords[y_path].values, dtype=float)
    chosen = facets(ds)
    cols = min(len(chosen), 3)
    rows = -(-len(chosen) // cols)
    fig, axes = plotting.subplots(
        rows, cols, figsize=(4.6 * cols, 4.0 * rows + 0.6), squeeze=False, layout="constrained"
    )
    present: set[str] = set()
    for ax, sel in zip(axes.flat, chosen, strict=False):
        cls = np.asarray(ds.stability.sel(sel).values).astype(str)
        for c in CLASSES:
            m = cls == c
            if m.any():
                present.add(c)
                ax.scatter(x[m], y[m], s=14, c=colors[c], edgecolors="none", label=c)
        p = float(ds.p_converged.sel(sel))
        lo, hi = float(ds.p_converged_lo.sel(sel)), float(ds.p_converged_hi.sel(sel))
        where = ", ".join(f"{d} = {_fmt(v)}" for d, v in sel.items() if d != CONTROLLER_DIM)
        who = str(sel.get(CONTROLLER_DIM, ds.attrs.get("controller", "")))
        ax.set_title(
            f"{who}{': ' + where if where else ''}\np_converged = {p:.3g} [{lo:.3g}, {hi:.3g}]",
            fontsize=9,
        )
        ax.set_xlabel(labels.get(x_path, x_path))
        ax.set_ylabel(labels.get(y_path, y_path))
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(chosen) :]:
        ax.set_visible(False)
    handles = [
        Line2D([], [], ls="", marker="o", color=colors[c], label=c) for c in CLASSES if c in present
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8,
               frameon=False)  # fmt: skip
    fig.suptitle(title, fontsize=11)
    with atomic_file(path) as tmp:
        plotting.save_tight(fig, tmp, 110)
    plotting.close(fig)
    return chosen
