"""Small studies flown in-process (no cluster) give the cluster's table exactly; a study
through ``--scheduler`` on a real ``dask scheduler`` with two ``dask worker`` processes."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from octopid.study.engine import StudySpec, make_plan
from octopid.study.inprocess import IN_PROCESS_STEPS, flies_here, study_steps
from octopid.study.montecarlo import montecarlo

SRC = str(Path(__file__).resolve().parents[1] / "src")
STUDY = dict(runs=24, vary=("airframe.mass_kg=uniform(7.5, 10.5)", "gains.z.kp=loguniform(2, 20)"),
             overrides=("timing.duration_s=3",), seed=5, figures=False)


def _table(out: Path):
    return pq.read_table(out / "flights.parquet").replace_schema_metadata(None)


def _chunks(out: Path) -> list[str]:
    return sorted(p.name for p in (out / "chunks").glob("*.parquet"))


@pytest.fixture(scope="module")
def here(tmp_path_factory):
    out = tmp_path_factory.mktemp("here")
    montecarlo("paper-tuned", workers=0, out=out, **STUDY)
    return out


def test_which_studies_fly_here():
    plan = make_plan(StudySpec(arms={"run": "paper-tuned"}, runs=8,
                               overrides=("timing.duration_s=20",)))
    assert study_steps(plan) == 8 * (plan.arms["run"].n_steps + 1) <= IN_PROCESS_STEPS
    assert flies_here(plan, None, None, None)  # small, nothing asked: here
    assert flies_here(plan, 0, None, None)
    assert not flies_here(plan, 2, None, None)  # --workers W: the cluster
    assert not flies_here(plan, None, "tcp://127.0.0.1:1", None)
    big = make_plan(StudySpec(arms={"run": "paper-tuned"}, runs=IN_PROCESS_STEPS // 1000,
                              overrides=("timing.duration_s=20",)))
    assert study_steps(big) > IN_PROCESS_STEPS and not flies_here(big, None, None, None)
    assert flies_here(big, 0, None, None)


@pytest.mark.slow
def test_in_process_table_is_the_local_clusters(here, tmp_path):
    montecarlo("paper-tuned", workers=2, out=tmp_path, **STUDY)
    assert _chunks(here) == _chunks(tmp_path) and len(_chunks(here)) == 12
    a, b = _table(here), _table(tmp_path)
    assert a.num_rows == 24 and a.equals(b)


def test_in_process_resume_after_an_interrupt(here, tmp_path):
    seen = []

    def interrupt_after_three_chunks(done, total, elapsed):
        seen.append(done)
        if len(seen) == 4:  # the call at the start, then one per chunk
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        montecarlo("paper-tuned", workers=0, out=tmp_path, progress=interrupt_after_three_chunks,
                   **STUDY)
    assert len(_chunks(tmp_path)) == 3 and not (tmp_path / "flights.parquet").exists()
    montecarlo("paper-tuned", out=tmp_path, resume=True, **STUDY)  # small: here again
    assert _table(tmp_path).equals(_table(here))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_workers(address: str, n: int, procs, timeout: float = 120.0) -> None:
    from distributed import Client

    t0 = time.monotonic()
    with Client(address, timeout="60s") as c:
        while len(c.scheduler_info()["workers"]) < n:
            assert all(p.poll() is None for p in procs), "a dask process exited"
            assert time.monotonic() - t0 < timeout, "the dask workers did not connect"
            time.sleep(0.2)


@pytest.mark.slow
def test_study_through_scheduler_equals_the_local_one(here, tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (SRC, os.environ.get("PYTHONPATH")) if p),
           "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, cwd=tmp_path)]
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [*dask, "worker", address, "--nthreads", "1", "--no-dashboard",
                 "--local-directory", str(tmp_path / f"w{i}")], env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        _wait_for_workers(address, 2, procs)
        out = tmp_path / "study"
        montecarlo("paper-tuned", scheduler=address, out=out, **STUDY)
        assert _chunks(out) == _chunks(here)
        assert _table(out).equals(_table(here))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert all(p.returncode is not None for p in procs)
