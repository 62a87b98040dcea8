"""The optional TensorBoard log: every metrics.csv column as a scalar per seed, written once."""
from __future__ import annotations

import math

import pytest

from is_core import tblog
from is_core.config import preset
from is_core.runs import load_metrics
from is_core.train import train


def test_every_metrics_column_is_a_scalar_per_seed_at_its_step(tmp_path):
    cfg = preset("smoke", env="PP-N2-v0", scheme="maddpg", seeds=(0, 3), total_steps=600, warmup_steps=200,
                 eval_every=200, checkpoint_every=200, progress=False, threads=1)
    train(cfg, tmp_path, log=["tensorboard"])
    got = tblog.read_scalars(tmp_path)
    m = load_metrics(tmp_path)
    columns = [c for c in m.columns if c not in tblog.KEYS and m[c].dtype.kind in "fi"]
    assert {"eval_return", "q_mean", "action_saturation", "env_steps_per_s"} <= set(columns)
    expected = 0
    for seed, rows in m.groupby("seed"):
        for c in columns:
            want = [(int(s), float(v)) for s, v in zip(rows["step"], rows[c]) if math.isfinite(v)]
            if not want:
                assert f"{c}/seed{seed}" not in got  # a column that is NaN throughout has no scalar
                continue
            have = got[f"{c}/seed{seed}"]
            assert [s for s, _ in have] == [s for s, _ in want]  # every evaluation step, once
            assert [v for _, v in have] == pytest.approx([v for _, v in want], rel=1e-6)  # stored as float32
            expected += 1
    assert len(got) == expected and {s for s, _ in got["eval_return/seed3"]} == {200, 400, 600}


def test_a_resumed_log_writes_only_the_rows_it_has_not_written(tmp_path):
    rows = [{"step": 100 * (k // 2 + 1), "seed": k % 2, "scheme": "is", "env": "x", "eval_return": float(k),
             "critic_loss": math.nan} for k in range(6)]
    first = tblog.TensorBoardLog(tmp_path)
    first.write(rows[:4])
    first.close()
    second = tblog.TensorBoardLog(tmp_path, start=4)  # what a resumed Trainer opens: the checkpoint's rows are logged
    second.write(rows)
    second.close()
    got = tblog.read_scalars(tmp_path)
    assert set(got) == {"eval_return/seed0", "eval_return/seed1"}  # labels and NaN are not scalars
    assert got["eval_return/seed0"] == [(100, 0.0), (200, 2.0), (300, 4.0)]
    assert got["eval_return/seed1"] == [(100, 1.0), (200, 3.0), (300, 5.0)]


def test_an_unknown_logger_is_refused_with_the_allowed_ones(tmp_path):
    with pytest.raises(ValueError, match="allowed: tensorboard"):
        tblog.check_loggers(["wandb"])
    with pytest.raises(ValueError, match="needs a run folder"):
        tblog.make_loggers(["tensorboard"], None)
