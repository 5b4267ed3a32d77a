"""Regenerate the fair table of docs/controllers.md (issue 18, items 5-6).

    python docs/fair_table.py [--runs 300] [--out out/fair]          # judge the presets
    python docs/fair_table.py --train [--out out/fair]               # tune them first

``--train`` runs the four robust tunings (:data:`TRAIN`: the same budget, training
distribution and seed for every controller) and copies their presets into
``src/octopid/presets/`` and their ``tune.json`` into ``docs/tuning/``.  Then every arm of
:data:`ARMS` is judged on the held-out distribution (:data:`TEST`: other seeds, wider
ranges, the whole 60 s mission) by ``octopid compare`` against the Expert PID arm (common
random numbers: flight i of every arm has the same conditions and seed), and the section
between the ``fair-table`` markers of docs/controllers.md is rewritten from the studies'
``summary.json`` and ``flights.parquet``.  Every p-value of the document is in one Holm
family (the McNemar test of failures and the all-flights Wilcoxon test of the RMS error,
for each of the five pairs); every reading is generated from the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))
from robustness import paired_rate_difference  # noqa: E402 - docs/robustness.py (Newcombe)

PRESETS = ROOT / "src" / "octopid" / "presets"
DOC = ROOT / "docs" / "controllers.md"
BEGIN, END = "<!-- fair-table: begin -->", "<!-- fair-table: end -->"

#: the world every arm flies: the paper's airframe, limits and helix with real motors
WORLD = "paper-motors"
#: (preset, space, what it is); the first is arm a of every comparison
ARMS = (
    ("paper-tuned-robust", "expert", "Expert PID (the paper's cascade), tuned robust"),
    ("px4-tuned-robust", "px4", "PX4 cascade, tuned robust"),
    ("se3-tuned-robust", "se3", "SE(3) (Lee et al. 2010), tuned robust"),
    ("lqr-tuned-robust", "lqr", "LQR with position integral, tuned robust"),
    ("px4-defaults", None, "PX4 cascade with PX4's default parameters (untuned)"),
    ("paper-motors", None, "Expert PID with paper-tuned's gains (tuned with instant motors)"),
)

#: the training distribution (the same for every controller)
TRAIN = dict(
    options=["--base", WORLD, "--seed", "1", "--runs", "20", "--budget", "600",
             "--popsize", "12"],
    set=["timing.duration_s=30", "model.mass_kg=8.0", "wind.mean_m_s=[0.0, 0.0, 0.0]",
         "wind.turbulence=wind"],
    vary=["airframe.mass_kg=uniform(7.2,9.6)",
          "airframe.motor_time_constant_s=uniform(0.03,0.08)",
          "initial.position_m.0=uniform(-0.5,0.5)", "initial.position_m.1=uniform(2.5,3.5)",
          "wind.mean_m_s.0=uniform(-3,3)", "wind.mean_m_s.1=uniform(-3,3)"])

#: the held-out distribution: other seeds, wider ranges, the whole mission
TEST = dict(
    options=["--seed", "1000"],
    set=["model.mass_kg=8.0", "wind.mean_m_s=[0.0, 0.0, 0.0]", "wind.turbulence=wind"],
    vary=["airframe.mass_kg=uniform(7.0,10.0)",
          "airframe.motor_time_constant_s=uniform(0.02,0.1)",
          "initial.position_m.0=uniform(-0.8,0.8)", "initial.position_m.1=uniform(2.2,3.8)",
          "wind.mean_m_s.0=uniform(-5,5)", "wind.mean_m_s.1=uniform(-5,5)"])


#: the held-out flights again, flown on the estimate: paper-tuned-rtk's sensor suite (IMU,
#: RTK GNSS, barometer, magnetometer) and EKF under every controller
EKF_SET = ["sensors.kind=suite", "sensors.imu.profile=bmi088", "sensors.gnss.profile=f9p-rtk",
           "sensors.baro.profile=ms5611", "sensors.mag.profile=ist8310", "estimator.kind=ekf"]
EKF_BEGIN, EKF_END = "<!-- fair-table-ekf: begin -->", "<!-- fair-table-ekf: end -->"


def octopid(*argv) -> None:
    subprocess.run([sys.executable, "-m", "octopid.cli", *argv], check=True)


def shell(argv) -> str:
    return " ".join(shlex.quote(a) for a in argv)


def train_argv(preset: str, space: str, out: Path) -> list[str]:
    argv = ["octopid", "tune", "--robust", "--space", space, *TRAIN["options"]]
    for s in TRAIN["set"]:
        argv += ["--set", s]
    for v in TRAIN["vary"]:
        argv += ["--vary", v]
    return [*argv, "--name", preset, "--out", str(out / "train" / preset)]


def compare_argv(b: str, runs: int, out: Path, ekf: bool = False) -> list[str]:
    argv = ["octopid", "compare", ARMS[0][0], b, "--runs", str(runs), *TEST["options"]]
    for s in TEST["set"] + (EKF_SET if ekf else []):
        argv += ["--set", s]
    for v in TEST["vary"]:
        argv += ["--vary", v]
    return [*argv, "--no-plots", "--out", str(out / ("test-ekf" if ekf else "test") / b)]


def load() -> str:
    return ("load average " + " / ".join(f"{v:.1f}" for v in os.getloadavg())
            + f", {os.cpu_count()} CPUs")


def nominal(preset: str) -> dict:
    """The preset as shipped on the nominal 60 s helix (no wind, its own motors)."""
    import octopid as op
    from octopid.metrics import compute_metrics
    from octopid.metrics.catalogue import RMS_3D_AFTER_10S

    res = op.simulate(op.load_scenario(preset))
    m = compute_metrics(res)
    return {"status": res.status, "t_end": float(res.t[-1]),
            "rms_after_10s_m": m.get(RMS_3D_AFTER_10S.key),
            "rotor_limit": m.get("saturation", {}).get("rotor")}


def boot(x: np.ndarray, stat, seed: int = 1, n: int = 1000):
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n, x.size))
    vals = np.sort(np.array([stat(x[i]) for i in idx]))
    return stat(x), vals[int(0.025 * n)], vals[int(0.975 * n) - 1]


def arm_rows(df: pd.DataFrame, label: str) -> dict:
    """Per-arm numbers over every flight: failure rate (Wilson) and the median and 90 %
    quantile of the RMS error with failed flights ranked worst (+inf)."""
    from octopid.study.stats import wilson

    fail = (df[f"{label}_mission"] == "fail").to_numpy()
    lost = (df[f"{label}_status"] != "ok").to_numpy()
    rms = np.where(fail, np.inf, df[f"{label}_rms_3d_m"].to_numpy(dtype=float))
    q = lambda x: float(np.quantile(x, 0.5, method="inverted_cdf"))  # noqa: E731
    q90 = lambda x: float(np.quantile(x, 0.9, method="inverted_cdf"))  # noqa: E731
    return {"fail": wilson(int(fail.sum()), fail.size), "lost": wilson(int(lost.sum()), fail.size),
            "median": boot(rms, q), "q90": boot(rms, q90),
            "limits": df.loc[fail, f"{label}_mission_limit"].value_counts().to_dict()}


#: where an arm fails: (label, test on the held-out flights' varied values) -- each a
#: condition beyond the training range against the flights within it
WHERE = (
    ("motor lag > 80 ms", lambda df: df["airframe.motor_time_constant_s"] > 0.08),
    ("mean wind beyond 3 m/s on an axis",
     lambda df: (df["wind.mean_m_s.0"].abs() > 3) | (df["wind.mean_m_s.1"].abs() > 3)),
    ("payload: mass > 9.6 kg", lambda df: df["airframe.mass_kg"] > 9.6),
    ("start offset beyond 0.5 m on an axis",
     lambda df: (df["initial.position_m.0"].abs() > 0.5)
     | ((df["initial.position_m.1"] - 3.0).abs() > 0.5)),
)


def where_rows(df: pd.DataFrame, label: str) -> list[str]:
    """Mission failures of one arm beyond / within each training range, % (k/n)."""
    fail = (df[f"{label}_mission"] == "fail").to_numpy()
    cells = []
    for _, test in WHERE:
        out = test(df).to_numpy()
        cells.append(f"{100 * fail[out].mean():.0f} ({fail[out].sum()}/{out.sum()}) / "
                     f"{100 * fail[~out].mean():.0f} ({fail[~out].sum()}/{(~out).sum()})")
    return cells


def mm(v) -> str:
    return "failed" if v is None or not np.isfinite(v) else f"{1e3 * v:.1f}"


def interval(t) -> str:
    v, lo, hi = t
    return f"{mm(v)} [{mm(lo)}, {mm(hi)}]"


def pct(w) -> str:
    return f"{100 * w['p']:.1f} [{100 * w['ci'][0]:.1f}, {100 * w['ci'][1]:.1f}] ({w['k']}/{w['n']})"


def verdict(name_a: str, name_b: str, s: dict, p_fail: float | None, p_rms: float | None) -> str:
    """One generated sentence per pair: failures first, then the typical error, then the
    tail, each said only as far as its adjusted test and its interval agree."""
    pf = s["paired_failures"]
    d, dlo, dhi = paired_rate_difference(pf)
    parts = []
    counts = (f"{pf['a_only']} flights failed by a only, {pf['b_only']} by b only; b - a "
              f"{100 * d:+.1f} points [{100 * dlo:+.1f}, {100 * dhi:+.1f}] (Newcombe); "
              f"Holm-adjusted McNemar p = {'n/a' if p_fail is None else format(p_fail, '.2g')}")
    if p_fail is not None and p_fail < 0.05 and (dlo > 0 or dhi < 0):
        worse = name_b if dlo > 0 else name_a
        parts.append(f"{worse} fails its mission significantly more often ({counts})")
    elif dlo <= 0 <= dhi:
        parts.append(f"the failure rates do not differ detectably ({counts})")
    else:
        parts.append(f"the failure rates: the interval and the adjusted test disagree, no "
                     f"reading ({counts})")
    r = s["all_flights"]["rms_3d_m"]
    hl = r["hodges_lehmann"]
    lo, hi = hl["ci"]
    if r.get("degenerate"):
        parts.append(f"the RMS errors are not tested ({r['degenerate']})")
    elif lo is not None and p_rms is not None and p_rms < 0.05 and (lo > 0 or hi < 0):
        better = name_a if lo > 0 else name_b
        how = ("by failures (the interval is in the penalty units of failed flights)"
               if hl["by_failures"] else
               f"by {1e3 * abs(hl['value']):.1f} mm [{1e3 * min(abs(lo), abs(hi)):.1f}, "
               f"{1e3 * max(abs(lo), abs(hi)):.1f}] (Hodges-Lehmann)")
        parts.append(f"counting every flight, {better} has the smaller RMS error on the "
                     f"typical flight, {how}; Holm-adjusted Wilcoxon p = {p_rms:.2g}")
    elif lo is not None and lo <= 0 <= hi:
        parts.append("counting every flight, the typical RMS error does not differ (the "
                     "Hodges-Lehmann interval contains 0)")
    else:
        parts.append("counting every flight, the typical RMS error: the interval and the "
                     "adjusted test disagree, no reading")
    t = r["tails"]["q90"]
    failed = [n for n, f in ((name_a, t.get("a_failed")), (name_b, t.get("b_failed"))) if f]
    if failed:  # a quantile on a failed flight: no interval of a difference to read
        parts.append(f"the 90 % quantile of {' and of '.join(failed)} is a failed flight")
    elif t["diff"]["ci"][0] is not None:
        dlo, dhi = t["diff"]["ci"]
        if dlo > 0 or dhi < 0:
            parts.append(f"the 90 % quantile is worse for {name_b if dlo > 0 else name_a} "
                         "(its bootstrap interval excludes 0)")
        else:
            parts.append("the 90 % quantiles do not differ (their interval contains 0)")
    return "; ".join(parts) + "."


def main() -> None:
    from octopid.study.stats import holm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "fair")
    ap.add_argument("--train", action="store_true", help="run the four tunings first")
    ap.add_argument("--reuse", action="store_true",
                    help="keep a comparison whose folder already holds this command's study")
    ap.add_argument("--only", default=None, help="run only the comparison with this arm b")
    ap.add_argument("--estimator", action="store_true",
                    help="fly the held-out flights on the sensor suite and EKF instead (the "
                         "section between the fair-table-ekf markers)")
    ap.add_argument("--runs-ekf", type=int, default=100)
    args = ap.parse_args()
    trained = {}
    for preset, space, _ in ARMS:
        if space is None:
            continue
        argv = train_argv(preset, space, args.out)
        if args.train:
            print(f"== train {preset}", flush=True)
            octopid(*argv[1:], "--force")
            shutil.copyfile(args.out / "train" / preset / f"{preset}.toml",
                            PRESETS / f"{preset}.toml")
            shutil.copyfile(args.out / "train" / preset / "tune.json",
                            ROOT / "docs" / "tuning" / f"{preset}.json")
    studies, walls = {}, {}
    l0 = load()
    ekf = args.estimator
    sub = "test-ekf" if ekf else "test"
    runs = args.runs_ekf if ekf else args.runs
    (args.out / sub).mkdir(parents=True, exist_ok=True)
    walls_file = args.out / sub / "wall_s.json"
    known = json.loads(walls_file.read_text()) if walls_file.is_file() else {}
    for preset, _, _ in ARMS[1:]:
        argv = compare_argv(preset, runs, args.out, ekf)
        folder = args.out / sub / preset
        t0 = time.perf_counter()
        if args.only is not None and preset != args.only:
            if not (folder / "summary.json").is_file():
                continue
        elif not (args.reuse and (folder / "summary.json").is_file()):
            print(f"== test {preset}", flush=True)
            octopid(*argv[1:], "--force")
            known[preset] = round(time.perf_counter() - t0, 1)
            walls_file.write_text(json.dumps(known, indent=1) + "\n")
        walls[preset] = float(known.get(preset, float("nan")))
        studies[preset] = (json.loads((folder / "summary.json").read_text()),
                           pd.read_parquet(folder / "flights.parquet"))
    wall = sum(walls.values())
    if len(studies) < len(ARMS) - 1:
        print(f"{len(studies)} of {len(ARMS) - 1} comparisons done; the document is written "
              "when all are")
        return
    for preset, space, _ in ARMS:
        if space is not None:
            trained[preset] = json.loads((ROOT / "docs" / "tuning" / f"{preset}.json").read_text())
    family = {}
    for preset, (s, _) in studies.items():
        family[f"{preset}:failures"] = s["paired_failures"]["mcnemar_exact_p"]
        family[f"{preset}:rms"] = s["all_flights"]["rms_3d_m"]["wilcoxon_p"]
    adjusted = holm(family)
    a_name = ARMS[0][0]
    first_df = studies[ARMS[1][0]][1]
    rows = {a_name: arm_rows(first_df, "a")}
    rows.update({p: arm_rows(df, "b") for p, (_, df) in studies.items()})
    if ekf:
        text = render_ekf(runs, rows, studies, adjusted, wall, l0)
        begin, end = EKF_BEGIN, EKF_END
    else:
        nom = {p: nominal(p) for p, _, _ in ARMS}
        text = render(args, rows, nom, studies, adjusted, trained, wall, walls, l0)
        begin, end = BEGIN, END
    doc = DOC.read_text()
    i, j = doc.index(begin) + len(begin), doc.index(end)
    DOC.write_text(doc[:i] + "\n" + text + "\n" + doc[j:])
    print(f"wrote {DOC}")


def render(args, rows, nom, studies, adjusted, trained, wall, walls, l0) -> str:
    a_name = ARMS[0][0]
    out = []
    budget = TRAIN["options"][TRAIN["options"].index("--budget") + 1]
    runs = TRAIN["options"][TRAIN["options"].index("--runs") + 1]
    out += [f"Every controller was tuned by `octopid tune --robust` with the same budget "
            f"({budget} evaluations, each on the same {runs} training flights of 30 s: "
            f"{int(budget) * int(runs)} flights), the same optimiser (CMA-ES, 12 candidates "
            "per generation, seed 1, started from the kind's own defaults) and the same "
            "objective (the mission failure rate plus the 90 % CVaR of the RMS error, "
            "docs/tuning.md), on the same training distribution:", "",
            "```bash", shell(train_argv(a_name, "expert", Path("out/fair"))).replace(
                str(ROOT) + "/", ""), "```", "",
            "(`--space px4`, `se3`, `lqr` and `--name` for the others; `python "
            "docs/fair_table.py --train` runs all four).  Tuning on this 2-core machine:", "",
            "| preset | space | parameters | evaluations | training J | training failures "
            "| wall time | kernel rate |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for preset, space, _ in ARMS:
        if space is None:
            continue
        t = trained[preset]
        rate = t["vehicle_steps"] / t["kernel_s"] / 1e6 if t["kernel_s"] else 0.0
        out.append(f"| `{preset}` | {space} | {len(t['space'])} | {t['evaluations']} | "
                   f"{t['preset']['J']:.3f} | {t['preset']['failed']}/{t['spec']['runs']} | "
                   f"{t['wall_s']:.0f} s | {rate:.2f} M vehicle-steps/s |")
    out += ["", "Then every arm flew the held-out distribution: other seeds (1000), wider "
            "ranges and the whole 60 s helix:", "", "```bash",
            shell(compare_argv("px4-tuned-robust", args.runs, Path("out/fair"))), "```", "",
            f"(one `octopid compare` of `{a_name}` against each other arm; "
            f"{args.runs} paired flights each; {wall:.0f} s of wall time in all, {l0} when the "
            "document was written).  "
            "The mission criterion is `[criteria]`'s default: max error <= 2 m, RMS <= 0.5 m "
            "after the warm-up (10 s), tilt <= 45 deg, no divergence or crash.  A failed "
            "flight counts as the worst flight: the median and the 90 % quantile below are "
            "over every flight, a quantile that falls on a failed flight reads *failed*.", "",
            "| arm | controller | nominal helix: RMS after 10 s, mm (a rotor at its limit) | "
            "mission failures, % [Wilson 95 %] | diverged or crashed, % | median RMS, mm "
            "[95 %] | 90 % quantile of RMS, mm [95 %] | failed by |",
            "|---|---|---:|---:|---:|---:|---:|---|"]
    for preset, _, what in ARMS:
        r, n = rows[preset], nom[preset]
        sat = "" if n["rotor_limit"] is None else f" ({100 * n['rotor_limit']:.1f} %)"
        shown = (mm(n["rms_after_10s_m"]) + sat if n["status"] == "ok"
                 else f"{n['status']} at {n['t_end']:.2f} s")
        limits = ", ".join(f"{k} {v}" for k, v in r["limits"].items()) or "-"
        out.append(f"| `{preset}` | {what} | {shown} | {pct(r['fail'])} | "
                   f"{100 * r['lost']['p']:.1f} | {interval(r['median'])} | "
                   f"{interval(r['q90'])} | {limits} |")
    out += ["", "**Where they fail**: mission failures, % (failed/flights), on the held-out "
            "flights beyond the training range of one condition / within it (the other "
            "conditions as sampled):", "",
            "| arm | " + " | ".join(w for w, _ in WHERE) + " |",
            "|---|" + "---:|" * len(WHERE)]
    first_df = next(iter(studies.values()))[1]
    out.append(f"| `{a_name}` | " + " | ".join(where_rows(first_df, "a")) + " |")
    for preset, (_, df) in studies.items():
        out.append(f"| `{preset}` | " + " | ".join(where_rows(df, "b")) + " |")
    out += ["", f"**Paired against `{a_name}`** (a), the same flights; p-values adjusted by "
            "Holm over the ten tests of this table (five McNemar tests of the failures, five "
            "all-flights Wilcoxon tests of the RMS error); a reading says \"significantly\" "
            "only when the adjusted test and the interval agree:", "",
            "| b | failed by a only / b only | b - a failure rate, points [Newcombe 95 %] | "
            "McNemar p (Holm) | Hodges-Lehmann b - a of the RMS, mm [95 %] | Wilcoxon p (Holm) "
            "| b wins |", "|---|---:|---:|---:|---:|---:|---:|"]
    for preset, (s, _) in studies.items():
        pf = s["paired_failures"]
        r = s["all_flights"]["rms_3d_m"]
        hl = r["hodges_lehmann"]
        hl_txt = ("penalty units (failures)" if hl["by_failures"] else
                  f"{1e3 * hl['value']:+.1f} [{1e3 * hl['ci'][0]:+.1f}, {1e3 * hl['ci'][1]:+.1f}]"
                  if hl["ci"][0] is not None else "n/a")
        pr = adjusted[f"{preset}:rms"]
        d, dlo, dhi = paired_rate_difference(pf)
        out.append(f"| `{preset}` | {pf['a_only']} / {pf['b_only']} | "
                   f"{100 * d:+.1f} [{100 * dlo:+.1f}, {100 * dhi:+.1f}] | "
                   f"{adjusted[f'{preset}:failures']:.2g} | {hl_txt} | "
                   f"{'n/a' if pr is None else format(pr, '.2g')} | "
                   f"{100 * s['win']['b_wins']:.1f} % |")
    px4 = ARMS[1][0]
    s_px4, df_px4 = studies[px4]
    fa = (df_px4["a_mission"] == "fail").to_numpy()
    fb = (df_px4["b_mission"] == "fail").to_numpy()
    where = []
    for w, test in WHERE:
        out_ = test(df_px4).to_numpy()
        ka, kb = int(fa[out_].sum()), int(fb[out_].sum())
        where.append(f"{w}: {ka} of {out_.sum()} flights against {kb}"
                     + (" (fewer for the Expert PID)" if ka < kb else ""))
    out += ["", f"**Is the Expert PID better than PX4's cascade?** On these held-out flights, "
            f"`{a_name}` against `{px4}`: " + verdict(
                f"`{a_name}`", f"`{px4}`", s_px4, adjusted[f"{px4}:failures"],
                adjusted[f"{px4}:rms"]) + "  Where: mission failures of the Expert PID "
            "against PX4 beyond each training range (a description, not a test): "
            + "; ".join(where) + "."]
    out += ["", "**Readings** (generated from the numbers above, `docs/fair_table.py`):", ""]
    for preset, (s, _) in studies.items():
        out.append(f"* `{a_name}` against `{preset}`: " + verdict(
            f"`{a_name}`", f"`{preset}`", s, adjusted[f"{preset}:failures"],
            adjusted[f"{preset}:rms"]))
    out += ["", "*Wall time per comparison: " + ", ".join(
        f"{p} {w:.0f} s" for p, w in walls.items()) + ".*"]
    return "\n".join(out)


def render_ekf(runs, rows, studies, adjusted, wall, l0) -> str:
    """The held-out flights on the estimate: the arms' outcomes and the paired verdicts."""
    a_name = ARMS[0][0]
    out = ["```bash", shell(compare_argv(ARMS[1][0], runs, Path("out/fair"), ekf=True)), "```",
           "", f"({runs} paired flights per comparison, {wall:.0f} s of wall time in all, "
           f"{l0} when the document was written.)", "",
           "| arm | mission failures, % [Wilson 95 %] | diverged or crashed, % | median RMS, mm "
           "[95 %] | 90 % quantile of RMS, mm [95 %] | failed by |",
           "|---|---:|---:|---:|---:|---|"]
    for preset, _, _ in ARMS:
        r = rows[preset]
        limits = ", ".join(f"{k} {v}" for k, v in r["limits"].items()) or "-"
        out.append(f"| `{preset}` | {pct(r['fail'])} | {100 * r['lost']['p']:.1f} | "
                   f"{interval(r['median'])} | {interval(r['q90'])} | {limits} |")
    out += ["", "**Readings** (Holm over the ten tests of this section; generated):", ""]
    for preset, (s, _) in studies.items():
        out.append(f"* `{a_name}` against `{preset}`: " + verdict(
            f"`{a_name}`", f"`{preset}`", s, adjusted[f"{preset}:failures"],
            adjusted[f"{preset}:rms"]))
    return "\n".join(out)


if __name__ == "__main__":
    main()
