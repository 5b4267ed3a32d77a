"""First-day items of issue 20: the ground under every preset that starts on it, ``octopid
run`` saying before it flies what ``octopid check`` blocks on (``--strict`` refuses), tables
that fit 80 columns with every word whole, ``reproduce``'s verdict table, "did you mean" for
options, user text printed as it is, and the page defects (tracking min/max, the thrust
panel's rotor limit, the 3-D view's slider and bottom edge, one simulated time)."""

from __future__ import annotations

import io
import json
import math
import re

import numpy as np
import pytest

import octopid
from octopid.analysis.reproduce import verdict_table
from octopid.commands.process import console
from octopid.kernel.result import Result
from octopid.metrics.catalogue import STUDY_METRICS
from octopid.output.pages.plots import SCENE_BOTTOM
from octopid.output.review import flight_from_result, flight_page
from octopid.scenario import preset_names
from test_cli import CLI, env, no_traceback, octopid_cli  # noqa: F401
from test_review import (  # noqa: F401 - browser is a fixture
    assert_clean_load,
    browser,
    figure_specs,
    open_page,
    trace_names,
    write_run_dir,
)

WIDTH = 80


def printed(renderable, width=WIDTH) -> str:
    """What the commands' console prints, at a terminal ``width`` columns wide."""
    buf = io.StringIO()
    con = console()
    con.file, con.width = buf, width
    con.print(renderable)
    return buf.getvalue()


# --------------------------------------------------------------------------------------------
# item 2: the ground where a flight starts on it
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", preset_names())
def test_presets_starting_on_the_ground_have_it(name):
    sc = octopid.load_scenario(name)
    z0 = float(sc.initial.position_m[2])
    if z0 < 0.5:  # at or near z = 0
        assert sc.ground is not None and sc.ground.enabled, name
        assert sc.ground.height_m <= z0


# --------------------------------------------------------------------------------------------
# item 5: run says when a flight cannot work
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("override", "topic"), [
    ("timing.ts_s=1", "linear phi base"),  # meant 1 ms: every loop unstable at 1 s
    ("airframe.mass_kg=8000", "thrust/weight"),  # the rotors give 100 N for 78 kN of weight
])
def test_run_warns_what_check_blocks_on_and_flies(tmp_path, override, topic):
    out = tmp_path / "o"
    p = octopid_cli("run", "paper-tuned", "--set", override, "--set", "timing.duration_s=3",
                    "--no-plots", "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    no_traceback(p)
    lines = p.stderr.splitlines()
    assert lines and all(ln.startswith("octopid: warning: check: ") for ln in lines), p.stderr
    assert any(ln.startswith(f"octopid: warning: check: {topic}: ") for ln in lines), p.stderr
    assert "simulated" in p.stdout and (out / "metrics.json").is_file()  # it flew


def test_run_without_blocking_findings_prints_no_warning(tmp_path):
    p = octopid_cli("run", "paper-tuned", "--set", "timing.duration_s=0.5", "--no-plots",
                    "--out", tmp_path / "o", cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr


@pytest.mark.slow
def test_strict_refuses_and_fail_on_divergence_keeps_its_meaning(tmp_path):
    out = tmp_path / "o"
    p = octopid_cli("run", "paper-tuned", "--set", "timing.ts_s=1", "--strict", "--out", out,
                    cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.splitlines()) == 1 and p.stderr.startswith("octopid: error: --strict: "), p.stderr
    assert "linear phi base" in p.stderr and not out.exists()
    # --fail-on-divergence: the warnings do not make a flight that completes fail
    p = octopid_cli("run", "paper-tuned", "--set", "airframe.mass_kg=8000", "--set",
                    "timing.duration_s=2", "--no-plots", "--fail-on-divergence", "--out", out,
                    cwd=tmp_path)
    status = json.loads((out / "metrics.json").read_text())["status"]
    assert p.returncode == (0 if status == "ok" else 3), (status, p.stderr)
    # --strict on a scenario check passes: it flies
    p = octopid_cli("run", "paper-tuned", "--set", "timing.duration_s=0.5", "--strict",
                    "--no-plots", "--out", tmp_path / "ok", cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr


def test_the_preflight_findings_are_remembered_per_scenario(tmp_path, monkeypatch):
    from octopid.analysis.check import blocking_findings, remembered

    monkeypatch.setattr(remembered, "configure", lambda: str(tmp_path))
    calls = []

    def compute(sc):
        calls.append(sc.name)
        return blocking_findings(sc)

    sc = octopid.load_scenario("paper")
    want = [(f.topic, f.message) for f in blocking_findings(sc)]
    assert want  # paper's navigation loops are unstable near hover
    assert remembered.remembered_blocking(sc, compute) == want and len(calls) == 1
    assert remembered.remembered_blocking(sc, compute) == want and len(calls) == 1  # read back
    (path,) = (tmp_path / "preflight").glob("*.json")
    assert path.name == f"{remembered.preflight_key(sc)}.json"
    # another scenario has its own key (and here no finding)
    other = octopid.load_scenario("paper-tuned")
    assert remembered.preflight_key(other) != remembered.preflight_key(sc)
    assert remembered.remembered_blocking(other, compute) == [] and len(calls) == 2
    # a damaged file is computed again and rewritten
    for junk in ("{", '[["only a topic"]]', "[[1, 2]]"):
        path.write_text(junk)
        assert remembered.remembered_blocking(sc, compute) == want
        assert json.loads(path.read_text()) == [list(f) for f in want]
    assert len(calls) == 5
    # a folder that cannot be written: the findings all the same, nothing left behind
    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setattr(remembered, "configure", lambda: str(blocked))
    assert remembered.remembered_blocking(sc, compute) == want
    monkeypatch.setattr(remembered, "configure", lambda: None)  # no cache at all
    assert remembered.remembered_blocking(sc, compute) == want and len(calls) == 7


# --------------------------------------------------------------------------------------------
# item 6: the terminal
# --------------------------------------------------------------------------------------------


def test_presets_table_fits_80_columns(tmp_path):
    e = env()
    e["COLUMNS"] = str(WIDTH)
    import subprocess

    p = subprocess.run([*CLI, "presets"], cwd=tmp_path, env=e, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert max(len(ln) for ln in p.stdout.splitlines()) <= WIDTH
    assert "…" not in p.stdout
    for name in preset_names():
        assert re.search(rf"│ {re.escape(name)}\s+│", p.stdout), name  # whole, on one line


def _study_summary() -> dict:
    def stat(v):
        return {"value": v, "ci": [0.9 * v, 1.1 * v]}

    return {"study": {"arms": {"a": {"name": "paper-tuned-wind"}}, "sampler": "sobol", "seed": 1},
            "flights": 2000, "failure": {"p": 0.01, "ci": [0.005, 0.02]},
            "outcomes": {"diverged": 1, "crashed": 2, "ok": 1997},
            "metrics": {m.key: {"mean": stat(0.0123456), "median": stat(0.0123),
                                "q05": stat(1.234e-5), "q95": stat(12345.6)}
                        for m in STUDY_METRICS}}


def test_study_table_fits_with_full_metric_names():
    from octopid.study.montecarlo import render

    buf = io.StringIO()
    con = console()
    con.file, con.width = buf, WIDTH
    render(_study_summary(), con)
    out = buf.getvalue()
    assert max(len(ln) for ln in out.splitlines()) <= WIDTH
    assert "…" not in out
    for m in STUDY_METRICS:
        assert re.search(rf"│ {m.key}\s", out), m.key  # the full name, never cut
    for number in ("0.0123", "[0.0111,", "0.0136]", "1.23e+04", "[1.11e+04,", "1.36e+04]"):
        assert number in out, number  # numbers wrap between them, never inside


def test_wide_table_splits_instead_of_cutting_numbers():
    from rich.table import Table

    from octopid.output.terminal import keep_words

    t = Table(title="compare")
    heads = ["metric", "median b - a [Hodges-Lehmann]", "b worse / better", "Wilcoxon p (Holm)",
             "90 % quantile b - a", "95 % quantile b - a"]
    for h in heads:
        t.add_column(h)
    cell = "-1.23e-05 [-1.11e-05, +1.36e-05]"
    t.add_row("control_effort_rad2_s", cell, "120 / 380", "0.000123", cell, cell)
    out = printed(keep_words(t))
    assert max(len(ln) for ln in out.splitlines()) <= WIDTH
    assert "…" not in out
    assert out.count("control_effort_rad2_s") >= 2  # the row label repeats in each part
    assert out.count("[-1.11e-05,") == 3 and out.count("+1.36e-05]") == 3
    for word in ("[Hodges-Lehmann]", "Wilcoxon", "quantile"):
        assert word in out


def test_reproduce_verdict_table():
    from octopid.analysis.paper_claims import CLAIMS

    runs = ("paper", "paper-tuned", "paper-tuned (prioritized)")
    data = {"verdicts": {r: {c.key: ("reproduced" if k % 2 else "not reproduced (+0.3 deg)")
                             for k, c in enumerate(CLAIMS)} for r in runs},
            "reproduced_counts": {r: 3 for r in runs}}
    out = printed(verdict_table(data))
    assert max(len(ln) for ln in out.splitlines()) <= WIDTH
    flat = " ".join(out.replace("│", " ").replace("┃", " ").split())
    for r in runs:
        assert r in flat
    assert "reproduced" in flat and "(+0.3 deg)" in flat
    assert f"measured claims reproduced (of {sum(c.kind == 'measured' for c in CLAIMS)})" in flat


def test_reproduce_command_prints_the_verdicts(tmp_path, monkeypatch, capsys):
    """``octopid reproduce`` prints the verdict table of the reproduction.json it wrote (the
    flights replaced by a stand-in that writes the two files)."""
    from types import SimpleNamespace

    from octopid.analysis.paper_claims import CLAIMS
    from octopid.commands import analysis

    def fake(work, progress=None):
        (work / "reproduction.json").write_text(json.dumps({
            "verdicts": {"paper": {c.key: "not reproduced: diverged at 3.34 s" for c in CLAIMS}},
            "reproduced_counts": {"paper": 0}}))
        md = work / "reproduction.md"
        md.write_text("# Reproduction report\n")
        return md

    monkeypatch.setattr(analysis, "reproduce_all", fake)
    args = SimpleNamespace(update_doc=None, memory_budget=None, out=tmp_path / "r")
    assert analysis.reproduce(args) == 0
    out = capsys.readouterr().out
    assert "octopid reproduce: the paper's claims" in out
    assert "not reproduced: diverged at 3.34 s" in " ".join(out.replace("│", " ").split())
    assert CLAIMS[0].text.split()[0] in out


@pytest.mark.parametrize(("args", "needle"), [
    (["run", "paper", "--fial-on-divergence"], "did you mean '--fail-on-divergence'?"),
    (["run", "paper", "--htlm", "--frce"], "did you mean '--html' for '--htlm', '--force' for '--frce'?"),
    (["montecarlo", "paper", "--runs", "2", "--sampller", "lhs"],
     "did you mean '--sampler' for '--sampller'?"),
    (["rn", "paper"], "did you mean 'run'?"),
])
def test_did_you_mean_for_options(tmp_path, args, needle):
    p = octopid_cli(*args, cwd=tmp_path)
    assert p.returncode == 2
    assert needle in p.stderr and len(p.stderr.splitlines()) == 1, p.stderr


@pytest.mark.slow
def test_user_text_is_printed_as_it_is(tmp_path):
    """A scenario whose name and description hold rich markup and emoji codes."""
    name = "odd [bold]name[/bold] :100:"
    f = tmp_path / "odd.toml"
    f.write_text(f'extends = "hover"\nname = "{name}"\n'
                 'description = "[red]not red[/red] :thumbs_up:"\n[timing]\nduration_s = 0.2\n')
    p = octopid_cli("run", f, "--no-plots", "--out", tmp_path / "o", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"octopid run {name}" in p.stdout
    assert "💯" not in p.stdout
    q = octopid_cli("check", f, cwd=tmp_path)
    assert f"octopid check {name}" in q.stdout and "💯" not in q.stdout


# --------------------------------------------------------------------------------------------
# item 6: the page and figure defects
# --------------------------------------------------------------------------------------------


def _helix(n=3001, ts=1e-3, status="ok", reason="", meta=None) -> Result:
    t = np.arange(n) * ts
    state = np.zeros((n, 12))
    state[:, 0] = 3 * np.cos(0.5 * t)
    state[:, 1] = 3 * np.sin(0.5 * t)
    state[:, 2] = 0.1 * t
    state[:, 6] = 0.05 * np.sin(3 * t)
    ref = np.zeros((n, 6))
    ref[:, :3] = state[:, :3] + 0.01
    thrust = 78.5 + 10 * np.sin(t)
    base = {"scenario": "synthetic", "hover_speed_rad_s": 340.0, "weight_N": 78.48,
            "thrust_max_N": 156.0, "thrust_min_N": 0.0, "rotor_thrust_max_N": 100.05,
            "speed_min_rpm": 100.0, "speed_max_rpm": 3700.0}
    return Result(t=t, state=state, ref=ref, u=np.ones((n, 6)), moments=np.zeros((n, 3)),
                  thrust_cmd=thrust, thrust_sat=thrust, thrust=thrust,
                  rotor_speed=np.full((n, 8), 340.0), rule=np.zeros((n, 6), dtype=np.int8),
                  sat=np.zeros(n, dtype=np.int32), status=status, reason=reason,
                  meta={**base, **(meta or {})})


def _tracking_rows(text: str) -> dict[str, list[str]]:
    part = text.split("<h3>Tracking, per axis</h3>", 1)[1].split("</table>", 1)[0]
    rows = {}
    for tr in re.findall(r"<tr>(.*?)</tr>", part, flags=re.S):
        cells = [re.sub(r"<[^>]+>", "", c).strip()
                 for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", tr, re.S)]
        if cells and cells[0] != "axis":
            rows[cells[0]] = cells
    return rows


def test_tracking_table_gives_min_max_for_positions(tmp_path):
    path = flight_page(_helix(), tmp_path / "p.html")
    rows = _tracking_rows(path.read_text())
    for axis in ("x", "y", "z"):
        lo, hi = rows[axis][6], rows[axis][7]
        assert "n/a" not in lo and "n/a" not in hi, rows[axis]
        assert " m" in lo and " m" in hi
    # x = 3 cos(t / 2) over 3 s, z = 0.1 t
    assert rows["x"][6].startswith("0.2122 m") and rows["x"][7].startswith("3.0000 m")
    assert rows["z"][6].startswith("0.0000 m") and rows["z"][7].startswith("0.3000 m")


def test_thrust_panel_draws_the_rotor_limit_and_scales_to_it(tmp_path):
    path = flight_page(_helix(), tmp_path / "p.html")
    spec = figure_specs(path.read_text())["panels"]
    names = trace_names(spec)
    assert "rotor limit 100.0 N" in names, names
    assert "F_T max 156 N (off scale)" in names
    th = next(tr for tr in spec["data"] if tr.get("name") == "rotor limit 100.0 N")
    yaxis = "yaxis" + th.get("yaxis", "y")[1:]
    lo, hi = spec["layout"][yaxis]["range"]
    assert 100.05 < hi < 110.0 and lo < 78.48  # the data, m g and the rotor limit, not 156 N


def test_thrust_figure_draws_the_rotor_limit(tmp_path):
    from octopid.output.figures import plot_all

    fig = plot_all(_helix(), tmp_path).figures["fig10_thrust"]
    ax = fig.axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert any(lab.startswith("rotor limit") and "100.0 N" in lab for lab in labels), labels
    assert any("F_T,max = 156.0 N (off scale)" == lab for lab in labels), labels
    assert 100.05 < ax.get_ylim()[1] < 110.0


def test_vehicle_view_keeps_its_bottom_edge_and_few_slider_ticks(tmp_path):
    path = flight_page(_helix(), tmp_path / "p.html")
    v = figure_specs(path.read_text())["vehicle"]["layout"]
    assert v["scene"]["domain"]["y"][0] == SCENE_BOTTOM > v["sliders"][0]["y"]
    assert v["sliders"][0]["minorticklen"] == 0  # one tick per label, not one per frame


def test_page_says_one_simulated_time(tmp_path):
    """A flight diverged at 3.342 s, its CSV every 10 ms (last row 3.340 s): the page says
    3.342 s, the time the CLI prints, everywhere."""
    sc = octopid.load_scenario("paper", ["ground.enabled=false"])
    r = _helix(n=3343, status="diverged", reason="diverged at t = 3.342 s: |roll| 80.1 deg > 80 deg",
               meta={"diverged_at_s": 3.342})
    write_run_dir(tmp_path / "run", r, sc, every=10)
    flight = octopid.output.review.flight_from_run_dir(tmp_path / "run")
    assert flight.t[-1] == pytest.approx(3.34)
    text = flight_page(tmp_path / "run", tmp_path / "p.html").read_text()
    assert "3.342 s" in text and "3.340 s" not in text
    assert math.isclose(json.loads((tmp_path / "run" / "metrics.json").read_text())["divergence_time"], 3.342)
    mem = flight_from_result(r)
    assert mem.status == "diverged"


@pytest.mark.browser
def test_vehicle_view_in_chromium(browser, tmp_path):  # noqa: F811
    """Drawn: the 3-D scene ends above the slider (its bottom tick labels are not covered),
    and the slider has a tick per label, not 200 crowded ones."""
    path = flight_page(_helix(), tmp_path / "p.html")
    info = open_page(browser, path)
    assert_clean_load(info, 2)
    got = browser.execute_script("""
        var gd = document.getElementById('vehicle') || document.querySelector('.js-plotly-plot');
        var scene = gd.querySelector('#scene') || gd.querySelector('.gl-container > div');
        var rail = gd.querySelector('.slider-rail-rect');
        var ticks = Array.from(gd.querySelectorAll('.slider-tick-rect')).filter(function (t) {
          return t.getBoundingClientRect().height > 0.5; });
        var labels = gd.querySelectorAll('.slider-label');
        return {scene: scene.getBoundingClientRect().bottom, rail: rail.getBoundingClientRect().top,
                ticks: ticks.length, labels: labels.length};""")
    assert got["scene"] <= got["rail"], got
    assert 2 <= got["labels"] <= 40 and got["ticks"] <= got["labels"], got  # was 200 ticks
