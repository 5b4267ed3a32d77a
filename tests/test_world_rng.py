"""Per-flight xoshiro256** generator (octopid.world.rng)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit, prange
from scipy import stats

from octopid.world import rng
from octopid.world.rng import (
    STREAM_SENSORS,
    STREAM_WIND,
    _fill_normal,
    _fill_uniform,
    _next_u64,
    seed_state,
)

MASK = (1 << 64) - 1


def _reference_xoshiro(state, n):
    """xoshiro256** 1.0 written from the published reference C code with Python integers."""
    s = [int(x) for x in state]

    def rotl(x, k):
        return ((x << k) | (x >> (64 - k))) & MASK

    out = []
    for _ in range(n):
        out.append((rotl((s[1] * 5) & MASK, 7) * 9) & MASK)
        t = (s[1] << 17) & MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
    return out, s


def test_matches_reference_algorithm():
    st = seed_state(12345, STREAM_WIND)
    ref, ref_state = _reference_xoshiro(st, 200)
    got = [int(_next_u64(st)) for _ in range(200)]
    assert got == ref
    assert [int(x) for x in st] == ref_state


def test_seed_state_is_the_seed_sequence_words():
    expected = np.random.SeedSequence(7, spawn_key=(STREAM_SENSORS,)).generate_state(4, np.uint64)
    st = seed_state(7, STREAM_SENSORS)
    assert st.dtype == np.uint64 and st.shape == (4,)
    np.testing.assert_array_equal(st, expected)


@pytest.mark.parametrize("bad", [-1, 1.5, "3", True, None])
def test_seed_state_rejects_bad_seed(bad):
    with pytest.raises(ValueError, match="seed"):
        seed_state(bad, STREAM_WIND)
    with pytest.raises(ValueError, match="stream"):
        seed_state(1, bad)


def test_uniform_statistics():
    u = np.empty(200_000)
    _fill_uniform(seed_state(2024, STREAM_WIND), u)
    assert u.min() >= 0.0 and u.max() < 1.0
    # mean 1/2 (sd of the mean sqrt(1/12/N) = 6.5e-4) and variance 1/12 (sd 1.9e-4): 5 sd bounds
    assert abs(u.mean() - 0.5) < 5 * np.sqrt(1 / 12 / u.size)
    assert abs(u.var() - 1 / 12) < 5 * np.sqrt(1 / 180 / u.size)
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    # 53 random bits: every value is a multiple of 2^-53 and the low bits are used
    k = u * 2.0**53
    assert np.all(k == np.floor(k))
    assert np.any(k % 2 == 1)


def test_normal_statistics():
    z = np.empty(200_000)
    _fill_normal(seed_state(99, STREAM_SENSORS), z)
    n = z.size
    assert abs(z.mean()) < 5 / np.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2 / n)
    assert abs(stats.skew(z)) < 5 * np.sqrt(6 / n)
    assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / n)
    assert stats.kstest(z, "norm").pvalue > 1e-3


def test_reproducible_and_distinct():
    def draw(seed, stream):
        z = np.empty(64)
        _fill_normal(seed_state(seed, stream), z)
        return z

    np.testing.assert_array_equal(draw(5, STREAM_WIND), draw(5, STREAM_WIND))
    assert not np.any(draw(5, STREAM_WIND) == draw(5, STREAM_SENSORS))
    assert not np.any(draw(5, STREAM_WIND) == draw(6, STREAM_WIND))


@njit(parallel=True)
def _parallel_draws(states, n):
    out = np.empty((states.shape[0], n))
    for f in prange(states.shape[0]):
        _fill_normal(states[f], out[f])
    return out


def test_usable_in_prange():
    seeds = range(16)
    states = np.array([seed_state(s, STREAM_WIND) for s in seeds])
    par = _parallel_draws(states, 100)
    for f, s in enumerate(seeds):
        buf = np.empty(100)
        _fill_normal(seed_state(s, STREAM_WIND), buf)
        np.testing.assert_array_equal(par[f], buf)


def test_ziggurat_layers_have_equal_areas_and_close():
    """Every layer's rectangle has the base layer's area V (which includes the tail), so picking
    a layer uniformly is exact; the top layer ends at x = 0, f = 1."""
    x, f, v = rng._ZX, rng._ZF, rng._ZV
    areas = x[1:256] * (f[2:257] - f[1:256])
    np.testing.assert_allclose(areas, v, rtol=1e-12)
    # V = R f(R) + the tail's area sqrt(2 pi) P(Z > R)
    assert v == pytest.approx(x[1] * f[1] + np.sqrt(2 * np.pi) * stats.norm.sf(x[1]), rel=1e-13)
    assert x[0] * f[1] == pytest.approx(v, rel=1e-15)
    assert x[256] == 0.0 and f[256] == 1.0 and np.all(np.diff(x[1:]) < 0)
    # f is libm's exp, bit for bit (numpy's SIMD exp differs in the last bit on some CPUs)
    assert f.tolist() == [math.exp(-0.5 * a * a) for a in x.tolist()]


def test_normal_matches_the_normal_on_the_ziggurat_layers_and_in_the_tail():
    """A chi-square over bins at the layer edges (both signs: 512 bins) tests each layer's
    rectangle and wedge; the share beyond R tests the tail sampler (binomial, 5 sd)."""
    n = 4_000_000
    z = np.empty(n)
    _fill_normal(seed_state(2026, STREAM_SENSORS), z)
    x = rng._ZX
    e = np.concatenate([[-np.inf], np.sort(np.concatenate([-x[1:256], [0.0], x[1:256]])), [np.inf]])
    counts, _ = np.histogram(z, e)
    assert stats.chisquare(counts, np.diff(stats.norm.cdf(e)) * n).pvalue > 1e-3
    p = 2 * stats.norm.sf(x[1])
    k = int(np.sum(np.abs(z) > x[1]))
    assert abs(k - n * p) < 5 * np.sqrt(n * p * (1 - p))
    tail = np.abs(z[np.abs(z) > x[1]])
    assert stats.kstest(tail, lambda t: 1 - stats.norm.sf(t) / stats.norm.sf(x[1])).pvalue > 1e-3
