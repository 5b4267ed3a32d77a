"""The fixed cost a user meets on a warm numba cache: the wall time of whole ``octopid``
commands, each a new process, as the median of ``--repeat`` runs with the 1-minute load
average beside it (issue 22: a small study and ``octopid run paper`` "fast from the first
second").  Every command runs once first, not timed, so that numba's cache is warm and the
pre-flight findings are remembered.

    PYTHONPATH=src python benchmarks/bench_warm_run.py [--repeat 5] [--only montecarlo]

Prints one line per command: ``median [min, max] s over N runs, load a -> b``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: name -> the command's arguments (after ``octopid``); ``{out}`` is a fresh folder
COMMANDS = {
    "montecarlo": ["montecarlo", "paper-tuned", "--runs", "8", "--set", "timing.duration_s=20",
                   "--no-plots", "--force", "--out", "{out}"],
    "run": ["run", "paper", "--force", "--out", "{out}"],
    "run --no-plots": ["run", "paper", "--no-plots", "--force", "--out", "{out}"],
    "plot": ["plot", "{ran}"],
}


def _once(args: list[str], out: Path, ran: Path) -> float:
    argv = [sys.executable, "-m", "octopid.cli",
            *(a.format(out=out, ran=ran) for a in args)]
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True)
    took = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {p.returncode}: {p.stderr.strip()}")
    return took


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--only", choices=sorted(COMMANDS), action="append", default=None,
                    help="measure only these commands (repeatable)")
    a = ap.parse_args()
    names = a.only or list(COMMANDS)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        ran = d / "ran"  # a run folder without figures, for `octopid plot`
        _once(COMMANDS["run --no-plots"], ran, ran)
        for name in names:
            _once(COMMANDS[name], d / "warm", ran)  # warm: compiled, findings remembered
        for name in names:
            load0 = os.getloadavg()[0]
            times = [_once(COMMANDS[name], d / f"o{k}", ran) for k in range(a.repeat)]
            load1 = os.getloadavg()[0]
            label = " ".join(w for w in COMMANDS[name] if w not in ("--force", "--out", "{out}"))
            print(f"octopid {label.replace('{ran}', 'RUN_DIR')}: median {statistics.median(times):.2f} s "
                  f"[{min(times):.2f}, {max(times):.2f}] over {a.repeat} runs, load "
                  f"{load0:.2f} -> {load1:.2f}", flush=True)


if __name__ == "__main__":
    main()
