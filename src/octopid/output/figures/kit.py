"""The plot kit of the paper-style figures: the styles (colours, line styles, rc settings),
:class:`PlotFiles`, the min/max decimation (:func:`minmax_decimate`), the layout helpers
(new figure, legend below the axes, equal 3-D axes), the arrays of a run prepared once
(:class:`_Run`) and the savers (atomic PNG/SVG/PDF files written on a thread pool).

The figures are built on :class:`matplotlib.figure.Figure` objects with their own
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, so this module never touches
pyplot or the global backend and works headless.

Layer: output.  Imports the kernel's Result, :mod:`octopid.validate` and the atomic writer of
:mod:`octopid.output.files`; matplotlib and PIL.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
import PIL.Image
import PIL.PngImagePlugin

from ...kernel.result import Result
from ...validate import real
from ..files import atomic_write

if TYPE_CHECKING:  # matplotlib is imported where a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

__all__ = ["FORMATS", "ZOOM_S", "PlotFiles", "has_expert", "minmax_decimate"]

#: output formats understood by :func:`plot_all` and :func:`plot_comparison`
FORMATS = ("png", "svg", "pdf")
#: length of the zoomed panel of the attitude and thrust figures, s
ZOOM_S = 2.0

_MAX_POINTS = 2000  # per drawn line (2D): ~2 points per pixel column at 150 dpi
_MAX_POINTS_3D = 2500
_RULE_WINDOWS = 600
_RAD2DEG = 180.0 / math.pi
_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
_AXIS_LABELS = ("x", "y", "z", "φ", "θ", "ψ")  # display names of ``AXES``
_REF_STYLE = {"color": "k", "linestyle": "--", "linewidth": 1.0}
_REF_STYLE_3D = {"color": "#111111", "linestyle": (0, (4, 2)), "linewidth": 1.3}
_ACT_COLOR = "C0"
_DIV_COLOR = "red"
_EVENT_COLOR = "darkorange"  # fault and detection lines
_MIN_BOX_FRACTION = 0.2  # a 3-D axis spans at least this share of the longest one
_RULE_COLORS = ("#bdbdbd", "#d62728", "#ff7f0e", "#2ca02c", "#1f77b4", "#9467bd")
_RULE_LABELS = (
    "0: none / classic PID",
    "1: strongest (|e| > M1)",
    "2: stronger / weak",
    "3: hold",
    "4: strong / weaker",
    "5: weakest (|e| ≤ ε)",
)

def rc_style() -> dict:
    """The rc settings every figure is drawn with (``matplotlib.rc_context(rc_style())``);
    a function, so that importing the plot kit does not import matplotlib."""
    import matplotlib as mpl

    return {
        "font.size": 9,
        "axes.titlesize": 10,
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
        "axes.prop_cycle": mpl.cycler(  # type: ignore[attr-defined]
            color=["#0072BD", "#D95319", "#EDB120", "#7E2F8E", "#77AC30", "#4DBEEE", "#A2142F", "#555555"]
        ),
        "figure.constrained_layout.h_pad": 0.04,
        "figure.constrained_layout.w_pad": 0.04,
        "path.simplify": True,
        "agg.path.chunksize": 10000,
        "svg.fonttype": "none",
        "pdf.fonttype": 42,
    }

_PNG_KW = {"compress_level": 1}
_METADATA = {"svg": {"Date": None}, "pdf": {"CreationDate": None}}


class PlotFiles(list):
    """The files written (a ``list`` of :class:`~pathlib.Path`) plus the figures drawn.

    Attributes
    ----------
    figures : dict of str to matplotlib.figure.Figure
        Each figure by its file stem, in drawing order.  The figures own an Agg canvas and
        can be saved again (``fig.savefig(...)``) or inspected.
    """

    def __init__(self, paths=(), figures: Mapping[str, Figure] | None = None):
        super().__init__(paths)
        self.figures: dict[str, Figure] = dict(figures or {})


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
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _line(ax, t, y, *args, sl: slice | None = None, **kw):
    """Plot ``y(t)`` (the part ``sl`` of it), decimated to ``_MAX_POINTS``."""
    if sl is not None:
        t, y = np.asarray(t)[sl], np.asarray(y)[sl]
    td, yd = minmax_decimate(t, y)
    return ax.plot(td, yd, *args, **kw)


def _wrap_label(text: str, width: int = 90) -> str:
    return "\n".join(textwrap.wrap(text, width)) if text else text


def _legend_below(fig: Figure, axes, ncol: int | None = None, extra=(), note: str = "") -> None:
    """One figure legend under the axes (outside the data), entries of ``axes`` deduplicated
    by label, plus ``extra`` handles; ``note`` (e.g. the divergence reason) in red as its
    title."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    for h in extra:
        handles.append(h)
        labels.append(h.get_label())
    if not handles:
        return
    if ncol is None:  # columns of about the width of an entry: ~4.8 pt a character at 8 pt
        n_chars = np.array([len(lab.split("\n")[0]) for lab in labels], dtype=float)
        est = n_chars.mean() + 0.5 * (n_chars.max() - n_chars.mean())
        ncol = max(1, min(len(handles), 5, int(fig.get_figwidth() * 72 // (4.8 * est + 40))))
    leg = fig.legend(handles, labels, loc="outside lower center", ncol=ncol, frameon=False,
                     handlelength=2.2, columnspacing=1.4, title=note or None,
                     title_fontsize=8)
    if note:
        leg.get_title().set_color(_DIV_COLOR)


def has_expert(result: Result) -> bool:
    """Whether an Expert PID set any axis of the run.

    Uses ``meta["controllers"]`` (axis -> ``"expert"`` / ``"classic"``, written by
    :meth:`octopid.scenario.Scenario.compile`) when present, else whether any rule code
    other than 0 was logged.
    """
    ctrl = (result.meta or {}).get("controllers")
    if isinstance(ctrl, Mapping) and ctrl:
        return any(str(v) == "expert" for v in ctrl.values())
    rule = np.asarray(result.rule)
    return bool(rule.size and np.any(rule != 0))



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
        self.div_short = "" if self.t_div is None else (
            f"{'crashed' if result.status == 'crashed' else 'diverged'} at t = {self.t_div:.3f} s")
        self.pos = np.asarray(result.position, dtype=float)
        self.pos_ref = np.asarray(result.position_ref, dtype=float)
        self.att = np.asarray(result.attitude, dtype=float)
        self.att_ref = np.asarray(result.attitude_ref, dtype=float)
        with np.errstate(invalid="ignore", over="ignore"):  # inf / NaN rows of a diverged run
            self.err = {k: np.asarray(v, dtype=float) for k, v in result.errors().items()}
        # the first ZOOM_S seconds, for the zoomed panels
        self.zoom = self.n > 1 and (self.t[-1] - self.t[0]) > 1.25 * ZOOM_S
        self.zoom_sl = slice(0, int(np.searchsorted(self.t, self.t[0] + ZOOM_S, side="right"))
                             if self.n else 0)

    def mark(self, ax, legend: bool = True):
        """Red vertical divergence line (labelled on the first axes only)."""
        if self.t_div is None:
            return
        ax.axvline(
            self.t_div,
            color=_DIV_COLOR,
            linewidth=1.4,
            zorder=5,
            label=self.div_short if legend else "_nolegend_",
        )

    def mark_events(self, ax, legend: bool = True):
        """A vertical line at each fault (dashed) and detection (dotted) of
        ``meta["events"]`` (a crash is the divergence line of :meth:`mark`)."""
        for e in fault_events(self.meta):
            fault = e["kind"] == "fault"
            rotor = f" rotor {e['rotor']}" if e.get("rotor") is not None else ""
            ax.axvline(e["t_s"], color=_EVENT_COLOR, linewidth=1.1, zorder=4,
                       linestyle="--" if fault else ":",
                       label=f"{e['kind']}{rotor} at {e['t_s']:.2f} s" if legend else "_nolegend_")

    @property
    def note(self) -> str:
        """The divergence reason, shown in red as the title of the figure legend."""
        return self.div_label if self.t_div is not None else ""

    def tlim(self, ax):
        """Time axis over the run; a little room on the right for the divergence line."""
        if self.n > 1 and self.t[-1] > self.t[0]:
            pad = 0.015 * (self.t[-1] - self.t[0]) if self.t_div is not None else 0.0
            ax.set_xlim(self.t[0], self.t[-1] + pad)

    def time_axes(self, title: str, zoom: bool, w: float = 6.4, h: float = 3.6):
        """A figure with the run's time axis, plus a panel of the first ``ZOOM_S`` s when
        ``zoom`` is asked and the run is longer than that.

        Returns ``(fig, [(ax, slice), ...])`` -- the full axes first.
        """
        if zoom and self.zoom:
            fig = _new_figure(8.0, h)
            ax, axz = fig.subplots(1, 2, width_ratios=(2.3, 1.0))
            panels = [(ax, slice(None)), (axz, self.zoom_sl)]
            axz.set_title(f"first {ZOOM_S:g} s", fontsize=9)
        else:
            fig = _new_figure(w, h)
            panels = [(fig.add_subplot(), slice(None))]
        fig.suptitle(title, fontsize=10)
        return fig, panels

    def finish_time_axes(self, fig, panels, ylabel: str):
        for k, (ax, _) in enumerate(panels):
            ax.set_xlabel("time (s)")
            if k == 0:
                ax.set_ylabel(ylabel)
                self.mark(ax)
                self.tlim(ax)
            else:
                if self.t_div is not None and self.t_div <= self.t[0] + ZOOM_S:
                    self.mark(ax, legend=False)
                ax.set_xlim(self.t[0], self.t[0] + ZOOM_S)
        _legend_below(fig, [ax for ax, _ in panels], note=self.note)


def fault_events(meta: Mapping) -> list[dict]:
    """The fault and detection events of ``meta["events"]`` with a finite time."""
    out = []
    for e in meta.get("events") or ():
        if not isinstance(e, Mapping) or e.get("kind") not in ("fault", "detection"):
            continue
        t = _meta_float(e, "t_s")
        if t is not None:
            out.append({**e, "t_s": t})
    return out


def _divergence_time(result: Result, t: np.ndarray) -> float | None:
    """``meta["diverged_at_s"]`` (``meta["crashed_at_s"]`` for a crash) if given, else the
    last logged time (None if no rows)."""
    meta = result.meta or {}
    t_div = _meta_float(meta, "diverged_at_s")
    if t_div is None:
        t_div = _meta_float(meta, "crashed_at_s")
    if t_div is None and t.shape[0]:
        t_div = float(t[-1])
    return t_div


def _divergence_label(result: Result, t_div: float | None) -> str:
    """Legend text: the reason (which may already say "diverged at t = ..."), wrapped."""
    if t_div is None:
        return ""
    reason = " ".join(str(result.reason or result.status).split())
    if not reason.lower().startswith(("diverged", "crashed")):
        reason = f"diverged at t = {t_div:.3f} s: {reason}"
    reason = textwrap.shorten(reason, 200, placeholder=" ...")
    return "\n".join(textwrap.wrap(reason, 100))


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


def _finite_rows(p: np.ndarray) -> np.ndarray:
    return p[np.isfinite(p).all(axis=1)] if p.size else p.reshape(0, 3)


def _equal_3d(ax, points: list[np.ndarray], pad: float = 0.05) -> np.ndarray:
    """Limits and box aspect with the same data-per-unit scale on x, y and z.

    Each axis spans the data range of ``points`` (finite rows only) plus ``pad`` on both
    sides, and at least ``_MIN_BOX_FRACTION`` of the longest range (centred), so a flat path
    still gets a readable box without stretching the small axis.  Returns the limits
    ``(3, 2)``.
    """
    from matplotlib.ticker import MaxNLocator

    pts = [_finite_rows(np.asarray(p, dtype=float).reshape(-1, 3)) for p in points]
    pts = [p for p in pts if p.size]
    if pts:
        allp = np.concatenate(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
    else:
        lo, hi = np.zeros(3), np.ones(3)
    centre = 0.5 * (lo + hi)
    span = hi - lo
    longest = max(float(span.max()), 1e-3)
    span = np.maximum(span, _MIN_BOX_FRACTION * longest) * (1.0 + 2.0 * pad)
    lims = np.column_stack([centre - span / 2, centre + span / 2])
    ax.set_xlim3d(*lims[0])
    ax.set_ylim3d(*lims[1])
    ax.set_zlim3d(*lims[2])
    ax.set_box_aspect(tuple(span / span.max()))
    for axis, s in zip((ax.xaxis, ax.yaxis, ax.zaxis), span, strict=True):
        # fewer ticks on the shorter axes: their labels must not run into each other
        axis.set_major_locator(MaxNLocator(nbins=max(2, round(6 * s / span.max())),
                                           steps=[1, 2, 2.5, 5, 10]))
    return lims


def _is_point(p: np.ndarray) -> bool:
    """A reference path that does not move (a hover point): every finite row equal."""
    p = _finite_rows(p)
    return bool(p.shape[0]) and float(np.ptp(p, axis=0).max()) <= 1e-9 * max(1.0, float(np.abs(p).max()))


def _clip_to_box(p: np.ndarray, lims: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The part of a path before it first leaves the box ``lims`` (or turns non-finite),
    and the last point inside (None if it never leaves)."""
    inside = np.isfinite(p).all(axis=1)
    with np.errstate(invalid="ignore"):
        inside &= np.all((p >= lims[:, 0]) & (p <= lims[:, 1]), axis=1)
    if inside.all():
        return p, None
    k = int(np.argmin(inside))  # first sample outside
    if k == 0:
        return p[:0], None
    return p[:k], p[k - 1]


def _draw_reference_3d(ax, ref: np.ndarray, idx: np.ndarray, label: str, color=None):
    """The reference on top of everything: a dashed line, or a marker for a hover point."""
    style = dict(_REF_STYLE_3D)
    if color is not None:
        style["color"] = color
    if _is_point(ref):
        p = _finite_rows(ref)[0]
        ax.plot([p[0]], [p[1]], [p[2]], linestyle="none", marker="*", markersize=13,
                markerfacecolor="#FFD21F", markeredgecolor=style["color"], markeredgewidth=1.0,
                label=f"{label} (hover point)", zorder=10)
    else:
        ax.plot(ref[idx, 0], ref[idx, 1], ref[idx, 2], label=label, zorder=10, **style)



# --------------------------------------------------------------------------------------
# saving
# --------------------------------------------------------------------------------------
def _write_atomic(out_dir: Path, stem: str, fmt: str, write: Callable) -> Path:
    """``write(fileobj)`` into a temporary file, then ``os.replace`` it onto the target
    (:func:`octopid.output.atomic_write`)."""
    final = out_dir / f"{stem}.{fmt}"
    with atomic_write(final, "wb") as fh:
        write(fh)
    return final


def _encode_png(rgb: np.ndarray, dpi: float, fh) -> None:
    import matplotlib as mpl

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
                raise cast(BaseException, job.exception())
        for fmt in self.formats:
            if fmt == "png":
                fig.set_dpi(self.dpi)
                fig.canvas.draw()
                rgb = np.array(np.asarray(cast("FigureCanvasAgg", fig.canvas).buffer_rgba())[..., :3])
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
    return real("dpi", dpi, lo=0.0, lo_open=True)


def _prepare_dir(out_dir) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _finite_range(arrays) -> tuple[float, float] | None:
    vals = [np.asarray(a, dtype=float).ravel() for a in arrays]
    vals = [v[np.isfinite(v)] for v in vals]
    vals = [v for v in vals if v.size]
    if not vals:
        return None
    allv = np.concatenate(vals)
    return float(allv.min()), float(allv.max())


def _scale_limits(rng: tuple[float, float], pad: float = 0.08) -> tuple[float, float]:
    lo, hi = rng
    span = hi - lo
    if span <= 1e-12 * max(1.0, abs(lo), abs(hi)):
        span = max(abs(lo), 1.0) * 0.1
        return lo - span, hi + span
    return lo - pad * span, hi + pad * span
