"""Test helper: does a stored run's learner evaluate to the returns the run logged?"""
from __future__ import annotations

from pathlib import Path

from is_core.runs import load_metrics
from is_core.train import evaluate, load_learner


def evaluation_matches_log(run: Path) -> tuple[bool, list[float], list[float]]:
    """Evaluate ``run``'s learner (its ``weights.pt``) on its config's evaluation seeds and compare with the returns
    it logged at its last step: ``(matches, got, logged)``. On the machine that trained the run the returns are
    equal; on another CPU the float32 rounding of its kernels can change an action slightly and, through the
    episode, a capture (measured: one seed of one stored run 10.1 -> 10.5), so it matches when at least half the
    seeds are exact and none is off by more than 1."""
    learner, cfg = load_learner(run)
    m = load_metrics(run)
    # in the config's seed order, which is the evaluation's (a shard's seeds need not be sorted)
    logged = m[m["step"] == m["step"].max()].set_index("seed").loc[list(cfg.seeds), "eval_return"].tolist()
    got = evaluate(learner, cfg.env, cfg.seeds, cfg.eval_episodes, cfg.eval_seed)["return"].tolist()
    exact = sum(abs(g - w) <= 1e-4 for g, w in zip(got, logged))
    return 2 * exact >= len(logged) and max(abs(g - w) for g, w in zip(got, logged)) <= 1.0, got, logged
