"""The error-state EKF of octopid.estimation (issue 17).

Truth is analytic (a slow circle with climb oscillation, yaw turning with the circle, roll and
pitch oscillating); the IMU, GNSS, barometer and magnetometer are synthesised here from it with
exactly the noise model the filter assumes (white noise from the densities, bias random walk,
white GNSS / baro / mag noise), so the filter should be consistent and the chi-square bands
apply.  Every seed is fixed.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import pytest
from numba import njit
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from octopid.estimation import (
    EKF_DIVERGED,
    EKF_RUNNING,
    EO_SIZE,
    ekf_align,
    ekf_align_yaw,
    ekf_counters,
    ekf_fuse_gnss,
    ekf_output,
    ekf_predict,
    ekf_push_baro,
    ekf_push_gnss,
    ekf_push_mag,
    ekf_step_imu,
    new_ekf_state,
    pack_ekf,
)
from octopid.estimation import ekf as ekf_mod
from octopid.estimation import layout as L

G = 9.81
DT_IMU = 1e-3
FIELD = np.array([0.2, 0.0, -0.45])
OMEGA = 2.0 * math.pi / 40.0  # circle: 10 m radius, 40 s period, 1.57 m/s, 0.25 m/s^2

#: the filter's (and the simulated sensors') noise model of the consistency runs
MODEL = dict(gyro_noise_density=2.44e-4, accel_noise_density=1.72e-3, gyro_bias_rw=3.88e-5,
             accel_bias_rw=6e-4, gravity=G, filter_rate_hz=100.0, delay_horizon_s=0.2,
             baro_sd=0.3, mag_sd=0.01, mag_field=FIELD, init_pos_sd=0.5, init_vel_sd=0.2,
             init_tilt_sd=0.02, init_yaw_sd=0.05, init_gyro_bias_sd=0.003,
             init_accel_bias_sd=0.05)
GNSS_SD = np.array([0.3, 0.3, 0.5, 0.05, 0.05, 0.05])


# ---- truth and sensors ----------------------------------------------------------------------
def truth(t):
    """Position, velocity (N, 3) and attitude (Rotation) at times ``t``."""
    t = np.asarray(t, dtype=float)
    r = 10.0
    p = np.stack([r * np.cos(OMEGA * t), r * np.sin(OMEGA * t), 5.0 + 0.5 * np.sin(0.2 * t)], -1)
    v = np.stack([-r * OMEGA * np.sin(OMEGA * t), r * OMEGA * np.cos(OMEGA * t), 0.1 * np.cos(0.2 * t)], -1)
    phi = 0.1 * np.sin(0.3 * t)
    theta = 0.08 * np.cos(0.25 * t)
    psi = 0.3 + OMEGA * t
    rot = Rotation.from_euler("ZYX", np.stack([psi, theta, phi], -1))
    return p, v, rot


@functools.lru_cache(maxsize=4)
def _truth_imu(duration):
    """The noise-free part, the same for every seed: truth at the IMU times, exact delta angles
    ``Log(R_k^T R_k+1)`` and delta velocities ``R_k^T (v_k+1 - v_k + g dt e_z)`` (the integral
    of the specific force in the body frame at the start of the sample), and the field and
    heights at the sensor times."""
    n = int(round(duration / DT_IMU))
    t = np.arange(n + 1) * DT_IMU
    p, v, rot = truth(t)
    dth = (rot[:-1].inv() * rot[1:]).as_rotvec()
    dv = rot[:-1].inv().apply(v[1:] - v[:-1] + np.array([0.0, 0.0, G * DT_IMU]))
    tb = np.arange(1, int(duration * 25) + 1) / 25.0
    tm = np.arange(1, int(duration * 50) + 1) / 50.0
    hb = truth(tb)[0][:, 2]
    fm = truth(tm)[2].inv().apply(FIELD)
    return n, t, p[0], v[0], rot[0], dth, dv, tb, hb, tm, fm


def synthesise(seed, duration, *, gnss_latency=0.0, outage=None, bias_rw=True, gnss_sd=GNSS_SD,
               model=MODEL, gnss_gm=None, baro_gm=None):
    """IMU deltas at 1 kHz, GNSS at 10 Hz (with latency), baro at 25 Hz, mag at 50 Hz, the true
    biases at every IMU sample and the initial estimate drawn from N(truth, P0)."""
    rng = np.random.default_rng(seed)
    n, t, p0, v0, rot0, dth, dv, tb, hb, tm, fm = _truth_imu(duration)
    sd0 = model
    bg = np.empty((n + 1, 3))
    ba = np.empty((n + 1, 3))
    bg[0] = rng.normal(0.0, sd0["init_gyro_bias_sd"], 3)
    ba[0] = rng.normal(0.0, sd0["init_accel_bias_sd"], 3)
    if bias_rw:
        bg[1:] = bg[0] + np.cumsum(rng.normal(0.0, model["gyro_bias_rw"] * math.sqrt(DT_IMU), (n, 3)), 0)
        ba[1:] = ba[0] + np.cumsum(rng.normal(0.0, model["accel_bias_rw"] * math.sqrt(DT_IMU), (n, 3)), 0)
    else:
        bg[1:] = bg[0]
        ba[1:] = ba[0]
    imu = np.empty((n, 6))
    sq = math.sqrt(DT_IMU)
    imu[:, :3] = dth + bg[:-1] * DT_IMU + rng.normal(0.0, model["gyro_noise_density"] * sq, (n, 3))
    imu[:, 3:] = dv + ba[:-1] * DT_IMU + rng.normal(0.0, model["accel_noise_density"] * sq, (n, 3))
    # GNSS at 10 Hz, valid at 0.1 j (j >= 1), arriving latency later
    tg = np.arange(1, int(duration / 0.1) + 1) * 0.1
    tg = tg[tg + gnss_latency <= duration - 1e-9]
    if outage is not None:
        tg = tg[(tg < outage[0]) | (tg >= outage[1])]
    pg, vg, _ = truth(tg)
    gn = np.empty((tg.size, 14))
    gn[:, 0] = tg
    gn[:, 1] = tg + gnss_latency
    gn[:, 2:5] = pg + rng.normal(0.0, 1.0, (tg.size, 3)) * gnss_sd[:3]
    if gnss_gm is not None:  # first-order Gauss-Markov position errors, exact at T = 0.1 s
        sd_gm, tau_gm = (np.asarray(v, dtype=float) for v in gnss_gm)
        a_gm = np.exp(-0.1 / tau_gm)
        jj = np.rint(tg / 0.1).astype(int)
        e = np.empty((int(duration / 0.1) + 2, 3))
        e[0] = rng.normal(0.0, 1.0, 3) * sd_gm
        w = rng.normal(0.0, 1.0, (e.shape[0] - 1, 3)) * sd_gm * np.sqrt(1.0 - a_gm**2)
        for j in range(1, e.shape[0]):
            e[j] = a_gm * e[j - 1] + w[j - 1]
        gn[:, 2:5] += e[jj]
    gm_err = e[jj] if gnss_gm is not None else np.zeros((tg.size, 3))
    gn[:, 5:8] = vg + rng.normal(0.0, 1.0, (tg.size, 3)) * gnss_sd[3:]
    gn[:, 8:11] = gnss_sd[:3] ** 2
    gn[:, 11:14] = gnss_sd[3:] ** 2
    baro = np.stack([tb, hb + rng.normal(0.0, model["baro_sd"], tb.size)], -1)
    mag = np.empty((tm.size, 4))
    mag[:, 0] = tm
    mag[:, 1:] = fm + rng.normal(0.0, model["mag_sd"], (tm.size, 3))
    # initial estimate: truth + N(0, P0) (world-frame tilt / yaw errors)
    e_att = rng.normal(0.0, 1.0, 3) * np.array([sd0["init_tilt_sd"], sd0["init_tilt_sd"], sd0["init_yaw_sd"]])
    r0 = Rotation.from_rotvec(e_att) * rot0
    init = dict(pos=p0 + rng.normal(0.0, sd0["init_pos_sd"], 3),
                vel=v0 + rng.normal(0.0, sd0["init_vel_sd"], 3), rot=r0)
    baro_drift = np.zeros(tb.size)
    if baro_gm is not None:  # a Gauss-Markov baro drift, exact at the 25 Hz period, drawn last
        sd_h, tau_h = baro_gm  # (so that the other draws of a seed stay as they were)
        a_h = math.exp(-0.04 / tau_h)
        d = rng.normal(0.0, sd_h)  # stationary at t = 0
        w = rng.normal(0.0, sd_h * math.sqrt(1.0 - a_h * a_h), tb.size)
        for j in range(tb.size):
            d = a_h * d + w[j]
            baro_drift[j] = d
        baro[:, 1] += baro_drift
    return dict(t=t, imu=imu, gnss=gn, baro=baro, mag=mag, bg=bg, ba=ba, init=init, gm_err=gm_err,
                baro_drift=baro_drift)


def start(ep, init):
    """A filter aligned on the given initial estimate (yaw and tilt set through ekf_align_yaw,
    then the quaternion replaced by the exact initial rotation)."""
    st = new_ekf_state(ep)
    psi, theta, phi = init["rot"].as_euler("ZYX")
    acc = Rotation.from_euler("ZYX", [psi, theta, phi]).inv().apply([0.0, 0.0, G])
    ekf_align_yaw(st, ep, acc, psi, init["pos"], init["vel"], 0.0)
    x, y, z, w = init["rot"].as_quat()
    st[L.ES_X + L.X_Q : L.ES_X + L.X_Q + 4] = [w, x, y, z]
    st[L.ES_XNOW + L.X_Q : L.ES_XNOW + L.X_Q + 4] = [w, x, y, z]
    return st


@njit(cache=True)
def _drive(st, ep, imu, dt, gnss, baro, mag, logx, logp, logt, logxn, nis, nnis):
    """Feed the logged sensors to the filter in arrival order; log the delayed state after every
    filter step and the NIS of every fused update (per type, in fusion order)."""
    ig = 0
    ib = 0
    im = 0
    nlog = 0
    prev = np.zeros(4)
    for k in range(imu.shape[0]):
        t_end = (k + 1) * dt
        ran = ekf_step_imu(st, ep, imu[k, 0:3], imu[k, 3:6], dt)
        while ig < gnss.shape[0] and gnss[ig, 1] <= t_end + 1e-9:
            ekf_push_gnss(st, ep, gnss[ig, 0], gnss[ig, 2:5], gnss[ig, 5:8], gnss[ig, 8:11], gnss[ig, 11:14])
            ig += 1
        while ib < baro.shape[0] and baro[ib, 0] <= t_end + 1e-9:
            ekf_push_baro(st, ep, baro[ib, 0], baro[ib, 1])
            ib += 1
        while im < mag.shape[0] and mag[im, 0] <= t_end + 1e-9:
            ekf_push_mag(st, ep, mag[im, 0], mag[im, 1:4])
            im += 1
        for ty in range(4):
            c = L.ES_COUNTERS + L.NC * ty
            f = st[c + L.C_FUSED]
            if f > prev[ty]:
                nis[ty, nnis[ty]] = st[c + L.C_NIS]
                nnis[ty] += 1
                prev[ty] = f
        if ran:
            logx[nlog, :] = st[L.ES_X : L.ES_X + L.NX]
            logp[nlog, :] = st[L.ES_P : L.ES_P + L.NE * L.NE]
            logt[nlog] = st[L.ES_T]
            logxn[nlog, :] = st[L.ES_XNOW : L.ES_XNOW + L.NX]
            nlog += 1
    return nlog


def run(ep, data, init=None):
    st = start(ep, data["init"] if init is None else init)
    nsteps = data["imu"].shape[0] // 10 + 2
    logx = np.zeros((nsteps, L.NX))
    logp = np.zeros((nsteps, L.NE * L.NE))
    logt = np.zeros(nsteps)
    logxn = np.zeros((nsteps, L.NX))
    nis = np.zeros((4, 8000))
    nnis = np.zeros(4, np.int64)
    n = _drive(st, ep, data["imu"], DT_IMU, data["gnss"], data["baro"], data["mag"], logx, logp, logt,
               logxn, nis, nnis)
    return dict(st=st, x=logx[:n], P=logp[:n].reshape(n, L.NE, L.NE), T=logt[:n], xnow=logxn[:n],
                nis=[nis[k, : nnis[k]] for k in range(4)])


def errors(res, data):
    """Error state truth - estimate (the 15 INS states) at each logged delayed time."""
    T = res["T"]
    p, v, rot = truth(T)
    x = res["x"]
    q = Rotation.from_quat(np.column_stack([x[:, 7:10], x[:, 6]]))
    k = np.rint(T / DT_IMU).astype(int)
    e = np.empty((T.size, 15))
    e[:, 0:3] = p - x[:, 0:3]
    e[:, 3:6] = v - x[:, 3:6]
    e[:, 6:9] = (q.inv() * rot).as_rotvec()
    e[:, 9:12] = data["bg"][k] - x[:, 10:13]
    e[:, 12:15] = data["ba"][k] - x[:, 13:16]
    return e


def nees(res, data, idx):
    e = errors(res, data)[idx]
    P = res["P"][idx][:, :15, :15]  # the INS block (the GNSS error states apart)
    return np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0])


def band(dof, n, p=0.95):
    a = (1.0 - p) / 2.0
    return chi2.ppf(a, dof * n) / n, chi2.ppf(1.0 - a, dof * n) / n


# ---- 1. independent numpy reference ---------------------------------------------------------
def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class Reference:
    """The same ESKF written plainly with dense matrices and scipy rotations (Solà 2017
    eqs. (260), (268)-(271), (272)-(276), (282), (286)-(287)), with the GNSS position error
    as three Gauss-Markov states (``bn``; Gelb 1974 Sec. 4.5: ``bn <- a bn``, ``a = exp(-dt /
    tau)``, driving variance ``sigma^2 (1 - a^2)``, the fix reads ``p + bn``) when the
    parameters turn it on; no buffers: it processes every measurement at its time of validity,
    offline."""

    def __init__(self, ep, x, P):
        self.ep = ep
        self.p, self.v = x[0:3].copy(), x[3:6].copy()
        w, a, b, c = x[6:10]
        self.q = Rotation.from_quat([a, b, c, w])
        self.bg, self.ba = x[10:13].copy(), x[13:16].copy()
        self.bn = x[16:19].copy()
        self.bh = float(x[19])
        self.P = P.copy()
        self.on = ep[L.EP_GB_ON] != 0.0
        self.on_h = ep[L.EP_HB_ON] != 0.0

    def vec(self):
        x, y, z, w = self.q.as_quat()
        return np.concatenate([self.p, self.v, [w, x, y, z], self.bg, self.ba, self.bn, [self.bh]])

    def decay(self, dt):
        if not self.on:
            return np.ones(3)
        tau = self.ep[L.EP_GB_TAU : L.EP_GB_TAU + 3]
        return np.where(tau > 0, np.exp(-dt / np.where(tau > 0, tau, 1.0)), 0.0)

    def decay_h(self, dt):
        if not self.on_h:
            return 1.0
        tau = self.ep[L.EP_HB_TAU]
        return math.exp(-dt / tau) if tau > 0 else 0.0

    def predict(self, dth, dv, dt):
        ep = self.ep
        a = dth - self.bg * dt
        b = dv - self.ba * dt
        R = self.q.as_matrix()
        acc = R @ b - np.array([0.0, 0.0, ep[L.EP_G] * dt])
        self.p = self.p + self.v * dt + 0.5 * acc * dt
        self.v = self.v + acc
        self.q = self.q * Rotation.from_rotvec(a)
        an = self.decay(dt)
        self.bn = an * self.bn
        ah = self.decay_h(dt)
        self.bh = ah * self.bh
        F = np.eye(19)
        F[15:18, 15:18] = np.diag(an)
        F[18, 18] = ah
        F[0:3, 3:6] = np.eye(3) * dt
        F[3:6, 6:9] = -R @ _skew(b)
        F[3:6, 12:15] = -R * dt
        F[6:9, 6:9] = Rotation.from_rotvec(a).as_matrix().T
        F[6:9, 9:12] = -np.eye(3) * dt
        Q = np.diag(np.concatenate([np.zeros(3), np.full(3, ep[L.EP_ACCEL_ND] ** 2 * dt),
                                    np.full(3, ep[L.EP_GYRO_ND] ** 2 * dt),
                                    np.full(3, ep[L.EP_GYRO_RW] ** 2 * dt),
                                    np.full(3, ep[L.EP_ACCEL_RW] ** 2 * dt),
                                    (ep[L.EP_GB_SD : L.EP_GB_SD + 3] ** 2 * (1.0 - an**2)
                                     if self.on else np.zeros(3)),
                                    [ep[L.EP_HB_SD] ** 2 * (1.0 - ah**2) if self.on_h else 0.0]]))
        self.P = F @ self.P @ F.T + Q

    def row(self, kind, i):
        H = np.zeros(19)
        if kind == 0:
            H[i] = 1.0
            if self.on:
                H[15 + i] = 1.0
                return H, self.p[i] + self.bn[i]
            return H, self.p[i]
        if kind == 1:
            H[3 + i] = 1.0
            return H, self.v[i]
        if kind == 2:
            H[2] = 1.0
            if self.on_h:
                H[18] = 1.0
                return H, self.p[2] + self.bh
            return H, self.p[2]
        m = self.q.inv().apply(self.ep[L.EP_MAG_FIELD : L.EP_MAG_FIELD + 3])
        H[6:9] = _skew(m)[i]
        return H, m[i]

    def fuse(self, kind, z, r):
        gate = self.ep[L.EP_GATE + kind]
        for i in range(len(z)):
            H, pred = self.row(kind, i)
            S = H @ self.P @ H + r[i]
            if abs(z[i] - pred) > gate * math.sqrt(S):
                return False
        for i in range(len(z)):
            H, pred = self.row(kind, i)
            S = H @ self.P @ H + r[i]
            K = self.P @ H / S
            dx = K * (z[i] - pred)
            A = np.eye(19) - np.outer(K, H)
            self.P = A @ self.P @ A.T + r[i] * np.outer(K, K)  # Joseph form
            self.p = self.p + dx[0:3]
            self.v = self.v + dx[3:6]
            self.q = self.q * Rotation.from_rotvec(dx[6:9])
            self.bg = self.bg + dx[9:12]
            self.ba = self.ba + dx[12:15]
            self.bn = self.bn + dx[15:18]
            self.bh = self.bh + dx[18]
            Gm = np.eye(19)
            Gm[6:9, 6:9] = np.eye(3) - _skew(0.5 * dx[6:9])
            self.P = Gm @ self.P @ Gm.T
        return True


def _accumulate(imu, n):
    """Filter-rate deltas of ``n`` IMU samples each (exact rotation composition, delta
    velocities rotated into the frame at the start of the period)."""
    out = []
    for j in range(imu.shape[0] // n):
        q = Rotation.identity()
        dv = np.zeros(3)
        for k in range(j * n, (j + 1) * n):
            dv = dv + q.apply(imu[k, 3:6])
            q = q * Rotation.from_rotvec(imu[k, :3])
        out.append((q.as_rotvec(), dv, n * DT_IMU))
    return out


def _same_quat(x):
    """Flip quaternion signs so that w >= 0 (q and -q are the same attitude)."""
    x = x.copy()
    neg = x[..., 6] < 0
    x[neg, 6:10] *= -1
    return x


#: the GNSS position error as Gauss-Markov states (state augmentation) in the reference test
AUGMENTED = dict(gnss_pos_error_sd=(0.3, 0.3, 0.5), gnss_pos_error_tau_s=(5.0, 5.0, 20.0))


#: and the barometer drift as a Gauss-Markov state (a short tau, so the decay is exercised)
BARO_AUGMENTED = dict(baro_drift_sd=0.4, baro_drift_tau_s=30.0, baro_drift_init_sd=0.6)


@pytest.mark.parametrize("augmented", [False, True, "baro"],
                         ids=["ins", "gnss_error_states", "baro_drift_state"])
def test_matches_independent_numpy_reference(augmented):
    """The compiled filter against Reference on 8 s of logged sensors with 150 ms GNSS
    latency, one gross GNSS outlier (refused by both) and every update type: the delayed
    state and covariance after every filter step, and the output predictor at the end, agree
    to 1e-9 (relative; what is left is rounding of different operation orders)."""
    ep = pack_ekf(**MODEL, **(AUGMENTED if augmented else {}),
                  **(BARO_AUGMENTED if augmented == "baro" else {}))
    data = synthesise(11, 8.0, gnss_latency=0.15)
    data["gnss"][40, 2] += 30.0  # gross outlier
    res = run(ep, data)
    x0 = start(ep, data["init"])
    ref = Reference(ep, x0[L.ES_X : L.ES_X + L.NX],
                    x0[L.ES_P : L.ES_P + L.NE * L.NE].reshape(L.NE, L.NE))
    deltas = _accumulate(data["imu"], 10)
    nd = int(ep[L.EP_N_DELAY])
    refx, refP = [], []
    for j, (a, b, dt) in enumerate(deltas):
        ref.predict(a, b, dt)
        t = (j + 1) * 0.01
        for g in data["gnss"][np.abs(data["gnss"][:, 0] - t) < 5e-3]:
            ref.fuse(0, g[2:5], g[8:11])
            ref.fuse(1, g[5:8], g[11:14])
        for b_ in data["baro"][np.abs(data["baro"][:, 0] - t) < 5e-3]:
            ref.fuse(2, b_[1:2], [ep[L.EP_BARO_SD] ** 2])
        for m in data["mag"][np.abs(data["mag"][:, 0] - t) < 5e-3]:
            ref.fuse(3, m[1:4], [ep[L.EP_MAG_SD] ** 2] * 3)
        refx.append(ref.vec())
        refP.append(ref.P.copy())
    # the filter's log k holds its delayed state after filter step k, at horizon step k - nd
    n = len(deltas) - nd
    fx = _same_quat(res["x"][nd : nd + n])
    rx = _same_quat(np.array(refx[:n]))
    np.testing.assert_allclose(res["T"][nd : nd + n], (np.arange(n) + 1) * 0.01, atol=1e-12)
    scale_x = np.maximum(np.abs(rx), 1.0)
    assert np.max(np.abs(fx - rx) / scale_x) < 1e-9
    rP = np.array(refP[:n])
    assert np.max(np.abs(res["P"][nd : nd + n] - rP)) < 1e-9 * np.max(np.abs(rP))
    # output predictor after filter step k: the delayed state propagated with the nd buffered
    # deltas k - nd + 1 .. k (checked every 7th step; the filter re-runs that chain only after
    # a fusion and otherwise advances its previous output by one delta)
    for k in range(nd, len(deltas), 7):
        r = Reference(ep, res["x"][k], res["P"][k])
        for a, b, dt in deltas[k - nd + 1 : k + 1]:
            r.predict(a, b, dt)
        # (the output predictor leaves the GNSS error states alone: the output does not use them)
        got = _same_quat(res["xnow"][k : k + 1])[0][:16]
        want = _same_quat(r.vec()[None])[0][:16]
        assert np.max(np.abs(got - want) / np.maximum(np.abs(want), 1.0)) < 1e-9, k
    c = ekf_counters(res["st"])
    assert c["gnss_pos"]["rejected"] == 1 and c["gnss_vel"]["rejected"] == 0
    assert c["gnss_pos"]["fused"] >= 70 and c["mag"]["fused"] >= 380
    # output predictor: the reference's state at the final horizon, propagated with the
    # buffered deltas and 4 more IMU samples (a partial filter period)
    st = res["st"]
    extra = np.tile(data["imu"][-1], (4, 1))
    for k in range(4):
        ekf_step_imu(st, ep, extra[k, :3].copy(), extra[k, 3:].copy(), DT_IMU)
    out = np.zeros(EO_SIZE)
    ekf_output(st, ep, out)
    ref2 = Reference(ep, refx[n - 1], refP[n - 1])
    for a, b, dt in deltas[n:]:
        ref2.predict(a, b, dt)
    q = Rotation.identity()
    dv = np.zeros(3)
    for k in range(4):
        dv = dv + q.apply(extra[k, 3:])
        q = q * Rotation.from_rotvec(extra[k, :3])
    ref2.predict(q.as_rotvec(), dv, 4 * DT_IMU)
    np.testing.assert_allclose(out[ekf_mod.EO_POS : ekf_mod.EO_POS + 3], ref2.p, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out[ekf_mod.EO_VEL : ekf_mod.EO_VEL + 3], ref2.v, rtol=1e-9, atol=1e-9)
    psi, theta, phi = ref2.q.as_euler("ZYX")
    np.testing.assert_allclose(out[ekf_mod.EO_EULER : ekf_mod.EO_EULER + 3], [phi, theta, psi], atol=1e-9)
    np.testing.assert_allclose(out[ekf_mod.EO_RATES : ekf_mod.EO_RATES + 3],
                               extra[-1, :3] / DT_IMU - st[L.ES_XNOW + L.X_BG : L.ES_XNOW + L.X_BG + 3],
                               atol=1e-12)
    assert out[ekf_mod.EO_T] == pytest.approx(8.004, abs=1e-9)


# ---- 2. consistency over 50 runs -------------------------------------------------------------
N_RUNS = 50
DURATION = 60.0


@pytest.fixture(scope="module")
def consistency():
    ep = pack_ekf(**MODEL, gate_gnss_pos=50.0, gate_gnss_vel=50.0, gate_baro=50.0, gate_mag=50.0)
    t0 = time.perf_counter()
    runs = []
    for seed in range(N_RUNS):
        data = synthesise(1000 + seed, DURATION, gnss_latency=0.15)
        res = run(ep, data)
        frac = res["T"] % 1.0
        idx = np.flatnonzero((np.minimum(frac, 1.0 - frac) < 1e-6) & (res["T"] >= 1.0 - 1e-6))
        runs.append(dict(nees=nees(res, data, idx), T=res["T"][idx], nis=res["nis"],
                         counters=ekf_counters(res["st"]), P=res["P"][idx], e=errors(res, data)[idx]))
    return dict(runs=runs, seconds=time.perf_counter() - t0)


def test_nees_inside_chi2_band(consistency):
    """Ensemble-average NEES (50 runs, 15 states) at every second from 1 s to 59.8 s: inside
    the 95 % band chi2(15 N)/N at >= 85 % of the times (95 % expected; 85 % allows for the
    correlation of the ensemble average from one second to the next), and its mean over
    time within 10 % of 15."""
    runs = consistency["runs"]
    E = np.mean([r["nees"] for r in runs], axis=0)
    lo, hi = band(15, N_RUNS)
    inside = np.mean((E >= lo) & (E <= hi))
    print(f"NEES: mean {E.mean():.2f}, band [{lo:.2f}, {hi:.2f}], inside {inside:.1%}, "
          f"min {E.min():.2f} max {E.max():.2f}; {consistency['seconds']:.1f} s for {N_RUNS} runs")
    assert inside >= 0.85
    assert abs(E.mean() / 15.0 - 1.0) < 0.10


@pytest.mark.parametrize("kind,dof", [(0, 3), (1, 3), (2, 1), (3, 3)])
def test_nis_inside_chi2_band(consistency, kind, dof):
    """Ensemble-average NIS of each update type at each update: inside chi2(dof N)/N at >= 90 %
    of the updates (95 % expected; innovations of a consistent filter are white, so less
    allowance than for NEES is needed) and the grand mean within 5 % of dof."""
    runs = consistency["runs"]
    n = min(len(r["nis"][kind]) for r in runs)
    assert n > 100
    A = np.mean([r["nis"][kind][:n] for r in runs], axis=0)
    lo, hi = band(dof, N_RUNS)
    inside = np.mean((A >= lo) & (A <= hi))
    print(f"NIS {L.TYPE_NAMES[kind]}: mean {A.mean():.3f} (dof {dof}), band [{lo:.2f}, {hi:.2f}], "
          f"inside {inside:.1%} of {n} updates")
    assert inside >= 0.90
    assert abs(A.mean() / dof - 1.0) < 0.05
    assert all(r["counters"][L.TYPE_NAMES[kind]]["rejected"] == 0 for r in runs)
    assert all(r["counters"][L.TYPE_NAMES[kind]]["late"] == 0 for r in runs)


@pytest.mark.slow
def test_gnss_error_states_are_consistent_with_gauss_markov_fixes():
    """GNSS position errors that are Gauss-Markov (sigma 0.3 / 0.3 / 0.5 m, tau 5 / 5 / 20 s) on
    top of 1 mm white noise, 20 runs of 40 s: with the error carried as three states
    (``gnss_pos_error_sd`` / ``_tau_s``) and the fixes fused with their 1 mm white variance,
    the ensemble NEES of the 18 states at each second is inside the 95 % band at >= 85 % of
    the seconds (measured: 87 %, mean 16.7), that of the 15 INS states at >= 75 % with its
    mean within 15 % of 15 (measured: 82 %, mean 13.7: slightly pessimistic), and the mean
    NIS of the GNSS position within 10 % of 3 (measured 3.02); the same fixes fused as white
    noise with the equivalent variance ``sigma^2 2 tau / T`` (the "white" model) give a mean
    NIS below 0.5 (measured 0.023: far too pessimistic)."""
    sd_gm, tau_gm = (0.3, 0.3, 0.5), (5.0, 5.0, 20.0)
    white = np.array([1e-3, 1e-3, 1e-3, 0.05, 0.05, 0.05])
    n_runs, dur = 20, 40.0
    nees18, nees15, nis_state, nis_white = [], [], [], []
    for seed in range(n_runs):
        data = synthesise(1300 + seed, dur, gnss_latency=0.15, gnss_sd=white,
                          gnss_gm=(sd_gm, tau_gm))
        ep = pack_ekf(**MODEL, gnss_pos_error_sd=sd_gm, gnss_pos_error_tau_s=tau_gm,
                      gate_gnss_pos=50.0, gate_gnss_vel=50.0, gate_baro=50.0, gate_mag=50.0)
        res = run(ep, data)
        frac = res["T"] % 1.0
        idx = np.flatnonzero((np.minimum(frac, 1.0 - frac) < 1e-6) & (res["T"] >= 1.0 - 1e-6))
        e = errors(res, data)[idx]
        # the error states' truth: the simulated Gauss-Markov error at the fix times (every
        # whole second is one), without the white part
        gt = data["gnss"]
        k = np.clip(np.searchsorted(gt[:, 0], res["T"][idx] - 1e-6), 0, gt.shape[0] - 1)
        ok = np.abs(gt[k, 0] - res["T"][idx]) < 1e-6
        eb = data["gm_err"][k] - res["x"][idx][:, 16:19]
        E = np.column_stack([e, eb])[ok]
        P = res["P"][idx][ok][:, :18, :18]  # the baro drift state (off) apart
        nees18.append(np.einsum("ni,ni->n", E, np.linalg.solve(P, E[..., None])[..., 0]))
        nees15.append(nees(res, data, idx))
        nis_state.append(res["nis"][0].mean())
        epw = pack_ekf(**MODEL, gate_gnss_pos=50.0, gate_gnss_vel=50.0, gate_baro=50.0,
                       gate_mag=50.0)
        dw = {**data, "gnss": data["gnss"].copy()}
        dw["gnss"][:, 8:11] = np.asarray(sd_gm) ** 2 * np.maximum(1.0, 2.0 * np.asarray(tau_gm) / 0.1)
        nis_white.append(run(epw, dw)["nis"][0].mean())
    n = min(len(a) for a in nees18)
    A = np.mean([a[:n] for a in nees18], axis=0)
    lo, hi = band(18, n_runs)
    inside = np.mean((A >= lo) & (A <= hi))
    A15 = np.mean([a[: len(nees15[0])] for a in nees15], axis=0)
    lo15, hi15 = band(15, n_runs)
    inside15 = np.mean((A15 >= lo15) & (A15 <= hi15))
    print(f"GNSS error states: NEES(18) mean {A.mean():.2f}, band [{lo:.2f}, {hi:.2f}], inside "
          f"{inside:.1%} of {n} s; NEES(15) mean {A15.mean():.2f}, band [{lo15:.2f}, "
          f"{hi15:.2f}], inside {inside15:.1%}; NIS gnss_pos {np.mean(nis_state):.3f} (dof 3); "
          f"as white noise {np.mean(nis_white):.3f}")
    assert inside >= 0.85 and inside15 >= 0.75 and abs(A15.mean() / 15.0 - 1.0) < 0.15
    assert abs(np.mean(nis_state) / 3.0 - 1.0) < 0.10
    assert np.mean(nis_white) < 0.5


# ---- 3. biases -------------------------------------------------------------------------------
def test_biases_converge_to_constant_biases():
    """Constant simulated biases (no random walk in the truth; the filter keeps its small
    random walk): after 60 s every run's 6-D bias error is inside the filter's own covariance
    (NEES of the bias block <= chi2(6) 99.9 % = 22.5, so a false alarm in the 10 runs has
    probability 1 %), every axis within 3 sigma in >= 95 % of the 60 run-axes, and the bias
    sigmas have shrunk: gyro to < 1/3, accelerometer to < 1/2 of the initial sigma."""
    ep = pack_ekf(**MODEL)
    sd0 = np.array([MODEL["init_gyro_bias_sd"]] * 3 + [MODEL["init_accel_bias_sd"]] * 3)
    worst, within, ratios, initial = 0.0, [], [], []
    for seed in range(10):
        data = synthesise(500 + seed, 60.0, bias_rw=False)
        res = run(ep, data)
        e = errors(res, data)[-1, 9:15]
        Pb = res["P"][-1][9:15, 9:15]
        sd = np.sqrt(np.diag(Pb))
        worst = max(worst, float(e @ np.linalg.solve(Pb, e)))
        within.extend(np.abs(e) <= 3.0 * sd)
        ratios.append(sd / sd0)
        initial.append(np.abs(data["bg"][0].tolist() + data["ba"][0].tolist()) / sd0)
    ratios = np.array(ratios)
    print(f"bias NEES max {worst:.2f}; within 3 sigma {np.mean(within):.1%}; "
          f"sigma ratio gyro {ratios[:, :3].max(0)} accel {ratios[:, 3:].max(0)}")
    assert worst <= chi2.ppf(0.999, 6)
    assert np.mean(within) >= 0.95
    assert np.all(ratios[:, :3] < 1.0 / 3.0)
    assert np.all(ratios[:, 3:] < 0.5)


# ---- 4. GNSS outage --------------------------------------------------------------------------
def test_gnss_outage_error_and_sigma_grow_together_and_recover():
    """GNSS lost from 20 s to 35 s (baro and mag go on), 20 runs: the horizontal position
    sigma grows (x3 at least by the end of the outage), the error grows with it (RMS over the
    runs x2 at least) and stays consistent (ensemble NEES of the 3-D position inside the
    99 % band chi2(3 N)/N at >= 90 % of the outage seconds); 5 s after the fix returns both are
    back within 1.5x of their values before the outage."""
    ep = pack_ekf(**MODEL)
    n = 20
    times = np.arange(10.0, 44.01, 1.0)  # the delayed horizon ends at 44.8 s
    E, S, NE_ = [], [], []
    for seed in range(n):
        data = synthesise(700 + seed, 45.0, outage=(20.0, 35.0))
        res = run(ep, data)
        idx = np.searchsorted(res["T"], times - 1e-6)
        e = errors(res, data)[idx, 0:3]
        P = res["P"][idx][:, 0:3, 0:3]
        E.append(np.hypot(e[:, 0], e[:, 1]))
        S.append(np.sqrt(P[:, 0, 0] + P[:, 1, 1]))
        NE_.append(np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0]))
    rms = np.sqrt(np.mean(np.square(E), 0))
    sig = np.sqrt(np.mean(np.square(S), 0))
    pos_nees = np.mean(NE_, 0)
    at = {t: int(np.flatnonzero(np.isclose(times, t))[0]) for t in (19.0, 35.0, 40.0)}
    rows = zip(times, rms, sig, strict=True)
    print("t, horizontal RMS error, sigma:", [(float(t), round(float(r), 3), round(float(s), 3))
                                               for t, r, s in rows])
    assert sig[at[35.0]] > 3.0 * sig[at[19.0]]
    assert rms[at[35.0]] > 2.0 * rms[at[19.0]]
    out = (times >= 21.0) & (times <= 35.0)
    lo, hi = band(3, n, 0.99)
    assert np.mean((pos_nees[out] >= lo) & (pos_nees[out] <= hi)) >= 0.9
    assert sig[at[40.0]] < 1.5 * sig[at[19.0]]
    assert rms[at[40.0]] < 1.5 * rms[at[19.0]] + 0.05


# ---- 5. latency ------------------------------------------------------------------------------
def test_latency_fused_at_validity_time_is_consistent_ignoring_it_is_not():
    """RTK-class GNSS (5 cm, 5 cm/s) with 150 ms latency, 20 runs of 30 s, gates wide open:
    fused at its time of validity the time-averaged NEES is inside the 99 % band of 15 dof
    (band chi2(15 N)/N for the N run averages); fused as if current (``use_validity_time =
    False``) the 1.57 m/s flight has moved 0.24 m (5 sigma) in the meantime, and the NEES is
    more than 3 times the band's upper end."""
    sd = np.array([0.05, 0.05, 0.05, 0.05, 0.05, 0.05])
    means = {}
    for tov in (True, False):
        ep = pack_ekf(**MODEL, use_validity_time=tov, gate_gnss_pos=1e3, gate_gnss_vel=1e3)
        vals = []
        for seed in range(20):
            data = synthesise(900 + seed, 30.0, gnss_latency=0.15, gnss_sd=sd)
            res = run(ep, data)
            idx = np.flatnonzero(res["T"] >= 5.0)[::50]
            vals.append(nees(res, data, idx).mean())
        means[tov] = float(np.mean(vals))
    lo, hi = band(15, 20, 0.99)
    print(f"NEES with latency: at validity time {means[True]:.2f}, as if current {means[False]:.2f}, "
          f"band [{lo:.2f}, {hi:.2f}]")
    assert lo <= means[True] <= hi
    assert means[False] > 3.0 * hi


# ---- 6. gating and health --------------------------------------------------------------------
def test_gross_outliers_rejected_counted_and_leave_no_trace():
    """A 30 m GNSS position, a 50 m baro and a 1.0 (2 x |field|) magnetometer outlier are each
    refused by the gate and counted; the run ends bit for bit where the same run with those three
    measurements replaced by NaN (refused as invalid, also counted) ends."""
    ep = pack_ekf(**MODEL)
    a = synthesise(42, 10.0)
    b = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in a.items()}
    a["gnss"][30, 2] += 30.0
    a["baro"][100, 1] += 50.0
    a["mag"][200, 1] += 1.0
    b["gnss"][30, 2] = np.nan
    b["baro"][100, 1] = np.nan
    b["mag"][200, 1] = np.nan
    ra, rb, rc = run(ep, a), run(ep, b), run(ep, synthesise(42, 10.0))
    ca, cb, cc = ekf_counters(ra["st"]), ekf_counters(rb["st"]), ekf_counters(rc["st"])
    for name in ("gnss_pos", "baro", "mag"):  # the clean run refuses a few mag vectors at 3 sigma
        assert ca[name]["rejected"] == cb[name]["rejected"] == cc[name]["rejected"] + 1, name
        assert ca[name]["fused"] == cc[name]["fused"] - 1, name
    assert ca["gnss_vel"]["rejected"] == 0 and ca["gnss_vel"]["fused"] == ca["gnss_pos"]["fused"] + 1
    assert np.array_equal(ra["x"], rb["x"]) and np.array_equal(ra["P"], rb["P"])
    assert ra["st"][L.ES_STATUS] == EKF_RUNNING


def _aligned(ep):
    st = new_ekf_state(ep)
    ekf_align(st, ep, np.array([0.0, 0.0, G]), FIELD, np.zeros(3), np.zeros(3), 0.0)
    return st


def test_forced_non_pd_covariance_sets_diverged_and_time():
    """P with a negative variance: the next prediction finds it (Cholesky), keeps the last good
    state, stops the filter with EKF_DIVERGED and the time; nothing afterwards changes the state
    and the output stays finite.  A NaN in P or a NaN IMU delta does the same."""
    ep = pack_ekf(**MODEL)
    dth, dv = np.zeros(3), np.array([0.0, 0.0, G * 0.01])
    for spoil in ("negative", "nan", "imu"):
        st = _aligned(ep)
        for _ in range(30):
            assert ekf_predict(st, ep, dth, dv, 0.01) == EKF_RUNNING
        if spoil == "negative":
            st[L.ES_P + 4 * (L.NE + 1)] = -1.0  # P[4, 4]
        elif spoil == "nan":
            st[L.ES_P + 20] = np.nan
        x_before = st[L.ES_X : L.ES_X + L.NX].copy()
        bad = np.array([np.nan, 0.0, 0.0]) if spoil == "imu" else dth
        assert ekf_predict(st, ep, bad, dv, 0.01) == EKF_DIVERGED
        assert st[L.ES_STATUS] == EKF_DIVERGED
        # found by the prediction that reaches the spoilt P (at 0.31 s), or at once for the IMU
        assert st[L.ES_T_DIVERGED] == pytest.approx(0.30 if spoil == "imu" else 0.31)
        frozen = st.copy()
        assert ekf_predict(st, ep, dth, dv, 0.01) == EKF_DIVERGED
        assert ekf_push_gnss(st, ep, 0.3, np.zeros(3), np.zeros(3), np.ones(3), np.ones(3)) == 3
        assert ekf_fuse_gnss(st, ep, np.zeros(3), np.zeros(3), np.ones(3), np.ones(3)) == -1
        assert np.array_equal(st, frozen, equal_nan=True)
        assert np.array_equal(st[L.ES_X : L.ES_X + L.NX], x_before)
        out = np.zeros(EO_SIZE)
        ekf_output(st, ep, out)
        assert out[ekf_mod.EO_STATUS] == EKF_DIVERGED
        assert np.all(np.isfinite(out[: ekf_mod.EO_SD_POS]))
    st = _aligned(ep)  # through the accumulator as well
    assert not ekf_step_imu(st, ep, np.array([0.0, np.inf, 0.0]), dv, 1e-3)
    assert st[L.ES_STATUS] == EKF_DIVERGED and st[L.ES_T_DIVERGED] == 0.0
    ekf_output(st, ep, out)
    assert np.all(np.isfinite(out[: ekf_mod.EO_SD_POS]))


def test_alignment_from_rest_samples():
    """Roll and pitch from the mean specific force, yaw from the tilt-compensated field: exact
    (1e-12) without noise at phi = 0.3, theta = -0.2, psi = 2.5; with 200 samples of BMI088-class
    noise at 1 kHz (accel sd 0.054 m/s^2, mag 0.01) within 2 mrad tilt / 20 mrad yaw (5 sigma of
    the mean: accel 0.054 / sqrt(200) / g = 0.4 mrad, mag 0.01 / sqrt(200) / 0.2 = 3.5 mrad);
    P0 and the status as stated."""
    ep = pack_ekf(**MODEL)
    rot = Rotation.from_euler("ZYX", [2.5, -0.2, 0.3])
    f = rot.inv().apply([0.0, 0.0, G])
    m = rot.inv().apply(FIELD)
    st = new_ekf_state(ep)
    assert ekf_predict(st, ep, np.zeros(3), np.zeros(3), 0.01) == 0  # unaligned: nothing
    ekf_align(st, ep, f, m, np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.0, 0.0]), 5.0)
    out = np.zeros(EO_SIZE)
    ekf_output(st, ep, out)
    np.testing.assert_allclose(out[6:9], [0.3, -0.2, 2.5], atol=1e-12)
    np.testing.assert_allclose(out[0:6], [1, 2, 3, 0.1, 0, 0], atol=0)
    np.testing.assert_allclose(out[ekf_mod.EO_SD_POS : ekf_mod.EO_SD_POS + 3], 0.5)
    np.testing.assert_allclose(out[ekf_mod.EO_SD_BA : ekf_mod.EO_SD_BA + 3], 0.05)
    Pth = st[L.ES_P : L.ES_P + L.NE * L.NE].reshape(L.NE, L.NE)[6:9, 6:9]
    Rm = rot.as_matrix()
    np.testing.assert_allclose(Rm @ Pth @ Rm.T, np.diag([0.02**2, 0.02**2, 0.05**2]), atol=1e-15)
    assert st[L.ES_STATUS] == EKF_RUNNING and out[ekf_mod.EO_T] == 5.0
    rng = np.random.default_rng(3)
    fs = f + rng.normal(0.0, MODEL["accel_noise_density"] * math.sqrt(1000.0), (200, 3))
    ms = m + rng.normal(0.0, 0.01, (200, 3))
    ekf_align(st, ep, fs.mean(0), ms.mean(0), np.zeros(3), np.zeros(3), 0.0)
    ekf_output(st, ep, out)
    err = (Rotation.from_euler("ZYX", out[[8, 7, 6]]).inv() * rot).as_rotvec()
    assert np.all(np.abs(err[:2]) < 2e-3) and abs(err[2]) < 2e-2
    with pytest.raises(ValueError, match="accel_mean"):
        ekf_align(st, ep, np.zeros(3), m, np.zeros(3), np.zeros(3), 0.0)


def test_push_late_queued_and_buffer_overflow():
    """Measurements older than the horizon are dropped and counted late; a full ring drops its
    oldest entry (counted); a measurement at the delayed horizon is fused at once."""
    ep = pack_ekf(**MODEL, meas_buffer=2)
    st = _aligned(ep)
    dth, dv = np.zeros(3), np.array([0.0, 0.0, G * 0.01])
    assert ekf_push_baro(st, ep, -0.1, 0.0) == 2
    assert ekf_push_baro(st, ep, 0.0, 0.0) == 1
    for _ in range(50):
        ekf_predict(st, ep, dth, dv, 0.01)
    assert st[L.ES_T] == pytest.approx(0.3) and st[L.ES_TNOW] == pytest.approx(0.5)
    for t in (0.35, 0.36, 0.37):
        assert ekf_push_baro(st, ep, t, 0.0) == 0
    c = ekf_counters(st)["baro"]
    assert (c["late"], c["dropped"], c["fused"]) == (1, 1, 1)
    for _ in range(7):
        ekf_predict(st, ep, dth, dv, 0.01)
    assert ekf_counters(st)["baro"]["fused"] == 3



@pytest.mark.slow
def test_baro_drift_state_is_consistent_with_a_gauss_markov_drift():
    """A barometer that drifts as a Gauss-Markov process (sigma 0.5 m, tau 60 s) on top of its
    0.3 m white noise, 20 runs of 40 s: with the drift carried as a state
    (``baro_drift_sd`` / ``_tau_s``) and each reading fused with its white variance, the
    ensemble NEES of the 16 states (15 INS + drift) at each second is inside the 95 % band at
    >= 80 % of the seconds with its mean within 15 % of 16, and the baro's mean NIS within
    10 % of 1; fused as white noise with the equivalent variance (the ``"white"`` model of
    ``[estimator]``) the baro's mean NIS is below 0.1 (the baro all but ignored)."""
    sd_h, tau_h = 0.5, 60.0
    n_runs, dur = 20, 40.0
    nees16, nis_state, nis_white = [], [], []
    gates = dict(gate_gnss_pos=50.0, gate_gnss_vel=50.0, gate_baro=50.0, gate_mag=50.0)
    for seed in range(n_runs):
        data = synthesise(1500 + seed, dur, gnss_latency=0.15, baro_gm=(sd_h, tau_h))
        ep = pack_ekf(**MODEL, baro_drift_sd=sd_h, baro_drift_tau_s=tau_h, **gates)
        res = run(ep, data)
        frac = res["T"] % 1.0
        idx = np.flatnonzero((np.minimum(frac, 1.0 - frac) < 1e-6) & (res["T"] >= 1.0 - 1e-6))
        tb = data["baro"][:, 0]
        k = np.clip(np.searchsorted(tb, res["T"][idx] - 1e-6), 0, tb.size - 1)
        ok = np.abs(tb[k] - res["T"][idx]) < 1e-6
        eh = data["baro_drift"][k] - res["x"][idx][:, L.X_HB]
        E = np.column_stack([errors(res, data)[idx], eh])[ok]
        keep = [*range(15), L.E_HB]
        P = res["P"][idx][ok][:, keep][:, :, keep]
        nees16.append(np.einsum("ni,ni->n", E, np.linalg.solve(P, E[..., None])[..., 0]))
        nis_state.append(res["nis"][L.T_BARO].mean())
        f_white = max(1.0, 2.0 * tau_h / 0.04)
        epw = pack_ekf(**{**MODEL, "baro_sd": math.sqrt(MODEL["baro_sd"] ** 2 + sd_h**2 * f_white)},
                       **gates)
        nis_white.append(run(epw, data)["nis"][L.T_BARO].mean())
    n = min(len(a) for a in nees16)
    A = np.mean([a[:n] for a in nees16], axis=0)
    lo, hi = band(16, n_runs)
    inside = np.mean((A >= lo) & (A <= hi))
    print(f"baro drift state: NEES(16) mean {A.mean():.2f}, band [{lo:.2f}, {hi:.2f}], inside "
          f"{inside:.1%} of {n} s; NIS baro {np.mean(nis_state):.3f} (dof 1); as white noise "
          f"{np.mean(nis_white):.2e}")
    assert inside >= 0.80
    assert abs(A.mean() / 16.0 - 1.0) < 0.15
    assert abs(np.mean(nis_state) - 1.0) < 0.10
    assert np.mean(nis_white) < 0.1

@pytest.mark.parametrize("kw,match", [
    (dict(gyro_noise_density=-1e-4), "gyro_noise_density: got -0.0001"),
    (dict(accel_noise_density=float("nan")), "accel_noise_density: got nan"),
    (dict(accel_bias_rw=-1.0), "accel_bias_rw"),
    (dict(filter_rate_hz=0.0), "filter_rate_hz: got 0"),
    (dict(filter_rate_hz=-100.0), "filter_rate_hz"),
    (dict(gate_gnss_pos=0.0), "gate_gnss_pos: got 0"),
    (dict(gate_mag=-3.0), "gate_mag"),
    (dict(baro_sd=0.0), "baro_sd"),
    (dict(delay_horizon_s=-0.1), "delay_horizon_s"),
    (dict(mag_field=(0.0, 0.0, 0.0)), "mag_field: got"),
    (dict(mag_field=(1.0, 2.0)), "mag_field: got shape"),
    (dict(init_yaw_sd=0.0), "init_yaw_sd"),
    (dict(meas_buffer=0), "meas_buffer"),
    (dict(use_validity_time=1), "use_validity_time"),
    (dict(gravity=True), "gravity: got the boolean"),
    (dict(baro_drift_sd=-0.5), "baro_drift_sd: got -0.5"),
    (dict(baro_drift_sd=0.5, baro_drift_tau_s=float("nan")), "baro_drift_tau_s: got nan"),
    (dict(baro_drift_sd=0.5, baro_drift_init_sd=0.0), "baro_drift_init_sd: got 0"),
    (dict(baro_drift_init_sd=0.5), "baro_drift_init_sd: got 0.5 without baro_drift_sd"),
])
def test_pack_ekf_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        pack_ekf(**kw)


def test_pack_ekf_layout():
    ep = pack_ekf(filter_rate_hz=250.0, delay_horizon_s=0.15)
    assert ep[L.EP_DT] == 0.004 and ep[L.EP_N_DELAY] == 38 and ep[L.EP_NB] == 39
    st = new_ekf_state(ep)
    assert st.shape == (int(ep[L.EP_STATE_SIZE]),) and st[L.ES_STATUS] == 0
    assert ep[L.EP_OFF_IMU] == L.ES_FIXED
    assert ep[L.EP_STATE_SIZE] == L.ES_FIXED + 8 * 39 + 3 * 2 + 32 * (13 + 2 + 4)
