"""Wind that is one thing: the turbulence intensity from the mean wind (MIL-HDBK-1797 low
altitude) and the forming filters following the vehicle's airspeed (``airspeed = "vehicle"``).

The statistics are checked against the standard's variance formulas on long seeded records,
each with a tolerance from the record's effective sample count (Bartlett: the sample variance
of a Gaussian process with autocorrelation rho_k has a relative variance ``2 / N (1 + 2 sum
rho_k^2)``, so ``N_eff = N / (1 + 2 sum rho_k^2)``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from octopid.world import wind as W
from octopid.world.wind import (
    dryden_coefficients,
    dryden_parameters,
    dryden_parameters_w20,
    pack_wind,
    w20_from_mean,
    wind_series,
)

FT = 0.3048
KT = 1852.0 / 3600.0


def _mil_hdbk(w20_m_s, h_m):
    """MIL-HDBK-1797 low altitude (h in ft): sigma_w = 0.1 W20, sigma_u / sigma_w = sigma_v /
    sigma_w = 1 / (0.177 + 0.000823 h)^0.4, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, L_w = h."""
    h = h_m / FT
    sw = 0.1 * w20_m_s
    base = 0.177 + 0.000823 * h
    return (np.array([sw / base**0.4, sw / base**0.4, sw]),
            np.array([h / base**1.2 * FT, h / base**1.2 * FT, h * FT]))


def test_moderate_sigma_u_is_the_standards_figure():
    # W20 = 30 kt at 10 m: sigma_w = 3 kt = 1.543 m/s, sigma_u = 2.91 m/s (docs/world.md)
    sigma, _ = dryden_parameters("moderate", 10.0)
    assert sigma[2] == pytest.approx(3.0 * KT, rel=1e-12)
    assert round(sigma[0], 2) == 2.91
    want, _ = _mil_hdbk(30 * KT, 10.0)
    np.testing.assert_allclose(sigma, want, rtol=1e-12)


def test_w20_from_the_mean_wind_log_profile():
    # MIL-F-8785C 3.7.2.3: u(h) = W20 ln(h / 0.15 ft) / ln(20 ft / 0.15 ft)
    h = 10.0 / FT
    assert w20_from_mean(3.0, 10.0) == pytest.approx(3.0 * math.log(20 / 0.15) / math.log(h / 0.15),
                                                     rel=1e-13)
    assert w20_from_mean(5.0, 20 * FT) == pytest.approx(5.0, rel=1e-13)  # at 20 ft: itself
    assert w20_from_mean(0.0, 10.0) == 0.0
    # the intensity follows: 3 m/s at 10 m is W20 = 2.72 m/s, sigma_u = 0.515 m/s (17 %)
    wp = pack_wind([3.0, 0.0, 0.0], turbulence="wind", altitude_m=10.0, ts=0.01)
    sigma, length = _mil_hdbk(w20_from_mean(3.0, 10.0), 10.0)
    np.testing.assert_allclose(wp[W.W_SIGMA:W.W_SIGMA + 3], sigma, rtol=1e-12)
    np.testing.assert_allclose(wp[W.W_LENGTH:W.W_LENGTH + 3], length, rtol=1e-12)
    assert round(sigma[0], 3) == 0.515
    np.testing.assert_allclose(dryden_parameters_w20(30 * KT, 10.0)[0],
                               dryden_parameters("moderate", 10.0)[0], rtol=1e-14)
    # no mean wind, no turbulence
    assert pack_wind([0.0, 0.0, 0.0], turbulence="wind", ts=0.01)[W.W_TURB] == 0.0


def _van_loan_normalised(order, r):
    """Phi and Qd of the normalised realisations over the dimensionless time r, by scipy's
    matrix exponential: order 1, ``z = sqrt(2 T) x`` (unit variance: A = -1, B = sqrt(2));
    order 2, ``z = sqrt(T) x`` (A = [[-1, 0], [1, -1]], B = [1, 0])."""
    if order == 1:
        A, B = np.array([[-1.0]]), np.array([[math.sqrt(2.0)]])
    else:
        A, B = np.array([[-1.0, 0.0], [1.0, -1.0]]), np.array([[1.0], [0.0]])
    return W._van_loan(A, B, r)


@pytest.mark.parametrize("r", [1e-7, 1e-4, 0.01, 0.3, 0.49999, 0.5, 0.7, 3.0, 40.0])
@pytest.mark.parametrize("order", [1, 2])
def test_coefficients_are_the_exact_discretisation(order, r):
    c = dryden_coefficients(r, order)
    Phi, Qd = _van_loan_normalised(order, r)
    k = order
    got_phi = c[:4].reshape(2, 2)[:k, :k]
    G = c[4:].reshape(2, 2)[:k, :k]
    np.testing.assert_allclose(got_phi, Phi, rtol=1e-12, atol=1e-300)
    # G G^T = Qd entry by entry, relative to each entry (they span r .. r^3)
    np.testing.assert_allclose(G @ G.T, Qd, rtol=1e-8, atol=0.0)


def _series_forty_terms(r):
    """The order-2 coefficients of ``r < 0.5`` with all 40 terms of the power series summed."""
    e, q00 = math.exp(-r), -0.5 * math.expm1(-2.0 * r)
    term, s01, s11 = 1.0, 0.0, 0.0
    for n in range(40):
        s01 += term / (n + 2)
        s11 += term / (n + 3)
        term *= -2.0 * r / (n + 1)
    g00 = math.sqrt(q00)
    g10 = r * r * s01 / g00
    return [e, 0.0, r * e, e, g00, 0.0, g10, math.sqrt(max(r * r * r * s11 - g10 * g10, 0.0))]


def test_the_series_stops_early_without_changing_a_bit():
    # the kernel leaves the series once a term is under 1e-17 of the sums (ts V / L is about
    # 1e-5 in flight: 3 terms instead of 40); the sums must be those of all 40 terms exactly
    rng = np.random.default_rng(3)
    rs = np.concatenate([10.0 ** rng.uniform(-14.0, math.log10(0.5), 20_000),
                         [1e-300, 1e-9, 0.25, np.nextafter(0.5, 0.0)]])
    for r in rs:
        assert list(dryden_coefficients(float(r), 2)) == _series_forty_terms(float(r)), r


def _n_eff(n, rho):
    return n / (1.0 + 2.0 * float(np.sum(rho**2)))


def _components(wp, s):
    R = wp[W.W_ROT:W.W_ROT + 9].reshape(3, 3)
    return (s - wp[W.W_MEAN:W.W_MEAN + 3]) @ R


@pytest.mark.parametrize("velocity", [(0.0, 0.0, 0.0), (-7.0, 0.0, 0.0)])
def test_variance_is_the_standards_sigma_whatever_the_airspeed(velocity):
    ts, n = 2.0, 200_000
    wp = pack_wind([3.0, 0.0, 0.0], turbulence="wind", altitude_m=10.0, ts=ts,
                   airspeed="vehicle")
    sigma, length = _mil_hdbk(w20_from_mean(3.0, 10.0), 10.0)
    c = _components(wp, wind_series(wp, 7, n, vehicle_velocity_m_s=velocity))
    V = max(abs(velocity[0] - 3.0), 1.0)
    k = np.arange(1, 5000)
    for i in range(3):
        r = ts * V / length[i]
        rho = np.exp(-k * r) if i == 0 else (1.0 - 0.5 * k * r) * np.exp(-k * r)
        tol = 4.5 * math.sqrt(2.0 / _n_eff(n, rho))
        var = float(np.mean(c[:, i] ** 2))  # the turbulence mean is known to be 0
        assert abs(var / sigma[i] ** 2 - 1.0) < tol, (i, var, sigma[i] ** 2, tol)


def test_correlation_time_follows_the_vehicles_airspeed():
    # u is first order: its lag-1 autocorrelation is e^(-ts V / L_u), V = |v - mean|
    ts, n = 5.0, 200_000
    wp = pack_wind([3.0, 0.0, 0.0], turbulence="wind", altitude_m=10.0, ts=ts,
                   airspeed="vehicle")
    L_u = wp[W.W_LENGTH]
    for velocity, V in (((0.0, 0.0, 0.0), 3.0), ((-7.0, 0.0, 0.0), 10.0),
                        ((3.0, 0.5, 0.0), 1.0)):  # the last: 0.5 m/s, floored at 1 m/s
        u = _components(wp, wind_series(wp, 11, n, vehicle_velocity_m_s=velocity))[:, 0]
        rho = float(np.mean(u[1:] * u[:-1]) / np.mean(u * u))
        want = math.exp(-ts * V / L_u)
        # AR(1): the lag-1 estimate has sd ~ sqrt((1 - rho^2) / N) <= 0.0023; 5 sd
        assert abs(rho - want) < 5 * math.sqrt((1 - want**2) / n), (velocity, rho, want)
    # the held V (airspeed = "mean-wind") does not follow the vehicle
    held = pack_wind([3.0, 0.0, 0.0], turbulence="wind", altitude_m=10.0, ts=ts,
                     airspeed="mean-wind")
    u = _components(held, wind_series(held, 11, n, vehicle_velocity_m_s=(-7.0, 0.0, 0.0)))[:, 0]
    rho = float(np.mean(u[1:] * u[:-1]) / np.mean(u * u))
    assert abs(rho - math.exp(-ts * 3.0 / L_u)) < 0.01


def test_coupled_vehicle_at_rest_is_the_held_process_in_law():
    # at rest in the mean wind V = |mean| for both: the same Phi; the states differ only by
    # the normalisation sqrt(T), so the two records have the same variance and correlation
    ts = 0.05
    a = pack_wind([4.0, 0.0, 0.0], turbulence="light", ts=ts, airspeed="vehicle")
    b = pack_wind([4.0, 0.0, 0.0], turbulence="light", ts=ts)
    for comp in range(3):
        o = W.W_FILTER + comp * W.FB_SIZE
        np.testing.assert_allclose(a[o + W.FB_PHI:o + W.FB_PHI + 4],
                                   b[o + W.FB_PHI:o + W.FB_PHI + 4], rtol=1e-12, atol=1e-300)
    assert a[W.W_COUPLED] == 1.0 and b[W.W_COUPLED] == 0.0


def test_airspeed_choice_errors():
    with pytest.raises(ValueError, match="airspeed"):
        pack_wind([1.0, 0.0, 0.0], turbulence="light", ts=0.01, airspeed="ground")
    with pytest.raises(ValueError, match="airspeed_m_s"):
        pack_wind([1.0, 0.0, 0.0], turbulence="light", ts=0.01, airspeed="vehicle",
                  airspeed_m_s=3.0)


def test_scenario_defaults():
    import octopid
    sc = octopid.load_scenario("paper-tuned-wind")
    assert sc.wind.turbulence == "wind" and sc.wind.airspeed_source == "vehicle"
    old = octopid.load_scenario("paper-tuned-wind", ["wind.turbulence=moderate"])
    assert old.wind.airspeed_source == "mean-wind"  # a named intensity keeps the held V
