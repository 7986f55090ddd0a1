"""The figures of an experiment run, drawn from numpy (matplotlib, Agg backend; no JAX).

:mod:`rfpt_jax.report` collects a run's :class:`Series` (with JAX) and writes these figures;
they live here, without JAX, so that a figure worker forked before JAX is imported
(:mod:`rfpt_jax.drawpool`, ``rfpt run``) imports only NumPy and matplotlib to draw them.
The figures are described in :mod:`rfpt_jax.report`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rfpt_jax import lazy, plotting

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from matplotlib.text import Text

    from rfpt_jax.experiments.base import Experiment, Settings

# matplotlib is imported when a figure is first drawn here: ``rfpt run`` hands every figure to
# its workers, and its own process never imports matplotlib (issue 26)
_lines = lazy.load("matplotlib.lines")
_patches = lazy.load("matplotlib.patches")
#: the matplotlib modules these figures load on first use: a figure worker imports them before
#: it takes a job (:class:`rfpt_jax.drawpool.DrawPool`'s ``preload``)
PRELOAD = (*plotting.PRELOAD, "matplotlib.lines", "matplotlib.patches")

#: smallest magnitude drawn on the log axes (exact zeros would be ``-inf``)
FLOOR = 1e-12
#: resolution of the figures (a line is thinned to one min/max pair per pixel column)
DPI = 110
#: the titles' height in axes coordinates: matplotlib's default place, given explicitly so that
#: it does not measure every axis's ticks at each layout pass and draw to check whether a title
#: must move up (it never must here: no axis has ticks or labels at the top); issue 26
TITLE_Y = 1.0
#: zlib level of the PNGs: 3 instead of Pillow's 6 writes the same pixels in about 40 % of the
#: time (0.16 -> 0.07 s for a six-row figure of 1210 x 1309 pixels) into a 7 % larger file
PNG = {"compress_level": 3}


@dataclass(frozen=True)
class Series:
    """What the figures need of one controller's run (numpy arrays over the saved cycles)."""

    name: str
    label: str
    t: np.ndarray
    errors: np.ndarray  # (T, n_errors): exp.error_fn over the saved states
    response_error: np.ndarray  # (T, n_response): r_d - r_obs
    metrics: Mapping[str, Any]
    r_d: np.ndarray | None = None  # (T, n_response)
    r_obs: np.ndarray | None = None  # (T, n_response)
    u: np.ndarray | None = None  # (T, n_inputs)


@dataclass(frozen=True)
class FigureInfo:
    """What a run's figures need of its experiment: plain data, so that a figure worker
    process (:mod:`rfpt_jax.drawpool`) gets it where the experiment itself, with its
    functions, does not pickle.  The ``plot_*`` functions take it or an :class:`Experiment`."""

    name: str
    error_names: tuple[str, ...]
    time_unit: str
    input_names: tuple[str, ...]

    @classmethod
    def of(cls, exp: Experiment | FigureInfo) -> FigureInfo:
        if isinstance(exp, FigureInfo):
            return exp
        return cls(exp.name, tuple(exp.error_names), exp.time_unit,
                   tuple(exp.plant.input_names))  # fmt: skip


@dataclass(frozen=True)
class Window:
    """The part of a run's :class:`~rfpt_jax.experiments.base.Settings` its figures read:
    plain data, so that unpickling it in a figure worker imports nothing (``Settings`` would
    import the experiments and JAX with them)."""

    window: tuple[float, float]


def _envelope(t: np.ndarray, y: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Peak of ``|y|`` in ``n_bins`` equal time bins (bin centers, peaks; NaNs ignored)."""
    n = len(t)
    if n <= 2 * n_bins:
        return t, np.abs(y)
    edges = np.linspace(0, n, n_bins + 1).astype(int)
    peaks = np.fmax.reduceat(np.abs(y), edges[:-1])
    centers = t[(edges[:-1] + edges[1:] - 1) // 2]
    return centers, peaks


def _window_rms(s: Series, key: str) -> float | None:
    """The metric ``key``, or ``None`` where it is undefined (no sample in the window)."""
    v = s.metrics.get(key)
    if v is None or not s.metrics.get("window_samples", 1):
        return None
    return float(v)


def _shared_ylim(values: list[np.ndarray], rms: list[float | None]) -> tuple[float, float]:
    """Common log limits: the decade above the largest value down to 1e-3 of the smallest RMS."""
    peaks = [np.nanmax(np.abs(v)) for v in values if np.isfinite(v).any()]
    top_v = max([p for p in peaks if np.isfinite(p)], default=1.0)
    top = 10.0 ** np.ceil(np.log10(max(top_v, FLOOR * 1e3)))
    pos = [r for r in rms if r is not None and np.isfinite(r) and r > 0]
    bottom = 10.0 ** (np.floor(np.log10(min(pos, default=top / 1e6))) - 3)
    bottom = max(bottom, FLOOR)
    return bottom, max(top, bottom * 1e3)


def _rms_text(rms: list[float | None], labels: list[str]) -> str:
    """``"1.2e-03"`` for one component, ``"e1 1.2e-03, e2 3.4e-02"`` for several."""
    cells = ["n/a" if r is None else f"{r:.2e}" for r in rms]
    if len(cells) == 1:
        return cells[0]
    return ", ".join(f"{k} {c}" for k, c in zip(labels, cells, strict=True))


def _title(
    s: Series,
    what: str,
    rms: list[float | None],
    labels: list[str],
    window: tuple[float, float],
    unit: str = "s",
) -> str:
    head = f"{s.name}: {s.label}" if s.label else s.name
    over = f"over [{window[0]:g}, {window[1]:g}] {unit}"
    if len(rms) == 1:
        text = f"{head}   |   RMS {what} {over} = {_rms_text(rms, labels)}"
    else:
        text = f"{head}   |   RMS {over}: {_rms_text(rms, labels)}"
    if s.metrics.get("diverged"):
        text += f"   |   DIVERGED at t = {s.metrics.get('diverged_at_s'):.3g} {unit}"
    return text


def _plot_rows(
    path: str | Path,
    series: Mapping[str, Series],
    values: Mapping[str, np.ndarray],
    rms: Mapping[str, list[float | None]],
    *,
    what: str,
    components: list[str],
    title: str,
    window: tuple[float, float],
    envelope_bins: int = 400,
    unit: str = "s",
) -> Path:
    """One log-axis row per controller: for each component (``components`` names them, one
    colour each) ``|value|`` each cycle (thin), its peak per time bin (bold) and its RMS over
    the metric window (dashed, ``rms[name][j]``); the time before the window (gray) and the
    divergence time (red; values after it are frozen by the loop and not drawn)."""

    n = len(series)
    height = 1.75 * n + 1.4
    fig, axes = plotting.subplots(n, 1, figsize=(11, height), sharex=True, squeeze=False, dpi=DPI)
    axes = axes[:, 0]
    flat_rms = [r for rs in rms.values() for r in rs]
    ylim = _shared_ylim(list(values.values()), flat_rms)
    columns = int(fig.get_figwidth() * DPI)  # at least one min/max pair per pixel column
    bin_s, any_div = 0.0, False
    several = len(components) > 1
    titles = []
    for ax, (name, s) in zip(axes, series.items(), strict=True):
        t, y = s.t, np.array(values[name], dtype=float).reshape(len(s.t), -1)
        div_at = s.metrics.get("diverged_at_s") if s.metrics.get("diverged") else None
        if div_at is not None:
            y[t > div_at] = np.nan
            ax.axvline(div_at, color="C3" if not several else "k", lw=1.2)
            any_div = True
        if window[0] > t[0]:
            ax.axvspan(t[0], window[0], color="0.9", zorder=0)
        for j in range(y.shape[1]):
            color = f"C{j}"
            tj, yj = plotting.envelope_points(t, np.maximum(np.abs(y[:, j]), FLOOR), columns)
            ax.semilogy(tj, yj, color=color, lw=0.4, alpha=0.35)
            tc, peaks = _envelope(t, y[:, j], envelope_bins)
            ax.semilogy(tc, np.maximum(peaks, FLOOR), color=color, lw=1.3)
        if len(t) > 2 * envelope_bins:
            bin_s = (t[-1] - t[0]) / envelope_bins
        for j, r in enumerate(rms[name]):
            if r is not None and np.isfinite(r) and r > 0:
                ax.axhline(r, color=f"C{j}" if several else "k", ls="--", lw=0.9)
        ax.set_ylim(*ylim)
        ax.grid(True, which="major", alpha=0.3)
        row_title = ax.set_title(
            _title(s, what, rms[name], components, window, unit), fontsize=9, loc="left", y=TITLE_Y
        )
        titles.append(row_title)
        ax.set_ylabel(f"|{what}|")
    axes[-1].set_xlabel(f"t [{unit}]")

    if several:  # one colour per component; the line styles as for one
        handles = [_lines.Line2D([], [], color=f"C{j}", lw=1.3, label=f"|{c}|")
                   for j, c in enumerate(components)]  # fmt: skip
        handles.append(
            _lines.Line2D([], [], color="0.4", lw=0.6, alpha=0.5, label="thin: every cycle")
        )
        if bin_s > 0:
            handles.append(
                _lines.Line2D([], [], color="0.4", lw=1.3, label=f"bold: peak per {bin_s:.3g} s")
            )
        handles.append(
            _lines.Line2D([], [], color="0.4", ls="--", lw=0.9, label="dashed: window RMS")
        )
    else:
        handles = [
            _lines.Line2D([], [], color="C0", lw=0.6, alpha=0.5, label=f"|{what}| every cycle")
        ]
        if bin_s > 0:
            handles.append(
                _lines.Line2D([], [], color="C0", lw=1.3, label=f"peak per {bin_s:.3g} s")
            )
        handles.append(
            _lines.Line2D([], [], color="k", ls="--", lw=0.9, label="RMS over the window")
        )
    if window[0] > 0:
        handles.append(
            _patches.Patch(color="0.9", label=f"before the window (t < {window[0]:g} s)")
        )
    if any_div:
        handles.append(
            _lines.Line2D([], [], color="C3" if not several else "k", lw=1.2, label="diverged")
        )
    top = 1.0 - 0.55 / height
    fig.suptitle(title, fontsize=11, y=1.0 - 0.12 / height)
    fig.legend(
        handles=handles,
        loc="upper center",
        ncol=min(len(handles), 8),
        fontsize=8.5,
        frameon=False,
        bbox_to_anchor=(0.5, 1.0 - 0.32 / height),
    )
    measured = layout_rows(fig, titles)
    hidden = [ax for i, ax in enumerate(axes) if i not in measured]
    for ax in hidden:  # the rows that cannot change the layout are not measured
        ax.set_visible(False)
    fig.tight_layout(rect=(0, 0, 1, top))
    for ax in hidden:
        ax.set_visible(True)
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
    plotting.close(fig)
    return Path(path)


def layout_rows(fig: Figure, titles: list[Text]) -> set[int]:
    """The rows of a :func:`_plot_rows` figure whose extents decide its tight layout.

    Its rows share the time axis (tick labels on the last row only) and the log axis (the
    same limits, hence the same tick labels and width on the left); they differ only in their
    titles, whose width ``tight_layout`` does not count (it collapses a title to its centre).
    ``tight_layout`` takes the largest overhang of any row on each side and the largest gap
    between two adjacent rows (the bottom of the upper one, the title of the lower one).
    Those are all found in the first two rows, the last row (the time axis), and the row
    below the top one with the tallest title, with the row above it: measuring only these
    gives the layout of all rows at a fraction of the text and tick layout (issue 26;
    ``tests/test_report_layout.py``).  ``titles``: the rows' title artists, in row order.
    """
    n = len(titles)
    rows = {0, min(1, n - 1), n - 1}
    if n > 1:
        renderer = fig.canvas.get_renderer()
        heights = [title.get_window_extent(renderer).height for title in titles]
        tallest = max(range(1, n), key=lambda i: heights[i])
        rows |= {tallest - 1, tallest}
    return rows


def plot_tracking_errors(
    path: str | Path,
    exp: Experiment | FigureInfo,
    series: Mapping[str, Series],
    settings: Settings | Window,
) -> Path:
    """Figure of every tracking error ``|e_i|`` (``exp.error_names``; thesis Figs. 6.3/6.6
    show ``e1 = x1 - y1``) over time, one row per controller, one colour per error.

    All rows share the time and the logarithmic error axis, so controllers compare at a
    glance; each title gives the controller, its label and each error's RMS over the metric
    window (the summary's ``rms_<e>``), drawn dashed in the error's colour.
    """
    names = list(exp.error_names)
    return _plot_rows(
        path,
        series,
        {k: s.errors for k, s in series.items()},
        {k: [_window_rms(s, f"rms_{en}") for en in names] for k, s in series.items()},
        what=names[0] if len(names) == 1 else "e",
        components=names,
        title=f"{exp.name}: tracking error{'s' if len(names) > 1 else ''} {', '.join(names)}",
        window=settings.window,
        unit=exp.time_unit,
    )


def response_components(series: Series) -> list[str]:
    """Labels of the response error's components: ``r_d - r_obs`` for one, ``[i]`` each."""
    n = series.response_error.shape[1]
    return ["r_d - r_obs"] if n == 1 else [f"(r_d - r_obs)[{i}]" for i in range(n)]


def component_rms(s: Series, settings: Settings | Window, values: np.ndarray) -> list[float | None]:
    """RMS of each column of ``values`` over the saved samples of the metric window before any
    divergence (``None`` without samples)."""
    w0, w1 = settings.window
    sel = (s.t >= w0) & (s.t <= w1)
    if s.metrics.get("diverged"):
        sel &= s.t < s.metrics["diverged_at_s"]
    v = np.asarray(values, dtype=float)[sel]
    if not v.size:
        return [None] * values.shape[1]
    return [float(x) for x in np.sqrt(np.mean(v**2, axis=0))]


def plot_response_errors(
    path: str | Path,
    exp: Experiment | FigureInfo,
    series: Mapping[str, Series],
    settings: Settings | Window,
) -> Path:
    """Figure of the response error ``|r_d - r_obs|`` over time, one row per controller
    (thesis Figs. 6.5/6.8), one labelled colour per component of the response.  Each title
    gives the RMS of each component over the metric window (of the saved samples; the
    summary's ``rms_response_error`` pools the components: the root of their mean square)."""
    some = next(iter(series.values()))
    components = response_components(some)
    return _plot_rows(
        path,
        series,
        {k: s.response_error for k, s in series.items()},
        {k: component_rms(s, settings, s.response_error) for k, s in series.items()},
        what="r_d - r_obs",
        components=components,
        title=f"{exp.name}: response error r_d - r_obs (desired minus realized response)",
        window=settings.window,
        unit=exp.time_unit,
    )


def _grid(n: int) -> tuple[int, int]:
    cols = 1 if n == 1 else 2 if n <= 4 else 3
    return -(-n // cols), cols


def plot_response_scatter(
    path: str | Path,
    exp: Experiment | FigureInfo,
    series: Mapping[str, Series],
    settings: Settings | Window,
    max_points: int = 20_000,
) -> Path:
    """Realized response ``r_obs`` against the desired ``r_d`` over the metric window, one
    panel per run, with the diagonal ``r_obs = r_d`` (thesis Figs. 5.2, 5.5: "in the ideal
    case one single straight line").  Each panel has its own square axes around the central
    99% of its points (runs can differ by orders of magnitude)."""
    rows, cols = _grid(len(series))
    fig, axes = plotting.subplots(
        rows, cols, figsize=(5.2 * cols, 4.4 * rows + 0.6), squeeze=False, dpi=DPI
    )
    w0, w1 = settings.window
    picked: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, s in series.items():
        if s.r_d is None or s.r_obs is None:
            raise ValueError(f"series {name} has no r_d/r_obs")
        div_at = s.metrics.get("diverged_at_s") if s.metrics.get("diverged") else None
        sel = (s.t >= w0) & (s.t <= w1)
        if div_at is not None:
            sel &= s.t < div_at
        idx = np.flatnonzero(sel)
        if len(idx) > max_points:
            idx = idx[np.linspace(0, len(idx) - 1, max_points).astype(int)]
        picked[name] = (s.r_d[idx], s.r_obs[idx])

    def limits(x, y):
        v = np.concatenate([x, y])
        v = v[np.isfinite(v)]
        if not v.size:
            return (-1.0, 1.0)
        lo, hi = float(np.percentile(v, 0.5)), float(np.percentile(v, 99.5))
        pad = 0.05 * (hi - lo) if hi > lo else max(abs(lo), 1.0) * 0.05
        return (lo - pad, hi + pad)

    for ax, (name, s) in zip(axes.flat, series.items(), strict=False):
        x, y = picked[name]
        lim = limits(x.ravel(), y.ravel())
        ax.plot(lim, lim, color="k", lw=0.8, ls="--", zorder=3)
        for j in range(x.shape[1]):  # one colour per response component
            label = f"component {j}" if x.shape[1] > 1 else None
            ax.scatter(x[:, j], y[:, j], s=1.5, alpha=0.35, color=f"C{j}", linewidths=0,
                       rasterized=True, label=label)  # fmt: skip
        if x.shape[1] > 1:
            ax.legend(fontsize=7, markerscale=6, loc="upper left")
        ax.set_xlim(*lim)
        ax.set_ylim(*lim)
        ax.set_aspect("equal", adjustable="box")
        r = _window_rms(s, "rms_response_error")
        head = f"{name}: {s.label}" if s.label else name
        pooled = " (components pooled)" if s.response_error.shape[1] > 1 else ""
        text = f"{head}\nRMS(r_d - r_obs){pooled} = {'n/a' if r is None else f'{r:.2e}'}"
        if s.metrics.get("diverged"):
            text += f", DIVERGED at {s.metrics.get('diverged_at_s'):.3g} s"
        ax.set_title(text, fontsize=8.5, loc="left", y=TITLE_Y)
        ax.set_xlabel("desired response r_d")
        ax.set_ylabel("realized response r_obs")
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(series) :]:
        ax.set_visible(False)
    fig.suptitle(
        f"{exp.name}: realized vs desired response over [{w0:g}, {w1:g}] s "
        "(dashed: perfect tracking)",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
    plotting.close(fig)
    return Path(path)


def plot_controls(
    path: str | Path,
    exp: Experiment | FigureInfo,
    series: Mapping[str, Series],
    settings: Settings | Window,
) -> Path:
    """The applied control ``u`` over time, one row per run, linear axis (thesis Fig. 5.7)."""
    n = len(series)
    height = 1.75 * n + 1.0
    fig, axes = plotting.subplots(
        n, 1, figsize=(11, height), sharex=True, sharey=True, squeeze=False, dpi=DPI
    )
    inputs = list(FigureInfo.of(exp).input_names)
    name_u = inputs[0] if len(inputs) == 1 else "u"
    for ax, (name, s) in zip(axes[:, 0], series.items(), strict=True):
        if s.u is None:
            raise ValueError(f"series {name} has no control")
        u = np.array(s.u, dtype=float).reshape(len(s.t), -1)
        if s.metrics.get("diverged"):
            u[s.t > s.metrics["diverged_at_s"]] = np.nan
        for j in range(u.shape[1]):  # every input, one labelled colour each
            tj, uj = plotting.envelope_points(s.t, u[:, j], int(fig.get_figwidth() * DPI))
            ax.plot(tj, uj, lw=0.6, color=f"C{j}", label=inputs[j])
        if len(inputs) > 1:
            ax.legend(fontsize=7, loc="upper right")
        head = f"{name}: {s.label}" if s.label else name
        mx = s.metrics.get("max_abs_u")
        ax.set_title(
            f"{head}   |   max |{name_u}| over the window = {'n/a' if mx is None else f'{mx:.3g}'}",
            fontsize=9,
            loc="left",
            y=TITLE_Y,
        )
        ax.set_ylabel(name_u)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel(f"t [{exp.time_unit}]")
    fig.suptitle(f"{exp.name}: control signal{'s' if len(inputs) > 1 else ''} "
                 f"{', '.join(inputs)}", fontsize=11)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
    plotting.close(fig)
    return Path(path)


#: figure kind -> (file name suffix, plotting function name)
FIGURES: dict[str, tuple[str, str]] = {
    "tracking": ("", "plot_tracking_errors"),
    "response": ("_response", "plot_response_errors"),
    "scatter": ("_scatter", "plot_response_scatter"),
    "control": ("_control", "plot_controls"),
}
