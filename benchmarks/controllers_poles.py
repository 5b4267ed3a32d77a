"""The closed-loop poles table of docs/controllers.md: what ``octopid check`` reports for the
SE(3) and LQR presets, summarised.

For each preset, runs ``octopid check PRESET --json FILE`` and reads the ``controller`` entry
of its data (``closed_loop``: the discrete poles of ``A_d - B_d K`` at ``ts``).  Prints a
markdown table: the states, max |z|, the slowest and fastest time constants, and each
distinct mode as its continuous equivalent ``s = ln(z) / ts`` (natural frequency and
damping ratio), slowest first.

    python benchmarks/controllers_poles.py [helix-se3 helix-lqr ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def closed_loop(preset: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "check.json"
        subprocess.run([sys.executable, "-m", "octopid.cli", "check", preset, "--json", str(out)],
                       check=True, stdout=subprocess.DEVNULL)
        data = json.loads(out.read_text())["data"]
    (cl,) = data["controller"]["closed_loop"]
    return cl


def modes(cl: dict) -> str:
    """Distinct modes ``wn rad/s (zeta) xcount``, slowest decay first."""
    z = np.array([complex(a, b) for a, b in cl["poles"]])
    s = np.log(z) / cl["ts_s"]
    s = s[s.imag >= -1e-9]  # one of each conjugate pair
    out: list[list] = []
    for si in sorted(s, key=lambda c: -c.real):
        wn, zeta = abs(si), -si.real / abs(si)
        key = (round(wn, 2), round(zeta, 2))
        if out and out[-1][0] == key:
            out[-1][1] += 1
        else:
            out.append([key, 1])
    return ", ".join(f"{wn:.2f} ({zeta:.2f})" + (f" x{n}" if n > 1 else "")
                     for (wn, zeta), n in out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("presets", nargs="*", default=["helix-se3", "helix-lqr"])
    args = ap.parse_args()
    print("| preset | states | stable | max abs(z) | slowest / fastest time constant (s) | "
          "modes: natural frequency rad/s (damping), slowest first |")
    print("|---|---:|---|---:|---:|---|")
    for p in args.presets:
        cl = closed_loop(p)
        print(f"| `{p}` | {cl['n_states']} | {'yes' if cl['stable'] else 'NO'} | "
              f"{cl['max_abs_pole']:.6f} | {cl['slowest_time_constant_s']:.3g} / "
              f"{cl['fastest_time_constant_s']:.3g} | {modes(cl)} |")


if __name__ == "__main__":
    main()
