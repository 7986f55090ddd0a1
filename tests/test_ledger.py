"""The claims ledger: verdict rule, every registered claim recorded, markdown, script input."""

from __future__ import annotations

import importlib.util
import json
from collections import defaultdict
from pathlib import Path

import pytest

import rfpt_jax.experiments.ch11_traffic as traffic
import rfpt_jax.experiments.ch12_abs.runs as abs_runs
from rfpt_jax import outputs
from rfpt_jax.experiments import get, ledger, names
from rfpt_jax.experiments.base import Reading
from rfpt_jax.experiments.ledger import (
    MISPRINTS,
    VERDICTS,
    LedgerError,
    best_reading,
    claim_record,
    counts,
    experiment_records,
    fallback_reading,
    headline,
    headline_line,
    load_readings,
    reading_changes,
    render_markdown,
)
from rfpt_jax.experiments.wording import rule_holds

ROOT = Path(__file__).resolve().parents[1]


class _AnyCase(dict):
    """Fake per-case numbers: every case has every metric, 1.0."""

    def __getitem__(self, key):
        return defaultdict(lambda: 1.0)


def _extend_claims(name: str) -> list[dict]:
    """The claims an experiment's ``extend`` step adds to its summary, on fake case numbers."""
    if name == "ch12-abs":
        return abs_runs.claims(_AnyCase())
    if name == "ch11-traffic":
        stat = {"rms": 1.0, "share_one_sign": 1.0, "mean": 0.0, "bias_over_rms": 0.0}
        cases = {
            f"Ex{ex}/{c}-{m}/{traffic.dt_label(dt)}": {"dense": stat}
            for ex in (1, 2)
            for c in ("C1", "C2")
            for m in ("exact", "approx")
            for dt in (traffic.DT_SLOW, traffic.DT_FAST)
        }
        # extend also adds three stationary-analysis claims (stable, monotone, fit) and keeps
        # the observations (thesis_claim False) out of the claims
        stationary = [{"claim": f"ch11 stationary claim {k}"} for k in range(3)]
        return stationary + [
            c for c in traffic.case_claims(cases) if c.get("thesis_claim") is not False
        ]
    return []


def _script(name: str = "reproduce_thesis"):
    spec = importlib.util.spec_from_file_location(name, ROOT / f"scripts/{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_verdict_rule():
    r = claim_record("ch5-fhn", 0, "c", 0.3, True)
    assert r["verdict"] == "reproduces" and r["reading"] == "default"
    r = claim_record("ch9-flc-pendulum", 0, "c", 0.3, True, misprints=["(3.11)-(3.12)"])
    assert r["verdict"] == "reproduces_after_misprint"
    tried = [
        {"reading": "a", "measured": 5.0, "holds": False},
        {"reading": "b", "measured": 0.4, "holds": True},
    ]
    r = claim_record("ch5-fhn", 1, "c", 1.36, False, tried)
    assert r["verdict"] == "reproduces_under_reading"
    # the holding reading is reported with its number; the default's number is kept
    assert (r["reading"], r["measured"], r["holds"]) == ("b", 0.4, True)
    assert (r["default_measured"], r["default_holds"]) == (1.36, False)
    r = claim_record("ch5-fhn", 1, "c", float("inf"), False, tried[:1], miss="why.")
    assert r["verdict"] == "does_not_reproduce" and r["explanation"] == "why."
    assert r["measured"] is None  # a diverged number is never 0
    assert r["readings_tried"][0]["measured"] == 5.0


def test_miss_without_reading_is_refused():
    with pytest.raises(LedgerError, match="no reading was tried"):
        claim_record("ch5-fhn", 2, "a claim", 1.0, False, [])
    with pytest.raises(LedgerError, match="unknown misprint"):
        claim_record("ch5-fhn", 2, "a claim", 1.0, True, misprints=["(9.99)"])


def test_every_registered_claim_gets_a_verdict_and_is_rendered():
    """Every experiment's own claims (real texts and rules, fake numbers) come out as records
    with their source and rule, and the markdown holds each of them."""
    records = []
    for name in names():
        exp = get(name)
        metas = [{"claim": c.claim} | c.meta() for c in exp.claims] + _extend_claims(name)
        default = [m | {"measured": float(i), "holds": False} for i, m in enumerate(metas)]
        fed = [
            {"experiment": name, "claim": i, "reading": "fake", "measured": -1.0,
             "holds": True, "rule": m.get("rule", "")}
            for i, m in enumerate(metas)
        ]  # fmt: skip
        recs = experiment_records(name, default, {}, fed, exp)
        assert [r["claim"] for r in recs] == [m["claim"] for m in metas]
        assert all(r["verdict"] in VERDICTS for r in recs)
        for r, m in zip(recs, metas, strict=True):
            if "rule" not in m:  # the stand-in stationary claims of _extend_claims
                continue
            assert r["rule"] == m["rule"] and r["kind"] in ("thesis", "check")
            assert r["quote"] and r["source"] and r["rule_reason"]
            # every holds is the rule's, the fed reading's too (its stored holds is ignored)
            assert r["default_holds"] == rule_holds(m["rule"], r["default_measured"])
            assert r["readings_tried"][0]["holds"] == rule_holds(m["rule"], -1.0)
        records += recs
    assert len(records) >= 90
    md = render_markdown(records, before={"reproduces": 36, "does_not_reproduce": 38})
    for r in records:
        assert r["claim"].replace("|", "\\|") in md
    for m in MISPRINTS:
        assert m.key in md
    c = counts(records)
    assert sum(c.values()) == len(records) and c["does_not_reproduce"] > 0
    h = headline(records)
    assert h["thesis_claims"] + h["checks"] == len(records) and h["checks"] > 0
    assert md.splitlines()[0] == headline_line(h)


def test_readings_measure_every_claim():
    """A full matrix: a reading's every claim is recorded, whatever ``Reading.claims`` says."""
    default = [
        {"claim": "one", "measured": 2.0, "holds": False},
        {"claim": "two", "measured": 3.0, "holds": False},
    ]
    only_first = Reading("r1", "first only", claims=(0,))
    both = Reading("r2", "both")
    readings = {
        "r1": (only_first, [{"claim": "one", "measured": 0.5, "holds": True},
                            {"claim": "two", "measured": 0.5, "holds": True}]),
        "r2": (both, [{"claim": "two", "measured": 9.0, "holds": False}]),
    }  # fmt: skip
    recs = experiment_records("x", default, readings)
    assert recs[0]["verdict"] == "reproduces_under_reading" and recs[0]["reading"] == "r1"
    assert [t["reading"] for t in recs[1]["readings_tried"]] == ["r1", "r2"]
    assert recs[1]["verdict"] == "reproduces_under_reading" and recs[1]["measured"] == 0.5


def _claims3(values, rule="x < 1"):
    return [{"claim": f"c{i}", "measured": v, "holds": False, "rule": rule, "kind": "thesis"}
            for i, v in enumerate(values)]  # fmt: skip


def test_a_reading_that_breaks_a_default_hold_is_conflicting():
    default = _claims3([0.5, 2.0, 3.0])  # c0 holds, c1 and c2 miss
    breaking = Reading("breaks", "makes c1 hold, breaks c0")
    keeping = Reading("keeps", "makes c2 hold, keeps c0")
    readings = {
        "breaks": (breaking, _claims3([5.0, 0.5, 3.0])),
        "keeps": (keeping, _claims3([0.5, 2.0, 0.1])),
    }
    recs = experiment_records("x", default, readings)
    assert recs[0]["verdict"] == "reproduces"
    assert recs[1]["verdict"] == "conflicting_reading" and recs[1]["reading"] == "breaks"
    assert recs[1]["breaks"] == [{"index": 0, "claim": "c0"}]
    assert recs[2]["verdict"] == "reproduces_under_reading" and recs[2]["reading"] == "keeps"
    best = best_reading(recs)["x"]
    assert best == {"reading": "keeps", "thesis_holds": 2, "thesis_claims": 3,
                    "default_holds": 1}  # fmt: skip
    h = headline(recs)
    assert (h["thesis_hold_default"], h["thesis_hold_best_reading"]) == (1, 2)
    assert h["thesis_conflicting_reading"] == 1 and h["checks"] == 0


def test_identical_and_partial_readings_are_not_counted():
    default = _claims3([2.0, 3.0])
    readings = {
        "same": (Reading("same", "same numbers"), _claims3([2.0, 3.0])),
        "part": (Reading("part", "one claim"), _claims3([0.5])),
    }
    recs = experiment_records("x", default, readings)
    tried = {t["reading"]: t for t in recs[0]["readings_tried"]}
    assert tried["same"]["identical"] and tried["part"]["partial"] and tried["part"]["holds"]
    assert recs[0]["verdict"] == "does_not_reproduce"  # shown, never a verdict
    assert best_reading(recs)["x"]["reading"] == "default"


def test_fed_values_are_decided_by_the_claims_rule_and_other_rules_refused():
    default = _claims3([2.0])
    fed = [{"experiment": "x", "claim": 0, "reading": "f", "measured": 0.5, "holds": False,
            "rule": "x < 1"}]  # fmt: skip
    rec = experiment_records("x", default, {}, fed)[0]
    assert rec["verdict"] == "reproduces_under_reading"  # 0.5 < 1, whatever the file said
    inf = [fed[0] | {"measured": None, "nonfinite": "inf", "rule": "x < 1"}]
    assert not experiment_records("x", default, {}, inf)[0]["readings_tried"][0]["holds"]
    with pytest.raises(LedgerError, match="not the claim's"):
        experiment_records("x", default, {}, [fed[0] | {"rule": "x < 3"}])
    with pytest.raises(LedgerError, match="not the claim's"):
        experiment_records("x", default, {}, [{k: v for k, v in fed[0].items() if k != "rule"}])


def test_load_readings(tmp_path):
    p = tmp_path / "r.json"
    p.write_text(json.dumps([{"experiment": "x", "claim": 0, "reading": "s", "measured": 1.0}]))
    with pytest.raises(LedgerError, match="lacks one of"):
        load_readings(p)
    with pytest.raises(LedgerError, match="no such file"):
        load_readings(tmp_path / "none.json")


def test_script_bad_input(tmp_path, capsys):
    main = _script().main
    assert main(["--out", str(tmp_path / "o"), "no-such-experiment"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no-such-experiment" in err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["--out", str(blocker / "sub"), "ch5-chua"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "not a directory" in err


def test_fallback_reading_only_for_bare_misses():
    chua = get("ch5-chua")  # no reading of its own
    default = [{"claim": c.claim, "holds": i != 1} for i, c in enumerate(chua.claims)]
    r = fallback_reading(chua, default, [], "ch5-chua")
    assert r.claims == (1,) and r.settings == {"substeps": 4 * chua.settings.substeps}
    fed = [{"experiment": "ch5-chua", "claim": 1}]
    assert fallback_reading(chua, default, fed, "ch5-chua") is None
    fhn = get("ch5-fhn")  # its substeps-8 reading bears on every claim
    default = [{"claim": c.claim, "holds": False} for c in fhn.claims]
    assert fallback_reading(fhn, default, [], "ch5-fhn") is None


def test_reading_changes_ranks_flips_first():
    recs = [
        claim_record("x", 0, "a", 1.0, False, [{"reading": "r1", "measured": 0.1, "holds": True}]),
        claim_record("x", 1, "b", 1.0, True, [{"reading": "r2", "measured": 1e3, "holds": True}]),
        claim_record(
            "x", 2, "c", 1.0, False, [{"reading": "r2", "measured": None, "holds": False}]
        ),
    ]
    rows = reading_changes(recs)
    assert [r["reading"] for r in rows] == ["r1", "r2"]
    assert rows[0]["made_hold"] == 1 and rows[0]["max_decades"] == pytest.approx(1.0)
    assert rows[1]["made_hold"] == 0 and rows[1]["max_decades"] == pytest.approx(3.0)
    assert rows[1]["claims"] == 2
    assert "The readings that changed the most" in render_markdown(recs)


def test_script_renders_an_earlier_run(tmp_path, capsys):
    recs = [claim_record("ch5-fhn", 0, "a claim", 0.5, True)]
    (tmp_path / "claims.json").write_text(json.dumps(recs))
    docs = tmp_path / "claims.md"
    main = _script().main
    assert main(["--out", str(tmp_path / "o"), "--from", str(tmp_path / "claims.json"),
                 "--docs", str(docs)]) == 0  # fmt: skip
    assert "a claim" in docs.read_text()
    assert json.loads((tmp_path / "o" / "claims.json").read_text()) == recs
    (tmp_path / "bad.json").write_text("{")
    assert main(["--out", str(tmp_path / "o"), "--from", str(tmp_path / "bad.json")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_run_ledger_runs_declared_readings_unless_fed(tmp_path, monkeypatch):
    """run_ledger on a fake runner: each declared reading of ch5-fhn is run once with its
    --set assignments, except one the readings file already holds."""
    exp = get("ch5-fhn")
    calls = []

    def fake_run(ref, sets=(), out=None, **kw):
        calls.append((ref, tuple(sets)))
        held = any("plant.f1=3.0" in s for s in sets)  # the 3 Hz reading makes every claim hold
        value = 0.25 if held else 0.5  # a reading with the default's numbers is not counted
        return {
            "claims": [{"claim": c.claim, "measured": value, "holds": held} for c in exp.claims]
        }

    monkeypatch.setattr(ledger, "run_experiment", fake_run)
    fed = [{"experiment": "ch5-fhn", "claim": i, "reading": "substeps-8", "measured": 2.0,
            "holds": False} for i in range(len(exp.claims))]  # fmt: skip
    records, times = ledger.run_ledger(["ch5-fhn"], tmp_path, fed, log=lambda line: None)
    ran = [c[1] for c in calls]
    assert ran[0] == ()  # the default
    assert ("plant.f1=3.0", "plant.f2=4.5") in ran
    assert not any("sim.substeps" in s for sets in ran for s in sets)  # fed, not run again
    assert len(calls) == len(exp.readings)  # the default + every declared reading but one
    by = {r["index"]: r for r in records}
    assert by[1]["verdict"] == "reproduces_under_reading" and by[1]["reading"] == "disturbance-3Hz"
    # every reading measures every claim (the 3 Hz one was declared for 1, 3, 5)
    assert by[0]["verdict"] == "reproduces_under_reading"
    tried = [t["reading"] for t in by[0]["readings_tried"]]
    assert "disturbance-3Hz" in tried and "substeps-8" in tried


def test_fed_readings_match_by_claim_text_before_index():
    """A reading's run may leave a claim out (a case that did not finish), shifting the later
    indices; an entry with ``claim_text`` is matched by its text."""
    default = [{"claim": t, "measured": 2.0, "holds": False} for t in ("one", "two", "three")]
    fed = [
        {"experiment": "x", "claim": 1, "claim_text": "three", "reading": "r", "measured": 0.1,
         "holds": True},
        {"experiment": "x", "claim": 1, "reading": "old", "measured": 5.0, "holds": False},
        {"experiment": "x", "claim": 0, "reading": "old", "measured": 4.0, "holds": False},
    ]  # fmt: skip
    recs = experiment_records("x", default, {}, fed)
    assert [t["reading"] for t in recs[1]["readings_tried"]] == ["old"]
    (r,) = [t for t in recs[2]["readings_tried"] if t["reading"] == "r"]
    assert r["measured"] == 0.1 and r["holds"]
    assert r["partial"] and recs[2]["verdict"] == "does_not_reproduce"  # one claim: not counted
    assert [t["measured"] for t in recs[0]["readings_tried"]] == [4.0]
    with pytest.raises(LedgerError):  # another experiment's entries do not count
        experiment_records("y", default, {}, fed)


# ------------------------------------------------------------------ guarded outputs (issue 25)


def _user_files(root: Path, rels: list[str]) -> dict[Path, bytes]:
    """The user's own files at ``rels`` under ``root``; returns their bytes to compare with."""
    files = {}
    for rel in rels:
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(f"the user's {rel}\n".encode())
        files[f] = f.read_bytes()
    return files


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _fake_ledger(calls: list):
    """``run_ledger`` without simulating: one run directory per experiment and one claim."""

    def run(chosen, out, fed, log=print, cpu=None):
        calls.append(out)
        for name in chosen:
            (out / "runs" / name).mkdir(parents=True)
            (out / "runs" / name / "summary.json").write_text("{}")
        recs = [claim_record(n, 0, f"{n} claim", 0.5, True) for n in chosen]
        if cpu is not None:
            cpu.update({n: 0.25 for n in chosen})
        return recs, {n: 0.0 for n in chosen}

    return run


def test_ledger_outputs_are_guarded(tmp_path, capsys, monkeypatch):
    """The ledger's --out is guarded like every command's: a directory of the user's is
    refused (its files survive) unless --force, an empty --out and the current directory are
    refused, nothing is created before every input is checked, readings are checked with
    their types before anything runs, and docs are written only to --docs."""
    mod = _script()
    calls: list = []
    monkeypatch.setattr(mod, "run_ledger", _fake_ledger(calls))
    monkeypatch.chdir(tmp_path)
    repo_docs = (mod.DOCS / "claims.md").read_bytes()
    base = ["--readings", "none", "--before", "none", "ch5-chua"]
    o = tmp_path / "o"
    mine = _user_files(o, ["runs/ch5-chua/notes.txt", "claims.json", "ledger.json"])
    assert mod.main(["--out", str(o), *base]) == 2
    assert "--force" in _one_line(capsys)
    assert not calls and {f: f.read_bytes() for f in mine} == mine
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no temporary left
    for bad in ("", ".", str(tmp_path.parent)):
        assert mod.main(["--out", bad, *base]) == 2
        assert "--out" in _one_line(capsys)
    # readings of the wrong type, a missing one, and bad --docs: refused before anything runs
    # or is created (the fresh --out is not made)
    good = {"experiment": "ch5-chua", "claim": 0, "reading": "r", "measured": 1.0,
            "holds": True}  # fmt: skip
    bad_entries = {
        "holds": "yes", "claim": "0", "measured": "1.0", "experiment": 3, "reading": "",
        "description": 2.0, "claim_text": None,
    }  # fmt: skip
    new = tmp_path / "new"
    for key, value in [*bad_entries.items(), ("claim", True), ("claim", -1), ("holds", 1)]:
        f = tmp_path / "r.json"
        f.write_text(json.dumps([good, {**good, key: value}]))
        assert mod.main(["--out", str(new), "--readings", str(f), *base[2:]]) == 2
        err = _one_line(capsys)
        assert "entry 1" in err and repr(key) in err, err
    f.write_text(json.dumps([{**good, "experiment": "no-such"}]))
    assert mod.main(["--out", str(new), "--readings", str(f), *base[2:]]) == 2
    assert "unknown experiment 'no-such'" in _one_line(capsys)
    assert mod.main(["--out", str(new), "--readings", str(tmp_path / "none.json"), *base[2:]]) == 2
    assert "no such file" in _one_line(capsys)
    f.write_text(json.dumps([good]))
    for docs, why in [(str(tmp_path), "directory"), (str(f), "input"),
                      (str(tmp_path / "no" / "c.md"), "no directory")]:  # fmt: skip
        argv = ["--out", str(new), "--docs", docs, "--readings", str(f), *base[2:]]
        assert mod.main(argv) == 2
        assert why in _one_line(capsys)
    assert not new.exists() and not calls
    # a readings file inside --out would be replaced with it: refused
    inside = o / "readings.json"
    inside.write_text(json.dumps([good]))
    assert mod.main(["--out", str(o), "--force", "--readings", str(inside), *base[2:]]) == 2
    assert "input file" in _one_line(capsys) and inside.exists()
    inside.unlink()
    # a fresh --out: written, marked; no docs unless asked
    assert mod.main(["--out", str(new), *base]) == 0
    assert json.loads((new / "claims.json").read_text())[0]["claim"] == "ch5-chua claim"
    assert outputs.marker_command(new) == "ledger" and (new / "runs/ch5-chua").is_dir()
    meta = json.loads((new / "ledger.json").read_text())  # CPU seconds beside the wall's
    assert meta["cpu_s"] == {"ch5-chua": 0.25} and meta["total_cpu_s"] >= 0.0
    assert (mod.DOCS / "claims.md").read_bytes() == repo_docs
    # its own output is replaced; --force replaces the user's directory
    assert mod.main(["--out", str(new), "--docs", str(tmp_path / "c.md"), *base]) == 0
    assert "ch5-chua claim" in (tmp_path / "c.md").read_text()
    assert "### ch5-chua (0 s wall, 0 s CPU, with its readings)" in (tmp_path / "c.md").read_text()
    assert mod.main(["--out", str(o), "--force", *base]) == 0
    assert not (o / "runs/ch5-chua/notes.txt").exists() and outputs.marker_command(o) == "ledger"
    assert (mod.DOCS / "claims.md").read_bytes() == repo_docs
    assert len(calls) == 3
    capsys.readouterr()


def test_readings_outputs_are_guarded(tmp_path, capsys, monkeypatch):
    """scripts/readings.py: the same guarded --out (user files in every output path survive,
    one line and exit 2 each), checked before any reading runs."""
    mod = _script("readings")
    calls: list = []

    def fake(out: Path) -> list[dict]:
        calls.append(out)
        (out / "x").mkdir(parents=True)
        (out / "x" / "summary.json").write_text("{}")
        return [{"experiment": "ch5-chua", "claim": 0, "reading": "fake", "measured": 1.0,
                 "holds": True}]  # fmt: skip

    monkeypatch.setattr(mod, "READINGS", {"ch5-chua:fake": fake})
    monkeypatch.setattr(mod, "declared", dict)
    monkeypatch.chdir(tmp_path)
    o = tmp_path / "o"
    mine = _user_files(o, ["readings.json", "times.json", "runs/x/notes.txt"])
    assert mod.main(["--out", str(o)]) == 2
    assert "--force" in _one_line(capsys)
    for bad in ("", ".", str(tmp_path.parent)):
        assert mod.main(["--out", bad]) == 2
        assert "--out" in _one_line(capsys)
    assert mod.main(["--out", str(tmp_path / "new"), "no-such-reading"]) == 2
    assert "unknown reading no-such-reading" in _one_line(capsys)
    assert not calls and not (tmp_path / "new").exists()
    assert {f: f.read_bytes() for f in mine} == mine
    assert mod.main(["--out", str(tmp_path / "new")]) == 0
    got = tmp_path / "new"
    assert json.loads((got / "readings.json").read_text())[0]["reading"] == "fake"
    assert outputs.marker_command(got) == "readings" and (got / "runs/x/summary.json").exists()
    assert load_readings(got / "readings.json", names()) == fake(tmp_path / "again")
    assert mod.main(["--out", str(got)]) == 0  # its own output: replaced
    assert mod.main(["--out", str(o), "--force"]) == 0
    assert not (o / "runs/x/notes.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again", "new", "o"]
    capsys.readouterr()
