"""Memory and cost of one gradient through the closed loop, with and without checkpointing.

For ch6-duffing C6 (G2's A, K, Lambda) at several horizons: XLA's temporary memory of the
compiled gradient (``memory_analysis().temp_size_in_bytes``) and the wall time of one gradient
relative to one forward run of the same objective, for ``checkpoint = 0`` (reverse mode stores
every cycle) and the default ``ceil(sqrt(n))`` segments.  Also one multi-scenario row (8
initial states in one gradient).  Writes ``runs/bench_gradient.json``.

    python scripts/bench_gradient.py [--quick]
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from rfpt_jax import tune  # noqa: E402

BASE = {
    "experiment": "ch6-duffing",
    "controller": "C6",
    "params": {
        "rfpt.A": {"init": 1e-2, "bounds": [1e-4, 5e-2]},
        "rfpt.K": {"init": -100.0, "bounds": [-1e4, -10.0]},
        "kinematic.Lambda": {"init": 5.0, "bounds": [1.0, 30.0]},
    },
}


def row(horizon: float, checkpoint: int | None, scenarios: int = 1) -> dict:
    src = BASE | {"horizon": horizon, "window": [0.0, horizon]}
    if scenarios > 1:
        src["scenarios"] = [
            {"name": f"y1={2 + 0.25 * k}", "set": {"initial_state.y1": 2 + 0.25 * k}}
            for k in range(scenarios)
        ]
    cfg = tune.parse_config(src)
    if checkpoint is not None:
        cfg = dataclasses.replace(cfg, checkpoint=checkpoint)
    c = tune.gradient_cost(tune.build_problem(cfg))
    print(
        f"horizon {horizon:6.1f} s  n {c['n_cycles']:6d}  scenarios {scenarios}  "
        f"checkpoint {c['checkpoint_cycles']:4d}  gradient temp {c['gradient_temp_bytes']:>10} B"
        f"  forward {c['forward_s']:.4f} s  gradient {c['gradient_s']:.4f} s  "
        f"ratio {c['gradient_over_forward']:.1f}",
        flush=True,
    )
    return {"horizon": horizon, **c}


def main(quick: bool = False) -> None:
    horizons = (1.0, 4.0) if quick else (1.0, 4.0, 16.0, 50.0)
    rows = []
    for h in horizons:
        rows.append(row(h, 0))
        rows.append(row(h, None))
    rows.append(row(horizons[-1], None, scenarios=8))
    out = Path("runs/bench_gradient.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv[1:])
