"""``octopid check``, ``octopid tune`` and ``octopid reproduce``: the analysis commands.

Each validates its options before any work (one line, exit 2 by ``octopid.cli.main``), runs
the analysis of :mod:`octopid.analysis` and prints its outcome.  Imports the analysis,
output and scenario layers and :mod:`.process`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..analysis.check import render, run_check
from ..analysis.reproduce import reproduce as reproduce_all
from ..analysis.reproduce import update_doc, verdict_table
from ..analysis.tune import SPACES, default_name, describe, to_toml
from ..analysis.tune import tune as tune_gains
from ..output.files import RunFolder, atomic_write, check_file_target, folder_name, write_json
from ..scenario.core import load_scenario
from ..study.tune_command import run_tune_robust
from .process import check_stopping, console

__all__ = ["check", "tune", "reproduce"]


def check(args) -> int:
    """``octopid check``: the feasibility and stability report; 1 when something blocks."""
    sc = load_scenario(args.scenario, args.overrides, memory_budget=args.memory_budget)
    if args.json is not None:
        check_file_target("--json", args.json)
    report = run_check(sc)
    render(report, console())
    if args.json is not None:
        write_json(args.json, report.to_dict())
    return 1 if report.blocking else 0


#: the options only --robust reads: (flag, attribute, default)
ROBUST_ONLY: tuple[tuple[str, str, object], ...] = (
    ("--vary", "vary", []), ("--set", "overrides", []), ("--runs", "runs", 20),
    ("--budget", "budget", 480), ("--popsize", "popsize", 12),
    ("--optimizer", "optimizer", "cma"), ("--sampler", "sampler", "random"),
    ("--bounds", "bounds", []), ("--warmup", "warmup", None), ("--threads", "threads", None),
    ("--resume", "resume", False), ("--force", "force", False))


def tune(args) -> int:
    """``octopid tune``: differential evolution of the gains; a preset TOML and a JSON log.
    With ``--robust``: the robust tuning of :mod:`octopid.study.tune_command`."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    if args.name is not None and (not args.name.strip() or len(args.name) > 200
                                  or any(ord(c) < 32 for c in args.name)):
        raise ValueError(f"--name: got {args.name!r}; expected a name of 1-200 printable "
                         "characters")
    if args.robust:
        return run_tune_robust(args, console(), check_stopping)
    for flag, value, default in ROBUST_ONLY:
        if getattr(args, value) != default:
            raise ValueError(f"{flag}: an option of --robust; add --robust to tune on a "
                             "distribution of flights, or leave it out")
    args.generations = 25 if args.generations is None else args.generations
    args.workers = 2 if args.workers is None else args.workers
    args.allocation = "both" if args.allocation is None else args.allocation
    if args.space not in SPACES:
        raise ValueError(f"--space: got {args.space!r}; expected one of {', '.join(SPACES)}")
    name = args.name or default_name(args.base, args.space, args.seed)
    out = (args.out if args.out is not None
           else Path("out") / "tune" / f"{folder_name(name)}.toml")
    check_file_target("--out", out)  # before the search, not after it
    check_file_target("--out", out.with_suffix(".json"))
    con = console()
    with Progress(TextColumn("tune {task.fields[space]}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("best objective {task.fields[best]}"), TimeElapsedColumn(),
                  console=con) as bar:
        task = bar.add_task("tune", total=args.generations, space=args.space, best="-")

        def progress(gen, best):
            bar.update(task, completed=min(gen, args.generations), best=f"{best:.5f}")

        res = tune_gains(args.space, base=args.base, seed=args.seed, maxiter=args.generations,
                         workers=args.workers, allocation=args.allocation, progress=progress)
    command = (f"octopid tune --space {args.space} --base {args.base} --seed {args.seed} "
               f"--generations {args.generations} --allocation {args.allocation}"
               + (f" --name {args.name}" if args.name else ""))
    desc = describe(args.space, args.seed)
    with atomic_write(out) as fh:
        fh.write(to_toml(res, name, desc, command))
    write_json(out.with_suffix(".json"), {
        "space": res.space, "base": res.base, "seed": res.seed, "objective": res.cost,
        "per_scenario": res.costs, "evaluations": res.evaluations, "wall_s": res.wall_s,
        "history": res.history, "x_log10": res.x, "gains": res.gains, "command": command})
    con.print(f"objective {res.cost:.5f} ({', '.join(f'{k} {v:.4f}' for k, v in res.costs.items())})"
              f" after {res.evaluations} evaluations in {res.wall_s:.0f} s")
    con.print(f"wrote {out} (fly it with: octopid run {out})")
    return 0


def reproduce(args) -> int:
    """``octopid reproduce``: the paper's claims against our runs (reproduction.md, figures)."""
    if args.update_doc is not None:
        check_file_target("--update-doc", args.update_doc, must_exist=True)
    load_scenario("paper", memory_budget=args.memory_budget)  # the budget, before the work
    con = console()
    t0 = time.perf_counter()
    with RunFolder(args.out, None, option="--out", marker="reproduction.md") as folder:
        with con.status("reproducing") as status:
            md = reproduce_all(folder.work, progress=lambda msg: status.update(msg))
        folder.commit()
    md = Path(args.out) / md.relative_to(folder.work)
    if args.update_doc is not None:
        update_doc(args.update_doc, md)
        con.print(f"updated the generated section of {args.update_doc}")
    con.print(verdict_table(json.loads((md.parent / "reproduction.json").read_text())))
    con.print(f"wrote {md}, {md.parent / 'reproduce.html'} and the figures in "
              f"{time.perf_counter() - t0:.0f} s")
    return 0
