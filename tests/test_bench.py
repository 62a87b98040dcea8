"""The benchmark's analytic FLOP count (what its "of peak" column divides by) is what the update computes."""
from __future__ import annotations

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from is_core.bench import _filled_trainer, rollout_flops, update_flops


@pytest.mark.parametrize("scheme", ["maddpg", "is"])
@pytest.mark.parametrize("seeds", [1, 2])
def test_update_flops_match_torch_flop_counter(scheme, seeds):
    trainer = _filled_trainer("PP-N3-v0", scheme, seeds, 128, "cpu", warmup=10**9)
    while len(trainer.replay) < 128:
        trainer.collect()
    batch = trainer.replay.sample(128, trainer.sample_gens)
    with FlopCounterMode(display=False) as counter:
        trainer.learner.update(batch)
    ctx = trainer.ctx
    expected = update_flops(scheme, ctx.n_agents, ctx.obs_dim, ctx.action_dim, trainer.cfg) * seeds
    assert counter.get_total_flops() == expected


def test_one_imagined_trajectory_is_29_percent_of_an_is_update():
    """The book's performance page quotes this share (two rollouts per IS update)."""
    trainer = _filled_trainer("PP-N3-v0", "is", 1, 128, "cpu", warmup=10**9)
    c = trainer.ctx
    share = rollout_flops(c.n_agents, c.obs_dim, c.action_dim, trainer.cfg) / update_flops("is", c.n_agents, c.obs_dim, c.action_dim, trainer.cfg)
    assert 0.28 < share < 0.31
