"""Section ``[estimator]``: what turns the sensors into the state the controller flies on.

``kind = "truth"`` (default): the controller reads the true state, or the noisy copy of
``[sensors] kind = "state"``: the flights of before the estimator, bit for bit.
``kind = "ekf"``: the error-state EKF of ``estimation`` on the sensor suite of
``[sensors] kind = "suite"`` (required: an error otherwise, before flying).

Filter defaults derived from the sensor profiles (each can be given instead):

* IMU noise densities: the IMU's white-noise densities;
* bias random walks: ``sqrt(K^2 + 2 sigma_gm^2 / tau_c)``, the IMU's random walk plus the
  short-term growth of its Gauss-Markov bias instability (driving intensity
  ``sigma_gm sqrt(2 / tau_c)``); initial bias sd: ``sqrt(turn_on_sd^2 + bias^2 + sigma_gm^2)``
  (the turn-on spread, the fixed bias and the stationary GM bias);
* GNSS position, ``gnss_error_model = "state"`` (default): the fix errors are first-order
  Gauss-Markov processes (``world.gnss``), and the filter carries them as three error states
  (state augmentation: ``estimation.pack_ekf(gnss_pos_error_sd=, gnss_pos_error_tau_s=)``)
  with the receiver model's sigma and tau; each fix then adds only a white floor of
  (sigma / 100)^2 (the model has no white part).  ``"white"``: the errors fused as white
  noise with the variance of the equivalent white noise of the process,
  ``sigma^2 max(1, 2 tau / T)`` (the GM's low-frequency PSD ``2 sigma^2 tau`` over the fix
  period T; ``gnss_var_factor`` replaces the factor, axis by axis the same number): safe
  against over-confidence, far too pessimistic over the filter's own time constants
  (mean NIS 0.04 per fix on paper-tuned-rtk, docs/world.md);
* GNSS velocity: white in every profile (``vel_tau_s = 0``: factor 1); a correlated
  velocity error is fused with the equivalent white variance as above;
* baro, ``baro_error_model = "white"`` (default): ``sqrt(noise_sd^2 + drift_sigma^2 max(1,
  2 tau / T))`` as a white sd (the drift is Gauss-Markov too: the same equivalent white
  variance; else a 0.5 m drift fused at 50 Hz would pull the height as hard as the GNSS):
  never overconfident, but 87 m for the ms5611, so the baro is all but unused (NIS ~1e-6).
  ``"state"``: the drift is a filter state (``pack_ekf(baro_drift_sd=, baro_drift_tau_s=)``,
  the profile's sigma and tau, starting with sd ``hypot(sigma, bias_m)``) and each reading
  is fused with the white ``noise_sd`` only (floor 1 mm; docs/world.md has the figures);
* magnetometer: its noise sd and the earth field of ``[sensors.mag]``
  (``world.mag.earth_field``, the same ENU world frame);
* delayed horizon: the GNSS latency (so fixes are fused at their time of validity).

Alignment at t = 0 (``kernel.ins``): attitude from the accelerometer at rest and the true
yaw; ``align_position = "truth"`` (default): the true position with ``init_pos_sd``;
``"gnss"``: the GNSS fix of validity t = 0 (the truth plus the receiver's error then) with the
receiver's sigma, as PX4's EKF2 takes its origin from GNSS (needs ``[sensors.gnss]``).

Packs ``ins`` and ``ins_st0`` (``kernel.ins.pack_ins``; empty when off) and seeds the
``STREAM_IMU`` .. ``STREAM_MAG`` rows of ``rng_seed``.  Imports ``world`` (the suite's
modules), ``estimation.pack_ekf``, ``kernel.ins`` and ``scenario.numbers``.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from ...estimation import pack_ekf
from ...kernel.ins import pack_ins
from ...world.baro import (
    BARO_BIAS,
    BARO_DRIFT_SIGMA,
    BARO_DRIFT_TAU,
    BARO_DT,
    baro_profile,
    pack_baro,
)
from ...world.gnss import GNSS_DT, GNSS_SIGMA, GNSS_TAU, gnss_profile, pack_gnss
from ...world.imu import GM_SIGMA_PER_B, imu_profile, pack_imu
from ...world.mag import earth_field, mag_profile, pack_mag
from ..numbers import NonNeg, Pos, Spec
from .base import Build
from .sensors import GnssSpec, ImuSpec


class EstimatorSpec(Spec):
    """``kind = "truth"`` or ``"ekf"`` (module docstring); the filter's numbers (``None``:
    derived from the sensors)."""

    kind: Literal["truth", "ekf"] = "truth"
    filter_rate_hz: Pos = 100.0
    gate_gnss_pos: Pos = 5.0
    gate_gnss_vel: Pos = 5.0
    gate_baro: Pos = 5.0
    gate_mag: Pos = 3.0
    gnss_var_factor: Pos | None = None
    gnss_error_model: Literal["state", "white"] = "state"
    baro_error_model: Literal["white", "state"] = "white"
    delay_horizon_s: NonNeg | None = None
    gyro_noise_density: NonNeg | None = None
    accel_noise_density: NonNeg | None = None
    gyro_bias_rw: NonNeg | None = None
    accel_bias_rw: NonNeg | None = None
    baro_sd: Pos | None = None
    init_pos_sd: Pos = 0.1
    init_vel_sd: Pos = 0.1
    init_tilt_sd: Pos = 0.01
    init_yaw_sd: Pos = 0.05
    init_gyro_bias_sd: Pos | None = None
    init_accel_bias_sd: Pos | None = None
    align_position: Literal["truth", "gnss"] = "truth"


def _packed(name: str, fn, **kw):
    """``fn(**kw)`` with its ValueError naming the key under ``sensors.<name>.``."""
    try:
        return fn(**kw)
    except ValueError as exc:
        raise ValueError(f"sensors.{name}.{exc}") from None


def _imu_figures(kw: dict, prefix: str) -> tuple[float, float, float]:
    """(noise density, bias random walk, initial bias sd) of one IMU sensor (worst axis)."""
    def ax(key):
        v = kw.get(f"{prefix}_{key}", 0.0)
        return float(np.max(np.abs(np.atleast_1d(np.asarray(0.0 if v is None else v, float)))))
    nd = ax("noise_density")
    sigma_gm = GM_SIGMA_PER_B * ax("bias_instability")
    tau = ax("bias_tau_s")
    rw = ax("random_walk")
    rw_eff = math.sqrt(rw * rw + (2.0 * sigma_gm * sigma_gm / tau if tau > 0.0 else 0.0))
    init = math.sqrt(ax("turn_on_sd") ** 2 + ax("bias") ** 2 + sigma_gm ** 2)
    return nd, rw_eff, init


#: white sd of a GNSS position fix when its Gauss-Markov error is a filter state: this share of
#: the error's sigma (the receiver model has no white part; a floor keeps S away from 0)
GNSS_WHITE_SHARE = 0.01


def gnss_variances(pg: np.ndarray, factor: float | None) -> np.ndarray:
    """The 6 variances fused with each fix (module docstring): ``sigma^2 f``, ``f = factor`` or
    ``max(1, 2 tau / T)`` per axis; a floor of (1 mm)^2 / (1 mm/s)^2 for an ideal receiver."""
    sig = pg[GNSS_SIGMA:GNSS_SIGMA + 6]
    tau = pg[GNSS_TAU:GNSS_TAU + 6]
    f = np.full(6, factor) if factor is not None else np.maximum(1.0, 2.0 * tau / pg[GNSS_DT])
    return np.maximum(sig * sig * f, 1e-6)


def pack(sc: Any, build: Build) -> dict[str, Any]:
    est = sc.estimator
    se = sc.sensors
    off = {"ins": np.zeros(0), "ins_st0": np.zeros(0)}
    if est.kind == "truth":
        if se.kind == "suite":
            raise ValueError("sensors.kind: got 'suite' with estimator.kind = 'truth'; expected "
                             "estimator.kind = 'ekf' to fly on the suite (or sensors.kind = 'state')")
        return off
    if se.kind != "suite":
        raise ValueError("estimator.kind: got 'ekf' without a sensor suite; expected "
                         "sensors.kind = 'suite' with at least [sensors.imu]")
    if est.baro_error_model == "state" and se.baro is None:
        raise ValueError("estimator.baro_error_model: got 'state' without a barometer; expected "
                         "a [sensors.baro] section (or baro_error_model = 'white')")
    if est.align_position == "gnss" and se.gnss is None:
        raise ValueError("estimator.align_position: got 'gnss' without a GNSS receiver; expected "
                         "a [sensors.gnss] section (or align_position = 'truth')")
    ts = float(sc.timing.ts_s)
    g = float(build.airframe.gravity_m_s2)
    imu_spec = se.imu or ImuSpec()
    kw_imu = {**imu_profile(imu_spec.profile), **imu_spec.overrides()}
    pi = _packed("imu", pack_imu, ts=ts, gravity_m_s2=g, **kw_imu)
    pg = pb = pm = None
    augment: dict = {}  # the Gauss-Markov error states of pack_ekf that the sensors call for
    gnss_latency = 0.0
    if se.gnss is not None:
        gs: GnssSpec = se.gnss
        kw = {**gnss_profile(gs.profile), **gs.overrides()}
        pg = _packed("gnss", pack_gnss, ts=ts, duration_s=float(sc.timing.duration_s), **kw)
        gnss_latency = float(kw.get("latency_s", 0.0))
    if se.baro is not None:
        kw = {**baro_profile(se.baro.profile), **se.baro.overrides()}
        pb = _packed("baro", pack_baro, ts=ts, **kw)
        if est.baro_error_model == "state":  # the drift is a filter state: the white part only
            baro_sd = float(kw.get("noise_sd_m", 0.0))
            augment.update(baro_drift_sd=pb[BARO_DRIFT_SIGMA], baro_drift_tau_s=pb[BARO_DRIFT_TAU],
                           baro_drift_init_sd=max(math.hypot(pb[BARO_DRIFT_SIGMA], pb[BARO_BIAS]),
                                                  1e-6))
        else:  # the Gauss-Markov drift fused as white: its equivalent white variance (as GNSS)
            tau_b = float(kw.get("drift_tau_s", 0.0))
            f_b = max(1.0, 2.0 * tau_b / float(pb[BARO_DT]))
            baro_sd = math.sqrt(kw.get("noise_sd_m", 0.0) ** 2
                                + kw.get("drift_sigma_m", 0.0) ** 2 * f_b)
    else:
        baro_sd = 1.0
    mag_kw: dict = {}
    if se.mag is not None:
        mag_kw = {**mag_profile(se.mag.profile), **se.mag.overrides()}
        pm = _packed("mag", pack_mag, ts=ts, **mag_kw)
    field = earth_field(mag_kw.get("declination_deg", 0.0), mag_kw.get("inclination_deg", 60.0),
                        mag_kw.get("strength_t", 50e-6))
    mag_sd = float(np.max(np.atleast_1d(mag_kw.get("noise_sd_t", 0.0))))
    nd_g, rw_g, b0_g = _imu_figures(kw_imu, "gyro")
    nd_a, rw_a, b0_a = _imu_figures(kw_imu, "accel")

    def pick(v, d):
        return d if v is None else v

    if pg is not None and est.gnss_error_model == "state":
        augment.update(gnss_pos_error_sd=pg[GNSS_SIGMA:GNSS_SIGMA + 3],
                       gnss_pos_error_tau_s=pg[GNSS_TAU:GNSS_TAU + 3])
    try:
        pe = pack_ekf(**augment,
            filter_rate_hz=est.filter_rate_hz,
            gyro_noise_density=pick(est.gyro_noise_density, nd_g),
            accel_noise_density=pick(est.accel_noise_density, nd_a),
            gyro_bias_rw=pick(est.gyro_bias_rw, rw_g), accel_bias_rw=pick(est.accel_bias_rw, rw_a),
            gravity=g, delay_horizon_s=pick(est.delay_horizon_s, gnss_latency),
            gate_gnss_pos=est.gate_gnss_pos, gate_gnss_vel=est.gate_gnss_vel,
            gate_baro=est.gate_baro, gate_mag=est.gate_mag,
            baro_sd=pick(est.baro_sd, max(baro_sd, 1e-3)),
            mag_sd=max(mag_sd, 1e-3 * float(np.linalg.norm(field))), mag_field=field,
            init_pos_sd=est.init_pos_sd, init_vel_sd=est.init_vel_sd,
            init_tilt_sd=est.init_tilt_sd, init_yaw_sd=est.init_yaw_sd,
            init_gyro_bias_sd=pick(est.init_gyro_bias_sd, max(b0_g, 1e-6)),
            init_accel_bias_sd=pick(est.init_accel_bias_sd, max(b0_a, 1e-5)))
    except ValueError as exc:
        raise ValueError(f"estimator.{exc}") from None
    gvar = gnss_variances(pg, est.gnss_var_factor) if pg is not None else np.ones(6)
    if pg is not None and est.gnss_error_model == "state":
        gvar[:3] = np.maximum((GNSS_WHITE_SHARE * pg[GNSS_SIGMA:GNSS_SIGMA + 3]) ** 2, 1e-12)
    seed = sc.seed if se.seed is None else se.seed
    ins, ins_st0 = pack_ins(x0=build.fields["x0"], seed_of=lambda stream: seed,
                            rng_seed=build.fields["rng_seed"], imu=pi, gnss=pg, baro=pb, mag=pm,
                            ekf=pe, gnss_var=gvar, align_gnss=est.align_position == "gnss")
    return {"ins": ins, "ins_st0": ins_st0}


def meta(sc: Any, build: Build) -> dict[str, Any]:
    if sc.estimator.kind == "truth":
        return {}
    return {"estimator": {"kind": sc.estimator.kind,
                          "filter_rate_hz": sc.estimator.filter_rate_hz,
                          "gnss_error_model": sc.estimator.gnss_error_model,
                          "baro_error_model": sc.estimator.baro_error_model}}


__all__ = ["EstimatorSpec", "gnss_variances", "pack", "meta"]
