"""Where a cold compile's seconds go: numba's own compile events, per function, exclusive of
the functions it compiled on the way (so the column sums to the total).

Flies ``SCENARIO`` for 0.5 s (longer than a GNSS latency) on an empty numba cache (a
temporary folder) in this process and prints the functions compiled, the costliest first.
Not a test.

    python benchmarks/profile_compile.py [paper] [--top 25] [--set KEY=VALUE ...] [--cli]

``--cli`` runs ``octopid run SCENARIO --no-plots`` in this process instead (what a first run
compiles: the kernel and the preflight, metrics and output functions around it).
"""

from __future__ import annotations

import argparse
import collections
import os
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override, as for 'octopid run --set' (repeatable)")
    ap.add_argument("--cli", action="store_true",
                    help="profile 'octopid run SCENARIO --no-plots' (the whole first run)")
    args = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="octopid-cold-")
    os.environ["NUMBA_CACHE_DIR"] = cache  # before numba is imported
    os.environ["OCTOPID_CACHE_DIR"] = cache
    from numba.core import event

    spent: collections.Counter = collections.Counter()
    stack: list[tuple[str, float]] = []

    class Compiles(event.Listener):
        def on_start(self, ev):
            f = getattr(ev.data.get("dispatcher"), "py_func", None)
            name = f"{f.__module__}.{f.__qualname__}" if f is not None else "(numba internal)"
            stack.append((name, time.perf_counter()))

        def on_end(self, ev):
            if not stack:
                return
            name, t0 = stack.pop()
            took = time.perf_counter() - t0
            spent[name] += took
            if stack:
                spent[stack[-1][0]] -= took  # exclusive: the caller's own share only

    event.register("numba:compile", Compiles())
    import octopid

    t0 = time.perf_counter()
    if args.cli:
        from octopid.cli import main as cli_main

        try:
            cli_main(["run", args.scenario, "--no-plots", "--out", os.path.join(cache, "run"),
                      *(a for kv in args.set for a in ("--set", kv))])
        except SystemExit:
            pass
    else:
        octopid.simulate(octopid.load_scenario(args.scenario, ["timing.duration_s=0.5", *args.set]))
    load = " / ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"cold compile of {args.scenario}: {time.perf_counter() - t0:.1f} s wall, "
          f"{len(spent)} functions, load average {load}")
    for name, s in spent.most_common(args.top):
        print(f"{s:7.2f} s  {name}")


if __name__ == "__main__":
    main()
