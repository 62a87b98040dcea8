"""Message ablations and imagined-trajectory accuracy: they change only the messages, and they
measure what they say (hand-made learners and records with known answers)."""
from __future__ import annotations

from types import SimpleNamespace

import pandas as pd
import pytest
import torch

from is_core import analysis as an
from is_core import envs
from is_core.config import preset
from is_core.maddpg import MADDPG
from is_core.schemes.base import SchemeContext
from is_core.train import evaluate

ENV, SEEDS, EPISODES, EVAL_SEED = "PP-N2-v0", (0, 1), 4, 77


class HandMade:
    """A learner whose messages are the PP heuristic's action for the sender's observation, and whose
    policy either plays the received message (``copies=True``: the action of its own slot) or the
    heuristic of its own observation, ignoring the messages."""

    def __init__(self, copies: bool):
        self.env = envs.make(ENV, EPISODES)
        self.copies = copies
        scheme = SimpleNamespace(message_dim=self.env.action_dim, name="hand-made")
        self.scheme = scheme
        self.agents = SimpleNamespace(policy=self.policy, send=self.send, scheme=scheme)

    def _heuristic(self, o):  # members layout [S, N, E, O] -> [S, N, E, A]
        return torch.stack([self.env.heuristic(o[s].transpose(0, 1)).transpose(0, 1) for s in range(o.shape[0])])

    def policy(self, o, received, pre_activation=False):
        a = received if self.copies else self._heuristic(o)
        pre = torch.atanh(a.clamp(-0.999, 0.999))
        return pre if pre_activation else torch.tanh(pre)

    def send(self, o, act, received, *, training):
        return self._heuristic(o), {}


class Still(HandMade):
    """Zero actions whatever it receives: the return of a copier that receives zeros."""

    def policy(self, o, received, pre_activation=False):
        return torch.zeros(*o.shape[:-1], self.env.action_dim)


def _returns(learner, variants):
    return an.ablation_returns(learner, ENV, SEEDS, EPISODES, EVAL_SEED, variants).set_index(["variant", "seed"])


def test_a_policy_that_ignores_the_messages_shows_zero_drop_under_every_ablation():
    df = _returns(HandMade(copies=False), ["zeroed", "shuffled", "delayed-1", "delayed-5"])
    assert (df["drop"] == 0).all()
    assert df.loc["intact", "eval_return"].min() > 6.0  # the heuristic catches prey: the test is not vacuous


def test_a_policy_that_copies_its_message_loses_everything_when_the_messages_are_zeroed():
    df = _returns(HandMade(copies=True), ["zeroed", "delayed-1"])
    still = evaluate(Still(copies=True), ENV, SEEDS, EPISODES, EVAL_SEED)["return"]
    intact = torch.tensor(df.loc["intact", "eval_return"].tolist())
    zeroed = torch.tensor(df.loc["zeroed", "eval_return"].tolist())
    assert torch.equal(zeroed, still.to(zeroed.dtype))                   # zeroed messages = standing still
    assert torch.allclose(torch.tensor(df.loc["zeroed", "drop"].tolist()), intact - still.to(intact.dtype))
    assert (intact > still).all()                                         # the full drop is a real one
    assert (df.loc["delayed-1", "drop"] != 0).any()                       # a stale message changes the play


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_derangement_is_a_permutation_without_fixed_points(n):
    perm = an.derangement(500, n, torch.Generator().manual_seed(3))
    assert torch.equal(perm.sort(1).values, torch.arange(n).expand(500, n))
    if n > 1:
        assert not (perm == torch.arange(n)).any()
    if n >= 3:  # more than one derangement is drawn
        assert len({tuple(r) for r in perm.tolist()}) > 1


def test_shuffling_moves_every_message_and_loses_or_duplicates_none():
    msg = torch.arange(2 * 3 * 4 * 5, dtype=torch.float32).reshape(2, 3, 4, 5)  # [S, N, E, d], all distinct
    out = an.Shuffled(seed=1)(msg)
    assert out.shape == msg.shape
    for s in range(2):
        for e in range(4):
            sent, got = msg[s, :, e], out[s, :, e]
            assert sorted(map(tuple, got.tolist())) == sorted(map(tuple, sent.tolist()))  # a permutation of the senders
            assert all(not torch.equal(got[i], sent[i]) for i in range(3))              # none in its own slot


def test_delayed_messages_are_those_of_k_steps_earlier_and_zeros_before():
    d = an.Delayed(2)
    ms = [torch.full((1, 2, 1, 3), float(t + 1)) for t in range(5)]
    got = [d(m) for m in ms]
    assert all(torch.equal(g, torch.zeros_like(g)) for g in got[:2])
    assert [float(g[0, 0, 0, 0]) for g in got[2:]] == [1.0, 2.0, 3.0]


def _is_learner(horizon):
    cfg = preset("paper", env=ENV, scheme="is", seeds=SEEDS, horizon=horizon).resolve()
    env = envs.make(ENV, 1)
    return MADDPG(SchemeContext(seeds=SEEDS, n_agents=env.n_agents, obs_dim=env.obs_dim, action_dim=env.action_dim, config=cfg))


def test_true_step_changes_nothing_when_h_is_1_and_the_message_when_h_is_5():
    df1 = _returns(_is_learner(1), ["true-step"])
    assert (df1["drop"] == 0).all()
    learner = _is_learner(5)
    o = torch.randn(2, 2, 3, learner.ctx.obs_dim)
    a, r = torch.rand(2, 2, 3, 2) * 2 - 1, torch.randn(2, 2, 3, learner.scheme.message_dim)
    intact, _ = learner.agents.send(o, a, r, training=False)
    ablated, extras = an.true_step_send(learner)(o, a, r, training=False)
    assert intact.shape == ablated.shape and not torch.allclose(intact, ablated)
    assert torch.allclose(extras["attention"].sum(-1), torch.ones(2, 2, 3))
    with pytest.raises(ValueError, match="scheme 'is' only"):
        an.ablation_hooks("true-step", HandMade(True))
    with pytest.raises(ValueError, match="allowed: intact, zeroed"):
        an.ablation_hooks("reversed", HandMade(True))


def _record(t_len=3, h=3):
    """One seed, one agent, one episode, O = A = 1: obs o_t = t, action a_t = 10 t."""
    obs = torch.arange(t_len + 1, dtype=torch.float32).reshape(t_len + 1, 1, 1, 1, 1)
    act = 10 * torch.arange(t_len, dtype=torch.float32).reshape(t_len, 1, 1, 1, 1)
    traj = torch.zeros(t_len, 1, 1, 1, h, 2)
    for t in range(t_len):
        for k in range(h):
            traj[t, 0, 0, 0, k] = torch.tensor([t + k, 10.0 * (t + k)])  # the perfect imagination
    return {"obs": obs, "actions": act, "trajectory": traj}


def test_a_perfect_imagination_has_zero_error():
    acc = an.imagination_accuracy(_record())
    assert (acc["error"] == 0).all() and (acc["ratio"] == 0).all()
    assert sorted(acc["k"].unique()) == [1, 2]


def test_accuracy_matches_a_hand_computation_on_a_two_step_example():
    rec = _record(t_len=3, h=3)
    rec["trajectory"][:, ..., 1, 0] += torch.tensor([1.0, -3.0, 5.0]).reshape(3, 1, 1, 1)  # imagined o_{t+1} off by 1, -3, (5)
    acc = an.imagination_accuracy(rec).set_index(["quantity", "k"])
    # k = 1 uses t = 0, 1 (t <= T - 1 - k): errors |1|, |-3| -> 2; standing still is off by 1 each step
    assert acc.loc[("observation", 1), "error"] == pytest.approx(2.0)
    assert acc.loc[("observation", 1), "standstill"] == pytest.approx(1.0)
    assert acc.loc[("observation", 1), "ratio"] == pytest.approx(2.0)
    # k = 2 uses t = 0 only: exact, standing still off by 2; actions are exact, standing still off by 10 k
    assert acc.loc[("observation", 2), "error"] == 0 and acc.loc[("observation", 2), "standstill"] == pytest.approx(2.0)
    assert acc.loc[("action", 2), "standstill"] == pytest.approx(20.0) and acc.loc[("action", 1), "ratio"] == 0


def test_attention_over_time_keeps_the_weights_of_each_step():
    alpha = torch.softmax(torch.randn(6, 2, 3, 4, 5), dim=-1)  # [T, S, N, E, H]
    df = an.attention_over_time({"attention": alpha})
    assert len(df) == 6 * 2 * 5
    sums = df.groupby(["seed", "t"])["weight"].sum()
    assert sums.to_numpy() == pytest.approx(1.0, abs=1e-6)
    assert df.query("seed == 1 and t == 4 and k == 2")["weight"].item() == pytest.approx(float(alpha[4, 1, :, :, 2].mean()))


def _tiny_run(root, env):
    from is_core.experiments import run_name
    from is_core.train import train

    cfg = preset("tiny", scheme="is", seeds=(0, 1), env=env, total_steps=300, warmup_steps=200, eval_every=300,
                 checkpoint_every=300, batch_size=16, buffer_size=1000, eval_episodes=2)
    train(cfg, root / run_name(cfg))
    return run_name(cfg), cfg


def test_cross_evaluation_plays_a_runs_policies_on_its_own_task_as_evaluate_does_and_on_the_other_as_well(tmp_path):
    from is_core.train import load_learner

    run, cfg = _tiny_run(tmp_path, "PP-N3-v0")
    df = an.cross_evaluation(tmp_path, [run], ["PP-N3-v0", "PP-N3-PO-v0"], episodes=3)
    assert list(df.columns) == ["run", "trained_on", "evaluated_on", "settings", "seed", "eval_return"] and len(df) == 4
    assert (df["settings"] == "").all()
    assert set(df["trained_on"]) == {"PP-N3-v0"} and df["seed"].tolist() == [0, 1, 0, 1]
    learner, _ = load_learner(tmp_path / run)
    for env_id in ("PP-N3-v0", "PP-N3-PO-v0"):  # each task's rows are what evaluate gives on that task, seed by seed
        want = evaluate(learner, env_id, cfg.seeds, 3, cfg.eval_seed)["return"].tolist()
        assert df[df["evaluated_on"] == env_id]["eval_return"].tolist() == pytest.approx(want, abs=1e-6)
    # the partially observable task blanks far entities, so the same policy and episodes give other returns
    own, other = (df[df["evaluated_on"] == e]["eval_return"].to_numpy() for e in ("PP-N3-v0", "PP-N3-PO-v0"))
    assert not (own == other).all()
    summary = an.cross_summary(df)
    assert summary[["trained_on", "evaluated_on"]].values.tolist() == [["PP-N3-v0", "PP-N3-v0"], ["PP-N3-v0", "PP-N3-PO-v0"]]
    assert summary["mean"].tolist() == pytest.approx([own.mean(), other.mean()]) and (summary["n_seeds"] == 2).all()
    assert (summary["low"] <= summary["mean"]).all() and (summary["mean"] <= summary["high"]).all()


def test_cross_evaluation_with_a_replaced_sensing_range_is_the_task_registered_with_that_range(tmp_path):
    # PP-N3-PO-v0 is PP-N3-v0 with a sensing range of 0.5: the same policy on the same episodes returns the same
    run, _ = _tiny_run(tmp_path, "PP-N3-v0")
    po = an.cross_evaluation(tmp_path, [run], ["PP-N3-PO-v0"], episodes=3)
    ranged = an.cross_evaluation(tmp_path, [run], ["PP-N3-v0"], episodes=3, settings={"sensor_range": 0.5})
    assert ranged["settings"].tolist() == ["sensor_range=0.5"] * 2
    assert ranged["eval_return"].tolist() == po["eval_return"].tolist()
    full = an.cross_evaluation(tmp_path, [run], ["PP-N3-v0"], episodes=3)
    assert ranged["eval_return"].tolist() != full["eval_return"].tolist()
    summary = an.cross_summary(pd.concat([full, ranged]))
    assert summary["settings"].tolist() == ["", "sensor_range=0.5"]
    with pytest.raises(ValueError, match="unknown setting"):
        an.cross_evaluation(tmp_path, [run], ["PP-N3-v0"], episodes=3, settings={"sensing": 0.5})


def test_cross_evaluation_refuses_a_task_whose_observations_the_policy_cannot_read(tmp_path):
    run, _ = _tiny_run(tmp_path, "PP-N3-v0")
    with pytest.raises(ValueError, match=r"trained on PP-N3-v0 .* PP-N2-v0 has \(2, 22, 2\)"):
        an.cross_evaluation(tmp_path, [run], ["PP-N2-v0"])


def test_the_sensing_range_sweep_is_one_cross_evaluation_per_range(tmp_path):
    run, _ = _tiny_run(tmp_path, "PP-N3-v0")
    sweep = an.sensing_range_sweep(tmp_path, [run], "PP-N3-v0", [0.5, 5.0], episodes=3)
    assert sweep["sensor_range"].tolist() == [0.5, 5.0] and (sweep["n_seeds"] == 2).all()
    po = an.cross_summary(an.cross_evaluation(tmp_path, [run], ["PP-N3-PO-v0"], episodes=3))
    full = an.cross_summary(an.cross_evaluation(tmp_path, [run], ["PP-N3-v0"], episodes=3))
    # a range of 0.5 is the registered partially observable task; 5 covers the square, the fully observable one
    assert sweep["mean"].tolist() == pytest.approx([po["mean"].iloc[0], full["mean"].iloc[0]])


def test_prey_attention_finds_the_step_that_reaches_a_live_prey_and_scores_attention_against_chance():
    """PP N=2 (9 prey on the lattice {0.1, 0.5, 0.9}^2, touching distance 0.125), two seeds, two steps, H = 3. Agent 0
    imagines itself reaching prey (0.5, 0.5) at k = 2, agent 1 prey (0.9, 0.9) at k = 1; the position each imagines for
    the other agent touches a prey at every step (only one's own position counts). At t = 1 agent 0's trajectory
    reaches only the removed prey (0.1, 0.1), so that agent-step is no sample. Seed 0 attends one-hot to k*, seed 1
    uniformly."""
    n, o_dim, h = 2, 2 * (2 + 9), 3
    lattice = [(x, y) for x in (0.1, 0.5, 0.9) for y in (0.1, 0.5, 0.9)]
    obs = torch.zeros(3, 2, 1, n, o_dim)                       # [T+1, S, E, N, O]
    ents = [(0.3, 0.3), (0.7, 0.7)] + lattice
    ents[2] = (0.0, 0.0)                                       # prey (0.1, 0.1) removed
    obs[:] = torch.tensor(ents).flatten()
    own = {(0, 0): [(0.3, 0.3), (0.3, 0.3), (0.5, 0.5)], (0, 1): [(0.7, 0.7), (0.9, 0.9), (0.9, 0.9)],
           (1, 0): [(0.3, 0.3), (0.1, 0.1), (0.3, 0.3)], (1, 1): [(0.7, 0.7), (0.9, 0.9), (0.7, 0.7)]}
    traj = torch.zeros(2, 2, n, 1, h, o_dim + 2)               # [T, S, N, E, H, O+A]
    for (t, i), path in own.items():
        for k, p in enumerate(path):
            traj[t, :, i, 0, k, :o_dim] = obs[t, 0, 0, i]
            traj[t, :, i, 0, k, 2 * i:2 * i + 2] = torch.tensor(p)
            traj[t, :, i, 0, k, 2 * (1 - i):2 * (1 - i) + 2] = torch.tensor((0.5, 0.5))  # the other agent, on a prey
    kstar = {(0, 0): 2, (0, 1): 1, (1, 1): 1}
    alpha = torch.full((2, 2, n, 1, h), 1.0 / h)
    for (t, i), k in kstar.items():
        alpha[t, 0, i, 0] = torch.nn.functional.one_hot(torch.tensor(k), h).float()
    alpha[1, 0, 0, 0] = torch.tensor([1.0, 0.0, 0.0])         # the non-sample's weights play no part
    df = an.prey_attention({"obs": obs, "trajectory": traj, "attention": alpha}, "PP-N2-v0").set_index("seed")
    assert df["samples"].tolist() == [3, 3] and df["share"].tolist() == pytest.approx([0.75, 0.75])
    # k* is 2 once and 1 twice: chance = sum_k p(top = k) p(k* = k)
    assert df.loc[0, "hit"] == 1.0 and df.loc[0, "chance"] == pytest.approx((1 / 3) ** 2 + (2 / 3) ** 2)
    assert df.loc[0, "excess"] == pytest.approx(1 - ((1 / 3) ** 2 + (2 / 3) ** 2))
    assert df.loc[1, "hit"] == 0.0 and df.loc[1, "chance"] == 0.0 and df.loc[1, "excess"] == pytest.approx(0.0, abs=1e-7)


def test_others_prediction_scores_the_imagined_positions_of_the_other_agents_only():
    """PP N=2, one seed, one episode, T = 4, H = 3: agent 1 moves +0.1 in x per step, agent 0 stands still. Agent 0
    imagines agent 1 exactly; agent 1 imagines agent 0 off by 0.3 in y; each imagines itself far off (not scored)."""
    n, o_dim, h, t_len = 2, 2 * (2 + 9), 3, 4
    obs = torch.zeros(t_len + 1, 1, 1, n, o_dim)
    pos = lambda t: torch.tensor([[0.2, 0.2], [0.1 + 0.1 * t, 0.5]])  # noqa: E731
    for t in range(t_len + 1):
        obs[t, 0, 0, :, :2 * n] = pos(t).flatten()
    traj = torch.zeros(t_len, 1, n, 1, h, o_dim + 2)
    for t in range(t_len):
        for k in range(h):
            future = pos(t + k).clone()
            traj[t, 0, 0, 0, k, :2 * n] = torch.cat([torch.tensor([9.0, 9.0]), future[1]])   # agent 0: itself off, agent 1 exact
            traj[t, 0, 1, 0, k, :2 * n] = torch.cat([future[0] + torch.tensor([0.0, 0.3]), torch.tensor([9.0, 9.0])])
    df = an.others_prediction({"obs": obs, "trajectory": traj}, n, window=2).set_index("k")
    # error: the mean of 0 (agent 0 on agent 1) and 0.3 (agent 1 on agent 0); standing still: agent 1 moved 0.1 k, agent 0 not
    assert df["error"].tolist() == pytest.approx([0.15, 0.15])
    assert df["standstill"].tolist() == pytest.approx([0.05, 0.10])
    assert df["ratio"].tolist() == pytest.approx([3.0, 1.5])
    assert df.loc[1, "early"] == pytest.approx(0.15) and df.loc[1, "late_standstill"] == pytest.approx(0.05)


def test_message_plan_shift_is_zero_when_nothing_is_received_and_positive_when_messages_flow(tmp_path):
    from is_core.train import load_learner

    run, cfg = _tiny_run(tmp_path, "PP-N3-v0")
    learner, cfg = load_learner(tmp_path / run)
    told = an.message_plan_shift(learner, cfg.env, cfg.seeds, 2, cfg.eval_seed)
    h = cfg.horizon
    assert list(told.columns) == ["seed", "k", "shift", "reach"] and len(told) == len(cfg.seeds) * (h - 1)
    assert (told["reach"] > 0).all() and (told["shift"] >= 0).all() and told["shift"].max() > 0
    silent = an.message_plan_shift(learner, cfg.env, cfg.seeds, 2, cfg.eval_seed, deliver=an.zeroed)
    assert (silent["shift"] == 0).all() and (silent["reach"] > 0).all()
