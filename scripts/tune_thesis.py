"""Run the ready tune configs at full length and print one table.

``sweeps/tune-ch6-duffing.toml`` (G2's A, K, Lambda), ``sweeps/tune-ch8-vdp-zeta.toml`` and
``sweeps/tune-ch7-double-pendulum-zeta.toml`` (ζ schedule against the sign rule of ch. 7.1),
``sweeps/tune-ch10-nn-weights.toml`` (the network's weights over two scenarios),
each into ``runs/tune-<name>/``; then the objective (initial, heuristic, tuned), the window RMS
of the primary error, the time and memory of one gradient.  Writes ``runs/tune_thesis.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rfpt_jax import cli

CONFIGS = (
    "tune-ch6-duffing",
    "tune-ch8-vdp-zeta",
    "tune-ch7-double-pendulum-zeta",
    "tune-ch10-nn-weights",
)


def row(out: Path) -> dict:
    d = json.loads((out / "tuned.json").read_text())
    scenario = next(iter(d["tracking_rms"]["final"]))  # the first scenario
    primary = next(iter(d["tracking_rms"]["final"][scenario]))
    return {
        "objective_initial": d["objective_initial"],
        "objective_heuristic": d.get("objective_heuristic"),
        "objective_final": d["objective_final"],
        f"{scenario}/{primary}": {k: v[scenario][primary] for k, v in d["tracking_rms"].items()},
        "gradient_s": d["cost"]["gradient_s"],
        "gradient_over_forward": d["cost"]["gradient_over_forward"],
        "gradient_temp_bytes": d["cost"]["gradient_temp_bytes"],
        "step_s": d["timing_s"]["step"],
        "total_s": d["timing_s"]["total"],
        "starts": [(s["status"], s["objective_final"]) for s in d["starts"]],
    }


def main(names: tuple[str, ...] = CONFIGS) -> None:
    """Tune ``names``; the table covers every config whose ``runs/<name>/tuned.json`` exists."""
    for name in names:
        code = cli.main(["tune", f"sweeps/{name}.toml", "--out", str(Path("runs") / name)])
        if code:
            sys.exit(code)
    rows = {n: row(Path("runs") / n) for n in CONFIGS if (Path("runs") / n / "tuned.json").exists()}
    Path("runs/tune_thesis.json").write_text(json.dumps(rows, indent=2))
    print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main(tuple(sys.argv[1:]) or CONFIGS)
