"""Command-line side of ``octopid tune --robust``: options, the folder, progress, the preset.

The tuning folder (``--out DIR``, default ``out/tune/<name>``) is written under the
run-folder rules (:class:`~octopid.output.files.RunFolder`: locked, into a hidden sibling,
swapped into place when complete; files octopid did not write are never touched):

* ``<name>.toml``: the preset (``extends`` the base; the tuned gains rounded to 4
  significant digits, as flown by ``flights.parquet``);
* ``tune.json``: what was tuned (space, training distribution, budget, optimiser, seed,
  the criterion, the objective), the result (best point, its terms, per-generation best and
  median objective), the wall time, the kernel's time and vehicle-steps, the fingerprint;
* ``evaluations.jsonl``: every evaluation (the resume log);
* ``flights.parquet``: the preset's training flights, judged (the objective in
  ``tune.json`` is recomputed from it by :func:`.robust.objective_terms`).

Ctrl-C or SIGTERM leaves ``tune.json`` (``"status": "interrupted"``) and the log in the
folder; the same command with ``--resume`` continues, replaying the optimiser.

Imports :mod:`.robust`, :mod:`.tune_spaces`, the study's sampling and the output layer.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

from ..output.files import RunFolder, atomic_write, folder_name, write_json
from ..scenario.core import load_scenario
from .engine import StudyError
from .inprocess import threads_here
from .robust import RobustSpec, Trainer, tune_robust
from .sampling import parse_vary
from .tune_spaces import parse_bounds

__all__ = ["run_tune_robust", "OBJECTIVE_TEXT", "read_log"]

OBJECTIVE_TEXT = ("J = F + CVaR_0.9(s): F the share of training flights that fail the mission "
                  "criterion; s_i = rms_i / L for a passed flight, min(max(rms_i / L, 1), 10) "
                  "for a failed one flown to its end, 10 + 10 (1 - t_end / T) for a divergence "
                  "or crash (L the criterion's RMS limit); CVaR_0.9 the mean of the worst "
                  "ceil(0.1 N) scores")

LOG = "evaluations.jsonl"
DOC = "tune.json"


def _check_options(args) -> None:
    """The options no later step checks (the space, the sampler, the budget and the
    distributions are checked by :class:`.robust.Trainer`, before any flight)."""
    if args.threads is not None and args.threads < 1:
        raise StudyError(f"--threads {args.threads}: expected an integer >= 1")
    if args.warmup is not None and not (math.isfinite(args.warmup) and args.warmup >= 0):
        raise StudyError(f"--warmup {args.warmup}: expected seconds >= 0")
    for flag, value in (("--generations", args.generations), ("--allocation", args.allocation),
                        ("--workers", args.workers)):
        if value is not None:
            raise StudyError(f"{flag}: not an option of --robust (it searches with --budget "
                             "evaluations of --popsize candidates on the batch kernel's threads)")


def _spec(args) -> RobustSpec:
    return RobustSpec(base=args.base, space=args.space,
                      vary=tuple(parse_vary(v) for v in args.vary),
                      overrides=tuple(args.overrides), runs=args.runs, budget=args.budget,
                      popsize=args.popsize, optimizer=args.optimizer, seed=args.seed,
                      sampler=args.sampler, bounds=tuple(parse_bounds(b) for b in args.bounds),
                      warmup_s=args.warmup)


def read_log(folder: Path, fingerprint: str) -> dict:
    """The evaluations of the tuning ``fingerprint`` logged in ``folder`` ({key: terms})."""
    cache = {}
    try:
        with open(folder / LOG, encoding="utf-8") as fh:
            for line in fh:
                try:
                    rec = json.loads(line)
                except ValueError:
                    continue  # a line cut by the interrupt
                if rec.get("fingerprint") == fingerprint and isinstance(rec.get("u"), str):
                    cache[rec["u"]] = {k: v for k, v in rec.items()
                                       if k not in ("u", "x", "fingerprint")}
    except FileNotFoundError:
        pass
    return cache


def _previous(out: Path) -> dict | None:
    try:
        doc = json.loads((out / DOC).read_text(encoding="utf-8"))
        return doc if isinstance(doc, dict) else None
    except (OSError, ValueError):
        return None


def _nest(overrides: dict) -> dict:
    doc: dict = {}
    for key, value in overrides.items():
        *parents, last = key.split(".")
        d = doc
        for p in parents:
            d = d.setdefault(p, {})
        d[last] = value
    return doc


def _write_flights(path: Path, df) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    with atomic_write(path, "wb") as fh:
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), fh)


def _preset_text(run, name: str, command: str, base_raw: dict) -> str:
    import tomli_w

    spec = run.spec
    vary = ", ".join(f"{k} ~ {d.text}" for k, d in spec.vary) or "nothing (seeds only)"
    f = run.final
    header = (f"# generated by: {command}\n"
              f"# objective J = {f['J']:.5f} on the {spec.runs} training flights (failure rate "
              f"{f['failure_rate']:.3f}, CVaR_0.9 score {f['cvar90_score']:.4f}, median RMS "
              f"{f['median_rms_m']:.4f} m) after {run.evaluations} evaluations "
              f"({run.wall_s:.0f} s); tune.json has the rest\n")
    doc = {"extends": spec.base, "name": name,
           "description": (f"{base_raw.get('name', spec.base)} with the {spec.space} gains "
                           f"tuned for robustness by octopid tune --robust (seed {spec.seed}, "
                           f"{run.evaluations} evaluations of {spec.runs} training flights)"),
           "assumptions": [*base_raw.get("assumptions", []),
                           f"gains tuned by octopid tune --robust: space {spec.space}, "
                           f"{spec.optimizer}, seed {spec.seed}, budget {spec.budget} "
                           f"evaluations of {spec.runs} training flights varying {vary}"
                           + (f" with {', '.join(spec.overrides)}" if spec.overrides else "")
                           + f"; objective {OBJECTIVE_TEXT} (docs/tuning.md)"],
           **_nest(run.overrides)}
    return header + tomli_w.dumps(doc)


def _document(run, trainer: Trainer, fingerprint: str, status: str, command: str,
              name: str, t0: float) -> dict:
    doc = {"status": status, "fingerprint": fingerprint, "name": name, "command": command,
           "spec": trainer.spec.document(), "criterion": trainer.criterion,
           "objective": OBJECTIVE_TEXT, "training_duration_s": trainer.duration_s,
           "warmup_s": trainer.plan.warmup_s, "infeasible_flights": trainer.infeasible,
           "space": [{"name": p.name, "lo": 10.0 ** p.lo, "hi": 10.0 ** p.hi}
                     for p in trainer.space.params],
           "start": trainer.space.values(trainer.space.start()),
           "threads": trainer.threads, "wall_s": time.perf_counter() - t0,
           "kernel_s": trainer.fly_s, "vehicle_steps": trainer.steps}
    if run is not None:
        doc.update({"stopped": run.stopped, "evaluations": run.evaluations,
                    "flown": run.flown, "best": {**run.best, "x": run.space.values(run.best_u)},
                    "preset": {**run.final, "overrides": run.overrides},
                    "history": run.history})
    return doc


def run_tune_robust(args, console, checkpoint=None) -> int:
    """``octopid tune --robust``: validate, search under a progress bar, write the folder."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    t0 = time.perf_counter()
    _check_options(args)
    spec = _spec(args)
    name = args.name or f"{Path(str(spec.base)).stem}-{spec.space}-robust-s{spec.seed}"
    out = args.out if args.out is not None else Path("out") / "tune" / folder_name(name)
    threads = args.threads or threads_here()
    trainer = Trainer(spec, threads=threads)  # every check before any flight
    fp = trainer.fingerprint()
    prev = _previous(Path(out))
    if args.resume and (prev is None or prev.get("fingerprint") != fp):
        raise StudyError(f"--resume: {str(out)!r} holds no tuning of these options to continue"
                         + ("" if prev is None else f" (it holds {prev.get('command')!r})")
                         + "; expected the folder of an interrupted run of the same command")
    if prev is not None and prev.get("fingerprint") != fp and not args.force:
        raise StudyError(f"--out {str(out)!r}: holds another tuning ({prev.get('command')!r}); "
                         "use --force to replace it, or choose another folder")
    cache = read_log(Path(out), fp) if args.resume else {}
    base_raw = load_scenario(spec.base).to_toml_dict()
    command = ("octopid tune --robust --space " + spec.space + f" --base {spec.base} --seed "
               f"{spec.seed} --runs {spec.runs} --budget {spec.budget} --popsize {spec.popsize}"
               f" --optimizer {spec.optimizer}"
               + "".join(f" --vary '{k}={d.text}'" for k, d in spec.vary)
               + "".join(f" --set '{o}'" for o in spec.overrides)
               + "".join(f" --bounds {b}" for b in args.bounds)
               + (f" --sampler {spec.sampler}" if spec.sampler != "random" else "")
               + (f" --warmup {spec.warmup_s:g}" if spec.warmup_s is not None else "")
               + (f" --name {args.name}" if args.name else ""))
    n_par = len(trainer.space.params)
    console.print(f"tune --robust: space {spec.space} ({n_par} parameters), {spec.optimizer}, "
                  f"{spec.budget} evaluations x {spec.runs} training flights of "
                  f"{trainer.duration_s:g} s on {threads} thread(s)"
                  + (f", {len(cache)} from the log" if cache else "")
                  + (f"; {trainer.infeasible} flights cannot lift off" if trainer.infeasible
                     else ""))
    with RunFolder(out, None, force=True, option="--out", marker=DOC) as folder:
        work = folder.work
        logfile = open(work / LOG, "a", encoding="utf-8")  # noqa: SIM115 - closed below
        try:
            for key, terms in cache.items():  # the log keeps what it had
                logfile.write(json.dumps({"u": key, "fingerprint": fp, **terms}) + "\n")

            def log(rec):
                logfile.write(json.dumps({**rec, "fingerprint": fp}) + "\n")
                logfile.flush()

            bar = Progress(TextColumn(f"tune {spec.space}"), BarColumn(), MofNCompleteColumn(),
                           TextColumn("evaluations, best J {task.fields[best]}"),
                           TimeElapsedColumn(), console=console)
            task = bar.add_task("tune", total=spec.budget, best="-")

            step = max(1, spec.budget // 10)
            shown = [0]

            def progress(done, best):
                bar.update(task, completed=done, best=f"{best:.4f}")
                if not console.is_terminal and done >= shown[0] + step:  # a log: 10 lines
                    shown[0] = done
                    console.print(f"  {done} of {spec.budget} evaluations, best J {best:.4f} "
                                  f"({time.perf_counter() - t0:.0f} s)")
                if checkpoint is not None:
                    checkpoint()

            try:
                with bar:
                    run = tune_robust(trainer, log=log, cache=cache, progress=progress)
            except KeyboardInterrupt:
                logfile.close()
                write_json(work / DOC, _document(None, trainer, fp, "interrupted", command,
                                                 name, t0))
                folder.commit()
                console.print(f"interrupted: the evaluations so far are in {out / LOG}; the "
                              "same command with --resume continues")
                raise
        finally:
            if not logfile.closed:
                logfile.close()
        if run.table is None:
            raise StudyError(f"tune --robust: the best candidate rounded to 4 digits is "
                             f"rejected by the scenario ({run.overrides})")
        preset = work / f"{folder_name(name)}.toml"
        preset.write_text(_preset_text(run, name, command, base_raw), encoding="utf-8")
        _write_flights(work / "flights.parquet", run.table)
        write_json(work / DOC, _document(run, trainer, fp, "complete", command, name, t0))
        if checkpoint is not None:
            checkpoint()
        folder.commit()
    f = run.final
    rate = trainer.steps / trainer.fly_s if trainer.fly_s > 0 else 0.0
    console.print(f"J = {f['J']:.4f} on the training flights: {f['failed']} of {spec.runs} "
                  f"fail the mission, CVaR_0.9 score {f['cvar90_score']:.4f}, median RMS "
                  f"{f['median_rms_m'] * 1000:.1f} mm; {run.evaluations} evaluations "
                  f"({run.flown} flown) in {run.wall_s:.0f} s, the kernel "
                  f"{rate / 1e6:.2f} M vehicle-steps/s on {threads} thread(s)")
    console.print(f"wrote {out}{os.sep}{folder_name(name)}.toml (fly it with: octopid run "
                  f"{out}{os.sep}{folder_name(name)}.toml)")
    return 0
