"""Two source trees' kernels flown at the same time, one per core: a comparison that the
machine's drifting speed does not swamp.  Not a test.

On a shared machine the rate of one run moves by tens of per cent from minute to minute (the
reference loop of ``bench_closed_loop.py`` has read 1.3-4.1 M steps/s in one hour), so two
trees measured one after the other compare the machine's moods.  Here tree A and tree B run
side by side, each in its own process pinned to its own core (``os.sched_setaffinity``),
and swap cores at every repetition; each prints its best rate (control steps per second of
a flight without logs, best of ``--rounds``) per case, and the ratio B / A is printed per
repetition.  A tree is a folder with ``src/octopid`` (a checkout or ``git worktree add``);
each process runs ``PYTHONPATH=TREE/src`` and compiles or loads its own numba cache first.

    git worktree add /tmp/before HEAD~3
    python benchmarks/bench_paired_trees.py /tmp/before . [--cases paper-tuned,helix-classic]
        [--seconds 10] [--rounds 5] [--reps 4]

Cases are preset names (clip mixer); ``helix-classic+world`` adds the wind, drag and
noisy-state sensors of ``bench_closed_loop.WORLD``, ``+prioritized`` the prioritized mixer.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

WORLD = ["wind.mean_m_s=[2, 0, 0]", "wind.turbulence='light'", "sensors.profile='mems-imu'"]


def _worker(cases: list[str], seconds: float, rounds: int) -> None:
    import octopid
    from octopid.kernel.sim import run_bundle

    bundles = {}
    for case in cases:
        preset, *extras = case.split("+")
        mode = "prioritized" if "prioritized" in extras else "clip"
        over = [f"timing.duration_s={seconds}", f"allocation.mode='{mode}'"]
        b = octopid.load_scenario(preset, over + (WORLD if "world" in extras else [])).compile().bundle
        run_bundle(b._replace(n_steps=10))  # compile or load the cache before timing
        bundles[case] = b
    print("ready", flush=True)
    sys.stdin.readline()  # both processes start timing together
    best = dict.fromkeys(cases, 0.0)
    for _ in range(rounds):
        for case in cases:
            t0 = time.perf_counter()
            _, n, _ = run_bundle(bundles[case])
            best[case] = max(best[case], n / (time.perf_counter() - t0))
    print(json.dumps(best), flush=True)


def _start(tree: str, cpu: int, args) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.path.join(os.path.abspath(tree), "src"))
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--cases", args.cases,
           "--seconds", str(args.seconds), "--rounds", str(args.rounds)]
    return subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, preexec_fn=lambda: os.sched_setaffinity(0, {cpu}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tree_a", nargs="?")
    ap.add_argument("tree_b", nargs="?")
    ap.add_argument("--cases", default="paper-tuned,helix-classic,helix-classic+world")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds a flight")
    ap.add_argument("--rounds", type=int, default=5, help="flights per case; the best counts")
    ap.add_argument("--reps", type=int, default=4, help="repetitions, cores swapped each time")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    cases = args.cases.split(",")
    if args.worker:
        _worker(cases, args.seconds, args.rounds)
        return
    if not (args.tree_a and args.tree_b):
        ap.error("give two source trees, A (the baseline) and B")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        ap.error(f"needs two CPUs; this process may use {cpus}")
    print(f"A = {args.tree_a}, B = {args.tree_b}; load average "
          f"{' / '.join(f'{v:.1f}' for v in os.getloadavg())}; M control steps/s, best of "
          f"{args.rounds} flights of {args.seconds:g} s")
    for rep in range(args.reps):
        ca, cb = (cpus[0], cpus[1]) if rep % 2 == 0 else (cpus[1], cpus[0])
        procs = [_start(args.tree_a, ca, args), _start(args.tree_b, cb, args)]
        for p in procs:  # both compiled or loaded: start the timing together
            if p.stdout is None or p.stdout.readline().strip() != "ready":
                raise SystemExit("a worker failed before timing (run it alone to see why)")
        for p in procs:
            assert p.stdin is not None
            p.stdin.write("go\n")
            p.stdin.flush()
        a, b = (json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs)
        cells = ", ".join(f"{c} {a[c] / 1e6:.3f} / {b[c] / 1e6:.3f} (B/A {b[c] / a[c]:.2f})"
                          for c in cases)
        print(f"rep {rep + 1} (A on CPU {ca}, B on CPU {cb}): {cells}", flush=True)


if __name__ == "__main__":
    main()
