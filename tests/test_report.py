"""The reproduction report's statistics and verdicts, on synthetic runs with known answers."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from is_core.report import QUALITATIVE, beats, difference_ci, final_per_seed, reproduction_table, similar


def runs(spec: dict, env="PP-N2-v0", steps=(1000, 2000, 3000, 4000)) -> pd.DataFrame:
    """``spec = {label: [per-seed final levels]}``; each run rises linearly to its level."""
    rows = []
    for label, levels in spec.items():
        for seed, level in enumerate(levels):
            for k, step in enumerate(steps):
                rows.append({"env": env, "label": label, "seed": seed, "step": step,
                             "eval_return": level * (k + 1) / len(steps)})
    return pd.DataFrame(rows)


def test_final_per_seed_averages_the_last_evaluations():
    df = runs({"IS": [4.0, 8.0]})
    # last 2 of 4 evaluations: levels * (3/4 + 4/4) / 2
    assert final_per_seed(df, "PP-N2-v0", "IS", last=2) == pytest.approx([3.5, 7.0])
    assert final_per_seed(df, "PP-N2-v0", "MADDPG") is None


def test_difference_ci_is_welch():
    a, b = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.5, 1.0, 1.5])
    d, lo, hi = difference_ci(a, b)
    se = np.sqrt(a.var(ddof=1) / 3 + b.var(ddof=1) / 4)
    dof = se**4 / ((a.var(ddof=1) / 3) ** 2 / 2 + (b.var(ddof=1) / 4) ** 2 / 3)
    assert d == pytest.approx(1.25)
    assert dof == pytest.approx(3.23, abs=0.01)  # Welch's fractional dof, used as it is (not rounded)
    from scipy import stats

    assert (hi - d) == pytest.approx(stats.t.ppf(0.975, dof) * se)
    assert 2.776 * se < hi - d < 3.182 * se  # between t_{0.975, 4} and t_{0.975, 3}
    assert (lo + hi) / 2 == pytest.approx(d)


def test_beats_and_similar_give_the_right_verdicts():
    clear = runs({"IS": [10.0, 10.5, 11.0], "MADDPG": [2.0, 2.5, 3.0]})
    assert beats(clear, "PP-N2-v0", "IS", "MADDPG")["verdict"] == "reproduced"
    assert beats(clear, "PP-N2-v0", "MADDPG", "IS")["verdict"] == "not reproduced"  # the interval lies below zero
    assert similar(clear, "PP-N2-v0", "IS", "MADDPG", margin=100.0)["verdict"] == "not reproduced"  # excludes zero
    overlap = runs({"IS": [2.0, 6.0, 4.0], "MADDPG": [3.0, 5.0, 4.5]})
    assert beats(overlap, "PP-N2-v0", "IS", "MADDPG")["verdict"] == "inconclusive"  # contains zero
    d, lo, hi = difference_ci(final_per_seed(overlap, "PP-N2-v0", "IS"), final_per_seed(overlap, "PP-N2-v0", "MADDPG"))
    # "performs like" needs the whole interval within the margin; without a margin it stays undecided
    assert similar(overlap, "PP-N2-v0", "IS", "MADDPG", margin=max(-lo, hi) + 0.01)["verdict"] == "reproduced"
    assert similar(overlap, "PP-N2-v0", "IS", "MADDPG", margin=max(-lo, hi) - 0.01)["verdict"] == "inconclusive"
    assert similar(overlap, "PP-N2-v0", "IS", "MADDPG")["verdict"] == "inconclusive"
    missing = beats(clear, "PP-N2-v0", "IS", "DIAL")
    assert missing["verdict"] == "not yet measured" and "DIAL" in missing["ours"]


def test_combine_reads_a_claim_over_several_parts():
    from is_core.report import combine

    def v(*verdicts):
        return combine([{"ours": x, "verdict": x} for x in verdicts])["verdict"]

    assert v("reproduced", "reproduced") == "reproduced"
    assert v("reproduced", "inconclusive") == "inconclusive"  # nothing contradicts it, not all decided
    assert v("reproduced", "not reproduced") == "partly reproduced"
    assert v("inconclusive", "not reproduced") == "not reproduced"
    assert v("reproduced", "not yet measured") == "partly measured: some reproduced"


def test_margin_is_a_share_of_the_random_to_heuristic_span():
    from is_core.report import SIMILAR_MARGIN, margin_of

    refs = {"PP-N2-v0": {"random": 6.1, "heuristic": 83.2}, "CN-N3-v0": {"random": -34.3, "heuristic": -20.3}}
    assert margin_of("PP-N2-v0", refs) == pytest.approx(SIMILAR_MARGIN * 77.1)
    assert margin_of("CN-N3-v0", refs) == pytest.approx(SIMILAR_MARGIN * 14.0)
    assert margin_of("TJ-N3-v0", refs) is None and margin_of("PP-N2-v0", None) is None


def test_reproduction_table_numbers_every_claim_and_judges_only_what_exists():
    df = runs({"IS": [10.0, 10.5, 11.0], "MADDPG": [2.0, 2.5, 3.0], "MADDPG-p": [1.0, 1.5, 2.0],
               "Comm-OA": [2.2, 2.4, 2.9]})
    refs = {"PP-N2-v0": {"random": 0.0, "heuristic": 100.0}}  # margin 10: Comm-OA - MADDPG lies within it
    t = reproduction_table(df, references=refs).set_index("#")
    assert t.index.tolist() == list(range(1, 23))
    assert t.loc[21, "claim"].endswith("PP-N2-v0") and t.loc[21, "verdict"] == "reproduced"
    assert t.loc[22, "verdict"] == "not yet measured"
    # Comm-OA like MADDPG: measured on PP-N2 only (reproduced there), the other tasks are missing
    assert t.loc[1, "verdict"] == "partly measured: some reproduced"
    # IS vs every baseline on PP-N2: MADDPG and Comm-OA measured (beaten), DIAL/TarMAC/ATOC missing
    assert t.loc[6, "verdict"] == "partly measured: some reproduced"
    assert t.loc[12, "verdict"] == t.loc[13, "verdict"] == QUALITATIVE
    assert (t.drop(index=[1, 6, 12, 13, 21])["verdict"] == "not yet measured").all()


def test_run_costs_reads_the_last_row_of_each_run():
    from is_core.experiments import run_costs

    rows = [{"run": "a", "env": "PP-N2-v0", "label": "IS", "seed": s, "step": st, "updates": st // 4, "wall_time_s": st / 10}
            for s in (0, 1, 2) for st in (1000, 2000)]
    rows += [{"run": "b", "env": "CN-N3-v0", "label": "MADDPG", "seed": 0, "step": 500, "updates": 125, "wall_time_s": 3600.0}]
    t = run_costs(pd.DataFrame(rows)).set_index("run")
    assert t.loc["a", "seeds"] == 3 and t.loc["a", "steps"] == 2000 and t.loc["a", "updates"] == 500
    assert t.loc["a", "wall_hours"] == pytest.approx(200 / 3600)
    assert t.loc["a", "env_steps_per_s"] == pytest.approx(3 * 2000 / 200)
    assert t.loc["b", "wall_hours"] == pytest.approx(1.0) and t.loc["b", "env_steps_per_s"] == pytest.approx(500 / 3600)


def test_results_leave_out_runs_that_have_not_finished(tmp_path):
    """A run still training (or killed) is not judged: its metrics stop before total_steps."""
    import shutil

    from is_core.config import preset
    from is_core.experiments import load_results
    from is_core.train import train

    cfg = preset("smoke", env="PP-N2-v0", scheme="maddpg", seeds=(0,), total_steps=400, warmup_steps=200,
                 eval_every=200, checkpoint_every=200, batch_size=16, eval_episodes=1, progress=False)
    train(cfg, tmp_path / "done")
    shutil.copytree(tmp_path / "done", tmp_path / "partial")
    metrics = (tmp_path / "partial" / "metrics.csv").read_text().splitlines()
    (tmp_path / "partial" / "metrics.csv").write_text("\n".join(metrics[:2]) + "\n")   # header + the row at step 200
    df = load_results(tmp_path)
    assert set(df["run"]) == {"done"} and df["step"].max() == 400


def test_table1_claims_need_clearly_larger_weights():
    from is_core.report import largest_weights

    cols = ["k", "k+1", "k+2", "k+3", "k+4"]
    paper = pd.Series([0.33, 0.18, 0.15, 0.14, 0.20], index=cols)
    assert largest_weights(paper, ("k", "k+4"))["verdict"] == "reproduced"
    assert largest_weights(paper, ("k", "k+1"))["verdict"] == "not reproduced"
    # uniform weights: rounding may put any two steps first; that is no evidence for the claim
    uniform = pd.Series([0.2004, 0.2003, 0.1998, 0.1997, 0.1998], index=cols)
    out = largest_weights(uniform, ("k", "k+1"))
    assert out["verdict"] == "not reproduced" and "uniform" in out["ours"]


def test_beyond_paper_rows_judge_each_is_run_by_its_interval():
    from is_core.report import beyond_paper_table

    ablation = pd.DataFrame([
        {"env": "PP-N2-v0", "label": "IS (authors, 100k)", "variant": "zeroed", "intact": 10.0, "drop": 5.8, "low": 0.4, "high": 11.1, "n_seeds": 3},
        {"env": "PP-N2-v0", "label": "IS (paper, 100k)", "variant": "zeroed", "intact": 5.8, "drop": 0.4, "low": -1.6, "high": 2.4, "n_seeds": 3},
        {"env": "PP-N2-v0", "label": "IS (paper, 100k)", "variant": "shuffled", "intact": 5.8, "drop": 9.0, "low": 8.0, "high": 10.0, "n_seeds": 3},
        {"env": "PP-N3-v0", "label": "IS (paper, 30k)", "variant": "zeroed", "intact": 2.0, "drop": 1.0, "low": 0.5, "high": 1.5, "n_seeds": 3},
        {"env": "PP-N3-v0", "label": "DIAL (paper, 30k)", "variant": "zeroed", "intact": 2.0, "drop": -1.0, "low": -1.5, "high": -0.5, "n_seeds": 3},
    ])
    reading = pd.DataFrame([{"run": "r", "most_attended_k": 4, "best_predicted_k": 1, "farthest_k": 4, "farthest_attention": 0.21,
                             "farthest_observation_ratio": 1.1, "reading_holds": False}])
    t = beyond_paper_table(ablation, reading)
    assert t["verdict"].tolist() == ["holds for some runs", "holds", "not shown"]
    assert "drop 5.80 [0.40, 11.10]" in t.loc[0, "ours"] and "shuffled" not in t.loc[0, "ours"]
    assert "DIAL" not in t.loc[1, "ours"]
    assert beyond_paper_table(pd.DataFrame()).empty


def test_verdict_table_has_one_row_per_measured_comparison_with_its_effect():
    from is_core.report import difference_ci, unmeasured_claims, verdict_table

    df = runs({"IS": [10.0, 10.5, 11.0], "MADDPG": [2.0, 2.5, 3.0], "MADDPG-p": [1.0, 1.5, 2.0],
               "Comm-OA": [2.2, 2.4, 2.9]})
    v = verdict_table(df, references={"PP-N2-v0": {"random": 0.0, "heuristic": 100.0}})
    assert list(v.columns) == ["#", "claim", "verdict", "setting", "comparison", "effect", "budget"]
    # measured on PP-N2 only: claim 1 (Comm-OA vs MADDPG), claim 6 (IS vs the two baselines with runs), claim 21
    assert v["#"].tolist() == [1, 6, 6, 21]
    assert set(v["setting"]) == {"PP-N2-v0"}
    row = v[v["#"] == 21].iloc[0]
    d, lo, hi = difference_ci(final_per_seed(df, "PP-N2-v0", "IS"), final_per_seed(df, "PP-N2-v0", "MADDPG-p"))
    assert row["comparison"] == "IS minus MADDPG-p" and row["verdict"] == "reproduced"
    assert row["effect"] == f"{d:+.2f} [{lo:.2f}, {hi:.2f}] (reproduced)"
    assert row["budget"] == "4,000 steps, 3/3 seeds"
    # claim 6 is only partly measured (DIAL, TarMAC, ATOC have no run): its parts hold, the claim is not reproduced yet
    assert set(v[v["#"] == 6]["verdict"]) == {"partly measured: some reproduced"}
    assert v[v["#"] == 1]["effect"].iloc[0].endswith("(reproduced)")  # Comm-OA ~ MADDPG: the interval is within +-10
    assert verdict_table(df)[lambda x: x["#"] == 1]["effect"].iloc[0].endswith("(inconclusive)")  # no margin known
    left = unmeasured_claims(df, references={"PP-N2-v0": {"random": 0.0, "heuristic": 100.0}})
    assert left["qualitative"] == [12, 13]
    assert 2 in left["not yet measured"] and 6 not in left["not yet measured"] and 21 not in left["not yet measured"]
    assert sorted(left["not yet measured"] + left["qualitative"] + sorted(set(v["#"]))) == list(range(1, 23))


def test_coverage_table_says_which_settings_meet_the_bar_and_what_the_others_lack():
    from is_core.report import coverage_table

    six = ("MADDPG", "DIAL", "TarMAC", "Comm-OA", "ATOC", "IS")
    steps = (25_000, 50_000, 75_000, 100_000)
    full = runs({lab: [10.0, 11.0, 12.0, 13.0, 14.0] for lab in six}, env="PP-N2-v0", steps=steps)
    # PP-N3: IS learned nothing (its interval reaches down to random actions), one scheme missing
    weak = runs({**{lab: [10.0, 11.0, 12.0, 13.0, 14.0] for lab in six[:4]}, "IS": [0.0, 1.0, 2.0, 3.0, 4.0]},
                env="PP-N3-v0", steps=steps)
    short = runs({lab: [10.0, 11.0, 12.0] for lab in six}, env="TJ-N3-v0", steps=(25_000, 50_000))
    refs = {e: {"random": 1.0, "heuristic": 20.0} for e in ("PP-N2-v0", "PP-N3-v0", "TJ-N3-v0")}
    t = coverage_table(pd.concat([full, weak, short]), refs, envs=("PP-N2-v0", "PP-N3-v0", "TJ-N3-v0")).set_index("setting")
    assert t.loc["PP-N2-v0", "bar"] == "met" and t.loc["PP-N2-v0", "schemes stored"] == "6/6"
    assert t.loc["PP-N2-v0", "MADDPG above random"].startswith("yes: ")
    assert t.loc["PP-N3-v0", "schemes stored"] == "5/6" and t.loc["PP-N3-v0", "IS above random"].startswith("no: ")
    assert t.loc["PP-N3-v0", "bar"] == "not met: 1 scheme(s) not stored; IS not above random"
    assert t.loc["TJ-N3-v0", "fewest seeds"] == 3 and t.loc["TJ-N3-v0", "fewest steps"] == 50_000
    assert t.loc["TJ-N3-v0", "bar"] == "not met: 3 < 5 seeds; 50,000 < 100,000 steps"
    # CN-N3: four schemes at 100,000 steps, DIAL and TarMAC at 50,000: the bar names the two
    mixed = pd.concat([runs({lab: [10.0, 11.0, 12.0, 13.0, 14.0] for lab in six if lab not in ("DIAL", "TarMAC")}, env="CN-N3-v0",
                            steps=steps),
                       runs({lab: [10.0, 11.0, 12.0, 13.0, 14.0] for lab in ("DIAL", "TarMAC")}, env="CN-N3-v0", steps=(25_000, 50_000))])
    m = coverage_table(mixed, {"CN-N3-v0": {"random": 1.0, "heuristic": 20.0}}, envs=("CN-N3-v0",)).set_index("setting")
    assert m.loc["CN-N3-v0", "bar"] == "not met: DIAL, TarMAC at 50,000 < 100,000 steps"


def _run_rows(run: str, label: str, seeds, steps, value, env="PP-N2-v0") -> list[dict]:
    """Rows of one stored run: ``value(seed, step)`` as the evaluation return."""
    return [{"env": env, "label": label, "run": run, "seed": s, "step": t, "eval_return": float(value(s, t))}
            for s in seeds for t in steps]


def test_two_schemes_are_compared_at_the_steps_both_reached():
    """IS trained to 8,000 steps, MADDPG to 4,000: the verdict reads IS's evaluations up to 4,000
    (equal to MADDPG's there), not its later ones (far above), and says so in its budget."""
    from is_core.report import common_budget, final_pair, verdict_table

    grid = range(1000, 8001, 1000)
    df = pd.DataFrame(_run_rows("is", "IS", range(5), grid, lambda s, t: s + (0 if t <= 4000 else 100))
                      + _run_rows("m", "MADDPG", range(5), grid[:4], lambda s, t: s + 0.5 * (s % 2)))
    assert common_budget(df, "PP-N2-v0", ["IS", "MADDPG"]) == 4000
    assert common_budget(df, "PP-N2-v0", ["IS", "DIAL"]) is None
    xa, xb, budget = final_pair(df, "PP-N2-v0", "IS", "MADDPG")
    assert budget == 4000 and xa == pytest.approx([0, 1, 2, 3, 4])        # IS's evaluations at 2,000-4,000
    assert final_per_seed(df, "PP-N2-v0", "IS") == pytest.approx([100, 101, 102, 103, 104])  # alone: its own last ones
    result = beats(df, "PP-N2-v0", "IS", "MADDPG")
    assert result["verdict"] == "inconclusive" and "4,000 steps" in result["ours"]
    assert result["parts"][0]["budget"].startswith("4,000 steps")
    # "H=7 trains more slowly": the first half of the evaluations up to 4,000 steps for both
    from is_core.report import _slower

    slow = _slower(df, "PP-N2-v0", "MADDPG", ("IS",))
    assert slow["parts"][0]["budget"].startswith("first 2,000 steps")
    d = slow["parts"][0]["effect"]
    assert d == pytest.approx(np.mean(range(5)) - np.mean([s + 0.5 * (s % 2) for s in range(5)]))
    budgets = verdict_table(df)["budget"]
    assert len(budgets) and budgets.str.match(r"(4,000 steps|first 2,000 steps), ").all()


def test_a_seed_stored_by_two_runs_counts_once_from_the_longest():
    """A 50,000-step run and the longer run that continued it hold the same seeds: the comparison
    reads each seed once, from the longer run; of two runs of equal length (a 3-seed run beside the
    5-seed one) the one with more seeds."""
    from is_core.report import at_equal_steps, final_pair, one_run_per_seed

    df = pd.DataFrame(_run_rows("is_short", "IS", range(3), (1000, 2000), lambda s, t: -50)      # differs: must not count
                      + _run_rows("is_long", "IS", range(3), (1000, 2000, 3000, 4000), lambda s, t: s)
                      + _run_rows("m3", "MADDPG", range(3), (1000, 2000, 3000, 4000), lambda s, t: 7)
                      + _run_rows("m5", "MADDPG", range(5), (1000, 2000, 3000, 4000), lambda s, t: 1))
    kept = one_run_per_seed(df)
    assert set(kept["run"]) == {"is_long", "m5"} and len(kept) == 3 * 4 + 5 * 4
    g, budget = at_equal_steps(df, "PP-N2-v0", ["IS", "MADDPG"])
    assert budget == 4000 and not (g["eval_return"] == -50).any()
    xa, xb, _ = final_pair(df, "PP-N2-v0", "IS", "MADDPG")
    assert xa == pytest.approx([0, 1, 2]) and xb == pytest.approx([1] * 5)
    bare = df.drop(columns="run")
    assert one_run_per_seed(bare) is bare  # no run column: returned as it is


def test_a_seeds_final_and_early_performance_read_one_run_never_an_average_of_two():
    """A 100,000-step run retrained from the start can differ from the stored 50,000-step run of
    the same seeds (measured on PP N=4, where the float rounding of the first updates differed): a seed's
    final and early performance come from the longest run alone, not from the mean of the two
    runs' evaluations at the steps both hold."""
    from is_core.report import early_per_seed, final_per_seed

    df = pd.DataFrame(_run_rows("is_50k", "IS", range(3), (1000, 2000, 3000, 4000), lambda s, t: 100)
                      + _run_rows("is_100k", "IS", range(3), tuple(range(1000, 9000, 1000)), lambda s, t: s))
    assert final_per_seed(df, "PP-N2-v0", "IS") == pytest.approx([0, 1, 2])
    assert early_per_seed(df, "PP-N2-v0", "IS") == pytest.approx([0, 1, 2])  # 1,000-4,000 steps: both runs hold them
    # cut at 4,000 steps both runs end there with 3 seeds: the tie goes to the first name, never to 50.5
    assert final_per_seed(df[df["step"] <= 4000], "PP-N2-v0", "IS") == pytest.approx([0, 1, 2])


def _curve_runs(env="PP-N2-v0", label="MADDPG", slope=1.0, seeds=(0, 1, 2), steps=10, run="a", offset=0.0):
    rows = [{"env": env, "label": label, "seed": s, "step": k * 1000, "run": run,
             "eval_return": slope * k + s + offset} for s in seeds for k in range(1, steps + 1)]
    return pd.DataFrame(rows)


def test_the_gain_over_the_second_half_and_the_trend_of_each_stored_curve():
    from is_core.report import gain_by_seed, trend_table

    rising = _curve_runs(label="MADDPG", slope=1.0)
    falling = _curve_runs(label="IS", slope=-2.0)
    noisy = _curve_runs(label="DIAL", slope=0.0)
    noisy.loc[noisy["seed"] == 1, "eval_return"] += noisy.loc[noisy["seed"] == 1, "step"] / 1000  # one seed rises
    noisy.loc[noisy["seed"] == 2, "eval_return"] -= noisy.loc[noisy["seed"] == 2, "step"] / 1000  # one falls
    shorter = _curve_runs(label="MADDPG", slope=10.0, seeds=(0,), steps=6, run="b")  # a shorter run of seed 0: not read
    df = pd.concat([rising, falling, noisy, shorter], ignore_index=True)
    # final (steps 8-10k: mean 9 + seed) minus the three evaluations ending at 5,000 steps (mean 4 + seed)
    assert gain_by_seed(df, "PP-N2-v0", "MADDPG").tolist() == [5.0, 5.0, 5.0]
    assert gain_by_seed(df, "PP-N2-v0", "IS").tolist() == [-10.0, -10.0, -10.0]
    assert gain_by_seed(df, "PP-N2-v0", "IS", fraction=0.8).tolist() == [-4.0, -4.0, -4.0]  # from steps 6-8k
    assert gain_by_seed(df, "PP-N2-v0", "ATOC") is None
    t = trend_table(df, envs=["PP-N2-v0"], schemes=["MADDPG", "DIAL", "IS", "ATOC"]).set_index("scheme")
    assert t["trend"].to_dict() == {"MADDPG": "rising", "DIAL": "flat or undecided", "IS": "falling"}
    assert t.loc["MADDPG", "gain"] == "+5.0 [5.0, 5.0]" and t.loc["MADDPG", "steps"] == 10_000
    assert t.loc["DIAL", "mean"] == pytest.approx(0.0) and t.loc["DIAL", "low"] < 0 < t.loc["DIAL", "high"]
    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        gain_by_seed(df, "PP-N2-v0", "MADDPG", fraction=1.0)
    from is_core.report import trend_grid

    grid = trend_grid(t.reset_index(), envs=["PP-N2-v0", "CN-N3-v0"], schemes=["MADDPG", "IS", "DIAL"])
    assert grid.columns.tolist() == ["MADDPG", "IS", "DIAL"] and grid.index.tolist() == ["PP-N2-v0", "CN-N3-v0"]
    assert grid.loc["PP-N2-v0", "MADDPG"] == "+5.0 [5.0, 5.0] rising at 10,000"
    assert grid.loc["PP-N2-v0", "IS"].endswith(" falling at 10,000") and grid.loc["PP-N2-v0", "DIAL"].endswith(" flat or undecided at 10,000")
    assert (grid.loc["CN-N3-v0"] == "not stored").all()


def test_retrain_pairs_counts_the_seeds_a_longer_run_repeated_and_compares_at_the_shorter_budget():
    """A 4,000-step run beside the 8,000-step run that retrained it: seeds 0 and 1 logged the same
    numbers (a continued run, or a bit-for-bit retrain), seed 2 did not; the pair is compared at
    4,000 steps on the last three evaluations, retrained minus stored. A run with other seeds, or no
    longer run, makes no pair."""
    from is_core.report import quote, quote_difference, retrain_pairs

    def run(name, levels, steps):
        df = runs({"IS": levels}, steps=steps)
        return df.assign(run=name, recipe="short", critic_loss=1.0, q_mean=2.0, actor_loss=-1.0)

    short = run("short", [4.0, 8.0, 6.0], (1000, 2000, 3000, 4000))
    long = run("long", [4.0, 8.0, 6.0], (1000, 2000, 3000, 4000))
    long.loc[long["seed"] == 2, "eval_return"] += 3.0  # seed 2 parted from the stored run
    long = pd.concat([long, long[long["step"] == 4000].assign(step=8000, eval_return=50.0)], ignore_index=True)
    other = run("other_seeds", [1.0, 2.0], (1000, 2000, 3000, 4000)).assign(seed=lambda d: d["seed"] + 7)
    t = retrain_pairs(pd.concat([short, long, other], ignore_index=True))
    assert len(t) == 1
    row = t.iloc[0]
    assert (row["env"], row["label"], row["budget"], row["seeds"], row["same_seeds"]) == ("PP-N2-v0", "IS", 4000, 3, 2)
    old = final_per_seed(short, "PP-N2-v0", "IS")
    new = final_per_seed(long[long["step"] <= 4000], "PP-N2-v0", "IS")
    assert new[2] == pytest.approx(old[2] + 3.0) and new[:2] == pytest.approx(old[:2])
    assert (row["stored"], row["retrained"], row["difference"]) == (quote(old), quote(new), quote_difference(new, old))
    assert row["contains_zero"]  # +1.0 against three seeds spread from 3 to 6
    # a longer run that moved every seed far makes a difference told apart from zero
    far = long.assign(eval_return=lambda d: d["eval_return"] + 100.0)
    row = retrain_pairs(pd.concat([short, far], ignore_index=True)).iloc[0]
    assert row["same_seeds"] == 0 and not row["contains_zero"]
    assert retrain_pairs(short).empty and list(retrain_pairs(pd.DataFrame()).columns)[:3] == ["env", "label", "budget"]
    # two longer runs of the same seeds: a pair each, and the two longer ones a pair at their own budget
    longest = far.assign(run="longest")
    longest = pd.concat([longest, longest[longest["step"] == 8000].assign(step=16000)], ignore_index=True)
    both = retrain_pairs(pd.concat([short, long, longest], ignore_index=True))
    assert sorted(zip(both["budget"], both["same_seeds"])) == [(4000, 0), (4000, 2), (8000, 0)]


def test_retrain_pairs_counts_a_retrain_and_its_own_continuation_once():
    """A stored run, its retrain, and the retrain continued to a longer budget (the same numbers up
    to the retrain's budget): against the stored run the two longer runs are one pair (the shorter
    one's), and the continuation is paired with the retrain it continued, every seed the same."""
    from is_core.report import retrain_pairs

    def run(name, levels, steps):
        df = runs({"IS": levels}, steps=steps)
        return df.assign(run=name, recipe="short", critic_loss=1.0, q_mean=2.0, actor_loss=-1.0)

    stored = run("stored", [4.0, 8.0, 6.0], (1000, 2000, 3000, 4000))
    retrain = run("retrain", [4.0, 8.0, 6.0], (1000, 2000, 3000, 4000, 5000, 6000, 7000, 8000))
    retrain["eval_return"] += retrain["seed"] * 0.5 + 0.25  # every seed parted from the stored run
    tail = retrain[retrain["step"] == 8000]
    continued = pd.concat([retrain] + [tail.assign(step=s, eval_return=tail["eval_return"] + s / 1000) for s in (9000, 10000)],
                          ignore_index=True).assign(run="continued")
    t = retrain_pairs(pd.concat([stored, retrain, continued], ignore_index=True))
    assert sorted(zip(t["budget"], t["same_seeds"])) == [(4000, 0), (8000, 3)]
    # a continuation that differs from the retrain before the stored run's budget is a pair of its own
    other = continued.assign(run="other", eval_return=lambda d: d["eval_return"] + 1.0)
    t = retrain_pairs(pd.concat([stored, retrain, other], ignore_index=True))
    assert sorted(zip(t["budget"], t["same_seeds"])) == [(4000, 0), (4000, 0), (8000, 0)]


def test_observability_table_reads_both_tasks_at_the_steps_both_reached_with_welch_and_normalised_gaps():
    """IS to 8,000 steps on the fully observable task (far above after 4,000) and to 4,000 partially
    observable; MADDPG on the fully observable task only. The gap reads IS up to 4,000 steps on both
    tasks, is Welch's interval of partially minus fully, and its normalised form maps each task's
    return between its own random and heuristic returns; MADDPG, stored on one task, has no row."""
    from is_core.report import observability_table

    grid = range(1000, 8001, 1000)
    df = pd.DataFrame(_run_rows("fo", "IS", range(5), grid, lambda s, t: s + (0 if t <= 4000 else 100), env="PP-N3-v0")
                      + _run_rows("po", "IS", range(5), grid[:4], lambda s, t: 10 + 2 * s, env="PP-N3-PO-v0")
                      + _run_rows("m", "MADDPG", range(5), grid, lambda s, t: s, env="PP-N3-v0"))
    refs = {"PP-N3-v0": {"random": 0.0, "heuristic": 20.0}, "PP-N3-PO-v0": {"random": 0.0, "heuristic": 10.0}}
    t = observability_table(df, ["MADDPG", "IS"], references=refs)
    assert list(t["scheme"]) == ["IS"]
    row = t.iloc[0]
    fo, po = np.arange(5.0), 10 + 2 * np.arange(5.0)
    d, lo, hi = difference_ci(po, fo)
    assert row["steps"] == 4000 and row["seeds"] == 5
    assert (row["gap"], row["low"], row["high"]) == pytest.approx((12.0, lo, hi)) and d == pytest.approx(12.0)
    assert row["partially minus fully"] == f"+12.0 [{lo:.1f}, {hi:.1f}]" and lo > 0
    dn, lon, hin = difference_ci(po / 10, fo / 20)
    assert (row["gap_normalised"], row["low_normalised"], row["high_normalised"]) == pytest.approx((dn, lon, hin))
    assert dn == pytest.approx(1.4 - 0.1)
    assert "gap_normalised" not in observability_table(df, ["IS"]).columns


def test_welch_power_matches_a_simulation_and_seeds_to_decide_is_the_smallest_that_reaches_it():
    from scipy import stats

    from is_core.report import seeds_to_decide, welch_power

    rng = np.random.default_rng(0)
    d, sa, sb, n = 10.0, 12.0, 8.0, 8
    hits = [stats.ttest_ind(rng.normal(d, sa, n), rng.normal(0, sb, n), equal_var=False).pvalue < 0.05 for _ in range(4000)]
    assert welch_power(d, sa, sb, n) == pytest.approx(np.mean(hits), abs=0.025)
    assert welch_power(0.0, sa, sb, n) == pytest.approx(0.05, abs=0.005)  # no difference: the test's size
    # observed samples whose difference and spreads are exactly d, sa and sb (for n = 5)
    z = np.array([-1.2649111, -0.6324555, 0.0, 0.6324555, 1.2649111])  # mean 0, sample sd 1
    a, b = d + sa * z, sb * z
    k = seeds_to_decide(a, b)
    assert welch_power(d, sa, sb, k) >= 0.8 > welch_power(d, sa, sb, k - 1)
    assert seeds_to_decide(a, a) is None and seeds_to_decide(a, b, power=0.5) < k
    with pytest.raises(ValueError, match="at least 2 seeds"):
        welch_power(d, sa, sb, 1)
