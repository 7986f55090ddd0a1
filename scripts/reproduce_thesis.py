"""The thesis claims ledger: every registered experiment at thesis horizons, with its readings.

    python scripts/reproduce_thesis.py --out DIR [--force] [--docs docs/claims.md]
        [--readings docs/readings.json ...] [--before docs/claims-before.json] [EXPERIMENT ...]

Each experiment runs as ``rfpt run EXPERIMENT`` would (its defaults, then each of its
``Experiment.readings``) into ``DIR/runs/``; ``DIR/claims.json`` gets one record per claim
(``experiment``, ``claim``, ``kind``, ``quote``, ``source``, ``rule``, ``rule_reason``,
``measured``, ``holds``, ``verdict``, ``reading``, ``readings_tried`` with every reading's
value, and for ``conflicting_reading`` the claims it breaks; see
:mod:`rfpt_jax.experiments.ledger`) and ``DIR/ledger.json`` the headline numbers
(``thesis_claims``, ``thesis_hold_default``, ``thesis_hold_best_reading``, ``checks``), the
counts, wall and CPU times (``times_s``, ``cpu_s``: per experiment with its readings; JAX's
persistent compilation cache is used as ``rfpt run`` uses it, :mod:`rfpt_jax.compile_cache`);
``--docs PATH`` also writes the generated markdown there and, for the whole ledger, the
generated claims section of each chapter note beside it that carries the section's markers
(nothing is written outside ``DIR`` unless asked; the repository's ``docs/claims.md`` is
``--docs docs/claims.md``; ``--docs -``, as before, writes none).
``--readings`` feeds in the heavier readings of ``scripts/readings.py`` (default: the
repository's ``docs/readings.json``, their last run; ``none`` for none); ``--before`` is a
per-claim list of an earlier ledger (default ``docs/claims-before.json``, today's main before
the readings; its counts are shown beside today's); ``--from DIR0/claims.json`` renders an
earlier run's records again (into another ``--out`` and ``--docs``) without running anything.
Naming experiments limits the ledger to them.

``DIR`` is a guarded output directory, as every ``rfpt`` command's (:mod:`rfpt_jax.outputs`):
it is refused when it is empty, the current directory or one of its parents, the home
directory, or holds an input file (a ``--readings``, ``--before`` or ``--from`` file), and when
it exists holding files the ledger did not write (no ledger marker) unless ``--force`` is
given; an earlier ledger output is replaced whole.  The ledger is built in a temporary sibling
and renamed into place at the end, so an interrupted or failed ledger leaves ``DIR`` as it was.
Every input (experiments, every readings file entry and its types, ``--before``, ``--from``,
``--docs``, ``DIR``) is checked before anything runs or is created; bad input exits with one
line and code 2, Ctrl-C with one line and code 130.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from rfpt_jax.compile_cache import enable_compilation_cache
from rfpt_jax.experiments import names
from rfpt_jax.experiments.ledger import (
    LedgerError,
    counts,
    headline,
    headline_line,
    load_readings,
    reading_changes,
    render_markdown,
    run_ledger,
    update_chapter_docs,
)
from rfpt_jax.experiments.runner import RunError
from rfpt_jax.outputs import OutputError, atomic_directory, atomic_file, check_target, write_json

#: the repository's docs/: the generated ledger, the readings run ahead, the earlier ledger
DOCS = Path(__file__).resolve().parent.parent / "docs"


#: the marker command of a ledger output directory (:func:`rfpt_jax.outputs.write_marker`)
COMMAND = "ledger"


def docs_target(docs: str, inputs: list[Path]) -> Path:
    """``--docs PATH`` checked before anything runs: a file (not a directory, not one of the
    ledger's input files) in an existing, writable directory.  Creates nothing."""
    if not docs.strip():
        raise LedgerError("--docs: empty path; name the markdown file to write")
    p = Path(docs).expanduser().absolute()
    if p.is_dir():
        raise LedgerError(f"--docs {docs!r} is a directory; name the markdown file to write")
    if any(p.resolve() == i.expanduser().absolute().resolve() for i in inputs):
        raise LedgerError(f"--docs {docs!r} is one of the ledger's input files")
    if not p.parent.is_dir():
        raise LedgerError(f"--docs {docs!r}: no directory {str(p.parent)!r}")
    if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise LedgerError(f"--docs {docs!r}: not writable")
    return p


def before_counts(path: Path) -> dict[str, int]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise LedgerError(f"--before {path}: not a readable JSON file ({e})") from None
    return data["counts"] if isinstance(data, dict) and "counts" in data else counts(data)


def earlier(path: Path) -> tuple[list[dict], dict[str, float], float]:
    """The records of an earlier run (its ``claims.json``), with its times if its
    ``ledger.json`` is beside it."""
    try:
        records = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise LedgerError(f"--from {path}: not a readable JSON file ({e})") from None
    if not isinstance(records, list) or not all(
        isinstance(r, dict) and "verdict" in r for r in records
    ):
        raise LedgerError(f"--from {path}: not a claims.json (a list of ledger records)")
    try:
        meta = json.loads((path.parent / "ledger.json").read_text())
    except (OSError, ValueError):
        meta = {}
    return (
        records,
        meta.get("times_s") or {},
        float(meta.get("total_s") or 0.0),
        meta.get("cpu_s") or {},
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="directory for claims.json and the runs")
    ap.add_argument(
        "--force", action="store_true", help="replace an --out that holds files of its own"
    )
    ap.add_argument(
        "--docs",
        default=None,
        help=f"also write the markdown table to this file (the repository's: {DOCS / 'claims.md'})",
    )
    ap.add_argument(
        "--readings",
        action="append",
        default=None,
        help="a readings.json of scripts/readings.py (repeatable; default "
        f"{DOCS / 'readings.json'}; 'none' for none)",
    )
    ap.add_argument(
        "--before",
        default=str(DOCS / "claims-before.json"),
        help="an earlier ledger's per-claim list ('none' for none; default: %(default)s)",
    )
    ap.add_argument(
        "--from",
        dest="from_",
        default=None,
        help="render an earlier run's claims.json again instead of running",
    )
    ap.add_argument("experiments", nargs="*")
    args = ap.parse_args(argv)
    try:
        known = names()
        unknown = [e for e in args.experiments if e not in known]
        if unknown:
            raise LedgerError(
                f"unknown experiment {', '.join(map(repr, unknown))}; known: {', '.join(known)}"
            )
        chosen = args.experiments or known
        readings = [str(DOCS / "readings.json")] if args.readings is None else args.readings
        readings = [r for r in readings if r != "none"]
        inputs = [Path(r) for r in readings]
        inputs += [Path(a) for a in (args.from_,) if a]
        inputs += [Path(args.before)] if args.before != "none" else []
        fed = [r for path in readings for r in load_readings(path, known)]
        before = before_counts(Path(args.before)) if args.before != "none" else None
        earlier_run = earlier(Path(args.from_)) if args.from_ else None
        docs = docs_target(args.docs, inputs) if args.docs not in (None, "-") else None
        out = check_target(args.out, COMMAND, force=args.force, protect=inputs)
        with atomic_directory(out, COMMAND, force=args.force, protect=inputs) as tmp:
            t0, c0 = time.perf_counter(), time.process_time()
            cpu: dict[str, float] = {}
            if earlier_run is not None:
                records, times, total, cpu = earlier_run
            else:
                # as ``rfpt run``: a computation compiled before (an earlier ledger, or the
                # same controller in another reading's variant experiment) is loaded, not
                # compiled again ($RFPT_JAX_CACHE_DIR=off: never)
                enable_compilation_cache()
                records, times = run_ledger(chosen, tmp, fed, cpu=cpu)
                total = time.perf_counter() - t0
            total_cpu = sum(cpu.values()) if earlier_run else time.process_time() - c0
            write_json(tmp / "claims.json", records)
            h = headline(records)
            write_json(
                tmp / "ledger.json",
                {
                    **{
                        k: h[k]
                        for k in (
                            "thesis_claims",
                            "thesis_hold_default",
                            "thesis_hold_best_reading",
                            "checks",
                        )
                    },  # fmt: skip
                    "headline": h,
                    "counts": counts(records),
                    "before": before,
                    "times_s": times,
                    "total_s": total,
                    "cpu_s": cpu,
                    "total_cpu_s": total_cpu,
                    "most_changed": reading_changes(records)[:5],
                },
            )
        if docs is not None:
            with atomic_file(docs) as t:
                t.write_text(render_markdown(records, before, times, cpu))
            if not args.experiments:  # the whole ledger: the chapters' notes beside it agree
                update_chapter_docs(records, docs.parent)
    except (LedgerError, RunError, OutputError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f"{e.filename!r}: " if e.filename is not None else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130
    print(headline_line(h).strip("*"))
    print(f"{len(records)} claims in {total:.0f} s ({total_cpu:.0f} s CPU): {counts(records)}")
    print(f"wrote {out / 'claims.json'}" + ("" if docs is None else f" and {docs}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
