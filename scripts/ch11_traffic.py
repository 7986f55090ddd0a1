"""Full reproduction of thesis ch. 11 (freeway emission control), not run in CI.

    python scripts/ch11_traffic.py [--out runs/ch11-traffic] [--quick]

``rfpt run ch11-traffic --out OUT`` with the experiment's ``extend`` hook widened: the generic
run (Ex1, 100.8 s, C1/C2 with exact and approximate parameters) and, through
:func:`rfpt_jax.experiments.ch11_traffic.extend_outputs`, the stationary map on the
``q0 x r2`` grid with residuals and eigenvalues, the fits and their errors, the inverse, the
(11.28) check, the full case matrix (Ex1/Ex2 x exact/approximate x 100.8 s/10 s x C1/C2), the
claims and the ch. 11 figures -- plus, unlike plain ``rfpt run``, the RFPT ``A`` sweep and the
other reading of ch. 11.2, all in one pass into the same ``summary.json`` and directory.

``--quick`` skips the ``A`` sweep and the other reading (then it equals ``rfpt run``).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path

from rfpt_jax.cli import main as rfpt_main
from rfpt_jax.experiments import ch11_traffic as ch
from rfpt_jax.experiments import register


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/ch11-traffic")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    t0 = time.perf_counter()
    full = functools.partial(ch.extend_outputs, sweep=not args.quick, plant_scaled=not args.quick)
    register(dataclasses.replace(ch.EXPERIMENT, extend=full), replace=True)
    code = rfpt_main(["run", "ch11-traffic", "--out", str(out)])
    if code:
        return code
    summary = json.loads((out / "summary.json").read_text())
    st = summary["stability"]
    print(
        f"stationary map: max residual {summary['stationary']['max_residual']:.2e}, "
        f"all physical {summary['stationary']['all_physical']}, "
        f"max Re(lambda) {st['max_real_eig_per_h']:.3f} /h at {st['at']}"
    )
    missing = summary["jacobian_11_28"]["marked_in_11_27_but_not_given_in_11_28"]
    print(f"(11.28) leaves out: {', '.join(m['entry'] for m in missing)}")
    for name, c in summary["cases"].items():
        d = c.get("dense", c["sampled"])
        print(
            f"  {name:24s} rms {d['rms']:.3e}  mean {d['mean']:+.3e}  "
            f"one sign {d['share_one_sign']:.2f}  r2 mean {c['ramp_flow']['mean']:.0f}"
        )
    failed = 0
    for c in summary["case_claims"]:
        failed += not c["holds"]
        print(f"[{'holds' if c['holds'] else 'MISS '}] {c['claim']}: {c['measured']}")
    for c in summary["observations"]:
        print(f"[note ] {c['claim']}: {c['measured']}")
    print(f"{failed} claim(s) did not reproduce; {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
