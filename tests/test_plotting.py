"""A run's lines are thinned to one min/max pair per pixel column without losing a peak;
figures drawn by forked worker processes (:class:`rfpt_jax.drawpool.DrawPool`)."""

from __future__ import annotations

import os

import fresh
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from PIL import Image

from rfpt_jax import drawpool, plotting
from rfpt_jax.plotting import envelope_points


def test_envelope_keeps_every_columns_extremes_in_time_order():
    rng = np.random.default_rng(0)
    n, columns = 50_000, 1210
    t = np.linspace(0.0, 50.0, n)
    y = np.abs(rng.standard_normal(n)) * np.exp(-t / 10)
    y[31_337] = 40.0  # a one-cycle spike
    y[40_000:40_100] = np.nan  # a gap (a diverged stretch)
    tt, yy = envelope_points(t, y, columns)
    assert len(tt) == 2 * columns
    assert np.all(np.diff(tt) >= 0)  # in time order
    edges = np.linspace(0, n, columns + 1).astype(int)
    for k in range(columns):
        run = y[edges[k] : edges[k + 1]]
        kept = yy[2 * k : 2 * k + 2]
        if np.isnan(run).all():
            assert np.isnan(kept).all()
        else:
            assert np.nanmax(kept) == np.nanmax(run) and np.nanmin(kept) == np.nanmin(run)
    assert np.nanmax(yy) == 40.0 and tt[np.nanargmax(yy)] == t[31_337]
    assert np.isnan(yy).any()  # the line still breaks in the gap


def test_short_series_come_back_unchanged():
    t, y = np.arange(10.0), np.arange(10.0) ** 2
    tt, yy = envelope_points(t, y, 5)
    np.testing.assert_array_equal(tt, t)
    np.testing.assert_array_equal(yy, y)


def _heatmap_like():
    """A figure laid out as a sweep report's heatmaps: three image panels with rotated tick
    labels, a colorbar, a figure legend outside the axes and a suptitle."""
    rng = np.random.default_rng(1)
    fig, axes = plotting.subplots(1, 3, figsize=(12.0, 4.0), squeeze=False, layout="constrained")
    image = None
    for k, ax in enumerate(axes.flat):
        image = ax.imshow(rng.random((6, 25)), origin="lower", aspect="auto")
        ax.set_xticks(range(0, 25, 2), [f"{10.0 ** (k - 4 + i / 6):.3g}" for i in range(13)],
                      rotation=45, ha="right", fontsize=8)  # fmt: skip
        ax.set_xlabel("rfpt.A")
        ax.set_ylabel("rfpt.K")
        ax.set_title(f"facet {k}", fontsize=9)
    fig.colorbar(image, ax=axes, shrink=0.8, label="log10 rms")
    fig.legend(handles=[Line2D([], [], ls="--", label="boundary")], loc="outside lower center")
    fig.suptitle("a sweep", fontsize=11)
    return fig


def test_save_tight_draws_once_the_pixels_of_savefig_tight(tmp_path, monkeypatch):
    """``plotting.save_tight`` lays the figure out once and draws it once, and its PNG has the
    size and pixels of ``savefig(bbox_inches="tight")`` (issue 26)."""
    plotting.subplots(1, 1)[0].savefig(tmp_path / "warm.png")  # fonts loaded before counting
    ref = _heatmap_like()
    ref.savefig(tmp_path / "ref.png", dpi=110, bbox_inches="tight")
    draws = []
    draw = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, r: draws.append(1) or draw(self, r))
    plotting.save_tight(_heatmap_like(), tmp_path / "once.png", 110)
    assert len(draws) == 1
    a = np.asarray(Image.open(tmp_path / "ref.png"), dtype=int)
    b = np.asarray(Image.open(tmp_path / "once.png"), dtype=int)
    assert a.shape == b.shape
    assert np.mean(np.abs(a - b).max(axis=-1) > 25) <= 1e-3


def test_a_process_with_jax_draws_every_figure_itself():
    import jax  # noqa: F401  (imported by the suite already; XLA's threads are invisible)

    with drawpool.DrawPool(2) as pool:
        assert pool.size == 0
        seen = []
        pool.submit(seen.append, 1)  # called here, now
        assert seen == [1] and pool.elsewhere == 0


def test_a_workers_failure_is_raised_here_as_itself_with_its_traceback():
    proc = fresh.python(
        "import math\n"
        "from rfpt_jax import drawpool\n"
        "with drawpool.DrawPool(2) as pool:\n"
        "    assert pool.size == 2\n"
        "    pool.submit(math.sqrt, 4.0)\n"
        "    pool.submit(math.sqrt, -1.0)\n"
        "    try:\n"
        "        pool.wait()\n"
        "    except ValueError as e:\n"
        "        note = e.__notes__[0]\n"
        "        print('raised', str(e) == 'math domain error', 'in a figure worker' in note,\n"
        "              'Traceback' in note, pool.elsewhere)\n"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["raised", "True", "True", "True", "2"], proc.stdout
    assert proc.stderr == ""


def test_a_worker_whose_command_is_gone_ends_quietly():
    """The command ends (Ctrl-C as its pool forks, kill -9) while its worker still imports:
    the worker finds the pipe broken and ends without a word; the command's stderr, which it
    shares, gets no traceback, and the command's caller is not kept waiting on it."""
    proc = fresh.python(
        "import os\n"
        "from rfpt_jax import drawpool\n"
        "pool = drawpool.DrawPool(1, preload='rfpt_jax.run_figures')\n"
        "assert pool.size == 1\n"
        "os._exit(0)\n"
    )
    assert proc.returncode == 0 and proc.stderr == "" and proc.stdout == "", proc.stderr


def _slow_module(tmp_path, seconds: float) -> str:
    """A module whose import takes ``seconds`` and appends ``start end`` (wall clock) to a log."""
    (tmp_path / "slowmod.py").write_text(
        "import time\n"
        "start = time.time()\n"
        f"time.sleep({seconds})\n"
        f"with open({str(tmp_path / 'log')!r}, 'a') as f:\n"
        "    f.write(f'{start} {time.time()}\\n')\n"
    )
    return str(tmp_path)


@pytest.mark.parametrize("cores", [None, 4])
def test_workers_import_their_preload_in_turn(tmp_path, cores):
    """With ``preload``, at most one worker per core but one imports at a time (issue 26): side
    by side they would take the core the command's own import of JAX needs.  ``lanes + 2``
    workers, an import of 0.3 s each: no more than ``lanes`` imports overlap (on 2 cores: none),
    and ``wait`` returns once every worker is ready.  ``cores``: the CPU count the pool is told
    (``None``: this machine's)."""
    lanes = max(1, (cores or os.cpu_count() or 1) - 1)
    n = lanes + 2
    path = _slow_module(tmp_path, 0.3)
    proc = fresh.python(
        f"import os, sys; sys.path.insert(0, {path!r})\n"
        + (f"os.cpu_count = lambda: {cores}\n" if cores else "")
        + "from rfpt_jax import drawpool\n"
        f"with drawpool.DrawPool({n}, preload='slowmod') as pool:\n"
        "    pool.wait()\n"
        "    print('ready', sum(b is None for b in pool._busy))\n"
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert proc.stdout.split() == ["ready", str(n)], proc.stdout
    spans = [tuple(map(float, line.split())) for line in (tmp_path / "log").open()]
    assert len(spans) == n
    # imports running at each one's start (1 ms of slack for the clock between processes)
    overlap = max(sum(s <= t < e - 1e-3 for s, e in spans) for t, _ in spans)
    assert overlap <= lanes, spans


def test_a_worker_that_dies_importing_does_not_stall_the_next(tmp_path):
    """The first worker is killed inside its import: the next one sees the end of its turn
    pipe and imports, and is ready (its answer arrives) while the dead one's never does."""
    path = _slow_module(tmp_path, 2.0)
    proc = fresh.python(
        f"import os, signal, sys, time; sys.path.insert(0, {path!r})\n"
        "os.cpu_count = lambda: 2  # the second worker waits for the first\n"
        "from rfpt_jax import drawpool\n"
        "pool = drawpool.DrawPool(2, preload='slowmod')\n"
        "time.sleep(0.5)\n"
        "os.kill(pool._workers[0][0].pid, signal.SIGKILL)\n"
        "second = pool._workers[1][1]\n"
        "print('second ready', second.poll(10) and second.recv() is None)\n"
        "pool.close(abort=True)\n"
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert proc.stdout.split() == ["second", "ready", "True"], proc.stdout
    assert len((tmp_path / "log").read_text().splitlines()) == 1  # the second's import only
