"""The generated readings of docs/controllers.md's fair table (docs/fair_table.py): each
sentence says only what its adjusted test and its interval agree on."""

from __future__ import annotations

import importlib.util
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "fair_table.py"
spec = importlib.util.spec_from_file_location("fair_table", DOC)
fair_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fair_table)


def summary(a_only=0, b_only=0, fa=0.0, fb=0.0, hl=0.01, ci=(0.005, 0.02), by_failures=False,
            q90_ci=(None, None), a_failed=False, b_failed=False, degenerate=None):
    return {"paired_failures": {"a_only": a_only, "b_only": b_only, "both": 5,
                                "neither": 100 - a_only - b_only - 5},
            "arms": {"a": {"failure": {"p": fa}}, "b": {"failure": {"p": fb}}},
            "all_flights": {"rms_3d_m": {
                "degenerate": degenerate,
                "hodges_lehmann": {"value": hl, "ci": list(ci), "by_failures": by_failures},
                "tails": {"q90": {"diff": {"ci": list(q90_ci)}, "a_failed": a_failed,
                                  "b_failed": b_failed}}}}}


def test_significant_only_when_test_and_interval_agree():
    s = summary(a_only=30, b_only=2, fa=0.2, fb=0.05)
    text = fair_table.verdict("A", "B", s, p_fail=1e-6, p_rms=1e-4)
    assert "A fails its mission significantly more often" in text
    # b - a > 0: a has the smaller error
    assert "A has the smaller RMS error" in text and "10.0 mm [5.0, 20.0]" in text
    # the interval excludes 0 but the adjusted test does not reject: no "significant", no
    # "does not differ"
    text = fair_table.verdict("A", "B", summary(), p_fail=0.3, p_rms=0.2)
    assert "the failure rates do not differ detectably" in text
    assert "disagree, no reading" in text and "does not differ (" not in text


def test_an_interval_with_zero_does_not_differ_and_tails_are_said():
    s = summary(hl=0.001, ci=(-0.002, 0.004), q90_ci=(0.01, 0.05))
    text = fair_table.verdict("A", "B", s, p_fail=None, p_rms=0.5)
    assert "typical RMS error does not differ" in text
    assert "the 90 % quantile is worse for B" in text
    s = summary(hl=-5.0, ci=(-6.0, -4.0), by_failures=True, b_failed=True)
    text = fair_table.verdict("A", "B", s, p_fail=0.01, p_rms=0.01)
    assert "by failures" in text and "90 % quantile of B is a failed flight" in text
