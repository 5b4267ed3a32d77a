"""The flight-review and study pages (octopid.output.review): content, self-containment, size, the
run-folder path against the in-memory path, the CLI, and the pages in a real browser.

Browser tests (``@pytest.mark.browser``) drive headless Chromium through selenium with the
network off.  They need Chromium, chromedriver (Debian: chromium-driver) and selenium; without
any of them they fail in CI (``CI=true``) and are skipped elsewhere.
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

import octopid
from conftest import RESULT_ARRAYS
from octopid.kernel.result import SAT_BITS, Result
from octopid.metrics import compute_metrics
from octopid.output import write_json, write_timeseries_csv, write_toml
from octopid.output.review import (
    PAGE_POINTS,
    Chart,
    Section,
    Table,
    flight_from_result,
    flight_from_run_dir,
    flight_page,
    study_page,
    verdict_cell,
)

ROOT = Path(__file__).resolve().parents[1]
SCREENSHOT = ROOT / "docs" / "img" / "report.png"
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")
CLI = [sys.executable, "-m", "octopid.cli"]


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def env() -> dict:
    """The environment of a CLI subprocess: the same octopid as this test process."""
    e = dict(os.environ)
    src = str(Path(octopid.__file__).resolve().parents[1])
    e["PYTHONPATH"] = os.pathsep.join([src] + [p for p in e.get("PYTHONPATH", "").split(os.pathsep) if p])
    e["COLUMNS"] = "200"
    return e


def octopid_cli(*args, cwd, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], cwd=cwd, env=env(), capture_output=True, text=True,
                          timeout=timeout)


def one_error_line(p: subprocess.CompletedProcess, *needles):
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr and "Traceback" not in p.stdout, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("octopid: error:"), p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


class _Refs(HTMLParser):
    """Every URL-bearing attribute and inline script/style text of a page."""

    def __init__(self):
        super().__init__()
        self.urls: list[tuple[str, str, str]] = []
        self.scripts: list[dict] = []
        self.styles: list[str] = []
        self._in = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href", "data", "poster", "srcset", "action"):
            if a.get(key):
                self.urls.append((tag, key, a[key]))
        if tag == "script":
            self.scripts.append(a)
        if tag in ("style", "script"):
            self._in = tag

    def handle_endtag(self, tag):
        self._in = None

    def handle_data(self, data):
        if self._in == "style":
            self.styles.append(data)


def figure_specs(page: str) -> dict[str, dict]:
    """The plotly figure JSON of each plot on a page, by its div id (strict JSON, as the
    browser's JSON.parse reads it)."""
    out = {}
    for m in re.finditer(r'<script type="application/json" class="octopid-fig" data-target="([^"]+)">(.*?)'
                         r"</script>", page, re.S):
        out[m.group(1)] = json.loads(m.group(2), parse_constant=_not_json)
    return out


def _not_json(token):
    raise AssertionError(f"{token} in a figure: JSON.parse in the browser would reject the page")


def decoded(v) -> np.ndarray:
    """A plotly array (a list or a base64 typed array) as numbers."""
    if isinstance(v, dict) and "bdata" in v:
        return np.frombuffer(base64.b64decode(v["bdata"]), dtype=np.dtype(v["dtype"]))
    return np.asarray([np.nan if x is None else x for x in v], dtype=float)


def trace_names(spec) -> list[str]:
    return [tr.get("name", "") for tr in spec["data"]]


def helix_like(n=60_001, ts=1e-3, n_rotors=8, seed=0) -> Result:
    """A synthetic 60 s, 1 kHz helix flight (no simulation needed)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * ts
    w = 2 * math.pi * 0.02
    ref = np.zeros((n, 6))
    ref[:, 0], ref[:, 1], ref[:, 2] = 3 * np.sin(w * t), 3 * np.cos(w * t), 0.1 * t
    ref[:, 4], ref[:, 5] = 0.004 * np.cos(w * t), 0.005 * np.sin(w * t)
    state = np.zeros((n, 12))
    state[:, 0:3] = ref[:, 0:3] + 0.01 * rng.standard_normal((n, 3))
    state[:, 6] = ref[:, 4] + 0.002 * rng.standard_normal(n)
    state[:, 7] = ref[:, 5] + 0.002 * rng.standard_normal(n)
    state[:, 8] = 0.01 * np.sin(3 * t) * np.exp(-t)
    thrust = 78.5 + 23.5 * np.exp(-t / 0.5) + rng.standard_normal(n)
    rule = rng.integers(0, 6, size=(n, 6)).astype(np.int8)
    rule[:, 5] = 0
    sat = np.where(rng.random(n) < 0.05, SAT_BITS["rotor"] | SAT_BITS["moment"], 0).astype(np.int32)
    meta = {"scenario": "helix-like", "n_rotors": n_rotors, "weight_N": 78.48, "thrust_max_N": 156.0,
            "speed_min_rpm": 100.0, "speed_max_rpm": 3700.0, "hover_speed_rad_s": 342.0,
            "controllers": {"x": "expert", "y": "expert", "z": "expert", "phi": "expert",
                            "theta": "expert", "psi": "classic"}}
    return Result(t=t, state=state, ref=ref, u=rng.standard_normal((n, 6)),
                  moments=rng.standard_normal((n, 3)), thrust_cmd=thrust, thrust_sat=np.minimum(thrust, 156),
                  thrust=thrust, rotor_speed=342.0 + 5 * rng.standard_normal((n, n_rotors)), rule=rule,
                  sat=sat, meta=meta)


class WorldResult(Result):
    """A Result with the optional series other features log (wind, measured state, health)."""

    wind: np.ndarray
    measured: np.ndarray
    health: np.ndarray
    events: list


def world_run(n=20_001) -> WorldResult:
    base = helix_like(n)
    r = WorldResult(**{f: getattr(base, f) for f in ("t", "state", "ref", "u", "moments", "thrust_cmd",
                                                     "thrust_sat", "thrust", "rotor_speed", "rule", "sat",
                                                     "status", "reason", "meta")})
    t = r.t
    r.wind = np.column_stack([3.0 + np.sin(t), 0.5 * np.cos(2 * t), 0.1 * np.sin(5 * t)])
    r.measured = r.state + 0.02
    r.health = np.ones((n, 8))
    r.health[t >= 8.0, 2] = 0.0  # rotor 3 off at 8 s
    r.rotor_speed[t >= 8.0, 2] = 0.0
    r.events = [{"t_s": 8.0, "kind": "fault", "rotor": 3, "text": "rotor 3 off"},
                {"t_s": 8.5, "kind": "detection", "rotor": 3, "text": "the mixer learns of rotor 3"}]
    return r


# --------------------------------------------------------------------------------------------
# fixtures: pages
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tuned_run(tmp_path_factory):
    """``octopid run paper-tuned --html``: the page the issue's "done when" names."""
    cwd = tmp_path_factory.mktemp("tuned")
    out = cwd / "out"
    t0 = time.perf_counter()
    p = octopid_cli("run", "paper-tuned", "--html", "--no-plots", "--out", out, cwd=cwd)
    assert p.returncode == 0, p.stderr
    return out, p, time.perf_counter() - t0


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """``octopid run paper`` without its ground (diverges) with a decimated CSV, then
    ``octopid report``."""
    cwd = tmp_path_factory.mktemp("paper")
    out = cwd / "run"
    p = octopid_cli("run", "paper", "--set", "timing.duration_s=5", "--set", "ground.enabled=false",
                    "--no-plots", "--csv-every", "5", "--out", out, cwd=cwd)
    assert p.returncode == 0, p.stderr
    q = octopid_cli("report", out, cwd=cwd)
    assert q.returncode == 0, q.stderr
    return out, q


@pytest.fixture(scope="module")
def world_page(tmp_path_factory):
    path = tmp_path_factory.mktemp("world") / "world.html"
    flight_page(world_run(), path)
    return path


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    path = tmp_path_factory.mktemp("study") / "study.html"
    rng = np.random.default_rng(1)
    t = np.linspace(0, 60, 60_001)
    study_page(path, "A study <of> things", [
        Section("Claims", "Two paragraphs.\n\nThe second one.", [
            Table("Verdicts", ["claim", "value", "verdict"],
                  [["hover thrust", 78.5, verdict_cell("reproduced")],
                   ["<b>peak</b>", None, verdict_cell("not reproduced (+0.3 deg)")],
                   ["phi amplitude", float("nan"), verdict_cell("not comparable: run too short")]]),
        ]),
        Section("Charts", items=[
            Chart("lines", [{"name": "a", "x": t, "y": np.sin(t)}, {"name": "b", "x": t, "y": np.cos(t),
                                                                   "dash": "dash"}], "t (s)", "y"),
            Chart("bars", [{"name": "m", "x": ["a", "b"], "y": [1.0, None]}], kind="bar", log_y=True),
            Chart("histogram", [{"name": "rms", "x": rng.random(500)}], kind="histogram"),
            Chart("box", [{"name": "rms", "y": rng.random(50)}], kind="box"),
            Chart("failure map", [{"name": "map", "x": [1, 2, 3], "y": [0.1, 0.2], "z": rng.random((2, 3))}],
                  kind="heatmap", note="a note"),
        ]),
    ], subtitle="made by a test")
    return path


# --------------------------------------------------------------------------------------------
# page content (no browser)
# --------------------------------------------------------------------------------------------
def test_run_html_writes_the_page(tuned_run):
    out, p, wall = tuned_run
    page = out / "report.html"
    assert page.is_file()
    assert "4 files in" in p.stdout  # csv, json, toml, html
    assert f"wrote {page} (the flight review)" in p.stdout  # the page is named (issue 20)
    assert not [n for n in os.listdir(out) if n.startswith(".")]  # written atomically
    text = page.read_text()
    assert "Flight review: paper-tuned" in text and "completed" in text
    size = page.stat().st_size
    print(f"\nrun paper-tuned --html --no-plots: {wall:.1f} s wall, report.html {size / 1e6:.2f} MB")
    assert size < 9e6


def test_page_is_self_contained(tuned_run, world_page, study):
    for path in (tuned_run[0] / "report.html", world_page, study):
        text = path.read_text()
        refs = _Refs()
        refs.feed(text)
        external = [u for u in refs.urls if not u[2].startswith(("#", "data:"))]
        assert external == [], f"{path.name}: external references {external}"
        assert all("src" not in s for s in refs.scripts), "a script is loaded from a file or URL"
        assert not any("url(" in s or "@import" in s for s in refs.styles)
        assert "mathjax" not in text[:2000].lower() and "cdn.plot.ly" not in text.split("<script>", 1)[0]
        assert "plotly.js v" in text  # the library itself is in the page


def test_page_holds_every_part(tuned_run):
    text = (tuned_run[0] / "report.html").read_text()
    specs = figure_specs(text)
    assert set(specs) == {"vehicle", "panels"}
    assert text.count('class="octopid-figure"') == 2 and 'data-figures="2"' in text
    v = specs["vehicle"]
    assert v["layout"]["scene"]["aspectmode"] == "data"
    assert v["layout"]["sliders"][0]["steps"] and v["layout"]["updatemenus"][0]["buttons"][0]["label"] == "▶"
    names = trace_names(v)
    for n in ("flown path", "reference", "octocopter", "rotors (colour: speed)", "failed rotor"):
        assert n in names, names
    assert names.index("reference") > names.index("flown path")  # drawn on top
    assert len(v["frames"]) >= 100
    rotors = v["frames"][50]["data"][2]
    assert len(rotors["x"]) == 8 and len(rotors["marker"]["color"]) == 8
    assert rotors["marker"]["cmin"] == 100.0 and rotors["marker"]["cmax"] == 3700.0
    p = specs["panels"]
    names = trace_names(p)
    for n in ("x", "x_d ref", "φ", "θ_d ref", "F_Tc saturated", "produced by the rotors",
              "hover m g = 78.5 N", "F_T max 156 N (off scale)", "u_φ", "ω1", "ω8", "min 100 RPM",
              "max 3700 RPM",
              "active rule", "5 weakest"):
        assert n in names, n
    assert "wind x" not in names and "rotor 1" not in names  # not logged by this run: no panel
    axes = {k: p["layout"][k] for k in p["layout"] if k.startswith("xaxis")}
    free = [k for k, a in axes.items() if "matches" not in a]
    assert len(axes) >= 7 and len(free) == 1  # one time axis: every panel follows the last one
    assert {a["matches"] for a in axes.values() if "matches" in a} == {free[0].replace("axis", "")}
    for part in ("Tracking, per axis", "Key figures", "Assumptions", "Overrides", "resolved scenario",
                 'id="scenario"', "[gains.x]"):
        assert part in text, part


def test_decimation_bounds_the_page(tmp_path):
    """A 60 s, 1 kHz flight: every trace at most PAGE_POINTS points, the data a bounded share."""
    from plotly.offline import get_plotlyjs

    js = len(get_plotlyjs())
    sizes = {}
    for n in (6_001, 60_001):
        path = flight_page(helix_like(n), tmp_path / f"p{n}.html")
        sizes[n] = path.stat().st_size - js
        spec = figure_specs(path.read_text())["panels"]
        longest = max(len(decoded(tr["x"])) for tr in spec["data"] if tr.get("type") == "scatter"
                      and isinstance(tr.get("x"), dict))
        assert longest <= PAGE_POINTS
    assert sizes[60_001] < 2.5e6, sizes
    assert sizes[60_001] < 1.5 * sizes[6_001], sizes  # ten times the samples, about the same page


def test_decimation_keeps_the_peaks(tmp_path):
    r = helix_like(60_001)
    r.state[12_345, 6] = math.radians(7.5)  # a one-sample roll spike
    spec = figure_specs(flight_page(r, tmp_path / "p.html").read_text())["panels"]
    phi = [tr for tr in spec["data"] if tr.get("name") == "φ"][0]
    assert decoded(phi["y"]).max() == pytest.approx(7.5, rel=1e-6)


def write_run_dir(out: Path, result: Result, sc, every: int = 1) -> dict:
    """The files of ``octopid run`` (the same functions the CLI uses)."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = compute_metrics(result)
    write_timeseries_csv(out / "timeseries.csv", result, every=every)
    write_json(out / "metrics.json", metrics)
    write_toml(out / "scenario.toml", sc.to_toml_dict(), header="# resolved scenario of: a test\n")
    return metrics


def test_run_folder_equals_result(tmp_path):
    sc = octopid.load_scenario("paper-tuned", ["timing.duration_s=4", "airframe.failed_rotors=[2]",
                                               "airframe.speed_max_rpm=4500"])
    r = octopid.simulate(sc)
    metrics = write_run_dir(tmp_path / "run", r, sc)
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    a = flight_from_result(r, scenario=sc, metrics=written)
    b = flight_from_run_dir(tmp_path / "run")
    assert (a.name, a.status, a.reason) == (b.name, b.status, b.reason)
    assert set(a.columns) == set(b.columns)
    for c in a.columns:
        np.testing.assert_allclose(b.columns[c], a.columns[c], rtol=1e-9, atol=1e-12, err_msg=c)
    np.testing.assert_allclose(b.rotor_positions_m, a.rotor_positions_m)
    assert b.failed_rotors == a.failed_rotors == (2,)
    assert b.speed_limits_rpm == a.speed_limits_rpm == (100.0, 4500.0)
    assert (b.thrust_limits_N, b.weight_N, b.controllers) == (a.thrust_limits_N, a.weight_N, a.controllers)
    assert b.assumptions == a.assumptions and b.description == a.description
    assert tomllib.loads(b.scenario_text) == tomllib.loads(a.scenario_text)
    assert b.metrics == json.loads(json.dumps(metrics)) == a.metrics
    # the pages: the same figures, traces and (float32) values
    pa = figure_specs(flight_page(a, tmp_path / "a.html").read_text())
    pb = figure_specs(flight_page(b, tmp_path / "b.html").read_text())
    # (the CSV's 10 digits may move a min/max decimation point within its bin on a flat stretch)
    bin_s = 2.0 * float(r.t[-1]) / PAGE_POINTS
    for key in ("vehicle", "panels"):
        assert trace_names(pa[key]) == trace_names(pb[key])
        for ta, tb in zip(pa[key]["data"], pb[key]["data"], strict=True):
            for ax in ("x", "y", "z"):
                if ax not in ta or ta[ax] is None or isinstance(ta[ax], str):
                    continue
                if isinstance(ta[ax], list) and any(isinstance(v, str) for v in ta[ax]):
                    assert ta[ax] == tb[ax]  # categories (the heatmap's axes)
                else:
                    tol = bin_s if (key, ax) == ("panels", "x") else 1e-6
                    np.testing.assert_allclose(decoded(tb[ax]), decoded(ta[ax]), rtol=1e-6, atol=tol,
                                               err_msg=f"{key} {ta.get('name')} {ax}")
    fa, fb = leaves(pa["vehicle"]["frames"]), leaves(pb["vehicle"]["frames"])
    assert [v for v in fa if not isinstance(v, float)] == [v for v in fb if not isinstance(v, float)]
    np.testing.assert_allclose([v for v in fb if isinstance(v, float)],
                               [v for v in fa if isinstance(v, float)], atol=2e-4)  # rounded to 1e-4
    assert "ω2 (failed)" in trace_names(pa["panels"])


def leaves(obj) -> list:
    """Every leaf of a JSON document, in order (text that holds numbers compared as numbers)."""
    if isinstance(obj, dict):
        return [x for k in sorted(obj) for x in [k, *leaves(obj[k])]]
    if isinstance(obj, list):
        return [x for v in obj for x in leaves(v)]
    if isinstance(obj, int | float) and not isinstance(obj, bool):
        return [float(obj)]
    if isinstance(obj, str):
        return [re.sub(r"-?\d+(\.\d+)?", "#", obj)]
    return [obj]


def test_decimated_csv_run_folder(paper_run):
    out, p = paper_run
    assert f"wrote {out / 'report.html'}" in p.stdout
    fl = flight_from_run_dir(out)
    assert np.diff(fl.t)[:3] == pytest.approx([0.005] * 3)  # --csv-every 5 at 1 ms
    assert fl.status == "diverged" and fl.reason.startswith("diverged at t =")
    text = (out / "report.html").read_text()
    assert "DIVERGED" in text and _html_escape(fl.reason) in text
    specs = figure_specs(text)
    assert any(n.startswith("diverged at t =") for n in trace_names(specs["vehicle"]))
    shapes = specs["panels"]["layout"]["shapes"]
    assert any(s["line"].get("color") == "#d62728" and s["x0"] == pytest.approx(fl.metrics["divergence_time"])
               for s in shapes if s["type"] == "line")


def _html_escape(s: str) -> str:
    import html

    return html.escape(s, quote=True)


def test_optional_series_shown_when_present(world_page):
    text = world_page.read_text()
    specs = figure_specs(text)
    names = trace_names(specs["panels"])
    for n in ("wind x", "wind y", "wind z", "x measured", "θ measured", "rotor 1", "rotor 8"):
        assert n in names, n
    ann = [a["text"] for a in specs["panels"]["layout"]["annotations"]]
    assert "fault rotor 3" in ann and "detection rotor 3" in ann
    rects = [s for s in specs["panels"]["layout"]["shapes"] if s["type"] == "rect"]
    assert [(s["x0"], s["x1"]) for s in rects] == [(8.0, 8.5)]  # undetected from fault to detection
    frames = specs["vehicle"]["frames"]
    late = [f for f in frames if len(f["data"][3]["x"]) == 1]  # rotor 3 marked failed
    assert late and len(late) < len(frames)
    assert "rotor 3 failed" in late[0]["data"][3]["text"]
    assert "Events" in text and "the mixer learns of rotor 3" in text


def test_optional_series_skipped_when_absent(tmp_path):
    r = helix_like(2_000)
    spec = figure_specs(flight_page(r, tmp_path / "p.html").read_text())["panels"]
    names = trace_names(spec)
    assert not any(n.startswith(("wind", "rotor ")) or "measured" in n for n in names)
    assert all("rotor" not in a["text"] for a in spec["layout"].get("annotations", []))


def test_all_classic_flight_has_no_rule_band(tmp_path):
    r = helix_like(2_000)
    r.rule[:] = 0
    r.meta["controllers"] = dict.fromkeys(r.meta["controllers"], "classic")
    names = trace_names(figure_specs(flight_page(r, tmp_path / "p.html").read_text())["panels"])
    assert "active rule" not in names


def degenerate(n: int) -> Result:
    """A run of n rows that diverged at once: infinite last state, no meta, 4 rotors."""
    r = helix_like(max(n, 1), n_rotors=4)
    r.meta, r.status, r.reason = {}, "diverged", "diverged at t = 0.000 s: state overflow"
    r.state[-1] = np.inf
    r.thrust[-1] = np.nan
    r.rotor_speed[-1] = np.inf
    if n == 0:
        r = Result(**{f: getattr(r, f)[:0] for f in RESULT_ARRAYS}, status="diverged", reason="no rows")
    return r


@pytest.mark.parametrize("n", [0, 1, 2])
def test_degenerate_runs_give_a_page(tmp_path, n):
    text = flight_page(degenerate(n), tmp_path / "p.html").read_text()
    specs = figure_specs(text)  # strict JSON: no NaN or Infinity
    assert set(specs) == {"vehicle", "panels"} and "DIVERGED" in text
    assert "no scenario given" in text  # the ring of rotors is said to be a stand-in


def test_saturation_spans(tmp_path):
    r = helix_like(10_001)
    r.sat[:] = 0
    r.sat[2000:3000] = SAT_BITS["thrust"]
    r.sat[6000:6001] = SAT_BITS["thrust"]
    spec = figure_specs(flight_page(r, tmp_path / "p.html").read_text())["panels"]
    spans = [tr for tr in spec["data"] if tr.get("fill") == "toself"]
    assert len(spans) == 1 and "thrust saturated" in spans[0]["text"]
    xs = decoded(spans[0]["x"])
    assert xs[0] == pytest.approx(2.0) and xs[1] == pytest.approx(3.0)
    assert np.nanmax(xs) == pytest.approx(6.001)


def test_run_dir_errors(tmp_path):
    with pytest.raises(ValueError, match="no such folder"):
        flight_from_run_dir(tmp_path / "nope")
    (tmp_path / "d").mkdir()
    with pytest.raises(ValueError, match="has no timeseries.csv, metrics.json, scenario.toml"):
        flight_from_run_dir(tmp_path / "d")
    sc = octopid.load_scenario("hover", ["timing.duration_s=0.2"])
    r = octopid.simulate(sc)
    write_run_dir(tmp_path / "d", r, sc)
    (tmp_path / "d" / "metrics.json").write_text("{not json")
    with pytest.raises(ValueError, match="metrics.json.*not JSON"):
        flight_from_run_dir(tmp_path / "d")
    write_run_dir(tmp_path / "d", r, sc)
    csv = tmp_path / "d" / "timeseries.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([lines[0], lines[1].replace(",", ",abc,", 1)] + lines[2:]) + "\n")
    with pytest.raises(ValueError, match="timeseries.csv"):
        flight_from_run_dir(tmp_path / "d")
    csv.write_text("t_s,x_m\n0,1\n")
    with pytest.raises(ValueError, match="lacks the columns"):
        flight_from_run_dir(tmp_path / "d")
    # a scenario.toml that does not load is refused: the page never embeds text it did not
    # validate (it used to be shown, with a note)
    write_run_dir(tmp_path / "d", r, sc)
    (tmp_path / "d" / "scenario.toml").write_text('name = "x"\nbogus = 1\n')
    with pytest.raises(ValueError, match="scenario.toml: gains: required key.*bogus = 1: unknown"):
        flight_from_run_dir(tmp_path / "d")
    assert not (tmp_path / "p.html").exists()


def test_study_page_content(study):
    text = study.read_text()
    assert text.count('class="octopid-figure"') == 5 and 'data-figures="5"' in text
    assert "A study &lt;of&gt; things" in text and "<of>" not in text
    assert "&lt;b&gt;peak&lt;/b&gt;" in text  # cell text is escaped
    assert '<td class="ok">reproduced</td>' in text
    assert '<td class="bad">not reproduced (+0.3 deg)</td>' in text
    assert '<td class="warn">not comparable: run too short</td>' in text
    assert "<p>The second one.</p>" in text and "a note" in text
    specs = list(figure_specs(text).values())
    assert [s["data"][0]["type"] for s in specs] == ["scatter", "bar", "histogram", "box", "heatmap"]
    assert len(decoded(specs[0]["data"][0]["x"])) <= PAGE_POINTS  # long lines decimated
    assert specs[1]["layout"]["yaxis"]["type"] == "log"


def test_study_page_rejects_bad_items(tmp_path):
    with pytest.raises(ValueError, match="kind = 'pie'"):
        study_page(tmp_path / "s.html", "s", [Section("a", items=[Chart("c", [{"x": [1], "y": [1]}],
                                                                       kind="pie")])])
    with pytest.raises(ValueError, match="expected Table or Chart"):
        study_page(tmp_path / "s.html", "s", [Section("a", items=["text"])])
    assert not (tmp_path / "s.html").exists()


def test_verdict_cell():
    assert verdict_cell("reproduced") == ("reproduced", "ok")
    assert verdict_cell("not reproduced: diverged at 3.34 s")[1] == "bad"
    assert verdict_cell("not comparable: run too short")[1] == "warn"


def test_reproduce_page(tmp_path, monkeypatch):
    """reproduce writes reproduce.html with its claims, sweeps, envelope and comparison
    (the sweeps and the comparison cut to one case each to keep the test short)."""
    from octopid.analysis import reproduce as report

    monkeypatch.setattr(report, "sweep_cases", lambda: [("timing.ts_s = 1 ms", {"timing.ts_s": 0.001})])
    monkeypatch.setattr(report, "ENVELOPE", report.ENVELOPE[1:2])
    full = report._scenario_set
    monkeypatch.setattr(report, "_scenario_set", lambda base: dict(list(full(base).items())[3:]))
    import octopid.output.figures as plots

    monkeypatch.setattr(plots, "plot_all", lambda *a, **k: [])
    monkeypatch.setattr(plots, "plot_comparison", lambda *a, **k: [])
    report.reproduce(tmp_path)
    text = (tmp_path / "reproduce.html").read_text()
    for part in ("The paper&#x27;s claims", "Claims and verdicts", "verdict paper-tuned",
                 "The unknowns swept on paper", "Envelope of paper-tuned", "Expert versus classic",
                 "each run with its own reference"):
        assert part in text, part
    assert '<td class="ok">reproduced</td>' in text and 'class="bad">not reproduced' in text
    specs = figure_specs(text)
    phi = next(s for s in specs.values() if s["layout"]["title"]["text"].startswith("Roll angle"))
    names = trace_names(phi)
    for n in ("paper (diverged)", "reference of paper", "reference of paper-tuned"):
        assert n in names, n
    lo, hi = phi["layout"]["yaxis"]["range"]
    assert hi - lo < 10.0  # scaled to the tuned run (degrees), not to the paper run's 80 deg


# --------------------------------------------------------------------------------------------
# the CLI
# --------------------------------------------------------------------------------------------
def test_report_cli_default_and_out(paper_run, tmp_path):
    out, _ = paper_run
    p = octopid_cli("report", out, "--out", tmp_path / "sub" / "r.html", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "sub" / "r.html").stat().st_size > 1e6
    assert p.stderr == ""


@pytest.mark.parametrize("case", ["missing folder", "not a folder", "folder without the files",
                                  "unwritable output", "output is a folder"])
def test_report_cli_bad_input(paper_run, tmp_path, case):
    run_dir, _ = paper_run
    (tmp_path / "afile").write_text("")
    (tmp_path / "empty").mkdir()
    args, needles = {
        "missing folder": ([tmp_path / "nope"], ["nope", "no such folder"]),
        "not a folder": ([tmp_path / "afile"], ["afile", "not a folder"]),
        "folder without the files": ([tmp_path / "empty"], ["empty", "timeseries.csv"]),
        "unwritable output": ([run_dir, "--out", tmp_path / "afile" / "r.html"], ["--out", "cannot write"]),
        "output is a folder": ([run_dir, "--out", tmp_path / "empty"], ["--out", "cannot write"]),
    }[case]
    before = sorted(os.listdir(tmp_path))
    p = octopid_cli("report", *args, cwd=tmp_path)
    one_error_line(p, *needles)
    assert sorted(os.listdir(tmp_path)) == before and os.listdir(tmp_path / "empty") == []


def test_report_help(tmp_path):
    p = octopid_cli("report", "--help", cwd=tmp_path)
    assert p.returncode == 0 and "RUN_DIR" in p.stdout and "--out" in p.stdout
    p = octopid_cli("run", "--help", cwd=tmp_path)
    assert "--html" in p.stdout


# --------------------------------------------------------------------------------------------
# in a real browser
# --------------------------------------------------------------------------------------------
def _browser_missing() -> str:
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not (Path(p).exists() or shutil.which(Path(p).name))]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package")
    if not missing:
        return ""
    return (f"browser tests need {', '.join(missing)} (Debian: apt-get install -y chromium "
            "chromium-driver; pip install selenium); .ci/run installs them")


@pytest.fixture(scope="module")
def browser():
    why = _browser_missing()
    if why:
        if IN_CI:
            pytest.fail(why)
        pytest.skip(why)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="octopid-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--no-first-run", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--enable-unsafe-swiftshader", "--window-size=1500,1000",
                f"--user-data-dir={profile}", "--host-resolver-rules=MAP * ~NOTFOUND"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    driver = webdriver.Chrome(options=opts, service=Service(CHROMEDRIVER if Path(CHROMEDRIVER).exists()
                                                            else shutil.which("chromedriver")))
    driver.set_page_load_timeout(120)
    driver.set_script_timeout(120)
    driver.execute_cdp_cmd("Network.enable", {})
    driver.execute_cdp_cmd("Network.emulateNetworkConditions", {
        "offline": True, "latency": 0, "downloadThroughput": 0, "uploadThroughput": 0})
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


def open_page(driver, path: Path) -> dict:
    """Load a page from file:// and wait until every figure is drawn; what happened."""
    driver.get_log("browser")
    driver.get_log("performance")  # start both logs afresh
    driver.get(path.resolve().as_uri())
    ready = driver.execute_async_script(
        "var done = arguments[arguments.length - 1];"
        "if (!window.octopidReady) { done({error: 'no loader'}); return; }"
        "window.octopidReady.then(function (n) { done({figures: n, ms: window.octopidRenderedMs,"
        " times: window.octopidTimes, loader: window.octopidLoaderStartMs}); },"
        " function (e) { done({error: String(e)}); });")
    requests = []
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            requests.append(msg["params"]["request"]["url"])
    resources = driver.execute_script(
        "return performance.getEntriesByType('resource').map(function (e) { return e.name; })")
    console = driver.get_log("browser")
    return {"ready": ready, "requests": requests, "resources": resources, "console": console}


def assert_clean_load(info: dict, n_figures: int):
    assert "error" not in info["ready"], info["ready"]
    assert info["ready"]["figures"] == n_figures
    errors = [e for e in info["console"] if e["level"] == "SEVERE"]
    assert errors == [], errors
    local = ("file:", "data:", "blob:", "about:")
    assert [u for u in info["requests"] if not u.startswith(local)] == []
    assert [u for u in info["resources"] if not u.startswith(local)] == []


def rendered_plots(driver) -> list[dict]:
    return driver.execute_script("""
        return Array.from(document.querySelectorAll('.js-plotly-plot')).map(function (gd) {
          var paths = Array.from(gd.querySelectorAll('.scatterlayer .trace path.js-line, '
                                 + '.scatterlayer .trace path.js-fill, .barlayer .point path, '
                                 + '.boxlayer path.box'));
          var drawn = paths.filter(function (p) { var d = p.getAttribute('d'); return d && d.length > 10; });
          var canvases = Array.from(gd.querySelectorAll('.gl-container canvas'));
          return {id: gd.id, svg: gd.querySelectorAll('svg.main-svg').length, paths: drawn.length,
                  heatmaps: gd.querySelectorAll('.hm image').length,
                  canvas: canvases.filter(function (c) { return c.width > 100 && c.height > 100; }).length,
                  kind: gd.dataset.kind, traces: gd.data.length};
        });""")


def distinct_colours(png: bytes) -> int:
    from io import BytesIO

    from PIL import Image

    im = Image.open(BytesIO(png)).convert("RGB").resize((200, 200))
    return len(np.unique(np.asarray(im).reshape(-1, 3), axis=0))


@pytest.mark.browser
@pytest.mark.slow
def test_flight_page_renders_offline(browser, tuned_run):
    path = tuned_run[0] / "report.html"
    loads = [open_page(browser, path) for _ in range(3)]
    for info in loads:
        assert_clean_load(info, 2)
    ms = sorted(info["ready"]["ms"] for info in loads)
    t = loads[-1]["ready"]
    print(f"\nreport.html ({path.stat().st_size / 1e6:.2f} MB) rendered in {ms[0]:.0f} / {ms[1]:.0f} / "
          f"{ms[2]:.0f} ms (best / median / worst of 3; plotly.js evaluated by {t['loader']:.0f} ms, "
          f"then {', '.join(f'{k} {v:.0f} ms' for k, v in t['times'].items())})")
    plots = {p["id"]: p for p in rendered_plots(browser)}
    assert set(plots) == {"vehicle", "panels"}
    assert plots["vehicle"]["canvas"] >= 1 and plots["vehicle"]["svg"] >= 1
    assert plots["panels"]["svg"] >= 1 and plots["panels"]["heatmaps"] >= 1
    assert plots["panels"]["paths"] >= 30, plots["panels"]  # the lines of every panel
    shot = browser.find_element("id", "vehicle").screenshot_as_png
    assert distinct_colours(shot) > 40  # the WebGL scene has content, not a blank canvas


@pytest.mark.browser
def test_slider_moves_the_vehicle(browser, tuned_run):
    from selenium.webdriver.common.action_chains import ActionChains

    open_page(browser, tuned_run[0] / "report.html")
    get = ("var gd = document.getElementById('vehicle'); var i = gd.data.findIndex(function (t) {"
           " return t.name === 'octocopter'; }); var p = document.getElementById('panels');"
           " return [Array.from(gd.data[i].x), Array.from(gd.data[i].z), gd.layout.sliders[0].active,"
           " p.layout.shapes[0].x0];")
    x0, z0, active0, cursor0 = browser.execute_script(get)
    assert active0 == 0 and cursor0 == pytest.approx(0.0)
    # a real click on the slider rail, 70 % along (the offset is from the rail's centre)
    rail = browser.find_element("css selector", "#vehicle .slider-rail-rect")
    chain = ActionChains(browser).move_to_element_with_offset(rail, int(rail.size["width"] * 0.2), 0)
    chain.click().perform()
    time.sleep(0.5)
    x1, z1, active1, cursor1 = browser.execute_script(get)
    assert active1 > active0 and (x1 != x0 or z1 != z0)
    assert cursor1 > 5.0  # the time cursor of the panels followed
    # and by Plotly.animate to a named frame
    browser.execute_async_script(
        "var done = arguments[arguments.length - 1]; var gd = document.getElementById('vehicle');"
        "Plotly.animate(gd, ['f190'], {mode: 'immediate', frame: {duration: 0, redraw: true},"
        " transition: {duration: 0}}).then(function () { done(true); });")
    x2, z2, _, _ = browser.execute_script(get)
    assert z2 != z1 and max(v for v in z2 if v is not None) > 4.0  # near the top of the helix
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == []


@pytest.mark.browser
@pytest.mark.slow
def test_panels_share_one_time_axis(browser, tuned_run):
    from selenium.webdriver.common.action_chains import ActionChains

    open_page(browser, tuned_run[0] / "report.html")
    ranges = ("var p = document.getElementById('panels'); return Object.keys(p._fullLayout)"
              ".filter(function (k) { return /^xaxis\\d*$/.test(k); }).map(function (k) {"
              " return p._fullLayout[k].range; });")
    full = browser.execute_script(ranges)
    assert len(full) >= 7 and all(r == pytest.approx([0.0, 60.0], abs=0.5) for r in full)
    buttons = browser.find_elements("css selector", "#panels .updatemenu-button")
    first10 = [b for b in buttons if b.text.strip() == "first 10 s"]
    assert len(first10) == 1
    ActionChains(browser).move_to_element(first10[0]).click().perform()
    time.sleep(0.5)
    assert all(r == pytest.approx([0.0, 10.0], abs=1e-6) for r in browser.execute_script(ranges))
    # a click in a panel moves the vehicle to that time
    plot = browser.find_element("css selector", "#panels .nsewdrag")
    chain = ActionChains(browser).move_to_element_with_offset(plot, int(plot.size["width"] * 0.3), 0)
    chain.click().perform()
    time.sleep(0.8)
    active, cursor = browser.execute_script(
        "var v = document.getElementById('vehicle'), p = document.getElementById('panels');"
        " return [v._fullLayout.sliders[0].active, p.layout.shapes[0].x0];")
    assert 6.0 < cursor < 10.0 and active > 0  # 80 % along the first 10 s


@pytest.mark.browser
@pytest.mark.slow
def test_screenshot_for_the_docs(browser, tuned_run):
    open_page(browser, tuned_run[0] / "report.html")
    browser.execute_async_script(  # show the vehicle a few seconds into the flight
        "var done = arguments[arguments.length - 1]; var gd = document.getElementById('vehicle');"
        "Plotly.animate(gd, ['f60'], {mode: 'immediate', frame: {duration: 0, redraw: true},"
        " transition: {duration: 0}}).then(function () { done(true); });")
    time.sleep(0.3)
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    png = browser.get_screenshot_as_png()
    tmp = SCREENSHOT.with_suffix(".png.part")
    tmp.write_bytes(png)
    os.replace(tmp, SCREENSHOT)
    assert SCREENSHOT.stat().st_size > 50_000 and distinct_colours(png) > 100


@pytest.mark.browser
def test_diverged_report_renders(browser, paper_run):
    out, _ = paper_run
    info = open_page(browser, out / "report.html")
    assert_clean_load(info, 2)
    banner = browser.find_element("id", "status").text
    assert banner.startswith("DIVERGED") and "roll or pitch" in banner
    plots = {p["id"]: p for p in rendered_plots(browser)}
    assert plots["vehicle"]["canvas"] >= 1 and plots["panels"]["paths"] >= 30


@pytest.mark.browser
@pytest.mark.slow
def test_optional_series_render(browser, world_page):
    info = open_page(browser, world_page)
    assert_clean_load(info, 2)
    texts = browser.execute_script(
        "return Array.from(document.querySelectorAll('#panels .annotation-text')).map(function (e) {"
        " return e.textContent; })")
    assert "fault rotor 3" in texts and "detection rotor 3" in texts
    legend = browser.execute_script(
        "return Array.from(document.querySelectorAll('#panels .scrollbox g.traces > text'))"
        ".map(function (e) { return e.textContent; })")
    assert "wind x" in legend and "rotor 3" in legend and "x measured" in legend


@pytest.mark.browser
def test_degenerate_page_renders(browser, tmp_path):
    info = open_page(browser, flight_page(degenerate(1), tmp_path / "p.html"))
    assert_clean_load(info, 2)


@pytest.mark.browser
def test_study_page_renders(browser, study):
    info = open_page(browser, study)
    assert_clean_load(info, 5)
    plots = rendered_plots(browser)
    assert len(plots) == 5
    assert all(p["svg"] >= 1 for p in plots)
    assert all(p["paths"] >= 1 or p["heatmaps"] >= 1 for p in plots), plots


# --------------------------------------------------------------------------------------------
# report reads only validated regular files of the run folder (issue 21)
# --------------------------------------------------------------------------------------------
SECRET = "root-secret-line:x:0:0:do-not-embed"


@pytest.fixture(scope="module")
def hover_dir(tmp_path_factory):
    """A run folder of a 0.5 s hover (the files ``octopid run`` writes)."""
    d = tmp_path_factory.mktemp("hover") / "run"
    sc = octopid.load_scenario("hover", ["timing.duration_s=0.5"])
    write_run_dir(d, octopid.simulate(sc), sc, every=10)
    return d


def _damaged(hover_dir, tmp_path, name, content=None) -> Path:
    d = tmp_path / "run"
    shutil.copytree(hover_dir, d)
    if content is not None:
        (d / name).unlink()
        if callable(content):
            content(d / name)
        else:
            (d / name).write_text(content)
    return d


def _link_outside(path: Path):
    secret = path.parent.parent / "secret.txt"
    secret.write_text(SECRET + "\n")
    path.symlink_to(secret)


def _csv_with_nan(path: Path):
    lines = (path.parent.parent / "good.csv").read_text().splitlines()
    cells = lines[3].split(",")
    cells[1] = "nan"
    lines[3] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("name, content, needles", [
    # a symlink leaving the folder: the linked file appeared in the page
    ("scenario.toml", _link_outside, ["scenario.toml", "symbolic link"]),
    ("metrics.json", _link_outside, ["metrics.json", "symbolic link"]),
    ("timeseries.csv", _link_outside, ["timeseries.csv", "symbolic link"]),
    ("scenario.toml", lambda p: os.mkfifo(p), ["scenario.toml", "not a regular file"]),
    # damaged files: a non-TOML scenario was embedded as is, {} and a header-only CSV gave
    # pages, NaN gave three stderr lines naming no file
    ("scenario.toml", SECRET + "\n", ["scenario.toml", "not valid TOML"]),
    ("scenario.toml", 'extends = "/etc/passwd"\n', ["scenario.toml", "extends", "resolved"]),
    ("scenario.toml", 'name = "x"\nbogus = 1\n', ["scenario.toml", "bogus"]),
    ("metrics.json", "{}", ["metrics.json", "no status"]),
    ("metrics.json", '{"status": "ok", "reason": "", "n_steps": NaN, "axes": {}, "thrust": {}}',
     ["metrics.json", "NaN is not a JSON number"]),
    ("metrics.json", '{"status": "<b>", "reason": "", "n_steps": 1, "axes": {}, "thrust": {}}',
     ["metrics.json", "status"]),
    ("metrics.json", "[" * 100000 + "]" * 100000, ["metrics.json"]),
    ("timeseries.csv", "t_s,x_m\n", ["timeseries.csv", "no rows"]),
    ("timeseries.csv", _csv_with_nan, ["timeseries.csv", "nan in data row 3"]),
])
def test_report_refuses_links_and_damaged_files(hover_dir, tmp_path, name, content, needles):
    shutil.copy(hover_dir / "timeseries.csv", tmp_path / "good.csv")
    d = _damaged(hover_dir, tmp_path, name, content)
    p = octopid_cli("report", d, cwd=tmp_path)
    one_error_line(p, *needles)
    assert SECRET not in p.stderr
    assert not (d / "report.html").exists()


def test_report_of_a_valid_folder_embeds_the_validated_scenario(hover_dir, tmp_path):
    d = _damaged(hover_dir, tmp_path, "scenario.toml")
    p = octopid_cli("report", d, cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    page = (d / "report.html").read_text()
    assert "resolved scenario of: a test" in page and 'name = &quot;hover&quot;' in page


def test_report_accepts_the_non_finite_last_row_of_a_diverged_flight(hover_dir, tmp_path):
    """The kernel logs the state that became non-finite as the last row."""
    d = _damaged(hover_dir, tmp_path, "timeseries.csv")
    lines = (d / "timeseries.csv").read_text().splitlines()
    cells = lines[-1].split(",")
    cells[1:4] = ["nan", "inf", "-inf"]
    lines[-1] = ",".join(cells)
    (d / "timeseries.csv").write_text("\n".join(lines) + "\n")
    p = octopid_cli("report", d, cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    figure_specs((d / "report.html").read_text())  # strict JSON: no NaN or Infinity
