"""Tests of octopid.output.figures: files written, formats, divergence marking, atomic writes, and an
image-regression check of the layout of every figure (legends inside the canvas and off the
data, nothing outside the canvas, equal 3-D scaling, zoom panels, comparison scaling)."""

from __future__ import annotations

import contextlib
import math
import os
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from matplotlib.transforms import Bbox
from PIL import Image

from octopid.kernel.result import SAT_BITS, Result
from octopid.output.figures import (
    COMPARISON_NAMES,
    FIGURE_NAMES,
    ZOOM_S,
    PlotFiles,
    figure_names,
    has_expert,
    minmax_decimate,
    plot_all,
    plot_comparison,
)
from octopid.output.figures import kit as plot_kit

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
META = {
    "weight_N": 78.48,
    "thrust_max_N": 156.0,
    "hover_speed_rad_s": 342.0,
    "speed_min_rpm": 100.0,
    "speed_max_rpm": 3700.0,
}


def make_run(n=1501, ts=1e-3, *, status="ok", reason="", n_rotors=8, seed=0) -> Result:
    """A helix flight with small errors, a take-off transient and noisy control signals."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * ts
    w = 2 * math.pi * 0.05
    ref = np.zeros((n, 6))
    ref[:, 0] = 3 * np.sin(w * t)
    ref[:, 1] = 3 * np.cos(w * t)
    ref[:, 2] = 0.5 * t
    ref[:, 4] = 0.004 * np.cos(w * t)
    ref[:, 5] = 0.005 * np.sin(w * t)
    state = np.zeros((n, 12))
    state[:, 0:3] = ref[:, 0:3] * 1.01
    state[:, 6] = ref[:, 4] - 0.0085 * np.exp(-t / 0.2) * np.sin(20 * t)
    state[:, 7] = ref[:, 5] + 0.01 * np.exp(-t) * np.sin(15 * t)
    state[:, 8] = -0.012 * np.exp(-t / 0.5) * np.sin(3 * t)
    thrust = 78.5 + 23.5 * np.exp(-t / 0.5)
    rule = rng.integers(0, 6, size=(n, 6)).astype(np.int8)
    rule[:, 5] = 0
    return Result(
        t=t,
        state=state,
        ref=ref,
        u=rng.standard_normal((n, 6)),
        moments=np.clip(2 * rng.standard_normal((n, 3)), -20, 20),
        thrust_cmd=thrust,
        thrust_sat=np.minimum(thrust, 156.0),
        thrust=thrust,
        rotor_speed=342.0 + 5 * rng.standard_normal((n, n_rotors)),
        rule=rule,
        sat=np.where(rng.random(n) < 0.1, SAT_BITS["thrust"], 0).astype(np.int32),
        status=status,
        reason=reason,
        meta=dict(META),
    )


def diverged_run(n=2001) -> Result:
    r = make_run(n, status="diverged", reason="|phi| exceeded 1.2 rad")
    r.state[-1, :] = np.nan  # the row at which divergence was detected
    return r


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def strong_red_pixels(path) -> int:
    a = np.asarray(Image.open(path).convert("RGB")).astype(int)
    return int(np.count_nonzero((a[..., 0] > 235) & (a[..., 1] < 30) & (a[..., 2] < 30)))


def leftovers(out_dir) -> list[str]:
    return [p.name for p in out_dir.iterdir() if p.name.startswith(".") or ".tmp" in p.name]


@pytest.fixture(scope="module")
def run():
    return make_run()


@pytest.fixture(scope="module")
def ok_dir(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("ok")
    paths = plot_all(run, out)
    return out, paths


# --------------------------------------------------------------------------------------
# plot_all
# --------------------------------------------------------------------------------------
def test_all_pngs_written(ok_dir):
    out, paths = ok_dir
    assert [p.name for p in paths] == [f"{name}.png" for name in FIGURE_NAMES]
    assert len(FIGURE_NAMES) == 12
    for p in paths:
        assert p.parent == out and p.is_file()
        w, h = png_size(p)
        assert w >= 600 and h >= 400
        assert p.stat().st_size > 5_000  # not blank
    assert leftovers(out) == []


def test_png_pixel_size_follows_dpi(ok_dir, tmp_path):
    out, _ = ok_dir
    assert png_size(out / "fig04_phi.png") == (960, 540)  # 6.4 x 3.6 in at 150 dpi
    plot_comparison({"a": make_run(200)}, tmp_path, dpi=100)
    assert png_size(tmp_path / "cmp_x.png") == (640, 360)


def test_expected_figure_names():
    assert FIGURE_NAMES == (
        "fig03_trajectory_3d",
        "fig04_phi",
        "fig05_theta",
        "fig06_psi",
        "fig07_z",
        "fig08_x",
        "fig09_y",
        "fig10_thrust",
        "fig11_moments",
        "fig12_rotor_speeds",
        "fig13_rule_activity",
        "fig14_errors",
    )


def test_images_are_not_blank(ok_dir):
    out, _ = ok_dir
    for name in ("fig04_phi", "fig13_rule_activity"):
        a = np.asarray(Image.open(out / f"{name}.png").convert("L"))
        assert a.min() < 64 and a.max() > 250  # dark ink on a white background
        assert np.count_nonzero(a < 200) > 2_000


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"),
                                        pytest.param("pdf", b"%PDF-", marks=pytest.mark.slow)])
def test_vector_formats(tmp_path, fmt, magic):
    r = diverged_run(400) if fmt == "svg" else make_run(400)
    paths = plot_all(r, tmp_path, formats=(fmt,))
    assert [p.name for p in paths] == [f"{name}.{fmt}" for name in FIGURE_NAMES]
    for p in paths:
        assert p.read_bytes()[: len(magic)] == magic
    if fmt == "svg":
        text = (tmp_path / "fig08_x.svg").read_text()
        assert "Fig. 8" in text
        assert "diverged at t = 0.399 s" in text and "exceeded 1.2 rad" in text
    assert leftovers(tmp_path) == []


@pytest.mark.slow
def test_several_formats_normalisation_and_replacement(tmp_path):
    target = tmp_path / "fig04_phi.png"
    target.write_bytes(b"old")
    paths = plot_all(make_run(300), tmp_path, formats=["PNG", ".svg", "png"])
    assert len(paths) == 2 * len(FIGURE_NAMES)
    assert {p.suffix for p in paths} == {".png", ".svg"}
    assert all(p.is_file() for p in paths)
    assert target.read_bytes()[:8] == PNG_SIGNATURE  # an existing file is replaced
    assert plot_kit._check_formats("png") == ("png",)


@pytest.mark.parametrize("bad", ["gif", ("png", "jpeg"), ()])
def test_bad_format_raises(run, tmp_path, bad):
    out = tmp_path / "never"
    with pytest.raises(ValueError) as exc:
        plot_all(run, out, formats=bad)
    if bad:
        assert ("'gif'" if bad == "gif" else "'jpeg'") in str(exc.value)
    assert not out.exists()  # validated before anything is written


def test_diverged_run_still_plotted_with_red_line(ok_dir, tmp_path):
    out_ok, _ = ok_dir
    paths = plot_all(diverged_run(800), tmp_path)
    assert [p.name for p in paths] == [f"{name}.png" for name in FIGURE_NAMES]
    for p in paths:
        png_size(p)
        assert strong_red_pixels(p) > 100, p.name  # the divergence marker
        assert strong_red_pixels(out_ok / p.name) == 0, p.name
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("n", [0, 1])
def test_degenerate_runs(tmp_path, n):
    r = make_run(max(n, 1), status="diverged", reason="immediately")
    r.state[-1] = np.inf
    if n == 0:
        fields = (
            "t",
            "state",
            "ref",
            "u",
            "moments",
            "thrust_cmd",
            "thrust_sat",
            "thrust",
            "rotor_speed",
            "rule",
            "sat",
        )
        r = Result(**{f: getattr(r, f)[:0] for f in fields}, status="diverged", reason="x")
    paths = plot_all(r, tmp_path)
    assert [p.stem for p in paths] == list(figure_names(r)) and all(p.is_file() for p in paths)


def test_infinite_rows_of_a_diverged_run(tmp_path):
    r = make_run(600, status="diverged", reason="state overflow")
    r.state[-3:, :] = np.inf
    r.state[-2, 0] = -np.inf
    r.thrust[-1] = np.inf
    r.moments[-1] = np.nan
    r.rotor_speed[-1] = np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = plot_all(r, tmp_path)
    assert all(p.stat().st_size > 5_000 for p in paths)


def test_bad_dpi(run, tmp_path):
    for bad in (0, -5, float("nan"), "high"):
        with pytest.raises(ValueError, match="dpi"):
            plot_all(run, tmp_path, dpi=bad)


def test_other_rotor_count_and_no_meta(tmp_path):
    r = make_run(500, n_rotors=4)
    r.meta = {}
    paths = plot_all(r, tmp_path)
    assert all(p.stat().st_size > 5_000 for p in paths)


def test_failed_write_leaves_no_temp_file(run, tmp_path, monkeypatch):
    def boom(rgb, dpi, fh):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(plot_kit, "_encode_png", boom)
    with pytest.raises(OSError, match="disk full"):
        plot_all(run, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_plot_all_returns_the_figures(ok_dir, run):
    _, paths = ok_dir
    assert isinstance(paths, PlotFiles) and isinstance(paths, list)
    assert list(paths.figures) == list(FIGURE_NAMES)
    figs = list(paths.figures.values())
    assert len({id(f) for f in figs}) == len(figs)  # one figure each, none recycled
    thrust = paths.figures["fig10_thrust"]
    assert thrust.axes[0].get_ylabel() == "thrust (N)" and thrust.legends
    assert paths.figures["fig04_phi"].axes[0].get_ylabel() == "φ (deg)"


def test_60k_rows_all_figures(tmp_path):
    """60 s at 1 ms with 8 rotors: every figure is drawn from the decimated series (its speed
    is a benchmark figure, benchmarks/bench_closed_loop.py, not a test)."""
    r = make_run(60_001)
    paths = plot_all(r, tmp_path)
    assert len(paths) == len(FIGURE_NAMES)


# --------------------------------------------------------------------------------------
# plot_comparison
# --------------------------------------------------------------------------------------
def test_plot_comparison(tmp_path):
    runs = {"paper gains": make_run(1000), "tuned": make_run(1000, seed=1), "unstable": diverged_run(500)}
    paths = plot_comparison(runs, tmp_path, formats=("png", "svg"), prefix="cmp")
    names = {p.name for p in paths}
    assert names == {f"cmp_{k}.{f}" for k in COMPARISON_NAMES for f in ("png", "svg")}
    for p in paths:
        assert p.is_file() and p.stat().st_size > 3_000
    assert "unstable (diverged)" in (tmp_path / "cmp_x.svg").read_text()
    assert leftovers(tmp_path) == []


def test_plot_comparison_rejects_empty_and_bad_format(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        plot_comparison({}, tmp_path)
    with pytest.raises(ValueError, match="'bmp'"):
        plot_comparison({"a": make_run(100)}, tmp_path, formats=("bmp",))


# --------------------------------------------------------------------------------------
# decimation
# --------------------------------------------------------------------------------------
def test_minmax_decimate_keeps_peaks():
    rng = np.random.default_rng(3)
    n = 60_001
    t = np.arange(n) * 1e-3
    y = rng.standard_normal(n)
    y[12_345] = 50.0
    y[54_321] = -60.0
    td, yd = minmax_decimate(t, y, 2000)
    assert td.size <= 2000
    assert yd.max() == 50.0 and yd.min() == -60.0
    assert td[np.argmax(yd)] == t[12_345]
    assert np.all(np.diff(td) >= 0)  # time order kept
    assert td[0] == 0.0 and td[-1] == t[-1]


def test_minmax_decimate_short_and_nan():
    t = np.arange(10.0)
    td, yd = minmax_decimate(t, t * 2, 100)
    np.testing.assert_array_equal(yd, t * 2)
    y = np.sin(np.arange(10_000) / 100.0)
    y[:3000] = np.nan
    td, yd = minmax_decimate(np.arange(10_000.0), y, 500)
    assert td.size <= 500
    assert np.isnan(yd[:10]).all()  # an all-NaN stretch stays a gap
    assert np.nanmax(yd) == pytest.approx(np.nanmax(y))


@pytest.mark.parametrize("n", [4001, 4002, 7919, 10_000])
def test_minmax_decimate_lengths(n):
    y = np.cos(np.arange(n) * 0.01)
    td, yd = minmax_decimate(np.arange(n, dtype=float), y, 4000)
    assert td.size <= 4000
    assert yd.max() == y.max() and yd.min() == y.min()


def test_divergence_label_uses_sim_reason_and_meta_time():
    r = make_run(50, status="diverged", reason="diverged at t = 0.049 s: roll or pitch beyond the limit")
    d = plot_kit._Run(r)
    assert d.t_div == pytest.approx(0.049)
    assert d.div_label.count("diverged at") == 1
    r.meta["diverged_at_s"] = 0.0496
    r.reason = "tilt " * 60  # long reasons are shortened and wrapped
    d = plot_kit._Run(r)
    assert d.t_div == 0.0496
    assert d.div_label.startswith("diverged at t = 0.050 s: tilt")
    assert all(len(line) <= 100 for line in d.div_label.splitlines())
    assert len(d.div_label) <= 205
    assert plot_kit._Run(make_run(50)).t_div is None


# --------------------------------------------------------------------------------------
# image regression: the layout of every rendered figure
# --------------------------------------------------------------------------------------
#: share of a legend's area that may lie over the extent of an axes' data lines
LEGEND_OVER_DATA_MAX = 0.02
#: share of a legend's area that may lie over an axes' ticks, tick labels and axis labels
LEGEND_OVER_AXES_MAX = 0.02
#: relative spread allowed between the data-per-unit scales of the three 3-D axes
EQUAL_SCALE_TOL = 0.01
PAPER_REASON = ("diverged at t = 3.297 s: roll or pitch beyond the divergence limit "
                "(phi = 85.1 deg, theta = -12.0 deg, limit 80 deg)")


def rendered(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def legends(fig) -> list:
    return [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)


def data_lines(ax) -> list:
    """The lines that carry data (not the axhline / axvline guides)."""
    return [ln for ln in ax.lines if ln.get_transform() is ax.transData and len(ln.get_xdata())]


def area(b) -> float:
    return max(b.width, 0.0) * max(b.height, 0.0)


def overlap(a, b) -> float:
    """Area of the intersection of two boxes (0 when they do not meet)."""
    c = Bbox.intersection(a, b)
    return 0.0 if c is None else area(c)


def inside(inner, outer, tol=1.0) -> bool:
    return (inner.x0 >= outer.x0 - tol and inner.y0 >= outer.y0 - tol
            and inner.x1 <= outer.x1 + tol and inner.y1 <= outer.y1 + tol)


def layout_problems(fig, name: str) -> list[str]:
    """What is wrong with a figure's layout, rendered at its own dpi (empty: nothing)."""
    r = rendered(fig)
    canvas = fig.bbox
    problems = []
    tight = Bbox(fig.get_tightbbox(r).get_points() * fig.dpi)  # inches -> pixels
    if not inside(tight, canvas):
        problems.append(f"{name}: drawn outside the canvas ({tight.extents} vs {canvas.extents})")
    for leg in legends(fig):
        lb = leg.get_window_extent(r)
        if not inside(lb, canvas):
            problems.append(f"{name}: legend cut by the canvas edge ({lb.extents})")
        for k, ax in enumerate(fig.axes):
            lines = data_lines(ax)
            if lines:
                ext = Bbox.union([ln.get_window_extent(r) for ln in lines])
                ext = Bbox.intersection(ext, ax.bbox)
                share = 0.0 if ext is None else overlap(lb, ext) / area(lb)
                if share > LEGEND_OVER_DATA_MAX:
                    problems.append(f"{name}: legend covers {share:.0%} of its area of the data "
                                    f"lines of axes {k}")
            if leg in fig.legends:  # an axes' own legend is part of its tight box
                share = overlap(lb, ax.get_tightbbox(r)) / area(lb)
                if share > LEGEND_OVER_AXES_MAX:
                    problems.append(f"{name}: legend lies {share:.0%} over the labels of axes {k}")
    return problems


def data_per_unit(ax) -> np.ndarray:
    """Metres of data per unit of box length on x, y, z of a 3-D axes."""
    spans = np.array([np.ptp(ax.get_xlim3d()), np.ptp(ax.get_ylim3d()), np.ptp(ax.get_zlim3d())])
    return spans / np.asarray(ax.get_box_aspect(), dtype=float)


def assert_equal_scale(ax):
    s = data_per_unit(ax)
    assert s.max() / s.min() - 1.0 <= EQUAL_SCALE_TOL, f"data per unit x, y, z: {s}"


def long_run(n=6001, **kw) -> Result:
    """6 s: long enough for the zoomed panel of the first 2 s."""
    return make_run(n, **kw)


def paper_like_diverged(n=3298) -> Result:
    """The `paper` preset's failure: roll runs away after 3 s, with its long reason."""
    r = make_run(n, status="diverged", reason=PAPER_REASON)
    t = r.t
    r.state[:, 6] += np.where(t > 2.5, np.radians(85.0) * ((t - 2.5) / (t[-1] - 2.5)) ** 3, 0.0)
    # thrust swinging between its limits from 1 s on, as the paper's does before it diverges
    swing = np.clip(t - 1.0, 0.0, 1.0) * 90.0 * np.sin(2 * np.pi * 4.0 * t)
    r.thrust_cmd = 78.5 + 23.5 * np.exp(-t / 0.5) + swing
    r.thrust_sat = np.clip(r.thrust_cmd, 0.0, 156.0)
    r.thrust = r.thrust_sat * (1.0 - 0.02 * np.sin(2 * np.pi * 9.0 * t))
    r.meta["diverged_at_s"] = float(t[-1])
    return r


def failed_rotor_run(n=6001, rotor=3) -> Result:
    r = long_run(n)
    r.rotor_speed[:, rotor - 1] = 0.0
    r.meta["failed_rotors"] = [rotor]
    return r


LAYOUT_CASES = {
    "ok": long_run,
    "short": lambda: make_run(800),
    "paper-diverged": paper_like_diverged,
    "failed-rotor": failed_rotor_run,
}


@pytest.fixture(scope="module", params=list(LAYOUT_CASES))
def drawn(request, tmp_path_factory):
    r = LAYOUT_CASES[request.param]()
    files = plot_all(r, tmp_path_factory.mktemp(request.param))
    return request.param, r, files


def test_every_figure_layout(drawn):
    """Fig. 10's legend hid the produced thrust, Fig. 12's ran off the left edge and covered the
    lower third, Fig. 13's cut the swatches: no legend over data, none cut, nothing outside."""
    case, _, files = drawn
    problems = []
    for stem, fig in files.figures.items():
        problems += layout_problems(fig, f"{case}/{stem}")
    assert problems == []


def test_comparison_layout(tmp_path):
    runs = {"paper": paper_like_diverged(), "paper-tuned": long_run(seed=1)}
    files = plot_comparison(runs, tmp_path, prefix="cmp")
    problems = []
    for stem, fig in files.figures.items():
        problems += layout_problems(fig, stem)
    assert problems == []
    assert_equal_scale(files.figures["cmp_trajectory_3d"].axes[0])


def test_3d_axes_have_equal_scaling(drawn):
    """A 2 cm blip must not look like a climb: the same metres per unit on x, y and z."""
    _, _, files = drawn
    assert_equal_scale(files.figures["fig03_trajectory_3d"].axes[0])


def test_3d_hover_path_is_not_stretched(tmp_path):
    r = make_run(3000)
    r.ref[:, 0:3] = [0.0, 0.0, 2.0]
    r.state[:, 0:3] = [0.0, 0.0, 2.0]
    r.state[:, 0] = 1.0 - np.linspace(0, 1, 3000)  # 1 m in x, ...
    r.state[1000:1100, 2] += 0.02  # ... and a 2 cm blip in z
    ax = plot_all(r, tmp_path).figures["fig03_trajectory_3d"].axes[0]
    assert_equal_scale(ax)
    assert np.ptp(ax.get_zlim3d()) < 0.5 * np.ptp(ax.get_xlim3d())  # the blip stays a blip


def reference_pixels(fig) -> int:
    """Near-black pixels inside the 3-D axes (the reference is drawn in #111111)."""
    rendered(fig)
    a = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    x0, y0, x1, y1 = fig.axes[0].bbox.extents.astype(int)
    h = a.shape[0]
    box = a[h - y1: h - y0, x0:x1]
    return int(np.count_nonzero(box.max(axis=-1) < 60))


def test_3d_reference_is_drawn_last_and_visible(tmp_path):
    """paper-tuned's fig03: the reference was hidden under the flown path."""
    r = long_run()
    r.state[:, 0:3] = r.ref[:, 0:3]  # perfect tracking: the worst case for visibility
    fig = plot_all(r, tmp_path).figures["fig03_trajectory_3d"]
    ax = fig.axes[0]
    assert not ax.computed_zorder
    ref = [ln for ln in ax.lines if ln.get_label() == "reference"]
    assert len(ref) == 1
    others = [ln for ln in ax.lines if ln is not ref[0]]
    assert ref[0].get_zorder() > max(ln.get_zorder() for ln in others)
    assert ref[0].get_color() != ax.lines[0].get_color()  # contrasting with the path
    assert reference_pixels(fig) > 1500


def test_3d_hover_reference_is_a_marker(tmp_path):
    """A hover reference is one point: it must render (as a marker), not as an empty line."""
    r = make_run(2000)
    r.ref[:, 0:3] = [0.0, 0.0, 2.0]
    r.state[:, 0:3] = np.column_stack([np.linspace(1, 0, 2000), np.linspace(-1, 0, 2000),
                                       np.full(2000, 2.0)])
    fig = plot_all(r, tmp_path).figures["fig03_trajectory_3d"]
    ref = [ln for ln in fig.axes[0].lines if ln.get_label().startswith("reference")]
    assert len(ref) == 1 and ref[0].get_marker() not in (None, "None", "", " ")
    assert ref[0].get_markersize() >= 8
    assert "hover point" in ref[0].get_label()
    assert reference_pixels(fig) > 20  # it is visible


@pytest.mark.parametrize("stem", ["fig04_phi", "fig05_theta", "fig06_psi", "fig10_thrust"])
def test_attitude_and_thrust_figures_zoom_into_the_first_2s(tmp_path_factory, stem):
    """The paper's peaks at 0.2 s and 0.6 s must not be a sliver of a 60 s axis."""
    r = make_run(60_001)
    out = tmp_path_factory.mktemp("zoom")
    fig = plot_all(r, out).figures[stem]
    zoom = [ax for ax in fig.axes if ax.get_xlim() == pytest.approx((0.0, ZOOM_S))]
    assert len(zoom) == 1, [ax.get_xlim() for ax in fig.axes]
    full = [ax for ax in fig.axes if ax.get_xlim()[1] >= 60.0]
    assert len(full) == 1
    # the zoomed panel has the first 2 s at full resolution, not the decimated 60 s line
    first = data_lines(zoom[0])[0]
    assert len(first.get_xdata()) >= 1000 and max(first.get_xdata()) <= ZOOM_S + 1e-9
    if stem != "fig10_thrust":
        k = {"fig04_phi": 6, "fig05_theta": 7, "fig06_psi": 8}[stem]
        y = np.degrees(r.state[r.t <= ZOOM_S, k])
        assert min(first.get_ydata()) == pytest.approx(y.min())


def test_short_runs_have_no_zoom_panel(tmp_path):
    fig = plot_all(make_run(1500), tmp_path).figures["fig04_phi"]
    assert len(fig.axes) == 1


def test_comparison_is_scaled_to_the_run_that_completes(tmp_path):
    """paper_vs_tuned_phi: the diverged run set the scale and the tuned run was a flat line."""
    tuned = long_run(seed=1)
    runs = {"paper": paper_like_diverged(), "paper-tuned": tuned}
    fig = plot_comparison(runs, tmp_path, prefix="cmp").figures["cmp_phi"]
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    y = np.degrees(tuned.state[:, 6])
    assert lo <= y.min() and hi >= y.max()
    assert (hi - lo) <= 1.5 * np.ptp(y)  # the tuned run fills the axes
    marks = [ln for ln in ax.lines if ln.get_label().startswith("paper: off scale")]
    assert len(marks) == 1 and not marks[0].get_clip_on()
    assert marks[0].get_ydata()[0] == pytest.approx(hi)  # at the axis edge where it leaves
    assert 2.5 < marks[0].get_xdata()[0] < 3.3


def test_comparison_draws_each_runs_reference(tmp_path):
    """The one reference drawn was the tuned run's; a run with another reference lost it."""
    a, b = long_run(), long_run(seed=1)
    b.ref[:, 4] *= -2.0  # another phi reference
    fig = plot_comparison({"a": a, "b": b}, tmp_path).figures["cmp_phi"]
    refs = {ln.get_label(): ln for ln in fig.axes[0].lines if ln.get_label().startswith("reference")}
    assert set(refs) == {"reference (a)", "reference (b)"}
    np.testing.assert_allclose(max(refs["reference (b)"].get_ydata()),
                               np.degrees(b.ref[:, 4]).max())
    # identical references share one line that names both runs
    fig = plot_comparison({"a": a, "c": long_run(seed=2)}, tmp_path / "same").figures["cmp_phi"]
    refs = [ln.get_label() for ln in fig.axes[0].lines if ln.get_label().startswith("reference")]
    assert refs == ["reference (a, c)"]


def test_rule_figure_only_with_an_expert_controller(tmp_path):
    """Fig. 13 of an all-classic scenario was solid grey."""
    r = make_run(500)
    r.rule[:] = 0
    r.meta["controllers"] = dict.fromkeys(("x", "y", "z", "phi", "theta", "psi"), "classic")
    assert not has_expert(r)
    files = plot_all(r, tmp_path)
    assert "fig13_rule_activity" not in figure_names(r)
    assert [p.stem for p in files] == [n for n in FIGURE_NAMES if n != "fig13_rule_activity"]
    assert not (tmp_path / "fig13_rule_activity.png").exists()
    r.meta["controllers"]["x"] = "expert"
    assert has_expert(r) and figure_names(r) == FIGURE_NAMES
    r.meta = {}  # no meta: decided by the logged rule codes
    assert not has_expert(r)
    r.rule[10, 2] = 3
    assert has_expert(r)


def test_failed_rotor_line_is_visible(tmp_path):
    """A failed rotor's 0 RPM line sat behind the legend (and on the bottom spine)."""
    fig = plot_all(failed_rotor_run(), tmp_path).figures["fig12_rotor_speeds"]
    ax = fig.axes[0]
    r = rendered(fig)
    line = [ln for ln in data_lines(ax) if np.all(np.asarray(ln.get_ydata()) == 0.0)]
    assert len(line) == 1 and line[0].get_label().startswith("ω3")
    pts = line[0].get_transform().transform(line[0].get_xydata())
    assert np.all(pts[:, 1] > ax.bbox.y0 + 3) and np.all(pts[:, 1] < ax.bbox.y1)  # off the spine
    for leg in legends(fig):
        lb = leg.get_window_extent(r)
        hidden = np.count_nonzero((pts[:, 0] >= lb.x0) & (pts[:, 0] <= lb.x1)
                                  & (pts[:, 1] >= lb.y0) & (pts[:, 1] <= lb.y1))
        assert hidden == 0, f"{hidden} samples of the failed rotor behind the legend"
    assert line[0].get_zorder() > max(ln.get_zorder() for ln in ax.lines if ln is not line[0]
                                      and ln in data_lines(ax))


@pytest.mark.slow
def test_fault_markers_on_rotor_speed_and_error_figures(tmp_path):
    """A fault and its detection are vertical lines on fig12 and fig14 (issue 20)."""
    r = make_run()
    r.meta["events"] = [
        {"t_s": 0.5, "kind": "fault", "rotor": 1, "text": "rotor 1 off"},
        {"t_s": 0.7, "kind": "detection", "rotor": 1, "text": "the mixer learns of rotor 1"},
    ]
    figs = plot_all(r, tmp_path).figures
    for name in ("fig12_rotor_speeds", "fig14_errors"):
        ax = figs[name].axes[0]
        marks = {ln.get_label(): ln.get_xdata()[0] for ln in ax.lines
                 if ln.get_label().startswith(("fault", "detection"))}
        assert marks == {"fault rotor 1 at 0.50 s": 0.5, "detection rotor 1 at 0.70 s": 0.7}, name
    plain = plot_all(make_run(), tmp_path / "plain").figures["fig12_rotor_speeds"]
    assert not [ln for ln in plain.axes[0].lines if ln.get_label().startswith("fault")]


def test_plot_all_only_draws_a_subset_in_figure_order(ok_dir, run, tmp_path):
    out, _ = ok_dir
    paths = plot_all(run, tmp_path, only=("fig10_thrust", "fig04_phi"))
    assert [p.name for p in paths] == ["fig04_phi.png", "fig10_thrust.png"]  # figure order
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig04_phi.png", "fig10_thrust.png"]
    for p in paths:  # the same bytes as when every figure is drawn
        assert p.read_bytes() == (out / p.name).read_bytes(), p.name
    assert plot_all(run, tmp_path / "one", only="fig04_phi").figures.keys() == {"fig04_phi"}


def test_plot_all_only_refuses_an_unknown_name(run, tmp_path):
    with pytest.raises(ValueError, match=r"only: 'fig99' is not a figure of this run; "
                                         r"expected any of fig03_trajectory_3d, .*fig04_phi"):
        plot_all(run, tmp_path / "o", only=["fig04_phi", "fig99"])
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_figure_shares_deal_every_figure_once():
    from octopid.commands.drawing import figure_shares

    names = tuple(FIGURE_NAMES)
    assert figure_shares(names, cpus=1) == [names]
    two = figure_shares(names, cpus=2)
    assert two == [names[0::2], names[1::2]]
    assert figure_shares(names, cpus=8) == two  # at most two drawing processes
    assert figure_shares(names[:1], cpus=2) == [names[:1]]
    assert sorted(n for share in figure_shares(names) for n in share) == sorted(names)


def _children() -> set[int]:
    """The live child processes of this one (Linux /proc)."""
    kids: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        with contextlib.suppress(OSError):
            kids |= {int(c) for c in (task / "children").read_text().split()}
    return kids


@pytest.mark.skipif(not hasattr(os, "fork") or not Path("/proc/self/task").exists(),
                    reason="needs fork and /proc")
def test_drawers_started_before_the_flight_draw_its_figures_byte_for_byte(run, ok_dir, tmp_path):
    from octopid.commands.drawing import start_drawers

    before = _children()
    drawers = start_drawers()
    assert drawers is not None and len(_children() - before) == drawers.n
    wait = drawers.draw(run, tmp_path, formats=("png",))
    paths = wait()
    out, one = ok_dir
    assert [p.name for p in paths] == [p.name for p in one]  # plot_all's order
    for p in paths:  # the files one process draws
        assert p.read_bytes() == (out / p.name).read_bytes(), p.name
    drawers.cancel()  # a no-op once the figures are in
    assert _children() - before == set()


@pytest.mark.skipif(not hasattr(os, "fork") or not Path("/proc/self/task").exists(),
                    reason="needs fork and /proc")
def test_drawers_never_handed_a_flight_stop_and_draw_nothing(tmp_path):
    from octopid.commands.drawing import start_drawers

    before = _children()
    drawers = start_drawers()
    assert drawers is not None
    drawers.cancel()  # the run failed before its flight was in
    assert _children() - before == set()
    assert list(tmp_path.iterdir()) == []
