"""From the thesis's words to a claim's rule: the one table every claim's threshold comes from.

A claim of the ledger (:class:`~rfpt_jax.experiments.base.Claim`) is decided by its ``rule``,
a string such as ``"C3/C6 ≥ 100"`` or ``"0.25 ≤ C2/C1 ≤ 0.4444"``: the measured value (the
left-hand name is only its label) against one or two bounds.  :func:`rule_holds` decides it,
so that a stored measured value and its rule always give the same verdict (the ledger
recomputes every ``holds`` of a readings file that way).

A thesis claim's rule is not written by hand: it is :func:`thesis_rule` of the words the
thesis uses (:data:`WORDINGS`), applied the same way in every chapter.  Where the words are
vague the rule is the strictest one they still allow, and the ledger shows the measured ratio
beside it so that a reader can judge.  ``docs/claims.md`` renders the table
(:func:`table_markdown`).

Stated numbers ("one third", "twice", "ten times", "50 %", "10000 %", "2°") are read as
that number within a factor :data:`TOL` either way (4/3: the band "similar" allows), since a
number read off a figure is not exact.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: how far a stated number may be off, as a factor either way (also the band of "similar")
TOL = 4.0 / 3.0


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}"


@dataclass(frozen=True)
class Wording:
    """One row of the table: the words, the rule they give, and why.

    ``rule(lhs, n)`` is the rule for the measured quantity named ``lhs`` and the stated number
    ``n`` (``None`` for words that state none)."""

    words: str
    form: str
    reason: str
    rule: Callable[[str, float | None], str]
    needs_number: bool = False


def _between(
    lo: float, hi: float, lo_op: str = "≤", hi_op: str = "≤"
) -> Callable[[str, float | None], str]:
    return lambda lhs, n: f"{_fmt(lo)} {lo_op} {lhs} {hi_op} {_fmt(hi)}"


def _op(op: str, x: float) -> Callable[[str, float | None], str]:
    return lambda lhs, n: f"{lhs} {op} {_fmt(x)}"


def _stated(lhs: str, n: float | None) -> str:
    assert n is not None
    return f"{_fmt(n / TOL)} ≤ {lhs} ≤ {_fmt(n * TOL)}"


def _bound(op: str) -> Callable[[str, float | None], str]:
    def rule(lhs: str, n: float | None) -> str:
        assert n is not None
        return f"{lhs} {op} {_fmt(n)}"

    return rule


#: the table from the thesis's words to a rule (``docs/claims.md`` shows it)
WORDINGS: dict[str, Wording] = {
    w.words: w
    for w in (
        Wording(
            "N times (a count)",
            "count = N",
            "a count the text states in words ('chattering occurs three times') is exact",
            _bound("="),
            needs_number=True,
        ),
        Wording(
            "a stated number (one third, bisects, twice, ten times, x %, 2°)",
            "N/(4/3) ≤ x ≤ N·(4/3)",
            "a number read off a figure: the stated value within a factor 4/3 either way (the "
            "band of 'similar'); 'x %' of a quantity is the ratio x/100, 'an additional x %' "
            "lower the ratio 1 - x/100",
            _stated,
            needs_number=True,
        ),
        Wording(
            "less than / within / under N",
            "x < N",
            "a stated bound is the bound",
            _bound("<"),
            needs_number=True,
        ),
        Wording(
            "more than two orders of magnitude",
            "x ≥ 100",
            "two orders of magnitude are a factor 100, 'more than' makes it the floor",
            _op("≥", 100.0),
        ),
        Wording(
            "around two orders of magnitude",
            "10^1.5 ≤ x ≤ 10^2.5",
            "'around' two decades: within half a decade of 100 either way",
            _between(10**1.5, 10**2.5),
        ),
        Wording(
            "orders of magnitude",
            "x ≥ 100",
            "plural orders of magnitude with no count: at least two, a factor 100",
            _op("≥", 100.0),
        ),
        Wording(
            "does not increase the order of magnitude",
            "x < 10",
            "the error may grow, but by less than one decade",
            _op("<", 10.0),
        ),
        Wording(
            "similar / does not differ",
            "3/4 ≤ x ≤ 4/3",
            "within a factor 4/3 either way; outside it one of the two is better, which a "
            "ranking would state",
            _between(1 / TOL, TOL),
        ),
        Wording(
            "not similar / cannot reach",
            "x > 4/3",
            "outside the band of 'similar', on the side the text says",
            _op(">", TOL),
        ),
        Wording(
            "better / more accurate / improves / reduces / shorter",
            "x < 1 (a ratio new/old)",
            "a comparison without a size: any improvement, so the rule is the ratio's side of 1",
            _op("<", 1.0),
        ),
        Wording(
            "more (an increase)",
            "x > 1",
            "an increase without a size: the ratio's side of 1",
            _op(">", 1.0),
        ),
        Wording(
            "a little (better)",
            "3/4 ≤ x < 1",
            "better, but by less than what 'similar' still allows: within a factor 4/3",
            _between(1 / TOL, 1.0, hi_op="<"),
        ),
        Wording(
            "a slight increase",
            "1 < x ≤ 4/3",
            "larger, but by no more than what 'similar' still allows: 'a little' on the side "
            "of an increase",
            _between(1.0, TOL, "<", "≤"),
        ),
        Wording(
            "does not increase",
            "x ≤ 1",
            "not at all larger",
            _op("≤", 1.0),
        ),
        Wording(
            "increases, but not significantly",
            "1 < x < 2",
            "larger, but by less than the factor 2 of 'significantly'",
            _between(1.0, 2.0, "<", "<"),
        ),
        Wording(
            "significantly / considerably / obvious (better, smaller, shorter)",
            "x ≤ 1/2",
            "a large change without a size: at least a factor 2",
            _op("≤", 0.5),
        ),
        Wording(
            "no significant difference",
            "1/2 < x < 2",
            "neither is better by the factor 2 of 'significantly'",
            _between(0.5, 2.0, "<", "<"),
        ),
        Wording(
            "visible / observable (an effect)",
            "x ≥ 2 (with the effect / without it)",
            "an effect one sees in a figure, without a size: the factor 2 of 'significantly'",
            _op("≥", 2.0),
        ),
        Wording(
            "only when (not elsewhere)",
            "x < 2 (with the effect / without it, where it is not seen)",
            "'visible only when X': where X does not hold the effect stays below the factor 2 "
            "that makes it visible (a claim of its own, beside the 'visible' half)",
            _op("<", 2.0),
        ),
        Wording(
            "far / much better",
            "x ≤ 1/10",
            "more than 'significantly': one order of magnitude",
            _op("≤", 0.1),
        ),
        Wording(
            "almost one (single) line",
            "x ≤ 1/10",
            "the response error is almost nil against the other's 'significant difference': "
            "one order of magnitude below it",
            _op("≤", 0.1),
        ),
        Wording(
            "almost zero (against the other's)",
            "x ≤ 1/10 (own over the other's)",
            "a quantity that 'remains almost zero' where the other's does not: one order of "
            "magnitude below the other's (as 'almost one line')",
            _op("≤", 0.1),
        ),
        Wording(
            "does not bring great improvement",
            "1/2 < x < 1",
            "an improvement, but by less than the factor 2 of 'significantly'",
            _between(0.5, 1.0, "<", "<"),
        ),
        Wording(
            "very high",
            "x ≥ 10",
            "without a number, one order of magnitude above the reference (with a number, "
            "the number: see 'a stated number')",
            _op("≥", 10.0),
        ),
        Wording(
            "converges to zero",
            "x ≤ 1/100",
            "the error ends two orders of magnitude below its peak",
            _op("≤", 0.01),
        ),
        Wording(
            "the best / the most accurate / only with",
            "x < 1 (own over the best of the others)",
            "a ranking: better than every other named",
            _op("<", 1.0),
        ),
        Wording(
            "fails / cannot be achieved",
            "x > 1 (own over a controller that succeeds)",
            "worse than one that succeeds (a diverged run is infinitely worse)",
            _op(">", 1.0),
        ),
        Wording(
            "great majority",
            "x ≥ 0.9",
            "a great majority of the time: at least nine tenths",
            _op("≥", 0.9),
        ),
        Wording(
            "around zero",
            "x ≤ 1/2 (|mean| / rms)",
            "oscillating around zero: the bias is at most half the RMS",
            _op("≤", 0.5),
        ),
        Wording(
            "kept high (a fraction of its peak)",
            "x ≥ 0.9",
            "a quantity whose most is 1 kept 'high': within a tenth of its peak",
            _op("≥", 0.9),
        ),
        Wording(
            "in (very) short time",
            "x ≤ T/4",
            "short against the motion: a quarter of the nominal trajectory's period T",
            _bound("≤"),
            needs_number=True,
        ),
        Wording(
            "somewhere accurate but somewhere very poor",
            "0 < x < 1 (share of time accurate)",
            "accurate for part of the time and not for the rest",
            _between(0.0, 1.0, "<", "<"),
        ),
        Wording(
            "is (not) achieved",
            "x = 1 (achieved) / x = 0 (not)",
            "an event: 1 if it happens, 0 if not",
            _bound("="),
            needs_number=True,
        ),
        Wording(
            "stable (eigenvalues)",
            "x < 0 (the largest real part)",
            "stable: every eigenvalue in the left half plane",
            _op("<", 0.0),
        ),
        Wording(
            "increasing function",
            "x > 0 (the smallest slope)",
            "strictly increasing: every slope positive",
            _op(">", 0.0),
        ),
    )
}


def thesis_rule(words: str, lhs: str, n: float | None = None) -> tuple[str, str]:
    """The ``(rule, rule_reason)`` the table gives ``words`` for the quantity ``lhs``."""
    try:
        w = WORDINGS[words]
    except KeyError:
        raise KeyError(f"wording {words!r} is not in the table (wording.WORDINGS)") from None
    if w.needs_number and n is None:
        raise ValueError(f"wording {words!r} needs the stated number")
    return w.rule(lhs, n), f"'{words}': {w.form}; {w.reason}"


_NUM = r"[-+]?(?:inf|\d+(?:\.\d*)?(?:e[-+]?\d+)?)"
_OPS = {"≤": "<=", "<": "<", "≥": ">=", ">": ">", "=": "=="}
_TWO = re.compile(rf"^({_NUM})\s*(≤|<)\s+(.+?)\s+(≤|<)\s*({_NUM})$")
_ONE = re.compile(rf"^(.+?)\s+(≤|<|≥|>|=)\s*({_NUM})$")


@dataclass(frozen=True)
class Bounds:
    """A parsed rule: ``lo (<|<=) x (<|<=) hi`` (``=``: ``lo = hi``, both inclusive)."""

    lhs: str
    lo: float = -math.inf
    lo_incl: bool = False
    hi: float = math.inf
    hi_incl: bool = False

    def holds(self, value: Any) -> bool:
        if value is None:
            return False
        v = float(value)
        if math.isnan(v):
            return False
        above = self.lo == -math.inf or (v >= self.lo if self.lo_incl else v > self.lo)
        below = self.hi == math.inf or (v <= self.hi if self.hi_incl else v < self.hi)
        return above and below


def parse_rule(rule: str) -> Bounds:
    """``"C3/C6 ≥ 100"`` -> :class:`Bounds`; a malformed rule raises ``ValueError``."""
    m = _TWO.match(rule.strip())
    if m:
        lo, op1, lhs, op2, hi = m.groups()
        return Bounds(lhs, float(lo), op1 == "≤", float(hi), op2 == "≤")
    m = _ONE.match(rule.strip())
    if not m:
        raise ValueError(f"malformed rule {rule!r} (expected 'x OP N' or 'A OP x OP B')")
    lhs, op, n = m.groups()
    x = float(n)
    if op == "=":
        return Bounds(lhs, x, True, x, True)
    if op in ("≥", ">"):
        return Bounds(lhs, lo=x, lo_incl=op == "≥")
    return Bounds(lhs, hi=x, hi_incl=op == "≤")


def rule_holds(rule: str, value: Any) -> bool:
    """Whether ``value`` satisfies ``rule`` (``None`` and NaN never do; ``inf`` is a number)."""
    return parse_rule(rule).holds(value)


def table_markdown() -> list[str]:
    """The wording table as markdown lines (for ``docs/claims.md``)."""
    lines = ["| the thesis's words | rule | why |", "|---|---|---|"]
    for w in WORDINGS.values():
        lines.append(f"| {w.words} | {w.form} | {w.reason} |")
    return lines
