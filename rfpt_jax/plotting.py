"""Figures without pyplot: every figure of the project is a :class:`matplotlib.figure.Figure`.

``Figure.savefig`` needs no backend, so importing rfpt_jax never switches a user's matplotlib
backend (pyplot's global state, an interactive window in a notebook) and figures can be drawn
from worker threads.  The three functions mirror the pyplot calls the writers use.
"""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure


def figure(**kwargs: Any) -> Figure:
    """A new figure (``pyplot.figure`` without the global figure manager)."""
    return Figure(**kwargs)


def subplots(
    nrows: int = 1,
    ncols: int = 1,
    *,
    figsize: tuple[float, float] | None = None,
    layout: str | None = None,
    **kwargs: Any,
) -> tuple[Figure, Any]:
    """``(fig, axes)`` as ``pyplot.subplots`` returns them."""
    fig = Figure(figsize=figsize, layout=layout)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def close(fig: Figure) -> None:
    """Release the figure's artists (nothing global to unregister)."""
    fig.clear()
