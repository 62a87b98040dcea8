"""The short-budget study: which recipe learns predator-prey N=2 in 50,000 steps?

The candidates are :data:`is_core.sweep.SHORT_CANDIDATES` (overrides of the paper preset); the
runs are the sweep experiments ``short-budget`` (MADDPG, the screen) and ``short-budget-is`` (IS,
the best candidates). This module finds those runs below a results root, labels them by
candidate, and makes the study's table and the bar check of the ``short`` recipe:

    on PP-N2 at 50,000 steps, over 5 seeds, the mean evaluation return is at least twice the
    random-actions return, the 95% interval's lower end is above that, and the share of saturated
    actions (|a| > 0.99) is below 0.5.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from .config import PRESETS, TrainConfig, recipe_name
from .experiments import mean_ci95, resolve_results

ENV = "PP-N2-v0"
STEPS = 50_000
#: the bar: mean final return >= RETURN_FACTOR x random, interval's lower end above it, saturation < SATURATION_BAR
RETURN_FACTOR = 2.0
SATURATION_BAR = 0.5


def candidate_recipes(candidates: Mapping[str, tuple] | None = None) -> dict[str, str]:
    """Recipe name (:func:`is_core.config.recipe_name`, the run folder's suffix) -> candidate name."""
    from .sweep import SHORT_CANDIDATES

    candidates = SHORT_CANDIDATES if candidates is None else candidates
    out = {}
    for name, overrides in candidates.items():
        cfg = TrainConfig.from_dict(dict(overrides), base=PRESETS["book"])
        out[recipe_name(cfg)] = name
    return out


def study_results(results: str | Path, env: str = ENV, steps: int = STEPS,
                  candidates: Mapping[str, tuple] | None = None, schemes=("maddpg", "is")) -> pd.DataFrame:
    """The metrics rows of the study's runs below ``results`` (unfinished runs as far as they got),
    with a ``candidate`` column; only runs of ``schemes`` with ``steps`` total steps on ``env``
    with H = 5 (IS), so that Fig. 3's other schemes at the same recipe stay out of the study."""
    from .runs import load_all_metrics

    recipes = candidate_recipes(candidates)
    df = load_all_metrics(resolve_results(results), complete_only=False)
    df = df[(df["env"] == env) & (df["total_steps"] == steps) & (df["horizon"] == 5) & df["recipe"].isin(list(recipes))
            & df["scheme"].isin(list(schemes))]
    df = df.assign(candidate=df["recipe"].map(recipes))
    order = {name: k for k, name in enumerate(recipes.values())}
    return df.sort_values(["scheme", "candidate", "seed", "step"], key=lambda c: c.map(order) if c.name == "candidate" else c,
                          ignore_index=True)


def final_rows(df: pd.DataFrame) -> pd.DataFrame:
    """Per scheme, candidate and seed: the row of its last evaluation."""
    last = df.groupby(["scheme", "candidate", "seed"], sort=False)["step"].transform("max")
    return df[df["step"] == last]


def study_table(df: pd.DataFrame, random_return: float, steps: int = STEPS, last: int = 3) -> pd.DataFrame:
    """One row per scheme and candidate: the step reached, the seeds, the mean final evaluation
    return with its 95% Student-t interval over seeds, ``last3_return`` (per seed the mean of its
    last ``last`` evaluations, the reproduction's final performance, then the mean over seeds: less
    noisy than one 10-episode evaluation), how many seeds end above ``random_return``,
    the final saturation, |pre-tanh| and mean Q (means over seeds), and whether the bar is met
    (only judged for runs that reached ``steps``)."""
    rows = []
    bar = RETURN_FACTOR * random_return
    tail = (df.sort_values("step").groupby(["scheme", "candidate", "seed"], sort=False).tail(last)
            .groupby(["scheme", "candidate", "seed"], sort=False)["eval_return"].mean().sort_index())
    for (scheme, cand), g in final_rows(df).groupby(["scheme", "candidate"], sort=False):
        m, lo, hi = mean_ci95(g["eval_return"].tolist())
        sat = float(g["action_saturation"].mean())
        reached = int(g["step"].min())
        met = bool(reached >= steps and len(g) >= 2 and m >= bar and lo > bar and sat < SATURATION_BAR)
        rows.append({"scheme": scheme, "candidate": cand, "step": reached, "seeds": len(g), "final_return": m,
                     "low": lo, "high": hi, "last3_return": float(tail.loc[(scheme, cand)].mean()),
                     "seeds_above_random": int((g["eval_return"] > random_return).sum()),
                     "saturation": sat, "pre_tanh_abs": float(g["pre_tanh_abs"].mean()),
                     "q_mean": float(g["q_mean"].mean()), "bar_met": met if reached >= steps else None})
    return pd.DataFrame(rows)


#: where the short recipe is checked against the paper preset beyond PP-N2 (sweep experiment
#: ``short-budget-confirm``: MADDPG, 3 seeds, 50,000 steps)
CONFIRM_ENVS = ("PP-N3-v0", "CN-N3-v0")


def confirm_candidates() -> dict[str, tuple]:
    """The two recipes of the confirmation: the paper preset and ``short`` (as overrides of it)."""
    from .config import SHORT_RECIPE

    return {"paper": (), "short": tuple(SHORT_RECIPE.items())}


def confirmation_table(results: str | Path, envs=CONFIRM_ENVS, steps: int = STEPS) -> pd.DataFrame:
    """:func:`study_table` of the paper preset and ``short`` on each of ``envs`` (an ``env`` column,
    and ``difference``: short's mean final return minus the paper preset's, same env and scheme)."""
    from .train import reference_returns

    parts = []
    for env in envs:
        df = study_results(results, env, steps, confirm_candidates())
        if df.empty:
            continue
        parts.append(with_difference(study_table(df, reference_returns(env)["random"], steps).assign(env=env)))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def with_difference(t: pd.DataFrame) -> pd.DataFrame:
    """``t`` (one env's :func:`study_table`) with ``difference``: the scheme's ``short`` mean final
    return minus its ``paper`` one (NaN where either is missing), one scheme at a time."""
    means = t.set_index(["scheme", "candidate"])["final_return"].to_dict()
    return t.assign(difference=[means.get((sc, "short"), np.nan) - means.get((sc, "paper"), np.nan) for sc in t["scheme"]])


def best_candidates(table: pd.DataFrame, scheme: str = "maddpg", k: int = 3) -> list[str]:
    """The ``k`` candidates of ``scheme`` with the highest lower interval end (ties: higher mean)
    among the runs that reached the budget; ``paper`` is the baseline and never counted."""
    t = table[(table["scheme"] == scheme) & (table["candidate"] != "paper") & table["bar_met"].notna()]
    t = t.assign(low_=t["low"].fillna(-np.inf)).sort_values(["low_", "final_return"], ascending=False)
    return t["candidate"].head(k).tolist()


def with_authors(df: pd.DataFrame, anchors: pd.DataFrame, name: str = "authors' code, IS") -> pd.DataFrame:
    """The study's rows with the authors' curves (:func:`is_core.parity.load_anchors`) appended as one
    more ``candidate`` (their evaluation return and mean Q; they record no saturation)."""
    a = anchors[anchors["step"] <= df["step"].max()] if len(df) else anchors
    a = a.assign(candidate=name, scheme="is")[["candidate", "scheme", "seed", "step", "eval_return", "q_mean"]]
    return pd.concat([df, a], ignore_index=True)
