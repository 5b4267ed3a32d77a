"""Several runs overlaid (e.g. paper gains against tuned gains) for x, y, z, phi, theta and
the 3-D path: :func:`plot_comparison`.

Layer: output.  Imports the plot kit (:mod:`.kit`); matplotlib (where a figure is drawn).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from ...kernel.result import Result
from .kit import (
    _MAX_POINTS_3D,
    _RAD2DEG,
    _REF_STYLE,
    PlotFiles,
    _check_dpi,
    _check_formats,
    _clip_to_box,
    _draw_reference_3d,
    _equal_3d,
    _finite_range,
    _legend_below,
    _line,
    _new_figure,
    _prepare_dir,
    _Run,
    _scale_limits,
    _stride,
    _Writer,
    rc_style,
)

if TYPE_CHECKING:  # matplotlib is imported where a figure is drawn
    from matplotlib.figure import Figure

__all__ = ["COMPARISON_NAMES", "plot_comparison"]

#: file stems (after the prefix) written by :func:`plot_comparison`
COMPARISON_NAMES = ("x", "y", "z", "phi", "theta", "trajectory_3d")


# --------------------------------------------------------------------------------------
# comparison of several runs
# --------------------------------------------------------------------------------------
def _reference_groups(runs: Mapping[str, _Run], ref) -> list[list[str]]:
    """Runs whose references ``ref(d)`` coincide on their common samples, grouped; the
    longest run of a group first."""
    groups: list[list[str]] = []
    for name in sorted(runs, key=lambda k: -runs[k].n):
        d = runs[name]
        for g in groups:
            lead = runs[g[0]]
            m = min(d.n, lead.n)
            if np.allclose(d.t[:m], lead.t[:m]) and np.allclose(
                ref(d)[:m], ref(lead)[:m], rtol=1e-9, atol=1e-12, equal_nan=True
            ):
                g.append(name)
                break
        else:
            groups.append([name])
    return groups


def _mark_off_scale(ax, name: str, d: _Run, y: np.ndarray, lo: float, hi: float, color) -> None:
    """Where a run leaves the y-scale ``[lo, hi]``: a triangle on the axis edge; where a
    diverged run that stays on the scale stops: a cross."""
    with np.errstate(invalid="ignore"):
        off = np.isfinite(y) & ((y < lo) | (y > hi))
    if off.any():
        k = int(np.argmax(off))
        up = bool(y[k] > hi)
        ax.plot([d.t[k]], [hi if up else lo], linestyle="none", marker="^" if up else "v",
                markersize=8, color=color, markeredgecolor="k", clip_on=False, zorder=6,
                label=f"{name}: off scale from t = {d.t[k]:.2f} s")
    elif d.t_div is not None:
        ok = np.flatnonzero(np.isfinite(y))
        if ok.size:
            k = int(ok[-1])
            ax.plot([d.t[k]], [y[k]], linestyle="none", marker="x", markersize=8,
                    markeredgewidth=2, color=color, zorder=6,
                    label=f"{name}: diverged at t = {d.t_div:.2f} s")


def plot_comparison(
    results: Mapping[str, Result],
    out_dir,
    formats=("png",),
    dpi: float = 150,
    prefix: str = "cmp",
) -> PlotFiles:
    """Overlay several runs (e.g. paper gains vs tuned gains) for x, y, z, phi, theta, 3D.

    Parameters
    ----------
    results : mapping of str to Result
        Runs by legend label (at least one).  Each run's own reference is drawn (dashed,
        on top); runs whose references coincide share one line.  The axes are scaled to
        the runs that complete (all runs if none does): a diverged run that leaves that
        scale is clipped at the axis edge, with a triangle marker where it leaves and a
        legend entry; it is also marked by a dotted vertical line in its colour at its
        divergence time and "(diverged)" or "(crashed)" in its label.  In the 3D figure (equal axes) a
        diverged path is cut where it leaves the box, marked by a cross.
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
    PlotFiles
        The files written; ``.figures`` maps each file stem to its figure.

    Raises
    ------
    ValueError
        If ``results`` is empty, a format is not supported or ``dpi`` is not > 0.
    """
    import matplotlib as mpl

    fmts = _check_formats(formats)
    dpi = _check_dpi(dpi)
    if not results:
        raise ValueError("plot_comparison: results is empty; expected at least one run")
    out = _prepare_dir(out_dir)
    runs = {str(k): _Run(v) for k, v in results.items()}
    color = {name: f"C{k % 8}" for k, name in enumerate(runs)}
    scaled = [d for d in runs.values() if not d.diverged and d.n] or [d for d in runs.values() if d.n]
    spans = [(float(d.t[0]), float(d.t[-1])) for d in runs.values() if d.n]
    t_lo = min((a for a, _ in spans), default=0.0)
    t_hi = max((b for _, b in spans), default=0.0)

    def label(name, d):
        return f"{name} ({d.r.status})" if d.t_div is not None else name  # diverged / crashed

    series = (
        ("x", "Position x", "x (m)", lambda d: d.pos[:, 0], lambda d: d.pos_ref[:, 0]),
        ("y", "Position y", "y (m)", lambda d: d.pos[:, 1], lambda d: d.pos_ref[:, 1]),
        ("z", "Altitude z", "z (m)", lambda d: d.pos[:, 2], lambda d: d.pos_ref[:, 2]),
        ("phi", "Roll angle φ", "φ (deg)", lambda d: d.att[:, 0] * _RAD2DEG,
         lambda d: d.att_ref[:, 0] * _RAD2DEG),
        ("theta", "Pitch angle θ", "θ (deg)", lambda d: d.att[:, 1] * _RAD2DEG,
         lambda d: d.att_ref[:, 1] * _RAD2DEG),
    )
    figures: dict[str, Figure] = {}
    with mpl.rc_context(rc_style()), _Writer(out, fmts, dpi) as writer:  # type: ignore[arg-type]
        for key, title, ylabel, act, ref in series:
            fig = _new_figure(6.4, 3.6)
            ax = fig.add_subplot()
            for name, d in runs.items():
                _line(ax, d.t, act(d), color=color[name], label=label(name, d))
                if d.t_div is not None:
                    ax.axvline(d.t_div, color=color[name], linestyle=":", linewidth=1.2)
            groups = _reference_groups(runs, ref)
            for g in groups:
                lead = runs[g[0]]
                style = dict(_REF_STYLE)
                if len(groups) > 1:
                    style["color"] = color[g[0]]
                lab = "reference" if len(runs) == 1 else f"reference ({', '.join(g)})"
                _line(ax, lead.t, ref(lead), label=lab, zorder=4, **style)  # type: ignore[arg-type]
            rng = _finite_range([act(d) for d in scaled] + [ref(d) for d in scaled])
            if rng is not None:
                lo, hi = _scale_limits(rng)
                ax.set_ylim(lo, hi)
                for name, d in runs.items():
                    _mark_off_scale(ax, name, d, act(d), lo, hi, color[name])
            if t_hi > t_lo:
                ax.set_xlim(t_lo, t_hi)
            ax.set_title(f"Comparison — {title}")
            ax.set_xlabel("time (s)")
            ax.set_ylabel(ylabel)
            _legend_below(fig, [ax], ncol=2)
            figures[f"{prefix}_{key}"] = fig
            writer.save(fig, f"{prefix}_{key}")

        fig = _new_figure(6.4, 5.6)
        ax = fig.add_subplot(projection="3d")
        ax.computed_zorder = False
        lims = None
        box_pts = [d.pos[_stride(d.n, _MAX_POINTS_3D)] for d in scaled]
        box_pts += [d.pos_ref[_stride(d.n, _MAX_POINTS_3D)] for d in scaled]
        lims = _equal_3d(ax, box_pts)
        for name, d in runs.items():
            j = _stride(d.n, _MAX_POINTS_3D)
            p, exit_point = _clip_to_box(d.pos[j], lims)
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color[name], label=label(name, d), zorder=2)
            if exit_point is not None:
                ax.plot(*([v] for v in exit_point), color=color[name], marker="x", markersize=9,
                        markeredgewidth=2, linestyle="none", zorder=11,
                        label=f"{name}: leaves the box here")
        groups = _reference_groups(runs, lambda d: d.pos_ref)
        for g in groups:
            lead = runs[g[0]]
            lab = "reference" if len(runs) == 1 else f"reference ({', '.join(g)})"
            p, _ = _clip_to_box(lead.pos_ref, lims)
            _draw_reference_3d(ax, p, _stride(p.shape[0], _MAX_POINTS_3D), lab,
                               color=color[g[0]] if len(groups) > 1 else None)
        _equal_3d(ax, box_pts)  # drawing may have autoscaled
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        fig.suptitle("Comparison — 3D trajectory (equal axes)", fontsize=10)
        _legend_below(fig, [ax], ncol=2)
        figures[f"{prefix}_trajectory_3d"] = fig
        writer.save(fig, f"{prefix}_trajectory_3d")
        return PlotFiles(writer.close(), figures)
