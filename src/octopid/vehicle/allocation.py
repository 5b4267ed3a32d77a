"""Control allocation: pseudo-inverse mixer, rotor saturation, desaturation, rotor failure.

Paper Sec. 4.1: ``Gamma = C_A U`` (eq. 18) with ``U = [w_1^2 .. w_n^2]`` is inverted with
the Moore-Penrose pseudo-inverse ``C_A^T (C_A C_A^T)^-1`` (eq. 19-21) and every rotor is
saturated on its own (eq. 22).  Two modes:

``clip`` (mode 0, the paper)
    ``U = C_A^+ Gamma``, then each ``w_k`` is clipped to ``[w_min, w_max]``.
``prioritized`` (mode 1, what flight stacks such as PX4 do)
    roll/pitch first, then collective thrust, then yaw: the roll/pitch demand is scaled by
    the largest factor alpha in [0, 1] for which some torque-free collective keeps every
    rotor inside its limits; the collective is then the demanded one, moved only as far as
    needed; yaw is finally scaled by the largest beta in [0, 1] that fits.  Without
    saturation both modes return the same speeds.

A failed rotor has its column removed from C_A before the pseudo-inverse is recomputed; it
is commanded to 0 rad/s and produces nothing.

The compiled mixers (``clip_row``, ``prioritized_row``) work on a packed float64 vector
(``pack_allocator``) so that the closed-loop kernel and the Python API share one
implementation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..flags import Sat
from ..jit import step_jit, step_jit_inline
from ..validate import count, real, show, vector
from .airframe import Airframe, effectiveness_rank

__all__ = [
    "MODES",
    "MODE_DIRECT",
    "AllocationResult",
    "allocate",
    "allocate_detailed",
    "mixer_matrix",
    "pack_allocator",
    "SAT_ROTOR",
    "SAT_ROLL_PITCH",
    "SAT_THRUST",
    "SAT_YAW",
]

MODES = {"clip": 0, "prioritized": 1}
#: not a scenario choice: the rotor speeds come from the controller state (``direct_row``,
#: ``octopid.gym`` with rotor-speed actions) and the mixer is bypassed
MODE_DIRECT = 2

# saturation flag bits returned by _allocate (values from flags.Sat, their one definition)
SAT_ROTOR = int(Sat.ROTOR)  # a rotor was at (or clipped to) a limit
SAT_ROLL_PITCH = int(Sat.ALLOC_ROLL_PITCH)  # prioritized: roll/pitch demand scaled down
SAT_THRUST = int(Sat.ALLOC_THRUST)  # prioritized: collective moved away from the demand
SAT_YAW = int(Sat.ALLOC_YAW)  # prioritized: yaw demand scaled down

# packed allocator layout: [n, w_min, w_max, M (n x 4 row-major), active (n)]
A_N = 0
A_WMIN = 1
A_WMAX = 2
A_M = 3


def mixer_matrix(effectiveness, failed_rotors=(), column_scale=None) -> np.ndarray:
    """Pseudo-inverse mixer (n x 4), eq. 19: ``C_A^T (C_A C_A^T)^-1``.

    Columns of failed rotors (0-based indices) are removed before the inversion; their rows
    in the returned matrix are zero.  ``column_scale`` (n values, > 0 for every rotor that
    has not failed) multiplies the columns of C_A first: a rotor that keeps only part of its
    effectiveness (``octopid.world.faults``, kind ``loss``).  Then ``C_A diag(column_scale) M
    = I``.

    Raises
    ------
    ValueError
        If a failed index is out of range, ``column_scale`` is malformed, or the remaining
        rotors cannot produce thrust, roll, pitch and yaw independently (rank of the reduced
        C_A below 4).
    """
    C = np.asarray(effectiveness, dtype=float)
    n = C.shape[1]
    failed = _failed_set(failed_rotors, n)
    if column_scale is not None:
        C = C * _column_scale(column_scale, n, failed)[None, :]
    active = np.array([k not in failed for k in range(n)])
    Ca = C[:, active]
    rank = effectiveness_rank(Ca)
    if rank < 4:
        raise ValueError(
            f"failed_rotors: got {sorted(k + 1 for k in failed)} (1-based); the remaining "
            f"rotors give C_A of rank {rank}, expected 4: thrust, roll, pitch and yaw can no "
            "longer be controlled independently"
        )
    M = np.zeros((n, 4))
    M[active] = Ca.T @ np.linalg.inv(Ca @ Ca.T)
    return M


def _failed_set(failed_rotors, n):
    failed = set()
    for k in failed_rotors:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 0 <= k < n:
            raise ValueError(
                f"failed_rotors: got {k!r}; expected a 0-based rotor index in 0..{n - 1}"
            )
        failed.add(int(k))
    return failed


def _column_scale(column_scale, n, failed):
    try:
        c = np.array(column_scale, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"column_scale: got {column_scale!r}; expected {n} numbers") from None
    if c.shape != (n,):
        raise ValueError(f"column_scale: got shape {c.shape}; expected ({n},), one per rotor")
    bad = [k for k in range(n) if not (math.isfinite(c[k]) and (c[k] > 0.0 or k in failed))]
    if bad:
        raise ValueError(
            f"column_scale: got {c.tolist()}; expected finite values > 0 for every rotor that "
            f"has not failed (bad at 0-based {bad}; list a rotor with no effectiveness left "
            "in failed_rotors)"
        )
    return c


def pack_allocator(airframe, failed_rotors=(), column_scale=None) -> np.ndarray:
    """Packed float64 allocator vector for the compiled kernels.

    ``column_scale``: see :func:`mixer_matrix` (the allocator then inverts the scaled C_A).
    """
    n = airframe.n_rotors
    M = mixer_matrix(airframe.effectiveness, failed_rotors, column_scale)
    failed = _failed_set(failed_rotors, n)
    v = np.zeros(A_M + 5 * n)
    v[A_N] = n
    v[A_WMIN] = airframe.speed_min_rad_s
    v[A_WMAX] = airframe.speed_max_rad_s
    v[A_M : A_M + 4 * n] = M.ravel()
    v[A_M + 4 * n :] = [0.0 if k in failed else 1.0 for k in range(n)]
    return v


# --------------------------------------------------------------------------------------------
# Compiled core
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _interval(c1, a, c2, b, d, allocs, row, act, lo, hi, n):
    """Interval [v_lo, v_hi] of scalars v with lo <= c1 a_k + c2 b_k + v d_k <= hi for every
    active rotor k (``allocs[row, act + k] != 0``; empty when v_lo > v_hi)."""
    v_lo = -math.inf
    v_hi = math.inf
    for k in range(n):
        if allocs[row, act + k] == 0.0:
            continue
        base = c1 * a[k] + c2 * b[k]
        dk = d[k]
        if dk > 0.0:
            v_lo = max(v_lo, (lo - base) / dk)
            v_hi = min(v_hi, (hi - base) / dk)
        elif dk < 0.0:
            v_lo = max(v_lo, (hi - base) / dk)
            v_hi = min(v_hi, (lo - base) / dk)
        elif base < lo or base > hi:
            return math.inf, -math.inf
    return v_lo, v_hi


@njit(cache=True, error_model="numpy", inline="always")
def _row_limits(allocs, row):
    """``(n, lo, hi, act)`` of the packed allocator ``allocs[row]``: the rotor count, the
    squared speed limits ``w_min^2``, ``w_max^2`` and the offset of the active flags, which
    follow the n x 4 mixer matrix."""
    n = int(allocs[row, A_N])
    wmin = allocs[row, A_WMIN]
    wmax = allocs[row, A_WMAX]
    return n, wmin * wmin, wmax * wmax, A_M + 4 * n


@step_jit_inline
def clip_row(gamma, allocs, row, w_out):
    """``allocation.mode = "clip"``: rotor speeds (rad/s) into ``w_out`` for
    ``gamma = [f_T, tau_phi, tau_theta, tau_psi]``, eq. 20 then eq. 22 on every rotor
    independently.

    ``allocs[row]`` is the packed allocator (``pack_allocator``; the rows of a fault
    sequence are indexed, never sliced).  Returns the saturation flags (``SAT_*`` bits; 0
    when every rotor is strictly inside its limits).  The two mixers are two functions, so a
    flight kernel compiles only the one its flights use (``kernel.spec``), and so does the
    Python API (:func:`allocate`).
    """
    n, lo, hi, act = _row_limits(allocs, row)
    T = gamma[0]
    flags = 0
    for k in range(n):
        if allocs[row, act + k] == 0.0:
            w_out[k] = 0.0
            continue
        m = A_M + 4 * k
        U = allocs[row, m] * T + allocs[row, m + 1] * gamma[1] + allocs[row, m + 2] * gamma[2]
        U += allocs[row, A_M + 4 * k + 3] * gamma[3]
        if U >= hi:
            U = hi
            flags |= SAT_ROTOR
        elif U <= lo:
            U = lo
            flags |= SAT_ROTOR
        w_out[k] = math.sqrt(U)
    return flags


@step_jit_inline
def prioritized_row(gamma, allocs, row, w_out, u_rp, u_y, m0):
    """``allocation.mode = "prioritized"``: roll/pitch > thrust > yaw (the arguments and
    result of :func:`clip_row`; ``u_rp``, ``u_y``, ``m0`` scratch arrays of length n)."""
    n, lo, hi, act = _row_limits(allocs, row)
    T = gamma[0]
    # prioritized: roll/pitch > thrust > yaw.  u_y holds the unit-yaw column allocs[row, A_M + :, 3].
    inside = True
    Y = gamma[3]
    for k in range(n):
        m0[k] = allocs[row, A_M + 4 * k]
        u_rp[k] = allocs[row, A_M + 4 * k + 1] * gamma[1] + allocs[row, A_M + 4 * k + 2] * gamma[2]
        u_y[k] = allocs[row, A_M + 4 * k + 3]
        if allocs[row, act + k] != 0.0:
            U = m0[k] * T + u_rp[k] + u_y[k] * Y
            if U <= lo or U >= hi:
                inside = False
    if inside:
        for k in range(n):
            w_out[k] = math.sqrt(m0[k] * T + u_rp[k] + u_y[k] * Y) if allocs[row, act + k] != 0.0 else 0.0
        return 0
    flags = SAT_ROTOR
    # 1. roll/pitch: the largest alpha in [0, 1] for which a torque-free collective fits
    #    (bisection; the feasible set is convex and contains alpha = 0)
    s_lo, s_hi = _interval(1.0, u_rp, 0.0, m0, m0, allocs, row, act, lo, hi, n)
    alpha = 1.0
    if s_lo > s_hi:
        flags |= SAT_ROLL_PITCH
        a_ok = 0.0
        a_bad = 1.0
        for _ in range(64):  # to the last bit: tiny input changes give tiny output changes
            mid = 0.5 * (a_ok + a_bad)
            if mid == a_ok or mid == a_bad:
                break
            sl, sh = _interval(mid, u_rp, 0.0, m0, m0, allocs, row, act, lo, hi, n)
            if sl <= sh:
                a_ok = mid
            else:
                a_bad = mid
        alpha = a_ok
        s_lo, s_hi = _interval(alpha, u_rp, 0.0, m0, m0, allocs, row, act, lo, hi, n)
    # 2. thrust: the demand, moved only as far as the torque-free collective must.  Yaw is
    #    never given up to gain thrust: with the paper's airframe the rotors make at most
    #    +-0.63 N m of yaw at hover, and trading it for thrust let the vehicle spin up
    #    (docs/model.md).
    s = T
    if s < s_lo:
        s = s_lo
        flags |= SAT_THRUST
    elif s > s_hi:
        s = s_hi
        flags |= SAT_THRUST
    # 3. yaw: the feasible yaw torque closest to the demand (the interval holds 0, so this
    #    scales the demand by some beta in [0, 1])
    y_lo, y_hi = _interval(alpha, u_rp, s, m0, u_y, allocs, row, act, lo, hi, n)
    y = min(max(Y, y_lo), y_hi)
    if y != Y:
        flags |= SAT_YAW
    for k in range(n):
        if allocs[row, act + k] == 0.0:
            w_out[k] = 0.0
            continue
        U = alpha * u_rp[k] + s * m0[k] + y * u_y[k]
        U = min(max(U, lo), hi)
        w_out[k] = math.sqrt(U)
    return flags


@njit(cache=True, error_model="numpy", inline="always")
def direct_row(w_in, off, allocs, row, w_out):
    """``MODE_DIRECT``: ``w_out[k] = w_in[off + k]`` clipped to ``[w_min, w_max]`` (rad/s).

    A rotor the mixer row knows to be failed is commanded 0 rad/s, as by :func:`clip_row`.
    Returns ``SAT_ROTOR`` when a command is at (or clipped to) a limit, else 0.
    """
    n = int(allocs[row, A_N])
    wmin = allocs[row, A_WMIN]
    wmax = allocs[row, A_WMAX]
    act = A_M + 4 * n
    flags = 0
    for k in range(n):
        if allocs[row, act + k] == 0.0:
            w_out[k] = 0.0
            continue
        w = w_in[off + k]
        if w >= wmax:
            w = wmax
            flags |= SAT_ROTOR
        elif w <= wmin:
            w = wmin
            flags |= SAT_ROTOR
        w_out[k] = w
    return flags


@step_jit
def _allocate_clip(gamma, alloc, w_out):
    """:func:`clip_row` for one 1-D packed allocator ``alloc``."""
    return clip_row(gamma, alloc.reshape((1, alloc.shape[0])), 0, w_out)


@step_jit
def _allocate_prioritized(gamma, alloc, w_out, u_rp, u_y, m0):
    """:func:`prioritized_row` for one 1-D packed allocator ``alloc``."""
    return prioritized_row(gamma, alloc.reshape((1, alloc.shape[0])), 0, w_out, u_rp, u_y, m0)


def _allocate(gamma, alloc, mode, w_out):
    """The mixer of ``mode`` (0 clip, 1 prioritized) for one 1-D packed allocator ``alloc``;
    the mode is chosen here, in Python, so a process compiles only the mixer it uses."""
    if mode == 0:
        return _allocate_clip(gamma, alloc, w_out)
    n = w_out.shape[0]
    return _allocate_prioritized(gamma, alloc, w_out, np.empty(n), np.empty(n), np.empty(n))


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------


class AllocationResult(NamedTuple):
    """Output of :func:`allocate_detailed`."""

    rotor_speeds_rad_s: np.ndarray
    saturated: bool
    flags: int
    achieved: np.ndarray  # [f_T, tau_phi, tau_theta, tau_psi] the speeds really produce


def _mode_code(mode):
    try:
        return MODES[mode]
    except (KeyError, TypeError):
        raise ValueError(
            f"mode: got {mode!r}; expected one of {', '.join(repr(m) for m in MODES)}"
        ) from None


def _check_failed(failed_rotors, n):
    expected = f"a sequence of distinct 0-based rotor indices in 0..{n - 1}"
    if isinstance(failed_rotors, str | bytes | dict) or not hasattr(failed_rotors, "__iter__"):
        raise ValueError(f"failed_rotors: got {show(failed_rotors)}; expected {expected}")
    items = list(failed_rotors)
    if len(items) > n:
        raise ValueError(f"failed_rotors: got {len(items)} indices; expected {expected}")
    ks = [count("failed_rotors", k, lo=0, hi=n - 1) for k in items]
    if len(set(ks)) != len(ks):
        raise ValueError(f"failed_rotors: got {show(items)} (an index twice); expected {expected}")
    return tuple(ks)


def allocate_detailed(airframe, thrust_N, torques_Nm, mode="clip", failed_rotors=()):
    """Like :func:`allocate`, also returning the saturation flags and the achieved wrench.

    Raises
    ------
    ValueError
        If an argument is invalid (the message names it, the value and what was expected).
    """
    if not isinstance(airframe, Airframe):
        raise ValueError(f"airframe: got {show(airframe)}; expected an octopid Airframe")
    code = _mode_code(mode)
    T = real("thrust_N", thrust_N, expected="a finite number of newtons", limit=math.inf)
    try:
        tau = np.asarray(torques_Nm, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"torques_Nm: got {show(torques_Nm)}; expected (3,) [roll, pitch, "
                         "yaw] numbers") from None
    if tau.shape != (3,):
        raise ValueError(f"torques_Nm: got shape {tau.shape}; expected (3,) [roll, pitch, yaw]")
    if not np.all(np.isfinite(tau)):
        raise ValueError(f"torques_Nm: got {tau.tolist()}; expected finite values")
    tau = vector("torques_Nm", torques_Nm, 3, limit=math.inf)
    failed = _check_failed(failed_rotors, airframe.n_rotors)
    alloc = pack_allocator(airframe, failed)
    n = airframe.n_rotors
    gamma = np.array([T, tau[0], tau[1], tau[2]])
    w = np.empty(n)
    flags = _allocate(gamma, alloc, code, w)
    achieved = airframe.effectiveness @ (w * w)
    return AllocationResult(w, flags != 0, int(flags), achieved)


def allocate(airframe, thrust_N, torques_Nm, mode="clip", failed_rotors=()) -> np.ndarray:
    """Rotor speeds (rad/s) that realise a total thrust and body torques (eq. 18-22).

    Parameters
    ----------
    airframe : Airframe
    thrust_N : float
        Demanded total thrust f_T.
    torques_Nm : array_like, shape (3,)
        Demanded ``[tau_phi, tau_theta, tau_psi]``.
    mode : {"clip", "prioritized"}
        Saturation handling, see the module docstring.
    failed_rotors : sequence of int
        0-based indices of failed rotors (their speed is 0).

    Returns
    -------
    ndarray, shape (n_rotors,)
    """
    return allocate_detailed(airframe, thrust_N, torques_Nm, mode, failed_rotors)[0]
