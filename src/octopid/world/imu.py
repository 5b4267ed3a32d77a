r"""Strapdown IMU: a 3-axis gyro (body rates) and a 3-axis accelerometer (specific force).

Truth
-----
* Gyro: the body rates ``[p, q, r]`` of the true 12-state ``s`` (rad/s, body front-left-up).
* Accelerometer: the specific force in the body frame, ``f_b = R^T (a_w + g e_z)``, from the
  true world acceleration ``a_w`` (m/s^2, world z up, passed in by the caller: the plant's
  ``dV/dt``) and ``R = Rz(psi) Ry(theta) Rx(phi)`` (body -> world).  A hovering vehicle
  (``a_w = 0``) reads ``+g`` on body z; a falling one (``a_w = -g e_z``) reads 0.  ``g`` is
  the plant's gravity (``gravity_m_s2``, default 9.81 as the airframe's).

Error model (per axis i, each sensor alike; ``x`` the truth of the sample, T the period)
-------------------------------------------------------------------------------------
``y = sat(C x + b_on + b_gm,k + b_rw,k + sd n_k)``, with

* ``C = diag(1 + scale_factor) M``: scale-factor errors and the misalignment matrix ``M``
  (default identity: ``C = I`` exactly, so the truth passes bit for bit with noise off);
* ``b_on``: turn-on bias, drawn once at start, ``N(0, turn_on_sd^2)`` per axis, plus a fixed
  ``bias`` if given (so ``turn_on_sd = 0`` and ``bias = b`` gives a known bias);
* ``b_gm``: bias instability as a first-order Gauss-Markov process with correlation time
  ``tau_c`` and stationary sd ``sigma_gm``, exactly discretised at T:
  ``b_{k+1} = a b_k + sigma_gm sqrt(1 - a^2) n``, ``a = exp(-T / tau_c)``, started from its
  stationary distribution;
* ``b_rw``: rate random walk (gyro) / acceleration random walk (accelerometer), intensity
  ``K``: ``b_rw,{k+1} = b_rw,k + K sqrt(T) n``, ``b_rw,0 = 0``;
* white noise: the sample is the average of continuous white noise of density ``N`` over the
  period, so ``sd = N / sqrt(T) = N sqrt(rate_hz)``;
* ``sat``: clip to ``[-range, +range]`` per axis (the count of clipped axis-samples is kept in
  the state).

Allan-variance terms (IEEE Std 952-1997, Annex C; sigma_A the Allan deviation)
------------------------------------------------------------------------------
* angle / velocity random walk N: ``sigma_A^2(tau) = N^2 / tau``, read at tau = 1 s.  We take
  the datasheet noise density as this N (as Kalibr and the PX4/rotors Gazebo IMU plugins do);
  a density quoted as a one-sided PSD of the rms in a bandwidth is the same number.
* bias instability B: the flat floor ``sigma_A = B sqrt(2 ln 2 / pi) = 0.6643 B``.
* rate random walk K: ``sigma_A^2(tau) = K^2 tau / 3``.

The Gauss-Markov bias has ``sigma_A^2(tau) = sigma_gm^2 (2 r - 3 + 4 e^-r - e^-2r) / r^2``,
``r = tau / tau_c`` (the average-difference of the stationary autocovariance
``sigma^2 e^{-|s| / tau_c}``), largest, ``0.6174 sigma_gm``, at ``tau = 1.893 tau_c`` (``GM_ALLAN_PEAK``,
``GM_ALLAN_PEAK_AT``; the ``0.437 q sqrt(tau_c)`` of the literature in the driving intensity
``q = sigma_gm sqrt(2 / tau_c)``).  We set
``sigma_gm`` so that this peak equals the IEEE floor of the given B:
``sigma_gm = 0.6643 / 0.6174 B = 1.076 B`` (``GM_SIGMA_PER_B``); ``tau_c`` places the floor.

Sampling
--------
The IMU samples at ``rate_hz`` (period T an integer multiple ``every`` of the control step
ts).  ``imu_sample`` is called every control step ``k`` (``t = k ts``); when ``k % every ==
0`` it takes a sample of the truth passed in (a point sample of the true rates and specific
force at ``t``; the noise is the period average), writes it to ``out`` and returns 1; between
samples it writes the held sample and returns 0.  Random draws per sample (stream
``STREAM_IMU``), each only if its sd is > 0: 3 gyro white, 3 accel white, 3 gyro GM, 3 accel
GM, 3 gyro RW, 3 accel RW.  At start (``imu_init``): 3 gyro and 3 accel turn-on draws, then
the 3 + 3 stationary GM states.

``imu_delta`` accumulates delta angles / delta velocities ``sum y T`` over the samples an
estimator collects between its updates (each sample is the period average, so ``y T`` is the
integral over the period; no coning or sculling correction, those need the sub-period signal).

Profiles (``imu_profile``; 1 sigma / typical values per axis)
------------------------------------------------------------
``ideal``
    every error zero, no saturation: ``out`` equals the truth.
``bmi088`` (Bosch Sensortec BMI088 data sheet, BST-BMI088-DS001)
    gyro: noise density 0.014 deg/s/sqrt(Hz), range +-2000 deg/s, zero-rate offset
    +-1 deg/s (taken as the turn-on sd), bias stability 2 deg/h (Bosch's product figure,
    used as B); accelerometer: noise density 175 ug/sqrt(Hz) (ug = 1e-6 g0, g0 = 9.80665),
    range +-24 g (the BMI088's largest; PX4 drivers use it), zero-g offset +-20 mg (turn-on
    sd).  Departures: the data sheet gives no accelerometer bias instability, no correlation
    time and no random walks; we take B = 40 ug for the accelerometer, tau_c = 100 s, the
    rotors_simulator / PX4 Gazebo IMU plugin default gyro random walk 3.8785e-5
    rad/s^2/sqrt(Hz) (the figure of ``sensors.py``'s ``mems-imu``) and the accelerometer
    random walk 2.0e-4 m/s^3/sqrt(Hz) of Kalibr's IMU noise-model example (the plugin's
    6.0e-3 would swamp the BMI088's white noise already at tau = 1 s).
``icm42688`` (TDK InvenSense ICM-42688-P data sheet DS-000347)
    gyro: noise density 0.0028 deg/s/sqrt(Hz), range +-2000 deg/s, zero-rate offset
    +-0.5 deg/s; accelerometer: noise density 70 ug/sqrt(Hz), range +-16 g, zero-g offset
    +-20 mg.  Departures as for ``bmi088`` (B = 2 deg/h and 40 ug, tau_c = 100 s, the
    rotors_simulator random walks): the data sheet gives none of them.
Neither profile has scale-factor or misalignment errors (both parts are factory-trimmed; the
data sheets give +-1 % / +-0.5 % sensitivity tolerance and +-1 deg / cross-axis figures,
which can be given explicitly).  Both run at 1 kHz (the default ``rate_hz``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import step_jit_inline
from ._suite import _body_from_world, axes, gauss_markov, matrix3, profile_lookup, sample_every
from .rng import STREAM_IMU, _normal, seed_state

__all__ = [
    "GM_SIGMA_PER_B",
    "IMU_PROFILES",
    "allan_gm",
    "imu_delta",
    "imu_init",
    "imu_profile",
    "imu_sample",
    "new_imu_state",
    "pack_imu",
]

G0 = 9.80665  # standard gravity, for g and ug in data sheets
_DEG = math.pi / 180.0

# ---- packed parameters -----------------------------------------------------------------
IMU_TS = 0  # control step, s
IMU_EVERY = 1  # control steps per sample
IMU_DT = 2  # sample period T = every ts, s
IMU_G = 3  # gravity, m/s^2
IMU_GYRO = 4  # first entry of the gyro block
# offsets inside a sensor block (gyro at IMU_GYRO, accelerometer at IMU_ACC)
IMU_O_ND = 0  # 3 noise densities N (units/sqrt(Hz))
IMU_O_WHITE = 3  # 3 white sd per sample N / sqrt(T)
IMU_O_B = 6  # 3 bias instabilities B (IEEE 952)
IMU_O_TAU = 9  # 3 Gauss-Markov correlation times, s (0 = no GM bias)
IMU_O_GM_SIGMA = 12  # 3 GM stationary sd = GM_SIGMA_PER_B B
IMU_O_GM_A = 15  # 3 exp(-T / tau)
IMU_O_GM_Q = 18  # 3 sigma_gm sqrt(1 - a^2)
IMU_O_RW = 21  # 3 random-walk intensities K (units/s/sqrt(Hz) = units/sqrt(s))
IMU_O_RW_STEP = 24  # 3 K sqrt(T)
IMU_O_TURN_ON_SD = 27  # 3 turn-on bias sd
IMU_O_BIAS = 30  # 3 fixed bias added to the turn-on draw
IMU_O_C = 33  # 9 C = diag(1 + scale) M, row-major
IMU_O_RANGE = 42  # 3 saturation limits (inf = none)
IMU_BLOCK = 45
IMU_ACC = IMU_GYRO + IMU_BLOCK
IMU_SIZE = IMU_ACC + IMU_BLOCK

IMU_GYRO_ND = IMU_GYRO + IMU_O_ND
IMU_GYRO_WHITE = IMU_GYRO + IMU_O_WHITE
IMU_GYRO_B = IMU_GYRO + IMU_O_B
IMU_GYRO_TAU = IMU_GYRO + IMU_O_TAU
IMU_GYRO_RW = IMU_GYRO + IMU_O_RW
IMU_GYRO_C = IMU_GYRO + IMU_O_C
IMU_GYRO_RANGE = IMU_GYRO + IMU_O_RANGE
IMU_ACC_ND = IMU_ACC + IMU_O_ND
IMU_ACC_WHITE = IMU_ACC + IMU_O_WHITE
IMU_ACC_B = IMU_ACC + IMU_O_B
IMU_ACC_TAU = IMU_ACC + IMU_O_TAU
IMU_ACC_RW = IMU_ACC + IMU_O_RW
IMU_ACC_C = IMU_ACC + IMU_O_C
IMU_ACC_RANGE = IMU_ACC + IMU_O_RANGE

# ---- state --------------------------------------------------------------------------------
IMU_S_GM = 0  # 6 GM biases (gyro xyz, accel xyz)
IMU_S_RW = 6  # 6 random-walk biases
IMU_S_ON = 12  # 6 turn-on biases (including the fixed bias)
IMU_S_OUT = 18  # 6 held sample (gyro xyz, accel xyz)
IMU_S_COUNT = 24  # samples taken
IMU_S_NSAT = 25  # clipped axis-samples
IMU_STATE_SIZE = 26

# ---- output and delta accumulator -------------------------------------------------------------
IMU_OUT_GYRO = 0  # 3 rad/s
IMU_OUT_ACC = 3  # 3 m/s^2
IMU_OUT_SIZE = 6
DELTA_ANGLE = 0  # 3 rad
DELTA_VEL = 3  # 3 m/s
DELTA_DT = 6  # s
DELTA_SIZE = 7


def allan_gm(tau, sigma, tau_c):
    """Allan deviation of a stationary first-order Gauss-Markov process (module docstring)."""
    r = np.asarray(tau, dtype=float) / tau_c
    em = np.exp(-r)
    return sigma * np.sqrt((2.0 * r - 3.0 + 4.0 * em - em * em) / (r * r))


def _gm_peak():
    r = np.linspace(1.0, 3.0, 200_001)
    f = allan_gm(r, 1.0, 1.0)
    i = int(np.argmax(f))
    return float(f[i]), float(r[i])


#: largest Allan deviation of a unit GM process and where (in units of tau_c)
GM_ALLAN_PEAK, GM_ALLAN_PEAK_AT = _gm_peak()
#: IEEE 952 floor of the bias instability: sigma_A = sqrt(2 ln 2 / pi) B
IEEE_B_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: sigma_gm of the GM process whose Allan peak equals the floor of B
GM_SIGMA_PER_B = IEEE_B_FLOOR / GM_ALLAN_PEAK


def _sensor(gyro_nd, gyro_b, gyro_tau, gyro_rw, gyro_on, gyro_range, acc_nd, acc_b, acc_tau, acc_rw,
            acc_on, acc_range):
    return {
        "gyro_noise_density": gyro_nd, "gyro_bias_instability": gyro_b, "gyro_bias_tau_s": gyro_tau,
        "gyro_random_walk": gyro_rw, "gyro_turn_on_sd": gyro_on, "gyro_range": gyro_range,
        "accel_noise_density": acc_nd, "accel_bias_instability": acc_b, "accel_bias_tau_s": acc_tau,
        "accel_random_walk": acc_rw, "accel_turn_on_sd": acc_on, "accel_range": acc_range,
    }


_UG = 1e-6 * G0
_GYRO_RW = 3.8785e-5  # rotors_simulator gazebo_imu_plugin kDefaultGyroscopeRandomWalk
_ACC_RW = 2.0e-4  # Kalibr IMU noise model example (wiki "IMU Noise Model")

IMU_PROFILES = {
    "ideal": _sensor(0.0, 0.0, 0.0, 0.0, 0.0, None, 0.0, 0.0, 0.0, 0.0, 0.0, None),
    "bmi088": _sensor(0.014 * _DEG, 2.0 / 3600.0 * _DEG, 100.0, _GYRO_RW, 1.0 * _DEG, 2000.0 * _DEG,
                      175.0 * _UG, 40.0 * _UG, 100.0, _ACC_RW, 20e-3 * G0, 24.0 * G0),
    "icm42688": _sensor(0.0028 * _DEG, 2.0 / 3600.0 * _DEG, 100.0, _GYRO_RW, 0.5 * _DEG, 2000.0 * _DEG,
                        70.0 * _UG, 40.0 * _UG, 100.0, _ACC_RW, 20e-3 * G0, 16.0 * G0),
}


def imu_profile(name) -> dict:
    """Keyword arguments of :func:`pack_imu` (all but ``ts``) for ``ideal``, ``bmi088`` or
    ``icm42688`` (numbers and sources in the module docstring)."""
    return profile_lookup("imu", name, IMU_PROFILES)


def _block(prefix, nd, b, tau, rw, on, bias, scale, mis, rng_lim, dt):
    v = np.zeros(IMU_BLOCK)
    nd = axes(f"{prefix}_noise_density", nd, minimum=0.0)
    b = axes(f"{prefix}_bias_instability", b, minimum=0.0)
    tau = axes(f"{prefix}_bias_tau_s", tau, minimum=0.0)
    for i in range(3):
        if b[i] > 0.0 and tau[i] <= 0.0:
            raise ValueError(f"{prefix}_bias_tau_s: got {tau.tolist()}; expected > 0 on every axis with "
                             f"{prefix}_bias_instability > 0 ({b.tolist()})")
    rw = axes(f"{prefix}_random_walk", rw, minimum=0.0)
    on = axes(f"{prefix}_turn_on_sd", on, minimum=0.0)
    bias = axes(f"{prefix}_bias", bias)
    sf = axes(f"{prefix}_scale_factor", scale, minimum=-0.5)
    m = matrix3(f"{prefix}_misalignment", np.eye(3) if mis is None else mis)
    lim = axes(f"{prefix}_range", rng_lim, minimum=0.0, allow_inf=True)
    if np.any(lim <= 0.0):
        raise ValueError(f"{prefix}_range: got {lim.tolist()}; expected > 0 (or None for no saturation)")
    sigma = GM_SIGMA_PER_B * b
    a, q = gauss_markov(sigma, tau, dt)
    v[IMU_O_ND:IMU_O_ND + 3] = nd
    v[IMU_O_WHITE:IMU_O_WHITE + 3] = nd / math.sqrt(dt)
    v[IMU_O_B:IMU_O_B + 3] = b
    v[IMU_O_TAU:IMU_O_TAU + 3] = np.where(b > 0.0, tau, 0.0)
    v[IMU_O_GM_SIGMA:IMU_O_GM_SIGMA + 3] = sigma
    v[IMU_O_GM_A:IMU_O_GM_A + 3] = np.where(b > 0.0, a, 0.0)
    v[IMU_O_GM_Q:IMU_O_GM_Q + 3] = np.where(b > 0.0, q, 0.0)
    v[IMU_O_RW:IMU_O_RW + 3] = rw
    v[IMU_O_RW_STEP:IMU_O_RW_STEP + 3] = rw * math.sqrt(dt)
    v[IMU_O_TURN_ON_SD:IMU_O_TURN_ON_SD + 3] = on
    v[IMU_O_BIAS:IMU_O_BIAS + 3] = bias
    v[IMU_O_C:IMU_O_C + 9] = (np.diag(1.0 + sf) @ m).ravel()
    v[IMU_O_RANGE:IMU_O_RANGE + 3] = lim
    return v


def pack_imu(*, ts, rate_hz=1000.0, gravity_m_s2=9.81,
             gyro_noise_density=0.0, gyro_bias_instability=0.0, gyro_bias_tau_s=0.0,
             gyro_random_walk=0.0, gyro_turn_on_sd=0.0, gyro_bias=0.0, gyro_scale_factor=0.0,
             gyro_misalignment=None, gyro_range=2000.0 * _DEG,
             accel_noise_density=0.0, accel_bias_instability=0.0, accel_bias_tau_s=0.0,
             accel_random_walk=0.0, accel_turn_on_sd=0.0, accel_bias=0.0, accel_scale_factor=0.0,
             accel_misalignment=None, accel_range=16.0 * G0) -> np.ndarray:
    """Pack the IMU model for :func:`imu_sample` (``IMU_SIZE`` float64).

    Every per-axis argument takes one number (all axes) or three.  Gyro units rad/s, the
    accelerometer's m/s^2 (datasheet g: ``G0 = 9.80665``).

    Parameters
    ----------
    ts : float
        Control step, s (> 0).
    rate_hz : float
        IMU sample rate; ``1 / (rate_hz ts)`` must be an integer (default 1 kHz).
    gravity_m_s2 : float
        The plant's gravity g (> 0), for the specific force.
    gyro_noise_density, accel_noise_density : float or 3 floats
        White noise density N, units/sqrt(Hz) (>= 0); per-sample sd ``N sqrt(rate_hz)``.
    gyro_bias_instability, accel_bias_instability : float or 3 floats
        IEEE 952 bias instability B (>= 0), the GM sd is ``GM_SIGMA_PER_B B``.
    gyro_bias_tau_s, accel_bias_tau_s : float or 3 floats
        GM correlation time, s (> 0 where B > 0).
    gyro_random_walk, accel_random_walk : float or 3 floats
        Rate / acceleration random walk K, units/sqrt(s) (>= 0).
    gyro_turn_on_sd, accel_turn_on_sd : float or 3 floats
        Sd of the turn-on bias drawn once at start (>= 0).
    gyro_bias, accel_bias : float or 3 floats
        A fixed bias added to the turn-on draw.
    gyro_scale_factor, accel_scale_factor : float or 3 floats
        Fractional scale-factor errors (> -0.5).
    gyro_misalignment, accel_misalignment : 3x3 or None
        Misalignment matrix M (None: identity).  ``C = diag(1 + scale_factor) M``.
    gyro_range, accel_range : float, 3 floats or None
        Saturation limit (> 0); None: no saturation.  Defaults +-2000 deg/s and +-16 g.
    """
    every = sample_every("rate_hz", rate_hz, ts)
    h = float(ts)
    dt = every * h
    g = axes("gravity_m_s2", gravity_m_s2, minimum=0.0)[0]
    if g <= 0.0:
        raise ValueError(f"gravity_m_s2: got {gravity_m_s2!r}; expected a finite number > 0")
    p = np.zeros(IMU_SIZE)
    p[IMU_TS] = h
    p[IMU_EVERY] = every
    p[IMU_DT] = dt
    p[IMU_G] = g
    p[IMU_GYRO:IMU_GYRO + IMU_BLOCK] = _block(
        "gyro", gyro_noise_density, gyro_bias_instability, gyro_bias_tau_s, gyro_random_walk,
        gyro_turn_on_sd, gyro_bias, gyro_scale_factor, gyro_misalignment, gyro_range, dt)
    p[IMU_ACC:IMU_ACC + IMU_BLOCK] = _block(
        "accel", accel_noise_density, accel_bias_instability, accel_bias_tau_s, accel_random_walk,
        accel_turn_on_sd, accel_bias, accel_scale_factor, accel_misalignment, accel_range, dt)
    return p


def _check_params(params):
    a = np.ascontiguousarray(params, dtype=float)
    if a.shape != (IMU_SIZE,):
        raise ValueError(f"imu params: got shape {a.shape}; expected ({IMU_SIZE},) from pack_imu")
    return a


@njit(cache=True, error_model="numpy")
def imu_init(params, state, rng):
    """Start the IMU state: turn-on biases and stationary GM biases drawn from ``rng``."""
    for k in range(IMU_STATE_SIZE):
        state[k] = 0.0
    for j in range(2):
        blk = IMU_GYRO if j == 0 else IMU_ACC
        for i in range(3):
            b = params[blk + IMU_O_BIAS + i]
            sd = params[blk + IMU_O_TURN_ON_SD + i]
            if sd > 0.0:
                b += sd * _normal(rng)
            state[IMU_S_ON + 3 * j + i] = b
    for j in range(2):
        blk = IMU_GYRO if j == 0 else IMU_ACC
        for i in range(3):
            sd = params[blk + IMU_O_GM_SIGMA + i]
            if params[blk + IMU_O_GM_Q + i] > 0.0:
                state[IMU_S_GM + 3 * j + i] = sd * _normal(rng)


def new_imu_state(params, seed, stream=STREAM_IMU):
    """``(state, rng)``: the IMU state started by :func:`imu_init` from
    ``seed_state(seed, stream)``, and that generator (advanced past the start draws) for
    :func:`imu_sample`."""
    p = _check_params(params)
    rng = seed_state(seed, stream)
    st = np.zeros(IMU_STATE_SIZE)
    imu_init(p, st, rng)
    return st, rng


@njit(cache=True, error_model="numpy", inline="always")
def _imu_axis(params, state, rng, blk, j, x0, x1, x2, nsat):
    """Measure one sensor (block ``blk``, state slot ``j``) of truth (x0, x1, x2) into the held
    output; returns the updated clip count."""
    c = blk + IMU_O_C
    for i in range(3):
        y = params[c + 3 * i] * x0 + params[c + 3 * i + 1] * x1 + params[c + 3 * i + 2] * x2
        y += state[IMU_S_ON + 3 * j + i] + state[IMU_S_GM + 3 * j + i] + state[IMU_S_RW + 3 * j + i]
        sd = params[blk + IMU_O_WHITE + i]
        if sd > 0.0:
            y += sd * _normal(rng)
        lim = params[blk + IMU_O_RANGE + i]
        if y > lim:
            y = lim
            nsat += 1
        elif y < -lim:
            y = -lim
            nsat += 1
        state[IMU_S_OUT + 3 * j + i] = y
    return nsat


@step_jit_inline
def imu_sample(params, state, rng, step, s, acc_world, out):
    """IMU output at control step ``step`` (``t = step ts``) into ``out`` (``IMU_OUT_SIZE``).

    ``s`` is the true 12-state, ``acc_world`` the true world acceleration (3, m/s^2).  Returns
    1 if a new sample was taken at this step (``step % every == 0``), else 0 (``out`` then
    holds the previous sample; before the first one, zeros).
    """
    every = int(params[IMU_EVERY])
    new = 0
    if step % every == 0:
        nsat = int(state[IMU_S_NSAT])
        nsat = _imu_axis(params, state, rng, IMU_GYRO, 0, s[9], s[10], s[11], nsat)
        g = params[IMU_G]
        # specific force: R^T (a_w + g e_z)
        f0, f1, f2 = _body_from_world(s, acc_world[0], acc_world[1], acc_world[2] + g)
        nsat = _imu_axis(params, state, rng, IMU_ACC, 1, f0, f1, f2, nsat)
        state[IMU_S_NSAT] = nsat
        state[IMU_S_COUNT] += 1.0
        # advance the bias processes to the next sample
        for j in range(2):
            blk = IMU_GYRO if j == 0 else IMU_ACC
            for i in range(3):
                q = params[blk + IMU_O_GM_Q + i]
                if q > 0.0:
                    k = IMU_S_GM + 3 * j + i
                    state[k] = params[blk + IMU_O_GM_A + i] * state[k] + q * _normal(rng)
        for j in range(2):
            blk = IMU_GYRO if j == 0 else IMU_ACC
            for i in range(3):
                w = params[blk + IMU_O_RW_STEP + i]
                if w > 0.0:
                    state[IMU_S_RW + 3 * j + i] += w * _normal(rng)
        new = 1
    for i in range(IMU_OUT_SIZE):
        out[i] = state[IMU_S_OUT + i]
    return new


@njit(cache=True, error_model="numpy", inline="always")
def imu_delta(params, out, acc):
    """Add one IMU sample ``out`` to the accumulator ``acc`` (``DELTA_SIZE``): delta angle
    ``+= gyro T``, delta velocity ``+= accel T``, elapsed time ``+= T``.  Call it when
    :func:`imu_sample` returns 1; zero ``acc`` after the estimator has used it."""
    dt = params[IMU_DT]
    for i in range(3):
        acc[DELTA_ANGLE + i] += out[IMU_OUT_GYRO + i] * dt
        acc[DELTA_VEL + i] += out[IMU_OUT_ACC + i] * dt
    acc[DELTA_DT] += dt
