"""The stored runs of the book (book/results): small enough to keep in git, and their weights
evaluate to the returns they logged."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from is_core.runs import find_runs, load_config
from is_core.train import EVALUATION_PREFIX
from stored_checks import evaluation_matches_log  # tests/, on the path (conftest.py)

RESULTS = Path(__file__).resolve().parents[1] / "book" / "results"
#: the budget of book/results in git (git-ignored checkpoints and lock files are not stored)
LIMIT_MB = 100


def _stored_files():
    return [p for p in RESULTS.rglob("*") if p.is_file() and p.name != "checkpoint.pt" and p.suffix != ".lock"]


def test_the_stored_results_stay_under_their_budget():
    total = sum(p.stat().st_size for p in _stored_files()) / 2**20
    assert total < LIMIT_MB, f"book/results holds {total:.1f} MB (limit {LIMIT_MB} MB): store only evaluation weights"


def _finished():
    return [r for r in find_runs(RESULTS) if (r / "weights.pt").exists()]


def test_stored_weights_hold_only_what_evaluation_needs():
    for run in _finished():
        keys = torch.load(run / "weights.pt", map_location="cpu", weights_only=True).keys()
        assert keys and all(k.startswith(EVALUATION_PREFIX) for k in keys), run.name


def _one_run_per_scheme():
    runs = {}
    for run in sorted(_finished(), key=lambda r: r.name):
        runs.setdefault(load_config(run).scheme, run)
    return sorted(runs.items())


@pytest.mark.parametrize("scheme,run", _one_run_per_scheme(), ids=lambda x: x if isinstance(x, str) else x.name)
def test_a_stored_run_evaluates_to_the_return_it_logged(scheme, run):
    matches, got, want = evaluation_matches_log(run)
    assert matches, (run.name, got, want)


def test_stored_runs_keep_their_weights_exactly_where_a_page_of_the_book_reads_them():
    """`python -m is_core store` was run before each commit: every finished run's weights.pt is
    there iff :func:`weights_kept` (PP-N2 runs, IS with H=5 and attention, unless a longer run of
    the same variant supersedes them), so every page that evaluates a stored run finds its weights
    and nothing else takes space in git."""
    from is_core.experiments import find_runs_complete, weights_kept

    runs = find_runs_complete(RESULTS)
    assert runs
    kept = weights_kept(runs)
    wrong = [r.name for r in runs if (r / "weights.pt").exists() != kept[r.name]]
    assert not wrong, f"run `python -m is_core store` (weights where no page reads them, or missing): {wrong}"
    kept = {(load_config(r).env, load_config(r).scheme) for r in runs if (r / "weights.pt").exists()}
    assert {s for e, s in kept if e == "PP-N2-v0"} >= {"maddpg", "dial", "tarmac", "comm_oa", "atoc", "is", "maddpg_p"}


def _fake_run(root: Path, env: str, scheme: str, steps: int, total: int, **kw) -> Path:
    from is_core.config import preset
    from is_core.runs import write_config, write_metrics

    cfg = preset("smoke", **{"env": env, "scheme": scheme, "seeds": (0,), "total_steps": total, **kw}).resolve()
    run = root / f"{env}__{scheme}__{total}__{kw}"
    run.mkdir(parents=True)
    write_config(run, cfg, {})
    write_metrics(run, [{"step": steps, "seed": s, "scheme": scheme, "env": env, "eval_return": 1.0} for s in cfg.seeds])
    for name in ("weights.pt", "checkpoint.pt"):
        (run / name).write_bytes(name.encode())
    return run


def test_store_moves_checkpoints_and_the_weights_no_page_reads(tmp_path, capsys):
    from is_core.__main__ import main
    from is_core.experiments import store_runs

    res, keep = tmp_path / "results", tmp_path / "keep"
    pp2 = _fake_run(res, "PP-N2-v0", "dial", 100, 100)
    is3 = _fake_run(res, "PP-N3-v0", "is", 100, 100)
    h7 = _fake_run(res, "PP-N3-v0", "is", 100, 100, horizon=7)
    tj = _fake_run(res, "TJ-N3-v0", "maddpg", 100, 100)
    partial = _fake_run(res, "TJ-N3-v0", "dial", 50, 100)
    planned = store_runs(res, keep, dry_run=True)
    assert all((r / "checkpoint.pt").exists() for r in (pp2, is3, h7, tj))  # a dry run moves nothing
    assert main(["store", "--results", str(res), "--keep", str(keep)]) == 0
    assert "6 files moved" in capsys.readouterr().out and len(planned) == 6  # 4 checkpoints, 2 weights
    for run, kept in ((pp2, True), (is3, True), (h7, False), (tj, False)):
        assert not (run / "checkpoint.pt").exists() and (keep / run.name / "checkpoint.pt").read_bytes() == b"checkpoint.pt"
        assert (run / "weights.pt").exists() == kept and (keep / run.name / "weights.pt").exists() == (not kept)
    assert (partial / "checkpoint.pt").exists() and (partial / "weights.pt").exists()  # still training: untouched
    assert store_runs(res, keep) == []  # nothing left to move
    (h7 / "checkpoint.pt").write_bytes(b"new")
    with pytest.raises(FileExistsError, match="exists already"):
        store_runs(res, keep)


def test_store_moves_the_weights_of_a_run_a_longer_one_supersedes(tmp_path):
    """IS on PP-N3 at 100 and at 200 steps (the longer one continued it): only the longer keeps its
    weights; a longer run with other seeds, another horizon or another recipe supersedes nothing."""
    from is_core.config import preset
    from is_core.experiments import store_runs, supersedes

    res, keep = tmp_path / "results", tmp_path / "keep"
    short = _fake_run(res, "PP-N3-v0", "is", 100, 100)
    long = _fake_run(res, "PP-N3-v0", "is", 200, 200)
    other_seed = _fake_run(res, "PP-N2-v0", "is", 100, 100, seeds=(1,))
    _fake_run(res, "PP-N2-v0", "is", 200, 200, seeds=(0,))   # seed 0 only: not seed 1's run
    store_runs(res, keep)
    assert (long / "weights.pt").exists() and not (short / "weights.pt").exists()
    assert (keep / short.name / "weights.pt").exists() and (other_seed / "weights.pt").exists()
    a = preset("smoke", env="PP-N3-v0", scheme="is", seeds=(0, 1), total_steps=200)
    b = a.replace(total_steps=100, seeds=(1,))
    assert supersedes(a, b) and not supersedes(b, a) and not supersedes(a, a)
    assert not supersedes(a.replace(horizon=7), b) and not supersedes(a.replace(action_reg=1e-3), b)


def test_is_runs_past_table1s_budget_on_its_tasks_keep_no_weights_and_supersede_nothing(tmp_path):
    """Table 1 compares IS on the fully and partially observable PP N=3 at one budget: an IS run
    there past TABLE1_STEPS is stored without weights and leaves the run at that budget its own
    (a PP N=3 run at twice that budget beside the one at it); on every other setting
    the longest IS run keeps them (PP N=4 at three times that budget)."""
    from is_core.experiments import TABLE1_STEPS, TABLE1_TASKS, book_reads_weights, store_runs

    res, keep = tmp_path / "results", tmp_path / "keep"
    at = _fake_run(res, "PP-N3-v0", "is", TABLE1_STEPS, TABLE1_STEPS)
    past = _fake_run(res, "PP-N3-v0", "is", 2 * TABLE1_STEPS, 2 * TABLE1_STEPS)
    po = _fake_run(res, "PP-N3-PO-v0", "is", TABLE1_STEPS, TABLE1_STEPS)
    n4 = _fake_run(res, "PP-N4-v0", "is", TABLE1_STEPS, TABLE1_STEPS)
    n4_long = _fake_run(res, "PP-N4-v0", "is", 3 * TABLE1_STEPS, 3 * TABLE1_STEPS)
    pp2_long = _fake_run(res, "PP-N2-v0", "is", 2 * TABLE1_STEPS, 2 * TABLE1_STEPS)
    store_runs(res, keep)
    assert [(r / "weights.pt").exists() for r in (at, past, po, n4, n4_long, pp2_long)] == [True, False, True, False, True, True]
    assert (keep / past.name / "weights.pt").read_bytes() == b"weights.pt"
    assert TABLE1_TASKS == ("PP-N3-v0", "PP-N3-PO-v0")
    assert not book_reads_weights(load_config(past)) and book_reads_weights(load_config(n4_long))


def test_table1s_budget_is_the_one_the_book_profile_reads_table1_and_fig5_at():
    """The store's budget for Table 1's weights and the notebooks' longer profile are one number:
    raised alone, the notebooks would look for weights the store had moved away (or keep two copies)."""
    from is_core.book import PROFILES
    from is_core.experiments import TABLE1_STEPS
    from is_core.sweep import EXPERIMENTS, PROFILES as SWEEP

    for notebook in ("table1", "fig5"):
        assert SWEEP[PROFILES["book"][notebook]["longer_profile"]].steps == TABLE1_STEPS, notebook
    assert sorted({r.env for r in EXPERIMENTS["table1"].requests}) == ["PP-N3-PO-v0", "PP-N3-v0"]


def test_table1_reads_the_longest_is_run_of_each_setting():
    """The longest run of a label per setting, whatever the order of the folders (the step Table 1's
    :func:`at_equal_steps` takes among the runs that end at or before the budget every case reaches)."""
    import pandas as pd

    from is_core.experiments import longest_run

    df = pd.DataFrame({"env": ["A"] * 4 + ["B"] * 2, "label": ["IS", "IS", "IS", "MADDPG", "IS", "IS"],
                       "run": ["a50", "a100", "a100", "m", "b1", "b2"], "step": [50, 50, 100, 300, 10, 10]})
    assert longest_run(df, "IS").to_dict() == {"A": "a100", "B": "b1"}


def test_table1_compares_its_cases_at_equal_steps():
    """The fully observable case stored at 200 and 100 steps, the partially observable one at 100 and 50: both
    read at 100; one case alone is read at its longest; a case with no run that short at its shortest."""
    import pandas as pd

    from is_core.experiments import at_equal_steps

    df = pd.DataFrame({"env": ["F"] * 4 + ["P"] * 3, "label": ["IS"] * 6 + ["MADDPG"],
                       "run": ["f200", "f200", "f100", "f100", "p100", "p50", "m"], "step": [100, 200, 50, 100, 100, 50, 900]})
    assert at_equal_steps(df, "IS").to_dict() == {"F": "f100", "P": "p100"}
    assert at_equal_steps(df[df["env"] == "F"], "IS").to_dict() == {"F": "f200"}
    assert at_equal_steps(df[df["run"] != "f100"], "IS").to_dict() == {"F": "f200", "P": "p100"}  # the nearest to 100


@pytest.mark.parametrize("notebook", ["table1", "fig5"])
def test_the_runs_table1_and_fig5_evaluate_under_the_book_profile_hold_their_weights(notebook):
    """Under the book profile Table 1 and Fig. 5 read each seed's longest stored IS run (short and
    short-100k), and evaluate its weights: those folders must keep ``weights.pt`` after ``store``
    (which keeps only the longest run's). A notebook that read the 50,000-step run beside a stored
    100,000-step one would find no weights."""
    from is_core.book import PROFILES
    from is_core.experiments import at_equal_steps
    from is_core.sweep import runs_to_evaluate

    p = PROFILES["book"][notebook]
    df = runs_to_evaluate(p["experiments"], p["profile"], RESULTS, p["longer_profile"], envs=[p["env"]] if "env" in p else (),
                          train_missing=p["train_missing"])  # the notebooks' own call
    runs = at_equal_steps(df, "IS")  # the table1 notebook's selector (Fig. 5 reads its one run)
    assert len(runs) == (1 if "env" in p else 2)
    for env, run in runs.items():
        assert (RESULTS / run / "weights.pt").exists(), f"{notebook} evaluates {run}, stored without weights"
    assert all(df[df["run"] == r]["step"].max() == df[df["env"] == e]["step"].max() for e, r in runs.items())
