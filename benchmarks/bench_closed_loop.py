"""Closed-loop speed: compiled kernel control steps/s beside the shared reference loop,
first compile and a warm CLI run.

The rate of ``../shared/bench/reference_loop.py`` (six classic PIDs, mixer, RK4, no logging)
is measured in the same process, interleaved with octopid's, and the ratio printed: the
absolute figures move with the machine's load, the ratio much less.  Targets (issue 22): >= 0.8
of the reference with every world feature off (helix-classic, paper-tuned), >= 0.55 with
wind, drag and noisy-state sensors, >= 0.25 with the sensor suite and the EKF
(``paper-tuned-ins``, issue 17).  Prints one line per figure.  Not a test.

    python benchmarks/bench_closed_loop.py [--seconds 60] [--repeat 15]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import octopid
from octopid.kernel.sim import run_bundle

REFERENCE = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "bench")
#: wind, drag and sensors on (a flight that completes: light turbulence, MEMS-IMU gyro noise
#: on p, q, r; every channel draws its own normal variates each step)
WORLD = ["wind.mean_m_s=[2, 0, 0]", "wind.turbulence='light'", "sensors.profile='mems-imu'"]


def _timed(fn):
    """(steps, wall s, CPU s of this process) of ``fn()``, which returns its steps."""
    w0, c0 = time.perf_counter(), time.process_time()
    steps = fn()
    return steps, time.perf_counter() - w0, time.process_time() - c0


def rates(reference_loop, preset: str, seconds: float, repeat: int, mode: str, extra=()):
    """Best (wall, CPU) control steps/s of octopid's kernel and of the reference loop, the two
    measured alternately in this process (``repeat`` rounds)."""
    sc = octopid.load_scenario(preset, [f"timing.duration_s={seconds}",
                                        f"allocation.mode='{mode}'", *extra])
    b = sc.compile().bundle
    run_bundle(b._replace(n_steps=10))  # compile / load cache
    ref = reference_loop
    ref.run(0.01, 0.001, 3.0, 0.02, 0.1, ref.CA, ref.CA_PINV)
    best = {"kernel": [0.0, 0.0], "reference": [0.0, 0.0]}
    for _ in range(repeat):
        for name, fn in (("reference", lambda: ref.run(seconds, 0.001, 3.0, 0.02, 0.1, ref.CA,
                                                        ref.CA_PINV)[0]),
                         ("kernel", lambda: run_bundle(b)[1])):
            steps, wall, cpu = _timed(fn)
            best[name][0] = max(best[name][0], steps / wall)
            best[name][1] = max(best[name][1], steps / max(cpu, 1e-9))
    return best["kernel"], best["reference"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="simulated seconds per run (default 60: the paper's mission)")
    ap.add_argument("--repeat", type=int, default=15,
                    help="rounds (a reference run and a kernel run each); the best is reported")
    ap.add_argument("--preset", default="helix-classic",
                    help="a preset that completes (default helix-classic)")
    ap.add_argument("--reference", default=REFERENCE,
                    help="folder of reference_loop.py (default ../shared/bench)")
    ap.add_argument("--no-cli", action="store_true", help="only the kernel rates")
    args = ap.parse_args()

    sys.path.insert(0, os.path.abspath(args.reference))
    import reference_loop

    cases = [(args.preset, "clip", (), "features off"), (args.preset, "prioritized", (), "features off"),
             ("paper-tuned", "clip", (), "expert, features off"),
             (args.preset, "clip", WORLD, "wind + drag + sensors"),
             ("paper-tuned-ins", "clip", (), "IMU + GNSS + baro + mag + EKF, light turbulence")]
    load = " / ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"load average {load} on {os.cpu_count()} CPUs; rates per second of wall time and "
          "per CPU-second of this process (the time it had a core), best of the rounds")
    for preset, mode, extra, label in cases:
        (rate, rate_cpu), (ref, ref_cpu) = rates(reference_loop, preset, args.seconds,
                                                 args.repeat, mode, extra)
        print(f"closed loop ({preset}, {mode}, {label}): {rate / 1e6:.2f} M control steps/s, "
              f"reference loop {ref / 1e6:.2f} M/s, ratio {rate / ref:.2f} "
              f"({rate * 1e-3:.0f}x real time at ts = 1 ms); per CPU-second "
              f"{rate_cpu / 1e6:.2f} M against {ref_cpu / 1e6:.2f} M, ratio {rate_cpu / ref_cpu:.2f}")

    if args.no_cli:
        return
    # first compile: a fresh numba cache directory in a subprocess
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = "import octopid; octopid.simulate(octopid.load_scenario('hover', ['timing.duration_s=0.01']))"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=env)
        print(f"first compile (empty numba cache) + 0.01 s run: {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    print(f"cached start + 0.01 s run: {time.perf_counter() - t0:.2f} s")

    exe = os.path.join(os.path.dirname(sys.executable), "octopid")
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("helix-classic", "paper"):
            out = os.path.join(tmp, preset)  # one folder per scenario (see --force)
            subprocess.run([exe, "run", preset, "--out", out], check=True,
                           stdout=subprocess.DEVNULL)  # warm
            t0 = time.perf_counter()
            subprocess.run([exe, "run", preset, "--out", out], check=True,
                           stdout=subprocess.DEVNULL)
            print(f"warm 'octopid run {preset}' (figures, CSV, metrics): "
                  f"{time.perf_counter() - t0:.2f} s wall")


if __name__ == "__main__":
    main()
