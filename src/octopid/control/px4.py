"""PX4's multicopter cascade as one compiled control law (``px4_step``).

The algorithm of PX4-Autopilot, read from its sources (the ideas, not the code):

1. **position P** (``mc_pos_control/PositionControl/PositionControl.cpp``,
   ``PositionControl::_positionControl``): ``v_sp = v_ref + K_p (p_ref - p)``, the horizontal
   part limited to ``MPC_XY_VEL_MAX`` giving the position term priority over the feed-forward
   (``ControlMath::constrainXY``), the vertical part to ``MPC_Z_VEL_MAX_UP`` / ``_DN``;
2. **velocity PID** (``PositionControl::_velocityControl``): ``a_sp = a_ref + K_v (v_sp - v)
   + int - K_d dv/dt``, the D term on the low-pass filtered (``MPC_VELD_LP``) derivative of
   the *measured* velocity, the integral of ``K_i (v_sp - v)`` (an acceleration);
3. **thrust vector** (``PositionControl::_accelerationControl``, ``ControlMath::limitTilt``):
   the body z axis along ``(a_x, a_y, g)`` tilted at most ``MPC_TILTMAX_AIR``; the collective
   ``T = MPC_THR_HOVER (1 + a_z / g) / cos(tilt)``, at least ``MPC_THR_MIN``; then, as PX4
   does, the *vertical* thrust has priority: it is limited so that a margin
   ``min(|T_xy|, MPC_THR_XY_MARG)`` stays for the horizontal thrust within ``MPC_THR_MAX``,
   and the horizontal thrust takes what is left (``sqrt(T_max^2 - T_z^2)``).  Anti-windup:
   the vertical integrator stops while the vertical thrust is at a limit and the error pushes
   further; the horizontal one uses PX4's tracking anti-windup (gain ``2 / MPC_XY_VEL_P_ACC``
   on the acceleration lost to the limits, applied only when the limited acceleration is
   smaller than the demand; Rundqwist 1990); ``|int_z| <= g``;
4. **attitude setpoint** (``ControlMath::thrustToAttitude`` / ``bodyzToAttitude``): body z
   along the thrust, body x from the yaw setpoint, ``b_1 = y_C x b_3`` with
   ``y_C = (-sin psi_d, cos psi_d, 0)``, as a quaternion;
5. **attitude P** (``mc_att_control/AttitudeControl/AttitudeControl.cpp``,
   ``AttitudeControl::update``; Brescianini, Hehn and D'Andrea, "Nonlinear quadrocopter
   attitude control", ETH Zurich tech. report 2013): the *reduced* attitude first, the
   shortest rotation taking the body z axis to the desired one, then the yaw part of the full
   setpoint mixed in with the weight ``MC_YAW_WEIGHT``; the error quaternion ``q_e = q^-1
   q_d`` gives ``2 Im(q_e)`` (``2 sin(alpha/2)`` times the axis), times the gains
   ``(MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT)`` (``setProportionalGain``), each
   rate limited to ``MC_*RATE_MAX``;
6. **rate PID** (``lib/rate_control/rate_control.cpp``, ``RateControl::update`` and
   ``updateIntegral``): ``u = P e + int - D dOmega/dt + FF Omega_sp`` with ``e = Omega_sp -
   Omega``, the D term on the (``IMU_DGYRO_CUTOFF`` low-pass filtered) derivative of the
   measured rate, so a setpoint step gives no D kick; the integral of ``I e`` grows at the
   rate ``i_factor I e`` with ``i_factor = max(0, 1 - (e / 400 deg/s)^2)``, bounded by
   ``MC_*_INT_LIM``, and frozen in the direction of a saturated output.

The packed parameters and state are laid out in ``control.layout`` (``PX4_*``, ``PX4_S_*``),
like every controller kind's.

Units and scaling (``control.px4_params``): the thrust is normalised (``F_T = |T| F_max``)
and the torque too (``tau = u tau_max``, ``u`` clipped to [-1, 1], as PX4's allocator
clips); the rate gains are scaled by ``A_ref / A`` so the rate loop's gain matches PX4's
defaults on the x500.  The final wrench is also clipped to the scenario's Table-4 limits
``lim`` like every controller kind does (``Sat.THRUST``, ``Sat.MOMENT``; a limited tilt
sets ``Sat.TILT_REF``).

Rates: PX4 runs the rate loop at the gyro rate (typically 400 Hz - 1 kHz), the attitude
loop with it and the position loop at the estimator rate (50 - 100 Hz).  Here every stage
runs once per control step ``ts``.  PX4's hover-thrust estimator, jerk-limited trajectory
generator, yaw-rate feed-forward (the reference has no yaw rate), airmode and the land
detector are not modelled.

Frames.  PX4 works in NED (world) and FRD (body); octopid in a z-up world and FLU body
(``dynamics.py``).  With octopid's world taken as (north, west, up) the two are related by the
rotation of pi about x, ``T = diag(1, -1, -1)``, for the world and the body alike: octopid's
``(x, y, z) = (x_N, -y_E, -z_D)``, velocities and accelerations alike; ZYX Euler ``phi =
phi_PX4``, ``theta = -theta_PX4`` (pitch nose down positive here), ``psi = -psi_PX4``; rates
``(p, q, r) = (p, -q, -r)_PX4``; torques likewise; quaternions ``(w, x, -y, -z)_PX4``; PX4's
``T_z < 0`` (thrust up in NED) is ``T_z > 0`` here, ascent velocity ``-v_D = v_z``.  ``T`` is
a proper rotation, so cross products, the reduced attitude and the quaternion errors keep
their form and every per-axis gain keeps its value; the law below is written directly in
octopid's frames with these substitutions.
"""

from __future__ import annotations

import math

from numba import njit

from ..jit import step_jit_inline
from .layout import (
    L_THRUST_MAX,
    L_THRUST_MIN,
    L_U_PHI_MAX,
    L_U_PHI_MIN,
    L_U_PSI_MAX,
    L_U_PSI_MIN,
    L_U_THETA_MAX,
    L_U_THETA_MIN,
    NPX4,
    NPX4_ST,
    PX4_ATT_P,
    PX4_DGYRO_LP_HZ,
    PX4_F_MAX,
    PX4_POS_P,
    PX4_RATE_D,
    PX4_RATE_FF,
    PX4_RATE_I,
    PX4_RATE_ILIM,
    PX4_RATE_MAX,
    PX4_RATE_P,
    PX4_S_ANG_ACC,
    PX4_S_N,
    PX4_S_RATE_INT,
    PX4_S_RATE_PREV,
    PX4_S_VEL_DOT,
    PX4_S_VEL_INT,
    PX4_S_VEL_PREV,
    PX4_TAU_MAX,
    PX4_THR_HOVER,
    PX4_THR_MAX,
    PX4_THR_MIN,
    PX4_THR_XY_MARG,
    PX4_TILT_MAX,
    PX4_VEL_D,
    PX4_VEL_DN_MAX,
    PX4_VEL_I,
    PX4_VEL_P,
    PX4_VEL_UP_MAX,
    PX4_VEL_XY_MAX,
    PX4_VELD_LP_HZ,
    PX4_YAW_W,
    R_AX,
    R_AY,
    R_AZ,
    R_PSI,
    R_VX,
    R_VY,
    R_VZ,
    R_X,
    R_Y,
    R_Z,
)
from .saturate import SAT_MOMENT, SAT_THRUST_CMD, SAT_TILT_REF, sat

__all__ = ["px4_step", "attitude_rate_setpoint", "rate_control", "position_control",
           "acceleration_control", "euler_to_quat", "NPX4", "NPX4_ST"]


_I_FACTOR_RATE = math.radians(400.0)  # RateControl::updateIntegral's i_factor scale


@njit(cache=True, error_model="numpy", inline="always")
def _alpha(cutoff_hz, ts):
    """First-order low-pass coefficient (PX4's AlphaFilter): 1 (no filter) for cutoff <= 0."""
    if cutoff_hz <= 0.0:
        return 1.0
    return ts / (ts + 1.0 / (2.0 * math.pi * cutoff_hz))


@njit(cache=True, error_model="numpy", inline="always")
def _constrain_xy(ax, ay, bx, by, vmax):
    """``a + b`` limited to ``|.| <= vmax``, keeping ``a`` first (ControlMath::constrainXY)."""
    sx = ax + bx
    sy = ay + by
    if sx * sx + sy * sy <= vmax * vmax:
        return sx, sy
    na = math.sqrt(ax * ax + ay * ay)
    if na >= vmax:
        return ax / na * vmax, ay / na * vmax
    nb = math.sqrt(bx * bx + by * by)
    if math.hypot(bx - ax, by - ay) < 1e-3 or nb < 1e-12:
        if na < 1e-12:
            return 0.0, 0.0
        return ax / na * vmax, ay / na * vmax
    if na < 1e-3:
        return bx / nb * vmax, by / nb * vmax
    ux = bx / nb
    uy = by / nb
    m = ux * ax + uy * ay
    c = na * na - vmax * vmax
    k = -m + math.sqrt(m * m - c)
    return ax + ux * k, ay + uy * k


@step_jit_inline
def position_control(s, ref, ctrl):
    """Stage 1, ``_positionControl``: the velocity setpoint (m/s, world z up)."""
    pvx = ctrl[PX4_POS_P] * (ref[R_X] - s[0])
    pvy = ctrl[PX4_POS_P + 1] * (ref[R_Y] - s[1])
    pvz = ctrl[PX4_POS_P + 2] * (ref[R_Z] - s[2])
    vx, vy = _constrain_xy(pvx, pvy, ref[R_VX], ref[R_VY], ctrl[PX4_VEL_XY_MAX])
    vz, _ = sat(pvz + ref[R_VZ], -ctrl[PX4_VEL_DN_MAX], ctrl[PX4_VEL_UP_MAX])
    return vx, vy, vz


@step_jit_inline
def acceleration_control(ax, ay, az, ctrl, g):
    """Stage 3a, ``_accelerationControl`` + ``limitTilt``: the normalised thrust vector.

    Returns ``(T_x, T_y, T_z, |T| before the thrust limits, tilt limited, T_min reached)``.
    """
    n = math.sqrt(ax * ax + ay * ay + g * g)
    bx = ax / n
    by = ay / n
    bz = g / n
    tilted = False
    ang = math.acos(min(max(bz, -1.0), 1.0))
    if ang > ctrl[PX4_TILT_MAX]:
        tilted = True
        rh = math.sqrt(bx * bx + by * by)
        if rh < 1e-7:  # parallel: PX4 picks x
            rx, ry = 1.0, 0.0
        else:
            rx, ry = bx / rh, by / rh
        ang = ctrl[PX4_TILT_MAX]
        bx = math.sin(ang) * rx
        by = math.sin(ang) * ry
        bz = math.cos(ang)
    t = ctrl[PX4_THR_HOVER] * (1.0 + az / g) / bz
    at_min = False
    if t < ctrl[PX4_THR_MIN]:
        t = ctrl[PX4_THR_MIN]
        at_min = True
    return bx * t, by * t, bz * t, t, tilted, at_min


@step_jit_inline
def _thrust_limits(tx, ty, tz, ctrl):
    """Stage 3b, vertical priority with a horizontal margin (``_velocityControl``)."""
    tmax = ctrl[PX4_THR_MAX]
    nxy = math.sqrt(tx * tx + ty * ty)
    keep = min(nxy, ctrl[PX4_THR_XY_MARG])
    tz_max = math.sqrt(max(tmax * tmax - keep * keep, 0.0))
    clipped = False
    if tz > tz_max:
        tz = tz_max
        clipped = True
    rest = tmax * tmax - tz * tz
    txy_max = math.sqrt(rest) if rest > 0.0 else 0.0
    if nxy > txy_max:
        clipped = True
        if nxy > 0.0:
            tx = tx / nxy * txy_max
            ty = ty / nxy * txy_max
    return tx, ty, tz, clipped


@njit(cache=True, error_model="numpy", inline="always")
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@step_jit_inline
def euler_to_quat(phi, theta, psi):
    """ZYX Euler angles -> the body-to-world quaternion ``(w, x, y, z)`` of Rz Ry Rx."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr)


@step_jit_inline
def _dcm_to_quat(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """Rotation matrix -> unit quaternion (w, x, y, z), w >= 0 (Shepperd's method)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        k = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * k, (r21 - r12) / k, (r02 - r20) / k, (r10 - r01) / k)
    elif r00 > r11 and r00 > r22:
        k = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / k, 0.25 * k, (r01 + r10) / k, (r02 + r20) / k)
    elif r11 > r22:
        k = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / k, (r01 + r10) / k, 0.25 * k, (r12 + r21) / k)
    else:
        k = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / k, (r02 + r20) / k, (r12 + r21) / k, 0.25 * k)
    if q[0] < 0.0:
        return -q[0], -q[1], -q[2], -q[3]
    return q


@step_jit_inline
def thrust_to_attitude(tx, ty, tz, yaw):
    """Stage 4, ``bodyzToAttitude``: the attitude setpoint quaternion and its ZYX roll, pitch."""
    n2 = tx * tx + ty * ty + tz * tz
    if n2 < 1e-12:
        tx, ty, tz, n2 = 0.0, 0.0, 1.0, 1.0
    n = math.sqrt(n2)
    b3x, b3y, b3z = tx / n, ty / n, tz / n
    ycx, ycy = -math.sin(yaw), math.cos(yaw)
    # b_1 = y_C x b_3
    b1x = ycy * b3z
    b1y = -ycx * b3z
    b1z = ycx * b3y - ycy * b3x
    if b3z < 0.0:
        b1x, b1y, b1z = -b1x, -b1y, -b1z
    if abs(b3z) < 1e-6:
        b1x, b1y, b1z = 0.0, 0.0, -1.0
    m = math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
    b1x, b1y, b1z = b1x / m, b1y / m, b1z / m
    b2x = b3y * b1z - b3z * b1y
    b2y = b3z * b1x - b3x * b1z
    b2z = b3x * b1y - b3y * b1x
    q = _dcm_to_quat(b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z)
    return q, math.atan2(b2z, b3z), -math.asin(min(max(b1z, -1.0), 1.0))


@step_jit_inline
def attitude_rate_setpoint(q, qd, ctrl):
    """Stage 5, ``AttitudeControl::update``: the body-rate setpoint (rad/s, FLU) for the
    attitude ``q`` and setpoint ``qd`` (unit quaternions ``(w, x, y, z)``, body to world)."""
    w, x, y, z = q
    dw, dx, dy, dz = qd
    # body z axes in the world (third columns of the rotation matrices)
    ezx = 2.0 * (x * z + w * y)
    ezy = 2.0 * (y * z - w * x)
    ezz = w * w - x * x - y * y + z * z
    edx = 2.0 * (dx * dz + dw * dy)
    edy = 2.0 * (dy * dz - dw * dx)
    edz = dw * dw - dx * dx - dy * dy + dz * dz
    # shortest rotation taking e_z to e_z_d (world frame): (1 + e.e_d, e x e_d), normalised
    rw = 1.0 + ezx * edx + ezy * edy + ezz * edz
    rx = ezy * edz - ezz * edy
    ry = ezz * edx - ezx * edz
    rz = ezx * edy - ezy * edx
    rn = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    if rn < 1e-9 or abs(rx / rn) > 1.0 - 1e-5 or abs(ry / rn) > 1.0 - 1e-5:
        # thrust axes opposite: the full attitude error (PX4's corner case)
        redw, redx, redy, redz = dw, dx, dy, dz
    else:
        redw, redx, redy, redz = _qmul(rw / rn, rx / rn, ry / rn, rz / rn, w, x, y, z)
    # the yaw left between the reduced and the full setpoint, weighted
    mw, mx, my, mz = _qmul(redw, -redx, -redy, -redz, dw, dx, dy, dz)
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw = min(max(mw, -1.0), 1.0)
    mz = min(max(mz, -1.0), 1.0)
    yw = ctrl[PX4_YAW_W]
    dw, dx, dy, dz = _qmul(redw, redx, redy, redz, math.cos(yw * math.acos(mw)), 0.0, 0.0,
                           math.sin(yw * math.asin(mz)))
    # q_e = q^-1 q_d; attitude error 2 Im(q_e) (canonical: w >= 0)
    ew, ex, ey, ez = _qmul(w, -x, -y, -z, dw, dx, dy, dz)
    if ew < 0.0:
        ex, ey, ez = -ex, -ey, -ez
    out = (2.0 * ex * ctrl[PX4_ATT_P], 2.0 * ey * ctrl[PX4_ATT_P + 1], 2.0 * ez * ctrl[PX4_ATT_P + 2])
    r0, _ = sat(out[0], -ctrl[PX4_RATE_MAX], ctrl[PX4_RATE_MAX])
    r1, _ = sat(out[1], -ctrl[PX4_RATE_MAX + 1], ctrl[PX4_RATE_MAX + 1])
    r2, _ = sat(out[2], -ctrl[PX4_RATE_MAX + 2], ctrl[PX4_RATE_MAX + 2])
    return r0, r1, r2


@step_jit_inline
def rate_control(j, rate, rate_sp, ang_acc, ctrl, cst, ts):
    """Stage 6, ``RateControl::update`` for body axis ``j``: the normalised torque.

    Returns ``(u before the [-1, 1] clip, u clipped)``; updates ``cst[PX4_S_RATE_INT + j]``.
    """
    e = rate_sp - rate
    i = cst[PX4_S_RATE_INT + j]
    u = ctrl[PX4_RATE_P + j] * e + i - ctrl[PX4_RATE_D + j] * ang_acc + ctrl[PX4_RATE_FF + j] * rate_sp
    uc, clipped = sat(u, -1.0, 1.0)
    # updateIntegral: no further windup into a saturated output, i_factor, limit
    if clipped and u > 0.0:
        e = min(e, 0.0)
    elif clipped and u < 0.0:
        e = max(e, 0.0)
    f = e / _I_FACTOR_RATE
    f = max(0.0, 1.0 - f * f)
    lim = ctrl[PX4_RATE_ILIM + j]
    i, _ = sat(i + f * ctrl[PX4_RATE_I + j] * e * ts, -lim, lim)
    cst[PX4_S_RATE_INT + j] = i
    return u, uc


@step_jit_inline
def px4_step(s, ref, ctrl, cst, lim, g, ts, u_out, gamma_out, att_out):
    """One control period of the PX4 cascade (module docstring, stages 1-6).

    Parameters
    ----------
    s : (12,) measured state ``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]``
    ref : (NREF,) reference (``control.layout.R_*``: position, yaw, velocity, acceleration)
    ctrl : (NPX4,) parameters (``control.px4_params.pack_px4``)
    cst : (NPX4_ST,) state (``new_px4_state``), updated in place
    lim : (NLIM,) Table-4 saturations (thrust and moment limits are used)
    g : the controller's model of gravity, m/s^2 (PX4's CONSTANTS_ONE_G)
    ts : control period, s (every stage runs at it)
    u_out : (6,) receives the acceleration setpoint (m/s^2, world) and the torque
        ``u tau_max`` before the [-1, 1] clip (N m, body)
    gamma_out : (4,) receives the saturated ``[F_T, tau_phi, tau_theta, tau_psi]``
    att_out : (2,) receives the ZYX roll and pitch of the attitude setpoint, rad

    Returns
    -------
    (collective thrust in N after the tilt limit and ``MPC_THR_MIN``, before ``MPC_THR_MAX``,
    the vertical/horizontal split and the Table-4 limit; saturation flag bits
    ``Sat.THRUST | Sat.TILT_REF | Sat.MOMENT``)
    """
    flags = 0
    first = cst[PX4_S_N] == 0.0
    # ---- stage 1: position P -> velocity setpoint
    vsx, vsy, vsz = position_control(s, ref, ctrl)
    # ---- stage 2: velocity PID -> acceleration setpoint
    a_v = _alpha(ctrl[PX4_VELD_LP_HZ], ts)
    for k in range(3):
        raw = 0.0 if first else (s[3 + k] - cst[PX4_S_VEL_PREV + k]) / ts
        cst[PX4_S_VEL_DOT + k] += a_v * (raw - cst[PX4_S_VEL_DOT + k])
        cst[PX4_S_VEL_PREV + k] = s[3 + k]
    ex = vsx - s[3]
    ey = vsy - s[4]
    ez = vsz - s[5]
    ax = (ref[R_AX] + ctrl[PX4_VEL_P] * ex + cst[PX4_S_VEL_INT]
          - ctrl[PX4_VEL_D] * cst[PX4_S_VEL_DOT])
    ay = (ref[R_AY] + ctrl[PX4_VEL_P + 1] * ey + cst[PX4_S_VEL_INT + 1]
          - ctrl[PX4_VEL_D + 1] * cst[PX4_S_VEL_DOT + 1])
    az = (ref[R_AZ] + ctrl[PX4_VEL_P + 2] * ez + cst[PX4_S_VEL_INT + 2]
          - ctrl[PX4_VEL_D + 2] * cst[PX4_S_VEL_DOT + 2])
    # ---- stage 3: thrust vector, tilt and thrust limits, anti-windup
    tx, ty, tz, t_cmd, tilted, at_min = acceleration_control(ax, ay, az, ctrl, g)
    if tilted:
        flags |= SAT_TILT_REF
    if (tz <= ctrl[PX4_THR_MIN] and ez <= 0.0) or (tz >= ctrl[PX4_THR_MAX] and ez >= 0.0):
        ez = 0.0
    tx, ty, tz, clipped = _thrust_limits(tx, ty, tz, ctrl)
    if clipped or at_min:
        flags |= SAT_THRUST_CMD
    h = ctrl[PX4_THR_HOVER]
    arw = 2.0 / ctrl[PX4_VEL_P]
    # tracking anti-windup on the acceleration the limits removed (only when it is smaller)
    px = tx * (g / h)
    py = ty * (g / h)
    if ax * ax + ay * ay > px * px + py * py:
        ex -= arw * (ax - px)
        ey -= arw * (ay - py)
    cst[PX4_S_VEL_INT] += ex * ctrl[PX4_VEL_I] * ts
    cst[PX4_S_VEL_INT + 1] += ey * ctrl[PX4_VEL_I + 1] * ts
    iz, _ = sat(cst[PX4_S_VEL_INT + 2] + ez * ctrl[PX4_VEL_I + 2] * ts, -g, g)
    cst[PX4_S_VEL_INT + 2] = iz
    # ---- stage 4: attitude setpoint
    qd, phi_d, theta_d = thrust_to_attitude(tx, ty, tz, ref[R_PSI])
    # ---- stage 5: attitude P -> rate setpoint
    q = euler_to_quat(s[6], s[7], s[8])
    r0, r1, r2 = attitude_rate_setpoint(q, qd, ctrl)
    # ---- stage 6: rate PID (D on the filtered gyro derivative) -> normalised torque
    a_g = _alpha(ctrl[PX4_DGYRO_LP_HZ], ts)
    for k in range(3):
        raw = 0.0 if first else (s[9 + k] - cst[PX4_S_RATE_PREV + k]) / ts
        cst[PX4_S_ANG_ACC + k] += a_g * (raw - cst[PX4_S_ANG_ACC + k])
        cst[PX4_S_RATE_PREV + k] = s[9 + k]
    u0, c0 = rate_control(0, s[9], r0, cst[PX4_S_ANG_ACC], ctrl, cst, ts)
    u1, c1 = rate_control(1, s[10], r1, cst[PX4_S_ANG_ACC + 1], ctrl, cst, ts)
    u2, c2 = rate_control(2, s[11], r2, cst[PX4_S_ANG_ACC + 2], ctrl, cst, ts)
    cst[PX4_S_N] += 1.0
    # ---- wrench: normalised -> N, N m; Table-4 limits
    fmax = ctrl[PX4_F_MAX]
    f, cf = sat(math.sqrt(tx * tx + ty * ty + tz * tz) * fmax, lim[L_THRUST_MIN], lim[L_THRUST_MAX])
    if cf:
        flags |= SAT_THRUST_CMD
    m1, k1 = sat(c0 * ctrl[PX4_TAU_MAX], lim[L_U_PHI_MIN], lim[L_U_PHI_MAX])
    m2, k2 = sat(c1 * ctrl[PX4_TAU_MAX + 1], lim[L_U_THETA_MIN], lim[L_U_THETA_MAX])
    m3, k3 = sat(c2 * ctrl[PX4_TAU_MAX + 2], lim[L_U_PSI_MIN], lim[L_U_PSI_MAX])
    if (abs(u0) >= 1.0 or abs(u1) >= 1.0 or abs(u2) >= 1.0) or k1 or k2 or k3:
        flags |= SAT_MOMENT
    u_out[0] = ax
    u_out[1] = ay
    u_out[2] = az
    u_out[3] = u0 * ctrl[PX4_TAU_MAX]
    u_out[4] = u1 * ctrl[PX4_TAU_MAX + 1]
    u_out[5] = u2 * ctrl[PX4_TAU_MAX + 2]
    gamma_out[0] = f
    gamma_out[1] = m1
    gamma_out[2] = m2
    gamma_out[3] = m3
    att_out[0] = phi_d
    att_out[1] = theta_d
    return t_cmd * fmax, flags
