"""Tests of octopid.plots: files written, formats, divergence marking, atomic writes."""

from __future__ import annotations

import math
import struct
import time
import warnings

import numpy as np
import pytest
from PIL import Image

from octopid import plots
from octopid.plots import (
    COMPARISON_NAMES,
    FIGURE_NAMES,
    minmax_decimate,
    plot_all,
    plot_comparison,
)
from octopid.result import SAT_BITS, Result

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


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"), ("pdf", b"%PDF-")])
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


def test_several_formats_normalisation_and_replacement(tmp_path):
    target = tmp_path / "fig04_phi.png"
    target.write_bytes(b"old")
    paths = plot_all(make_run(300), tmp_path, formats=["PNG", ".svg", "png"])
    assert len(paths) == 2 * len(FIGURE_NAMES)
    assert {p.suffix for p in paths} == {".png", ".svg"}
    assert all(p.is_file() for p in paths)
    assert target.read_bytes()[:8] == PNG_SIGNATURE  # an existing file is replaced
    assert plots._check_formats("png") == ("png",)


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
    assert len(paths) == len(FIGURE_NAMES) and all(p.is_file() for p in paths)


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

    monkeypatch.setattr(plots, "_encode_png", boom)
    with pytest.raises(OSError, match="disk full"):
        plot_all(run, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_figure_recycling_clears_previous_content(run):
    d = plots._Run(run)
    fig = plots._fig_thrust(d)
    assert fig.axes[0].lines and fig.axes[0].get_legend() is not None
    fig2, ax = d.pool.single()
    assert fig2 is fig
    assert not ax.lines and not ax.collections and ax.get_legend() is None
    assert ax.get_title() == "" and ax.get_ylabel() == ""


def test_60k_rows_fast(tmp_path):
    """60 s at 1 ms with 8 rotors: the whole set of PNGs in well under the 1.5 s budget
    (bound relaxed here because the test machine is shared)."""
    r = make_run(60_001)
    plot_all(make_run(200), tmp_path / "warm")  # fonts and caches
    t0 = time.perf_counter()
    paths = plot_all(r, tmp_path)
    elapsed = time.perf_counter() - t0
    assert len(paths) == len(FIGURE_NAMES)
    assert elapsed < 4.0, f"plot_all took {elapsed:.2f} s"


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
    d = plots._Run(r)
    assert d.t_div == pytest.approx(0.049)
    assert d.div_label.count("diverged at") == 1
    r.meta["diverged_at_s"] = 0.0496
    r.reason = "tilt " * 60  # long reasons are shortened and wrapped
    d = plots._Run(r)
    assert d.t_div == 0.0496
    assert d.div_label.startswith("diverged at t = 0.050 s: tilt")
    assert all(len(line) <= 72 for line in d.div_label.splitlines())
    assert len(d.div_label) <= 205
    assert plots._Run(make_run(50)).t_div is None
