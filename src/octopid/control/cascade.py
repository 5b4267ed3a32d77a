"""The cascaded flight controller of paper Sec. 4 (Fig. 2), one control period at a time.

navigation (eq. 28) -> desired roll/pitch through R(psi) (eq. 29, saturated per Table 4)
altitude (eq. 24) -> thrust with tilt compensation (eq. 23), saturated (eq. 25)
attitude (eq. 26) -> moments, saturated (eq. 27)

Each of the six loops (x, y, z, phi, theta, psi) is a packed controller row (classic or
expert, see ``control.axis``) chosen per axis by the scenario.  The output
``gamma = [F_Tc_sat, u_phi_sat, u_theta_sat, u_psi_sat]`` goes to the mixer (eq. 18-22).

Departure (docs/reproduction.md): eq. 23 is printed as ``(m g - m u_z) / (c c)`` for the
paper's z-down altitude; with our z-up world ``e_z = z_d - z`` and the law reads
``F_Tc = m (g + u_z) / (cos(phi_d) cos(theta_d))``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .axis import axis_update

__all__ = ["LIMIT_NAMES", "pack_limits", "cascade_step"]

#: packed limits vector (Table 4)
LIMIT_NAMES = (
    "thrust_min_N", "thrust_max_N",
    "phi_d_min_rad", "phi_d_max_rad", "theta_d_min_rad", "theta_d_max_rad",
    "u_phi_min_Nm", "u_phi_max_Nm", "u_theta_min_Nm", "u_theta_max_Nm",
    "u_psi_min_Nm", "u_psi_max_Nm",
)

AX_X, AX_Y, AX_Z, AX_PHI, AX_THETA, AX_PSI = range(6)

SAT_THRUST_CMD = 16
SAT_TILT_REF = 32
SAT_MOMENT = 64


def pack_limits(**limits) -> np.ndarray:
    """Pack Table 4's saturations (keyword names from ``LIMIT_NAMES``) into a vector."""
    missing = [k for k in LIMIT_NAMES if k not in limits]
    if missing:
        raise ValueError(f"limits: missing {', '.join(missing)}")
    return np.array([float(limits[k]) for k in LIMIT_NAMES])


@njit(cache=True, inline="always")
def _sat(v, lo, hi):
    if v >= hi:
        return hi, True
    if v <= lo:
        return lo, True
    return v, False


@njit(cache=True, inline="always")
def _wrap_pi(a):
    """Angle wrapped to [-pi, pi) (the yaw error, so that psi_d = 0 and psi = 359 deg agree)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True)
def cascade_step(s, ref, par, st, lim, mass, g, ts, u_out, gamma_out, att_ref_out):
    """One control period of the Sec. 4 cascade.

    Parameters
    ----------
    s : state (12,)
    ref : ``[x_d, y_d, z_d, psi_d]``
    par, st : (6, NPAR) controller parameters and (6, NST) states, rows x, y, z, phi,
        theta, psi (states are updated in place)
    lim : packed limits (``pack_limits``)
    mass, g, ts : floats
    u_out : (6,) receives the raw controller outputs ``u_x .. u_psi``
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
    # navigation, eq. 28
    ux = axis_update(par[AX_X], st[AX_X], ref[0] - x, x, ts)
    uy = axis_update(par[AX_Y], st[AX_Y], ref[1] - y, y, ts)
    # eq. 29 with the saturation of Table 4
    sps = math.sin(psi)
    cps = math.cos(psi)
    phi_d, c1 = _sat(sps * ux - cps * uy, lim[2], lim[3])
    theta_d, c2 = _sat(cps * ux + sps * uy, lim[4], lim[5])
    if c1 or c2:
        flags |= SAT_TILT_REF
    # altitude, eq. 24, eq. 23 (z up), eq. 25
    uz = axis_update(par[AX_Z], st[AX_Z], ref[2] - z, z, ts)
    f_cmd = mass * (g + uz) / (math.cos(theta_d) * math.cos(phi_d))
    f_sat, c3 = _sat(f_cmd, lim[0], lim[1])
    if c3:
        flags |= SAT_THRUST_CMD
    # attitude, eq. 26 and eq. 27
    uphi = axis_update(par[AX_PHI], st[AX_PHI], phi_d - phi, phi, ts)
    uth = axis_update(par[AX_THETA], st[AX_THETA], theta_d - theta, theta, ts)
    upsi = axis_update(par[AX_PSI], st[AX_PSI], _wrap_pi(ref[3] - psi), psi, ts)
    mphi, c4 = _sat(uphi, lim[6], lim[7])
    mth, c5 = _sat(uth, lim[8], lim[9])
    mpsi, c6 = _sat(upsi, lim[10], lim[11])
    if c4 or c5 or c6:
        flags |= SAT_MOMENT
    u_out[0] = ux
    u_out[1] = uy
    u_out[2] = uz
    u_out[3] = uphi
    u_out[4] = uth
    u_out[5] = upsi
    gamma_out[0] = f_sat
    gamma_out[1] = mphi
    gamma_out[2] = mth
    gamma_out[3] = mpsi
    att_ref_out[0] = phi_d
    att_ref_out[1] = theta_d
    return f_cmd, flags
