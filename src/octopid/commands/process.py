"""The process side of the command line: signals, interrupts and the plotting child.

SIGINT (Ctrl-C) and SIGTERM raise :class:`Interrupted` in the main thread
(:func:`install_signal_handlers`); a second signal during the clean-up is ignored for
:data:`CLEANUP_GRACE_S`.  An interrupt Python could not propagate (a ``__del__``, a ctypes
callback) is not printed (:func:`unraisable`) and raised again at the next point the work
can stop (:func:`check_stopping`).  :func:`in_child` runs a function (the figures) in a
forked process that dies with its parent.  :func:`console` is the terminal of every command.

Imports only the standard library (and ``rich``, lazily).
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import pickle
import signal
import sys
import time

from .._numba_cache import interrupt_pending

__all__ = ["Interrupted", "stopping", "CLEANUP_GRACE_S", "on_signal", "unraisable",
           "check_stopping", "install_signal_handlers", "die_with_parent", "in_child",
           "console", "freeze_heap"]


def freeze_heap() -> None:
    """Move every object alive now out of the cyclic garbage collector's sight
    (``gc.freeze``), once a command has imported what it needs and before it works.

    The imports (numba, numpy, matplotlib, rich) leave some 270 000 objects that live as long
    as the process; each full collection scanned them all, and in a forked child it also wrote
    to every page it shares with its parent (the collector's bookkeeping), copying them.
    Measured (medians of 8 whole-process runs, in turn with the commit before, load 1-1.8):
    a warm ``octopid run paper`` 2.61 -> 1.81 s, ``--no-plots`` 1.45 -> 0.91 s, a cold one
    (empty numba cache) 13.1 -> 10.6 s; paper's 12 figures drawn in one process
    1.2-1.4 -> 1.07 s.  Objects created later are collected as before."""
    gc.freeze()


def console():
    """The terminal of the commands (rich): markup and emoji codes off, scenario names,
    descriptions, paths and reasons are user text, printed as they are (``120:100:80:60``
    stays four numbers)."""
    from rich.console import Console

    return Console(highlight=False, markup=False, emoji=False)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; ``signum`` says which."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


#: (time, signal) of the last interrupt raised (a list: set from the handler)
stopping: list[tuple[float, int]] = []
#: seconds after an interrupt during which further signals are ignored (the clean-up)
CLEANUP_GRACE_S = 5.0


def on_signal(signum, frame):
    # unwind once: the clean-up (stop the plotting process, remove the temporary folder)
    # must not be cut short by a second Ctrl-C.  A flag, not SIG_IGN: a signal already
    # pending when the handler became SIG_IGN would raise "ignored due to race condition".
    # After the grace period a signal raises again (the first one may have landed in a
    # __del__, where Python swallows it).
    now = time.monotonic()
    if stopping and now - stopping[-1][0] < CLEANUP_GRACE_S:
        return
    stopping.append((now, signum))
    raise Interrupted(signum)


def unraisable(hook_args) -> None:
    """An interrupt raised where Python cannot propagate it (a ctypes callback of numba's
    compiler, a ``__del__``) is not printed: :func:`check_stopping` raises it again at the
    next point where the run can stop.  Everything else goes to Python's default hook."""
    if isinstance(hook_args.exc_value, KeyboardInterrupt):
        return
    sys.__unraisablehook__(hook_args)


def check_stopping() -> None:
    """Raise the interrupt of a signal that arrived but was swallowed (see
    :func:`unraisable`); called in the normal flow, so any interrupt seen here was lost."""
    if stopping:
        raise Interrupted(stopping[-1][1])


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread.  A SIGINT that was
    ignored when octopid started (a background job) stays ignored."""
    stopping.clear()  # main() may run more than once in a process
    interrupt_pending[0] = lambda: bool(stopping)  # numba's cache: an interrupt, not damage
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sys.unraisablehook = unraisable


def die_with_parent(parent: int) -> None:
    """In a forked child: get SIGTERM when the parent dies, even by SIGKILL (Linux prctl)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def in_child(fn):
    """Run ``fn()`` in a forked process; return a function that waits and gives its result.

    The result travels back pickled through a pipe; an exception in the child is raised
    again in the parent.  The child dies with the parent (SIGTERM on its death) and stops
    on SIGINT or SIGTERM.  ``wait(cancel=True)`` stops it and collects it.  Where fork is
    unavailable, ``fn`` runs at once in this process.
    """
    if not hasattr(os, "fork"):
        value = fn()
        return lambda cancel=False: None if cancel else value
    parent = os.getpid()
    r, w = os.pipe()
    # signals are blocked across the fork: until the child has its own handlers, a Ctrl-C
    # must not run the parent's handler in the child (it would unwind into the caller)
    stops = {signal.SIGINT, signal.SIGTERM}
    signal.pthread_sigmask(signal.SIG_BLOCK, stops)
    try:
        pid = os.fork()
    except BaseException:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, stops)
        raise
    if pid == 0:  # child: never returns into the caller's code
        code = 1
        try:
            caught: list[int] = []

            def stop(signum, frame):
                if not caught:  # unwind once (temporary files are removed on the way)
                    caught.append(signum)
                    # silence the cancelled child: an interrupt that lands in a __del__
                    # prints "Exception ignored in ..." to the terminal the parent uses
                    with contextlib.suppress(OSError):
                        devnull = os.open(os.devnull, os.O_WRONLY)
                        os.dup2(devnull, 2)
                    raise KeyboardInterrupt

            signal.signal(signal.SIGTERM, stop)
            signal.signal(signal.SIGINT, stop)
            die_with_parent(parent)
            try:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, stops)
                os.close(r)
                payload = pickle.dumps((True, fn()))
                code = 0
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # report everything else to the parent
                payload = pickle.dumps((False, exc))
            with os.fdopen(w, "wb") as fh:
                fh.write(payload)
        except BaseException:  # interrupted, or the parent is gone (broken pipe)
            code = 1
        finally:
            os._exit(code)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, stops)
    os.close(w)
    reaped = False

    def wait(cancel=False):
        nonlocal reaped
        if reaped:
            return None
        if cancel:  # the parent gives up (e.g. Ctrl-C): stop the child, collect it
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            with contextlib.suppress(OSError):
                os.close(r)
            t_end = time.monotonic() + 5.0
            while not os.waitpid(pid, os.WNOHANG)[0]:
                if time.monotonic() > t_end:  # it does not stop: end it
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                    break
                time.sleep(0.01)
            reaped = True
            return None
        with os.fdopen(r, "rb") as fh:
            data = fh.read()
        os.waitpid(pid, 0)
        reaped = True
        ok, value = pickle.loads(data) if data else (False, RuntimeError("plotting process died"))
        if not ok:
            raise value
        return value

    return wait
