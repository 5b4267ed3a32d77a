"""The command line end to end, in subprocesses: outputs of ``octopid run``, divergence, bad
input (one line on stderr, exit 2, nothing written), presets, help, ``check``, and outputs
that stay complete-or-absent when a run is interrupted."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from PIL import Image

import octopid
from conftest import live_in_group
from octopid.output import atomic_write, timeseries_columns
from octopid.scenario import load_scenario, preset_names

CLI = [sys.executable, "-m", "octopid.cli"]
SCRIPT = Path(sys.executable).with_name("octopid")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_END = b"IEND\xaeB`\x82"
FIGURES = [
    "fig03_trajectory_3d", "fig04_phi", "fig05_theta", "fig06_psi", "fig07_z", "fig08_x",
    "fig09_y", "fig10_thrust", "fig11_moments", "fig12_rotor_speeds", "fig13_rule_activity",
    "fig14_errors",
]
# the rule-activity figure is drawn only when an Expert PID flies (hover, helix-classic: none)
CLASSIC_FIGURES = [f for f in FIGURES if f != "fig13_rule_activity"]
DATA_FILES = ["metrics.json", "scenario.toml", "timeseries.csv"]
AXES = ["x", "y", "z", "phi", "theta", "psi"]


SRC = Path(octopid.__file__).resolve().parents[1]


def env():
    e = dict(os.environ)
    # the subprocesses run this checkout's sources (a relative PYTHONPATH would not follow
    # them into their temporary working folders)
    e["PYTHONPATH"] = os.pathsep.join(p for p in (str(SRC), e.get("PYTHONPATH", "")) if p)
    e["COLUMNS"] = "200"  # rich wraps at 80 columns without a terminal
    e.pop("FORCE_COLOR", None)
    return e


def octopid_cli(*args, cwd, timeout=180) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], cwd=cwd, env=env(), capture_output=True,
                          text=True, timeout=timeout)


def listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def assert_png(path: Path):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert data.endswith(PNG_END), f"{path} is truncated"
    with Image.open(path) as im:
        im.verify()


def read_csv(path: Path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def assert_no_leftovers(d: Path):
    bad = [n for n in listing(d) if n.startswith(".") or n.endswith((".part", ".tmp"))]
    assert bad == [], f"temporary files left in {d}: {bad}"


def no_traceback(p: subprocess.CompletedProcess):
    assert "Traceback" not in p.stdout and "Traceback" not in p.stderr, p.stderr


# --------------------------------------------------------------------------------------------
# octopid run: outputs
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hover_run(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("hover")
    out = cwd / "out"
    p = octopid_cli("run", "hover", "--set", "timing.duration_s=1", "--out", out, cwd=cwd)
    return p, out, cwd


def test_run_hover_exit_and_summary(hover_run):
    p, out, _ = hover_run
    assert p.returncode == 0, p.stderr
    no_traceback(p)
    assert p.stderr == ""
    assert "octopid run hover" in p.stdout
    for axis in AXES:  # one table row per axis
        assert re.search(rf"^\W*{axis}\s+│", p.stdout, re.M), axis
    assert "RMSE" in p.stdout and "ITAE" in p.stdout
    assert re.search(r"3D position error: RMS \d+\.\d+ m, max \d+\.\d+ m", p.stdout)
    assert "DIVERGED" not in p.stdout
    assert f"{len(CLASSIC_FIGURES) + 3} files in {out}" in p.stdout


def test_run_hover_files(hover_run):
    _, out, cwd = hover_run
    assert listing(out) == sorted([f"{f}.png" for f in CLASSIC_FIGURES] + DATA_FILES)
    for f in CLASSIC_FIGURES:
        assert_png(out / f"{f}.png")
    assert_no_leftovers(out)
    assert listing(cwd) == ["out"]  # nothing else written (no default out/<name>)


def test_run_hover_timeseries_csv(hover_run):
    _, out, _ = hover_run
    header, rows = read_csv(out / "timeseries.csv")
    assert header == timeseries_columns(8)
    for col in ("t_s", "x_m", "vx_m_s", "phi_rad", "p_rad_s", "x_d_m", "psi_d_rad", "F_Tc_N",
                "tau_phi_sat_Nm", "w1_rpm", "w8_rpm"):
        assert col in header
    # by default one row per 10 ms of flight (every 10th control step at ts = 1 ms)
    assert len(rows) == round(1.0 / 0.01) + 1
    values = [[float(v) for v in row] for row in rows]  # every value is numeric
    assert all(len(r) == len(header) for r in values)
    assert all(math.isfinite(v) for r in values for v in r)
    t = [r[0] for r in values]
    assert t[0] == 0.0 and t[1] == pytest.approx(0.01) and t[-1] == pytest.approx(1.0)
    assert all(b > a for a, b in zip(t, t[1:], strict=False))
    # the hover preset starts at (1, -1, 2)
    assert values[0][1:4] == [1.0, -1.0, 2.0]


def test_run_hover_metrics_json(hover_run):
    _, out, _ = hover_run
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok"
    assert list(m["axes"]) == AXES
    assert m["n_steps"] == 1001  # samples t = 0, ts, ..., 1 s
    assert m["rms_3d"] > 0


def test_run_hover_scenario_toml(hover_run):
    _, out, _ = hover_run
    d = tomllib.loads((out / "scenario.toml").read_text())
    assert d["name"] == "hover"
    assert d["timing"]["duration_s"] == 1.0
    assert d["trajectory"]["kind"] == "hover"
    assert d["gains"]["x"]["kp"] == 0.3


def test_run_hover_scenario_toml_round_trips(hover_run):
    _, out, _ = hover_run
    again = load_scenario(out / "scenario.toml").model_dump()
    flown = load_scenario("hover", ["timing.duration_s=1"]).model_dump()
    # the description says first that the run differs from the preset (and how)
    assert again.pop("description").startswith(
        "Differs from preset 'hover' by --set timing.duration_s=1. ")
    flown.pop("description")
    assert again == flown


def test_run_no_plots_and_csv_every(tmp_path):
    out = tmp_path / "o"
    p = octopid_cli("run", "hover", "--set", "timing.duration_s=1", "--no-plots",
                    "--csv-every", "10", "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert listing(out) == DATA_FILES  # no figures
    header, rows = read_csv(out / "timeseries.csv")
    assert len(rows) == math.ceil(1001 / 10) == 101
    t = [float(r[0]) for r in rows]
    assert t[0] == 0.0 and t[1] == pytest.approx(0.01) and t[-1] == pytest.approx(1.0)
    assert "3 files in" in p.stdout


@pytest.mark.slow
def test_plot_after_no_plots_draws_the_figures_of_a_run_with_figures(tmp_path):
    args = ("paper", "--set", "timing.duration_s=1", "--set", "ground.enabled=false")
    p = octopid_cli("run", *args, "--out", tmp_path / "with", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    p = octopid_cli("run", *args, "--no-plots", "--out", tmp_path / "later", cwd=tmp_path)
    assert p.returncode == 0 and listing(tmp_path / "later") == DATA_FILES, p.stderr
    p = octopid_cli("plot", tmp_path / "later", cwd=tmp_path)
    assert p.returncode == 0 and "12 figures in" in p.stdout, p.stderr
    assert listing(tmp_path / "later") == listing(tmp_path / "with")
    for name in listing(tmp_path / "with"):  # the same files, byte for byte
        assert (tmp_path / "later" / name).read_bytes() == (tmp_path / "with" / name).read_bytes(), name
    assert_no_leftovers(tmp_path / "later")


@pytest.mark.slow
def test_plot_refuses_what_is_not_a_run_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    for where, needle in ((tmp_path / "empty", "has no timeseries.csv, metrics.json, "
                           "scenario.toml; expected the output folder of 'octopid run'"),
                          (tmp_path / "nowhere", "no such folder")):
        p = octopid_cli("plot", where, cwd=tmp_path)
        assert p.returncode == 2 and len(p.stderr.splitlines()) == 1, p.stderr
        assert p.stderr.startswith("octopid: error: ") and needle in p.stderr, p.stderr
        no_traceback(p)
    # a run folder whose metrics.json is not its scenario's flight: refused, nothing drawn
    out = tmp_path / "o"
    p = octopid_cli("run", "hover", "--set", "timing.duration_s=1", "--no-plots", "--out", out,
                    cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "metrics.json").read_text())
    m["axes"]["z"]["rmse"] = 1.0
    (out / "metrics.json").write_text(json.dumps(m))
    p = octopid_cli("plot", out, "--format", "svg", cwd=tmp_path)
    assert p.returncode == 2 and len(p.stderr.splitlines()) == 1, p.stderr
    assert "gives other metrics" in p.stderr, p.stderr
    assert listing(out) == DATA_FILES


@pytest.mark.slow
def test_run_svg_and_pdf(tmp_path):
    out = tmp_path / "o"
    p = octopid_cli("run", "hover", "--set", "timing.duration_s=1", "--format", "svg,pdf",
                    "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    names = listing(out)
    assert names == sorted([f"{f}.{e}" for f in CLASSIC_FIGURES for e in ("svg", "pdf")] + DATA_FILES)
    for f in CLASSIC_FIGURES:
        svg = (out / f"{f}.svg").read_text()
        assert "<svg" in svg[:2000] and svg.rstrip().endswith("</svg>")
        pdf = (out / f"{f}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF-") and b"%%EOF" in pdf[-64:]
    assert_no_leftovers(out)


@pytest.mark.parametrize("opt, value, needle", [
    ("--format", "gif", "'gif'"),
    ("--format", "png,jpeg", "'png,jpeg'"),
    ("--format", ",", "','"),
    ("--csv-every", "0", "'0'"),
    ("--csv-every", "-3", "'-3'"),
    ("--csv-every", "x", "'x'"),
])
def test_run_bad_option(tmp_path, opt, value, needle):
    p = octopid_cli("run", "hover", opt, value, "--out", tmp_path / "o", cwd=tmp_path)
    assert p.returncode == 2
    no_traceback(p)
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("octopid: error:")]
    assert len(errors) == 1 and p.stderr.splitlines()[-1] == errors[0]
    assert opt in errors[0] and needle in errors[0]
    assert p.stdout == ""
    assert listing(tmp_path) == []


def test_run_bad_option_is_one_line(tmp_path):
    p = octopid_cli("run", "hover", "--format", "gif", cwd=tmp_path)
    assert p.returncode == 2
    assert len(p.stderr.splitlines()) == 1


# --------------------------------------------------------------------------------------------
# divergence
# --------------------------------------------------------------------------------------------

DIVERGED_RE = re.compile(r"DIVERGED: diverged at t = (\d+\.\d+) s: (.+)")


def test_run_diverging(tmp_path):
    out = tmp_path / "o"
    # without its ground (the shipped preset crashes at 2.24 s, tests/test_run_folder.py)
    p = octopid_cli("run", "paper", "--set", "timing.duration_s=5", "--set", "ground.enabled=false",
                    "--csv-every", "1", "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    no_traceback(p)
    m = DIVERGED_RE.search(p.stdout)
    assert m, p.stdout
    t_div = float(m.group(1))
    assert 0.0 < t_div < 5.0
    assert "roll or pitch" in m.group(2) or "position" in m.group(2) or "finite" in m.group(2)
    assert listing(out) == sorted([f"{f}.png" for f in FIGURES] + DATA_FILES)
    for f in FIGURES:
        assert_png(out / f"{f}.png")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "diverged"
    assert metrics["reason"] == m.group(0).removeprefix("DIVERGED: ")
    assert metrics["divergence_time"] == pytest.approx(t_div, abs=1e-3)
    _, rows = read_csv(out / "timeseries.csv")
    assert len(rows) == round(t_div / 0.001) + 1  # truncated at the divergence
    assert float(rows[-1][0]) == pytest.approx(t_div, abs=1e-3)
    assert f"simulated {t_div:.3f} s" in p.stdout
    assert_no_leftovers(out)


def test_run_fail_on_divergence(tmp_path):
    out = tmp_path / "o"
    p = octopid_cli("run", "paper", "--set", "timing.duration_s=5", "--set", "ground.enabled=false",
                    "--no-plots", "--fail-on-divergence", "--out", out, cwd=tmp_path)
    assert p.returncode == 3
    no_traceback(p)
    assert DIVERGED_RE.search(p.stdout)
    assert listing(out) == DATA_FILES
    assert json.loads((out / "metrics.json").read_text())["status"] == "diverged"


# --------------------------------------------------------------------------------------------
# bad input: one line, exit 2, nothing written
# --------------------------------------------------------------------------------------------

BAD_TOML_SYNTAX = 'extends = "hover"\n[gains.x\nkp = 1\n'
BAD_TOML_KEY = 'extends = "hover"\n\n[gains.x]\nbogus_gain = 1.5\n'

BAD_INPUT = {
    "negative gain": (["hover", "--set", "gains.x.kp=-1"], ["gains.x.kp", "-1"]),
    "non-numeric gain": (["hover", "--set", "gains.x.kp=abc"], ["gains.x.kp", "abc"]),
    "unknown override key": (["hover", "--set", "nonsense.key=1"], ["nonsense", "1", "unknown"]),
    "override without =": (["hover", "--set", "noequals"], ["noequals", "KEY=VALUE"]),
    "TOML syntax error": (["syntax.toml"], ["syntax.toml", "TOML", "line 2"]),
    "TOML unknown key": (["unknown.toml"], ["unknown.toml", "gains.x.bogus_gain", "1.5",
                                            "unknown key"]),
    "missing file": (["missing.toml"], ["missing.toml", "not found"]),
    "unknown preset": (["no-such-preset"], ["no-such-preset", "preset", "hover"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_run_bad_input(tmp_path, case):
    args, needles = BAD_INPUT[case]
    (tmp_path / "syntax.toml").write_text(BAD_TOML_SYNTAX)
    (tmp_path / "unknown.toml").write_text(BAD_TOML_KEY)
    before = listing(tmp_path)
    p = octopid_cli("run", *args, "--out", tmp_path / "o", cwd=tmp_path)
    assert p.returncode == 2, (p.stdout, p.stderr)
    no_traceback(p)
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("octopid: error:")
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert p.stdout == ""
    assert listing(tmp_path) == before  # no output folder, no default out/


def test_check_bad_input(tmp_path):
    p = octopid_cli("check", "hover", "--set", "gains.z.ki=-2", "--json", tmp_path / "c.json",
                    cwd=tmp_path)
    assert p.returncode == 2
    no_traceback(p)
    assert p.stderr.splitlines() == [p.stderr.strip()]
    assert p.stderr.startswith("octopid: error:") and "gains.z.ki" in p.stderr and "-2" in p.stderr
    assert listing(tmp_path) == []


def test_run_unwritable_out(tmp_path):
    (tmp_path / "afile").write_text("")
    p = octopid_cli("run", "hover", "--set", "timing.duration_s=0.1", "--no-plots",
                    "--out", tmp_path / "afile" / "sub", cwd=tmp_path)
    no_traceback(p)
    assert p.returncode == 2
    assert p.stderr.startswith("octopid: error:") and len(p.stderr.splitlines()) == 1


def test_run_non_utf8_file_names_file(tmp_path):
    (tmp_path / "latin.toml").write_bytes(b'name = "\xff\xfe"\n')
    p = octopid_cli("run", "latin.toml", "--out", tmp_path / "o", cwd=tmp_path)
    assert p.returncode == 2
    no_traceback(p)
    assert p.stderr.startswith("octopid: error:") and "latin.toml" in p.stderr


def test_run_name_with_brackets(tmp_path):
    p = octopid_cli("run", "hover", "--set", 'name="a[/]b"', "--set", "timing.duration_s=0.1",
                    "--no-plots", "--out", tmp_path / "o", cwd=tmp_path)
    no_traceback(p)
    assert p.returncode == 0
    assert "octopid run a[/]b" in p.stdout


def test_run_out_dir_with_brackets_is_printed_verbatim(tmp_path):
    out = tmp_path / "run[red]1"
    p = octopid_cli("run", "hover", "--set", "timing.duration_s=0.1", "--no-plots", "--out", out,
                    cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert listing(out) == DATA_FILES
    assert f"3 files in {out}" in p.stdout


# --------------------------------------------------------------------------------------------
# user scenario files
# --------------------------------------------------------------------------------------------


def test_run_user_file_extends_preset(tmp_path):
    (tmp_path / "mine.toml").write_text('extends = "hover"\n\n[gains.z]\nkp = 5.0\n')
    out = tmp_path / "o"
    p = octopid_cli("run", "mine.toml", "--set", "timing.duration_s=1", "--no-plots",
                    "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "DIVERGED" not in p.stdout
    sc = tomllib.loads((out / "scenario.toml").read_text())
    assert sc["gains"]["z"]["kp"] == 5.0  # the change
    assert sc["gains"]["z"]["ki"] == 1.0 and sc["gains"]["z"]["type"] == "classic"  # inherited
    assert sc["name"] == "hover" and sc["trajectory"]["kind"] == "hover"
    assert sc["trajectory"]["position_m"] == [0.0, 0.0, 2.0]
    assert sc["initial"]["position_m"] == [1.0, -1.0, 2.0]
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


# --------------------------------------------------------------------------------------------
# presets, help, version
# --------------------------------------------------------------------------------------------


def test_presets_lists_every_preset(tmp_path):
    p = octopid_cli("presets", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    names = preset_names()
    assert {"paper", "hover", "helix-classic"} <= set(names)
    for name in names:
        assert re.search(rf"│ {re.escape(name)}\s+│", p.stdout), name
    assert listing(tmp_path) == []


HELP = {
    (): ["run", "presets", "check", "tune", "--version", "--help"],
    ("run",): ["SCENARIO_OR_PRESET", "--set", "--out", "--format", "--csv-every", "--no-plots",
               "--fail-on-divergence"],
    ("check",): ["SCENARIO_OR_PRESET", "--set", "--json"],
    ("tune",): ["--space", "--base", "--seed", "--generations", "--workers", "--allocation",
                "--name", "--out"],
    ("presets",): ["--help", "presets"],
}


@pytest.mark.parametrize("cmd", list(HELP), ids=lambda c: " ".join(c) or "top")
def test_help(tmp_path, cmd):
    p = octopid_cli(*cmd, "--help", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"usage: octopid{''.join(' ' + c for c in cmd)}")
    for needle in HELP[cmd]:
        assert needle in p.stdout, needle
    assert p.stderr == ""


def test_no_command_prints_help(tmp_path):
    p = octopid_cli(cwd=tmp_path)
    assert p.returncode == 2
    assert p.stdout.startswith("usage: octopid")
    assert "COMMAND" in p.stdout and "run" in p.stdout
    no_traceback(p)


def test_version(tmp_path):
    p = octopid_cli("--version", cwd=tmp_path)
    assert p.returncode == 0
    assert p.stdout.strip() == f"octopid {octopid.__version__}"


@pytest.mark.skipif(not SCRIPT.exists(), reason="console script not installed next to python")
def test_console_script_version(tmp_path):
    p = subprocess.run([str(SCRIPT), "--version"], cwd=tmp_path, env=env(), capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0
    assert p.stdout.strip() == f"octopid {octopid.__version__}"


# --------------------------------------------------------------------------------------------
# octopid check
# --------------------------------------------------------------------------------------------


def test_check_paper_blocking_with_json(tmp_path):
    report = tmp_path / "sub" / "check.json"
    p = octopid_cli("check", "paper", "--json", report, cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    no_traceback(p)
    assert "octopid check paper" in p.stdout and "BLOCKING" in p.stdout
    assert "severity" in p.stdout and "topic" in p.stdout and "finding" in p.stdout
    d = json.loads(report.read_text())
    findings = d["findings"]
    assert findings and all({"severity", "topic", "message", "numbers"} <= set(f) for f in findings)
    assert {f["severity"] for f in findings} <= {"ok", "warning", "blocking"}
    blocking = [f["topic"] for f in findings if f["severity"] == "blocking" and f["topic"] != "verdict"]
    assert blocking and d["blocking"] == blocking
    n_warn = sum(f["severity"] == "warning" and f["topic"] != "verdict" for f in findings)
    assert f"({len(blocking)} blocking, {n_warn} warnings)" in p.stdout
    assert_no_leftovers(report.parent)


def test_check_helix_classic_ok(tmp_path):
    p = octopid_cli("check", "helix-classic", cwd=tmp_path)
    assert p.returncode == 0, p.stdout
    assert "(0 blocking" in p.stdout
    assert listing(tmp_path) == []


# --------------------------------------------------------------------------------------------
# interrupted output: nothing partial may look complete
# --------------------------------------------------------------------------------------------


def test_atomic_write_exception_leaves_no_file(tmp_path):
    target = tmp_path / "deep" / "metrics.json"
    with pytest.raises(RuntimeError, match="mid-write"):
        with atomic_write(target) as fh:
            fh.write('{"status": "ok", ')
            raise RuntimeError("mid-write")
    assert not target.exists()
    assert listing(target.parent) == []


HELIX_ROWS = round(60.0 / 0.01) + 1  # the default CSV decimation: one row per 10 ms


def wait_group(pgid: int, timeout=60.0):
    t_end = time.monotonic() + timeout
    while live_in_group(pgid):
        assert time.monotonic() < t_end, "octopid processes still running"
        time.sleep(0.02)


def assert_complete_or_absent(out: Path):
    """Every visible file in ``out`` is complete; no temporary file is left behind."""
    if not out.exists():
        return
    assert_no_leftovers(out)
    for path in out.iterdir():
        if path.suffix == ".png":
            assert path.stem in FIGURES
            assert_png(path)
        elif path.suffix == ".svg":
            assert path.stem in FIGURES
            assert path.read_text().rstrip().endswith("</svg>")
        elif path.suffix == ".pdf":
            assert path.stem in FIGURES
            assert path.read_bytes().rstrip().endswith(b"%%EOF")
        elif path.suffix == ".json":
            assert path.name == "metrics.json"
            json.loads(path.read_text())
        elif path.suffix == ".toml":
            assert path.name == "scenario.toml"
            tomllib.loads(path.read_text())
        elif path.name == "timeseries.csv":
            text = path.read_text()
            assert text.endswith("\n")
            header, rows = read_csv(path)
            assert header == timeseries_columns(8)
            assert len(rows) == HELIX_ROWS
            assert all(len(r) == len(header) for r in rows[-3:])
            assert float(rows[-1][0]) == pytest.approx(60.0)
        else:
            pytest.fail(f"unexpected file {path.name}")


def start_helix(out: Path, cwd: Path) -> subprocess.Popen:
    # three formats: the figures take a few seconds, a window wide enough to interrupt in
    return subprocess.Popen([*CLI, "run", "helix-classic", "--out", str(out),
                             "--format", "png,svg,pdf"], cwd=cwd, env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)


def _default_sigint():
    # a runner started in the background (`cmd &` in a script) ignores SIGINT, and an
    # ignored signal stays ignored across exec: Python would then install no Ctrl-C handler
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_entry(p: subprocess.Popen, out: Path, prefix: tuple[str, ...], timeout=60.0):
    t_end = time.monotonic() + timeout
    while p.poll() is None and time.monotonic() < t_end:
        if out.exists() and any(n.startswith(prefix) for n in os.listdir(out)):
            return
        time.sleep(0.005)


def wait_for_work(p: subprocess.Popen, parent: Path, name: str, prefix: tuple[str, ...],
                  timeout=60.0):
    """Wait until the run's temporary folder holds an entry starting with ``prefix``."""
    t_end = time.monotonic() + timeout
    while p.poll() is None and time.monotonic() < t_end:
        for d in work_dirs(parent, name):
            with contextlib.suppress(FileNotFoundError):
                if any(n.startswith(prefix) for n in os.listdir(d)):
                    return
        time.sleep(0.005)


def sigint_after(p: subprocess.Popen, wait) -> str:
    """``wait()``, then SIGINT to the run's process group (as a terminal's Ctrl-C); the run's
    stderr once it and its children have ended.  Fails if the run ended before the signal."""
    try:
        wait()
        interrupted = p.poll() is None
        if interrupted:
            os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    wait_group(p.pid)
    assert interrupted, "the run ended before the signal"
    return err


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists() or os.name != "posix",
                                reason="needs POSIX signals and /proc")


@needs_proc
@pytest.mark.parametrize("when", ["after 1.0 s", "during the first write", "after the first figure"])
def test_sigint_leaves_only_complete_files(tmp_path, when):
    """Ctrl-C (SIGINT to the whole process group) during a 60 s helix run."""
    out = tmp_path / "o"
    p = start_helix(out, tmp_path)

    def wait():
        if when == "after 1.0 s":
            time.sleep(1.0)
        elif when == "during the first write":  # the run's temporary folder gets its files
            wait_for_work(p, tmp_path, "o", ("",))
        else:  # some files complete, others being written
            wait_for_work(p, tmp_path, "o", ("fig",))

    err = sigint_after(p, wait)
    assert p.returncode in (0, 130), err
    if p.returncode == 130:
        assert err.splitlines() == ["octopid: interrupted"], err
        assert listing(tmp_path) == []  # no folder, no temporary folder, no lock file
    assert_complete_or_absent(out)


def work_dirs(parent: Path, name: str) -> list[Path]:
    """The hidden temporary folders a run into ``parent/name`` writes before its commit."""
    return sorted(parent.glob(f".{name}.octopid-*"))


@needs_proc
@pytest.mark.parametrize("delay_s", [0.2, pytest.param(1.5, marks=pytest.mark.slow),
                                     pytest.param(4.0, marks=pytest.mark.slow)])
def test_sigint_while_the_kernel_compiles_is_a_clean_interrupt(tmp_path, delay_s):
    """Ctrl-C before the flight's first step (an empty numba cache: the kernel is being
    compiled): exit 130 with one line, no partial result, nothing left behind.  The signal
    may land in Python code of numba's compiler (it propagates) or in one of llvmlite's ctypes
    callbacks (Python swallows it there; the run raises it again after the flight)."""
    out = tmp_path / "o"
    e = env()
    e["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")  # cold: compiling takes > 10 s
    p = subprocess.Popen([*CLI, "run", "hover", "--out", str(out), "--no-plots"], cwd=tmp_path,
                         env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, preexec_fn=_default_sigint)

    def wait():
        t_end = time.monotonic() + 60.0
        while p.poll() is None and not work_dirs(tmp_path, "o") and time.monotonic() < t_end:
            time.sleep(0.005)
        time.sleep(delay_s)  # inside simulate(): the compile of the kernel has begun

    err = sigint_after(p, wait)
    assert p.returncode == 130, err
    assert err.splitlines() == ["octopid: interrupted"], err
    assert not out.exists() and work_dirs(tmp_path, "o") == []


@needs_proc
def test_sigint_to_parent_stops_plotting(tmp_path):
    out = tmp_path / "o"
    p = start_helix(out, tmp_path)
    try:
        # the plotting child has started: figures appear in the run's temporary folder
        t_end = time.monotonic() + 60
        while p.poll() is None and time.monotonic() < t_end and not any(
                n.startswith((".fig", "fig")) for d in work_dirs(tmp_path, "o")
                for n in os.listdir(d)):
            time.sleep(0.005)
        assert p.poll() is None
        os.kill(p.pid, signal.SIGINT)
        p.wait(timeout=120)
        _, err = p.communicate(timeout=120)  # returns when every writer of stderr is gone
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    wait_group(p.pid)
    assert p.returncode == 130
    assert err.splitlines() == ["octopid: interrupted"], err
    # nothing of the interrupted run is left: no folder, no temporary folder, no lock file
    assert listing(tmp_path) == []
