"""Figures of a study (matplotlib, Agg, no pyplot state; each file written atomically).

* :func:`error_distribution`: histogram and empirical CDF of a metric (the tracking error)
  over the completed flights, one colour per arm;
* :func:`versus_parameter`: the metric (median and interquartile band per bin, and every
  flight as a dot) and the failure rate (with its Wilson interval) against one varied key;
  continuous keys in equal-count bins, discrete keys one bin per value;
* :func:`failure_maps`: the failure rate over each pair of varied keys (2-D bins);
* :func:`paired_scatter`: arm ``b`` against arm ``a`` flight by flight, and the histogram
  of the paired differences.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .stats import wilson

__all__ = ["error_distribution", "versus_parameter", "failure_maps", "paired_scatter"]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
_DPI = 120


def _figure(w, h):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _save(fig, path: Path) -> Path:
    from ..output import atomic_write

    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=_DPI)
    return Path(path)


def _failed(df) -> np.ndarray:
    return (df["status"] != "ok").to_numpy()


def _completed_metric(df, metric) -> np.ndarray:
    x = df[metric].to_numpy(dtype=float)
    x = x[~_failed(df)]
    return x[np.isfinite(x)]


def _no_data(ax, text="no completed flight"):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)


def error_distribution(dfs: dict, metric: str, label: str, path) -> Path:
    """Histogram and empirical CDF of ``metric`` over each arm's completed flights."""
    fig = _figure(10, 4)
    ax_h, ax_c = fig.subplots(1, 2)
    values = {arm: _completed_metric(df, metric) for arm, df in dfs.items()}
    allv = np.concatenate([v for v in values.values()]) if values else np.empty(0)
    if allv.size == 0:
        _no_data(ax_h)
        _no_data(ax_c)
    else:
        lo, hi = float(allv.min()), float(allv.max())
        log = _wide(allv)
        if log:
            bins = np.geomspace(lo, hi, 41)
            ax_h.set_xscale("log")
            ax_c.set_xscale("log")
        else:
            bins = np.linspace(lo, hi if hi > lo else lo + 1e-12, 41)
        for j, (arm, v) in enumerate(values.items()):
            c = _COLORS[j % len(_COLORS)]
            n_all = len(dfs[arm])
            lab = f"{arm} ({v.size} of {n_all} completed)"
            ax_h.hist(v, bins=bins, color=c, alpha=0.55, label=lab)
            xs = np.sort(v)
            ax_c.step(xs, np.arange(1, xs.size + 1) / xs.size, where="post", color=c, label=arm)
            for q, ls in ((0.05, ":"), (0.5, "--"), (0.95, ":")):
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


def _wide(v: np.ndarray) -> bool:
    """Whether positive values span more than two decades (then drawn on a log scale)."""
    return v.size > 1 and float(v.min()) > 0 and float(v.max()) > 100 * float(v.min())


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


def versus_parameter(dfs: dict, key: str, metric: str, label: str, discrete: bool,
                     path) -> Path:
    """The metric and the failure rate of each arm against the varied ``key`` (binned)."""
    fig = _figure(8, 6.5)
    ax_m, ax_f = fig.subplots(2, 1, sharex=True)
    for j, (arm, df) in enumerate(dfs.items()):
        c = _COLORS[j % len(_COLORS)]
        x = df[key].to_numpy(dtype=float)
        m = df[metric].to_numpy(dtype=float)
        failed = _failed(df)
        idx, centres, ticks = _bins(x, discrete)
        ok = ~failed & np.isfinite(m)
        ax_m.plot(x[ok], m[ok], ".", ms=2, color=c, alpha=0.25, rasterized=True)
        med, q1, q3, rate, lo, hi = ([] for _ in range(6))
        for b in range(centres.size):
            sel = idx == b
            v = m[sel & ok]
            if v.size:
                med.append(np.median(v))
                q1.append(np.quantile(v, 0.25))
                q3.append(np.quantile(v, 0.75))
            else:
                med.append(np.nan)
                q1.append(np.nan)
                q3.append(np.nan)
            w = wilson(int(failed[sel].sum()), int(sel.sum()))
            rate.append(np.nan if w["p"] is None else w["p"])
            lo.append(np.nan if w["p"] is None else w["ci"][0])
            hi.append(np.nan if w["p"] is None else w["ci"][1])
        ax_m.plot(centres, med, "o-", color=c, label=f"{arm}: median per bin")
        ax_m.fill_between(centres, q1, q3, color=c, alpha=0.2, label=f"{arm}: 25-75 %")
        rates = np.array(rate)
        err = np.array([rates - np.array(lo), np.array(hi) - rates])
        ax_f.errorbar(centres, rates, yerr=err, fmt="o-", color=c, capsize=3,
                      label=f"{arm} (Wilson 95 %)")
        if ticks is not None and j == 0:
            ax_f.set_xticks(centres, ticks)
    allm = np.concatenate([_completed_metric(df, metric) for df in dfs.values()])
    if _wide(allm):
        ax_m.set_yscale("log")
    ax_m.set_ylabel(label)
    ax_m.set_title(f"{label} and failure rate against {key}")
    ax_m.legend(fontsize=8)
    ax_m.grid(alpha=0.3)
    ax_f.set_ylabel("failure rate")
    ax_f.set_xlabel(key)
    ax_f.set_ylim(-0.02, 1.02)
    ax_f.legend(fontsize=8)
    ax_f.grid(alpha=0.3)
    return _save(fig, path)


def failure_maps(df, keys: list, path, title: str = "", max_keys: int = 4,
                 bins: int = 8) -> Path | None:
    """Failure rate over each pair of the first ``max_keys`` varied keys (2-D bins of equal
    width; empty bins blank).  ``None`` when fewer than two keys are varied."""
    keys = list(keys)[:max_keys]
    if len(keys) < 2:
        return None
    pairs = [(a, b) for i, a in enumerate(keys) for b in keys[i + 1:]]
    ncol = min(3, len(pairs))
    nrow = -(-len(pairs) // ncol)
    fig = _figure(4.2 * ncol + 0.8, 3.6 * nrow)
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    failed = _failed(df).astype(float)
    mesh = None
    for ax, (ka, kb) in zip(axes, pairs, strict=False):
        xa = df[ka].to_numpy(dtype=float)
        xb = df[kb].to_numpy(dtype=float)
        ea = np.linspace(xa.min(), xa.max() if xa.max() > xa.min() else xa.min() + 1, bins + 1)
        eb = np.linspace(xb.min(), xb.max() if xb.max() > xb.min() else xb.min() + 1, bins + 1)
        n, _, _ = np.histogram2d(xa, xb, bins=(ea, eb))
        k, _, _ = np.histogram2d(xa, xb, bins=(ea, eb), weights=failed)
        with np.errstate(invalid="ignore", divide="ignore"):
            rate = np.where(n > 0, k / n, np.nan)
        mesh = ax.pcolormesh(ea, eb, rate.T, vmin=0.0, vmax=1.0, cmap="Reds")
        ax.set_xlabel(ka)
        ax.set_ylabel(kb)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axes[:len(pairs)]), label="failure rate")
    fig.suptitle(title or f"failure rate over pairs of varied keys ({int(failed.sum())} of "
                 f"{failed.size} flights failed)")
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
        lo_d, hi_d = np.quantile(d, [0.01, 0.99]) if d.size >= 100 else (d.min(), d.max())
        inside = (d >= lo_d) & (d <= hi_d)
        ax_d.hist(d[inside], bins=41, color="tab:purple", alpha=0.7)
        ax_d.axvline(0.0, color="k", lw=0.8)
        ax_d.axvline(float(np.median(d)), color="tab:purple", ls="--", lw=1.0, label="median")
        ax_d.legend(fontsize=8)
        if (~inside).any():
            ax_d.text(0.02, 0.95, f"{int((~inside).sum())} flights outside the 1-99 % range "
                      "shown", transform=ax_d.transAxes, fontsize=8, va="top")
    ax_s.set_xlabel(names[0])
    ax_s.set_ylabel(names[1])
    ax_s.set_title(f"{label}, flight by flight")
    ax_s.grid(alpha=0.3)
    ax_d.set_xlabel(f"{names[1]} - {names[0]} (same unit)")
    ax_d.set_ylabel("flights completed by both")
    ax_d.set_title("paired differences (same conditions and seed)")
    return _save(fig, path)
