"""Where a study runs: a local Dask cluster that starts and stops by itself, or an existing one.

* No scheduler given: a ``distributed.LocalCluster`` of worker *processes*, one per CPU this
  process may use (or ``workers``), one thread each, numba and OpenMP limited to one thread
  per process (the processes are the parallelism), no dashboard.  It runs in a process of
  its own (:mod:`._host`), in a session of its own: a Ctrl-C in the terminal does not reach
  the workers (no traceback from a worker that is still starting), and the study stops
  them all at once.  It is shut down when the study ends; on an error, Ctrl-C or SIGTERM
  every process of the cluster is killed at once (also the workers still starting) and its
  scratch folder removed, in a few tens of ms.
* ``scheduler="tcp://host:8786"``: connect to a running cluster (``dask scheduler`` /
  ``dask worker``, dask-jobqueue, Kubernetes).  Its workers must have octopid importable
  (the same version: the tasks name ``octopid.study.engine.run_chunk``).  Each task flies
  with one numba thread, so give the workers one thread per core (``--nthreads``).

A worker that dies mid-study (out of memory, killed, a lost node) has its tasks rerun by
Dask on the other workers; the study keys results by chunk index and writes each chunk
whole, so no flight is lost or counted twice.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator

__all__ = ["dask_client", "local_cluster", "cpu_count"]

#: environment of the local worker processes: one compute thread each
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}


def cpu_count() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def local_cluster(workers: int | None = None, **kwargs):
    """A ``LocalCluster`` of ``workers`` single-threaded processes (default: one per CPU),
    in this process (``kwargs`` go to ``LocalCluster``)."""
    from distributed import LocalCluster

    n = int(workers) if workers else cpu_count()
    # no dashboard; the scheduler's small HTTP server (health, metrics) on a free port
    return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                        dashboard_address=None, silence_logs=logging.ERROR, env=WORKER_ENV,
                        scheduler_kwargs={"dashboard_address": ":0"},
                        preload=["octopid.study._worker"], **kwargs)


class _Host:
    """The process holding a local cluster (:mod:`._host`), in a session of its own."""

    def __init__(self, workers: int | None):
        env = dict(os.environ)
        path = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = os.pathsep.join(p for p in (path, env.get("PYTHONPATH")) if p)
        self.scratch = tempfile.mkdtemp(prefix="octopid-dask-")  # the workers' files
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "octopid.study._host", str(int(workers or 0)), self.scratch],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            env=env, start_new_session=True)

    def address(self) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().decode(errors="replace").strip()
        if not line or line.startswith("error:"):
            raise RuntimeError(f"the local Dask cluster did not start ({line or 'no answer'})")
        return line

    def kill(self) -> None:
        """Stop the cluster at once: SIGKILL to the host's process group (the host and
        every worker, also one still starting), then remove the workers' files."""
        with contextlib.suppress(OSError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self._close_pipes()
        shutil.rmtree(self.scratch, ignore_errors=True)

    def close(self) -> None:
        """Let the host close the cluster gracefully (workers remove their files)."""
        with contextlib.suppress(OSError):
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
        self.kill()  # what is left of the group (nothing, normally) and the files

    def _close_pipes(self) -> None:
        for fh in (self.proc.stdin, self.proc.stdout):
            with contextlib.suppress(OSError):
                if fh is not None:
                    fh.close()


def _quiet_client(make):
    """``make()`` (a ``Client``); one interrupted while it connects is closed and dropped
    from distributed's exit hook (no ``Exception ignored in atexit callback``)."""
    from distributed import client as dc

    before = set(getattr(dc, "_global_clients", {}).values())
    try:
        return make()
    except BaseException:
        with contextlib.suppress(Exception):
            for c in set(getattr(dc, "_global_clients", {}).values()) - before:
                c.close(timeout=1)
        raise


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator:
    """A ``distributed.Client`` for a study; closes it (and a local cluster) on exit.

    Parameters
    ----------
    workers : int, optional
        Processes of the local cluster (default: one per CPU).  Ignored with ``scheduler``.
    scheduler : str, optional
        Address of an existing scheduler, e.g. ``tcp://host:8786``.
    """
    from distributed import Client

    if scheduler is not None:
        if not str(scheduler).strip():  # "" is no address (Dask would start a cluster)
            raise ValueError(f"--scheduler {scheduler!r}: expected the address of a running "
                             "Dask scheduler, e.g. tcp://host:8786")
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, ValueError, TypeError) as exc:  # unreachable, refused, bad address
            raise ValueError(f"--scheduler {scheduler}: cannot connect ({exc}); expected the "
                             "address of a running Dask scheduler, e.g. tcp://host:8786") from None
        try:
            yield client
        finally:
            client.close()
        return
    log = logging.getLogger("distributed")
    # tornado logs the client's futures that fail when a killed cluster's connections close
    # ("Exception in callback ... CommClosedError"), possibly after this block has ended
    loop_log = logging.getLogger("tornado.application")
    levels = (log.level, loop_log.level)
    log.setLevel(logging.ERROR)  # as LocalCluster(silence_logs=ERROR) did in this process
    host = _Host(workers)
    ok = False
    interrupted = False
    try:
        address = host.address()
        client = _quiet_client(lambda: Client(address, timeout="60s"))
        try:
            yield client
            ok = True
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (commands.process.Interrupted)
            interrupted = True
            raise
        finally:
            if not ok:  # an error or a signal: the reconnection attempts are not news
                log.setLevel(logging.CRITICAL)
                loop_log.setLevel(logging.CRITICAL)
            with contextlib.suppress(Exception):
                client.close(timeout=5 if ok else 0.5)
    finally:
        if ok:
            host.close()
        else:  # every process of the cluster at once, also the workers still starting
            host.kill()
        if not interrupted:  # an interrupted process exits: nothing it logs now is news
            log.setLevel(levels[0])
            loop_log.setLevel(levels[1])
