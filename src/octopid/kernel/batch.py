"""Many flights in one call: the single-flight kernel ``loop.run_steps`` on a few threads.

The flights of a batch share one scenario structure and differ in their numbers (payload,
gains, wind, seeds, ...).  Each flight's :class:`~octopid.kernel.bundle.Bundle` is compiled in
Python as usual (``Scenario.compile()``, well under a millisecond), then
:func:`stack_bundles` stacks every field along a new leading axis (scalars become 1-D
arrays), so one :class:`StackedBundle` holds the whole batch.  Python threads hand the
flights, in blocks, to the compiled :func:`_fly_flights`, which runs without the GIL; for
each flight it builds the flight's ``Bundle`` from row views of the stacked arrays
(:func:`_row_bundle`, generated from the bundle's own field list, so a new bundle field
needs nothing here), sets its own row of the stacked work arrays
(``work.alloc_work``, numpy) to its initial condition and calls the very same
``loop.run_steps`` a single flight runs, without logs.  Memory per flight: the stacked
parameters, the work arrays (about the size of the parameters), one accumulator
(``inflight.NACC`` floats) and the final state; ``chunk`` bounds the work arrays.

Each flight owns all of its mutable state, so a flight's numbers do not depend on the
number of threads, the chunking, or the other flights of the batch: they are bit for bit
those of ``octopid.simulate`` of the same scenario (``tests/test_batch.py``).

Decimated traces of a few chosen flights come from a second, logged run of those flights
(:func:`trace_flights`); the kernel is deterministic, so the trace is the flight the batch
flew.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numba
import numpy as np
from numba import njit
from numba.core import types
from numba.extending import overload

from ..flags import Status
from ..vehicle.plant import P_NROT
from . import inflight
from .bundle import Bundle
from .env import row_work
from .loop import run_steps
from .sim import run_bundle
from .spec import kernel_spec
from .work import IV_STEP, Logs, alloc_work, init_work, log_buffers

__all__ = ["StackedBundle", "BatchResult", "BundleShapeError", "stack_bundles", "run_batch",
           "trace_flights"]

if TYPE_CHECKING:
    class StackedBundle(tuple[np.ndarray, ...]):
        """What a type checker sees of the generated class below (its field list is not a
        literal): a tuple of arrays whose every field, a ``Bundle`` field name, is an array."""

        def __new__(cls, *fields: np.ndarray, **named: np.ndarray) -> StackedBundle: ...

        def __getattr__(self, name: str) -> np.ndarray: ...
else:
    #: the batch's parameters: every ``Bundle`` field with a leading flight axis (scalars: 1-D)
    StackedBundle = NamedTuple("StackedBundle", [(name, np.ndarray) for name in Bundle._fields])
    StackedBundle.__module__ = __name__
    StackedBundle.__doc__ = ("Every :class:`~octopid.kernel.bundle.Bundle` field stacked along a "
                             "leading flight axis: arrays (N, *shape), scalars (N,).")


class BundleShapeError(ValueError):
    """The flights of a batch do not share the bundle's shapes (e.g. a varied key changed
    the number of waypoints); ``field`` and ``flights`` name the first difference."""

    def __init__(self, message: str, field: str, flights: tuple[int, int]):
        super().__init__(message)
        self.field = field
        self.flights = flights


def _signature(value):
    """(kind, shape, dtype) of one bundle field, to compare flights."""
    if isinstance(value, np.ndarray):
        return ("array", value.shape, value.dtype.str)
    if isinstance(value, bool | np.bool_):
        return ("bool", (), "?")
    if isinstance(value, int | np.integer):
        return ("int", (), "i8")
    if isinstance(value, float | np.floating):
        return ("float", (), "f8")
    raise TypeError(f"bundle field of unsupported type {type(value).__name__}")


def bundle_signature(b: Bundle) -> dict[str, tuple]:
    """The shape and type of every field of ``b`` (what the flights of a batch must share)."""
    return {name: _signature(v) for name, v in zip(Bundle._fields, b, strict=True)}


def describe_difference(a: dict, b: dict) -> str | None:
    """The first field whose signature differs between two :func:`bundle_signature`s."""
    for name in Bundle._fields:
        if a[name] != b[name]:
            return name
    return None


def stack_bundles(bundles: Sequence[Bundle]) -> StackedBundle:
    """Stack the fields of N bundles of one scenario structure along a new leading axis.

    Parameters
    ----------
    bundles : sequence of Bundle
        At least one; every field must have the same shape and type in all of them.

    Returns
    -------
    StackedBundle
        C-contiguous arrays: an ``(n, m)`` field becomes ``(N, n, m)``, a scalar ``(N,)``
        (float64 for floats, int64 for integers).

    Raises
    ------
    BundleShapeError
        A field differs in shape or type between two flights.
    """
    if len(bundles) == 0:
        raise ValueError("stack_bundles: expected at least one bundle")
    first = bundle_signature(bundles[0])
    for i, b in enumerate(bundles[1:], start=1):
        sig = bundle_signature(b)
        name = describe_difference(first, sig)
        if name is not None:
            raise BundleShapeError(
                f"bundle field {name!r} is {first[name][0]} {first[name][1]} in flight 0 but "
                f"{sig[name][0]} {sig[name][1]} in flight {i}; every flight of a batch must "
                "have the same shapes", name, (0, i))
    out = {}
    for name, (kind, _, dt) in first.items():
        values = [getattr(b, name) for b in bundles]
        if kind == "array":
            out[name] = np.ascontiguousarray(np.stack(values), dtype=np.dtype(dt))
        elif kind == "float":
            out[name] = np.array(values, dtype=np.float64)
        elif kind == "bool":
            out[name] = np.array(values, dtype=np.bool_)
        else:
            out[name] = np.array(values, dtype=np.int64)
    return StackedBundle(**out)


# --------------------------------------------------------------------------------------------
# Compiled part
# --------------------------------------------------------------------------------------------


def _row_bundle(sb, f):  # pragma: no cover - replaced by the overload in compiled code
    """Flight ``f``'s :class:`Bundle` from a :class:`StackedBundle` (row views, no copy)."""
    return Bundle(*(a[f] if a.ndim > 1 else a[f].item() for a in sb))


@overload(_row_bundle, inline="always")
def _ov_row_bundle(sb, f):
    """Generated from the stacked tuple's field names: ``Bundle(sb.plant[f], sb.x0[f], ...)``.

    A row of a C-contiguous (N, *shape) array is a C-contiguous view of the flight's field,
    and an element of an (N,) array its scalar, so the flight's bundle has exactly the
    numba types of a single run's bundle and ``loop.run_steps`` compiles once for both.
    """
    if not isinstance(sb, types.NamedTuple | types.NamedUniTuple):  # the BaseNamedTuple kinds
        return None
    names = sb.fields
    args = ", ".join(f"sb.{name}[f]" for name in names)
    src = f"def impl(sb, f):\n    return Bundle({args})\n"
    scope = {"Bundle": Bundle}
    exec(src, scope)  # noqa: S102 - code generated from the NamedTuple's own field names
    return scope["impl"]


@njit(cache=True, error_model="numpy", inline="always")
def _fly_flight(spec, sb, works, logs, acc, f):
    """Flight ``f`` of the batch from its initial condition to its end, in its own row of the
    stacked work arrays; returns its status."""
    b = _row_bundle(sb, f)
    wk = row_work(works, f)
    init_work(b, wk)
    return run_steps(spec, b, wk, logs, acc[f], b.n_steps + 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _fly_flights(spec, sb, works, logs, acc, status, start, stop):
    """Fly the flights ``start .. stop - 1`` of ``sb``; fill their ``acc`` rows and ``status``
    (the final state is in their rows of ``works``).

    ``works`` are the flights' stacked work arrays (``work.alloc_work(b, N)``), set to each
    flight's initial condition here; ``logs`` are zero-row logs (nothing is logged); ``acc``
    holds each flight's accumulator with its inputs set (``inflight.new_accumulator``).
    Without the GIL: :func:`run_batch`'s threads call it side by side on disjoint flights.
    """
    for f in range(start, stop):
        status[f] = _fly_flight(spec, sb, works, logs, acc, f)


class FlightShares:
    """The flights ``0 .. n - 1`` dealt to ``threads`` threads (:func:`_fly_threads`): thread
    ``k`` owns ``[k n / threads, (k + 1) n / threads)`` and takes blocks from its front (an
    eighth of what is left there, at least one flight: large blocks first, single flights at
    the end); once its share is done it takes the last flight of the share with the most
    left.  Every flight is handed out exactly once."""

    def __init__(self, n: int, threads: int):
        self._shares = [[k * n // threads, (k + 1) * n // threads] for k in range(threads)]
        self._lock = threading.Lock()

    def take(self, k: int) -> tuple[int, int] | None:
        """The next block ``(start, stop)`` for thread ``k``, or None when every flight is out."""
        with self._lock:
            own = self._shares[k]
            left = own[1] - own[0]
            if left > 0:
                start = own[0]
                own[0] += max(1, left // 8)
                return start, own[0]
            other = max(self._shares, key=lambda sh: sh[1] - sh[0])
            if other[0] < other[1]:
                other[1] -= 1
                return other[1], other[1] + 1
            return None


def _fly_threads(spec, sb, works, logs, acc, status, threads: int) -> None:
    """Every flight of ``sb`` on ``threads`` threads (a diverged flight ends early: fixed shares
    would leave a thread idle, so the threads share the flights as they go).

    Python threads calling the compiled :func:`_fly_flights` without the GIL, not a numba
    ``prange``: numba's parfor passes analyse every operation of the loop body, and the
    bundle's and the work's row tuples there made the parallel kernel 17 s of every
    structure's cold compile (69 s with the stacked work rows); this is one function of
    6.7 s (docs/architecture.md).  A KeyboardInterrupt
    (in the main thread) stops the threads after the flights they are flying.

    **Far apart in memory.**  The flights' work arrays are stacked (``works.s`` is (N, 12),
    ``works.att`` (N, 2), ...), so the rows of neighbouring flights share cache lines, and two
    threads writing them at every step pass those lines back and forth (false sharing): with
    the flights dealt one by one in order, two threads flew 16 paper-tuned flights at 2.75 and
    1.2 M steps/s in two runs, each paired in one process with this scheduler: 3.57 and
    3.2 M (medians of 6; in the second run one thread flew 1.69 M, and two threads with
    arrays of their own 3.26 M: the false sharing is gone).  So each thread starts on a
    contiguous share of its own (thread ``k`` at flight ``k n / threads``) and takes its next
    flights from the front of its share; a thread whose share is done takes the last flight
    of the share with the most left, the flight farthest from the one its owner is flying.
    From its own share a thread takes a block of an eighth of what is left there: a call
    from Python costs about 40 us (typing the tuples), once per block (:class:`FlightShares`).
    """
    n = int(status.shape[0])
    if threads <= 1 or n <= 1:
        _fly_flights(spec, sb, works, logs, acc, status, 0, n)
        return
    k_threads = min(threads, n)
    shares = FlightShares(n, k_threads)
    stop = threading.Event()
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            while not stop.is_set():
                got = shares.take(k)
                if got is None:
                    return
                _fly_flights(spec, sb, works, logs, acc, status, got[0], got[1])
        except BaseException as exc:  # noqa: BLE001 - re-raised in the calling thread
            errors.append(exc)
            stop.set()

    pool = [threading.Thread(target=worker, args=(k,), name=f"octopid-batch-{k}", daemon=True)
            for k in range(k_threads)]
    for th in pool:
        th.start()
    try:
        for th in pool:
            th.join()
    except BaseException:
        stop.set()
        for th in pool:
            th.join()
        raise
    if errors:
        raise errors[0]


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------


class BatchResult(NamedTuple):
    """Per-flight outcome of :func:`run_batch` (row ``f`` is flight ``f``; SI units)."""

    status: np.ndarray  #: (N,) int64 ``flags.Status`` codes
    rows: np.ndarray  #: (N,) int64 control steps flown (the single run's log rows)
    t_end_s: np.ndarray  #: (N,) time of the last step flown, s (``(rows - 1) ts``)
    state: np.ndarray  #: (N, 12) state at the last step flown
    rotor_speed: np.ndarray  #: (N, n) rotor speeds at the last step flown, rad/s
    acc: np.ndarray  #: (N, inflight.NACC) accumulators

    @property
    def n_flights(self) -> int:
        return int(self.status.shape[0])

    def outcome(self) -> list[str]:
        """``"ok"``, ``"diverged"`` or ``"crashed"`` per flight."""
        return [Status(int(s)).outcome for s in self.status]

    def metrics(self) -> dict[str, np.ndarray]:
        """``inflight.summarize`` of every flight, as one array per metric name."""
        rows = [inflight.summarize(a) for a in self.acc]
        return {name: np.array([r[name] for r in rows], dtype=float)
                for name in inflight.METRIC_NAMES}


def _accumulators(hover_speed_rad_s, t_warmup_s, n) -> np.ndarray:
    hover = np.broadcast_to(np.asarray(hover_speed_rad_s, dtype=float), (n,))
    warm = np.broadcast_to(np.asarray(t_warmup_s, dtype=float), (n,))
    return np.ascontiguousarray(np.stack(
        [inflight.new_accumulator(w, h) for w, h in zip(warm, hover, strict=True)]))


def run_batch(bundles, hover_speed_rad_s, t_warmup_s=10.0, *, chunk: int | None = None,
              threads: int | None = None) -> BatchResult:
    """Fly N flights in parallel without logs and return their per-flight outcome.

    Parameters
    ----------
    bundles : sequence of Bundle, or StackedBundle
        The flights (compiled scenarios of one structure, e.g. ``Scenario.compile().bundle``).
    hover_speed_rad_s : float or (N,) array
        The hover rotor speed the control effort is measured from (``meta["hover_speed_rad_s"]``
        of each compiled scenario), rad/s.
    t_warmup_s : float or (N,) array
        The tracking error counts from this time on, s (default 10 s).
    chunk : int, optional
        Flights per kernel call (default: all).  A KeyboardInterrupt is honoured between two
        calls.  The results do not depend on it.
    threads : int, optional
        Threads flying the flights (default: ``numba.get_num_threads()``; at most numba's
        ``NUMBA_NUM_THREADS``).  The results do not depend on it.

    Returns
    -------
    BatchResult
    """
    sb = bundles if isinstance(bundles, StackedBundle) else stack_bundles(bundles)
    n = int(sb.ts.shape[0])
    n_rot = int(sb.plant[0, P_NROT])
    acc = _accumulators(hover_speed_rad_s, t_warmup_s, n)
    status = np.zeros(n, np.int64)
    rows = np.zeros(n, np.int64)
    state = np.zeros((n, 12))
    w = np.zeros((n, n_rot))
    logs = log_buffers(0, n_rot)
    spec = kernel_spec(sb)
    step = n if chunk is None else max(1, int(chunk))
    # at most numba's NUMBA_NUM_THREADS (which numba's config loader sets through globals())
    most = int(vars(numba.config)["NUMBA_NUM_THREADS"])
    n_threads = numba.get_num_threads() if threads is None else max(1, min(int(threads), most))
    for i0 in range(0, n, step):
        sl = slice(i0, min(n, i0 + step))
        part = StackedBundle(*(np.ascontiguousarray(a[sl]) for a in sb)) if step < n else sb
        works = alloc_work(_row_bundle(part, 0), sl.stop - sl.start)
        _fly_threads(spec, part, works, logs, acc[sl], status[sl], n_threads)
        rows[sl] = works.iv[:, IV_STEP]
        state[sl] = works.s
        w[sl] = works.w
    t_end = (rows - 1) * sb.ts
    return BatchResult(status=status, rows=rows, t_end_s=t_end, state=state, rotor_speed=w,
                       acc=acc)


def trace_flights(bundles: Sequence[Bundle], every: int = 1) -> list[Logs]:
    """Logged runs of a few flights, every ``every``-th control step (and the last one).

    The kernel is deterministic, so these are the flights a batch of the same bundles flew.
    """
    every = max(1, int(every))
    out = []
    for b in bundles:
        lg, rows, _ = run_bundle(b)
        keep = np.arange(0, rows, every)
        if rows and keep[-1] != rows - 1:
            keep = np.append(keep, rows - 1)
        # optional logs a scenario does not record have no rows: kept as they are
        out.append(Logs(*(np.ascontiguousarray(a[keep]) if a.shape[0] == rows else a
                          for a in lg)))
    return out


def steps_flown(result: BatchResult) -> int:
    """Control steps flown by all the flights of a batch (for rates: vehicle-steps/s)."""
    return int(result.rows.sum())
