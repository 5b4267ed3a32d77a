"""A run's figures drawn in parallel, for ``octopid run`` and ``octopid plot``.

The twelve figures of a flight cost seconds of matplotlib (each 0.2-0.5 s to lay out and
draw), the flight itself a fraction of one on a warm cache.  :func:`start_figures` deals the
figures to one forked process per CPU this process may use, at most two
(:func:`figure_shares`: every other figure, so the costlier ones spread), and returns at
once; the caller writes its data meanwhile and collects the paths with ``wait()``.  The
files are those :func:`octopid.output.figures.plot_all` writes in one process (each drawn by
the same code from the same flight; ``tests/test_cli.py`` compares them byte for byte), and
the paths come back in its order: figure by figure, format by format.

``octopid run`` starts its drawing processes before it flies (:func:`start_drawers`): they
import matplotlib while this one loads the kernel and flies, and are handed the flight when
it is in (pickled through a pipe, under a megabyte for the paper's mission), which takes
matplotlib's import (about 0.4 s in each drawing process) off the run's critical path.

Imports the output layer and :mod:`.process`.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from ..output.figures import figure_names, plot_all
from .process import freeze_heap, in_child

__all__ = ["figure_shares", "start_figures", "start_drawers", "Drawers", "MAX_DRAWERS"]


#: drawing processes at most
MAX_DRAWERS = 2


def _drawers(cpus: int | None = None) -> int:
    """Drawing processes for ``cpus`` CPUs (default: those this process may use)."""
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(MAX_DRAWERS, cpus))


def figure_shares(names: Sequence[str], cpus: int | None = None) -> list[tuple[str, ...]]:
    """The figures ``names`` dealt to the drawing processes: one per CPU (``cpus``, default
    those this process may use), at most two, each with every other figure."""
    n = max(1, min(_drawers(cpus), len(names)))
    return [tuple(names[i::n]) for i in range(n)]


def _sorted_paths(paths: list[Path], names: Sequence[str]) -> list[Path]:
    order = {name: i for i, name in enumerate(names)}
    return sorted(paths, key=lambda path: order[path.stem])  # stable: formats stay in order


def _import_matplotlib() -> None:
    """What :func:`plot_all` imports first (matplotlib's figure, the Agg canvas, the 3-D axes)."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import mpl_toolkits.mplot3d  # noqa: F401


def _read_all(fd: int) -> bytes:
    with os.fdopen(fd, "rb") as fh:
        return fh.read()


class Drawers:
    """Drawing processes started before the flight (:func:`start_drawers`).

    ``draw(result, out_dir, formats)`` hands them the flight and returns ``wait`` as
    :func:`start_figures` does; ``cancel()`` stops them (a no-op once their figures are in),
    for a ``finally``.
    """

    def __init__(self, n: int):
        self.n = n
        pipes = [os.pipe() for _ in range(n)]
        self._jobs = [w for _, w in pipes]

        def serve(k: int, r: int) -> list[Path]:
            for fd in self._jobs:  # the parent's ends (a copy of each is in every child)
                with contextlib.suppress(OSError):
                    os.close(fd)
            got: list[bytes] = []  # read while matplotlib imports, so the parent never waits
            reader = threading.Thread(target=lambda: got.append(_read_all(r)), daemon=True)
            reader.start()
            _import_matplotlib()
            reader.join()
            freeze_heap()  # the parent's heap and matplotlib: the figures' collections spare them
            job = got[0] if got else b""
            if not job:  # the parent gave up before the flight was in
                return []
            result, out_dir, formats = pickle.loads(job)
            shares = figure_shares(figure_names(result), self.n)
            share = shares[k] if k < len(shares) else ()
            return list(plot_all(result, out_dir, formats=formats, only=share))

        self._waits: list[Callable] = []
        try:
            for k, (r, _) in enumerate(pipes):
                self._waits.append(in_child(lambda k=k, r=r: serve(k, r)))
        except BaseException:  # a fork failed or a Ctrl-C: stop those started
            self.cancel()
            raise
        finally:
            for r, _ in pipes:
                os.close(r)

    def draw(self, result, out_dir, formats=("png",)) -> Callable[..., list[Path]]:
        job = pickle.dumps((result, Path(out_dir), tuple(formats)), protocol=pickle.HIGHEST_PROTOCOL)
        for fd in self._jobs:
            with contextlib.suppress(BrokenPipeError), open(fd, "wb", closefd=True) as fh:
                fh.write(job)  # a process that died says so in wait()
        self._jobs = []
        names = figure_names(result)

        def wait(cancel: bool = False) -> list[Path]:
            if cancel:
                self.cancel()
                return []
            return _sorted_paths([path for w in self._waits for path in w()], names)

        return wait

    def cancel(self) -> None:
        for fd in self._jobs:  # not handed a flight: they read an empty job and stop
            with contextlib.suppress(OSError):
                os.close(fd)
        self._jobs = []
        for w in self._waits:
            w(cancel=True)


def start_drawers() -> Drawers | None:
    """Start the drawing processes of a flight not flown yet (one per CPU this process may
    use, at most two): they import matplotlib and wait for :meth:`Drawers.draw`.  None where
    fork is unavailable (then :func:`start_figures` draws in this process)."""
    if not hasattr(os, "fork"):
        return None
    freeze_heap()  # in this process and the children, whose collections then spare the
    # pages they share with it
    return Drawers(_drawers())


def start_figures(result, out_dir, formats=("png",)) -> Callable[..., list[Path]]:
    """Start drawing every figure of ``result`` into ``out_dir`` in forked processes.

    Returns ``wait(cancel=False)``: the written paths in :func:`plot_all`'s order (an
    exception of a drawing process is raised again here); ``wait(cancel=True)`` stops the
    processes still drawing (a no-op once the figures are in), for a ``finally``.
    """
    names = figure_names(result)

    def draw(share):
        return list(plot_all(result, out_dir, formats=formats, only=share))  # the paths

    waits = [in_child(lambda share=share: draw(share)) for share in figure_shares(names)]

    def wait(cancel: bool = False) -> list[Path]:
        if cancel:
            for w in waits:
                w(cancel=True)
            return []
        return _sorted_paths([path for w in waits for path in w()], names)

    return wait
