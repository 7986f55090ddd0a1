"""Run the three ready tune configs at full length and print one table.

``sweeps/tune-ch6-duffing.toml`` (G2's A, K, Lambda), ``sweeps/tune-ch8-vdp-zeta.toml`` and
``sweeps/tune-ch7-double-pendulum-zeta.toml`` (ζ schedule against the sign rule of ch. 7.1),
each into ``runs/tune-<name>/``; then the objective (initial, heuristic, tuned), the window RMS
of the primary error, the time and memory of one gradient.  Writes ``runs/tune_thesis.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rfpt_jax import cli

CONFIGS = ("tune-ch6-duffing", "tune-ch8-vdp-zeta", "tune-ch7-double-pendulum-zeta")


def main(names: tuple[str, ...] = CONFIGS) -> None:
    rows = {}
    for name in names:
        out = Path("runs") / name
        code = cli.main(["tune", f"sweeps/{name}.toml", "--out", str(out)])
        if code:
            sys.exit(code)
        d = json.loads((out / "tuned.json").read_text())
        primary = next(iter(d["tracking_rms"]["final"]["base"]))
        rms = {k: v["base"][primary] for k, v in d["tracking_rms"].items()}
        rows[name] = {
            "objective_initial": d["objective_initial"],
            "objective_heuristic": d.get("objective_heuristic"),
            "objective_final": d["objective_final"],
            primary: rms,
            "gradient_s": d["cost"]["gradient_s"],
            "gradient_over_forward": d["cost"]["gradient_over_forward"],
            "gradient_temp_bytes": d["cost"]["gradient_temp_bytes"],
            "step_s": d["timing_s"]["step"],
            "total_s": d["timing_s"]["total"],
        }
    Path("runs/tune_thesis.json").write_text(json.dumps(rows, indent=2))
    print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main(tuple(sys.argv[1:]) or CONFIGS)
