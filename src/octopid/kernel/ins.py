r"""Flying on the estimate: the sensor suite (IMU, GNSS, barometer, magnetometer) and the EKF
inside the control loop (issue 17).

Packed layout
-------------
``Bundle.ins`` (empty: off, the controller sees the truth or ``[sensors] kind = "state"``)
holds a header of offsets (``H_*``) followed by the packed parameters of the four sensors
(``world.imu.pack_imu``, ``world.gnss.pack_gnss``, ``world.baro.pack_baro``,
``world.mag.pack_mag``) and of the filter (``estimation.pack_ekf``).  ``Bundle.ins_st0`` is
the flight's mutable state at t = 0 (``Work.ins``): the four sensor states (started with
their seeded draws), the filter state already aligned (below), and the buffers ``B_*``.
A sensor that is absent has an empty parameter block (``H_LEN_*`` = 0) and is not sampled.

Per control step ``i`` (:func:`ins_step`, called by ``loop.run_steps`` before the control law)
---------------------------------------------------------------------------------------------
* ``i >= 1``: the IMU (its own period, every ``every`` steps) samples the true body rates and
  the specific force from the **mean** world acceleration over its period,
  ``a_w = (v_i - v_last) / T`` (the true velocity at this sample minus the one at the
  previous sample; ``v_last`` kept in ``B_VLAST``): the delta velocity ``f T`` then holds the
  true velocity change over the period (rotated with the attitude at the end of the period;
  the rotation within one 1 ms period is neglected, as is coning).  Each new sample goes to
  ``ekf_step_imu`` as the delta angle ``gyro T`` and delta velocity ``accel T`` over ``T``,
  so the filter's time after step ``i`` is ``i ts``.
* every step: GNSS (a new valid fix is pushed with its time of validity and the per-axis
  variances ``H_GNSS_VAR``), barometer and magnetometer (pushed with ``t = i ts`` when they
  take a sample).
* the controller's 12-state: ``ekf_output`` positions, velocities, ZYX Euler angles and body
  rates (the last gyro sample minus the estimated gyro bias) into ``s_meas``.

Returns the filter status (``EKF_DIVERGED``: the loop ends the flight with
``Status.ESTIMATOR_DIVERGED``; the filter keeps its last good state, so nothing is NaN).

Alignment (:func:`pack_ins`): at t = 0 from the true initial state, with
``ekf_align_yaw``: the accelerometer mean of a vehicle at rest or in hover, ``R0^T g e_z``
with the true initial attitude (roll and pitch then come out exact), the true yaw, position
and velocity; the initial covariance from ``[estimator]`` (``init_*_sd``).  This is the
"aligned on the ground before take-off" case; the sensors' biases are unknown to the filter.
With ``align_gnss`` the position is instead the GNSS fix of validity t = 0, ``p0 + b0`` (the
receiver's error state drawn at its start, ``world.gnss.GNSS_S_ERR``), as PX4's EKF2 takes its
origin from GNSS: the position variance is the receiver's ``sigma^2`` per axis and, with the
GNSS error states, the error state starts at 0 with variance ``sigma^2`` and a correlation of
-1 with the position error (``delta p = -b0``, ``delta b = b0``), plus the fix's white floor
``H_GNSS_VAR`` on the position so the covariance stays positive definite.  With the
barometer's drift as a filter state (``[estimator] baro_error_model = "state"``) the height
is aligned on the barometer instead, as EKF2 takes its height origin from it: ``z0 + o``
with ``o`` the baro's offset at t = 0 (``bias_m`` plus the drift drawn at its start, its
white noise left out, as the mean of readings at rest over an alignment would), the drift
state at 0 with its start variance ``s^2`` and a correlation of -1 with the height error
(``delta z = -o``, ``delta b_h = o``), ``s^2 + baro_sd^2`` on the height; the GNSS z error
state then starts uncorrelated with it.  Otherwise the first baro readings would pull the
height from the fix towards the baro within seconds (metres with single-frequency GNSS).

Layer: kernel.  Imports world (the sensors), estimation (the EKF).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..estimation import (
    EKF_DIVERGED,
    EO_SIZE,
    ekf_align_yaw,
    ekf_counters,
    ekf_push_baro,
    ekf_push_gnss,
    ekf_push_mag,
    ekf_step_imu,
    new_ekf_state,
)
from ..estimation.ekf import EO_SD_POS, EO_STATUS, ekf_output_sd, ekf_output_state
from ..estimation.layout import (
    C_FUSED,
    C_INNOV,
    C_NIS,
    C_REJECTED,
    E_GB,
    E_HB,
    E_P,
    EP_BARO_SD,
    EP_GB_ON,
    EP_HB_INIT_SD,
    EP_HB_ON,
    ES_COUNTERS,
    ES_P,
    ES_STATUS,
    ES_T_DIVERGED,
    N_TYPES,
    NC,
    NE,
    T_BARO,
    T_GNSS_POS,
    T_GNSS_VEL,
    T_MAG,
)
from ..jit import step_jit
from ..world.baro import BARO_BIAS, BARO_S_DRIFT, baro_sample, new_baro_state
from ..world.gnss import (
    GNSS_OUT_SIZE,
    GNSS_OUT_T_VALID,
    GNSS_S_ERR,
    GNSS_SIGMA,
    gnss_sample,
    new_gnss_state,
)
from ..world.imu import IMU_DT, IMU_G, imu_sample, new_imu_state
from ..world.mag import mag_sample, new_mag_state
from ..world.rng import STREAM_BARO, STREAM_GNSS, STREAM_IMU, STREAM_MAG

__all__ = ["pack_ins", "episode_ins", "ins_step", "ins_log_row", "ins_counters", "NEST", "EST_SD",
           "EST_INNOV", "EST_NIS", "EST_REJ", "EST_IMU", "EKF_DIVERGED"]

# ---- header of Bundle.ins ----------------------------------------------------------------
H_IMU = 0  # offset of the IMU parameters (pack_imu)
H_GNSS = 1
H_BARO = 2
H_MAG = 3
H_EKF = 4
H_LEN_IMU = 5  # their lengths (0: sensor absent)
H_LEN_GNSS = 6
H_LEN_BARO = 7
H_LEN_MAG = 8
H_LEN_EKF = 9
H_S_IMU = 10  # offsets of the states in Work.ins
H_S_GNSS = 11
H_S_BARO = 12
H_S_MAG = 13
H_S_EKF = 14
H_S_BUF = 15
H_GNSS_VAR = 16  # 6 variances pushed with each fix: position x y z, velocity x y z
H_ALIGN_GNSS = 22  # 1: the position aligned on the GNSS fix of validity t = 0 (pack_ins)
NH = 23

# ---- buffers (from Work.ins[H_S_BUF]) ------------------------------------------------------
B_IMU = 0  # 6 IMU output
B_GNSS = 6  # GNSS_OUT_SIZE fix output
B_BARO = B_GNSS + GNSS_OUT_SIZE  # 1
B_MAG = B_BARO + 1  # 3
B_VLAST = B_MAG + 3  # 3 true velocity at the last IMU sample
B_ACC = B_VLAST + 3  # 3 scratch: the mean world acceleration, then the delta angle
B_DV = B_ACC + 3  # 3 scratch: the delta velocity
B_EO = B_DV + 3  # EO_SIZE filter output
B_NUPD = B_EO + EO_SIZE  # N_TYPES updates (fused + refused) seen at the previous step
B_NEW = B_NUPD + N_TYPES  # N_TYPES 1 where an update of that type ran at this step
NB = B_NEW + N_TYPES

#: columns of the estimate log (``Result.estimate``, ``estimate_sd``, ``innovations``,
#: ``nis``, ``rejected``, ``imu``): the 12-state, the 1-sigma of position (3), velocity (3) and
#: the body-frame angle error (3) (``EO_SD_POS`` .. ``EO_SD_ATT`` + 3), the innovations of the
#: updates run at the step (GNSS position 3, GNSS velocity 3, baro 1, mag 3; NaN at a step
#: without one), their NIS per type (4; NaN likewise), the refused updates so far per type,
#: then the IMU's last sample (``B_IMU``: gyro rad/s, accelerometer specific force m/s^2,
#: body FLU; zero before the first sample at step 1)
EST_SD = 12
EST_INNOV = 21
EST_NIS = EST_INNOV + 10
EST_REJ = EST_NIS + N_TYPES
EST_IMU = EST_REJ + N_TYPES
NEST = EST_IMU + 6
#: (type, first innovation column, axes) of the innovation columns
INNOV_COLUMNS = ((T_GNSS_POS, 0, 3), (T_GNSS_VEL, 3, 3), (T_BARO, 6, 1), (T_MAG, 7, 3))


def pack_ins(*, x0, seed_of, rng_seed, imu, gnss, baro, mag, ekf, gnss_var, align_gnss=False):
    """``(ins, ins_st0)`` for the bundle.

    ``imu``, ``gnss``, ``baro``, ``mag`` are packed sensor parameters (or None: absent; the
    IMU is required), ``ekf`` the packed filter (``pack_ekf``), ``gnss_var`` the 6 variances
    pushed with each fix, ``seed_of(stream)`` the seed of a sensor's stream; each sensor's
    generator state, advanced past its start draws, is written to ``rng_seed[stream]``;
    ``align_gnss``: the position aligned on the GNSS fix of t = 0 (module docstring; needs
    ``gnss``).
    """
    if align_gnss and gnss is None:
        raise ValueError("align_gnss needs a GNSS receiver")
    blocks = [np.zeros(0) if p is None else np.asarray(p, dtype=float)
              for p in (imu, gnss, baro, mag, ekf)]
    head = np.zeros(NH)
    off = NH
    for k, p in enumerate(blocks):
        head[H_IMU + k] = off
        head[H_LEN_IMU + k] = p.shape[0]
        off += p.shape[0]
    head[H_GNSS_VAR:H_GNSS_VAR + 6] = gnss_var
    head[H_ALIGN_GNSS] = 1.0 if align_gnss else 0.0
    states = []
    for p, stream, new in ((blocks[0], STREAM_IMU, new_imu_state),
                           (blocks[1], STREAM_GNSS, new_gnss_state),
                           (blocks[2], STREAM_BARO, new_baro_state),
                           (blocks[3], STREAM_MAG, new_mag_state)):
        if p.shape[0]:
            st, rng = new(p, seed_of(stream), stream)
            rng_seed[stream] = rng
        else:
            st = np.zeros(0)
        states.append(st)
    states.append(_aligned(blocks[4], float(blocks[0][IMU_G]), x0,
                           _fix_error(head, blocks[1], states[1]),
                           _baro_offset(head, blocks[2], states[2], blocks[4])))
    buf = np.zeros(NB)
    buf[B_VLAST:B_VLAST + 3] = np.asarray(x0, dtype=float)[3:6]
    states.append(buf)
    s_off = 0
    for k, st in enumerate(states):
        head[H_S_IMU + k] = s_off
        s_off += st.shape[0]
    return np.concatenate([head, *blocks]), np.concatenate(states)


def _fix_error(head, pg, gnss_state):
    """``(b0, sigma, floor variance)`` of the GNSS fix the position is aligned on, or None
    (aligned on the true position)."""
    if head[H_ALIGN_GNSS] == 0.0:
        return None
    return (np.array(gnss_state[GNSS_S_ERR:GNSS_S_ERR + 3]), np.array(pg[GNSS_SIGMA:GNSS_SIGMA + 3]),
            np.array(head[H_GNSS_VAR:H_GNSS_VAR + 3]))


def _baro_offset(head, pb, baro_state, pe):
    """The barometer's offset at t = 0 (its reading minus the true height, white noise
    apart) when the position is aligned on the GNSS fix and the filter carries the baro's
    drift state (the height is then aligned on the baro: module docstring), else None."""
    if head[H_ALIGN_GNSS] == 0.0 or pb.shape[0] == 0 or pe[EP_HB_ON] == 0.0:
        return None
    return float(pb[BARO_BIAS] + baro_state[BARO_S_DRIFT])


def _aligned(pe, g, x0, fix=None, baro=None):
    """A filter state aligned at rest on the 12-state ``x0`` (module docstring); ``fix`` from
    :func:`_fix_error`: the position on the GNSS fix instead; ``baro`` from
    :func:`_baro_offset`: the height on the barometer."""
    x0 = np.asarray(x0, dtype=float)
    est = new_ekf_state(pe)
    phi, theta = x0[6], x0[7]
    # at rest: f = R^T g e_z, the third row of R times g
    accel0 = g * np.array([-math.sin(theta), math.sin(phi) * math.cos(theta),
                           math.cos(phi) * math.cos(theta)])
    pos0 = x0[0:3].copy() if fix is None else x0[0:3] + fix[0]
    if baro is not None:
        pos0[2] = x0[2] + baro
    ekf_align_yaw(est, pe, accel0, float(x0[8]), pos0, x0[3:6].copy(), 0.0)
    if fix is not None:
        _, sigma, floor = fix
        P = est[ES_P:ES_P + NE * NE].reshape((NE, NE))  # a view: written into est
        gb = pe[EP_GB_ON] != 0.0
        for i in range(3):
            var = sigma[i] * sigma[i]
            if gb:
                P[E_GB + i, E_GB + i] = var
            if i == 2 and baro is not None:  # the height on the baro (module docstring)
                s2 = pe[EP_HB_INIT_SD] ** 2
                P[E_P + 2, E_P + 2] = s2 + pe[EP_BARO_SD] ** 2
                P[E_P + 2, E_HB] = P[E_HB, E_P + 2] = -s2
                continue
            P[E_P + i, E_P + i] = var + floor[i]
            if gb:
                P[E_P + i, E_GB + i] = P[E_GB + i, E_P + i] = -var
    return est


def episode_ins(insp, ins_st0, x0, rng_states, seed=None) -> np.ndarray:
    """``Work.ins`` at t = 0 of a flight that starts at ``x0`` (the gym's episodes): the filter
    aligned on ``x0`` and, with ``seed``, every sensor restarted from its stream seeded by
    ``seed`` (each generator state written to ``rng_states[stream]``, as :func:`pack_ins`);
    ``seed=None`` keeps the bundle's sensor states."""
    p = np.asarray(insp, dtype=float)
    st = np.array(ins_st0, dtype=float)
    if seed is not None:
        for k, (stream, new) in enumerate(((STREAM_IMU, new_imu_state), (STREAM_GNSS, new_gnss_state),
                                           (STREAM_BARO, new_baro_state), (STREAM_MAG, new_mag_state))):
            n = int(p[H_LEN_IMU + k])
            if n:
                sub, rng = new(p[int(p[H_IMU + k]):int(p[H_IMU + k]) + n], seed, stream)
                o = int(p[H_S_IMU + k])
                st[o:o + sub.shape[0]] = sub
                rng_states[stream] = rng
    pe = p[int(p[H_EKF]):int(p[H_EKF]) + int(p[H_LEN_EKF])]
    pi = p[int(p[H_IMU]):int(p[H_IMU]) + int(p[H_LEN_IMU])]
    pg = p[int(p[H_GNSS]):int(p[H_GNSS]) + int(p[H_LEN_GNSS])]
    sg = st[int(p[H_S_GNSS]):int(p[H_S_BARO])]
    pb = p[int(p[H_BARO]):int(p[H_BARO]) + int(p[H_LEN_BARO])]
    sbaro = st[int(p[H_S_BARO]):int(p[H_S_MAG])]
    st[int(p[H_S_EKF]):int(p[H_S_BUF])] = _aligned(pe, float(pi[IMU_G]), x0, _fix_error(p, pg, sg),
                                                   _baro_offset(p, pb, sbaro, pe))
    buf = np.zeros(NB)
    buf[B_VLAST:B_VLAST + 3] = np.asarray(x0, dtype=float)[3:6]
    st[int(p[H_S_BUF]):] = buf
    return st


@step_jit
def ins_step(i, ts, insp, ins, rng, s, s_meas):
    """Sample the suite at control step ``i``, run the filter, write the controller's 12-state
    into ``s_meas``; returns the filter status (module docstring).  ``rng`` is the flight's
    generator table (rows ``STREAM_IMU`` .. ``STREAM_MAG``)."""
    pi = insp[int(insp[H_IMU]):int(insp[H_IMU]) + int(insp[H_LEN_IMU])]
    pe = insp[int(insp[H_EKF]):int(insp[H_EKF]) + int(insp[H_LEN_EKF])]
    sb = int(insp[H_S_BUF])
    se = int(insp[H_S_EKF])
    est = ins[se:sb]
    buf = ins[sb:]
    t = i * ts
    changed = i == 0  # the covariance changed since the last output (its 1-sigma then too)
    if i > 0:
        s_imu = ins[int(insp[H_S_IMU]):int(insp[H_S_GNSS])]
        out = buf[B_IMU:B_IMU + 6]
        dt = pi[IMU_DT]
        vl = buf[B_VLAST:B_VLAST + 3]
        acc = buf[B_ACC:B_ACC + 3]
        dv = buf[B_DV:B_DV + 3]
        for j in range(3):
            acc[j] = (s[3 + j] - vl[j]) / dt
        if imu_sample(pi, s_imu, rng[STREAM_IMU], i, s, acc, out) == 1:
            for j in range(3):
                vl[j] = s[3 + j]
                acc[j] = out[j] * dt
                dv[j] = out[3 + j] * dt
            if ekf_step_imu(est, pe, acc, dv, dt):
                changed = True
    if insp[H_LEN_GNSS] > 0:
        pg = insp[int(insp[H_GNSS]):int(insp[H_GNSS]) + int(insp[H_LEN_GNSS])]
        g = buf[B_GNSS:B_GNSS + GNSS_OUT_SIZE]
        if gnss_sample(pg, ins[int(insp[H_S_GNSS]):int(insp[H_S_BARO])], rng[STREAM_GNSS], i, s,
                       g) == 1:
            v = insp[H_GNSS_VAR:H_GNSS_VAR + 6]
            ekf_push_gnss(est, pe, g[GNSS_OUT_T_VALID], g[0:3], g[3:6], v[0:3], v[3:6])
    if insp[H_LEN_BARO] > 0:
        pb = insp[int(insp[H_BARO]):int(insp[H_BARO]) + int(insp[H_LEN_BARO])]
        h = buf[B_BARO:B_BARO + 1]
        if baro_sample(pb, ins[int(insp[H_S_BARO]):int(insp[H_S_MAG])], rng[STREAM_BARO], i, s,
                       h) == 1:
            ekf_push_baro(est, pe, t, h[0])
    if insp[H_LEN_MAG] > 0:
        pm = insp[int(insp[H_MAG]):int(insp[H_MAG]) + int(insp[H_LEN_MAG])]
        m = buf[B_MAG:B_MAG + 3]
        if mag_sample(pm, ins[int(insp[H_S_MAG]):se], rng[STREAM_MAG], i, s, m) == 1:
            ekf_push_mag(est, pe, t, m)
    for k in range(N_TYPES):  # which update types ran at this step (for the log)
        c = ES_COUNTERS + NC * k
        n = est[c + C_FUSED] + est[c + C_REJECTED]
        if n != buf[B_NUPD + k]:
            buf[B_NEW + k] = 1.0
            changed = True
        else:
            buf[B_NEW + k] = 0.0
        buf[B_NUPD + k] = n
    eo = buf[B_EO:B_EO + EO_SIZE]
    ekf_output_state(est, pe, eo)
    if changed:
        ekf_output_sd(est, eo)
    for j in range(12):
        s_meas[j] = eo[j]
    return int(eo[EO_STATUS])


def ins_counters(insp, ins) -> dict:
    """The filter's counters per update type (``estimation.ekf_counters``), its status and the
    time a divergence was found (None), from the packed suite and a flight's ``Work.ins``."""
    p = np.asarray(insp)
    st = np.asarray(ins)[int(p[H_S_EKF]):int(p[H_S_BUF])]
    t_div = float(st[ES_T_DIVERGED])
    return {"updates": ekf_counters(st), "status": ("unaligned", "running", "diverged")[int(st[ES_STATUS])],
            "diverged_at_s": None if math.isnan(t_div) else t_div}


@njit(cache=True, error_model="numpy", inline="always")
def ins_log_row(ins, insp, row):
    """The estimate (12-state), its 1-sigma (position, velocity, angle), the innovations and NIS
    of the updates of this step, the refused counts and the IMU's last sample (gyro,
    accelerometer) into ``row`` (NEST, layout above)."""
    sb = int(insp[H_S_BUF])
    se = int(insp[H_S_EKF])
    eo = ins[sb + B_EO:]
    for j in range(12):
        row[j] = eo[j]
    for j in range(9):
        row[EST_SD + j] = eo[EO_SD_POS + j]  # EO_SD_POS, EO_SD_VEL, EO_SD_ATT follow each other
    for k in range(N_TYPES):
        c = se + ES_COUNTERS + NC * k
        new = ins[sb + B_NEW + k] != 0.0
        typ, col, m = INNOV_COLUMNS[k]
        for j in range(m):
            row[EST_INNOV + col + j] = ins[c + C_INNOV + j] if new else math.nan
        row[EST_NIS + typ] = ins[c + C_NIS] if new else math.nan
        row[EST_REJ + typ] = ins[c + C_REJECTED]
    for j in range(6):
        row[EST_IMU + j] = ins[sb + B_IMU + j]
