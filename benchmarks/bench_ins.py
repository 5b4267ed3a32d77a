"""Where the sensor suite and the EKF spend a control step (issue 17's speed target).

Flies ``paper-tuned-ins`` (with the world off: no turbulence, instant motors, so the
flight completes and only the estimator's cost is measured) once with logs, then replays
its true states through the compiled ``kernel.ins.ins_step`` alone, and through each
sensor sampler and filter step alone, in compiled loops without reference counting (as the
kernel calls them).  Prints ns per control step, best of ``--repeat``; the difference between
``ins_step`` and the sum of the parts is the fusion (GNSS, baro, magnetometer updates, with
the output predictor re-run after each) and the bookkeeping.  Not a test.

    python benchmarks/bench_ins.py [--seconds 20] [--repeat 7]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from numba import njit

import octopid
from octopid.estimation import ekf_step_imu
from octopid.estimation.ekf import ekf_output_state
from octopid.kernel import ins as K
from octopid.kernel.ins import ins_step
from octopid.kernel.sim import fly_bundle, new_work
from octopid.world.baro import baro_sample
from octopid.world.gnss import gnss_sample
from octopid.world.imu import imu_sample
from octopid.world.mag import mag_sample
from octopid.world.rng import STREAM_BARO, STREAM_GNSS, STREAM_IMU, STREAM_MAG

WORLD_OFF = ["wind.turbulence='none'", "airframe.motor_time_constant_s=0.0",
             "airframe.motor_time_constant_down_s=0.0", "airframe.esc_rate_hz=0.0",
             "airframe.esc_resolution=0"]
PARTS = ("ins_step (the whole suite and filter)", "IMU sample (18 normal draws, specific force)",
         "GNSS + baro + magnetometer samples", "filter: IMU accumulation + prediction (no fusion)",
         "filter output (12-state for the controller)")


@njit(cache=False, error_model="numpy", _nrt=False)
def _replay(part, S, ts, insp, ins, rng, s_meas, buf, dth, dv, eo):
    pi = insp[int(insp[K.H_IMU]):int(insp[K.H_IMU]) + int(insp[K.H_LEN_IMU])]
    pg = insp[int(insp[K.H_GNSS]):int(insp[K.H_GNSS]) + int(insp[K.H_LEN_GNSS])]
    pb = insp[int(insp[K.H_BARO]):int(insp[K.H_BARO]) + int(insp[K.H_LEN_BARO])]
    pm = insp[int(insp[K.H_MAG]):int(insp[K.H_MAG]) + int(insp[K.H_LEN_MAG])]
    pe = insp[int(insp[K.H_EKF]):int(insp[K.H_EKF]) + int(insp[K.H_LEN_EKF])]
    s_imu = ins[int(insp[K.H_S_IMU]):int(insp[K.H_S_GNSS])]
    s_gnss = ins[int(insp[K.H_S_GNSS]):int(insp[K.H_S_BARO])]
    s_baro = ins[int(insp[K.H_S_BARO]):int(insp[K.H_S_MAG])]
    s_mag = ins[int(insp[K.H_S_MAG]):int(insp[K.H_S_EKF])]
    est = ins[int(insp[K.H_S_EKF]):int(insp[K.H_S_BUF])]
    total = 0.0
    for i in range(S.shape[0]):
        s = S[i]
        if part == 0:
            total += ins_step(i, ts, insp, ins, rng, s, s_meas)
        elif part == 1:
            total += imu_sample(pi, s_imu, rng[STREAM_IMU], i, s, dv, buf)
        elif part == 2:
            total += gnss_sample(pg, s_gnss, rng[STREAM_GNSS], i, s, buf)
            total += baro_sample(pb, s_baro, rng[STREAM_BARO], i, s, buf)
            total += mag_sample(pm, s_mag, rng[STREAM_MAG], i, s, buf)
        elif part == 3:
            for j in range(3):  # a plausible delta: the true rates, hover specific force
                dth[j] = s[9 + j] * ts
                dv[j] = (9.81 if j == 2 else 0.0) * ts
            total += ekf_step_imu(est, pe, dth, dv, ts)
        else:
            ekf_output_state(est, pe, eo)
            total += eo[0]
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    sc = octopid.load_scenario("paper-tuned-ins", [f"timing.duration_s={args.seconds}", *WORLD_OFF])
    b = sc.compile().bundle
    logs, rows, _, _ = fly_bundle(b)
    S = np.ascontiguousarray(logs.state[:rows])

    def once(part):
        wk = new_work(b)
        t0 = time.perf_counter()
        _replay(part, S, b.ts, b.ins, wk.ins, wk.rng, np.zeros(12), np.zeros(64), np.zeros(3),
                np.zeros(3), np.zeros(256))
        return (time.perf_counter() - t0) / S.shape[0] * 1e9

    load = " / ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"paper-tuned-ins, world off, {rows} control steps replayed; load average {load}")
    for part, label in enumerate(PARTS):
        once(part)  # compile
        print(f"{min(once(part) for _ in range(args.repeat)):7.0f} ns per control step  {label}")


if __name__ == "__main__":
    main()
