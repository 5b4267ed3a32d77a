"""Where numba keeps octopid's compiled functions: one folder per version of the sources.

numba invalidates a cached function only when *its own* source file changes; a kernel that
calls functions from other modules (``sim.run_steps`` calls the controllers, the mixer and the
RK4 core) would keep stale machine code after an edit or an upgrade that changes only a
callee.  So the cache folder is keyed by a hash of the package's source files: any change
to a module that compiled code can depend on gives a fresh folder and a full, correct
recompile.  The pure-Python front ends in ``FRONT_ENDS`` (the CLI, reports, pages, studies,
check, tune) are left out of the hash, so editing them keeps the compiled functions: no
module that numba compiles imports them, directly or through other modules
(``tests/test_numba_cache.py`` checks the import graph).

The folder is ``$OCTOPID_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/octopid`` (default
``~/.cache/octopid``), then ``numba-<hash>``; ``NUMBA_CACHE_DIR``, when the user sets it,
is respected.  A location that cannot be written, or that belongs to another user, gives
one warning line and falls back to a private per-user folder, ``<tmp>/octopid-<uid>``
(mode 0700, refused when it is a link, another user's or writable by others), or, when
that is unusable too, to no caching at all: numba unpickles its cache entries, so a folder
someone else can write would let them plant code that octopid runs.

The cache heals itself.  numba reads an index (``.nbi``) and data files (``.nbc``) with
pickle and lets any error through, so a corrupt entry (random bytes, a truncated or empty
file) would stop every run.  :func:`configure` wraps numba's ``Cache.load_overload`` and
``save_overload``: an entry that cannot be read is removed and the function recompiled
(saved afresh), and a cache that cannot be written (a full disk, a read-only or vanished
folder) is switched off for the rest of the process; each prints one warning line.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.util
import os
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["configure", "source_hash", "warn"]

_warned: set[str] = set()
_saving = [True]  # cleared when the cache cannot be written
_loading = [True]  # cleared when there is no usable cache folder at all
_configured: list = []  # [(location asked for, folder name), the folder chosen or None]


def warn(key: str, message: str) -> None:
    """Print ``octopid: warning: message`` on stderr, once per ``key`` and process."""
    if key in _warned:
        return
    _warned.add(key)
    try:
        sys.stderr.write(f"octopid: warning: {message}\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


def _entry_files(cache) -> list[Path]:
    """The index and data files of one cached function."""
    cf = cache._cache_file
    index = Path(cf._index_path)
    stem = index.name[: -len(".nbi")]
    return [index, *index.parent.glob(f"{stem}.*.nbc")]


def _remove_entry(cache) -> None:
    for f in _entry_files(cache):
        try:
            f.unlink()
        except OSError:
            pass


#: whether an interrupt (Ctrl-C, SIGTERM) has arrived: the command line sets it
#: (``commands.process.install_signal_handlers``), so that a cache load or save an
#: interrupt broke (the signal lands in numba's compiler, where Python swallows it and the
#: save fails with another error) removes the entry without reporting damage
interrupt_pending: list[Callable[[], bool]] = [lambda: False]


def _reraise_interrupt(exc: BaseException) -> None:
    """Raise the Ctrl-C / SIGTERM (a ``KeyboardInterrupt``) that ``exc`` was raised while
    handling, if any: an interrupt that lands in a cache load or save is an interrupt, not a
    damaged entry (the entry is left alone and no warning is printed)."""
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            raise e
        e = e.__cause__ or e.__context__


def _patch(caching) -> None:
    """Make numba's per-function cache survive corrupt entries and unwritable folders."""
    Cache = caching.Cache
    if getattr(Cache, "_octopid_heals", False):
        return
    load, save = Cache.load_overload, Cache.save_overload

    def load_overload(self, sig, target_context):
        if not _loading[0]:
            return None
        try:
            return load(self, sig, target_context)
        except Exception as exc:  # unpickling garbage raises anything
            _reraise_interrupt(exc)
            _remove_entry(self)
            if not interrupt_pending[0]():
                warn("corrupt", f"unreadable numba cache entry in {self._cache_path} "
                                f"({type(exc).__name__}); removed it, recompiling")
            return None

    def save_overload(self, sig, data):
        if not _saving[0]:
            return None
        try:
            return save(self, sig, data)
        except OSError as exc:
            _saving[0] = False
            where = exc.filename or self._cache_path
            warn("save", f"cannot write the numba cache ({where}: {exc.strerror or exc}); "
                         "continuing without caching")
        except Exception as exc:  # a corrupt index met while saving
            _reraise_interrupt(exc)
            _remove_entry(self)
            if not interrupt_pending[0]():
                warn("corrupt", f"unreadable numba cache entry in {self._cache_path} "
                                f"({type(exc).__name__}); removed it")
        return None

    Cache.load_overload = load_overload
    Cache.save_overload = save_overload
    Cache._octopid_heals = True


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Patch ``numba.core.caching`` as soon as it is imported (numba is imported lazily)."""

    def find_spec(self, name, path=None, target=None):
        if name != "numba.core.caching":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        loader: Any = spec.loader  # its exec_module is replaced on this instance
        exec_module = loader.exec_module

        def exec_and_patch(module):
            exec_module(module)
            _patch(module)

        loader.exec_module = exec_and_patch
        return spec


def _install_healing() -> None:
    if "numba.core.caching" in sys.modules:
        _patch(sys.modules["numba.core.caching"])
    elif not any(isinstance(f, _PatchOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _PatchOnImport())


#: package files and folders (relative, "/" separated) that no compiled function depends on
FRONT_ENDS = ("_moved.py", "analysis/", "cli.py", "commands/", "gym.py", "metrics/", "output/",
              "study/")


def _hashed(rel: str) -> bool:
    return not any(rel == f or (f.endswith("/") and rel.startswith(f)) for f in FRONT_ENDS)


def source_hash(root: Path | None = None, *, everything: bool = False) -> str:
    """Hash of the package's source files outside ``FRONT_ENDS`` (16 hex digits); with
    ``everything``, of every source file (a study's fingerprint: its Python code shapes its
    table too)."""
    root = Path(__file__).resolve().parent if root is None else root
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root).as_posix()
        if everything or _hashed(rel):
            h.update(rel.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _writable(d: Path) -> str | None:
    """None when ``d`` (created if missing) can be written and is the user's own; else why not."""
    try:
        d.mkdir(parents=True, exist_ok=True)
        owner = d.stat().st_uid
        if hasattr(os, "getuid") and owner != os.getuid():
            return (f"{d} belongs to another user (uid {owner}); refused: numba would load "
                    "code from it")
        probe = d / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return None
    except OSError as exc:
        return f"{exc.filename or d}: {exc.strerror or exc}"


def private_root() -> Path:
    """The per-user fallback folder under the system temporary folder: ``octopid-<uid>``."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"octopid-{uid}"


def _private(root: Path) -> str | None:
    """None when ``root`` is (or is created as) a real folder of this user's that nobody else
    can write (mode 0700 when made here, never group- or world-writable); else why not."""
    try:
        try:
            os.mkdir(root, 0o700)
        except FileExistsError:
            pass
        st = os.lstat(root)
        if not stat.S_ISDIR(st.st_mode):
            return f"{root} is not a folder (a link or a file)"
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            return (f"{root} belongs to another user (uid {st.st_uid}); refused: numba would "
                    "load code from it")
        if st.st_mode & 0o022:
            return f"{root} can be written by other users (mode {stat.S_IMODE(st.st_mode):o})"
        return None
    except OSError as exc:
        return f"{exc.filename or root}: {exc.strerror or exc}"


def _off() -> None:
    """No cache at all for this process: nothing loaded, nothing saved."""
    _saving[0] = False
    _loading[0] = False


def configure() -> str | None:
    """Point numba's cache at the folder for this version of the sources (idempotent), and
    make the cache heal itself (see the module docstring).

    The folder is ``$NUMBA_CACHE_DIR`` when set, else ``$OCTOPID_CACHE_DIR/numba-<hash>``,
    else ``$XDG_CACHE_HOME/octopid/numba-<hash>`` (default ``~/.cache``).  One that cannot be
    written or is not the user's own gives one warning line and the private fallback
    ``<tmp>/octopid-<uid>/numba-<hash>`` (a folder of the user's that no one else may
    write: numba unpickles what it finds in the cache, so a shared folder would run other
    users' code); when that is unusable too, caching is off (nothing loaded or saved).
    Returns the folder, or None when caching is off.
    """
    _install_healing()
    name = f"numba-{source_hash()}"
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        wanted, what = Path(user), f"NUMBA_CACHE_DIR={user}"
    else:
        base = os.environ.get("OCTOPID_CACHE_DIR") or os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
            "octopid",
        )
        wanted, what = Path(base) / name, str(Path(base) / name)
    if _configured and _configured[0] == (what, name):
        return _configured[1]
    d: Path | None = wanted
    problem = _writable(wanted)
    if problem is not None:
        root = private_root()
        refused = _private(root)
        if refused is None:
            d = root / name
            refused = _writable(d)
        if refused is None:
            warn("location", f"cannot write the numba cache in {what} ({problem}); using {d}")
        else:
            warn("location", f"cannot write the numba cache in {what} ({problem}) nor in the "
                             f"private fallback ({refused}); compiling without caching")
            d = None
    result = None if d is None else str(d)
    _configured[:] = [(what, name), result]
    if d is None:
        _off()
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(d)
    numba = sys.modules.get("numba")
    if numba is not None:  # numba already imported: its config has been read
        numba.config.CACHE_DIR = str(d)
    return str(d)
