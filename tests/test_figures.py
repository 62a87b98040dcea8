"""The figure helpers draw what they are given: every label, the bands, the references."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from is_core.figures import plot_learning_curves  # noqa: E402


def curves(env, label, level, steps=(1000, 2000, 3000)):
    return pd.DataFrame({"env": env, "label": label, "step": list(steps), "mean": [level * (k + 1) for k in range(len(steps))],
                         "low": [level * (k + 1) - 1 for k in range(len(steps))],
                         "high": [level * (k + 1) + 1 for k in range(len(steps))], "n_seeds": 3})


def test_learning_curves_legend_lists_every_label_of_every_panel_and_keeps_the_scale():
    df = pd.concat([curves("PP-N2-v0", "MADDPG", 1.0), curves("PP-N2-v0", "IS", 1.5), curves("CN-N3-v0", "DIAL", -10.0)])
    refs = {"PP-N2-v0": {"random": 6.1, "heuristic": 83.2}, "CN-N3-v0": {"random": -34.3, "heuristic": -20.0}}
    fig = plot_learning_curves(df, ["PP-N2-v0", "PP-N3-v0", "CN-N3-v0"], references=refs)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["MADDPG", "IS", "random", "DIAL", "heuristic"]  # PP's heuristic is off its scale
    pp, empty, cn = fig.axes[:3]
    # PP: the heuristic (83.2) is far above the curves (1..4.5) and the random line: written, not drawn
    assert pp.get_ylim()[1] < 20
    assert any("heuristic: 83.2" in t.get_text() for t in pp.texts)
    assert [ln.get_ydata()[0] for ln in pp.lines if ln.get_linestyle() == "--"] == [6.1]
    # CN: both references are within range and drawn; the panel's curve is the given means
    assert sorted(ln.get_ydata()[0] for ln in cn.lines if ln.get_linestyle() == "--") == [-34.3, -20.0]
    assert np.allclose(cn.lines[0].get_ydata(), [-10.0, -20.0, -30.0])
    assert len(cn.collections) == 1  # the 95% band
    assert any(t.get_text() == "no stored run" for t in empty.texts)
    plt.close(fig)


def test_plot_diagnostics_draws_one_line_per_run_and_leaves_missing_columns_empty():
    import matplotlib

    matplotlib.use("Agg")
    from is_core.figures import plot_diagnostics

    df = pd.DataFrame({"run": ["a"] * 4 + ["b"] * 4, "seed": [0, 1, 0, 1] * 2, "step": [1, 1, 2, 2] * 2,
                       "eval_return": [1.0, 3.0, 2.0, 4.0, 0, 0, 1, 1], "action_saturation": [0.1, 0.3, 0.2, 0.4] + [float("nan")] * 4,
                       "q_mean": [1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]})
    fig = plot_diagnostics(df)
    ret, sat, q = fig.axes[:3]
    assert len(ret.lines) == 2 and len(q.lines) == 2
    assert len(sat.lines) == 1  # run b stored no saturation
    assert list(ret.lines[0].get_ydata()) == [2.0, 3.0]  # the mean over seeds per step


def test_no_stored_run_at_all_gives_empty_curves_and_six_empty_panels():
    from is_core.experiments import learning_curves

    c = learning_curves(pd.DataFrame())
    assert c.empty and list(c.columns) == ["env", "label", "step", "mean", "low", "high", "n_seeds"]
    envs = ["PP-N2-v0", "PP-N3-v0", "PP-N4-v0", "CN-N3-v0", "TJ-N3-v0", "TJ-N4-v0"]
    from is_core.report import FIG3_PANELS

    fig = plot_learning_curves(c, envs, references={e: {"random": 0.0} for e in envs}, ncols=3, panels=FIG3_PANELS)
    assert len(fig.axes) == 6 and [a.get_title() for a in fig.axes] == [  # the paper's 2 x 3 layout
        "(a) PP, N = 2", "(b) PP, N = 3", "(c) PP, N = 4", "(d) CN, N = 3", "(e) TJ, N = 3", "(f) TJ, N = 4"]
    assert all(any(t.get_text() == "no stored run" for t in a.texts) for a in fig.axes)
    plt.close(fig)


def test_learning_curves_count_a_seed_stored_by_two_runs_once():
    """A 3-seed run beside the 5-seed run of the same label holds seeds 0-2 twice; the interval is
    over the 5 seeds, as if only the 5-seed run were stored."""
    from is_core.experiments import learning_curves, mean_ci95

    values = [1.0, 4.0, 2.0, 8.0, 5.0]
    rows = [{"env": "PP-N3-v0", "label": "MADDPG", "run": run, "seed": s, "step": 1000, "eval_return": values[s]}
            for run, seeds in (("five", range(5)), ("three", range(3))) for s in seeds]
    c = learning_curves(pd.DataFrame(rows))
    assert len(c) == 1 and c["n_seeds"].iloc[0] == 5
    assert (c["mean"].iloc[0], c["low"].iloc[0], c["high"].iloc[0]) == pytest.approx(mean_ci95(values))


def test_panel_titles_name_the_setting_as_the_paper_does():
    from is_core.envs import parse_id
    from is_core.figures import setting_title
    from is_core.report import FIG3_PANELS

    assert parse_id("PP-N3-PO-v0") == ("PP", 3, True) and parse_id("TJ-N4-v0") == ("TJ", 4, False)
    assert parse_id("custom-env") is None
    assert setting_title("PP-N3-PO-v0") == "PP, N = 3, partially observable"
    assert setting_title("TJ-N4-v0", "f") == "(f) TJ, N = 4"
    assert setting_title("custom-env") == "custom-env"
    df = pd.concat([curves("PP-N4-v0", "MADDPG", 1.0), curves("CN-N3-v0", "IS", -10.0)])
    fig = plot_learning_curves(df, ["PP-N4-v0", "CN-N3-v0"], panels=FIG3_PANELS, titles={"CN-N3-v0": "mine"})
    assert [ax.get_title() for ax in fig.axes[:2]] == ["(c) PP, N = 4", "mine"]
    plt.close(fig)
    # the legend lists the schemes in the paper's order, whatever order the curves come in
    df = pd.concat([curves("PP-N2-v0", lab, 1.0) for lab in ("ATOC", "IS (H=3)", "Comm-OA", "IS", "MADDPG", "DIAL")])
    fig = plot_learning_curves(df, ["PP-N2-v0"])
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["MADDPG", "DIAL", "Comm-OA", "ATOC", "IS", "IS (H=3)"]
    plt.close(fig)


def test_step_ticks_read_in_thousands_and_millions():
    from is_core.figures import step_label

    assert [step_label(x) for x in (0, 500, 50_000, 200_000, 1_500_000, 3_000_000)] == ["0", "500", "50k", "200k", "1.5M", "3M"]
