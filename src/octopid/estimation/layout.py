r"""Packed layouts of the error-state EKF: parameters (``EP_*``), state (``ES_*``), output (``EO_*``).

Everything the compiled filter reads or keeps is one flat float64 vector, so the closed-loop
kernel can hold it in its work arrays.  The fixed part of the state has constant offsets; the
three ring buffers (filter-rate IMU deltas, and the GNSS, barometer and magnetometer
measurements waiting for the delayed horizon) follow it at the offsets ``pack_ekf`` stores
in the parameters (``EP_OFF_*``), because their lengths depend on the parameters.

Nominal state (``X_*``, 20 numbers): position p (world, m), velocity v (world, m/s),
attitude quaternion q (Hamilton ``[w, x, y, z]``, body -> world), gyro bias b_g (rad/s),
accelerometer bias b_a (m/s^2), GNSS position error b_n (m, world), barometer drift b_h (m).
Error state (``E_*``, 19 numbers): dp, dv, dtheta (the local, body-frame angle error:
``q_true = q (x) Exp(dtheta)``), db_g, db_a, db_n, db_h.  The first 15 are the INS states of
Solà; ``b_n`` and ``b_h`` are state augmentations for the first-order Gauss-Markov GNSS
position error (``EP_GB_ON``) and barometer drift (``EP_HB_ON``); off, a block stays
decoupled from the others (unit variance, no coupling: its rows add exact zeros to every
other entry) and no measurement reads it.  World frame z up, gravity ``-g e_z``,
body frame front-left-up (docs/model.md).

Update types (``T_*``): GNSS position, GNSS velocity, barometric height, magnetometer field
vector; each keeps the counters ``C_*`` at ``ES_COUNTERS + NC * type``.
"""

from __future__ import annotations

import math

import numpy as np

from ..validate import count, real, vector

__all__ = [
    "EKF_DIVERGED",
    "EKF_RUNNING",
    "EKF_UNALIGNED",
    "ekf_counters",
    "new_ekf_state",
    "pack_ekf",
]

# ---- nominal state (19) -------------------------------------------------------------------
X_P = 0
X_V = 3
X_Q = 6
X_BG = 10
X_BA = 13
X_GB = 16  # GNSS position error (Gauss-Markov state augmentation)
X_HB = 19  # barometer height drift (Gauss-Markov state augmentation)
NX = 20

# ---- error state (19) ---------------------------------------------------------------------
E_P = 0
E_V = 3
E_TH = 6
E_BG = 9
E_BA = 12
E_GB = 15
E_HB = 18
NE = 19
NE_INS = 15  #: the INS error states (NEES of the consistency tests)

# ---- update types and their counters ------------------------------------------------------
T_GNSS_POS = 0
T_GNSS_VEL = 1
T_BARO = 2
T_MAG = 3
N_TYPES = 4
TYPE_NAMES = ("gnss_pos", "gnss_vel", "baro", "mag")
TYPE_DIM = (3, 3, 1, 3)

C_FUSED = 0  # updates fused
C_REJECTED = 1  # updates refused by the innovation gate
C_LATE = 2  # measurements older than the delayed horizon (dropped)
C_DROPPED = 3  # measurements overwritten in a full buffer
C_NIS = 4  # NIS of the last fused (or tested) update
C_NIS_SUM = 5  # sum of the NIS of the fused updates
C_TEST = 6  # largest per-axis test ratio |innovation| / (gate sigma) of the last update
C_INNOV = 7  # 3: innovations of the last update (axis by axis, before fusion)
C_INNOV_VAR = 10  # 3: their variances S
NC = 13

# ---- status --------------------------------------------------------------------------------
EKF_UNALIGNED = 0  #: not aligned yet: predict and fusion do nothing
EKF_RUNNING = 1
EKF_DIVERGED = 2  #: covariance non-finite or not positive definite: the filter is frozen

# ---- state (fixed part) --------------------------------------------------------------------
ES_X = 0  # NX nominal state at the delayed horizon ES_T
ES_P = ES_X + NX  # NE x NE covariance of the error state (row major)
ES_T = ES_P + NE * NE  # time of the delayed horizon, s
ES_TNOW = ES_T + 1  # time of the newest filter-rate IMU delta, s
ES_STATUS = ES_T + 2  # EKF_UNALIGNED / EKF_RUNNING / EKF_DIVERGED
ES_T_DIVERGED = ES_T + 3  # ES_TNOW when the divergence was found (nan before)
ES_XNOW = ES_T + 4  # NX nominal state at ES_TNOW (output predictor)
ES_ACC_Q = ES_XNOW + NX  # 4 accumulated rotation of the IMU samples since the last filter step
ES_ACC_DV = ES_ACC_Q + 4  # 3 accumulated delta velocity (in the frame at the accumulation start)
ES_ACC_DT = ES_ACC_DV + 3  # accumulated time, s
ES_ACC_N = ES_ACC_DT + 1  # accumulated IMU samples
ES_RATE = ES_ACC_N + 1  # 3 last raw gyro rate dtheta / dt, rad/s
ES_IMU_HEAD = ES_RATE + 3  # ring slot of the oldest buffered filter-rate delta
ES_IMU_COUNT = ES_IMU_HEAD + 1  # buffered filter-rate deltas
ES_N_PREDICT = ES_IMU_HEAD + 2  # predictions of the delayed filter
ES_COUNTERS = ES_IMU_HEAD + 3  # N_TYPES x NC counters
ES_WORK = ES_COUNTERS + N_TYPES * NC  # 3 x NE x NE scratch matrices
N_WORK = 3
ES_XBACK = ES_WORK + N_WORK * NE * NE  # NX nominal state saved before a fusion
ES_STEP = ES_XBACK + NX  # 7 filter-rate delta of ekf_step_imu: dtheta (3), dvel (3), dt
ES_DIRTY = ES_STEP + 7  # 1 when a fusion changed the delayed state since the output predictor ran
ES_SCR = ES_DIRTY + 1  # small scratch of the compiled functions (no allocation per call):
SCR_R = 0  # 9 R(q) of the prediction
SCR_ABC = SCR_R + 9  # 27 the F_x blocks A, B, C
SCR_RF = SCR_ABC + 27  # 9 R(q) of the fusion
SCR_H = SCR_RF + 9  # NE row of H
SCR_U = SCR_H + NE  # NE P h^T
SCR_DX = SCR_U + NE  # NE error-state correction
SCR_Z = SCR_DX + NE  # 3 measurement of ekf_fuse_baro / _mag
SCR_RV = SCR_Z + 3  # 3 its variances
SCR_V = SCR_RV + 3  # 12 a pushed measurement
SCR_XO = SCR_V + 12  # NX the nominal state of ekf_output
SCR_RO = SCR_XO + NX  # 9 R(q) of ekf_output
N_SCR = SCR_RO + 9
ES_FIXED = ES_SCR + N_SCR

IMU_SLOT = 8  # dtheta (3), dvel (3), dt, t_end
GNSS_SLOT = 13  # t, pos (3), vel (3), var_pos (3), var_vel (3)
BARO_SLOT = 2  # t, height
MAG_SLOT = 4  # t, field (3) body frame
# each measurement ring: [head, count, slots...]
RING_HEAD = 0
RING_COUNT = 1
RING_DATA = 2

# ---- parameters ----------------------------------------------------------------------------
EP_DT = 0  # filter period 1 / filter_rate_hz, s
EP_GYRO_ND = 1  # gyro white noise density, rad/s/sqrt(Hz)
EP_ACCEL_ND = 2  # accelerometer white noise density, m/s^2/sqrt(Hz)
EP_GYRO_RW = 3  # gyro bias random walk, rad/s/sqrt(s)
EP_ACCEL_RW = 4  # accelerometer bias random walk, m/s^2/sqrt(s)
EP_G = 5  # gravity, m/s^2
EP_N_DELAY = 6  # delayed horizon in filter periods
EP_USE_TOV = 7  # 1: fuse at the time of validity; 0: as if measured on arrival
EP_GATE = 8  # 4 gates in sigma per update type (T_*)
EP_BARO_SD = 12  # barometer height noise, m
EP_MAG_SD = 13  # magnetometer noise per axis, field units
EP_MAG_FIELD = 14  # 3 earth field in the world frame, field units
EP_INIT_SD = 17  # 6: position, velocity (m, m/s), tilt, yaw (rad), gyro bias, accel bias
EP_NB = 23  # IMU ring slots (N_DELAY + 1)
EP_NMEAS = 24  # slots of each measurement ring
EP_OFF_IMU = 25
EP_OFF_GNSS = 26
EP_OFF_BARO = 27
EP_OFF_MAG = 28
EP_STATE_SIZE = 29
EP_PD_EPS = 30  # smallest pivot the positive-definiteness check accepts
EP_GB_ON = 31  # 1: the GNSS position error is a Gauss-Markov state (E_GB) read by the fixes
EP_GB_SD = 32  # 3 its stationary sd per axis (world x, y, z), m
EP_GB_TAU = 35  # 3 its correlation times, s (0: white, re-drawn every filter period)
EP_HB_ON = 38  # 1: the barometer drift is a Gauss-Markov state (E_HB) read by the baro
EP_HB_SD = 39  # its stationary sd, m
EP_HB_TAU = 40  # its correlation time, s (0: white, re-drawn every filter period)
EP_HB_INIT_SD = 41  # its sd at alignment, m (the stationary sd and any constant offset)
EP_SIZE = 42

INIT_POS = 0
INIT_VEL = 1
INIT_TILT = 2
INIT_YAW = 3
INIT_BG = 4
INIT_BA = 5

_DEG = math.pi / 180.0
#: BMI088 gyro noise density 0.014 deg/s/sqrt(Hz) (Bosch datasheet BST-BMI088-DS001)
GYRO_ND_BMI088 = 0.014 * _DEG
#: BMI088 accelerometer noise density 175 ug/sqrt(Hz) (same datasheet, +-3 g range class)
ACCEL_ND_BMI088 = 175e-6 * 9.80665
#: rotors_simulator / PX4 Gazebo IMU plugin bias random walk figure with a factor 2 (as
#: world/sensors.py ``mems-imu``): 3.88e-5 rad/s/sqrt(s)
GYRO_RW_DEFAULT = 2.0 * 4.0 / 3600.0 * _DEG
#: rotors_simulator accelerometer turn-on bias random walk 6e-3 m/s^2/sqrt(s) / 10: a bias
#: that moves by about 1 mg per minute
ACCEL_RW_DEFAULT = 6.0e-4


def pack_ekf(*, filter_rate_hz=100.0, gyro_noise_density=GYRO_ND_BMI088,
             accel_noise_density=ACCEL_ND_BMI088, gyro_bias_rw=GYRO_RW_DEFAULT,
             accel_bias_rw=ACCEL_RW_DEFAULT, gravity=9.81, delay_horizon_s=0.2,
             use_validity_time=True, gate_gnss_pos=5.0, gate_gnss_vel=5.0, gate_baro=5.0,
             gate_mag=3.0, baro_sd=0.5, mag_sd=0.005, mag_field=(0.2, 0.0, -0.45),
             init_pos_sd=1.0, init_vel_sd=0.5, init_tilt_sd=0.03, init_yaw_sd=0.2,
             init_gyro_bias_sd=0.005, init_accel_bias_sd=0.1, meas_buffer=32,
             gnss_pos_error_sd=None, gnss_pos_error_tau_s=(0.0, 0.0, 0.0),
             baro_drift_sd=None, baro_drift_tau_s=0.0, baro_drift_init_sd=None) -> np.ndarray:
    """Validate and pack the EKF parameters.

    Parameters
    ----------
    filter_rate_hz : float
        Rate of the covariance prediction (> 0; PX4 EKF2 runs at 100 Hz).
    gyro_noise_density, accel_noise_density : float
        White noise densities (>= 0), rad/s/sqrt(Hz) and m/s^2/sqrt(Hz).  Defaults: BMI088.
    gyro_bias_rw, accel_bias_rw : float
        Bias random walks (>= 0), rad/s/sqrt(s) and m/s^2/sqrt(s).  A Gauss-Markov bias
        instability is modelled as a random walk of the same short-term growth.
    gravity : float
        g (> 0), m/s^2.
    delay_horizon_s : float
        How far behind now the filter runs (>= 0): the longest measurement latency it can
        fuse at the time of validity (PX4 EKF2: the largest sensor delay).
    use_validity_time : bool
        False fuses every measurement as if it were valid when it is pushed (latency ignored;
        for comparison only).
    gate_gnss_pos, gate_gnss_vel, gate_baro, gate_mag : float
        Innovation gates in sigma (> 0): an update is refused if any axis has
        ``|innovation| > gate sqrt(S)`` (PX4 EKF2_GPS_P_GATE, _V_GATE, EKF2_BARO_GATE 5,
        EKF2_MAG_GATE 3).
    baro_sd : float
        Barometer height noise (> 0), m.
    mag_sd : float
        Magnetometer noise per axis (> 0), in the units of ``mag_field``.
    mag_field : array_like, shape (3,)
        Earth field in the world frame (x, y horizontal, z up; non-zero).
    init_pos_sd, init_vel_sd, init_tilt_sd, init_yaw_sd, init_gyro_bias_sd, init_accel_bias_sd : float
        1-sigma of the initial covariance set by ``ekf_align`` (> 0).
    meas_buffer : int
        Slots of each measurement buffer (>= 1); a full buffer drops its oldest entry.
    gnss_pos_error_sd, gnss_pos_error_tau_s : array_like, shape (3,), or None
        The GNSS position error as a first-order Gauss-Markov process per world axis
        (stationary sd >= 0, m; correlation time >= 0, s; 0: white): the error states
        ``E_GB`` model it (state augmentation; Gelb, "Applied Optimal Estimation" 1974,
        Sec. 4.5; Groves, "Principles of GNSS, Inertial, and Multisensor Integrated Navigation
        Systems" 2013, Sec. 14.2.7), each fix reads ``p + b_n`` plus its own white variance.
        None (default): no augmentation, the fixes read ``p`` with their variance.
    baro_drift_sd, baro_drift_tau_s, baro_drift_init_sd : float or None
        The barometer's drift as a first-order Gauss-Markov process (stationary sd >= 0, m;
        correlation time >= 0, s; 0: white): the error state ``E_HB`` models it (the same
        state augmentation), each reading is ``p_z + b_h`` plus the white ``baro_sd``.  The
        state starts at 0 with sd ``baro_drift_init_sd`` (default: ``baro_drift_sd``).
        PX4's EKF2 estimates the same offset in a separate one-state filter against its
        height reference (``HeightBiasEstimator``); here it is a filter state, so its
        correlation with the height is kept.  None (default): no augmentation.

    Returns
    -------
    ndarray, shape (EP_SIZE,)
    """
    rate = real("filter_rate_hz", filter_rate_hz, lo=0.0, lo_open=True, hi=1e5)
    nd_g = real("gyro_noise_density", gyro_noise_density, lo=0.0, hi=1e3)
    nd_a = real("accel_noise_density", accel_noise_density, lo=0.0, hi=1e3)
    rw_g = real("gyro_bias_rw", gyro_bias_rw, lo=0.0, hi=1e3)
    rw_a = real("accel_bias_rw", accel_bias_rw, lo=0.0, hi=1e3)
    g = real("gravity", gravity, lo=0.0, lo_open=True, hi=1e3)
    horizon = real("delay_horizon_s", delay_horizon_s, lo=0.0, hi=10.0)
    if not isinstance(use_validity_time, bool | np.bool_):
        raise ValueError(f"use_validity_time: got {use_validity_time!r}; expected True or False")
    gates = [real(n, v, lo=0.0, lo_open=True, hi=1e3) for n, v in (
        ("gate_gnss_pos", gate_gnss_pos), ("gate_gnss_vel", gate_gnss_vel),
        ("gate_baro", gate_baro), ("gate_mag", gate_mag))]
    sd_baro = real("baro_sd", baro_sd, lo=0.0, lo_open=True, hi=1e6)
    sd_mag = real("mag_sd", mag_sd, lo=0.0, lo_open=True, hi=1e6)
    field = vector("mag_field", mag_field, 3)
    if not np.any(field != 0.0):
        raise ValueError(f"mag_field: got {field.tolist()}; expected a non-zero field vector")
    init = [real(n, v, lo=0.0, lo_open=True, hi=1e6) for n, v in (
        ("init_pos_sd", init_pos_sd), ("init_vel_sd", init_vel_sd),
        ("init_tilt_sd", init_tilt_sd), ("init_yaw_sd", init_yaw_sd),
        ("init_gyro_bias_sd", init_gyro_bias_sd), ("init_accel_bias_sd", init_accel_bias_sd))]
    nmeas = count("meas_buffer", meas_buffer, lo=1, hi=100_000)
    gb_on = gnss_pos_error_sd is not None
    gb_sd = np.zeros(3)
    gb_tau = np.zeros(3)
    if gb_on:
        gb_sd = vector("gnss_pos_error_sd", gnss_pos_error_sd, 3)
        gb_tau = vector("gnss_pos_error_tau_s", gnss_pos_error_tau_s, 3)
        for name, v in (("gnss_pos_error_sd", gb_sd), ("gnss_pos_error_tau_s", gb_tau)):
            if not np.all(v >= 0.0):
                raise ValueError(f"{name}: got {v.tolist()}; expected numbers >= 0")
        gb_sd = np.maximum(gb_sd, 1e-6)  # an error-free axis: a 1 um state, still PD
    hb_on = baro_drift_sd is not None
    if not hb_on and baro_drift_init_sd is not None:
        raise ValueError(f"baro_drift_init_sd: got {baro_drift_init_sd!r} without baro_drift_sd; "
                         "expected baro_drift_sd too (the drift state's sd)")
    hb_sd = hb_tau = hb_init = 0.0
    if hb_on:
        hb_sd = max(real("baro_drift_sd", baro_drift_sd, lo=0.0, hi=1e6), 1e-6)
        hb_tau = real("baro_drift_tau_s", baro_drift_tau_s, lo=0.0, hi=1e9)
        hb_init = hb_sd if baro_drift_init_sd is None else real(
            "baro_drift_init_sd", baro_drift_init_sd, lo=0.0, lo_open=True, hi=1e6)
    dt = 1.0 / rate
    n_delay = int(math.ceil(horizon / dt - 1e-9))
    if n_delay > 100_000:
        raise ValueError(f"delay_horizon_s: got {horizon:g}; expected at most 100000 filter periods "
                         f"({100_000 * dt:g} s at {rate:g} Hz)")
    ep = np.zeros(EP_SIZE)
    ep[EP_DT] = dt
    ep[EP_GYRO_ND] = nd_g
    ep[EP_ACCEL_ND] = nd_a
    ep[EP_GYRO_RW] = rw_g
    ep[EP_ACCEL_RW] = rw_a
    ep[EP_G] = g
    ep[EP_N_DELAY] = n_delay
    ep[EP_USE_TOV] = 1.0 if use_validity_time else 0.0
    ep[EP_GATE : EP_GATE + N_TYPES] = gates
    ep[EP_BARO_SD] = sd_baro
    ep[EP_MAG_SD] = sd_mag
    ep[EP_MAG_FIELD : EP_MAG_FIELD + 3] = field
    ep[EP_INIT_SD : EP_INIT_SD + 6] = init
    nb = n_delay + 1
    ep[EP_NB] = nb
    ep[EP_NMEAS] = nmeas
    off = ES_FIXED
    ep[EP_OFF_IMU] = off
    off += IMU_SLOT * nb
    ep[EP_OFF_GNSS] = off
    off += RING_DATA + GNSS_SLOT * nmeas
    ep[EP_OFF_BARO] = off
    off += RING_DATA + BARO_SLOT * nmeas
    ep[EP_OFF_MAG] = off
    off += RING_DATA + MAG_SLOT * nmeas
    ep[EP_STATE_SIZE] = off
    ep[EP_PD_EPS] = 1e-30
    ep[EP_GB_ON] = 1.0 if gb_on else 0.0
    ep[EP_GB_SD : EP_GB_SD + 3] = gb_sd
    ep[EP_GB_TAU : EP_GB_TAU + 3] = gb_tau
    ep[EP_HB_ON] = 1.0 if hb_on else 0.0
    ep[EP_HB_SD] = hb_sd
    ep[EP_HB_TAU] = hb_tau
    ep[EP_HB_INIT_SD] = hb_init
    return ep


def check_params(params) -> np.ndarray:
    """``params`` as a float64 array of shape (EP_SIZE,) from :func:`pack_ekf`, or ValueError."""
    a = np.ascontiguousarray(params, dtype=float)
    if a.shape != (EP_SIZE,):
        raise ValueError(f"ekf params: got shape {a.shape}; expected ({EP_SIZE},) from pack_ekf")
    return a


def new_ekf_state(params) -> np.ndarray:
    """A zeroed, unaligned filter state (``EKF_UNALIGNED``) of length ``params[EP_STATE_SIZE]``.

    Call ``ekf_align`` before the first ``ekf_predict``.
    """
    ep = check_params(params)
    st = np.zeros(int(ep[EP_STATE_SIZE]))
    st[ES_X + X_Q] = 1.0
    st[ES_XNOW + X_Q] = 1.0
    st[ES_ACC_Q] = 1.0
    st[ES_STATUS] = EKF_UNALIGNED
    st[ES_T_DIVERGED] = math.nan
    return st


def ekf_counters(state) -> dict:
    """The per-type counters as a dict ``{type name: {fused, rejected, late, dropped, nis,
    nis_sum, nis_mean}}`` (Python side, for logs and tests)."""
    st = np.asarray(state, dtype=float)
    out = {}
    for k, name in enumerate(TYPE_NAMES):
        c = ES_COUNTERS + NC * k
        fused = int(st[c + C_FUSED])
        out[name] = {
            "fused": fused,
            "rejected": int(st[c + C_REJECTED]),
            "late": int(st[c + C_LATE]),
            "dropped": int(st[c + C_DROPPED]),
            "nis": float(st[c + C_NIS]),
            "nis_sum": float(st[c + C_NIS_SUM]),
            "nis_mean": float(st[c + C_NIS_SUM]) / fused if fused else math.nan,
        }
    return out
