"""LQR on the hover linearisation of the 12-state model, with optional integral action.

Design (Python, once per scenario, in ``Scenario.compile``):

1. **Linearisation** about hover, :func:`hover_jacobian`: state ``x = [p, v, eta, Omega]``
   (``dynamics.STATE_NAMES``), input the wrench ``u = [f_T, tau_phi, tau_theta, tau_psi]``
   (the same mixer turns it into rotor speeds), at ``phi = theta = 0``, ``Omega = 0``,
   ``f_T = m g``.  From eq. 1-4 of ``dynamics.py``::

       d p / dt   = v
       d v / dt   = g [ theta cos psi0 + phi sin psi0,  theta sin psi0 - phi cos psi0,  0 ]
                    + [0, 0, delta f_T / m]
       d eta / dt = Omega                    (E(eta) = I at level attitude)
       d Omega/dt = J^-1 tau                 (Omega x J Omega is second order)

   ``tests/test_controllers.py`` checks it against central finite differences of
   ``octopid.vehicle.dynamics.derivative`` (rotor speeds from the unsaturated mixer, so the input
   is the wrench), for a full inertia matrix and a yawed hover.
2. **Discretisation** at the control period ``ts`` with a zero-order hold (the kernel holds
   the rotor commands over a period): ``scipy.signal.cont2discrete(..., method="zoh")``.
3. **Integral action** (optional): the position integral ``z_{k+1} = z_k + ts (p_k - p_d,k)``
   augments the state (15 states).
4. **Gains**: ``K`` from python-control's ``dlqr(A_d, B_d, Q, R)`` with the diagonal ``Q``
   (position, velocity, attitude, rates, integral) and ``R`` (thrust, three moments) of the
   scenario.  :func:`closed_loop_poles` gives the eigenvalues of ``A_d - B_d K``.

The design is made at ``psi0 = 0``.  The compiled law (:func:`lqr_step`) rotates the
horizontal position, velocity and integral errors into the heading frame (``Rz(psi)^T``),
where the yawed model is the ``psi0 = 0`` one, so the gains hold at any heading::

    x_e = [Rz^T (p - p_d), Rz^T (v - v_d), phi - phi_r, theta - theta_r,
           wrap(psi - psi_d), p, q, r, Rz^T z]
    f_T = (m (g + a_d,z) - K_0 x_e) / (cos phi cos theta)
    tau = -K_{1..3} x_e

with the reference acceleration feed-forward (optional): the trim attitude that points the
thrust along ``a_d + g e_3`` (``sin phi_r = -a_h,y / |a_d + g e_3|``, ``tan theta_r = a_h,x /
(g + a_d,z)``, ``a_h = Rz(psi)^T a_d``) and the trim thrust; without it ``phi_r = theta_r = 0``
and ``a_d = 0``.  The division by ``cos phi cos theta`` (the tilt compensation of the cascade's
eq. 23) leaves the linearisation unchanged (its derivative at level attitude is zero).  The
integral uses the value before this step's error is added, as in the augmented model, and is
clamped per axis to ``integrator_limit``.  The wrench is saturated to the Table-4 thrust and
moment limits (``flags.Sat.THRUST``, ``Sat.MOMENT``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import step_jit_inline
from ..vehicle.model import MODEL_G, MODEL_MASS
from .layout import (
    L_THRUST_MAX,
    L_THRUST_MIN,
    L_U_PHI_MAX,
    L_U_PHI_MIN,
    L_U_PSI_MAX,
    L_U_PSI_MIN,
    L_U_THETA_MAX,
    L_U_THETA_MIN,
    LQR_FF_ACC,
    LQR_ILIM,
    LQR_INTEGRAL,
    LQR_K,
    LQR_NX,
    LQR_S_INT,
    NLQR,
    NLQR_ST,
    NREF,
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
    SE3_S_INT,
)
from .saturate import SAT_MOMENT, SAT_THRUST_CMD, sat, wrap_pi
from .se3 import se3_step

__all__ = [
    "ABSOLUTE_R_WRENCH",
    "model_r_wrench",
    "hover_jacobian",
    "discretise",
    "design",
    "LQRDesign",
    "pack_lqr",
    "new_lqr_state",
    "lqr_step",
    "closed_loop_poles",
]



# --------------------------------------------------------------------------------------------
# Design (Python)
# --------------------------------------------------------------------------------------------


def hover_jacobian(airframe, psi0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time hover linearisation ``(A (12, 12), B (12, 4))`` (module docstring).

    Parameters
    ----------
    airframe : Airframe
        Mass, gravity and inertia are used (the controller's model of the vehicle).
    psi0 : float, optional
        Yaw of the hover point, rad.

    Returns
    -------
    A, B : ndarray
        ``dx/dt = A (x - x0) + B (u - u0)`` with ``u = [f_T, tau_phi, tau_theta, tau_psi]``.
    """
    g = float(airframe.gravity_m_s2)
    m = float(airframe.mass_kg)
    Jinv = np.asarray(airframe.inertia_inv, dtype=float)
    c, s = math.cos(psi0), math.sin(psi0)
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)
    A[3, 6], A[3, 7] = g * s, g * c  # d vx / d phi, d vx / d theta
    A[4, 6], A[4, 7] = -g * c, g * s
    A[6:9, 9:12] = np.eye(3)
    B = np.zeros((12, 4))
    B[5, 0] = 1.0 / m
    B[9:12, 1:4] = Jinv
    return A, B


def discretise(A, B, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation at ``ts`` (``scipy.signal.cont2discrete``)."""
    from scipy.signal import cont2discrete

    n, k = B.shape
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(n), np.zeros((n, k))), ts, method="zoh")
    return np.asarray(Ad), np.asarray(Bd)


class LQRDesign:
    """Result of :func:`design`: the gain and the closed-loop discrete model.

    Attributes
    ----------
    K : (4, LQR_NX) gain on the error state (integral columns zero without integral action)
    A, B : the discrete model the gain was computed on (12 or 15 states)
    poles : closed-loop eigenvalues of ``A - B K`` (discrete, ``|z| < 1`` is stable)
    ts : control period, s
    integral : whether the position integral is part of the state
    """

    def __init__(self, K, A, B, poles, ts, integral):
        self.K = K
        self.A = A
        self.B = B
        self.poles = poles
        self.ts = ts
        self.integral = integral

    def summary(self) -> dict:
        """Largest ``|z|``, the slowest and fastest continuous-time equivalents ``ln(z)/ts``."""
        z = np.asarray(self.poles, dtype=complex)
        s = np.log(z) / self.ts
        re = s.real
        return {
            "n_states": int(z.size),
            "max_abs_pole": float(np.max(np.abs(z))),
            "stable": bool(np.all(np.abs(z) < 1.0)),
            "slowest_time_constant_s": float(-1.0 / np.max(re)) if np.max(re) < 0 else math.inf,
            "fastest_time_constant_s": float(-1.0 / np.min(re)) if np.min(re) < 0 else math.inf,
            "poles": [[float(v.real), float(v.imag)] for v in z],
        }


def _diag(name, v, n, allow_zero=False):
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.full(n, float(a[0]))
    ok = a.size == n and np.all(np.isfinite(a)) and np.all(a >= 0.0 if allow_zero else a > 0.0)
    if not ok:
        need = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: got {np.asarray(v).tolist()}; expected {n} finite numbers {need}")
    return a


def design(airframe, ts: float, q_position, q_velocity, q_attitude, q_rates, r_wrench,
           integral: bool = False, q_integral=(0.0, 0.0, 0.0)) -> LQRDesign:
    """Discrete LQR gain on the hover linearisation (module docstring, items 1-4).

    Parameters
    ----------
    airframe : Airframe
        The controller's model of the vehicle.
    ts : float
        Control period, s.
    q_position, q_velocity, q_attitude, q_rates : 3 floats each (> 0)
        Diagonal of Q for ``[p, v, phi theta psi, p q r]`` (1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2).
    r_wrench : 4 floats (> 0)
        Diagonal of R for ``[f_T, tau_phi, tau_theta, tau_psi]`` (1/N^2, 1/(N m)^2).
    integral : bool
        Augment the state with the position integral (weights ``q_integral``, >= 0, 1/(m s)^2).

    Raises
    ------
    ValueError
        A weight that is not finite and positive, or a Riccati equation without a
        stabilising solution.
    """
    import control

    Q = np.concatenate([_diag("q_position", q_position, 3), _diag("q_velocity", q_velocity, 3),
                        _diag("q_attitude", q_attitude, 3), _diag("q_rates", q_rates, 3)])
    R = _diag("r_wrench", r_wrench, 4)
    A, B = hover_jacobian(airframe)
    Ad, Bd = discretise(A, B, ts)
    if integral:
        qi = _diag("q_integral", q_integral, 3, allow_zero=True)
        Aa = np.zeros((15, 15))
        Aa[:12, :12] = Ad
        Aa[12:, 12:] = np.eye(3)
        Aa[12:, 0:3] = ts * np.eye(3)
        Ba = np.zeros((15, 4))
        Ba[:12] = Bd
        Ad, Bd = Aa, Ba
        Q = np.concatenate([Q, qi])
    try:
        K, _, poles = control.dlqr(Ad, Bd, np.diag(Q), np.diag(R))
    except Exception as exc:  # python-control raises several kinds (ControlArgument, ValueError, ...)
        raise ValueError(f"LQR design failed ({type(exc).__name__}: {exc}); expected weights for "
                         "which the discrete Riccati equation has a stabilising solution") from None
    K = np.asarray(K, dtype=float)
    Kfull = np.zeros((4, LQR_NX))
    Kfull[:, :K.shape[1]] = K
    return LQRDesign(Kfull, Ad, Bd, np.asarray(poles), float(ts), bool(integral))


#: the absolute input weights used before they followed ``[model]`` (``gains = "absolute"``)
ABSOLUTE_R_WRENCH = [0.01, 0.25, 0.25, 0.25]


def model_r_wrench(airframe, ts: float, f_max_N, tau_max_Nm, q_position, q_velocity, q_attitude,
                   q_rates, integral: bool, q_integral, offset_m=0.3,
                   authority_fraction=0.8) -> list[float]:
    """The input weights R from the model and its authority (docs/controllers.md, "Gains that
    follow the model"): Bryson's rule on the inputs, ``R = rho diag(1/dF^2, 1/tau_x^2,
    1/tau_y^2, 1/tau_z^2)`` with ``dF = F_max - m g`` (the thrust above hover) and ``tau``
    the moments the rotors make about hover, and the scale ``rho`` the smallest (the fastest
    loops) for which the first step from a start ``offset_m`` away along x, y or z asks for
    at most ``authority_fraction`` of each input's limit (``|K e_0|``; bisection on
    ``log rho``, the demand falls as rho grows)."""
    dF = float(f_max_N) - airframe.mass_kg * airframe.gravity_m_s2
    lim = np.array([dF, *np.asarray(tau_max_Nm, dtype=float)])
    if not np.all(lim > 0.0):
        raise ValueError(f"the model's thrust margin and moments about hover {lim.tolist()} N, N m: "
                         "expected all > 0 for weights that follow the model")
    base = 1.0 / lim**2
    a = float(authority_fraction)

    def demand(log_rho):
        d = design(airframe, ts, q_position, q_velocity, q_attitude, q_rates,
                   (10.0**log_rho * base).tolist(), integral=integral, q_integral=q_integral)
        worst = 0.0
        for axis in range(3):
            e0 = np.zeros(d.K.shape[1])
            e0[axis] = offset_m
            worst = max(worst, float(np.max(np.abs(d.K @ e0) / lim)))
        return worst

    lo, hi = -8.0, 8.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if demand(mid) <= a else (mid, hi)
    return (10.0**hi * base).tolist()


def pack_lqr(K, integral: bool, integrator_limit_m_s: float = math.inf,
             acceleration_feedforward: bool = True) -> np.ndarray:
    """Pack the compiled law's parameters (``control.layout.LQR_*``)."""
    K = np.asarray(K, dtype=float)
    if K.shape != (4, LQR_NX) or not np.all(np.isfinite(K)):
        raise ValueError(f"K: got shape {K.shape}; expected finite (4, {LQR_NX})")
    lim = float(integrator_limit_m_s)
    if not lim > 0.0:
        raise ValueError(f"integrator_limit_m_s: got {integrator_limit_m_s!r}; expected a number > 0")
    v = np.zeros(NLQR)
    v[LQR_K:LQR_K + 4 * LQR_NX] = K.ravel()
    v[LQR_INTEGRAL] = 1.0 if integral else 0.0
    v[LQR_ILIM] = lim
    v[LQR_FF_ACC] = 1.0 if acceleration_feedforward else 0.0
    return v


def new_lqr_state() -> np.ndarray:
    """The LQR's initial state (``LQR_S_*``): zero position integrals."""
    return np.zeros(NLQR_ST)


def _se3_hover_gain(scenario, ts):
    """``(K (4, 12), K_int (4, 3))``: minus the Jacobian of the compiled SE(3) law's wrench
    with respect to the state (and the position integral) at hover, central differences."""
    b = scenario.compile().bundle
    ref = np.zeros(NREF)
    u, gam, att = np.zeros(6), np.zeros(4), np.zeros(2)
    m, g = b.model[MODEL_MASS], b.model[MODEL_G]

    def wrench(x, z):
        cst = b.ctrl_st0.copy()
        cst[SE3_S_INT:SE3_S_INT + 3] = z
        se3_step(x, ref, b.ctrl, cst, b.lim, m, g, b.model, ts, u, gam, att)
        return gam.copy()

    def jac(fun, n, h):
        J = np.zeros((4, n))
        for i in range(n):
            d = np.zeros(n)
            d[i] = h
            J[:, i] = (fun(d) - fun(-d)) / (2.0 * h)
        return J

    x0 = np.zeros(12)
    z0 = np.zeros(3)
    K = -jac(lambda d: wrench(x0 + d, z0 - d[0:3] * ts), 12, 1e-6)  # the step adds e ts first
    Kz = -jac(lambda d: wrench(x0, z0 + d), 3, 1e-6)
    return K, Kz


def closed_loop_poles(scenario) -> dict:
    """Closed-loop poles on the discrete hover linearisation, for ``kind = "lqr"`` or ``"se3"``.

    LQR: the eigenvalues of ``A_d - B_d K`` of its design (:func:`design`).  SE(3): ``K`` is
    minus the Jacobian of the compiled law (``control.se3.se3_step``) at hover, by central
    differences, with the position integral as extra states when ``ki > 0``; the
    finite-difference ``Omega_d`` option is left out (``Omega_d = 0`` at hover).  Returns the
    :meth:`LQRDesign.summary` dict plus ``ts_s`` and ``integral``, or ``{}`` for the cascade
    (``octopid check`` analyses its loops one by one).
    """
    kind = scenario.controller.kind
    ts = float(scenario.timing.ts_s)
    if kind == "lqr":
        d = scenario.controller.lqr_design(scenario.model_airframe, ts)
        return {**d.summary(), "ts_s": d.ts, "integral": d.integral}
    if kind != "se3":
        return {}
    A, B = hover_jacobian(scenario.model_airframe)
    Ad, Bd = discretise(A, B, ts)
    K, Kz = _se3_hover_gain(scenario, ts)
    integral = bool(np.any(Kz != 0.0))
    if integral:  # z_k = z_{k-1} + ts e_k is used in step k: state zeta_k = z_{k-1}
        C = np.zeros((3, 12))
        C[:, 0:3] = np.eye(3)
        Ad = np.block([[Ad, np.zeros((12, 3))], [ts * C, np.eye(3)]])
        Bd = np.vstack([Bd, np.zeros((3, 4))])
        K = np.hstack([K + ts * Kz @ C, Kz])
    poles = np.linalg.eigvals(Ad - Bd @ K)
    d = LQRDesign(K, Ad, Bd, poles, ts, integral)
    return {**d.summary(), "ts_s": ts, "integral": integral}


def check_findings(scenario) -> list[tuple[str, str, str, dict]]:
    """``(severity, topic, message, numbers)`` for ``octopid check`` (kinds ``lqr``, ``se3``)."""
    res = closed_loop_poles(scenario)
    if not res:
        return []
    kind = scenario.controller.kind
    what = "LQR" if kind == "lqr" else "SE(3) law (linearised, Omega_d = 0)"
    states = f"{res['n_states']} states{' with the position integral' if res['integral'] else ''}"
    head = (f"{what} on the hover linearisation ({states}) at ts {res['ts_s'] * 1e3:g} ms")
    if res["stable"]:
        msg = (f"{head}: stable, max |z| {res['max_abs_pole']:.6f} (slowest mode "
               f"{res['slowest_time_constant_s']:.3g} s, fastest {res['fastest_time_constant_s']:.3g} s)")
        return [("ok", f"linear {kind}", msg, res)]
    msg = (f"{head}: UNSTABLE closed loop, max |z| {res['max_abs_pole']:.6f}: near hover "
           "this controller diverges")
    return [("blocking", f"linear {kind}", msg, res)]


# --------------------------------------------------------------------------------------------
# The compiled law
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _k_row(ctrl, row, e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11, e12, e13, e14):
    """``K[row] . x_e`` (the packed gain is indexed, never sliced)."""
    b = LQR_K + LQR_NX * row
    return (ctrl[b] * e0 + ctrl[b + 1] * e1 + ctrl[b + 2] * e2 + ctrl[b + 3] * e3
            + ctrl[b + 4] * e4 + ctrl[b + 5] * e5 + ctrl[b + 6] * e6 + ctrl[b + 7] * e7
            + ctrl[b + 8] * e8 + ctrl[b + 9] * e9 + ctrl[b + 10] * e10 + ctrl[b + 11] * e11
            + ctrl[b + 12] * e12 + ctrl[b + 13] * e13 + ctrl[b + 14] * e14)


@step_jit_inline
def lqr_step(s, ref, ctrl, cst, lim, mass, g, ts, u_out, gamma_out, att_out):
    """One control period of the LQR (module docstring).

    Parameters
    ----------
    s : (12,) measured state; ref : (NREF,) reference (``control.layout.R_*``)
    ctrl : (NLQR,) ``pack_lqr``; cst : (NLQR_ST,) position integrals, updated in place
    lim : (NLIM,) Table-4 saturations (thrust and moments)
    mass, g : the controller's model; ts : control period, s
    u_out : (6,) receives ``[phi_r, theta_r, f_T before saturation, tau before saturation]``
    gamma_out : (4,) the saturated wrench; att_out : (2,) ``[phi_r, theta_r]`` (trim attitude)

    Returns
    -------
    (f_T before saturation in N, saturation flag bits ``Sat.THRUST | Sat.MOMENT``)
    """
    flags = 0
    psi = s[8]
    c = math.cos(psi)
    sn = math.sin(psi)
    dx = s[0] - ref[R_X]
    dy = s[1] - ref[R_Y]
    dz = s[2] - ref[R_Z]
    dvx = s[3] - ref[R_VX]
    dvy = s[4] - ref[R_VY]
    dvz = s[5] - ref[R_VZ]
    # the integral before this step's error (the augmented model's z_k)
    ix = 0.0
    iy = 0.0
    iz = 0.0
    if ctrl[LQR_INTEGRAL] != 0.0:
        ix = c * cst[LQR_S_INT] + sn * cst[LQR_S_INT + 1]
        iy = -sn * cst[LQR_S_INT] + c * cst[LQR_S_INT + 1]
        iz = cst[LQR_S_INT + 2]
        b = ctrl[LQR_ILIM]
        cst[LQR_S_INT] = min(max(cst[LQR_S_INT] + dx * ts, -b), b)
        cst[LQR_S_INT + 1] = min(max(cst[LQR_S_INT + 1] + dy * ts, -b), b)
        cst[LQR_S_INT + 2] = min(max(cst[LQR_S_INT + 2] + dz * ts, -b), b)
    # trim from the reference acceleration
    phi_r = 0.0
    theta_r = 0.0
    az = 0.0
    if ctrl[LQR_FF_ACC] != 0.0:
        ahx = c * ref[R_AX] + sn * ref[R_AY]
        ahy = -sn * ref[R_AX] + c * ref[R_AY]
        az = ref[R_AZ]
        gz = g + az
        n = math.sqrt(ahx * ahx + ahy * ahy + gz * gz)
        phi_r = math.asin(-ahy / n)
        theta_r = math.atan2(ahx, gz)
    e0 = c * dx + sn * dy
    e1 = -sn * dx + c * dy
    e2 = dz
    e3 = c * dvx + sn * dvy
    e4 = -sn * dvx + c * dvy
    e5 = dvz
    e6 = s[6] - phi_r
    e7 = s[7] - theta_r
    e8 = wrap_pi(psi - ref[R_PSI])
    e9 = s[9]
    e10 = s[10]
    e11 = s[11]
    f_fb = _k_row(ctrl, 0, e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11, ix, iy, iz)
    tx = -_k_row(ctrl, 1, e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11, ix, iy, iz)
    ty = -_k_row(ctrl, 2, e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11, ix, iy, iz)
    tz = -_k_row(ctrl, 3, e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11, ix, iy, iz)
    f_cmd = (mass * (g + az) - f_fb) / (math.cos(s[6]) * math.cos(s[7]))
    f_sat, c1 = sat(f_cmd, lim[L_THRUST_MIN], lim[L_THRUST_MAX])
    if c1:
        flags |= SAT_THRUST_CMD
    m1, c2 = sat(tx, lim[L_U_PHI_MIN], lim[L_U_PHI_MAX])
    m2, c3 = sat(ty, lim[L_U_THETA_MIN], lim[L_U_THETA_MAX])
    m3, c4 = sat(tz, lim[L_U_PSI_MIN], lim[L_U_PSI_MAX])
    if c2 or c3 or c4:
        flags |= SAT_MOMENT
    u_out[0] = phi_r
    u_out[1] = theta_r
    u_out[2] = f_cmd
    u_out[3] = tx
    u_out[4] = ty
    u_out[5] = tz
    gamma_out[0] = f_sat
    gamma_out[1] = m1
    gamma_out[2] = m2
    gamma_out[3] = m3
    att_out[0] = phi_r
    att_out[1] = theta_r
    return f_cmd, flags
