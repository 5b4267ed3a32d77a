"""Robustness (issue 11, and the everyday-use items of issue 10 in the same code): every
input gets a result or one clean error, memory is bounded before the work, outputs are
checked first and written as one unit, signals stop everything together, and the numba
cache heals itself.

Each test names the case of the issue it covers.  CLI behaviour is tested in-process
(``octopid.cli.main``) where that is enough, and in subprocesses for signals, the cache and
the exit paths of a real process.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import octopid
from conftest import live_in_group
from octopid import cli
from octopid import memory as budget
from octopid.control import PID, ExpertPID
from octopid.kernel.sim import log_bytes_per_step, run_bytes
from octopid.output import RunFolder, folder_name, scenario_identity, write_timeseries_csv
from octopid.scenario import ScenarioError, load_scenario
from octopid.scenario.fly import simulate
from octopid.vehicle.allocation import allocate, allocate_detailed
from octopid.vehicle.dynamics import derivative, euler_rate_matrix, open_loop, rotation_matrix, step

SRC = Path(octopid.__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "octopid.cli"]
needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists() or os.name != "posix",
                                reason="needs POSIX signals and /proc")


def env(**extra) -> dict:
    """The environment of a CLI subprocess: this checkout's sources first on the path."""
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join(p for p in (str(SRC), e.get("PYTHONPATH", "")) if p)
    e["COLUMNS"] = "200"
    e.pop("FORCE_COLOR", None)
    e.pop(budget.ENV, None)
    if "OCTOPID_CACHE_DIR" in extra:
        e.pop("NUMBA_CACHE_DIR", None)  # set by octopid in this process; it would win
    e.update(extra)
    return e


def run_cli(*args, cwd, timeout=180, **extra) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], cwd=cwd, env=env(**extra),
                          capture_output=True, text=True, timeout=timeout)


def one_error_line(stderr: str, *needles) -> str:
    """stderr is exactly one ``octopid: error:`` line holding every needle."""
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("octopid: error: "), stderr
    for n in needles:
        assert str(n) in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def octo(capsys, monkeypatch, tmp_path):
    """``octo(*argv)`` runs ``octopid.cli.main`` in this process in ``tmp_path`` and gives
    ``(status, stdout, stderr)``; signal handlers and the budget variable are restored."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(budget.ENV, raising=False)
    monkeypatch.setenv("COLUMNS", "200")
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def call(*argv):
        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as exc:  # argparse's one-line errors
            rc = exc.code
        finally:
            for s, h in saved.items():
                signal.signal(s, h)
            cli._stopping.clear()
            os.environ.pop(budget.ENV, None)
        out, err = capsys.readouterr()
        return rc, out, err

    return call


def listing(d: Path) -> list[str]:
    return sorted(p.name for p in Path(d).iterdir())


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def error_of(*args, **kw) -> str:
    """The one-line ScenarioError message of load_scenario(*args)."""
    with pytest.raises(ScenarioError) as ei:
        load_scenario(*args, **kw)
    msg = str(ei.value)
    assert "\n" not in msg
    return msg


# ============================================================================================
# Tracebacks (issue 11): deep nesting, huge integers, overflow, memory, corrupt cache
# ============================================================================================


@pytest.mark.parametrize("body", ["a = " + "[" * 3000 + "]" * 3000,
                                  "a = " + "{b = " * 3000 + "1" + "}" * 3000],
                         ids=["array", "inline table"])
def test_deep_nesting_in_file_is_one_error(tmp_path, body):
    f = write(tmp_path / "deep.toml", 'extends = "hover"\n' + body + "\n")
    msg = error_of(f)
    assert msg.startswith("deep.toml: ") and "nested" in msg


def test_nesting_below_the_recursion_limit_is_refused_too(tmp_path):
    f = write(tmp_path / "deep.toml", 'extends = "hover"\n[gains.x]\nkp = ' + "[" * 50 + "1"
              + "]" * 50 + "\n")
    assert "gains.x.kp" in error_of(f) and "nested more than 8 levels" in error_of(f)


def test_deep_nesting_in_set_value():
    assert "nested too deeply" in error_of("hover", ["gains.x.kp=" + "[" * 3000 + "]" * 3000])


def test_huge_integer_is_one_error(tmp_path):
    big = "1" + "0" * 400
    msg = error_of("hover", [f"airframe.mass_kg={big}"])
    assert "airframe.mass_kg" in msg and "401 digits" in msg and "too large" in msg
    f = write(tmp_path / "big.toml", f'extends = "hover"\n[airframe]\nmass_kg = {big}\n')
    assert "airframe.mass_kg" in error_of(f)


def test_overflowing_rotor_speed_is_one_error():
    msg = error_of("paper-tuned", ["airframe.speed_max_rpm=1e300"])
    assert "airframe.speed_max_rpm = 1e+300" in msg and "magnitude <= 1e+12" in msg


def test_memory_refused_up_front_cli(tmp_path):
    """``run paper-tuned --set timing.duration_s=400000 --no-plots``: 120 GiB, then an empty
    folder.  Now: exit 2 at once with the estimate and what shrinks it; nothing written."""
    t0 = time.monotonic()
    p = run_cli("run", "paper-tuned", "--set", "timing.duration_s=400000", "--no-plots",
                cwd=tmp_path)
    assert p.returncode == 2
    line = one_error_line(p.stderr, "timing.duration_s = 400000", "4e+08 control steps",
                          "GB of memory", "322 B of log per step", "--memory-budget",
                          "timing.ts_s")
    assert re.search(r"needs about \d+ GB", line)
    assert listing(tmp_path) == []  # no folder
    assert time.monotonic() - t0 < 30


def test_memory_budget_option_env_and_api(octo, monkeypatch):
    # 5 s at ts = 1e-6: 5e6 steps, about 4.8 GB with 3x the 322 B log: over a 200 MB budget
    rc, out, err = octo("run", "hover", "--set", "timing.ts_s=1e-6", "--set",
                        "timing.duration_s=5", "--memory-budget", "200M", "--no-plots")
    assert rc == 2 and out == ""
    one_error_line(err, "5e+06 control steps", "the memory budget (210 MB)")
    rc, _, err = octo("check", "hover", "--set", "timing.ts_s=1e-6", "--set",
                      "timing.duration_s=5", "--memory-budget", "200M")
    assert rc == 2 and "5e+06 control steps" in err  # check refuses what run refuses
    monkeypatch.setenv(budget.ENV, "100M")
    assert "OCTOPID_MEMORY_BUDGET=100M" in error_of("hover", ["timing.duration_s=1000"])
    monkeypatch.delenv(budget.ENV)
    assert "memory budget" in error_of("hover", memory_budget="1M")
    assert load_scenario("hover", ["timing.duration_s=1000"], memory_budget="none")
    rc, _, err = octo("run", "hover", "--memory-budget", "lots")
    assert rc == 2 and "--memory-budget" in err and "'lots'" in err


def test_memory_estimate_matches_the_log_layout():
    n = 1000
    assert log_bytes_per_step(8) == 322
    need, per = run_bytes(n, 8)
    assert per == 322 and need == budget.BASE_BYTES + budget.WORK_FACTOR * 322 * (n + 1)
    r = simulate(load_scenario("hover", ["timing.duration_s=1"]))
    logged = sum(a.nbytes for a in (r.t, r.state, r.ref, r.u, r.moments, r.thrust_cmd,
                                    r.thrust_sat, r.thrust, r.rotor_speed, r.sat, r.rule))
    assert logged == 322 * r.n
    for text, value in (("2G", 2 * 2**30), ("500MB", 5e8), ("1.5GiB", 1.5 * 2**30),
                        ("800000000", 8e8), ("none", math.inf)):
        assert budget.parse_size(text) == value
    for bad in ("", "-1G", "2X", "0", True, None):
        with pytest.raises(ValueError, match="--memory-budget"):
            budget.parse_size(bad)


def test_timeseries_csv_streams(tmp_path):
    """``write_timeseries_csv`` built the whole table as Python objects (MemoryError at 5e6
    steps); it now writes chunks, its memory does not grow with the run."""
    r = simulate(load_scenario("paper-tuned", ["timing.duration_s=25"]))
    tracemalloc.start()
    try:
        write_timeseries_csv(tmp_path / "ts.csv", r)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    size = (tmp_path / "ts.csv").stat().st_size
    assert size > 10e6  # 25 001 rows of 45 columns
    assert peak < 12e6, f"peak {peak / 1e6:.1f} MB while writing a {size / 1e6:.0f} MB CSV"


# --------------------------------------------------------------------------------------------
# numba cache: corrupt entries and an unwritable cache
# --------------------------------------------------------------------------------------------

SMALL_COMPILE = ("from octopid.control import PID, ExpertPID\n"
                 "p = PID(1, 2, 3, 0.01)\n"
                 "e = ExpertPID(1, 0, 0, 0.01, 1, 0.5, [1, 1, 1, 1], [1, 1, 1, 1, 1], 0.01)\n"
                 "print(p.update(1.0), p.update(0.5), e.update(0.3))\n")


def _python(code: str, **extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], env=env(**extra), capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_corrupt_numba_cache_heals(tmp_path):
    cache = tmp_path / "cache"
    first = _python(SMALL_COMPILE, OCTOPID_CACHE_DIR=str(cache))
    assert first.returncode == 0 and first.stderr == "", first.stderr
    index = sorted(cache.rglob("*.nbi"))
    data = sorted(cache.rglob("*.nbc"))
    assert len(index) >= 2 and len(data) >= 2
    rng = np.random.default_rng(0)
    index[0].write_bytes(rng.bytes(300))  # random .nbi
    data[1].write_bytes(data[1].read_bytes()[:100])  # truncated .nbc
    for f in (*index[1:2], *data[:1]):
        f.write_bytes(b"")  # zero-length files
    second = _python(SMALL_COMPILE, OCTOPID_CACHE_DIR=str(cache))
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout  # same numbers after recompiling
    lines = second.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("octopid: warning: unreadable numba cache "
                                                   "entry"), second.stderr
    assert "removed it, recompiling" in lines[0]
    third = _python(SMALL_COMPILE, OCTOPID_CACHE_DIR=str(cache))  # healed: silent again
    assert third.returncode == 0 and third.stderr == "" and third.stdout == first.stdout


def test_full_numba_cache_runs_without_caching(tmp_path):
    """A full cache filesystem said ``No space left on device`` with no path.  A file-size
    limit makes every cache write fail the same way (EFBIG instead of ENOSPC)."""
    code = ("import resource, subprocess, sys\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (1500, 1500))\n"
            f"sys.exit(subprocess.call([sys.executable, '-c', {SMALL_COMPILE!r}]))\n")
    p = _python(code, OCTOPID_CACHE_DIR=str(tmp_path / "c"))
    assert p.returncode == 0, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and "cannot write the numba cache" in lines[0], p.stderr
    assert str(tmp_path / "c") in lines[0] and "continuing without caching" in lines[0]
    assert p.stdout.split() == ["1.02", "-149.47", "0.3"]


def test_unwritable_numba_cache_location_warns(tmp_path):
    p = _python(SMALL_COMPILE, OCTOPID_CACHE_DIR="/proc/octopid-cache")
    assert p.returncode == 0, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("octopid: warning: cannot write the numba "
                                                   "cache in /proc/octopid-cache"), p.stderr


# ============================================================================================
# Wrong message or late failure
# ============================================================================================


def test_tiny_rotor_constant_names_the_field():
    msg = error_of("paper-tuned", ["airframe.c_T=1e-300"])
    assert "airframe.c_T = 1e-300" in msg and "{" not in msg and "Singular" not in msg


@pytest.mark.parametrize("override, needle", [
    ("gains.x.kp=1e308", "gains.x.kp = 1e+308"),
    ("limits.u_phi_Nm=[-inf,inf]", "limits.u_phi_Nm.0 = -inf"),
])
def test_check_and_run_refuse_alike(octo, override, needle):
    """``check`` raised numerical errors on what ``run`` accepted; both now refuse up
    front with the same line."""
    rc_run, out_run, err_run = octo("run", "paper-tuned", "--set", override, "--no-plots")
    rc_chk, out_chk, err_chk = octo("check", "paper-tuned", "--set", override)
    assert rc_run == rc_chk == 2 and out_run == out_chk == ""
    assert one_error_line(err_run, needle) == one_error_line(err_chk, needle)


def test_far_initial_position_refused_and_far_but_valid_one_diverges(octo, tmp_path):
    rc, _, err = octo("run", "paper-tuned", "--set", "initial.position_m=[1e308,0,0]")
    assert rc == 2
    one_error_line(err, "initial.position_m.0 = 1e+308")
    rc, out, err = octo("run", "paper-tuned", "--set", "initial.position_m=[1e6,0,0]",
                        "--no-plots", "--out", "o")
    assert rc == 0, err
    assert "DIVERGED: diverged at t = 0.000 s: position error" in out
    assert listing(tmp_path / "o") == ["metrics.json", "scenario.toml", "timeseries.csv"]


@pytest.mark.parametrize("argv, needles", [
    (["run", "hover", "--out", "/proc/self"], ["--out '/proc/self'", "cannot write in '/proc'"]),
    (["run", "hover", "--out", "afile/sub"], ["--out 'afile/sub'", "cannot create the folder"]),
    (["run", "hover", "--out", "afile"], ["--out 'afile'", "not a folder"]),
    (["check", "hover", "--json", "/tmp"], ["--json '/tmp'", "is a folder"]),
    (["check", "hover", "--json", "/proc/x/c.json"], ["--json '/proc/x/c.json'"]),
    (["reproduce", "--update-doc", "/missing/doc.md"], ["--update-doc '/missing/doc.md'",
                                                        "not found"]),
    (["tune", "--out", "/proc/x/t.toml"], ["--out '/proc/x/t.toml'"]),
], ids=["run /proc/self", "run under a file", "run onto a file", "check --json dir",
        "check --json /proc", "reproduce --update-doc missing", "tune --out /proc"])
def test_unwritable_outputs_fail_before_any_work(octo, tmp_path, argv, needles):
    (tmp_path / "afile").write_text("")
    t0 = time.monotonic()
    rc, out, err = octo(*argv)
    assert rc == 2
    line = one_error_line(err, *needles)
    assert ".part" not in line and out == ""  # no table, no progress: nothing was run
    assert time.monotonic() - t0 < 5
    assert listing(tmp_path) == ["afile"]


def test_long_extends_chain_is_not_circular(tmp_path):
    write(tmp_path / "f0.toml", 'extends = "hover"\n')
    for i in range(1, 17):
        write(tmp_path / f"f{i}.toml", f'extends = "f{i - 1}.toml"\n')
    assert load_scenario(tmp_path / "f16.toml").trajectory.kind == "hover"
    for i in range(17, 70):
        write(tmp_path / f"f{i}.toml", f'extends = "f{i - 1}.toml"\n')
    msg = error_of(tmp_path / "f69.toml")
    assert "more than 64 files" in msg and "circular" not in msg


def test_real_extends_cycle_is_named(tmp_path):
    write(tmp_path / "a.toml", 'extends = "b.toml"\n')
    write(tmp_path / "b.toml", 'extends = "./a.toml"\n')
    assert "circular 'extends' chain: a.toml -> b.toml -> a.toml" in error_of(tmp_path / "a.toml")


def test_folder_named_like_a_preset_does_not_hide_it(tmp_path, monkeypatch):
    (tmp_path / "paper-tuned").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_scenario("paper-tuned").name == "paper-tuned"
    (tmp_path / "not-a-preset").mkdir()
    assert "is a folder and not a preset" in error_of("not-a-preset")


def test_utf8_byte_order_mark_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + b'extends = "hover"\n[gains.z]\nkp = 5.0\n')
    assert load_scenario(f).gains.z.kp == 5.0


def test_very_long_name_runs(octo, tmp_path):
    name = "x" * 300
    rc, out, err = octo("run", "hover", "--set", f'name="{name}"', "--set",
                        "timing.duration_s=0.1", "--no-plots")
    assert rc == 0, err
    (folder,) = listing(tmp_path / "out")
    assert len(folder) <= 90 and folder.startswith("x" * 60)
    assert listing(tmp_path / "out" / folder) == ["metrics.json", "scenario.toml",
                                                  "timeseries.csv"]
    assert "cannot write" not in err


# ============================================================================================
# Silent coercion
# ============================================================================================


@pytest.mark.parametrize("override, needle", [
    ('limits.phi_d_rad=["-pi/1e999", "pi/10"]', "limits.phi_d_rad.0 = '-pi/1e999'"),
    ('gains.x.eps="1e-400*pi"', "gains.x.eps = '1e-400*pi'"),
    ("gains.x.eps=1e-400", "1e-400 underflows to 0"),
    ("gains.x.kp=1e999", "1e999 overflows to infinity"),
])
def test_numbers_that_under_or_overflow_are_refused(override, needle):
    assert needle in error_of("paper-tuned", [override])


def test_toml_literal_that_underflows_in_a_file(tmp_path):
    f = write(tmp_path / "u.toml", 'extends = "paper-tuned"\n[gains.x]\neps = 1e-400\n')
    assert "gains.x.eps" in error_of(f) and "underflows" in error_of(f)


@pytest.mark.parametrize("override, needle", [
    ("limits.thrust_N=[0, inf]", "limits.thrust_N.1 = inf"),
    ('trajectory={kind="waypoints", points_m=[[0,0,1]], speed_m_s=inf}',
     "trajectory.speed_m_s = inf"),
])
def test_inf_refused_where_other_fields_refuse_it(override, needle):
    assert needle in error_of("paper-tuned", [override])
    # where inf means "no limit" it stays accepted
    assert load_scenario("hover", ["gains.x.output_limits=[-inf, inf]"])


def test_failed_rotors_duplicates_and_length():
    assert "rotor 1 listed twice" in error_of("paper-tuned", ["airframe.failed_rotors=[1,1]"])
    many = "[" + ",".join(["1"] * 5001) + "]"
    assert "airframe.failed_rotors" in error_of("paper-tuned", [f"airframe.failed_rotors={many}"])


def test_set_value_with_a_line_break_is_refused():
    msg = error_of("paper-tuned", ["airframe.mass_kg=8\ngains.x.kp=1000"])
    assert msg.startswith("--set airframe.mass_kg=") and "line break" in msg


def test_set_table_merges_into_the_table(tmp_path):
    f = write(tmp_path / "x.toml", 'extends = "hover"\n[airframe]\nlayout = "octo-x"\n'
                                   'mass_kg = 6.5\n')
    af = load_scenario(f, ["airframe={c_T=9e-5}"]).airframe
    assert (af.layout, af.mass_kg, af.c_T) == ("octo-x", 6.5, 9e-5)


def test_csv_every_with_underscore_is_refused(octo):
    for text in ("1_0", " 7", "+3", "1e1"):
        rc, _, err = octo("run", "hover", "--csv-every", text)
        assert rc == 2 and "--csv-every" in err and repr(text) in err


def test_extends_is_resolved_next_to_the_file_only(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    write(tmp_path / "base.toml", 'extends = "hover"\n[gains.z]\nkp = 9.0\n')  # in the cwd
    write(tmp_path / "sub" / "mine.toml", 'extends = "base.toml"\n')
    monkeypatch.chdir(tmp_path)
    msg = error_of(Path("sub") / "mine.toml")
    assert msg == "mine.toml: extends = 'base.toml': file 'sub/base.toml' not found"
    write(tmp_path / "sub" / "base.toml", 'extends = "hover"\n[gains.z]\nkp = 4.0\n')
    assert load_scenario(Path("sub") / "mine.toml").gains.z.kp == 4.0


@pytest.mark.parametrize("name", ["../../x", "ABSOLUTE", "a/../../b"])
def test_name_never_becomes_a_path_outside_out(octo, tmp_path, name):
    outside = tmp_path.parent / f"{tmp_path.name}-outside"
    name = str(outside) if name == "ABSOLUTE" else name
    rc, _, err = octo("run", "hover", "--set", f'name="{name}"', "--set",
                      "timing.duration_s=0.1", "--no-plots")
    assert rc == 0, err
    assert listing(tmp_path) == ["out"]
    (folder,) = listing(tmp_path / "out")
    assert "/" not in folder and not folder.startswith(".")
    assert not outside.exists()


def test_empty_name_is_refused(octo, tmp_path):
    rc, _, err = octo("run", "hover", "--set", 'name=""')
    assert rc == 2 and "name = '': expected a non-empty name" in err
    assert listing(tmp_path) == []
    assert folder_name("..") == "scenario" and folder_name("../../x") == "x"


# --------------------------------------------------------------------------------------------
# the Python API
# --------------------------------------------------------------------------------------------


def test_nan_input_refused_and_does_not_poison():
    args = (1.0, 0.5, 0.1, 0.01, 1.0, 0.5, (2, 2, 2, 2), (1, 1, 1, 1, 1), 0.01)
    c, fresh = ExpertPID(*args), ExpertPID(*args)
    with pytest.raises(ValueError, match=r"^e: got nan; expected a finite number"):
        c.update(math.nan)
    assert [c.update(e) for e in (0.3, -0.2, 0.1)] == [fresh.update(e) for e in (0.3, -0.2, 0.1)]
    p = PID(1, 1, 0, 0.01)
    with pytest.raises(ValueError, match="^e: "):
        p.update(float("inf"))
    with pytest.raises(ValueError, match="^y: "):
        PID(1, 0, 1, 0.01, derivative_on="measurement").update(0.1, math.nan)
    assert math.isfinite(p.update(1.0))


def _af():
    return load_scenario("hover").airframe.airframe


X12 = [0.0] * 12
W8 = [300.0] * 8

MISUSES = {
    "PID ts string": (lambda: PID(1, 0, 0, "0.001"), "ts"),
    "PID kp bool": (lambda: PID(True, 0, 0, 0.01), "kp"),
    "PID kp string": (lambda: PID("1", 0, 0, 0.01), "kp"),
    "PID kp huge": (lambda: PID(1e300, 0, 0, 0.01), "kp"),
    "PID update string": (lambda: PID(1, 0, 0, 0.01).update("1"), "e"),
    "PID update None": (lambda: PID(1, 0, 0, 0.01).update(None), "e"),
    "ExpertPID C bool": (lambda: ExpertPID(1, 0, 0, 0.01, 1, 0.5, [1, 1, 1, True],
                                           [1, 1, 1, 1, 1], 0.01), "C4"),
    "step dt bool": (lambda: step(X12, W8, _af(), True), "dt"),
    "step substeps 1e30": (lambda: step(X12, W8, _af(), 0.01, 10**30), "substeps"),
    "step substeps float": (lambda: step(X12, W8, _af(), 0.01, 2.0), "substeps"),
    "step state nan": (lambda: step([math.nan] * 12, W8, _af(), 0.01), "state"),
    "step state strings": (lambda: step(["0"] * 12, W8, _af(), 0.01), "state"),
    "step airframe None": (lambda: step(X12, W8, None, 0.01), "airframe"),
    "derivative airframe None": (lambda: derivative(X12, W8, None), "airframe"),
    "derivative speeds None": (lambda: derivative(X12, None, _af()), "rotor_speeds_rad_s"),
    "open_loop n_steps 2**64": (lambda: open_loop(X12, W8, _af(), 0.01, 2**64), "n_steps"),
    "open_loop record_every 0": (lambda: open_loop(X12, W8, _af(), 0.01, 10, 0), "record_every"),
    "rotation_matrix string": (lambda: rotation_matrix("a", 0, 0), "phi"),
    "euler_rate_matrix None": (lambda: euler_rate_matrix(0.0, None), "theta"),
    "allocate thrust None": (lambda: allocate(_af(), None, [0, 0, 0]), "thrust_N"),
    "allocate torques None": (lambda: allocate(_af(), 80.0, None), "torques_Nm"),
    "allocate failed int": (lambda: allocate(_af(), 80.0, [0, 0, 0], failed_rotors=5),
                            "failed_rotors"),
    "allocate failed twice": (lambda: allocate(_af(), 80.0, [0, 0, 0], failed_rotors=[1, 1]),
                              "failed_rotors"),
    "allocate mode list": (lambda: allocate_detailed(_af(), 80.0, [0, 0, 0], mode=[]), "mode"),
    "allocate airframe str": (lambda: allocate("paper", 80.0, [0, 0, 0]), "airframe"),
    "load overrides None": (lambda: load_scenario("hover", None), "overrides"),
    "load overrides int item": (lambda: load_scenario("hover", [5]), "overrides"),
    "load overrides string": (lambda: load_scenario("hover", "a=1"), "overrides"),
    "load scenario None": (lambda: load_scenario(None), "scenario"),
    "load scenario int": (lambda: load_scenario(5), "scenario"),
    "load memory_budget bad": (lambda: load_scenario("hover", memory_budget="x"), "memory_budget"),
    "simulate None": (lambda: simulate(None), "scenario"),
    "csv every bool": (lambda: write_timeseries_csv("/tmp/never.csv", None, every=True), "every"),
}


@pytest.mark.parametrize("case", list(MISUSES))
def test_api_misuse_raises_value_error_naming_the_argument(case):
    fn, name = MISUSES[case]
    with pytest.raises(ValueError) as ei:
        fn()
    msg = str(ei.value)
    assert msg.startswith((f"{name}:", f"{name} ", f"--set {name}")) or f" {name}" in msg, msg
    assert "\n" not in msg


def test_editing_a_validated_scenario_is_checked_and_honoured():
    sc = load_scenario("hover")
    with pytest.raises(ValueError, match="mass_kg"):
        sc.airframe.mass_kg = math.nan
    with pytest.raises(ValueError, match="duration_s"):
        sc.timing.duration_s = -5.0
    assert sc.airframe.mass_kg == 8.0 and sc.timing.duration_s == 15.0  # unchanged
    sc.airframe.mass_kg = 9.0
    sc.timing.duration_s = 2.0
    c = sc.compile()
    assert c.meta["mass_kg"] == 9.0 and c.n_steps == 2000  # honoured, airframe rebuilt
    assert c.airframe.weight_N == pytest.approx(9.0 * 9.81)


# ============================================================================================
# Interrupts and shared folders
# ============================================================================================


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # background runners ignore SIGINT


def start_run(out: Path, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([*CLI, "run", "helix-classic", "--out", str(out), "--format",
                             "png,svg,pdf"], cwd=cwd, env=env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_default_sigint)


def wait_for_figures(p: subprocess.Popen, parent: Path, name: str, timeout=90.0):
    """Until the plotting child has written a figure into the run's temporary folder."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert p.poll() is None, p.communicate()
        for d in parent.glob(f".{name}.octopid-*"):
            try:
                if any(n.startswith("fig") for n in os.listdir(d)):
                    return
            except FileNotFoundError:
                pass
        time.sleep(0.005)
    pytest.fail("no figure appeared")


def wait_gone(pgid: int, timeout: float) -> float:
    t0 = time.monotonic()
    while live_in_group(pgid):
        assert time.monotonic() - t0 < timeout, "octopid processes still running"
        time.sleep(0.01)
    return time.monotonic() - t0


@needs_proc
@pytest.mark.parametrize("sig, code, line", [
    (signal.SIGINT, 130, "octopid: interrupted"),
    (signal.SIGTERM, 143, "octopid: interrupted by SIGTERM"),
])
def test_signal_to_parent_stops_child_and_leaves_nothing(tmp_path, sig, code, line):
    """SIGINT: the child kept writing 31 figures for 4.6 s; SIGTERM: no message, a .part
    file left and the orphaned child wrote 36 figures."""
    p = start_run(tmp_path / "o", tmp_path)
    try:
        wait_for_figures(p, tmp_path, "o")
        os.kill(p.pid, sig)  # the parent only, not the group
        _, err = p.communicate(timeout=60)
        gone_after = wait_gone(p.pid, 10)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert (p.returncode, err.splitlines()) == (code, [line]), err
    assert gone_after < 1.0, gone_after  # the plotting child stopped with the parent
    assert listing(tmp_path) == []  # no folder, no temporary folder or file, no lock


@needs_proc
@pytest.mark.slow
def test_sigkill_child_dies_and_next_run_cleans_up(tmp_path):
    """SIGKILL left hidden .fig*.tmp files; now the child dies with the parent
    (PR_SET_PDEATHSIG), and the next run into the folder removes the dead run's folder."""
    p = start_run(tmp_path / "o", tmp_path)
    try:
        wait_for_figures(p, tmp_path, "o")
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        wait_gone(p.pid, 5)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert not (tmp_path / "o").exists()  # the unfinished run never looks complete
    left = [n for n in listing(tmp_path) if n.startswith(".o.octopid-")]
    assert left  # its temporary folder stays until the next run into o
    q = run_cli("run", "helix-classic", "--set", "timing.duration_s=1", "--no-plots", "--out",
                "o", cwd=tmp_path)
    assert q.returncode == 0, q.stderr
    assert listing(tmp_path) == ["o"]
    assert listing(tmp_path / "o") == ["metrics.json", "scenario.toml", "timeseries.csv"]


def test_concurrent_run_into_one_folder_fails_clearly(tmp_path):
    """Two runs into one --out left the data of one scenario and the figures of another."""
    sc = load_scenario("hover", ["timing.duration_s=0.1"])
    with RunFolder(tmp_path / "o", scenario_identity(sc.to_toml_dict())):
        p = run_cli("run", "hover", "--set", "timing.duration_s=0.1", "--no-plots",
                    "--out", "o", cwd=tmp_path)
    assert p.returncode == 2
    one_error_line(p.stderr, "--out 'o'", f"another octopid process (pid {os.getpid()})")
    assert listing(tmp_path) == []


def test_folder_of_another_scenario_needs_force(octo, tmp_path):
    rc, _, err = octo("run", "hover", "--set", "timing.duration_s=0.2", "--out", "o")
    assert rc == 0, err
    figures = [n for n in listing(tmp_path / "o") if n.startswith("fig")]
    assert len(figures) == 11  # all-classic: no expert-rule figure
    rc, _, err = octo("run", "step", "--set", "timing.duration_s=0.2", "--no-plots", "--out",
                      "o")
    assert rc == 2
    one_error_line(err, "--out 'o'", "holds the results of scenario 'hover'", "--force")
    rc, _, err = octo("run", "step", "--set", "timing.duration_s=0.2", "--no-plots", "--out",
                      "o", "--force")
    assert rc == 0, err
    # one run's files only: no figure of the hover run beside the step run's data
    assert listing(tmp_path / "o") == ["metrics.json", "scenario.toml", "timeseries.csv"]
    assert tomllib.loads((tmp_path / "o" / "scenario.toml").read_text())["name"] == "step"
    assert listing(tmp_path) == ["o"]


def test_same_scenario_again_replaces_its_folder(octo, tmp_path):
    for _ in range(2):
        rc, _, err = octo("run", "hover", "--set", "timing.duration_s=0.2", "--no-plots",
                          "--out", "o")
        assert rc == 0, err
    assert listing(tmp_path) == ["o"]


def test_folder_with_foreign_files_is_never_replaced(octo, tmp_path):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "notes.txt").write_text("mine")
    rc, _, err = octo("run", "hover", "--no-plots", "--out", "o", "--force")
    assert rc == 2
    one_error_line(err, "holds files octopid did not write", "notes.txt")
    assert (tmp_path / "o" / "notes.txt").read_text() == "mine"
    rc, _, err = octo("run", "hover", "--no-plots", "--out", ".")
    assert rc == 2 and "working folder" in err


# ============================================================================================
# Everyday use (issue 10)
# ============================================================================================


def test_run_with_overrides_gets_its_own_folder(octo, tmp_path):
    """``run paper --set timing.ts_s=0.002 --set trajectory.radius=5`` overwrote out/paper."""
    rc, _, err = octo("run", "hover", "--no-plots")
    assert rc == 0, err
    rc, out, err = octo("run", "hover", "--set", "timing.ts_s=0.002", "--no-plots")
    assert rc == 0, err
    names = listing(tmp_path / "out")
    assert len(names) == 2 and names[0] == "hover" and re.fullmatch(r"hover-[0-9a-f]{8}", names[1])
    assert f"files in out/{names[1]}" in out
    plain = tomllib.loads((tmp_path / "out" / "hover" / "scenario.toml").read_text())
    assert plain["timing"]["ts_s"] == 0.001  # the first run's folder is untouched


def test_resolved_scenario_lists_the_overrides(octo, tmp_path):
    rc, _, err = octo("run", "paper", "--set", "timing.ts_s=0.002", "--set",
                      "trajectory.radius=5", "--set", "timing.duration_s=1", "--no-plots",
                      "--out", "o")
    assert rc == 0, err
    text = (tmp_path / "o" / "scenario.toml").read_text()
    assert text.startswith("# resolved scenario of: octopid run paper --set timing.ts_s=0.002 "
                           "--set trajectory.radius=5 --set timing.duration_s=1\n")
    assert "#   --set timing.ts_s=0.002\n#   --set trajectory.radius=5\n" in text
    d = tomllib.loads(text)
    assert d["description"].startswith("Differs from preset 'paper' by --set timing.ts_s=0.002,"
                                       " trajectory.radius=5, timing.duration_s=1.")
    assert d["timing"]["ts_s"] == 0.002 and d["trajectory"]["radius"] == 5.0
    again = load_scenario(tmp_path / "o" / "scenario.toml")  # still flies
    assert again.timing.ts_s == 0.002


def test_set_kind_replaces_the_old_kinds_keys():
    """``--set trajectory.kind=hover`` on a helix failed naming trajectory.radius."""
    sc = load_scenario("paper", ["trajectory.kind=hover"])
    assert sc.trajectory.kind == "hover" and sc.trajectory.position_m == [0.0, 0.0, 0.0]
    for order in (["trajectory.kind=hover", "trajectory.position_m=[1,2,3]"],
                  ["trajectory.position_m=[1,2,3]", "trajectory.kind=hover"]):
        assert load_scenario("paper", order).trajectory.position_m == [1.0, 2.0, 3.0]
    sc = load_scenario("paper", ["gains.x.type=classic", "gains.x.kp=1", "gains.x.ki=0",
                                 "gains.x.kd=1"])
    assert sc.gains.x.type == "classic"
    msg = error_of("paper", ["gains.x.type=classic"])  # asks for what the new kind needs
    assert "gains.x.kp: required key is missing" in msg and "M1" not in msg
    assert "figure-eight" in load_scenario("paper", ["trajectory.kind=figure-eight"]).trajectory.kind


def test_csv_default_keeps_a_60_s_run_small(octo, tmp_path):
    """A 60 s run wrote a 32 MB CSV by default; now one row per 10 ms: 6001 rows, ~3 MB."""
    rc, out, err = octo("run", "paper-tuned", "--no-plots", "--out", "o")
    assert rc == 0, err
    csv = tmp_path / "o" / "timeseries.csv"
    assert csv.stat().st_size < 4e6
    rows = csv.read_text().splitlines()
    assert len(rows) == 1 + 6001
    assert rows[2].startswith("0.01,")
    assert cli.csv_every_default(0.001) == 10 and cli.csv_every_default(0.002) == 5
    assert cli.csv_every_default(0.05) == 1


# ============================================================================================
# What the fuzzing (tests/test_fuzz.py, run with random seeds) found
# ============================================================================================


@pytest.mark.parametrize("override, needle", [
    ({"gains.theta.ki": 5e-324}, "gains.theta.ki = 5e-324: expected 0 or a number of magnitude"),
    ({"airframe.motor_time_constant_s": 1.3e-221}, "airframe.motor_time_constant_s = 1.3e-221"),
])
def test_near_zero_numbers_are_refused(override, needle):
    """A denormal integral gain made check divide by zero; a near-zero motor lag made its
    linearisation infinite (numpy's 'Array must not contain infs or NaNs')."""
    assert needle in error_of("hover", override)
    assert load_scenario("hover", {k: 0.0 for k in override})  # 0 itself is fine


def test_error_echoing_a_line_break_stays_one_line():
    msg = error_of("paper-tuned", {"gains.theta.type": "a\nb"})
    assert "'a\\nb'" in msg


def test_csv_that_would_not_fit_on_the_disk_is_refused(octo, tmp_path, monkeypatch):
    """The disk check: the free space is what the OS reports, made small here."""
    real_usage = budget.shutil.disk_usage

    def small(path):
        u = real_usage(path)
        return type(u)(u.total, u.total - 1_000_000, 1_000_000)

    monkeypatch.setattr(budget.shutil, "disk_usage", small)
    rc, out, err = octo("run", "hover", "--no-plots", "--out", "o")
    assert rc == 2 and out == ""
    one_error_line(err, "--out", "1 MB free", "--csv-every (now 10)")
    assert listing(tmp_path) == []


@needs_proc
def test_sigterm_stops_tune_and_its_workers(tmp_path):
    # 25 generations (6656 evaluations, minutes of work): one generation (512) could finish
    # inside the second we wait after the workers appear, as it did on a fast CI machine
    p = subprocess.Popen([*CLI, "tune", "--generations", "25", "--workers", "2", "--out",
                          str(tmp_path / "t.toml")], cwd=tmp_path, env=env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        t_end = time.monotonic() + 120
        while len(live_in_group(p.pid)) < 3:  # the parent and its two workers
            assert p.poll() is None and time.monotonic() < t_end, p.communicate()
            time.sleep(0.05)
        time.sleep(1.0)
        assert p.poll() is None, p.communicate()
        os.kill(p.pid, signal.SIGTERM)
        _, err = p.communicate(timeout=60)
        gone_after = wait_gone(p.pid, 10)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 143
    assert err.splitlines() == ["octopid: interrupted by SIGTERM"], err
    assert gone_after < 2.0
    assert listing(tmp_path) == []


@needs_proc
@pytest.mark.slow
def test_ctrl_c_during_a_long_kernel_takes_effect_within_half_a_second(tmp_path):
    warm = run_cli("run", "helix-classic", "--set", "timing.duration_s=0.01", "--set",
                   "timing.substeps=1000", "--no-plots", "--out", "w", cwd=tmp_path)
    assert warm.returncode == 0, warm.stderr  # compiled and cached
    p = subprocess.Popen([*CLI, "run", "helix-classic", "--set", "timing.duration_s=40",
                          "--set", "timing.substeps=1000", "--no-plots", "--out", "o"],
                         cwd=tmp_path, env=env(), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=_default_sigint)
    try:
        t_end = time.monotonic() + 60
        while not list(tmp_path.glob(".o.octopid-*")):  # created just before the flight
            assert p.poll() is None and time.monotonic() < t_end, p.communicate()
            time.sleep(0.005)
        time.sleep(3.0)  # past loading the cached kernel, well inside the >= 10 s loop
        assert p.poll() is None, p.communicate()
        os.kill(p.pid, signal.SIGINT)
        try:
            # the promise (a kernel chunk is about 0.1 s of compute), plus the clean-up and a
            # margin for a loaded machine; without the chunking this waits for all 40 s
            p.wait(timeout=0.5 + 1.0)
        except subprocess.TimeoutExpired:
            pytest.fail("Ctrl-C did not stop the run within 1.5 s")
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130 and err.splitlines() == ["octopid: interrupted"], err
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".o.*"))
