"""One flight in the terms of the review page (:class:`Flight`): the logged columns as
``timeseries.csv`` names them, the metrics, the scenario's geometry, limits and TOML, the
events; read from a :class:`~octopid.kernel.result.Result` in memory
(:func:`flight_from_result`) or from the output folder of ``octopid run``
(:func:`flight_from_run_dir`).

Layer: output.  Imports the kernel's Result, the vehicle's state names, the scenario loader
and the metrics (all below output); nothing of the page kit.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...kernel.result import AXES, Result
from ...metrics.flight import compute_metrics
from ...scenario.core import resolved_scenario
from ...vehicle.dynamics import STATE_NAMES
from ..files import estimate_columns, innovation_columns

__all__ = ["OPTIONAL_SERIES", "REQUIRED_COLUMNS", "STATE_COLUMNS", "Flight", "flight_from_result",
           "flight_from_run_dir", "load_flight", "result_columns", "read_run_dir"]

_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
_STATE_UNITS = {"x": "m", "y": "m", "z": "m", "vx": "m_s", "vy": "m_s", "vz": "m_s",
                "phi": "rad", "theta": "rad", "psi": "rad", "p": "rad_s", "q": "rad_s",
                "r": "rad_s"}
STATE_COLUMNS = tuple(f"{s}_{_STATE_UNITS[s]}" for s in STATE_NAMES)

#: optional logged series: ``(Result attribute, column names for n rotors)``.  A flight
#: has them when the Result has the attribute (an array with one column per name) or the
#: run folder's ``timeseries.csv`` has the columns; the page shows what is there and
#: skips the rest.  Measured states are drawn dotted over the true ones, the wind and the
#: rotor health (effectiveness 0..1, 0 = failed) get their own panels.
OPTIONAL_SERIES: tuple[tuple[str, Any], ...] = (
    ("wind", lambda n: ["wind_x_m_s", "wind_y_m_s", "wind_z_m_s"]),
    ("measured", lambda n: [f"meas_{c}" for c in STATE_COLUMNS]),
    ("health", lambda n: [f"health_{k + 1}" for k in range(n)]),
    ("estimate", lambda n: estimate_columns()[:12]),
    ("estimate_sd", lambda n: estimate_columns()[12:]),
    ("innovations", lambda n: innovation_columns()[:10]),
    ("nis", lambda n: innovation_columns()[10:14]),
    ("rejected", lambda n: innovation_columns()[14:]),
)



# ------------------------------------------------------------------------------------------
# One flight, from a Result or from a run folder
# ------------------------------------------------------------------------------------------
@dataclass
class Flight:
    """A flight in the terms of the page (SI units; column names as in ``timeseries.csv``).

    Attributes
    ----------
    name : str
        Scenario name.
    columns : dict of str to ndarray
        Logged series by ``timeseries.csv`` column name (``t_s``, ``x_m``, ..., ``w1_rpm``,
        ``rule_x``, ``sat_flags`` and the optional ones of ``OPTIONAL_SERIES``).
    status, reason : str
        ``"ok"``, ``"diverged"`` (or another status such as ``"crashed"``) and why.
    metrics : dict
        As written to ``metrics.json`` (:func:`octopid.metrics.compute_metrics`).
    events : list of dict
        ``{"t_s": float, "kind": str, "rotor": int or None (1-based), "text": str}``.
    scenario_text : str
        The resolved scenario as TOML ("" when unknown).
    description : str
    assumptions, overrides : list of str
    rotor_positions_m : ndarray (n, 3)
        Rotor hubs in the body frame (front-left-up), m.
    arm_length_m : float
    failed_rotors : tuple of int
        Rotors failed from the start (1-based).
    speed_limits_rpm : tuple of float or None
    thrust_limits_N : tuple of float or None
        The F_T saturation of Table 4 (eq. 25).
    rotor_thrust_N : float or None
        What the rotors can give, ``n c_T w_max^2`` (``metrics["thrust"]["rotor_limit"]``).
    weight_N : float or None
    controllers : dict of str to str
        Axis -> ``"expert"`` / ``"classic"``.
    source : str
        Where the flight came from (a run folder, or "in memory").
    notes : list of str
        What the page could not show and why (e.g. a scenario that did not load).
    """

    name: str
    columns: dict[str, np.ndarray]
    status: str = "ok"
    reason: str = ""
    metrics: dict = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    scenario_text: str = ""
    description: str = ""
    assumptions: list[str] = field(default_factory=list)
    overrides: list[str] = field(default_factory=list)
    rotor_positions_m: np.ndarray = field(default_factory=lambda: _ring_positions(8, 0.5))
    arm_length_m: float = 0.5
    failed_rotors: tuple[int, ...] = ()
    speed_limits_rpm: tuple[float, float] | None = None
    thrust_limits_N: tuple[float, float] | None = None
    rotor_thrust_N: float | None = None
    weight_N: float | None = None
    controllers: dict[str, str] = field(default_factory=dict)
    source: str = "in memory"
    notes: list[str] = field(default_factory=list)

    @property
    def t(self) -> np.ndarray:
        return self.columns["t_s"]

    @property
    def simulated_s(self) -> float | None:
        """The simulated time: where a diverged or crashed flight stopped
        (``metrics["divergence_time"]``, the time the CLI prints), else the flight's
        duration at full rate (``metrics["duration"]``); the logged (possibly decimated)
        span without them."""
        keys = ("divergence_time", "duration") if self.status != "ok" else ("duration",)
        for key in keys:
            v = self.metrics.get(key)
            if isinstance(v, int | float) and math.isfinite(v):
                return float(v)
        t = self.t
        return float(t[-1]) - float(t[0]) if t.size else None

    @property
    def n_rotors(self) -> int:
        return sum(1 for k in range(1, 65) if f"w{k}_rpm" in self.columns)

    def has(self, column: str) -> bool:
        return column in self.columns

    @property
    def expert(self) -> bool:
        """Whether an Expert PID flew any axis (else the rule bands are left out)."""
        if self.controllers:
            return any(v == "expert" for v in self.controllers.values())
        return any(np.any(self.columns.get(f"rule_{a}", 0) != 0) for a in AXES)


def _ring_positions(n: int, radius: float) -> np.ndarray:
    a = 2.0 * np.pi * np.arange(n) / max(n, 1)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)])


def result_columns(result: Result) -> dict[str, np.ndarray]:
    """The logged series of a Result under their ``timeseries.csv`` names (rotor speeds in
    RPM as in the CSV), plus the ``OPTIONAL_SERIES`` the Result has."""
    r = result
    n_rot = int(np.asarray(r.rotor_speed).shape[1]) if np.ndim(r.rotor_speed) == 2 else 1
    cols: dict[str, np.ndarray] = {"t_s": np.asarray(r.t, dtype=float)}
    state = np.asarray(r.state, dtype=float)
    for j, c in enumerate(STATE_COLUMNS):
        cols[c] = state[:, j]
    ref = np.asarray(r.ref, dtype=float)
    for j, name in enumerate(("x_d_m", "y_d_m", "z_d_m", "psi_d_rad", "phi_d_rad", "theta_d_rad")):
        cols[name] = ref[:, j]
    u = np.asarray(r.u, dtype=float)
    for j, name in enumerate(("u_x_rad", "u_y_rad", "u_z_m_s2", "u_phi_Nm", "u_theta_Nm", "u_psi_Nm")):
        cols[name] = u[:, j]
    mom = np.asarray(r.moments, dtype=float)
    for j, name in enumerate(("tau_phi_sat_Nm", "tau_theta_sat_Nm", "tau_psi_sat_Nm")):
        cols[name] = mom[:, j]
    cols["F_Tc_N"] = np.asarray(r.thrust_cmd, dtype=float)
    cols["F_Tc_sat_N"] = np.asarray(r.thrust_sat, dtype=float)
    cols["f_T_N"] = np.asarray(r.thrust, dtype=float)
    w = np.asarray(r.rotor_speed, dtype=float).reshape(len(r.t), n_rot) * _RAD_S_TO_RPM
    for k in range(n_rot):
        cols[f"w{k + 1}_rpm"] = w[:, k]
    rule = np.asarray(r.rule)
    rule = rule[:, None] if rule.ndim == 1 else rule
    for j, a in enumerate(AXES[: rule.shape[1]]):
        cols[f"rule_{a}"] = rule[:, j].astype(np.int64)
    cols["sat_flags"] = np.asarray(r.sat).astype(np.int64)
    for attr, names in OPTIONAL_SERIES:
        arr = getattr(r, attr, None)
        if arr is None:
            continue
        arr = np.asarray(arr, dtype=float)
        names = names(n_rot)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.shape == (len(r.t), len(names)):
            cols.update({c: arr[:, j] for j, c in enumerate(names)})
    return cols


#: columns a flight page needs (``timeseries.csv`` of ``octopid run``)
REQUIRED_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "phi_rad", "theta_rad", "psi_rad", "x_d_m",
                    "y_d_m", "z_d_m", "phi_d_rad", "theta_d_rad", "psi_d_rad", "F_Tc_sat_N",
                    "f_T_N", "w1_rpm")


def _events(*sources) -> list[dict]:
    """Fault / detection / crash events from the first source that has a list of them."""
    for src in sources:
        if isinstance(src, list | tuple) and src:
            out = []
            for e in src:
                if not isinstance(e, Mapping):
                    continue
                try:
                    t = float(e.get("t_s"))  # type: ignore[arg-type]
                except (TypeError, ValueError):
                    continue
                if not math.isfinite(t):
                    continue
                rotor = e.get("rotor")
                try:
                    rotor = None if rotor is None else int(rotor)
                except (TypeError, ValueError):
                    rotor = None
                out.append({"t_s": t, "kind": str(e.get("kind", "event")), "rotor": rotor,
                            "text": str(e.get("text", ""))})
            return sorted(out, key=lambda e: e["t_s"])
    return []


def _scenario_info(flight: Flight, sc) -> None:
    """Geometry, limits and controllers of a validated :class:`~octopid.scenario.Scenario`."""
    af = sc.airframe.airframe
    flight.rotor_positions_m = np.asarray(af.rotor_positions_m, dtype=float)
    flight.arm_length_m = float(af.arm_length_m)
    flight.failed_rotors = tuple(int(k) for k in sc.airframe.failed_rotors)
    flight.speed_limits_rpm = (float(sc.airframe.speed_min_rpm), float(sc.airframe.speed_max_rpm))
    flight.thrust_limits_N = (float(sc.limits.thrust_N[0]), float(sc.limits.thrust_N[1]))
    flight.weight_N = float(af.weight_N)
    flight.rotor_thrust_N = float(af.max_thrust_N)
    flight.controllers = {a: str(getattr(sc.gains, a).type) for a in AXES}
    flight.description = flight.description or str(sc.description)
    flight.assumptions = flight.assumptions or [str(a) for a in sc.assumptions]


def _meta_info(flight: Flight, meta: Mapping) -> None:
    def num(key):
        try:
            v = float(meta[key])
        except (KeyError, TypeError, ValueError):
            return None
        return v if math.isfinite(v) else None

    lo, hi = num("speed_min_rpm"), num("speed_max_rpm")
    if lo is not None and hi is not None:
        flight.speed_limits_rpm = (lo, hi)
    if num("thrust_max_N") is not None:
        flight.thrust_limits_N = (num("thrust_min_N") or 0.0, num("thrust_max_N"))
    flight.weight_N = num("weight_N")
    flight.rotor_thrust_N = num("rotor_thrust_max_N")
    ctrl = meta.get("controllers")
    if isinstance(ctrl, Mapping):
        flight.controllers = {str(k): str(v) for k, v in ctrl.items()}
    failed = meta.get("failed_rotors")
    if isinstance(failed, list | tuple):
        flight.failed_rotors = tuple(int(k) for k in failed)


def _toml_text_info(flight: Flight, text: str, sc) -> None:
    """Description, assumptions and overrides of the validated resolved scenario ``sc``
    (its TOML ``text`` is shown on the page as read)."""
    flight.scenario_text = text
    flight.name = str(sc.name)
    flight.description = str(sc.description)
    flight.assumptions = [str(a) for a in sc.assumptions]


def flight_from_result(result: Result, scenario=None, metrics: Mapping | None = None,
                       overrides: Sequence[str] = ()) -> Flight:
    """A :class:`Flight` from a :class:`~octopid.kernel.result.Result` in memory.

    Parameters
    ----------
    result : Result
        The run.  Its ``meta`` supplies the limits and controllers when ``scenario`` is not
        given; optional arrays named in ``OPTIONAL_SERIES`` are used when present, and
        ``events`` from ``metrics["events"]``, ``result.events`` or ``meta["events"]``.
    scenario : Scenario, optional
        The scenario flown: the rotor geometry, failed rotors, limits and resolved TOML.
        Without it the vehicle is drawn as a ring of the logged rotor count (noted on the
        page).
    metrics : mapping, optional
        :func:`octopid.metrics.compute_metrics` of the run (computed when not given).
    overrides : sequence of str, optional
        The ``--set`` overrides the run was started with, listed on the page.
    """
    meta = result.meta or {}
    m = dict(metrics) if metrics is not None else compute_metrics(result)
    cols = result_columns(result)
    fl = Flight(name=str(meta.get("scenario", "flight")), columns=cols, status=str(result.status),
                reason=str(result.reason), metrics=m, overrides=[str(o) for o in overrides])
    n_rot = fl.n_rotors
    fl.rotor_positions_m = _ring_positions(n_rot, 0.5)
    _meta_info(fl, meta)
    if scenario is not None:
        import tomli_w

        _scenario_info(fl, scenario)
        fl.name = str(scenario.name)
        fl.scenario_text = tomli_w.dumps(scenario.to_toml_dict())
    else:
        fl.notes.append("no scenario given: the vehicle is drawn as a ring of "
                        f"{n_rot} rotors of 0.5 m")
    fl.events = _events(m.get("events"), getattr(result, "events", None), meta.get("events"))
    return fl


#: largest run-folder file ``octopid report`` reads (a 1 kHz CSV of a 10-minute flight
#: with every step is about 250 MB; decimated by default to a tenth)
MAX_RUN_FILE_BYTES = 2 * 1024**3
#: the files of a run folder the page reads
RUN_FILES = ("timeseries.csv", "metrics.json", "scenario.toml")


def _open_regular(d: Path, name: str):
    """A binary file object of ``d / name``, only if it is a regular file in ``d`` itself:
    a symbolic link (which may point anywhere, e.g. a password file) is refused, and so
    are FIFOs and devices (``O_NOFOLLOW``, ``fstat``)."""
    path = d / name
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        if os.path.islink(path):
            raise ValueError(f"{str(path)!r}: a symbolic link; expected the regular file "
                             "'octopid run' wrote inside the folder") from None
        raise ValueError(f"{str(path)!r}: cannot read it ({exc.strerror or exc})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise ValueError(f"{str(path)!r}: not a regular file; expected the file 'octopid run' "
                         "wrote")
    if st.st_size > MAX_RUN_FILE_BYTES:
        os.close(fd)
        raise ValueError(f"{str(path)!r}: {st.st_size} bytes; expected at most "
                         f"{MAX_RUN_FILE_BYTES} bytes")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def _read_text(d: Path, name: str) -> str:
    with _open_regular(d, name) as fh:
        data = fh.read()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{str(d / name)!r}: not UTF-8 text ({exc.reason} at byte "
                         f"{exc.start})") from None


def _read_csv(d: Path, name: str = "timeseries.csv") -> dict[str, np.ndarray]:
    """The columns of a run folder's CSV, checked: a header of distinct names, at least one
    row, numbers only, and a finite time column that does not decrease."""
    path = d / name
    with _open_regular(d, name) as raw:
        fh = io.TextIOWrapper(raw, encoding="utf-8")
        try:
            header = fh.readline().strip()
            if not header:
                raise ValueError(f"{path}: empty file; expected the timeseries.csv of 'octopid run'")
            names = [h.strip() for h in header.split(",")]
            if len(set(names)) != len(names) or not all(names):
                raise ValueError(f"{path}: the header names a column twice or not at all; "
                                 "expected the timeseries.csv of 'octopid run'")
            with warnings.catch_warnings():  # "input contained no data": said below
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=float)
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not UTF-8 text ({exc.reason})") from None
        except ValueError as exc:
            if str(exc).startswith(str(path)):
                raise
            raise ValueError(f"{path}: not a numeric table ({' '.join(str(exc).split())})") from None
    if data.size == 0:
        raise ValueError(f"{path}: a header and no rows; expected the time series of a flight")
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {data.shape[1]} values per row for {len(names)} columns")
    cols = {name: data[:, j] for j, name in enumerate(names)}
    if "t_s" in cols:
        t = cols["t_s"]
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise ValueError(f"{path}: t_s = {t[bad[0]]} in data row {bad[0] + 1}; expected "
                             "finite times")
        if np.any(np.diff(t) < 0.0):
            k = int(np.flatnonzero(np.diff(t) < 0.0)[0]) + 1
            raise ValueError(f"{path}: t_s decreases at data row {k + 1}; expected the times "
                             "of a flight in order")
    for c, v in cols.items():
        nan = np.flatnonzero(np.isnan(v))
        # a diverged flight's last row may hold NaN or inf (the state that became
        # non-finite); anywhere else NaN is not what 'octopid run' writes
        if nan.size and nan[0] < v.size - 1:
            raise ValueError(f"{path}: {c} = nan in data row {nan[0] + 1}; expected numbers "
                             "(NaN only in the last row of a diverged flight)")
    return cols


#: metrics.json keys the page reads, with their JSON types (``metrics.compute_metrics``)
_METRIC_KEYS = {"status": str, "reason": str, "n_steps": int, "axes": dict, "thrust": dict}
_STATUSES = ("ok", "diverged", "crashed")


def _check_metrics(m, path: Path) -> dict:
    """The metrics.json of a run, checked for the keys and types the page shows."""
    if not isinstance(m, dict):
        raise ValueError(f"{str(path)!r}: expected a JSON object")
    missing = [k for k in _METRIC_KEYS if k not in m]
    if missing:
        raise ValueError(f"{str(path)!r}: no {', '.join(missing)}; expected the metrics.json "
                         "of 'octopid run'")
    for k, kind in _METRIC_KEYS.items():
        if not isinstance(m[k], kind) or isinstance(m[k], bool):
            raise ValueError(f"{str(path)!r}: {k} = {json.dumps(m[k])[:40]}; expected a "
                             f"{'string' if kind is str else 'JSON ' + kind.__name__}")
    if m["status"] not in _STATUSES:
        raise ValueError(f"{str(path)!r}: status = {json.dumps(m['status'])[:40]}; expected one "
                         f"of {', '.join(_STATUSES)}")
    events = m.get("events")
    if events is not None and not isinstance(events, list):
        raise ValueError(f"{str(path)!r}: events is not a list; expected the events of a flight")
    return m


def _no_constant(name):
    raise ValueError(f"{name} is not a JSON number")


def read_run_dir(run_dir) -> tuple[Any, dict]:
    """The resolved scenario and the metrics of the output folder of ``octopid run`` (its
    ``scenario.toml`` and ``metrics.json``, each read only as a regular file inside the
    folder and validated as :func:`flight_from_run_dir` does): what ``octopid plot`` flies
    again and checks the flight against.

    Raises
    ------
    ValueError
        One line naming the folder or the file: no such folder, not a run folder (one of
        :data:`RUN_FILES` missing), or a file that is a link, unreadable or not what
        ``octopid run`` writes.
    """
    d = Path(run_dir)
    _check_run_dir(d)
    metrics = _read_metrics(d)
    return resolved_scenario(_read_text(d, "scenario.toml"), str(d / "scenario.toml")), metrics


def _check_run_dir(d: Path) -> None:
    if not d.exists():
        raise ValueError(f"{str(d)!r}: no such folder; expected the output folder of 'octopid run'")
    if not d.is_dir():
        raise ValueError(f"{str(d)!r}: not a folder; expected the output folder of 'octopid run'")
    missing = [f for f in RUN_FILES if not os.path.lexists(d / f)]
    if missing:
        raise ValueError(f"{str(d)!r} has no {', '.join(missing)}; expected the output folder of "
                         "'octopid run'")


def _read_metrics(d: Path) -> dict:
    """``d / metrics.json``, validated (:func:`_check_metrics`)."""
    mpath = d / "metrics.json"
    try:
        metrics = json.loads(_read_text(d, "metrics.json"), parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{str(mpath)!r}: not JSON ({exc.msg}, line {exc.lineno})") from None
    except ValueError as exc:
        if str(exc).startswith(repr(str(mpath))):
            raise
        raise ValueError(f"{str(mpath)!r}: not JSON ({exc})") from None
    except RecursionError:
        raise ValueError(f"{str(mpath)!r}: nested too deeply; expected the metrics.json of "
                         "'octopid run'") from None
    return _check_metrics(metrics, mpath)


def flight_from_run_dir(run_dir) -> Flight:
    """A :class:`Flight` from the output folder of ``octopid run``.

    Reads ``timeseries.csv`` (possibly decimated with ``--csv-every``), ``metrics.json``
    and ``scenario.toml``, each only as a regular file inside the folder (no symbolic link,
    which could lead anywhere), and validates each before anything of it reaches the page:
    the CSV (a header, rows of numbers, finite ordered times, the columns the page needs),
    the metrics (a JSON object with the keys the page shows, no NaN literals) and the
    scenario (TOML that loads as a resolved scenario, no ``extends``).

    Raises
    ------
    ValueError
        One line naming the file and the problem: the folder or a file is missing, or a file
        is a link, unreadable or not what ``octopid run`` writes.
    """
    d = Path(run_dir)
    _check_run_dir(d)
    cols = _read_csv(d)
    metrics = _read_metrics(d)
    text = _read_text(d, "scenario.toml")
    sc = resolved_scenario(text, str(d / "scenario.toml"))  # ScenarioError: one line
    absent = [c for c in REQUIRED_COLUMNS if c not in cols]
    if absent:
        raise ValueError(f"{str(d / 'timeseries.csv')!r} lacks the columns {', '.join(absent)}")
    for c in list(cols):
        if c.startswith("rule_") or c == "sat_flags":
            cols[c] = np.nan_to_num(cols[c]).astype(np.int64)
    fl = Flight(name=d.name, columns=cols, status=str(metrics["status"]),
                reason=str(metrics["reason"]), metrics=metrics, source=str(d))
    fl.rotor_positions_m = _ring_positions(fl.n_rotors, 0.5)
    _toml_text_info(fl, text, sc)
    _scenario_info(fl, sc)
    fl.events = _events(metrics.get("events"))
    return fl


def load_flight(source, scenario=None, metrics=None, overrides=()) -> Flight:
    """:func:`flight_from_result` for a Result, :func:`flight_from_run_dir` for a path."""
    if isinstance(source, Flight):
        return source
    if isinstance(source, Result):
        return flight_from_result(source, scenario, metrics, overrides)
    return flight_from_run_dir(source)

