"""``octopid run`` (fly a scenario, write its folder) and ``octopid report`` (its page).

:func:`run` flies the scenario and writes the run folder as one unit (figures drawn in up
to two forked processes, :mod:`.drawing`, while this one writes the data) and returns what
``octopid.cli`` prints (:class:`Flown`).  Imports the scenario, metrics and output layers,
:mod:`.process` and :mod:`.drawing`.
"""

from __future__ import annotations

import hashlib
import json
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..analysis.check import preflight as check_preflight
from ..kernel.sim import checking_compiles
from ..kernel.spec import kernel_spec
from ..memory import check_disk
from ..metrics.flight import axis_table, compute_metrics
from ..output.exports import DATA_FORMATS, export_bytes, write_exports
from ..output.files import (
    RunFolder,
    csv_bytes,
    folder_name,
    scenario_identity,
    write_json,
    write_timeseries_csv,
    write_toml,
)
from ..output.review import flight_page
from ..output.terminal import keep_words
from ..scenario.core import load_scenario
from ..scenario.fly import simulate
from ..study.folders import csv_every_default
from .compiling import announcing_compiles
from .drawing import start_drawers, start_figures
from .process import check_stopping, console, freeze_heap

__all__ = ["run", "Flown", "report", "summary_table", "default_run_folder",
           "load", "resolved_toml", "stopped_at", "event_lines", "preflight"]


def summary_table(metrics: dict, title: str):
    """A compact rich table of a run's metrics: one row per axis (``metrics.axis_table``)."""
    from rich.table import Table
    from rich.text import Text

    header, rows = axis_table(metrics)
    table = Table(title=Text(title))
    for col in header:
        table.add_column(col, justify="right" if col != "axis" else "left")
    for row in rows:
        table.add_row(*row)
    return keep_words(table)


def stopped_at(result) -> float:
    """The simulated time a flight reached (s): its crash or divergence time, else its
    duration (the last logged time when the meta lacks them)."""
    meta = result.meta or {}
    key = {"crashed": "crashed_at_s", "diverged": "diverged_at_s"}.get(result.status,
                                                                      "duration_s")
    t = meta.get(key)
    if t is None:
        t = float(result.t[-1]) if result.n else 0.0
    return float(t)


def event_lines(events) -> list[str]:
    """One terminal line per fault, detection or crash event of ``metrics["events"]``:
    ``event 20.000 s fault rotor 1: rotor 1 off``."""
    out = []
    for e in events:
        rotor = f" rotor {e['rotor']}" if e.get("rotor") is not None else ""
        out.append(f"event {float(e['t_s']):.3f} s {e['kind']}{rotor}: {e['text']}")
    return out


def load(args):
    """The scenario of ``run`` / ``check``: validated, and within the memory budget."""
    return load_scenario(args.scenario, args.overrides, memory_budget=args.memory_budget)


def preflight(sc, strict: bool = False) -> list[str]:
    """Before the flight: what ``octopid check`` blocks on, one warning line each on stderr;
    with ``strict`` (``--strict``) a ValueError instead (:func:`analysis.check.preflight`)."""
    return check_preflight(sc, strict=strict)


def _override_text(overrides) -> list[str]:
    return [o.strip() for o in overrides]


def resolved_toml(sc, args) -> tuple[dict, str]:
    """The resolved scenario to write as scenario.toml, and its comment header.

    With ``--set`` overrides the description says first that the scenario differs from
    the file or preset it was loaded from, and lists the overrides (so do the comments).
    """
    d = sc.to_toml_dict()
    command = "octopid run " + " ".join(
        [shlex.quote(str(args.scenario))]
        + [f"--set {shlex.quote(o)}" for o in _override_text(args.overrides)])
    header = f"# resolved scenario of: {command}\n"
    if args.overrides:
        src = str(args.scenario)
        origin = f"preset {src!r}" if not src.endswith(".toml") and "/" not in src else src
        sets = ", ".join(_override_text(args.overrides))
        header += f"# differs from {origin} by the overrides:\n"
        header += "".join(f"#   --set {o}\n" for o in _override_text(args.overrides))
        lead = f"Differs from {origin} by --set {sets}."
        d["description"] = (f"{lead} The description of {origin} follows and may no longer "
                            f"hold: {d['description']}" if d.get("description") else lead)
    return d, header


def default_run_folder(sc, overrides) -> Path:
    """``out/<name>``; with overrides ``out/<name>-<8 hex digits of the resolved scenario>``,
    so that a changed scenario never lands in the plain preset's folder."""
    name = folder_name(sc.name)
    if overrides:
        ident = json.dumps(scenario_identity(sc.to_toml_dict()), sort_keys=True, default=str)
        name += "-" + hashlib.sha256(ident.encode()).hexdigest()[:8]
    return Path("out") / name


@dataclass(frozen=True)
class Flown:
    """What ``octopid run`` did: the scenario, its result and metrics, the files written."""

    scenario: Any
    result: Any
    metrics: dict
    files: list
    out: Path
    t_start: float
    page: Path | None = None  #: ``out/report.html`` with ``--html``


def run(args) -> Flown:
    """``octopid run``: fly the scenario and write the run folder (as one unit)."""
    t_start = time.perf_counter()
    sc = load(args)
    preflight(sc, strict=getattr(args, "strict", False))  # what `octopid check` blocks on
    every = args.csv_every or csv_every_default(sc.timing.ts_s)
    toml_dict, header = resolved_toml(sc, args)
    out = args.out if args.out is not None else default_run_folder(sc, args.overrides)
    n_rotors = sc.airframe.airframe.n_rotors
    rows = sc.timing.n_steps // every + 1
    with RunFolder(out, scenario_identity(toml_dict), force=args.force) as folder:
        check_disk(folder.path.parent,
                   csv_bytes(rows, n_rotors) + export_bytes(args.formats, rows, n_rotors) + 20e6,
                   f"expected a larger --csv-every (now {every}), a shorter run, or another --out")
        work = folder.work  # every file of the run goes here; it becomes `out` at commit
        # the figures are drawn in forked processes (drawing.start_drawers: one per CPU, at
        # most two), started now so that they import matplotlib while this one flies, and
        # handed the flight once it is in; meanwhile this one writes the data
        freeze_heap()
        drawers = None if args.no_plots else start_drawers()
        plotting = None
        try:
            # a Ctrl-C swallowed while numba compiles is raised; a compile says so on stderr
            with checking_compiles(check_stopping), announcing_compiles(kernel_spec(sc.compile().bundle)):
                result = simulate(sc)
            check_stopping()  # ... and one swallowed in the last compile
            metrics = compute_metrics(result)
            figs = tuple(f for f in args.formats if f not in DATA_FORMATS) or ("png",)
            if drawers is not None:
                plotting = drawers.draw(result, work, formats=figs)
            elif not args.no_plots:  # no fork here: drawn in this process
                plotting = start_figures(result, work, formats=figs)
            files = [
                write_timeseries_csv(work / "timeseries.csv", result, every=every),
                write_json(work / "metrics.json", metrics),
                write_toml(work / "scenario.toml", toml_dict, header=header),
            ]
            # Parquet, ULog, MCAP (output/exports.py): the rows of timeseries.csv
            files += write_exports(work, result, args.formats, every=every, scenario=sc,
                                   toml=toml_dict, metrics=metrics)
            if args.html:
                files.append(flight_page(result, work / "report.html", scenario=sc,
                                         metrics=metrics, overrides=args.overrides))
            if plotting is not None:
                files += plotting()
        finally:
            if plotting is not None:
                plotting(cancel=True)  # no-op once the figures are in
            if drawers is not None:
                drawers.cancel()  # not handed a flight (an error, a Ctrl-C): they stop
        folder.commit()
    return Flown(scenario=sc, result=result, metrics=metrics, files=files, out=out,
                 t_start=t_start, page=Path(out) / "report.html" if args.html else None)


def report(args) -> int:
    """``octopid report``: the flight-review page of a run folder."""
    out = args.out if args.out is not None else args.run_dir / "report.html"
    try:
        path = flight_page(args.run_dir, out)
    except OSError as exc:  # the page cannot be written: bad input too (exit 2)
        raise ValueError(f"--out {str(out)!r}: cannot write the page ({exc.strerror or exc})") from None
    size = path.stat().st_size / 1e6
    console().print(f"wrote {path} ({size:.1f} MB, self-contained); open it in a browser")
    return 0
