"""Where numba keeps octopid's compiled functions: one folder per version of the sources.

numba invalidates a cached function only when *its own* source file changes; a kernel that
calls functions from other modules (``sim._run`` calls the controllers, the mixer and the
RK4 core) would keep stale machine code after an edit or an upgrade that changes only a
callee.  So the cache folder is keyed by a hash of every source file of the package: any
change to any module gives a fresh folder and a full, correct recompile.

The folder is ``$OCTOPID_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/octopid`` (default
``~/.cache/octopid``), then ``numba-<hash>``; an unwritable location falls back to the
system temporary folder.  ``NUMBA_CACHE_DIR``, when the user sets it, is respected.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

__all__ = ["configure"]


def _source_hash() -> str:
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def configure() -> str | None:
    """Point numba's cache at the folder for this version of the sources (idempotent)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    base = os.environ.get("OCTOPID_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "octopid",
    )
    name = f"numba-{_source_hash()}"
    d = Path(base) / name
    if not _writable(d):
        d = Path(tempfile.gettempdir()) / "octopid" / name
        if not _writable(d):
            return None  # numba then uses its default locations
    os.environ["NUMBA_CACHE_DIR"] = str(d)
    import sys

    if "numba" in sys.modules:  # numba already imported: its config has been read
        import numba

        numba.config.CACHE_DIR = str(d)
    return str(d)
