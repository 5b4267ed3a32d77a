"""The pre-flight findings of ``octopid run``, remembered between runs.

What ``octopid run`` checks before it flies (:func:`octopid.analysis.check.blocking_findings`)
depends only on the resolved scenario, on octopid's sources and on the numerical libraries;
computing it imports python-control (2.8-3.4 s: scipy.signal, matplotlib) and solves the
linear programs of the moment check (about 1 s more).  :func:`remembered_blocking` keeps the
blocking findings, ``(topic, message)`` pairs, in ``preflight/<key>.json`` beside numba's
cache (the folder :func:`octopid._numba_cache.configure` chose: the user's own), the key a
hash of the resolved scenario (:meth:`Scenario.to_toml_dict`, which loads back to the same
scenario), of every source file of the package and of the numpy, scipy and python-control
versions; a warm ``octopid run`` of the same scenario reads them instead.

A file that cannot be read or does not hold a list of two strings per finding is computed
again (and rewritten); a cache that cannot be written is passed by (the findings are still
returned); without a cache folder nothing is remembered.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

from ..._numba_cache import configure, source_hash

__all__ = ["remembered_blocking", "preflight_key"]

#: the libraries whose numbers the findings are made of (distribution names)
_LIBRARIES = ("numpy", "scipy", "control")
_sources: list[str] = []  # this process's hash of the package's sources, once


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def preflight_key(scenario) -> str:
    """The hash that names a scenario's remembered findings (see the module docstring)."""
    if not _sources:
        _sources.append(source_hash(everything=True))
    h = hashlib.sha256()
    h.update(_sources[0].encode())
    for dist in _LIBRARIES:
        h.update(f"\0{dist}={_version(dist)}".encode())
    h.update(b"\0")
    h.update(json.dumps(scenario.to_toml_dict(), sort_keys=True, default=repr).encode())
    return h.hexdigest()[:32]


def _path(scenario) -> Path | None:
    folder = configure()
    return None if folder is None else Path(folder) / "preflight" / f"{preflight_key(scenario)}.json"


def _read(path: Path) -> list[tuple[str, str]] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, list) or not all(
            isinstance(e, list) and len(e) == 2 and all(isinstance(s, str) for s in e)
            for e in data):
        return None
    return [(str(t), str(m)) for t, m in data]


def _write(path: Path, found: list[tuple[str, str]]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps([list(f) for f in found]), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:  # a read-only or full cache: computed again next time
        with contextlib.suppress(OSError):
            tmp.unlink()


def remembered_blocking(scenario, compute: Callable[[object], list]) -> list[tuple[str, str]]:
    """The ``(topic, message)`` of each blocking finding of ``scenario``: remembered, else
    ``compute(scenario)`` (a list of :class:`~octopid.analysis.check.table.Finding`),
    remembered for the next run."""
    path = _path(scenario)
    if path is not None:
        found = _read(path)
        if found is not None:
            return found
    found = [(f.topic, f.message) for f in compute(scenario)]
    if path is not None:
        _write(path, found)
    return found
