"""GNSS: Gauss-Markov errors, fix times, latency, outages, validation (octopid.world.gnss)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from octopid.world import gnss as G
from octopid.world.gnss import gnss_profile, gnss_sample, new_gnss_state, pack_gnss
from octopid.world.rng import STREAM_GNSS, seed_state


@njit(cache=False)
def _run(params, state, rng, truth, slope):
    """Every control step k: truth = ``truth + slope k ts``; returns (returned flags, outputs)."""
    n = truth.shape[0]
    ts = params[0]
    flags = np.empty(n, np.int64)
    outs = np.empty((n, 8))
    out = np.empty(8)
    s = np.zeros(12)
    for k in range(n):
        for i in range(6):
            s[i] = truth[k, i] + slope[i] * k * ts
        flags[k] = gnss_sample(params, state, rng, k, s, out)
        outs[k, :] = out
    return flags, outs


def _fly(params, n_steps, seed=0, slope=None):
    st, rng = new_gnss_state(params, seed)
    slope = np.zeros(6) if slope is None else np.asarray(slope, float)
    return _run(params, st, rng, np.zeros((n_steps, 6)), slope) + (st,)


def _acf_sd(a, k, n):
    """Bartlett's large-sample sd of the lag-k sample autocorrelation of an AR(1) with
    coefficient a (Box and Jenkins, eq. 2.1.13)."""
    a2 = a * a
    v = ((1 + a2) * (1 - a2**k) / (1 - a2) - 2 * k * a2**k) / n
    return math.sqrt(v)


def _acf(x, k):
    x = x - x.mean()
    return float(np.dot(x[:-k], x[k:]) / np.dot(x, x))


def test_error_autocorrelation_and_variance_match_the_gauss_markov_model():
    """2e5 fixes at 10 Hz.  Tolerances: 5 sd of Bartlett's sampling sd of each lag's
    autocorrelation and of the AR(1) sample variance.  With tau = 0.5 s (a = 0.819) the lag-1
    sd is 1.3e-3, so a tau 5 % off (a 8e-3 off) fails by 6 sd; the 20 s vertical process
    checks the long-correlation case, where the same record resolves tau only to ~20 %."""
    ts, rate = 0.01, 10.0
    p = pack_gnss(ts=ts, rate_hz=rate, pos_sigma_h=1.2, pos_tau_h_s=0.5, pos_sigma_v=2.5, pos_tau_v_s=20.0,
                  vel_sigma_h=0.05, vel_sigma_v=0.1, vel_tau_s=0.0)
    n_fix = 200_000
    flags, outs, _ = _fly(p, n_fix * 10, seed=3)
    fixes = outs[flags == 1]
    assert fixes.shape[0] == n_fix
    for axis, sigma, tau in ((0, 1.2, 0.5), (1, 1.2, 0.5), (2, 2.5, 20.0)):
        e = fixes[:, axis]
        a = math.exp(-0.1 / tau)
        # stationary variance: relative sd of the sample variance of an AR(1),
        # sqrt(2 (1 + a^2) / (n (1 - a^2))); 5 sd
        rel = math.sqrt(2 * (1 + a * a) / (n_fix * (1 - a * a)))
        assert abs(e.var() / sigma**2 - 1) < 5 * rel, (axis, e.var() / sigma**2 - 1, rel)
        for k in (1, 2, 5, 10, 30, 100):
            want = a**k
            assert abs(_acf(e, k) - want) < 5 * _acf_sd(a, k, n_fix), (axis, k, _acf(e, k), want)
    for axis, sigma in ((3, 0.05), (4, 0.05), (5, 0.1)):  # white velocity errors
        e = fixes[:, axis]
        assert abs(e.var() / sigma**2 - 1) < 5 * math.sqrt(2 / n_fix)
        assert abs(_acf(e, 1)) < 5 / math.sqrt(n_fix)


def test_fixes_at_exact_sample_times_without_latency():
    p = pack_gnss(ts=0.002, rate_hz=5.0, pos_sigma_h=0.0)
    flags, outs, st = _fly(p, 5001, slope=[1.0, 2.0, -1.0, 0.5, 0.0, 0.0])
    k = np.flatnonzero(flags)
    np.testing.assert_array_equal(k, np.arange(0, 5001, 100))  # t = j / 5 Hz, j = 0, 1, ...
    np.testing.assert_array_equal(outs[k, G.GNSS_OUT_T_VALID], k * 0.002)
    np.testing.assert_array_equal(outs[k, 0], 1.0 * k * 0.002)  # the truth at the fix time
    assert np.all(outs[:, G.GNSS_OUT_VALID] == 1)
    # held between fixes
    np.testing.assert_array_equal(outs[150], outs[100])
    assert st[G.GNSS_S_NFIX] == 51


def test_latency_is_exact_and_the_output_carries_its_time_of_validity():
    ts = 0.01
    p = pack_gnss(ts=ts, rate_hz=10.0, latency_s=0.25)  # 25 steps: more than two fixes in transit
    assert p[G.GNSS_NSLOT] == 3
    flags, outs, _ = _fly(p, 1000, slope=[3.0, 0, 0, 0, 0, 0])
    k = np.flatnonzero(flags)
    np.testing.assert_array_equal(k, np.arange(25, 1000, 10))
    np.testing.assert_array_equal(outs[k, G.GNSS_OUT_T_VALID], (k - 25) * ts)
    np.testing.assert_array_equal(outs[k, 0], 3.0 * (k - 25) * ts)  # the truth at t - latency
    # before the first fix arrives: nothing, all zeros and invalid
    assert np.all(outs[:25] == 0.0)
    # a latency of exactly one period, and none
    for lat, first in ((0.1, 10), (0.0, 0)):
        f2, o2, _ = _fly(pack_gnss(ts=ts, latency_s=lat), 100)
        assert np.flatnonzero(f2)[0] == first
        np.testing.assert_array_equal(o2[f2 == 1, G.GNSS_OUT_T_VALID], (np.flatnonzero(f2) - first) * ts)


def test_outages_give_no_fix_and_the_fixes_resume_unchanged_after():
    kw = dict(ts=0.01, rate_hz=10.0, latency_s=0.05, pos_sigma_h=1.0, pos_tau_h_s=3.0, pos_sigma_v=2.0,
              pos_tau_v_s=3.0, vel_sigma_h=0.1, vel_sigma_v=0.1)
    p_out = pack_gnss(**kw, outages=[(2.05, 3.0), (5.0, 5.3)])
    p_ref = pack_gnss(**kw)
    f, o, st = _fly(p_out, 800, seed=4)
    f_ref, o_ref, _ = _fly(p_ref, 800, seed=4)
    t_release = np.arange(800) * 0.01
    t_valid = np.round(t_release - 0.05, 12)
    fix_step = (np.arange(800) - 5) % 10 == 0
    fix_step[:5] = False
    in_out = ((t_valid >= 2.05) & (t_valid < 3.0)) | ((t_valid >= 5.0) & (t_valid < 5.3))
    # no fix for validity times 2.1 .. 2.9 and 5.0 .. 5.2; every other fix as without outages
    np.testing.assert_array_equal(f == 1, fix_step & ~in_out)
    np.testing.assert_array_equal(f_ref == 1, fix_step)
    lost = fix_step & in_out
    assert lost.sum() == 9 + 3 and st[G.GNSS_S_NLOST] == 12
    assert np.all(o[lost, G.GNSS_OUT_VALID] == 0)
    np.testing.assert_array_equal(o[lost, G.GNSS_OUT_T_VALID], o_ref[lost, G.GNSS_OUT_T_VALID])
    # in an outage the last valid fix's numbers are held (flagged invalid)
    i0 = np.flatnonzero(lost)[0]
    np.testing.assert_array_equal(o[i0, :6], o_ref[i0 - 10, :6])
    # the error processes run on: after the outage the fixes equal the reference bit for bit
    good = f == 1
    np.testing.assert_array_equal(o[good], o_ref[good])


def test_profiles():
    m = gnss_profile("m9n")
    assert m["pos_sigma_h"] == pytest.approx(1.5 / 1.1774) and m["latency_s"] == 0.11
    r = gnss_profile("f9p-rtk")
    assert r["pos_sigma_h"] == pytest.approx(0.0085, abs=1e-4)
    for name in ("ideal", "m9n", "f9p-rtk"):
        p = pack_gnss(ts=0.001, **gnss_profile(name))
        assert p[G.GNSS_EVERY] == 100
    f, o, _ = _fly(pack_gnss(ts=0.01, **gnss_profile("ideal")), 100, slope=[1, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(o[f == 1, :6], np.repeat(np.flatnonzero(f)[:, None] * 0.01, 6, 1))
    with pytest.raises(ValueError, match=r"gnss profile: got 'f9p'; expected one of 'ideal', 'm9n', "
                                         r"'f9p-rtk' \(did you mean 'f9p-rtk'\?\)"):
        gnss_profile("f9p")


@pytest.mark.parametrize("kw, match", [
    (dict(rate_hz=3.0), r"rate_hz: got 3.0; expected a rate whose period is an integer multiple of the "
                        r"control step ts = 0.01 s"),
    (dict(latency_s=0.015), r"latency_s: got 0.015; expected an integer multiple of the control step"),
    (dict(latency_s=-0.1), r"latency_s: got -0.1; expected a finite time in s >= 0"),
    (dict(latency_s=2.0, duration_s=2.0),
     r"latency_s: got 2.0; expected less than the flight's duration 2.0"),
    (dict(outages=[(3.0, 2.0)]), r"outages\[0\]: got \[3.0, 2.0\]; expected an end t1 > the start t0"),
    (dict(outages=[(1.0, 2.0), (4.0, 4.0)]),
     r"outages\[1\]: got \[4.0, 4.0\]; expected an end t1 > the start"),
    (dict(outages=[(-1.0, 2.0)]), r"outages\[0\].t0: got -1.0; expected a finite start time in s >= 0"),
    (dict(outages=[(1.0,)]), r"outages\[0\]: got \[1.0\]; expected \[t0, t1\]"),
    (dict(outages=5), r"outages: got 5; expected a list of \[t0, t1\) windows"),
    (dict(pos_sigma_h=-1.0), r"pos_sigma_h: got \[-1.0, -1.0, -1.0\]; expected every entry >= 0"),
])
def test_pack_gnss_rejects(kw, match):
    with pytest.raises(ValueError, match=match):
        pack_gnss(ts=0.01, **kw)


def test_latency_shorter_than_the_duration_is_accepted_and_params_are_checked():
    assert pack_gnss(ts=0.01, latency_s=0.2, duration_s=0.21)[G.GNSS_LATENCY_STEPS] == 20
    with pytest.raises(ValueError, match=r"gnss params: got shape \(40,\)"):
        new_gnss_state(np.zeros(40), 0)


def test_results_depend_only_on_seed_and_stream():
    p = pack_gnss(ts=0.01, pos_sigma_h=1.0, pos_tau_h_s=2.0, vel_sigma_h=0.1)
    f1, o1, _ = _fly(p, 3000, seed=8)
    f2, o2, _ = _fly(p, 3000, seed=8)
    np.testing.assert_array_equal(o1, o2)
    st = np.zeros(G.gnss_state_size(p))
    rng = seed_state(8, STREAM_GNSS)
    G.gnss_init(p, st, rng)
    f3, o3 = _run(p, st, rng, np.zeros((3000, 6)), np.zeros(6))
    np.testing.assert_array_equal(o1, o3)
    _, o4, _ = _fly(p, 3000, seed=9)
    assert not np.array_equal(o1, o4)


def test_packed_coefficients_are_the_c_librarys_on_every_cpu():
    """The Gauss-Markov coefficients are libm's ``exp`` / ``expm1`` of each axis, bit for bit:
    numpy's SIMD exponentials (AVX-512 on some CPUs) differ in the last bit for about one
    argument in twenty, and one such bit made a recorded flight differ between machines."""
    taus = [0.0, 0.7, 3.3, 60.0, 300.0, 1.0e4]
    for tau in taus:
        p = pack_gnss(ts=0.001, rate_hz=10.0, pos_sigma_h=1.3, pos_tau_h_s=tau, pos_sigma_v=2.1,
                      pos_tau_v_s=tau, vel_sigma_h=0.05, vel_sigma_v=0.08, vel_tau_s=tau)
        T = 0.1
        a = math.exp(-T / tau) if tau > 0.0 else 0.0
        one_m_a2 = -math.expm1(-2.0 * T / tau) if tau > 0.0 else 1.0
        assert p[G.GNSS_A] == a, tau
        assert p[G.GNSS_Q] == 1.3 * math.sqrt(one_m_a2), tau
