"""The aggregate view across settings, with the field's statistics library (``rliable``).

Agarwal et al. (2021), "Deep reinforcement learning at the edge of the statistical precipice":
with few seeds per setting, report the interquartile mean (IQM) of normalised scores over all
runs and settings together, with stratified bootstrap intervals (runs resampled within each
setting), and the probability that one algorithm improves on another (Mann-Whitney per
setting, averaged over settings).

The stratified bootstrap is rliable's (``library.get_interval_estimates``); the two statistics it
resamples are rliable's definitions (:func:`iqm`, :func:`probability_of_improvement`), computed
without scipy's per-call overhead, which made one aggregate view take minutes; a test checks them
equal to ``rliable.metrics``' own to the last bit.

Here a run's score on a setting is its final performance (per seed, the mean evaluation return
over the last evaluations, as in :mod:`is_core.report`) normalised between the two references
of that setting's evaluation episodes: random actions map to 0 and the scripted heuristic to 1.
Every scheme of one aggregate is scored on the same settings (those where all of them have
stored runs), so no scheme's IQM is over easier settings than another's.
"""
from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from contextlib import contextmanager

import numpy as np
import pandas as pd

from .report import at_equal_steps, final_by_seed


#: bootstrap replications of the intervals (rliable's default is 50,000; 2,000 keep the
#: interval ends stable to about 0.01 on these score ranges and the notebook fast)
REPS = 2000
#: seed of the bootstrap's random state: the book's intervals are the same on every build
BOOTSTRAP_SEED = 0


def normalised(x, random: float, heuristic: float):
    """``(x - random) / (heuristic - random)``: random actions score 0, the scripted heuristic 1."""
    span = heuristic - random
    if span == 0:
        raise ValueError(f"random and heuristic references are equal ({random}); the score cannot be normalised")
    if isinstance(x, pd.Series):
        return (x.astype(float) - random) / span
    return (np.asarray(x, dtype=float) - random) / span


def common_settings(df: pd.DataFrame, labels: Sequence[str]) -> list[str]:
    """The settings (environments) on which every one of ``labels`` has stored runs, in ``df``'s order."""
    envs = list(dict.fromkeys(df["env"]))
    return [e for e in envs if all(((df["env"] == e) & (df["label"] == lab)).any() for lab in labels)]


def score_matrices(df: pd.DataFrame, labels: Sequence[str], references: Mapping[str, Mapping[str, float]],
                   envs: Sequence[str] | None = None, last: int = 3) -> tuple[dict[str, np.ndarray], list[str]]:
    """``{label: scores}`` with ``scores[run, setting]`` the normalised final performance, the
    shape rliable takes (``num_runs x num_tasks``), over ``envs`` (default: the common settings).

    rliable stacks a label's runs into one matrix, so a label's rows are the seeds it has on every
    one of ``envs`` (a setting stored with fewer seeds, such as a 3-seed confirmation run beside
    5-seed runs, narrows that label to the seeds they share); no shared seed is an error. On each
    setting every label is scored at the same steps (:func:`is_core.report.at_equal_steps`: the
    last evaluations up to the budget all of them reached)."""
    envs = list(envs) if envs is not None else common_settings(df, labels)
    scores: dict[str, np.ndarray] = {}
    equal = {e: at_equal_steps(df, e, labels)[0] for e in envs}  # every label of a setting at the same steps
    for lab in labels:
        cols = []
        for e in envs:
            x = final_by_seed(equal[e], e, lab, last)
            if x is None:
                raise ValueError(f"no stored run of {lab} on {e}; the settings of an aggregate must be common to all labels")
            if e not in references or not {"random", "heuristic"} <= set(references[e]):
                raise ValueError(f"no random/heuristic references for {e}")
            cols.append(normalised(x, references[e]["random"], references[e]["heuristic"]))
        shared = sorted(set.intersection(*(set(c.index) for c in cols))) if cols else []
        if cols and not shared:
            raise ValueError(f"{lab} has no seed in common over {envs}")
        scores[lab] = np.stack([c.loc[shared].to_numpy() for c in cols], axis=1) if cols else np.zeros((0, 0))
    return scores, envs


@contextmanager
def _seeded(seed: int):
    """rliable's stratified bootstrap draws its indices from NumPy's global generator (its
    ``random_state`` argument does not reach them): seed that generator for the call and put
    its state back afterwards, so that the intervals are the same on every build."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():  # arch deprecates the random_state rliable passes on
            warnings.simplefilter("ignore", FutureWarning)
            yield np.random.RandomState(seed)
    finally:
        np.random.set_state(state)


def _rliable():
    try:
        from rliable import library as rly, metrics
    except ImportError as e:  # pragma: no cover - rliable is in requirements.txt
        raise ImportError("the aggregate view needs rliable (pip install -r requirements.txt)") from e
    return rly, metrics


def iqm(scores: np.ndarray) -> float:
    """rliable's ``metrics.aggregate_iqm`` (scipy's ``trim_mean`` with 25% cut at each end, over
    every run and setting) by the same operations (a partition around the cut points, then the
    mean of the middle), without scipy's per-call argument handling: equal to it bit for bit
    (``tests/test_aggregate.py``) and many times faster inside a bootstrap of thousands of draws."""
    a = np.asarray(scores, dtype=float).ravel()
    low = int(0.25 * a.size)
    high = a.size - low
    return float(np.mean(np.partition(a, (low, high - 1))[low:high]))


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement``: per setting (column), the Mann-Whitney U
    statistic of ``x`` over ``y`` divided by the number of pairs, i.e. the share of pairs with
    x > y plus half the ties (0.5 where the two columns are equal), averaged over settings. The U
    statistic counted directly, as the same half-integers scipy's ranks give, so the result equals
    rliable's bit for bit (``tests/test_aggregate.py``) at a fraction of the time."""
    x, y = np.asarray(scores_x, dtype=float), np.asarray(scores_y, dtype=float)
    per_task = []
    for k in range(x.shape[1]):
        if np.array_equal(x[:, k], y[:, k]):
            per_task.append(0.5)
            continue
        xi, yj = x[:, k][:, None], y[:, k][None, :]
        u = float(np.count_nonzero(xi > yj)) + 0.5 * float(np.count_nonzero(xi == yj))
        per_task.append(u / (x.shape[0] * y.shape[0]))
    return float(np.mean(per_task))


def iqm_table(scores: Mapping[str, np.ndarray], reps: int = REPS, seed: int = BOOTSTRAP_SEED) -> pd.DataFrame:
    """Per label: the IQM of its normalised scores over runs and settings, with rliable's 95%
    stratified bootstrap interval (percentile method). Columns ``label, iqm, low, high, runs, settings``."""
    rly, _ = _rliable()
    with _seeded(seed) as rs:
        point, interval = rly.get_interval_estimates(
            dict(scores), lambda x: np.array([iqm(x)]), reps=reps, random_state=rs)
    return pd.DataFrame([{"label": lab, "iqm": float(point[lab][0]), "low": float(interval[lab][0][0]),
                          "high": float(interval[lab][1][0]), "runs": int(s.shape[0]), "settings": int(s.shape[1])}
                         for lab, s in scores.items()])


def improvement_table(scores: Mapping[str, np.ndarray], over: str = "IS", reps: int = REPS,
                      seed: int = BOOTSTRAP_SEED) -> pd.DataFrame:
    """The probability that a run of ``over`` scores above a run of each other label on the same
    setting (averaged over settings), with rliable's 95% stratified bootstrap interval.
    0.5 means no difference; an interval above 0.5 is a reliable improvement.
    Columns ``over, baseline, probability, low, high``."""
    rly, _ = _rliable()
    pairs = {f"{over},{b}": (scores[over], scores[b]) for b in scores if b != over}
    if not pairs:
        return pd.DataFrame(columns=["over", "baseline", "probability", "low", "high"])
    with _seeded(seed) as rs:
        point, interval = rly.get_interval_estimates(pairs, probability_of_improvement, reps=reps, random_state=rs)
    return pd.DataFrame([{"over": over, "baseline": k.split(",", 1)[1], "probability": float(point[k]),
                          "low": float(np.ravel(interval[k])[0]), "high": float(np.ravel(interval[k])[1])} for k in pairs])


def aggregate_view(df: pd.DataFrame, labels: Sequence[str], references: Mapping[str, Mapping[str, float]],
                   over: str = "IS", last: int = 3, reps: int = REPS, seed: int = BOOTSTRAP_SEED):
    """The IQM table and the probability-of-improvement table of ``labels`` over their common
    settings of ``df`` (labels without any stored run are left out), and the settings used."""
    present = [lab for lab in labels if (df["label"] == lab).any()] if len(df) else []
    scores, envs = score_matrices(df, present, references, last=last)
    if not envs:
        return pd.DataFrame(), pd.DataFrame(), []
    iqm = iqm_table(scores, reps, seed)
    imp = improvement_table(scores, over, reps, seed) if over in scores else pd.DataFrame()
    return iqm, imp, envs
