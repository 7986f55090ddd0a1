"""Run the ch. 6 readings (``rfpt_jax.experiments.ch6_duffing.READINGS``) on the claims they
bear on and print a table: claim, default measured, each reading's measured value.

    python scripts/ch6_readings.py [--horizon 50] [--json OUT.json]

Each reading runs the controllers its claims need, with the experiment's settings (50 s,
window [5 s, 50 s]) unless ``--horizon`` shortens it; a reading with ``experiment`` runs that
variant, one with ``overrides`` the default experiment with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys

from rfpt_jax.experiments import base, get
from rfpt_jax.params import set_path

EXP_NAME = "ch6-duffing"


def _needed(claim: str) -> set[str]:
    return set(re.findall(r"C\d", claim))


def measure(exp, params, settings, claim_ids) -> dict[int, tuple[float, bool]]:
    names = set().union(*(_needed(exp.claims[i].claim) for i in claim_ids))
    runs = {n: base.simulate_controller(exp, n, params, settings) for n in sorted(names)}
    metrics = {n: r.metrics for n, r in runs.items()}
    out = {}
    for i in claim_ids:
        c = exp.claims[i]
        v = float(c.measure(metrics))
        out[i] = (v, bool(c.holds(v, metrics)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    exp = get(EXP_NAME)
    settings = exp.settings
    if a.horizon is not None:
        settings = dataclasses.replace(settings, horizon=a.horizon)
    bearing = sorted({i for r in exp.readings for i in (r.claims or range(len(exp.claims)))})
    default = measure(exp, exp.params, settings, bearing)
    rows = []
    for r in exp.readings:
        variant = get(r.experiment) if r.experiment else exp
        params = exp.params
        for path, v in r.overrides.items():
            params = set_path(params, path, v)
        ids = r.claims or tuple(range(len(exp.claims)))
        got = measure(variant, params, settings, ids)
        for i in ids:
            rows.append((i, r.name, *default[i], *got[i]))
            print(
                f"[{i}] {exp.claims[i].claim}\n    default {default[i][0]:.4g} "
                f"({'holds' if default[i][1] else 'fails'})  {r.name}: {got[i][0]:.4g} "
                f"({'holds' if got[i][1] else 'fails'})",
                flush=True,
            )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(
                [
                    {
                        "claim": exp.claims[i].claim,
                        "reading": n,
                        "default": d,
                        "default_holds": dh,
                        "measured": m,
                        "holds": mh,
                    }
                    for i, n, d, dh, m, mh in rows
                ],
                f,
                indent=1,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
