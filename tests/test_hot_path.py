"""The collection step and the update never read a value back from the device (issue: throughput,
round 2): no ``.item()``, ``bool(tensor)``, ``float(tensor)`` or ``int(tensor)`` per step."""
from __future__ import annotations

import pytest
import torch

from is_core import envs
from is_core.config import preset
from is_core.train import Trainer


class SyncCounter:
    """Counts the Tensor -> Python conversions made while it is active."""

    NAMES = ("item", "__bool__", "__float__", "__int__", "tolist")

    def __init__(self, monkeypatch):
        self.calls: dict[str, int] = {n: 0 for n in self.NAMES}
        for name in self.NAMES:
            original = getattr(torch.Tensor, name)

            def wrapped(t, *a, _name=name, _orig=original, **k):
                self.calls[_name] += 1
                return _orig(t, *a, **k)

            monkeypatch.setattr(torch.Tensor, name, wrapped)


@pytest.mark.parametrize("scheme", ["maddpg", "is", "dial", "tarmac", "atoc", "comm_oa"])
def test_collection_and_updates_make_no_host_sync(monkeypatch, scheme):
    cfg = preset("smoke", env="PP-N2-v0", scheme=scheme, seeds=(0, 1), total_steps=400, warmup_steps=60, eval_every=10_000,
                 checkpoint_every=10_000, progress=False, threads=1).resolve()
    tr = Trainer(cfg)
    for _ in range(70):  # into the policy's steps, past at least one episode end with its updates
        tr.collect()
        if tr.episode_ended:
            tr.train_updates()
    assert tr.updates > 0
    counter = SyncCounter(monkeypatch)
    ended = 0
    for _ in range(2 * tr.envs.episode_length):
        tr.collect()
        if tr.episode_ended:
            ended += 1
            tr.train_updates()
    assert ended == 2
    assert counter.calls == {n: 0 for n in SyncCounter.NAMES}, counter.calls


def test_the_counter_sees_a_sync():
    class MP(pytest.MonkeyPatch):
        pass

    mp = MP()
    try:
        counter = SyncCounter(mp)
        x = torch.ones(3)
        bool(x.any()), float(x.sum()), x[0].item()
        assert counter.calls["__bool__"] == 1 and counter.calls["__float__"] == 1 and counter.calls["item"] == 1
    finally:
        mp.undo()


@pytest.mark.parametrize("env_id", envs.registered_ids())
def test_fixed_length_episodes_never_terminate_and_end_together(env_id):
    env = envs.make(env_id, 8, seed=3)
    assert env.fixed_length  # every registered task: the trainer relies on it (a new one with terminal states sets False)
    env.reset(seed=3)
    g = torch.Generator().manual_seed(0)
    for t in range(1, 2 * env.episode_length + 1):
        _, _, term, trunc, _ = env.step(env.random_actions(g))
        assert not term.any()
        assert bool(trunc.all()) == (t % env.episode_length == 0) and bool(trunc.any()) == bool(trunc.all())
