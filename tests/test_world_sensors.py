"""Sensors: noise, bias, gyro bias random walk, low-pass and latency (octopid.world.sensors)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from octopid.world import sensors as S
from octopid.world.rng import STREAM_SENSORS, seed_state
from octopid.world.sensors import (
    new_sensor_state,
    pack_sensors,
    sensor_profile,
    sensor_series,
    sensor_state_size,
    sensors_enabled,
)

TS = 0.01
X0 = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3, 0.05, -0.04, 1.2, 0.01, -0.02, 0.03])


def _const(n, x=X0):
    return np.tile(x, (n, 1))


def test_perfect_is_the_identity_bit_for_bit_and_draws_nothing():
    sp = pack_sensors(**sensor_profile("perfect"), ts=TS)
    assert not sensors_enabled(sp)
    s = np.array([-0.0, 1e-300, -1e300, np.pi, -np.pi, 0.0, np.nextafter(0.0, 1.0),
                  -3.3, 7.0, np.inf, -np.inf, np.nan])
    ss = new_sensor_state(sp, np.zeros(12))
    rng = seed_state(1, STREAM_SENSORS)
    before = rng.copy()
    out = np.empty(12)
    for _ in range(5):
        S.sense_state(sp, ss, rng, s, out)
        assert out.tobytes() == s.tobytes()
    np.testing.assert_array_equal(rng, before)


def test_noise_sd_and_bias_per_channel():
    sd = np.array([0.01, 0.02, 0.03, 0.1, 0.2, 0.3, 1e-3, 2e-3, 3e-3, 0.05, 0.06, 0.07])
    bias = np.linspace(-0.5, 0.6, 12)
    sp = pack_sensors(noise_sd=sd, bias=bias, ts=TS)
    n = 40_000
    e = sensor_series(sp, _const(n), seed=5) - X0
    # mean: sd of the sample mean sd/sqrt(n); variance: chi-square, relative sd sqrt(2/(n-1)); 5 sd
    assert np.all(np.abs(e.mean(axis=0) - bias) < 5 * sd / math.sqrt(n))
    ratio = e.var(axis=0, ddof=1) / sd**2
    assert np.all(np.abs(ratio - 1) < 5 * math.sqrt(2 / (n - 1)))
    for i in range(12):
        assert stats.kstest((e[:, i] - bias[i]) / sd[i], "norm").pvalue > 1e-4
    # white: lag-1 correlation sd 1/sqrt(n)
    assert np.all(np.abs([np.corrcoef(e[1:, i], e[:-1, i])[0, 1] for i in range(12)])
                  < 5 / math.sqrt(n))


def test_gyro_bias_random_walk_variance_grows_linearly():
    rw = np.array([0.1, 0.2, 0.05])
    sp = pack_sensors(gyro_bias_rw_sd=rw, ts=TS)
    M, K = 3000, 200
    zeros = np.zeros((K, 12))
    b = np.array([sensor_series(sp, zeros, seed=s)[:, 9:] for s in range(M)])  # (M, K, 3)
    assert np.all(b[:, 0, :] == 0.0)  # b_rw,0 = 0
    for k in (20, 100, 199):
        var = np.mean(b[:, k, :] ** 2, axis=0)  # zero-mean walk
        # relative sd of the variance estimate sqrt(2/M) = 2.6 %: 4 sd
        np.testing.assert_allclose(var / (rw**2 * k * TS), 1.0, atol=4 * math.sqrt(2 / M))
    # increments are independent: the lag-1 correlation of the increments is ~ 0
    d = np.diff(b[:, :, 0], axis=1).ravel()
    assert abs(np.corrcoef(d[1:], d[:-1])[0, 1]) < 5 / math.sqrt(d.size)
    # only p, q, r drift
    assert np.all(sensor_series(sp, zeros, seed=3)[:, :9] == 0.0)


def test_latency_is_exactly_L_steps():
    L = 3
    bias = np.full(12, 0.25)
    sp = pack_sensors(bias=bias, latency_steps=L, ts=TS)
    assert sensor_state_size(sp) == 16 + 12 * (L + 1)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 12))
    out = sensor_series(sp, X, seed=0)
    np.testing.assert_array_equal(out[:L], np.tile(X[0] + bias, (L, 1)))
    np.testing.assert_array_equal(out[L:], X[:-L] + bias)


def test_zero_latency_with_bias_is_immediate():
    sp = pack_sensors(bias=np.full(12, -1.0), ts=TS)
    X = np.random.default_rng(1).normal(size=(10, 12))
    np.testing.assert_array_equal(sensor_series(sp, X, seed=0), X - 1.0)


def test_lowpass_step_response():
    fc = np.zeros(12)
    fc[2] = 2.0  # z
    fc[10] = 15.0  # q
    sp = pack_sensors(lowpass_hz=fc, ts=TS)
    step = np.ones((60, 12))
    out = sensor_series(sp, step, seed=0, s0=np.zeros(12))
    k = np.arange(60)
    for i in (2, 10):
        # after a step in the sample at k = 0, the output at sample k has integrated the new
        # value for k + 1 periods: 1 - exp(-2 pi fc (k + 1) ts)
        np.testing.assert_allclose(out[:, i], 1 - np.exp(-2 * np.pi * fc[i] * (k + 1) * TS),
                                   rtol=1e-12)
    others = [i for i in range(12) if i not in (2, 10)]
    assert np.all(out[:, others] == 1.0)


def test_noise_goes_through_the_lowpass_and_bias_passes():
    fc, sd = 5.0, 0.2
    a = 1 - math.exp(-2 * math.pi * fc * TS)
    sp = pack_sensors(noise_sd=np.full(12, sd), bias=np.full(12, 0.3), lowpass_hz=np.full(12, fc),
                      ts=TS)
    n = 100_000
    e = sensor_series(sp, _const(n), seed=9)[1000:] - X0
    # white noise through y += a (x - y): variance sd^2 a / (2 - a); DC gain 1 for the bias.
    # The output is AR(1) with phi = 1 - a: effective samples n (1 - phi^2)/(1 + phi^2)
    phi = 1 - a
    n_eff = e.shape[0] * (1 - phi**2) / (1 + phi**2)
    np.testing.assert_allclose(e.var(axis=0) / (sd**2 * a / (2 - a)), 1.0,
                               atol=5 * math.sqrt(2 / n_eff))
    sd_mean = math.sqrt(sd**2 * a / (2 - a) * (1 + phi) / (1 - phi) / e.shape[0])
    assert np.all(np.abs(e.mean(axis=0) - 0.3) < 5 * sd_mean)


def test_new_sensor_state_layout():
    bias = np.arange(12.0)
    sp = pack_sensors(bias=bias, latency_steps=2, lowpass_hz=np.full(12, 1.0), ts=TS)
    ss = new_sensor_state(sp, X0)
    np.testing.assert_array_equal(ss[S.SS_LP : S.SS_LP + 12], X0 + bias)
    np.testing.assert_array_equal(ss[S.SS_RW : S.SS_RW + 3], 0.0)
    assert ss[S.SS_HEAD] == 0.0
    np.testing.assert_array_equal(ss[S.SS_RING:].reshape(3, 12), np.tile(X0 + bias, (3, 1)))
    # a constant true state then gives the constant measurement s0 + bias
    out = sensor_series(sp, _const(20), seed=0)
    np.testing.assert_allclose(out, _const(20, X0 + bias), rtol=0, atol=1e-15)


def test_same_seed_same_measurements():
    sp = pack_sensors(**sensor_profile("rtk"), ts=TS)
    a = sensor_series(sp, _const(100), seed=4)
    np.testing.assert_array_equal(a, sensor_series(sp, _const(100), seed=4))
    assert not np.any(a == sensor_series(sp, _const(100), seed=5))


def test_profiles():
    assert set(S.PROFILES) == {"perfect", "mems-imu", "rtk", "gnss"}
    deg = math.pi / 180
    gyro = 0.014 * 10 * deg  # BMI088 0.014 deg/s/sqrt(Hz) over 100 Hz
    for name in S.PROFILES:
        p = sensor_profile(name)
        sp = pack_sensors(**p, ts=TS)
        assert sensors_enabled(sp) == (name != "perfect")
        assert p["latency_steps"] == 0 and not any(p["bias"]) and not any(p["lowpass_hz"])
        if name != "perfect":
            assert p["noise_sd"][9:] == pytest.approx((gyro,) * 3)
            assert p["gyro_bias_rw_sd"] == pytest.approx((2 * 4 / 3600 * deg,) * 3)
    assert not any(sensor_profile("mems-imu")["noise_sd"][:9])
    rtk = sensor_profile("rtk")["noise_sd"]
    assert rtk[:6] == pytest.approx((0.01, 0.01, 0.02, 0.02, 0.02, 0.02))
    assert rtk[6:9] == pytest.approx((0.15 * deg, 0.15 * deg, 0.3 * deg))
    gnss = sensor_profile("gnss")["noise_sd"]
    assert gnss[:6] == pytest.approx((1.5, 1.5, 3.0, 0.1, 0.1, 0.1))
    with pytest.raises(ValueError, match="profile"):
        sensor_profile("lidar")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"noise_sd": [0.1] * 11}, "noise_sd"),
        ({"noise_sd": [-0.1] + [0.0] * 11}, "noise_sd"),
        ({"bias": [np.inf] + [0.0] * 11}, "bias"),
        ({"gyro_bias_rw_sd": [0.0, -1.0, 0.0]}, "gyro_bias_rw_sd"),
        ({"latency_steps": -1}, "latency_steps"),
        ({"latency_steps": 1.5}, "latency_steps"),
        ({"lowpass_hz": [-1.0] + [0.0] * 11}, "lowpass_hz"),
        ({"ts": 0.0}, "ts"),
    ],
)
def test_pack_sensors_validation(kwargs, name):
    args = {"ts": TS, **kwargs}
    with pytest.raises(ValueError, match=name):
        pack_sensors(**args)


def test_lowpass_coefficient_is_the_c_librarys_expm1():
    """``alpha = -expm1(-2 pi fc h)`` per channel from libm, bit for bit (numpy's SIMD expm1
    differs in the last bit on some CPUs; see test_world_gnss)."""
    fc = [0.0, 1.0, 7.3, 20.0, 45.5, 99.0, 150.0, 210.0, 333.3, 400.0, 480.0, 499.0]
    sp = S.pack_sensors(ts=0.001, lowpass_hz=fc)
    h = sp[S.S_TS]
    assert list(sp[S.S_LP_ALPHA:S.S_LP_ALPHA + 12]) == [-math.expm1(-2.0 * math.pi * f * h) for f in fc]
