"""Newton-Euler rigid-body model of a multirotor and its RK4 integration (paper eq. 1-9).

State vector, SI units, world frame z up, body frame front-left-up, ZYX Euler angles::

    [x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]

* eq. 1  ``d xi/dt = V``
* eq. 2  ``m dV/dt = R(eta) [0, 0, f_T] - m g e_z``  (z up; see docs/model.md for the sign)
* eq. 3  ``d eta/dt = E(eta) Omega`` with the Euler-rate matrix E of eq. 6
* eq. 4  ``J dOmega/dt = -Omega x J Omega + tau``  (full 3x3 J allowed)
* eq. 8-10 ``[f_T, tau] = C_A w^2`` with C_A from the rotor geometry (airframe.py)

The compiled functions (prefixed with an underscore) work on a packed float64 plant vector
(``pack_plant``) so that single runs, batch runs and tests call the very same numerics.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import step_jit_inline
from ..memory import check_bytes
from ..validate import count, real, show, vector
from ..world.aero import AE_ON, AO_F, AO_M, aero_trig
from ..world.rotation import rotation_entries
from .airframe import Airframe
from .plant import (  # noqa: F401  (the plant layout, importable from here as before)
    P_ACCEL_MAX,
    P_B,
    P_ESC_RATE,
    P_ESC_STEPS,
    P_G,
    P_J,
    P_JINV,
    P_MASS,
    P_MOTOR_DYN,
    P_NROT,
    P_TAU_DOWN,
    P_TAU_MOTOR,
    P_WMAX,
    P_WMIN,
    pack_plant,
)

__all__ = [
    "STATE_NAMES",
    "derivative",
    "step",
    "open_loop",
    "rotation_matrix",
    "euler_rate_matrix",
    "pack_plant",
    "motor_response",
    "esc_command",
    "motor_speed",
]

STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")

# --------------------------------------------------------------------------------------------
# Compiled core
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def wrench_of_speeds(plant, w):
    """``[f_T, tau_phi, tau_theta, tau_psi] = C_A w^2`` (eq. 8-10), as four scalars."""
    n = int(plant[P_NROT])
    f = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for k in range(n):
        w2 = w[k] * w[k]
        f += plant[P_B + k] * w2
        tx += plant[P_B + n + k] * w2
        ty += plant[P_B + 2 * n + k] * w2
        tz += plant[P_B + 3 * n + k] * w2
    return f, tx, ty, tz


@njit(cache=True, error_model="numpy", inline="always")
def _rigid_body(s, f, tx, ty, tz, plant, out):
    """Write d(state)/dt into ``out`` for total thrust ``f`` and body torques (eq. 1-7)."""
    _rigid_body_trig(s, math.cos(s[6]), math.sin(s[6]), math.cos(s[7]), math.sin(s[7]),
                     math.cos(s[8]), math.sin(s[8]), f, tx, ty, tz, plant, out)


@njit(cache=True, error_model="numpy", inline="always")
def _rigid_body_trig(s, cph, sph, cth, sth, cps, sps, f, tx, ty, tz, plant, out):
    """:func:`_rigid_body` with the cosines and sines of phi, theta, psi given (computed once
    per stage when the drag needs them too)."""
    p = s[9]
    q = s[10]
    r = s[11]
    m = plant[P_MASS]
    a = f / m
    # eq. 1
    out[0] = s[3]
    out[1] = s[4]
    out[2] = s[5]
    # eq. 2: third column of R = Rz(psi) Ry(theta) Rx(phi) times f_T / m, minus gravity; its
    # products in their own order (cps * sth * cph, not world.rotation's cph * sth * cps):
    # another rounding, and the golden flights are recorded with this one
    out[3] = a * (cps * sth * cph + sps * sph)
    out[4] = a * (sps * sth * cph - cps * sph)
    out[5] = a * (cth * cph) - plant[P_G]
    # eq. 3 with eq. 6
    tth = sth / cth
    out[6] = p + sph * tth * q + cph * tth * r
    out[7] = cph * q - sph * r
    out[8] = (sph * q + cph * r) / cth
    # eq. 4: J dOmega = tau - Omega x (J Omega)
    # the packed vector is indexed, never sliced (a slice costs a reference count per call)
    Jp = plant[P_J] * p + plant[P_J + 1] * q + plant[P_J + 2] * r
    Jq = plant[P_J + 3] * p + plant[P_J + 4] * q + plant[P_J + 5] * r
    Jr = plant[P_J + 6] * p + plant[P_J + 7] * q + plant[P_J + 8] * r
    mx = tx - (q * Jr - r * Jq)
    my = ty - (r * Jp - p * Jr)
    mz = tz - (p * Jq - q * Jp)
    out[9] = plant[P_JINV] * mx + plant[P_JINV + 1] * my + plant[P_JINV + 2] * mz
    out[10] = plant[P_JINV + 3] * mx + plant[P_JINV + 4] * my + plant[P_JINV + 5] * mz
    out[11] = plant[P_JINV + 6] * mx + plant[P_JINV + 7] * my + plant[P_JINV + 8] * mz


@step_jit_inline
def _derivative(s, w, plant, out):
    """d(state)/dt for rotor speeds ``w`` (rad/s)."""
    f, tx, ty, tz = wrench_of_speeds(plant, w)
    _rigid_body(s, f, tx, ty, tz, plant, out)


#: "no drag" for the RK4 steps of a scenario without aerodynamics (``world.aero`` layout)
_NO_AERO = np.zeros(1)


@step_jit_inline
def _stage(s, f, tx, ty, tz, plant, drag, ap, wind, a6, out):
    """d(state)/dt at one RK4 stage: the rigid body (eq. 1-7) plus, with ``drag``, the drag of
    ``world.aero`` (world force, body moment) on the same attitude (trigonometry shared).

    ``ap = None`` (:func:`rk4_const`): the plain rigid body; numba prunes the drag branch
    while it compiles (its dead-branch pass after inlining), so no drag code is compiled."""
    cph = math.cos(s[6])
    sph = math.sin(s[6])
    cth = math.cos(s[7])
    sth = math.sin(s[7])
    cps = math.cos(s[8])
    sps = math.sin(s[8])
    _rigid_body_trig(s, cph, sph, cth, sth, cps, sps, f, tx, ty, tz, plant, out)
    if ap is not None and drag:
        aero_trig(ap, s, cph, sph, cth, sth, cps, sps, wind, a6)
        m = plant[P_MASS]
        out[3] += a6[AO_F] / m
        out[4] += a6[AO_F + 1] / m
        out[5] += a6[AO_F + 2] / m
        Ji = P_JINV
        mx = a6[AO_M]
        my = a6[AO_M + 1]
        mz = a6[AO_M + 2]
        out[9] += plant[Ji] * mx + plant[Ji + 1] * my + plant[Ji + 2] * mz
        out[10] += plant[Ji + 3] * mx + plant[Ji + 4] * my + plant[Ji + 5] * mz
        out[11] += plant[Ji + 6] * mx + plant[Ji + 7] * my + plant[Ji + 8] * mz


@njit(cache=True, error_model="numpy", inline="always")
def _rk4(s, w0, wh, w1, plant, dt, out, k1, k2, k3, k4, tmp, ap, wind, a6):
    """Classical RK4 with the wrench given at the stage times 0, dt/2 and dt.

    ``w0``, ``wh``, ``w1`` are ``(f_T, tau_phi, tau_theta, tau_psi)`` tuples; the result is
    written to ``out``.  With drag on (``ap[AE_ON]``, ``world.aero``) every stage adds the
    drag on the stage's own state, for the world ``wind`` and the rotor speeds ``w_drag``
    held over the step; with drag off nothing is added (the plain Newton-Euler model).
    """
    drag = ap is not None and ap[AE_ON] != 0.0
    _stage(s, w0[0], w0[1], w0[2], w0[3], plant, drag, ap, wind, a6, k1)
    for i in range(12):
        tmp[i] = s[i] + 0.5 * dt * k1[i]
    _stage(tmp, wh[0], wh[1], wh[2], wh[3], plant, drag, ap, wind, a6, k2)
    for i in range(12):
        tmp[i] = s[i] + 0.5 * dt * k2[i]
    _stage(tmp, wh[0], wh[1], wh[2], wh[3], plant, drag, ap, wind, a6, k3)
    for i in range(12):
        tmp[i] = s[i] + dt * k3[i]
    _stage(tmp, w1[0], w1[1], w1[2], w1[3], plant, drag, ap, wind, a6, k4)
    h6 = dt / 6.0
    for i in range(12):
        out[i] = s[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@step_jit_inline
def rk4_const_aero(s, f, tx, ty, tz, plant, dt, out, k1, k2, k3, k4, tmp, ap, wind, a6):
    """One RK4 step with a constant rotor wrench and drag (``world.aero``); into ``out``."""
    w = (f, tx, ty, tz)
    _rk4(s, w, w, w, plant, dt, out, k1, k2, k3, k4, tmp, ap, wind, a6)


@step_jit_inline
def rk4_const(s, f, tx, ty, tz, plant, dt, out, k1, k2, k3, k4, tmp):
    """One classical RK4 step with a constant wrench and no drag; result written to ``out``
    (the arithmetic of :func:`rk4_const_aero` with the drag off, without its code)."""
    w = (f, tx, ty, tz)
    _rk4(s, w, w, w, plant, dt, out, k1, k2, k3, k4, tmp, None, None, None)


_rk4_const = rk4_const  # the name the world tests import


@njit(cache=True, error_model="numpy", inline="always")
def motor_speed(w0, wc, t, tau_up, tau_down, accel):
    """Rotor speed ``t`` s after ``w0`` with the command ``wc`` held (closed form).

    ``dw/dt = sat((wc - w) / tau, accel)`` with ``tau = tau_up`` while spinning up
    (``wc > w0``) and ``tau_down`` while spinning down (the direction cannot change while the
    command is held: the solution never crosses ``wc``).  ``accel`` (0: no limit) caps
    ``|dw/dt|``: while ``|wc - w| > accel tau`` the rotor ramps at ``accel``, then it closes
    the rest exponentially: ``w = wc - sign(d) accel tau e^(-(t - t1)/tau)`` after
    ``t1 = (|d| - accel tau) / accel``, ``d = wc - w0``.  ``tau = 0``: the command at once, or
    the ramp alone with an acceleration limit.
    """
    d = wc - w0
    tau = tau_up if d > 0.0 else tau_down
    ad = abs(d)
    if accel > 0.0 and ad > accel * tau:
        t1 = (ad - accel * tau) / accel
        if t <= t1:
            return w0 + math.copysign(accel * t, d)
        if tau > 0.0:
            return wc - math.copysign(accel * tau * math.exp(-(t - t1) / tau), d)
        return wc
    if tau > 0.0:
        return wc - d * math.exp(-t / tau)
    return wc


@njit(cache=True, error_model="numpy", inline="always")
def _motor_half_full(w0, wc, dt, tau_up, tau_down, accel, e_up, e_down):
    """The rotor speed at ``dt / 2`` and ``dt`` (:func:`motor_speed`); the symmetric lag
    without acceleration limit keeps the rounding of the single-lag model this replaced
    (``e_full = e_half^2``), with ``e_up``, ``e_down`` = ``exp(-dt / (2 tau))`` of the
    spin-up and spin-down time constants (:func:`_half_decay`, once per step for all rotors)."""
    if accel > 0.0:
        return (motor_speed(w0, wc, 0.5 * dt, tau_up, tau_down, accel),
                motor_speed(w0, wc, dt, tau_up, tau_down, accel))
    up = wc > w0
    tau = tau_up if up else tau_down
    if tau > 0.0:
        e_half = e_up if up else e_down
        return wc + (w0 - wc) * e_half, wc + (w0 - wc) * (e_half * e_half)
    return wc, wc


@njit(cache=True, error_model="numpy", inline="always")
def _half_decay(dt, tau):
    """``exp(-0.5 dt / tau)`` (0 for ``tau <= 0``: not used then)."""
    return math.exp(-0.5 * dt / tau) if tau > 0.0 else 0.0


@step_jit_inline
def rk4_lag_aero(s, w0, w_cmd, plant, dt, out, w_out, k1, k2, k3, k4, tmp, wbuf, ap, wind,
                  a6):
    """RK4 step with the motor dynamics solved exactly (:func:`motor_speed`): a first-order
    lag with its own spin-up and spin-down time constants and an optional acceleration limit.

    The rotor speeds at the RK4 stage times (0, dt/2, dt) come from the closed-form
    solution, so the motors add no stiffness to the integration.  ``w_out`` gets w(dt).
    Drag as in :func:`_rk4` (rotor drag with the sums in ``a6`` held over the step).
    """
    n = int(plant[P_NROT])
    tau_up = plant[P_TAU_MOTOR]
    tau_down = plant[P_TAU_DOWN]
    accel = plant[P_ACCEL_MAX]
    wr0 = wrench_of_speeds(plant, w0)  # before w_out is written: w_out may be w0 itself
    e_up = _half_decay(dt, tau_up)  # the same value for every rotor: computed once
    e_down = _half_decay(dt, tau_down)
    for k in range(n):
        wh, wf = _motor_half_full(w0[k], w_cmd[k], dt, tau_up, tau_down, accel, e_up, e_down)
        wbuf[k] = wh
        w_out[k] = wf
    _rk4(s, wr0, wrench_of_speeds(plant, wbuf), wrench_of_speeds(plant, w_out), plant, dt, out,
         k1, k2, k3, k4, tmp, ap, wind, a6)


@njit(cache=True, error_model="numpy", inline="always")
def motor_dynamics_on(plant):
    """True when the rotors do not reach their command at once (a lag or an acceleration
    limit): the kernel then integrates the rotor speeds with :func:`rk4_lag_aero`."""
    return plant[P_MOTOR_DYN] != 0.0


@njit(cache=True, error_model="numpy", inline="always")
def esc_command(plant, i, ts, w_cmd, w_held):
    """The speed command an ESC passes on at control step ``i`` (t = i ts).

    With ``P_ESC_RATE`` = f > 0 the ESC takes a new command only when one of its update
    instants ``k / f`` falls in ``(t_{i-1}, t_i]`` (always at step 0) and holds ``w_held``
    otherwise; with ``P_ESC_STEPS`` = N > 0 the command is rounded to the nearest of the
    levels ``j w_max / N``.  Both off: ``w_cmd`` itself.
    """
    rate = plant[P_ESC_RATE]
    if rate > 0.0 and i > 0:
        if math.floor(i * ts * rate + 1e-9) == math.floor((i - 1) * ts * rate + 1e-9):
            return w_held
    levels = plant[P_ESC_STEPS]
    if levels > 0.0:
        q = plant[P_WMAX] / levels
        return math.floor(w_cmd / q + 0.5) * q
    return w_cmd


@step_jit_inline
def _rk4_lag(s, w0, w_cmd, plant, dt, out, w_out, k1, k2, k3, k4, tmp, wbuf):
    """:func:`rk4_lag_aero` without drag."""
    rk4_lag_aero(s, w0, w_cmd, plant, dt, out, w_out, k1, k2, k3, k4, tmp, wbuf, _NO_AERO,
                  tmp, tmp)


@njit(cache=True, error_model="numpy")
def _step(s, w, plant, dt, substeps, out):
    """``substeps`` RK4 steps of ``dt / substeps`` with the rotor speeds held (no motor lag)."""
    f, tx, ty, tz = wrench_of_speeds(plant, w)
    h = dt / substeps
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    tmp = np.empty(12)
    cur = s.copy()
    for _ in range(substeps):
        _rk4_const(cur, f, tx, ty, tz, plant, h, out, k1, k2, k3, k4, tmp)
        cur[:] = out


@njit(cache=True, error_model="numpy")
def _open_loop(s0, w, plant, dt, n_steps, record_every):
    """Integrate ``n_steps`` RK4 steps with constant rotor speeds.

    Returns the states at steps 0, record_every, 2 record_every, ... (and the last step).
    """
    n_rec = n_steps // record_every + 1
    if n_steps % record_every != 0:
        n_rec += 1
    rec = np.empty((n_rec, 12))
    f, tx, ty, tz = wrench_of_speeds(plant, w)
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    tmp = np.empty(12)
    cur = s0.copy()
    nxt = np.empty(12)
    rec[0] = cur
    j = 1
    for i in range(1, n_steps + 1):
        _rk4_const(cur, f, tx, ty, tz, plant, dt, nxt, k1, k2, k3, k4, tmp)
        cur, nxt = nxt, cur
        if i % record_every == 0 or i == n_steps:
            rec[j] = cur
            j += 1
    return rec[:j]


@njit(cache=True, error_model="numpy")
def _rotation_matrix(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi), body -> world (the correct form of eq. 5)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_entries(phi, theta, psi)
    R = np.empty((3, 3))
    R[0, 0] = r00
    R[0, 1] = r01
    R[0, 2] = r02
    R[1, 0] = r10
    R[1, 1] = r11
    R[1, 2] = r12
    R[2, 0] = r20
    R[2, 1] = r21
    R[2, 2] = r22
    return R


# --------------------------------------------------------------------------------------------
# Python API (argument checks, then the compiled core)
# --------------------------------------------------------------------------------------------


#: most RK4 substeps one call may take, and most steps of one open-loop call
MAX_SUBSTEPS = 10**6
MAX_OPEN_LOOP_STEPS = 10**9


def _vector(name, value, n):
    return vector(name, value, n)


def _check_dt(dt):
    return real("dt", dt, lo=0.0, lo_open=True, expected="a finite number of seconds > 0")


def _check_count(name, value, hi=None):
    return count(name, value, lo=1, hi=hi)


def _check_airframe(airframe):
    if not isinstance(airframe, Airframe):
        raise ValueError(f"airframe: got {show(airframe)}; expected an octopid Airframe "
                         "(octopid.vehicle.airframe.Airframe, e.g. load_scenario(...).airframe.airframe)")
    return airframe


def derivative(state, rotor_speeds_rad_s, airframe) -> np.ndarray:
    """Time derivative of the 12-state (eq. 1-9) for the given rotor speeds.

    Parameters
    ----------
    state : array_like, shape (12,)
        ``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]`` in SI units.
    rotor_speeds_rad_s : array_like, shape (n_rotors,)
        Rotor speeds in rad/s (their sign is irrelevant: thrust goes with w^2).
    airframe : Airframe

    Returns
    -------
    ndarray, shape (12,)
    """
    _check_airframe(airframe)
    s = _vector("state", state, 12)
    w = _vector("rotor_speeds_rad_s", rotor_speeds_rad_s, airframe.n_rotors)
    out = np.empty(12)
    _derivative(s, w, airframe.plant_params(), out)
    return out


def step(state, rotor_speeds_rad_s, airframe, dt, substeps=1) -> np.ndarray:
    """Advance the state by ``dt`` seconds with classical RK4, rotor speeds held.

    ``substeps`` RK4 steps of ``dt / substeps`` are taken.  Motor lag is not applied here
    (the speeds are what the rotors turn at); the closed-loop kernel applies it.
    """
    _check_airframe(airframe)
    s = _vector("state", state, 12)
    w = _vector("rotor_speeds_rad_s", rotor_speeds_rad_s, airframe.n_rotors)
    h = _check_dt(dt)
    m = _check_count("substeps", substeps, MAX_SUBSTEPS)
    out = np.empty(12)
    _step(s, w, airframe.plant_params(), h, m, out)
    return out


def open_loop(state, rotor_speeds_rad_s, airframe, dt, n_steps, record_every=1) -> np.ndarray:
    """Integrate ``n_steps`` RK4 steps of ``dt`` with constant rotor speeds (compiled loop).

    Returns an array of shape (k, 12): the state at step 0 and every ``record_every`` steps
    (the final step is always included).
    """
    _check_airframe(airframe)
    s = _vector("state", state, 12)
    w = _vector("rotor_speeds_rad_s", rotor_speeds_rad_s, airframe.n_rotors)
    h = _check_dt(dt)
    n = _check_count("n_steps", n_steps, MAX_OPEN_LOOP_STEPS)
    r = _check_count("record_every", record_every)
    check_bytes("n_steps", (n // r + 2) * 12 * 8, f"recording {n // r + 2} states")
    return _open_loop(s, w, airframe.plant_params(), h, n, r)


def motor_response(w0_rad_s, command_rad_s, t_s, time_constant_up_s, time_constant_down_s=None,
                   accel_max_rad_s2=0.0) -> float:
    """Rotor speed (rad/s) ``t_s`` after a command step from ``w0_rad_s`` to ``command_rad_s``:
    the closed form the kernel integrates (:func:`motor_speed`; the spin-down time constant
    defaults to the spin-up one, an acceleration limit of 0 means none)."""
    w0 = real("w0_rad_s", w0_rad_s)
    wc = real("command_rad_s", command_rad_s)
    t = real("t_s", t_s, lo=0.0)
    up = real("time_constant_up_s", time_constant_up_s, lo=0.0)
    down = up if time_constant_down_s is None else real("time_constant_down_s",
                                                           time_constant_down_s, lo=0.0)
    acc = real("accel_max_rad_s2", accel_max_rad_s2, lo=0.0)
    return float(motor_speed(w0, wc, t, up, down, acc))


def rotation_matrix(phi, theta, psi) -> np.ndarray:
    """Body-to-world rotation ``R = Rz(psi) Ry(theta) Rx(phi)`` (corrected eq. 5)."""
    return _rotation_matrix(real("phi", phi), real("theta", theta), real("psi", psi))


def euler_rate_matrix(phi, theta) -> np.ndarray:
    """E(eta) of eq. 6: ``d eta/dt = E Omega`` for ZYX Euler angles (singular at theta = 90 deg)."""
    phi, theta = real("phi", phi), real("theta", theta)
    cph, sph = math.cos(phi), math.sin(phi)
    cth, tth = math.cos(theta), math.tan(theta)
    return np.array(
        [
            [1.0, sph * tth, cph * tth],
            [0.0, cph, -sph],
            [0.0, sph / cth, cph / cth],
        ]
    )
