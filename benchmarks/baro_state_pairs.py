"""The barometer's drift as a filter state against the drift fused as white noise
(``[estimator] baro_error_model``), paired: the same flights of ``ekf_targets.CASES`` over the
same seeds with each model; per case the failures of each, the discordant pairs and McNemar's
exact p.  Then, for ``paper-tuned-ins`` and ``paper-tuned-rtk`` with instant motors (20 s,
seed 0), the RMS of the rate of the estimate's height error after 5 s (how much the
fusions make the height the controller differentiates jump).  Prints one line each.  Not a
test (docs/world.md quotes it).

    PYTHONPATH=src python benchmarks/baro_state_pairs.py [--seconds 40] [--seeds 30] [--case 6 7 8 9]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

import octopid

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ekf_targets import CASES, INSTANT  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--seeds", type=int, default=30, help="seeds 0 .. N - 1")
    ap.add_argument("--case", type=int, nargs="*", default=[6, 7, 8, 9],
                    help="cases of ekf_targets.CASES (none: only the height-rate lines)")
    args = ap.parse_args()
    for i in args.case:
        preset, over, label = CASES[i]
        failed = {"white": set(), "state": set()}
        for seed in range(args.seeds):
            for model in failed:
                sc = octopid.load_scenario(preset, {**over, "timing.duration_s": args.seconds,
                                                    "seed": seed,
                                                    "estimator.baro_error_model": model})
                if octopid.simulate(sc).status != "ok":
                    failed[model].add(seed)
        only_state = len(failed["state"] - failed["white"])
        only_white = len(failed["white"] - failed["state"])
        n = only_state + only_white
        p = binomtest(only_state, n).pvalue if n else 1.0
        print(f"[{i}] {preset} ({label}), {args.seeds} seeds of {args.seconds:g} s: failed "
              f"white {len(failed['white'])}, state {len(failed['state'])}; only with the state "
              f"{only_state}, only with white {only_white}; McNemar exact p = {p:.2g}", flush=True)
    for preset in ("paper-tuned-ins", "paper-tuned-rtk"):
        rates = {}
        for model in ("white", "state"):
            r = octopid.simulate(octopid.load_scenario(preset, {
                **INSTANT, "timing.duration_s": 20.0, "estimator.baro_error_model": model}))
            de = np.diff(r.estimate[:, 2] - r.state[:, 2]) / np.diff(r.t)
            rates[model] = float(np.sqrt(np.mean(de[r.t[1:] > 5.0] ** 2)))
        print(f"{preset}, instant motors, 20 s: RMS rate of the height estimate's error after 5 s "
              f"white {rates['white']:.3f} m/s, state {rates['state']:.3f} m/s", flush=True)


if __name__ == "__main__":
    main()
