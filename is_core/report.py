"""The reproduction report: one row per claim of the paper's sections 5.2-5.3 and appendix C.

Each claim is checked on the stored runs: the final performance of a variant is, per seed, the
mean evaluation return over the last ``last`` evaluations, and every comparison reads the 95%
Welch interval of the difference of the means over seeds (``scipy.stats``). "A beats B" is
*reproduced* when the interval lies above zero, *not reproduced* when it lies below zero (B is
better), and *inconclusive* when it contains zero. "A performs like B" is *reproduced* when the
interval lies within the equivalence margin (:data:`SIMILAR_MARGIN` of the setting's span from
random actions to the scripted heuristic), *not reproduced* when it excludes zero, and
*inconclusive* otherwise. A check whose run is missing is *not yet measured*. Two schemes are
always compared at equal environment steps: where one was trained longer, only its evaluations
up to the other's last one count (:func:`at_equal_steps`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd


BASELINES = ("MADDPG", "DIAL", "TarMAC", "Comm-OA", "ATOC")


def final_by_seed(df: pd.DataFrame, env: str, label: str, last: int = 3) -> pd.Series | None:
    """Per seed (the index), the mean evaluation return over the last ``last`` evaluations of
    ``label`` on ``env``; ``None`` when there is no such run. A seed stored by two runs counts once,
    with the rows of its longest run (:func:`one_run_per_seed`)."""
    g = one_run_per_seed(df[(df["env"] == env) & (df["label"] == label)])
    if g.empty:
        return None
    steps = sorted(g["step"].unique())[-last:]
    return g[g["step"].isin(steps)].groupby("seed")["eval_return"].mean()


def common_budget(df: pd.DataFrame, env: str, labels: Sequence[str]) -> int | None:
    """The last evaluation step that every one of ``labels`` reached on ``env`` (the smallest of
    their last steps); ``None`` when one of them has no run there."""
    ends = []
    for lab in labels:
        g = df[(df["env"] == env) & (df["label"] == lab)]
        if g.empty:
            return None
        ends.append(int(g["step"].max()))
    return min(ends)


def one_run_per_seed(df: pd.DataFrame) -> pd.DataFrame:
    """Where two stored runs hold the same seed of a label on a setting (a 3-seed run beside the
    5-seed one, a 50,000-step run beside the 100,000-step run that continued it or that retrained
    it from the start on another machine), that seed's rows of the longest run only (ties: the run
    with more seeds, then the first name), so that no seed counts twice and no evaluation is an
    average of two runs. ``df`` without a ``run`` column is returned as it is."""
    if "run" not in df.columns or df.empty:
        return df
    keys = ["env", "label", "seed"]
    runs = df.groupby(keys + ["run"], as_index=False).agg(end=("step", "max"))
    runs["seeds"] = runs["run"].map(df.groupby("run")["seed"].nunique())
    best = runs.sort_values(keys + ["end", "seeds", "run"], ascending=[True] * 3 + [False, False, True])
    best = best.drop_duplicates(keys)[keys + ["run"]]
    if len(best) == len(runs):
        return df
    return df.merge(best, on=keys + ["run"])


def at_equal_steps(df: pd.DataFrame, env: str, labels: Sequence[str]) -> tuple[pd.DataFrame, int | None]:
    """``labels``' rows on ``env`` (:func:`one_run_per_seed`) up to their :func:`common_budget`, and
    that budget: comparisons are made at equal environment steps, so a run trained longer (100,000
    steps beside a 50,000-step run) is judged on its evaluations up to the shorter run's last one,
    not on its later ones."""
    g = one_run_per_seed(df[(df["env"] == env) & df["label"].isin(list(labels))])
    budget = common_budget(g, env, labels)
    return (g if budget is None else g[g["step"] <= budget]), budget


def final_per_seed(df: pd.DataFrame, env: str, label: str, last: int = 3) -> np.ndarray | None:
    """:func:`final_by_seed` as an array, seeds in order."""
    x = final_by_seed(df, env, label, last)
    return None if x is None else x.to_numpy()


def early_per_seed(df: pd.DataFrame, env: str, label: str) -> np.ndarray | None:
    """Per seed (in order), the mean evaluation return over the first half of the evaluations of
    ``label`` on ``env`` (what "A trains faster" compares); ``None`` when there is no such run.
    A seed stored by two runs counts once (:func:`one_run_per_seed`)."""
    g = one_run_per_seed(df[(df["env"] == env) & (df["label"] == label)])
    if g.empty:
        return None
    steps = sorted(g["step"].unique())
    return g[g["step"].isin(steps[: max(1, len(steps) // 2)])].groupby("seed")["eval_return"].mean().to_numpy()


def difference_ci(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Mean of ``a`` minus mean of ``b`` and its 95% Welch interval (``scipy.stats.ttest_ind``,
    unequal variances, fractional degrees of freedom)."""
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2:
        return d, math.nan, math.nan
    if a.var() == 0 and b.var() == 0:  # no spread at all: the interval is the point
        return d, d, d
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return d, float(ci.low), float(ci.high)


def welch_power(d: float, sd_a: float, sd_b: float, n: int, alpha: float = 0.05) -> float:
    """The probability that :func:`difference_ci`'s 95% interval (``alpha = 0.05``) excludes zero with ``n`` seeds per
    scheme, were the true difference of the means ``d`` and the seeds' standard deviations ``sd_a`` and ``sd_b``: the
    two-sided Welch test's power, from the noncentral t distribution with the Welch-Satterthwaite degrees of freedom."""
    from scipy import stats

    if n < 2:
        raise ValueError(f"welch_power needs at least 2 seeds per scheme (an interval over seeds), got n={n}")
    va, vb = sd_a ** 2 / n, sd_b ** 2 / n
    if va + vb == 0:
        return 1.0 if d != 0 else 0.0
    dof = (va + vb) ** 2 / ((va ** 2 + vb ** 2) / (n - 1))
    nc, crit = d / math.sqrt(va + vb), stats.t.ppf(1 - alpha / 2, dof)
    return float(stats.nct.sf(crit, dof, nc) + stats.nct.cdf(-crit, dof, nc))


def seeds_to_decide(a: np.ndarray, b: np.ndarray, power: float = 0.8, max_seeds: int = 1000) -> int | None:
    """How many seeds per scheme would tell ``a``'s mean from ``b``'s (the 95% Welch interval of the difference
    excluding zero) with probability ``power``, were the observed difference and spreads the true ones; ``None`` past
    ``max_seeds`` (a difference near zero needs more than any budget)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d, sa, sb = float(a.mean() - b.mean()), float(a.std(ddof=1)), float(b.std(ddof=1))
    lo, hi = 2, max_seeds
    if welch_power(d, sa, sb, hi) < power:
        return None
    while lo < hi:  # the power grows with the seeds
        mid = (lo + hi) // 2
        lo, hi = (mid + 1, hi) if welch_power(d, sa, sb, mid) < power else (lo, mid)
    return lo


def _fmt(x: np.ndarray) -> str:
    from .experiments import mean_ci95

    m, lo, hi = mean_ci95(list(x))
    return f"{m:.2f} [{lo:.2f}, {hi:.2f}]" if not math.isnan(lo) else f"{m:.2f}"


def quote(x: np.ndarray) -> str:
    """Seeds' values as the book's prose quotes them: the mean and its 95% interval to one decimal,
    ``"20.5 [13.3, 27.6]"``."""
    from .experiments import mean_ci95

    m, lo, hi = mean_ci95(list(x))
    return f"{m:.1f} [{lo:.1f}, {hi:.1f}]"


def quote_difference(a: np.ndarray, b: np.ndarray) -> str:
    """``a`` minus ``b`` as the book's prose quotes it: :func:`difference_ci` to one decimal,
    ``"14.8 [3.9, 25.7]"`` (the prose may put a ``+`` before a positive difference)."""
    d, lo, hi = difference_ci(a, b)
    return f"{d:.1f} [{lo:.1f}, {hi:.1f}]"


#: the logged numbers two runs must share, at every evaluation, to count as the same run of a seed
RETRAIN_COMPARED = ("eval_return", "critic_loss", "q_mean", "actor_loss")


def retrain_pairs(df: pd.DataFrame, last: int = 3) -> pd.DataFrame:
    """Every stored run that a longer stored run of the same label, setting, recipe and seeds
    retrained or continued: one row per pair (one per longer run, where there are several, except
    that longer runs logging the same numbers up to the budget, such as a run and its own
    continuation to a longer budget, make one pair, with the shortest of them), compared at the shorter run's budget (its last evaluation; the longer run's evaluations up to
    there). Columns: ``env``, ``label``, ``budget``,
    ``seeds``, ``same_seeds`` (how many seeds the two runs logged identically up to the budget:
    every number of :data:`RETRAIN_COMPARED` at every evaluation; a continued run, or a retrain
    that repeated its run bit for bit, has all of them), ``stored`` and ``retrained`` (the
    per-seed final performance, :func:`quote`), ``difference`` (retrained minus stored,
    :func:`quote_difference`) and ``contains_zero``. Where no seed was logged identically the two
    runs are replicates that differ only by float rounding, and the difference measures how far
    such a rerun moves a 5-seed mean; its Welch interval should contain zero about 95% of the time."""
    cols = ["env", "label", "budget", "seeds", "same_seeds", "stored", "retrained", "difference", "contains_zero"]
    if df.empty or "run" not in df.columns:
        return pd.DataFrame(columns=cols)
    group = ["env", "label"] + (["recipe"] if "recipe" in df.columns else [])
    rows = []
    for _, g in df.groupby(group, sort=True):
        runs = g.groupby("run").agg(end=("step", "max"), seeds=("seed", lambda x: tuple(sorted(set(x)))))
        for short, r in runs.sort_values("end").iterrows():
            budget = int(r["end"])
            a = g[g["run"] == short].set_index(["seed", "step"]).sort_index()
            seen = []  # the longer runs' rows up to the budget, compared so far
            for longer in runs[(runs["end"] > r["end"]) & (runs["seeds"] == r["seeds"])].sort_values("end").index:
                b = g[(g["run"] == longer) & (g["step"] <= budget)].set_index(["seed", "step"]).sort_index()
                if not a.index.equals(b.index):
                    continue
                logged = [c for c in RETRAIN_COMPARED if c in b.columns]
                if any(b[logged].fillna(0).equals(x[logged].fillna(0)) for x in seen):  # a continuation of a longer run already paired
                    continue
                seen.append(b)
                rows.append(_retrain_pair(a, b, r["seeds"], budget, last))
    return pd.DataFrame(rows, columns=cols)


def _retrain_pair(a: pd.DataFrame, b: pd.DataFrame, seeds: Sequence[int], budget: int, last: int) -> dict:
    """One row of :func:`retrain_pairs`: ``a`` the stored run's rows, ``b`` the longer run's up to
    ``budget``, both indexed by (seed, step)."""
    same = sum(all(np.array_equal(a.loc[s, c].fillna(0).to_numpy(), b.loc[s, c].fillna(0).to_numpy())
                   for c in RETRAIN_COMPARED if c in a.columns) for s in seeds)
    env, label = a["env"].iloc[0], a["label"].iloc[0]
    old = final_per_seed(a.reset_index(), env, label, last)
    new = final_per_seed(b.reset_index(), env, label, last)
    lo, hi = difference_ci(new, old)[1:]
    return {"env": env, "label": label, "budget": budget, "seeds": len(seeds), "same_seeds": same,
            "stored": quote(old), "retrained": quote(new), "difference": quote_difference(new, old),
            "contains_zero": bool(lo <= 0 <= hi) if not math.isnan(lo) else bool(np.allclose(new, old))}


NOT_MEASURED = "not yet measured"
INCONCLUSIVE = "inconclusive"
#: "A performs like B" needs the whole interval of the difference within this share of the setting's
#: span from random actions to the scripted heuristic (PP N=2: 0.1 x 77.1 = 7.7 captures per episode)
SIMILAR_MARGIN = 0.1


def margin_of(env: str, references: Mapping[str, Mapping[str, float]] | None) -> float | None:
    """The equivalence margin of ``env``: :data:`SIMILAR_MARGIN` of |heuristic - random|; ``None`` without references."""
    if not references or env not in references:
        return None
    return SIMILAR_MARGIN * abs(references[env]["heuristic"] - references[env]["random"])


def order_verdict(lo: float, hi: float) -> str:
    """The verdict of "A beats B" from the 95% interval of A - B."""
    if lo > 0:
        return "reproduced"
    if hi < 0:
        return "not reproduced"
    return INCONCLUSIVE


def similar_verdict(lo: float, hi: float, margin: float | None) -> str:
    """The verdict of "A performs like B" from the 95% interval of A - B and the equivalence margin
    (``None``: unknown, so an interval that contains zero stays inconclusive). An interval that
    excludes zero is "not reproduced" even inside the margin: a difference told apart from none."""
    if lo > 0 or hi < 0:
        return "not reproduced"
    if margin is not None and -margin <= lo and hi <= margin:
        return "reproduced"
    return INCONCLUSIVE


def _missing(names: Sequence[str]) -> dict:
    """A check that cannot be made: ``missing`` names what has no stored run."""
    return {"ours": f"no stored run of {', '.join(names)}", "verdict": NOT_MEASURED, "missing": list(names), "parts": []}


def _part(setting: str, comparison: str, d: float, lo: float, hi: float, verdict: str, budget: str) -> dict:
    """One measured comparison of a claim, for the compact verdict table (:func:`verdict_table`)."""
    return {"setting": setting, "comparison": comparison, "effect": d, "low": lo, "high": hi, "verdict": verdict,
            "budget": budget}


def final_pair(df: pd.DataFrame, env: str, a: str, b: str, last: int = 3) -> tuple[np.ndarray | None, np.ndarray | None, int | None]:
    """Per seed, the final performance of ``a`` and of ``b`` on ``env`` at equal steps
    (:func:`at_equal_steps`: the last ``last`` evaluations up to the budget both reached), and that budget."""
    g, budget = at_equal_steps(df, env, (a, b))
    return final_per_seed(g, env, a, last), final_per_seed(g, env, b, last), budget


def early_pair(df: pd.DataFrame, env: str, a: str, b: str) -> tuple[np.ndarray | None, np.ndarray | None, int | None]:
    """:func:`early_per_seed` of ``a`` and of ``b`` on ``env`` over the first half of the evaluations
    up to the budget both reached (:func:`at_equal_steps`), and that budget."""
    g, budget = at_equal_steps(df, env, (a, b))
    return early_per_seed(g, env, a), early_per_seed(g, env, b), budget


def _compare(df: pd.DataFrame, env: str, a: str, b: str, last: int, judge) -> dict:
    """``a`` against ``b`` on ``env`` at equal steps (:func:`final_pair`): both means (95% intervals),
    the difference with its Welch interval, and the verdict ``judge(lo, hi)`` of that interval."""
    xa, xb, steps = final_pair(df, env, a, b, last)
    if xa is None or xb is None:
        return _missing([n for n, x in ((a, xa), (b, xb)) if x is None])
    d, lo, hi = difference_ci(xa, xb)
    verdict = judge(lo, hi)
    return {"ours": f"{a} {_fmt(xa)} vs {b} {_fmt(xb)}; difference {d:.2f} [{lo:.2f}, {hi:.2f}] ({len(xa)}/{len(xb)} seeds, {steps:,} steps)",
            "verdict": verdict, "missing": [],
            "parts": [_part(env, f"{a} minus {b}", d, lo, hi, verdict, f"{steps:,} steps, {len(xa)}/{len(xb)} seeds")]}


def beats(df: pd.DataFrame, env: str, a: str, b: str, last: int = 3) -> dict:
    """Does ``a`` beat ``b`` on ``env``? :func:`order_verdict` of the 95% interval of the difference."""
    return _compare(df, env, a, b, last, order_verdict)


def similar(df: pd.DataFrame, env: str, a: str, b: str, last: int = 3, margin: float | None = None) -> dict:
    """``a`` performs like ``b`` on ``env``: :func:`similar_verdict` of the 95% interval of the
    difference with the equivalence ``margin`` (in returns)."""
    return _compare(df, env, a, b, last, lambda lo, hi: similar_verdict(lo, hi, margin))


def _labelled(prefix: str, result: dict) -> dict:
    """A sub-check of a claim over several tasks (or variants), named by ``prefix``; when it is
    not measured, the prefix is what is missing."""
    return {**result, "ours": f"{prefix}: {result['ours']}", "missing": [prefix] if result.get("missing") else []}


def combine(rows: Sequence[dict]) -> dict:
    """All sub-checks together: reproduced only when every measured one is and none is missing;
    the measured ones one line each, then one line naming everything missing."""
    verdicts = [r["verdict"] for r in rows]
    if NOT_MEASURED in verdicts:
        verdict = NOT_MEASURED if all(v == NOT_MEASURED for v in verdicts) else "partly measured: " + (
            "none reproduced" if "reproduced" not in verdicts else "some reproduced")
    elif all(v == "reproduced" for v in verdicts):
        verdict = "reproduced"
    elif "not reproduced" in verdicts:  # some part is contradicted by its interval
        verdict = "partly reproduced" if "reproduced" in verdicts else "not reproduced"
    else:  # no part contradicted, some undecided
        verdict = INCONCLUSIVE
    lines = [r["ours"] for r in rows if r["verdict"] != NOT_MEASURED]
    missing = list(dict.fromkeys(m for r in rows if r["verdict"] == NOT_MEASURED for m in r.get("missing", [])))
    if missing:
        lines.append("no stored run for: " + ", ".join(missing))
    return {"ours": "<br>".join(lines), "verdict": verdict, "missing": missing,
            "parts": [p for r in rows for p in r.get("parts", [])]}


FIG3_ENVS = ("PP-N2-v0", "PP-N3-v0", "PP-N4-v0", "CN-N3-v0", "TJ-N3-v0", "TJ-N4-v0")
#: each Fig. 3 setting's panel letter in the paper, (a)-(f)
FIG3_PANELS = dict(zip(FIG3_ENVS, "abcdef"))
#: A claim judged by looking at a figure, not by a statistic.
QUALITATIVE = "qualitative: judged on the figure's page"


#: The bar the stored Fig. 3 runs are held to (issue 14): every panel has all six schemes with
#: this many seeds and steps, and MADDPG's and IS's final performance is above random actions.
BAR_SEEDS, BAR_STEPS, BAR_ABOVE_RANDOM = 5, 100_000, ("MADDPG", "IS")


def coverage_table(df: pd.DataFrame, references: Mapping[str, Mapping[str, float]], envs: Sequence[str] = FIG3_ENVS,
                   schemes: Sequence[str] = ("MADDPG",) + BASELINES[1:] + ("IS",), seeds: int = BAR_SEEDS,
                   steps: int = BAR_STEPS, above: Sequence[str] = BAR_ABOVE_RANDOM, last: int = 3) -> pd.DataFrame:
    """One row per Fig. 3 setting: how many of ``schemes`` are stored, the fewest seeds and steps
    among them, whether each of ``above`` ends above random actions (the lower end of its 95%
    interval over seeds above the random-actions return of ``references``), and whether the
    setting meets the bar (all schemes, ``seeds`` seeds, ``steps`` steps, every ``above`` above
    random) or what it lacks."""
    from .experiments import mean_ci95

    rows = []
    for env in envs:
        g = df[df["env"] == env]
        stored = [s for s in schemes if (g["label"] == s).any()]
        fewest_seeds = min((g.loc[g["label"] == s, "seed"].nunique() for s in stored), default=0)
        ends = {s: int(g.loc[g["label"] == s, "step"].max()) for s in stored}
        fewest_steps = min(ends.values(), default=0)
        lacks = []
        if len(stored) < len(schemes):
            lacks.append(f"{len(schemes) - len(stored)} scheme(s) not stored")
        if stored and fewest_seeds < seeds:
            lacks.append(f"{fewest_seeds} < {seeds} seeds")
        if stored and fewest_steps < steps:
            short = [s for s in stored if ends[s] < steps]
            named = "" if len(short) == len(stored) else ", ".join(short) + " at "  # name them when only some fall short
            lacks.append(f"{named}{fewest_steps:,} < {steps:,} steps")
        row = {"setting": env, "schemes stored": f"{len(stored)}/{len(schemes)}", "fewest seeds": fewest_seeds,
               "fewest steps": fewest_steps}
        for lab in above:
            x = final_per_seed(g, env, lab, last)
            if x is None:
                row[f"{lab} above random"] = "not stored"
                continue
            m, lo, hi = mean_ci95(list(x))
            r = references[env]["random"]
            yes = not math.isnan(lo) and lo > r
            row[f"{lab} above random"] = f"{'yes' if yes else 'no'}: {m:.1f} [{lo:.1f}, {hi:.1f}] vs {r:.1f}"
            if not yes:
                lacks.append(f"{lab} not above random")
        row["bar"] = "met" if not lacks else "not met: " + "; ".join(lacks)
        rows.append(row)
    return pd.DataFrame(rows)


def gain_by_seed(df: pd.DataFrame, env: str, label: str, last: int = 3, fraction: float = 0.5) -> pd.Series | None:
    """Per seed, how much ``label``'s return on ``env`` rose over the end of its run: the final
    performance (mean over the last ``last`` evaluations) minus the mean over the ``last``
    evaluations that end at ``fraction`` of the run's steps (0.5: the second half); ``None`` when
    there is no such run. A seed stored by two runs counts once (:func:`one_run_per_seed`)."""
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must lie strictly between 0 and 1, got {fraction}")
    g = one_run_per_seed(df[(df["env"] == env) & (df["label"] == label)])
    if g.empty:
        return None
    steps = sorted(g["step"].unique())
    mid = [s for s in steps if s <= fraction * steps[-1]][-last:]
    if not mid:
        return None
    start = g[g["step"].isin(mid)].groupby("seed")["eval_return"].mean()
    return final_by_seed(g, env, label, last) - start


def trend_table(df: pd.DataFrame, envs: Sequence[str] = FIG3_ENVS,
                schemes: Sequence[str] = ("MADDPG",) + BASELINES[1:] + ("IS",), last: int = 3,
                fraction: float = 0.5) -> pd.DataFrame:
    """Are the curves still rising? One row per stored (setting, scheme): its steps, the gain of
    :func:`gain_by_seed` (final performance minus the performance at ``fraction`` of the run) with
    its 95% interval over seeds, and the trend: *rising* when the interval lies above zero,
    *falling* when below, *flat or undecided* when it contains zero. A setting whose schemes are
    still rising at the end of their runs is one where a longer budget can change the verdicts."""
    from .experiments import mean_ci95

    rows = []
    for env in envs:
        for lab in schemes:
            x = gain_by_seed(df, env, lab, last, fraction)
            if x is None:
                continue
            m, lo, hi = mean_ci95(list(x))
            end = int(one_run_per_seed(df[(df["env"] == env) & (df["label"] == lab)])["step"].max())
            trend = "rising" if lo > 0 else "falling" if hi < 0 else "flat or undecided"
            rows.append({"setting": env, "scheme": lab, "steps": end, "seeds": len(x),
                         "gain": f"{m:+.1f} [{lo:.1f}, {hi:.1f}]", "trend": trend, "mean": m, "low": lo, "high": hi})
    return pd.DataFrame(rows, columns=["setting", "scheme", "steps", "seeds", "gain", "trend", "mean", "low", "high"])


def trend_grid(trends: pd.DataFrame, envs: Sequence[str] = FIG3_ENVS,
               schemes: Sequence[str] = ("MADDPG",) + BASELINES[1:] + ("IS",)) -> pd.DataFrame:
    """:func:`trend_table` as a grid in the paper's order, settings down and schemes across; a cell
    reads "+12.9 [5.7, 20.1] rising at 50,000" (the gain, the trend, the run's steps), or "not
    stored"."""
    cells = {(r.setting, r.scheme): f"{r.gain} {r.trend} at {r.steps:,}" for r in trends.itertuples()}
    return pd.DataFrame([[cells.get((e, s), "not stored") for s in schemes] for e in envs],
                        index=pd.Index(list(envs), name="setting"), columns=list(schemes))


def observability_table(df: pd.DataFrame, labels: Sequence[str], full: str = "PP-N3-v0", partial: str = "PP-N3-PO-v0",
                        references: Mapping[str, Mapping[str, float]] | None = None, last: int = 3) -> pd.DataFrame:
    """One row per label stored on both tasks (Table 1's fully and partially observable cases, say): the
    budget both runs reached (each is read up to the shorter one's last evaluation, as every comparison
    here), the final performance on each task and the partially minus the fully observable difference
    with its 95% Welch interval (:func:`difference_ci`). With ``references`` (task -> ``random`` and
    ``heuristic`` returns), the same difference of normalised scores too, each task's return mapped to
    0 at random actions and 1 at its own heuristic (the heuristic too sees less when partially observable)."""
    from .aggregate import normalised

    rows = []
    for lab in labels:
        budget = common_budget(df, full, [lab]), common_budget(df, partial, [lab])
        if None in budget:
            continue
        g = one_run_per_seed(df[(df["label"] == lab) & df["env"].isin([full, partial])])
        g = g[g["step"] <= min(budget)]
        fo, po = final_per_seed(g, full, lab, last), final_per_seed(g, partial, lab, last)
        d, lo, hi = difference_ci(po, fo)
        row = {"scheme": lab, "steps": min(budget), "seeds": min(len(fo), len(po)), "fully observable": quote(fo),
               "partially observable": quote(po), "partially minus fully": f"{d:+.1f} [{lo:.1f}, {hi:.1f}]",
               "gap": d, "low": lo, "high": hi}
        if references is not None:
            rp, rf = references[partial], references[full]
            dn, lon, hin = difference_ci(normalised(po, rp["random"], rp["heuristic"]), normalised(fo, rf["random"], rf["heuristic"]))
            row |= {"normalised, partially minus fully": f"{dn:+.2f} [{lon:.2f}, {hin:.2f}]",
                    "gap_normalised": dn, "low_normalised": lon, "high_normalised": hin}
        rows.append(row)
    return pd.DataFrame(rows)


def _per_env(check, df, envs, a, b, last):
    return combine([_labelled(e, check(df, e, a, b, last)) for e in envs])


def reproduction_table(df: pd.DataFrame, attention: pd.DataFrame | None = None, last: int = 3,
                       references: Mapping[str, Mapping[str, float]] | None = None) -> pd.DataFrame:
    """One row per claim of the book's reproduction page, numbered as there:
    ``#``, ``claim``, ``paper`` (where it is shown), ``ours``, ``verdict``."""
    return pd.DataFrame(claim_checks(df, attention, last, references)).drop(columns=["missing", "parts"])


def verdict_table(df: pd.DataFrame, attention: pd.DataFrame | None = None, last: int = 3,
                  references: Mapping[str, Mapping[str, float]] | None = None) -> pd.DataFrame:
    """The compact view of :func:`reproduction_table`: one row per measured comparison of a claim
    (``#``, ``claim``, ``verdict`` of the whole claim, ``setting``, ``comparison``, ``effect`` with
    its 95% Welch interval and this part's own verdict, ``budget``), claims with no measured part
    and the qualitative ones left out (:func:`unmeasured_claims` lists them)."""
    rows = []
    for c in claim_checks(df, attention, last, references):
        for p in c["parts"]:
            ci = f" [{p['low']:.2f}, {p['high']:.2f}]" if not math.isnan(p["low"]) else ""
            rows.append({"#": c["#"], "claim": c["claim"], "verdict": c["verdict"], "setting": p["setting"],
                         "comparison": p["comparison"],
                         "effect": f"{p['effect']:+.2f}{ci} ({p['verdict']})",
                         "budget": p["budget"]})
    return pd.DataFrame(rows, columns=["#", "claim", "verdict", "setting", "comparison", "effect", "budget"])


def unmeasured_claims(df: pd.DataFrame, attention: pd.DataFrame | None = None, last: int = 3,
                      references: Mapping[str, Mapping[str, float]] | None = None) -> dict[str, list[int]]:
    """The claims :func:`verdict_table` leaves out: ``{"not yet measured": [#...], "qualitative": [#...]}``."""
    checks = claim_checks(df, attention, last, references)
    return {"not yet measured": [c["#"] for c in checks if c["verdict"] == NOT_MEASURED],
            "qualitative": [c["#"] for c in checks if c["verdict"] == QUALITATIVE]}


def claim_checks(df: pd.DataFrame, attention: pd.DataFrame | None = None, last: int = 3,
                 references: Mapping[str, Mapping[str, float]] | None = None) -> list[dict]:
    """Every claim's check: ``#``, ``claim``, ``paper``, ``ours``, ``verdict``, ``missing`` (what has no
    stored run) and ``parts`` (the measured comparisons, for :func:`verdict_table`). ``references``
    (``{env: {"random": r, "heuristic": h}}``) sets the equivalence margin of the "performs like"
    claims, :data:`SIMILAR_MARGIN` x (h - r); without them those claims can only be inconclusive
    or not reproduced."""
    envs = FIG3_ENVS
    not_n4 = tuple(e for e in envs if e != "PP-N4-v0")
    rows = []

    def add(claim, paper, result):
        rows.append({"#": len(rows) + 1, "claim": claim, "paper": paper, "missing": [], "parts": [], **result})

    def like(d, e, a, b, n):  # "a performs like b" on e, with e's equivalence margin
        return similar(d, e, a, b, n, margin_of(e, references))

    add("Comm-OA performs like MADDPG on every task", "Fig. 3 (a)-(f)", _per_env(like, df, envs, "Comm-OA", "MADDPG", last))
    for scheme in ("DIAL", "TarMAC", "ATOC"):
        add(f"{scheme} outperforms MADDPG on every task except PP N=4", "Fig. 3 (a), (b), (d)-(f)",
            _per_env(beats, df, not_n4, scheme, "MADDPG", last))
    add("On PP N=4, DIAL, TarMAC and ATOC gain nothing over MADDPG", "Fig. 3 (c)",
        combine([_labelled(a, like(df, "PP-N4-v0", a, "MADDPG", last)) for a in ("DIAL", "TarMAC", "ATOC")]))
    for e in envs:
        add(f"IS outperforms every other scheme on {e}", "Fig. 3", combine([beats(df, e, "IS", b, last) for b in BASELINES]))
    add("The imagined trajectories are plans that change when messages arrive", "Fig. 5",
        {"ours": "see the imagined trajectories on the Fig. 5 page", "verdict": QUALITATIVE})
    add("The attention weight is highest at the imagined step where the agent reaches a prey", "Fig. 5",
        {"ours": "see the attention weights on the Fig. 5 page", "verdict": QUALITATIVE})
    fig4 = ("PP-N4-v0", "TJ-N3-v0")
    add("H = 7 trains more slowly than H = 3 and H = 5 (first half of the budget)", "Fig. 4 (a), (b)",
        combine([_labelled(e, _slower(df, e, "IS (H=7)", ("IS (H=3)", "IS"))) for e in fig4]))
    add("IS with any H in {3, 5, 7} ends above MADDPG", "Fig. 4 (a), (b)",
        combine([_labelled(e, beats(df, e, lab, "MADDPG", last)) for e in fig4 for lab in ("IS (H=3)", "IS", "IS (H=7)")]))
    add("IS with attention outperforms IS with averaged steps", "Fig. 4 (a), (b)",
        _per_env(beats, df, fig4, "IS", "IS (no attention)", last))
    add("On PP N=4, IS without attention trains faster than MADDPG but ends at a similar return", "Fig. 4 (a)",
        combine([_slower(df, "PP-N4-v0", "MADDPG", ("IS (no attention)",)), like(df, "PP-N4-v0", "IS (no attention)", "MADDPG", last)]))
    add("On TJ N=3, IS without attention improves training speed and final return over MADDPG", "Fig. 4 (b)",
        combine([_slower(df, "TJ-N3-v0", "MADDPG", ("IS (no attention)",)), beats(df, "TJ-N3-v0", "IS (no attention)", "MADDPG", last)]))
    for name, top in (("Fully observable PP (N=3)", ("k", "k+4")), ("Partially observable PP (N=3)", ("k", "k+1"))):
        claim = f"{name}: the largest average attention weights are on steps {top[0]} and {top[1]}"
        if attention is not None and name in attention.index:
            add(claim, "Table 1", largest_weights(attention.loc[name].rename(name), top))
        else:
            add(claim, "Table 1", _missing([f"IS on {name}"]))
    for e in ("PP-N2-v0", "PP-N3-v0"):
        add(f"IS outperforms MADDPG-p on {e}", "Fig. 6", beats(df, e, "IS", "MADDPG-p", last))
    return rows


#: How much the two largest average attention weights must exceed every other one before they
#: count as "the largest" (with H = 5 a uniform attention gives 0.2 everywhere).
WEIGHT_MARGIN = 0.01


def largest_weights(w: pd.Series, top: Sequence[str], margin: float = WEIGHT_MARGIN) -> dict:
    """Table 1's claims: are the steps ``top`` the largest average weights, each ahead of every
    other step by at least ``margin``? Near-uniform weights (all within ``margin`` of each
    other) do not reproduce the claim, whatever order rounding gives them."""
    ours = " ".join(f"{c}={w[c]:.3f}" for c in w.index)
    others = [c for c in w.index if c not in top]
    ahead = min(w[c] for c in top) - max(w[c] for c in others)
    verdict = "reproduced" if ahead >= margin and w.max() - w.min() >= margin else "not reproduced"
    part = _part(str(w.name) if w.name is not None else "", f"smallest of {', '.join(top)} minus the largest other step",
                 float(ahead), math.nan, math.nan, verdict, "averaged attention weights")
    if w.max() - w.min() < margin:
        return {"ours": ours + f" (uniform to within {margin})", "verdict": verdict, "parts": [part]}
    return {"ours": ours, "verdict": verdict, "parts": [part]}


def _slower(df: pd.DataFrame, env: str, slow: str, fast: Sequence[str]) -> dict:
    """Mean evaluation return over the first half of the evaluations (up to the budget both of a
    pair reached, :func:`early_pair`): lower for ``slow`` than each of ``fast``."""
    parts = []
    for f in fast:
        xf, xs, budget = early_pair(df, env, f, slow)
        if xs is None or xf is None:
            parts.append(_missing([slow if xs is None else f]))
            continue
        d, lo, hi = difference_ci(xf, xs)
        half = budget // 2
        parts.append({"ours": f"{f} minus {slow} over the first half: {d:.2f} [{lo:.2f}, {hi:.2f}]",
                      "verdict": order_verdict(lo, hi), "missing": [],
                      "parts": [_part(env, f"{f} minus {slow}, first half of the evaluations", d, lo, hi, order_verdict(lo, hi),
                                      f"first {half:,} steps, {len(xf)}/{len(xs)} seeds")]})
    return combine(parts)


def beyond_paper_table(ablation: pd.DataFrame, reading: pd.DataFrame | None = None) -> pd.DataFrame:
    """The report's rows beyond the paper (:mod:`is_core.analysis`), one per setting:

    * "IS's receivers use the messages": *holds* when zeroing the messages costs return with the
      95% interval of the drop above zero (:func:`is_core.analysis.ablation_summary`), else *not shown*;
    * "the farthest imagined step is the most attended and predicts better than standing still"
      (the paper's reading of Table 1), from :func:`is_core.analysis.reading_check`.

    Each stored IS run is judged on its own (its label names recipe and budget)."""
    rows = []
    zeroed = ablation[(ablation["variant"] == "zeroed") & ablation["label"].str.startswith("IS")] if len(ablation) else ablation
    for env, g in (zeroed.groupby("env", sort=False) if len(zeroed) else []):
        parts = [f"{r.label}: drop {r.drop:.2f} [{r.low:.2f}, {r.high:.2f}] from {r.intact:.2f}, {r.n_seeds} seeds" for r in g.itertuples()]
        holds = [bool(r.low > 0) for r in g.itertuples()]
        verdict = "holds" if all(holds) else "not shown" if not any(holds) else "holds for some runs"
        rows.append({"claim": f"IS's receivers use the messages on {env} (zeroing them costs return)", "ours": "<br>".join(parts),
                     "verdict": verdict})
    if reading is not None and len(reading):
        parts = [f"{r.run}: most attended k+{r.most_attended_k}, best predicted k+{r.best_predicted_k}, farthest step's "
                 f"error ratio {r.farthest_observation_ratio:.2f}" for r in reading.itertuples()]
        verdict = "holds" if reading["reading_holds"].all() else "not shown" if not reading["reading_holds"].any() else "holds for some runs"
        rows.append({"claim": "The farthest imagined step is the most attended and predicts where the agent goes "
                              "(better than standing still)", "ours": "<br>".join(parts), "verdict": verdict})
    return pd.DataFrame(rows, columns=["claim", "ours", "verdict"])
