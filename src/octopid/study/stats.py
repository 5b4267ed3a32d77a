"""Statistics of a study's per-flight table: summaries with confidence intervals.

* :func:`describe`: mean, median and the 5 % / 95 % quantiles of a metric, each with a
  bootstrap confidence interval (``scipy.stats.bootstrap``, percentile method, one set of
  resamples for the four statistics, a fixed generator: the numbers are reproducible).
* :func:`wilson`: a failure probability with its Wilson score interval
  (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``).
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
from scipy import stats

__all__ = ["describe", "wilson", "paired", "win_rate", "BOOTSTRAP", "CONFIDENCE"]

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


def _bootstrap(x, statistic, seed):
    """(point estimates, low, high) of a vector-valued statistic of the sample ``x``."""
    point = statistic(x)
    if x.size < 2 or np.all(x == x[0]):
        return point, point.copy(), point.copy()
    kw = dict(statistic=statistic, vectorized=True, method=BOOTSTRAP["method"],
              n_resamples=BOOTSTRAP["n_resamples"], confidence_level=CONFIDENCE, batch=100)
    try:
        res = stats.bootstrap((x,), rng=_rng(seed), **kw)
    except TypeError:  # scipy < 1.15 names the generator random_state
        res = stats.bootstrap((x,), random_state=_rng(seed), **kw)
    ci = res.confidence_interval
    return point, np.asarray(ci.low), np.asarray(ci.high)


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
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=CONFIDENCE,
                                                       method="wilson")
    return {"k": int(k), "n": int(n), "p": k / n, "ci": [float(ci.low), float(ci.high)],
            "method": "Wilson"}


def paired(a, b, seed: int = 0) -> dict:
    """Paired differences ``b - a`` over the flights where both values are finite.

    Returns ``n``, the means of ``a`` and ``b``, ``diff_mean`` and ``diff_median`` with
    bootstrap intervals, and the Wilcoxon signed-rank test (two-sided; zero differences
    dropped, scipy's default): ``wilcoxon_statistic``, ``wilcoxon_p``.
    """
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
                   wilcoxon_statistic=None, wilcoxon_p=None)
        return out
    point, lo, hi = _bootstrap(d, _two, seed)
    out["diff_mean"] = {"value": _value(point[0]), "ci": [_value(lo[0]), _value(hi[0])]}
    out["diff_median"] = {"value": _value(point[1]), "ci": [_value(lo[1]), _value(hi[1])]}
    if np.any(d != 0):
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
