"""Paper-style figures of a closed-loop run (Figs. 3-10 of the paper plus diagnostics).

The figures are built on :class:`matplotlib.figure.Figure` objects with their own
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, so this module never touches
pyplot or the global backend and works headless.  Long logs are decimated before drawing
(a min/max envelope per bin keeps every peak), which keeps :func:`plot_all` fast for runs
of tens of thousands of steps.

Every file is written atomically: to a hidden temporary name in the output directory,
then moved onto the final name with :func:`os.replace`.
"""

from __future__ import annotations

import math
import os
import secrets
import textwrap
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import matplotlib as mpl
import numpy as np
import PIL.Image
import PIL.PngImagePlugin
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from .result import AXES, Result

__all__ = [
    "COMPARISON_NAMES",
    "FIGURE_NAMES",
    "FORMATS",
    "minmax_decimate",
    "plot_all",
    "plot_comparison",
]

#: output formats understood by :func:`plot_all` and :func:`plot_comparison`
FORMATS = ("png", "svg", "pdf")
#: file stems (after the prefix) written by :func:`plot_comparison`
COMPARISON_NAMES = ("x", "y", "z", "phi", "theta", "trajectory_3d")

_MAX_POINTS = 2000  # per drawn line (2D): ~2 points per pixel column at 150 dpi
_MAX_POINTS_3D = 2500
_RULE_WINDOWS = 600
_RAD2DEG = 180.0 / math.pi
_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
_AXIS_LABELS = ("x", "y", "z", "φ", "θ", "ψ")  # display names of ``AXES``
_REF_STYLE = {"color": "k", "linestyle": "--", "linewidth": 1.0}
_ACT_COLOR = "C0"
_DIV_COLOR = "red"
_RULE_COLORS = ("#bdbdbd", "#d62728", "#ff7f0e", "#2ca02c", "#1f77b4", "#9467bd")
_RULE_LABELS = (
    "0: none / classic PID",
    "1: strongest (|e| > M1)",
    "2: stronger / weak",
    "3: hold",
    "4: strong / weaker",
    "5: weakest (|e| ≤ ε)",
)

_STYLE = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.titley": 1.0,  # fixed title position: skips a costly tick-label bbox pass
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "legend.framealpha": 0.9,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.linestyle": ":",
    "grid.linewidth": 0.6,
    "grid.alpha": 0.8,
    "lines.linewidth": 1.2,
    "axes.prop_cycle": mpl.cycler(
        color=["#0072BD", "#D95319", "#EDB120", "#7E2F8E", "#77AC30", "#4DBEEE", "#A2142F", "#555555"]
    ),
    "path.simplify": True,
    "agg.path.chunksize": 10000,
    "svg.fonttype": "none",
    "pdf.fonttype": 42,
}
_PNG_KW = {"compress_level": 1}
_METADATA = {"svg": {"Date": None}, "pdf": {"CreationDate": None}}


# --------------------------------------------------------------------------------------
# decimation
# --------------------------------------------------------------------------------------
def minmax_decimate(t, y, max_points: int = _MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Reduce a series to at most ``max_points`` points keeping each bin's min and max.

    Parameters
    ----------
    t, y : array_like (N,)
        Sample times and values; NaN values are allowed (an all-NaN bin yields NaNs, which
        matplotlib leaves as a gap).
    max_points : int, optional
        Upper bound on the returned length (>= 4).

    Returns
    -------
    t_d, y_d : ndarray
        The original series if it is short enough, else the first sample, for each of
        ``max_points // 2 - 1`` equal bins the samples at its minimum and maximum in time
        order, and the last sample.  Global extrema are always kept.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.shape[0]
    max_points = max(int(max_points), 4)
    if n <= max_points:
        return t, y
    n_bins = max_points // 2 - 1
    b = -(-n // n_bins)  # ceil: samples per bin
    pad = n_bins * b - n
    lo = np.where(np.isnan(y), np.inf, y)
    hi = np.where(np.isnan(y), -np.inf, y)
    if pad:
        lo = np.concatenate([lo, np.full(pad, np.inf)])
        hi = np.concatenate([hi, np.full(pad, -np.inf)])
    base = np.arange(n_bins) * b
    imin = base + np.argmin(lo.reshape(n_bins, b), axis=1)
    imax = base + np.argmax(hi.reshape(n_bins, b), axis=1)
    idx = np.empty(2 * n_bins + 2, dtype=np.int64)
    idx[0] = 0
    idx[1:-1:2] = np.minimum(imin, imax)
    idx[2:-1:2] = np.maximum(imin, imax)
    idx[-1] = n - 1
    np.minimum(idx, n - 1, out=idx)  # a padded last bin can point past the end
    return t[idx], y[idx]


def _stride(n: int, max_points: int) -> np.ndarray:
    if n <= max_points:
        return np.arange(n)
    idx = np.linspace(0, n - 1, max_points).astype(np.int64)
    return idx


# --------------------------------------------------------------------------------------
# small drawing helpers
# --------------------------------------------------------------------------------------
def _check_formats(formats) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = (formats,)
    out = []
    for fmt in formats:
        f = str(fmt).lower().lstrip(".")
        if f not in FORMATS:
            raise ValueError(f"unsupported figure format {fmt!r}; expected one of {FORMATS}")
        if f not in out:
            out.append(f)
    if not out:
        raise ValueError(f"no figure format given; expected some of {FORMATS}")
    return tuple(out)


def _new_figure(w: float = 6.4, h: float = 3.6) -> Figure:
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def _recycle(fig: Figure) -> None:
    """Remove everything a builder added, keeping the axes and their (costly) ticks."""
    for ax in fig.axes:
        for art in (*ax.lines, *ax.collections, *ax.patches, *ax.texts, *ax.images):
            art.remove()
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        ax.set_title("")
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.set_prop_cycle(None)
        ax.relim()
        ax.set_autoscale_on(True)
    for leg in list(fig.legends):
        leg.remove()
    if fig._suptitle is not None:
        fig._suptitle.set_text("")


class _FigurePool:
    """Figures reused between the figures of one call (creating axes and ticks is the
    dominant cost of a simple figure).  Only for builders that do not change locators,
    grids or other axes settings."""

    def __init__(self):
        self._figs: dict[str, Figure] = {}

    def single(self):
        """A 6.4 x 3.6 in figure with one axes: ``(fig, ax)``."""
        fig = self._get("single", 6.4, 3.6, 1)
        return fig, fig.axes[0]

    def rows3(self):
        """A 6.4 x 5.8 in figure with three stacked axes sharing x: ``(fig, [ax, ax, ax])``."""
        fig = self._get("rows3", 6.4, 5.8, 3)
        return fig, list(fig.axes)

    def _get(self, key: str, w: float, h: float, nrows: int) -> Figure:
        fig = self._figs.get(key)
        if fig is None:
            fig = _new_figure(w, h)
            if nrows == 1:
                fig.add_subplot()
            else:
                fig.subplots(nrows, 1, sharex=True)
            self._figs[key] = fig
        else:
            _recycle(fig)
        return fig


def _line(ax, t, y, *args, **kw):
    td, yd = minmax_decimate(t, y)
    return ax.plot(td, yd, *args, **kw)


class _Run:
    """Arrays of a Result prepared once for all figures."""

    def __init__(self, result: Result):
        self.r = result
        self.t = np.asarray(result.t, dtype=float)
        self.n = self.t.shape[0]
        self.meta = result.meta or {}
        self.diverged = result.status != "ok"
        self.t_div = _divergence_time(result, self.t) if self.diverged else None
        self.div_label = _divergence_label(result, self.t_div)
        self.pos = np.asarray(result.position, dtype=float)
        self.pos_ref = np.asarray(result.position_ref, dtype=float)
        self.att = np.asarray(result.attitude, dtype=float)
        self.att_ref = np.asarray(result.attitude_ref, dtype=float)
        with np.errstate(invalid="ignore", over="ignore"):  # inf / NaN rows of a diverged run
            self.err = {k: np.asarray(v, dtype=float) for k, v in result.errors().items()}
        self.pool = _FigurePool()

    def mark(self, ax, legend: bool = True):
        """Red vertical divergence line (labelled on the first axes only)."""
        if self.t_div is None:
            return
        ax.axvline(
            self.t_div,
            color=_DIV_COLOR,
            linewidth=1.4,
            zorder=5,
            label=self.div_label if legend else "_nolegend_",
        )

    def tlim(self, ax):
        """Time axis over the run; a little room on the right for the divergence line."""
        if self.n > 1 and self.t[-1] > self.t[0]:
            pad = 0.015 * (self.t[-1] - self.t[0]) if self.t_div is not None else 0.0
            ax.set_xlim(self.t[0], self.t[-1] + pad)


def _divergence_time(result: Result, t: np.ndarray) -> float | None:
    """``meta["diverged_at_s"]`` if given, else the last logged time (None if no rows)."""
    t_div = _meta_float(result.meta or {}, "diverged_at_s")
    if t_div is None and t.shape[0]:
        t_div = float(t[-1])
    return t_div


def _divergence_label(result: Result, t_div: float | None) -> str:
    """Legend text: the reason (which may already say "diverged at t = ..."), wrapped."""
    if t_div is None:
        return ""
    reason = " ".join(str(result.reason or result.status).split())
    if not reason.lower().startswith("diverged"):
        reason = f"diverged at t = {t_div:.3f} s: {reason}"
    reason = textwrap.shorten(reason, 200, placeholder=" ...")
    return "\n".join(textwrap.wrap(reason, 72))


def _meta_float(meta: Mapping, key: str) -> float | None:
    v = meta.get(key)
    if v is None:
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _hover_N(meta: Mapping) -> float | None:
    w = _meta_float(meta, "weight_N")
    if w is None:
        m, g = _meta_float(meta, "mass_kg"), _meta_float(meta, "gravity_m_s2")
        w = m * g if (m is not None and g is not None) else None
    return w


def _finish_single(fig: Figure, ax, title: str, xlabel: str, ylabel: str, loc="best"):
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc=loc)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.13, top=0.91)


# --------------------------------------------------------------------------------------
# the figures
# --------------------------------------------------------------------------------------
def _fig_trajectory(d: _Run) -> Figure:
    fig = _new_figure(6.4, 5.6)
    ax = fig.add_subplot(projection="3d")
    i = _stride(d.n, _MAX_POINTS_3D)
    ax.plot(d.pos_ref[i, 0], d.pos_ref[i, 1], d.pos_ref[i, 2], label="reference", **_REF_STYLE)
    ax.plot(d.pos[i, 0], d.pos[i, 1], d.pos[i, 2], color=_ACT_COLOR, label="actual")
    if d.n:
        ax.scatter(*d.pos[0], color=_ACT_COLOR, marker="o", s=14, label="start")
    if d.t_div is not None:
        last = d.pos[np.isfinite(d.pos).all(axis=1)]
        if last.shape[0]:
            ax.scatter(*last[-1], color=_DIV_COLOR, marker="x", s=50, linewidths=2)
        ax.plot([], [], color=_DIV_COLOR, label=d.div_label)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    fig.suptitle("Fig. 3 — Trajectory tracking of the octocopter", fontsize=10, y=0.97)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, 1.0))
    fig.subplots_adjust(left=0.0, right=0.95, bottom=0.04, top=0.92)
    return fig


def _fig_angle(d: _Run, k: int, title: str, sym: str) -> Figure:
    fig, ax = d.pool.single()
    _line(ax, d.t, d.att[:, k] * _RAD2DEG, color=_ACT_COLOR, label=f"{sym}")
    _line(ax, d.t, d.att_ref[:, k] * _RAD2DEG, label=f"{sym}_d (reference)", **_REF_STYLE)
    d.mark(ax)
    d.tlim(ax)
    _finish_single(fig, ax, title, "time (s)", f"{sym} (deg)")
    return fig


def _fig_pos(d: _Run, k: int, title: str, name: str) -> Figure:
    fig, ax = d.pool.single()
    _line(ax, d.t, d.pos[:, k], color=_ACT_COLOR, label=name)
    _line(ax, d.t, d.pos_ref[:, k], label=f"{name}_d (reference)", **_REF_STYLE)
    d.mark(ax)
    d.tlim(ax)
    _finish_single(fig, ax, title, "time (s)", f"{name} (m)")
    return fig


def _fig_thrust(d: _Run) -> Figure:
    fig, ax = d.pool.single()
    _line(ax, d.t, d.r.thrust_sat, color=_ACT_COLOR, label="F_Tc (saturated command)")
    _line(ax, d.t, d.r.thrust, color="C1", linewidth=0.9, label="produced by the rotors")
    hover = _hover_N(d.meta)
    if hover is not None:
        ax.axhline(hover, color="k", linestyle=":", linewidth=1.0, label=f"hover thrust m g = {hover:.1f} N")
    fmax = _meta_float(d.meta, "thrust_max_N")
    if fmax is not None:
        ax.axhline(fmax, color="C3", linestyle=":", linewidth=1.0, label=f"F_T,max = {fmax:.1f} N")
    d.mark(ax)
    d.tlim(ax)
    _finish_single(fig, ax, "Fig. 10 — Total thrust", "time (s)", "thrust (N)")
    return fig


def _fig_moments(d: _Run) -> Figure:
    fig, axs = d.pool.rows3()
    names = (("u_φ", "roll"), ("u_θ", "pitch"), ("u_ψ", "yaw"))
    m = np.asarray(d.r.moments, dtype=float)
    for k, (ax, (sym, what)) in enumerate(zip(axs, names, strict=True)):
        _line(ax, d.t, m[:, k], color=f"C{k}", label=f"{sym} ({what}, saturated)")
        d.mark(ax, legend=(k == 0))
        ax.set_ylabel(f"{sym} (N m)")
        ax.legend(loc="best")
    d.tlim(axs[0])
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 11 — Control moments", fontsize=10)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.08, top=0.93, hspace=0.12)
    return fig


def _fig_rotors(d: _Run) -> Figure:
    fig, ax = d.pool.single()
    w = np.asarray(d.r.rotor_speed, dtype=float) * _RAD_S_TO_RPM
    if w.ndim == 1:
        w = w[:, None]
    for k in range(w.shape[1]):
        _line(ax, d.t, w[:, k], color=f"C{k % 8}", linewidth=0.8, label=f"ω{k + 1}")
    lo, hi = _meta_float(d.meta, "speed_min_rpm"), _meta_float(d.meta, "speed_max_rpm")
    if lo is not None:
        ax.axhline(lo, color="k", linestyle=":", linewidth=1.0, label=f"min {lo:.0f} RPM")
    if hi is not None:
        ax.axhline(hi, color="k", linestyle="-.", linewidth=1.0, label=f"max {hi:.0f} RPM")
    d.mark(ax)
    d.tlim(ax)
    ax.set_title("Fig. 12 — Rotor speeds")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("rotor speed (RPM)")
    ax.legend(loc="lower right", ncol=5, fontsize=7)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.13, top=0.91)
    return fig


def _rule_shares(rule: np.ndarray, n_win: int) -> tuple[np.ndarray, np.ndarray]:
    """Window edges (sample indices, ``n_win + 1``) and shares ``(n_win, 6, n_axes)``.

    ``shares[i, k, j]`` is the fraction of the steps of window ``i`` at which rule ``k``
    set axis ``j``; codes outside 0..5 are not counted.
    """
    n, n_ax = rule.shape
    n_win = max(1, min(n_win, n))
    win = (np.arange(n) * n_win) // max(n, 1)
    size = np.bincount(win, minlength=n_win).astype(float)
    size[size == 0] = 1.0
    codes = rule.astype(np.int64)
    valid = (codes >= 0) & (codes < 6)
    shares = np.zeros((n_win, 6, n_ax))
    for j in range(n_ax):
        key = win[valid[:, j]] * 6 + codes[valid[:, j], j]
        shares[:, :, j] = np.bincount(key, minlength=n_win * 6).reshape(n_win, 6)
    shares /= size[:, None, None]
    edges = np.searchsorted(win, np.arange(n_win + 1))
    return edges, shares


def _fig_rules(d: _Run) -> Figure:
    """One horizontal band per axis, stacked by the share of each rule in short windows."""
    fig = _new_figure(6.4, 4.2)
    ax = fig.add_subplot()
    rule = np.asarray(d.r.rule)
    if rule.ndim == 1:
        rule = rule[:, None]
    n_ax = rule.shape[1]
    labels = list(_AXIS_LABELS) if n_ax == len(AXES) else [str(j) for j in range(n_ax)]
    height = 0.8  # band height; bands are centred on n_ax - 1 - j (first axis on top)
    win_s = 0.0
    if d.n:
        edges, shares = _rule_shares(rule, _RULE_WINDOWS)
        te = d.t[np.minimum(edges, d.n - 1)].astype(float)
        te[-1] = d.t[-1] + (d.t[-1] - d.t[-2] if d.n > 1 else 1e-3)
        win_s = float(np.median(np.diff(te))) if te.size > 1 else 0.0
        x = np.repeat(te, 2)[1:-1]  # step edges: window i spans [te[i], te[i + 1]]
        polys, colors = [], []
        for j in range(n_ax):
            y0 = (n_ax - 1 - j) - height / 2
            cum = np.concatenate([np.zeros((shares.shape[0], 1)), np.cumsum(shares[:, :, j], axis=1)], axis=1)
            for k in range(6):
                if not np.any(shares[:, k, j] > 0):
                    continue
                lo = np.repeat(y0 + height * cum[:, k], 2)
                hi = np.repeat(y0 + height * cum[:, k + 1], 2)
                polys.append(np.column_stack([np.r_[x, x[::-1]], np.r_[lo, hi[::-1]]]))
                colors.append(_RULE_COLORS[k])
        ax.add_collection(PolyCollection(polys, facecolors=colors, edgecolors="none"))
    d.mark(ax, legend=False)
    ax.set_ylim(-0.6, n_ax - 0.4)
    ax.set_yticks(np.arange(n_ax), labels[::-1])
    ax.grid(False)
    ax.grid(True, axis="x")
    d.tlim(ax)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("controller axis")
    handles = [Patch(facecolor=c, label=lab) for c, lab in zip(_RULE_COLORS, _RULE_LABELS, strict=True)]
    if d.t_div is not None:
        handles.append(Line2D([], [], color=_DIV_COLOR, label=d.div_label))
    fig.legend(
        handles=handles, loc="upper center", ncol=3, fontsize=7, bbox_to_anchor=(0.5, 0.93), frameon=False
    )
    win = f"{win_s * 1e3:.0f} ms" if win_s < 1.0 else f"{win_s:.2f} s"
    fig.suptitle(f"Fig. 13 — Expert rule activity (share of steps per {win} window)", fontsize=10, y=0.985)
    fig.subplots_adjust(left=0.14, right=0.97, bottom=0.11, top=0.78)
    return fig


def _fig_errors(d: _Run) -> Figure:
    fig, axs = d.pool.rows3()
    e = d.err
    norm = np.sqrt(e["x"] ** 2 + e["y"] ** 2 + e["z"] ** 2)
    _line(axs[0], d.t, norm, color="k", linewidth=1.0, label="‖e_pos‖")
    for k, a in enumerate(("x", "y", "z")):
        _line(axs[1], d.t, e[a], color=f"C{k}", linewidth=0.9, label=f"e_{a}")
    for k, (a, s) in enumerate((("phi", "φ"), ("theta", "θ"), ("psi", "ψ"))):
        _line(axs[2], d.t, e[a] * _RAD2DEG, color=f"C{k + 3}", linewidth=0.9, label=f"e_{s}")
    for k, ax in enumerate(axs):
        d.mark(ax, legend=(k == 0))
        ax.legend(loc="best", ncol=4)
    axs[0].set_ylabel("‖e_pos‖ (m)")
    axs[1].set_ylabel("position error (m)")
    axs[2].set_ylabel("attitude error (deg)")
    axs[2].set_xlabel("time (s)")
    d.tlim(axs[0])
    fig.suptitle("Fig. 14 — Tracking errors (reference − actual)", fontsize=10)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.08, top=0.93, hspace=0.12)
    return fig


_BUILDERS: tuple[tuple[str, Callable[[_Run], Figure]], ...] = (
    ("fig03_trajectory_3d", _fig_trajectory),
    ("fig04_phi", lambda d: _fig_angle(d, 0, "Fig. 4 — Roll angle φ", "φ")),
    ("fig05_theta", lambda d: _fig_angle(d, 1, "Fig. 5 — Pitch angle θ", "θ")),
    ("fig06_psi", lambda d: _fig_angle(d, 2, "Fig. 6 — Yaw angle ψ", "ψ")),
    ("fig07_z", lambda d: _fig_pos(d, 2, "Fig. 7 — Altitude z", "z")),
    ("fig08_x", lambda d: _fig_pos(d, 0, "Fig. 8 — Position x", "x")),
    ("fig09_y", lambda d: _fig_pos(d, 1, "Fig. 9 — Position y", "y")),
    ("fig10_thrust", _fig_thrust),
    ("fig11_moments", _fig_moments),
    ("fig12_rotor_speeds", _fig_rotors),
    ("fig13_rule_activity", _fig_rules),
    ("fig14_errors", _fig_errors),
)
#: file stems written by :func:`plot_all`, in order
FIGURE_NAMES = tuple(name for name, _ in _BUILDERS)


# --------------------------------------------------------------------------------------
# saving
# --------------------------------------------------------------------------------------
def _open_temp(out_dir: Path, stem: str, fmt: str) -> tuple[int, Path]:
    """Create a hidden temporary file next to the target (mode 0o666 minus the umask)."""
    while True:
        tmp = out_dir / f".{stem}.{fmt}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:  # pragma: no cover - 32 random bits collided
            continue


def _write_atomic(out_dir: Path, stem: str, fmt: str, write: Callable) -> Path:
    """``write(fileobj)`` into a temporary file, then ``os.replace`` it onto the target."""
    final = out_dir / f"{stem}.{fmt}"
    fd, tmp = _open_temp(out_dir, stem, fmt)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return final


def _encode_png(rgb: np.ndarray, dpi: float, fh) -> None:
    img = PIL.Image.fromarray(rgb)  # (H, W, 3) uint8 -> RGB
    info = PIL.PngImagePlugin.PngInfo()
    info.add_text("Software", f"octopid (Matplotlib {mpl.__version__})")
    img.save(fh, format="png", dpi=(dpi, dpi), pnginfo=info, **_PNG_KW)


class _Writer:
    """Saves figures; PNG encoding runs on a helper thread while the next figure is drawn.

    The figure is rendered by Agg in the calling thread (exactly what ``savefig`` would
    draw at that dpi) and the RGB buffer is compressed by Pillow, which releases the GIL.
    """

    def __init__(self, out_dir: Path, formats: tuple[str, ...], dpi: float):
        self.out_dir, self.formats, self.dpi = out_dir, formats, float(dpi)
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="octopid-png")
        self.jobs: list[tuple[Path, Future | None]] = []

    def save(self, fig: Figure, stem: str) -> None:
        for _, job in self.jobs:  # fail fast if an earlier PNG could not be written
            if job is not None and job.done() and job.exception() is not None:
                raise job.exception()
        for fmt in self.formats:
            if fmt == "png":
                fig.set_dpi(self.dpi)
                fig.canvas.draw()
                rgb = np.array(np.asarray(fig.canvas.buffer_rgba())[..., :3])
                job = self.pool.submit(
                    _write_atomic,
                    self.out_dir,
                    stem,
                    fmt,
                    lambda fh, rgb=rgb: _encode_png(rgb, self.dpi, fh),
                )
            else:
                _write_atomic(
                    self.out_dir,
                    stem,
                    fmt,
                    lambda fh, fmt=fmt: fig.savefig(fh, format=fmt, dpi=self.dpi, metadata=_METADATA[fmt]),
                )
                job = None
            self.jobs.append((self.out_dir / f"{stem}.{fmt}", job))

    def close(self) -> list[Path]:
        """Wait for the pending PNGs; re-raise the first failure."""
        self.pool.shutdown(wait=True)
        for _, job in self.jobs:
            if job is not None:
                job.result()
        return [path for path, _ in self.jobs]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.pool.shutdown(wait=True)
        return False


def _check_dpi(dpi) -> float:
    try:
        value = float(dpi)
    except (TypeError, ValueError):
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"dpi = {dpi!r}; expected a finite number > 0")
    return value


def _prepare_dir(out_dir) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def plot_all(result: Result, out_dir, formats=("png",), dpi: float = 150) -> list[Path]:
    """Write the paper's figures (3-10) and the diagnostic figures (11-14) of a run.

    Parameters
    ----------
    result : Result
        The run.  A diverged (truncated) run is plotted too; every figure then shows a red
        vertical line at the divergence time (the last logged sample) with the reason in the
        legend (in the 3D figure a red cross at the last position).
    out_dir : str or path-like
        Output directory, created if missing.
    formats : str or iterable of str, optional
        Any of ``"png"``, ``"svg"``, ``"pdf"`` (default ``("png",)``).
    dpi : float, optional
        Resolution of raster output (default 150).

    Returns
    -------
    list of Path
        The files written, figure by figure (in the order of ``FIGURE_NAMES``) and format
        by format.

    Raises
    ------
    ValueError
        If a format is not supported (the message names it) or ``dpi`` is not > 0.

    Notes
    -----
    Files: ``fig03_trajectory_3d`` (3D actual vs reference helix), ``fig04_phi``,
    ``fig05_theta``, ``fig06_psi`` (deg), ``fig07_z``, ``fig08_x``, ``fig09_y`` (m),
    ``fig10_thrust`` (saturated F_Tc and produced thrust, N, with the hover thrust and the
    thrust limit from ``meta["weight_N"]`` / ``meta["thrust_max_N"]``), ``fig11_moments``
    (saturated u_phi, u_theta, u_psi, N m), ``fig12_rotor_speeds`` (RPM with the limits
    ``meta["speed_min_rpm"]``, ``meta["speed_max_rpm"]``), ``fig13_rule_activity``
    (per axis, the share of steps of each Expert rule 0..5 in consecutive windows) and
    ``fig14_errors`` (position-error norm, position and attitude errors).
    """
    fmts = _check_formats(formats)
    dpi = _check_dpi(dpi)
    out = _prepare_dir(out_dir)
    d = _Run(result)
    with mpl.rc_context(_STYLE), _Writer(out, fmts, dpi) as writer:
        for stem, build in _BUILDERS:
            writer.save(build(d), stem)
        return writer.close()


def plot_comparison(
    results: Mapping[str, Result],
    out_dir,
    formats=("png",),
    dpi: float = 150,
    prefix: str = "cmp",
) -> list[Path]:
    """Overlay several runs (e.g. paper gains vs tuned gains) for x, y, z, phi, theta, 3D.

    Parameters
    ----------
    results : mapping of str to Result
        Runs by legend label (at least one).  The reference drawn (black dashed) is that of
        the longest run.  A diverged run is marked by a vertical line in its colour at its
        divergence time and "(diverged)" in its label.
    out_dir : str or path-like
        Output directory, created if missing.
    formats : str or iterable of str, optional
        Any of ``"png"``, ``"svg"``, ``"pdf"``.
    dpi : float, optional
        Resolution of raster output.
    prefix : str, optional
        File-name prefix: files are ``{prefix}_{name}.{fmt}`` for the names in
        ``COMPARISON_NAMES``.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ValueError
        If ``results`` is empty, a format is not supported or ``dpi`` is not > 0.
    """
    fmts = _check_formats(formats)
    dpi = _check_dpi(dpi)
    if not results:
        raise ValueError("plot_comparison: results is empty; expected at least one run")
    out = _prepare_dir(out_dir)
    runs = {str(k): _Run(v) for k, v in results.items()}
    first = max(runs.values(), key=lambda d: d.n)  # the longest run carries the reference
    spans = [(float(d.t[0]), float(d.t[-1])) for d in runs.values() if d.n]
    t_lo = min((a for a, _ in spans), default=0.0)
    t_hi = max((b for _, b in spans), default=0.0)

    def label(name, d):
        return f"{name} (diverged)" if d.t_div is not None else name

    series = (
        ("x", "Position x", "x (m)", lambda d: d.pos[:, 0], lambda d: d.pos_ref[:, 0]),
        ("y", "Position y", "y (m)", lambda d: d.pos[:, 1], lambda d: d.pos_ref[:, 1]),
        ("z", "Altitude z", "z (m)", lambda d: d.pos[:, 2], lambda d: d.pos_ref[:, 2]),
        (
            "phi",
            "Roll angle φ",
            "φ (deg)",
            lambda d: d.att[:, 0] * _RAD2DEG,
            lambda d: d.att_ref[:, 0] * _RAD2DEG,
        ),
        (
            "theta",
            "Pitch angle θ",
            "θ (deg)",
            lambda d: d.att[:, 1] * _RAD2DEG,
            lambda d: d.att_ref[:, 1] * _RAD2DEG,
        ),
    )
    pool = _FigurePool()
    with mpl.rc_context(_STYLE), _Writer(out, fmts, dpi) as writer:
        for key, title, ylabel, act, ref in series:
            fig, ax = pool.single()
            for k, (name, d) in enumerate(runs.items()):
                _line(ax, d.t, act(d), color=f"C{k % 8}", label=label(name, d))
                if d.t_div is not None:
                    ax.axvline(d.t_div, color=f"C{k % 8}", linestyle=":", linewidth=1.2)
            _line(ax, first.t, ref(first), label="reference", **_REF_STYLE)
            if t_hi > t_lo:
                ax.set_xlim(t_lo, t_hi)
            _finish_single(fig, ax, f"Comparison — {title}", "time (s)", ylabel)
            writer.save(fig, f"{prefix}_{key}")

        fig = _new_figure(6.4, 5.6)
        ax = fig.add_subplot(projection="3d")
        i = _stride(first.n, _MAX_POINTS_3D)
        ax.plot(
            first.pos_ref[i, 0], first.pos_ref[i, 1], first.pos_ref[i, 2], label="reference", **_REF_STYLE
        )
        for k, (name, d) in enumerate(runs.items()):
            j = _stride(d.n, _MAX_POINTS_3D)
            ax.plot(d.pos[j, 0], d.pos[j, 1], d.pos[j, 2], color=f"C{k % 8}", label=label(name, d))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        fig.suptitle("Comparison — 3D trajectory", fontsize=10, y=0.97)
        ax.legend(loc="upper left", bbox_to_anchor=(0.0, 1.0))
        fig.subplots_adjust(left=0.0, right=0.95, bottom=0.04, top=0.93)
        writer.save(fig, f"{prefix}_trajectory_3d")
        return writer.close()
