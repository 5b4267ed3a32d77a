r"""Pieces shared by the sensor-suite modules (``imu``, ``gnss``, ``baro``, ``mag``).

* ``sample_every(name, rate_hz, ts)``: the number of control steps per sensor sample; the
  sensor's period must be an integer multiple of the control step.
* ``gauss_markov(sigma, tau, dt)``: the exact discretisation of a first-order Gauss-Markov
  process ``de/dt = -e / tau + sigma sqrt(2 / tau) w`` (stationary variance sigma^2) sampled
  every ``dt``: ``e_{k+1} = a e_k + sigma sqrt(1 - a^2) n_k``, ``a = exp(-dt / tau)``.  The
  sampled sequence has exactly the continuous process' statistics at the sample times
  (autocorrelation ``exp(-|k| dt / tau)``).  ``tau = 0`` is white noise (a = 0).
* ``profile_lookup(kind, name, table)``: a profile by name, or a ValueError listing the names
  and suggesting the nearest one (difflib).
* ``_body_from_world(s, vx, vy, vz)``: ``R^T v`` with ``R = Rz(psi) Ry(theta) Rx(phi)`` (body to
  world, docs/model.md) from the Euler angles of the 12-state ``s``.
"""

from __future__ import annotations

import difflib
import math

import numpy as np
from numba import njit

from ._check import finite_float, finite_vector
from .rotation import rotation_entries

#: a period counts as an integer multiple of ts when 1 / (rate ts) is within this relative
#: distance of an integer (floating-point slack for rates such as 1 / 0.003 s)
EVERY_RTOL = 1e-9


def sample_every(name, rate_hz, ts) -> int:
    """``round(1 / (rate_hz ts))``, or ValueError if that is not an integer >= 1."""
    h = finite_float("ts", ts, minimum=0.0, strict=True, what="a finite control period in s")
    r = finite_float(name, rate_hz, minimum=0.0, strict=True, what="a finite rate in Hz")
    n = 1.0 / (r * h)
    k = round(n)
    if k < 1 or abs(n - k) > EVERY_RTOL * k:
        raise ValueError(
            f"{name}: got {rate_hz!r}; expected a rate whose period is an integer multiple of the "
            f"control step ts = {h!r} s (1 / (rate ts) = {n:.6g}), at most 1 / ts = {1.0 / h:.6g} Hz"
        )
    return int(k)


def steps_of(name, seconds, ts) -> int:
    """``round(seconds / ts)``, or ValueError if ``seconds`` is not an integer multiple of ts."""
    h = finite_float("ts", ts, minimum=0.0, strict=True, what="a finite control period in s")
    v = finite_float(name, seconds, minimum=0.0, what="a finite time in s")
    n = v / h
    k = round(n)
    if abs(n - k) > EVERY_RTOL * max(k, 1):
        raise ValueError(
            f"{name}: got {seconds!r}; expected an integer multiple of the control step ts = {h!r} s "
            f"({name} / ts = {n:.6g})"
        )
    return int(k)


def axes(name, value, *, minimum=None, allow_inf=False) -> np.ndarray:
    """A per-axis 3-vector from a number or 3 numbers (``None`` = +inf if ``allow_inf``)."""
    if allow_inf and value is None:
        return np.full(3, math.inf)
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool):
        value = (value,) * 3
    return finite_vector(name, value, 3, minimum=minimum)


def matrix3(name, value) -> np.ndarray:
    """A finite 3x3 matrix."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {value!r}; expected a 3x3 matrix of numbers") from None
    if a.shape != (3, 3):
        raise ValueError(f"{name}: got shape {a.shape}; expected (3, 3)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: got {a.tolist()}; expected finite values")
    return a


def libm_map(fn, x) -> np.ndarray:
    """``fn`` (a ``math`` function) element by element: the C library's result on every
    machine, where numpy's own SIMD exponentials (AVX-512 on some CPUs, not on others) may
    differ in the last bit, and a packed coefficient with it the whole flight."""
    a = np.asarray(x, dtype=float)
    return np.array([fn(v) for v in a.ravel().tolist()], dtype=float).reshape(a.shape)


def gauss_markov(sigma, tau, dt):
    """``(a, q)`` of ``e_{k+1} = a e_k + q n_k``: ``a = exp(-dt/tau)``, ``q = sigma sqrt(1-a^2)``
    (arrays of the shape of ``sigma``; ``tau = 0``: white, a = 0, q = sigma)."""
    s = np.asarray(sigma, dtype=float)
    t = np.asarray(tau, dtype=float)
    tt = np.where(t > 0.0, t, 1.0)
    a = np.where(t > 0.0, libm_map(math.exp, -dt / tt), 0.0)
    # 1 - a^2 = -expm1(-2 dt / tau), exact for dt << tau
    one_m_a2 = np.where(t > 0.0, -libm_map(math.expm1, -2.0 * dt / tt), 1.0)
    return a, s * np.sqrt(one_m_a2)


def profile_lookup(kind, name, table) -> dict:
    """``table[name]`` (a copy), or ValueError naming the choices and the closest match."""
    if isinstance(name, str) and name in table:
        return dict(table[name])
    names = list(table)
    near = difflib.get_close_matches(str(name), names, n=1, cutoff=0.5)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise ValueError(f"{kind} profile: got {name!r}; expected one of {', '.join(map(repr, names))}{hint}")


@njit(cache=True, error_model="numpy", inline="always")
def _body_from_world(s, vx, vy, vz):
    """``R^T v`` (a tuple of 3), R = Rz(psi) Ry(theta) Rx(phi) from ``s[6:9]`` (body -> world)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_entries(s[6], s[7], s[8])
    # the rows of R^T are the columns of R (``+ r20 vz`` with r20 = -sin theta: the same bits
    # as ``- sin theta vz``)
    b0 = r00 * vx + r10 * vy + r20 * vz
    b1 = r01 * vx + r11 * vy + r21 * vz
    b2 = r02 * vx + r12 * vy + r22 * vz
    return b0, b1, b2
