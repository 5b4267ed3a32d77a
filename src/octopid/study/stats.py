"""Statistics of a study's per-flight table: summaries with confidence intervals.

* :func:`describe`: mean, median and the 5 % / 95 % quantiles of a metric, each with a
  bootstrap confidence interval (``scipy.stats.bootstrap``, percentile method, one set of
  resamples for the four statistics, a fixed generator: the numbers are reproducible).
* :func:`wilson`: a failure probability with its Wilson score interval
  (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``).

The bootstrap and the Wilson interval are scipy's computations written out here
(:func:`percentile_bootstrap`, :func:`wilson`), step for step, so that a study's summary
does not import ``scipy.stats`` (0.65-1.1 s of a 3.5 s ``octopid montecarlo``);
``tests/test_study_stats.py`` checks them against scipy bit for bit.  The paired tests
(Wilcoxon, the sign test, the normal quantile) import ``scipy.stats`` when called.
* :func:`paired`: the per-flight differences ``b - a`` of a metric between two arms flown
  with common random numbers: mean and median with bootstrap intervals and the Wilcoxon
  signed-rank test (``scipy.stats.wilcoxon``).
* :func:`win_rate`: which arm did better flight by flight (a completed flight beats a
  failed one; two completed flights compare their metric; two failures tie).
"""

from __future__ import annotations

import math
from typing import TypedDict

import numpy as np

__all__ = ["describe", "wilson", "paired", "win_rate", "degenerate", "hodges_lehmann", "sign_test",
           "ranked_failures", "paired_all", "tails", "holm", "reading", "BOOTSTRAP",
           "CONFIDENCE", "TAIL_QS", "SUGGEST", "identical_flights"]

CONFIDENCE = 0.95


class _Bootstrap(TypedDict):
    method: str
    n_resamples: int
    confidence_level: float


BOOTSTRAP: _Bootstrap = {"method": "percentile", "n_resamples": 1000,
                         "confidence_level": CONFIDENCE}
_STATS = ("mean", "median", "q05", "q95")


_QS = (0.5, 0.05, 0.95)


def _four(x, axis=-1):
    """Mean, median, 5 % and 95 % quantiles along ``axis`` (numpy's linear quantiles),
    from one partial sort for the three quantiles (the bootstrap's hot spot)."""
    x = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    n = x.shape[-1]
    pos = [q * (n - 1) for q in _QS]
    kth = sorted({int(np.floor(p)) for p in pos} | {min(int(np.floor(p)) + 1, n - 1) for p in pos})
    part = np.partition(x, kth, axis=-1)
    out = [np.mean(x, axis=-1)]
    for p in pos:
        lo = int(np.floor(p))
        hi = min(lo + 1, n - 1)
        a, b = part[..., lo], part[..., hi]
        out.append(a + (b - a) * (p - lo))
    return np.stack(out)


def _two(x, axis=-1):
    return np.stack([np.mean(x, axis=axis), np.median(x, axis=axis)])


def _rng(seed):
    return np.random.default_rng(np.random.SeedSequence(int(seed)))


def percentile_bootstrap(x, statistic, rng, n_resamples: int, batch: int,
                         confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """The two-sided percentile bootstrap interval (low, high) of ``statistic`` of the 1-D
    sample ``x``: ``scipy.stats.bootstrap((x,), statistic, vectorized=True,
    method="percentile", n_resamples=..., batch=..., confidence_level=..., rng=rng)``
    (scipy 1.17) without importing ``scipy.stats``, the same steps in the same order.

    ``n_resamples`` resamples of ``x`` drawn ``batch`` at a time as
    ``rng.integers(0, n, (batch, n))``; ``statistic(resamples, axis=-1)``; the interval is
    the ``alpha``, ``1 - alpha`` quantiles (``alpha = (1 - confidence) / 2``) of the
    bootstrap distribution by Hyndman and Fan's linear estimator (``scipy.stats.quantile``,
    ``method="linear"``: ``j + 1 = floor(p n + 1 - p)``, interpolation weight its
    fractional part).
    """
    n = x.shape[-1]
    theta = []
    for k in range(0, n_resamples, batch):
        i = rng.integers(0, n, (min(batch, n_resamples - k), n), dtype="int64")
        theta.append(statistic(x[..., i], axis=-1))
    y = np.sort(np.concatenate(theta, axis=-1), axis=-1)
    alpha = np.asarray((1 - confidence) / 2, dtype=y.dtype)
    p = np.broadcast_to(np.stack((alpha, 1 - alpha), axis=-1), y.shape[:-1] + (2,))
    m = np.asarray(y.shape[-1], dtype=y.dtype)
    jg = p * m + (1 - p)
    jp1 = jg // 1
    j = jp1 - 1
    g = jg % 1
    g[j < 0] = 0
    j = np.clip(j, 0.0, m - 1)
    jp1 = np.clip(jp1, 0.0, m - 1)
    ci = ((1 - g) * np.take_along_axis(y, j.astype(np.int64), axis=-1)
          + g * np.take_along_axis(y, jp1.astype(np.int64), axis=-1))
    ci[np.isnan(y).any(axis=-1)] = np.nan  # scipy's nan_policy="propagate"
    return ci[..., 0], ci[..., 1]


def _bootstrap(x, statistic, seed):
    """(point estimates, low, high) of a vector-valued statistic of the sample ``x``."""
    point = statistic(x)
    if x.size < 2 or np.all(x == x[0]):
        return point, point.copy(), point.copy()
    lo, hi = percentile_bootstrap(x, statistic, _rng(seed), BOOTSTRAP["n_resamples"], 100,
                                  CONFIDENCE)
    return point, lo, hi


def _value(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def describe(values, seed: int = 0) -> dict:
    """Mean, median, 5 % and 95 % quantiles of the finite ``values``, each with a bootstrap
    interval: ``{"n": n, "mean": {"value": v, "ci": [lo, hi]}, ...}`` (None without data)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    out: dict = {"n": int(x.size)}
    if x.size == 0:
        for s in _STATS:
            out[s] = {"value": None, "ci": [None, None]}
        return out
    point, lo, hi = _bootstrap(x, _four, seed)
    for j, s in enumerate(_STATS):
        out[s] = {"value": _value(point[j]), "ci": [_value(lo[j]), _value(hi[j])]}
    return out


def wilson(k: int, n: int) -> dict:
    """Probability ``k / n`` with its Wilson score interval at :data:`CONFIDENCE`."""
    if n == 0:
        return {"k": 0, "n": 0, "p": None, "ci": [None, None], "method": "Wilson"}
    from scipy.special import ndtri  # 0.1 s, not scipy.stats' 0.65-1.1 s

    # scipy.stats.binomtest(k, n).proportion_ci(method="wilson") (scipy 1.17), written
    # out: Newcombe (1998), method 3, the score interval without continuity correction
    kk, nn = int(k), int(n)
    p = kk / nn
    z = ndtri(0.5 + 0.5 * CONFIDENCE)
    denom = 2 * (nn + z**2)
    center = (2 * nn * p + z**2) / denom
    delta = z / denom * math.sqrt(4 * nn * p * (1 - p) + z**2)
    lo = 0.0 if kk == 0 else center - delta
    hi = 1.0 if kk == nn else center + delta
    return {"k": kk, "n": nn, "p": k / n, "ci": [float(lo), float(hi)], "method": "Wilson"}


def paired(a, b, seed: int = 0) -> dict:
    """Paired differences ``b - a`` over the flights where both values are finite.

    Returns ``n``, the means of ``a`` and ``b``, ``diff_mean`` and ``diff_median`` with
    bootstrap intervals, and the Wilcoxon signed-rank test (two-sided; zero differences
    dropped, scipy's default): ``wilcoxon_statistic``, ``wilcoxon_p``.  ``degenerate`` says
    why there is nothing to test (:func:`degenerate`; then no p-value and no interval).
    """
    from scipy import stats

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    d = b - a
    out: dict = {"n": int(d.size), "a_mean": _value(a.mean()) if d.size else None,
                 "b_mean": _value(b.mean()) if d.size else None}
    if d.size == 0:
        out.update(diff_mean={"value": None, "ci": [None, None]},
                   diff_median={"value": None, "ci": [None, None]},
                   wilcoxon_statistic=None, wilcoxon_p=None, degenerate="no flight both completed")
        return out
    point, lo, hi = _bootstrap(d, _two, seed)
    out["diff_mean"] = {"value": _value(point[0]), "ci": [_value(lo[0]), _value(hi[0])]}
    out["diff_median"] = {"value": _value(point[1]), "ci": [_value(lo[1]), _value(hi[1])]}
    out["degenerate"] = degenerate(a, b)
    if out["degenerate"] is not None:  # nothing to test: no p-value, no interval
        out["diff_mean"]["ci"] = [None, None]
        out["diff_median"]["ci"] = [None, None]
        out["wilcoxon_statistic"] = out["wilcoxon_p"] = None
    elif np.any(d != 0):
        w = stats.wilcoxon(a, b)
        out["wilcoxon_statistic"] = _value(w.statistic)
        out["wilcoxon_p"] = _value(w.pvalue)
    else:  # identical flights: nothing to test
        out["wilcoxon_statistic"] = None
        out["wilcoxon_p"] = 1.0
    return out


def win_rate(a_metric, a_failed, b_metric, b_failed) -> dict:
    """Shares of flights where ``a`` beats ``b``, ``b`` beats ``a``, and ties.

    A completed flight beats a failed one, two failures tie, and two completed flights
    compare ``metric`` (smaller is better; equal values tie).
    """
    am = np.asarray(a_metric, dtype=float)
    bm = np.asarray(b_metric, dtype=float)
    af = np.asarray(a_failed, dtype=bool)
    bf = np.asarray(b_failed, dtype=bool)
    both = ~af & ~bf
    a_wins = (~af & bf) | (both & (am < bm))
    b_wins = (af & ~bf) | (both & (bm < am))
    n = am.size
    ties = n - int(a_wins.sum()) - int(b_wins.sum())
    return {"n": int(n), "a_wins": int(a_wins.sum()) / n if n else None,
            "b_wins": int(b_wins.sum()) / n if n else None, "ties": ties / n if n else None}


# --------------------------------------------------------------------------------------------
# Every flight counted, multiplicity, degenerate samples
# --------------------------------------------------------------------------------------------


def degenerate(a, b) -> str | None:
    """Why a paired comparison of ``a`` and ``b`` has nothing to test, or None.

    ``a`` or ``b`` constant over the flights (an arm's flights identical), or every paired
    difference equal: a p-value and an interval would only restate the constant.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.size == 0:
        return "no flight to compare"
    for label, x in (("a", a), ("b", b)):
        if a.size > 1 and _constant(x):
            return f"arm {label}'s {x.size} flights are identical"
    d = b - a
    if _constant(d):
        return f"the {d.size} paired differences are all equal"
    return None


#: what to vary when a study's flights do not differ (``compare`` and ``montecarlo`` say it)
SUGGEST = ("vary a condition, e.g. --vary airframe.mass_kg=uniform(7.5, 10.5), or fly a "
           "scenario with sensor noise or wind")


def identical_flights(status, columns) -> str | None:
    """Why a study's flights tell nothing apart (every flight identical), or None.

    ``status`` holds each flight's outcome and ``columns`` its metrics (one array each); the
    flights are identical when there are two or more, one outcome, and every column is
    constant over them (NaN ignored, :func:`_constant`): quantiles and intervals would only
    restate one flight.
    """
    st = np.asarray(status)
    if st.size < 2 or np.any(st != st[0]):
        return None
    if not all(_constant(np.asarray(c, dtype=float)) for c in columns):
        return None
    return (f"the {st.size} flights are identical (nothing varied them): the statistics "
            f"restate one flight; {SUGGEST}")


def _constant(x: np.ndarray) -> bool:
    """All values equal (to 1e-12 of their size: the rounding of one subtraction)."""
    x = x[~np.isnan(x)]
    if x.size == 0 or np.all(x == x[0]):
        return True
    if not np.all(np.isfinite(x)):
        return False
    return bool(np.ptp(x) <= 1e-12 * float(np.abs(x).max()))


def hodges_lehmann(d, confidence: float = CONFIDENCE) -> dict:
    """The Hodges-Lehmann estimate of the paired differences ``d`` (the median of the Walsh
    averages ``(d_i + d_j) / 2``, ``i <= j``) with its distribution-free interval: the
    ``k``-th smallest and largest Walsh averages, ``k`` from the Wilcoxon signed-rank
    statistic's normal approximation ``n(n+1)/4 - z sqrt(n(n+1)(2n+1)/24)`` (at least 1)."""
    from scipy import stats

    d = np.sort(np.asarray(d, dtype=float))
    n = d.size
    if n == 0:
        return {"value": None, "ci": [None, None], "k": None}
    i, j = np.triu_indices(n)
    w = np.sort((d[i] + d[j]) / 2.0)
    big = w.size
    z = stats.norm.ppf(0.5 + confidence / 2.0)
    k = int(np.floor(n * (n + 1) / 4.0 - z * math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0)))
    k = min(max(k, 1), (big + 1) // 2)
    return {"value": _value(np.median(w)), "ci": [_value(w[k - 1]), _value(w[big - k])],
            "k": k}


def sign_test(d) -> dict:
    """The two-sided exact sign test of the paired differences ``d`` (zeros dropped):
    ``b_worse`` (d > 0), ``b_better`` (d < 0), ``ties`` and ``p``."""
    from scipy import stats

    d = np.asarray(d, dtype=float)
    pos, neg = int((d > 0).sum()), int((d < 0).sum())
    p = float(stats.binomtest(pos, pos + neg).pvalue) if pos + neg else None
    return {"b_worse": pos, "b_better": neg, "ties": int(d.size - pos - neg), "p": p}


def ranked_failures(a, a_failed, b, b_failed) -> tuple[np.ndarray, np.ndarray, float]:
    """Both arms' values with every failed flight set to one penalty value worse than any
    completed flight of either arm: ``P = max + (max - min) + 1`` over the completed values,
    so a pair with one failure has a larger ``|b - a|`` than any pair of completed flights
    and two failures tie.  Returns ``(a, b, P)``."""
    a = np.asarray(a, dtype=float).copy()
    b = np.asarray(b, dtype=float).copy()
    af = np.asarray(a_failed, dtype=bool) | ~np.isfinite(a)
    bf = np.asarray(b_failed, dtype=bool) | ~np.isfinite(b)
    done = np.concatenate([a[~af], b[~bf]])
    top, low = (float(done.max()), float(done.min())) if done.size else (0.0, 0.0)
    penalty = top + (top - low) + 1.0
    a[af] = penalty
    b[bf] = penalty
    return a, b, penalty


def _degenerate_all(xa, af, xb, bf) -> str | None:
    """:func:`degenerate` of the ranked values, except that an arm whose every flight failed
    is not "identical flights": against a varied other arm its pairs still differ (n wins
    of the other arm in a sign test, p = 2^(1 - n))."""
    for label, x, f in (("a", xa, af), ("b", xb, bf)):
        if x.size > 1 and not f.all() and _constant(x):
            return f"arm {label}'s {x.size} flights are identical"
    d = xb - xa
    if d.size == 0:
        return "no flight to compare"
    if _constant(d):
        return f"the {d.size} paired differences are all equal"
    return None


def paired_all(a, a_failed, b, b_failed, seed: int = 0) -> dict:
    """The paired comparison over every flight, a failure ranked worse than any completed
    flight (:func:`ranked_failures`): the sign test, the Wilcoxon signed-rank test, the
    median paired difference with its Hodges-Lehmann interval, and the tails
    (:func:`tails`).  Differences that involve a failure are in penalty units: a
    value or bound beyond the completed range (``|x| > max - min``) means "set by
    failures" (``*_by_failures``)."""
    from scipy import stats

    af = np.asarray(a_failed, dtype=bool)
    bf = np.asarray(b_failed, dtype=bool)
    xa, xb, penalty = ranked_failures(a, af, b, bf)
    d = xb - xa
    out: dict = {"n": int(d.size), "penalty": _value(penalty),
                 "failure_pairs": {"a_only": int((af & ~bf).sum()),
                                   "b_only": int((~af & bf).sum()), "both": int((af & bf).sum())},
                 "degenerate": _degenerate_all(xa, af, xb, bf)}
    out["sign"] = sign_test(d)
    hl = hodges_lehmann(d)
    out["median_diff"] = {"value": _value(np.median(d)) if d.size else None}
    out["hodges_lehmann"] = hl
    # the completed range max - min (P = max + (max - min) + 1, min the smallest value)
    span = (penalty - 1.0 - (float(min(xa.min(), xb.min())) if d.size else 0.0)) / 2.0
    out["completed_span"] = _value(span)  # |b - a| of two completed flights is at most this
    out["hodges_lehmann"]["by_failures"] = bool(
        d.size and any(v is not None and abs(v) > span for v in (hl["value"], *hl["ci"])))
    if out["degenerate"] is None and np.any(d != 0):
        w = stats.wilcoxon(xa, xb)
        out["wilcoxon_statistic"], out["wilcoxon_p"] = _value(w.statistic), _value(w.pvalue)
    else:
        out["wilcoxon_statistic"] = out["wilcoxon_p"] = None
        out["sign"]["p"] = None
        out["hodges_lehmann"].update(ci=[None, None])
    out["tails"] = tails(np.where(af, np.inf, xa), np.where(bf, np.inf, xb), seed=seed,
                         skip=out["degenerate"] is not None)
    return out


TAIL_QS = (0.90, 0.95)


def _quantiles(x, axis=-1):
    return np.quantile(x, TAIL_QS, axis=axis, method="inverted_cdf")


def tails(a, b, seed: int = 0, skip: bool = False) -> dict:
    """The 90 % and 95 % quantiles of each arm (an actual flight's value, ``inverted_cdf``;
    a failed flight is ``+inf``, written ``None`` with ``a_failed`` / ``b_failed``) and the
    paired percentile-bootstrap interval of their difference ``b - a`` (flights resampled
    in pairs; two failed quantiles differ by 0)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    out = {}
    n = a.size
    qa, qb = (_quantiles(a), _quantiles(b)) if n else (np.full(2, np.nan), np.full(2, np.nan))
    if n > 1 and not skip:
        rng = _rng(seed)
        idx = rng.integers(0, n, size=(BOOTSTRAP["n_resamples"], n))
        da, db = _quantiles(a[idx], axis=1), _quantiles(b[idx], axis=1)
        with np.errstate(invalid="ignore"):
            dd = db - da
        dd[np.isnan(dd)] = 0.0  # both quantiles are failures
        alpha = (1.0 - CONFIDENCE) / 2.0
        lo = np.quantile(dd, alpha, axis=1, method="inverted_cdf")
        hi = np.quantile(dd, 1.0 - alpha, axis=1, method="inverted_cdf")
    else:
        lo = hi = np.full(2, np.nan)
    for j, q in enumerate(TAIL_QS):
        with np.errstate(invalid="ignore"):
            diff = float(qb[j] - qa[j])
        out[f"q{round(100 * q)}"] = {
            "a": _value(qa[j]), "b": _value(qb[j]),
            "a_failed": bool(np.isposinf(qa[j])), "b_failed": bool(np.isposinf(qb[j])),
            "diff": {"value": _value(diff),
                     "ci": [None, None] if skip else [_bound(lo[j]), _bound(hi[j])]}}
    return out


def _bound(v) -> float | str | None:
    """A bootstrap bound: a number, or ``"+failures"`` / ``"-failures"`` when failed
    flights set it (infinite)."""
    v = float(v)
    if math.isnan(v):
        return None
    if math.isinf(v):
        return "+failures" if v > 0 else "-failures"
    return v


def holm(pvalues: dict) -> dict:
    """Holm's step-down adjusted p-values of ``{name: p}`` (None entries are left out
    of the family and stay None): ``p_(i) * (m - i + 1)``, made monotone, capped at 1."""
    named = [(k, float(p)) for k, p in pvalues.items() if p is not None]
    named.sort(key=lambda kv: kv[1])
    m = len(named)
    out: dict = {k: None for k in pvalues}
    run = 0.0
    for i, (k, p) in enumerate(named):
        run = max(run, min(1.0, (m - i) * p))
        out[k] = run
    return out


def reading(metric: str, interval, p_adjusted, *, what: str = "median paired difference",
            alpha: float = 1.0 - CONFIDENCE, tail: dict | None = None,
            degenerate_reason: str | None = None) -> str:
    """The sentence a table's row supports, generated from its numbers only.

    ``interval`` is the ``[low, high]`` of ``what`` (b - a); ``p_adjusted`` the adjusted
    (Holm) p of the test.  "differs significantly" only when the test (p < alpha) and the
    interval (0 outside) agree; "does not differ" only when the interval contains 0 and the
    test does not reject; otherwise what each measure shows.  ``tail`` (a :func:`tails`
    entry) adds the tail when its interval excludes 0.
    """
    if degenerate_reason:
        return f"{metric}: not tested, {degenerate_reason}."
    lo_, hi_ = (interval or (None, None))
    words = []
    known = lo_ is not None and hi_ is not None
    lo = float(lo_) if lo_ is not None else math.nan
    hi = float(hi_) if hi_ is not None else math.nan
    below = known and hi < 0
    above = known and lo > 0
    sig = p_adjusted is not None and p_adjusted < alpha
    side = "lower (better) in b" if below else "higher (worse) in b"
    span = f"[{lo:+.3g}, {hi:+.3g}]" if known else "n/a"
    ptext = "n/a" if p_adjusted is None else f"{p_adjusted:.3g}"
    if sig and (below or above):
        words.append(f"{metric} differs significantly: {side} (the {what}'s interval {span} "
                     f"excludes 0, adjusted p = {ptext})")
    elif not sig and known and lo <= 0 <= hi:
        words.append(f"{metric} does not differ detectably (the {what}'s interval {span} "
                     f"contains 0, adjusted p = {ptext})")
    elif below or above:
        words.append(f"{metric}: the {what} is {side} (interval {span} excludes 0), but the "
                     f"adjusted test does not reject (p = {ptext}): the measures disagree")
    elif sig:
        words.append(f"{metric}: the adjusted test rejects (p = {ptext}), but the {what}'s "
                     f"interval {span} contains 0: the difference is elsewhere in the "
                     "distribution, not in the typical flight")
    else:
        words.append(f"{metric}: no interval (adjusted p = {ptext})")
    if tail:
        for q, t in tail.items():
            tl, th = t["diff"]["ci"]
            if _positive(tl):
                words.append(f"its {q[1:]} % quantile is worse in b (b - a interval "
                             f"[{_fmt_bound(tl)}, {_fmt_bound(th)}])")
            elif _negative(th):
                words.append(f"its {q[1:]} % quantile is worse in a (b - a interval "
                             f"[{_fmt_bound(tl)}, {_fmt_bound(th)}])")
    return "; ".join(words) + "."


def _positive(v) -> bool:
    return v == "+failures" or (isinstance(v, float | int) and v > 0)


def _negative(v) -> bool:
    return v == "-failures" or (isinstance(v, float | int) and v < 0)


def _fmt_bound(v) -> str:
    return v if isinstance(v, str) else "n/a" if v is None else f"{v:+.3g}"
