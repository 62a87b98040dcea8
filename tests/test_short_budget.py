"""The short-budget study's table, bar and run lookup (on hand-made metrics with known answers)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from is_core import short_budget as sb
from is_core import sweep
from is_core.experiments import run_name


def _rows(scheme, candidate, finals, steps=50_000, saturation=0.1):
    """Two evaluations per seed (at steps/2 and at steps) whose last returns are ``finals``."""
    rows = []
    for seed, final in enumerate(finals):
        for step, value in ((steps // 2, 0.0), (steps, final)):
            rows.append({"scheme": scheme, "candidate": candidate, "seed": seed, "step": step, "eval_return": value,
                         "action_saturation": saturation, "pre_tanh_abs": 2.0, "q_mean": 5.0 + seed})
    return rows


def test_every_candidate_maps_to_the_folder_suffix_the_sweep_writes():
    recipes = sb.candidate_recipes()
    assert set(recipes.values()) == set(sweep.SHORT_CANDIDATES)
    assert recipes[""] == "paper"  # the paper preset's maths have no suffix
    folders = {j.run_dir.name for j in sweep.jobs(["short-budget"], "book")}
    for recipe in recipes:
        assert any(name.endswith(f"__{recipe}") if recipe else "steps__seeds0-1-2-3-4" == name[-len("steps__seeds0-1-2-3-4"):]
                   for name in folders), recipe
    # and the screen's folder names are run_name of the configs, so study_results finds them by recipe
    assert all(j.run_dir.name == run_name(j.config) for j in sweep.jobs(["short-budget"], "book"))


def test_table_mean_interval_seeds_above_random_and_the_bar():
    random = 6.0
    df = pd.DataFrame(_rows("maddpg", "good", [14.0, 15.0, 16.0, 15.0, 15.0])
                      + _rows("maddpg", "paper", [2.0, 4.0, 6.0, 8.0, 10.0])
                      + _rows("maddpg", "saturated", [14.0, 15.0, 16.0, 15.0, 15.0], saturation=0.8)
                      + _rows("maddpg", "short", [20.0, 21.0], steps=30_000))
    t = sb.study_table(df, random).set_index("candidate")
    good = t.loc["good"]
    assert good["final_return"] == pytest.approx(15.0)
    half = 2.776 * np.std([14, 15, 16, 15, 15], ddof=1) / math.sqrt(5)  # t_{0.975, 4}
    assert good["low"] == pytest.approx(15.0 - half, rel=1e-3) and good["high"] == pytest.approx(15.0 + half, rel=1e-3)
    assert good["seeds_above_random"] == 5 and good["bar_met"] is True
    assert good["last3_return"] == pytest.approx(7.5)  # per seed the mean of its two evaluations (0 and the final)
    assert t.loc["paper", "seeds_above_random"] == 2  # 8 and 10 > 6; 6 is not above
    assert t.loc["paper", "bar_met"] is False
    assert t.loc["saturated", "bar_met"] is False  # returns pass, saturation 0.8 >= 0.5 fails
    assert t.loc["short", "bar_met"] is None and t.loc["short", "step"] == 30_000  # not judged before 50k
    assert t.loc["good", "q_mean"] == pytest.approx(7.0)
    assert sb.best_candidates(sb.study_table(df, random), k=2) == ["good", "saturated"]


def test_a_mean_above_the_bar_with_a_low_end_below_it_does_not_meet_it():
    t = sb.study_table(pd.DataFrame(_rows("is", "wide", [30.0, 0.0, 30.0, 0.0, 30.0])), 6.0)
    assert t.loc[0, "final_return"] == pytest.approx(18.0) and t.loc[0, "low"] < 12.0
    assert t.loc[0, "bar_met"] == False  # noqa: E712 (numpy bool)


def test_the_authors_curve_is_appended_up_to_the_study_length():
    df = pd.DataFrame(_rows("is", "paper", [1.0, 2.0]))
    anchors = pd.DataFrame({"source": "authors", "seed": [0, 0, 0], "step": [25_000, 50_000, 75_000],
                            "eval_return": [3.0, 4.0, 5.0], "train_return": 1.0, "q_mean": [1.0, 2.0, 3.0]})
    out = sb.with_authors(df, anchors)
    a = out[out["candidate"] == "authors' code, IS"]
    assert a["step"].tolist() == [25_000, 50_000] and a["eval_return"].tolist() == [3.0, 4.0]


def _resolves(name, env, scheme):
    from is_core.config import preset

    try:
        preset(name, env=env, scheme=scheme).resolve()
        return True
    except ValueError as e:
        return str(e)


def test_short_resolves_wherever_the_paper_preset_does_and_differs_only_by_its_levers():
    from is_core import envs
    from is_core.config import PRESETS, SHORT_RECIPE, recipe_fields, recipe_name
    from is_core.schemes import registered_schemes as scheme_names

    for env in envs.registered_ids():
        for scheme in scheme_names():
            assert _resolves("short", env, scheme) == _resolves("paper", env, scheme), (env, scheme)
    paper, short = recipe_fields(PRESETS["paper"]), recipe_fields(PRESETS["short"])
    assert {k for k in paper if paper[k] != short[k]} == set(SHORT_RECIPE) == {"action_reg", "update_after", "update_every"}
    assert recipe_name(PRESETS["short"]) == "short" and PRESETS["short"].action_reg == 1e-3
    assert PRESETS["short"].update_after == PRESETS["short"].warmup_steps == 10_000  # no gradient step in the warm-up
    assert PRESETS["short"].update_every == 2 and PRESETS["paper"].update_every == 4
    # the study's candidate with the same maths is the short recipe (its folder ends in __short)
    assert sb.candidate_recipes()["short"] == "reg-warmup-x2"
    assert sb.candidate_recipes()["action_reg=0.001+update_after=10000"] == "reg-warmup"
    assert sb.candidate_recipes()["action_reg=0.001"] == "action-reg"


def test_the_confirmation_compares_the_paper_preset_with_short_by_their_folder_suffixes():
    from is_core.config import PRESETS, TrainConfig, recipe_name

    recipes = sb.candidate_recipes(sb.confirm_candidates())
    assert recipes == {"": "paper", "short": "short"}
    cfg = TrainConfig.from_dict(dict(sb.confirm_candidates()["short"]), base=PRESETS["book"])
    assert recipe_name(cfg) == "short"
    folders = {j.run_dir.name for j in sweep.jobs(["short-budget-confirm"], "book")}
    assert folders == {f"{e}__maddpg__50000steps__seeds0-1-2{suffix}" for e in sb.CONFIRM_ENVS for suffix in ("", "__short")}


def test_the_confirmation_difference_is_taken_within_each_scheme():
    t = pd.DataFrame({"scheme": ["maddpg", "maddpg", "is", "is", "dial"], "candidate": ["paper", "short", "paper", "short", "paper"],
                      "final_return": [4.0, 40.0, 5.0, 30.0, 3.0]})
    out = sb.with_difference(t)
    assert out["difference"].tolist()[:4] == [36.0, 36.0, 25.0, 25.0]  # two schemes with the same candidates
    assert np.isnan(out["difference"].iloc[4])  # no short run of DIAL
