"""Studies under the guarantees of ``octopid run`` (issue 21, items 1-3): their folders
(lock, atomic swap, --force, --resume only into the same study, no stale file), their
signals (one line, exit 130 / 143, every process of the cluster gone, the finished chunks
kept) and the checks before any work (--vary arguments, sizes, damaged chunks, an arm that
completes no flight).  Each case failed on main before this work."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import octopid
from conftest import default_sigint
from octopid.output.files import SCENARIO_HEADER
from octopid.study import engine, sampling

SRC = str(Path(octopid.__file__).resolve().parents[1])
#: a tiny study: 4 flights of 2 s, one worker
TINY = ["--runs", "4", "--set", "timing.duration_s=2", "--workers", "1", "--no-plots"]


def _cli(*args, cwd, timeout=240):
    env = dict(os.environ, PYTHONPATH=SRC)
    return subprocess.run([sys.executable, "-m", "octopid.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=timeout)


def _one_error(p, start: str) -> None:
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("octopid: error: "), p.stderr
    assert start in lines[0], lines[0]
    assert "Traceback" not in p.stderr + p.stdout


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _leftovers(parent: Path) -> list[str]:
    """Hidden temporary folders, lock files and part files octopid left in ``parent``."""
    return sorted(str(p.relative_to(parent)) for p in parent.rglob(".*")
                  if ".octopid-" in p.name or p.name.endswith((".lock", ".part")))


# --------------------------------------------------------------------------------------------
# Before work: --vary arguments, sizes, planning
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("vary", [f"seed=int(0, {10**400})",
                                  f"airframe.mass_kg=choice({10**400})",
                                  f"airframe.mass_kg=choice(8, {2**63})",
                                  "airframe.mass_kg=uniform(-1e308, 1e308)",
                                  "airframe.mass_kg=normal(1e308, 1e307)"])
def test_vary_arguments_beyond_64_bits_or_infinite_spans_are_one_line(vary, tmp_path):
    p = _cli("montecarlo", "paper-tuned", "--runs", "4", "--vary", vary, "--out",
             str(tmp_path / "o"), cwd=tmp_path)
    _one_error(p, vary.split("=")[0] + " = ")
    assert not (tmp_path / "o").exists()


def test_int_dist_is_exact_over_the_whole_64_bit_range():
    _, d = sampling.parse_vary(f"seed=int({-2**63}, {2**63 - 1})")
    v = d.ppf(np.array([0.0, 0.5, 1.0]))
    assert v.dtype == np.int64 and v[0] < -2**63 + 2**12 and 0 <= v[1] < 2**12
    assert v[2] > 2**63 - 2**12
    _, d = sampling.parse_vary("seed=int(-5, -3)")
    v = d.ppf(np.random.default_rng(0).random(30_000))
    values, counts = np.unique(v, return_counts=True)
    assert values.tolist() == [-5, -4, -3] and counts.min() > 9_500


@pytest.mark.parametrize("command, runs, budget", [
    ("montecarlo", "1000000000000", None), ("montecarlo", "30000000", "2G"),
    ("compare", "100000", "1G")])
def test_a_study_too_large_is_refused_at_once_with_its_estimate(command, runs, budget, tmp_path):
    scenarios = ["paper-tuned"] if command == "montecarlo" else ["paper-tuned",
                                                                  "paper-tuned-classic"]
    extra = ["--memory-budget", budget] if budget else []
    p = _cli(command, *scenarios, "--runs", runs, "--vary", "airframe.mass_kg=uniform(8, 9)",
             *extra, "--out", str(tmp_path / "o"), cwd=tmp_path, timeout=100)
    _one_error(p, f"--runs {runs}: the study would need about ")
    assert "per flight" in p.stderr and "--memory-budget" in p.stderr
    assert not (tmp_path / "o").exists()


def test_planning_a_large_study_computes_no_per_flight_seeds(monkeypatch):
    """30 million flights plan without the 30 million seeds (5 us each): a chunk's seeds
    are derived when its task is made, and are those of the whole study."""
    monkeypatch.setenv("OCTOPID_MEMORY_BUDGET", "none")  # 120 GB: refused by default
    plan = engine.make_plan(engine.StudySpec(arms={"run": "hover"}, runs=30_000_000, seed=4))
    assert plan._seeds is None
    k = plan.n_chunks - 1
    task = engine.chunk_task(plan, "run", k)
    r = plan.chunk_range(k)
    assert task.seeds == tuple(int(s) for s in sampling.flight_seeds(4, len(r), start=r.start))
    assert plan._seeds is None
    small = engine.make_plan(engine.StudySpec(arms={"run": "hover"}, runs=40, seed=4))
    assert np.array_equal(small.seeds, sampling.flight_seeds(4, 40))


# --------------------------------------------------------------------------------------------
# Folders
# --------------------------------------------------------------------------------------------


def test_a_folder_with_the_users_files_is_never_touched(tmp_path):
    out = tmp_path / "o"
    (out / "chunks").mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    (out / "chunks" / "my-precious.parquet").write_bytes(b"PAR1 mine")
    before = _tree(out)
    for force in ([], ["--force"]):
        p = _cli("montecarlo", "paper-tuned", *TINY, *force, "--out", str(out), cwd=tmp_path)
        _one_error(p, "holds files octopid did not write")
        assert _tree(out) == before and _leftovers(tmp_path) == []
    (out / "notes.txt").unlink()  # only the foreign chunk left: still refused
    p = _cli("montecarlo", "paper-tuned", *TINY, "--force", "--out", str(out), cwd=tmp_path)
    _one_error(p, "chunks/my-precious.parquet")


@pytest.mark.slow
def test_a_run_folder_needs_force_and_then_holds_only_the_study(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "scenario.toml").write_text(f"{SCENARIO_HEADER}run\nname = \"paper\"\n")
    (out / "timeseries.csv").write_text("t_s\n0\n")
    (out / "study.html").write_text("stale page")  # a stale page must not survive
    before = _tree(out)
    p = _cli("montecarlo", "paper-tuned", *TINY, "--out", str(out), cwd=tmp_path)
    _one_error(p, "use --force")
    assert _tree(out) == before
    p = _cli("montecarlo", "paper-tuned", *TINY, "--force", "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    names = sorted(q.name for q in out.iterdir())
    assert names == ["chunks", "flights.parquet", "study.json", "summary.json"]
    assert _leftovers(tmp_path) == []
    # the same study again is no other study: no --force needed; another one is refused
    p = _cli("montecarlo", "paper-tuned", *TINY, "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    p = _cli("montecarlo", "hover", *TINY, "--out", str(out), cwd=tmp_path)
    _one_error(p, "holds another study (of paper-tuned); use --force")
    p = _cli("montecarlo", "hover", *TINY, "--resume", "--out", str(out), cwd=tmp_path)
    _one_error(p, "--resume: ")
    assert "holds a different study" in p.stderr
    # a run into a study folder: refused the same way
    p = _cli("run", "hover", "--set", "timing.duration_s=1", "--no-plot", "--out", str(out),
             cwd=tmp_path)
    _one_error(p, "holds another study (of paper-tuned); use --force")
    assert sorted(q.name for q in out.iterdir()) == names


def test_a_second_study_into_a_locked_folder_is_refused_with_one_line(tmp_path):
    """The lock a running study holds (flock on ``.<name>.lock``, its pid inside)."""
    out = tmp_path / "o"
    lock = tmp_path / ".o.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, b"4242\n")
        for extra in ([], ["--resume"]):
            p = _cli("montecarlo", "paper-tuned", *TINY, *extra, "--out", str(out),
                     cwd=tmp_path)
            _one_error(p, "another octopid process (pid 4242) is writing this folder")
            assert not out.exists()
    finally:
        os.close(fd)


@pytest.mark.slow
def test_resume_with_a_duplicated_chunk_flies_it_again(tmp_path):
    out = tmp_path / "o"
    args = ["montecarlo", "paper-tuned", *TINY, "--chunk", "1", "--out", str(out)]
    p = _cli(*args, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    want = pd.read_parquet(out / "flights.parquet")
    shutil.copy(out / "chunks" / "run-000000.parquet", out / "chunks" / "run-000002.parquet")
    (out / "chunks" / "run-000003.parquet").write_bytes(b"damaged")
    p = _cli(*args, "--resume", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    warnings = [w for w in p.stderr.splitlines() if w.startswith("octopid: warning:")]
    assert len(warnings) == 2 and "run-000002.parquet holds flights other than 2..2" in \
        warnings[0] and "run-000003.parquet cannot be read" in warnings[1], p.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out / "flights.parquet"), want,
                                  check_exact=True)


@pytest.mark.slow
def test_compare_where_one_arm_completes_no_flight(tmp_path):
    """Every flight of b crashes (60 kg on the ground): the page and figures are written,
    the summary says so."""
    out = tmp_path / "o"
    p = _cli("compare", "hover", "hover", "--set", "ground.enabled=true", "--set-b",
             "airframe.mass_kg=60", "--runs", "4", "--set", "timing.duration_s=3",
             "--workers", "1", "--html", "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "completed no flight" in " ".join(p.stdout.split())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["arms"]["b"]["outcomes"]["ok"] == 0
    assert summary["arms"]["a"]["outcomes"]["ok"] == 4
    for name in ("study.html", "fig_error_distribution.png", "fig_paired.png"):
        assert (out / name).stat().st_size > 1000
    assert "0 of 4 completed" in (out / "study.html").read_text()


# --------------------------------------------------------------------------------------------
# Signals
# --------------------------------------------------------------------------------------------


def _host_of(pid: int) -> int | None:
    """The pid of the cluster's host process (a child of ``pid``), if there is one."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_bytes().rsplit(b")", 1)[1].split()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat[1]) == pid and b"octopid.study._host" in cmd:
            return int(entry)
    return None


def _group_alive(pgid: int) -> bool:
    """Whether a process of the group ``pgid`` still runs (a zombie, killed and waiting
    to be reaped by init, does not)."""
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_bytes().rsplit(b")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != b"Z":
                return True
    return False


#: the phase -> (extra options, the file in the study's hidden folder that marks it)
PHASES = {
    "starting": ([], None),
    "flying": ([], "chunks/run-000001.parquet"),
    "traces": (["--traces", ",".join(map(str, range(20)))], "summary.json"),
    "page": (["--html", "--traces", "0"], "traces.parquet"),
    "figures": (["--html"], "study.html"),
}


@pytest.mark.slow
@pytest.mark.parametrize("phase, signum", [("starting", signal.SIGTERM),
                                           ("flying", signal.SIGINT),
                                           ("flying", signal.SIGTERM),
                                           ("traces", signal.SIGTERM),
                                           ("page", signal.SIGINT),
                                           ("figures", signal.SIGTERM)])
def test_a_signal_in_every_phase_stops_everything(phase, signum, tmp_path):
    """SIGINT to the process group (a terminal's Ctrl-C) or SIGTERM to octopid: one line,
    exit 128 + signal, the cluster's processes gone (also workers still starting), no
    temporary file; after the flying the folder holds the study's chunks for --resume."""
    extra, marker = PHASES[phase]
    out = tmp_path / "o"
    args = ["montecarlo", "paper-tuned", "--runs", "40", "--chunk", "1", "--set",
            "timing.duration_s=20", "--vary", "airframe.mass_kg=uniform(8, 9)", "--vary",
            "gains.x.kp=uniform(0.5, 1)", "--vary", "gains.y.kp=uniform(0.5, 1)",
            "--workers", "2", *extra, "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=SRC)
    p = subprocess.Popen([sys.executable, "-m", "octopid.cli", *args], env=env, cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, preexec_fn=default_sigint)
    host = None
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 200 and p.poll() is None:
        host = host or _host_of(p.pid)
        work = next(tmp_path.glob(".o.octopid-*"), None)
        if (marker is None and host) or (marker and work and (work / marker).exists()):
            break
        time.sleep(0.005)
    assert p.poll() is None, "the study ended before the phase"
    if signum == signal.SIGINT:
        os.killpg(p.pid, signum)
    else:
        os.kill(p.pid, signum)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 128 + signum, stderr
    assert stderr.strip().splitlines() == [
        "octopid: interrupted" if signum == signal.SIGINT else "octopid: interrupted by SIGTERM"]
    assert host is not None and not _group_alive(host)  # the host and every worker
    assert _leftovers(tmp_path) == []
    if phase in ("starting", "flying") and not out.exists():
        return  # nothing flown yet: nothing to keep
    names = sorted(q.name for q in out.iterdir())
    assert names == ["chunks", "study.json"]  # no page, figure or trace of a half study
    chunks = sorted(q.name for q in (out / "chunks").iterdir())
    if phase not in ("starting", "flying"):
        assert chunks == [f"run-{k:06d}.parquet" for k in range(40)]
    assert "--resume continues the study" in " ".join(stdout.split())
