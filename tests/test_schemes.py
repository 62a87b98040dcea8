"""The communication schemes (DIAL, TarMAC, Comm-OA, ATOC, MADDPG-p; with MADDPG and IS in the
matrix): short training runs on every environment, the structure of each channel, gradient
flow through it, and (``slow``) a learning check per scheme."""
from __future__ import annotations

import json
import math

import pandas as pd
import pytest
import torch

from is_core import envs
from is_core.config import preset
from is_core.maddpg import MADDPG, to_members
from is_core.runs import load_checkpoint, load_metrics
from is_core.schemes import registered_schemes, scheme_class
from is_core.schemes.atoc import StackedBiLSTM, agent_positions, group_order
from is_core.schemes.base import SchemeContext, all_agents
from is_core.train import Trainer, evaluate, reference_returns, train
from sanity_env import LEARN  # importing it registers Reach-v0

ENVS = [e for e in envs.registered_ids() if e != "Reach-v0"]  # the paper's environments
SCHEMES = registered_schemes()
NEW = ["dial", "tarmac", "comm_oa", "atoc", "maddpg_p"]
WITH_AUX = {"is", "atoc", "maddpg_p"}


def test_every_scheme_is_registered():
    assert set(NEW) | {"maddpg", "is"} <= set(SCHEMES)


# ----------------------------------------------------------------------------- helpers
def make_ctx(scheme: str, env: str = "PP-N3-v0", seeds=(0,), **kw) -> SchemeContext:
    cfg = preset("tiny", env=env, scheme=scheme, seeds=tuple(seeds), **kw).resolve()
    e = envs.make(env, 1)
    return SchemeContext(seeds=tuple(seeds), n_agents=e.n_agents, obs_dim=e.obs_dim, action_dim=e.action_dim, config=cfg)


def replay_batch(scheme: str, env: str = "PP-N3-v0", seeds=(0,), steps: int = 120, batch: int = 32, **kw):
    """A learner and a member-major minibatch of real replay rows (random warm-up actions)."""
    trainer = Trainer(preset("tiny", env=env, scheme=scheme, seeds=tuple(seeds), warmup_steps=10_000, **kw))
    for _ in range(steps):
        trainer.collect()
    b = to_members(trainer.replay.sample(batch, trainer.sample_gens))
    return trainer.learner, b


def random_obs(ctx: SchemeContext, batch: int = 8, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    s, n = ctx.n_seeds, ctx.n_agents
    return (torch.rand(s, n, batch, ctx.obs_dim, generator=g), 2 * torch.rand(s, n, batch, ctx.action_dim, generator=g) - 1)


# ----------------------------------------------------------------------------- every scheme x every environment
# two evaluations; every environment's first episode (25 to 100 steps) ends after the warm-up
# and before the first evaluation, so both rows follow gradient steps
RUN = dict(seeds=(0, 1), total_steps=200, warmup_steps=50, eval_every=100, checkpoint_every=200, batch_size=32,
           buffer_size=1_000, eval_episodes=1)


@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_short_training_run_writes_finite_results(scheme, env_id, tmp_path):
    run = tmp_path / "run"
    trainer = train(preset("tiny", env=env_id, scheme=scheme, **RUN), run)
    assert trainer.updates > 0
    record = json.loads((run / "config.json").read_text())
    assert record["config"]["scheme"] == scheme and record["config"]["env"] == env_id
    m = load_metrics(run)
    assert m["step"].tolist() == [100, 100, 200, 200] and m["seed"].tolist() == [0, 1, 0, 1]
    assert set(m["scheme"]) == {scheme} and set(m["env"]) == {env_id}
    for col in ("eval_return", "critic_loss", "actor_loss"):
        assert m[col].map(math.isfinite).all(), (col, m[col].tolist())
    assert m["auxiliary_loss"].map(math.isfinite).all() == (scheme in WITH_AUX), m["auxiliary_loss"].tolist()
    state = load_checkpoint(run)
    assert state["loop"]["step"] == 200 and state["loop"]["updates"] == trainer.updates
    fresh = MADDPG(trainer.ctx)
    fresh.load_state_dict(state["learner"])  # strict: every tensor (and DIAL's noise state) round-trips
    for (k, a), b in zip(fresh.state_dict().items(), trainer.learner.state_dict().values()):
        assert torch.equal(a, b), k


@pytest.mark.parametrize("env_id,horizon,attention", [("PP-N4-v0", 3, True), ("PP-N4-v0", 7, True), ("TJ-N3-v0", 5, False),
                                                      ("PP-N3-PO-v0", 5, True)])
def test_is_ablation_variants_train_and_record(env_id, horizon, attention, tmp_path):
    trainer = train(preset("tiny", env=env_id, scheme="is", horizon=horizon, attention=attention, **RUN), tmp_path / "run")
    m = load_metrics(tmp_path / "run")
    assert m[["eval_return", "critic_loss", "actor_loss", "auxiliary_loss"]].map(math.isfinite).all().all()
    rec = evaluate(trainer.learner, env_id, (0, 1), 2, 5, record=True)
    t_len = trainer.envs.episode_length
    assert rec["attention"].shape == (t_len, 2, trainer.ctx.n_agents, 2, horizon)
    assert rec["trajectory"].shape[-2] == horizon
    torch.testing.assert_close(rec["attention"].sum(-1), torch.ones(rec["attention"].shape[:-1]))
    if not attention:
        assert torch.allclose(rec["attention"], torch.full_like(rec["attention"], 1.0 / horizon))
    else:
        assert rec["attention"].std() > 0


@pytest.mark.parametrize("scheme", NEW)
def test_evaluation_records_the_scheme_extras(scheme):
    learner = MADDPG(make_ctx(scheme, seeds=(0, 1)))
    rec = evaluate(learner, "PP-N3-v0", (0, 1), 3, 5, record=True)
    t, s, n, b = 50, 2, 3, 3
    expected = {"dial": {"binary": (t, s, n, b, 5), "logits": (t, s, n, b, 5)},
                "tarmac": {"attention": (t, s, n, b, n)},
                "comm_oa": {},
                "atoc": {"p": (t, s, n, b), "initiate": (t, s, n, b), "communicate": (t, s, b)},
                "maddpg_p": {"trajectory": (t, s, n, b, 5, 26)}}[scheme]
    for k, shape in expected.items():
        assert tuple(rec[k].shape) == shape, k
    assert rec["messages"].shape == (t, s, b, n, learner.scheme.message_dim)


# ----------------------------------------------------------------------------- DIAL
def test_dial_messages_are_noisy_in_training_and_binary_in_evaluation():
    learner = MADDPG(make_ctx("dial"))
    scheme = learner.scheme
    obs, act = random_obs(learner.ctx, batch=64)
    zeros = torch.zeros(1, 3, 64, 5)
    m1, _ = learner.agents.send(obs, act, zeros, training=True)
    m2, _ = learner.agents.send(obs, act, zeros, training=True)
    assert not torch.equal(m1, m2), "training messages must carry fresh channel noise"
    assert ((m1 > 0) & (m1 < 1)).float().mean() > 0.99, "training messages are sigmoids, not bits"
    assert (m1 - torch.sigmoid(scheme.logits(obs))).abs().mean() > 0.05, "the noise must change the messages"
    e1, extras = learner.agents.send(obs, act, zeros, training=False)
    e2, _ = learner.agents.send(obs, act, zeros, training=False)
    assert torch.equal(e1, e2)
    assert set(e1.unique().tolist()) == {0.0, 1.0}
    assert torch.equal(e1, (scheme.logits(obs) > 0).float())
    assert torch.equal(extras["binary"], e1)


def test_dial_noise_state_round_trips_and_is_per_seed():
    ctx = make_ctx("dial", seeds=(0, 1))
    a, b = scheme_class("dial")(ctx), scheme_class("dial")(ctx)
    obs, act = random_obs(ctx)
    a.send(obs, act, None, None, training=True)            # advance a's stream
    b.load_state_dict(a.state_dict())
    ma, _ = a.send(obs, act, None, None, training=True)
    mb, _ = b.send(obs, act, None, None, training=True)
    assert torch.equal(ma, mb)
    # seed 1 stacked with seed 0 draws the same noise (and has the same weights) as seed 1 alone
    stacked, alone = scheme_class("dial")(ctx), scheme_class("dial")(make_ctx("dial", seeds=(1,)))
    torch.testing.assert_close(stacked.send(obs, act, None, None, training=True)[0][1:],
                               alone.send(obs[1:], act[1:], None, None, training=True)[0])


def test_dial_trains_a_message_only_through_the_other_agents_actor_losses():
    learner, b = replay_batch("dial")
    b["first"] = torch.zeros_like(b["first"])
    out = learner.losses(b)
    w = learner.scheme.logits.layers[0].weight
    for j in range(3):
        g = torch.autograd.grad(out["actor_loss"][:, j].sum(), w, retain_graph=True)[0]
        for i in range(3):
            if i == j:
                assert g[0, i].abs().sum() == 0, "own actor loss must not train own message network"
            else:
                assert g[0, i].abs().sum() > 0


# ----------------------------------------------------------------------------- TarMAC
def test_tarmac_weights_sum_to_one_and_follow_the_receivers_query():
    learner = MADDPG(make_ctx("tarmac"))
    scheme = learner.scheme
    obs_prev, act_prev = random_obs(learner.ctx, seed=1)
    obs, act = random_obs(learner.ctx, seed=2)
    m_prev, _ = learner.agents.send(obs_prev, act_prev, torch.zeros(1, 3, 8, scheme.message_dim), training=True)
    assert m_prev.shape[-1] == scheme.d_k + scheme.d_m == 10
    _, extras = learner.agents.send(obs, act, m_prev, training=True)
    alpha = extras["attention"]                                       # [S, N_recv, B, N_send]
    assert alpha.shape == (1, 3, 8, 3)
    torch.testing.assert_close(alpha.sum(-1), torch.ones(1, 3, 8))
    assert alpha.min() > 0
    # what the policy reads is sum_i alpha_ji v_i with the same weights
    c = scheme.deliver(m_prev, obs)
    torch.testing.assert_close(c, torch.einsum("sjbi,sibd->sjbd", alpha, m_prev[..., scheme.d_k:]))
    # changing receiver 1's own observation changes its weights only
    obs2 = obs.clone()
    obs2[:, 1] = torch.rand_like(obs2[:, 1])
    _, extras2 = learner.agents.send(obs2, act, m_prev, training=True)
    alpha2 = extras2["attention"]
    assert (alpha2[:, 1] - alpha[:, 1]).abs().max() > 1e-4
    torch.testing.assert_close(alpha2[:, [0, 2]], alpha[:, [0, 2]])
    # a sender's message [k_i ; v_i] depends on its own observation only (not on what it received)
    torch.testing.assert_close(learner.agents.send(obs_prev, act_prev, m_prev, training=False)[0], m_prev)
    obs_prev2 = obs_prev.clone()
    obs_prev2[:, 0] += 0.3
    m_prev2, _ = learner.agents.send(obs_prev2, act_prev, m_prev, training=True)
    assert (m_prev2[:, 0] - m_prev[:, 0]).abs().max() > 1e-4
    torch.testing.assert_close(m_prev2[:, 1:], m_prev[:, 1:])


# ----------------------------------------------------------------------------- Comm-OA
def test_comm_oa_message_is_observation_and_action_without_gradient():
    learner = MADDPG(make_ctx("comm_oa"))
    scheme = learner.scheme
    assert list(scheme.parameters()) == [] and scheme.actor_parameters() == [] and not scheme.differentiable
    obs, act = random_obs(learner.ctx)
    obs.requires_grad_(True)
    m, _ = learner.agents.send(obs, act, torch.zeros(1, 3, 8, 26), training=True)
    assert torch.equal(m[..., :24], obs.detach()) and torch.equal(m[..., 24:], act)
    assert not m.requires_grad
    extra = scheme.deliver(m, obs)
    for j in range(3):  # every receiver reads all N messages, in agent order
        assert torch.equal(extra[:, j], torch.cat([m[:, i] for i in range(3)], dim=-1))
    # no gradient path from a receiver's actor loss back to a sender's observation
    learner2, b = replay_batch("comm_oa")
    b["first"] = torch.zeros_like(b["first"])
    b["obs_prev"].requires_grad_(True)
    out = learner2.losses(b)
    g = torch.autograd.grad(out["actor_loss"][:, 0].sum(), b["obs_prev"], allow_unused=True)[0]
    assert g is None or g.abs().sum() == 0


# ----------------------------------------------------------------------------- ATOC
@pytest.mark.parametrize("env_id", [i for i in ENVS if i.split("-")[0] in ("PP", "CN", "TJ")])
def test_atoc_reads_each_agents_own_position_from_its_observation(env_id):
    env = envs.make(env_id, 5, seed=3)
    obs = env.reset()
    for _ in range(3):
        obs, *_ = env.step(env.random_actions())
    truth = {"PP": lambda: env.pred_pos, "CN": lambda: env.agent_pos, "TJ": lambda: env.positions()}[env.name]()
    pos = agent_positions(obs.transpose(0, 1).unsqueeze(0), env.name)      # [1, N, B, 2]
    torch.testing.assert_close(pos[0].transpose(0, 1), truth)
    assert agent_positions(obs.transpose(0, 1).unsqueeze(0), "XX") is None


def test_atoc_group_order_initiator_first_then_by_distance():
    pos = torch.tensor([[0.0, 0.0], [0.9, 0.0], [0.2, 0.0], [0.5, 0.0]]).view(1, 4, 1, 2)
    order = group_order(torch.tensor([[1]]), pos, 4)
    assert order.tolist() == [[[1, 3, 2, 0]]]
    assert group_order(torch.tensor([[2]]), None, 4).tolist() == [[[2, 0, 1, 3]]]


def test_atoc_bidirectional_lstm_matches_torch():
    torch.manual_seed(0)
    lstm = StackedBiLSTM(2, 5, 4, 5)
    lstm.reset_parameters((0, 1), stream=7)
    seq = torch.randn(2, 3, 6, 5)                                          # [S, L, B, F]
    ref = torch.nn.LSTM(5, 4, bidirectional=True)
    for s in range(2):
        with torch.no_grad():
            for d, suffix in enumerate(("", "_reverse")):
                getattr(ref, "weight_ih_l0" + suffix).copy_(lstm.ih.weight[s, d].T)
                getattr(ref, "weight_hh_l0" + suffix).copy_(lstm.hh.weight[s, d].T)
                getattr(ref, "bias_ih_l0" + suffix).copy_(lstm.ih.bias[s, d, 0])
                getattr(ref, "bias_hh_l0" + suffix).zero_()
            expected, _ = ref(seq[s])                                      # [L, B, 2H]
        torch.testing.assert_close(lstm.hidden_states(seq)[s], expected)


def test_atoc_messages_follow_the_initiator():
    learner = MADDPG(make_ctx("atoc", env="PP-N4-v0"))
    scheme = learner.scheme
    obs, act = random_obs(learner.ctx, batch=16)
    zeros = torch.zeros(1, 4, 16, 5)
    h = scheme.thought(obs)
    last = scheme.initiator.layers[-1].bias
    with torch.no_grad():
        last.fill_(-20.0)                                                  # nobody initiates
    m, ex = learner.agents.send(obs, act, zeros, training=False)
    assert ex["initiate"].sum() == 0 and ex["communicate"].sum() == 0
    torch.testing.assert_close(m, h)
    with torch.no_grad():
        last.fill_(-20.0)
        last[0, 2].fill_(20.0)                                             # agent 2 always initiates
    m, ex = learner.agents.send(obs, act, zeros, training=False)
    assert ex["initiate"][:, 2].all() and ex["initiate"][:, [0, 1, 3]].sum() == 0 and ex["communicate"].all()
    integrated = scheme.integrate(h, agent_positions(obs, "PP"), torch.full((1, 16), 2))
    torch.testing.assert_close(m, integrated)
    assert (m - h).abs().max() > 1e-3
    # the integrated thought of an agent depends on the other agents' thoughts
    obs2 = obs.clone()
    obs2[:, 0] += 0.5
    m2, _ = learner.agents.send(obs2, act, zeros, training=False)
    assert (m2[:, 3] - m[:, 3]).abs().max() > 1e-4


def test_atoc_gain_matches_a_direct_computation():
    learner, b = replay_batch("atoc")
    scheme = learner.scheme
    h, target, mask, gain = scheme.initiator_targets(b, learner.agents.policy, learner.critics)
    pos = agent_positions(b["obs_prev"], "PP")
    with torch.no_grad():
        q0 = learner.critics(b["obs"], all_agents(learner.agents.policy(b["obs"], h))).mean(1)
        for c in range(3):
            integ = scheme.integrate(h, pos, torch.full((1, h.shape[2]), c))
            q = learner.critics(b["obs"], all_agents(learner.agents.policy(b["obs"], integ))).mean(1)
            torch.testing.assert_close(gain[:, c], (q - q0).squeeze(-1))
    valid = target[:, :, mask[0, 0]]
    assert torch.allclose(valid.amin(-1), torch.zeros(1, 3)) and torch.allclose(valid.amax(-1), torch.ones(1, 3))


def test_atoc_initiator_loss_moves_p_towards_the_normalised_gain():
    learner, b = replay_batch("atoc", batch=64)
    scheme = learner.scheme
    h, target, mask, _ = scheme.initiator_targets(b, learner.agents.policy, learner.critics)
    valid = mask.expand_as(target)
    p0 = scheme.initiator(h).squeeze(-1).detach()
    losses = []
    for _ in range(30):
        loss, _ = scheme.auxiliary_loss(b, policy=learner.agents.policy, critic=learner.critics)
        losses.append(float(loss.detach().sum()))
        learner.aux_optimizer.zero_grad()
        loss.sum().backward()
        assert all(p.grad is None or p.grad.abs().sum() == 0 for p in scheme.thought.parameters())
        learner.aux_optimizer.step()
    p1 = scheme.initiator(h).squeeze(-1).detach()
    assert losses[-1] < losses[0] - 1e-3, losses
    moved = (p1 - p0)[valid]
    wanted = (target - p0)[valid]
    assert (moved * wanted).sum() > 0                                   # towards the targets overall
    assert ((moved * wanted) > 0).float().mean() > 0.5                  # and for most rows
    assert (p1 - target)[valid].abs().mean() < (p0 - target)[valid].abs().mean()
    # the critics and actors are untouched by the initiator's optimiser: same targets
    _, target_after, _, _ = scheme.initiator_targets(b, learner.agents.policy, learner.critics)
    torch.testing.assert_close(target_after, target)


def test_atoc_refuses_more_than_four_agents(monkeypatch):
    cfg = preset("tiny", env="PP-N4-v0", scheme="atoc").resolve()

    class Five:
        n_agents = 5

    monkeypatch.setattr(envs, "make", lambda *a, **k: Five())
    with pytest.raises(ValueError, match="N <= 4"):
        scheme_class("atoc").check_config(cfg)
    with pytest.raises(ValueError, match="N <= 4"):
        scheme_class("atoc")(SchemeContext(seeds=(0,), n_agents=5, obs_dim=28, action_dim=2, config=cfg))


# ----------------------------------------------------------------------------- MADDPG-p
def test_maddpg_p_policy_reads_no_other_agents_information():
    learner, b = replay_batch("maddpg_p")
    b["first"] = torch.zeros_like(b["first"])
    agents = learner.agents

    def own_view(batch):
        m, _ = agents.send(batch["obs_prev"], batch["act_prev"], batch["msg_pp"], training=True)
        return m, agents.scheme.deliver(m, batch["obs"]), agents.policy(batch["obs"], m)

    m, extra, act = own_view(b)
    assert not m.requires_grad and m.shape[-1] == 5 * 26
    torch.testing.assert_close(extra, m)
    for i in range(3):
        other = dict(b)
        g = torch.Generator().manual_seed(i)
        for k in ("obs_prev", "act_prev", "msg_pp", "obs"):
            x = b[k].clone()
            for j in range(3):
                if j != i:
                    x[:, j] = torch.rand(x[:, j].shape, generator=g)
            other[k] = x
        m2, extra2, act2 = own_view(other)
        assert torch.equal(extra2[:, i], extra[:, i]) and torch.equal(act2[:, i], act[:, i])
        own = dict(b)
        own["obs_prev"] = b["obs_prev"].clone()
        own["obs_prev"][:, i] += 0.1
        _, extra3, act3 = own_view(own)
        assert (extra3[:, i] - extra[:, i]).abs().max() > 1e-4 and (act3[:, i] - act[:, i]).abs().max() > 1e-6
    # the message is the own ITGM rollout of t-1, flattened
    traj = agents.scheme.itgm.rollout(b["obs_prev"], b["act_prev"], b["msg_pp"], agents.policy)
    torch.testing.assert_close(m, traj.flatten(-2))
    # its predictors learn from eqs. 12-13 only; the actor loss does not reach them
    out = learner.losses(b)
    assert agents.scheme.actor_parameters() == []
    grads = torch.autograd.grad(out["actor_loss"].sum(), agents.scheme.auxiliary_parameters(), allow_unused=True)
    assert all(g is None for g in grads)
    assert torch.isfinite(out["auxiliary_loss"]).all() and out["auxiliary_loss"].shape == (1, 3)


# ----------------------------------------------------------------------------- gradient through the channel
MESSAGE_WEIGHT = {"dial": lambda s: s.logits.layers[0].weight, "tarmac": lambda s: s.sender.layers[0].weight,
                  "atoc": lambda s: s.thought.layers[0].weight, "is": lambda s: s.w_v.weight}


@pytest.mark.parametrize("scheme", sorted(MESSAGE_WEIGHT))
def test_receivers_actor_loss_reaches_every_senders_message_parameters(scheme):
    learner, b = replay_batch(scheme)
    b["first"] = torch.zeros_like(b["first"])
    if scheme == "atoc":
        with torch.no_grad():
            learner.scheme.initiator.layers[-1].bias.fill_(20.0)          # everyone communicates
    assert learner.scheme.differentiable
    out = learner.losses(b)
    w = MESSAGE_WEIGHT[scheme](learner.scheme)
    for j in range(3):
        g = torch.autograd.grad(out["actor_loss"][:, j].sum(), w, retain_graph=True)[0]
        for i in range(3):
            if i != j:
                assert g[0, i].abs().sum() > 0, f"sender {i} got no gradient from receiver {j}"


@pytest.mark.parametrize("scheme", ["comm_oa", "maddpg_p", "maddpg"])
def test_non_differentiable_schemes_have_no_message_parameters(scheme):
    learner = MADDPG(make_ctx(scheme))
    assert not learner.scheme.differentiable and learner.scheme.actor_parameters() == []


@pytest.mark.parametrize("scheme", NEW)
def test_each_loss_reaches_only_its_own_parameter_group(scheme):
    """What lets the backbone take all three gradients from one backward pass
    (``is_core.maddpg.SINGLE_BACKWARD_SCHEMES``): no loss reaches another group's parameters."""
    learner, b = replay_batch(scheme, env="PP-N4-v0" if scheme == "atoc" else "PP-N3-v0")
    b["first"] = torch.zeros_like(b["first"])
    if scheme == "atoc":
        with torch.no_grad():
            learner.scheme.initiator.layers[-1].bias.add_(3.0)            # the channel is in use, p not saturated
    out = learner.losses(b)
    groups = {"critic_loss": learner.critic_optimizer, "actor_loss": learner.actor_optimizer}
    if learner.aux_optimizer is not None:
        groups["auxiliary_loss"] = learner.aux_optimizer
    assert ("auxiliary_loss" in out) == (learner.aux_optimizer is not None)
    params = {k: [p for g in o.param_groups for p in g["params"]] for k, o in groups.items()}
    for loss_name in groups:
        for group, ps in params.items():
            grads = torch.autograd.grad(out[loss_name].sum(), ps, allow_unused=True, retain_graph=True)
            reached = any(g is not None and g.abs().sum() > 0 for g in grads)
            assert reached == (group == loss_name), (loss_name, group)


# ----------------------------------------------------------------------------- learning (slow)
# The paper's tasks are not learned by any scheme within a CI budget (PP-N2-v0 with the paper's
# settings: MADDPG's deterministic policy is still below uniform random actions after 24,000
# steps; the book's reproduction report has the stored runs). So, like the backbone's check in
# tests/test_training.py, each scheme's learning check runs the real trainer on the sanity task
# Reach-v0 (tests/sanity_env.py) with the same settings, and must pass on every seed.


@pytest.mark.slow
@pytest.mark.parametrize("scheme", NEW)
def test_learning_beats_random_actions(scheme):
    """Every seed of every baseline closes at least half of the gap from random to scripted actions."""
    cfg = preset("paper", scheme=scheme, **LEARN)
    ref = reference_returns("Reach-v0", episodes=10, eval_seed=cfg.eval_seed)
    trainer = train(cfg)
    last = pd.DataFrame(trainer.metrics).query("step == @trainer.step")["eval_return"]
    gap = ref["heuristic"] - ref["random"]
    assert gap > 10 and len(last) == len(cfg.seeds)
    assert last.min() > ref["random"] + 0.5 * gap, (scheme, last.tolist(), ref)
