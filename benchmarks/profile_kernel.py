"""Where a flight kernel's time goes: a per-function profile of the compiled loop with ``perf``.

numba's machine code has no symbols ``perf`` can see, so this script writes
``/tmp/perf-<pid>.map`` (the map ``perf report`` reads for JIT code) for the kernel it flies:
the kernel's object code (kept when numba loads it from its cache or compiles it) names
every function it contains with its offset and size, and the entry point's address places
them.  Then it attaches ``perf record`` to itself, flies the flight over and over for
``--seconds``, and prints the top symbols (``perf report --sort sym``).  The compile is done
before perf starts, so it does not swamp the profile.  Not a test; needs ``perf`` (Debian's
``linux-perf``) and ``kernel.perf_event_paranoid`` <= 2 for one's own process.

    python benchmarks/profile_kernel.py paper-tuned-ins [--seconds 8] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import gc
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from numba.core import codegen as _codegen
from numba.core.registry import CPUDispatcher as Dispatcher

# numba hands a cached object file to LLVM and drops it; keep a copy to read its symbols
_OBJECTS: dict[str, list[bytes]] = {}
_hook = _codegen.CPUCodeLibrary._object_getbuffer_hook.__func__


def _keep(cls, ll_module):
    buf = _hook(cls, ll_module)
    if buf is not None:
        try:
            _OBJECTS.setdefault(ll_module._CPUCodeLibrary__library.name, []).append(bytes(buf))
        except AttributeError:
            pass
    return buf


_codegen.CPUCodeLibrary._object_getbuffer_hook = classmethod(_keep)

import numpy as np  # noqa: E402

import octopid  # noqa: E402
from octopid.kernel import loop  # noqa: E402
from octopid.kernel.sim import run_bundle  # noqa: E402
from octopid.kernel.spec import kernel_spec  # noqa: E402
from octopid.kernel.work import init_work, log_buffers, log_features, new_work  # noqa: E402
from octopid.vehicle.plant import P_NROT  # noqa: E402


def _library_symbols(lib, entry: str) -> list[tuple[int, int, str]]:
    """(address, size, name) of every function in one numba code library's object code,
    placed by the address of its entry point ``entry``."""
    try:
        obj = lib._get_compiled_object()  # compiled in this process
    except (RuntimeError, ValueError):
        obj = next((o for o in _OBJECTS.get(lib.name, []) if entry.encode() in o), None)
        if obj is None:
            return []
    with tempfile.NamedTemporaryFile(suffix=".o") as f:
        f.write(obj)
        f.flush()
        table = subprocess.run(["objdump", "-t", f.name], capture_output=True, text=True,
                               check=True).stdout
    syms = []
    for line in table.splitlines():
        p = line.split()
        if len(p) >= 6 and p[-3] in (".text", ".ltext") and "F" in p[1:-3]:
            syms.append((p[-3], int(p[0], 16), int(p[-2], 16), p[-1]))
    ee = lib._codegen._engine._ee
    base = {sec: ee.get_function_address(name) - off for sec, off, _, name in syms if name == entry}
    return [(base[sec] + off, size, name) for sec, off, size, name in syms if sec in base]


def perf_map(spec, path: str) -> int:
    """Write the perf map of every numba function compiled or loaded in this process (the
    ``run_steps`` kernel compiled for ``spec`` and the ``step_jit`` functions it calls, each
    of which is a code library of its own); returns the number of functions in the
    kernel's own library."""
    if not any(sig[0].spec == spec for sig in loop.run_steps.overloads):
        raise SystemExit(f"profile_kernel: no compiled kernel for {spec}")
    seen, rows, n_kernel = set(), [], 0
    for obj in gc.get_objects():
        if not isinstance(obj, Dispatcher):
            continue
        for sig, cres in list(obj.overloads.items()):
            lib = cres.library
            if id(lib) in seen:
                continue
            seen.add(id(lib))
            got = _library_symbols(lib, cres.fndesc.llvm_func_name)
            rows += got
            if obj is loop.run_steps and sig[0].spec == spec:
                n_kernel = len(got)
    with open(path, "w") as out:
        for addr, size, name in sorted(set(rows)):
            out.write(f"{addr:x} {size:x} {name}\n")
    return n_kernel


def _short(sym: str) -> str:
    """``octopid.kernel.loop.run_steps`` from numba's mangled name."""
    if not sym.startswith("_ZN"):
        return sym
    parts, i = [], 3
    while i < len(sym) and sym[i].isdigit():
        j = i
        while sym[j].isdigit():
            j += 1
        n = int(sym[i:j])
        parts.append(sym[j:j + n])
        i = j + n
        if i < len(sym) and sym[i] == "B":  # numba's ABI tags follow the qualified name
            break
    return ".".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario overrides, as for octopid run")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds of profile (default 8)")
    ap.add_argument("--flight-s", type=float, default=60.0, help="simulated seconds per flight")
    ap.add_argument("--top", type=int, default=30, help="symbols to print")
    args = ap.parse_args()
    if shutil.which("perf") is None or shutil.which("objdump") is None:
        raise SystemExit("profile_kernel: needs perf and objdump on PATH")
    sc = octopid.load_scenario(args.preset, [f"timing.duration_s={args.flight_s}", *args.set])
    b = sc.compile().bundle
    run_bundle(b._replace(n_steps=10))  # compile or load the kernel before perf starts
    spec = kernel_spec(b)
    n = perf_map(spec, f"/tmp/perf-{os.getpid()}.map")
    lg = log_buffers(b.n_steps + 1, int(b.plant[P_NROT]), log_features(b))
    wk = new_work(b)
    acc = np.zeros(0)
    fd, data = tempfile.mkstemp(suffix=".perf")
    os.close(fd)
    rec = subprocess.Popen(["perf", "record", "-q", "-F", "4000", "-p", str(os.getpid()), "-o",
                            data], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(0.5)
    t_end, steps, t0 = time.perf_counter() + args.seconds, 0, time.perf_counter()
    while time.perf_counter() < t_end:
        init_work(b, wk)
        loop.run_steps(spec, b, wk, lg, acc, b.n_steps + 1)
        steps += b.n_steps + 1
    wall = time.perf_counter() - t0
    rec.send_signal(signal.SIGINT)
    rec.wait()
    rep = subprocess.run(["perf", "report", "-i", data, "--no-children", "--sort", "sym",
                          "--stdio"], capture_output=True, text=True).stdout
    os.unlink(data)
    print(f"{args.preset} ({spec.label()}): {steps / wall / 1e6:.2f} M control steps/s with "
          f"logging while profiled; {n} functions in the kernel's code")
    shown = 0
    for line in rep.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        pct, _, rest = line.strip().partition(" ")
        sym = rest.split("] ", 1)[-1].strip()
        print(f"{pct:>8}  {_short(sym)}")
        shown += 1
        if shown >= args.top:
            break


if __name__ == "__main__":
    sys.exit(main())
