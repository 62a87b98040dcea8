"""The stored runs of the book (book/results): small enough to keep in git, and their weights
evaluate to the returns they logged."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from is_core.runs import find_runs, load_config, load_metrics
from is_core.train import EVALUATION_PREFIX, evaluate, load_learner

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
    learner, cfg = load_learner(run)
    m = load_metrics(run)
    last = m[m["step"] == m["step"].max()].sort_values("seed")
    got = evaluate(learner, cfg.env, cfg.seeds, cfg.eval_episodes, cfg.eval_seed)["return"].tolist()
    want = last["eval_return"].tolist()
    # on the machine that trained the run the returns are equal; on another CPU the float32 rounding of
    # its kernels can change an action slightly and, through the episode, a capture (measured: one seed
    # of one stored run 10.1 -> 10.5): at least half the seeds must be exact and none off by more than 1
    exact = sum(abs(g - w) <= 1e-4 for g, w in zip(got, want))
    assert 2 * exact >= len(want) and max(abs(g - w) for g, w in zip(got, want)) <= 1.0, (run.name, got, want)
