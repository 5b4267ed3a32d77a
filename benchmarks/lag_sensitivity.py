"""Motor-lag sensitivity of the tuned presets (docs/reproduction.md, Limitations).

Each preset flies its own mission for ``--seconds`` (60 s) with a symmetric first-order
motor lag ``tau`` (spin-up = spin-down; the preset's other settings, its ESC rate and
resolution included, as shipped) for tau = 0, 20, 50, 80 ms, and as shipped; it prints
the 3-D RMS after 10 s (``octopid.metrics.rms_3d_after_10s``) or when the flight diverged,
and the smallest lag (1 ms resolution, bisection over [0, 200] ms) at which it diverges
within the flight.  Prints a markdown table.  As everywhere on that page, the flights have
no ground (``ground.enabled = false``: the paper's model; ``--set ground.enabled=true`` puts
it back).

    python benchmarks/lag_sensitivity.py [--seconds 60] [--presets paper-tuned,...] [--set KEY=VALUE ...]

``--set`` applies scenario keys to every flight (e.g. ``--set estimator.baro_error_model=state``;
the value is read as TOML, a bare word as a string).
"""

from __future__ import annotations

import argparse
import tomllib

import octopid
from octopid.metrics import rms_3d_after_10s

PRESETS = ("paper-tuned", "paper-tuned-ff", "paper-tuned-structured", "paper-tuned-classic",
           "paper-tuned-wind", "paper-tuned-payload", "paper-tuned-noisy", "paper-tuned-ins",
           "paper-tuned-rtk", "paper-tuned-px4", "helix-px4", "paper-se3", "helix-lqr",
           "paper-motors", "paper-tuned-robust", "px4-tuned-robust", "se3-tuned-robust",
           "lqr-tuned-robust", "px4-defaults")
LAGS_MS = (0, 20, 50, 80)


EXTRA: dict = {}


def _parse_set(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set: got {text!r}; expected KEY=VALUE")
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value


def fly(name, seconds, lag_s=None):
    sets = {"ground.enabled": False, **EXTRA, "timing.duration_s": seconds}
    if lag_s is not None:
        sets.update({"airframe.motor_time_constant_s": lag_s,
                     "airframe.motor_time_constant_down_s": lag_s})
    r = octopid.simulate(octopid.load_scenario(name, sets))
    if r.status != "ok":
        return None, float(r.t[-1])
    return rms_3d_after_10s(r), None


def cell(rms, t_div):
    if rms is None:
        return f"diverged {t_div:.1f} s"
    return f"{rms * 1e3:.3g} mm" if rms < 1.0 else f"{rms:.3g} m"


def first_diverging_lag_ms(name, seconds, hi_ms=200):
    if fly(name, seconds, hi_ms * 1e-3)[0] is not None:
        return None
    lo, hi = 0, hi_ms  # lo flies (checked by the caller at 0 ms), hi diverges
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fly(name, seconds, mid * 1e-3)[0] is not None else (lo, mid)
    return hi


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--set", type=_parse_set, action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    EXTRA.update(dict(a.set))
    print("| preset | " + " | ".join(f"{ms} ms" for ms in LAGS_MS)
          + " | as shipped | diverges from |")
    print("|---|" + "---:|" * (len(LAGS_MS) + 2))
    for name in a.presets.split(","):
        cells = [cell(*fly(name, a.seconds, ms * 1e-3)) for ms in LAGS_MS]
        shipped = cell(*fly(name, a.seconds))
        d = first_diverging_lag_ms(name, a.seconds) if not cells[0].startswith("div") else 0
        print(f"| `{name}` | " + " | ".join(cells) + f" | {shipped} | "
              + ("> 200 ms" if d is None else f"{d} ms") + " |", flush=True)


if __name__ == "__main__":
    main()
