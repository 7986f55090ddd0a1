"""Figures of ch. 12 (anti-lock braking), like the thesis's Figs. 12.2-12.10.

* ``ch12-abs_ex1.png`` / ``ch12-abs_ex2.png`` (Figs. 12.2-12.5 / 12.6-12.9), ``J = 500``, and
  ``ch12-abs_ex1_realistic-J.png`` / ``ch12-abs_ex2_realistic-J.png`` (``J = 1``): speeds
  ``v`` and ``r omega``; friction ``mu`` against the road's peak ``mu*``; pressure and brake
  torque; slip speed ``v - r omega`` and slip; distance of every controller against the limit.
  The road is shaded (dry white, wet blue, snowy grey).
* ``ch12-abs_jerk.png`` (Fig. 12.10): desired and realized wheel jerk ``omega''`` and the
  estimated ``theta'`` in Ex2, for the rule and for its RFPT extension.
* ``ch12-abs_ratios.png``: every case's stopping distance over the physical limit.
* ``ch12-abs_mu.png``: the Table 3.1 curves (3.27) at 0 and 52 m/s with their peaks.
* sweeps: ``ratio_to_limit.png``, stopping distance over the limit on the initial speed x road
  grid, and the distance itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np
from matplotlib.patches import Patch

from rfpt_jax import plotting
from rfpt_jax.plants.abs_brake import ROAD_INDEX, ROADS, burckhardt, peak, road_coefficients

ROAD_COLORS = {0: "white", 1: "#dbe9f6", 2: "#d9d9d9"}
ROAD_LABELS = {0: "dry", 1: "wet", 2: "snowy"}
CTRL_STYLE = {
    "rule": ("C0", "-"),
    "rfpt": ("C2", "-"),
    "locked": ("C3", "--"),
    "ideal-slip": ("k", ":"),
}


def _shade_roads(ax, t: np.ndarray, road: np.ndarray) -> None:
    road = np.rint(road).astype(int)
    edges = np.flatnonzero(np.diff(road)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(t) - 1]])
    for a, b in zip(starts, ends, strict=True):
        if road[a] != 0:
            ax.axvspan(t[a], t[b], color=ROAD_COLORS[road[a]], zorder=0, lw=0)


def _end(series: Mapping[str, np.ndarray], stop_s: float | None, pad: float = 0.5) -> float:
    t = series["t"]
    return float(min(t[-1], (stop_s or t[-1]) + pad))


def plot_example(
    path: Path,
    runs: Mapping[str, Any],
    summ: Mapping[str, Any],
    prefix: str,
    title: str,
) -> Path:
    """Five rows for the rule's case ``prefix`` (e.g. ``ex2``), with the other controllers of
    the same example in the distance row."""
    main = runs[prefix].series
    m = summ["cases"][prefix]
    others = {
        n: r
        for n, r in runs.items()
        if n.startswith(prefix)
        and n.removeprefix(prefix) in ("", "-rfpt", "-locked", "-ideal-slip")  # fmt: skip
    }
    stops = [summ["cases"][n]["stop_time_s"] or main["t"][-1] for n in others]
    t_end = max(_end(main, s) for s in stops + [m["limit_time_s"]])
    t = main["t"]
    shade = t <= t_end
    fig, ax = plotting.subplots(5, 1, figsize=(10, 13.5), sharex=True)
    for a in ax:
        _shade_roads(a, t[shade], main["road"][shade])
        a.grid(True, alpha=0.3)
    # rows 1-4 end where the rule's car stops (the state is frozen afterwards)
    sel = shade & (t <= (m["stop_time_s"] if m["stop_time_s"] is not None else t_end))

    ax[0].plot(t[sel], main["v"][sel], label="v (body)")
    ax[0].plot(t[sel], main["wheel_speed"][sel], label="r omega (wheel)")
    ax[0].set_ylabel("speed [m/s]")
    ax[0].set_title("speeds (Figs. 12.2 / 12.6)", fontsize=9, loc="left")

    handles, _ = ax[0].get_legend_handles_labels()
    handles += [
        Patch(facecolor=ROAD_COLORS[k], edgecolor="0.6", label=f"{ROAD_LABELS[k]} road")
        for k in sorted(set(np.rint(main["road"][sel]).astype(int)))
    ]
    ax[0].legend(handles=handles, fontsize=8)

    ax[1].plot(t[sel], main["mu"][sel], label="mu (realized)")
    ax[1].plot(t[sel], main["mu_peak"][sel], "k--", lw=0.9, label="mu* (peak of the road at v)")
    ax[0].set_xlim(t[0] - 0.02 * t_end, t_end)
    ax[1].set_ylabel("friction coefficient")
    mean = m.get("mean_mu_over_peak")
    ax[1].set_title(
        f"friction (Figs. 12.2 / 12.6): mean mu/mu* while braking = {mean:.2f}",
        fontsize=9,
        loc="left",
    )
    ax[1].legend(fontsize=8)

    kb = float(runs[prefix].params["plant"]["Kb"])
    ax[2].plot(t[sel], kb * main["Pb"][sel], color="C1", lw=0.8, label="Kb Pb (pressure x Kb)")
    ax[2].plot(t[sel], main["Tb"][sel], color="C4", lw=1.0, ls="--", label="Tb (brake torque)")
    ax[2].set_ylabel("[N m]")
    ax[2].set_title(
        f"brake pressure and torque (Figs. 12.3 / 12.7): Kb = {kb:g} N m per pressure unit",
        fontsize=9,
        loc="left",
    )
    ax[2].legend(fontsize=8)

    ax[3].plot(t[sel], main["slip_speed"][sel], color="C5", label="v - r omega")
    ax[3].set_ylabel("slip speed [m/s]", color="C5")
    tw = ax[3].twinx()
    tw.plot(t[sel], main["slip"][sel], color="0.3", lw=0.8, label="slip lambda")
    tw.plot(t[sel], main["slip_peak"][sel], color="0.3", lw=0.8, ls="--", label="lambda*")
    tw.set_ylabel("slip lambda (solid), lambda* (dashed)")
    tw.set_ylim(-0.02, 1.05)
    lf = m.get("locked_fraction")
    ax[3].set_title(
        f"slip speed (Figs. 12.4 / 12.8): wheel locked for {100 * lf:.0f}% of the braking",
        fontsize=9,
        loc="left",
    )

    for name, r in others.items():
        ctrl = r.case.controllers[0]
        color, ls = CTRL_STYLE[ctrl]
        s = r.series
        k = s["t"] <= t_end
        cm = summ["cases"][name]
        d = cm["stop_distance_m"]
        lab = f"{ctrl}: {d:.1f} m" if d is not None else f"{ctrl}: no stop"
        ax[4].plot(s["t"][k], s["distance"][k], color=color, ls=ls, label=lab)
    ax[4].axhline(m["limit_distance_m"], color="0.5", lw=0.8)
    ax[4].text(
        t[0],
        m["limit_distance_m"],
        f" physical limit {m['limit_distance_m']:.1f} m",
        va="bottom",
        fontsize=8,
        color="0.3",
    )
    ax[4].set_ylabel("distance [m]")
    ax[4].set_xlabel("t [s]")
    ax[4].set_title("braking distance (Figs. 12.5 / 12.9)", fontsize=9, loc="left")
    ax[4].legend(fontsize=8, loc="lower right")

    if m["stop_time_s"] is not None:
        for a in ax:
            a.axvline(m["stop_time_s"], color="C0", lw=0.7, ls=":")
        ax[0].text(m["stop_time_s"], ax[0].get_ylim()[1] * 0.92, " rule stops", fontsize=8,
                   color="C0")  # fmt: skip
    d, ts = m["stop_distance_m"], m["stop_time_s"]
    stop = f"stops in {d:.1f} m / {ts:.2f} s" if d is not None else "does not stop"
    fig.suptitle(
        f"{title}: thesis rule {stop}, {m['ratio_to_limit']:.3f}x the limit"
        if d is not None
        else f"{title}: thesis rule {stop}",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    fig.savefig(path, dpi=100)
    plotting.close(fig)
    return Path(path)


def plot_jerk(path: Path, runs: Mapping[str, Any], names=("ex2", "ex2-rfpt")) -> Path:
    """Fig. 12.10: desired vs realized ``omega''`` and ``theta'_est`` (symlog axes), and the
    first second (the start-up 'brake more' phase) on a linear axis."""
    present = [n for n in names if n in runs]
    n_rows = len(present) + 2
    fig, ax = plotting.subplots(n_rows, 1, figsize=(10, 3.1 * n_rows))
    for a, name in zip(ax, present, strict=False):
        s = runs[name].series
        k = s["v"] > runs[name].params["plant"]["v_stop"]
        t = s["t"][k]
        a.plot(t, s["jerk_desired"][k], color="C0", lw=0.8, label="desired omega''_d")
        if runs[name].case.controllers[0] == "rfpt":
            a.plot(t, s["jerk_commanded"][k], color="C2", lw=0.6, label="RFPT-deformed r")
        a.plot(t, s["jerk_realized"][k], color="C3", lw=0.6, alpha=0.8, label="realized omega''")
        a.set_yscale("symlog", linthresh=100.0)
        a.set_ylabel("omega'' [rad/s^3]")
        m = runs[name].metrics
        q = m.get("brake_more_jerk_realized_over_desired")
        a.set_title(
            f"{name} ({runs[name].case.label}): in 'brake more' the realized jerk is "
            f"{q:.2f} of the desired (median); spikes: one-cycle 'hold' steps",
            fontsize=9,
            loc="left",
        )
        a.legend(fontsize=8, ncol=3, loc="lower right")
        a.grid(True, alpha=0.3)
    zoom = ax[len(present)]
    for i, name in enumerate(present):
        s = runs[name].series
        k = s["t"] <= 1.0
        zoom.plot(s["t"][k], s["jerk_realized"][k], color=f"C{3 + i}", lw=1.0,
                  label=f"realized, {name}")  # fmt: skip
    s0 = runs[present[0]].series
    k = s0["t"] <= 1.0
    zoom.plot(s0["t"][k], s0["jerk_desired"][k], color="C0", lw=1.0, ls="--", label="desired")
    zoom.set_ylim(-160.0, 40.0)
    zoom.set_ylabel("omega'' [rad/s^3]")
    zoom.set_title("the first second (start-up 'brake more'), linear axis", fontsize=9, loc="left")
    zoom.legend(fontsize=8, ncol=3)
    zoom.grid(True, alpha=0.3)
    s = runs[present[0]].series
    k = s["v"] > runs[present[0]].params["plant"]["v_stop"]
    ax[-1].plot(s["t"][k], s["theta_dot_est"][k], color="C4", lw=0.7)
    ax[-1].axhline(0.0, color="k", lw=0.6)
    ax[-1].set_yscale("symlog", linthresh=10.0)
    ax[-1].set_ylabel("theta'_est [N/s]")
    ax[-1].set_xlabel("t [s]")
    ax[-1].set_title(
        f"{present[0]}: estimated theta' (12.2) by backward differences; > 0 selects 'brake more'",
        fontsize=9,
        loc="left",
    )
    ax[-1].grid(True, alpha=0.3)
    fig.suptitle("ch12-abs Ex2 (dry): desired vs realized wheel jerk (Fig. 12.10)", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    fig.savefig(path, dpi=100)
    plotting.close(fig)
    return Path(path)


def plot_ratios(path: Path, summ: Mapping[str, Any]) -> Path:
    """Horizontal bars: stopping distance over the physical limit, every case."""
    cases = summ["cases"]
    names = list(cases)
    vals = [cases[n]["ratio_to_limit"] for n in names]
    fig, ax = plotting.subplots(figsize=(9, 0.38 * len(names) + 1.4))
    y = np.arange(len(names))[::-1]
    colors = [CTRL_STYLE[cases[n]["controller"]][0] for n in names]
    ax.barh(y, [v if v is not None else 0.0 for v in vals], color=colors, alpha=0.8)
    for yy, n, v in zip(y, names, vals, strict=True):
        d = cases[n]["stop_distance_m"]
        txt = f" {v:.3f} ({d:.0f} m)" if v is not None else " no stop"
        ax.text(v or 0.0, yy, txt, va="center", fontsize=8)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("stopping distance / physical limit of the case's road schedule")
    ax.set_xlim(0, max(v for v in vals if v is not None) * 1.25)
    ax.set_title("ch12-abs: stopping distance against the physical limit, every case", fontsize=10)
    ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)
    return Path(path)


@jax.jit
def _mu_curve(lam, v, B):
    """``mu(lam)`` of road ``B`` at speed ``v`` and its peak ``(lambda*, mu*)``, compiled once
    for every road and speed of :func:`plot_mu` (op by op: a compile per operation and road)."""
    return (burckhardt(lam, v, B), *peak(B, v))


def plot_mu(path: Path) -> Path:
    """Table 3.1 curves at 0 and 52 m/s and their peaks."""
    lam = np.linspace(0.0, 1.0, 401)
    fig, ax = plotting.subplots(figsize=(8, 4.8))
    for k, name in enumerate(ROADS):
        B = road_coefficients(ROAD_INDEX[name])
        for v, ls in ((0.0, "-"), (52.0, "--")):
            mu, peak_lam, peak_mu = (np.asarray(a) for a in _mu_curve(lam, v, B))
            ls_label = f"{name}, v = {v:g} m/s"
            ax.plot(lam, mu, color=f"C{k}", ls=ls, label=ls_label)
            ls_, mu_ = float(peak_lam), float(peak_mu)
            ax.plot([ls_], [mu_], "o", color=f"C{k}", ms=4)
            if v == 0.0:
                ax.annotate(
                    f"({ls_:.3f}, {mu_:.3f})", (ls_, mu_), textcoords="offset points",
                    xytext=(6, 4), fontsize=8, color=f"C{k}",
                )  # fmt: skip
    ax.set_xlabel("slip lambda = (v - r omega) / v")
    ax.set_ylabel("mu (3.27)")
    ax.set_title(
        "Burckhardt tire, Table 3.1: mu(lambda) at 0 and 52 m/s, peaks marked", fontsize=10
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)
    return Path(path)


def write_all(out: Path, runs: Mapping[str, Any], summ: Mapping[str, Any]) -> list[Path]:
    paths = []
    for prefix, suffix, j in (
        ("ex1", "", "J = 500 kg m^2"),
        ("ex2", "", "J = 500 kg m^2"),
        ("ex1-realistic-J", "_realistic-J", "J = 1 kg m^2"),
        ("ex2-realistic-J", "_realistic-J", "J = 1 kg m^2"),
    ):
        if prefix not in runs:
            continue
        ex = prefix[:3]
        what = "Ex1, dry-wet-snowy-wet-dry" if ex == "ex1" else "Ex2, dry"
        paths.append(
            plot_example(
                out / f"ch12-abs_{ex}{suffix}.png", runs, summ, prefix, f"ch12-abs {what}, {j}"
            )
        )
    if "ex2" in runs:
        paths.append(plot_jerk(out / "ch12-abs_jerk.png", runs))
    paths.append(plot_ratios(out / "ch12-abs_ratios.png", summ))
    paths.append(plot_mu(out / "ch12-abs_mu.png"))
    return paths
