"""``rfpt run plants-gallery``: uncontrolled runs of the chaotic plants, Figs. 3.1-3.9.

Writes ``fhn.png`` (Figs. 3.1-3.3: the master's phase portrait; tracking error ``x1 - y1`` and
slave response against master response for both initial states), ``chua.png`` (Figs.
3.5-3.7: the master's attractor, ``vC2~'`` against ``vC2'``, the error ``vC2 - vC2~``) and
``duffing.png`` (Figs. 3.8-3.9: both motions, the errors ``e1, e2``).  Every run is the
ordinary closed loop with a controller that applies no control (``u = 0``).  The experiment has
no controllers: its figures come from its ``extend`` hook; ``--horizon`` sets the FHN and
Duffing horizons (default 50 s) and twice that for Chua.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax import plotting
from rfpt_jax.controllers import ControlInfo, Controller
from rfpt_jax.experiments.base import Experiment, Settings
from rfpt_jax.loop import FixedStep, simulate
from rfpt_jax.plants import chua, duffing, fhn


def no_control(n_inputs: int) -> Controller:
    def init(params, meas):
        return None

    def update(state, meas, params, dt):
        return ControlInfo(u=jnp.zeros(n_inputs), r_d=meas.r_obs, r=meas.r_obs), state

    return Controller(init, update)


def free_run(plant, params, x0, dt, horizon, substeps=2):
    p = jax.tree.map(lambda v: jnp.asarray(v, dtype=float), {"plant": dict(params)})
    n = int(round(horizon / dt))
    res = jax.jit(
        lambda p: simulate(
            plant,
            no_control(len(plant.input_names)),
            p,
            jnp.asarray(x0, dtype=float),
            dt_cycle=dt,
            n_cycles=n,
            error_fn=lambda t, x, p: x[:1],
            integrator=FixedStep(substeps=substeps),
        )
    )(p)
    tr = res.trajectory
    return np.asarray(tr.t), np.asarray(tr.states), p["plant"]


def fhn_figure(path: Path, horizon: float = 50.0) -> None:
    plant = fhn.FitzHughNagumo()
    fig, ax = plotting.subplots(2, 3, figsize=(15, 8.5))
    for row, init in enumerate((fhn.INITIAL_STATE, fhn.INITIAL_STATE_NOISE)):
        x0 = [init[k] for k in plant.state_names]
        t, x, p = free_run(plant, fhn.TRUE_PARAMS, x0, 2e-3, horizon)
        sig = jax.vmap(lambda tt, xx, p=p: plant.signals(tt, xx, p))(jnp.asarray(t), jnp.asarray(x))
        ydd = jax.vmap(lambda tt, xx, p=p: plant.response(tt, xx, jnp.zeros(1), p))(
            jnp.asarray(t), jnp.asarray(x)
        )
        label = ", ".join(f"{k} = {init[k]:g}" for k in ("x1", "x2", "y1", "y2"))
        ax[row, 0].plot(x[:, 0], x[:, 1], lw=0.5)
        ax[row, 0].set(xlabel="x1", ylabel="x2", title=f"master phase space (Fig. 3.1)\n{label}")
        ax[row, 1].plot(t, x[:, 0] - x[:, 2], lw=0.5)
        ax[row, 1].set(xlabel="t [s]", ylabel="x1 - y1", title="tracking error without control")
        ax[row, 2].plot(np.asarray(sig[:, 2]), np.asarray(ydd[:, 0]), ".", ms=0.7, alpha=0.4)
        lim = np.nanmax(np.abs(np.asarray(sig[:, 2])))
        ax[row, 2].plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
        ax[row, 2].set(
            xlabel="master x1''", ylabel="slave y1''", title="response tracking (ideal: the line)"
        )
    for a in ax.flat:
        a.grid(alpha=0.3)
        a.locator_params(axis="x", nbins=6)
    fig.suptitle("FitzHugh-Nagumo neurons (3.2) without control: Figs. 3.1-3.3", fontsize=12)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def chua_figure(path: Path, horizon: float = 100.0) -> None:
    plant = chua.MatsumotoChua()
    x0 = [chua.INITIAL_STATE[k] for k in plant.state_names]
    t, x, p = free_run(plant, chua.TRUE_PARAMS, x0, 1e-2, horizon, substeps=8)
    f = np.asarray(
        jax.vmap(lambda xx: plant.vector_field(0.0, xx, jnp.zeros(1), p))(jnp.asarray(x))
    )
    fig = plotting.figure(figsize=(15, 4.8))
    a = fig.add_subplot(1, 3, 1, projection="3d")
    a.plot(x[:, 1], x[:, 2], x[:, 0], lw=0.4)
    a.set(xlabel="vC1", ylabel="vC2", zlabel="iL", title="master attractor (Fig. 3.5)")
    b = fig.add_subplot(1, 3, 2)
    b.plot(f[:, 2], f[:, 5], ".", ms=0.8, alpha=0.4)
    lim = np.max(np.abs(f[:, 2]))
    b.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
    b.set(xlabel="master vC2'", ylabel="slave vC2~'", title="response tracking (Fig. 3.6)")
    c = fig.add_subplot(1, 3, 3)
    c.plot(t, x[:, 2] - x[:, 5], lw=0.6)
    c.set(xlabel="t [s]", ylabel="vC2 - vC2~", title="tracking error without control (Fig. 3.7)")
    for ax in (b, c):
        ax.grid(alpha=0.3)
    fig.suptitle("Matsumoto-Chua circuits (3.3)-(3.5) without control", fontsize=12)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def duffing_figure(path: Path, horizon: float = 50.0) -> None:
    plant = duffing.Duffing()
    x0 = [duffing.INITIAL_STATE[k] for k in plant.state_names]
    t, x, _ = free_run(plant, duffing.TRUE_PARAMS, x0, 1e-3, horizon)
    fig, ax = plotting.subplots(2, 2, figsize=(13, 8))
    ax[0, 0].plot(x[:, 0], x[:, 1], lw=0.4)
    ax[0, 0].set(xlabel="x1", ylabel="x2", title="master motion (Fig. 3.8, upper)")
    ax[1, 0].plot(x[:, 2], x[:, 3], lw=0.4, color="C1")
    ax[1, 0].set(xlabel="y1", ylabel="y2", title="slave motion (Fig. 3.8, lower)")
    ax[0, 1].plot(t, x[:, 0] - x[:, 2], lw=0.5)
    ax[0, 1].set(xlabel="t [s]", ylabel="e1 = x1 - y1", title="Fig. 3.9, upper")
    ax[1, 1].plot(t, x[:, 1] - x[:, 3], lw=0.5)
    ax[1, 1].set(xlabel="t [s]", ylabel="e2 = x2 - y2", title="Fig. 3.9, lower")
    for a in ax.flat:
        a.grid(alpha=0.3)
    fig.suptitle("Duffing systems (3.6)-(3.7) without control", fontsize=12)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plotting.close(fig)


def write_gallery(
    out_dir: Path, summary: dict[str, Any], params: Mapping[str, Any], settings: Settings
) -> None:
    """The ``extend`` hook: the three figures, listed in ``summary["figures"]``."""
    h = settings.horizon
    jobs = (("fhn", fhn_figure, h), ("chua", chua_figure, 2 * h), ("duffing", duffing_figure, h))
    for name, fn, horizon in jobs:
        fn(Path(out_dir) / f"{name}.png", horizon)
    summary["figures"] = [f"{name}.png" for name, _, _ in jobs]


def _initial_state(params):
    return jnp.asarray([duffing.INITIAL_STATE[k] for k in ("x1", "x2", "y1", "y2")])


EXPERIMENT = Experiment(
    name="plants-gallery",
    description="Uncontrolled FitzHugh-Nagumo, Matsumoto-Chua and Duffing pairs (Figs. 3.1-3.9)",
    plant=duffing.Duffing(),
    params={},
    settings=Settings(dt_cycle=1e-3, horizon=50.0, window_start=0.0),
    controllers={},
    initial_state=_initial_state,
    error_fn=lambda t, x, p: x[:1],
    error_names=("e1",),
    figures=(),
    extend=write_gallery,
)
