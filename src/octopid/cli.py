"""Command line: ``octopid run | presets`` (and the study commands).

Bad input (a scenario file, a ``--set`` override, an option) prints one line
``octopid: error: ...`` on stderr and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main"]

EXIT_USAGE = 2
EXIT_DIVERGED = 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own convention)
        self.print_usage(sys.stderr)
        sys.stderr.write(f"octopid: error: {message}\n")
        sys.exit(EXIT_USAGE)


def _formats(text):
    fmts = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    bad = [f for f in fmts if f not in ("png", "svg", "pdf")]
    if bad or not fmts:
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected a comma-separated list of png, svg, pdf"
        )
    return fmts


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected an integer >= 1")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="octopid",
        description=(
            "Octocopter simulator with the Expert PID flight controller of "
            "'Expert PID Algorithm for Autonomous Navigation of an Octocopter UAV'."
        ),
        epilog="Run 'octopid COMMAND --help' for the options of a command.",
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"octopid {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser(
        "run",
        help="fly a scenario or preset; write figures, timeseries.csv and metrics.json",
        description=(
            "Fly a scenario (a TOML file or a preset name, see 'octopid presets') and write "
            "to --out the paper's figures (Figs. 3-10 plus moments, rotor speeds, rule "
            "activity and errors), timeseries.csv, metrics.json and the resolved "
            "scenario.json; print a summary table.  A run that diverges stops there, says "
            "when and why, and still writes what it has."
        ),
    )
    r.add_argument("scenario", metavar="SCENARIO_OR_PRESET")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value with a dotted key, e.g. --set gains.x.kp=5 "
                        "--set trajectory.radius=5 (repeatable; values in TOML syntax)")
    r.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: out/<scenario name>)")
    r.add_argument("--format", dest="formats", type=_formats, default=("png",),
                   metavar="FMT[,FMT]", help="figure formats: png, svg, pdf (default png)")
    r.add_argument("--csv-every", type=_positive_int, default=1, metavar="N",
                   help="write every N-th control step to timeseries.csv (default 1: all)")
    r.add_argument("--t-skip", type=float, default=10.0, metavar="S",
                   help="ignore the first S seconds in the 3D tracking error (default 10)")
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument("--fail-on-divergence", action="store_true",
                   help=f"exit with status {EXIT_DIVERGED} when the run diverges")

    sub.add_parser("presets", help="list the scenario presets",
                   description="List the scenario presets shipped with octopid.")
    return p


def _console():
    from rich.console import Console

    return Console(highlight=False)


def _cmd_presets(args) -> int:
    from rich.table import Table

    from .scenario import preset_descriptions

    table = Table(title="octopid presets", show_lines=False)
    table.add_column("preset", style="bold")
    table.add_column("description")
    for name, desc in preset_descriptions().items():
        table.add_row(name, desc)
    _console().print(table)
    return 0


def _cmd_run(args) -> int:
    from rich.table import Table

    from .metrics import compute_metrics, summary_rows
    from .output import write_json, write_timeseries_csv
    from .scenario import load_scenario
    from .sim import simulate

    t_start = time.perf_counter()
    sc = load_scenario(args.scenario, args.overrides)
    out = args.out if args.out is not None else Path("out") / sc.name
    result = simulate(sc)
    metrics = compute_metrics(result, t_skip=args.t_skip)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    if not args.no_plots:
        from .plots import plot_all

        files += plot_all(result, out, formats=args.formats)
    files.append(write_timeseries_csv(out / "timeseries.csv", result, every=args.csv_every))
    files.append(write_json(out / "metrics.json", metrics))
    files.append(write_json(out / "scenario.json", sc.model_dump(mode="json")))
    con = _console()
    table = Table(title=f"octopid run {sc.name}", show_header=False)
    table.add_column("metric", style="bold")
    table.add_column("value")
    for label, value in summary_rows(metrics):
        table.add_row(label, value)
    con.print(table)
    meta = result.meta
    con.print(
        f"simulated {meta['duration_s'] if not result.diverged else meta['diverged_at_s']:.3f} s "
        f"in {meta['wall_time_s'] * 1e3:.0f} ms ({meta['steps_per_s'] / 1e6:.2f} M control "
        f"steps/s); total {time.perf_counter() - t_start:.2f} s; {len(files)} files in {out}"
    )
    if result.diverged:
        con.print(f"[bold red]DIVERGED[/]: {result.reason}")
        return EXIT_DIVERGED if args.fail_on_divergence else 0
    return 0


COMMANDS = {"run": _cmd_run, "presets": _cmd_presets}


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return COMMANDS[args.command](args)
    except ValueError as exc:  # ScenarioError and every API argument check
        sys.stderr.write(f"octopid: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("octopid: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
