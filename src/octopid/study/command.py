"""Command-line side of ``octopid montecarlo`` and ``octopid compare``: options, progress bar.

``octopid.cli`` adds the two subcommands and calls :func:`run_montecarlo` /
:func:`run_compare`; everything about the options lives here.  Bad input (an unknown or
non-numeric key, a bad distribution, a sampled value the scenario rejects) is reported
before any flight runs as one line ``octopid: error: <key> = <value>: <what was expected>``
(exit 2, by ``octopid.cli.main``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from .traces import TRACE_MAX

__all__ = ["add_arguments", "run_montecarlo", "run_compare"]


def _int(minimum):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            v = minimum - 1
        if v < minimum:
            raise argparse.ArgumentTypeError(f"got {text!r}; expected an integer >= {minimum}")
        return v

    return parse


def _seconds(text):
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not v >= 0.0:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected a time in s >= 0")
    return v


def add_arguments(p, compare: bool = False) -> None:
    """The study options (after the scenario argument(s) and ``--set``)."""
    from .sampling import DIST_HELP, SAMPLERS

    if compare:
        p.add_argument("--set-a", dest="overrides_a", action="append", default=[],
                       metavar="KEY=VALUE", help="an override of scenario A only (repeatable)")
        p.add_argument("--set-b", dest="overrides_b", action="append", default=[],
                       metavar="KEY=VALUE", help="an override of scenario B only (repeatable),"
                       " e.g. the same preset with --set-b gains.x.force_rule=rule5")
    p.add_argument("--runs", type=_int(1), required=True, metavar="N", help="number of flights")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=DIST",
                   help=f"vary a numeric scenario key (repeatable); DIST is {DIST_HELP}, e.g. "
                        "--vary airframe.mass_kg=uniform(8, 9.6) --vary gains.x.C.0=normal(0.4, "
                        "0.05); a list entry is KEY.INDEX")
    p.add_argument("--seed", type=_int(0), default=0, metavar="S",
                   help="master seed of the sample and of every flight's seed (default 0)")
    p.add_argument("--sampler", choices=SAMPLERS, default="random",
                   help="random (i.i.d.), sobol (scrambled Sobol') or lhs (Latin hypercube)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_int(1), default=None, metavar="W",
                       help="processes of the local Dask cluster (default: one per CPU)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on an existing Dask cluster, e.g. tcp://host:8786")
    p.add_argument("--chunk", type=_int(1), default=None, metavar="C",
                   help="flights per Dask task (default: about 3 million control steps)")
    p.add_argument("--warmup", type=_seconds, default=None, metavar="SECONDS",
                   help="tracking errors count from this time (default 10 s, or half of a "
                        "flight shorter than 20 s)")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted study in --out (same command)")
    p.add_argument("--csv", action="store_true", help="also write flights.csv")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--html", action="store_true",
                   help="also write study.html, the study page (self-contained, opens offline)")
    p.add_argument("--traces", type=_traces, default=None, metavar="LIST",
                   help="also write traces.parquet: the time series (one row per 10 ms) of "
                        "these flights, e.g. --traces 0,5,17 (indices of flights.parquet, at "
                        f"most {TRACE_MAX}{', in both scenarios' if compare else ''}); shown "
                        "on the study page with --html")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default out/montecarlo-<name> or out/compare-<a>-vs-<b>)")


def _traces(text: str) -> tuple[str, tuple[int, ...]]:
    """``--traces`` as written and its flight indices (``traces.parse_traces``)."""
    from .traces import parse_traces

    return text, parse_traces(text)


def _traced(args: argparse.Namespace) -> tuple[int, ...]:
    """The ``--traces`` flights, checked against ``--runs`` before any work (one line)."""
    if args.traces is None:
        return ()
    from .traces import check_traces

    text, flights = args.traces
    return check_traces(flights, args.runs, text)


def _vary(items):
    from .sampling import parse_vary

    return tuple(parse_vary(v) for v in items)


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


def _where(args) -> str:
    from .cluster import cpu_count

    if args.scheduler:
        return f"the Dask cluster at {args.scheduler}"
    return f"a local Dask cluster of {args.workers or cpu_count()} processes"


def _fly(plan, out: Path, args, bar, update, console) -> dict:
    """Run the plan under the progress bar; on Ctrl-C say what is on disk, then re-raise."""
    from .engine import run_plan

    try:
        with bar:
            return run_plan(plan, out, workers=args.workers, scheduler=args.scheduler,
                            resume=args.resume, progress=update)
    except KeyboardInterrupt:
        n = len(list((out / "chunks").glob("*.parquet"))) if (out / "chunks").is_dir() else 0
        console.print(f"interrupted: {n} of {plan.n_chunks * len(plan.arms)} chunks are in "
                      f"{out / 'chunks'}; the same command with --resume continues the study")
        raise


def _finish(console, out: Path, files, t0: float) -> None:
    console.print(f"{len(files)} files in {out} ({time.perf_counter() - t0:.1f} s total)")


def run_montecarlo(args, console) -> int:
    """``octopid montecarlo``: validate, fly on Dask with a progress bar, write, summarize."""
    from ..cli import _make_dir
    from . import montecarlo as mc
    from .engine import StudySpec, make_plan

    t0 = time.perf_counter()
    traces = _traced(args)
    spec = StudySpec(arms={"run": args.scenario}, runs=args.runs, vary=_vary(args.vary),
                     overrides=tuple(args.overrides), seed=args.seed, sampler=args.sampler,
                     chunk=args.chunk, warmup_s=args.warmup)
    plan = make_plan(spec)
    out = args.out if args.out is not None else Path("out") / f"montecarlo-{plan.arms['run'].name}"
    _make_dir("--out", out)
    _describe_plan(plan, console, _where(args))
    bar, update = _progress_bar(console, "montecarlo")
    tables = _fly(plan, out, args, bar, update, console)
    summary, files = mc.write_outputs(plan, tables["run"], out, csv=args.csv,
                                      figures=not args.no_plots, html=args.html,
                                      traces=traces)
    mc.render(summary, console)
    _finish(console, out, files, t0)
    return 0


def run_compare(args, console) -> int:
    """``octopid compare``: the same, for two scenarios flown with common random numbers."""
    from ..cli import _make_dir
    from . import compare as cp
    from .engine import StudySpec, make_plan

    t0 = time.perf_counter()
    traces = _traced(args)
    spec = StudySpec(arms={"a": (args.a, tuple(args.overrides_a)),
                           "b": (args.b, tuple(args.overrides_b))},
                     runs=args.runs, vary=_vary(args.vary), overrides=tuple(args.overrides),
                     seed=args.seed, sampler=args.sampler, chunk=args.chunk,
                     warmup_s=args.warmup)
    plan = make_plan(spec)
    out = args.out if args.out is not None else (
        Path("out") / f"compare-{plan.arms['a'].name}-vs-{plan.arms['b'].name}")
    _make_dir("--out", out)
    _describe_plan(plan, console, _where(args))
    bar, update = _progress_bar(console, "compare")
    tables = _fly(plan, out, args, bar, update, console)
    _, summary, files = cp.write_outputs(plan, tables["a"], tables["b"], out, csv=args.csv,
                                         figures=not args.no_plots, html=args.html,
                                         traces=traces)
    cp.render(summary, console)
    _finish(console, out, files, t0)
    return 0
