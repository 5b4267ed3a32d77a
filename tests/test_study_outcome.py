"""A Monte Carlo study whose flights are all identical says so in one line (issue 19), and
the study figures and pages show the mission outcome by the ``[criteria]`` (which limit
failed), labelled by the arms.  Crafted per-flight tables: no flight is flown."""

from __future__ import annotations

import numpy as np

from octopid.kernel import inflight

SHORT = ("timing.duration_s=4",)


def _mc_plan(runs=40, vary=()):
    from octopid.study import engine, sampling

    return engine.make_plan(engine.StudySpec(
        arms={"run": ("paper-tuned", ())}, runs=runs,
        vary=tuple(sampling.parse_vary(v) for v in vary), overrides=SHORT, seed=3))


def _table(plan, rms, status=None, tilt=None):
    import pandas as pd

    n = plan.runs
    status = np.full(n, "ok", dtype=object) if status is None else np.asarray(status, object)
    bad = status != "ok"
    cols = {"flight": np.arange(n), "seed": plan.seeds}
    for k in plan.keys:
        cols[k] = [plan.overrides(i)[k] for i in range(n)]
    cols |= {"status": status, "status_code": bad.astype(int), "t_end_s": np.full(n, 4.0),
             "steps": np.full(n, 4000)}
    for m in inflight.METRIC_NAMES:
        cols[m] = np.where(bad, np.nan, 0.5)
    cols["rms_3d_m"] = np.where(bad, np.nan, np.asarray(rms, float))
    cols["max_3d_m"] = cols["rms_3d_m"] * 2.0
    if tilt is not None:
        cols["max_tilt_deg"] = np.where(bad, np.nan, np.asarray(tilt, float))
    return pd.DataFrame(cols)


def test_identical_flights_are_said_in_one_line():
    from octopid.study import stats

    assert stats.identical_flights(["ok"] * 3, [np.full(3, 0.1), np.full(3, np.nan)])
    assert stats.identical_flights(["ok"] * 3, [np.array([0.1, 0.1, 0.2])]) is None
    assert stats.identical_flights(["ok", "diverged", "ok"], [np.full(3, 0.1)]) is None
    assert stats.identical_flights(["ok"], [np.full(1, 0.1)]) is None  # one flight: nothing to say


def test_a_degenerate_montecarlo_says_so_and_suggests_what_to_vary():
    from rich.console import Console

    from octopid.study import montecarlo as mc

    plan = _mc_plan()
    s = mc.summarize(plan, _table(plan, np.full(plan.runs, 0.05)))
    assert s["degenerate"].startswith(f"the {plan.runs} flights are identical")
    assert "--vary" in s["degenerate"]
    console = Console(width=200, record=True)
    mc.render(s, console)
    text = console.export_text()
    assert [ln for ln in text.splitlines() if "identical" in ln] == [s["degenerate"]]
    assert "95 %" not in text.splitlines()[1]  # no table of one flight's values
    # flights that differ: no such line, the table is printed
    rms = np.linspace(0.04, 0.06, plan.runs)
    s = mc.summarize(plan, _table(plan, rms))
    assert s["degenerate"] is None
    console = Console(width=200, record=True)
    mc.render(s, console)
    assert "rms_3d_m" in console.export_text()


def test_figures_and_pages_count_mission_failures_by_limit(tmp_path):
    from octopid.study import criteria, page
    from octopid.study import figures as fg
    from octopid.study import montecarlo as mc

    plan = _mc_plan(runs=30, vary=("airframe.mass_kg=uniform(7.6, 10)",
                                   "airframe.arm_length_m=uniform(0.6, 0.7)"))
    crit = criteria.criterion(plan)
    status = np.full(plan.runs, "ok", dtype=object)
    status[:2] = "diverged"
    rms = np.full(plan.runs, 0.01)
    tilt = np.full(plan.runs, 5.0)
    tilt[2:7] = crit["max_tilt_deg"] + 1.0  # five completed flights beyond the tilt limit
    df = criteria.judge(_table(plan, rms, status, tilt), crit)
    fl = fg.failed(df)
    assert fl.sum() == 7 and fl[:7].all()  # a mission failure, not only a divergence
    assert fg.completed(df).sum() == plan.runs - 2
    text = fg.failure_counts(df)
    assert text == f"7 of {plan.runs} flights failed their mission (diverged 2, max_tilt_deg 5)"
    # an unjudged table: the status decides
    assert fg.failed(df.drop(columns=["mission", "mission_limit"])).sum() == 2
    bd = fg.binned(df, plan.keys[0], "rms_3d_m", False)
    assert int(np.nansum(bd.rate * bd.flights)) == 7
    grid = fg.failure_grid(df, plan.keys[0], plan.keys[1])
    assert int(np.nansum(grid.rate * grid.flights)) == 7
    # the page: a table of the failures by limit, under the arm's label
    summary = mc.summarize(plan, df)
    html = page.montecarlo_page(plan, df, summary, tmp_path / "study.html",
                                headline=mc.HEADLINE, labels=mc.METRIC_LABELS).read_text()
    assert "Mission failures by limit" in html and "Mission failure rate against" in html
    assert text in html



def test_compare_keeps_the_per_axis_rule_shares_out_of_its_holm_family():
    from octopid.metrics.catalogue import PER_AXIS_RULE_SHARES
    from octopid.study import compare as cp
    from octopid.study import engine
    from octopid.study.stats import holm

    plan = engine.make_plan(engine.StudySpec(
        arms={"a": ("paper-tuned", ()), "b": ("paper-tuned", ("gains.x.force_rule=rule5",))},
        runs=40, overrides=SHORT, seed=4))
    rng = np.random.default_rng(2)
    xa = rng.lognormal(-3.0, 0.3, plan.runs)
    a, b = _table(plan, xa), _table(plan, xa + rng.uniform(0.001, 0.002, plan.runs))
    b["rule5_share_x"] = rng.uniform(0.9, 1.0, plan.runs)  # b's x axis: rule 5 throughout
    a["rule5_share_x"] = rng.uniform(0.0, 0.1, plan.runs)
    s = cp.summarize(plan, cp.merge(plan, a, b))
    m = s["metrics"]
    assert m["rule5_share_x"]["wilcoxon_p"] < 1e-6 and m["rule5_share_x"]["wilcoxon_p_holm"] is None
    family = {k: d["wilcoxon_p"] for k, d in m.items()
              if k not in PER_AXIS_RULE_SHARES and not (k.startswith("rule") and
                                                        d["a_mean"] == d["b_mean"])}
    assert m["rms_3d_m"]["wilcoxon_p_holm"] == holm(family)["rms_3d_m"]


def test_long_arm_names_fit_an_axis():
    from octopid.study.figures import AXIS_NAME_MAX, axis_name

    assert axis_name("paper-tuned-wind [b: controller.kind=se3]") == (
        "paper-tuned-wind [b: controller.kind=se3]")
    long = "paper-tuned-classic [b: " + ", ".join(f"airframe.k{i}=0.05" for i in range(12)) + "]"
    assert axis_name(long) == "paper-tuned-classic [b: 12 overrides]"
    assert len(axis_name("x" * 200)) == AXIS_NAME_MAX
