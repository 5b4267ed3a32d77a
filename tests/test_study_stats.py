"""The study statistics of issue 19 on crafted tables (no flight flown): every flight
counted, Hodges-Lehmann, the sign test, tails, Holm, degenerate samples, the readings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from octopid.study import stats as sst


def test_hodges_lehmann_is_the_median_of_the_walsh_averages():
    d = np.random.default_rng(3).normal(0.2, 1.0, 41)
    hl = sst.hodges_lehmann(d)
    walsh = sorted((d[i] + d[j]) / 2 for i in range(d.size) for j in range(i, d.size))
    assert hl["value"] == pytest.approx(np.median(walsh), rel=1e-12)
    n = d.size
    k = math.floor(n * (n + 1) / 4 - stats.norm.ppf(0.975) * math.sqrt(n * (n + 1) * (2 * n + 1) / 24))
    assert hl["ci"] == pytest.approx([walsh[k - 1], walsh[len(walsh) - k]], rel=1e-12)
    # the interval inverts the signed-rank test: shifted to a bound, p is about 0.05
    for bound in hl["ci"]:
        p = stats.wilcoxon(d - bound + 1e-9 * np.sign(np.median(d) - bound)).pvalue
        assert 0.03 < p < 0.08


def test_sign_test_against_the_binomial_closed_form():
    d = np.array([1.0, 2.0, -1.0, 3.0, 0.0, 4.0, 5.0, -2.0, 6.0, 7.0])
    s = sst.sign_test(d)
    assert (s["b_worse"], s["b_better"], s["ties"]) == (7, 2, 1)
    tail = sum(math.comb(9, k) for k in range(0, 3)) / 2 ** 9
    assert s["p"] == pytest.approx(2 * tail, rel=1e-12)


def test_a_failed_flight_ranks_worse_than_any_completed_one():
    a = np.array([1.0, 2.0, 3.0, np.nan, 5.0])
    b = np.array([9.0, 1.0, np.nan, 4.0, np.nan])
    fa = np.array([False, False, False, True, False])
    fb = np.array([False, False, True, False, True])
    xa, xb, pen = sst.ranked_failures(a, fa, b, fb)
    assert pen == 9.0 + 8.0 + 1.0
    assert xa[3] == xb[2] == xb[4] == pen
    d = xb - xa
    assert np.all(np.abs(d[[2, 3, 4]]) > np.abs(d[[0, 1]]).max())
    r = sst.paired_all(a, fa, b, fb)
    assert r["n"] == 5  # no flight dropped
    assert r["failure_pairs"] == {"a_only": 1, "b_only": 2, "both": 0}
    assert r["sign"]["b_worse"] == 3 and r["sign"]["b_better"] == 2
    assert r["wilcoxon_p"] == pytest.approx(stats.wilcoxon(xa, xb).pvalue)


def test_tails_quantiles_and_their_paired_bootstrap():
    rng = np.random.default_rng(5)
    a = rng.lognormal(0.0, 0.3, 400)
    b = a * np.where(rng.random(400) < 0.15, 3.0, 1.0)  # a heavier tail in b
    t = sst.tails(a, b, seed=2)
    for q, key in ((0.90, "q90"), (0.95, "q95")):
        assert t[key]["a"] == np.quantile(a, q, method="inverted_cdf")
        assert t[key]["b"] == np.quantile(b, q, method="inverted_cdf")
        lo, hi = t[key]["diff"]["ci"]
        assert 0 < lo < t[key]["diff"]["value"] < hi
    assert sst.tails(a, b, seed=2) == t  # reproducible
    # more than 5 % of b failed: b's 95 % quantile is a failure
    bf = b.copy()
    bf[:40] = np.inf
    t2 = sst.tails(a, bf, seed=2)
    assert t2["q95"]["b"] is None and t2["q95"]["b_failed"]
    assert t2["q95"]["diff"]["ci"][0] == "+failures"


def test_holm_against_the_step_down_closed_form():
    p = {"x": 0.01, "y": 0.04, "z": 0.03, "w": None, "v": 0.5}
    h = sst.holm(p)
    assert h["x"] == pytest.approx(0.04)
    assert h["z"] == pytest.approx(0.09)
    assert h["y"] == pytest.approx(0.09)  # 2 * 0.04 = 0.08, made monotone
    assert h["v"] == pytest.approx(0.5)
    assert h["w"] is None


def test_identical_arms_and_equal_differences_are_degenerate():
    x = np.full(50, 0.3)
    r = sst.paired(x, x)
    assert r["wilcoxon_p"] is None and r["diff_median"]["ci"] == [None, None]
    assert "identical" in r["degenerate"]
    y = np.linspace(0, 1, 50)
    r = sst.paired(y, y + 0.1)
    assert "all equal" in r["degenerate"] and r["wilcoxon_p"] is None
    assert sst.degenerate(y, y ** 2) is None
    f = np.zeros(50, dtype=bool)
    r = sst.paired_all(x, f, x, f)
    assert r["degenerate"] and r["wilcoxon_p"] is None and r["sign"]["p"] is None
    assert r["hodges_lehmann"]["ci"] == [None, None]
    assert r["tails"]["q95"]["diff"]["ci"] == [None, None]
    assert "not tested" in sst.reading("rms_3d_m", [None, None], None,
                                       degenerate_reason=r["degenerate"])


def test_an_arm_that_always_fails_is_not_degenerate():
    """Every flight of b fails, a's vary: not "identical flights" but the strongest
    evidence a sign test can give, 12 of 12 (p = 2^-11); found with octopid compare
    paper-tuned-px4 paper-motors, which said "arm b's 12 flights are identical"."""
    a = np.linspace(0.01, 0.02, 12)
    ok, bad = np.zeros(12, dtype=bool), np.ones(12, dtype=bool)
    r = sst.paired_all(a, ok, np.full(12, np.nan), bad)
    assert r["degenerate"] is None
    assert r["sign"]["b_worse"] == 12 and r["sign"]["p"] == pytest.approx(2.0 ** -11)
    assert r["wilcoxon_p"] is not None
    # both arms failing every flight: nothing to test
    r = sst.paired_all(np.full(12, np.nan), bad, np.full(12, np.nan), bad)
    assert "all equal" in r["degenerate"]

def test_readings_follow_their_intervals():
    # the wind case: the median interval excludes 0, the Wilcoxon p is large
    s = sst.reading("rms_3d_m", [0.057, 0.079], 0.22)
    assert "differs significantly" not in s and "does not differ" not in s
    assert "higher (worse) in b" in s and "disagree" in s
    # both agree
    s = sst.reading("rms_3d_m", [0.057, 0.079], 1e-6)
    assert s.startswith("rms_3d_m differs significantly: higher (worse) in b")
    s = sst.reading("rms_3d_m", [-0.079, -0.057], 1e-6)
    assert "differs significantly: lower (better) in b" in s
    # the interval contains 0 and the test does not reject
    s = sst.reading("rms_3d_m", [-0.01, 0.02], 0.4)
    assert "does not differ" in s
    # the test rejects, the interval contains 0: never "does not differ"
    s = sst.reading("rms_3d_m", [-0.01, 0.02], 0.001)
    assert "does not differ" not in s and "significantly" not in s
    # a tail worse in one arm is said even when the typical flight does not differ
    tail = {"q90": {"diff": {"ci": [-0.1, 0.3]}}, "q95": {"diff": {"ci": [0.8, 2.1]}}}
    s = sst.reading("rms_3d_m", [-0.01, 0.02], 0.4, tail=tail)
    assert "does not differ" in s and "95 % quantile is worse in b" in s and "90 %" not in s
    tail = {"q95": {"diff": {"ci": ["-failures", -0.5]}}}
    assert "95 % quantile is worse in a" in sst.reading("m", [-1.0, 1.0], 0.9, tail=tail)


def test_paired_keeps_its_keys_and_crafted_wind_table_reads_right():
    """A table like the wind section's: b is worse on most flights by a little, better on a
    few by a lot (the Wilcoxon p is large), the median difference's interval excludes 0."""
    rng = np.random.default_rng(0)
    a = rng.lognormal(0.0, 0.2, 193)
    small = rng.uniform(0.05, 0.1, 193)
    big = rng.uniform(0.4, 0.9, 193)
    better = np.zeros(193, dtype=bool)
    better[rng.choice(193, 61, replace=False)] = True
    b = np.where(better, a - big * 0.5, a + small)
    r = sst.paired(a, b, seed=1)
    for key in ("n", "a_mean", "b_mean", "diff_mean", "diff_median", "wilcoxon_statistic",
                "wilcoxon_p"):
        assert key in r
    allf = sst.paired_all(a, np.zeros(193, bool), b, np.zeros(193, bool), seed=1)
    lo, hi = r["diff_median"]["ci"]
    assert lo > 0  # the typical flight is worse in b
    assert allf["sign"]["p"] < 1e-4 and allf["wilcoxon_p"] > 0.05
    s = sst.reading("rms_3d_m", [lo, hi], allf["wilcoxon_p"])
    assert "disagree" in s and "significantly" not in s


# --------------------------------------------------------------------------------------------
# A comparison's summary from crafted arm tables (planned, not flown)
# --------------------------------------------------------------------------------------------

SHORT = ("timing.duration_s=4",)


def _plan(b_own=("gains.x.force_rule=rule5",), runs=60, vary=()):
    from octopid.study import engine

    spec = engine.StudySpec(arms={"a": ("paper-tuned", ()), "b": ("paper-tuned", b_own)},
                            runs=runs, vary=vary, overrides=SHORT, seed=4)
    return engine.make_plan(spec)


def _arm(plan, metric_values, failed=None):
    import pandas as pd

    from octopid.kernel import inflight

    n = plan.runs
    failed = np.zeros(n, bool) if failed is None else failed
    cols = {"flight": np.arange(n), "seed": plan.seeds,
            "status": np.where(failed, "diverged", "ok"), "status_code": failed.astype(int),
            "t_end_s": np.full(n, 4.0), "steps": np.full(n, 4000)}
    for m in inflight.METRIC_NAMES:
        cols[m] = np.where(failed, np.nan, np.asarray(metric_values, dtype=float))
    return pd.DataFrame(cols)


def test_identical_scenarios_are_refused_before_flying():
    from octopid.study import engine

    with pytest.raises(engine.StudyError, match=r"^compare: a = paper-tuned and b = paper-tuned "
                                                r"resolve to the same scenario"):
        _plan(b_own=())
    # an override that sets the value the scenario already has is the same scenario too
    with pytest.raises(engine.StudyError, match="resolve to the same scenario"):
        _plan(b_own=("timing.duration_s=4",))


def test_arms_are_named_by_what_differs_and_study_json_records_them():
    from octopid.study import engine
    from octopid.study.page import arm_names

    plan = _plan()
    assert arm_names(plan) == ("paper-tuned", "paper-tuned [b: gains.x.force_rule=rule5]")
    doc = engine.study_document(plan)
    assert doc["set"] == list(SHORT) and doc["set_a"] == []
    assert doc["set_b"] == ["gains.x.force_rule=rule5"]
    assert doc["arms"]["b"]["title"] == "paper-tuned [b: gains.x.force_rule=rule5]"
    assert doc["arms"]["a"]["identity"] != doc["arms"]["b"]["identity"]
    assert doc["arms"]["b"]["scenario"]["gains"]["x"]["force_rule"] == "rule5"
    assert {"vary", "sampler", "seed", "octopid"} <= set(doc)


def test_a_degenerate_comparison_says_so_and_prints_no_p_value(capsys):
    from rich.console import Console

    from octopid.study import compare as cp

    plan = _plan()
    a = _arm(plan, np.full(plan.runs, 0.2))
    b = _arm(plan, np.full(plan.runs, 0.1))
    s = cp.summarize(plan, cp.merge(plan, a, b))
    assert "identical" in s["degenerate"] and "--vary" in s["degenerate"]
    m = s["metrics"]["rms_3d_m"]
    assert m["wilcoxon_p"] is None and m["diff_median"]["ci"] == [None, None]
    assert s["all_flights"]["rms_3d_m"]["wilcoxon_p"] is None
    console = Console(width=200, record=True)
    cp.render(s, console)
    text = console.export_text()
    assert s["degenerate"] in text and "e-" not in text  # no p-value printed
    lines = [ln for ln in text.splitlines() if "nothing to test" in ln]
    assert len(lines) == 1


def test_compare_counts_every_flight_adjusts_and_reads():
    from rich.console import Console

    from octopid.study import compare as cp

    plan = _plan(runs=200)
    rng = np.random.default_rng(1)
    xa = rng.lognormal(-2.0, 0.3, plan.runs)  # every completed flight within the criterion
    xb = xa + rng.uniform(0.01, 0.02, plan.runs)  # b a little worse on every flight
    fb = np.zeros(plan.runs, bool)
    fb[:40] = True  # and b fails 20 % of its flights (a none)
    s = cp.summarize(plan, cp.merge(plan, _arm(plan, xa), _arm(plan, xb, fb)))
    al = s["all_flights"]["rms_3d_m"]
    assert al["n"] == 200 and s["metrics"]["rms_3d_m"]["n"] == 160
    assert al["sign"]["b_worse"] == 200
    assert al["tails"]["q95"]["b_failed"] and al["tails"]["q95"]["diff"]["ci"][0] == "+failures"
    ps = [al["wilcoxon_p"] for al in s["all_flights"].values()] + [
        s["paired_failures"]["mcnemar_exact_p"]]
    assert al["wilcoxon_p_holm"] == pytest.approx(sst.holm(dict(enumerate(ps)))[0])
    assert al["wilcoxon_p_holm"] >= al["wilcoxon_p"]
    assert al["reading"].startswith("rms_3d_m differs significantly: higher (worse) in b")
    assert "95 % quantile is worse in b" in al["reading"]
    console = Console(width=200, record=True)
    cp.render(s, console)
    text = console.export_text()
    assert "Holm" in text and "secondary: the flights both arms completed" in text
    assert "paper-tuned [b: gains.x.force_rule=rule5]" in text


def test_cli_compare_of_one_scenario_is_one_line_and_exit_2(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, PYTHONPATH=src)
    p = subprocess.run([sys.executable, "-m", "octopid.cli", "compare", "paper-tuned-wind",
                        "paper-tuned-wind", "--runs", "50", "--set-b", "seed=0",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=300)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "octopid: error: compare: a = paper-tuned-wind and b = paper-tuned-wind [b: seed=0] "
        "resolve to the same scenario")
    assert not (tmp_path / "o").exists()  # refused before any flight


# --------------------------------------------------------------------------------------------
# The mission criterion ([criteria])
# --------------------------------------------------------------------------------------------


def test_criteria_section_defaults_and_overrides():
    import octopid
    from octopid.scenario.sections.criteria import CriteriaSpec

    c = octopid.load_scenario("paper-tuned").criteria
    assert (c.max_error_m, c.rms_error_m, c.max_tilt_deg) == (2.0, 0.5, 45.0)
    assert "corridor" in CriteriaSpec.__doc__  # the reason is stated
    c = octopid.load_scenario("paper-tuned", ["criteria.max_error_m=3"]).criteria
    assert c.max_error_m == 3.0
    with pytest.raises(ValueError):
        octopid.load_scenario("paper-tuned", ["criteria.rms_error_m=-1"])


def test_judge_names_the_first_limit_a_flight_exceeded():
    import pandas as pd

    from octopid.study.criteria import DEFAULTS, judge

    df = pd.DataFrame({"status": ["ok", "diverged", "ok", "ok", "ok", "crashed"],
                       "max_3d_m": [1.0, np.nan, 2.5, 1.9, 1.0, 0.1],
                       "rms_3d_m": [0.2, np.nan, 0.9, 0.6, 0.1, 0.1],
                       "max_tilt_deg": [10.0, 85.0, 10.0, 10.0, 50.0, 1.0]})
    j = judge(df, DEFAULTS)
    assert list(j["mission"]) == ["pass", "fail", "fail", "fail", "fail", "fail"]
    assert list(j["mission_limit"]) == ["", "diverged", "max_error_m", "rms_error_m",
                                        "max_tilt_deg", "diverged"]
    assert "mission" not in df  # a copy


def test_compare_failures_are_mission_failures_judged_by_one_criterion():
    from octopid.study import compare as cp
    from octopid.study import engine
    from octopid.study.criteria import criterion

    plan = _plan(runs=40)
    x = np.full(plan.runs, 0.2)
    x[::2] = 0.3
    xb = x.copy()
    xb[:10] = 0.8  # beyond rms_error_m = 0.5 in b: failed missions, though completed
    s = cp.summarize(plan, cp.merge(plan, _arm(plan, x), _arm(plan, xb)))
    assert s["arms"]["b"]["failure"]["k"] == 10 and s["arms"]["a"]["failure"]["k"] == 0
    assert s["arms"]["b"]["diverged_or_crashed"]["k"] == 0
    assert s["arms"]["b"]["mission"]["limits"]["rms_error_m"] == 10
    assert s["arms"]["b"]["mission"]["criterion"] == {"max_error_m": 2.0, "rms_error_m": 0.5,
                                                      "max_tilt_deg": 45.0}
    assert s["paired_failures"]["b_only"] == 10
    assert s["metrics"]["rms_3d_m"]["n"] == 40  # the secondary table: completed flights
    other = engine.make_plan(engine.StudySpec(
        arms={"a": ("paper-tuned", ()), "b": ("paper-tuned", ("criteria.max_error_m=3",
                                                              "gains.x.force_rule=rule5"))},
        runs=4, overrides=SHORT))
    with pytest.raises(engine.StudyError, match="expected one mission criterion"):
        criterion(other)


def test_montecarlo_summary_has_the_mission():
    from octopid.study import engine
    from octopid.study import montecarlo as mc
    from octopid.study.criteria import DEFAULTS, judge

    plan = engine.make_plan(engine.StudySpec(arms={"run": "paper-tuned"}, runs=20,
                                             overrides=SHORT))
    x = np.linspace(0.1, 0.7, plan.runs)
    s = mc.summarize(plan, judge(_arm(plan, x), DEFAULTS))
    assert s["mission"]["failure"]["k"] == int((x > 0.5).sum())
    assert s["failure"]["k"] == 0  # kept: diverged or crashed
    assert "mission failure probability" in mc.mission_line(s["mission"])


_SCIPY = tuple(int(v) for v in __import__("scipy").__version__.split(".")[:2])


@pytest.mark.skipif(_SCIPY < (1, 17), reason="written from scipy 1.17's bootstrap (older "
                    "versions take the interval with numpy's percentile)")
@pytest.mark.parametrize("n, seed, ties", [(2, 0, False), (3, 7, False), (17, 1, True),
                                           (64, 5, False), (257, 11, True)])
def test_the_percentile_bootstrap_is_scipys_bit_for_bit(n, seed, ties):
    x = np.random.default_rng(seed).lognormal(0.0, 0.7, n)
    if ties:
        x = np.round(x, 1)  # many equal values: the quantiles fall on ties
    for statistic in (sst._four, sst._two):
        lo, hi = sst.percentile_bootstrap(x, statistic, sst._rng(seed), 1000, 100, sst.CONFIDENCE)
        ref = stats.bootstrap((x,), statistic, vectorized=True, method="percentile",
                              n_resamples=1000, batch=100, confidence_level=sst.CONFIDENCE,
                              rng=sst._rng(seed)).confidence_interval
        assert lo.tobytes() == np.asarray(ref.low).tobytes()
        assert hi.tobytes() == np.asarray(ref.high).tobytes()
        assert np.all(lo <= hi)


@pytest.mark.parametrize("k, n", [(0, 1), (1, 1), (0, 8), (3, 8), (8, 8), (1, 1000),
                                  (517, 1000), (999, 1000)])
def test_the_wilson_interval_is_scipys_bit_for_bit(k, n):
    w = sst.wilson(k, n)
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=sst.CONFIDENCE, method="wilson")
    assert w["ci"] == [float(ref.low), float(ref.high)]
    assert w["ci"][0] <= k / n <= w["ci"][1]
