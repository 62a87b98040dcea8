"""The MADDPG backbone and the IS scheme: losses on hand-computed cases, stacking, gradient flow, ITGM."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from is_core.config import preset
from is_core.maddpg import (MADDPG, actor_loss, critic_loss, joint_actions_with_own, polyak_update, scale_gradient,
                            td_target, to_members)
from is_core.nn import StackedLinear, StackedMLP, member_generators
from is_core.replay import ReplayBuffer
from is_core.schemes.base import SchemeContext, gather_others, others_index
from is_core.schemes.intention_sharing import (ImaginedTrajectoryModule, action_predictor_loss, attention_message,
                                               imagine_trajectory, observation_predictor_loss)

N, O, A = 3, 4, 2


def make_ctx(scheme="is", seeds=(0,), **kw):
    cfg = preset("tiny", env="PP-N3-v0", scheme=scheme, seeds=tuple(seeds), **kw).resolve()
    return SchemeContext(seeds=tuple(seeds), n_agents=3, obs_dim=24, action_dim=2, config=cfg)


def random_batch(ctx, batch=16, seed=0, d_m=None):
    g = torch.Generator().manual_seed(seed)
    s, n, o, a = ctx.n_seeds, ctx.n_agents, ctx.obs_dim, ctx.action_dim
    d_m = ctx.config.message_dim if d_m is None else d_m
    r = lambda *shape: torch.rand(*shape, generator=g) * 2 - 1
    first = (torch.rand(s, batch, 1, generator=g) < 0.2).float()
    return {"obs_prev": r(s, batch, n, o) * (1 - first[..., None]), "act_prev": r(s, batch, n, a) * (1 - first[..., None]),
            "msg_pp": r(s, batch, n, d_m) * 0.5, "first": first, "obs": r(s, batch, n, o), "act": r(s, batch, n, a),
            "msg_prev": r(s, batch, n, d_m), "reward": r(s, batch, n), "next_obs": r(s, batch, n, o),
            "done": (torch.rand(s, batch, 1, generator=g) < 0.1).float()}


# ------------------------------------------------------------------ losses on hand-computed cases
def test_td_target_and_critic_loss_by_hand():
    r = torch.tensor([1.0, 0.0]).view(1, 1, 2, 1)
    done = torch.tensor([0.0, 1.0]).view(1, 1, 2, 1)
    next_q = torch.tensor([2.0, 5.0]).view(1, 1, 2, 1)
    y = td_target(r, done, next_q, gamma=0.5)
    assert y.flatten().tolist() == [2.0, 0.0]  # 1 + 0.5*2 ; terminal: no bootstrap
    q = torch.tensor([1.0, 3.0]).view(1, 1, 2, 1)
    assert critic_loss(q, y).item() == pytest.approx(((2 - 1) ** 2 + (0 - 3) ** 2) / 2)


def test_actor_loss_is_minus_mean_q_per_member():
    q = torch.tensor([[1.0, 3.0], [-2.0, 0.0]]).view(1, 2, 2, 1)
    assert actor_loss(q).tolist() == [[-2.0, 1.0]]


def test_predictor_losses_by_hand():
    pred = torch.tensor([0.5, -0.5]).view(1, 1, 1, 2)
    target = torch.tensor([1.0, 0.5]).view(1, 1, 1, 2)
    assert action_predictor_loss(pred, target).item() == pytest.approx((0.25 + 1.0) / 2)
    obs = torch.tensor([1.0, 2.0]).view(1, 1, 1, 2)
    nxt = torch.tensor([1.5, 1.0]).view(1, 1, 1, 2)
    delta = torch.tensor([0.5, 0.0]).view(1, 1, 1, 2)
    # (o' - o) = (0.5, -1); error (0, -1) -> 0.5
    assert observation_predictor_loss(delta, obs, nxt).item() == pytest.approx(0.5)


def test_joint_actions_replace_only_own_slot():
    act = torch.arange(1, 7, dtype=torch.float32).view(1, 3, 1, 2)  # agent i has (2i+1, 2i+2)
    own = -act
    j = joint_actions_with_own(act, own)
    assert j.shape == (1, 3, 1, 6)
    assert j[0, 0, 0].tolist() == [-1, -2, 3, 4, 5, 6]
    assert j[0, 2, 0].tolist() == [1, 2, 3, 4, -5, -6]


def test_gather_others_order():
    x = torch.arange(3, dtype=torch.float32).view(1, 3, 1, 1)
    assert gather_others(x, others_index(3))[0, :, 0].tolist() == [[1, 2], [0, 2], [0, 1]]


def test_scale_gradient():
    x = torch.ones(3, requires_grad=True)
    scale_gradient(x, 0.25).sum().backward()
    assert x.grad.tolist() == [0.25] * 3


def test_polyak_update():
    t, o = [torch.tensor([1.0, 2.0])], [torch.tensor([3.0, 6.0])]
    polyak_update(t, o, polyak=0.75)
    assert t[0].tolist() == [1.5, 3.0]


def test_attention_message_by_hand():
    s, n, b, h, d_tau, d_k, d_m = 1, 2, 1, 3, 2, 2, 1
    traj = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]).expand(s, n, b, h, d_tau).clone()
    received = torch.tensor([[1.0], [2.0]]).view(1, 2, 1, 1).expand(s, n, b, 1).clone()
    w_q, w_k, w_v = StackedLinear(s, n, n * d_m, d_k, False), StackedLinear(s, n, d_tau, d_k, False), StackedLinear(s, n, d_tau, d_m, False)
    with torch.no_grad():
        w_q.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0]]))   # q = (m1, m2) = (1, 2)
        w_k.weight.copy_(torch.eye(2))                              # k_h = tau_h
        w_v.weight.copy_(torch.tensor([[1.0], [-1.0]]))             # v_h = tau_h[0] - tau_h[1]
    msg, alpha = attention_message(traj, received, w_q, w_k, w_v)
    logits = np.array([1.0, 2.0, 3.0]) / math.sqrt(2)
    expect_alpha = np.exp(logits) / np.exp(logits).sum()
    v = np.array([1.0, -1.0, 0.0])
    assert np.allclose(alpha[0, 0, 0].detach().numpy(), expect_alpha, atol=1e-6)
    assert msg[0, 0, 0, 0].item() == pytest.approx(math.tanh((expect_alpha * v).sum()), abs=1e-6)
    msg_u, alpha_u = attention_message(traj, received, None, None, w_v, attention=False)
    assert torch.allclose(alpha_u, torch.full_like(alpha_u, 1 / 3))
    assert msg_u[0, 0, 0, 0].item() == pytest.approx(math.tanh(0.0), abs=1e-6)


def test_imagine_trajectory_follows_predictors_and_policy():
    obs = torch.zeros(1, 2, 1, 2)
    act = torch.ones(1, 2, 1, 1)
    received = torch.full((1, 2, 1, 1), 7.0)
    seen = []

    def policy(o, m):
        seen.append(m)
        return o[..., :1] * 0.5

    f_a = lambda o: torch.full(o.shape[:-1] + (1,), 0.25)
    f_o = lambda x: torch.ones(x.shape[:-1] + (2,)) + x[..., 2:3]  # delta = 1 + a_i
    traj = imagine_trajectory(obs, act, received, policy, f_a, f_o, horizon=3)
    assert traj.shape == (1, 2, 1, 3, 3)
    # step 0: (0, 0, a=1); step 1: o = 0 + 1 + 1 = 2 -> a = 1; step 2: o = 2 + 1 + 1 = 4 -> a = 2
    assert traj[0, 0, 0].tolist() == [[0, 0, 1], [2, 2, 1], [4, 4, 2]]
    assert all(torch.equal(m, received) for m in seen)  # m^{t-1} fixed at every imagined step


# ------------------------------------------------------------------ replay
def test_replay_wraps_around_and_keeps_seeds_apart():
    buf = ReplayBuffer(n_seeds=2, capacity=5, n_agents=1, obs_dim=1, action_dim=1, message_dim=1)
    for k in range(3):
        rows = {f: torch.zeros(2, 2, 1, 1) for f in ("obs_prev", "act_prev", "msg_pp", "obs", "act", "msg_prev", "next_obs")}
        rows["obs"] = torch.tensor([[10 * k, 10 * k + 1], [100 + 10 * k, 101 + 10 * k]], dtype=torch.float32).view(2, 2, 1, 1)
        rows.update(first=torch.zeros(2, 2), reward=torch.zeros(2, 2, 1), done=torch.zeros(2, 2, 1))
        buf.add(**rows)
    assert len(buf) == 5 and buf.ptr == 1
    # rows 0..5 written as 0,1,10,11,20,21 -> slot 0 overwritten by 21
    assert buf.data["obs"][0, :, 0, 0].tolist() == [21, 1, 10, 11, 20]
    assert buf.data["obs"][1, :, 0, 0].tolist() == [121, 101, 110, 111, 120]
    idx = buf.sample_indices(64, [torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)])
    assert idx.min() >= 0 and idx.max() < 5 and not torch.equal(idx[0], idx[1])
    got = buf.gather(idx)["obs"][..., 0, 0]
    assert torch.all(got[0] < 100) and torch.all(got[1] >= 100)  # each seed reads its own rows
    same = buf.gather(torch.stack([idx[0], idx[0]]))["obs"][..., 0, 0]
    assert torch.all(same[1] - same[0] == 100)
    state = buf.state_dict()
    other = ReplayBuffer(2, 5, 1, 1, 1, 1)
    other.load_state_dict(state)
    assert torch.equal(other.data["obs"], buf.data["obs"]) and other.ptr == buf.ptr


# ------------------------------------------------------------------ stacking
def test_stacked_linear_matches_per_member_linear():
    layer = StackedLinear(2, 3, 4, 5)
    layer.reset_parameters(member_generators([0, 1], 0))
    x = torch.randn(2, 3, 7, 4)
    y = layer(x)
    for s in range(2):
        for i in range(3):
            assert torch.allclose(y[s, i], x[s, i] @ layer.weight[s, i] + layer.bias[s, i], atol=1e-6)
    shared = torch.randn(2, 1, 7, 4)
    assert torch.allclose(layer(shared), layer(shared.expand(2, 3, 7, 4)), atol=1e-6)


def test_seed_init_independent_of_stacking():
    a = StackedMLP(2, 3, 4, (8,), 2)
    a.reset_parameters(member_generators([5, 9], 3))
    b = StackedMLP(1, 3, 4, (8,), 2)
    b.reset_parameters(member_generators([9], 3))
    assert torch.equal(a.layers[0].weight[1], b.layers[0].weight[0])
    assert not torch.equal(a.layers[0].weight[0], a.layers[0].weight[1])


@pytest.mark.parametrize("scheme", ["maddpg", "is"])
def test_two_stacked_seeds_train_like_two_separate_runs(scheme):
    stacked = MADDPG(make_ctx(scheme, seeds=(0, 1)))
    alone = [MADDPG(make_ctx(scheme, seeds=(s,))) for s in (0, 1)]
    for step in range(3):
        batch = random_batch(stacked.ctx, seed=step)
        stacked.update(batch)
        for k, learner in enumerate(alone):
            learner.update({f: v[k:k + 1] for f, v in batch.items()})
    for k, learner in enumerate(alone):
        for (name, p_s), (_, p_a) in zip(stacked.state_dict().items(), learner.state_dict().items()):
            assert torch.allclose(p_s[k:k + 1], p_a, atol=1e-5, rtol=1e-4), name
    # and the two seeds really are different members
    assert not torch.allclose(stacked.agents.actor.layers[0].weight[0], stacked.agents.actor.layers[0].weight[1])


# ------------------------------------------------------------------ gradient flow
def test_actor_loss_of_one_agent_trains_every_senders_attention_module():
    learner = MADDPG(make_ctx("is"))
    b = to_members(random_batch(learner.ctx))
    b["first"] = torch.zeros_like(b["first"])
    out = learner.losses(b)
    scheme = learner.scheme
    j = 0
    grads = torch.autograd.grad(out["actor_loss"][:, j].sum(), [scheme.w_v.weight, scheme.w_q.weight, scheme.w_k.weight])
    for g in grads:
        for i in range(3):  # every sender i, including i != j, gets gradient from receiver j
            assert g[0, i].abs().sum() > 0, "attention module of agent %d got no gradient" % i
    # the critic does not see messages: its loss gives the message parameters nothing
    cg = torch.autograd.grad(out["critic_loss"].sum(), list(scheme.actor_parameters()), allow_unused=True)
    assert all(g is None or g.abs().sum() == 0 for g in cg)
    # nor do the predictors get gradient from the actor loss (stop-gradient imagined trajectory)
    pg = torch.autograd.grad(out["actor_loss"].sum(), list(scheme.auxiliary_parameters()), allow_unused=True)
    assert all(g is None for g in pg)


def test_rollout_policy_inputs_carry_no_gradient():
    learner = MADDPG(make_ctx("is"))
    b = to_members(random_batch(learner.ctx))
    seen = []

    def policy(o, m):
        seen.append((o.requires_grad, m.requires_grad))
        return learner.agents.policy(o, m)

    b["obs_prev"].requires_grad_(True)
    traj = learner.scheme.itgm.rollout(b["obs_prev"], b["act_prev"], b["msg_pp"].requires_grad_(True), policy)
    assert len(seen) == learner.cfg.horizon - 1 and not any(x or y for x, y in seen)
    assert not traj.requires_grad
    # the message depends on the actor parameters only through the (constant) trajectory: no gradient
    msg, _ = learner.agents.send(b["obs_prev"], b["act_prev"], b["msg_pp"], training=True)
    g = torch.autograd.grad(msg.sum(), list(learner.agents.actor.parameters()), allow_unused=True)
    assert all(x is None for x in g)


def test_messages_at_episode_start_are_zero():
    learner = MADDPG(make_ctx("is"))
    b = to_members(random_batch(learner.ctx))
    b["first"] = torch.ones_like(b["first"])
    m, _ = learner.recompute_messages(b)
    assert torch.count_nonzero(m) == 0


def test_no_attention_uses_uniform_weights_and_trains_only_values():
    learner = MADDPG(make_ctx("is", attention=False))
    b = to_members(random_batch(learner.ctx))
    _, extras = learner.agents.send(b["obs"], b["act"], b["msg_prev"], training=True)
    assert torch.allclose(extras["attention"], torch.full_like(extras["attention"], 1 / learner.cfg.horizon))
    ids = {id(p) for p in learner.scheme.actor_parameters()}
    assert id(learner.scheme.w_v.weight) in ids and id(learner.scheme.w_q.weight) not in ids


@pytest.mark.parametrize("horizon", [1, 3, 7])
def test_horizon_sets_trajectory_length(horizon):
    learner = MADDPG(make_ctx("is", horizon=horizon))
    b = to_members(random_batch(learner.ctx))
    _, extras = learner.agents.send(b["obs"], b["act"], b["msg_prev"], training=True)
    assert extras["trajectory"].shape == (1, 3, 16, horizon, 26)
    assert extras["attention"].shape == (1, 3, 16, horizon)
    assert torch.allclose(extras["attention"].sum(-1), torch.ones(1, 3, 16))
    # the first imagined step is the true (o_t, a_t)
    assert torch.equal(extras["trajectory"][..., 0, :], torch.cat([b["obs"], b["act"]], -1))


# ------------------------------------------------------------------ ITGM fits a known dynamics
def test_itgm_predictors_fit_known_linear_dynamics():
    torch.manual_seed(0)
    ctx = make_ctx("is")
    itgm = ImaginedTrajectoryModule(ctx)
    itgm.reset_parameters(ctx.seeds, stream=100)
    opt = torch.optim.Adam(itgm.parameters(), lr=2e-3)
    g = torch.Generator().manual_seed(3)
    w_act = torch.randn(3, 24, 2, generator=g) * 0.3   # agent j's rule a_j = tanh(o W_j)
    w_dyn = torch.randn(6, 24, generator=g) * 0.1

    def data(batch=128):
        # a fully observed state: every agent's observation is the same vector (as in PP)
        obs = (torch.rand(1, 1, batch, 24, generator=g) * 2 - 1).expand(1, 3, batch, 24)
        act = torch.tanh(obs @ w_act.unsqueeze(0))           # [1, 3, batch, 2]
        joint = torch.cat([act[:, i] for i in range(3)], -1).unsqueeze(1).expand(1, 3, batch, 6)
        nxt = obs + joint @ w_dyn                            # linear dynamics in the joint action
        return obs, act, nxt

    first = None
    for step in range(300):
        obs, act, nxt = data()
        loss, metrics = itgm.loss(obs, act, nxt)
        if first is None:
            first = {k: float(v.sum()) for k, v in metrics.items()}
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
    obs, act, nxt = data(1024)
    _, metrics = itgm.loss(obs, act, nxt)
    assert float(metrics["action_predictor_loss"].sum()) < 0.05 * first["action_predictor_loss"]
    assert float(metrics["observation_predictor_loss"].sum()) < 0.1 * first["observation_predictor_loss"]
