r"""World-frame wind: mean wind + Dryden turbulence + discrete 1-cosine gusts.

``wind(t) = mean + R_t [u_g, v_g, w_g](t) + sum_j gust_j(t)``  (m/s, world axes, z up)

Dryden turbulence (MIL-F-8785C Sec. 3.7; MIL-HDBK-1797 Sec. 4.9.3 and App. A, low altitude)
-----------------------------------------------------------------------------------------
* Low-altitude scales (h < 1000 ft, h in ft):
  ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``,
  ``sigma_w = 0.1 W_20``, ``sigma_u / sigma_w = sigma_v / sigma_w = 1 / (0.177 + 0.000823 h)^0.4``,
  with the wind speed at 20 ft ``W_20`` = 15 / 30 / 45 knots for light / moderate / severe.
  The altitude is clamped below to ``H_MIN_FT = 10 ft`` (3.048 m): the forms are not meant
  for the ground layer (``L_w = h`` would go to zero) and the vehicle may fly or stand near
  the ground.  Above 1000 ft the medium/high-altitude model would apply; it is not
  implemented, so such altitudes are rejected.  The parameters are evaluated once, at
  ``altitude_m``, and held for the flight.
* Forming filters (MIL-F-8785C), ``T = L / V``::

      H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)
      H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2     (w alike)

* PSD convention: one-sided in rad/s, ``Phi(omega) = |H(i omega)|^2`` and
  ``integral_0^inf Phi d omega = sigma^2`` (``dryden_psd``).  With that convention the
  filters are driven by white noise of two-sided intensity pi (``E n(t) n(t') = pi delta``).
  We drive them with unit-intensity noise instead and realise ``sqrt(pi) H(s)``, so the
  output variance is exactly sigma^2:

      u:     dx/dt = (-x + n) / T,                     u = sigma sqrt(2 T) x
      v, w:  dx1/dt = (-x1 + n) / T,  dx2/dt = (x1 - x2) / T,
             v = sigma sqrt(T) (sqrt(3) x1 + (1 - sqrt(3)) x2)

  (``(1 + sqrt(3) T s)/(1 + T s)^2 = sqrt(3)/(1 + T s) + (1 - sqrt(3))/(1 + T s)^2``: the
  zero sits in the output row, the realisation is strictly proper, no D term.)
* V, the speed that turns the spatial scales into time constants (Taylor's frozen
  turbulence): ``airspeed = "vehicle"``: the vehicle's airspeed relative to the mean wind,
  ``max(|v - mean|, airspeed_floor_m_s)``, each control period, on a normalised filter state
  whose stationary law does not depend on V (:func:`dryden_coefficients`,
  :func:`wind_advance_at`); ``"mean-wind"``: ``V = max(|mean wind|, airspeed_floor_m_s)``
  held for the flight, or an explicit ``airspeed_m_s``.  The floor (default 1 m/s) keeps the
  time constants finite in calm air.  ``turbulence = "wind"`` takes W_20 from the mean wind
  (:func:`w20_from_mean`, the MIL-F-8785C 3.7.2.3 log profile).
* Exact discretisation at the control period ``ts``: ``x_{k+1} = Phi x_k + G n_k`` with
  ``Phi = expm(A ts)``, ``Qd = integral_0^ts e^{A s} B B^T e^{A^T s} ds`` from Van Loan's
  method (``scipy.linalg.expm`` of ``[[-A, B B^T], [0, A^T]] ts``) and ``G = chol(Qd)``.
  The second state of the 2nd-order filters receives noise of order ``(ts/T)^(3/2)`` only;
  the tests check every entry of ``Qd`` against the closed form (incomplete gamma
  functions) to 1e-9 relative down to ``ts/T = 1e-7``.  The sampled sequence has exactly the
  statistics of the continuous process at the sample times (no Euler error).
* Where the filters are defined: correlation times ``T = L / V`` from ``ts / 4`` to
  ``1e9 ts`` (``T_MIN_TS``, ``T_MAX_TS``).  Below, Van Loan's ``expm`` of ``-A ts`` overflows
  (``ts / T`` > 700) or ``Qd`` of the 2nd-order filters is not numerically positive
  definite (Cholesky fails from ``T = ts / 20``); at ``T = ts / 10`` the discrete filter
  misses stationarity (``Phi P Phi^T + Qd = P``) by 1.3e-6 relative, at ``ts / 5`` by 2.5e-11.
  Above ``1e9 ts`` ``Phi = exp(-ts / T)`` is within 1e-9 of 1 (measured: stationarity to
  2e-16 up to ``1e13 ts``).  ``pack_wind`` refuses a turbulent component outside with one
  ValueError naming the length scale and the airspeed.
* No start-up transient: the filter state is drawn from its stationary distribution
  ``N(0, P)``, ``A P + P A^T + B B^T = 0`` (``scipy.linalg.solve_continuous_lyapunov``),
  as ``x_0 = chol(P) n`` in ``wind_init``.
* Axes: u along the mean wind's horizontal direction (world x if the horizontal mean wind
  is zero), v horizontal and 90 deg to the left of u, w vertical (up).

Discrete gusts (MIL-HDBK-1797 "1-cosine" gust, full rise and return)
---------------------------------------------------------------------
``gust(t) = peak/2 (1 - cos(2 pi (t - start) / duration))`` for
``start <= t <= start + duration``, else 0; ``peak`` is a world 3-vector (m/s) reached at
``t = start + duration/2`` (the handbook's gust length d_m is half the duration times the
airspeed).  Gusts add up.

Compiled interface
------------------
``wind_init(wp, ws, rng)`` draws the stationary filter state, ``wind_sample(wp, ws, t,
out3)`` writes the wind at time ``t`` (turbulence from the current filter state; mean and
gusts at ``t``), ``wind_advance(wp, ws, rng)`` moves the filters on by one ``ts``.  Without
turbulence the generator is never drawn from and the filter state stays zero; with zero mean,
no turbulence and no gusts ``wind_sample`` writes exact zeros.  The generator should be the
flight's ``STREAM_WIND`` stream (``rng.seed_state(seed, STREAM_WIND)``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import step_jit, step_jit_inline
from ._check import finite_float, finite_vector
from .dryden import (  # noqa: F401  (the turbulence parameters, importable from here as before)
    FT_M,
    H_MAX_FT,
    H_MIN_FT,
    INTENSITIES,
    KNOT_M_S,
    dryden_parameters,
    dryden_parameters_w20,
    dryden_psd,
    w20_from_mean,
)
from .rng import STREAM_WIND, _normal, seed_state

__all__ = [
    "INTENSITIES",
    "T_MIN_TS",
    "T_MAX_TS",
    "turbulence_inputs",
    "WIND_STATE_SIZE",
    "dryden_coefficients",
    "w20_from_mean",
    "wind_advance_at",
    "dryden_parameters",
    "dryden_psd",
    "pack_wind",
    "wind_series",
    "wind_state_size",
]


# one filter block (u, v or w) inside the packed wind vector
FB_ORDER = 0  # 1 or 2
FB_STATE = 1  # offset of the block's state in the wind state vector
FB_PHI = 2  # 2x2 row-major (order 1: entry 0 only)
FB_G = 6  # 2x2 row-major, lower triangular, G G^T = Qd
FB_C = 10  # output row, 2 entries
FB_S0 = 12  # 2x2 row-major, lower triangular, S0 S0^T = P (stationary covariance)
FB_SIZE = 16

# one gust row
GUST_START = 0
GUST_DURATION = 1
GUST_PEAK = 2  # 3 entries, world m/s
GUST_SIZE = 5

# packed wind vector
W_TURB = 0  # 1.0 turbulence on, 0.0 off
W_TS = 1  # control period the filters are discretised for, s
W_AIRSPEED = 2  # V used for the time constants, m/s
W_MEAN = 3  # mean wind, world, 3 entries
W_ROT = 6  # (u, v, w) axes -> world, 3x3 row-major (columns e_u, e_v, e_w)
W_SIGMA = 15  # sigma_u, sigma_v, sigma_w, m/s
W_LENGTH = 18  # L_u, L_v, L_w, m
W_FILTER = 21  # three filter blocks (u, v, w) of FB_SIZE
W_COUPLED = W_FILTER + 3 * FB_SIZE  # 69: 1.0 when V follows the vehicle's airspeed each step
W_FLOOR = W_COUPLED + 1  # 70: the floor of V, m/s
W_NGUST = W_FLOOR + 1  # 71
W_GUST = W_NGUST + 1  # gust rows of GUST_SIZE

WIND_STATE_SIZE = 5  # u: 1 state, v: 2, w: 2
_STATE_OFFSET = (0, 1, 3)
_ORDER = (1, 2, 2)


def wind_state_size() -> int:
    """Length of the wind filter state vector (``WIND_STATE_SIZE``)."""
    return WIND_STATE_SIZE


def _realisation(order, sigma, T):
    """(A, B, C) of ``sqrt(pi) H(s)`` driven by unit-intensity white noise (module docstring)."""
    if order == 1:
        return (np.array([[-1.0 / T]]), np.array([[1.0 / T]]),
                np.array([sigma * math.sqrt(2.0 * T)]))
    A = np.array([[-1.0 / T, 0.0], [1.0 / T, -1.0 / T]])
    B = np.array([[1.0 / T], [0.0]])
    C = sigma * math.sqrt(T) * np.array([math.sqrt(3.0), 1.0 - math.sqrt(3.0)])
    return A, B, C


def _van_loan(A, B, ts):
    """``Phi = expm(A ts)`` and ``Qd = integral_0^ts e^{As} B B^T e^{A^T s} ds`` (Van Loan 1978)."""
    k = A.shape[0]
    M = np.zeros((2 * k, 2 * k))
    M[:k, :k] = -A
    M[:k, k:] = B @ B.T
    M[k:, k:] = A.T
    import scipy.linalg  # here, not at the top: only a turbulent wind needs it (0.25 s to import)

    E = scipy.linalg.expm(M * ts)
    Phi = E[k:, k:].T
    Qd = Phi @ E[:k, k:]
    return Phi, 0.5 * (Qd + Qd.T)


def _discretise(A, B, ts):
    """``(Phi, Qd)`` of ``dx = A x dt + B dW`` sampled every ``ts`` (Van Loan's method)."""
    return _van_loan(A, B, ts)


def _lower_factor(S):
    """Lower-triangular L with L L^T = S (S symmetric positive definite)."""
    return np.linalg.cholesky(S)


def _filter_block(order, offset, sigma, L, V, ts):
    T = L / V
    A, B, C = _realisation(order, sigma, T)
    Phi, Qd = _discretise(A, B, ts)
    import scipy.linalg

    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    P = 0.5 * (P + P.T)
    blk = np.zeros(FB_SIZE)
    blk[FB_ORDER] = order
    blk[FB_STATE] = offset
    if order == 1:
        blk[FB_PHI] = Phi[0, 0]
        blk[FB_G] = math.sqrt(Qd[0, 0])
        blk[FB_C] = C[0]
        blk[FB_S0] = math.sqrt(P[0, 0])
    else:
        blk[FB_PHI : FB_PHI + 4] = Phi.ravel()
        blk[FB_G : FB_G + 4] = _lower_factor(Qd).ravel()
        blk[FB_C : FB_C + 2] = C
        blk[FB_S0 : FB_S0 + 4] = _lower_factor(P).ravel()
    return blk


#: the stationary covariance of the normalised 2nd-order filter state, lower Cholesky factor
#: of [[1/2, 1/4], [1/4, 1/4]] (the limit r -> inf of dryden_coefficients' Qd)
_S0_NORMALISED = (math.sqrt(0.5), 0.0, 0.25 / math.sqrt(0.5), math.sqrt(0.125))


def _filter_block_normalised(order, offset, sigma, L, V, ts):
    """A filter block on the normalised state of :func:`dryden_coefficients` (stationary
    covariance independent of V), its Phi and G at the starting V (the vehicle at rest)."""
    blk = np.zeros(FB_SIZE)
    blk[FB_ORDER] = order
    blk[FB_STATE] = offset
    c = np.zeros(8)
    dryden_coefficients(ts * V / L, order, c)
    blk[FB_PHI : FB_PHI + 4] = c[:4]
    blk[FB_G : FB_G + 4] = c[4:]
    if order == 1:
        blk[FB_C] = sigma
        blk[FB_S0] = 1.0
    else:
        blk[FB_C] = sigma * math.sqrt(3.0)
        blk[FB_C + 1] = sigma * (1.0 - math.sqrt(3.0))
        blk[FB_S0 : FB_S0 + 4] = _S0_NORMALISED
    return blk


def _gust_rows(gusts):
    rows = []
    for j, g in enumerate(gusts):
        where = f"gusts[{j}]"
        if isinstance(g, dict):
            unknown = set(g) - {"start_s", "duration_s", "peak_m_s"}
            if unknown or len(g) != 3:
                raise ValueError(
                    f"{where}: got keys {sorted(g)}; expected start_s, duration_s, peak_m_s"
                )
            start, dur, peak = g["start_s"], g["duration_s"], g["peak_m_s"]
        else:
            try:
                start, dur, peak = g
            except (TypeError, ValueError):
                raise ValueError(
                    f"{where}: got {g!r}; expected (start_s, duration_s, peak_m_s (3 numbers))"
                ) from None
        start = finite_float(f"{where}.start_s", start, minimum=0.0, what="a finite time in s")
        dur = finite_float(f"{where}.duration_s", dur, minimum=0.0, strict=True,
                           what="a finite duration in s")
        pk = finite_vector(f"{where}.peak_m_s", peak, 3)
        rows.append([start, dur, *pk])
    return rows


#: shortest and longest turbulence correlation time ``L / V``, in control periods, for which
#: the discretised forming filters are defined (module docstring)
T_MIN_TS = 0.25
T_MAX_TS = 1e9


def turbulence_inputs(mean_m_s, *, turbulence=None, sigma_m_s=None, length_m=None,
                      altitude_m=10.0, airspeed_floor_m_s=1.0, airspeed_m_s=None, ts,
                      prefix=""):
    """``(sigma, length, V)`` of :func:`pack_wind`'s arguments (same parameters), checked:
    every turbulent component (sigma > 0) has a correlation time ``L / V`` within
    ``[T_MIN_TS ts, T_MAX_TS ts]``.  ``prefix`` goes before every argument name in the
    messages (``"wind."`` for a scenario's keys).

    Raises
    ------
    ValueError
        One line naming the argument(s), the values and what was expected.
    """
    mean = finite_vector(f"{prefix}mean_m_s", mean_m_s, 3)
    h = finite_float("ts", ts, minimum=0.0, strict=True, what="a finite control period in s")
    floor = finite_float(f"{prefix}airspeed_floor_m_s", airspeed_floor_m_s, minimum=0.0,
                         strict=True)
    if airspeed_m_s is None:
        V = max(float(np.linalg.norm(mean)), floor)
        v_key = (f"{prefix}mean_m_s (|mean| = {V:g} m/s)" if V > floor
                 else f"{prefix}airspeed_floor_m_s = {floor:g}")
    else:
        V = finite_float(f"{prefix}airspeed_m_s", airspeed_m_s, minimum=0.0, strict=True)
        v_key = f"{prefix}airspeed_m_s = {V:g}"
    if turbulence == "wind":  # the intensity of the mean wind (MIL-HDBK-1797, W20)
        sigma, length = dryden_parameters_w20(
            w20_from_mean(math.hypot(mean[0], mean[1]), altitude_m), altitude_m)
    elif turbulence is not None:
        sigma, length = dryden_parameters(turbulence, altitude_m)
    elif sigma_m_s is not None:
        sigma, length = dryden_parameters("light", altitude_m)  # for the length scales
    else:
        if length_m is not None:
            raise ValueError(
                f"{prefix}length_m: got {length_m!r} without turbulence; expected turbulence "
                f"or {prefix}sigma_m_s too"
            )
        sigma, length = np.zeros(3), np.ones(3)
    if sigma_m_s is not None:
        sigma = finite_vector(f"{prefix}sigma_m_s", sigma_m_s, 3, minimum=0.0)
    if length_m is not None:
        length = finite_vector(f"{prefix}length_m", length_m, 3)
        if np.any(length <= 0.0):
            raise ValueError(f"{prefix}length_m: got {length.tolist()}; expected every entry "
                             "> 0 (m)")
    for comp in range(3):
        T = float(length[comp]) / V
        if sigma[comp] > 0.0 and not T_MIN_TS * h <= T <= T_MAX_TS * h:
            l_key = (f"{prefix}length_m.{comp} = {length[comp]:g}" if length_m is not None
                     else f"{prefix}altitude_m = {altitude_m:g} (L_{'uvw'[comp]} = "
                          f"{length[comp]:g} m)")
            short = T < T_MIN_TS * h
            fix = ("a longer length scale or a lower airspeed" if short
                   else "a shorter length scale or a higher airspeed")
            raise ValueError(
                f"{l_key} with {v_key}: the turbulence correlation time L / V = {T:.3g} s is "
                f"{'shorter' if short else 'longer'} than the Dryden forming filter allows at "
                f"ts = {h:g} s; expected L / V from {T_MIN_TS:g} ts to {T_MAX_TS:g} ts "
                f"({T_MIN_TS * h:.3g} to {T_MAX_TS * h:.3g} s): {fix}")
    return sigma, length, V


def pack_wind(mean_m_s, *, turbulence=None, sigma_m_s=None, length_m=None, altitude_m=10.0,
              airspeed_floor_m_s=1.0, airspeed_m_s=None, gusts=(), ts,
              prefix="", airspeed="mean-wind") -> np.ndarray:
    """Pack the wind model for the compiled kernels.

    Parameters
    ----------
    mean_m_s : array_like, shape (3,)
        Mean wind in world axes (z up), m/s.
    turbulence : {None, "wind", "light", "moderate", "severe"}
        Dryden intensity; gives sigma and the length scales at ``altitude_m``.  ``"wind"``:
        W20 from the horizontal mean wind (:func:`w20_from_mean`), ``sigma_w = 0.1 W20``.
    sigma_m_s, length_m : array_like, shape (3,), optional
        Explicit ``(sigma_u, sigma_v, sigma_w)`` (>= 0) and ``(L_u, L_v, L_w)`` (> 0, m);
        each overrides the Dryden value.  ``sigma_m_s`` alone turns turbulence on with the
        Dryden length scales of ``altitude_m``.
    altitude_m : float
        Height at which the Dryden parameters are evaluated (clamped to >= 10 ft).
    airspeed_floor_m_s : float
        Lower bound of V when V is taken from the mean wind (> 0).
    airspeed_m_s : float, optional
        Explicit V (> 0) instead of ``max(|mean|, airspeed_floor_m_s)``, held.
    airspeed : {"mean-wind", "vehicle"}
        ``"mean-wind"``: V held for the flight (above); ``"vehicle"``: V is the vehicle's
        airspeed relative to the mean wind, ``max(|v - mean|, airspeed_floor_m_s)``, each
        control period (:func:`wind_advance_at`; the filters' coefficients follow it).
    gusts : sequence
        ``(start_s, duration_s, peak_m_s)`` tuples or dicts with those keys.
    ts : float
        Control period (s) the filters are discretised for; ``wind_advance`` steps by it.
    prefix : str, optional
        Put before the argument names in error messages (``"wind."`` for a scenario).

    Returns
    -------
    ndarray
        The packed vector (``W_*``, ``FB_*`` and ``GUST_*`` index constants).  Turbulence is
        on (``wp[W_TURB] == 1``) iff some sigma is > 0.
    """
    sigma, length, V = turbulence_inputs(
        mean_m_s, turbulence=turbulence, sigma_m_s=sigma_m_s, length_m=length_m,
        altitude_m=altitude_m, airspeed_floor_m_s=airspeed_floor_m_s, airspeed_m_s=airspeed_m_s,
        ts=ts, prefix=prefix)
    mean = finite_vector("mean_m_s", mean_m_s, 3)
    h = float(ts)
    floor = float(airspeed_floor_m_s)  # checked by turbulence_inputs
    if airspeed not in ("mean-wind", "vehicle"):
        raise ValueError(f"{prefix}airspeed: got {airspeed!r}; expected 'mean-wind' or 'vehicle'")
    coupled = airspeed == "vehicle"
    if coupled and airspeed_m_s is not None:
        raise ValueError(f"{prefix}airspeed_m_s: got {airspeed_m_s!r} with airspeed = 'vehicle'; "
                         "expected one of the two (a held V or the vehicle's airspeed)")
    rows = _gust_rows(gusts)

    wp = np.zeros(W_GUST + GUST_SIZE * len(rows))
    turb = bool(np.any(sigma > 0.0))
    wp[W_TURB] = 1.0 if turb else 0.0
    wp[W_TS] = h
    wp[W_AIRSPEED] = V
    wp[W_MEAN : W_MEAN + 3] = mean
    horiz = math.hypot(mean[0], mean[1])
    c, s = (mean[0] / horiz, mean[1] / horiz) if horiz > 0.0 else (1.0, 0.0)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # columns e_u, e_v, e_w
    wp[W_ROT : W_ROT + 9] = R.ravel()
    wp[W_SIGMA : W_SIGMA + 3] = sigma
    wp[W_LENGTH : W_LENGTH + 3] = length
    if turb:
        block = _filter_block_normalised if coupled else _filter_block
        for comp in range(3):
            b = W_FILTER + comp * FB_SIZE
            wp[b : b + FB_SIZE] = block(_ORDER[comp], _STATE_OFFSET[comp], sigma[comp],
                                        length[comp], V, h)
    wp[W_COUPLED] = 1.0 if coupled else 0.0
    wp[W_FLOOR] = floor
    wp[W_NGUST] = len(rows)
    for j, row in enumerate(rows):
        wp[W_GUST + GUST_SIZE * j : W_GUST + GUST_SIZE * (j + 1)] = row
    return wp


# --------------------------------------------------------------------------------------------
# Compiled core
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def wind_init(wp, ws, rng):
    """Filter state drawn from its stationary distribution (zeros, and no draw, if off)."""
    for i in range(WIND_STATE_SIZE):
        ws[i] = 0.0
    if wp[W_TURB] == 0.0:
        return
    for comp in range(3):
        b = W_FILTER + comp * FB_SIZE
        o = int(wp[b + FB_STATE])
        if int(wp[b + FB_ORDER]) == 1:
            ws[o] = wp[b + FB_S0] * _normal(rng)
        else:
            n0 = _normal(rng)
            n1 = _normal(rng)
            ws[o] = wp[b + FB_S0] * n0
            ws[o + 1] = wp[b + FB_S0 + 2] * n0 + wp[b + FB_S0 + 3] * n1


@njit(cache=True, error_model="numpy", inline="always")
def wind_advance(wp, ws, rng):
    """``x <- Phi x + G n`` for the three filters (one control period ``ts``)."""
    if wp[W_TURB] == 0.0:
        return
    for comp in range(3):
        b = W_FILTER + comp * FB_SIZE
        o = int(wp[b + FB_STATE])
        if int(wp[b + FB_ORDER]) == 1:
            ws[o] = wp[b + FB_PHI] * ws[o] + wp[b + FB_G] * _normal(rng)
        else:
            n0 = _normal(rng)
            n1 = _normal(rng)
            x0 = ws[o]
            x1 = ws[o + 1]
            ws[o] = wp[b + FB_PHI] * x0 + wp[b + FB_PHI + 1] * x1 + wp[b + FB_G] * n0
            ws[o + 1] = (wp[b + FB_PHI + 2] * x0 + wp[b + FB_PHI + 3] * x1
                         + wp[b + FB_G + 2] * n0 + wp[b + FB_G + 3] * n1)


@step_jit_inline
def _coefficients(r, order):
    """Phi (2x2) and G (2x2, lower, ``G G^T = Qd``) of a Dryden filter over one period on its
    normalised state, ``r = ts V / L`` (closed forms; 8 numbers, row-major Phi then G).

    With ``z = sqrt(T) x`` (``T = L / V``; x the state of the module docstring's
    realisation) the stationary covariance of z no longer depends on V, so V may change
    from one period to the next: order 1, ``z' = e^-r z + sqrt(1 - e^-2r) n``; order 2,
    ``Phi = e^-r [[1, 0], [r, 1]]`` and ``Qd = int_0^r e^-2u [[1, u], [u, u^2]] du``:
    ``q00 = (1 - e^-2r) / 2``, ``q01 = (1 - e^-2r (1 + 2r)) / 4``,
    ``q11 = (1 - e^-2r (1 + 2r + 2r^2)) / 4`` (their power series below r = 0.5, where the
    differences would cancel).  Output: ``u = sigma z``; ``v, w = sigma (sqrt(3) z1 + (1 -
    sqrt(3)) z2)``.
    """
    if order == 1:
        return (math.exp(-r), 0.0, 0.0, 0.0, math.sqrt(-math.expm1(-2.0 * r)), 0.0, 0.0, 0.0)
    e = math.exp(-r)
    q00 = -0.5 * math.expm1(-2.0 * r)
    if r < 0.5:
        term = 1.0
        s01 = 0.0
        s11 = 0.0
        for n in range(40):
            s01 += term / (n + 2)
            s11 += term / (n + 3)
            term *= -2.0 * r / (n + 1)
            # the terms fall in magnitude (2r / (n + 1) < 1): once one is below 1e-17 of
            # s11 < s01 (under half an ulp of either) no later one changes the sums, bit for bit
            if abs(term) < 1e-17 * s11:
                break
        q01 = r * r * s01
        q11 = r * r * r * s11
    else:
        e2 = math.exp(-2.0 * r)
        q01 = 0.25 * (1.0 - e2 * (1.0 + 2.0 * r))
        q11 = 0.25 * (1.0 - e2 * (1.0 + 2.0 * r + 2.0 * r * r))
    g00 = math.sqrt(q00)
    g10 = q01 / g00
    return (e, 0.0, r * e, e, g00, 0.0, g10, math.sqrt(max(q11 - g10 * g10, 0.0)))


@step_jit
def _coefficients_into(r, order, out8):
    c = _coefficients(r, order)
    for j in range(8):
        out8[j] = c[j]


def dryden_coefficients(r, order, out8=None) -> np.ndarray:
    """Phi and G of :func:`_coefficients` (the kernel's closed forms) for ``r = ts V / L``,
    as 8 numbers (Phi row-major, then G row-major)."""
    r = finite_float("r", r, minimum=0.0, strict=True, what="ts V / L > 0")
    if order not in (1, 2):
        raise ValueError(f"order: got {order!r}; expected 1 or 2")
    out = np.empty(8) if out8 is None else out8
    _coefficients_into(r, int(order), out)
    return out


@njit(cache=True, error_model="numpy", inline="always")
def wind_advance_at(wp, ws, rng, s):
    """:func:`wind_advance` for a vehicle of state ``s`` (velocity ``s[3:6]``): with
    ``W_COUPLED`` the filters' coefficients are those of V = max(|v - mean|, floor) over
    this period (:func:`dryden_coefficients`), else those packed for the held V."""
    if wp[W_TURB] == 0.0:
        return
    if wp[W_COUPLED] == 0.0:
        wind_advance(wp, ws, rng)
        return
    dx = s[3] - wp[W_MEAN]
    dy = s[4] - wp[W_MEAN + 1]
    dz = s[5] - wp[W_MEAN + 2]
    V = max(math.sqrt(dx * dx + dy * dy + dz * dz), wp[W_FLOOR])
    for comp in range(3):
        b = W_FILTER + comp * FB_SIZE
        o = int(wp[b + FB_STATE])
        order = int(wp[b + FB_ORDER])
        c = _coefficients(wp[W_TS] * V / wp[W_LENGTH + comp], order)
        if order == 1:
            ws[o] = c[0] * ws[o] + c[4] * _normal(rng)
        else:
            n0 = _normal(rng)
            n1 = _normal(rng)
            x0 = ws[o]
            x1 = ws[o + 1]
            ws[o] = c[0] * x0 + c[1] * x1 + c[4] * n0
            ws[o + 1] = c[2] * x0 + c[3] * x1 + c[6] * n0 + c[7] * n1


@njit(cache=True, error_model="numpy", inline="always")
def wind_sample(wp, ws, t, out3):
    """World wind (m/s) at time ``t`` into ``out3``: mean + turbulence (current state) + gusts."""
    out3[0] = wp[W_MEAN]
    out3[1] = wp[W_MEAN + 1]
    out3[2] = wp[W_MEAN + 2]
    if wp[W_TURB] != 0.0:
        bu = W_FILTER
        bv = W_FILTER + FB_SIZE
        bw = W_FILTER + 2 * FB_SIZE
        ou = int(wp[bu + FB_STATE])
        ov = int(wp[bv + FB_STATE])
        ow = int(wp[bw + FB_STATE])
        u = wp[bu + FB_C] * ws[ou]
        v = wp[bv + FB_C] * ws[ov] + wp[bv + FB_C + 1] * ws[ov + 1]
        w = wp[bw + FB_C] * ws[ow] + wp[bw + FB_C + 1] * ws[ow + 1]
        for i in range(3):
            r = W_ROT + 3 * i
            out3[i] += wp[r] * u + wp[r + 1] * v + wp[r + 2] * w
    ng = int(wp[W_NGUST])
    for j in range(ng):
        g = W_GUST + GUST_SIZE * j
        start = wp[g + GUST_START]
        dur = wp[g + GUST_DURATION]
        if start <= t <= start + dur:
            f = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t - start) / dur))
            out3[0] += f * wp[g + GUST_PEAK]
            out3[1] += f * wp[g + GUST_PEAK + 1]
            out3[2] += f * wp[g + GUST_PEAK + 2]


@njit(cache=True, error_model="numpy")
def _wind_series(wp, rng, n_steps, s12, out):
    """``out[k]`` = wind at ``t = k ts`` for k < n_steps (init, then sample/advance), seen
    by a vehicle of state ``s12`` (its velocity matters with ``W_COUPLED``)."""
    ws = np.empty(WIND_STATE_SIZE)
    wind_init(wp, ws, rng)
    ts = wp[W_TS]
    w3 = np.empty(3)
    for k in range(n_steps):
        wind_sample(wp, ws, k * ts, w3)
        out[k, 0] = w3[0]
        out[k, 1] = w3[1]
        out[k, 2] = w3[2]
        wind_advance_at(wp, ws, rng, s12)


def wind_series(wind_params, seed, n_steps, stream=STREAM_WIND,
                vehicle_velocity_m_s=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The wind a flight with this seed sees at ``t = k ts``, ``k = 0 .. n_steps-1`` (n, 3).

    Uses the same compiled calls as the kernel (``wind_init`` once, then ``wind_sample``
    and ``wind_advance_at`` each period) on ``seed_state(seed, stream)``, for a vehicle
    moving at the constant world velocity ``vehicle_velocity_m_s`` (which sets V when the
    airspeed follows the vehicle, ``airspeed = "vehicle"``).
    """
    s12 = np.zeros(12)
    s12[3:6] = finite_vector("vehicle_velocity_m_s", vehicle_velocity_m_s, 3)
    wp = np.ascontiguousarray(wind_params, dtype=float)
    if wp.ndim != 1 or wp.size < W_GUST:
        raise ValueError(f"wind_params: got shape {wp.shape}; expected a vector from pack_wind")
    n = int(n_steps)
    if n < 1:
        raise ValueError(f"n_steps: got {n_steps!r}; expected an integer >= 1")
    out = np.empty((n, 3))
    _wind_series(wp, seed_state(seed, stream), n, s12, out)
    return out
