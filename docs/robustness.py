"""Regenerate docs/robustness.md: run every ``octopid compare`` it lists and tabulate them.

    python docs/robustness.py [--runs 200] [--out out/robustness] [--only ID] [--reuse]

Each study is one ``octopid compare`` command (printed in the document as it was run);
its ``summary.json`` gives the tables and its paired-error figure is copied to
``docs/img/robustness/``.  The real-world presets are compared with the classic PIDs in
the same world: the classic arm gets the preset's non-gain sections through ``--set-b``
(:func:`world_sets`), so the two arms differ by their controllers only.

The verdicts are generated from the numbers (:func:`reading`): every flight counted (a
mission failure ranked worse than any completed flight, ``summary.json``'s
``all_flights``), and Holm's correction over the whole document's family of tests
(:func:`family`: per study the McNemar test of the mission failures and the all-flights
Wilcoxon test of the RMS error).  "Differs significantly" needs the adjusted test and the
95 % interval to agree; "does not differ detectably" needs the interval to contain 0;
otherwise the reading says what each measure shows.  ``--reuse`` rebuilds the document
from the summaries already in ``--out`` without flying.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ROOT / "src" / "octopid" / "presets"
DOC = ROOT / "docs" / "robustness.md"
IMG = ROOT / "docs" / "img" / "robustness"
ALPHA = 0.05

DURATION_S = 30.0
#: the conditions every study samples (the same values and seeds in both arms); the
#: controller's model stays 8.0 kg whatever plant mass is drawn (an unknown payload)
COMMON_SET = [f"timing.duration_s={DURATION_S:g}", "model.mass_kg=8.0"]
NOMINAL_VARY = ["airframe.mass_kg=uniform(7.6, 9.2)", "initial.position_m.0=normal(0, 0.3)",
                "initial.position_m.1=normal(3, 0.3)"]
EXPERT_AXES = ("x", "y", "z", "phi", "theta")
CLASSIC = "paper-tuned-classic"
REAL_WORLD = ("paper-tuned-wind", "paper-tuned-noisy", "paper-tuned-payload", "octo-x-rotor-out")
_NOT_WORLD = {"extends", "name", "description", "assumptions", "gains", "controller"}
#: the metrics of the all-flights table: (summary key, label, unit, scale to the unit)
ROWS = (("rms_3d_m", "RMS 3-D error", "mm", 1e3), ("max_3d_m", "max 3-D error", "mm", 1e3),
        ("max_tilt_deg", "max tilt", "deg", 1.0))
HEADLINE = "rms_3d_m"


def _inline(v) -> str:
    """A TOML inline value (the syntax ``--set`` reads)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_inline(u) for u in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_inline(u)}" for k, u in v.items()) + "}"
    raise TypeError(type(v))


def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _leaves(v, key + ".")
        else:
            yield key, v


def _raw(preset: str) -> dict:
    return tomllib.loads((PRESETS / f"{preset}.toml").read_text())


def _chain(preset: str) -> list[str]:
    """``preset`` and the presets it extends, nearest first."""
    out = [preset]
    while isinstance(parent := _raw(out[-1]).get("extends"), str) and parent not in out:
        out.append(parent)
    return out


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def world_sets(preset: str, base: str = CLASSIC) -> list[str]:
    """``KEY=VALUE`` overrides giving ``base`` the world and airframe of ``preset``: the
    non-gain sections of every preset in ``preset``'s ``extends`` chain that ``base`` does
    not extend too (motors and ESCs in ``[airframe]``, ``[ground]``, ``[wind]``,
    ``[sensors]``, ``[estimator]``, ``[[faults]]``, ...), the nearest winning."""
    shared = set(_chain(base))
    world: dict = {}
    for p in reversed([p for p in _chain(preset) if p not in shared]):
        world = _merge(world, {k: v for k, v in _raw(p).items() if k not in _NOT_WORLD})
    return [f"{k}={_inline(v)}" for k, v in _leaves(world)]


def real_motors(presets) -> list[str]:
    """Those of ``presets`` whose motors lag (``airframe.motor_time_constant_s`` > 0)."""
    out = []
    for p in dict.fromkeys(presets):
        tau = next((_raw(q)["airframe"]["motor_time_constant_s"] for q in _chain(p)
                    if "motor_time_constant_s" in _raw(q).get("airframe", {})), 0.0)
        if float(tau) > 0:
            out.append(p)
    return out


def preset_mass(preset: str) -> float | None:
    for p in _chain(preset):
        m = _raw(p).get("airframe", {}).get("mass_kg")
        if m is not None:
            return float(m)
    return None


def studies() -> list[dict]:
    out = [dict(id="expert-vs-classic", a="paper-tuned", b=CLASSIC, set_b=[],
                vary=NOMINAL_VARY,
                title="Expert PID (paper-tuned) against classic PIDs (paper-tuned-classic)",
                what="Both presets were tuned by `octopid tune` with the same budget; here they "
                     "fly the same sampled payloads and start offsets.")]
    for p in REAL_WORLD:
        if not (PRESETS / f"{p}.toml").is_file():
            continue
        vary = list(NOMINAL_VARY)
        m = preset_mass(p)
        if m is not None and m != 8.0:  # vary the payload around the preset's own mass
            vary[0] = f"airframe.mass_kg=uniform({m - 0.4:g}, {m + 0.4:g})"
        out.append(dict(id=f"{p}-expert-vs-classic", a=p, b=CLASSIC,
                        set_b=world_sets(p), vary=vary,
                        title=f"{p}: Expert PID against classic PIDs in the same world",
                        what=f"Arm b is {CLASSIC} with {p}'s airframe, model and world "
                             "sections (`--set-b`), so the arms differ by their controllers only."
                             " Each flight has its own seed (turbulence, sensor noise)."))
    out.append(dict(id="rules-off-vs-on", a="paper-tuned", b="paper-tuned",
                    set_b=[f"gains.{ax}.force_rule=rule5" for ax in EXPERT_AXES],
                    vary=NOMINAL_VARY,
                    title="The expert rules on (a) against forced off (b, rule 5 on every "
                          "expert axis)",
                    what="Arm b is paper-tuned with `force_rule = \"rule5\"` on x, y, z, phi and "
                         "theta: the same gains without the expert rules."))
    out.append(dict(id="structured-vs-expert", a="paper-tuned", b="paper-tuned-structured",
                    set_b=[], vary=NOMINAL_VARY,
                    title="Expert PID with the paper's rule ordering (paper-tuned-structured, b) "
                          "against paper-tuned (a)",
                    what="paper-tuned-structured keeps the paper's orderings k1 > k3 > k2 > k4 > "
                         "k5 and C1 > C2 > C3 > C4 >= 1 (docs/reproduction.md); both were tuned "
                         "with the same budget."))
    return out


def command(st: dict, runs: int, out: Path) -> list[str]:
    argv = ["octopid", "compare", st["a"], st["b"], "--runs", str(runs), "--seed", "1",
            "--sampler", "lhs"]
    for s in COMMON_SET:
        argv += ["--set", s]
    for s in st["set_b"]:
        argv += ["--set-b", s]
    for v in st["vary"]:
        argv += ["--vary", v]
    return [*argv, "--out", str(out / st["id"])]


def _shell(argv) -> str:
    import shlex

    return " \\\n    ".join([" ".join(shlex.quote(a) for a in argv[:4])]
                           + [" ".join(shlex.quote(a) for a in argv[i:i + 2])
                              for i in range(4, len(argv), 2)])


# --------------------------------------------------------------------------------------------
# Statistics the summaries do not hold
# --------------------------------------------------------------------------------------------


def family(summaries: dict) -> dict:
    """Holm's correction over the document's family: for every study the McNemar test of
    the mission failures and the all-flights Wilcoxon test of the RMS error (a study with
    no discordant failure or a degenerate comparison has no p-value and is left out).
    Returns ``{study id: {"failures": p_holm, "rms": p_holm}}`` and the family's size."""
    from octopid.study.stats import holm

    raw = {}
    for sid, s in summaries.items():
        pf = s["paired_failures"]
        raw[(sid, "failures")] = pf["mcnemar_exact_p"] if pf["a_only"] + pf["b_only"] else None
        raw[(sid, "rms")] = s["all_flights"][HEADLINE]["wilcoxon_p"]
    adj = holm(raw)
    out = {sid: {"failures": adj[(sid, "failures")], "rms": adj[(sid, "rms")]}
           for sid in summaries}
    return {"adjusted": out, "m": sum(p is not None for p in raw.values())}


def paired_rate_difference(pf: dict, confidence: float = 0.95) -> tuple[float, float, float]:
    """The difference ``p_b - p_a`` of two paired failure rates with Newcombe's hybrid
    score interval (R. G. Newcombe, Statistics in Medicine 17 (1998) 2635-2650, method
    10: the Wilson intervals of both rates combined with the phi correlation of the 2x2
    table).  ``pf`` is ``summary["paired_failures"]`` (``both``, ``a_only``, ``b_only``,
    ``neither``)."""
    from octopid.study.stats import wilson

    both, ao, bo, ne = (int(pf[k]) for k in ("both", "a_only", "b_only", "neither"))
    n = both + ao + bo + ne
    pa, pb = (both + ao) / n, (both + bo) / n
    la, ua = wilson(both + ao, n)["ci"]
    lb, ub = wilson(both + bo, n)["ci"]
    den = (both + ao) * (bo + ne) * (both + bo) * (ao + ne)
    phi = (both * ne - ao * bo) / math.sqrt(den) if den else 0.0
    d = pb - pa
    lo = d - math.sqrt(max(0.0, (pb - lb) ** 2 - 2 * phi * (pb - lb) * (ua - pa) + (ua - pa) ** 2))
    hi = d + math.sqrt(max(0.0, (ub - pb) ** 2 - 2 * phi * (ub - pb) * (pa - la) + (pa - la) ** 2))
    return d, max(-1.0, lo), min(1.0, hi)


# --------------------------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------------------------


def _p(v) -> str:
    return "n/a" if v is None else f"{v:.2g}"


def _pct(f) -> str:
    return f"{100 * f['p']:.1f} % [{100 * f['ci'][0]:.1f}, {100 * f['ci'][1]:.1f}]"


def _num(v, scale: float, span) -> str:
    """A difference ``b - a`` in the row's unit; beyond the completed range (``span``) it
    is in penalty units and is written as the arm whose failures set it."""
    if isinstance(v, str):  # a tail bound "+failures" / "-failures"
        return "b's failures" if v.startswith("+") else "a's failures"
    if span is not None and abs(v) > span:
        return "b's failures" if v > 0 else "a's failures"
    return f"{scale * v:+.1f}" if scale != 1.0 else f"{v:+.2f}"


def _diff(d: dict, scale: float, span=None, unit: str = "") -> str:
    """``value [low, high]`` with the unit after the numbers; one arm's failures alone when
    they set the value and both bounds."""
    v, (lo, hi) = d.get("value"), d.get("ci", (None, None))
    if v is None:
        return "n/a"
    u = f" {unit}" if unit else ""
    if lo is None or hi is None:
        out = _num(v, scale, span)
        return out if out.endswith("failures") else out + u
    cells = [_num(x, scale, span) for x in (v, lo, hi)]
    if len(set(cells)) == 1 and cells[0].endswith("failures"):
        return f"set by {cells[0]}"
    return f"{cells[0]} [{cells[1]}, {cells[2]}]" + ("" if all(
        c.endswith("failures") for c in cells) else u)


def _tail_diff(t: dict, scale: float, unit: str = "") -> str:
    """``b - a`` of a quantile: when one arm's quantile is a failed flight the difference
    is that arm's failures (its interval may still be numbers)."""
    d = t["diff"]
    if d.get("value") is None and t["a_failed"] != t["b_failed"]:
        who = "+failures" if t["b_failed"] else "-failures"
        lo, hi = d["ci"]
        if lo == hi == who:
            return f"set by {_num(who, scale, None)}"
        inner = "" if lo is None or hi is None else \
            f" [{_num(lo, scale, None)}, {_num(hi, scale, None)}]"
        return _num(who, scale, None) + inner + (f" {unit}" if unit and inner and not all(
            isinstance(x, str) for x in (lo, hi)) else "")
    if t["a_failed"] and t["b_failed"]:
        return "both failures"
    return _diff(d, scale, unit=unit)


def _level(v, failed: bool, scale: float) -> str:
    if failed:
        return "failure"
    return "n/a" if v is None else (f"{scale * v:.1f}" if scale != 1.0 else f"{v:.2f}")


def _excludes(lo, hi) -> int:
    """+1 when the interval ``[lo, hi]`` lies above 0 (b worse), -1 below, 0 otherwise."""
    if lo == "+failures" or (isinstance(lo, int | float) and lo > 0):
        return 1
    if hi == "-failures" or (isinstance(hi, int | float) and hi < 0):
        return -1
    return 0


# --------------------------------------------------------------------------------------------
# Readings (generated from the numbers)
# --------------------------------------------------------------------------------------------


def failure_reading(summary: dict, p_adj, m: int, alpha: float = ALPHA) -> str:
    """The sentence on the two mission failure rates: the McNemar test adjusted over the
    document's ``m`` tests (``p_adj``) and the Newcombe interval of ``b - a``."""
    a, b = summary["arms"]["a"], summary["arms"]["b"]
    pf = summary["paired_failures"]
    d, lo, hi = paired_rate_difference(pf)
    rates = (f"a {_pct(a['failure'])}, b {_pct(b['failure'])} of the flights "
             f"(Wilson); b - a {100 * d:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] "
             "(Newcombe)")
    disc = pf["a_only"] + pf["b_only"]
    test = (f"McNemar p = {_p(pf['mcnemar_exact_p'])}, Holm-adjusted over the {m} tests "
            f"{_p(p_adj)}" if disc else "no flight failed in one arm only: no McNemar test")
    sig = p_adj is not None and p_adj < alpha
    side = _excludes(lo, hi)
    who = "b" if side > 0 else "a"
    if sig and side:
        return (f"the mission failure rates differ significantly: {who} fails more often "
                f"({rates}; {test})")
    if not sig and not side:
        return (f"the mission failure rates do not differ detectably: {rates}, the interval "
                f"contains 0; {test}")
    if side:
        return (f"{who} fails its mission more often by the interval ({rates}, excludes 0), but "
                f"the adjusted test does not reject ({test}): the measures disagree")
    return (f"the adjusted McNemar test rejects ({test}) but the interval of the difference "
            f"contains 0 ({rates}): the measures disagree")


def tracking_reading(summary: dict, p_adj, m: int, alpha: float = ALPHA) -> str:
    """The sentence on the RMS error over every flight (a mission failure ranked worse):
    the Wilcoxon test adjusted over the document's ``m`` tests (``p_adj``), the
    Hodges-Lehmann median difference's interval, the sign test and the tails."""
    d = summary["all_flights"][HEADLINE]
    if d.get("degenerate"):
        return f"the RMS error over every flight is not tested: {d['degenerate']}"
    span = d.get("completed_span")
    hl = d["hodges_lehmann"]
    lo, hi = hl["ci"]
    known = lo is not None and hi is not None
    side = _excludes(lo, hi) if known else 0
    sig = p_adj is not None and p_adj < alpha
    est = (f"Hodges-Lehmann median difference b - a {_diff(hl, 1e3, span, 'mm')}, Wilcoxon p = "
           f"{_p(d['wilcoxon_p'])}, Holm-adjusted over the {m} tests {_p(p_adj)}")
    better = "b" if side < 0 else "a"
    sg = d["sign"]
    if known and lo == 0 and hi == 0:  # most pairs tie (both failed, or equal)
        both = d.get("failure_pairs", {}).get("both")
        test = "rejects" if sig else "does not reject"
        words = [f"over every flight the typical pair ties: the Hodges-Lehmann median difference "
                 f"and its interval are 0 ({sg['ties']} of {d['n']} pairs tied"
                 + ("" if both is None else f", {both} of them failures in both arms")
                 + f"); the Wilcoxon test, which drops tied pairs, {test} on the other "
                 f"{d['n'] - sg['ties']} (p = {_p(d['wilcoxon_p'])}, Holm-adjusted over the {m} "
                 f"tests {_p(p_adj)})"]
    elif sig and side:
        words = [f"over every flight (a mission failure ranked worse than any completed one) "
                 f"the RMS error differs significantly: {better} tracks better on the typical "
                 f"flight ({est})"]
    elif not sig and known and not side:
        words = [f"over every flight the typical RMS error does not differ detectably: {est}; "
                 "the interval contains 0"]
    elif side:
        words = [f"over every flight {better} tracks better on the typical flight by the "
                 f"interval ({est}; it excludes 0), but the adjusted test does not reject: the "
                 "measures disagree"]
    elif sig:
        words = [f"over every flight the adjusted Wilcoxon test rejects but the median "
                 f"difference's interval contains 0 ({est}): the measures disagree"]
    else:
        words = [f"over every flight: no interval ({est})"]
    sign = (f"the sign test counts b better on {sg['b_better']} flights, worse on "
            f"{sg['b_worse']}, tied on {sg['ties']} (p = {_p(sg['p'])}, unadjusted)")
    if side and sg["b_better"] != sg["b_worse"] and (sg["b_worse"] > sg["b_better"]) != (side > 0):
        sign += ", the other way from the median difference"
    words.append(sign)
    for q, t in d["tails"].items():
        tl, th = t["diff"]["ci"]
        worse = _excludes(tl, th)
        if worse:
            arm = "b" if worse > 0 else "a"
            words.append(f"the {q[1:]} % quantile of the RMS error is worse in {arm} (a "
                         f"{_level(t['a'], t['a_failed'], 1e3)}, b "
                         f"{_level(t['b'], t['b_failed'], 1e3)} mm; b - a "
                         f"{_tail_diff(t, 1e3, 'mm')})")
    return "; ".join(words)


def reading(summary: dict, adjusted: dict, m: int, alpha: float = ALPHA) -> str:
    """What a study's numbers say, in words; ``adjusted`` is its entry of :func:`family`."""
    if summary.get("degenerate"):
        return f"**Reading** (generated from the numbers): {summary['degenerate']}."
    return (f"**Reading** (generated from the numbers): "
            f"{failure_reading(summary, adjusted['failures'], m, alpha)}; "
            f"{tracking_reading(summary, adjusted['rms'], m, alpha)}.")


# --------------------------------------------------------------------------------------------
# The document
# --------------------------------------------------------------------------------------------


def _tables(st: dict, summary: dict, adjusted: dict) -> list[str]:
    a, b = summary["arms"]["a"], summary["arms"]["b"]
    pf = summary["paired_failures"]
    w = summary["win"]
    d, lo, hi = paired_rate_difference(pf)
    lim = {k: (a["mission"]["limits"][k], b["mission"]["limits"][k])
           for k in a["mission"]["limits"]}
    rows = [
        "| | a | b |", "|---|---|---|",
        f"| scenario | {a['name']} | {b['name']}{' + --set-b' if st['set_b'] else ''} |",
        f"| mission failure (Wilson 95 %) | {_pct(a['failure'])} | {_pct(b['failure'])} |",
        f"| diverged or crashed (Wilson 95 %) | {_pct(a['diverged_or_crashed'])} | "
        f"{_pct(b['diverged_or_crashed'])} |",
        "| failed flights: diverged / crashed / max error / RMS error / tilt beyond the limit | "
        + " | ".join(" / ".join([str(arm["outcomes"]["diverged"]), str(arm["outcomes"]["crashed"])]
                                + [str(lim[k][i]) for k in ("max_error_m", "rms_error_m",
                                                            "max_tilt_deg")])
                     for i, arm in enumerate((a, b))) + " |",
        f"| wins on the RMS error (a completed flight beats a failed one) | "
        f"{100 * w['a_wins']:.1f} % | {100 * w['b_wins']:.1f} % |",
        "",
        f"Paired mission failures: in a only {pf['a_only']}, in b only {pf['b_only']}, in both "
        f"{pf['both']}; b - a = {100 * d:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] "
        "(Newcombe); " + (f"McNemar exact p = {_p(pf['mcnemar_exact_p'])}, Holm-adjusted over "
                          f"the document {_p(adjusted['failures'])}." if pf["a_only"] + pf["b_only"]
                          else "no flight failed in one arm only: no McNemar test."),
        "",
        "Every flight, a mission failure ranked worse than any completed flight (b - a; "
        "[95 % interval]; \"failures\": a bound set by that arm's failed flights):",
        "",
        "| metric | median b - a (Hodges-Lehmann) | sign test: b better / worse / tied | "
        "Wilcoxon p (Holm, document) | 90 % quantile a / b | b - a | 95 % quantile a / b | "
        "b - a |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, label, unit, scale in ROWS:
        d_ = summary["all_flights"].get(key)
        if d_ is None:
            continue
        if d_.get("degenerate"):
            rows.append(f"| {label}, {unit} | not tested: {d_['degenerate']} | | | | | | |")
            continue
        sg = d_["sign"]
        sign = f"{sg['b_better']} / {sg['b_worse']} / {sg['ties']}"
        if key == HEADLINE:
            sign += f" (p = {_p(sg['p'])}, unadjusted)"
            wil = f"{_p(d_['wilcoxon_p'])} ({_p(adjusted['rms'])})"
        else:
            wil = "not tested (descriptive row)"
        cells = [f"{label}, {unit}", _diff(d_["hodges_lehmann"], scale, d_.get("completed_span")),
                 sign, wil]
        for q in ("q90", "q95"):
            t = d_["tails"][q]
            cells += [f"{_level(t['a'], t['a_failed'], scale)} / "
                      f"{_level(t['b'], t['b_failed'], scale)}", _tail_diff(t, scale)]
        rows.append("| " + " | ".join(cells) + " |")
    m = summary["metrics"][HEADLINE]

    def own(arm, stat):
        x = arm["metrics"][HEADLINE][stat]
        if x["value"] is None:
            return "n/a"
        return f"{1e3 * x['value']:.1f} [{1e3 * x['ci'][0]:.1f}, {1e3 * x['ci'][1]:.1f}]"

    rows += [
        "",
        "Secondary, descriptive (no verdict: selecting the completed flights conditions on the "
        "outcome and drops the failures):",
        "",
        "| RMS 3-D error over completed flights (not diverged or crashed), mm | a | b |",
        "|---|---|---|",
        f"| flights completed | {a['outcomes']['ok']} | {b['outcomes']['ok']} |",
        f"| median over its own completed flights (bootstrap 95 %) | {own(a, 'median')} | "
        f"{own(b, 'median')} |",
        f"| 95 % quantile over its own completed flights | {own(a, 'q95')} | {own(b, 'q95')} |",
        f"| mean over the {m['n']} flights both completed | "
        + " | ".join("n/a" if v is None else f"{1e3 * v:.1f}" for v in (m["a_mean"], m["b_mean"]))
        + " |",
        "",
        f"Over the {m['n']} flights both completed, b - a: mean {_diff(m['diff_mean'], 1e3)} mm, "
        f"median {_diff(m['diff_median'], 1e3)} mm (bootstrap 95 %)." if m["n"] else
        "No flight completed in both arms.",
    ]
    return rows


def section(st: dict, argv: list[str], summary: dict, adjusted: dict, m: int, wall,
            load: str) -> str:
    timing = ("" if wall is None else
              f"*{summary['flights']} paired flights of {DURATION_S:g} s in {wall:.0f} s of wall "
              f"time ({load}).*")
    text = [f"## {st['title']}", "", st["what"], "", "```bash", _shell(argv), "```", "",
            *_tables(st, summary, adjusted), "", reading(summary, adjusted, m), "",
            f"![{st['id']}](img/robustness/{st['id']}.png)", "",
            "*The figure: each flight both arms completed, its RMS error in a against b "
            "(descriptive, like the secondary table).*", "", timing, ""]
    return "\n".join(text)


def load() -> str:
    return "load average " + " / ".join(f"{v:.1f}" for v in os.getloadavg()) + \
        f" on {os.cpu_count()} CPUs"


def head(runs: int, total: float, n_studies: int, m: int) -> str:
    names = [x for st in studies() for x in (st["a"], st["b"])]
    lag = real_motors(names)
    ideal = [p for p in dict.fromkeys(names) if p not in lag]
    motors = (f"the motor lags and ESCs of {', '.join(f'`{p}`' for p in lag)} and the paper's "
              f"ideal motors of {', '.join(f'`{p}`' for p in ideal)}")
    return f"""# Robustness: distributions of flights, not single flights

Generated by `python docs/robustness.py --runs {runs}` (every command below is what it
ran; {total:.0f} s in all on this shared 2-core machine).  Each study is an `octopid
compare` of two scenarios over the same {runs} sampled conditions and seeds (common random
numbers): Latin hypercube samples (seed 1) of an unknown payload (the plant's mass; the
controller's model stays 8.0 kg through `--set model.mass_kg=8.0`, so the payload is one
it does not know of), the start offset from the helix start point (0, 3, 0), and the
preset's own turbulence and sensor noise through each flight's seed.  The presets fly as
they are: from the ground they start on, with {motors}, and the wind, sensors and faults
of their files (the classic arm of a real-world study gets the same through `--set-b`).
Flights are {DURATION_S:g} s of the helix mission, not the paper's 60 s: long enough for
the 20 s rotor fault and 20 s of tracking after the 10 s warm-up (the errors count after
it), short enough for {n_studies} studies of {runs} paired flights in minutes on this machine.

**Failure** is the mission criterion of `[criteria]` (the defaults: max 3-D error 2 m, RMS
error 0.5 m, tilt 45 deg, no divergence or crash); the divergence-or-crash rate (tilt
beyond 80 deg, a position error beyond 50 m, a non-finite state, a crash) is shown apart.
**Every flight counts**: the tracking comparison ranks a failed flight worse than any
completed one (`all_flights` in `summary.json`): the Hodges-Lehmann median of the paired
differences b - a with its distribution-free interval, the exact sign test, the Wilcoxon
signed-rank test, and the 90 % and 95 % quantiles with paired bootstrap intervals of their
difference.  Negative b - a: b is better.  Intervals are 95 %: Wilson for a failure rate,
Newcombe's hybrid score interval (1998, method 10) for the paired difference of two rates.

**Multiplicity**: the verdicts rest on {m} tests, Holm-corrected as one family across this
whole document: for every study the McNemar test of the mission failures and the
all-flights Wilcoxon test of the RMS error (a study with no flight failing in one arm only
has no McNemar test).  A reading says "significantly" only when the adjusted p is below
0.05 *and* the interval excludes 0, "does not differ detectably" only when the interval
contains 0; otherwise it says what each measure shows.  The sign-test p-values are shown
unadjusted and decide nothing; the `*_holm` values in each `summary.json` are corrected
within that study only.  The completed-flights table is secondary and descriptive.  With
{runs} flights a failure rate of 0 has an upper bound near
{100 * 3.84 / (runs + 3.84):.1f} %: rare failures need more runs (`--runs`).

"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "robustness")
    ap.add_argument("--only", default=None, help="run only the study with this id (the document "
                    "is not written)")
    ap.add_argument("--reuse", action="store_true",
                    help="rebuild the document from the summaries in --out, flying nothing")
    args = ap.parse_args()
    IMG.mkdir(parents=True, exist_ok=True)
    sts = studies()
    summaries: dict = {}
    timing = args.out / "robustness-walls.json"  # wall times, for --reuse
    walls = json.loads(timing.read_text()) if args.reuse and timing.is_file() else {}
    total = time.perf_counter()
    for st in sts:
        argv = command(st, args.runs, args.out)
        if args.only and st["id"] != args.only:
            continue
        if not args.reuse:
            print(f"== {st['id']}: {' '.join(argv)}", flush=True)
            l0 = load()
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "octopid.cli", *argv[1:]], check=True)
            walls[st["id"]] = [time.perf_counter() - t0, f"{l0} at the start"]
            print(f"   {walls[st['id']][0]:.0f} s, {l0} at the start", flush=True)
        summaries[st["id"]] = json.loads((args.out / st["id"] / "summary.json").read_text())
        shutil.copyfile(args.out / st["id"] / "fig_paired.png", IMG / f"{st['id']}.png")
    if args.only:
        return
    elapsed = walls.get("total", [time.perf_counter() - total])[0] if args.reuse else \
        time.perf_counter() - total
    if not args.reuse:
        timing.write_text(json.dumps({**walls, "total": [elapsed, load()]}))
    fam = family(summaries)
    parts = []
    for st in sts:
        shown = [a if not a.startswith(str(args.out)) else
                 f"out/robustness/{Path(a).name}" for a in command(st, args.runs, args.out)]
        wall, l0 = walls.get(st["id"], (None, ""))
        parts.append(section(st, shown, summaries[st["id"]], fam["adjusted"][st["id"]],
                             fam["m"], wall, l0))
    text = head(args.runs, elapsed, len(sts), fam["m"])
    paras = [textwrap.fill(p, 92, break_on_hyphens=False) if i else p
             for i, p in enumerate(text.split("\n\n"))]
    DOC.write_text("\n\n".join(paras) + "\n".join(parts))
    print(f"wrote {DOC} ({elapsed:.0f} s)")


if __name__ == "__main__":
    main()
