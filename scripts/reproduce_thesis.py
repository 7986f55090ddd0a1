"""Full-length reproductions of every registered thesis experiment (not run in CI).

    python scripts/reproduce_thesis.py [--out runs] [EXPERIMENT ...]

Each experiment is run exactly as ``rfpt run EXPERIMENT --out OUT/EXPERIMENT`` (thesis
horizons, e.g. 50 s for ch6-duffing) and its claims are printed from ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rfpt_jax.cli import main as rfpt_main
from rfpt_jax.experiments import names


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs")
    ap.add_argument("experiments", nargs="*", default=names())
    args = ap.parse_args()
    failed = 0
    for name in args.experiments:
        out = Path(args.out) / name
        code = rfpt_main(["run", name, "--out", str(out)])
        if code:
            return code
        summary = json.loads((out / "summary.json").read_text())
        for c in summary["claims"]:
            failed += not c["holds"]
            print(f"[{'holds' if c['holds'] else 'MISS '}] {name}: {c['claim']}: {c['measured']}")
    print(f"{failed} claim(s) did not reproduce")
    return 0


if __name__ == "__main__":
    sys.exit(main())
