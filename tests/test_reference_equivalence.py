"""The benchmark's per-agent reference (benchmarks/reference_maddpg.py) computes what is_core computes.

is_core's stacked weights are copied into the reference's per-agent ``nn.Linear`` layers; on the
same batch both give the same losses and gradients agent by agent, and the same weights after
a few updates. So the speed comparison of ``python -m is_core.bench`` compares like with like.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from is_core.config import ROUND1_VALUES, preset
import is_core.maddpg as maddpg
from is_core.maddpg import MADDPG, SINGLE_BACKWARD_SCHEMES, to_members
from is_core.schemes.base import SchemeContext

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("reference_maddpg", ROOT / "benchmarks" / "reference_maddpg.py")
reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reference)

SIZES = {"PP-N2-v0": (2, 22), "PP-N3-v0": (3, 24), "PP-N4-v0": (4, 26)}  # n_agents, obs_dim


def make_pair(scheme, env, seeds=(0, 5), seed_index=1, **kw):
    n, o = SIZES[env]
    # the reference implements the round-1 update (joint critic, PyTorch's Adam, target-network messages)
    cfg = preset("tiny", env=env, scheme=scheme, seeds=seeds, **{**ROUND1_VALUES, **kw}).resolve()
    learner = MADDPG(SchemeContext(seeds=seeds, n_agents=n, obs_dim=o, action_dim=2, config=cfg))
    ref = reference.ReferenceMADDPG(n, o, 2, cfg, scheme).load_is_core(learner, seed_index)
    return learner, ref


def random_batch(learner, batch=32, seed=0):
    """Replay rows ``[S, B, ...]``, episode starts and terminals included."""
    g = torch.Generator().manual_seed(seed)
    ctx = learner.ctx
    s, n, o, a, d = ctx.n_seeds, ctx.n_agents, ctx.obs_dim, ctx.action_dim, max(learner.scheme.message_dim, 1)
    r = lambda *shape: torch.rand(*shape, generator=g) * 2 - 1
    first = (torch.rand(s, batch, 1, generator=g) < 0.25).float()
    keep = (1 - first).unsqueeze(-1)
    b = {"obs_prev": r(s, batch, n, o) * keep, "act_prev": r(s, batch, n, a) * keep, "msg_pp": r(s, batch, n, d) * keep,
         "first": first, "obs": r(s, batch, n, o), "act": r(s, batch, n, a), "msg_prev": r(s, batch, n, d),
         "reward": r(s, batch, n), "next_obs": r(s, batch, n, o), "done": (torch.rand(s, batch, 1, generator=g) < 0.2).float()}
    if learner.scheme.message_dim == 0:
        for k in ("msg_pp", "msg_prev"):
            b[k] = b[k][..., :0]
    return b


def one_seed(batch, k):
    return {f: v[k] for f, v in batch.items()}


def reference_groups(ref):
    """Per agent: (critic params, actor params, predictor params) as in is_core's parameter groups."""
    out = []
    for ag in ref.agents:
        actor = list(ag.actor.parameters()) + (ag.message_parameters() if ref.scheme == "is" else [])
        aux = ag.predictor_parameters() if ref.scheme == "is" else []
        out.append((list(ag.critic.parameters()), actor, aux))
    return out


CASES = [("maddpg", "PP-N3-v0"), ("maddpg", "PP-N4-v0"), ("is", "PP-N2-v0"), ("is", "PP-N3-v0"), ("is", "PP-N4-v0")]


@pytest.mark.parametrize("scheme,env", CASES)
def test_same_losses_on_the_same_weights_and_batch(scheme, env):
    learner, ref = make_pair(scheme, env)
    batch = random_batch(learner)
    ours = learner.losses(to_members(batch))
    theirs = ref.losses(one_seed(batch, 1))
    keys = ["critic_loss", "actor_loss"] + (["auxiliary_loss"] if scheme == "is" else [])
    for key in keys:
        got = torch.stack(theirs[key])
        assert torch.allclose(ours[key][1], got, rtol=1e-5, atol=1e-6), (key, ours[key][1], got)
    # the losses are not trivially equal: another seed's members give other values
    assert not torch.allclose(ours["critic_loss"][0], torch.stack(theirs["critic_loss"]))


@pytest.mark.parametrize("scheme,env", CASES)
def test_same_gradients_agent_by_agent(scheme, env):
    learner, ref = make_pair(scheme, env, seeds=(3,), seed_index=0)
    batch = random_batch(learner, seed=1)
    ours = learner.losses(to_members(batch))
    theirs = ref.losses(one_seed(batch, 0))
    n = learner.ctx.n_agents
    # is_core: the critic and the actor networks, differentiated as MADDPG.update does
    g_critic = torch.autograd.grad(ours["critic_loss"].sum(), [learner.critics.q.layers[0].weight], retain_graph=True)[0]
    g_actor = torch.autograd.grad(ours["actor_loss"].sum(), [learner.agents.actor.layers[0].weight], retain_graph=True)[0]
    r_critic = torch.autograd.grad(torch.stack(theirs["critic_loss"]).sum(), [ag.critic.layers[0].weight for ag in ref.agents], retain_graph=True)
    r_actor = torch.autograd.grad(torch.stack(theirs["actor_loss"]).sum(), [ag.actor.layers[0].weight for ag in ref.agents], retain_graph=True)
    for i in range(n):
        assert torch.allclose(g_critic[0, i], r_critic[i].T, rtol=1e-4, atol=1e-6)
        assert torch.allclose(g_actor[0, i], r_actor[i].T, rtol=1e-4, atol=1e-6)
    if scheme == "is":  # every receiver's actor loss reaches every sender's attention module (eq. 11)
        sc = learner.scheme
        ours_w = torch.autograd.grad(ours["actor_loss"].sum(), [sc.w_q.weight, sc.w_k.weight, sc.w_v.weight], retain_graph=True)
        for i, ag in enumerate(ref.agents):
            theirs_w = torch.autograd.grad(torch.stack(theirs["actor_loss"]).sum(), [ag.w_q.weight, ag.w_k.weight, ag.w_v.weight], retain_graph=True)
            for a, b in zip(ours_w, theirs_w):
                assert b.abs().sum() > 0
                assert torch.allclose(a[0, i], b.T, rtol=1e-4, atol=1e-7)
        g_pred = torch.autograd.grad(ours["auxiliary_loss"].sum(), [sc.itgm.observation_predictor.layers[0].weight])[0]
        for i, ag in enumerate(ref.agents):
            r_pred = torch.autograd.grad(theirs["auxiliary_loss"][i], [ag.observation_predictor.layers[0].weight], retain_graph=True)[0]
            assert torch.allclose(g_pred[0, i], r_pred.T, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("scheme,env", [("maddpg", "PP-N3-v0"), ("is", "PP-N3-v0")])
def test_same_weights_after_updates(scheme, env):
    learner, ref = make_pair(scheme, env, seeds=(2,), seed_index=0)
    for step in range(3):
        batch = random_batch(learner, seed=10 + step)
        learner.update(batch)
        ref.update(one_seed(batch, 0))
    again = reference.ReferenceMADDPG(learner.ctx.n_agents, learner.ctx.obs_dim, 2, learner.cfg, scheme).load_is_core(learner, 0)
    for (name, p), (_, q) in zip(again.state_dict().items(), ref.state_dict().items()):
        assert torch.allclose(p, q, rtol=1e-4, atol=1e-6), name


# ------------------------------------------------------------------ the single backward pass of MADDPG.update
@pytest.mark.parametrize("scheme", sorted(SINGLE_BACKWARD_SCHEMES))
def test_each_loss_reaches_only_its_own_parameter_group(scheme):
    """What lets ``MADDPG.update`` differentiate the summed losses in one pass."""
    learner, _ = make_pair(scheme, "PP-N3-v0", seeds=(0,), seed_index=0)
    out = learner.losses(to_members(random_batch(learner, seed=4)))
    groups = {"critic_loss": learner.critic_optimizer, "actor_loss": learner.actor_optimizer, "auxiliary_loss": learner.aux_optimizer}
    groups = {k: [p for g in o.param_groups for p in g["params"]] for k, o in groups.items() if o is not None}
    for loss_name in groups:
        for group_name, params in groups.items():
            grads = torch.autograd.grad(out[loss_name].sum(), params, allow_unused=True, retain_graph=True)
            reached = any(g is not None and g.abs().sum() > 0 for g in grads)
            assert reached == (loss_name == group_name), (loss_name, group_name)


@pytest.mark.parametrize("scheme", ["maddpg", "is"])
def test_single_backward_pass_gives_the_per_group_update_bit_for_bit(scheme, monkeypatch):
    one, _ = make_pair(scheme, "PP-N3-v0", seeds=(0, 1), seed_index=0)
    three, _ = make_pair(scheme, "PP-N3-v0", seeds=(0, 1), seed_index=0)
    for step in range(2):
        batch = random_batch(one, seed=20 + step)
        monkeypatch.setattr(maddpg, "SINGLE_BACKWARD", True)
        assert one.single_backward
        one.update(batch)
        monkeypatch.setattr(maddpg, "SINGLE_BACKWARD", False)
        assert not three.single_backward
        three.update(batch)
    for (name, p), (_, q) in zip(one.state_dict().items(), three.state_dict().items()):
        assert torch.equal(p, q), name


@pytest.mark.slow
def test_compiled_update_matches_eager(monkeypatch):
    """``COMPILE_MODE``: the torch.compile'd losses give the eager update up to rounding (minutes to compile)."""
    eager, _ = make_pair("is", "PP-N2-v0", seeds=(0,), seed_index=0)
    compiled, _ = make_pair("is", "PP-N2-v0", seeds=(0,), seed_index=0)
    batch = random_batch(eager, batch=16, seed=7)
    eager.update(batch)
    monkeypatch.setattr(maddpg, "COMPILE_MODE", "default")
    compiled.update(batch)
    for (name, p), (_, q) in zip(eager.state_dict().items(), compiled.state_dict().items()):
        assert torch.allclose(p, q, rtol=1e-4, atol=1e-6), name
