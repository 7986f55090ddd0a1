"""The claims of ch. 11.2: those of the generic run (:data:`CLAIMS`, on its metrics) and those
measured on the case matrix (:func:`case_claims`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rfpt_jax.experiments.base import Claim, claim_entry, claim_metric
from rfpt_jax.experiments.ch11_traffic.matrix import DT_FAST, DT_SLOW, dt_label


def _rms(m, c):
    return claim_metric(m, c, "rms_e_Ef")


#: why "approximate parameters make C1 about 10x worse" misses (docs/ch11-traffic.md)
_X10_MISS = (
    "the x1.2 model overestimates the stationary E_f by 44-65% and C1 is clipped at r2 = 0 half "
    "of the time, while the exact fit is accurate to 0.02%: the ratio is a model error over a "
    "small fit error (about 50x), and any '10x' depends on how biased the exact fit is."
)
#: why C1's error with exact parameters does not keep one sign
_SIGN_MISS = (
    "the exact fit's bias (+1.3e3, 0.02% of E_f,d) drowns in the sampled-data effects of the "
    "same controller (the one-cycle lag behind the moving E_f,d and the road's 46 s lag), "
    "so the error changes sign about half of the time."
)

CLAIMS = (
    Claim(
        "approximate parameters make C1 ten times worse (rms C1-approx / C1-exact, the "
        "four-run experiment)",
        lambda m: _rms(m, "C1-approx") / _rms(m, "C1-exact"),
        quote="gets ten times bigger because of the parameter approximations",
        source="ch. 11.2",
        kind="check",
        lhs="C1-approx/C1-exact",
        rule="7.5 ≤ C1-approx/C1-exact ≤ 13.33",
        rule_reason="the four-run summary of the case matrix: the thesis's comparison is the "
        "case claim 'Ex2 (approximate) against Ex1 (exact)'",
        miss=_X10_MISS,
    ),
    Claim(
        "approximate parameters do not raise C2's error by an order of magnitude "
        "(rms C2-approx / C2-exact, the four-run experiment)",
        lambda m: _rms(m, "C2-approx") / _rms(m, "C2-exact"),
        quote="its order of magnitude does not increase",
        source="ch. 11.2",
        kind="check",
        lhs="C2-approx/C2-exact",
        rule="C2-approx/C2-exact < 10",
        rule_reason="the four-run summary of the case matrix (the thesis's claims are the "
        "case claims)",
    ),
    Claim(
        "C2 tracks better than C1 with approximate parameters (rms C2-approx / C1-approx, the "
        "four-run experiment)",
        lambda m: _rms(m, "C2-approx") / _rms(m, "C1-approx"),
        quote="With controller C_2 the error oscillates always around zero, so the RFPT-based "
        "controller achieves good tracking of the emission factor E_f .",
        source="ch. 11.2",
        kind="check",
        lhs="C2-approx/C1-approx",
        rule="C2-approx/C1-approx < 1",
        rule_reason="the thesis runs no C1 with approximate parameters in Ex1 and states no "
        "ratio: the project's comparison",
    ),
)

#: the runs of ch. 11.2: Ex1 "exact model parameter settings and both controllers C_1 and
#: C_2, then using approximate model parameters and controller C_2"; Ex2 "the approximate
#: model parameters are used during all the simulations"
_RUN_C1 = {(1, "exact"), (2, "approx")}
_RUN_C2 = {(1, "exact"), (1, "approx"), (2, "approx")}
_STATED = "a stated number (one third, bisects, twice, ten times, x %, 2°)"
#: the thesis's words behind ch. 11.2's case claims (the keys of :func:`case_claims`)
_SOURCES: dict[str, dict[str, Any]] = {
    "sign-Ex1": {
        "quote": "the sign of the tracking error is identical in the great majority of the "
        "simulation time",
        "source": "ch. 11.2, Fig. 11.7",
        "words": "great majority",
    },
    "sign-Ex2": {
        "quote": "The simulations show that with controller C_1 the error remains shifted (like "
        "in the previous example) and gets ten times bigger because of the parameter "
        "approximations.",
        "source": "ch. 11.2, Fig. 11.10",
        "words": "great majority",
    },
    "zero-Ex1-exact": {
        "quote": "With controller C_2 the error oscillates always around zero",
        "source": "ch. 11.2, Fig. 11.7",
        "words": "around zero",
    },
    "zero-Ex1-approx": {
        "quote": "When using C_1 there is a permanent error component (it is strongly shifted), "
        "otherwise there is not.",
        "source": "ch. 11.2, Fig. 11.7 (caption)",
        "words": "around zero",
    },
    "zero-Ex2-approx": {
        "quote": "On the other hand, with controller C_2 the error fluctuates around zero and "
        "its order of magnitude does not increase.",
        "source": "ch. 11.2, Fig. 11.10",
        "words": "around zero",
    },
    "order": {
        "quote": "On the other hand, with controller C_2 the error fluctuates around zero and "
        "its order of magnitude does not increase.",
        "source": "ch. 11.2, Fig. 11.10",
        "words": "does not increase the order of magnitude",
    },
    "not-significantly": {
        "quote": "Although, the model approximation increases the tracking error, but not "
        "significantly.",
        "source": "ch. 11.2, Fig. 11.7",
        "words": "increases, but not significantly",
    },
    "low-sampling": {
        "quote": "Further, if low sample time is applied, the error is reduced significantly.",
        "source": "ch. 11.2, Fig. 11.10",
        "words": "significantly / considerably / obvious (better, smaller, shorter)",
    },
    "slight-increase": {
        "quote": "The parameter approximation results in a slight increase in the error.",
        "source": "ch. 11.2, Fig. 11.7 (caption)",
        "words": "a slight increase",
    },
    "shifted-Ex2": {
        "quote": "When using C_1 the error is shifted, otherwise it is not.",
        "source": "ch. 11.2, Fig. 11.10 (caption)",
    },
    "low-sampling-caption": {
        "quote": "The low sampling time results in error reduction.",
        "source": "ch. 11.2, Fig. 11.10 (caption)",
        "words": "better / more accurate / improves / reduces / shorter",
    },
    "x10": {
        "quote": "The simulations show that with controller C_1 the error remains shifted (like "
        "in the previous example) and gets ten times bigger because of the parameter "
        "approximations.",
        "source": "ch. 11.2, Fig. 11.10",
        "words": _STATED,
        "n": 10.0,
    },
}


def _stat(cases, name, key="dense"):
    rec = cases[name]
    return rec[key] if key in rec else rec["sampled"]


def case_claims(cases: Mapping[str, Mapping[str, Any]], key: str = "dense") -> list[dict]:
    """The ch. 11.2 control claims measured on the case matrix (``key``: ``"dense"`` error at
    every integrator substep, ``"sampled"`` at the sampling instants)."""
    s = dt_label(DT_SLOW)
    f = dt_label(DT_FAST)
    claims: list[dict] = []

    def add(text, value, **meta):
        claims.append(claim_entry(text, float(value), **meta))

    def rms(n):
        return _stat(cases, n, key)["rms"]

    def check(reason, rule):
        return {"kind": "check", "rule": rule, "rule_reason": reason}

    not_run = (
        "the thesis does not run this case (Ex1: C1 exact, C2 exact and approximate; Ex2: C1, "
        "C2 approximate)"
    )
    for ex in (1, 2):
        for model in ("exact", "approx"):
            thesis = (ex, model) in _RUN_C1
            n1 = f"Ex{ex}/C1-{model}/{s}"
            if n1 in cases:
                st = _stat(cases, n1, key)
                add(
                    f"Ex{ex}, {model}: C1's error keeps one sign the great majority of the time "
                    "(share of time with the majority sign)",
                    st["share_one_sign"],
                    **(_SOURCES[f"sign-Ex{ex}"] if thesis else
                       {"quote": _SOURCES["sign-Ex1"]["quote"], "source": "ch. 11.2",
                        **check(not_run, "share ≥ 0.9")}),
                    lhs="share", mean_bias=st["mean"], bias_over_rms=st["bias_over_rms"],
                    miss=_SIGN_MISS,
                )  # fmt: skip
            n2 = f"Ex{ex}/C2-{model}/{s}"
            if n2 not in cases:
                continue
            st = _stat(cases, n2, key)
            thesis = (ex, model) in _RUN_C2
            add(
                f"Ex{ex}, {model}: C2's error oscillates around zero (|mean| / rms)",
                abs(st["bias_over_rms"]),
                **(_SOURCES[f"zero-Ex{ex}-{model}"] if thesis else
                   {"quote": _SOURCES["zero-Ex1-exact"]["quote"], "source": "ch. 11.2",
                    **check(not_run, "|mean|/rms ≤ 0.5")}),
                lhs="|mean|/rms", mean_bias=st["mean"], share_one_sign=st["share_one_sign"],
            )  # fmt: skip
        a, b = f"Ex{ex}/C1-approx/{s}", f"Ex{ex}/C1-exact/{s}"
        if a in cases and b in cases:
            add(f"Ex{ex}: approximate parameters make C1 ten times worse; rms C1-approx / "
                "C1-exact", rms(a) / rms(b), quote=_SOURCES["x10"]["quote"], source="ch. 11.2",
                **check(not_run + "; the thesis's own comparison is the last claim",
                        "7.5 ≤ C1-approx/C1-exact ≤ 13.33"), miss=_X10_MISS)  # fmt: skip
        a, b = f"Ex{ex}/C2-approx/{s}", f"Ex{ex}/C2-exact/{s}"
        if a in cases and b in cases:
            r = rms(a) / rms(b)
            text = (
                f"Ex{ex}: approximate parameters increase C2's error, but not significantly; "
                "rms C2-approx / C2-exact"
            )
            if ex == 1:
                add(text, r, **_SOURCES["not-significantly"], lhs="C2-approx/C2-exact")
            else:
                add(text, r, quote=_SOURCES["not-significantly"]["quote"], source="ch. 11.2",
                    **check(not_run, "1 < C2-approx/C2-exact < 2"))  # fmt: skip
        for model in ("exact", "approx"):
            a, b = f"Ex{ex}/C2-{model}/{f}", f"Ex{ex}/C2-{model}/{s}"
            if a in cases and b in cases:
                text = (
                    f"Ex{ex}, {model}: 10 s sampling reduces C2's error significantly "
                    f"(rms {f} / {s})"
                )
                if (ex, model) == (2, "approx"):
                    add(text, rms(a) / rms(b), **_SOURCES["low-sampling"], lhs=f"{f}/{s}")
                else:
                    add(text, rms(a) / rms(b), quote=_SOURCES["low-sampling"]["quote"],
                        source="ch. 11.2", **check("the thesis runs 10 s sampling in Ex2 with "
                        "approximate parameters only", f"{f}/{s} ≤ 0.5"))  # fmt: skip
        a, b = f"Ex{ex}/C2-approx/{s}", f"Ex{ex}/C1-approx/{s}"
        if a in cases and b in cases:
            add(f"Ex{ex}: with approximate parameters C2 limits E_f where C1 cannot (rms C2 / C1)",
                rms(a) / rms(b), quote=_SOURCES["zero-Ex2-approx"]["quote"], source="ch. 11.2",
                **check("the thesis contrasts C1's shifted error with C2's around zero, but "
                        "states no ratio of the two", "C2/C1 < 1"))  # fmt: skip
    # not a thesis claim, reported for the record: C2 against C1 with exact parameters
    for ex in (1, 2):
        a, b = f"Ex{ex}/C2-exact/{s}", f"Ex{ex}/C1-exact/{s}"
        if a in cases and b in cases:
            r = rms(a) / rms(b)
            add(
                f"(observation) Ex{ex}, exact: rms C2 / C1 at {s} (C2's G2 with |K|A = 0.05 "
                "lags the sine)",
                r,
                quote=_SOURCES["zero-Ex1-exact"]["quote"],
                source="ch. 11.2",
                **check("an observation, not a claim", "C2/C1 < 1"),
                thesis_claim=False,
            )
    # the thesis's own Ex2 comparisons: Ex2 (approximate) against Ex1 (exact)
    a, b = f"Ex2/C1-approx/{s}", f"Ex1/C1-exact/{s}"
    if a in cases and b in cases:
        add("C1's error in Ex2 (approximate) gets ten times bigger than in Ex1 (exact); rms "
            "Ex2 C1-approx / Ex1 C1-exact", rms(a) / rms(b), **_SOURCES["x10"],
            lhs="Ex2 C1 / Ex1 C1", miss=_X10_MISS)  # fmt: skip
    a, b = f"Ex2/C2-approx/{s}", f"Ex1/C2-exact/{s}"
    if a in cases and b in cases:
        add("C2's error in Ex2 (approximate) does not increase its order of magnitude against "
            "Ex1 (exact); rms Ex2 C2-approx / Ex1 C2-exact", rms(a) / rms(b),
            **_SOURCES["order"], lhs="Ex2 C2 / Ex1 C2")  # fmt: skip
    # the captions of Figs. 11.7 and 11.10 (their other sentences are claims above)
    a, b = f"Ex1/C2-approx/{s}", f"Ex1/C2-exact/{s}"
    if a in cases and b in cases:
        add("Ex1: the parameter approximation results in a slight increase in C2's error (Fig. "
            "11.7 caption); rms C2-approx / C2-exact", rms(a) / rms(b),
            **_SOURCES["slight-increase"], lhs="C2-approx/C2-exact")  # fmt: skip
    n1 = f"Ex1/C1-exact/{s}"
    if n1 in cases:
        add("Ex1: with C1 there is a permanent error component, strongly shifted (Fig. 11.7 "
            "caption): share of time with the majority sign", _stat(cases, n1, key)[
                "share_one_sign"], **_SOURCES["zero-Ex1-approx"] | {"words": "great majority"},
            lhs="share", miss=_SIGN_MISS)  # fmt: skip
    n1, n2 = f"Ex2/C1-approx/{s}", f"Ex2/C2-approx/{s}"
    if n1 in cases:
        add("Ex2: with C1 the error is shifted (Fig. 11.10 caption): share of time with the "
            "majority sign", _stat(cases, n1, key)["share_one_sign"],
            **_SOURCES["shifted-Ex2"], words="great majority", lhs="share",
            miss=_SIGN_MISS)  # fmt: skip
    if n2 in cases:
        add("Ex2: ... otherwise (C2) it is not shifted (Fig. 11.10 caption): |mean| / rms",
            abs(_stat(cases, n2, key)["bias_over_rms"]), **_SOURCES["shifted-Ex2"],
            words="around zero", lhs="|mean|/rms")  # fmt: skip
    a, b = f"Ex2/C2-approx/{f}", f"Ex2/C2-approx/{s}"
    if a in cases and b in cases:
        add(f"Ex2, approx: the low sampling time results in error reduction (Fig. 11.10 "
            f"caption); rms {f} / {s}", rms(a) / rms(b), **_SOURCES["low-sampling-caption"],
            lhs=f"{f}/{s}")  # fmt: skip
    return claims


def stationary_claims(rep: Mapping[str, Any]) -> list[dict]:
    """ch. 11.1's claims on the stationary map (:func:`stationary_report`'s ``rep``)."""
    st = rep["stability"]
    return [
        claim_entry(
            "all stationary solutions on q0 in 50..800, r2 in 0..522 are stable "
            "(largest real part of the eigenvalues, 1/h)",
            st["max_real_eig_per_h"],
            quote="All the solutions are found to be stable, though, they contain damped "
            "fluctuations.",
            source="ch. 11.1.3",
            words="stable (eigenvalues)",
            lhs="max Re(eig)",
        ),
        claim_entry(
            "E_f is a monotonously increasing function of r2 at every q0 (smallest dE_f/dr2 on "
            "the grid)",
            rep["stationary"]["min_dEf_dr2"],
            quote="Utilizing the fact that E_f is a monotonously increasing function of \\hat{r}_2 "
            "(for arbitrary positive \\hat{q}_0)",
            source="ch. 11.2",
            words="increasing function",
            lhs="min dE_f/dr2",
        ),
        claim_entry(
            "the cubic-in-r2, cubic-in-q0 fit of E_f approximates the stationary E_f well "
            "(largest relative error off the grid)",
            rep["fits"]["errors"]["E_f"]["two_stage_off_grid"]["max_rel"],
            quote="For the control of the emission factor at road segment 3 (see Fig. 3.12), the "
            "3rd order polynomial fitting of E_f is directly calculated.",
            source="ch. 11.2, Figs. 11.1-11.4",
            kind="check",
            rule="max rel. error < 0.01",
            rule_reason="the thesis fits but states no accuracy: the project's 1 %",
        ),
    ]
