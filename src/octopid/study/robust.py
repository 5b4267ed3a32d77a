"""Robust tuning (``octopid tune --robust``): gains judged on a distribution of flights.

Every candidate gain set is flown on the same N sampled *training flights* (common random
numbers: the ``--vary`` syntax and sampler of ``octopid montecarlo``, one seed per flight
for its turbulence and noise), all candidates of a generation in one call of the batch
kernel (:func:`octopid.kernel.batch.run_batch`, the kernel of every study, on the numba
threads), and judged by the scenario's mission criterion (``[criteria]``, as every study:
:func:`.criteria.judge`).

Objective (lower is better; dimensionless)
------------------------------------------
Per training flight ``i`` a score ``s_i`` in units of the criterion's RMS limit ``L``
(``rms_error_m``):

* mission passed: ``s_i = rms_i / L`` (<= 1), ``rms_i`` the RMS 3-D error after the
  warm-up;
* mission failed, the flight flown to its end: ``s_i = min(max(rms_i / L, 1), 10)``;
* diverged or crashed at ``t_end``: ``s_i = 10 + 10 (1 - t_end / T)``, ``T`` the flight's
  duration (an earlier end is worse);

then ::

    J = F + CVaR_0.9(s)

``F`` the share of the N flights that fail their mission, ``CVaR_0.9(s)`` the mean of the
``ceil(0.1 N)`` largest scores (the expected score of the worst 10 % of flights, Rockafellar
& Uryasev 2000, in its discrete form).  A practitioner's order: first how often the mission
fails, then how bad the worst flights are; every flight counts, a failed one ranks worse
than any that passes.  With every flight passing, ``J`` is the tail RMS error in units of
``L``; it grows through 1 as flights fail and through 10 as they diverge, so the search has
a slope from any start.  A candidate whose gains the scenario rejects scores ``J = 21``.

Optimiser
---------
CMA-ES (``cma``, Hansen) by default, scipy's differential evolution as an option; both
search the unit cube of the space (:mod:`.tune_spaces`) from the base's own gains, with a
fixed budget of evaluations (one evaluation: one candidate on all N flights), so every
controller gets the same budget.  Deterministic for a seed: the flights, the sample and the
optimiser's draws depend on the seeds only, never on the threads.

Resume: every evaluation is one line of ``evaluations.jsonl`` (the candidate's unit-cube
point, exactly, and its terms); a resumed run replays the optimiser, which asks the same
points, and takes their results from the log instead of flying them.

Imports the study's engine (plan, flights), criteria and sampling, the spaces, the kernel's
batch and numpy; ``cma``, scipy and pandas lazily.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..kernel.batch import run_batch
from ..metrics.catalogue import STUDY_METRICS
from .criteria import criterion, judge
from .engine import STATUS_NAMES, StudyError, StudySpec, compile_flight, make_plan
from .tune_spaces import RobustSpace, robust_space

__all__ = ["RobustSpec", "Trainer", "TuneRun", "OPTIMIZERS", "J_INVALID", "flight_scores",
           "objective_terms", "tune_robust", "round_overrides"]

OPTIMIZERS = ("cma", "de")
#: the objective of a candidate the scenario rejects (worse than every flight diverging at 0)
J_INVALID = 21.0
#: CVaR level: the mean of the worst (1 - ALPHA) share of the flights
ALPHA = 0.9
#: the flights.parquet column of the RMS 3-D error after the warm-up (the catalogue's first)
RMS = STUDY_METRICS[0].key


@dataclass(frozen=True)
class RobustSpec:
    """What a robust tuning is (everything its result depends on)."""

    base: str
    space: str
    vary: tuple = ()  # ((key, Dist), ...)
    overrides: tuple = ()  # --set of the training flights ("KEY=VALUE")
    runs: int = 20  # training flights
    budget: int = 480  # evaluations (candidates x all training flights)
    popsize: int = 12
    optimizer: str = "cma"
    seed: int = 0
    sampler: str = "random"
    bounds: tuple = ()  # ((name, lo, hi), ...)
    warmup_s: float | None = None
    sigma0: float = 0.2  # CMA-ES initial step, in units of each parameter's log10 range

    def document(self) -> dict:
        return {"base": self.base, "space": self.space,
                "vary": [[k, d.text] for k, d in self.vary],
                "set": [str(o) for o in self.overrides], "runs": self.runs,
                "budget": self.budget, "popsize": self.popsize, "optimizer": self.optimizer,
                "seed": self.seed, "sampler": self.sampler,
                "bounds": [list(b) for b in self.bounds], "warmup_s": self.warmup_s,
                "sigma0": self.sigma0}


def flight_scores(passed, flown, rms, t_end, duration_s: float, rms_limit: float) -> np.ndarray:
    """The per-flight scores ``s_i`` of the module docstring.

    Parameters
    ----------
    passed, flown : (N,) bool
        Mission passed; flight ended without divergence or crash (``status == "ok"``).
    rms, t_end : (N,) float
        RMS 3-D error after the warm-up (m) and the time of the last step (s).
    """
    rms_u = np.asarray(rms, dtype=float) / rms_limit
    rms_u = np.where(np.isfinite(rms_u), rms_u, 10.0)
    s = np.where(passed, rms_u, np.clip(rms_u, 1.0, 10.0))
    early = 10.0 + 10.0 * (1.0 - np.clip(np.asarray(t_end, dtype=float) / duration_s, 0.0, 1.0))
    return np.where(flown, s, early)


def cvar(s: np.ndarray, alpha: float = ALPHA) -> float:
    """The mean of the ``ceil((1 - alpha) N)`` largest of ``s``."""
    k = max(1, math.ceil((1.0 - alpha) * len(s) - 1e-9))
    return float(np.mean(np.sort(np.asarray(s, dtype=float))[-k:]))


def objective_terms(df, crit: dict, duration_s: float) -> dict:
    """``J`` and its terms from a judged per-flight table (``flights.parquet`` columns)."""
    passed = (df["mission"] == "pass").to_numpy()
    flown = (df["status"] == "ok").to_numpy()
    s = flight_scores(passed, flown, df[RMS].to_numpy(dtype=float),
                      df["t_end_s"].to_numpy(dtype=float), duration_s, float(crit["rms_error_m"]))
    fail = float(np.mean(~passed))
    tail = cvar(s)
    rms = np.where(flown, df[RMS].to_numpy(dtype=float), np.inf)
    return {"J": fail + tail, "failure_rate": fail, "cvar90_score": tail,
            "median_rms_m": float(np.median(rms)), "failed": int(np.sum(~passed)),
            "diverged": int(np.sum(~flown))}


def _round(v):
    if isinstance(v, float) and math.isfinite(v) and v != 0.0:
        return float(f"{v:.4g}")
    if isinstance(v, list):
        return [_round(u) for u in v]
    if isinstance(v, dict):
        return {k: _round(u) for k, u in v.items()}
    return v


def round_overrides(ov: dict) -> dict:
    """Every number of a candidate's overrides to 4 significant digits (what a preset file
    carries; the shipped result is the rounded one, re-flown)."""
    return {k: _round(v) for k, v in ov.items()}


def _key(u: np.ndarray) -> str:
    return np.asarray(u, dtype=np.float64).tobytes().hex()


@dataclass
class TuneRun:
    """The outcome of :func:`tune_robust`."""

    spec: RobustSpec
    space: RobustSpace
    best_u: np.ndarray
    best: dict  # terms of the best candidate (unrounded)
    final: dict  # terms of the rounded best, re-flown (what the preset flies)
    overrides: dict  # the rounded best's overrides (the preset's gains)
    table: object  # DataFrame: the rounded best's training flights, judged
    evaluations: int
    flown: int  # evaluations flown in this process (the others came from the log)
    wall_s: float
    fly_s: float  # time inside the batch kernel
    vehicle_steps: int  # control steps flown in this process
    history: list = field(default_factory=list)  # per generation: best-so-far and median J
    stopped: str = "budget"


class Trainer:
    """The training flights of a robust tuning, compiled once, and the evaluation of
    candidates on them.

    Raises
    ------
    StudyError, SpaceError, ScenarioError
        Before any flight: a bad key, distribution, bound or space; a varied key that is a
        searched gain; every training flight infeasible (the rotors cannot lift it).
    """

    def __init__(self, spec: RobustSpec, threads: int | None = None):
        if spec.optimizer not in OPTIMIZERS:
            raise StudyError(f"--optimizer {spec.optimizer}: expected one of "
                             f"{', '.join(OPTIMIZERS)}")
        for name, value, lo in (("--runs", spec.runs, 2), ("--budget", spec.budget, 1),
                                ("--popsize", spec.popsize, 2)):
            if isinstance(value, bool) or int(value) < lo:
                raise StudyError(f"{name} {value}: expected an integer >= {lo}")
        if int(spec.budget) < int(spec.popsize):
            raise StudyError(f"--budget {spec.budget}: expected at least one generation of "
                             f"--popsize {spec.popsize} evaluations")
        self.spec = spec
        self.space = robust_space(spec.space, spec.base, spec.bounds)
        probe = self.space.overrides(self.space.start())
        clash = sorted(k for k, _ in spec.vary
                       if any(k == o or k.startswith(o + ".") or o.startswith(k + ".")
                              for o in probe))
        if clash:
            raise StudyError(f"--vary {clash[0]}: the key is a gain the {spec.space} space "
                             "searches; expected a condition of the flight (mass, wind, "
                             "offset, motor lag, seed ...)")
        self.plan = make_plan(StudySpec(arms={"train": spec.base}, runs=int(spec.runs),
                                        vary=tuple(spec.vary), overrides=tuple(spec.overrides),
                                        seed=int(spec.seed), sampler=spec.sampler,
                                        warmup_s=spec.warmup_s))
        self.arm = self.plan.arms["train"]
        self.criterion = criterion(self.plan)
        self.duration_s = float(self.arm.duration_s)
        self.threads = threads
        self.flight_ov = [self.plan.overrides(i) for i in range(self.plan.runs)]
        self.base = [compile_flight(self.arm.raw, self.arm.source, ov) for ov in self.flight_ov]
        self.hover = np.array([c.meta["hover_speed_rad_s"] for c in self.base])
        heavy = [i for i, c in enumerate(self.base)
                 if not c.meta["thrust_max_N"] > c.meta["weight_N"]]
        if len(heavy) == len(self.base):
            c = self.base[0]
            shown = ", ".join(f"{k} = {v:g}" for k, v in self.plan.flight_values(0).items())
            raise StudyError(
                f"--vary: every training flight is infeasible: the rotors lift at most "
                f"{c.meta['thrust_max_N']:.1f} N, flight 0 ({shown or 'as the base'}) weighs "
                f"{c.meta['weight_N']:.1f} N; expected conditions the vehicle can fly")
        self.infeasible = len(heavy)
        self.steps = 0
        self.fly_s = 0.0

    # ------------------------------------------------------------------ flights
    def _bundles(self, ov: dict) -> list:
        """The training flights' bundles with the candidate overrides ``ov``.

        The candidate is compiled once (on flight 0's conditions); a bundle field it changes
        is put into every flight whose own value of that field is flight 0's (the flights
        do not vary it); a flight that does vary such a field is compiled whole.  Both give
        the bundle a full compile gives (tests/test_tune_robust.py)."""
        c0 = compile_flight(self.arm.raw, self.arm.source, {**self.flight_ov[0], **ov})
        b0 = self.base[0].bundle
        changed = [f for f in b0._fields
                   if not np.array_equal(getattr(b0, f), getattr(c0.bundle, f))]
        out = [c0.bundle]
        for i in range(1, len(self.base)):
            bi = self.base[i].bundle
            if all(np.array_equal(getattr(bi, f), getattr(b0, f)) for f in changed):
                out.append(bi._replace(**{f: getattr(c0.bundle, f) for f in changed}))
            else:
                out.append(compile_flight(self.arm.raw, self.arm.source,
                                          {**self.flight_ov[i], **ov}).bundle)
        return out

    def fly(self, candidates: list[dict]) -> list:
        """Fly every candidate's overrides on the training flights (one batch call) ->
        one judged DataFrame per candidate (``None`` for a candidate the scenario rejects)."""
        import pandas as pd

        bundles, owners = [], []
        for j, ov in enumerate(candidates):
            try:
                bs = self._bundles(ov)
            except ValueError:
                continue
            bundles += bs
            owners.append(j)
        tables: list = [None] * len(candidates)
        if not bundles:
            return tables
        n = len(self.base)
        t0 = time.perf_counter()
        res = run_batch(bundles, np.tile(self.hover, len(owners)), self.plan.warmup_s,
                        threads=self.threads)
        self.fly_s += time.perf_counter() - t0
        self.steps += int(res.rows.sum())
        metrics = res.metrics()
        for k, j in enumerate(owners):
            sl = slice(k * n, (k + 1) * n)
            cols = {"flight": np.arange(n), "seed": self.plan.seeds[:n]}
            for key, dist, vals in zip(self.plan.keys, self.plan.dists, self.plan.values,
                                       strict=True):
                cols[key] = np.asarray(vals[:n], dtype=np.int64 if dist.integer else float)
            cols["status"] = np.array([STATUS_NAMES[int(s)] for s in res.status[sl]],
                                      dtype=object)
            cols["status_code"] = res.status[sl].astype(np.int64)
            cols["t_end_s"] = res.t_end_s[sl].astype(float)
            cols["steps"] = res.rows[sl].astype(np.int64)
            cols.update({m: v[sl] for m, v in metrics.items()})
            tables[j] = judge(pd.DataFrame(cols), self.criterion)
        return tables

    def terms(self, tables: list) -> list[dict]:
        return [objective_terms(t, self.criterion, self.duration_s) if t is not None
                else {"J": J_INVALID, "failure_rate": 1.0, "cvar90_score": 20.0,
                      "median_rms_m": math.inf, "failed": len(self.base),
                      "diverged": len(self.base), "invalid": True} for t in tables]

    def fingerprint(self) -> str:
        """Identity of the tuning: the spec and the resolved training scenario."""
        doc = {"spec": self.spec.document(), "plan": self.plan.fingerprint,
               "space": [[p.name, p.lo, p.hi] for p in self.space.params],
               "start": self.space.start().tolist()}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()
                              ).hexdigest()[:16]


def _cma(trainer: Trainer, evaluate, progress, history) -> tuple[str, int]:
    import cma

    spec = trainer.spec
    opts = {"bounds": [0.0, 1.0], "popsize": int(spec.popsize), "seed": int(spec.seed) + 1,
            "verbose": -9, "maxfevals": int(spec.budget), "tolfun": 0, "tolfunhist": 0,
            "tolx": 0, "tolflatfitness": 10**9, "tolstagnation": 10**9,
            "tolconditioncov": 1e16, "verb_filenameprefix": "", "verb_log": 0}
    es = cma.CMAEvolutionStrategy(trainer.space.start().tolist(), float(spec.sigma0), opts)
    used = 0
    while used + spec.popsize <= spec.budget:
        xs = [np.clip(np.asarray(x, dtype=float), 0.0, 1.0) for x in es.ask()]
        js = evaluate(xs)
        es.tell(xs, js)
        used += len(xs)
        history.append(js)
        if progress is not None:
            progress(used)
        reason = {k: v for k, v in es.stop().items() if k != "maxfevals"}
        if reason:
            return "cma: " + ", ".join(reason), used
    return "budget", used


def _de(trainer: Trainer, evaluate, progress, history) -> tuple[str, int]:
    from scipy.optimize import differential_evolution

    spec = trainer.spec
    n = len(trainer.space.params)
    per = max(2, math.ceil(spec.popsize / n))
    pop = per * n
    maxiter = max(0, spec.budget // pop - 1)
    used = [0]

    def f(x):  # vectorized: x is (n, S)
        js = evaluate([np.clip(x[:, k], 0.0, 1.0) for k in range(x.shape[1])])
        used[0] += x.shape[1]
        history.append(js)
        if progress is not None:
            progress(used[0])
        return np.asarray(js)

    differential_evolution(f, [(0.0, 1.0)] * n, seed=int(spec.seed), popsize=per,
                           maxiter=maxiter, init="latinhypercube", x0=trainer.space.start(),
                           polish=False, tol=0.0, atol=0.0, vectorized=True,
                           updating="deferred")
    return "budget", used[0]


def tune_robust(trainer: Trainer, *, log: Callable[[dict], None] | None = None,
                cache: dict | None = None,
                progress: Callable[[int, float], None] | None = None) -> TuneRun:
    """Search ``trainer.space`` with ``trainer.spec.optimizer`` for the lowest ``J``.

    ``log(record)`` receives every evaluation flown (``{"u": hex, "x": [...], "J": ...}``);
    ``cache`` maps a point's key (its float64 bytes, hex) to the terms of an earlier
    evaluation (a resumed run); ``progress(evaluations, best J)`` after every generation.
    """
    cache = dict(cache or {})
    t0 = time.perf_counter()
    best: dict = {"J": math.inf}
    flown = [0]
    evals = [0]
    history: list = []

    def evaluate(us: list) -> list[float]:
        keys = [_key(u) for u in us]
        todo = [i for i, k in enumerate(keys) if k not in cache]
        tables = trainer.fly([trainer.space.overrides(us[i]) for i in todo])
        for i, terms in zip(todo, trainer.terms(tables), strict=True):
            cache[keys[i]] = terms
            if log is not None:
                log({"u": keys[i], "x": [float(v) for v in us[i]], **terms})
        flown[0] += len(todo)
        out = []
        for u, k in zip(us, keys, strict=True):
            t = cache[k]
            evals[0] += 1
            if t["J"] < best["J"]:
                best.update(t, u=np.asarray(u, dtype=float).copy())
            out.append(float(t["J"]))
        return out

    def report(used):
        if progress is not None:
            progress(used, best["J"])

    gens: list = []
    run = _cma if trainer.spec.optimizer == "cma" else _de
    stopped, _ = run(trainer, evaluate, report, gens)
    running = math.inf
    for js in gens:
        running = min(running, min(js))
        history.append({"best_J": running, "median_J": float(np.median(js))})
    best_u = best.pop("u")
    ov = round_overrides(trainer.space.overrides(best_u))
    table = trainer.fly([ov])[0]
    final = trainer.terms([table])[0]
    return TuneRun(spec=trainer.spec, space=trainer.space, best_u=best_u, best=best,
                   final=final, overrides=ov, table=table, evaluations=evals[0],
                   flown=flown[0], wall_s=time.perf_counter() - t0, fly_s=trainer.fly_s,
                   vehicle_steps=trainer.steps, history=history, stopped=stopped)
