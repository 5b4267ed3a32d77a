"""The accuracy targets of issue 17, measured: the EKF's position error on ``paper-tuned-rtk``,
the helix tracking of ``helix-classic-ins`` (RTK, ``derivative = "measurement"``) against the
truth and the estimate, the single-frequency case (``m9n``) against the GNSS error model, and
what the paper's Expert PID (``paper-tuned-*``) reaches on the same estimates.  Also the
filter's consistency figures per flight (mean NIS per update type, NEES of position and
velocity on the logged diagonal).  Prints one line per flight.  Not a test.

    PYTHONPATH=src python benchmarks/ekf_targets.py [--seconds 40] [--seeds 0 1 2] [--case 6]

With several seeds each case ends with a pooled line: per axis, the RMS over the flights of
the estimate's position error (at the fixes' validity times) and of the GNSS error drawn,
each divided by the receiver model's sigma (1 = "matches the GNSS error model").
"""

from __future__ import annotations

import argparse

import numpy as np

import octopid
from octopid.kernel import ins as ins_mod
from octopid.metrics.flight import compute_metrics
from octopid.world.gnss import GNSS_OUT_SIZE, GNSS_OUT_T_VALID, GNSS_SIGMA, gnss_sample, new_gnss_state
from octopid.world.rng import STREAM_GNSS

RTK = {"sensors.gnss": {"profile": "f9p-rtk"}}
M9N = {"sensors.gnss": {"profile": "m9n"}}
#: the Expert PID rows of docs/world.md fly instant rotors (as tests/test_estimator_flight.py):
#: with the presets' 50/100 ms motors paper-tuned-rtk crashes at seed 0 and paper-tuned-ins
#: tracks 4.3 m off the helix, which says nothing about the filter
INSTANT = {"airframe.motor_time_constant_s": 0.0, "airframe.motor_time_constant_down_s": 0.0,
           "airframe.esc_rate_hz": 0.0, "airframe.esc_resolution": 0}
#: the hover at 20 m on the m9n suite, the position aligned on the GNSS fix of t = 0
HOVER_M9N = {"sensors.kind": "suite", "sensors.imu": {"profile": "bmi088"}, **M9N,
             "sensors.baro": {"profile": "ms5611"}, "sensors.mag": {"profile": "ist8310"},
             "estimator.kind": "ekf", "estimator.align_position": "gnss",
             "initial.position_m": [0.0, 0.0, 20.0], "trajectory.position_m": [0.0, 0.0, 20.0]}
CASES = [
    ("paper-tuned-rtk", INSTANT, "Expert PID, RTK, instant motors"),
    ("helix-classic-ins", {}, "classic PID, RTK, derivative = measurement"),
    ("helix-classic-ins", {f"gains.{a}.derivative": "error" for a in ("x", "y", "z", "phi", "theta", "psi")},
     "classic PID, RTK, derivative = error"),
    ("paper-tuned-ins", INSTANT, "Expert PID, single-frequency GNSS, instant motors"),
    ("helix-classic-ins", M9N, "classic PID, single-frequency GNSS, derivative = measurement"),
    ("paper-tuned-rtk", {**INSTANT, "estimator.gnss_error_model": "white"},
     "Expert PID, RTK, GNSS errors as white, instant motors"),
    ("paper-tuned-ins", {"estimator.align_position": "gnss"},
     "Expert PID, single-frequency GNSS, position aligned on the fix of t = 0"),
    ("helix-classic-ins", {**M9N, "estimator.align_position": "gnss"},
     "classic PID, single-frequency GNSS, position aligned on the fix of t = 0"),
    ("hover", HOVER_M9N,
     "classic PID hovering at 20 m, single-frequency GNSS, position aligned on the fix of t = 0"),
    ("paper-tuned-ins", {}, "Expert PID, single-frequency GNSS, the preset's 50/100 ms motors"),
    # the barometer's drift as a filter state (estimator.baro_error_model = "state"):
    # cases 3, 0, 4 and 8 with it
    ("paper-tuned-ins", {**INSTANT, "estimator.baro_error_model": "state"},
     "Expert PID, single-frequency GNSS, baro drift state, instant motors"),
    ("paper-tuned-rtk", {**INSTANT, "estimator.baro_error_model": "state"},
     "Expert PID, RTK, baro drift state, instant motors"),
    ("helix-classic-ins", {**M9N, "estimator.baro_error_model": "state"},
     "classic PID, single-frequency GNSS, baro drift state, derivative = measurement"),
    ("hover", {**HOVER_M9N, "estimator.baro_error_model": "state"},
     "classic PID hovering at 20 m, single-frequency GNSS, fix of t = 0, baro drift state"),
]


def gnss_errors(sc, b):
    """The flight's GNSS position errors at their validity times, replayed: the receiver's
    error processes do not depend on the trajectory, so its own seeded stream sampled along
    the origin gives them (``world.gnss``)."""
    p = b.ins
    pg = p[int(p[ins_mod.H_GNSS]):int(p[ins_mod.H_GNSS]) + int(p[ins_mod.H_LEN_GNSS])]
    seed = sc.seed if sc.sensors.seed is None else sc.sensors.seed
    st, rng = new_gnss_state(pg, seed, STREAM_GNSS)
    out, s = np.zeros(GNSS_OUT_SIZE), np.zeros(12)
    t, e = [], []
    for i in range(b.n_steps + 1):
        if gnss_sample(pg, st, rng, i, s, out) == 1:
            t.append(out[GNSS_OUT_T_VALID])
            e.append(out[0:3].copy())
    return np.array(t), np.array(e), pg[GNSS_SIGMA:GNSS_SIGMA + 3]


def figures(r, sc, b) -> dict:
    e = r.estimate - r.state
    e[:, 8] = (e[:, 8] + np.pi) % (2.0 * np.pi) - np.pi
    w = r.t >= 10.0
    sd = r.estimate_sd
    k = r.t >= 2.0
    m = compute_metrics(r)["estimation"]
    # the GNSS error the receiver drew in this flight (unobservable for any filter), at the
    # fixes' validity times, against the estimate's error at the same times
    tg, eg, sig = gnss_errors(sc, b)
    k = np.searchsorted(r.t, tg - 1e-9)
    k = k[k < r.n]
    eg = eg[: k.size]
    return {
        "gnss_err_axis": np.sqrt(np.mean(eg**2, 0)).round(4).tolist(),
        "gnss_model_sigma": sig.round(4).tolist(),
        "pos_err_axis_at_fixes": np.sqrt(np.mean(e[k, :3] ** 2, 0)).round(4).tolist(),
        "pos_err_3d": float(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, 1)))),
        "pos_err_axis": np.sqrt(np.mean(e[:, :3] ** 2, 0)).round(4).tolist(),
        "track_truth_10s": float(np.sqrt(np.mean(np.sum((r.ref[w, :3] - r.state[w, :3]) ** 2, 1)))),
        "track_est_10s": float(np.sqrt(np.mean(np.sum((r.ref[w, :3] - r.estimate[w, :3]) ** 2, 1)))),
        "nees_pos_diag": float(np.mean(np.sum((e[k, :3] / sd[k, :3]) ** 2, 1))),
        "nees_vel_diag": float(np.mean(np.sum((e[k, 3:6] / sd[k, 3:6]) ** 2, 1))),
        "nis": {t: (round(m[f"nis_mean_{t}"], 3) if m[f"nis_mean_{t}"] is not None else None)
                for t in ("gnss_pos", "gnss_vel", "baro", "mag")},
        "rejected": {t: m[f"rejected_{t}"] for t in ("gnss_pos", "gnss_vel", "baro", "mag")},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--case", type=int, nargs="*", help="indices into CASES (default: all)")
    args = ap.parse_args()
    for i, (preset, over, label) in enumerate(CASES):
        if args.case and i not in args.case:
            continue
        pooled = []
        for seed in args.seeds:
            sc = octopid.load_scenario(preset, {**over, "timing.duration_s": args.seconds, "seed": seed})
            r = octopid.simulate(sc)
            f = figures(r, sc, sc.compile().bundle) if r.estimate is not None else {}
            print(f"[{i}] {preset} ({label}) seed {seed}, {args.seconds:g} s: {r.status} "
                  + " ".join(f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in f.items()),
                  flush=True)
            if f:
                pooled.append((f["pos_err_axis_at_fixes"], f["gnss_err_axis"], f["gnss_model_sigma"]))
        if len(pooled) > 1:
            est, drawn, sig = (np.array(x) for x in zip(*pooled, strict=True))
            ratio_est = np.sqrt(np.mean(est**2, 0)) / sig[0]
            ratio_gnss = np.sqrt(np.mean(drawn**2, 0)) / sig[0]
            print(f"[{i}] pooled over {len(pooled)} seeds, per axis x / y / z, RMS / model sigma "
                  f"{sig[0].round(3).tolist()} m: estimate's error {ratio_est.round(3).tolist()}, "
                  f"GNSS error drawn {ratio_gnss.round(3).tolist()}", flush=True)


if __name__ == "__main__":
    main()
