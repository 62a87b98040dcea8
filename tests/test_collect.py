"""The batched collection step (is_core.collect.Collector) on its own, with hand-made policy and
message functions: the replay rows link t-1 to t as the update needs, episodes reset, returns and
owed gradient steps are counted, the warm-up acts at random, and a seed's rows do not depend on
what else is stacked with it."""
from __future__ import annotations

import math

import pytest
import torch

from is_core.collect import Collector, SeedEnvs, generators
from is_core.config import preset
from is_core.replay import ReplayBuffer

D = 3  # message size of the hand-made scheme


def _collector(seeds=(0, 1), num_envs=2, warmup=0, calls=None, **kw):
    cfg = preset("smoke", env="PP-N2-v0", scheme="maddpg", seeds=tuple(seeds), num_envs=num_envs, warmup_steps=warmup,
                 buffer_size=10_000, progress=False, **kw).resolve()
    envs = SeedEnvs(cfg.env, list(seeds), num_envs, "cpu")
    replay = ReplayBuffer(len(seeds), cfg.buffer_size, envs.n_agents, envs.obs_dim, envs.action_dim, D)
    ended = []

    def policy(o, m):  # a deterministic function of the observation and the received message
        if calls is not None:
            calls.append("policy")
        return torch.tanh(o[..., :envs.action_dim] + m[..., :1])

    def send(o, a, m):  # m^t = f(o^t, a^t, m^{t-1}), so the rows can be checked by recomputing it
        return torch.cat([o[..., :1], a[..., :1], 0.5 * m[..., :1]], -1)

    col = Collector(cfg, envs, replay, policy, send, D, generators(seeds, 11, "cpu"), "cpu",
                    lambda r, c: ended.append((r.clone(), c.clone())))
    return col, replay, ended, policy, send


def test_rows_link_each_step_to_the_one_before():
    col, replay, _, policy, send = _collector()
    t_len = col.envs.episode_length
    for _ in range(t_len + 5):
        col.collect()
    d = replay.data
    n = len(replay)
    assert n == 2 * (t_len + 5)  # E = 2 rows per step and seed (store_first_step)
    e = 2
    for row in range(e, n):  # row = step * E + env
        prev = row - e
        same_episode = (row // e) % t_len != 0
        if same_episode:
            assert torch.equal(d["obs_prev"][:, row], d["obs"][:, prev])
            assert torch.equal(d["act_prev"][:, row], d["act"][:, prev])
            assert torch.equal(d["msg_pp"][:, row], d["msg_prev"][:, prev])
            assert torch.equal(d["obs"][:, row], d["next_obs"][:, prev])
            # the received message is the one sent at t-1 from the stored (o^{t-1}, a^{t-1}, m^{t-2})
            assert torch.allclose(d["msg_prev"][:, row], send(d["obs_prev"][:, row], d["act_prev"][:, row], d["msg_pp"][:, row]))
            assert (d["first"][:, row] == 0).all()
        else:  # t = 0: nothing received, nothing before
            assert (d["first"][:, row] == 1).all()
            for k in ("obs_prev", "act_prev", "msg_pp", "msg_prev"):
                assert (d[k][:, row] == 0).all(), k
    # after the warm-up (none here) and without noise the stored action is the policy's
    col2, replay2, *_ = _collector(exploration_sigma=0.0)
    col2.collect()
    col2.collect()
    r = replay2.data
    assert torch.allclose(r["act"][:, 2:4], policy(r["obs"][:, 2:4], r["msg_prev"][:, 2:4]))


def test_episode_ends_hand_over_returns_and_owed_updates():
    col, replay, ended, *_ = _collector(seeds=(0, 1, 2), num_envs=3)
    t_len = col.envs.episode_length
    rewards = torch.zeros(3)
    orig = col.envs.step

    def spy(actions):
        out = orig(actions)
        rewards.add_(out[1].mean(-1).sum(-1))  # per-agent mean, summed over the seed's environments
        return out

    col.envs.step = spy
    for t in range(t_len):
        col.collect()
        assert col.episode_ended == (t == t_len - 1)
    assert len(ended) == 1
    ret, count = ended[0]
    assert torch.allclose(ret.float(), rewards, atol=1e-4) and count.tolist() == [3.0, 3.0, 3.0]
    assert col.episode_t == 0 and (col.first == 1).all() and (col.received == 0).all()
    # the authors' loop: ceil(T / update_every) gradient steps per ended episode and environment
    assert col.take_updates() == 3 * math.ceil(t_len / col.cfg.update_every) and col.take_updates() == 0
    assert col.step == t_len * 3


def test_fraction_schedule_owes_one_step_per_update_every_steps():
    col, *_ = _collector(num_envs=1, updates_per_episode="fraction", update_every=4)
    for _ in range(6):
        col.collect()
    assert col.take_updates() == 1 and col.pending_updates == pytest.approx(0.5)


def test_warmup_acts_uniformly_at_random_without_the_policy():
    calls = []
    col, replay, *_ = _collector(warmup=40, calls=calls)
    for _ in range(20):
        col.collect()
    assert calls == []  # 20 steps x 2 envs = 40 = warm-up: the policy never ran
    a = replay.data["act"][:, :40]
    assert a.abs().max() <= 1 and a.std() > 0.5  # uniform on [-1, 1] has std 0.577
    col.collect()
    assert calls == ["policy"]


def test_a_seed_collects_the_same_rows_alone_and_stacked():
    col_a, replay_a, *_ = _collector(seeds=(1,))
    col_b, replay_b, *_ = _collector(seeds=(0, 1))
    for _ in range(60):
        col_a.collect()
        col_b.collect()
    for k, v in replay_a.data.items():
        assert torch.equal(v[0, :len(replay_a)], replay_b.data[k][1, :len(replay_b)]), k


def test_state_round_trip_continues_identically():
    col, replay, *_ = _collector()
    for _ in range(30):
        col.collect()
    state = {k: (v.clone() if torch.is_tensor(v) else v) for k, v in col.state().items()}
    env_state = col.envs.get_state()
    gens = [g.get_state() for g in col.noise_gens]
    col.collect()
    after = replay.data["obs"][:, len(replay) - 2:len(replay)].clone()
    other, replay2, *_ = _collector()
    other.load_state(state)
    other.envs.set_state(env_state)
    for g, s in zip(other.noise_gens, gens):
        g.set_state(s)
    other.collect()
    assert torch.equal(replay2.data["obs"][:, :2], after) and other.step == col.step


@pytest.mark.parametrize("env_id", ["PP-N3-v0", "CN-N3-v0", "TJ-N4-v0"])
@pytest.mark.parametrize("same_seed", [None, 5])
def test_seed_envs_step_as_one_batch_and_match_each_seed_alone(env_id, same_seed):
    """SeedEnvs is one batched environment (one call per step), block s bitwise the environments
    of seed s alone, through auto-resets; its state keeps the per-seed checkpoint layout."""
    from is_core import envs as envs_mod

    seeds, e = [2, 0, 7], 2
    se = SeedEnvs(env_id, seeds, e, "cpu", seed_offset=100, same_seed=same_seed)
    if se.batched:  # PP, TJ: one environment for all seeds
        assert len(se.envs) == 1 and se.envs[0].num_envs == len(seeds) * e and len(se.envs[0].generators) == len(seeds)
    else:  # CN: one per seed
        assert [x.num_envs for x in se.envs] == [e] * len(seeds)
    assert se.batched == (env_id != "CN-N3-v0")
    alone = [envs_mod.make(env_id, e, seed=same_seed if same_seed is not None else s + 100) for s in seeds]
    obs = se.reset()
    assert obs.shape == (3, e, se.n_agents, se.obs_dim)
    assert torch.equal(obs, torch.stack([a.reset(seed=same_seed if same_seed is not None else s + 100) for a, s in zip(alone, seeds)]))
    g = torch.Generator().manual_seed(3)
    for t in range(se.episode_length + 3):
        act = torch.rand(3, e, se.n_agents, se.action_dim, generator=g) * 2 - 1
        out = se.step(act)
        ref = [a.step(x) for a, x in zip(alone, act)]
        for k in range(4):
            assert torch.equal(out[k], torch.stack([r[k] for r in ref])), (t, k)
        assert torch.equal(out[4], torch.stack([r[4]["final_obs"] for r in ref]))
    states = se.get_state()
    assert len(states) == 3
    for st, a in zip(states, alone):
        assert all(torch.equal(st[k], v) for k, v in a.get_state().items())
