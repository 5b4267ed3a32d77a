"""Geometric tracking control on SE(3): Lee, Leok and McClamroch (2010), adapted to z up.

T. Lee, M. Leok and N. H. McClamroch, "Geometric tracking control of a quadrotor UAV on
SE(3)", 49th IEEE Conference on Decision and Control, 2010, pp. 5420-5425.  Equation
numbers below are that paper's.  One control period:

* position and velocity errors, eq. (6)-(7): ``e_x = x - x_d``, ``e_v = v - v_d``;
* the desired force, eq. (12) and (14) with z up:
  ``F_d = -k_x e_x - k_v e_v - k_i int(e_x) + m g e_3 + m a_d`` (acceleration
  feed-forward from the trajectory; the integral is our optional addition, off by default);
  its tilt from the vertical is limited to ``tilt_max`` (a flight stack's tilt limit);
* the thrust, eq. (15): ``f = F_d . R e_3`` (the projection on the body z axis);
* the desired attitude, eq. (14) and the text after it: ``b_3d = F_d / |F_d|``; the
  heading from the reference yaw ``psi_d`` (see below), ``R_d = [b_1d, b_2d, b_3d]``;
* the attitude error, eq. (10): ``e_R = 1/2 vee(R_d^T R - R^T R_d)``, and the
  angular-velocity error, eq. (11): ``e_Omega = Omega - R^T R_d Omega_d``;
* the moment, eq. (16):
  ``M = -k_R e_R - k_Omega e_Omega + Omega x J Omega
  - J (hat(Omega) R^T R_d Omega_d - R^T R_d dOmega_d/dt)``
  (the gyroscopic term ``Omega x J Omega`` with the controller's model of J);
* the wrench ``[f, M]`` saturated like a flight stack does: f to the Table-4 thrust limits
  (``flags.Sat.THRUST``), each moment to its Table-4 limit (``Sat.MOMENT``); a limited tilt
  sets ``Sat.TILT_REF``.

Frame adaptations (recorded in docs/controllers.md): Lee's inertial frame and body frame
point z down and his thrust acts along ``-b_3``; octopid's world is z up, the body FLU and
the thrust acts along ``+b_3`` (docs/model.md).  With ``e_3`` up, gravity is ``-m g e_3`` and
eq. (12) becomes ``F_d = -k_x e_x - k_v e_v + m g e_3 + m a_d`` with ``f = F_d . R e_3``
(Lee: ``f = -(-k_x e_x - k_v e_v - m g e_3 + m a_d) . R e_3``).  The attitude error,
angular-velocity error and the moment law are frame-free expressions on SO(3) and keep
their form: ``J dOmega/dt + Omega x J Omega = M`` holds in both bodies.  ``e_R`` is the
rotation vector from ``R_d`` to ``R`` in body axes for small errors (``R = R_d exp(hat(t))``
gives ``e_R = t``), so a roll beyond the desired roll gives ``e_R[0] > 0`` and a negative
roll moment.

Heading.  Lee takes a desired ``b_1d`` and projects it, ``b_2d = b_3d x b_1d / |...|``, which
makes the heading of ``b_1`` differ slightly from ``b_1d`` when tilted.  octopid's attitude is
ZYX Euler (``psi`` is the heading of the projection of ``b_1`` on the horizontal plane), so
we use the construction of Mellinger and Kumar (2011) with ``y_c = [-sin psi_d,
cos psi_d, 0]``: ``b_1d = y_c x b_3d / |y_c x b_3d|``, ``b_2d = b_3d x b_1d``.  ``b_1d`` is then
orthogonal to ``y_c``, and the ZYX yaw of ``R_d`` is exactly ``psi_d``.

``Omega_d`` and its derivative.  Eq. (16) needs ``Omega_d`` (``hat(Omega_d) = R_d^T dR_d/dt``)
and ``dOmega_d/dt``, i.e. the reference jerk and snap and the derivatives of the errors.
The reference vector carries position, velocity and acceleration only.  Two options
(``omega_feedforward``): off (the default, as RotorPy's ``SE3Control``): ``Omega_d = 0``, the
feed-forward terms of eq. (16) vanish and the law is a PD on SO(3) with the gyroscopic
term; on: ``Omega_d`` from the backward difference of ``R_d`` held in the controller state,
``hat(Omega_d) = skew(R_d,prev^T R_d) / ts`` (skew part, ``(A - A^T)/2``), and
``dOmega_d/dt = (Omega_d - Omega_d,prev) / ts``; both are zero on the first step(s).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import step_jit_inline
from ..vehicle.model import MODEL_J
from ..world.rotation import rotation_entries
from .layout import (
    L_THRUST_MAX,
    L_THRUST_MIN,
    L_U_PHI_MAX,
    L_U_PHI_MIN,
    L_U_PSI_MAX,
    L_U_PSI_MIN,
    L_U_THETA_MAX,
    L_U_THETA_MIN,
    NSE3,
    NSE3_ST,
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
    SE3_ILIM,
    SE3_KI,
    SE3_KR,
    SE3_KV,
    SE3_KW,
    SE3_KX,
    SE3_OMEGA_FF,
    SE3_S_INT,
    SE3_S_N,
    SE3_S_RD,
    SE3_S_WD,
    SE3_TILT_MAX,
)
from .saturate import SAT_MOMENT, SAT_THRUST_CMD, SAT_TILT_REF, sat

__all__ = ["pack_se3", "new_se3_state", "se3_step", "attitude_error", "model_gains",
           "ABSOLUTE_GAINS"]

#: the absolute defaults used before the gains followed ``[model]`` (the paper's airframe, m =
#: 8 kg, J = diag(0.83, 0.83, 1.65): position 2.5 rad/s, attitude 20 rad/s, damping 0.9);
#: ``[controller.se3] gains = "absolute"``
ABSOLUTE_GAINS = {"kx": [50.0, 50.0, 50.0], "kv": [36.0, 36.0, 36.0],
                  "kR": [332.0, 332.0, 660.0], "kOmega": [29.9, 29.9, 59.4]}


def model_gains(mass_kg, inertia_diag, f_max_N, tau_max_Nm, gravity_m_s2, tilt_max_rad,
                offset_m=0.3, yaw_error_rad=0.1, damping=0.9, separation=4.0,
                authority_fraction=0.8) -> dict:
    """SE(3) gains from the model and its authority (docs/controllers.md, "Gains that follow
    the model").

    The position loop (natural frequency ``w_x``) and the attitude loop (``w_R = separation
    w_x``) are as fast as they can be while the first step from a start ``offset_m`` away
    asks for at most ``authority_fraction`` of what the rotors give: the tilt it asks for is
    ``theta = min(atan(w_x^2 offset / g), tilt_max)`` and the moment ``J w_R^2 sin(theta) <=
    a tau_max`` (roll and pitch; solved for ``w_x`` by bisection, the left side grows with
    it); vertically ``m w_z^2 offset <= a (F_max - m g)``, ``w_z <= w_x``; in yaw a heading
    error ``yaw_error_rad`` asks for ``J_z w_psi^2 yaw_error <= a tau_max,z``, ``w_psi <=
    w_R``.  Then ``kx = m w^2``, ``kv = 2 zeta m w``, ``kR = J w^2``, ``kOmega = 2 zeta J w``
    per axis (``zeta = damping``), the law of the old absolute gains with these frequencies.
    """
    m = float(mass_kg)
    J = np.asarray(inertia_diag, dtype=float)
    tau = np.asarray(tau_max_Nm, dtype=float)
    g = float(gravity_m_s2)
    a = float(authority_fraction)
    d0 = float(offset_m)
    n = float(separation)
    if not (d0 > 0.0 and 0.0 < a <= 1.0 and n >= 1.0 and damping > 0.0 and yaw_error_rad > 0.0):
        raise ValueError(f"offset_m = {offset_m!r}, authority_fraction = {authority_fraction!r}, "
                         f"separation = {separation!r}, damping = {damping!r}, yaw_error_rad = "
                         f"{yaw_error_rad!r}: expected offset > 0, fraction in (0, 1], separation "
                         ">= 1, damping > 0, yaw error > 0")
    tau_rp = a * min(tau[0], tau[1])
    j_rp = max(J[0], J[1])

    def moment(wx):
        theta = min(math.atan(wx * wx * d0 / g), float(tilt_max_rad))
        return j_rp * (n * wx) ** 2 * math.sin(theta)

    lo, hi = 0.0, 1.0
    while moment(hi) < tau_rp and hi < 1e4:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if moment(mid) <= tau_rp else (lo, mid)
    wx = lo
    wR = n * wx
    margin = max(float(f_max_N) - m * g, 0.0)
    wz = min(wx, math.sqrt(a * margin / (m * d0)))
    wpsi = min(wR, math.sqrt(tau[2] * a / (J[2] * yaw_error_rad)))
    w_pos = np.array([wx, wx, wz])
    w_att = np.array([wR, wR, wpsi])
    z = float(damping)
    return {"kx": (m * w_pos**2).tolist(), "kv": (2.0 * z * m * w_pos).tolist(),
            "kR": (J * w_att**2).tolist(), "kOmega": (2.0 * z * J * w_att).tolist(),
            "omega_position_rad_s": w_pos.tolist(), "omega_attitude_rad_s": w_att.tolist()}



def _vec3(name, v, lo=0.0):
    a = np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(a)) or np.any(a < lo):
        raise ValueError(f"{name}: got {np.asarray(v).tolist()}; expected 3 finite numbers >= {lo:g}")
    return a


def pack_se3(kx, kv, kR, kOmega, ki=0.0, integrator_limit_N=math.inf,
             tilt_max_rad=math.pi / 10, omega_feedforward=False) -> np.ndarray:
    """Pack the SE(3) controller's parameters (``control.layout.SE3_*``).

    Parameters
    ----------
    kx, kv : float or 3 floats
        Position gain in N/m and velocity gain in N s/m (world x, y, z), eq. (12).
    kR, kOmega : float or 3 floats
        Attitude gain in N m/rad and angular-velocity gain in N m s/rad (body axes), eq. (16).
    ki : float or 3 floats, optional
        Integral gain on the position error, N/(m s); 0 (default) is Lee's law.
    integrator_limit_N : float, optional
        Bound of ``|k_i int(e_x)|`` per axis, N (anti-windup clamp).
    tilt_max_rad : float, optional
        Largest angle between ``F_d`` and the vertical, in (0, pi/2) rad.
    omega_feedforward : bool, optional
        ``Omega_d`` and ``dOmega_d/dt`` from finite differences of ``R_d`` (True) or zero.

    Raises
    ------
    ValueError
        Naming the bad argument (gains must be finite and > 0, ``ki`` >= 0).
    """
    v = np.zeros(NSE3)
    eps = np.finfo(float).tiny
    v[SE3_KX:SE3_KX + 3] = _vec3("kx", kx, eps)
    v[SE3_KV:SE3_KV + 3] = _vec3("kv", kv, eps)
    v[SE3_KR:SE3_KR + 3] = _vec3("kR", kR, eps)
    v[SE3_KW:SE3_KW + 3] = _vec3("kOmega", kOmega, eps)
    v[SE3_KI:SE3_KI + 3] = _vec3("ki", ki, 0.0)
    lim = float(integrator_limit_N)
    if not lim > 0.0:
        raise ValueError(f"integrator_limit_N: got {integrator_limit_N!r}; expected a number > 0")
    v[SE3_ILIM] = lim
    tm = float(tilt_max_rad)
    if not 0.0 < tm < math.pi / 2:
        raise ValueError(f"tilt_max_rad: got {tilt_max_rad!r}; expected an angle in (0, pi/2)")
    v[SE3_TILT_MAX] = tm
    v[SE3_OMEGA_FF] = 1.0 if omega_feedforward else 0.0
    return v


def new_se3_state() -> np.ndarray:
    """The SE(3) controller's initial state (``SE3_S_*``): no integral, no previous R_d."""
    return np.zeros(NSE3_ST)


@njit(cache=True, error_model="numpy", inline="always")
def _clamp_integral(cst, j, e, ts, ki, ilim):
    """Integrate ``e`` into ``cst[SE3_S_INT + j]`` with ``|ki * int| <= ilim``; returns ki * int."""
    if ki == 0.0:
        return 0.0
    i = cst[SE3_S_INT + j] + e * ts
    b = ilim / ki
    if i > b:
        i = b
    elif i < -b:
        i = -b
    cst[SE3_S_INT + j] = i
    return ki * i


@step_jit_inline
def se3_step(s, ref, ctrl, cst, lim, mass, g, model, ts, u_out, gamma_out, att_out):
    """One control period of the geometric controller (module docstring, eq. (6)-(16)).

    Parameters
    ----------
    s : (12,) measured state ``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]``
    ref : (NREF,) reference (``control.layout.R_*``: position, yaw, velocity, acceleration)
    ctrl : (NSE3,) parameters (``pack_se3``); cst : (NSE3_ST,) state, updated in place
    lim : (NLIM,) Table-4 saturations (thrust and moment limits are used)
    mass, g : the controller's model of the mass (kg) and gravity (m/s^2)
    model : packed model (``vehicle.model.MODEL_J``: the inertia, row-major)
    ts : control period, s
    u_out : (6,) receives the desired acceleration ``F_d / m - g e_3`` (after the tilt
        limit, m/s^2, world) and the moment ``M`` before saturation (N m, body)
    gamma_out : (4,) receives the saturated ``[f, M_phi, M_theta, M_psi]``
    att_out : (2,) receives the ZYX roll and pitch of ``R_d``, rad

    Returns
    -------
    (f before saturation in N, saturation flag bits ``Sat.THRUST | Sat.TILT_REF | Sat.MOMENT``)
    """
    flags = 0
    phi = s[6]
    theta = s[7]
    psi = s[8]
    p = s[9]
    q = s[10]
    r = s[11]
    # R = Rz(psi) Ry(theta) Rx(phi), body -> world, as scalars
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_entries(phi, theta, psi)
    # eq. (6), (7): position and velocity errors
    ex = s[0] - ref[R_X]
    ey = s[1] - ref[R_Y]
    ez = s[2] - ref[R_Z]
    evx = s[3] - ref[R_VX]
    evy = s[4] - ref[R_VY]
    evz = s[5] - ref[R_VZ]
    ilim = ctrl[SE3_ILIM]
    ix = _clamp_integral(cst, 0, ex, ts, ctrl[SE3_KI], ilim)
    iy = _clamp_integral(cst, 1, ey, ts, ctrl[SE3_KI + 1], ilim)
    iz = _clamp_integral(cst, 2, ez, ts, ctrl[SE3_KI + 2], ilim)
    # eq. (12) / (14), z up: the desired force with acceleration feed-forward
    fx = -ctrl[SE3_KX] * ex - ctrl[SE3_KV] * evx - ix + mass * ref[R_AX]
    fy = -ctrl[SE3_KX + 1] * ey - ctrl[SE3_KV + 1] * evy - iy + mass * ref[R_AY]
    fz = -ctrl[SE3_KX + 2] * ez - ctrl[SE3_KV + 2] * evz - iz + mass * (g + ref[R_AZ])
    # tilt limit of the thrust direction: |F_h| <= F_z tan(tilt_max); F_z > 0 kept
    fh = math.sqrt(fx * fx + fy * fy)
    fz_dir = fz if fz > 0.0 else 0.0
    hmax = fz_dir * math.tan(ctrl[SE3_TILT_MAX])
    if fh > hmax:
        flags |= SAT_TILT_REF
        if fh > 0.0:
            c = hmax / fh
            fx *= c
            fy *= c
            fh = hmax
    # b_3d = F_d / |F_d| (eq. 14); straight up when the demand points down or vanishes
    if fz_dir > 0.0:
        nf = math.sqrt(fh * fh + fz_dir * fz_dir)
        b3x = fx / nf
        b3y = fy / nf
        b3z = fz_dir / nf
    else:
        b3x = 0.0
        b3y = 0.0
        b3z = 1.0
    # eq. (15): the thrust is the desired force projected on the body z axis
    f_cmd = fx * r02 + fy * r12 + fz * r22
    # heading: b_1d = y_c x b_3d / |...|, y_c = [-sin psi_d, cos psi_d, 0]; b_2d = b_3d x b_1d
    cy = math.cos(ref[R_PSI])
    sy = math.sin(ref[R_PSI])
    a0 = cy * b3z
    a1 = sy * b3z
    a2 = -sy * b3y - cy * b3x
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)  # > 0: the tilt limit keeps b_3d off y_c
    d00 = a0 / na
    d10 = a1 / na
    d20 = a2 / na
    d01 = b3y * d20 - b3z * d10
    d11 = b3z * d00 - b3x * d20
    d21 = b3x * d10 - b3y * d00
    d02 = b3x
    d12 = b3y
    d22 = b3z
    # E = R_d^T R; eq. (10): e_R = 1/2 vee(E - E^T)
    e01 = d00 * r01 + d10 * r11 + d20 * r21
    e02 = d00 * r02 + d10 * r12 + d20 * r22
    e10 = d01 * r00 + d11 * r10 + d21 * r20
    e12 = d01 * r02 + d11 * r12 + d21 * r22
    e20 = d02 * r00 + d12 * r10 + d22 * r20
    e21 = d02 * r01 + d12 * r11 + d22 * r21
    eRx = 0.5 * (e21 - e12)
    eRy = 0.5 * (e02 - e20)
    eRz = 0.5 * (e10 - e01)
    # Omega_d, dOmega_d/dt (zero, or finite differences of R_d; module docstring)
    wdx = 0.0
    wdy = 0.0
    wdz = 0.0
    wddx = 0.0
    wddy = 0.0
    wddz = 0.0
    if ctrl[SE3_OMEGA_FF] != 0.0:
        n = cst[SE3_S_N]
        if n >= 1.0:
            k = SE3_S_RD
            # A = R_d,prev^T R_d; hat(Omega_d) = (A - A^T) / (2 ts)
            p00 = cst[k]
            p01 = cst[k + 1]
            p02 = cst[k + 2]
            p10 = cst[k + 3]
            p11 = cst[k + 4]
            p12 = cst[k + 5]
            p20 = cst[k + 6]
            p21 = cst[k + 7]
            p22 = cst[k + 8]
            a01 = p00 * d01 + p10 * d11 + p20 * d21
            a02 = p00 * d02 + p10 * d12 + p20 * d22
            a10 = p01 * d00 + p11 * d10 + p21 * d20
            a12 = p01 * d02 + p11 * d12 + p21 * d22
            a20 = p02 * d00 + p12 * d10 + p22 * d20
            a21 = p02 * d01 + p12 * d11 + p22 * d21
            h = 0.5 / ts
            wdx = h * (a21 - a12)
            wdy = h * (a02 - a20)
            wdz = h * (a10 - a01)
            if n >= 2.0:
                wddx = (wdx - cst[SE3_S_WD]) / ts
                wddy = (wdy - cst[SE3_S_WD + 1]) / ts
                wddz = (wdz - cst[SE3_S_WD + 2]) / ts
        k = SE3_S_RD
        cst[k] = d00
        cst[k + 1] = d01
        cst[k + 2] = d02
        cst[k + 3] = d10
        cst[k + 4] = d11
        cst[k + 5] = d12
        cst[k + 6] = d20
        cst[k + 7] = d21
        cst[k + 8] = d22
        cst[SE3_S_WD] = wdx
        cst[SE3_S_WD + 1] = wdy
        cst[SE3_S_WD + 2] = wdz
        cst[SE3_S_N] = n + 1.0
    # eq. (11): e_Omega = Omega - R^T R_d Omega_d, with R^T R_d = E^T
    e00 = d00 * r00 + d10 * r10 + d20 * r20
    e11 = d01 * r01 + d11 * r11 + d21 * r21
    e22 = d02 * r02 + d12 * r12 + d22 * r22
    bwx = e00 * wdx + e10 * wdy + e20 * wdz
    bwy = e01 * wdx + e11 * wdy + e21 * wdz
    bwz = e02 * wdx + e12 * wdy + e22 * wdz
    bax = e00 * wddx + e10 * wddy + e20 * wddz
    bay = e01 * wddx + e11 * wddy + e21 * wddz
    baz = e02 * wddx + e12 * wddy + e22 * wddz
    eWx = p - bwx
    eWy = q - bwy
    eWz = r - bwz
    # eq. (16): M = -kR e_R - kOmega e_Omega + Omega x J Omega - J (Omega x bw - ba)
    j = MODEL_J
    Jp = model[j] * p + model[j + 1] * q + model[j + 2] * r
    Jq = model[j + 3] * p + model[j + 4] * q + model[j + 5] * r
    Jr = model[j + 6] * p + model[j + 7] * q + model[j + 8] * r
    tx = q * bwz - r * bwy - bax
    ty = r * bwx - p * bwz - bay
    tz = p * bwy - q * bwx - baz
    mx = (-ctrl[SE3_KR] * eRx - ctrl[SE3_KW] * eWx + (q * Jr - r * Jq)
          - (model[j] * tx + model[j + 1] * ty + model[j + 2] * tz))
    my = (-ctrl[SE3_KR + 1] * eRy - ctrl[SE3_KW + 1] * eWy + (r * Jp - p * Jr)
          - (model[j + 3] * tx + model[j + 4] * ty + model[j + 5] * tz))
    mz = (-ctrl[SE3_KR + 2] * eRz - ctrl[SE3_KW + 2] * eWz + (p * Jq - q * Jp)
          - (model[j + 6] * tx + model[j + 7] * ty + model[j + 8] * tz))
    # saturation (Table 4)
    f_sat, c1 = sat(f_cmd, lim[L_THRUST_MIN], lim[L_THRUST_MAX])
    if c1:
        flags |= SAT_THRUST_CMD
    m1, c2 = sat(mx, lim[L_U_PHI_MIN], lim[L_U_PHI_MAX])
    m2, c3 = sat(my, lim[L_U_THETA_MIN], lim[L_U_THETA_MAX])
    m3, c4 = sat(mz, lim[L_U_PSI_MIN], lim[L_U_PSI_MAX])
    if c2 or c3 or c4:
        flags |= SAT_MOMENT
    u_out[0] = fx / mass
    u_out[1] = fy / mass
    u_out[2] = fz / mass - g
    u_out[3] = mx
    u_out[4] = my
    u_out[5] = mz
    gamma_out[0] = f_sat
    gamma_out[1] = m1
    gamma_out[2] = m2
    gamma_out[3] = m3
    # ZYX roll and pitch of R_d (for the logs' phi_d, theta_d)
    att_out[0] = math.atan2(d21, d22)
    att_out[1] = -math.asin(min(max(d20, -1.0), 1.0))
    return f_cmd, flags


def attitude_error(R, R_d) -> np.ndarray:
    """Eq. (10): ``e_R = 1/2 vee(R_d^T R - R^T R_d)`` for two rotation matrices (numpy).

    ``vee`` maps a skew matrix ``hat([a, b, c])`` to ``[a, b, c]``.  For ``R = R_d exp(hat(t))``
    with a small ``t``, ``e_R = t`` to first order (body axes).
    """
    R = np.asarray(R, dtype=float)
    R_d = np.asarray(R_d, dtype=float)
    S = R_d.T @ R - R.T @ R_d
    return 0.5 * np.array([S[2, 1], S[0, 2], S[1, 0]])
