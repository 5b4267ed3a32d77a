"""Writing results to disk: atomic files, the time-series CSV and JSON documents.

Every file is written to a temporary name in the destination folder and renamed into
place, so an interrupted run never leaves a file that looks complete.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .dynamics import STATE_NAMES
from .result import AXES, REF_NAMES, U_NAMES, Result

__all__ = ["atomic_write", "write_json", "write_toml", "write_timeseries_csv", "timeseries_columns"]

_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path, mode="w"):
    """Open a temporary file next to ``path``; rename it to ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON (NaN/inf become null), atomically."""
    with atomic_write(path) as fh:
        json.dump(_jsonable(obj), fh, indent=2, allow_nan=False)
        fh.write("\n")
    return Path(path)


def write_toml(path, obj: dict, header: str = "") -> Path:
    """Write ``obj`` as TOML (inf and nan survive, unlike JSON), atomically; ``header`` is
    written first (e.g. comment lines)."""
    import tomli_w

    with atomic_write(path) as fh:
        fh.write(header)
        fh.write(tomli_w.dumps(obj))
    return Path(path)


def timeseries_columns(n_rotors: int) -> list[str]:
    """Column names of :func:`write_timeseries_csv` (units in the names)."""
    units = {"x": "m", "y": "m", "z": "m", "vx": "m_s", "vy": "m_s", "vz": "m_s",
             "phi": "rad", "theta": "rad", "psi": "rad", "p": "rad_s", "q": "rad_s",
             "r": "rad_s"}
    cols = ["t_s"]
    cols += [f"{n}_{units[n]}" for n in STATE_NAMES]
    cols += [f"{n}_{'rad' if n in ('psi_d', 'phi_d', 'theta_d') else 'm'}" for n in REF_NAMES]
    cols += [f"{n}_{u}" for n, u in zip(U_NAMES, ("rad", "rad", "m_s2", "Nm", "Nm", "Nm"),
                                        strict=True)]
    cols += ["tau_phi_sat_Nm", "tau_theta_sat_Nm", "tau_psi_sat_Nm"]
    cols += ["F_Tc_N", "F_Tc_sat_N", "f_T_N"]
    cols += [f"w{k + 1}_rpm" for k in range(n_rotors)]
    cols += [f"rule_{a}" for a in AXES]
    cols += ["sat_flags"]
    return cols


def write_timeseries_csv(path, result: Result, every: int = 1) -> Path:
    """Write the logged run as CSV (one row per ``every`` control steps), atomically."""
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise ValueError(f"every: got {every!r}; expected an integer >= 1")
    sl = slice(None, None, int(every))
    floats = np.column_stack([
        result.t[sl], result.state[sl], result.ref[sl], result.u[sl], result.moments[sl],
        result.thrust_cmd[sl], result.thrust_sat[sl], result.thrust[sl],
        result.rotor_speed[sl] * _RAD_S_TO_RPM,
    ])
    ints = np.column_stack([result.rule[sl].astype(np.int64), result.sat[sl]])
    header = ",".join(timeseries_columns(result.rotor_speed.shape[1]))
    nf = floats.shape[1]
    fmt = ",".join(["%.10g"] * nf + ["%d"] * ints.shape[1])
    table = np.empty((floats.shape[0], nf + ints.shape[1]), dtype=object)
    table[:, :nf] = floats
    table[:, nf:] = ints
    with atomic_write(path) as fh:
        fh.write(header + "\n")
        # one formatted block per chunk keeps this fast without pandas
        for start in range(0, table.shape[0], 4096):
            block = table[start : start + 4096]
            fh.write("\n".join(fmt % tuple(row) for row in block))
            fh.write("\n")
    return Path(path)
