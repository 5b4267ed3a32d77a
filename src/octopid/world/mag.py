r"""Magnetometer: the body-frame reading of a constant earth field, with iron and noise.

World field
-----------
octopid's world frame is x, y horizontal and z up, with the yaw ``psi`` about z (docs/model.md);
it names no compass direction.  The magnetometer fixes one: **world x east, y north, z up
(ENU)**.  Then ``psi = 0`` points the body x axis (the nose) east and the compass heading of
the nose (from north, clockwise) is ``90 deg - psi``.  With declination D (east of true
north positive), inclination I (below the horizontal positive, as in the northern
hemisphere) and total intensity F the field is

``m_w = F [cos I sin D, cos I cos D, -sin I]``  (tesla, ENU; ``earth_field``).

Defaults: F = 50 uT, D = 0, I = 60 deg, a mid-latitude field of the order of the World
Magnetic Model's (|F| 22-67 uT over the globe); give the site's WMM values for a real place.

Reading
-------
At every ``every``-th control step (``1 / (rate_hz ts)`` an integer)
``m_b = sat(S R^T m_w + h + sd n)``: ``R = Rz(psi) Ry(theta) Rx(phi)`` of the true state,
``S`` the soft-iron matrix (default identity), ``h`` the hard-iron bias (body frame, T),
white noise of sd ``sd`` per axis and sample, ``sat`` the range per axis.  Held between
samples.  Random draws per sample (stream ``STREAM_MAG``): x, y, z, only if sd > 0.

Profile (``mag_profile``)
-------------------------
``ist8310`` (Isentek IST8310 data sheet)
    range +-1600 uT on x and y, +-2500 uT on z; 0.3 uT/LSB; output rate up to 200 Hz, run at
    100 Hz here.  Noise sd 0.3 uT (one LSB; an assumption, the data sheet's noise figure
    could not be checked for this release).  No hard iron (it belongs to the vehicle, not the
    part: give ``hard_iron_t`` from a calibration).
``ideal``
    the true body-frame field at 100 Hz, no saturation.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import step_jit_inline
from ._check import finite_float
from ._suite import _body_from_world, axes, matrix3, profile_lookup, sample_every
from .rng import STREAM_MAG, _normal, seed_state

__all__ = ["MAG_PROFILES", "earth_field", "mag_profile", "mag_sample", "new_mag_state", "pack_mag"]

# ---- packed parameters -------------------------------------------------------------------
MAG_TS = 0  # control step, s
MAG_EVERY = 1  # control steps per sample
MAG_DT = 2  # sample period, s
MAG_FIELD = 3  # 3 world (ENU) field, T
MAG_DECLINATION = 6  # rad
MAG_INCLINATION = 7  # rad
MAG_STRENGTH = 8  # T
MAG_NOISE_SD = 9  # 3 white sd per sample, T
MAG_HARD_IRON = 12  # 3 body-frame bias, T
MAG_SOFT_IRON = 15  # 9 soft-iron matrix, row-major
MAG_RANGE = 24  # 3 saturation limits, T (inf = none)
MAG_SIZE = 27

# ---- state ----------------------------------------------------------------------------------
MAG_S_OUT = 0  # 3 held reading, T
MAG_S_COUNT = 3  # samples taken
MAG_S_NSAT = 4  # clipped axis-samples
MAG_STATE_SIZE = 5

_UT = 1e-6
MAG_PROFILES = {
    "ideal": {"noise_sd_t": 0.0, "range_t": None, "rate_hz": 100.0},
    "ist8310": {"noise_sd_t": 0.3 * _UT, "range_t": (1600 * _UT, 1600 * _UT, 2500 * _UT), "rate_hz": 100.0},
}


def mag_profile(name) -> dict:
    """Keyword arguments of :func:`pack_mag` (the sensor's: ``noise_sd_t``, ``range_t``,
    ``rate_hz``) for ``ideal`` or ``ist8310`` (sources in the module docstring)."""
    return profile_lookup("mag", name, MAG_PROFILES)


def earth_field(declination_deg, inclination_deg, strength_t) -> np.ndarray:
    """The world (ENU) earth field ``F [cos I sin D, cos I cos D, -sin I]``, T."""
    d = math.radians(finite_float("declination_deg", declination_deg))
    i = math.radians(finite_float("inclination_deg", inclination_deg))
    if not -90.0 <= math.degrees(i) <= 90.0:
        raise ValueError(f"inclination_deg: got {inclination_deg!r}; expected a value in [-90, 90]")
    f = finite_float("strength_t", strength_t, minimum=0.0, strict=True, what="a finite field strength in T")
    return np.array([f * math.cos(i) * math.sin(d), f * math.cos(i) * math.cos(d), -f * math.sin(i)])


def pack_mag(*, ts, rate_hz=50.0, declination_deg=0.0, inclination_deg=60.0, strength_t=50e-6,
             noise_sd_t=0.0, hard_iron_t=0.0, soft_iron=None, range_t=None) -> np.ndarray:
    """Pack the magnetometer for :func:`mag_sample` (``MAG_SIZE`` float64).

    Parameters
    ----------
    ts : float
        Control step, s (> 0).
    rate_hz : float
        Sample rate; ``1 / (rate_hz ts)`` must be an integer (default 50 Hz).
    declination_deg, inclination_deg, strength_t : float
        The earth field (module docstring), deg, deg in [-90, 90], T (> 0).
    noise_sd_t : float or 3 floats
        White noise sd per sample, T (>= 0).
    hard_iron_t : float or 3 floats
        Body-frame hard-iron bias, T.
    soft_iron : 3x3 or None
        Soft-iron matrix S (None: identity).
    range_t : float, 3 floats or None
        Saturation per axis, T (> 0; None: none).
    """
    every = sample_every("rate_hz", rate_hz, ts)
    field = earth_field(declination_deg, inclination_deg, strength_t)
    sd = axes("noise_sd_t", noise_sd_t, minimum=0.0)
    hi = axes("hard_iron_t", hard_iron_t)
    si = matrix3("soft_iron", np.eye(3) if soft_iron is None else soft_iron)
    lim = axes("range_t", range_t, minimum=0.0, allow_inf=True)
    if np.any(lim <= 0.0):
        raise ValueError(f"range_t: got {lim.tolist()}; expected > 0 (or None for no saturation)")
    p = np.zeros(MAG_SIZE)
    p[MAG_TS] = float(ts)
    p[MAG_EVERY] = every
    p[MAG_DT] = every * float(ts)
    p[MAG_FIELD:MAG_FIELD + 3] = field
    p[MAG_DECLINATION] = math.radians(float(declination_deg))
    p[MAG_INCLINATION] = math.radians(float(inclination_deg))
    p[MAG_STRENGTH] = float(strength_t)
    p[MAG_NOISE_SD:MAG_NOISE_SD + 3] = sd
    p[MAG_HARD_IRON:MAG_HARD_IRON + 3] = hi
    p[MAG_SOFT_IRON:MAG_SOFT_IRON + 9] = si.ravel()
    p[MAG_RANGE:MAG_RANGE + 3] = lim
    return p


def new_mag_state(params, seed, stream=STREAM_MAG):
    """``(state, rng)``: a zero state (the magnetometer draws nothing at start) and the
    generator ``seed_state(seed, stream)`` for :func:`mag_sample`."""
    p = np.ascontiguousarray(params, dtype=float)
    if p.shape != (MAG_SIZE,):
        raise ValueError(f"mag params: got shape {p.shape}; expected ({MAG_SIZE},) from pack_mag")
    return np.zeros(MAG_STATE_SIZE), seed_state(seed, stream)


@step_jit_inline
def mag_sample(params, state, rng, step, s, out):
    """Body-frame field (T) at control step ``step`` into ``out[0:3]``; ``s`` the true 12-state.
    Returns 1 on a new sample (``step % every == 0``), else 0 (``out`` held; zeros before the
    first)."""
    new = 0
    if step % int(params[MAG_EVERY]) == 0:
        b0, b1, b2 = _body_from_world(s, params[MAG_FIELD], params[MAG_FIELD + 1], params[MAG_FIELD + 2])
        nsat = int(state[MAG_S_NSAT])
        for i in range(3):
            c = MAG_SOFT_IRON + 3 * i
            y = params[c] * b0 + params[c + 1] * b1 + params[c + 2] * b2 + params[MAG_HARD_IRON + i]
            sd = params[MAG_NOISE_SD + i]
            if sd > 0.0:
                y += sd * _normal(rng)
            lim = params[MAG_RANGE + i]
            if y > lim:
                y = lim
                nsat += 1
            elif y < -lim:
                y = -lim
                nsat += 1
            state[MAG_S_OUT + i] = y
        state[MAG_S_NSAT] = nsat
        state[MAG_S_COUNT] += 1.0
        new = 1
    for i in range(3):
        out[i] = state[MAG_S_OUT + i]
    return new
