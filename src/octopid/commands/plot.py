"""``octopid plot RUN_DIR``: the figures of a run folder, drawn after the run.

``octopid run --no-plots`` writes the data and returns; ``octopid plot`` draws later the
figures ``octopid run`` would have drawn, into the same folder and under the same names.
The figures are made from the flight itself, not from ``timeseries.csv`` (decimated,
10 digits): the folder's ``scenario.toml`` (the resolved scenario) is flown again, which
gives the same flight bit for bit (``tests/test_golden.py``; a fraction of a second on a
warm numba cache), and that flight's metrics must equal the folder's ``metrics.json``
before anything is drawn, so the figures are those of the data beside them.  Each figure
file is written atomically (:func:`octopid.output.atomic_write`), the figures drawn in up to
two forked processes (:mod:`.drawing`).

Imports the scenario, metrics and output layers and :mod:`.process`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..jsonable import json_ready
from ..kernel.sim import checking_compiles
from ..kernel.spec import kernel_spec
from ..metrics.flight import compute_metrics
from ..output.figures import FORMATS
from ..output.pages import read_run_dir
from ..scenario.fly import simulate
from .compiling import announcing_compiles
from .drawing import start_drawers, start_figures
from .process import check_stopping, console

__all__ = ["plot", "FORMATS"]


def plot(args) -> int:
    """``octopid plot``: fly the run folder's scenario again and draw its figures there."""
    t0 = time.perf_counter()
    d = Path(args.run_dir)
    sc, written = read_run_dir(d)  # ValueError: one line naming the folder or the file
    # the drawing processes (up to two) import matplotlib while this one flies
    drawers = start_drawers()
    drawing = None
    try:
        with checking_compiles(check_stopping), announcing_compiles(kernel_spec(sc.compile().bundle)):
            result = simulate(sc)
        check_stopping()
        flown = json.loads(json.dumps(json_ready(compute_metrics(result)), allow_nan=False))
        if flown != written:
            raise ValueError(
                f"{str(d / 'metrics.json')!r}: the flight of the folder's scenario.toml gives "
                "other metrics (a run of another octopid version, or an edited file); expected "
                "the folder of a run of this version (run it again)")
        drawing = (drawers.draw(result, d, formats=args.formats) if drawers is not None
                   else start_figures(result, d, formats=args.formats))
        files = drawing()
    finally:
        if drawing is not None:
            drawing(cancel=True)  # no-op once the figures are in
        if drawers is not None:
            drawers.cancel()  # not handed a flight (an error, a Ctrl-C): they stop
    console().print(f"{len(files)} figures in {d} ({time.perf_counter() - t0:.2f} s)")
    return 0
