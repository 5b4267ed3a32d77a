"""Command line: ``octopid run | report | presets`` (and the study commands).

Bad input (a scenario file, a ``--set`` override, an option) prints one line
``octopid: error: ...`` on stderr and exits with status 2, without a traceback; so does a
run that would not fit the memory budget or an output location that cannot be written,
before any work.  A file that cannot be written during the work exits 1 with one line.

SIGINT (Ctrl-C) and SIGTERM stop the command and its plotting process together, remove
the temporary folder of the run, print one line (``octopid: interrupted``) and exit with
130 (SIGINT) or 143 (SIGTERM) (:mod:`octopid.commands.process`).

This module holds the argparse tree, the dispatch and the error and exit handling; the
commands' bodies are in :mod:`octopid.commands` and :mod:`octopid.study.command`, each
imported (:func:`_command`) only when its command runs, so that ``octopid presets`` and
``octopid --help`` do not load matplotlib, python-control, scipy or Dask.  Imports the
front-end layer's :mod:`octopid.commands` and, for the study options,
:mod:`octopid.study.arguments`.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import importlib
import os
import re
import signal
import sys
import time
from pathlib import Path
from types import ModuleType

from . import __version__
from .commands.process import (
    Interrupted,
    check_stopping,
    console,
    freeze_heap,
    install_signal_handlers,
)
from .commands.process import stopping as _stopping  # noqa: F401 - the same list, for tests
from .memory import ENV, parse_size
from .metrics.catalogue import MAX_3D, RMS_3D, RMS_3D_AFTER_10S
from .study.arguments import add_arguments as add_study_arguments
from .study.arguments import add_robust_arguments as add_tune_robust_arguments
from .study.folders import CSV_PERIOD_S, csv_every_default

__all__ = ["main", "build_parser", "csv_every_default", "CSV_PERIOD_S", "Interrupted"]

EXIT_USAGE = 2
EXIT_DIVERGED = 3
EXIT_INTERNAL = 70  # EX_SOFTWARE: a bug in octopid, not in the input

#: the module of each command's body (imported when the command runs)
COMMAND_MODULES = {"run": "octopid.commands.run", "report": "octopid.commands.run",
                   "plot": "octopid.commands.plot",
                   "presets": "octopid.commands.presets", "check": "octopid.commands.analysis",
                   "tune": "octopid.commands.analysis", "reproduce": "octopid.commands.analysis",
                   "montecarlo": "octopid.study.command", "compare": "octopid.study.command"}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own convention)
        sys.stderr.write(f"octopid: error: {message}{self._did_you_mean(message)} "
                         f"(see '{self.prog} --help')\n")
        sys.exit(EXIT_USAGE)

    def _options(self) -> list[str]:
        """Every option string of this parser and of its subcommands."""
        out: list[str] = []
        for action in self._actions:
            out += [o for o in action.option_strings if o.startswith("--")]
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    out += sub._options() if isinstance(sub, _Parser) else []
        return sorted(set(out))

    def _did_you_mean(self, message: str) -> str:
        """`` (did you mean '--fail-on-divergence'?)`` for a mistyped option or command."""
        m = re.match(r"unrecognized arguments: (.*)", message)
        if m:
            hints = []
            for word in m.group(1).split():
                near = difflib.get_close_matches(word.split("=", 1)[0], self._options(), n=1,
                                                 cutoff=0.6) if word.startswith("-") else []
                if near:
                    hints.append(f"{near[0]!r} for {word.split('=', 1)[0]!r}"
                                 if len(m.group(1).split()) > 1 else repr(near[0]))
            return f" (did you mean {', '.join(hints)}?)" if hints else ""
        m = re.match(r"argument [^:]*: invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            choices = re.findall(r"'([^']*)'", m.group(2))
            near = difflib.get_close_matches(m.group(1), choices, n=1, cutoff=0.6)
            return f" (did you mean {near[0]!r}?)" if near else ""
        return ""


def _formats(text):
    fmts = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    known = ("png", "svg", "pdf", "parquet", "ulog", "mcap")
    bad = [f for f in fmts if f not in known]
    if bad or not fmts:
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected a comma-separated list of {', '.join(known)}"
        )
    return fmts


def _figure_formats(text):
    fmts = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    bad = [f for f in fmts if f not in ("png", "svg", "pdf")]
    if bad or not fmts:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected a comma-separated list of "
                                         "png, svg, pdf")
    return tuple(dict.fromkeys(fmts))


def _int_in(lo, hi):
    def parse(text):
        # plain decimal digits only: int() would also take "1_0", " 7 " and "+3"
        if not re.fullmatch(r"[0-9]{1,12}", text) or not lo <= int(text) <= hi:
            raise argparse.ArgumentTypeError(f"got {text!r}; expected an integer in {lo}..{hi}")
        return int(text)

    return parse


_positive_int = _int_in(1, 10**9)


def _size(text):
    try:
        parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--memory-budget: ")) from None
    return text


def _budget_arg(parser) -> None:
    parser.add_argument("--memory-budget", type=_size, default=None, metavar="SIZE",
                        help="refuse, before any work, a run estimated to need more memory "
                             "(e.g. 4G, 500M, none; default $OCTOPID_MEMORY_BUDGET or 75%% "
                             "of the memory available)")


def _scenario_args(parser) -> None:
    """The scenario (file or preset), its --set overrides and the memory budget, shared by
    run and check."""
    parser.add_argument("scenario", metavar="SCENARIO_OR_PRESET")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="override a scenario value with a dotted key, e.g. --set "
                             "gains.x.kp=5 --set trajectory.radius=5 (repeatable; values in "
                             "TOML syntax)")
    _budget_arg(parser)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="octopid",
        description=(
            "Octocopter simulator with the Expert PID flight controller of "
            "'Expert PID Algorithm for Autonomous Navigation of an Octocopter UAV'."
        ),
        epilog="Run 'octopid COMMAND --help' for the options of a command.",
    )
    p.add_argument("--version", action="version", version=f"octopid {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser(
        "run",
        help="fly a scenario or preset; write figures, timeseries.csv and metrics.json",
        description=(
            "Fly a scenario (a TOML file or a preset name, see 'octopid presets') and write "
            "to --out the paper's figures (Figs. 3-10 plus moments, rotor speeds, rule "
            "activity and errors), timeseries.csv, metrics.json and the resolved "
            "scenario.toml; print a summary table.  A run that diverges stops there, says "
            "when and why, and still writes what it has."
        ),
    )
    _scenario_args(r)
    r.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder, written as one unit (default: out/<scenario name>, "
                        "out/<name>-<hash> when --set changes the scenario)")
    r.add_argument("--force", action="store_true",
                   help="replace an output folder that holds another scenario's results")
    r.add_argument("--format", dest="formats", type=_formats, default=("png",),
                   metavar="FMT[,FMT]",
                   help="figure formats: png, svg, pdf (default png); data formats, the rows "
                        "of --csv-every: parquet (timeseries.parquet), ulog (flight.ulg, PX4 "
                        "ULog: Flight Review, PlotJuggler), mcap (flight.mcap: Foxglove)")
    r.add_argument("--csv-every", type=_positive_int, default=None, metavar="N",
                   help="write every N-th control step to timeseries.csv (default: one row "
                        f"per {CSV_PERIOD_S * 1e3:g} ms of flight, every 10th step at ts = 1 ms; "
                        "1 writes every step)")
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument("--fail-on-divergence", action="store_true",
                   help=f"exit with status {EXIT_DIVERGED} when the run diverges or crashes")
    r.add_argument("--strict", action="store_true",
                   help="refuse to fly (exit 2) when 'octopid check' finds a blocking finding; "
                        "without it each is printed as one warning line and the flight runs")
    r.add_argument("--html", action="store_true",
                   help="also write report.html, the flight review (self-contained, opens offline)")

    rv = sub.add_parser(
        "report",
        help="write the flight-review page (report.html) of a run folder",
        description=(
            "Write the flight review of an 'octopid run' output folder as one self-contained "
            "HTML page (opens offline, by a double click): the 3-D path against the reference "
            "with the vehicle moved by a time slider, linked time-series panels, the metrics, "
            "the scenario and the divergence or crash reason.  Reads timeseries.csv, "
            "metrics.json and scenario.toml."
        ),
    )
    rv.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="output folder of 'octopid run'")
    rv.add_argument("--out", type=Path, default=None, metavar="FILE",
                    help="the page to write (default RUN_DIR/report.html)")

    pl = sub.add_parser(
        "plot",
        help="draw the figures of a run folder (one written with 'octopid run --no-plots')",
        description=(
            "Draw into an 'octopid run' output folder the figures 'octopid run' draws: the "
            "folder's scenario.toml is flown again (the same flight bit for bit; checked "
            "against its metrics.json) and its figures are written beside the data, the "
            "same files as those of a run with figures."
        ),
    )
    pl.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="output folder of 'octopid run'")
    pl.add_argument("--format", dest="formats", type=_figure_formats, default=("png",),
                    metavar="FMT[,FMT]", help="figure formats: png, svg, pdf (default png)")

    sub.add_parser("presets", help="list the scenario presets",
                   description="List the scenario presets shipped with octopid.")

    c = sub.add_parser(
        "check",
        help="feasibility and stability report of a configuration (terminal table + JSON)",
        description=(
            "Check a scenario without flying it: rotor-limited thrust and thrust-to-weight "
            "versus F_Tmax, hover speed and headroom, the moments the rotors can produce "
            "around hover versus the Table-4 saturations, the tilt the thrust margin allows, "
            "and every loop linearised about hover (discrete at ts, with each expert-rule "
            "regime) with its closed-loop poles and margins, swept over ts.  Exits 0 when "
            "nothing is blocking, 1 otherwise."
        ),
    )
    _scenario_args(c)
    c.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="also write the full report (every number) as JSON")

    rp = sub.add_parser(
        "reproduce",
        help="the paper's claims against our runs, the unknowns swept, expert vs classic",
        description=(
            "Fly the paper preset (Tables 1-4 verbatim) and, when present, the tuned presets; "
            "measure every quantitative claim of Sec. 5.2 / Figs. 4-10; sweep the unknowns "
            "the paper leaves open (ts, helix frequency, climb, initial position); map the "
            "tuned preset's envelope with both mixers; compare expert and classic PIDs on a "
            "helix, a step, waypoints and a hover offset.  Writes reproduction.md, "
            "reproduction.json and the figures to --out."
        ),
    )
    rp.add_argument("--out", type=Path, default=Path("out") / "reproduce", metavar="DIR")
    rp.add_argument("--update-doc", type=Path, default=None, metavar="FILE",
                    help="also replace the generated section of FILE (e.g. docs/reproduction.md)")
    _budget_arg(rp)

    t = sub.add_parser(
        "tune",
        help="tune the gains by differential evolution on a multi-scenario objective",
        description=(
            "Search the navigation, altitude and attitude gains (log scale) with scipy's "
            "differential evolution, keeping the base scenario's airframe, limits and rule "
            "structure.  The objective sums, over four training flights (helix r 3 m, a "
            "faster helix r 2 m, a 1 m step, hover from an offset), the time-weighted mean "
            "3D error ITAE/(T^2/2) plus penalties for rotor saturation, rotor-command "
            "chatter and divergence (see octopid/tune.py).  Deterministic for a seed.  "
            "Writes a preset TOML (extends the base) and a JSON log."
        ),
    )
    t.add_argument("--space", default="expert",
                   help="expert (18 parameters), classic (9) or structured (42: the paper's "
                        "orderings of k and C kept by construction)")
    t.add_argument("--base", default="paper", help="scenario to start from (default paper)")
    t.add_argument("--seed", type=_int_in(0, 2**32 - 1), default=1,
                   help="random seed (default 1, the seed of the shipped tuned presets)")
    t.add_argument("--generations", type=_int_in(1, 100_000), default=None,
                   help="differential-evolution generations after the initial one (default 25)")
    t.add_argument("--workers", type=_int_in(1, 256), default=None, help="processes (default 2)")
    t.add_argument("--allocation", choices=("both", "clip", "prioritized"), default=None,
                   help="mixer(s) of the training flights (default both: each flight is flown "
                        "with the paper's clip and with prioritized)")
    t.add_argument("--name", default=None,
                   help="preset name (default <base>-tuned-s<seed>, or "
                        "<base>-tuned-<space>-s<seed> for the classic and structured spaces)")
    t.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="where to write the preset (default out/tune/<name>.toml); with "
                        "--robust, the tuning folder (default out/tune/<name>)")
    add_tune_robust_arguments(t)
    _budget_arg(t)

    mc = sub.add_parser(
        "montecarlo",
        help="fly N sampled flights of a scenario on Dask: per-flight table, statistics, figures",
        description=(
            "Fly --runs flights of a scenario, each with its own values of the --vary keys "
            "(sampled) and its own seed, in parallel on Dask (a local cluster, or --scheduler). "
            "Writes flights.parquet (every varied value, seed and metric per flight), "
            "summary.json (mean, median, 5/95 % quantiles with bootstrap intervals, failure "
            "probability with a Wilson interval) and figures to --out; --resume continues an "
            "interrupted study.  --html adds study.html, the study page; --traces 0,5,17 adds "
            "traces.parquet, the time series of those flights."
        ),
    )
    _scenario_args(mc)
    add_study_arguments(mc)

    cp = sub.add_parser(
        "compare",
        help="fly two scenarios over the same sampled conditions and seeds; paired statistics",
        description=(
            "Fly scenarios A and B over the same --runs sampled conditions and seeds (common "
            "random numbers) on Dask; report per metric the paired differences B - A with "
            "bootstrap intervals and a Wilcoxon signed-rank test, the win rate and both "
            "failure rates.  --set applies to both, --set-a / --set-b to one.  --html and "
            "--traces as for montecarlo (traces of both scenarios)."
        ),
    )
    cp.add_argument("a", metavar="A")
    cp.add_argument("b", metavar="B")
    cp.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a value of both scenarios (repeatable)")
    add_study_arguments(cp, compare=True)
    return p


def _console():
    return console()


def _command(name: str) -> ModuleType:
    """The module of command ``name``'s body, imported now (see the module docstring); what
    the imports made then lives out of the garbage collector's sight (:func:`freeze_heap`)."""
    module = importlib.import_module(COMMAND_MODULES[name])
    freeze_heap()
    return module


def _key_figures(metrics: dict, controller: str = "cascade") -> list[str]:
    th = metrics["thrust"]
    sat = metrics["saturation"]

    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    def key(c):
        return f(metrics[c.key], c.fmt)

    rules = []
    for axis, shares in metrics["rules"].items():
        fired = [f"R{k}:{100 * v:.0f}%" for k, v in enumerate(shares) if v and k > 0]
        if fired:
            rules.append(f"{axis} " + " ".join(fired))
    return [
        f"3D position error: RMS {key(RMS_3D)} {RMS_3D.unit}, max {key(MAX_3D)} {MAX_3D.unit};"
        f" RMS after the first 10 s: {key(RMS_3D_AFTER_10S)} {RMS_3D_AFTER_10S.unit}",
        f"thrust F_Tc (saturated): initial {f(th['initial'], '.1f')} N, min {f(th['min'], '.1f')} N,"
        f" max {f(th['max'], '.1f')} N, final {f(th['final'], '.1f')} N (hover m g = "
        f"{f(th.get('hover'), '.2f')} N)",
        f"time with a rotor at its limit {100 * (sat.get('rotor') or 0):.1f}%, thrust saturated "
        f"{100 * (sat.get('thrust') or 0):.1f}%, tilt reference saturated "
        f"{100 * (sat.get('tilt_ref') or 0):.1f}%, moment saturated {100 * (sat.get('moment') or 0):.1f}%",
        "expert rules: " + ("; ".join(rules) if rules else
                            "none (classic PIDs)" if controller == "cascade" else
                            f"none (controller kind {controller!r}, not the PID cascade)"),
    ]


def _cmd_run(args) -> int:
    run = _command("run")
    flown = run.run(args)  # fly, write the run folder as one unit
    result, metrics, out = flown.result, flown.metrics, flown.out
    con = _console()
    con.print(run.summary_table(metrics, f"octopid run {flown.scenario.name}"))
    for line in _key_figures(metrics, str(result.meta.get("controller", "cascade"))):
        con.print(line)
    for line in run.event_lines(metrics.get("events") or []):
        con.print(line)
    meta = result.meta
    con.print(
        f"simulated {run.stopped_at(result):.3f} s in {meta['wall_time_s'] * 1e3:.0f} ms; total "
        f"{time.perf_counter() - flown.t_start:.2f} s; {len(flown.files)} files in {out}"
    )
    if flown.page is not None:
        con.print(f"wrote {flown.page} (the flight review); open it in a browser")
    if result.diverged:  # diverged or crashed (an interrupted flight raises, see main)
        con.print(f"{result.status.upper()}: {result.reason}", style="bold red")
        return EXIT_DIVERGED if args.fail_on_divergence else 0
    return 0


def _cmd_plot(args) -> int:
    return _command("plot").plot(args)


def _cmd_presets(args) -> int:
    return _command("presets").presets(args)


def _cmd_report(args) -> int:
    return _command("report").report(args)


def _cmd_check(args) -> int:
    return _command("check").check(args)


def _cmd_tune(args) -> int:
    return _command("tune").tune(args)


def _cmd_reproduce(args) -> int:
    return _command("reproduce").reproduce(args)


def _cmd_montecarlo(args) -> int:
    return _command("montecarlo").run_montecarlo(args, _console(), check_stopping)


def _cmd_compare(args) -> int:
    return _command("compare").run_compare(args, _console(), check_stopping)


COMMANDS = {"run": _cmd_run, "plot": _cmd_plot, "presets": _cmd_presets, "check": _cmd_check,
            "tune": _cmd_tune, "reproduce": _cmd_reproduce, "report": _cmd_report,
            "montecarlo": _cmd_montecarlo, "compare": _cmd_compare}


def _interrupted_exit(code: int) -> int:
    """``code``; after an interrupted numba compile the process ends here, at once
    (``os._exit``, the streams flushed; ``kernel.sim.compile_interrupted``): the run's
    temporary folder is already gone, and the interpreter's shutdown could crash on what the
    compile left half-built."""
    sim = sys.modules.get("octopid.kernel.sim")  # not imported: nothing was compiled
    if sim is not None and sim.compile_interrupted():
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
    return code


def main(argv=None) -> int:
    """Run the command line; return the exit status (see the module docstring)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    install_signal_handlers()
    if getattr(args, "memory_budget", None) is not None:
        os.environ[ENV] = args.memory_budget  # seen by the tune workers too
    try:
        return COMMANDS[args.command](args)
    except Interrupted as exc:
        name = signal.Signals(exc.signum).name
        sys.stderr.write("octopid: interrupted\n" if exc.signum == signal.SIGINT
                         else f"octopid: interrupted by {name}\n")
        return _interrupted_exit(128 + exc.signum)
    except KeyboardInterrupt:
        sys.stderr.write("octopid: interrupted\n")
        return _interrupted_exit(130)
    except ValueError as exc:  # ScenarioError, OutputError and every API argument check
        sys.stderr.write(f"octopid: error: {_one_line(exc)}\n")
        return EXIT_USAGE
    except OSError as exc:  # a file that cannot be written (disk full, permissions)
        where = f"{exc.filename}: " if exc.filename else ""
        sys.stderr.write(f"octopid: error: cannot write {where}{exc.strerror or exc}\n")
        return 1
    except MemoryError:
        sys.stderr.write("octopid: error: out of memory; use a shorter run or a larger ts_s "
                         "(the memory budget, --memory-budget, was too generous)\n")
        return 1
    except Exception as exc:  # a bug: one line, the traceback only on request
        if os.environ.get("OCTOPID_DEBUG"):
            raise
        sys.stderr.write(f"octopid: internal error: {type(exc).__name__}: {_one_line(exc)} "
                         "(set OCTOPID_DEBUG=1 for the traceback)\n")
        return EXIT_INTERNAL


def _one_line(exc) -> str:
    return " ".join(str(exc).split("\n")).strip() or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
