"""The figures of one run (Figs. 3-14: trajectory, angles, positions, thrust, moments, rotor
speeds, rule activity, errors) and :func:`plot_all`, which draws and writes them.

The attitude and thrust figures have a second panel with the first 2 s (the paper's peaks
are at 0.2 s and 0.6 s); the 3-D figures have equal data-per-unit scaling on the three
axes and draw the reference last, on top of the flown path.

Layer: output.  Imports the plot kit (:mod:`.kit`); matplotlib (where a figure is drawn).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ...kernel.result import AXES, Result
from .kit import (
    _ACT_COLOR,
    _AXIS_LABELS,
    _DIV_COLOR,
    _MAX_POINTS_3D,
    _RAD2DEG,
    _RAD_S_TO_RPM,
    _REF_STYLE,
    _RULE_COLORS,
    _RULE_LABELS,
    _RULE_WINDOWS,
    PlotFiles,
    _check_dpi,
    _check_formats,
    _draw_reference_3d,
    _equal_3d,
    _finite_range,
    _finite_rows,
    _hover_N,
    _legend_below,
    _line,
    _meta_float,
    _new_figure,
    _prepare_dir,
    _Run,
    _scale_limits,
    _stride,
    _Writer,
    has_expert,
    rc_style,
)

if TYPE_CHECKING:  # matplotlib is imported where a figure is drawn
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

__all__ = ["FIGURE_NAMES", "figure_names", "plot_all"]


def figure_names(result: Result) -> tuple[str, ...]:
    """The file stems :func:`plot_all` writes for ``result``, in order: every name of
    ``FIGURE_NAMES`` except ``fig13_rule_activity`` when no Expert PID flew
    (:func:`has_expert`)."""
    return tuple(name for name, _ in _builders(result))




# --------------------------------------------------------------------------------------
# the figures
# --------------------------------------------------------------------------------------
def _fig_trajectory(d: _Run) -> Figure:
    from matplotlib.lines import Line2D

    fig = _new_figure(6.4, 5.6)
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw in the order given: the reference comes last, on top
    i = _stride(d.n, _MAX_POINTS_3D)
    ax.plot(d.pos[i, 0], d.pos[i, 1], d.pos[i, 2], color=_ACT_COLOR, label="actual", zorder=2)
    if d.n:
        ax.plot(*([v] for v in d.pos[0]), color=_ACT_COLOR, marker="o", markersize=4,
                linestyle="none", label="start", zorder=3)
    extra = []
    if d.t_div is not None:
        last = _finite_rows(d.pos)
        if last.shape[0]:
            ax.plot(*([v] for v in last[-1]), color=_DIV_COLOR, marker="x", markersize=8,
                    markeredgewidth=2, linestyle="none", zorder=11)
        extra.append(Line2D([], [], color=_DIV_COLOR, marker="x", label=d.div_short))
    _draw_reference_3d(ax, d.pos_ref, i, "reference")
    _equal_3d(ax, [d.pos[i], d.pos_ref[i]])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    fig.suptitle("Fig. 3 — Trajectory tracking of the octocopter (equal axes)", fontsize=10)
    _legend_below(fig, [ax], extra=extra, note=d.note)
    return fig


def _fig_angle(d: _Run, k: int, title: str, sym: str) -> Figure:
    fig, panels = d.time_axes(title, zoom=True)
    for ax, sl in panels:
        _line(ax, d.t, d.att[:, k] * _RAD2DEG, color=_ACT_COLOR, label=f"{sym}", sl=sl)
        _line(ax, d.t, d.att_ref[:, k] * _RAD2DEG, label=f"{sym}_d (reference)", sl=sl,
              **_REF_STYLE)
    d.finish_time_axes(fig, panels, f"{sym} (deg)")
    return fig


def _fig_pos(d: _Run, k: int, title: str, name: str) -> Figure:
    fig, panels = d.time_axes(title, zoom=False)
    for ax, sl in panels:
        _line(ax, d.t, d.pos[:, k], color=_ACT_COLOR, label=name, sl=sl)
        _line(ax, d.t, d.pos_ref[:, k], label=f"{name}_d (reference)", sl=sl, **_REF_STYLE)
    d.finish_time_axes(fig, panels, f"{name} (m)")
    return fig


def _fig_thrust(d: _Run) -> Figure:
    fig, panels = d.time_axes("Fig. 10 — Total thrust", zoom=True)
    hover = _hover_N(d.meta)
    fmax = _meta_float(d.meta, "thrust_max_N")
    rotor = _meta_float(d.meta, "rotor_thrust_max_N")  # n c_T w_max^2: what the rotors give
    data = [d.r.thrust_sat, d.r.thrust] + [[v] for v in (hover, rotor) if v is not None]
    full = _finite_range(data)
    off = fmax is not None and full is not None and fmax > full[1]  # F_T,max never reached
    for ax, sl in panels:
        _line(ax, d.t, d.r.thrust_sat, color=_ACT_COLOR, label="F_Tc (saturated command)", sl=sl)
        _line(ax, d.t, d.r.thrust, color="C1", linewidth=0.9, label="produced by the rotors", sl=sl)
        if hover is not None:
            ax.axhline(hover, color="k", linestyle=":", linewidth=1.0,
                       label=f"hover thrust m g = {hover:.1f} N")
        if rotor is not None:
            ax.axhline(rotor, color="k", linestyle="-.", linewidth=1.0,
                       label=f"rotor limit n c_T ω_max² = {rotor:.1f} N")
        if fmax is not None:
            ax.axhline(fmax, color="C3", linestyle=":", linewidth=1.0,
                       label=f"F_T,max = {fmax:.1f} N" + (" (off scale)" if off else ""))
    if off and full is not None:  # scale to the thrust, m g and the rotor limit
        panels[0][0].set_ylim(*_scale_limits(full))
    if len(panels) > 1:  # the zoomed panel scales to the thrust and m g, not to a far limit
        sl = panels[1][1]
        rng = _finite_range([d.r.thrust_sat[sl], d.r.thrust[sl]] + ([[hover]] if hover else []))
        if rng is not None:
            panels[1][0].set_ylim(*_scale_limits(rng))
    d.finish_time_axes(fig, panels, "thrust (N)")
    return fig


def _fig_moments(d: _Run) -> Figure:
    fig = _new_figure(6.4, 5.8)
    axs = fig.subplots(3, 1, sharex=True)
    names = (("u_φ", "roll"), ("u_θ", "pitch"), ("u_ψ", "yaw"))
    m = np.asarray(d.r.moments, dtype=float)
    for k, (ax, (sym, what)) in enumerate(zip(axs, names, strict=True)):
        _line(ax, d.t, m[:, k], color=f"C{k}", label=f"{sym} ({what}, saturated)")
        d.mark(ax, legend=(k == 0))
        ax.set_ylabel(f"{sym} (N m)")
    d.tlim(axs[0])
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 11 — Control moments", fontsize=10)
    _legend_below(fig, axs, note=d.note)
    return fig


def _failed_rotors(d: _Run, w: np.ndarray) -> set[int]:
    """0-based indices of rotors that are failed (``meta["failed_rotors"]``, 1-based) or
    stopped for the whole run."""
    failed = set()
    for k in d.meta.get("failed_rotors") or ():
        try:
            failed.add(int(k) - 1)
        except (TypeError, ValueError):
            continue
    if w.shape[0]:
        with np.errstate(invalid="ignore"):
            failed |= {k for k in range(w.shape[1]) if np.all(np.abs(w[:, k]) < 1e-9)}
    return failed


def _fig_rotors(d: _Run) -> Figure:
    fig, panels = d.time_axes("Fig. 12 — Rotor speeds", zoom=False)
    ax = panels[0][0]
    w = np.asarray(d.r.rotor_speed, dtype=float) * _RAD_S_TO_RPM
    if w.ndim == 1:
        w = w[:, None]
    failed = _failed_rotors(d, w)
    for k in range(w.shape[1]):
        if k in failed:  # drawn thick and on top so that a 0 RPM line is not lost on the axis
            _line(ax, d.t, w[:, k], color=f"C{k % 8}", linewidth=2.2, linestyle=(0, (3, 1.5)),
                  zorder=4, label=f"ω{k + 1} (failed)")
        else:
            _line(ax, d.t, w[:, k], color=f"C{k % 8}", linewidth=0.8, label=f"ω{k + 1}")
    lo, hi = _meta_float(d.meta, "speed_min_rpm"), _meta_float(d.meta, "speed_max_rpm")
    if lo is not None:
        ax.axhline(lo, color="k", linestyle=":", linewidth=1.0, label=f"min {lo:.0f} RPM")
    if hi is not None:
        ax.axhline(hi, color="k", linestyle="-.", linewidth=1.0, label=f"max {hi:.0f} RPM")
    if failed:  # keep a 0 RPM line clear of the bottom spine
        ax.autoscale_view()
        y0, y1 = ax.get_ylim()
        ax.set_ylim(min(y0, -0.04 * (y1 - min(y0, 0.0))), y1)
    d.mark_events(ax)
    d.finish_time_axes(fig, panels, "rotor speed (RPM)")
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
    from matplotlib.collections import PolyCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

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
    handles: list[Artist] = [
        Patch(facecolor=c, label=lab) for c, lab in zip(_RULE_COLORS, _RULE_LABELS, strict=True)
    ]
    if d.t_div is not None:
        handles.append(Line2D([], [], color=_DIV_COLOR, label=d.div_short))
    _legend_below(fig, [], ncol=3, extra=handles, note=d.note)
    win = f"{win_s * 1e3:.0f} ms" if win_s < 1.0 else f"{win_s:.2f} s"
    fig.suptitle(f"Fig. 13 — Expert rule activity (share of steps per {win} window)", fontsize=10)
    return fig


def _fig_errors(d: _Run) -> Figure:
    fig = _new_figure(6.4, 5.8)
    axs = fig.subplots(3, 1, sharex=True)
    e = d.err
    norm = np.sqrt(e["x"] ** 2 + e["y"] ** 2 + e["z"] ** 2)
    _line(axs[0], d.t, norm, color="k", linewidth=1.0, label="‖e_pos‖")
    for k, a in enumerate(("x", "y", "z")):
        _line(axs[1], d.t, e[a], color=f"C{k}", linewidth=0.9, label=f"e_{a}")
    for k, (a, s) in enumerate((("phi", "φ"), ("theta", "θ"), ("psi", "ψ"))):
        _line(axs[2], d.t, e[a] * _RAD2DEG, color=f"C{k + 3}", linewidth=0.9, label=f"e_{s}")
    for k, ax in enumerate(axs):
        d.mark(ax, legend=(k == 0))
        d.mark_events(ax, legend=(k == 0))
    axs[0].set_ylabel("‖e_pos‖ (m)")
    axs[1].set_ylabel("position error (m)")
    axs[2].set_ylabel("attitude error (deg)")
    axs[2].set_xlabel("time (s)")
    d.tlim(axs[0])
    fig.suptitle("Fig. 14 — Tracking errors (reference − actual)", fontsize=10)
    _legend_below(fig, axs, ncol=4, note=d.note)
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
#: every file stem :func:`plot_all` can write, in order (see :func:`figure_names`)
FIGURE_NAMES = tuple(name for name, _ in _BUILDERS)


def _builders(result: Result):
    expert = has_expert(result)
    return [(n, b) for n, b in _BUILDERS if expert or n != "fig13_rule_activity"]



def plot_all(result: Result, out_dir, formats=("png",), dpi: float = 150,
             only=None) -> PlotFiles:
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
    only : iterable of str, optional
        Draw only these file stems (names of :func:`figure_names`; default: all of them),
        still in the order of :func:`figure_names`.  ``octopid run`` draws the figures in
        two processes this way.

    Returns
    -------
    PlotFiles
        A list of the files written, figure by figure (in the order of
        :func:`figure_names`) and format by format, whose attribute ``figures`` maps each
        file stem to its :class:`~matplotlib.figure.Figure`.  (This used to be a plain
        list of paths; a ``PlotFiles`` still is one.)

    Raises
    ------
    ValueError
        If a format is not supported (the message names it), ``dpi`` is not > 0, or a name
        of ``only`` is not a figure of this run (the message names it and the figures).

    Notes
    -----
    Files: ``fig03_trajectory_3d`` (3D actual vs reference, equal axes; a hover reference
    is a star marker), ``fig04_phi``, ``fig05_theta``, ``fig06_psi`` (deg, with a panel of
    the first 2 s), ``fig07_z``, ``fig08_x``, ``fig09_y`` (m), ``fig10_thrust`` (saturated
    F_Tc and produced thrust, N, with the hover thrust and the thrust limit from
    ``meta["weight_N"]`` / ``meta["thrust_max_N"]`` and a panel of the first 2 s),
    ``fig11_moments`` (saturated u_phi, u_theta, u_psi, N m), ``fig12_rotor_speeds`` (RPM
    with the limits ``meta["speed_min_rpm"]``, ``meta["speed_max_rpm"]``; a failed or
    stopped rotor drawn thick and dashed), ``fig13_rule_activity`` (per axis, the share of
    steps of each Expert rule 0..5 in consecutive windows; only when an Expert PID flew,
    see :func:`has_expert`) and ``fig14_errors`` (position-error norm, position and
    attitude errors).
    """
    import matplotlib as mpl

    fmts = _check_formats(formats)
    dpi = _check_dpi(dpi)
    builders = _builders(result)
    if only is not None:
        wanted = [only] if isinstance(only, str) else list(only)
        names = [n for n, _ in builders]
        for name in wanted:
            if name not in names:
                raise ValueError(f"only: {name!r} is not a figure of this run; expected any of "
                                 f"{', '.join(names)}")
        builders = [(n, b) for n, b in builders if n in wanted]
    out = _prepare_dir(out_dir)
    d = _Run(result)
    figures: dict[str, Figure] = {}
    with mpl.rc_context(rc_style()), _Writer(out, fmts, dpi) as writer:  # type: ignore[arg-type]
        for stem, build in builders:
            figures[stem] = fig = build(d)
            writer.save(fig, stem)
        return PlotFiles(writer.close(), figures)


