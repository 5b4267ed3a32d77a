"""Helpers shared by several test files (imported as ``from conftest import ...``)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

# One kernel per controller kind with every feature compiled, not one per scenario structure:
# the suite flies dozens of structures once each, and a wider kernel flies the same flight bit
# for bit (tests/test_spec.py compares the two; docs/architecture.md). Subprocesses inherit it.
os.environ.setdefault("OCTOPID_KERNEL", "wide")

#: the per-step arrays every :class:`octopid.Result` holds (the optional wind, measured and
#: health logs aside), in the kernel's log order
RESULT_ARRAYS = ("t", "state", "ref", "u", "moments", "thrust_cmd", "thrust_sat", "thrust",
                 "rotor_speed", "rule", "sat")


def default_sigint():
    """``preexec_fn`` of a child the test sends SIGINT: SIGINT to its default before exec.
    A runner started in the background (``cmd &`` in a script) ignores SIGINT, the child
    inherits that, and octopid keeps an ignored SIGINT ignored (a background job), so the
    test's Ctrl-C would be lost."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def live_in_group(pgid: int) -> list[int]:
    """Pids of the process group that are still running (zombies waiting to be reaped excluded)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            pids.append(int(entry.name))
    return pids
