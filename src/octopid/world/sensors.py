r"""The measured state the controller sees: noise, bias, gyro bias drift, low-pass, latency.

Each control period ``sense_state`` turns the true 12-state
``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]`` into a measurement, channel by channel,
in this order:

1. ``m = x + b + b_rw + sd n``: constant bias ``b`` (units of the channel), for p, q, r the
   gyro bias random walk ``b_rw`` (``b_rw,k+1 = b_rw,k + sd_rw sqrt(ts) n_k``, ``b_rw,0 = 0``;
   sd_rw in rad/s/sqrt(s), so ``Var b_rw(t) = sd_rw^2 t``) and white noise of standard
   deviation ``sd`` per sample;
2. optional first-order low-pass, cut-off ``fc`` (Hz, 0 = off), exactly discretised for a
   sample held over the period that ends at it:
   ``y_k = y_{k-1} + (1 - exp(-2 pi fc ts)) (m_k - y_{k-1})``.  The sample enters at once
   (``fc -> inf`` is the identity; no hidden extra period of delay): after a step in the
   input at sample 0 the output at sample k is ``1 - exp(-2 pi fc (k + 1) ts)``, the
   continuous step response after the k + 1 periods the new value has been applied for;
3. latency of ``L`` control periods: a ring buffer of the last ``L + 1`` measurements; the
   controller at step i sees the measurement taken at step ``i - L`` (for i < L the initial
   measurement ``s0 + b``).

Noise and bias come first because they belong to the sensing element; the low-pass models
the filtering the sensor or its estimator applies to its own (noisy) output (a gyro's
digital low-pass, a GNSS receiver's or an EKF's smoothing), so it acts on the noise too and
passes the bias (DC gain 1); the latency is transport and processing delay of that filtered
output, so it comes last.  No angle wrapping is applied (psi + noise may leave [-pi, pi]).

Random draws (from the flight's ``STREAM_SENSORS`` stream): per period, one normal for each
channel with ``sd > 0`` in state order, then one for each gyro axis with ``sd_rw > 0``.
Everything zero/off (``sensors_enabled`` false): ``out12`` is ``s_true`` bit for bit and the
generator is not drawn from.

Noise is white from period to period.  Real GNSS errors are correlated over seconds and
updated at 5-20 Hz; use the low-pass (which lowers the standard deviation of white noise by
``sqrt(a / (2 - a))``, ``a = 1 - exp(-2 pi fc ts)``) or the latency to approximate that.

Profiles (``sensor_profile``; 1-sigma values per axis, rounded)
--------------------------------------------------------------
``perfect``
    everything zero: the measured state is the true state (the behaviour before sensors).
``mems-imu``
    gyro only.  Rate noise density of the consumer/flight-controller MEMS class:
    Bosch BMI088 0.014 deg/s/sqrt(Hz) (Bosch Sensortec datasheet / application figure),
    TDK InvenSense ICM-20602 0.004 deg/s/sqrt(Hz) (datasheet DS-000176).  We take the
    BMI088 figure over a 100 Hz noise bandwidth (the gyro low-pass flight stacks use):
    ``sd = 0.014 * sqrt(100) = 0.14 deg/s = 2.44e-3 rad/s`` on p, q, r.  Bias random walk
    ``sd_rw = 2 * 4 / 3600 deg/s/sqrt(s) = 3.88e-5 rad/s/sqrt(s)``, the default of the
    rotors_simulator / PX4 Gazebo IMU plugin (its ADIS16448 figure with a factor 2 margin);
    the ICM/BMI datasheets give no rate random walk and their bias instability (a few
    deg/h) is of the same order.  No constant bias (a calibrated turn-on residual varies
    from flight to flight: give it explicitly if wanted).
``rtk``
    RTK GNSS (u-blox ZED-F9P class: 0.01 m + 1 ppm CEP horizontal in RTK fixed): position
    0.01 m horizontal, 0.02 m vertical; velocity 0.02 m/s (RTK-aided INS estimate; the
    receiver alone specifies 0.05 m/s); attitude from a MEMS AHRS/INS at the better end of
    the class (industrial units such as VectorNav VN-100 or Xsens MTi-600 specify about
    0.1-0.5 deg): roll, pitch 0.15 deg, heading 0.3 deg (dual-antenna GNSS heading); gyro
    as ``mems-imu``.
``gnss``
    plain single-frequency GNSS (u-blox M8/M9 class: about 1.5-2.5 m CEP horizontal,
    vertical about twice that): position 1.5 m horizontal, 3.0 m vertical; velocity
    0.1 m/s; roll, pitch 0.15 deg, heading 1.0 deg (magnetometer); gyro as ``mems-imu``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._check import count, finite_float, finite_vector
from ._suite import libm_map
from .rng import STREAM_SENSORS, _normal, seed_state

__all__ = [
    "PROFILES",
    "new_sensor_state",
    "pack_sensors",
    "sensor_profile",
    "sensor_series",
    "sensor_state_size",
    "sensors_enabled",
]

N_CH = 12
GYRO = 9  # first gyro channel (p); p, q, r are 9, 10, 11

# packed sensor parameters
S_ON = 0  # 1.0 if anything is non-zero
S_TS = 1  # control period, s
S_LATENCY = 2  # L, control periods
S_NOISE = 3  # 12 white-noise sd per sample
S_BIAS = 15  # 12 constant biases
S_RW = 27  # 3 gyro bias random walk sd, rad/s/sqrt(s)
S_RW_STEP = 30  # 3 = S_RW * sqrt(ts)
S_LP_HZ = 33  # 12 low-pass cut-offs, Hz (0 = off)
S_LP_ALPHA = 45  # 12 = 1 - exp(-2 pi fc ts) (0 = off)
S_SIZE = 57

# sensor state
SS_LP = 0  # 12 low-pass outputs
SS_RW = 12  # 3 gyro bias random-walk values
SS_HEAD = 15  # ring slot the next measurement is written to
SS_RING = 16  # (L + 1) x 12 measurements

_DEG = math.pi / 180.0
_GYRO_SD = 0.014 * math.sqrt(100.0) * _DEG  # BMI088 class, 100 Hz bandwidth: 2.44e-3 rad/s
_GYRO_RW = 2.0 * 4.0 / 3600.0 * _DEG  # 3.88e-5 rad/s/sqrt(s)


def _profile(pos_h, pos_v, vel, roll_pitch_deg, yaw_deg, gyro=True):
    att = (roll_pitch_deg * _DEG, roll_pitch_deg * _DEG, yaw_deg * _DEG)
    rates = (_GYRO_SD,) * 3 if gyro else (0.0,) * 3
    return {
        "noise_sd": (pos_h, pos_h, pos_v, vel, vel, vel, *att, *rates),
        "bias": (0.0,) * N_CH,
        "gyro_bias_rw_sd": (_GYRO_RW,) * 3 if gyro else (0.0,) * 3,
        "latency_steps": 0,
        "lowpass_hz": (0.0,) * N_CH,
    }


PROFILES = {
    "perfect": _profile(0.0, 0.0, 0.0, 0.0, 0.0, gyro=False),
    "mems-imu": _profile(0.0, 0.0, 0.0, 0.0, 0.0),
    "rtk": _profile(0.01, 0.02, 0.02, 0.15, 0.3),
    "gnss": _profile(1.5, 3.0, 0.1, 0.15, 1.0),
}


def sensor_profile(name) -> dict:
    """Keyword arguments of :func:`pack_sensors` (all but ``ts``) for a named profile.

    ``perfect``, ``mems-imu``, ``rtk`` or ``gnss``; the numbers and their sources are in the
    module docstring.  Use as ``pack_sensors(**sensor_profile("rtk"), ts=ts)``.
    """
    try:
        p = PROFILES[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"sensor profile: got {name!r}; expected one of {', '.join(map(repr, PROFILES))}"
        ) from None
    return {k: (v if isinstance(v, int) else tuple(v)) for k, v in p.items()}


def pack_sensors(*, noise_sd=(0.0,) * N_CH, bias=(0.0,) * N_CH, gyro_bias_rw_sd=(0.0,) * 3,
                 latency_steps=0, lowpass_hz=(0.0,) * N_CH, ts) -> np.ndarray:
    """Pack the sensor model for ``sense_state``.

    Parameters
    ----------
    noise_sd : array_like, shape (12,)
        White-noise standard deviation per sample (>= 0), units of each state channel.
    bias : array_like, shape (12,)
        Constant bias per channel.
    gyro_bias_rw_sd : array_like, shape (3,)
        Gyro (p, q, r) bias random walk, rad/s/sqrt(s) (>= 0).
    latency_steps : int
        L >= 0 control periods of delay.
    lowpass_hz : array_like, shape (12,)
        First-order low-pass cut-off per channel, Hz (>= 0; 0 = off).
    ts : float
        Control period, s (> 0).
    """
    sd = finite_vector("noise_sd", noise_sd, N_CH, minimum=0.0)
    b = finite_vector("bias", bias, N_CH)
    rw = finite_vector("gyro_bias_rw_sd", gyro_bias_rw_sd, 3, minimum=0.0)
    L = count("latency_steps", latency_steps)
    fc = finite_vector("lowpass_hz", lowpass_hz, N_CH, minimum=0.0)
    h = finite_float("ts", ts, minimum=0.0, strict=True, what="a finite control period in s")
    sp = np.zeros(S_SIZE)
    on = np.any(sd > 0.0) or np.any(b != 0.0) or np.any(rw > 0.0) or L > 0 or np.any(fc > 0.0)
    sp[S_ON] = 1.0 if on else 0.0
    sp[S_TS] = h
    sp[S_LATENCY] = L
    sp[S_NOISE : S_NOISE + N_CH] = sd
    sp[S_BIAS : S_BIAS + N_CH] = b
    sp[S_RW : S_RW + 3] = rw
    sp[S_RW_STEP : S_RW_STEP + 3] = rw * math.sqrt(h)
    sp[S_LP_HZ : S_LP_HZ + N_CH] = fc
    sp[S_LP_ALPHA : S_LP_ALPHA + N_CH] = -libm_map(math.expm1, -2.0 * math.pi * fc * h)
    return sp


def _check_sp(sp):
    a = np.ascontiguousarray(sp, dtype=float)
    if a.shape != (S_SIZE,):
        raise ValueError(f"sensor_params: got shape {a.shape}; expected ({S_SIZE},) from pack_sensors")
    return a


def sensors_enabled(sp) -> bool:
    """False if the sensors are perfect (``sense_state`` then copies the true state)."""
    return bool(_check_sp(sp)[S_ON] != 0.0)


def sensor_state_size(sp) -> int:
    """Length of the sensor state vector: ``16 + 12 (L + 1)``."""
    return SS_RING + N_CH * (int(_check_sp(sp)[S_LATENCY]) + 1)


def new_sensor_state(sp, s0) -> np.ndarray:
    """Initial sensor state for the initial true state ``s0``.

    The low-pass outputs and every ring-buffer slot hold ``s0 + bias`` (the initial
    measurement without noise), the gyro bias random walk starts at 0.
    """
    a = _check_sp(sp)
    x0 = finite_vector("s0", s0, N_CH)
    ss = np.zeros(sensor_state_size(a))
    m0 = x0 + a[S_BIAS : S_BIAS + N_CH]
    ss[SS_LP : SS_LP + N_CH] = m0
    ss[SS_HEAD] = 0.0
    ss[SS_RING:] = np.tile(m0, int(a[S_LATENCY]) + 1)
    return ss


@njit(cache=True, error_model="numpy", inline="always")
def sense_state(sp, ss, rng, s_true, out12):
    """Measured state for this control period into ``out12``; advances the sensor state."""
    if sp[S_ON] == 0.0:
        for i in range(N_CH):
            out12[i] = s_true[i]
        return
    nslot = int(sp[S_LATENCY]) + 1
    head = int(ss[SS_HEAD])
    w = SS_RING + N_CH * head
    for i in range(N_CH):
        m = s_true[i] + sp[S_BIAS + i]
        if i >= GYRO:
            m += ss[SS_RW + i - GYRO]
        sd = sp[S_NOISE + i]
        if sd > 0.0:
            m += sd * _normal(rng)
        a = sp[S_LP_ALPHA + i]
        if a > 0.0:
            y = ss[SS_LP + i]
            m = y + a * (m - y)
            ss[SS_LP + i] = m
        ss[w + i] = m
    oldest = head + 1
    if oldest == nslot:
        oldest = 0
    r = SS_RING + N_CH * oldest
    for i in range(N_CH):
        out12[i] = ss[r + i]
    ss[SS_HEAD] = oldest
    for j in range(3):
        step = sp[S_RW_STEP + j]
        if step > 0.0:
            ss[SS_RW + j] += step * _normal(rng)


@njit(cache=True, error_model="numpy")
def _sensor_series(sp, ss, rng, states, out):
    for k in range(states.shape[0]):
        sense_state(sp, ss, rng, states[k], out[k])


def sensor_series(sensor_params, true_states, seed, stream=STREAM_SENSORS, s0=None) -> np.ndarray:
    """Measurements ``sense_state`` gives for a sequence of true states (one row per period).

    The sensor state starts from ``new_sensor_state(sensor_params, s0)`` (``s0`` defaults to
    the first true state) and the generator from ``seed_state(seed, stream)``.
    """
    sp = _check_sp(sensor_params)
    X = np.ascontiguousarray(true_states, dtype=float)
    if X.ndim != 2 or X.shape[1] != N_CH or X.shape[0] < 1:
        raise ValueError(f"true_states: got shape {X.shape}; expected (n, 12) with n >= 1")
    ss = new_sensor_state(sp, X[0] if s0 is None else s0)
    out = np.empty_like(X)
    _sensor_series(sp, ss, seed_state(seed, stream), X, out)
    return out
