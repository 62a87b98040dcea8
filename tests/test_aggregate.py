"""The aggregate view (rliable): normalisation, the score matrices, IQM and probability of improvement."""
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from is_core import aggregate

REFS = {"A-v0": {"random": 2.0, "heuristic": 12.0}, "B-v0": {"random": -10.0, "heuristic": -5.0}}


def _runs(values: dict) -> pd.DataFrame:
    """``values[(env, label)] = [final return per seed]``, stored as three equal evaluations."""
    rows = []
    for (env, label), xs in values.items():
        for seed, x in enumerate(xs):
            for step in (1000, 2000, 3000):
                rows.append({"env": env, "label": label, "seed": seed, "step": step, "eval_return": x})
    return pd.DataFrame(rows)


def test_normalised_maps_references_to_zero_and_one():
    assert aggregate.normalised(2.0, 2.0, 12.0) == 0.0
    assert aggregate.normalised(12.0, 2.0, 12.0) == 1.0
    assert aggregate.normalised(-7.5, -10.0, -5.0) == pytest.approx(0.5)  # negative rewards (CN, TJ)
    with pytest.raises(ValueError, match="equal"):
        aggregate.normalised(1.0, 3.0, 3.0)


def test_score_matrices_are_runs_by_common_settings():
    df = _runs({("A-v0", "IS"): [7, 12, 2], ("A-v0", "MADDPG"): [2, 2, 7],
                ("B-v0", "IS"): [-5, -10, -7.5], ("B-v0", "MADDPG"): [-10, -10, -10],
                ("C-v0", "IS"): [1, 1, 1]})  # C has no MADDPG run: not a common setting
    scores, envs = aggregate.score_matrices(df, ["IS", "MADDPG"], REFS)
    assert envs == ["A-v0", "B-v0"]
    np.testing.assert_allclose(scores["IS"], [[0.5, 1.0], [1.0, 0.0], [0.0, 0.5]])
    np.testing.assert_allclose(scores["MADDPG"], [[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])


def test_score_matrices_keep_the_seeds_a_label_has_on_every_setting_and_refuse_missing_references():
    df = _runs({("A-v0", "IS"): [7, 12, 2], ("B-v0", "IS"): [-5, -10]})  # B stored with seeds 0-1 only
    scores, _ = aggregate.score_matrices(df, ["IS"], REFS)
    np.testing.assert_allclose(scores["IS"], [[0.5, 1.0], [1.0, 0.0]])  # seed 2 of A is left out
    with pytest.raises(ValueError, match="references"):
        aggregate.score_matrices(_runs({("Z-v0", "IS"): [1, 2]}), ["IS"], REFS)
    disjoint = pd.concat([_runs({("A-v0", "IS"): [7]}), _runs({("B-v0", "IS"): [-5, -6]}).query("seed == 1")])
    with pytest.raises(ValueError, match="no seed in common"):
        aggregate.score_matrices(disjoint, ["IS"], REFS)


def test_iqm_is_the_quarter_trimmed_mean_with_an_interval_around_it():
    rng = np.random.default_rng(0)
    scores = {"IS": rng.random((8, 3)), "MADDPG": rng.random((8, 3)) * 0.5}
    t = aggregate.iqm_table(scores, reps=500).set_index("label")
    for lab, s in scores.items():
        assert t.loc[lab, "iqm"] == pytest.approx(stats.trim_mean(s.ravel(), 0.25))
        assert t.loc[lab, "low"] <= t.loc[lab, "iqm"] <= t.loc[lab, "high"]
        assert (t.loc[lab, "runs"], t.loc[lab, "settings"]) == (8, 3)
    # the bootstrap is seeded: the same intervals on every build
    pd.testing.assert_frame_equal(aggregate.iqm_table(scores, reps=500), aggregate.iqm_table(scores, reps=500))


def test_probability_of_improvement_known_cases():
    hi, lo = np.full((5, 2), 1.0) + np.arange(5)[:, None] * 0.01, np.zeros((5, 2)) + np.arange(5)[:, None] * 0.01
    t = aggregate.improvement_table({"IS": hi, "MADDPG": lo, "Same": hi.copy()}, reps=300).set_index("baseline")
    assert t.loc["MADDPG", "probability"] == 1.0 and t.loc["MADDPG", "low"] == 1.0  # every IS run beats every MADDPG run
    assert t.loc["Same", "probability"] == 0.5  # identical scores: no improvement
    assert set(t.index) == {"MADDPG", "Same"}


def test_aggregate_view_leaves_out_labels_without_runs():
    df = _runs({("A-v0", "IS"): [12, 11, 10], ("A-v0", "MADDPG"): [2, 3, 4]})
    iqm, imp, envs = aggregate.aggregate_view(df, ["MADDPG", "DIAL", "IS"], REFS, reps=300)
    assert envs == ["A-v0"] and iqm["label"].tolist() == ["MADDPG", "IS"]
    assert imp["baseline"].tolist() == ["MADDPG"] and imp["probability"].iloc[0] == 1.0
    assert iqm.set_index("label").loc["IS", "iqm"] == pytest.approx(0.9)  # (11 - 2) / 10: the middle seed


def test_bootstrap_leaves_numpys_global_generator_as_it_was():
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    aggregate.iqm_table({"IS": np.arange(12.0).reshape(4, 3)}, reps=50)
    assert np.random.random() == expected


def test_score_matrices_score_every_label_of_a_setting_at_the_same_steps():
    """On A, IS was trained to 6,000 steps and MADDPG to 3,000: IS is scored on its evaluations up
    to 3,000 (return 7, score 0.5), not on its later ones (return 12, score 1)."""
    later = pd.DataFrame([{"env": "A-v0", "label": "IS", "seed": s, "step": t, "eval_return": 12.0}
                          for s in range(3) for t in (4000, 5000, 6000)])
    df = pd.concat([_runs({("A-v0", "IS"): [7, 7, 7], ("A-v0", "MADDPG"): [2, 2, 2]}), later], ignore_index=True)
    scores, envs = aggregate.score_matrices(df, ["IS", "MADDPG"], REFS)
    np.testing.assert_allclose(scores["IS"], [[0.5]] * 3)
    scores, _ = aggregate.score_matrices(df, ["IS"], REFS)  # alone, IS is scored at its own end
    np.testing.assert_allclose(scores["IS"], [[1.0]] * 3)


def test_the_two_statistics_equal_rliables_own_to_the_last_bit():
    """aggregate.iqm and aggregate.probability_of_improvement are rliable's metrics without scipy's
    per-call overhead: on random score matrices, with ties, equal columns and odd sizes, they
    give exactly rliable.metrics' values (==, not approx)."""
    from rliable import metrics

    rng = np.random.default_rng(0)
    cases = []
    for runs_x, runs_y, tasks in ((5, 5, 6), (3, 5, 1), (7, 4, 3), (1, 2, 2)):
        x = rng.normal(size=(runs_x, tasks))
        y = rng.normal(size=(runs_y, tasks))
        cases.append((x, y))
        cases.append((np.round(x, 1), np.round(y, 1)))                 # many ties
    same = rng.normal(size=(5, 3))
    cases.append((same, same.copy()))                                  # equal columns: 0.5 each
    for x, y in cases:
        assert aggregate.iqm(x) == metrics.aggregate_iqm(x)
        assert aggregate.probability_of_improvement(x, y) == metrics.probability_of_improvement(x, y)
    assert aggregate.probability_of_improvement(same, same) == 0.5
    assert aggregate.probability_of_improvement(np.array([[2.0], [3.0]]), np.array([[1.0], [2.0]])) == 0.875  # 3.5 of 4 pairs
