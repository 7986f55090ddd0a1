"""The heavier readings of the thesis's open choices, for the claims ledger's ``--readings``.

    python scripts/readings.py --out DIR [READING ...]

Writes ``DIR/readings.json``: one entry per (reading, claim) with the claim's index in its
experiment and its text (``claim_text``, what the ledger matches when present), the measured
value and whether the claim holds under that reading; then
``python scripts/reproduce_thesis.py --out L --readings DIR/readings.json`` lists them among
each claim's ``readings_tried``.  The readings run here:

* ``scilab-integrator`` (ch5-fhn, ch5-fhn-noise): the thesis ran Scilab's adaptive solver with
  atol 1e-2 and rtol 1e-3 (its numbers include that integrator's error); here
  :class:`rfpt_jax.loop.Adaptive` (Tsit5, the same tolerances, one solve per cycle);
* ``noise-sigma-sweep`` (ch5-fhn-noise): ``sweeps/ch5-fhn-noise-sigma.toml`` through
  :func:`rfpt_jax.run_sweep`, C2 over the open noise amplitude sigma; the claims that compare
  the noise and filter cases by RMS or peak (#1, #5, #6) at each sigma, one reading per sigma
  (``noise-sigma-sweep-1e-06`` is the default's point: it must give the default's numbers);
* ``error-at-sampling-instants`` (ch11-traffic): the case claims (C1's sign share, C2's bias,
  the x10 ratios) on the error at the sampling instants instead of every integrator substep;
* ``road-x1.2`` (ch11-traffic): Ex2's case claims with the simulated road x1.2 and the
  controller's model the printed parameters (a partial reading: shown, not counted);
* ``ode45-tolerance`` (ch6-duffing): adaptive integration at the tolerance ch. 6.2 ties the
  error to, 1e-3;
* ch. 9's FLC universes and the response G1 sees
  (``rfpt_jax.experiments.ch9_flc_pendulum.SCRIPT_READINGS``), each a
  full 100 s run of every case.

Every entry carries its claim's ``rule``; the ledger decides each stored value again by the
claim's current rule and refuses an entry whose rule differs (run this script again after
changing a claim's rule).  Every reading measures every claim of its experiment (a full
matrix); one that measures only some (the sigma sweep, ``road-x1.2``) is shown, never counted.
``DIR/readings.partial.json`` holds what is done so far while it runs.

Naming readings runs only those; a declared reading of any experiment (``EXPERIMENT:READING``,
``Experiment.readings``) can be named too, to run it ahead of the ledger, which then does not
run it again.

``DIR`` is a guarded output directory, as every ``rfpt`` command's (:mod:`rfpt_jax.outputs`):
refused when empty, the current directory or one of its parents, or the home directory, and
when it exists holding files this script did not write (no readings marker) unless
``--force`` is given; an earlier output of this script is replaced whole.  It is built in a
temporary sibling (its runs in ``runs/``) and renamed into place at the end, so a failed or
interrupted run leaves ``DIR`` as it was.  Bad input exits with one line and code 2 before
anything runs or is created; Ctrl-C with one line and code 130.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import xarray as xr

import rfpt_jax.experiments.ch11_traffic as traffic
from rfpt_jax import run_sweep
from rfpt_jax.compile_cache import enable_compilation_cache
from rfpt_jax.config import ConfigError
from rfpt_jax.experiments import Reading, get, names
from rfpt_jax.experiments.base import (
    ControllerRun,
    Experiment,
    case_settings,
    controller_metrics,
    nest,
    planned_runs,
    run_params,
    summary,
)
from rfpt_jax.experiments.ch9_flc_pendulum import SCRIPT_READINGS
from rfpt_jax.experiments.ledger import reading_sets
from rfpt_jax.experiments.runner import RunError, run_experiment
from rfpt_jax.loop import Adaptive, simulate
from rfpt_jax.outputs import OutputError, atomic_directory, check_target, write_json
from rfpt_jax.params import as_arrays

SCILAB = Adaptive(rtol=1e-3, atol=1e-2)
#: ch. 6's MATLAB ode45 at "The tolerance is set organically in every case (10^{-3})" (ode45's
#: default relative tolerance is 1e-3 too)
ODE45 = Adaptive(rtol=1e-3, atol=1e-3)
ROOT = Path(__file__).resolve().parents[1]
SIGMA_SWEEP = ROOT / "sweeps" / "ch5-fhn-noise-sigma.toml"


def _entries(
    name: str, reading: str, description: str, claims: list[dict], texts: list[str] | None = None
) -> list[dict]:
    """Readings-file entries: each claim of ``claims`` at its index in ``texts`` (default:
    ``name``'s ``Experiment.claims``; a default run's ``summary["claims"]`` where an ``extend``
    step adds claims)."""
    texts = [c.claim for c in get(name).claims] if texts is None else texts
    return [
        {
            "experiment": name,
            "claim": texts.index(c["claim"]),
            "claim_text": c["claim"],
            "reading": reading,
            "description": description,
            "measured": c["measured"],
            "holds": c["holds"],
            "rule": c["rule"],
        }
        | ({"nonfinite": c["nonfinite"]} if c.get("nonfinite") else {})
        for c in claims
        if c["claim"] in texts
    ]


def adaptive_claims(exp: Experiment, integrator: Adaptive = SCILAB) -> list[dict]:
    """``exp``'s claims with every run integrated by ``integrator`` instead of fixed steps."""
    runs = {}
    for ctrl, case in planned_runs(exp):
        s = case_settings(exp, exp.settings, case)
        p = as_arrays(run_params(exp, exp.params, case))
        controller = exp.controllers[ctrl]()

        def run(p, controller=controller, s=s):
            return simulate(
                exp.plant, controller, p, exp.initial_state(p), dt_cycle=s.dt_cycle,
                n_cycles=s.n_cycles, error_fn=exp.error_fn, integrator=integrator, window=s.window,
                save_every=s.save_every,
            )  # fmt: skip

        result = jax.block_until_ready(jax.jit(run)(p))
        runs[(ctrl, case)] = ControllerRun(result, controller_metrics(exp, result, s), 0.0, 0.0)
    return summary(exp, nest(exp, runs), exp.settings)["claims"]


def scilab(name: str) -> Callable[[Path], list[dict]]:
    def go(out: Path) -> list[dict]:
        return _entries(
            name,
            "scilab-integrator",
            "Scilab-like adaptive integration (Tsit5, atol 1e-2, rtol 1e-3) instead of fixed "
            'steps (the text: "The Integrator absolute tolerance parameter is set to 0.01, and '
            'the Integrator relative tolerance is 0.001.")',
            adaptive_claims(get(name)),
        )

    return go


def ode45_tolerance(out: Path) -> list[dict]:
    """ch6-duffing with every run integrated adaptively at ch. 6.2's tolerance 1e-3."""
    return _entries(
        "ch6-duffing",
        "ode45-tolerance",
        "adaptive integration (Tsit5, atol = rtol = 1e-3, one solve per 1 ms cycle) instead of "
        'fixed steps (the text: "The tracking error is strongly related to the integrator '
        "absolute tolerance. The tolerance is set organically in every case (10^{-3}) to be "
        'able to compare them.")',
        adaptive_claims(get("ch6-duffing"), ODE45),
    )


def variant(name: str, reading: Reading) -> Callable[[Path], list[dict]]:
    """A declared reading of ``name`` (overrides, settings or a variant experiment), run as the
    ledger would run it; its claims are indexed by ``name``'s ``Experiment.claims`` for a
    variant experiment and by the run's own claims (an ``extend`` step's included) otherwise."""

    def go(out: Path) -> list[dict]:
        summ = run_experiment(
            reading.experiment or name, sets=reading_sets(reading),
            out=out / f"{name}@{reading.name}", trajectories=False, log=None,
        )  # fmt: skip
        texts = None if reading.experiment else [c["claim"] for c in summ["claims"]]
        return _entries(name, reading.name, reading.text, summ["claims"], texts)

    return go


def sigma_sweep(out: Path) -> list[dict]:
    """ch5-fhn-noise's claims #1, #5, #6 at each sigma of :data:`SIGMA_SWEEP`."""
    plan = run_sweep(SIGMA_SWEEP, out / "ch5-fhn-noise-sigma")
    ds = xr.open_zarr(plan.store)

    def at(var, sigma, noise, beta):
        v = ds[var].sel({"sensing.noise_std": sigma, "sensing.noise": noise, "sensing.beta": beta})
        return float(v) if not bool(ds["diverged"].sel(
            {"sensing.noise_std": sigma, "sensing.noise": noise, "sensing.beta": beta}
        )) else float("inf")  # fmt: skip

    claims = get("ch5-fhn-noise").claims  # each claim's own rule decides (they read v only)
    entries = []
    for sigma in ds["sensing.noise_std"].values:
        sigma = float(sigma)
        r_none, r_f2, r_f1 = (at("rms_e1", sigma, 1.0, b) for b in (0.0, 0.5, 0.9))
        values = {
            1: at("max_abs_e1", sigma, 1.0, 0.0) / at("max_abs_e1", sigma, 0.0, 0.0),
            5: r_f1 / min(r_none, r_f2),
            6: r_f1 / r_f2,
        }
        for k, v in values.items():
            entries.append(
                {
                    "experiment": "ch5-fhn-noise",
                    "claim": k,
                    "reading": f"noise-sigma-sweep-{sigma:.0e}",
                    "description": f"sensor noise sigma = {sigma:.0e} (sigma sweep; three "
                    "claims only, shown but not counted)",
                    "measured": v if math.isfinite(v) else None,
                    "holds": bool(claims[k].holds(v)),
                    "rule": claims[k].rule,
                }
                | ({"nonfinite": str(v)} if not math.isfinite(v) else {})
            )
    return entries


def traffic_sampled(out: Path) -> list[dict]:
    """ch. 11.2's case claims with the error taken at the sampling instants (what a loop
    detector read once per cycle reports) instead of at every integrator substep."""
    summ = run_experiment("ch11-traffic", out=out / "ch11-traffic", trajectories=False, log=None)
    texts = [c["claim"] for c in summ["claims"]]
    sampled = {c["claim"]: c for c in traffic.case_claims(summ["cases"], key="sampled")}
    # the other claims (the stationary map, the four-run summary) do not depend on where the
    # error is sampled: the default run's, so that the reading measures every claim
    claims = [sampled.get(c["claim"], c) for c in summ["claims"]]
    return _entries(
        "ch11-traffic",
        "error-at-sampling-instants",
        "the error's sign share, bias and RMS at the sampling instants instead of every substep "
        '(the text: "E_f can be measured easily by cheap and simple inductive loop detectors '
        '(see e.g. [115, 116]).")',
        claims,
        texts,
    )


def traffic_road_scaled(out: Path) -> list[dict]:
    """ch. 11.2's Ex2 case claims with the simulated road x1.2 and the controller's model the
    printed parameters, E_f^d = 1.2e7 +- 1e6 (Ex2 only: a partial reading)."""
    summ = run_experiment(
        "ch11-traffic", out=out / "ch11-traffic-road", trajectories=False, force=True, log=None
    )
    texts = [c["claim"] for c in summ["claims"]]
    scaled = [c for c in traffic.ALL_CASES if traffic.entry(c).example == 2]
    recs = traffic.run_cases(traffic.PLANT_SCALED_PARAMS, scaled)
    claims = [c for c in traffic.case_claims(recs) if c.get("thesis_claim") is not False]
    return _entries(
        "ch11-traffic",
        "road-x1.2",
        "the simulated road x1.2 and the controller's model the printed parameters, E_f^d = "
        "1.2e7 +- 1e6, Ex2 only (the text: \"The not enumerated parameters' values are also "
        'increased by 20%.")',
        claims,
        texts,
    )


#: the readings run when none is named (each experiment's declared readings can be named too,
#: ``EXPERIMENT:READING``, to run them ahead of the ledger)
READINGS: dict[str, Callable[[Path], list[dict]]] = {
    "ch11-traffic:error-at-sampling-instants": traffic_sampled,
    "ch11-traffic:road-x1.2": traffic_road_scaled,
    "ch6-duffing:ode45-tolerance": ode45_tolerance,
    "ch5-fhn-noise:noise-sigma-sweep": sigma_sweep,
    "ch5-fhn:scilab-integrator": scilab("ch5-fhn"),
    "ch5-fhn-noise:scilab-integrator": scilab("ch5-fhn-noise"),
    **{f"ch9-flc-pendulum:{r.name}": variant("ch9-flc-pendulum", r) for r in SCRIPT_READINGS},
}


def declared() -> dict[str, Callable[[Path], list[dict]]]:
    """Every registered experiment's declared readings, as ``EXPERIMENT:READING``."""
    return {f"{n}:{r.name}": variant(n, r) for n in names() for r in get(n).readings}


#: the marker command of this script's output directory (:func:`rfpt_jax.outputs.write_marker`)
COMMAND = "readings"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument(
        "--force", action="store_true", help="replace an --out that holds files of its own"
    )
    ap.add_argument("readings", nargs="*", help=f"any of: {', '.join(READINGS)}")
    args = ap.parse_args(argv)
    known = READINGS | declared()
    unknown = [r for r in args.readings if r not in known]
    entries: list[dict[str, Any]] = []
    times: dict[str, float] = {}
    try:
        if unknown:
            raise OutputError(f"unknown reading {', '.join(unknown)}; known: {', '.join(known)}")
        out = check_target(args.out, COMMAND, force=args.force)
        enable_compilation_cache()  # as ``rfpt run`` ($RFPT_JAX_CACHE_DIR=off: never)
        with atomic_directory(out, COMMAND, force=args.force) as tmp:
            for key in args.readings or READINGS:
                t0 = time.perf_counter()
                try:
                    got = known[key](tmp / "runs")
                except RunError as e:
                    raise RunError(f"{key}: {e}") from None
                times[key] = time.perf_counter() - t0
                print(f"{key}: {len(got)} claims in {times[key]:.0f} s")
                for g in got:
                    print(
                        f"  [{'holds' if g['holds'] else 'MISS '}] #{g['claim']}: {g['measured']}"
                    )
                entries += got
            write_json(tmp / "readings.json", entries)
            write_json(tmp / "times.json", times)
    except (OutputError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f"{e.filename!r}: " if e.filename is not None else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130
    print(f"wrote {out / 'readings.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
