"""A single flight from Python: :func:`fly_bundle` runs the compiled loop in chunks and
:func:`result_of` turns its logs into a :class:`~octopid.kernel.result.Result`.

The kernel :func:`~.loop.run_steps` advances a flight over a range of control steps, so
:func:`fly_bundle` runs long flights in chunks and Ctrl-C takes effect between two chunks
(about 0.1 s of compute) with the partial result (:class:`SimulationInterrupted`).  A
divergence or a crash stops the run there, and the result says when and why.

The kernel's internal API is in :mod:`.work` (the work and log layout, bytes per step) and
:mod:`.loop` (the compiled steps); its names are re-exported here for the callers that
import them from ``kernel.sim``.

Layer: kernel.
"""

from __future__ import annotations

import contextlib
import math
import time

import numpy as np
from numba.core import event as numba_event

from ..flags import STATUS_TEXT, Status
from ..vehicle.plant import P_NROT
from ..world.ground import touchdown_info
from .bundle import Bundle
from .ins import EST_IMU, EST_INNOV, EST_NIS, EST_REJ, EST_SD, ins_counters
from .loop import divergence_check, run_steps
from .result import Result
from .spec import kernel_spec
from .work import (
    FV_T_END,
    IV_STEP,
    LOG_LAYOUT,
    ST_CRASHED,
    ST_NONFINITE,
    ST_OK,
    ST_POSITION,
    ST_TILT,
    Logs,
    Work,
    init_work,
    log_buffers,
    log_bytes_per_step,
    log_features,
    new_work,
    run_bytes,
)

__all__ = ["run_bundle", "fly_bundle", "SimulationInterrupted", "result_of", "Work", "Logs",
           "STATUS_TEXT", "log_bytes_per_step", "run_bytes", "log_buffers", "new_work",
           "init_work", "run_steps", "divergence_check", "IV_STEP", "FV_T_END", "ST_OK",
           "ST_NONFINITE", "ST_TILT", "ST_POSITION", "ST_CRASHED", "LOG_LAYOUT", "checking_compiles",
           "compile_notice"]


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`simulate`; ``.result`` holds the flight up to that point."""

    def __init__(self, result: Result):
        super().__init__("interrupted")
        self.result = result


#: a chunk of the kernel takes about this long, so Ctrl-C is honoured this fast
_CHUNK_S = 0.1


def run_bundle(b: Bundle, chunk_steps: int | None = None):
    """Fly a compiled bundle: ``(logs, rows, status)``; see :func:`fly_bundle`."""
    logs, rows, status, _ = fly_bundle(b, chunk_steps)
    return logs, rows, status


def fly_bundle(b: Bundle, chunk_steps: int | None = None):
    """Fly a compiled bundle: ``(logs, rows, status, work)``; ``logs`` is a :class:`Logs`,
    ``work`` the flight's final :class:`Work` (e.g. the state at a crash).

    The kernel runs in chunks of about 0.1 s of compute (or ``chunk_steps`` steps), so a
    KeyboardInterrupt arrives between two chunks; it is re-raised as
    :class:`SimulationInterrupted` with ``.logs_rows = (logs, rows)`` attached.  The result
    does not depend on the chunking.
    """
    n = int(b.plant[P_NROT])
    lg = log_buffers(b.n_steps + 1, n, log_features(b))
    wk = new_work(b)
    no_acc = np.zeros(0)
    spec = kernel_spec(b)
    total = b.n_steps + 1
    chunk = chunk_steps or 2000
    status = ST_OK
    try:
        while wk.iv[IV_STEP] < total:
            t0 = time.perf_counter()
            i0 = int(wk.iv[IV_STEP])
            status = int(run_steps(spec, b, wk, lg, no_acc, i0 + chunk))
            if status != ST_OK:
                break
            if chunk_steps is None:  # aim at _CHUNK_S of compute per call
                dt = time.perf_counter() - t0
                chunk = int(min(max(chunk * _CHUNK_S / max(dt, 1e-6), 100), 10_000_000))
    except KeyboardInterrupt as exc:
        rows = int(wk.iv[IV_STEP])
        exc.logs_rows = (_truncate(lg, rows), rows)  # type: ignore[attr-defined]
        exc.work = wk  # type: ignore[attr-defined]
        raise
    rows = int(wk.iv[IV_STEP])
    if rows < total:
        lg = _truncate(lg, rows)
    return lg, rows, status, wk


def _truncate(lg: Logs, rows: int) -> Logs:
    return Logs(*(a[:rows] if a.shape[0] else a for a in lg))


def _events(meta: dict, b: Bundle, t_end: float) -> list[dict]:
    """The fault events (happened, detected) of a flight up to ``t_end``, on the control grid."""
    out = []
    for f in meta.get("faults", []):
        t_f = math.ceil((f["t_s"] - 1e-9) / b.ts) * b.ts
        if t_f <= t_end + 1e-12:
            out.append({"t_s": t_f, "kind": "fault", "fault": f["kind"], "rotor": f["rotor"],
                        "text": f"rotor {f['rotor']} {f['description']}"})
        if f["detected_s"] is not None:
            t_d = math.ceil((f["detected_s"] - 1e-9) / b.ts) * b.ts
            if t_d <= t_end + 1e-12:
                out.append({"t_s": t_d, "kind": "detection", "rotor": f["rotor"],
                            "text": f"the mixer learns that rotor {f['rotor']} {f['description']}"})
    return sorted(out, key=lambda e: e["t_s"])


def result_of(sc_meta: dict, b: Bundle, logs: Logs, rows: int, status: int, wall: float,
            wk: Work | None = None) -> Result:
    meta = dict(sc_meta)
    meta["wall_time_s"] = wall
    meta["steps_per_s"] = rows / wall if wall > 0 else math.inf
    code = Status(status)
    arrays = logs._asdict()
    for k in ("wind", "measured", "health"):
        if arrays[k].shape[0] == 0 and rows > 0:
            arrays[k] = None
    est = arrays.pop("estimate")
    if b.ins.shape[0] > 0:
        arrays["estimate"] = est[:, :EST_SD]
        arrays["estimate_sd"] = est[:, EST_SD:EST_INNOV]
        arrays["innovations"] = est[:, EST_INNOV:EST_NIS]
        arrays["nis"] = est[:, EST_NIS:EST_REJ]
        arrays["rejected"] = est[:, EST_REJ:EST_IMU].astype(np.int64)
        arrays["imu"] = est[:, EST_IMU:]
        if wk is not None:
            meta["estimation"] = ins_counters(b.ins, wk.ins)
    t_end = float(logs.t[-1]) if rows else 0.0
    if code == Status.CRASHED and wk is not None:
        t_end = float(wk.fv[FV_T_END])
    meta["events"] = _events(meta, b, t_end)
    if code == Status.OK:
        return Result(**arrays, status="ok", reason="", meta=meta)
    s = logs.state[-1]
    if code == Status.CRASHED and wk is not None:
        info = touchdown_info(b.ground, wk.s)
        reason = f"crashed at t = {t_end:.3f} s: {info['reason']}"
        meta["crashed_at_s"] = t_end
        meta["touchdown"] = {k: v for k, v in info.items() if k != "reason"}
        meta["events"].append({"t_s": t_end, "kind": "crash", "rotor": None, "text": reason})
        return Result(**arrays, status=code.outcome, reason=reason, meta=meta)
    reason = f"diverged at t = {t_end:.3f} s: {STATUS_TEXT[code]}"
    if code == Status.TILT:
        reason += (f" (phi = {math.degrees(s[6]):.1f} deg, theta = {math.degrees(s[7]):.1f} deg,"
                   f" limit {math.degrees(b.max_tilt_rad):.0f} deg)")
    elif code == Status.POSITION:
        err = float(np.linalg.norm(s[:3] - logs.ref[-1, :3]))
        reason += f" ({err:.1f} m from the reference, limit {b.max_position_error_m:.0f} m)"
    meta["diverged_at_s"] = t_end
    if code == Status.ESTIMATOR_DIVERGED and "estimation" in meta:
        reason += f" (filter divergence found at t = {meta['estimation']['diverged_at_s']:.3f} s)"
    return Result(**arrays, status=code.outcome, reason=reason, meta=meta)


class _CompileCheck(numba_event.Listener):
    """Calls ``check()`` at the start of every numba compilation (numba's event API);
    ``started`` says whether one has begun."""

    def __init__(self, check):
        self.check = check
        self.started = False

    def on_start(self, event) -> None:
        self.started = True
        self.check()

    def on_end(self, event) -> None:
        return None


class _FirstPass(numba_event.Listener):
    """Calls ``notice()`` once, at the first compiler pass numba runs (``"numba:run_pass"``);
    ``last`` is the ``time.perf_counter()`` at the end of the latest pass."""

    def __init__(self, notice):
        self.notice = notice
        self.fired = False
        self.last = 0.0

    def on_start(self, event) -> None:
        if not self.fired and event.kind == "numba:run_pass":
            self.fired = True
            self.notice()

    def on_end(self, event) -> None:  # a pass, or a whole function's compile (code generation)
        if self.fired:
            self.last = time.perf_counter()


def compile_notice(notice):
    """A context manager: ``notice()`` runs once if numba compiles anything while it is open.

    A function loaded from numba's cache runs no compiler pass, so a warm run stays silent;
    the first pass of a real compile (a new scenario structure, a new version, an empty cache)
    calls ``notice`` before the seconds of compiling start.  The listener is the context
    manager's value (``.fired`` says whether it was called).
    """
    listener = _FirstPass(notice)

    class _Open:
        def __enter__(self):
            for kind in ("numba:run_pass", "numba:compile"):
                numba_event.register(kind, listener)
            return listener

        def __exit__(self, *exc) -> None:
            for kind in ("numba:run_pass", "numba:compile"):
                numba_event.unregister(kind, listener)

    return _Open()


def checking_compiles(check):
    """A context manager: while it is open, ``check()`` runs as each numba function starts
    to compile (``"numba:compile"`` events).  A Ctrl-C that Python swallowed inside one of
    llvmlite's ctypes callbacks is then raised by ``check`` within one function's compile
    instead of after the whole kernel compiled and flew (the cold kernel compiles for
    minutes); an exception raised there leaves numba's compiler through its locks' context
    managers.  A KeyboardInterrupt (or ``commands.process.Interrupted``) that leaves the block
    after a compile began is remembered (:func:`compile_interrupted`)."""
    listener = _CompileCheck(check)

    @contextlib.contextmanager
    def block():
        with numba_event.install_listener("numba:compile", listener):
            try:
                yield
            except KeyboardInterrupt:
                if listener.started:
                    _INTERRUPTED_COMPILE.append(True)
                raise

    return block()


_INTERRUPTED_COMPILE: list[bool] = []


def compile_interrupted() -> bool:
    """Whether an interrupt left a :func:`checking_compiles` block of this process after a
    numba compile had begun there.  LLVM objects of a compile cut short can crash the
    interpreter's shutdown (a SIGSEGV after ``octopid: interrupted``, seen once in CI), so
    ``octopid.cli`` then ends the process at once, its streams flushed."""
    return bool(_INTERRUPTED_COMPILE)
