"""The run figures' tight layout measured on a few rows (report.layout_rows) is the layout of
all rows: same subplot parameters as matplotlib's tight_layout over every row (issue 26)."""

from __future__ import annotations

import numpy as np
import pytest

from rfpt_jax import plotting, report


def _rows(titles: list[str]):
    n = len(titles)
    fig, axes = plotting.subplots(
        n, 1, figsize=(11, 1.75 * n + 1.4), sharex=True, squeeze=False, dpi=report.DPI
    )
    t = np.linspace(0.0, 50.0, 500)
    artists = []
    for i, (ax, text) in enumerate(zip(axes[:, 0], titles, strict=True)):
        ax.semilogy(t, 10.0 ** (-(i % 3) - 3 * np.abs(np.sin(t))))
        ax.set_ylim(1e-12, 10.0)
        ax.set_ylabel("|e|")
        artists.append(ax.set_title(text, fontsize=9, loc="left", y=report.TITLE_Y))
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("title", fontsize=11)
    return fig, list(axes[:, 0]), artists


def _params(fig) -> list[float]:
    p = fig.subplotpars
    return [p.left, p.right, p.bottom, p.top, p.hspace]


SHORT = "C1: PD   |   RMS over [5, 50] s: e1 1.0e-02"
CASES = {
    "equal titles": [SHORT] * 6,
    "a middle title past the right edge (not counted)": [SHORT] * 3
    + [SHORT + " x" * 120]
    + [SHORT] * 2,
    "a taller middle title": [SHORT] * 4 + [SHORT + " ($\\mathregular{\\int^{2}_{0}}$)", SHORT],
    "two rows": [SHORT, SHORT + " x" * 120],
    "one row": [SHORT],
}


@pytest.mark.parametrize("case", list(CASES))
def test_layout_of_the_measured_rows_is_the_layout_of_all(case):
    rect = (0, 0, 1, 0.9)
    fig, axes, titles = _rows(CASES[case])
    fig.tight_layout(rect=rect)
    full = _params(fig)

    fig, axes, titles = _rows(CASES[case])
    rows = report.layout_rows(fig, titles)
    assert {0, len(axes) - 1} <= rows
    for i, ax in enumerate(axes):
        ax.set_visible(i in rows)
    fig.tight_layout(rect=rect)
    np.testing.assert_allclose(_params(fig), full, rtol=1e-12, atol=1e-12)
    if case == "equal titles":  # the run figures' usual case: three of six rows measured
        assert rows == {0, 1, len(axes) - 1}
