"""A flight's mutable state and its logs: the layouts the compiled loop works on.

* :class:`Work`: the arrays of one flight, updated in place by :mod:`.loop` (``IV_*`` integer
  and ``FV_*`` float scalars, ``ST_*`` status codes), made by :func:`new_work` and reset
  by :func:`init_work`;
* :class:`Logs`: the per-step logs of a single run (the layout ``LOG_LAYOUT``), carved out of
  one allocation by :func:`log_buffers`;
* the bytes a run holds per control step (:func:`log_bytes_per_step`, :func:`run_bytes`,
  for the memory budget of :mod:`octopid.memory`).

Layer: kernel.  Imports the foundation, the layouts of the layers below (rotor count, the
reference and drag sizes) and the bundle.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..flags import Status
from ..memory import BASE_BYTES, WORK_FACTOR
from ..mission.reference import NREF
from ..vehicle.plant import P_NROT
from ..world.aero import AO_SIZE
from .bundle import Bundle
from .ins import NEST

__all__ = ["Work", "Logs", "LOG_LAYOUT", "log_features", "log_bytes_per_step", "run_bytes",
           "log_buffers", "alloc_work", "new_work", "init_work"]

ST_OK = int(Status.OK)
ST_NONFINITE = int(Status.NONFINITE)
ST_TILT = int(Status.TILT)
ST_POSITION = int(Status.POSITION)
ST_CRASHED = int(Status.CRASHED)
ST_ESTIMATOR = int(Status.ESTIMATOR_DIVERGED)

# integer scalars of a flight (Work.iv)
IV_STEP = 0  # next control step to run
IV_FLAGS = 1  # saturation flags of the current step
IV_STATUS = 2  # Status code
IV_DETECTED = 3  # fault detections the mixer has been told of (row of Bundle.allocs)
NIV = 4
# float scalars of a flight (Work.fv)
FV_F_CMD = 0  # F_Tc before its saturation (eq. 23), N
FV_F = 1  # total thrust the rotors produce, N
FV_TX = 2  # roll torque the rotors produce, N m
FV_TY = 3
FV_TZ = 4
FV_T_END = 5  # time the flight ended (a crash happens between two control steps), s
NFV = 6


class Work(NamedTuple):
    """Mutable state of one flight (arrays updated in place by the kernels)."""

    s: np.ndarray  # (12,) true state
    w: np.ndarray  # (n,) rotor speeds the motors turn at, rad/s (motor lag state)
    st: np.ndarray  # (6, NST) cascade axis states
    cst: np.ndarray  # (m,) state of another controller kind (Bundle.ctrl_st0)
    s_meas: np.ndarray  # (12,) the state the controller sees
    ref: np.ndarray  # (NREF,) reference at the current step
    u: np.ndarray  # (6,) controller outputs
    gamma: np.ndarray  # (4,) saturated wrench command [F_Tc, u_phi, u_theta, u_psi]
    att: np.ndarray  # (2,) saturated [phi_d, theta_d]
    w_cmd: np.ndarray  # (n,) commanded rotor speeds, rad/s
    w_phys: np.ndarray  # (n,) speeds the physics sees (a stuck rotor holds its speed)
    w_drag: np.ndarray  # (n,) sqrt(health) * w_phys, for the rotor drag
    plant: np.ndarray  # the true plant now: Bundle.plant with C_A columns scaled by health
    health: np.ndarray  # (n,) rotor effectiveness 0..1 (world.faults)
    stuck: np.ndarray  # (n,) speed a stuck rotor holds, NaN if not stuck
    applied: np.ndarray  # (nf,) int8, 1 once a fault has happened
    wind: np.ndarray  # (3,) world wind at the current step, m/s
    ws: np.ndarray  # (WIND_STATE_SIZE,) turbulence filter state
    ss: np.ndarray  # sensor state (world.sensors)
    ins: np.ndarray  # sensor-suite and filter state (kernel.ins; empty when off)
    rng: np.ndarray  # (NSTREAMS, 4) uint64 generator states
    iv: np.ndarray  # (NIV,) int64 scalars (IV_*)
    fv: np.ndarray  # (NFV,) float scalars (FV_*)
    # scratch
    s_next: np.ndarray  # (12,)
    w_next: np.ndarray  # (n,)
    k1: np.ndarray  # (12,) RK4 stages
    k2: np.ndarray
    k3: np.ndarray
    k4: np.ndarray
    tmp: np.ndarray
    a6: np.ndarray  # (AO_SIZE,) drag force and moment, the rotor-drag sums (world.aero.AO_*)
    s1: np.ndarray  # (n,) mixer scratch
    s2: np.ndarray
    s3: np.ndarray
    wbuf: np.ndarray  # (n,)


class Logs(NamedTuple):
    """Per-step logs of a single run (row i: the state at t_i and the control from it).

    The last three have zero rows when their feature is off.
    """

    t: np.ndarray  # (N,)
    state: np.ndarray  # (N, 12)
    ref: np.ndarray  # (N, 6) x_d y_d z_d psi_d phi_d theta_d
    u: np.ndarray  # (N, 6)
    moments: np.ndarray  # (N, 3)
    thrust_cmd: np.ndarray  # (N,)
    thrust_sat: np.ndarray  # (N,)
    thrust: np.ndarray  # (N,)
    rotor_speed: np.ndarray  # (N, n)
    sat: np.ndarray  # (N,) int32
    rule: np.ndarray  # (N, 6) int8
    wind: np.ndarray  # (N or 0, 3) world wind, m/s
    measured: np.ndarray  # (N or 0, 12) the state the controller saw
    health: np.ndarray  # (N or 0, n) rotor effectiveness
    estimate: np.ndarray  # (N or 0, NEST) the filter's 12-state, 1-sigma, IMU sample (kernel.ins)


#: (name, row shape, dtype, optional feature) of each log
LOG_LAYOUT = (("t", (), np.float64, None), ("state", (12,), np.float64, None),
               ("ref", (6,), np.float64, None), ("u", (6,), np.float64, None),
               ("moments", (3,), np.float64, None), ("thrust_cmd", (), np.float64, None),
               ("thrust_sat", (), np.float64, None), ("thrust", (), np.float64, None),
               ("rotor_speed", ("n",), np.float64, None), ("sat", (), np.int32, None),
               ("rule", (6,), np.int8, None), ("wind", (3,), np.float64, "wind"),
               ("measured", (12,), np.float64, "sensors"),
               ("health", ("n",), np.float64, "faults"),
               ("estimate", (NEST,), np.float64, "ins"))


_ITEMSIZE = {dt: np.dtype(dt).itemsize for _, _, dt, _ in LOG_LAYOUT}


def _row_shape(shape, n_rotors):
    return tuple(n_rotors if d == "n" else d for d in shape)


def log_features(b: Bundle) -> set[str]:
    """The optional logs a bundle needs."""
    out = set()
    if b.wind.shape[0] > 0:
        out.add("wind")
    if b.sensors.shape[0] > 0:
        out.add("sensors")
    if b.faults.shape[0] > 0:
        out.add("faults")
    if b.ins.shape[0] > 0:
        out.add("ins")
    return out


def log_bytes_per_step(n_rotors: int, features=()) -> int:
    """Bytes the single-run log holds per control step (for memory estimates), with the
    optional logs of ``features`` (``"wind"``, ``"sensors"``, ``"faults"``, ``"ins"``)."""
    return sum(int(np.prod(_row_shape(sh, n_rotors), dtype=np.int64)) * np.dtype(dt).itemsize
               for _, sh, dt, feat in LOG_LAYOUT if feat is None or feat in features)


def run_bytes(n_steps: int, n_rotors: int, features=()) -> tuple[int, int]:
    """Estimated peak bytes of a run of ``n_steps`` control steps, and its log per step
    (with the optional logs of ``features``, see :func:`log_bytes_per_step`)."""
    per_step = log_bytes_per_step(n_rotors, features)
    return BASE_BYTES + WORK_FACTOR * per_step * (n_steps + 1), per_step


def log_buffers(N: int, n_rotors: int, features=()) -> Logs:
    """The log arrays, each C-contiguous, carved out of ONE allocation.

    One large block is backed by transparent huge pages where the OS offers them; eleven
    separate arrays of a few hundred kB each are not, and first-touch page faults on them
    cost about 15 % of a 60 s run's time (measured: 1.39 versus 1.65 M steps/s).  A log
    whose feature is not in ``features`` has zero rows.
    """
    layout, total = _log_layout(N, n_rotors, frozenset(features))
    block = np.empty(total + 64, dtype=np.uint8)
    base = (-block.ctypes.data) % 64
    return Logs(**{name: np.ndarray(shape, dt, buffer=block, offset=base + off)
                   for name, shape, dt, off in layout})


@functools.lru_cache(maxsize=64)
def _log_layout(N: int, n_rotors: int, features: frozenset):
    """``([(name, shape, dtype, byte offset)], total bytes)`` of
    :func:`log_buffers` (computed once per size: a flight's fixed cost is part of a short
    run's rate, issue 22)."""
    layout = []
    total = 0
    for name, sh, dt, feat in LOG_LAYOUT:
        shape = (N if feat is None or feat in features else 0, *_row_shape(sh, n_rotors))
        layout.append((name, shape, np.dtype(dt), total))
        total += -(-math.prod(shape) * _ITEMSIZE[dt] // 64) * 64  # 64-byte aligned starts
    return tuple(layout), total


# --------------------------------------------------------------------------------------------
# Compiled: a flight's work arrays
# --------------------------------------------------------------------------------------------


def _work_layout(b) -> list[tuple[tuple[int, ...], type]]:
    """(shape, dtype) of each :class:`Work` field of the flight ``b``, in field order: the one
    place that says how large a flight's work arrays are."""
    n = int(b.plant[P_NROT])
    f8 = np.float64
    per_rotor = ("w", "w_cmd", "w_phys", "w_drag", "health", "stuck", "w_next", "s1", "s2", "s3",
                 "wbuf")
    fixed = {"s": 12, "s_meas": 12, "ref": NREF, "u": 6, "gamma": 4, "att": 2, "wind": 3,
             "plant": b.plant.shape[0], "ws": b.wind_st0.shape[0], "ss": b.sensors_st0.shape[0],
             "ins": b.ins_st0.shape[0], "fv": NFV, "s_next": 12, "k1": 12, "k2": 12, "k3": 12,
             "k4": 12, "tmp": 12, "a6": AO_SIZE, **{name: n for name in per_rotor}}
    special = {"st": (b.st0.shape, f8), "cst": (b.ctrl_st0.shape, f8),
               "applied": ((b.faults.shape[0],), np.int8), "rng": (b.rng_seed.shape, np.uint64),
               "iv": ((NIV,), np.int64)}
    return [special[name] if name in special else ((fixed[name],), f8) for name in Work._fields]


def alloc_work(b, flights: int | None = None) -> Work:
    """Zeroed work arrays of the flight ``b`` (a :class:`~.bundle.Bundle`), or with ``flights``
    the arrays of that many flights of its structure stacked along a leading flight axis
    (C-contiguous: a row is a flight's own :class:`Work` of the same numba types,
    ``kernel.env.row_work``).  :func:`init_work` then sets a flight's initial condition.

    Allocated by numpy in Python, not in compiled code: a first run then does not compile an
    allocator of 35 arrays (about 2 s of a cold start, issue 22).
    """
    lead = () if flights is None else (int(flights),)
    return Work(*(np.zeros(lead + shape, dtype) for shape, dtype in _work_layout(b)))


def new_work(b) -> Work:
    """The work arrays of one flight, set to the bundle's initial condition (step 0):
    :func:`alloc_work`, then what :func:`init_work` does, in numpy (:data:`WORK_START`).

    The compiled :func:`init_work` resets the flights of the batch and the gym's episodes
    inside compiled code; a single flight starts here, so a first ``octopid run`` does not
    compile it (1.3 s of ``octopid run paper``'s cold compile, ``benchmarks/profile_compile.py
    paper``).  ``tests/test_batch.py`` checks that the two start every array alike."""
    wk = alloc_work(b)
    for field, source in WORK_START:
        dst = getattr(wk, field)
        dst[...] = getattr(b, source) if isinstance(source, str) else source
    return wk


@njit(cache=True, error_model="numpy")
def _copy(dst, src):
    """``dst[:] = src`` for two vectors of the same length, as a plain loop: numpy's slice
    assignment compiles its broadcasting and shape-error paths (formatted messages) at every
    use, which cost seconds of compile for twenty one-line copies."""
    for k in range(dst.shape[0]):
        dst[k] = src[k]


@njit(cache=True, error_model="numpy")
def _copy2(dst, src):
    """``dst[:, :] = src`` for two matrices of the same shape (see :func:`_copy`)."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, error_model="numpy")
def _fill(dst, value):
    for k in range(dst.shape[0]):
        dst[k] = value


#: how :func:`init_work` starts a flight's work arrays, in its order: (work field, the
#: bundle field it copies, or the value it is filled with); :func:`new_work` reads it
WORK_START: tuple[tuple[str, str | float], ...] = (
    ("s", "x0"), ("w", "w0"), ("w_cmd", "w0"), ("w_phys", "w0"), ("w_drag", "w0"),
    ("st", "st0"), ("cst", "ctrl_st0"), ("plant", "plant"), ("health", 1.0),
    ("stuck", math.nan), ("applied", 0), ("wind", 0.0), ("ws", "wind_st0"),
    ("ss", "sensors_st0"), ("ins", "ins_st0"), ("rng", "rng_seed"), ("iv", 0), ("fv", 0.0),
)


@njit(cache=True, error_model="numpy")
def init_work(b, wk):
    """Reset a flight's work arrays to the bundle's initial condition (step 0), as
    :data:`WORK_START` says (a field it does not name keeps what it holds: the zeros of
    :func:`alloc_work`, or the scratch of the last flight, as before)."""
    _copy(wk.s, b.x0)
    _copy(wk.w, b.w0)
    _copy(wk.w_cmd, b.w0)
    _copy(wk.w_phys, b.w0)
    _copy(wk.w_drag, b.w0)
    _copy2(wk.st, b.st0)
    _copy(wk.cst, b.ctrl_st0)
    _copy(wk.plant, b.plant)
    _fill(wk.health, 1.0)
    _fill(wk.stuck, np.nan)
    _fill(wk.applied, 0)
    _fill(wk.wind, 0.0)
    _copy(wk.ws, b.wind_st0)
    _copy(wk.ss, b.sensors_st0)
    _copy(wk.ins, b.ins_st0)
    _copy2(wk.rng, b.rng_seed)
    _fill(wk.iv, 0)
    _fill(wk.fv, 0.0)
