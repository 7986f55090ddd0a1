"""Figures without pyplot: every figure of the project is a :class:`matplotlib.figure.Figure`
(drawn on every core by :mod:`rfpt_jax.drawpool`).

``Figure.savefig`` needs no backend, so importing rfpt_jax never switches a user's matplotlib
backend (pyplot's global state, an interactive window in a notebook) and figures can be drawn
from worker threads.  The three functions mirror the pyplot calls the writers use;
:func:`envelope_points` thins a long line to what its pixels can show (issue 26).

Every figure is attached to an Agg canvas (``FigureCanvasAgg``, matplotlib's way to draw
without pyplot), so that a layout (``tight_layout``) and ``savefig`` at the figure's own dpi
draw with one renderer and share its caches of text extents and of parsed mathtext tick labels
(``10^{-2}``); on a bare ``Figure`` each of them made its own renderer and measured and parsed
every label again (issue 26).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rfpt_jax import lazy

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# imported when the first figure is made: a process whose figures are all drawn by workers
# (``rfpt run``) never imports matplotlib (issue 26)
_mpl = lazy.load("matplotlib")
_figure = lazy.load("matplotlib.figure")
_agg = lazy.load("matplotlib.backends.backend_agg")
#: the modules loaded on first use here (what a figure worker imports before its first job)
PRELOAD = ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg")


def figure(**kwargs: Any) -> Figure:
    """A new figure (``pyplot.figure`` without the global figure manager) on an Agg canvas."""
    fig = _figure.Figure(**kwargs)
    _agg.FigureCanvasAgg(fig)
    return fig


def subplots(
    nrows: int = 1,
    ncols: int = 1,
    *,
    figsize: tuple[float, float] | None = None,
    layout: str | None = None,
    dpi: float | None = None,
    **kwargs: Any,
) -> tuple[Figure, Any]:
    """``(fig, axes)`` as ``pyplot.subplots`` returns them, on an Agg canvas; ``dpi`` (default
    matplotlib's ``figure.dpi``): give the dpi the figure is saved at, so that its layout is
    measured with the renderer that draws it."""
    fig = figure(figsize=figsize, layout=layout, dpi=dpi)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def close(fig: Figure) -> None:
    """Release the figure's artists (nothing global to unregister): its axes are removed, and
    go with the figure once it is unreferenced.  ``fig.clear()`` would first reset each axes,
    building its axis and ticks again only to drop them (a tenth of a sweep heatmap's time)."""
    for ax in list(fig.axes):
        fig.delaxes(ax)


#: zlib level of :func:`save_tight`'s PNGs: 3 encodes a sweep heatmap in 0.03 s where the
#: default 6 takes 0.05 s, for files 2-4 % larger (the pixels are the same)
PNG_COMPRESS_LEVEL = 3


def save_tight(fig: Figure, path: Any, dpi: float) -> None:
    """``fig.savefig(path, dpi=dpi, bbox_inches="tight")`` as a PNG with the figure laid out
    once.  ``savefig`` with a layout engine or a tight box draws the figure twice: once without
    rendering (layout, every text and image) to find the box, then for the pixels.  Here the
    layout engine runs once at ``dpi``, the tight box is measured on that layout (padded by
    ``savefig.pad_inches``, as ``savefig`` pads it), and the figure is saved with that box and
    the layout frozen: one draw.  The pixels are ``savefig``'s (``tests/test_plotting.py``)."""
    fig.set_dpi(dpi)
    canvas = (
        fig.canvas if isinstance(fig.canvas, _agg.FigureCanvasAgg) else _agg.FigureCanvasAgg(fig)
    )
    renderer = canvas.get_renderer()
    engine = fig.get_layout_engine()
    if engine is not None and fig.axes:
        engine.execute(fig)
    box = fig.get_tightbbox(renderer).padded(_mpl.rcParams["savefig.pad_inches"])
    fig.set_layout_engine(None)  # frozen: savefig skips its draw without rendering
    fig.savefig(path, dpi=dpi, bbox_inches=box, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})


def envelope_points(t: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` thinned to at most ``2 * columns`` points without losing a peak: ``t`` split
    into ``columns`` runs of (nearly) equal length, each kept as its minimum and its maximum, in
    time order (NaN where a run is all NaN, so a line breaks where it broke).  With at least
    one run per pixel column, the drawn line covers the same pixels as the full one: a line
    of 50 000 cycles is drawn from about 2 400 points at 11 in and 110 dpi.  Shorter series
    come back unchanged.  Shapes: ``t`` and ``y`` of shape ``(n,)``."""
    t, y = np.asarray(t), np.asarray(y, dtype=float)
    n = len(t)
    if n <= 2 * columns:
        return t, y
    edges = np.linspace(0, n, columns + 1).astype(int)
    runs = np.repeat(np.arange(columns), np.diff(edges))
    nan = np.isnan(y)
    lo = np.lexsort((np.where(nan, np.inf, y), runs))[edges[:-1]]  # first of each run
    hi = np.lexsort((np.where(nan, -np.inf, y), runs))[edges[1:] - 1]  # last of each run
    keep = np.sort(np.stack([lo, hi], axis=1), axis=1).ravel()
    return t[keep], y[keep]
