"""Figures of a study: the binned data (computed once here), drawn as PNG by matplotlib
(Agg, no pyplot state; each file written atomically) and as interactive charts on the
study page (:mod:`.page`).

Computations, shared by both:

* :func:`completed_metric`, :func:`histogram_edges`, :func:`ecdf`: the metric over the
  completed flights, common histogram bins of every arm (log-spaced when the values span
  more than two decades) and the empirical CDF;
* :func:`binned`: the metric (median and interquartile range per bin) and the failure rate
  (with its Wilson interval) against one varied key; continuous keys in equal-count bins,
  discrete keys one bin per value;
* :func:`failure_pairs`, :func:`failure_grid`: the failure rate over pairs of varied keys
  (2-D bins of equal width);
* :func:`difference_window`: the range of paired differences the histogram shows.

A failure is a mission failure (:func:`failed`): a flight the ``[criteria]`` judge
``fail`` (diverged, crashed, or beyond the error or tilt limits; :func:`failure_counts` says
by which limit), not only a divergence; the metric is drawn over the completed flights.

PNG figures:

* :func:`error_distribution`: histogram and empirical CDF of a metric (the tracking error)
  over the completed flights, one colour per arm;
* :func:`versus_parameter`: the metric (median and interquartile band per bin, and every
  flight as a dot) and the failure rate (with its Wilson interval) against one varied key;
* :func:`failure_maps`: the failure rate over each pair of varied keys;
* :func:`paired_scatter`: arm ``b`` against arm ``a`` flight by flight, and the histogram
  of the paired differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..output.files import atomic_write
from .criteria import LIMITS
from .stats import wilson

__all__ = ["axis_name", "AXIS_NAME_MAX", "error_distribution", "versus_parameter",
           "failure_maps", "paired_scatter",
           "completed_metric", "completed", "failed", "failure_counts", "histogram_edges",
           "ecdf", "wide", "Binned", "binned",
           "FailureGrid", "failure_pairs", "failure_grid", "difference_window", "QUANTILE_LINES"]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
_DPI = 120
#: quantiles marked on the empirical CDF, with their matplotlib line style
QUANTILE_LINES = ((0.05, ":"), (0.5, "--"), (0.95, ":"))


def _figure(w, h):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _save(fig, path: Path) -> Path:
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=_DPI)
    return Path(path)


# --------------------------------------------------------------------------------------------
# The data of the figures
# --------------------------------------------------------------------------------------------


def failed(df: Any) -> np.ndarray:
    """Whether each flight of a per-flight table failed its mission: ``mission == "fail"``
    (judged by the ``[criteria]``: diverged, crashed or beyond an error or tilt limit) in a
    judged table, else (an unjudged one) a status other than ``ok``."""
    if "mission" in df:
        return (df["mission"] == "fail").to_numpy()
    return (df["status"] != "ok").to_numpy()


def completed(df: Any) -> np.ndarray:
    """Whether each flight of a per-flight table completed (status ``ok``; it may still
    have failed its mission by a limit)."""
    return (df["status"] == "ok").to_numpy()


def failure_counts(df: Any) -> str:
    """``"12 of 200 flights failed their mission (diverged 3, max_error_m 9)"``: how many
    failed and by which limit (``mission_limit``); without it, how many did not complete."""
    fl = failed(df)
    text = f"{int(fl.sum())} of {fl.size} flights failed"
    if "mission_limit" not in df:
        return text + " (diverged or crashed)"
    lim = df["mission_limit"].to_numpy()[fl]
    by = ", ".join(f"{k} {int((lim == k).sum())}" for k in LIMITS if (lim == k).any())
    return text + " their mission" + (f" ({by})" if by else "")


def completed_metric(df: Any, metric: str) -> np.ndarray:
    """The finite values of ``metric`` over the completed flights of a per-flight table."""
    x = df[metric].to_numpy(dtype=float)
    x = x[completed(df)]
    return x[np.isfinite(x)]


def wide(v: np.ndarray) -> bool:
    """Whether positive values span more than two decades (then drawn on a log scale)."""
    return v.size > 1 and float(v.min()) > 0 and float(v.max()) > 100 * float(v.min())


def histogram_edges(values: list[np.ndarray], n_bins: int = 40) -> tuple[np.ndarray, bool] | None:
    """Common histogram bin edges of several samples, and whether they are log-spaced
    (:func:`wide`); ``None`` without any value."""
    allv = np.concatenate(values) if values else np.empty(0)
    if allv.size == 0:
        return None
    lo, hi = float(allv.min()), float(allv.max())
    if wide(allv):
        return np.geomspace(lo, hi, n_bins + 1), True
    return np.linspace(lo, hi if hi > lo else lo + 1e-12, n_bins + 1), False


def ecdf(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The empirical CDF of ``v``: sorted values and the share of values <= each."""
    xs = np.sort(np.asarray(v, dtype=float))
    return xs, np.arange(1, xs.size + 1) / max(xs.size, 1)


def _bins(x: np.ndarray, discrete: bool):
    """(bin index per value, bin centres, bin labels) for a varied key's values."""
    uniq = np.unique(x)
    if discrete or uniq.size <= 12:
        idx = np.searchsorted(uniq, x)
        return idx, uniq.astype(float), [f"{u:g}" for u in uniq]
    nb = int(min(10, max(3, x.size // 20)))
    edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, nb + 1)))
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    centres = 0.5 * (edges[:-1] + edges[1:])
    return idx, centres, None


@dataclass
class Binned:
    """A metric and the failure rate against one varied key, per bin (arrays of one value
    per bin; NaN where a bin has no completed flight)."""

    centres: np.ndarray  #: bin centres (the values, for a discrete key)
    ticks: list[str] | None  #: labels of a discrete key's values, else None
    median: np.ndarray  #: median of the metric over the bin's completed flights
    q1: np.ndarray  #: its 25 % quantile
    q3: np.ndarray  #: its 75 % quantile
    rate: np.ndarray  #: failure rate of the bin
    lo: np.ndarray  #: Wilson 95 % interval of the failure rate, low end
    hi: np.ndarray  #: and high end
    flights: np.ndarray  #: flights in the bin
    x: np.ndarray  #: every flight's value of the key
    m: np.ndarray  #: every flight's metric
    ok: np.ndarray  #: whether the flight completed with a finite metric


def binned(df: Any, key: str, metric: str, discrete: bool) -> Binned:
    """:class:`Binned` data of ``metric`` and the failure rate against ``key``."""
    x = df[key].to_numpy(dtype=float)
    m = df[metric].to_numpy(dtype=float)
    fl = failed(df)
    idx, centres, ticks = _bins(x, discrete)
    ok = completed(df) & np.isfinite(m)
    nb = centres.size
    med, q1, q3, rate, lo, hi = (np.full(nb, np.nan) for _ in range(6))
    count = np.zeros(nb, dtype=np.int64)
    for b in range(nb):
        sel = idx == b
        v = m[sel & ok]
        if v.size:
            med[b] = np.median(v)
            q1[b] = np.quantile(v, 0.25)
            q3[b] = np.quantile(v, 0.75)
        count[b] = int(sel.sum())
        w = wilson(int(fl[sel].sum()), int(sel.sum()))
        if w["p"] is not None:
            rate[b], lo[b], hi[b] = w["p"], w["ci"][0], w["ci"][1]
    return Binned(centres=centres, ticks=ticks, median=med, q1=q1, q3=q3, rate=rate, lo=lo,
                  hi=hi, flights=count, x=x, m=m, ok=ok)


def failure_pairs(keys: list[str], max_keys: int = 4) -> list[tuple[str, str]]:
    """The pairs of the first ``max_keys`` varied keys a failure map shows."""
    keys = list(keys)[:max_keys]
    return [(a, b) for i, a in enumerate(keys) for b in keys[i + 1:]]


@dataclass
class FailureGrid:
    """The failure rate over 2-D bins of two varied keys (``rate[i, j]``: bin ``i`` of key
    ``a``, bin ``j`` of key ``b``; NaN in an empty bin)."""

    edges_a: np.ndarray
    edges_b: np.ndarray
    rate: np.ndarray
    flights: np.ndarray  #: flights per bin

    @property
    def centres_a(self) -> np.ndarray:
        return 0.5 * (self.edges_a[:-1] + self.edges_a[1:])

    @property
    def centres_b(self) -> np.ndarray:
        return 0.5 * (self.edges_b[:-1] + self.edges_b[1:])


def failure_grid(df: Any, ka: str, kb: str, bins: int = 8) -> FailureGrid:
    """The failure rate of a per-flight table over ``bins`` x ``bins`` equal-width bins of
    the varied keys ``ka`` and ``kb``."""
    fl = failed(df).astype(float)
    xa = df[ka].to_numpy(dtype=float)
    xb = df[kb].to_numpy(dtype=float)
    ea = np.linspace(xa.min(), xa.max() if xa.max() > xa.min() else xa.min() + 1, bins + 1)
    eb = np.linspace(xb.min(), xb.max() if xb.max() > xb.min() else xb.min() + 1, bins + 1)
    n, _, _ = np.histogram2d(xa, xb, bins=(ea, eb))
    k, _, _ = np.histogram2d(xa, xb, bins=(ea, eb), weights=fl)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n > 0, k / n, np.nan)
    return FailureGrid(edges_a=ea, edges_b=eb, rate=rate, flights=n.astype(np.int64))


def difference_window(d: np.ndarray) -> tuple[float, float]:
    """The range of paired differences a histogram shows: the 1-99 % quantiles from 100
    flights on (a few outliers would squash the rest), else all of them."""
    d = np.asarray(d, dtype=float)
    if d.size >= 100:
        lo, hi = np.quantile(d, [0.01, 0.99])
        return float(lo), float(hi)
    return float(d.min()), float(d.max())


# --------------------------------------------------------------------------------------------
# PNG figures
# --------------------------------------------------------------------------------------------


def _no_data(ax, text="no completed flight"):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)


def error_distribution(dfs: dict, metric: str, label: str, path) -> Path:
    """Histogram and empirical CDF of ``metric`` over each arm's completed flights."""
    fig = _figure(10, 4)
    ax_h, ax_c = fig.subplots(1, 2)
    values = {arm: completed_metric(df, metric) for arm, df in dfs.items()}
    hist = histogram_edges(list(values.values()))
    if hist is None:
        _no_data(ax_h)
        _no_data(ax_c)
    else:
        bins, log = hist
        if log:
            ax_h.set_xscale("log")
            ax_c.set_xscale("log")
        for j, (arm, v) in enumerate(values.items()):
            c = _COLORS[j % len(_COLORS)]
            n_all = len(dfs[arm])
            lab = f"{arm} ({v.size} of {n_all} completed)"
            ax_h.hist(v, bins=bins, color=c, alpha=0.55, label=lab)
            if not v.size:  # this arm completed no flight: its legend says so, no curve
                continue
            xs, ps = ecdf(v)
            ax_c.step(xs, ps, where="post", color=c, label=arm)
            for q, ls in QUANTILE_LINES:
                ax_c.axvline(np.quantile(v, q), color=c, ls=ls, lw=0.8)
        ax_h.legend(fontsize=8)
        ax_c.legend(fontsize=8, loc="lower right")
    ax_h.set_xlabel(label)
    ax_h.set_ylabel("flights")
    ax_h.set_title(f"distribution of {label}")
    ax_c.set_xlabel(label)
    ax_c.set_ylabel("share of completed flights")
    ax_c.set_title("empirical CDF (dotted: 5 / 95 %, dashed: median)")
    ax_c.grid(alpha=0.3)
    return _save(fig, path)


def versus_parameter(dfs: dict, key: str, metric: str, label: str, discrete: bool,
                     path) -> Path:
    """The metric and the failure rate of each arm against the varied ``key`` (binned)."""
    fig = _figure(8, 6.5)
    ax_m, ax_f = fig.subplots(2, 1, sharex=True)
    for j, (arm, df) in enumerate(dfs.items()):
        c = _COLORS[j % len(_COLORS)]
        bd = binned(df, key, metric, discrete)
        ax_m.plot(bd.x[bd.ok], bd.m[bd.ok], ".", ms=2, color=c, alpha=0.25, rasterized=True)
        ax_m.plot(bd.centres, bd.median, "o-", color=c, label=f"{arm}: median per bin")
        ax_m.fill_between(bd.centres, bd.q1, bd.q3, color=c, alpha=0.2, label=f"{arm}: 25-75 %")
        err = np.array([bd.rate - bd.lo, bd.hi - bd.rate])
        ax_f.errorbar(bd.centres, bd.rate, yerr=err, fmt="o-", color=c, capsize=3,
                      label=f"{arm}: {failure_counts(df)} (Wilson 95 %)")
        if bd.ticks is not None and j == 0:
            ax_f.set_xticks(bd.centres, bd.ticks)
    allm = np.concatenate([completed_metric(df, metric) for df in dfs.values()])
    if wide(allm):
        ax_m.set_yscale("log")
    ax_m.set_ylabel(label)
    ax_m.set_title(f"{label} and mission failure rate against {key}")
    ax_m.legend(fontsize=8)
    ax_m.grid(alpha=0.3)
    ax_f.set_ylabel("mission failure rate")
    ax_f.set_xlabel(key)
    ax_f.set_ylim(-0.02, 1.02)
    ax_f.legend(fontsize=8)
    ax_f.grid(alpha=0.3)
    return _save(fig, path)


#: the longest arm name an axis label shows whole (characters)
AXIS_NAME_MAX = 48


def axis_name(name: str, limit: int = AXIS_NAME_MAX) -> str:
    """An arm's name short enough for an axis: ``preset [b: 12 overrides]`` when its list of
    ``--set-b`` overrides would overflow (the page and study.json give them in full)."""
    if len(name) <= limit:
        return name
    base, sep, rest = name.partition(" [")
    if sep and rest.endswith("]") and ": " in rest:
        label, _, items = rest[:-1].partition(": ")
        n = items.count(", ") + 1
        short = f"{base} [{label}: {n} override{'s' if n > 1 else ''}]"
        if len(short) <= limit:
            return short
    return name[:limit - 3] + "..."


def failure_maps(df, keys: list, path, title: str = "", max_keys: int = 4,
                 bins: int = 8) -> Path | None:
    """Failure rate over each pair of the first ``max_keys`` varied keys (2-D bins of equal
    width; empty bins blank).  ``None`` when fewer than two keys are varied."""
    pairs = failure_pairs(keys, max_keys)
    if not pairs:
        return None
    ncol = min(3, len(pairs))
    nrow = -(-len(pairs) // ncol)
    fig = _figure(4.2 * ncol + 0.8, 3.6 * nrow)
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    mesh = None
    for ax, (ka, kb) in zip(axes, pairs, strict=False):
        g = failure_grid(df, ka, kb, bins)
        mesh = ax.pcolormesh(g.edges_a, g.edges_b, g.rate.T, vmin=0.0, vmax=1.0, cmap="Reds")
        ax.set_xlabel(ka)
        ax.set_ylabel(kb)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axes[:len(pairs)]), label="mission failure rate")
    fig.suptitle(title or f"mission failure rate over pairs of varied keys "
                 f"({failure_counts(df)})")
    return _save(fig, path)


def paired_scatter(a, b, label: str, names: tuple, path) -> Path:
    """Arm ``b``'s metric against arm ``a``'s per flight, and the histogram of ``b - a``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    fig = _figure(10, 4.2)
    ax_s, ax_d = fig.subplots(1, 2)
    if not ok.any():
        _no_data(ax_s, "no flight completed in both")
        _no_data(ax_d, "no flight completed in both")
    else:
        ax_s.plot(a[ok], b[ok], ".", ms=3, alpha=0.4, rasterized=True)
        lo = float(min(a[ok].min(), b[ok].min()))
        hi = float(max(a[ok].max(), b[ok].max()))
        ax_s.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="equal")
        if lo > 0:
            ax_s.set_xscale("log")
            ax_s.set_yscale("log")
        ax_s.legend(fontsize=8)
        d = b[ok] - a[ok]
        lo_d, hi_d = difference_window(d)
        inside = (d >= lo_d) & (d <= hi_d)
        ax_d.hist(d[inside], bins=41, color="tab:purple", alpha=0.7)
        ax_d.axvline(0.0, color="k", lw=0.8)
        ax_d.axvline(float(np.median(d)), color="tab:purple", ls="--", lw=1.0, label="median")
        ax_d.legend(fontsize=8)
        if (~inside).any():
            ax_d.text(0.02, 0.95, f"{int((~inside).sum())} flights outside the 1-99 % range "
                      "shown", transform=ax_d.transAxes, fontsize=8, va="top")
    na, nb = (axis_name(n) for n in names)
    ax_s.set_xlabel(na)
    ax_s.set_ylabel(nb)
    ax_s.set_title(f"{label}, flight by flight")
    ax_s.grid(alpha=0.3)
    ax_d.set_xlabel(f"{nb} - {na} (same unit)")
    ax_d.set_ylabel("flights completed by both")
    ax_d.set_title("paired differences (same conditions and seed)")
    return _save(fig, path)
