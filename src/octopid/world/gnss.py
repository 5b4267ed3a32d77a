r"""GNSS receiver: position and velocity fixes at ``rate_hz`` with latency and outages.

Model
-----
A fix is taken at every ``every``-th control step ``k`` (``t_v = k ts``, its time of
validity; ``1 / (rate_hz ts)`` must be an integer, so fixes fall exactly at ``t = j / rate``
from t = 0).  It holds the true position and velocity at ``t_v`` plus errors:

* per axis a first-order Gauss-Markov process, exactly discretised at the fix period
  ``T = every ts``: ``e_{j+1} = a e_j + sigma sqrt(1 - a^2) n_j``, ``a = exp(-T / tau)``,
  started from its stationary distribution ``N(0, sigma^2)``, so the sampled error has
  variance sigma^2 and autocorrelation ``exp(-|l| T / tau)`` at lag l;
* position: ``sigma_h`` / ``tau_h`` on x and y, ``sigma_v`` / ``tau_v`` on z;
* velocity: likewise with its own sigma and tau (tau = 0: white from fix to fix).

The fix becomes available ``latency_s`` after ``t_v`` (``latency_s`` an integer multiple of
ts, so exactly: the fix output at step ``k`` has ``t_v = k ts - latency_s``); a ring buffer
holds the fixes in transit.  ``gnss_sample`` writes the latest available fix with its time of
validity and a valid flag, held between fixes.

Outages: windows ``[t0, t1)`` of validity time (t1 > t0).  A fix whose ``t_v`` falls in one
has no solution: it is released like any other (``t_v`` set, valid = 0), its position and
velocity entries keep the last valid fix's numbers (zeros before the first), and
``gnss_sample`` returns 0.  The error processes run on through an outage (the receiver's
error sources do not stop), so the fixes after it do not depend on whether there was one.

Random draws per fix (stream ``STREAM_GNSS``), each only if its sigma > 0: the position
errors x, y, z then the velocity errors x, y, z (advancing the processes after the fix is
formed).  At start (``gnss_init``): the stationary draws in the same order.  Before the first
fix arrives the output is all zeros with valid = 0 and ``gnss_sample`` returns 0.

No antenna lever arm, no multipath jumps and no loss of RTK fix (a fix-float transition) are
modelled.

Profiles (``gnss_profile``; 1 sigma per axis)
---------------------------------------------
``ideal``
    no errors, no latency: the truth at 10 Hz.
``m9n`` (u-blox NEO-M9N data sheet UBX-19014285: horizontal position accuracy 1.5 m CEP,
velocity accuracy 0.05 m/s, up to 25 Hz)
    sigma_h = 1.5 / 1.1774 = 1.27 m (CEP of a circular normal is 1.1774 sigma); vertical
    twice that, 2.55 m (the data sheet gives no vertical figure; twice the horizontal is the
    usual GNSS geometry ratio); correlation time 60 s horizontal and vertical (not in the
    data sheet: single-frequency errors are dominated by ionosphere and multipath, correlated
    over minutes; an assumption); velocity 0.05 m/s horizontal, 0.1 m/s vertical, white.
    Latency 0.11 s: PX4 EKF2's default ``EKF2_GPS_DELAY`` = 110 ms (the receiver does not
    specify its own).  10 Hz.
``f9p-rtk`` (u-blox ZED-F9P data sheet UBX-17051259: RTK 0.01 m + 1 ppm CEP horizontal,
0.01 m + 1 ppm R50 vertical, velocity 0.05 m/s)
    sigma_h = 0.01 / 1.1774 = 0.0085 m, sigma_v = 0.017 m (R50 of a 1-D normal is 0.674
    sigma: 0.01 / 0.674 = 0.015 m, plus the 1 ppm of a 2 km baseline, rounded up); tau 10 s
    (an assumption: RTK residuals are multipath, correlated over seconds); velocity as
    ``m9n``; latency 0.11 s (EKF2's default as above); 10 Hz.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..jit import step_jit_inline
from ._check import finite_float
from ._suite import axes, gauss_markov, profile_lookup, sample_every, steps_of
from .rng import STREAM_GNSS, _normal, seed_state

__all__ = [
    "GNSS_PROFILES",
    "gnss_init",
    "gnss_param_size",
    "gnss_profile",
    "gnss_sample",
    "gnss_state_size",
    "new_gnss_state",
    "pack_gnss",
]

# ---- packed parameters -------------------------------------------------------------------
GNSS_TS = 0  # control step, s
GNSS_EVERY = 1  # control steps per fix
GNSS_DT = 2  # fix period T, s
GNSS_LATENCY_STEPS = 3  # L, control steps from validity to availability
GNSS_LATENCY_S = 4  # L ts, s
GNSS_NSLOT = 5  # ring slots: L // every + 1
GNSS_SIGMA = 6  # 6 GM sd: position x, y, z, velocity x, y, z
GNSS_TAU = 12  # 6 correlation times, s (0 = white)
GNSS_A = 18  # 6 exp(-T / tau)
GNSS_Q = 24  # 6 sigma sqrt(1 - a^2)
GNSS_NOUTAGE = 30  # number of outage windows
GNSS_OUTAGES = 31  # 2 per window: t0, t1 (s, validity time, [t0, t1))


def gnss_param_size(n_outages) -> int:
    """Length of the packed GNSS vector with ``n_outages`` windows."""
    return GNSS_OUTAGES + 2 * int(n_outages)


# ---- state --------------------------------------------------------------------------------
GNSS_S_ERR = 0  # 6 current errors (position xyz, velocity xyz)
GNSS_S_HEAD = 6  # ring slot the next fix is written to
GNSS_S_TAIL = 7  # ring slot of the oldest fix in transit
GNSS_S_PENDING = 8  # fixes in transit
GNSS_S_OUT = 9  # GNSS_OUT_SIZE held output
GNSS_S_NFIX = 17  # valid fixes released
GNSS_S_NLOST = 18  # fixes released without a solution (outages)
GNSS_S_RING = 19  # nslot x GNSS_SLOT
GNSS_SLOT = 8  # a fix in transit: validity step, valid, position 3, velocity 3

# ---- output --------------------------------------------------------------------------------
GNSS_OUT_POS = 0  # 3 m, world
GNSS_OUT_VEL = 3  # 3 m/s, world
GNSS_OUT_T_VALID = 6  # s, time of validity
GNSS_OUT_VALID = 7  # 1 = fix, 0 = no fix (outage, or none arrived yet)
GNSS_OUT_SIZE = 8


def _p(sh, tauh, sv, tauv, vh, vv, vtau, latency, rate=10.0):
    return {"pos_sigma_h": sh, "pos_tau_h_s": tauh, "pos_sigma_v": sv, "pos_tau_v_s": tauv,
            "vel_sigma_h": vh, "vel_sigma_v": vv, "vel_tau_s": vtau, "latency_s": latency,
            "rate_hz": rate}


_CEP = 1.1774  # CEP / sigma of a circular normal: sqrt(2 ln 2)

GNSS_PROFILES = {
    "ideal": _p(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "m9n": _p(1.5 / _CEP, 60.0, 2.0 * 1.5 / _CEP, 60.0, 0.05, 0.1, 0.0, 0.11),
    "f9p-rtk": _p(0.01 / _CEP, 10.0, 0.017, 10.0, 0.05, 0.1, 0.0, 0.11),
}


def gnss_profile(name) -> dict:
    """Keyword arguments of :func:`pack_gnss` (all but ``ts``, ``outages``, ``duration_s``) for
    ``ideal``, ``m9n`` or ``f9p-rtk`` (numbers and sources in the module docstring)."""
    return profile_lookup("gnss", name, GNSS_PROFILES)


def _outages(value):
    if value is None:
        return []
    try:
        rows = [tuple(w) for w in value]
    except TypeError:
        raise ValueError(f"outages: got {value!r}; expected a list of [t0, t1) windows in s") from None
    out = []
    for i, w in enumerate(rows):
        if len(w) != 2:
            raise ValueError(f"outages[{i}]: got {list(w)!r}; expected [t0, t1]")
        t0 = finite_float(f"outages[{i}].t0", w[0], minimum=0.0, what="a finite start time in s")
        t1 = finite_float(f"outages[{i}].t1", w[1], what="a finite end time in s")
        if not t1 > t0:
            raise ValueError(f"outages[{i}]: got [{w[0]!r}, {w[1]!r}]; expected an end t1 > the start t0")
        out.append((t0, t1))
    return out


def pack_gnss(*, ts, rate_hz=10.0, latency_s=0.0, pos_sigma_h=0.0, pos_tau_h_s=0.0, pos_sigma_v=0.0,
              pos_tau_v_s=0.0, vel_sigma_h=0.0, vel_sigma_v=0.0, vel_tau_s=0.0, outages=None,
              duration_s=None) -> np.ndarray:
    """Pack the GNSS model for :func:`gnss_sample` (``gnss_param_size(len(outages))`` float64).

    Parameters
    ----------
    ts : float
        Control step, s (> 0).
    rate_hz : float
        Fix rate; ``1 / (rate_hz ts)`` must be an integer (default 10 Hz).
    latency_s : float
        Time from validity to availability, s (>= 0, an integer multiple of ts).
    pos_sigma_h, pos_sigma_v : float
        Stationary sd of the horizontal (x, y) and vertical (z) position errors, m (>= 0).
    pos_tau_h_s, pos_tau_v_s : float
        Their correlation times, s (>= 0; 0 = white from fix to fix).
    vel_sigma_h, vel_sigma_v, vel_tau_s : float
        The same for the velocity errors, m/s and s (one correlation time).
    outages : list of (t0, t1) or None
        Windows of validity time without a fix, ``t0 >= 0``, ``t1 > t0``.
    duration_s : float or None
        The flight's duration, if known: then ``latency_s`` must be shorter than it.
    """
    every = sample_every("rate_hz", rate_hz, ts)
    h = float(ts)
    dt = every * h
    lat = steps_of("latency_s", latency_s, h)
    if duration_s is not None:
        d = finite_float("duration_s", duration_s, minimum=0.0, strict=True, what="a finite duration in s")
        if lat * h >= d:
            raise ValueError(f"latency_s: got {latency_s!r}; expected less than the flight's duration "
                             f"{d!r} s (no fix would ever arrive)")
    sig = np.concatenate([axes("pos_sigma_h", pos_sigma_h, minimum=0.0)[:2],
                          axes("pos_sigma_v", pos_sigma_v, minimum=0.0)[:1],
                          axes("vel_sigma_h", vel_sigma_h, minimum=0.0)[:2],
                          axes("vel_sigma_v", vel_sigma_v, minimum=0.0)[:1]])
    tau = np.concatenate([axes("pos_tau_h_s", pos_tau_h_s, minimum=0.0)[:2],
                          axes("pos_tau_v_s", pos_tau_v_s, minimum=0.0)[:1],
                          axes("vel_tau_s", vel_tau_s, minimum=0.0)])
    a, q = gauss_markov(sig, tau, dt)
    win = _outages(outages)
    p = np.zeros(gnss_param_size(len(win)))
    p[GNSS_TS] = h
    p[GNSS_EVERY] = every
    p[GNSS_DT] = dt
    p[GNSS_LATENCY_STEPS] = lat
    p[GNSS_LATENCY_S] = lat * h
    p[GNSS_NSLOT] = lat // every + 1
    p[GNSS_SIGMA:GNSS_SIGMA + 6] = sig
    p[GNSS_TAU:GNSS_TAU + 6] = tau
    p[GNSS_A:GNSS_A + 6] = a
    p[GNSS_Q:GNSS_Q + 6] = q
    p[GNSS_NOUTAGE] = len(win)
    for i, (t0, t1) in enumerate(win):
        p[GNSS_OUTAGES + 2 * i] = t0
        p[GNSS_OUTAGES + 2 * i + 1] = t1
    return p


def _check_params(params):
    a = np.ascontiguousarray(params, dtype=float)
    if a.ndim != 1 or a.shape[0] < GNSS_OUTAGES or a.shape[0] != gnss_param_size(a[GNSS_NOUTAGE]):
        raise ValueError(f"gnss params: got shape {a.shape}; expected a vector from pack_gnss")
    return a


def gnss_state_size(params) -> int:
    """Length of the GNSS state: ``GNSS_S_RING + GNSS_SLOT nslot``."""
    return GNSS_S_RING + GNSS_SLOT * int(_check_params(params)[GNSS_NSLOT])


@njit(cache=True, error_model="numpy")
def gnss_init(params, state, rng):
    """Start the GNSS state: empty ring, stationary errors drawn from ``rng``."""
    for k in range(state.shape[0]):
        state[k] = 0.0
    for i in range(6):
        sd = params[GNSS_SIGMA + i]
        if sd > 0.0:
            state[GNSS_S_ERR + i] = sd * _normal(rng)


def new_gnss_state(params, seed, stream=STREAM_GNSS):
    """``(state, rng)``: the state started by :func:`gnss_init` from ``seed_state(seed,
    stream)``, and that generator for :func:`gnss_sample`."""
    p = _check_params(params)
    rng = seed_state(seed, stream)
    st = np.zeros(gnss_state_size(p))
    gnss_init(p, st, rng)
    return st, rng


@njit(cache=True, error_model="numpy", inline="always")
def _in_outage(params, t):
    for i in range(int(params[GNSS_NOUTAGE])):
        if params[GNSS_OUTAGES + 2 * i] <= t < params[GNSS_OUTAGES + 2 * i + 1]:
            return True
    return False


@step_jit_inline
def gnss_sample(params, state, rng, step, s, out):
    """GNSS output at control step ``step`` (``t = step ts``) into ``out`` (``GNSS_OUT_SIZE``).

    ``s`` is the true 12-state at this step.  Returns 1 if a new valid fix became available
    at this step, else 0 (``out`` holds the latest released fix; its ``GNSS_OUT_VALID`` says
    whether that one had a solution).
    """
    every = int(params[GNSS_EVERY])
    nslot = int(params[GNSS_NSLOT])
    ts = params[GNSS_TS]
    if step % every == 0:  # take a fix valid now, put it in transit
        w = GNSS_S_RING + GNSS_SLOT * int(state[GNSS_S_HEAD])
        state[w] = step
        state[w + 1] = 0.0 if _in_outage(params, step * ts) else 1.0
        for i in range(6):
            state[w + 2 + i] = s[i] + state[GNSS_S_ERR + i]
        head = int(state[GNSS_S_HEAD]) + 1
        state[GNSS_S_HEAD] = 0 if head == nslot else head
        state[GNSS_S_PENDING] += 1.0
        for i in range(6):
            q = params[GNSS_Q + i]
            if q > 0.0:
                state[GNSS_S_ERR + i] = params[GNSS_A + i] * state[GNSS_S_ERR + i] + q * _normal(rng)
    new = 0
    lat = int(params[GNSS_LATENCY_STEPS])
    if state[GNSS_S_PENDING] > 0.0:
        r = GNSS_S_RING + GNSS_SLOT * int(state[GNSS_S_TAIL])
        if int(state[r]) + lat <= step:  # the oldest fix in transit arrives
            valid = state[r + 1]
            state[GNSS_S_OUT + GNSS_OUT_T_VALID] = state[r] * ts
            state[GNSS_S_OUT + GNSS_OUT_VALID] = valid
            if valid != 0.0:
                for i in range(6):
                    state[GNSS_S_OUT + i] = state[r + 2 + i]
                state[GNSS_S_NFIX] += 1.0
                new = 1
            else:
                state[GNSS_S_NLOST] += 1.0
            tail = int(state[GNSS_S_TAIL]) + 1
            state[GNSS_S_TAIL] = 0 if tail == nslot else tail
            state[GNSS_S_PENDING] -= 1.0
    for i in range(GNSS_OUT_SIZE):
        out[i] = state[GNSS_S_OUT + i]
    return new
