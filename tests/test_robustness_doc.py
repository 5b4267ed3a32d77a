"""docs/robustness.py: its verdicts follow from the numbers (crafted summaries, no flights),
Holm's correction spans the whole document, and the classic arm of a real-world study gets
the preset's whole world."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

import octopid
from octopid.study.stats import holm, wilson

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "robustness.py"
_spec = importlib.util.spec_from_file_location("robustness_doc", SCRIPT)
rb = importlib.util.module_from_spec(_spec)
assert _spec.loader is not None
_spec.loader.exec_module(rb)


def tail(lo, hi, a=0.05, b=0.06):
    return {"a": a, "b": b, "a_failed": False, "b_failed": False,
            "diff": {"value": b - a, "ci": [lo, hi]}}


def summary(*, hl=(0.004, [0.002, 0.006]), wilcoxon_p=0.01, fails=(0, 0, 0), n=200,
            q90=(-0.001, 0.002), q95=(-0.001, 0.002), degenerate=None):
    """A summary.json with what the readings use; ``fails`` = (a only, b only, both)."""
    ao, bo, both = fails
    pf = {"a_only": ao, "b_only": bo, "both": both, "neither": n - ao - bo - both,
          "mcnemar_exact_p": 1.0 if not ao + bo else 0.5}
    arms = {k: {"name": k, "failure": wilson(f, n), "diverged_or_crashed": wilson(f, n)}
            for k, f in (("a", ao + both), ("b", bo + both))}
    rms = {"degenerate": degenerate, "completed_span": 1.0, "wilcoxon_p": wilcoxon_p,
           "hodges_lehmann": {"value": hl[0], "ci": hl[1], "by_failures": False},
           "sign": {"b_worse": 120, "b_better": 80, "ties": 0, "p": 0.006},
           "tails": {"q90": tail(*q90), "q95": tail(*q95)}}
    return {"flights": n, "arms": arms, "paired_failures": pf, "degenerate": None,
            "all_flights": {"rms_3d_m": rms}}


def test_interval_excluding_zero_with_a_large_adjusted_p_claims_nothing():
    text = rb.tracking_reading(summary(), p_adj=0.3, m=14)
    assert "significant" not in text
    assert "does not differ" not in text
    assert "excludes 0" in text and "disagree" in text
    assert "a tracks better" in text  # what the interval shows, b - a > 0


def test_interval_containing_zero_does_not_differ():
    text = rb.tracking_reading(summary(hl=(0.0005, [-0.001, 0.002])), p_adj=0.6, m=14)
    assert "does not differ detectably" in text
    assert "significant" not in text


def test_significant_only_when_test_and_interval_agree():
    text = rb.tracking_reading(summary(hl=(-0.004, [-0.006, -0.002])), p_adj=0.001, m=14)
    assert "differs significantly" in text and "b tracks better" in text
    # the test rejects but the interval contains 0: no verdict either way
    text = rb.tracking_reading(summary(hl=(0.0005, [-0.001, 0.002])), p_adj=0.001, m=14)
    assert "disagree" in text
    assert "differs significantly" not in text and "does not differ" not in text


def test_a_worse_tail_is_stated_and_a_tail_containing_zero_is_not():
    text = rb.tracking_reading(summary(q95=(0.01, "+failures")), p_adj=0.001, m=14)
    assert "95 % quantile of the RMS error is worse in b" in text
    assert "b's failures" in text  # the bound the failures set, named as such
    assert "90 % quantile" not in text
    text = rb.tracking_reading(summary(q90=(-0.02, -0.001)), p_adj=0.001, m=14)
    assert "90 % quantile of the RMS error is worse in a" in text


def test_the_sign_test_pointing_the_other_way_is_said():
    s = summary(hl=(-0.004, [-0.006, -0.002]))  # b better by the median, worse on 120 of 200
    assert "the other way from the median difference" in rb.tracking_reading(s, 0.001, 14)


def test_failures_of_one_arm_are_never_dropped():
    s = summary(fails=(20, 0, 0))
    text = rb.failure_reading(s, p_adj=1e-5, m=14)
    assert "a 10.0 %" in text and "b 0.0 %" in text
    assert "differ significantly: a fails more often" in text
    text = rb.failure_reading(s, p_adj=0.2, m=14)  # the interval excludes 0, the test does not
    assert "significant" not in text and "does not differ" not in text and "disagree" in text
    text = rb.failure_reading(summary(fails=(1, 2, 3)), p_adj=1.0, m=14)
    assert "do not differ detectably" in text


def test_holm_spans_every_study_of_the_document():
    s1, s2, s3 = summary(fails=(3, 0, 0)), summary(), summary(fails=(9, 1, 0))
    s1["paired_failures"]["mcnemar_exact_p"] = 0.01
    s1["all_flights"]["rms_3d_m"]["wilcoxon_p"] = 0.04
    s2["all_flights"]["rms_3d_m"]["wilcoxon_p"] = 0.03  # s2: no discordant failure, no test
    s3["paired_failures"]["mcnemar_exact_p"] = 0.001
    s3["all_flights"]["rms_3d_m"]["wilcoxon_p"] = 0.5
    fam = rb.family({"s1": s1, "s2": s2, "s3": s3})
    assert fam["m"] == 5
    adj = fam["adjusted"]
    assert adj["s2"]["failures"] is None
    # p_(i) (m - i + 1), made monotone: 0.005, 0.04, 0.09, max(0.08, 0.09), 0.5
    expected = {("s3", "failures"): 0.005, ("s1", "failures"): 0.04, ("s2", "rms"): 0.09,
                ("s1", "rms"): 0.09, ("s3", "rms"): 0.5}
    for (sid, test), p in expected.items():
        assert adj[sid][test] == pytest.approx(p)
    assert holm({"s1": 0.04})["s1"] == 0.04  # alone it would pass
    # s1's Wilcoxon passes alone (0.04) but not in the document's family (0.09)
    text = rb.reading(s1, adj["s1"], fam["m"])
    assert "RMS error differs significantly" not in text and "disagree" in text
    assert "Holm-adjusted over the 5 tests 0.09" in text


def test_degenerate_comparison_is_not_tested():
    text = rb.tracking_reading(summary(degenerate="arm a's 200 flights are identical"), 0.5, 14)
    assert text.endswith("identical") and "not tested" in text


def test_paired_rate_difference_newcombe():
    # no failure at all: phi = 0 and the interval is +- the Wilson upper bound of 0 / n
    d, lo, hi = rb.paired_rate_difference({"both": 0, "a_only": 0, "b_only": 0, "neither": 200})
    up = wilson(0, 200)["ci"][1]
    assert d == 0 and lo == pytest.approx(-up) and hi == pytest.approx(up)
    # the point lies inside, and 100 times the flights narrow the interval about tenfold
    pf = {"both": 3, "a_only": 10, "b_only": 2, "neither": 85}
    d, lo, hi = rb.paired_rate_difference(pf)
    assert d == pytest.approx(-0.08) and lo < d < hi and hi < 0
    d2, lo2, hi2 = rb.paired_rate_difference({k: 100 * v for k, v in pf.items()})
    assert d2 == pytest.approx(d) and 6 < (hi - lo) / (hi2 - lo2) < 14
    assert math.isfinite(lo2) and lo2 < d2 < hi2


def test_common_conditions_fly_the_presets_as_they_are():
    assert not any(s.startswith("ground.") for s in rb.COMMON_SET)
    assert "model.mass_kg=8.0" in rb.COMMON_SET
    ids = [st["id"] for st in rb.studies()]
    assert ids[0] == "expert-vs-classic" and "rules-off-vs-on" in ids
    assert all(f"{p}-expert-vs-classic" in ids for p in rb.REAL_WORLD)


@pytest.mark.parametrize("preset", [*rb.REAL_WORLD, "paper-tuned-ins", "paper-motors"])
def test_the_classic_arm_gets_the_presets_whole_world(preset):
    """Every section but the controllers' (gains, [controller]) and the names resolves the
    same in the preset and in paper-tuned-classic with world_sets (motors, ESC, ground,
    wind, sensors, estimator, faults)."""
    a = octopid.load_scenario(preset).model_dump()
    b = octopid.load_scenario(rb.CLASSIC, rb.world_sets(preset)).model_dump()
    skip = {"gains", "controller", "name", "description", "assumptions"}
    assert {k: v for k, v in a.items() if k not in skip} == \
        {k: v for k, v in b.items() if k not in skip}


def test_a_tied_typical_pair_is_said_as_such():
    s = summary(hl=(0.0, [0.0, 0.0]))  # most pairs failed in both arms
    s["all_flights"]["rms_3d_m"].update(n=200, sign={"b_worse": 0, "b_better": 12, "ties": 188,
                                                     "p": 0.0005})
    text = rb.tracking_reading(s, p_adj=0.004, m=14)
    assert "the typical pair ties" in text and "188 of 200 pairs tied" in text
    assert "significant" not in text and "does not differ" not in text
