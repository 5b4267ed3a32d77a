"""The cascaded flight controller of paper Sec. 4 (Fig. 2), one control period at a time.

navigation (eq. 28) -> desired roll/pitch through R(psi) (eq. 29, saturated per Table 4)
altitude (eq. 24) -> thrust with tilt compensation (eq. 23), saturated (eq. 25)
attitude (eq. 26) -> moments, saturated (eq. 27)

Each of the six loops (x, y, z, phi, theta, psi) is a packed controller row (classic or
expert, see ``control.axis``) chosen per axis by the scenario.  The output
``gamma = [F_Tc_sat, u_phi_sat, u_theta_sat, u_psi_sat]`` goes to the mixer (eq. 18-22).

Derivative (per axis, ``derivative`` of ``[gains.<axis>]``): ``"error"`` (default, the
paper's eq. 11: ``kd de/ts`` with ``de = e(t) - e(t-1)``) or ``"measurement"``: ``kd de/dt``
with ``de/dt`` from the measured rates, as flight stacks do: ``x_d' - v_x`` (likewise y, z;
the reference velocity of the trajectory) for navigation and altitude, ``-p``, ``-q``, ``-r``
(the body rates; the attitude set-point's rate taken as 0, no derivative kick) for the
attitude loops (docs/expert-pid.md).

Departure (docs/reproduction.md): eq. 23 is printed as ``(m g - m u_z) / (c c)`` for the
paper's z-down altitude; with our z-up world ``e_z = z_d - z`` and the law reads
``F_Tc = m (g + u_z) / (cos(phi_d) cos(theta_d))``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .axis import axis_step
from .layout import (
    AX_PHI,
    AX_PSI,
    AX_THETA,
    AX_X,
    AX_Y,
    AX_Z,
    DERIV,
    FF_ACC_XY,
    FF_ACC_Z,
    FF_ON,
    FF_VEL_X,
    FF_VEL_Y,
    FF_VEL_Z,
    L_PHI_D_MAX,
    L_PHI_D_MIN,
    L_THETA_D_MAX,
    L_THETA_D_MIN,
    L_THRUST_MAX,
    L_THRUST_MIN,
    L_U_PHI_MAX,
    L_U_PHI_MIN,
    L_U_PSI_MAX,
    L_U_PSI_MIN,
    L_U_THETA_MAX,
    L_U_THETA_MIN,
    LIMIT_NAMES,
    NFF,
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
from .saturate import SAT_MOMENT, SAT_THRUST_CMD, SAT_TILT_REF, sat, wrap_pi

__all__ = ["LIMIT_NAMES", "pack_limits", "pack_feedforward", "cascade_step"]



def pack_limits(**limits) -> np.ndarray:
    """Pack Table 4's saturations (keyword names from ``LIMIT_NAMES``) into a vector."""
    missing = [k for k in LIMIT_NAMES if k not in limits]
    if missing:
        raise ValueError(f"limits: missing {', '.join(missing)}")
    return np.array([float(limits[k]) for k in LIMIT_NAMES])


def pack_feedforward(velocity_gain=(0.0, 0.0, 0.0), acceleration_xy: float = 0.0,
                     acceleration_z: float = 0.0) -> np.ndarray:
    """Pack the navigation/altitude feed-forward gains (all zero: the paper's cascade).

    ``u_x += kv_x x_d' + ka_xy x_d''`` (likewise y) before eq. 29, and
    ``u_z += kv_z z_d' + ka_z z_d''`` before eq. 23.  With eq. 29's small-angle reading
    (tilt = acceleration / g) the physical acceleration gains are ``ka_xy = 1/g`` and
    ``ka_z = 1``.
    """
    v = np.zeros(NFF)
    kv = [float(x) for x in velocity_gain]
    if len(kv) != 3:
        raise ValueError(f"velocity_gain: got {velocity_gain!r}; expected 3 numbers")
    v[FF_VEL_X], v[FF_VEL_Y], v[FF_VEL_Z] = kv
    v[FF_ACC_XY] = float(acceleration_xy)
    v[FF_ACC_Z] = float(acceleration_z)
    if not np.all(np.isfinite(v[:FF_ON])):
        raise ValueError(f"feed-forward gains: got {v[:FF_ON].tolist()}; expected finite numbers")
    v[FF_ON] = 1.0 if np.any(v[:FF_ON] != 0.0) else 0.0
    return v


@njit(cache=True, error_model="numpy", inline="always")
def cascade_step(s, ref, par, st, lim, ff, mass, g, ts, u_out, gamma_out, att_ref_out):
    """One control period of the Sec. 4 cascade.

    Parameters
    ----------
    s : state (12,)
        The state the controller sees (measured).
    ref : reference vector (``NREF``, ``R_*`` layout: position, yaw, velocity, acceleration)
    par, st : (6, NPAR) controller parameters and (6, NST) states, rows x, y, z, phi,
        theta, psi (states are updated in place)
    lim : packed limits (``pack_limits``, ``L_*`` layout)
    ff : packed feed-forward gains (``pack_feedforward``, ``FF_*`` layout; all zero: off)
    mass, g : floats
        What the controller believes (the model, not necessarily the plant).
    ts : float
    u_out : (6,) receives the controller outputs ``u_x .. u_psi`` (feed-forward included)
    gamma_out : (4,) receives ``[F_Tc_sat, u_phi_sat, u_theta_sat, u_psi_sat]``
    att_ref_out : (2,) receives ``[phi_d_sat, theta_d_sat]``

    Returns
    -------
    (F_Tc before saturation, saturation flag bits SAT_THRUST_CMD | SAT_TILT_REF | SAT_MOMENT)
    """
    flags = 0
    x = s[0]
    y = s[1]
    z = s[2]
    phi = s[6]
    theta = s[7]
    psi = s[8]
    # The six axes run in one loop with a single call site of ``axis_step`` (the Expert PID
    # with its rules, or the classic PID), typed once and inlined by LLVM (``step_jit_inline``;
    # inlined by numba, the cascade took 9.2 s of a cold compile, typed once 1.4 s and 1.9 s
    # for axis_step: docs/architecture.md).  The order of the arithmetic is that of
    # the cascade, written out: x, y, their feed-forward, eq. 29, z, its feed-forward,
    # eq. 23, then phi, theta, psi.
    phi_d = 0.0
    theta_d = 0.0
    f_cmd = 0.0
    f_sat = 0.0
    for k in range(6):
        if k == AX_X:  # navigation, eq. 28
            e = ref[R_X] - x
            yk = x
        elif k == AX_Y:
            e = ref[R_Y] - y
            yk = y
        elif k == AX_Z:
            if ff[FF_ON] != 0.0:  # (+ optional feed-forward of the reference derivatives)
                u_out[AX_X] += ff[FF_VEL_X] * ref[R_VX] + ff[FF_ACC_XY] * ref[R_AX]
                u_out[AX_Y] += ff[FF_VEL_Y] * ref[R_VY] + ff[FF_ACC_XY] * ref[R_AY]
            ux = u_out[AX_X]
            uy = u_out[AX_Y]
            # eq. 29 with the saturation of Table 4
            sps = math.sin(psi)
            cps = math.cos(psi)
            phi_d, c1 = sat(sps * ux - cps * uy, lim[L_PHI_D_MIN], lim[L_PHI_D_MAX])
            theta_d, c2 = sat(cps * ux + sps * uy, lim[L_THETA_D_MIN], lim[L_THETA_D_MAX])
            if c1 or c2:
                flags |= SAT_TILT_REF
            # altitude, eq. 24
            e = ref[R_Z] - z
            yk = z
        elif k == AX_PHI:
            if ff[FF_ON] != 0.0:
                u_out[AX_Z] += ff[FF_VEL_Z] * ref[R_VZ] + ff[FF_ACC_Z] * ref[R_AZ]
            # eq. 23 (z up), eq. 25
            f_cmd = mass * (g + u_out[AX_Z]) / (math.cos(theta_d) * math.cos(phi_d))
            f_sat, c3 = sat(f_cmd, lim[L_THRUST_MIN], lim[L_THRUST_MAX])
            if c3:
                flags |= SAT_THRUST_CMD
            # attitude, eq. 26 and eq. 27
            e = phi_d - phi
            yk = phi
        elif k == AX_THETA:
            e = theta_d - theta
            yk = theta
        else:
            e = wrap_pi(ref[R_PSI] - psi)
            yk = psi
        if par[k, DERIV] == 2.0:  # derivative = "measurement": de/dt from the measured rates
            if k == AX_X:
                yk = ref[R_VX] - s[3]
            elif k == AX_Y:
                yk = ref[R_VY] - s[4]
            elif k == AX_Z:
                yk = ref[R_VZ] - s[5]
            else:  # body rates p, q, r; the attitude set-point's rate is taken as 0
                yk = -s[6 + k]
        u_out[k] = axis_step(par, st, k, e, yk, ts)
    uphi = u_out[AX_PHI]
    uth = u_out[AX_THETA]
    upsi = u_out[AX_PSI]
    mphi, c4 = sat(uphi, lim[L_U_PHI_MIN], lim[L_U_PHI_MAX])
    mth, c5 = sat(uth, lim[L_U_THETA_MIN], lim[L_U_THETA_MAX])
    mpsi, c6 = sat(upsi, lim[L_U_PSI_MIN], lim[L_U_PSI_MAX])
    if c4 or c5 or c6:
        flags |= SAT_MOMENT
    gamma_out[0] = f_sat
    gamma_out[1] = mphi
    gamma_out[2] = mth
    gamma_out[3] = mpsi
    att_ref_out[0] = phi_d
    att_ref_out[1] = theta_d
    return f_cmd, flags
