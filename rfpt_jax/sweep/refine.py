"""Adaptive refinement of a sweep's first two axes (issue #16): which points each level computes
and what the points it does not compute take.  Pure numpy on the finest grid; running the
levels is :mod:`rfpt_jax.sweep.atlas`.

The finest grid has ``N = (n - 1) 2^L + 1`` points on each refined axis (``n`` the config's,
``L = levels``); the other axes are kept whole and every combination of them (a *facet*) is
refined on its own.

* **Level 0** computes the base grid: every ``S``-th point with ``S = 2^L``.
* **Level l** (1..L) looks at the cells of step ``s = 2^(L - l + 1)`` that are *active* (every
  base cell at level 1, the four children of every split cell after that), whose four corners
  are all computed.  A cell is **split** when its corners disagree in class, or when the
  ``log10`` of the primary RMS over its corners spreads by more than ``threshold`` decades
  (default 1, :data:`rfpt_jax.sweep.config.REFINE_THRESHOLD`), or when some corners have a
  finite RMS and others not.  Splitting computes the cell's edge midpoints and centre (those not
  already computed), so its four children of step ``s/2`` have computed corners.
* **Filling**: a point never computed lies inside a cell that was not split (a *uniform* cell:
  its corners agree in class).  It takes the class and metrics of that cell's nearest corner
  (in index space, ties to the lower index), so a filled point's class is the class of its
  enclosing uniform cell.

Where the thesis and the issue are silent: corners are compared per facet; the RMS threshold is
a spread in decades of the primary error's RMS (the measure the heatmaps show); the nearest
corner supplies the metrics (a cell's corners agree in class, not in metrics).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def level_step(levels: int, level: int) -> int:
    """The index step of the cells a level splits (level >= 1)."""
    return 2 ** (levels - level + 1)


def base_points(shape: Sequence[int], levels: int) -> np.ndarray:
    """Flat indices (C order into ``shape``) of level 0: every ``2^L``-th point of the first
    two axes, every point of the others."""
    step = 2**levels
    mask = np.zeros(shape, dtype=bool)
    mask[::step, ::step] = True
    return np.flatnonzero(mask)


def split_cells(
    stability: np.ndarray,
    log_rms: np.ndarray,
    active: np.ndarray,
    step: int,
    threshold: float,
) -> np.ndarray:
    """Which active cells of step ``step`` split (module docstring).

    Shapes: ``stability``, ``log_rms`` ``(N1, N2, *rest)`` on the finest grid (only the
    cells' corners are read); ``active`` and the result ``((N1 - 1) / step, (N2 - 1) / step,
    *rest)``.
    """
    c = stability[::step, ::step]
    r = log_rms[::step, ::step]
    corners_c = [c[:-1, :-1], c[1:, :-1], c[:-1, 1:], c[1:, 1:]]
    corners_r = np.stack([r[:-1, :-1], r[1:, :-1], r[:-1, 1:], r[1:, 1:]])
    differ = np.zeros(active.shape, dtype=bool)
    for other in corners_c[1:]:
        differ |= other != corners_c[0]
    finite = np.isfinite(corners_r)
    mixed = finite.any(axis=0) & ~finite.all(axis=0)
    with np.errstate(invalid="ignore"):
        hi = np.where(finite, corners_r, -np.inf).max(axis=0)
        lo = np.where(finite, corners_r, np.inf).min(axis=0)
        spread = np.where(finite.all(axis=0), hi - lo, 0.0)
    return active & (differ | mixed | (spread > threshold))


def split_cells_p(
    p: np.ndarray, lo: np.ndarray, hi: np.ndarray, active: np.ndarray, step: int, level: float
) -> np.ndarray:
    """Which active cells of step ``step`` split under ``[uncertainty]`` (issue #27): those
    whose corners' 95 % Wilson intervals ``[lo, hi]`` of ``p_converged`` do not all overlap
    (two corners differ beyond their sampling error: some corner's lower bound is above
    another's upper bound), or whose corners' ``p`` lie on both sides of ``level`` (the
    ``level`` contour crosses the cell: the lowest corner below it, the highest at or above).

    Shapes: ``p``, ``lo``, ``hi`` ``(N1, N2, *rest)`` on the finest grid (only the cells'
    corners are read); ``active`` and the result as :func:`split_cells`.
    """

    def corners(a):
        a = np.asarray(a)[::step, ::step]
        return np.stack([a[:-1, :-1], a[1:, :-1], a[:-1, 1:], a[1:, 1:]])

    apart = corners(lo).max(axis=0) > corners(hi).min(axis=0)
    pc = corners(p)
    crosses = (pc.min(axis=0) < level) & (pc.max(axis=0) >= level)
    return active & (apart | crosses)


def children(split: np.ndarray) -> np.ndarray:
    """The active cells of the next level: the four children of every split cell (shape: the
    first two axes doubled)."""
    return np.repeat(np.repeat(split, 2, axis=0), 2, axis=1)


def new_points(split: np.ndarray, step: int, known: np.ndarray) -> np.ndarray:
    """Flat indices of the points splitting ``split`` (cells of ``step``) adds: the nine
    points of step ``step / 2`` of every split cell that are not ``known`` yet.

    Shapes: ``known`` the finest grid's ``(N1, N2, *rest)``; ``split`` as :func:`split_cells`.
    """
    half = step // 2
    add = np.zeros(known.shape, dtype=bool)
    # a split cell's nine points: (origin + {0, h, s}) on each refined axis
    for di in (0, half, step):
        for dj in (0, half, step):
            n1, n2 = split.shape[0] * step, split.shape[1] * step
            sub = add[di : di + n1 : step, dj : dj + n2 : step]
            sub |= split[: sub.shape[0], : sub.shape[1]]
    return np.flatnonzero(add & ~known)


def _nearest(i: np.ndarray, step: int, n: int) -> np.ndarray:
    """The nearest corner of cells of ``step`` along one axis of ``n`` points (ties low)."""
    origin = np.minimum(i // step, (n - 1) // step - 1) * step
    return np.where(2 * (i - origin) <= step, origin, origin + step)


def fill_source(
    shape: Sequence[int], levels: int, splits: Sequence[np.ndarray], known: np.ndarray
) -> np.ndarray:
    """For every point of the finest grid, the flat index of the computed point it takes its
    values from: itself where ``known``, else the nearest corner of its enclosing uniform cell.

    ``splits[l - 1]``: the split cells of level ``l`` (:func:`split_cells`), fewer when the
    refinement stopped early.  Shapes: ``known`` and the result ``shape``.
    """
    n1, n2 = shape[0], shape[1]
    i = np.arange(n1)[:, None]
    j = np.arange(n2)[None, :]
    step = 2**levels
    src_i = np.broadcast_to(_nearest(i, step, n1), (n1, n2)).copy()
    src_j = np.broadcast_to(_nearest(j, step, n2), (n1, n2)).copy()
    rest = tuple(shape[2:])
    src_i = np.broadcast_to(src_i.reshape((n1, n2) + (1,) * len(rest)), tuple(shape)).copy()
    src_j = np.broadcast_to(src_j.reshape((n1, n2) + (1,) * len(rest)), tuple(shape)).copy()
    for level, split in enumerate(splits, start=1):
        s = level_step(levels, level)
        h = s // 2
        ci = np.minimum(np.arange(n1) // s, split.shape[0] - 1)
        cj = np.minimum(np.arange(n2) // s, split.shape[1] - 1)
        inside = split[ci][:, cj]  # the point's cell at this level was split
        ni = _nearest(np.arange(n1), h, n1)
        nj = _nearest(np.arange(n2), h, n2)
        grid_i = np.broadcast_to(ni.reshape((n1, 1) + (1,) * len(rest)), tuple(shape))
        grid_j = np.broadcast_to(nj.reshape((1, n2) + (1,) * len(rest)), tuple(shape))
        src_i = np.where(inside, grid_i, src_i)
        src_j = np.where(inside, grid_j, src_j)
    rest_idx = np.indices(rest) if rest else ()
    full = [src_i, src_j] + [
        np.broadcast_to(r.reshape((1, 1) + r.shape), tuple(shape)) for r in rest_idx
    ]
    src = np.ravel_multi_index(tuple(full), tuple(shape))
    own = np.arange(int(np.prod(shape))).reshape(shape)
    return np.where(known, own, src)


def agreement(refined: np.ndarray, dense: np.ndarray) -> float:
    """The share of points whose class a refined map gives as a dense one does (same shape)."""
    refined, dense = np.asarray(refined), np.asarray(dense)
    if refined.shape != dense.shape:
        raise ValueError(f"shapes differ: {refined.shape} and {dense.shape}")
    return float((refined == dense).mean())
