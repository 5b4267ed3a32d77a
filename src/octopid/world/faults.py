r"""Rotor faults in flight: what the physics does and what the mixer is told.

A fault hits one rotor at ``t_s`` and is one of (``FaultKind``):

``off``
    the rotor produces nothing from ``t_s`` on (health 0);
``loss``
    the rotor keeps a fraction ``effectiveness`` in [0, 1] of its thrust and drag torque
    (health = effectiveness: a damaged propeller, a weak motor or ESC);
``stuck``
    the rotor holds the speed it turned at at ``t_s``, whatever it is commanded.

Faults degrade monotonically: a rotor's health is the smallest effectiveness of the faults
applied to it (off = 0), and once stuck it stays at its first stuck speed.

Plant side (the truth).  Per rotor ``health`` (1 healthy, 0 off) and ``stuck_speed`` (NaN =
not stuck).  ``faults_update`` applies every fault whose time has come, once, and counts
the faults detected by then (detection at ``t_s + detection_delay_s``; a delay of ``None``
or inf means never).  Comparisons use ``t >= t_s - TIME_EPS_S`` (1e-9 s) so that a fault at
``t_s = i ts`` applies at step i despite the rounding of ``i * ts``.  ``_plant_speeds`` turns
the commanded speeds into the speeds the physics should see,
``sqrt(health_k) * (stuck_speed_k if stuck else w_cmd_k)``, so ``C_A w^2`` is that rotor's
column of ``C_A`` scaled by its health: thrust AND reaction torque, with
``dynamics.wrench_of_speeds`` unchanged.  The same effective speeds should feed the rotor drag
(``aero._aero``).

Mixer side (what the controller knows).  ``vehicle.reconfigure.allocators_for_faults``
precomputes one packed allocator (``allocation.pack_allocator`` layout) per detection: row j
is the mixer after the
first j detections in detection-time order.  A detected ``off`` or ``stuck`` rotor has its
column removed (it is commanded 0; a stuck rotor's thrust and torque are then an unmodelled
disturbance the feedback loops must reject), a detected ``loss`` rotor's column is scaled
by its effectiveness (``column_scale``).  Before detection the mixer uses the healthy
model.  The kernel uses row ``faults_update(...)``.  Rotors that the scenario lists as
failed from the start (``known_failed``) are removed in every row.

Rotor numbers are 1-based in the Python API, as everywhere in octopid (``rotor_index``
converts); the packed arrays hold 0-based indices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from ..jit import step_jit
from ._check import finite_float

__all__ = [
    "FaultKind",
    "RotorFault",
    "TIME_EPS_S",
    "new_fault_state",
    "pack_faults",
    "rotor_index",
]


class FaultKind(IntEnum):
    """Kind codes stored in the ``FAULT_KIND`` column."""

    OFF = 0
    LOSS = 1
    STUCK = 2


_K_OFF = int(FaultKind.OFF)
_K_LOSS = int(FaultKind.LOSS)
_K_STUCK = int(FaultKind.STUCK)

# columns of the packed fault table (one row per fault, sorted by t_s, then rotor)
FAULT_ROTOR = 0  # 0-based rotor index
FAULT_T = 1  # time the fault happens, s
FAULT_KIND = 2  # FaultKind code
FAULT_EFF = 3  # remaining effectiveness (off: 0, loss: the value, stuck: 1, unused)
FAULT_DETECT = 4  # absolute detection time t_s + delay, s (inf: never detected)
NFAULT = 5

TIME_EPS_S = 1e-9


@dataclass(frozen=True)
class RotorFault:
    """One rotor fault (Python side; ``rotor`` is 1-based).

    ``effectiveness`` is required for ``loss`` (remaining fraction, 0..1) and must be left
    out otherwise; ``detection_delay_s`` is >= 0, or ``None`` / ``math.inf`` for never.
    """

    rotor: int
    t_s: float
    kind: str = "off"
    effectiveness: float | None = None
    detection_delay_s: float | None = 0.0


def rotor_index(rotor, n_rotors, name="rotor") -> int:
    """0-based index of a 1-based rotor number (validated against ``n_rotors``)."""
    if isinstance(rotor, bool) or not isinstance(rotor, int | np.integer) or not 1 <= rotor <= n_rotors:
        raise ValueError(f"{name}: got {rotor!r}; expected a 1-based rotor number in 1..{n_rotors}")
    return int(rotor) - 1


def _as_fault(f, where):
    if isinstance(f, RotorFault):
        return f
    if isinstance(f, dict):
        allowed = {"rotor", "t_s", "kind", "effectiveness", "detection_delay_s"}
        unknown = set(f) - allowed
        if unknown or "rotor" not in f or "t_s" not in f:
            raise ValueError(
                f"{where}: got keys {sorted(f)}; expected rotor, t_s and optionally kind, "
                "effectiveness, detection_delay_s"
            )
        return RotorFault(**f)
    raise ValueError(f"{where}: got {f!r}; expected a RotorFault or a dict")


def _kind_code(kind, where):
    if isinstance(kind, FaultKind):
        return int(kind)
    names = {k.name.lower(): int(k) for k in FaultKind}
    if isinstance(kind, str) and kind in names:
        return names[kind]
    raise ValueError(f"{where}.kind: got {kind!r}; expected one of {', '.join(map(repr, names))}")


def pack_faults(faults, n_rotors) -> np.ndarray:
    """Validated fault table, shape ``(nf, NFAULT)``, rows sorted by ``t_s`` then rotor.

    Parameters
    ----------
    faults : sequence of RotorFault or dict
    n_rotors : int

    Raises
    ------
    ValueError
        Naming the fault (``faults[i]``) and the field: rotor outside 1..n, time not finite
        or < 0, unknown kind, effectiveness missing for ``loss`` / outside [0, 1] / given
        for another kind, negative or NaN detection delay, or two faults on one rotor at the
        same time.
    """
    rows = []
    for i, raw in enumerate(faults):
        where = f"faults[{i}]"
        f = _as_fault(raw, where)
        k = rotor_index(f.rotor, n_rotors, f"{where}.rotor")
        t = finite_float(f"{where}.t_s", f.t_s, minimum=0.0, what="a finite time in s")
        code = _kind_code(f.kind, where)
        if code == _K_LOSS:
            if f.effectiveness is None:
                raise ValueError(f"{where}.effectiveness: missing; a 'loss' fault needs the "
                                 "remaining effectiveness in [0, 1]")
            eff = finite_float(f"{where}.effectiveness", f.effectiveness, minimum=0.0)
            if eff > 1.0:
                raise ValueError(f"{where}.effectiveness: got {f.effectiveness!r}; expected a "
                                 "remaining fraction in [0, 1]")
        else:
            if f.effectiveness is not None:
                raise ValueError(f"{where}.effectiveness: got {f.effectiveness!r}; only a "
                                 "'loss' fault takes an effectiveness")
            eff = 0.0 if code == _K_OFF else 1.0
        d = f.detection_delay_s
        if d is None or (isinstance(d, float | int) and not isinstance(d, bool) and d == math.inf):
            detect = math.inf
        else:
            delay = finite_float(f"{where}.detection_delay_s", d, minimum=0.0,
                                 what="a delay in s (or None / inf: never detected)")
            detect = t + delay
        rows.append((k, t, code, eff, detect, i))
    seen: dict[tuple[int, float], int] = {}
    for k, t, _, _, _, i in rows:
        if (k, t) in seen:
            raise ValueError(f"faults[{i}]: rotor {k + 1} already has a fault at t_s = {t} "
                             f"(faults[{seen[k, t]}]); expected one fault per rotor and time")
        seen[k, t] = i
    rows.sort(key=lambda r: (r[1], r[0]))
    fp = np.zeros((len(rows), NFAULT))
    for j, (k, t, code, eff, detect, _) in enumerate(rows):
        fp[j, FAULT_ROTOR] = k
        fp[j, FAULT_T] = t
        fp[j, FAULT_KIND] = code
        fp[j, FAULT_EFF] = eff
        fp[j, FAULT_DETECT] = detect
    return fp


def new_fault_state(fault_params, n_rotors, known_failed=()):
    """``(applied, health, stuck_speed)`` before the flight.

    ``applied`` int8 per fault (0), ``health`` ones (0 for the ``known_failed`` rotors,
    0-based), ``stuck_speed`` NaN per rotor.
    """
    fp = np.asarray(fault_params, dtype=float)
    applied = np.zeros(fp.shape[0], dtype=np.int8)
    health = np.ones(n_rotors)
    for k in known_failed:
        health[int(k)] = 0.0
    stuck = np.full(n_rotors, np.nan)
    return applied, health, stuck


@njit(cache=True, error_model="numpy", inline="always")
def faults_update(fp, t, applied, health, stuck_speed, w_current):
    """Apply the faults due by time ``t`` (each once); return how many are detected by ``t``.

    ``w_current``: the speeds the motors turn at before the health scaling (the last
    commanded speeds, or the motor-lag state); a ``stuck`` fault freezes its rotor's entry.
    """
    known = 0
    for f in range(fp.shape[0]):
        if applied[f] == 0 and t >= fp[f, FAULT_T] - TIME_EPS_S:
            k = int(fp[f, FAULT_ROTOR])
            kind = int(fp[f, FAULT_KIND])
            if kind == _K_STUCK:
                if math.isnan(stuck_speed[k]):
                    stuck_speed[k] = w_current[k]
            else:
                health[k] = min(health[k], fp[f, FAULT_EFF])
            applied[f] = 1
        if t >= fp[f, FAULT_DETECT] - TIME_EPS_S:
            known += 1
    return known


@step_jit
def _plant_speeds(health, stuck_speed, w_cmd, out):
    """Speeds the physics sees: ``sqrt(health) * (stuck speed or commanded speed)``."""
    for k in range(w_cmd.shape[0]):
        w = w_cmd[k] if math.isnan(stuck_speed[k]) else stuck_speed[k]
        out[k] = math.sqrt(health[k]) * w


def describe_fault(row) -> str:
    """``rotor 3 loss (0.5 left) at 2 s``: one packed fault row in words."""
    kind = FaultKind(int(row[FAULT_KIND])).name.lower()
    what = f"{kind} ({row[FAULT_EFF]:g} left)" if kind == "loss" else kind
    return f"rotor {int(row[FAULT_ROTOR]) + 1} {what} at {row[FAULT_T]:g} s"
