"""The command-line options of ``octopid montecarlo`` and ``octopid compare``
(:func:`add_arguments`) and what reading them needs: the samplers, the distributions' help,
``--traces`` (:func:`parse_traces`, :data:`TRACE_MAX`).

Imports only the standard library: ``octopid --help`` builds these options without loading
the study (:mod:`.options` turns the parsed arguments into a ``StudyOptions``).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

__all__ = ["add_arguments", "add_robust_arguments", "parse_traces", "parse_scheduler", "SAMPLERS",
           "DIST_HELP", "TRACE_MAX"]

SAMPLERS = ("random", "sobol", "lhs")

DIST_HELP = ("normal(mu, sd), uniform(a, b), loguniform(a, b), choice(a, b, ...) or "
             "int(a, b)")

#: most flights ``--traces`` may name
TRACE_MAX = 20


def parse_traces(text: str) -> tuple[int, ...]:
    """``--traces 0,5,17`` -> ``(0, 5, 17)`` (sorted, each once); an ``argparse`` type.

    Raises
    ------
    argparse.ArgumentTypeError
        Anything but 1 to :data:`TRACE_MAX` comma-separated flight indices (integers >= 0).
    """
    parts = [p.strip() for p in str(text).split(",")]
    if not all(re.fullmatch(r"[0-9]{1,12}", p) for p in parts):
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected comma-separated flight indices >= 0, e.g. 0,5,17")
    flights = tuple(sorted({int(p) for p in parts}))
    if len(flights) > TRACE_MAX:
        raise argparse.ArgumentTypeError(
            f"got {len(flights)} flights; expected at most {TRACE_MAX} flight indices")
    return flights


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


#: Dask's address schemes (``distributed.comm``)
SCHEDULER_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")
_ADDRESS = re.compile(r"(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)"
                      r"(?::(?P<port>[0-9]{1,5}))?")


def parse_scheduler(text: str) -> str:
    """``--scheduler ADDRESS``: a Dask scheduler address, ``[scheme://]host[:port]``; an
    ``argparse`` type.  An empty address is refused (it meant "no scheduler": a local
    cluster started silently).

    Raises
    ------
    argparse.ArgumentTypeError
        An empty address, an unknown scheme, or a port outside 1..65535.
    """
    m = _ADDRESS.fullmatch(str(text).strip())
    port = m["port"] if m else None
    if (not m or (m["scheme"] is not None and m["scheme"] not in SCHEDULER_SCHEMES)
            or (port is not None and not 1 <= int(port) <= 65535)):
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected the address of a running Dask scheduler, "
            f"[{'|'.join(SCHEDULER_SCHEMES)}://]host[:port], e.g. tcp://host:8786")
    return str(text).strip()


def _traces(text: str) -> tuple[str, tuple[int, ...]]:
    """``--traces`` as written and its flight indices (:func:`parse_traces`)."""
    return text, parse_traces(text)


def add_arguments(p, compare: bool = False) -> None:
    """The study options (after the scenario argument(s) and ``--set``)."""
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
    where.add_argument("--workers", type=_int(0), default=None, metavar="W",
                       help="processes of the local Dask cluster (default: one per CPU; a "
                            "small study flies in this process without a cluster); 0: fly in "
                            "this process on its threads, never a cluster")
    where.add_argument("--scheduler", type=parse_scheduler, default=None, metavar="ADDRESS",
                       help="run on an existing Dask cluster, e.g. tcp://host:8786")
    p.add_argument("--chunk", type=_int(1), default=None, metavar="C",
                   help="flights per Dask task (default: about 3 million control steps)")
    p.add_argument("--warmup", type=_seconds, default=None, metavar="SECONDS",
                   help="tracking errors count from this time (default 10 s, or half of a "
                        "flight shorter than 20 s)")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted study in --out (same command)")
    p.add_argument("--force", action="store_true",
                   help="replace a folder holding a run or another study (a folder holding "
                        "files octopid did not write is never replaced)")
    if compare:  # montecarlo has it with the scenario's options
        p.add_argument("--memory-budget", default=None, metavar="SIZE",
                       help="refuse, before any work, a study estimated to need more memory "
                            "(e.g. 4G, none; default $OCTOPID_MEMORY_BUDGET or 75 %% of the "
                            "memory available)")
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


def add_robust_arguments(t) -> None:
    """The options of ``octopid tune`` that only ``--robust`` reads."""
    g = t.add_argument_group("robust tuning (--robust)")
    g.add_argument("--robust", action="store_true",
                   help="tune on a distribution of flights (the --vary syntax of montecarlo) "
                        "for the mission failure rate plus the 90 %% CVaR of the tracking "
                        "error, with CMA-ES or differential evolution (docs/tuning.md)")
    g.add_argument("--vary", action="append", default=[], metavar="KEY=DIST",
                   help="a condition of the training flights, e.g. airframe.mass_kg="
                        "uniform(7.2,9.6) (repeatable)")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="an override of every training flight (repeatable)")
    g.add_argument("--runs", type=int, default=20, metavar="N",
                   help="training flights each candidate flies (default 20)")
    g.add_argument("--budget", type=int, default=480, metavar="E",
                   help="evaluations (candidates, each on all training flights; default 480)")
    g.add_argument("--popsize", type=int, default=12, metavar="P",
                   help="candidates per generation (default 12)")
    g.add_argument("--optimizer", default="cma",
                   help="cma (CMA-ES) or de (differential evolution; default cma)")
    g.add_argument("--sampler", default="random", help=f"{', '.join(SAMPLERS)} (default random)")
    g.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                   help="a searched parameter's range, linear units (repeatable)")
    g.add_argument("--warmup", type=float, default=None, metavar="SECONDS",
                   help="the tracking error counts from this time (default as montecarlo)")
    g.add_argument("--threads", type=int, default=None, metavar="T",
                   help="numba threads flying the candidates (default: one per CPU)")
    g.add_argument("--resume", action="store_true", help="continue an interrupted tuning")
    g.add_argument("--force", action="store_true", help="replace another tuning's folder")
