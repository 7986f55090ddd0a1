"""Figures of ch. 11 (freeway emission control), like the thesis's Figs. 11.1-11.11.

* ``ch11_fits.png`` (11.1, 11.4 upper): stationary densities, speeds and ``E_f`` against
  ``r2`` with their cubic fits, at ``q0 = 50`` and ``q0 = 400`` veh/h;
* ``ch11_coefficients.png`` (11.2, 11.3, 11.4 lower): the four ``r2``-coefficients of each
  variable against ``q0`` with their cubic fits;
* ``ch11_eigenvalues.png``: the largest real part of the spectrum of (11.27) and the largest
  imaginary part over the ``q0 x r2`` grid (the stability claim of ch. 11.1.3);
* ``ch11_schedules.png`` (11.6, 11.9): ``E_f^d`` and ``q0`` of Ex1 and Ex2;
* ``ch11_ex1_errors.png`` / ``ch11_ex2_errors.png`` (11.7, 11.10): the signed tracking error
  ``E_f^d - E_f`` of every case, each row with its own linear axis;
* ``ch11_ex1_ramp.png`` / ``ch11_ex2_ramp.png`` (11.8, 11.11): the ramp flow ``r2``;
* ``ch11_rfpt_A.png`` (not in the thesis): C2's RMS error against the RFPT parameter ``A``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rfpt_jax import plotting
from rfpt_jax.experiments.ch11_traffic import stationary as ts
from rfpt_jax.experiments.ch11_traffic.matrix import entry

DENS = ("rho1", "rho2", "rho3", "rho4", "rho5")
SPEEDS = ("v1", "v2", "v3")


def plot_fits(path: Path, arrays: Mapping[str, Any], q0_values: Sequence[float] = (50.0, 400.0)):
    """Stationary values (markers) and the two-stage cubic fit (lines) against ``r2``."""
    m, fit, F = arrays["map"], arrays["fit"], arrays["fields"]
    q0s, r2s = np.asarray(m.q0), np.asarray(m.r2)
    r2f = np.linspace(0.0, r2s[-1], 200)
    names = list(ts.FIT_NAMES)
    fig, axes = plotting.subplots(
        3, len(q0_values), figsize=(6 * len(q0_values), 10), squeeze=False
    )
    for col, q0 in enumerate(q0_values):
        i = int(np.argmin(np.abs(q0s - q0)))
        pred = np.asarray(ts.eval_fit(fit.coef, np.full_like(r2f, q0s[i]), r2f))
        for row, group in enumerate((DENS, SPEEDS, ("E_f",))):
            ax = axes[row, col]
            for k, n in enumerate(group):
                j = names.index(n)
                label = "rho5 (11.8, sign corrected)" if n == "rho5" else n
                ax.plot(r2s, F[i, :, j], "o", ms=3.5, color=f"C{k}", label=label)
                ax.plot(r2f, pred[:, j], "-", lw=1.0, color=f"C{k}")
            unit = {0: "veh/km", 1: "km/h", 2: "veh km²/h³"}[row]
            ax.set_ylabel(f"{'density' if row == 0 else 'speed' if row == 1 else 'E_f'} [{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, ncol=3, title="markers: Newton; lines: fit", title_fontsize=7)
            if row == 0:
                ax.set_title(f"q0 = {q0s[i]:g} veh/h")
        axes[-1, col].set_xlabel("r2 [veh/h]")
    fig.suptitle("Stationary solutions and their cubic fits in r2 (coefficients cubic in q0)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def plot_coefficients(path: Path, arrays: Mapping[str, Any]):
    """First-stage coefficients ``c_k(q0)`` (markers) and their cubic fits in ``q0`` (lines)."""
    m, fit = arrays["map"], arrays["fit"]
    q0s = np.asarray(m.q0)
    q0f = np.linspace(q0s[0], q0s[-1], 200)
    w = q0f / ts.Q0_SCALE
    per = np.asarray(fit.per_q0)  # (nq, 4, n)
    coef = np.asarray(fit.coef)  # (4 j, 4 k, n)
    names = list(ts.FIT_NAMES)
    groups = (DENS, SPEEDS, ("E_f",))
    fig, axes = plotting.subplots(4, 3, figsize=(15, 12), squeeze=False)
    for k in range(4):
        for col, group in enumerate(groups):
            ax = axes[k, col]
            for c, n in enumerate(group):
                j = names.index(n)
                curve = sum(coef[jj, k, j] * w**jj for jj in range(4))
                ax.plot(q0s, per[:, k, j], "o", ms=3.5, color=f"C{c}", label=f"{n}")
                ax.plot(q0f, curve, "-", lw=1.0, color=f"C{c}")
            ax.grid(alpha=0.3)
            ax.set_title(f"coefficient of s^{k} (s = r2/522)", fontsize=9, loc="right")
            if k == 0:
                ax.legend(fontsize=7, ncol=3, title="markers: per-q0 fit; lines: cubic in q0")
        axes[k, 0].set_ylabel("[veh/km]")
        axes[k, 1].set_ylabel("[km/h]")
        axes[k, 2].set_ylabel("[veh km²/h³]")
    for ax in axes[-1]:
        ax.set_xlabel("q0 [veh/h]")
    fig.suptitle("Coefficients of the r2-cubics against q0 and their cubic fits (Figs. 11.2-11.4)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def plot_eigenvalues(path: Path, arrays: Mapping[str, Any]):
    """Heat maps of ``max Re(lambda)`` and ``max |Im(lambda)|`` over the grid (1/h)."""
    m = arrays["map"]
    q0s, r2s = np.asarray(m.q0), np.asarray(m.r2)
    ev = np.asarray(m.eigenvalues)
    re = np.asarray(m.max_real_eig)
    im = np.abs(ev.imag).max(-1)
    fig, axes = plotting.subplots(1, 2, figsize=(13, 5))
    for ax, data, title, cmap in (
        (axes[0], re, "largest real part of the eigenvalues of A (11.27) [1/h]", "viridis"),
        (axes[1], im, "largest |imaginary part| [1/h] (damped fluctuations)", "magma"),
    ):
        pcm = ax.pcolormesh(r2s, q0s, data, shading="nearest", cmap=cmap)
        fig.colorbar(pcm, ax=ax)
        ax.set_xlabel("r2 [veh/h]")
        ax.set_ylabel("q0 [veh/h]")
        ax.set_title(title, fontsize=10)
    k = np.unravel_index(np.argmax(re), re.shape)
    axes[0].plot(r2s[k[1]], q0s[k[0]], "r*", ms=12, label=f"max = {re.max():.2f} /h")
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle("Stability of the stationary solutions (all real parts < 0: stable)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def plot_schedules(path: Path, recs: Mapping[str, Mapping[str, Any]]):
    """``E_f^d`` (upper) and ``q0`` (lower) for Ex1 and Ex2 (Figs. 11.6 and 11.9)."""
    fig, axes = plotting.subplots(2, 2, figsize=(13, 6), sharex=True)
    for col, ex in enumerate((1, 2)):
        rec = _first(recs, ex, dt_max=True)
        if rec is None:
            continue
        t = rec["t"]
        axes[0, col].plot(t, rec["E_f_d"], color="C0")
        axes[0, col].set_title(f"Ex{ex}: nominal emission factor E_f^d [veh km²/h³]", fontsize=10)
        axes[1, col].step(t, rec["q0"], where="post", color="C1")
        axes[1, col].set_title(f"Ex{ex}: inflow q0 [veh/h]", fontsize=10)
        axes[1, col].set_xlabel("t [h]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def _first(recs, ex, dt_max=False):
    cands = [r for r in recs.values() if entry(r["case"]).example == ex]
    if not cands:
        return None
    return max(cands, key=lambda r: entry(r["case"]).dt) if dt_max else cands[0]


def _case_order(recs, ex):
    order = {("C1", "exact"): 0, ("C2", "exact"): 1, ("C1", "approx"): 2, ("C2", "approx"): 3}
    sel = [entry(r["case"]) for r in recs.values()]
    sel = [r for r, e in zip(recs.values(), sel, strict=True) if e.example == ex]
    return sorted(
        sel,
        key=lambda r: (
            -entry(r["case"]).dt,
            order[entry(r["case"]).controller, entry(r["case"]).model],
        ),
    )


def _label(rec) -> str:
    c = entry(rec["case"])
    kind = "exact parameters" if c.model == "exact" else "approximate parameters (x1.2)"
    ctrl = "C1 (fit inverse)" if c.controller == "C1" else "C2 (fit inverse + RFPT G2)"
    return f"{ctrl}, {kind}, dt = {c.dt * 3600:g} s"


def plot_errors(path: Path, recs: Mapping[str, Mapping[str, Any]], ex: int, window=(0.5, 6.0)):
    """Signed tracking error ``E_f^d - E_f`` per case (Figs. 11.7, 11.10)."""
    rows = _case_order(recs, ex)
    fig, axes = plotting.subplots(len(rows), 1, figsize=(11, 1.9 * len(rows) + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, rec in zip(axes, rows, strict=True):
        if "t_dense" in rec:
            ax.plot(rec["t_dense"], rec["error_dense"], lw=0.5, color="0.55", label="continuous")
            st = rec["dense"]
        else:
            st = rec["sampled"]
        ax.plot(rec["t"], rec["error"], ".", ms=2.0, color="C0", label="at the sampling instants")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.axhline(st["mean"], color="C3", ls="--", lw=0.9, label="mean over the window")
        ax.axvspan(0.0, window[0], color="0.92", zorder=0)
        # robust limits: the window's error, padded
        sel = (rec["t"] >= window[0]) & (rec["t"] <= window[1])
        lim = 1.15 * max(np.abs(rec["error"][sel]).max(), abs(st["mean"]) * 1.2, 1.0)
        if "t_dense" in rec:
            sd = (rec["t_dense"] >= window[0]) & (rec["t_dense"] <= window[1])
            lim = max(lim, 1.05 * np.abs(rec["error_dense"][sd]).max())
        ax.set_ylim(-lim, lim)
        ax.grid(alpha=0.3)
        ax.set_title(
            f"{_label(rec)}  |  rms {st['rms']:.3g}, mean {st['mean']:.3g}, "
            f"one sign {100 * st['share_one_sign']:.0f}% of the time",
            fontsize=8.5,
            loc="left",
        )
        ax.set_ylabel("E_f^d - E_f", fontsize=8)
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("t [h]")
    fig.suptitle(f"Ex{ex}: tracking error of the emission factor [veh km²/h³]", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def plot_ramp(path: Path, recs: Mapping[str, Mapping[str, Any]], ex: int):
    """Ramp flow ``r2`` per case (Figs. 11.8, 11.11)."""
    rows = _case_order(recs, ex)
    fig, axes = plotting.subplots(len(rows), 1, figsize=(11, 1.6 * len(rows) + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, rec in zip(axes, rows, strict=True):
        ax.step(rec["t"], rec["r2"], where="post", lw=0.9, color="C2")
        ax.set_ylim(-20, 542)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.axhline(522.0, color="k", lw=0.5, ls=":")
        ax.grid(alpha=0.3)
        r = rec["ramp"]
        ax.set_title(
            f"{_label(rec)}  |  mean {r['mean']:.0f} veh/h, at 0: {100 * r['share_at_0']:.0f}%, "
            f"at 522: {100 * r['share_at_max']:.0f}%",
            fontsize=8.5,
            loc="left",
        )
        ax.set_ylabel("r2 [veh/h]", fontsize=8)
    axes[-1].set_xlabel("t [h]")
    fig.suptitle(f"Ex{ex}: ramp flow r2 (control signal, clipped to [0, 522])", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def plot_rfpt_sweep(path: Path, sweep: Mapping[str, Any]):
    """C2's RMS error against the RFPT parameter ``A`` (both sampling times)."""
    fig, ax = plotting.subplots(figsize=(8, 4.5))
    for k, (name, ys) in enumerate(sweep["rms"].items()):
        ax.loglog(sweep["A"], ys, "o-", color=f"C{k}", label=name)
    ax.axvline(5e-12, color="k", ls="--", lw=0.8, label="thesis A = 5e-12")
    ax.set_xlabel("A (RFPT G2, K = -1e10, B = 1)")
    ax.set_ylabel("rms of E_f^d - E_f [veh km²/h³]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("C2 against A: |K| A sets the per-cycle gain of the correction", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def all_figures(
    out: Path,
    arrays: Mapping[str, Any],
    recs: Mapping[str, Mapping[str, Any]],
    sweep: Mapping[str, Any] | None = None,
) -> list[Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def add(name, fn, *args):
        p = out / name
        fn(p, *args)
        paths.append(p)

    add("ch11_fits.png", plot_fits, arrays)
    add("ch11_coefficients.png", plot_coefficients, arrays)
    add("ch11_eigenvalues.png", plot_eigenvalues, arrays)
    if recs:
        add("ch11_schedules.png", plot_schedules, recs)
        for ex in (1, 2):
            if any(entry(r["case"]).example == ex for r in recs.values()):
                add(f"ch11_ex{ex}_errors.png", plot_errors, recs, ex)
                add(f"ch11_ex{ex}_ramp.png", plot_ramp, recs, ex)
    if sweep is not None:
        add("ch11_rfpt_A.png", plot_rfpt_sweep, sweep)
    return paths
