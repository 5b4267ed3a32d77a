r"""Compiled building blocks of the error-state EKF (quaternions, prediction, scalar update).

Equation numbers are those of J. Solà, "Quaternion kinematics for the error-state Kalman
filter", arXiv:1711.02508 (2017), as we read them in that version (the ESKF chapters: Sec. 5.4
discrete-time error-state kinematics, Sec. 6 fusing observations: 6.1 update, 6.2 injection,
6.3 reset); the local (body-frame) angle error is used throughout
(``q_true = q (x) Exp(dtheta)``).

* Quaternions: Hamilton, ``[w, x, y, z]``, body -> world (Solà Sec. 1-2: product, the
  exponential and logarithmic maps, the rotation matrix of a unit quaternion).
* Nominal kinematics from IMU deltas (Solà eq. (260), written with the bias-corrected delta
  angle ``a = dtheta - b_g dt`` and delta velocity ``b = dvel - b_a dt`` instead of
  ``(w_m - w_b) dt`` and ``(a_m - a_b) dt``; gravity ``-g e_z``)::

      p <- p + v dt + 1/2 (R b - g dt e_z) dt
      v <- v + R b - g dt e_z
      q <- q (x) Exp(a)

  ``R = R(q)`` at the start of the step: the delta velocity of an IMU is the integral of the
  specific force expressed in the body frame at the start of the interval.
* Error-state transition ``F_x`` (Solà eq. (269), local angle error; our order dp, dv,
  dtheta, db_g, db_a)::

      dp   <- dp + dv dt
      dv   <- dv - R [b]x dtheta - R dt db_a
      dth  <- R(a)^T dtheta - dt db_g
      db   <- db
      dbn  <- a_n dbn      (GNSS position error, a Gauss-Markov state: a_n = exp(-dt / tau))

  and ``P <- F_x P F_x^T + F_i Q_i F_i^T`` (eq. (268)) with ``Q_i`` of eq. (271) written with
  noise densities: ``nd_a^2 dt`` on dv, ``nd_g^2 dt`` on dtheta, ``rw_g^2 dt`` and
  ``rw_a^2 dt`` on the biases (a density squared times dt is the variance of a sample
  ``sd^2 dt^2`` with ``sd = nd / sqrt(dt)``), and the exact discrete driving variance
  ``sigma^2 (1 - a_n^2)`` of the GNSS error state (with augmentation off: ``a_n = 1``, no
  noise, its block never touched).  ``F_x P F_x^T`` is formed block by block
  (``F_x`` is the identity plus five 3x3 blocks): about 1000 multiply-adds instead of 6750.
* Scalar update (eqs. (272)-(276)): ``u = P h^T``, ``S = h u + r``, ``K = u / S``,
  ``dx = K nu``, and the Joseph form ``P <- (I - K h) P (I - K h)^T + K r K^T`` (eq. (276)),
  evaluated as its exact expansion ``P - K u^T - u K^T + S K K^T`` (O(n^2), symmetric by
  construction) and symmetrised.
* Injection (eq. (282)): ``p += dp``, ``v += dv``, ``q <- q (x) Exp(dtheta)`` (normalised),
  ``b += db``, ``b_n += db_n``; reset (eqs. (284)-(287)): ``P <- G P G^T`` with ``G = I`` except the angle
  block ``I - [dtheta / 2]x``.
"""

from __future__ import annotations

import math

from numba import njit

from ..jit import step_jit, step_jit_inline
from .layout import (
    E_BA,
    E_BG,
    E_GB,
    E_HB,
    E_P,
    E_TH,
    E_V,
    EP_ACCEL_ND,
    EP_ACCEL_RW,
    EP_GB_ON,
    EP_GB_SD,
    EP_GB_TAU,
    EP_GYRO_ND,
    EP_GYRO_RW,
    EP_HB_ON,
    EP_HB_SD,
    EP_HB_TAU,
    NE,
    X_BA,
    X_BG,
    X_GB,
    X_HB,
    X_P,
    X_Q,
    X_V,
)


@step_jit_inline
def quat_mul(a0, a1, a2, a3, b0, b1, b2, b3):
    """Hamilton product ``a (x) b`` (Solà Sec. 1.2.2), as a 4-tuple."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@step_jit_inline
def quat_exp(v0, v1, v2):
    """``Exp(v)`` of a rotation vector (Solà Sec. 2.4, the capitalised exponential map), as a 4-tuple."""
    ang = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if ang < 1e-8:  # second-order series, exact to rounding at this size
        return (1.0 - ang * ang / 8.0, 0.5 * v0, 0.5 * v1, 0.5 * v2)
    s = math.sin(0.5 * ang) / ang
    return (math.cos(0.5 * ang), s * v0, s * v1, s * v2)


@step_jit_inline
def quat_log(q0, q1, q2, q3):
    """``Log(q)``: the rotation vector of a unit quaternion (Solà Sec. 2.4), as a 3-tuple."""
    if q0 < 0.0:
        q0, q1, q2, q3 = -q0, -q1, -q2, -q3
    n = math.sqrt(q1 * q1 + q2 * q2 + q3 * q3)
    if n < 1e-12:
        return (2.0 * q1, 2.0 * q2, 2.0 * q3)
    s = 2.0 * math.atan2(n, q0) / n
    return (s * q1, s * q2, s * q3)


@step_jit_inline
def quat_to_rot(q0, q1, q2, q3, R):
    """Rotation matrix of a unit quaternion into ``R`` (3x3; Solà Sec. 2.4)."""
    R[0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    R[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    R[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    R[1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    R[1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    R[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    R[2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    R[2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    R[2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3


@step_jit_inline
def euler_to_quat(phi, theta, psi):
    """Quaternion of ``R = Rz(psi) Ry(theta) Rx(phi)`` (the 12-state's ZYX angles)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr)


@step_jit_inline
def quat_to_euler(q0, q1, q2, q3):
    """ZYX angles ``(phi, theta, psi)`` of ``R(q) = Rz(psi) Ry(theta) Rx(phi)``."""
    r20 = 2.0 * (q1 * q3 - q0 * q2)
    r21 = 2.0 * (q2 * q3 + q0 * q1)
    r22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    r10 = 2.0 * (q1 * q2 + q0 * q3)
    r00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    return (math.atan2(r21, r22), -math.asin(min(1.0, max(-1.0, r20))), math.atan2(r10, r00))


@step_jit_inline
def nominal_step(x, dth0, dth1, dth2, dv0, dv1, dv2, dt, g, R):
    """Advance the nominal state ``x`` (NX) by one IMU delta (Solà eq. (260)); ``R`` is a 3x3
    scratch that receives ``R(q)`` at the start of the step.  Returns the bias-corrected delta
    angle and delta velocity ``(a0, a1, a2, b0, b1, b2)`` the covariance step needs."""
    a0 = dth0 - x[X_BG] * dt
    a1 = dth1 - x[X_BG + 1] * dt
    a2 = dth2 - x[X_BG + 2] * dt
    b0 = dv0 - x[X_BA] * dt
    b1 = dv1 - x[X_BA + 1] * dt
    b2 = dv2 - x[X_BA + 2] * dt
    quat_to_rot(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], R)
    for i in range(3):
        dvw = R[i, 0] * b0 + R[i, 1] * b1 + R[i, 2] * b2
        if i == 2:
            dvw -= g * dt
        x[X_P + i] += (x[X_V + i] + 0.5 * dvw) * dt
        x[X_V + i] += dvw
    e0, e1, e2, e3 = quat_exp(a0, a1, a2)
    q0, q1, q2, q3 = quat_mul(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], e0, e1, e2, e3)
    n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    x[X_Q] = q0 * n
    x[X_Q + 1] = q1 * n
    x[X_Q + 2] = q2 * n
    x[X_Q + 3] = q3 * n
    return a0, a1, a2, b0, b1, b2


@step_jit
def _f_left(M, out, dt, A, B, C, n0, n1, n2, nh):
    """``out = F_x M`` for NE x NE ``M`` with the blocks ``A = -R [b]x`` (dv, dtheta),
    ``B = -R dt`` (dv, db_a), ``C = R(a)^T`` (dtheta, dtheta); ``dt`` on (dp, dv) and ``-dt``
    on (dtheta, db_g); ``n0 .. n2`` on the GNSS error block, ``nh`` on the baro drift;
    identity elsewhere.

    Each row of ``out`` is a combination of whole rows of ``M``, so the loops run along the
    rows (contiguous) and LLVM vectorises them: 150 ns a call instead of 287 ns column by
    column, the same sums in the same order, bit for bit."""
    for i in range(3):
        for j in range(NE):
            out[E_P + i, j] = M[E_P + i, j] + dt * M[E_V + i, j]
        a0, a1, a2 = A[i, 0], A[i, 1], A[i, 2]
        b0, b1, b2 = B[i, 0], B[i, 1], B[i, 2]
        for j in range(NE):
            out[E_V + i, j] = (M[E_V + i, j] + a0 * M[E_TH, j] + a1 * M[E_TH + 1, j]
                               + a2 * M[E_TH + 2, j] + b0 * M[E_BA, j] + b1 * M[E_BA + 1, j]
                               + b2 * M[E_BA + 2, j])
        c0, c1, c2 = C[i, 0], C[i, 1], C[i, 2]
        for j in range(NE):
            out[E_TH + i, j] = (c0 * M[E_TH, j] + c1 * M[E_TH + 1, j] + c2 * M[E_TH + 2, j]
                                - dt * M[E_BG + i, j])
        for j in range(NE):
            out[E_BG + i, j] = M[E_BG + i, j]
            out[E_BA + i, j] = M[E_BA + i, j]
    for j in range(NE):
        out[E_GB, j] = n0 * M[E_GB, j]
        out[E_GB + 1, j] = n1 * M[E_GB + 1, j]
        out[E_GB + 2, j] = n2 * M[E_GB + 2, j]
        out[E_HB, j] = nh * M[E_HB, j]


@step_jit
def covariance_step(P, out, W, ABC, params, R, a0, a1, a2, b0, b1, b2, dt):
    """``out = F_x P F_x^T + Q`` (Solà eqs. (268)-(271)), symmetrised; ``W`` is a 15x15 scratch,
    ``ABC`` a 3x3x3 scratch for the blocks of ``F_x``, and ``R`` holds ``R(q)`` at the start of
    the step (from :func:`nominal_step`)."""
    A = ABC[0]
    B = ABC[1]
    C = ABC[2]
    # A = -R [b]x ; [b]x = [[0,-b2,b1],[b2,0,-b0],[-b1,b0,0]]
    for i in range(3):
        A[i, 0] = -(R[i, 1] * b2 - R[i, 2] * b1)
        A[i, 1] = -(-R[i, 0] * b2 + R[i, 2] * b0)
        A[i, 2] = -(R[i, 0] * b1 - R[i, 1] * b0)
        for k in range(3):
            B[i, k] = -R[i, k] * dt
    e0, e1, e2, e3 = quat_exp(a0, a1, a2)
    quat_to_rot(e0, e1, e2, e3, C)
    for i in range(3):  # C <- C^T
        for k in range(i + 1, 3):
            c = C[i, k]
            C[i, k] = C[k, i]
            C[k, i] = c
    n0, n1, n2 = gnss_error_decay(params, dt)
    nh = baro_drift_decay(params, dt)
    _f_left(P, out, dt, A, B, C, n0, n1, n2, nh)  # out = F P
    for i in range(NE):  # W = (F P)^T
        for j in range(NE):
            W[i, j] = out[j, i]
    _f_left(W, out, dt, A, B, C, n0, n1, n2, nh)  # out = F (F P)^T = F P F^T (P symmetric)
    qv = params[EP_ACCEL_ND] ** 2 * dt
    qt = params[EP_GYRO_ND] ** 2 * dt
    qbg = params[EP_GYRO_RW] ** 2 * dt
    qba = params[EP_ACCEL_RW] ** 2 * dt
    for i in range(3):
        out[E_V + i, E_V + i] += qv
        out[E_TH + i, E_TH + i] += qt
        out[E_BG + i, E_BG + i] += qbg
        out[E_BA + i, E_BA + i] += qba
    if params[EP_GB_ON] != 0.0:
        out[E_GB, E_GB] += params[EP_GB_SD] ** 2 * (1.0 - n0 * n0)
        out[E_GB + 1, E_GB + 1] += params[EP_GB_SD + 1] ** 2 * (1.0 - n1 * n1)
        out[E_GB + 2, E_GB + 2] += params[EP_GB_SD + 2] ** 2 * (1.0 - n2 * n2)
    if params[EP_HB_ON] != 0.0:
        out[E_HB, E_HB] += params[EP_HB_SD] ** 2 * (1.0 - nh * nh)
    symmetrise(out)


@step_jit_inline
def gm_decay(tau, dt):
    """``exp(-dt / tau)``, the step of a first-order Gauss-Markov state over ``dt`` (Gelb 1974
    Sec. 4.5); 0 for ``tau = 0``: white, re-drawn every step."""
    return math.exp(-dt / tau) if tau > 0.0 else 0.0


@step_jit_inline
def gnss_error_decay(params, dt):
    """``a_n = exp(-dt / tau)`` per axis of the GNSS error state (0 for tau = 0: white; 1 with
    the augmentation off), as a 3-tuple."""
    if params[EP_GB_ON] == 0.0:
        return 1.0, 1.0, 1.0
    return (gm_decay(params[EP_GB_TAU], dt), gm_decay(params[EP_GB_TAU + 1], dt),
            gm_decay(params[EP_GB_TAU + 2], dt))


@step_jit_inline
def baro_drift_decay(params, dt):
    """``a_h = exp(-dt / tau)`` of the barometer drift state (0 for tau = 0: white; 1 with the
    augmentation off)."""
    if params[EP_HB_ON] == 0.0:
        return 1.0
    return gm_decay(params[EP_HB_TAU], dt)


@step_jit_inline
def symmetrise(P):
    for i in range(NE):
        for j in range(i + 1, NE):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m


@step_jit_inline
def finite_positive_diagonal(P, eps):
    """True if every entry of ``P`` is finite and every variance ``> eps`` (the O(n^2) test
    run after every prediction; the Cholesky test :func:`positive_definite` every
    ``CHOLESKY_EVERY``-th)."""
    for i in range(NE):
        for j in range(NE):
            if not math.isfinite(P[i, j]):
                return False
        if not P[i, i] > eps:
            return False
    return True


@step_jit
def positive_definite(P, L, eps):
    """True if ``P`` is finite and its Cholesky factorisation (into the scratch ``L``) has
    every pivot ``> eps``."""
    for i in range(NE):
        for j in range(NE):
            if not math.isfinite(P[i, j]):
                return False
    for j in range(NE):
        s = P[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > eps:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, NE):
            t = P[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _row_support(h):
    """``(n, j1, j2)``: the non-zeros of a measurement row ``h`` (15) when there are at most two
    (the rows of :mod:`.fusion` have 1 or 2: position, velocity, height; position + GNSS error
    state; two angle entries of the magnetometer), else ``(n, -1, -1)``."""
    n = 0
    j1 = -1
    j2 = -1
    for j in range(NE):
        if h[j] != 0.0:
            n += 1
            if n == 1:
                j1 = j
            elif n == 2:
                j2 = j
    if n > 2:
        return n, -1, -1
    return n, j1, j2


@njit(cache=True, error_model="numpy", inline="always")
def _row_dot(P, i, h, n, j1, j2):
    """``P[i, :] h`` over the non-zeros of ``h`` (``_row_support``), in increasing column order
    from 0.0 (a zero term adds exactly 0, so this is the full sum to the bit)."""
    t = 0.0
    if n <= 2:
        if n >= 1:
            t += P[i, j1] * h[j1]
        if n == 2:
            t += P[i, j2] * h[j2]
        return t
    for j in range(NE):
        if h[j] != 0.0:
            t += P[i, j] * h[j]
    return t


@step_jit_inline
def innovation_variance(P, h, r):
    """``S = h P h^T + r`` for a row ``h`` (15)."""
    n, j1, j2 = _row_support(h)
    s = r
    for i in range(NE):
        if h[i] != 0.0:
            s += h[i] * _row_dot(P, i, h, n, j1, j2)
    return s


@step_jit
def scalar_update(x, P, h, nu, r, u, dx):
    """Fuse one scalar innovation ``nu`` with row ``h`` and variance ``r`` into the nominal
    state ``x`` and covariance ``P`` (Solà eqs. (272)-(287), module docstring); ``u`` and
    ``dx`` are 15-vectors of scratch.  Returns ``(S, nis)``; ``S <= 0`` or non-finite leaves
    ``x`` and ``P`` untouched and returns ``nis = nan``."""
    n, j1, j2 = _row_support(h)
    for i in range(NE):  # u = P h over the non-zeros of h (1 or 2: a zero term adds exactly 0)
        u[i] = _row_dot(P, i, h, n, j1, j2)
    S = r
    for i in range(NE):
        if h[i] != 0.0:
            S += h[i] * u[i]
    if not (S > 0.0 and math.isfinite(S)):
        return S, math.nan
    inv = 1.0 / S
    for i in range(NE):
        dx[i] = u[i] * inv  # the gain K = u / S (dx holds it until the update is in)
    # Joseph form (eq. (276)) as P - K u^T - u K^T + S K K^T: the upper triangle row by row
    # (it reads only the upper triangle), then mirrored
    for i in range(NE):
        ki = dx[i]
        ui = u[i]
        ski = S * ki
        for j in range(i, NE):
            kj = dx[j]
            P[i, j] = P[i, j] - ki * u[j] - ui * kj + ski * kj
    for i in range(NE):
        for j in range(i + 1, NE):
            P[j, i] = P[i, j]
    for i in range(NE):
        dx[i] = dx[i] * nu  # K nu: the error to inject
    inject_and_reset(x, P, dx)
    return S, nu * nu * inv


@step_jit
def inject_and_reset(x, P, dx):
    """Add the error ``dx`` (15) to the nominal state (Solà eq. (282)) and apply the reset
    Jacobian ``G`` (eqs. (284)-(287)) to ``P``, which must be exactly symmetric (as
    :func:`scalar_update` leaves it); it stays so."""
    for i in range(3):
        x[X_P + i] += dx[E_P + i]
        x[X_V + i] += dx[E_V + i]
        x[X_BG + i] += dx[E_BG + i]
        x[X_BA + i] += dx[E_BA + i]
        x[X_GB + i] += dx[E_GB + i]
    x[X_HB] += dx[E_HB]
    t0, t1, t2 = dx[E_TH], dx[E_TH + 1], dx[E_TH + 2]
    e0, e1, e2, e3 = quat_exp(t0, t1, t2)
    q0, q1, q2, q3 = quat_mul(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], e0, e1, e2, e3)
    n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    x[X_Q] = q0 * n
    x[X_Q + 1] = q1 * n
    x[X_Q + 2] = q2 * n
    x[X_Q + 3] = q3 * n
    # G_theta = I - [dtheta/2]x = [[1, h2, -h1], [-h2, 1, h0], [h1, -h0, 1]], h = dtheta / 2
    h0, h1, h2 = 0.5 * t0, 0.5 * t1, 0.5 * t2
    for j in range(NE):  # rows: P[th, :] <- G P[th, :]
        p0, p1, p2 = P[E_TH, j], P[E_TH + 1, j], P[E_TH + 2, j]
        P[E_TH, j] = p0 + h2 * p1 - h1 * p2
        P[E_TH + 1, j] = -h2 * p0 + p1 + h0 * p2
        P[E_TH + 2, j] = h1 * p0 - h0 * p1 + p2
    for i in range(NE):  # columns: P[:, th] <- P[:, th] G^T
        p0, p1, p2 = P[i, E_TH], P[i, E_TH + 1], P[i, E_TH + 2]
        P[i, E_TH] = p0 + h2 * p1 - h1 * p2
        P[i, E_TH + 1] = -h2 * p0 + p1 + h0 * p2
        P[i, E_TH + 2] = h1 * p0 - h0 * p1 + p2
    # P was symmetric: the entries outside the angle block came out of the same products in
    # the same order on both sides (exactly symmetric); only that 3x3 block needs it
    for i in range(3):
        for j in range(i + 1, 3):
            m = 0.5 * (P[E_TH + i, E_TH + j] + P[E_TH + j, E_TH + i])
            P[E_TH + i, E_TH + j] = m
            P[E_TH + j, E_TH + i] = m
