"""Outcomes as probabilities: how often the boom holds, and whether that
changes with the time step.

A case whose boom is at its limit holds in some seeds and fails in others;
its outcome is then the probability of holding, estimated from k held runs
of n. `held_interval` gives the exact (Clopper-Pearson) interval of that
probability; `fisher_exact` the two-sided p-value of Fisher's exact test
that two sets of runs (the same case at two time steps) hold with the same
probability. A small p-value (below 0.05) says the outcome changed with dt;
a large one says the runs cannot tell the two apart, which with three seeds
a step is all that a 1-of-3 against 2-of-3 can say.

Pure Python (math.comb): no SciPy at run time.
"""
from __future__ import annotations

from math import comb


def binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k) for X ~ Binomial(n, p)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    return sum(comb(n, i) * p ** i * (1.0 - p) ** (n - i) for i in range(k + 1))


def _bisect(f, lo: float, hi: float, tol: float = 1e-12) -> float:
    """A root of the decreasing function f on [lo, hi] (f(lo) >= 0 >= f(hi))."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if f(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def held_interval(k: int, n: int, level: float = 0.9) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval at `level` for the
    probability of holding, from k held runs of n (0 <= k <= n, n >= 1)."""
    if not (isinstance(k, int) and isinstance(n, int) and n >= 1 and 0 <= k <= n):
        raise ValueError(f"held runs k = {k!r} of n = {n!r}: need integers with 0 <= k <= n and n >= 1")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level!r}: need 0 < level < 1")
    a = 0.5 * (1.0 - level)
    # lower: P(X >= k | p) = a, i.e. 1 - cdf(k - 1) = a; upper: cdf(k | p) = a (both monotone in p)
    lo = 0.0 if k == 0 else _bisect(lambda p: a - (1.0 - binom_cdf(k - 1, n, p)), 0.0, 1.0)
    hi = 1.0 if k == n else _bisect(lambda p: binom_cdf(k, n, p) - a, 0.0, 1.0)
    return lo, hi


def fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of Fisher's exact test on the 2 x 2 table
    [[k1, n1 - k1], [k2, n2 - k2]]: the probability, with the margins fixed,
    of a table no more likely than the one seen."""
    for name, k, n in (("k1", k1, n1), ("k2", k2, n2)):
        if not (isinstance(k, int) and isinstance(n, int) and n >= 1 and 0 <= k <= n):
            raise ValueError(f"{name} = {k!r} of {n!r}: need integers with 0 <= k <= n and n >= 1")
    held = k1 + k2
    total = n1 + n2
    denom = comb(total, held)
    lo, hi = max(0, held - n2), min(n1, held)
    probs = {x: comb(n1, x) * comb(n2, held - x) / denom for x in range(lo, hi + 1)}
    seen = probs[k1]
    return min(1.0, sum(q for q in probs.values() if q <= seen * (1.0 + 1e-9)))


def outcome_lines(rows: list[dict], level: float = 0.9) -> list[str]:
    """table4.md's outcome section: for each case and physics (the rows of
    one case, physics and feed start that differ in dt only), the runs held
    at each dt, largest first, with the interval of the probability of
    holding, and Fisher's p between the first two listed. rows:
    table4.collect's, with "runs" holding the summaries."""
    groups: dict[tuple, dict[float, list[dict]]] = {}
    for r in rows:
        if r.get("source") != "ticeboom" or not r.get("runs"):
            continue
        key = (r["discharge"], r["walls"], r.get("changed", ""), r.get("start", ""))
        groups.setdefault(key, {}).setdefault(r["dt"], []).extend(r["runs"])
    out = ["", "## Outcomes", "",
           f"Runs held of runs made, and the {100 * level:.0f} % exact (Clopper-Pearson) interval of the "
           "probability that the boom holds; p: Fisher's exact test that the two time steps hold equally "
           "often (below 0.05: the outcome changed with dt).", "",
           "| Q (m^3/s) | walls | changed | dt (s): held, interval | p |", "|---|---|---|---|---|"]
    for (q, walls, changed, _), by_dt in groups.items():
        cells, counts = [], []
        for dt in sorted(by_dt, reverse=True):
            runs = by_dt[dt]
            k, n = sum(1 for s in runs if s["boom_held"]), len(runs)
            lo, hi = held_interval(k, n, level)
            cells.append(f"{dt:g}: {k}/{n}, {lo:.2f}-{hi:.2f}")
            counts.append((k, n))
        p = f"{fisher_exact(*counts[0], *counts[1]):.2f}" if len(counts) >= 2 else ""
        out.append(f"| {q:.3f} | {walls} | {changed} | {'; '.join(cells)} | {p} |")
    return out
