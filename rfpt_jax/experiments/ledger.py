"""The thesis claims ledger: every claim of every experiment, with a verdict and the readings tried.

The ledger is the experiments' own analysis (not engine): :func:`run_ledger` runs each
experiment as ``rfpt run`` does (its default reading), then each of its
:class:`~rfpt_jax.experiments.base.Reading` s, and :func:`claim_record` decides a verdict per
claim:

* ``reproduces``: the claim holds under the experiment's defaults;
* ``reproduces_after_misprint``: it holds under the defaults, and its evaluation goes through a
  documented correction of a misprinted equation (:data:`MISPRINTS`; the claim's
  ``Claim.misprint`` or the whole experiment's, :data:`EXPERIMENT_MISPRINTS`);
* ``reproduces_under_reading``: it misses under the defaults and holds under some reading;
  the ledger *reports* that reading, it does not adopt it as the default;
* ``does_not_reproduce``: it holds under no reading tried.  Such a record must list at least
  one reading tried with its number (:class:`LedgerError` otherwise).  A miss that no declared
  or fed reading bears on gets the fallback reading of :func:`fallback_reading` (a finer
  integration), so the ledger always has a number to show for it.

Claims are numbered by their order in a default run's ``summary.json`` (which is
``Experiment.claims`` first, then the claims an ``extend`` step adds: ch. 11's case matrix,
ch. 12's stops); ``Reading.claims`` indexes that list.  A reading's claims are matched to the
default's by their text (a variant experiment repeats the claims it bears on).

A reading whose value comes from a heavier script (``scripts/readings.py``: sweeps over an open
numeric parameter, or a declared reading run ahead of the ledger to keep it within its time
budget) is fed in as a *readings file* (:func:`load_readings`), a JSON list of
``{"experiment", "claim" (index), "reading", "description", "measured", "holds"}`` (and
``claim_text``, matched instead of the index when present), every type checked before anything
runs; a declared reading that the file already holds is not run again.

:func:`render_markdown` writes the table of ``docs/claims.md``, grouped by chapter, with the
misprints and one sentence per claim that does not reproduce.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rfpt_jax.experiments.base import Experiment, Reading
from rfpt_jax.experiments.registry import ExperimentError, get
from rfpt_jax.experiments.runner import run_experiment
from rfpt_jax.experiments.wording import rule_holds, table_markdown

VERDICTS: tuple[str, ...] = (
    "reproduces",
    "reproduces_after_misprint",
    "reproduces_under_reading",
    "conflicting_reading",
    "does_not_reproduce",
)

#: the claim kinds (:class:`~rfpt_jax.experiments.base.Claim`): the thesis's and the checks
KINDS: tuple[str, ...] = ("thesis", "check")

#: the reading name of an experiment's own defaults
DEFAULT = "default"


class LedgerError(ValueError):
    """A ledger that cannot be built as asked (the message is one line)."""


@dataclass(frozen=True)
class Misprint:
    """A misprinted equation of the thesis and the correction the code uses."""

    key: str
    experiments: tuple[str, ...]
    printed: str
    used: str


#: the misprints found while reproducing the thesis (see the chapters' docs and docs/plants.md)
MISPRINTS: tuple[Misprint, ...] = (
    Misprint(
        "(3.1)",
        ("ch5-fhn", "ch5-fhn-noise"),
        "the master neuron's drive as `-I` ((3.2) writes `+I`)",
        "`+I` of (3.2)",
    ),
    Misprint(
        "(3.11)-(3.12)",
        ("ch9-flc-pendulum", "ch10-nn-pendulum"),
        "the cart-pendulum accelerations with the gravity terms' sign flipped (they make "
        "theta = 0 stable)",
        "the accelerations solved from (3.9)-(3.10) (docs/plants.md; tested to 1e-12)",
    ),
    Misprint(
        "(6.6)",
        ("ch6-duffing",),
        "the slave's own `y2'` as the feed-forward term",
        "the master's acceleration `x2'`, as in ch. 5",
    ),
    Misprint(
        "ch. 7.1 / 7.3",
        ("ch7-double-pendulum",),
        "`A_i = 10^(-i Delta)` in 7.1 against `A_i = 10^(-8 + i sigma)` in the run of 7.3",
        "each experiment's own numbers (`10^(-8 + i sigma)` for ch. 7)",
    ),
    Misprint(
        "ch. 8.2",
        ("ch8-vdp",),
        "'zeta = 1, and zeta = 1' (one of the two is the width sigma)",
        "`sigma = 1`, initial `zeta = 1`",
    ),
    Misprint(
        "(11.8)",
        ("ch11-traffic",),
        "`rho5 = rho3 - ...` (leaves v4' != 0 in (3.23), up to 4.0e3 km/h^2)",
        "`rho5 = rho3 + ...`, solved from (3.23) with v4' = 0",
    ),
    Misprint(
        "(11.28)",
        ("ch11-traffic",),
        "`tau^2 L_rs` in A51, A52, A61, A62, A63, A73, `epsilon` for delta in A62, A66, and no "
        "formula for A26, A72, A74, A77",
        "`tau 2 L_rs` as in (3.20)-(3.22), delta, and the missing entries from the JAX Jacobian",
    ),
    Misprint(
        "(11.9), (11.19)",
        ("ch11-traffic",),
        "`(rho1 kappa)` for `(rho1 + kappa)`; `-(v1 e_rho1 - rho1 e_v1)` for `+`",
        "the forms (3.16)-(3.23) imply",
    ),
)

#: misprints every claim of an experiment is evaluated through (the plant's or the control
#: law's equations); a claim may name further ones in ``Claim.misprint``
EXPERIMENT_MISPRINTS: dict[str, tuple[str, ...]] = {
    "ch5-fhn": ("(3.1)",),
    "ch5-fhn-noise": ("(3.1)",),
    "ch6-duffing": ("(6.6)",),
    "ch9-flc-pendulum": ("(3.11)-(3.12)",),
    "ch10-nn-pendulum": ("(3.11)-(3.12)",),
}

_MISPRINT_KEYS = {m.key for m in MISPRINTS}


def _finite(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _tried(r: Mapping[str, Any]) -> dict[str, Any]:
    out = {
        "reading": str(r["reading"]),
        "description": str(r.get("description", "")),
        "measured": _finite(r.get("measured")),
        "holds": bool(r["holds"]),
        "identical": bool(r.get("identical", False)),
        "partial": bool(r.get("partial", False)),
        "breaks": [int(j) for j in r.get("breaks", ())],
    }
    if r.get("nonfinite"):
        out["nonfinite"] = str(r["nonfinite"])
    return out


def claim_record(
    experiment: str,
    index: int,
    claim: str,
    measured: float | None,
    holds: bool,
    tried: Sequence[Mapping[str, Any]] = (),
    *,
    misprints: Sequence[str] = (),
    miss: str = "",
    meta: Mapping[str, Any] | None = None,
    texts: Sequence[str] = (),
) -> dict[str, Any]:
    """One ledger record: the verdict of claim ``index`` of ``experiment``.

    ``measured``/``holds`` are the default reading's; ``tried`` the other readings, each
    ``{"reading", "description", "measured", "holds"}`` with optionally ``identical`` (every
    value the default's: not counted as tried), ``partial`` (the reading measured only some
    of the experiment's claims: shown, never a verdict) and ``breaks`` (the indices of the
    experiment's default holds the reading turns into misses).  ``meta`` is the claim's
    source and rule (:meth:`~rfpt_jax.experiments.base.Claim.meta`), ``texts`` the
    experiment's claim texts (to name the claims a reading breaks).

    The verdict: ``reproduces`` (or ``reproduces_after_misprint``) where the default holds;
    else ``reproduces_under_reading`` under the first counted reading that makes it hold and
    breaks no default hold; else ``conflicting_reading`` where counted readings make it hold
    but each breaks another claim (the record names those of the first); else
    ``does_not_reproduce``.  The record's ``measured``, ``holds`` and ``reading`` are the
    deciding reading's (``default_measured``/``default_holds`` keep the default's).

    Raises :class:`LedgerError` for a claim that does not reproduce with no reading tried, or
    for an unknown misprint.
    """
    unknown = [k for k in misprints if k not in _MISPRINT_KEYS]
    if unknown:
        raise LedgerError(f"{experiment} claim {index}: unknown misprint {', '.join(unknown)}")
    readings = [_tried(r) for r in tried]
    record: dict[str, Any] = {
        "experiment": experiment,
        "index": index,
        "claim": claim,
        **{k: v for k, v in (meta or {}).items()},
        "measured": _finite(measured),
        "holds": bool(holds),
        "reading": DEFAULT,
        "default_measured": _finite(measured),
        "default_holds": bool(holds),
        "misprints": list(misprints),
        "readings_tried": readings,
    }
    record.setdefault("kind", "thesis")
    if holds:
        record["verdict"] = "reproduces_after_misprint" if misprints else "reproduces"
        return record
    counted = [r for r in readings if not r["identical"] and not r["partial"]]
    held = [r for r in counted if r["holds"]]
    coherent = [r for r in held if not r["breaks"]]
    if coherent:
        record.update(
            verdict="reproduces_under_reading",
            measured=coherent[0]["measured"],
            holds=True,
            reading=coherent[0]["reading"],
        )
        return record
    if held:
        first = held[0]
        record.update(
            verdict="conflicting_reading",
            measured=first["measured"],
            holds=False,
            reading=first["reading"],
            breaks=[
                {"index": j, "claim": texts[j] if j < len(texts) else ""} for j in first["breaks"]
            ],
        )
        record["explanation"] = miss
        return record
    if not readings:
        raise LedgerError(
            f"{experiment} claim {index} ({claim[:60]}...) does not reproduce and no reading "
            "was tried: declare a Reading for it"
        )
    record["verdict"] = "does_not_reproduce"
    record["explanation"] = miss
    return record


def _annotations(exp: Experiment | None, name: str, claim: str, extra: Mapping[str, Any]):
    """The misprints and the miss sentence of a claim (its ``Claim`` or its summary entry)."""
    misprints = list(EXPERIMENT_MISPRINTS.get(name, ()))
    miss = str(extra.get("miss", ""))
    extra_misprint = extra.get("misprint", "")
    if exp is not None:
        for c in exp.claims:
            if c.claim == claim:
                extra_misprint = extra_misprint or c.misprint
                miss = miss or c.miss
    for k in filter(None, str(extra_misprint).split(";")):
        if k.strip() not in misprints:
            misprints.append(k.strip())
    return misprints, miss


def _is_claim(entry: Mapping[str, Any], index: int, text: str) -> bool:
    """Whether a readings-file entry is about claim ``index`` (by its ``claim_text`` when it has
    one: a reading's run may leave out a claim whose cases did not finish, shifting indices)."""
    if "claim_text" in entry:
        return entry["claim_text"] == text
    return int(entry["claim"]) == index


_META_KEYS = ("kind", "quote", "source", "rule", "rule_reason", "words", "stated")


def _decide(rule: str, measured: Any, nonfinite: str | None = None) -> bool:
    """A stored value decided again by its claim's rule (``nonfinite`` names an infinite or
    NaN value stored as ``None``)."""
    v = float(nonfinite) if measured is None and nonfinite else measured
    return rule_holds(rule, v)


def _same(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)


def reading_matrix(
    name: str,
    default: Sequence[Mapping[str, Any]],
    readings: Mapping[str, tuple[Reading, Sequence[Mapping[str, Any]]]] = {},
    fed: Sequence[Mapping[str, Any]] = (),
) -> dict[str, dict[str, Any]]:
    """Every claim of the experiment under every reading: ``{reading: {"description",
    "values": {index: {"measured", "nonfinite", "holds"}}, "partial", "identical",
    "breaks"}}``.  Every ``holds`` is the claim's own rule applied to the stored value (a fed
    value is decided again; a fed entry whose ``rule`` is not the claim's is refused)."""
    rules = [str(c.get("rule", "")) for c in default]
    matrix: dict[str, dict[str, Any]] = {}

    def put(rname, description, i, r):
        row = matrix.setdefault(rname, {"description": description, "values": {}})
        nonfinite = r.get("nonfinite")
        holds = _decide(rules[i], r["measured"], nonfinite) if rules[i] else bool(r["holds"])
        row["values"][i] = {"measured": _finite(r["measured"]), "nonfinite": nonfinite,
                            "holds": holds}  # fmt: skip

    for rname, (reading, claims) in readings.items():
        by_text = {r["claim"]: r for r in claims}
        for i, c in enumerate(default):
            r = by_text.get(c["claim"])
            if r is not None:
                put(rname, reading.text, i, r)
    for r in fed:
        if r["experiment"] != name:
            continue
        hits = [i for i, c in enumerate(default) if _is_claim(r, i, c["claim"])]
        for i in hits:
            if rules[i] and r.get("rule") != rules[i]:
                raise LedgerError(
                    f"readings file: {name} claim {i} under {r['reading']}: its rule "
                    f"{r.get('rule')!r} is not the claim's {rules[i]!r} (run "
                    "scripts/readings.py again)"
                )
            put(r["reading"], str(r.get("description", "")), i, r)
    base = {i: c for i, c in enumerate(default)}
    for row in matrix.values():
        vals = row["values"]
        row["partial"] = len(vals) < len(default)
        row["identical"] = all(
            _same(v["measured"], base[i]["measured"])
            and (v["nonfinite"] or None) == (base[i].get("nonfinite") or None)
            for i, v in vals.items()
        )
        row["breaks"] = [i for i, v in vals.items() if base[i]["holds"] and v["holds"] is False]
    return matrix


def experiment_records(
    name: str,
    default: Sequence[Mapping[str, Any]],
    readings: Mapping[str, tuple[Reading, Sequence[Mapping[str, Any]]]] = {},
    fed: Sequence[Mapping[str, Any]] = (),
    exp: Experiment | None = None,
) -> list[dict[str, Any]]:
    """The records of one experiment from its default run's ``summary["claims"]`` (``default``),
    each reading's claims (``{reading name: (Reading, claims)}``) and readings fed from a file
    (``fed``: entries with this experiment's name).  Every claim is measured under every
    reading (:func:`reading_matrix`); the default's ``holds`` is its rule's too."""
    default = [
        dict(c) | ({"holds": _decide(c["rule"], c["measured"], c.get("nonfinite"))} if
                   c.get("rule") else {})
        for c in default
    ]  # fmt: skip
    matrix = reading_matrix(name, default, readings, fed)
    texts = [c["claim"] for c in default]
    records = []
    for i, c in enumerate(default):
        tried = [
            {
                "reading": rname,
                "description": row["description"],
                "measured": row["values"][i]["measured"],
                "nonfinite": row["values"][i]["nonfinite"],
                "holds": bool(row["values"][i]["holds"]),
                "identical": row["identical"],
                "partial": row["partial"],
                "breaks": [j for j in row["breaks"] if j != i],
            }
            for rname, row in matrix.items()
            if i in row["values"]
        ]
        misprints, miss = _annotations(exp, name, c["claim"], c)
        records.append(
            claim_record(
                name,
                i,
                c["claim"],
                c["measured"],
                c["holds"],
                tried,
                misprints=misprints,
                miss=miss,
                meta={k: c[k] for k in _META_KEYS if k in c},
                texts=texts,
            )  # fmt: skip
        )
    return records


def best_reading(records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per experiment, the single reading (the default included) under which the most thesis
    claims hold: ``{experiment: {"reading", "thesis_holds", "thesis_claims",
    "default_holds"}}``.  Only readings that measured every claim compete (a partial one
    cannot be a coherent variant of the whole experiment), and one whose values are all the
    default's is the default."""
    out: dict[str, dict[str, Any]] = {}
    by_exp: dict[str, list[Mapping[str, Any]]] = {}
    for r in records:
        by_exp.setdefault(r["experiment"], []).append(r)
    for name, recs in by_exp.items():
        thesis = [r for r in recs if r.get("kind", "thesis") == "thesis"]
        default = sum(bool(r["default_holds"]) for r in thesis)
        scores: dict[str, int] = {}
        for r in thesis:
            for t in r["readings_tried"]:
                if t["partial"] or t["identical"]:
                    continue
                scores[t["reading"]] = scores.get(t["reading"], 0) + bool(t["holds"])
        best, n = DEFAULT, default
        for rname, k in scores.items():
            if k > n:
                best, n = rname, k
        out[name] = {
            "reading": best,
            "thesis_holds": n,
            "thesis_claims": len(thesis),
            "default_holds": default,
        }
    return out


def headline(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The ledger's headline numbers, thesis claims and checks apart (``ledger.json``)."""
    thesis = [r for r in records if r.get("kind", "thesis") == "thesis"]
    checks = [r for r in records if r.get("kind") == "check"]
    c = Counter(r["verdict"] for r in thesis)
    best = best_reading(records)
    return {
        "thesis_claims": len(thesis),
        "thesis_hold_default": c["reproduces"] + c["reproduces_after_misprint"],
        "thesis_hold_after_misprint": c["reproduces_after_misprint"],
        "thesis_hold_best_reading": sum(b["thesis_holds"] for b in best.values()),
        "thesis_under_reading": c["reproduces_under_reading"],
        "thesis_conflicting_reading": c["conflicting_reading"],
        "thesis_do_not_reproduce": c["does_not_reproduce"] + c["conflicting_reading"],
        "checks": len(checks),
        "checks_hold_default": sum(bool(r["default_holds"]) for r in checks),
        "best_reading": best,
    }


def headline_line(h: Mapping[str, Any]) -> str:
    """The first line of ``docs/claims.md`` (the README quotes it)."""
    return (
        f"**{h['thesis_claims']} thesis claims: {h['thesis_hold_default']} hold under the "
        f"defaults ({h['thesis_hold_after_misprint']} of them through a corrected misprint), "
        f"{h['thesis_hold_best_reading']} under the one reading per experiment that holds the "
        f"most, {h['thesis_do_not_reproduce']} do not reproduce under the defaults or any "
        f"coherent reading.  {h['checks']} checks of the project's own (not counted): "
        f"{h['checks_hold_default']} hold.**"
    )


#: a readings-file entry's keys: the JSON types each may hold and how to name them
READING_FIELDS: dict[str, tuple[tuple[type, ...], str]] = {
    "experiment": ((str,), "a string"),
    "claim": ((int,), "an integer index >= 0"),
    "reading": ((str,), "a non-empty string"),
    "measured": ((float, int, type(None)), "a number or null"),
    "holds": ((bool,), "true or false"),
}
#: optional keys of an entry, as :data:`READING_FIELDS`
READING_OPTIONAL: dict[str, tuple[tuple[type, ...], str]] = {
    "description": ((str,), "a string"),
    "claim_text": ((str,), "a string"),
}


def load_readings(path: str | Path, known: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """A readings file (``scripts/readings.py``'s ``readings.json``), checked completely before
    anything runs: a JSON list of objects, each with every key of :data:`READING_FIELDS` of its
    type (``measured`` a number or ``null``, ``claim`` an index >= 0, ``holds`` a boolean), the
    optional keys of :data:`READING_OPTIONAL` of theirs, and, where ``known`` is given, an
    experiment of ``known``.  Raises :class:`LedgerError` with one line naming the entry."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise LedgerError(f"--readings {p}: no such file") from None
    except (OSError, ValueError) as e:
        raise LedgerError(f"--readings {p}: not a readable JSON file ({e})") from None
    if not isinstance(data, list):
        raise LedgerError(f"--readings {p}: expected a JSON list of readings")
    known = None if known is None else set(known)
    need = tuple(READING_FIELDS)
    for k, r in enumerate(data):
        if not isinstance(r, dict) or any(n not in r for n in need):
            raise LedgerError(f"--readings {p}: entry {k} lacks one of {', '.join(need)}")
        for key, (types, what) in {**READING_FIELDS, **READING_OPTIONAL}.items():
            v = r.get(key, "")
            bad = not isinstance(v, types) or (isinstance(v, bool) and bool not in types)
            if key in r and (
                bad or (key == "claim" and v < 0) or (key == "reading" and not v.strip())
            ):
                shown = repr(v) if len(repr(v)) <= 40 else repr(v)[:37] + "..."
                raise LedgerError(f"--readings {p}: entry {k}: {key!r} is {shown}; expected {what}")
        if known is not None and r["experiment"] not in known:
            raise LedgerError(f"--readings {p}: entry {k}: unknown experiment {r['experiment']!r}")
    return data


# ------------------------------------------------------------------------------ running


def reading_sets(reading: Reading) -> list[str]:
    """The reading's overrides and settings as ``rfpt run --set`` assignments."""
    sets = [f"{k}={float(v)!r}" for k, v in reading.overrides.items()]
    return sets + [f"sim.{k}={float(v)!r}" for k, v in reading.settings.items()]


#: how many times finer the fallback reading integrates (:func:`fallback_reading`)
FALLBACK_SUBSTEPS = 4


def fallback_reading(
    exp: Experiment,
    default: Sequence[Mapping[str, Any]],
    fed: Sequence[Mapping[str, Any]],
    name: str,
) -> Reading | None:
    """The reading run for the misses no declared or fed reading bears on, ``None`` if none.

    It integrates ``FALLBACK_SUBSTEPS`` times finer (the thesis's integrators and tolerances
    differ from the fixed steps here): a miss that is an integration artefact holds under it.
    It is no substitute for a reading of the claim's own open choices; ``docs/claims.md``
    names it like any other reading.
    """
    covered = {i for r in exp.readings for i in (r.claims or range(len(default)))}
    covered |= {
        i
        for r in fed
        if r["experiment"] == name
        for i, c in enumerate(default)
        if _is_claim(r, i, c["claim"])
    }
    bare = tuple(i for i, c in enumerate(default) if not c["holds"] and i not in covered)
    if not bare:
        return None
    substeps = FALLBACK_SUBSTEPS * exp.settings.substeps
    return Reading(
        f"substeps-x{FALLBACK_SUBSTEPS}",
        f"{substeps} fixed Tsit5 substeps per cycle instead of {exp.settings.substeps} "
        "(the ledger's fallback for a miss no reading of its own bears on)",
        settings={"substeps": substeps},
        claims=bare,
    )


def run_ledger(
    names: Sequence[str],
    out: Path,
    fed: Sequence[Mapping[str, Any]] = (),
    log: Callable[[str], None] = print,
    cpu: dict[str, float] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Run every experiment of ``names`` and its readings into ``out/runs``; return the records
    and the wall time in seconds per experiment (readings included); ``cpu``, when given, gets
    the process's CPU seconds per experiment (every thread's: what a loaded machine does not
    distort).  ``out`` is a fresh directory (``scripts/reproduce_thesis.py`` gives its guarded
    temporary): a run directory already there is refused, never replaced."""
    records: list[dict[str, Any]] = []
    times: dict[str, float] = {}
    loaded = {}
    for name in names:  # a broken plugin is skipped before anything runs, in one line
        try:
            loaded[name] = get(name)
        except ExperimentError as e:
            log(f"skipped {name}: {e}")
    for name, exp in loaded.items():
        t0, c0 = time.perf_counter(), time.process_time()
        summ = run_experiment(
            name, out=out / "runs" / name, trajectories=False, force=False, log=None
        )
        readings = {}
        given = {r["reading"] for r in fed if r["experiment"] == name}
        todo = [r for r in exp.readings if r.name not in given]  # fed: not run again
        fallback = fallback_reading(exp, summ["claims"], fed, name)
        if fallback is not None:
            todo.append(fallback)
        for r in todo:
            rs = run_experiment(
                r.experiment or name,
                sets=reading_sets(r),
                out=out / "runs" / f"{name}@{r.name}",
                trajectories=False,
                force=False,
                log=None,
            )
            readings[r.name] = (r, rs["claims"])
        recs = experiment_records(name, summ["claims"], readings, fed, exp)
        times[name] = time.perf_counter() - t0
        if cpu is not None:
            cpu[name] = time.process_time() - c0
        for rec in recs:
            log(f"[{rec['verdict']}] {name} #{rec['index']}: {rec['claim'][:70]}")
        log(
            f"{name}: {len(recs)} claims, {len(exp.readings)} readings, {times[name]:.1f} s"
            + (f" ({cpu[name]:.1f} s CPU)" if cpu is not None else "")
        )
        records += recs
    return records, times


def counts(records: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    """The number of records per verdict (every verdict, zeros included)."""
    c = Counter(r["verdict"] for r in records)
    return {v: c.get(v, 0) for v in VERDICTS}


def reading_changes(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (experiment, reading): how many claims it turns from a miss into a hold (``made_hold``)
    or from a hold into a miss (``made_miss``), and the largest change of a measured value in
    decades (``max_decades``, over the claims where both numbers are finite and non-zero).
    Sorted by ``made_hold + made_miss``, then ``max_decades``, largest first."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for r in records:
        d = r["default_measured"]
        for t in r["readings_tried"]:
            key = (r["experiment"], t["reading"])
            row = out.setdefault(
                key,
                {"experiment": key[0], "reading": key[1], "made_hold": 0, "made_miss": 0,
                 "max_decades": 0.0, "claims": 0},
            )  # fmt: skip
            row["claims"] += 1
            row["made_hold"] += bool(t["holds"] and not r["default_holds"])
            row["made_miss"] += bool(r["default_holds"] and not t["holds"])
            m = t["measured"]
            if d and m:  # finite (None otherwise) and non-zero
                row["max_decades"] = max(row["max_decades"], abs(math.log10(abs(m) / abs(d))))
    return sorted(
        out.values(),
        key=lambda x: (x["made_hold"] + x["made_miss"], x["max_decades"]),
        reverse=True,
    )


# ------------------------------------------------------------------------------ markdown


def chapter_of(name: str) -> str:
    """``"ch11-traffic"`` -> ``"Chapter 11"``; other names are their own group."""
    head = name.split("-")[0]
    return f"Chapter {head[2:]}" if head.startswith("ch") and head[2:].isdigit() else name


def _num(v: float | None) -> str:
    return "n/a (not finite: diverged or no samples)" if v is None else f"{v:.4g}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _tried_cell(t: Mapping[str, Any]) -> str:
    if t.get("nonfinite") and t["measured"] is None:
        value = t["nonfinite"]
    else:
        value = _num(t["measured"])
    flags = []
    if t["identical"]:
        flags.append("= default, not counted")
    if t["partial"]:
        flags.append("partial, not counted")
    if t["breaks"]:
        flags.append("breaks " + ", ".join(f"#{j}" for j in t["breaks"]))
    tail = f"; {'; '.join(flags)}" if flags else ""
    return f"{t['reading']}: {value} ({'holds' if t['holds'] else 'misses'}{tail})"


def render_markdown(
    records: Sequence[Mapping[str, Any]],
    before: Mapping[str, int] | None = None,
    times: Mapping[str, float] | None = None,
    cpu: Mapping[str, float] | None = None,
) -> str:
    """``docs/claims.md``: the headline, the wording table, counts, the best reading per
    experiment, the misprints, and one table per chapter (with each experiment's wall
    ``times`` and ``cpu`` seconds, readings included, where given)."""
    h = headline(records)
    thesis = [r for r in records if r.get("kind", "thesis") == "thesis"]
    checks = [r for r in records if r.get("kind") == "check"]
    now_t, now_c = counts(thesis), counts(checks)
    lines = [
        headline_line(h),
        "",
        "# Thesis claims ledger",
        "",
        "Generated by `python scripts/reproduce_thesis.py --out DIR --docs docs/claims.md` "
        "(`rfpt_jax.experiments.ledger`); do not edit by hand.",
        "",
        "Every claim is a **thesis** claim (a statement of the thesis, quoted verbatim with "
        "its chapter, section or figure) or a **check** (the project's own, reported apart and "
        "never counted in the reproduction numbers).  A claim holds when its measured value "
        "satisfies its rule; a thesis claim's rule comes from its words through the table "
        "below, the same way in every chapter, and the measured value (a ratio where the words "
        "compare) is shown beside it so that a reader can judge.",
        "",
        "Verdicts: **reproduces** (holds under the experiment's defaults); **reproduces after "
        "misprint** (holds under the defaults, evaluated through a documented correction of a "
        "misprinted equation, listed below); **reproduces under reading** (misses under the "
        "defaults, holds under a named reading of an open choice that keeps every default hold "
        "of the experiment: the reading is *reported, not adopted*); **conflicting reading** "
        "(holds only under readings that break another claim of the same experiment: the row "
        "names them); **does not reproduce** (holds under no reading tried).  Every reading "
        "measures every claim of its experiment (the rows show the full matrix); a reading "
        "whose values are all the default's is shown but not counted as tried, nor is one "
        "that measured only some claims (partial).  A miss no reading of its own bears on is "
        f"run once more with {FALLBACK_SUBSTEPS}x finer integration "
        f"(`substeps-x{FALLBACK_SUBSTEPS}`).",
        "",
        "## Headline",
        "",
        "| | thesis claims | checks |",
        "|---|---|---|",
        f"| claims | {h['thesis_claims']} | {h['checks']} |",
        f"| hold under the defaults | {h['thesis_hold_default']} | {h['checks_hold_default']} |",
        f"| of them after a misprint correction | {h['thesis_hold_after_misprint']} | "
        f"{now_c['reproduces_after_misprint']} |",
        f"| hold under one coherent reading per experiment (the best) | "
        f"{h['thesis_hold_best_reading']} | - |",
        f"| hold under a coherent reading (claim by claim) | {now_t['reproduces_under_reading']} "
        f"| {now_c['reproduces_under_reading']} |",
        f"| hold only under a conflicting reading | {now_t['conflicting_reading']} | "
        f"{now_c['conflicting_reading']} |",
        f"| do not reproduce | {now_t['does_not_reproduce']} | {now_c['does_not_reproduce']} |",
        "",
        "## From the thesis's words to a rule",
        "",
        "A stated number is that number within a factor 4/3 either way; where the words are "
        "vague the rule is the strictest they still allow.",
        "",
        *table_markdown(),
        "",
        "## The best reading per experiment",
        "",
        "| experiment | reading | thesis claims holding | of | under the defaults |",
        "|---|---|---|---|---|",
    ]
    for name, b in h["best_reading"].items():
        lines.append(
            f"| {name} | {b['reading']} | {b['thesis_holds']} | {b['thesis_claims']} | "
            f"{b['default_holds']} |"
        )
    lines.append("")
    if before:
        lines += [
            "## Before",
            "",
            "| verdict | before (all claims, no kinds) | now: thesis | now: checks |",
            "|---|---|---|---|",
        ]
        for v in VERDICTS:
            lines.append(f"| {v} | {before.get(v, 0)} | {now_t[v]} | {now_c[v]} |")
        lines += [
            f"| total | {sum(before.values())} | {len(thesis)} | {len(checks)} |",
            "",
            "*Before*: the ledger before the readings existed, with no claim kinds and the "
            "thresholds of then.",
            "",
        ]
    changes = reading_changes(records)[:5]
    if changes:
        lines += [
            "## The readings that changed the most",
            "",
            "| experiment | reading | misses made holds | holds made misses | largest change "
            "(decades) |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {c['experiment']} | {c['reading']} | {c['made_hold']} | {c['made_miss']} | "
            f"{c['max_decades']:.2f} |"
            for c in changes
        ]
        lines.append("")
    lines += [
        "## Misprints",
        "",
        "| equation | experiments | printed | used |",
        "|---|---|---|---|",
    ]
    for m in MISPRINTS:
        lines.append(
            f"| {m.key} | {', '.join(m.experiments)} | {_cell(m.printed)} | {_cell(m.used)} |"
        )
    lines.append("")
    by_chapter: dict[str, dict[str, list[Mapping[str, Any]]]] = {}
    for r in records:
        by_chapter.setdefault(chapter_of(r["experiment"]), {}).setdefault(
            r["experiment"], []
        ).append(r)
    for chapter, exps in by_chapter.items():
        lines += [f"## {chapter}", ""]
        for name, recs in exps.items():
            head = f"### {name}"
            if times and name in times:
                spent = f"{times[name]:.0f} s"
                if cpu and name in cpu:
                    spent += f" wall, {cpu[name]:.0f} s CPU,"
                head += f" ({spent} with its readings)"
            lines += [
                head,
                "",
                "| # | kind | claim | the thesis's words | rule | default | verdict | "
                "reading: measured | readings tried |",
                "|---|---|---|---|---|---|---|---|---|",
            ]
            for r in recs:
                tried = "; ".join(_tried_cell(t) for t in r["readings_tried"])
                verdict = r["verdict"] + (
                    f" ({', '.join(r['misprints'])})"
                    if r["verdict"] == "reproduces_after_misprint"
                    else ""
                )
                if r.get("breaks"):
                    verdict += " (breaks " + ", ".join(f"#{b['index']}" for b in r["breaks"]) + ")"
                words = f'"{r.get("quote", "")}" ({r.get("source", "")})'
                lines.append(
                    f"| {r['index']} | {r.get('kind', 'thesis')} | {_cell(r['claim'])} | "
                    f"{_cell(words)} | {_cell(str(r.get('rule', '')))} | "
                    f"{_num(r['default_measured'])} | {verdict} | {r['reading']}: "
                    f"{_num(r['measured'])} | {_cell(tried) or '-'} |"
                )
            misses = [
                r for r in recs if r["verdict"] in ("does_not_reproduce", "conflicting_reading")
            ]
            if misses:
                lines += ["", "Why the misses miss:", ""]
                for r in misses:
                    why = r.get("explanation") or (
                        "no explanation is recorded in the experiment module yet (`Claim.miss`)."
                    )
                    if r.get("breaks"):
                        why += (
                            " Under "
                            + r["reading"]
                            + " it holds but breaks: "
                            + "; ".join(f"#{b['index']} {b['claim']}" for b in r["breaks"])
                            + "."
                        )
                    lines.append(f"* #{r['index']} ({r.get('kind', 'thesis')}): {_cell(why)}")
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


#: the markers of the generated claims section of a chapter's ``docs/<experiment>.md``
BLOCK_BEGIN = "<!-- claims ledger: generated by scripts/reproduce_thesis.py, do not edit -->"
BLOCK_END = "<!-- end of the claims ledger -->"


def chapter_block(records: Sequence[Mapping[str, Any]], name: str) -> str:
    """The generated claims section of ``docs/<name>.md``: one row per claim of ``name``."""
    recs = [r for r in records if r["experiment"] == name]
    h = headline(recs)
    b = h["best_reading"].get(name, {"reading": DEFAULT, "thesis_holds": 0})
    lines = [
        BLOCK_BEGIN,
        "## Claims (the ledger's, `docs/claims.md`)",
        "",
        f"{h['thesis_claims']} thesis claims, {h['thesis_hold_default']} hold under the "
        f"defaults; the best single reading ({b['reading']}) holds {b['thesis_holds']}; "
        f"{h['checks']} checks of the project's own.",
        "",
        "| # | kind | claim | the thesis's words | rule | default | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in recs:
        verdict = r["verdict"] + (
            f" ({r['reading']}: {_num(r['measured'])})"
            if r["verdict"] in ("reproduces_under_reading", "conflicting_reading")
            else ""
        )
        lines.append(
            f"| {r['index']} | {r.get('kind', 'thesis')} | {_cell(r['claim'])} | "
            f"{_cell(chr(34) + r.get('quote', '') + chr(34))} ({_cell(r.get('source', ''))}) | "
            f"{_cell(str(r.get('rule', '')))} | {_num(r['default_measured'])} | {verdict} |"
        )
    lines.append(BLOCK_END)
    return "\n".join(lines) + "\n"


def update_chapter_docs(records: Sequence[Mapping[str, Any]], docs: Path) -> list[Path]:
    """Write :func:`chapter_block` between the markers of each ``docs/<experiment>.md`` that
    carries them; returns the files written.  A file without the markers is not the ledger's
    and is left untouched (``--docs`` may name any directory)."""
    written = []
    for name in dict.fromkeys(r["experiment"] for r in records):
        path = docs / f"{name}.md"
        if not path.exists():
            continue
        text = path.read_text()
        if BLOCK_BEGIN not in text or BLOCK_END not in text:
            continue
        head, rest = text.split(BLOCK_BEGIN, 1)
        tail = rest.split(BLOCK_END, 1)[1].lstrip("\n")
        text = head + chapter_block(records, name) + ("\n" + tail if tail else "")
        path.write_text(text)
        written.append(path)
    return written
