"""A run's figures drawn in parallel, for ``octopid run`` and ``octopid plot``.

The twelve figures of a flight cost seconds of matplotlib (each 0.2-0.5 s to lay out and
draw), the flight itself a fraction of one on a warm cache.  :func:`start_figures` deals the
figures to one forked process per CPU this process may use, at most two
(:func:`figure_shares`: every other figure, so the costlier ones spread), and returns at
once; the caller writes its data meanwhile and collects the paths with ``wait()``.  The
files are those :func:`octopid.output.figures.plot_all` writes in one process (each drawn by
the same code from the same flight; ``tests/test_cli.py`` compares them byte for byte), and
the paths come back in its order: figure by figure, format by format.

Imports the output layer and :mod:`.process`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from ..output.figures import figure_names, plot_all
from .process import in_child

__all__ = ["figure_shares", "start_figures"]


def figure_shares(names: Sequence[str], cpus: int | None = None) -> list[tuple[str, ...]]:
    """The figures ``names`` dealt to the drawing processes: one per CPU (``cpus``, default
    those this process may use), at most two, each with every other figure."""
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = max(1, min(2, cpus, len(names)))
    return [tuple(names[i::n]) for i in range(n)]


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
    order = {name: i for i, name in enumerate(names)}

    def wait(cancel: bool = False) -> list[Path]:
        if cancel:
            for w in waits:
                w(cancel=True)
            return []
        drawn = [path for w in waits for path in w()]
        return sorted(drawn, key=lambda path: order[path.stem])  # stable: formats stay in order

    return wait
