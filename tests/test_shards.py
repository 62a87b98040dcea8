"""Seed shards: a run's seeds trained as separate run folders and merged into the run of all of them."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch

from is_core import sweep
from is_core.__main__ import main
from is_core.config import preset
from is_core.experiments import run_costs, run_name, load_results
from is_core.runs import load_all_metrics, load_metrics
from is_core.shards import merge_seed_shards, shard_seeds
from is_core.train import evaluate, load_learner, train
from stored_checks import evaluation_matches_log  # tests/, on the path (conftest.py)

BASE = dict(env="PP-N2-v0", total_steps=1000, warmup_steps=400, eval_every=500, checkpoint_every=500, batch_size=32,
            buffer_size=3000, eval_episodes=2)


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    """IS trained as two shards of seeds (2, 0) and (1,): the first out of order, so that the merge must reorder."""
    root = tmp_path_factory.mktemp("shards")
    a = preset("tiny", scheme="is", seeds=(2, 0), **BASE)
    b = a.replace(seeds=(1,))
    train(a, root / run_name(a))
    train(b, root / run_name(b))
    return root, root / run_name(a), root / run_name(b)


def test_merged_run_is_the_shards_rows_and_weights_in_seed_order(shards, tmp_path):
    root, a, b = shards
    out = merge_seed_shards([a, b], tmp_path)
    assert out.name == run_name(preset("tiny", scheme="is", seeds=(0, 1, 2), **BASE)) and "__seeds0-1-2__" in out.name
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "metrics.csv", "weights.pt"]  # no checkpoint to continue
    m, ma, mb = load_metrics(out), load_metrics(a), load_metrics(b)
    assert len(m) == len(ma) + len(mb) and list(m["seed"][:3]) == [0, 1, 2] and m["step"].is_monotonic_increasing
    for seed, src in ((0, ma), (1, mb), (2, ma)):  # every column, the timing ones included, as its shard logged it
        pd.testing.assert_frame_equal(m[m["seed"] == seed].reset_index(drop=True), src[src["seed"] == seed].reset_index(drop=True))
    w, wa, wb = (torch.load(p / "weights.pt", weights_only=True) for p in (out, a, b))
    assert list(w) == list(wa)
    for key in w:  # seed 0 is row 1 of shard a, seed 1 row 0 of shard b, seed 2 row 0 of shard a
        assert w[key].shape[0] == 3
        assert torch.equal(w[key][0], wa[key][1]) and torch.equal(w[key][1], wb[key][0]) and torch.equal(w[key][2], wa[key][0])
    record = json.loads((out / "config.json").read_text())
    assert record["config"]["seeds"] == [0, 1, 2] and shard_seeds(out) == [(2, 0), (1,)]
    assert [s["run"] for s in record["shards"]] == [a.name, b.name] and record["shards"][0]["machine"]["cores"] >= 1
    # the merged weights act as the shards' did: evaluating them gives the returns the shards logged
    learner, cfg = load_learner(out)
    got = evaluate(learner, cfg.env, cfg.seeds, cfg.eval_episodes, cfg.eval_seed)["return"].tolist()
    logged = m[m["step"] == 1000].set_index("seed")["eval_return"]
    assert got == pytest.approx([logged[s] for s in (0, 1, 2)], rel=1e-4, abs=1e-4)


def test_a_merged_run_costs_the_sum_of_its_shards(shards, tmp_path):
    root, a, b = shards
    merge_seed_shards([a, b], tmp_path)
    df = load_all_metrics(tmp_path)
    assert dict(zip(df["seed"], df["shard"])) == {0: 0, 2: 0, 1: 1}
    assert (load_all_metrics(root)["shard"] == 0).all()  # a run trained in one process is one shard
    last = [load_metrics(p).query("step == 1000") for p in (a, b)]
    cpu = sum(float(x["cpu_time_s"].max()) for x in last)
    wall = sum(float(x["wall_time_s"].max()) for x in last)
    rate = sweep.run_rates(df).iloc[0]
    assert rate["clock"] == "cpu" and rate["rate"] == pytest.approx(3 * 1000 / cpu)
    cost = run_costs(load_results(tmp_path)).iloc[0]
    assert cost["seeds"] == 3 and cost["wall_hours"] == pytest.approx(wall / 3600)


def _copy(src: Path, dst: Path, **config) -> Path:
    shutil.copytree(src, dst)
    record = json.loads((dst / "config.json").read_text())
    record["config"].update(config)
    (dst / "config.json").write_text(json.dumps(record))
    return dst


def test_merge_refuses_what_is_not_shards_of_one_finished_run(shards, tmp_path):
    root, a, b = shards
    with pytest.raises(ValueError, match="two or more shards"):
        merge_seed_shards([a])
    with pytest.raises(ValueError, match=r"seed 0 is in two shards"):
        merge_seed_shards([a, _copy(b, tmp_path / "dup", seeds=[0])], tmp_path)
    with pytest.raises(ValueError, match=r"differs in actor_lr .*seeds only"):
        merge_seed_shards([a, _copy(b, tmp_path / "lr", seeds=[3], actor_lr=0.5)], tmp_path)
    unfinished = _copy(b, tmp_path / "unfinished", seeds=[4])
    m = load_metrics(unfinished)
    m[m["step"] < 1000].to_csv(unfinished / "metrics.csv", index=False)
    with pytest.raises(ValueError, match=r"has not finished \(500 of 1,000 steps\)"):
        merge_seed_shards([a, unfinished], tmp_path)
    bare = _copy(b, tmp_path / "bare", seeds=[5])
    (bare / "weights.pt").unlink()
    with pytest.raises(ValueError, match="weights.pt is in .* but not in bare"):
        merge_seed_shards([a, bare], tmp_path)
    merge_seed_shards([a, b], tmp_path)
    with pytest.raises(FileExistsError, match="exists already"):
        merge_seed_shards([a, b], tmp_path)


def test_cli_merge_and_sweep_seed_shards(shards, tmp_path, capsys):
    root, a, b = shards
    assert main(["merge", str(a), str(b), "--results", str(tmp_path)]) == 0
    assert "merged 2 shards into" in capsys.readouterr().out and len(list(tmp_path.iterdir())) == 1
    with pytest.raises(SystemExit):
        main(["merge", str(a), str(a), "--results", str(tmp_path / "x")])
    assert "seed 2 is in two shards" in capsys.readouterr().err
    # `sweep --seeds` makes each job a shard: the job's config with those seeds, in a folder of its own name
    whole = sweep.jobs(["fig3-pp-n4"], "short-200k", tmp_path)
    part = sweep.jobs(["fig3-pp-n4"], "short-200k", tmp_path, seeds=(3, 4))
    assert [j.config.seeds for j in part] == [(3, 4)] * 6 and all(j.name.endswith("seeds3-4__short") for j in part)
    assert [j.config.replace(seeds=(0,)) for j in part] == [j.config.replace(seeds=(0,)) for j in whole]
    with pytest.raises(ValueError, match="distinct non-negative"):
        sweep.jobs(["fig3-pp-n4"], "short-200k", tmp_path, seeds=(1, 1))
    assert main(["sweep", "fig3-pp-n4", "--profile", "short-200k", "--match", "__maddpg__", "--seeds", "3", "4",
                 "--results", str(tmp_path), "--dry-run"]) == 0
    assert "PP-N4-v0__maddpg__200000steps__seeds3-4__short" in capsys.readouterr().out



CARRIED = Path(__file__).resolve().parents[1] / "runs" / "shards"
RESULTS = Path(__file__).resolve().parents[1] / "book" / "results"


def _carried_problems(folder: Path, problems_of) -> list[str]:
    """Every fault ``problems_of(run, book/results)`` finds in the runs kept in git under ``folder``."""
    from is_core.runs import find_runs

    return [p for run in (find_runs(folder) if folder.exists() else []) for p in problems_of(run, RESULTS)]


def test_every_carried_shard_is_finished_partial_and_not_yet_merged():
    """runs/shards holds finished seed shards waiting for their partners (runs/shards/README.md)."""
    from is_core.shards import carried_shard_problems

    problems = _carried_problems(CARRIED, carried_shard_problems)
    assert not problems, "\n".join(problems)


def _unfinished_copy(run: Path, to: Path) -> Path:
    """A copy of ``run`` without its last evaluation: a run killed before its last step."""
    shutil.copytree(run, to)
    m = load_metrics(to)
    m[m["step"] < m["step"].max()].to_csv(to / "metrics.csv", index=False)
    return to


def test_carried_shard_problems_names_each_fault(shards, tmp_path):
    from is_core.shards import carried_shard_problems

    root, a, b = shards
    results = tmp_path / "results"
    results.mkdir()
    assert carried_shard_problems(a, results, seeds=(0, 1, 2)) == []  # seeds (2, 0) of 0-2, nothing merged yet
    assert carried_shard_problems(a, results, seeds=(0, 2)) == [f"{a.name}: holds every seed of its run, (0, 2): not a shard"]
    merge_seed_shards([a, b], results)
    merged = run_name(preset("tiny", scheme="is", seeds=(0, 1, 2), **BASE))
    assert carried_shard_problems(b, results, seeds=(0, 1, 2)) == [f"{b.name}: merged already into {merged}; git rm -r it"]
    unfinished = _unfinished_copy(a, tmp_path / a.name)
    (unfinished / "weights.pt").unlink()
    assert carried_shard_problems(unfinished, tmp_path / "none", seeds=(0, 1, 2)) == [
        f"{a.name}: not finished (500 of 1,000 steps)", f"{a.name}: no weights.pt (its partners will have theirs)"]


def test_the_carried_shards_folder_is_tracked_and_its_checkpoints_are_not():
    assert not _git_ignored("runs/shards/README.md"), "runs/shards must be tracked (.gitignore: /runs/* then !/runs/shards/)"
    for path in ("runs/shards/x/checkpoint.pt", "runs/staging/x/metrics.csv", "runs/checkpoints/x/checkpoint.pt"):
        assert _git_ignored(path), f"{path} should be git-ignored"


PENDING = Path(__file__).resolve().parents[1] / "runs" / "pending"


def test_every_pending_run_is_finished_and_not_yet_landed():
    """runs/pending holds finished runs waiting for the pages that read them (runs/pending/README.md)."""
    from is_core.runs import pending_run_problems

    problems = _carried_problems(PENDING, pending_run_problems)
    assert not problems, "\n".join(problems)


def test_pending_run_problems_names_each_fault(shards, tmp_path):
    from is_core.runs import pending_run_problems

    _, a, _ = shards
    results = tmp_path / "results"
    results.mkdir()
    assert pending_run_problems(a, results) == []
    shutil.copytree(a, results / a.name)
    assert pending_run_problems(a, results) == [f"{a.name}: landed already in {results}; git rm -r it"]
    unfinished = _unfinished_copy(a, tmp_path / "pending" / a.name)
    assert pending_run_problems(unfinished, tmp_path / "none") == [f"{a.name}: not finished (500 of 1,000 steps)"]


PENDING_WEIGHTS = PENDING / "weights"


def pending_weights_problems(weights: Path, results: Path, scratch: Path) -> list[str]:
    """What is wrong with ``runs/pending/weights/<run>/weights.pt``: it must be the weights of a run that ``results``
    stores without them (no page reads them yet, ``is_core.experiments.book_reads_weights``), kept in git so that the
    pages that will read them need no retraining on a fresh machine (runs/pending/README.md); only what evaluation
    needs, and loaded into that run's learner it must evaluate to the returns the run logged at its last step."""
    from is_core.train import EVALUATION_PREFIX

    name, stored = weights.parent.name, results / weights.parent.name
    if not (stored / "config.json").exists():
        return [f"{name}: no stored run of that name in {results}"]
    if (stored / "weights.pt").exists():
        return [f"{name}: {results} holds its weights already; git rm -r {weights.parent}"]
    keys = torch.load(weights, map_location="cpu", weights_only=True).keys()
    if not keys or not all(k.startswith(EVALUATION_PREFIX) for k in keys):
        return [f"{name}: holds more than the evaluation's weights"]
    run = scratch / name
    run.mkdir(parents=True)
    for f in ("config.json", "metrics.csv"):
        shutil.copy(stored / f, run / f)
    shutil.copy(weights, run / "weights.pt")
    matches, got, want = evaluation_matches_log(run)  # the rule of the stored runs' own test (tests/test_stored_runs.py)
    return [] if matches else [f"{name}: evaluates to {got}, logged {want}"]


def test_every_pending_weights_file_is_the_weights_of_a_run_stored_without_them(tmp_path):
    """Every file in runs/pending/weights passes :func:`pending_weights_problems` (the folder may be empty: its last
    weights landed in book/results on 2026-12-25 with Table 1's 200,000-step runs)."""
    files = sorted(PENDING_WEIGHTS.glob("*/weights.pt"))
    problems = [p for i, w in enumerate(files) for p in pending_weights_problems(w, RESULTS, tmp_path / str(i))]
    assert not problems, "\n".join(problems)


def test_pending_weights_problems_names_each_fault(shards, tmp_path):
    """The check above on a trained run: its weights kept aside pass, and each fault is named."""
    root, a, _ = shards
    from is_core.train import EVALUATION_PREFIX

    results, pending = tmp_path / "results", tmp_path / "pending"
    (results / a.name).mkdir(parents=True)
    for f in ("config.json", "metrics.csv"):
        shutil.copy(a / f, results / a.name / f)
    (pending / a.name).mkdir(parents=True)
    w = pending / a.name / "weights.pt"
    state = {k: v for k, v in torch.load(a / "weights.pt", map_location="cpu", weights_only=True).items() if k.startswith(EVALUATION_PREFIX)}
    torch.save(state, w)
    assert pending_weights_problems(w, results, tmp_path / "s1") == []
    assert pending_weights_problems(w, tmp_path / "none", tmp_path / "s2") == [f"{a.name}: no stored run of that name in {tmp_path / 'none'}"]
    torch.save({**state, "critic.w": torch.zeros(1)}, w)
    assert pending_weights_problems(w, results, tmp_path / "s3") == [f"{a.name}: holds more than the evaluation's weights"]
    torch.save({k: torch.zeros_like(v) for k, v in state.items()}, w)  # other weights: other returns
    assert pending_weights_problems(w, results, tmp_path / "s4")[0].startswith(f"{a.name}: evaluates to ")
    shutil.copy(a / "weights.pt", results / a.name / "weights.pt")
    assert pending_weights_problems(w, results, tmp_path / "s5") == [f"{a.name}: {results} holds its weights already; git rm -r {w.parent}"]


def test_the_pending_runs_folder_is_tracked_and_its_checkpoints_are_not():
    assert not _git_ignored("runs/pending/README.md") and _git_ignored("runs/pending/x/checkpoint.pt")


def _git_ignored(path: str) -> bool:
    import subprocess

    return subprocess.run(["git", "check-ignore", "-q", path], cwd=Path(__file__).resolve().parents[1]).returncode == 0
