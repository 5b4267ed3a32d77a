"""Command-line side of ``octopid montecarlo`` and ``octopid compare``: progress bar, output.

``octopid.cli`` adds the two subcommands (their options: :func:`.arguments.add_arguments`)
and calls :func:`run_montecarlo` / :func:`run_compare` with the parsed arguments.  Bad input
(an unknown or non-numeric key, a bad distribution, a sampled value the scenario rejects) is
reported before any flight runs as one line ``octopid: error: <key> = <value>: <what was
expected>`` (exit 2, by ``octopid.cli.main``).

Imports the study modules below it (:mod:`.options`, :mod:`.engine`, :mod:`.montecarlo`,
:mod:`.compare`, :mod:`.cluster`, :mod:`.session`).
"""

from __future__ import annotations

import atexit
import gc
import os
import signal
import sys
import time
from pathlib import Path

from . import compare as cp
from . import montecarlo as mc
from .arguments import add_arguments
from .cluster import cpu_count
from .engine import Plan, make_plan
from .inprocess import flies_here, threads_here
from .options import StudyOptions
from .session import fly_into

__all__ = ["add_arguments", "run_montecarlo", "run_compare"]


def _progress_bar(console, what: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TextColumn("flights"),
                   TextColumn("{task.fields[rate]}"), TextColumn("{task.fields[left]}"),
                   TimeElapsedColumn(), console=console)
    task = bar.add_task(what, total=1, rate="", left="")
    state = {"start": None}

    def update(done, total, elapsed):
        if state["start"] is None:
            state["start"] = done
        new = done - state["start"]
        rate = new / elapsed if elapsed > 0 and new > 0 else 0.0
        left = (total - done) / rate if rate > 0 else None
        bar.update(task, completed=done, total=total,
                   rate=f"{rate:.1f} flights/s" if rate else "",
                   left="" if left is None else f"{left:.0f} s left")

    return bar, update


def _describe_plan(plan, console, where) -> None:
    arm = next(iter(plan.arms.values()))
    steps = plan.runs * len(plan.arms) * (arm.n_steps + 1)
    keys = ", ".join(f"{k} ~ {d.text}" for k, d in zip(plan.keys, plan.dists, strict=True))
    console.print(f"{plan.runs} flights x {len(plan.arms)} scenario(s) of {arm.duration_s:g} s "
                  f"({steps / 1e6:.1f} M control steps), {plan.n_chunks} chunks of {plan.chunk}"
                  f", on {where}; varied: {keys or 'nothing (seeds only)'}")


def _where(opts: StudyOptions, plan: Plan) -> str:
    if flies_here(plan, opts.workers, opts.scheduler, opts.client):
        return f"this process ({threads_here()} threads, no cluster)"
    if opts.scheduler:
        return f"the Dask cluster at {opts.scheduler}"
    return f"a local Dask cluster of {opts.workers or cpu_count()} processes"


def _fly(plan: Plan, out: Path, opts: StudyOptions, what: str, console, write,
         checkpoint=None):
    """Fly the plan under a progress bar and write its outputs (:func:`.session.fly_into`);
    on Ctrl-C or SIGTERM say what is on disk, then re-raise."""
    _describe_plan(plan, console, _where(opts, plan))
    # the imports' objects live as long as the process: out of the collector's sight
    # (commands.process.freeze_heap, which this layer does not import)
    gc.freeze()
    bar, update = _progress_bar(console, what)
    try:
        with bar:
            return fly_into(plan, out, write, force=opts.force, resume=opts.resume,
                            workers=opts.workers, scheduler=opts.scheduler, progress=update,
                            checkpoint=checkpoint, csv=opts.csv)
    except KeyboardInterrupt as exc:
        chunks = out / "chunks"
        n = len(list(chunks.glob("*-*.parquet"))) if chunks.is_dir() else 0
        if n:
            console.print(f"interrupted: {n} of {plan.n_chunks * len(plan.arms)} chunks are "
                          f"in {chunks}; the same command with --resume continues the study")
        _leave_at_once(128 + getattr(exc, "signum", signal.SIGINT))
        raise


def _leave_at_once(status: int) -> None:
    """After an interrupt, end the command-line process as soon as ``main`` returned: the
    folder is final and the cluster gone, and the interpreter's teardown with numba, Dask
    and pandas loaded takes 1-2 s (measured under load), beyond the 0.5 s a stop may take.
    Only in the ``octopid`` process itself, never in a program that calls the API."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if not (str(getattr(spec, "name", "") or "").startswith("octopid")
            or Path(sys.argv[0]).name == "octopid"):
        return

    def leave() -> None:  # the last handler registered runs first
        for fh in (sys.stdout, sys.stderr):
            try:
                fh.flush()
            except (OSError, ValueError):
                pass
        os._exit(status)

    atexit.register(leave)


def _finish(console, out: Path, files, t0: float) -> None:
    console.print(f"{len(files)} files in {out} ({time.perf_counter() - t0:.1f} s total)")


def run_montecarlo(args, console, checkpoint=None) -> int:
    """``octopid montecarlo``: validate, fly on Dask with a progress bar, write, summarize.
    ``checkpoint()`` raises a signal that something swallowed (the command line's)."""
    t0 = time.perf_counter()
    opts = StudyOptions.from_args(args)
    plan = make_plan(opts.spec({"run": args.scenario}))
    out = opts.out if opts.out is not None else Path("out") / f"montecarlo-{plan.arms['run'].name}"

    def write(tables, folder):
        return mc.write_outputs(plan, tables["run"], folder, csv=opts.csv,
                                figures=opts.figures, html=opts.html, traces=opts.traces)

    (summary, _), files = _fly(plan, out, opts, "montecarlo", console, write, checkpoint)
    mc.render(summary, console)
    _finish(console, out, files, t0)
    return 0


def run_compare(args, console, checkpoint=None) -> int:
    """``octopid compare``: the same, for two scenarios flown with common random numbers."""
    t0 = time.perf_counter()
    opts = StudyOptions.from_args(args)
    plan = make_plan(opts.spec({"a": (args.a, tuple(args.overrides_a)),
                                "b": (args.b, tuple(args.overrides_b))}))
    cp.criterion(plan)  # one mission criterion for both arms, before any flight
    out = opts.out if opts.out is not None else (
        Path("out") / f"compare-{plan.arms['a'].name}-vs-{plan.arms['b'].name}")

    def write(tables, folder):
        return cp.write_outputs(plan, tables["a"], tables["b"], folder, csv=opts.csv,
                                figures=opts.figures, html=opts.html, traces=opts.traces)

    (_, summary, _), files = _fly(plan, out, opts, "compare", console, write, checkpoint)
    cp.render(summary, console)
    _finish(console, out, files, t0)
    return 0
