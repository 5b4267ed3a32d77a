r"""Measurement fusion of the error-state EKF: GNSS position and velocity, barometric height,
magnetometer field vector; the measurement buffers of the delayed horizon.

Each measurement is a group of scalar rows fused one after the other (Solà eqs. (272)-(287)
per row, :func:`core.scalar_update`; for the linear GNSS and baro rows with their diagonal
noise this gives the joint update's mean and covariance up to the second-order reset terms,
and the sum of the scalar NIS is the joint NIS ``nu^T S^-1 nu``).  Before any row is fused the
whole group is gated on the prior: every axis must satisfy ``|nu_i| <= gate sqrt(S_i)``
(``S_i = h_i P h_i^T + r_i``; PX4 EKF2's innovation test ratio ``nu^2 / (gate^2 S) <= 1``, gate in
sigma), else the group is refused and counted.  After a group the state and covariance must be
finite with positive variances, else the state before the group is restored and the filter is
marked ``EKF_DIVERGED``; the full positive-definiteness test (a Cholesky factorisation) runs
every 10th prediction (``ekf.CHOLESKY_EVERY``), so a fusion that leaves P indefinite with
positive variances is caught within 10 filter periods.

Measurement models (rows of ``H`` on the error state, Solà eqs. (278)-(280)):

* GNSS position ``z = p + n`` (world frame), ``H = [I 0 0 0 0 0]``, per-axis variances given
  with each fix (the receiver's accuracy estimate, as PX4 uses it); with the Gauss-Markov error
  state on (``EP_GB_ON``) ``z = p + b_n + n``, ``H = [I 0 0 0 0 I]``, and ``n`` is only the
  white part of the error;
* GNSS velocity ``z = v + n``, ``H = [0 I 0 0 0]``;
* barometer ``z = p_z + n``, ``H = e_z`` on dp, variance ``baro_sd^2``; with the drift state
  on (``EP_HB_ON``) ``z = p_z + b_h + n``, ``H = e_z`` on dp and 1 on db_h, and ``n`` is the
  white part of the reading only;
* magnetometer, 3-D field fusion ``z = R(q)^T m_w + n`` (body frame) with the known earth field
  ``m_w``: from ``R_true = R Exp(dtheta)``, ``R_true^T m_w = (I - [dtheta]x) R^T m_w``, so
  ``H = [0 0 [R^T m_w]x 0 0]``.  Chosen over heading fusion because it is the exact model of a
  vector sensor with white noise (a yaw computed from the field after tilt compensation with
  the estimated tilt carries the tilt error into the "measurement", correlated with the
  state, which the filter would ignore); the price: the field must be known (a declination or
  inclination error tilts the estimate) and hard-iron bias must be calibrated out (no
  magnetometer bias states).

Delayed horizon (PX4 EKF2): the filter state lives at ``ES_T``, ``N_DELAY`` filter periods
behind the newest IMU delta.  A measurement pushed with its time of validity ``t`` is

* dropped and counted ``late`` if ``t < ES_T - dt / 2`` (older than the horizon),
* fused at once if ``|t - ES_T| <= dt / 2``,
* otherwise queued in its ring and fused by :func:`fuse_due` right after the prediction that
  brings ``ES_T`` to within ``dt / 2`` of ``t`` (so at most half a filter period off; exact
  when the sensor times are multiples of the filter period).  A full ring drops its oldest
  entry (counted ``dropped``).
"""

from __future__ import annotations

import math

from numba import njit

from ..jit import step_jit
from .core import innovation_variance, quat_to_rot, scalar_update
from .layout import (
    BARO_SLOT,
    C_DROPPED,
    C_FUSED,
    C_INNOV,
    C_INNOV_VAR,
    C_LATE,
    C_NIS,
    C_NIS_SUM,
    C_REJECTED,
    C_TEST,
    E_GB,
    E_HB,
    E_P,
    E_TH,
    E_V,
    EKF_DIVERGED,
    EKF_RUNNING,
    EP_BARO_SD,
    EP_DT,
    EP_GATE,
    EP_GB_ON,
    EP_HB_ON,
    EP_MAG_FIELD,
    EP_MAG_SD,
    EP_NMEAS,
    EP_OFF_BARO,
    EP_OFF_GNSS,
    EP_OFF_MAG,
    EP_PD_EPS,
    EP_USE_TOV,
    ES_COUNTERS,
    ES_DIRTY,
    ES_P,
    ES_SCR,
    ES_STATUS,
    ES_T,
    ES_T_DIVERGED,
    ES_TNOW,
    ES_WORK,
    ES_X,
    ES_XBACK,
    GNSS_SLOT,
    MAG_SLOT,
    NC,
    NE,
    NX,
    RING_COUNT,
    RING_DATA,
    RING_HEAD,
    SCR_DX,
    SCR_H,
    SCR_RF,
    SCR_RV,
    SCR_U,
    SCR_V,
    SCR_Z,
    T_BARO,
    T_GNSS_POS,
    T_GNSS_VEL,
    T_MAG,
    X_GB,
    X_HB,
    X_P,
    X_Q,
    X_V,
)

#: return codes of the ``ekf_push_*`` functions
PUSH_QUEUED = 0
PUSH_PROCESSED = 1  # fused or refused at once (its time is the delayed horizon)
PUSH_LATE = 2
PUSH_IGNORED = 3  # the filter is not running (unaligned or diverged)

#: return codes of the ``ekf_fuse_*`` functions
FUSE_REJECTED = 0
FUSE_OK = 1
FUSE_NOT_RUNNING = -1


@step_jit
def mark_diverged(state):
    """Set ``EKF_DIVERGED`` and the time it was found (first time only)."""
    if state[ES_STATUS] != EKF_DIVERGED:
        state[ES_STATUS] = EKF_DIVERGED
        state[ES_T_DIVERGED] = state[ES_TNOW]


@step_jit
def _row(x, params, kind, i, h, R):
    """Row ``h`` of H and the predicted value of axis ``i`` of a measurement of type ``kind``."""
    for k in range(NE):
        h[k] = 0.0
    if kind == T_GNSS_POS:
        h[E_P + i] = 1.0
        if params[EP_GB_ON] != 0.0:  # the fix reads p + b_n (the Gauss-Markov error state)
            h[E_GB + i] = 1.0
            return x[X_P + i] + x[X_GB + i]
        return x[X_P + i]
    if kind == T_GNSS_VEL:
        h[E_V + i] = 1.0
        return x[X_V + i]
    if kind == T_BARO:
        h[E_P + 2] = 1.0
        if params[EP_HB_ON] != 0.0:  # the reading is p_z + b_h (the Gauss-Markov drift state)
            h[E_HB] = 1.0
            return x[X_P + 2] + x[X_HB]
        return x[X_P + 2]
    # magnetometer: m = R^T m_w, H_theta = [m]x
    quat_to_rot(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], R)
    f0, f1, f2 = params[EP_MAG_FIELD], params[EP_MAG_FIELD + 1], params[EP_MAG_FIELD + 2]
    m0 = R[0, 0] * f0 + R[1, 0] * f1 + R[2, 0] * f2
    m1 = R[0, 1] * f0 + R[1, 1] * f1 + R[2, 1] * f2
    m2 = R[0, 2] * f0 + R[1, 2] * f1 + R[2, 2] * f2
    if i == 0:
        h[E_TH + 1] = -m2
        h[E_TH + 2] = m1
        return m0
    if i == 1:
        h[E_TH] = m2
        h[E_TH + 2] = -m0
        return m1
    h[E_TH] = -m1
    h[E_TH + 1] = m0
    return m2


@step_jit
def fuse_group(state, params, kind, z, rv, m):
    """Gate and fuse the ``m`` rows of one measurement of type ``kind`` (values ``z``,
    variances ``rv``) into the filter at its delayed horizon.  Returns ``FUSE_OK``,
    ``FUSE_REJECTED`` or ``FUSE_NOT_RUNNING``."""
    if state[ES_STATUS] != EKF_RUNNING:
        return FUSE_NOT_RUNNING
    c = ES_COUNTERS + NC * kind
    for i in range(m):
        if not (math.isfinite(z[i]) and rv[i] > 0.0 and math.isfinite(rv[i])):
            state[c + C_REJECTED] += 1.0
            return FUSE_REJECTED
    x = state[ES_X : ES_X + NX]
    P = state[ES_P : ES_P + NE * NE].reshape((NE, NE))
    Pb = state[ES_WORK + NE * NE : ES_WORK + 2 * NE * NE].reshape((NE, NE))
    h = state[ES_SCR + SCR_H : ES_SCR + SCR_H + NE]
    u = state[ES_SCR + SCR_U : ES_SCR + SCR_U + NE]
    dx = state[ES_SCR + SCR_DX : ES_SCR + SCR_DX + NE]
    R = state[ES_SCR + SCR_RF : ES_SCR + SCR_RF + 9].reshape((3, 3))
    gate = params[EP_GATE + kind]
    test = 0.0
    nis = 0.0
    for i in range(m):
        nu = z[i] - _row(x, params, kind, i, h, R)
        S = innovation_variance(P, h, rv[i])
        state[c + C_INNOV + i] = nu
        state[c + C_INNOV_VAR + i] = S
        if not (S > 0.0 and math.isfinite(S)):
            mark_diverged(state)
            return FUSE_NOT_RUNNING
        test = max(test, abs(nu) / (gate * math.sqrt(S)))
        nis += nu * nu / S
    state[c + C_TEST] = test
    if not test <= 1.0:
        state[c + C_REJECTED] += 1.0
        state[c + C_NIS] = nis
        return FUSE_REJECTED
    for k in range(NX):
        state[ES_XBACK + k] = x[k]
    for i in range(NE):  # plain copies: numpy's slice assignment needs the runtime (NRT)
        for j in range(NE):
            Pb[i, j] = P[i, j]
    nis = 0.0
    ok = True
    for i in range(m):
        nu = z[i] - _row(x, params, kind, i, h, R)
        S, n = scalar_update(x, P, h, nu, rv[i], u, dx)
        if not math.isfinite(n):
            ok = False
            break
        nis += n
    if ok:
        for k in range(NX):
            ok = ok and math.isfinite(x[k])
        for k in range(NE):  # O(n) check here; the full Cholesky runs after every prediction
            ok = ok and P[k, k] > params[EP_PD_EPS]
        for k in range(NE):
            for j in range(NE):
                ok = ok and math.isfinite(P[k, j])
    if not ok:
        for k in range(NX):
            x[k] = state[ES_XBACK + k]
        for i in range(NE):
            for j in range(NE):
                P[i, j] = Pb[i, j]
        mark_diverged(state)
        return FUSE_NOT_RUNNING
    state[c + C_FUSED] += 1.0
    state[ES_DIRTY] = 1.0
    state[c + C_NIS] = nis
    state[c + C_NIS_SUM] += nis
    return FUSE_OK


@njit(cache=True, error_model="numpy", inline="always")
def ekf_fuse_gnss(state, params, pos, vel, var_pos, var_vel):
    """Fuse a GNSS fix (world-frame position and velocity with per-axis variances) into the
    filter at its delayed horizon now, position first.  Returns the position result
    ``+ 2 *`` the velocity result (``FUSE_OK = 1`` each; -1 if not running)."""
    a = fuse_group(state, params, T_GNSS_POS, pos, var_pos, 3)
    if a == FUSE_NOT_RUNNING:
        return FUSE_NOT_RUNNING
    b = fuse_group(state, params, T_GNSS_VEL, vel, var_vel, 3)
    if b == FUSE_NOT_RUNNING:
        return FUSE_NOT_RUNNING
    return a + 2 * b


@njit(cache=True, error_model="numpy", inline="always")
def ekf_fuse_baro(state, params, height):
    """Fuse a barometric height (m, world z) into the filter at its delayed horizon now."""
    if state[ES_STATUS] != EKF_RUNNING:  # leave the state (scratch too) untouched
        return FUSE_NOT_RUNNING
    z = state[ES_SCR + SCR_Z : ES_SCR + SCR_Z + 1]
    z[0] = height
    r = state[ES_SCR + SCR_RV : ES_SCR + SCR_RV + 1]
    r[0] = params[EP_BARO_SD] ** 2
    return fuse_group(state, params, T_BARO, z, r, 1)


@njit(cache=True, error_model="numpy", inline="always")
def ekf_fuse_mag(state, params, field_body):
    """Fuse a magnetometer field vector (body frame) into the filter at its delayed horizon."""
    if state[ES_STATUS] != EKF_RUNNING:  # leave the state (scratch too) untouched
        return FUSE_NOT_RUNNING
    r = state[ES_SCR + SCR_RV : ES_SCR + SCR_RV + 3]
    v = params[EP_MAG_SD] ** 2
    for i in range(3):
        r[i] = v
    return fuse_group(state, params, T_MAG, field_body, r, 3)


@njit(cache=True, error_model="numpy", inline="always")
def _fuse_slot(state, params, kind, a, base):
    """Fuse the measurement stored at ``a[base:]`` (a slot without its time)."""
    if kind == T_GNSS_POS:  # a GNSS slot: pos, vel, var_pos, var_vel
        return ekf_fuse_gnss(state, params, a[base : base + 3], a[base + 3 : base + 6],
                             a[base + 6 : base + 9], a[base + 9 : base + 12])
    if kind == T_BARO:
        return ekf_fuse_baro(state, params, a[base])
    return ekf_fuse_mag(state, params, a[base : base + 3])


@njit(cache=True, error_model="numpy", inline="always")
def _push(state, params, kind, ring, slot, t_meas, vals, n):
    """Common logic of the ``ekf_push_*`` functions (module docstring)."""
    if state[ES_STATUS] != EKF_RUNNING:
        return PUSH_IGNORED
    t = t_meas if params[EP_USE_TOV] != 0.0 else state[ES_TNOW]
    half = 0.5 * params[EP_DT]
    if not math.isfinite(t) or t < state[ES_T] - half:
        c = ES_COUNTERS + NC * kind
        state[c + C_LATE] += 1.0
        return PUSH_LATE
    K = int(params[EP_NMEAS])
    head = int(state[ring + RING_HEAD])
    cnt = int(state[ring + RING_COUNT])
    if t <= state[ES_T] + half:
        _fuse_slot(state, params, kind, vals, 0)
        return PUSH_PROCESSED
    if cnt == K:
        head = (head + 1) % K
        cnt -= 1
        state[ES_COUNTERS + NC * kind + C_DROPPED] += 1.0
    w = ring + RING_DATA + slot * ((head + cnt) % K)
    state[w] = t
    for k in range(n):
        state[w + 1 + k] = vals[k]
    state[ring + RING_HEAD] = head
    state[ring + RING_COUNT] = cnt + 1
    return PUSH_QUEUED


@step_jit
def ekf_push_gnss(state, params, t_meas, pos, vel, var_pos, var_vel):
    """Hand a GNSS fix valid at ``t_meas`` to the filter (fused when the delayed horizon
    reaches it).  Returns a ``PUSH_*`` code."""
    if state[ES_STATUS] != EKF_RUNNING:
        return PUSH_IGNORED
    v = state[ES_SCR + SCR_V : ES_SCR + SCR_V + 12]
    for i in range(3):
        v[i] = pos[i]
        v[3 + i] = vel[i]
        v[6 + i] = var_pos[i]
        v[9 + i] = var_vel[i]
    return _push(state, params, T_GNSS_POS, int(params[EP_OFF_GNSS]), GNSS_SLOT, t_meas, v, 12)


@step_jit
def ekf_push_baro(state, params, t_meas, height):
    """Hand a barometric height valid at ``t_meas`` to the filter."""
    if state[ES_STATUS] != EKF_RUNNING:
        return PUSH_IGNORED
    v = state[ES_SCR + SCR_V : ES_SCR + SCR_V + 1]
    v[0] = height
    return _push(state, params, T_BARO, int(params[EP_OFF_BARO]), BARO_SLOT, t_meas, v, 1)


@step_jit
def ekf_push_mag(state, params, t_meas, field_body):
    """Hand a magnetometer field vector (body frame) valid at ``t_meas`` to the filter."""
    if state[ES_STATUS] != EKF_RUNNING:
        return PUSH_IGNORED
    v = state[ES_SCR + SCR_V : ES_SCR + SCR_V + 3]
    for i in range(3):
        v[i] = field_body[i]
    return _push(state, params, T_MAG, int(params[EP_OFF_MAG]), MAG_SLOT, t_meas, v, 3)


@njit(cache=True, error_model="numpy", inline="always")
def _drain(state, params, kind, ring, slot):
    K = int(params[EP_NMEAS])
    limit = state[ES_T] + 0.5 * params[EP_DT]
    while state[ring + RING_COUNT] > 0.0 and state[ES_STATUS] == EKF_RUNNING:
        head = int(state[ring + RING_HEAD])
        w = ring + RING_DATA + slot * head
        if state[w] > limit:
            break
        _fuse_slot(state, params, kind, state, w + 1)
        state[ring + RING_HEAD] = (head + 1) % K
        state[ring + RING_COUNT] -= 1.0


@step_jit
def fuse_due(state, params):
    """Fuse every queued measurement whose time has reached the delayed horizon: GNSS, then
    baro, then magnetometer, each in time order."""
    _drain(state, params, T_GNSS_POS, int(params[EP_OFF_GNSS]), GNSS_SLOT)
    _drain(state, params, T_BARO, int(params[EP_OFF_BARO]), BARO_SLOT)
    _drain(state, params, T_MAG, int(params[EP_OFF_MAG]), MAG_SLOT)
