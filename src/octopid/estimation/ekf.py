r"""Error-state EKF for position, velocity, attitude and IMU biases (15 error states), with
optional Gauss-Markov states for the GNSS position error (3) and the barometer drift (1).

The filter of issue 17, after J. Solà, "Quaternion kinematics for the error-state Kalman
filter" (arXiv:1711.02508, 2017; equations in :mod:`.core` and :mod:`.fusion`) with the
practical choices of PX4's EKF2:

* **IMU in deltas.**  Each IMU sample is a delta angle and a delta velocity over its period
  (body frame).  :func:`ekf_accumulate_imu` sums them to the filter period: the rotations are
  composed exactly (``q_acc <- q_acc (x) Exp(dtheta_k)``), each delta velocity rotated into the
  frame at the start of the accumulation (``dv_acc += R(q_acc) dv_k``), no coning or sculling
  correction; it emits a filter-rate delta once the accumulated time is within half an IMU
  period of ``1 / filter_rate_hz`` (PX4 EKF2: 100 Hz, ``FILTER_UPDATE_PERIOD`` 10 ms).
* **Delayed horizon.**  :func:`ekf_predict` pushes the filter-rate delta into a ring buffer of
  ``N_DELAY + 1`` slots (``N_DELAY = ceil(delay_horizon_s * filter_rate_hz)``); once the ring
  holds more than ``N_DELAY``, the oldest delta predicts the filter state, which therefore
  lives ``N_DELAY`` filter periods behind now, and every queued measurement whose time of
  validity the horizon has reached is fused (:func:`.fusion.fuse_due`).  A measurement of
  latency up to the horizon is so fused against the state at its time of validity, in time
  order, with no re-propagation of the covariance.
* **Output predictor.**  After each filter step the nominal state is propagated from the
  delayed horizon to now with the buffered deltas (``ES_XNOW``); :func:`ekf_output` then adds
  the IMU samples accumulated since the last filter step, so the control loop gets an estimate
  of now at the IMU rate.  (PX4 runs a complementary filter that tracks the delayed solution;
  this simpler version re-propagates: ``N_DELAY`` nominal steps after a filter step that fused
  something, one otherwise, with the same result bit for bit; it does not smooth the
  corrections, so the output jumps by the correction's propagated effect at each fusion.)
  The standard deviations it reports are those of the delayed filter's covariance.
* **Gates and health.**  Innovation gates in sigma per update type, rejections counted; the
  covariance is checked for finiteness and positive variances after every prediction and
  every fused measurement, and for positive definiteness (Cholesky) every
  ``CHOLESKY_EVERY`` = 10 predictions (0.1 s at 100 Hz; the test costs as much as the
  prediction): on
  failure the last good state is kept, the filter stops (``EKF_DIVERGED``) and the time is
  stored (``ES_T_DIVERGED``); nothing it outputs is ever NaN.

Typical use in a loop (``params = pack_ekf(...)``, ``state = new_ekf_state(params)``)::

    ekf_align(state, params, accel_mean, mag_mean, pos0, vel0, t0)
    for each IMU sample:    ekf_step_imu(state, params, dtheta, dvel, dt)
    for each GNSS fix:      ekf_push_gnss(state, params, t_valid, pos, vel, var_pos, var_vel)
    for each baro / mag:    ekf_push_baro(state, params, t_valid, h) / ekf_push_mag(...)
    each control step:      ekf_output(state, params, out)   # out: EO_SIZE numbers
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import step_jit, step_jit_inline
from .core import (
    baro_drift_decay,
    covariance_step,
    euler_to_quat,
    finite_positive_diagonal,
    gnss_error_decay,
    nominal_step,
    positive_definite,
    quat_exp,
    quat_log,
    quat_mul,
    quat_to_euler,
    quat_to_rot,
)
from .fusion import fuse_due, mark_diverged
from .layout import (
    E_BA,
    E_BG,
    E_GB,
    E_HB,
    E_P,
    E_TH,
    E_V,
    EKF_RUNNING,
    EP_DT,
    EP_G,
    EP_GB_ON,
    EP_GB_SD,
    EP_HB_INIT_SD,
    EP_HB_ON,
    EP_INIT_SD,
    EP_MAG_FIELD,
    EP_N_DELAY,
    EP_NB,
    EP_OFF_IMU,
    EP_PD_EPS,
    EP_STATE_SIZE,
    ES_ACC_DT,
    ES_ACC_DV,
    ES_ACC_N,
    ES_ACC_Q,
    ES_DIRTY,
    ES_IMU_COUNT,
    ES_IMU_HEAD,
    ES_N_PREDICT,
    ES_P,
    ES_RATE,
    ES_SCR,
    ES_STATUS,
    ES_STEP,
    ES_T,
    ES_T_DIVERGED,
    ES_TNOW,
    ES_WORK,
    ES_X,
    ES_XBACK,
    ES_XNOW,
    IMU_SLOT,
    INIT_BA,
    INIT_BG,
    INIT_POS,
    INIT_TILT,
    INIT_VEL,
    INIT_YAW,
    NE,
    NX,
    SCR_ABC,
    SCR_R,
    SCR_RO,
    SCR_XO,
    X_BA,
    X_BG,
    X_GB,
    X_HB,
    X_P,
    X_Q,
    X_V,
)

#: predictions between two full positive-definiteness (Cholesky) tests of the covariance
CHOLESKY_EVERY = 10

# ---- output layout (ekf_output) ------------------------------------------------------------
EO_POS = 0  # 3 position, m (world)
EO_VEL = 3  # 3 velocity, m/s (world)
EO_EULER = 6  # 3 phi, theta, psi (ZYX), rad: EO_POS .. EO_RATES + 3 is the 12-state order
EO_RATES = 9  # 3 body rates p, q, r = last gyro sample - estimated gyro bias, rad/s
EO_QUAT = 12  # 4 attitude quaternion [w, x, y, z], body -> world
EO_SD_POS = 16  # 3 1-sigma of position
EO_SD_VEL = 19  # 3 1-sigma of velocity
EO_SD_ATT = 22  # 3 1-sigma of the body-frame angle error, rad
EO_SD_BG = 25  # 3 1-sigma of the gyro bias
EO_SD_BA = 28  # 3 1-sigma of the accelerometer bias
EO_BG = 31  # 3 gyro bias estimate, rad/s
EO_BA = 34  # 3 accelerometer bias estimate, m/s^2
EO_STATUS = 37  # EKF_UNALIGNED / EKF_RUNNING / EKF_DIVERGED
EO_T = 38  # time the output is valid at, s
EO_SIZE = 39


@step_jit_inline
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy")
def ekf_align_yaw(state, params, accel_mean, yaw0, pos0, vel0, t0):
    """Initialise the filter at rest: roll and pitch from the mean specific force
    ``accel_mean`` (body frame, m/s^2; at rest ``f = R^T g e_z``, so
    ``phi = atan2(f_y, f_z)``, ``theta = atan2(-f_x, sqrt(f_y^2 + f_z^2))``), yaw ``yaw0``,
    position ``pos0``, velocity ``vel0``, zero biases, time ``t0``; the covariance from the
    ``init_*_sd`` parameters (tilt and yaw as world-frame angles, turned into the body-frame
    angle error ``P_theta = R^T diag(tilt^2, tilt^2, yaw^2) R``).  Clears the buffers and the
    counters; the status becomes ``EKF_RUNNING``."""
    f0, f1, f2 = accel_mean[0], accel_mean[1], accel_mean[2]
    fn = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if not (math.isfinite(fn) and fn > 0.0):
        raise ValueError("ekf_align: accel_mean must be finite and non-zero")
    for i in range(3):
        if not (math.isfinite(pos0[i]) and math.isfinite(vel0[i])):
            raise ValueError("ekf_align: pos0 and vel0 must be finite")
    if not (math.isfinite(yaw0) and math.isfinite(t0)):
        raise ValueError("ekf_align: yaw and t0 must be finite")
    phi = math.atan2(f1, f2)
    theta = math.atan2(-f0, math.sqrt(f1 * f1 + f2 * f2))
    n = int(params[EP_STATE_SIZE])
    if state.shape[0] != n:
        raise ValueError("ekf_align: state has the wrong length for params (new_ekf_state)")
    state[:] = 0.0
    x = state[ES_X : ES_X + NX]
    for i in range(3):
        x[X_P + i] = pos0[i]
        x[X_V + i] = vel0[i]
    q0, q1, q2, q3 = euler_to_quat(phi, theta, _wrap(yaw0))
    x[X_Q] = q0
    x[X_Q + 1] = q1
    x[X_Q + 2] = q2
    x[X_Q + 3] = q3
    P = state[ES_P : ES_P + NE * NE].reshape((NE, NE))
    sd = params[EP_INIT_SD : EP_INIT_SD + 6]
    R = np.empty((3, 3))
    quat_to_rot(q0, q1, q2, q3, R)
    d = np.array([sd[INIT_TILT] ** 2, sd[INIT_TILT] ** 2, sd[INIT_YAW] ** 2])
    for i in range(3):
        # the GNSS error state starts stationary, N(0, sigma^2); off, a decoupled unit block
        gsd = params[EP_GB_SD + i]
        P[E_GB + i, E_GB + i] = gsd * gsd if params[EP_GB_ON] != 0.0 else 1.0
    # the barometer drift state likewise (its sd at alignment), else a decoupled unit entry
    P[E_HB, E_HB] = params[EP_HB_INIT_SD] ** 2 if params[EP_HB_ON] != 0.0 else 1.0
    for i in range(3):
        P[E_P + i, E_P + i] = sd[INIT_POS] ** 2
        P[E_V + i, E_V + i] = sd[INIT_VEL] ** 2
        P[E_BG + i, E_BG + i] = sd[INIT_BG] ** 2
        P[E_BA + i, E_BA + i] = sd[INIT_BA] ** 2
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R[k, i] * d[k] * R[k, j]
            P[E_TH + i, E_TH + j] = s
    state[ES_T] = t0
    state[ES_TNOW] = t0
    state[ES_T_DIVERGED] = math.nan
    state[ES_ACC_Q] = 1.0
    for k in range(NX):
        state[ES_XNOW + k] = x[k]
    state[ES_STATUS] = EKF_RUNNING


@step_jit_inline
def mag_yaw(params, phi, theta, field_body):
    """Yaw from a body-frame field vector after tilt compensation with ``phi``, ``theta``:
    ``h = Ry(theta) Rx(phi) m_b = Rz(psi)^T m_w``, so ``psi = angle(m_w) - angle(h)`` in the
    horizontal plane."""
    m0, m1, m2 = field_body[0], field_body[1], field_body[2]
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    # Rx(phi) m
    y1 = cph * m1 - sph * m2
    y2 = sph * m1 + cph * m2
    # Ry(theta) (m0, y1, y2)
    h0 = cth * m0 + sth * y2
    h1 = y1
    ref = math.atan2(params[EP_MAG_FIELD + 1], params[EP_MAG_FIELD])
    return _wrap(ref - math.atan2(h1, h0))


@njit(cache=True, error_model="numpy")
def ekf_align(state, params, accel_mean, mag_mean, pos0, vel0, t0):
    """:func:`ekf_align_yaw` with the yaw from the mean magnetometer vector (body frame) after
    tilt compensation with the roll and pitch from ``accel_mean``."""
    f0, f1, f2 = accel_mean[0], accel_mean[1], accel_mean[2]
    for i in range(3):
        if not math.isfinite(mag_mean[i]):
            raise ValueError("ekf_align: mag_mean must be finite")
    phi = math.atan2(f1, f2)
    theta = math.atan2(-f0, math.sqrt(f1 * f1 + f2 * f2))
    ekf_align_yaw(state, params, accel_mean, mag_yaw(params, phi, theta, mag_mean), pos0, vel0, t0)


@step_jit_inline
def _finite_imu(dtheta, dvel, dt):
    ok = math.isfinite(dt) and dt > 0.0
    for i in range(3):
        ok = ok and math.isfinite(dtheta[i]) and math.isfinite(dvel[i])
    return ok


@step_jit_inline
def ekf_accumulate_imu(state, params, dtheta, dvel, dt, out7):
    """Add one IMU sample (delta angle ``dtheta``, delta velocity ``dvel``, body frame, over
    ``dt`` s) to the accumulator.  Returns True when a filter period is complete, with
    ``out7 = [dtheta (3), dvel (3), dt]`` of the period (the accumulator is then empty).  A
    non-finite sample or ``dt <= 0`` is not accumulated and stops a running filter
    (``EKF_DIVERGED``): without its IMU the filter cannot go on."""
    if not _finite_imu(dtheta, dvel, dt):
        if state[ES_STATUS] == EKF_RUNNING:
            mark_diverged(state)
        return False
    for i in range(3):
        state[ES_RATE + i] = dtheta[i] / dt
    a0, a1, a2, a3 = state[ES_ACC_Q], state[ES_ACC_Q + 1], state[ES_ACC_Q + 2], state[ES_ACC_Q + 3]
    # dv_acc += R(q_acc) dvel, as v + 2 w (u x v) + 2 u x (u x v) with q_acc = (w, u)
    v0, v1, v2 = dvel[0], dvel[1], dvel[2]
    c0 = a2 * v2 - a3 * v1
    c1 = a3 * v0 - a1 * v2
    c2 = a1 * v1 - a2 * v0
    state[ES_ACC_DV] += v0 + 2.0 * (a0 * c0 + a2 * c2 - a3 * c1)
    state[ES_ACC_DV + 1] += v1 + 2.0 * (a0 * c1 + a3 * c0 - a1 * c2)
    state[ES_ACC_DV + 2] += v2 + 2.0 * (a0 * c2 + a1 * c1 - a2 * c0)
    e0, e1, e2, e3 = quat_exp(dtheta[0], dtheta[1], dtheta[2])
    q0, q1, q2, q3 = quat_mul(a0, a1, a2, a3, e0, e1, e2, e3)
    n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    state[ES_ACC_Q] = q0 * n
    state[ES_ACC_Q + 1] = q1 * n
    state[ES_ACC_Q + 2] = q2 * n
    state[ES_ACC_Q + 3] = q3 * n
    state[ES_ACC_DT] += dt
    state[ES_ACC_N] += 1.0
    if not state[ES_ACC_DT] > params[EP_DT] - 0.5 * dt:
        return False
    r0, r1, r2 = quat_log(state[ES_ACC_Q], state[ES_ACC_Q + 1], state[ES_ACC_Q + 2], state[ES_ACC_Q + 3])
    out7[0] = r0
    out7[1] = r1
    out7[2] = r2
    for i in range(3):
        out7[3 + i] = state[ES_ACC_DV + i]
        state[ES_ACC_DV + i] = 0.0
    out7[6] = state[ES_ACC_DT]
    state[ES_ACC_Q] = 1.0
    state[ES_ACC_Q + 1] = 0.0
    state[ES_ACC_Q + 2] = 0.0
    state[ES_ACC_Q + 3] = 0.0
    state[ES_ACC_DT] = 0.0
    state[ES_ACC_N] = 0.0
    return True


@step_jit
def _predict_delayed(state, params, s):
    """Predict the delayed filter with the IMU slot at ``state[s:]``; False if the result was
    not finite or not positive definite (the state is then left as it was)."""
    x = state[ES_X : ES_X + NX]
    P = state[ES_P : ES_P + NE * NE].reshape((NE, NE))
    W0 = state[ES_WORK : ES_WORK + NE * NE].reshape((NE, NE))
    W1 = state[ES_WORK + NE * NE : ES_WORK + 2 * NE * NE].reshape((NE, NE))
    for k in range(NX):
        state[ES_XBACK + k] = x[k]
    R = state[ES_SCR + SCR_R : ES_SCR + SCR_R + 9].reshape((3, 3))
    ABC = state[ES_SCR + SCR_ABC : ES_SCR + SCR_ABC + 27].reshape((3, 3, 3))
    dt = state[s + 6]
    a0, a1, a2, b0, b1, b2 = nominal_step(x, state[s], state[s + 1], state[s + 2], state[s + 3],
                                          state[s + 4], state[s + 5], dt, params[EP_G], R)
    covariance_step(P, W0, W1, ABC, params, R, a0, a1, a2, b0, b1, b2, dt)
    if params[EP_GB_ON] != 0.0:  # the mean of the Gauss-Markov GNSS error decays
        n0, n1, n2 = gnss_error_decay(params, dt)
        x[X_GB] *= n0
        x[X_GB + 1] *= n1
        x[X_GB + 2] *= n2
    if params[EP_HB_ON] != 0.0:  # and that of the barometer drift
        x[X_HB] *= baro_drift_decay(params, dt)
    ok = True
    for k in range(NX):
        ok = ok and math.isfinite(x[k])
    # finiteness and positive variances after every prediction; the full Cholesky test every
    # CHOLESKY_EVERY-th (it costs as much as the prediction): an indefinite P with positive
    # variances is found within CHOLESKY_EVERY filter periods
    if ok:
        ok = finite_positive_diagonal(W0, params[EP_PD_EPS])
    if ok and int(state[ES_N_PREDICT]) % CHOLESKY_EVERY == 0:
        ok = positive_definite(W0, W1, params[EP_PD_EPS])
    if not ok:
        for k in range(NX):
            x[k] = state[ES_XBACK + k]
        return False
    for i in range(NE):  # a plain copy: numpy's slice assignment needs the runtime (NRT)
        for j in range(NE):
            P[i, j] = W0[i, j]
    state[ES_T] = state[s + 7]
    state[ES_N_PREDICT] += 1.0
    return True


@step_jit
def ekf_predict(state, params, dtheta, dvel, dt):
    """One filter step with a filter-rate IMU delta (from :func:`ekf_accumulate_imu`): buffer it,
    predict the delayed filter with the oldest buffered delta once the horizon is full, fuse the
    measurements that became due, and bring the output predictor to now.  Returns the status
    (``EKF_RUNNING``; ``EKF_UNALIGNED`` and ``EKF_DIVERGED`` do nothing; a non-finite delta or
    ``dt <= 0`` sets ``EKF_DIVERGED``)."""
    if state[ES_STATUS] != EKF_RUNNING:
        return int(state[ES_STATUS])
    if not _finite_imu(dtheta, dvel, dt):
        mark_diverged(state)
        return int(state[ES_STATUS])
    nb = int(params[EP_NB])
    off = int(params[EP_OFF_IMU])
    head = int(state[ES_IMU_HEAD])
    cnt = int(state[ES_IMU_COUNT])
    w = off + IMU_SLOT * ((head + cnt) % nb)
    for i in range(3):
        state[w + i] = dtheta[i]
        state[w + 3 + i] = dvel[i]
    state[w + 6] = dt
    state[ES_TNOW] += dt
    state[w + 7] = state[ES_TNOW]
    cnt += 1
    if cnt > int(params[EP_N_DELAY]):
        if not _predict_delayed(state, params, off + IMU_SLOT * head):
            mark_diverged(state)  # the output predictor keeps the last good estimate
            return int(state[ES_STATUS])
        head = (head + 1) % nb
        cnt -= 1
    state[ES_IMU_HEAD] = head
    state[ES_IMU_COUNT] = cnt
    fuse_due(state, params)
    if state[ES_STATUS] != EKF_RUNNING:
        return int(state[ES_STATUS])
    # output predictor: the delayed nominal state brought to now with the buffered deltas.
    # Without a fusion since the last step this is the previous output advanced by the newest
    # delta (the same operations on the same numbers), so only then is the chain re-run.
    xn = state[ES_XNOW : ES_XNOW + NX]
    R = state[ES_SCR + SCR_R : ES_SCR + SCR_R + 9].reshape((3, 3))
    g = params[EP_G]
    first = cnt - 1
    if state[ES_DIRTY] != 0.0 or cnt == 0:
        for k in range(NX):
            xn[k] = state[ES_X + k]
        first = 0
        state[ES_DIRTY] = 0.0
    for j in range(first, cnt):
        s = off + IMU_SLOT * ((head + j) % nb)
        nominal_step(xn, state[s], state[s + 1], state[s + 2], state[s + 3], state[s + 4],
                     state[s + 5], state[s + 6], g, R)
    return int(state[ES_STATUS])


@step_jit
def ekf_step_imu(state, params, dtheta, dvel, dt):
    """:func:`ekf_accumulate_imu` and, when a filter period is complete, :func:`ekf_predict`.
    Returns True if a filter step ran."""
    st = state[ES_STEP : ES_STEP + 7]
    if not ekf_accumulate_imu(state, params, dtheta, dvel, dt, st):
        return False
    ekf_predict(state, params, st[0:3], st[3:6], st[6])
    return True


@step_jit_inline
def ekf_output(state, params, out):
    """The estimate of now into ``out`` (``EO_SIZE``, layout ``EO_*``): the output predictor's
    state advanced with the IMU samples accumulated since the last filter step; Euler angles
    ZYX; body rates = last gyro sample - estimated gyro bias; 1-sigma from the delayed filter's
    covariance; biases; status and time (:func:`ekf_output_state`, then :func:`ekf_output_sd`)."""
    ekf_output_state(state, params, out)
    ekf_output_sd(state, out)


@step_jit_inline
def ekf_output_sd(state, out):
    """The 1-sigma entries ``EO_SD_*`` of :func:`ekf_output` (they change only when the
    covariance does: after a filter step or a fusion)."""
    for i in range(3):
        out[EO_SD_POS + i] = math.sqrt(max(0.0, state[ES_P + (E_P + i) * (NE + 1)]))
        out[EO_SD_VEL + i] = math.sqrt(max(0.0, state[ES_P + (E_V + i) * (NE + 1)]))
        out[EO_SD_ATT + i] = math.sqrt(max(0.0, state[ES_P + (E_TH + i) * (NE + 1)]))
        out[EO_SD_BG + i] = math.sqrt(max(0.0, state[ES_P + (E_BG + i) * (NE + 1)]))
        out[EO_SD_BA + i] = math.sqrt(max(0.0, state[ES_P + (E_BA + i) * (NE + 1)]))


@step_jit_inline
def ekf_output_state(state, params, out):
    """:func:`ekf_output` without the 1-sigma entries (left as they are in ``out``)."""
    x = state[ES_SCR + SCR_XO : ES_SCR + SCR_XO + NX]  # scratch: no allocation per call
    for k in range(NX):
        x[k] = state[ES_XNOW + k]
    dt = state[ES_ACC_DT]
    if dt > 0.0 and state[ES_STATUS] == EKF_RUNNING:
        r0, r1, r2 = quat_log(state[ES_ACC_Q], state[ES_ACC_Q + 1], state[ES_ACC_Q + 2], state[ES_ACC_Q + 3])
        R = state[ES_SCR + SCR_RO : ES_SCR + SCR_RO + 9].reshape((3, 3))
        nominal_step(x, r0, r1, r2, state[ES_ACC_DV], state[ES_ACC_DV + 1], state[ES_ACC_DV + 2], dt,
                     params[EP_G], R)
    else:
        dt = 0.0
    for i in range(3):
        out[EO_POS + i] = x[X_P + i]
        out[EO_VEL + i] = x[X_V + i]
        out[EO_RATES + i] = state[ES_RATE + i] - x[X_BG + i]
        out[EO_BG + i] = x[X_BG + i]
        out[EO_BA + i] = x[X_BA + i]
    phi, theta, psi = quat_to_euler(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3])
    out[EO_EULER] = phi
    out[EO_EULER + 1] = theta
    out[EO_EULER + 2] = psi
    for i in range(4):
        out[EO_QUAT + i] = x[X_Q + i]
    out[EO_STATUS] = state[ES_STATUS]
    out[EO_T] = state[ES_TNOW] + dt
