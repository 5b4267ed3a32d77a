"""Per-flight random numbers for the compiled kernels: xoshiro256** on a ``uint64[4]`` state.

numba's ``np.random`` keeps one hidden generator per thread, so a run's numbers would depend
on which thread of a ``numba.prange`` loop ran it and on every other draw in the process.
Here each flight owns its generator state, an ordinary ``uint64[4]`` array that is passed to
the compiled functions and advanced in place: runs are reproducible from ``(seed, stream)``
alone, in serial and in parallel loops alike.

* Generator: xoshiro256** 1.0 (Blackman and Vigna, "Scrambled linear pseudorandom number
  generators", ACM TOMS 47(4), 2021; reference code at https://prng.di.unimi.it/), period
  2^256 - 1.
* Seeding: ``numpy.random.SeedSequence(seed, spawn_key=(stream,)).generate_state(4, uint64)``,
  so different streams of one seed are independent in the SeedSequence sense and a feature
  that draws from its own stream leaves the numbers of every other stream untouched.
* ``_uniform``: the top 53 bits of one output times 2^-53, a double in [0, 1).
* ``_normal``: the ziggurat method of Marsaglia and Tsang ("The ziggurat method for generating
  random variables", J. Stat. Softw. 5(8), 2000) with 256 layers, R = 3.6541528853610088 and
  the layer area ``V = R f(R) + sqrt(pi/2) erfc(R / sqrt 2)`` (``f(x) = exp(-x^2/2)``), so
  the layers close at the top to 4e-15.  One 64-bit output gives the layer (bits 0-7), the
  sign (bit 8) and a 53-bit abscissa (bits 11-63), disjoint bits, which avoids the
  index/value correlation Doornik (2005) found in the 32-bit original.  98.8 % of the draws
  end after one output, a compare and a multiply; the wedges use ``exp`` and one more
  uniform, the tail (|z| > R, probability 2.6e-4) Marsaglia's exponential rejection.  It
  replaced Box-Muller (a ``log``, ``sqrt`` and ``cos`` per draw): 3.3 ns of CPU time a draw
  against 22.9 ns (docs/world.md).

Streams in use: ``STREAM_WIND`` (turbulence in ``wind.py``), ``STREAM_SENSORS`` (noise and gyro
bias random walk in ``sensors.py``), and one per sensor of the suite: ``STREAM_IMU``
(``imu.py``), ``STREAM_GNSS`` (``gnss.py``), ``STREAM_BARO`` (``baro.py``), ``STREAM_MAG``
(``mag.py``).  Adding streams leaves the numbers of the existing ones untouched (each row is
seeded from ``(seed, stream)`` alone).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import step_jit, step_jit_inline
from ._check import count

__all__ = [
    "STREAM_BARO",
    "STREAM_GNSS",
    "STREAM_IMU",
    "STREAM_MAG",
    "STREAM_SENSORS",
    "STREAM_WIND",
    "seed_state",
]

STREAM_WIND = 1
STREAM_SENSORS = 2
STREAM_IMU = 3
STREAM_GNSS = 4
STREAM_BARO = 5
STREAM_MAG = 6
#: rows of a flight's generator table (``Bundle.rng_seed``; row 0 is unused)
NSTREAMS = 7

_U5 = np.uint64(5)
_U7 = np.uint64(7)
_U9 = np.uint64(9)
_U11 = np.uint64(11)
_U17 = np.uint64(17)
_U45 = np.uint64(45)
_U64 = np.uint64(64)
_U8 = np.uint64(8)
_LOW8 = np.uint64(0xFF)
_BIT = np.uint64(1)
_TWO_M53 = 1.0 / 9007199254740992.0  # 2^-53

#: ziggurat: rightmost layer edge R (Marsaglia and Tsang 2000, 256 layers)
ZIGGURAT_R = 3.6541528853610088


def _ziggurat_tables(r: float = ZIGGURAT_R, n: int = 256):
    """Layer edges ``x`` (n + 1: ``x[0] = V / f(R)`` the base layer's width, ``x[1] = R``, ...,
    ``x[n] = 0``), the fast-accept thresholds ``k[i] = floor(2^53 x[i+1] / x[i])``, the
    abscissa scales ``w[i] = x[i] 2^-53`` and ``f[i] = exp(-x[i]^2 / 2)``."""
    def pdf(x):
        return math.exp(-0.5 * x * x)

    v = r * pdf(r) + math.sqrt(0.5 * math.pi) * math.erfc(r / math.sqrt(2.0))
    x = np.empty(n + 1)
    x[0] = v / pdf(r)
    x[1] = r
    for i in range(1, n - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(pdf(x[i]) + v / x[i]))
    x[n] = 0.0
    k = np.array([int(9007199254740992.0 * (x[i + 1] / x[i])) for i in range(n)], np.uint64)
    w = x[:n] * _TWO_M53
    f = np.array([pdf(v) for v in x.tolist()])  # libm's exp, not numpy's CPU-dependent SIMD one
    return x, k, w, f, v


_ZX, _ZK, _ZW, _ZF, _ZV = _ziggurat_tables()


def seed_state(seed: int, stream: int) -> np.ndarray:
    """Generator state (``uint64[4]``) for one flight's random stream.

    Parameters
    ----------
    seed : int
        The run's seed, an integer >= 0.
    stream : int
        Which consumer draws from it (``STREAM_WIND``, ``STREAM_SENSORS``, ...), >= 0.

    Returns
    -------
    ndarray of uint64, shape (4,)
        ``SeedSequence(seed, spawn_key=(stream,)).generate_state(4, np.uint64)``; never all
        zero (the one state xoshiro256** cannot leave).
    """
    s = count("seed", seed)
    k = count("stream", stream)
    st = np.random.SeedSequence(s, spawn_key=(k,)).generate_state(4, np.uint64)
    if not np.any(st):  # probability 2^-256; kept so the function is total
        st[0] = np.uint64(1)
    return np.ascontiguousarray(st, dtype=np.uint64)


@njit(cache=True, error_model="numpy", inline="always")
def _rotl(x, k):
    return (x << k) | (x >> (_U64 - k))


@njit(cache=True, error_model="numpy", inline="always")
def _next_u64(st):
    """One xoshiro256** output; advances ``st`` (uint64[4]) in place."""
    s0 = st[0]
    s1 = st[1]
    s2 = st[2]
    s3 = st[3]
    result = _rotl(s1 * _U5, _U7) * _U9
    t = s1 << _U17
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, _U45)
    st[0] = s0
    st[1] = s1
    st[2] = s2
    st[3] = s3
    return result


@njit(cache=True, error_model="numpy", inline="always")
def _uniform(st):
    """A double uniform on [0, 1) with 53 random bits."""
    return float(_next_u64(st) >> _U11) * _TWO_M53


@step_jit
def _normal_tail(st):
    """``R + a`` with ``a`` from the normal's tail beyond R (Marsaglia's rejection)."""
    while True:
        a = -math.log(1.0 - _uniform(st)) / ZIGGURAT_R  # 1 - u in (0, 1]
        b = -math.log(1.0 - _uniform(st))
        if b + b > a * a:
            return ZIGGURAT_R + a


@step_jit
def _normal_rest(st, r):
    """The rest of :func:`_normal` once the first draw ``r`` fell outside its layer's
    rectangle (about 1 draw in 80): the tail, the wedge test, and the draws after a
    rejection (a call, not inlined: it compiles once, not at each of the kernel's draws)."""
    while True:
        i = int(r & _LOW8)
        negative = ((r >> _U8) & _BIT) != _BIT - _BIT
        j = r >> _U11
        x = float(j) * _ZW[i]
        if j < _ZK[i]:  # inside the layer's rectangle under the curve
            return -x if negative else x
        if i == 0:
            x = _normal_tail(st)
            return -x if negative else x
        # the wedge between the rectangle and the curve
        if _ZF[i] + _uniform(st) * (_ZF[i + 1] - _ZF[i]) < math.exp(-0.5 * x * x):
            return -x if negative else x
        r = _next_u64(st)


@step_jit_inline
def _normal(st):
    """A standard normal draw (ziggurat, module docstring): the common case, a draw inside
    its layer's rectangle, inlined; the rest in :func:`_normal_rest`."""
    r = _next_u64(st)
    i = int(r & _LOW8)
    j = r >> _U11
    if j < _ZK[i]:
        x = float(j) * _ZW[i]
        return -x if ((r >> _U8) & _BIT) != _BIT - _BIT else x
    return _normal_rest(st, r)


@step_jit
def _fill_uniform(st, out):
    for i in range(out.shape[0]):
        out[i] = _uniform(st)


@step_jit
def _fill_normal(st, out):
    for i in range(out.shape[0]):
        out[i] = _normal(st)
