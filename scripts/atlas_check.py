"""Issue #16's acceptance check: a refined stability map against the dense one.

ch6-duffing C6, 10 s, window [5, 10] s, ``A`` in logspace[-4, 0], ``K`` in negated
logspace[1, 4]: the dense 65 x 33 sweep against the one refined from 17 x 9 with
``levels = 2`` (the same finest grid).  Prints the share of points whose class agrees, the
refined map's computed fraction and both sweeps' timings; exit code 1 if agreement < 98 % or
computed fraction > 40 %.

    python scripts/atlas_check.py [--out DIR] [--horizon 10] [--window-start 5]
                                  [--base 17 9] [--levels 2]

``--horizon 20 --base 33 17 --levels 3`` is the cost at the atlas configs' 257 x 129.

Runs both sweeps in this process, one after the other (about 3 x 10^7 cycles in all).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import xarray as xr

from rfpt_jax import sweep
from rfpt_jax.compile_cache import enable_compilation_cache
from rfpt_jax.sweep.refine import agreement


def config(nx: int, ny: int, horizon: float, start: float, levels: int | None) -> dict:
    src = {
        "experiment": "ch6-duffing",
        "controller": "C6",
        "horizon": horizon,
        "window": [start, horizon],
        "grid": {
            "rfpt.A": {"logspace": [-4, 0, nx]},
            "rfpt.K": {"logspace": [1, 4, ny], "negate": True},
        },
    }
    if levels is not None:
        src["refine"] = {"levels": levels}
    return src


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="atlas-check", help="directory for both sweeps")
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--window-start", type=float, default=5.0)
    ap.add_argument("--base", type=int, nargs=2, default=(17, 9))
    ap.add_argument("--levels", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=1024)
    args = ap.parse_args()
    sweep.use_all_cpu_cores()  # before JAX's backend starts (the first jax.devices())
    enable_compilation_cache()
    out = Path(args.out)
    (bx, by), L = args.base, args.levels
    nx, ny = (bx - 1) * 2**L + 1, (by - 1) * 2**L + 1
    times = {}
    stores = {}
    for name, src in (
        ("dense", config(nx, ny, args.horizon, args.window_start, None)),
        ("refined", config(bx, by, args.horizon, args.window_start, L)),
    ):
        cfg = sweep.parse_config(src)
        t0 = time.perf_counter()
        plan = sweep.run_sweep(cfg, out / name, chunk=args.chunk, devices=jax.devices(), force=True)
        times[name] = time.perf_counter() - t0
        stores[name] = xr.open_zarr(plan.store).load()
    dense, refined = stores["dense"], stores["refined"]
    agree = agreement(refined.stability.values, dense.stability.values)
    frac = float(refined.attrs["computed_fraction"])
    classes = {
        c: int((dense.stability.values == c).sum())
        for c in sorted(set(dense.stability.values.ravel()))
    }
    print(
        f"grid {nx} x {ny} (refined from {bx} x {by}, levels = {L}), horizon {args.horizon:g} s,"
        f" window [{args.window_start:g}, {args.horizon:g}] s"
    )
    print(f"dense classes: {json.dumps(classes)}")
    print(
        f"agreement: {agree:.4f} "
        f"({int(round(agree * dense.stability.size))} of {dense.stability.size})"
    )
    print(f"computed fraction: {frac:.4f}")
    print(f"wall time: dense {times['dense']:.1f} s, refined {times['refined']:.1f} s")
    print(f"timings dense: {dense.attrs.get('timings')}")
    print(f"timings refined: {refined.attrs.get('timings')}")
    return 0 if agree >= 0.98 and frac <= 0.40 else 1


if __name__ == "__main__":
    sys.exit(main())
