"""MADDPG and Intention Sharing written the way typical MADDPG repositories write them.

The yardstick of ``python -m is_core.bench``: one ``nn.Module`` per agent holding plain
``nn.Linear`` layers, a Python loop over agents wherever there is one agent's work to do,
one Adam optimiser per agent and network group (``torch.optim.Adam`` with its defaults),
``loss.backward()`` and a per-parameter soft update of the targets.
It computes the same losses as :class:`is_core.maddpg.MADDPG` on the same weights and
batch (``tests/test_reference_equivalence.py`` checks it): all losses of a step are
computed with the parameters before the step, the actor loss trains the actors and the
message parameters only, and the IS stop-gradients are the ones of
:mod:`is_core.schemes.intention_sharing`.
It is one seed: several seeds are several ``ReferenceMADDPG`` objects, updated one after
another (as separate runs would be).

Tensors are batch-first, one tensor per agent: ``obs[i]`` is ``[B, O]``.
"""
from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn


class MLP(nn.Module):
    """``sizes[0] -> ... -> sizes[-1]``, ReLU between layers, ``out`` activation at the end."""

    def __init__(self, sizes, out: str = "none"):
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out = out

    def forward(self, x):
        for k, layer in enumerate(self.layers):
            x = layer(x)
            if k < len(self.layers) - 1:
                x = F.relu(x)
        return torch.tanh(x) if self.out == "tanh" else x


class Agent(nn.Module):
    """One agent's networks: actor, centralized critic, and for IS its ITGM and attention module."""

    def __init__(self, n_agents, obs_dim, act_dim, cfg, scheme: str):
        super().__init__()
        n, o, a = n_agents, obs_dim, act_dim
        d_m = cfg.message_dim if scheme == "is" else 0
        self.actor = MLP([o + n * d_m, *cfg.hidden, a], "tanh")
        self.critic = MLP([n * (o + a), *cfg.hidden, 1])
        if scheme == "is":
            self.action_predictor = MLP([o, *cfg.action_predictor_hidden, (n - 1) * a], "tanh")
            self.observation_predictor = MLP([o + n * a, *cfg.predictor_hidden, o])
            self.w_q = nn.Linear(n * d_m, cfg.attention_dim, bias=False)
            self.w_k = nn.Linear(o + a, cfg.attention_dim, bias=False)
            self.w_v = nn.Linear(o + a, d_m, bias=False)

    def message_parameters(self):
        return [*self.w_q.parameters(), *self.w_k.parameters(), *self.w_v.parameters()]

    def predictor_parameters(self):
        return [*self.action_predictor.parameters(), *self.observation_predictor.parameters()]


class ReferenceMADDPG(nn.Module):
    """One seed of MADDPG (``scheme="maddpg"``) or IS (``scheme="is"``), agent by agent."""

    def __init__(self, n_agents, obs_dim, act_dim, cfg, scheme: str = "is"):
        super().__init__()
        if scheme not in ("maddpg", "is"):
            raise ValueError(f"the reference implements the schemes 'maddpg' and 'is', not {scheme!r}")
        self.n, self.cfg, self.scheme = n_agents, cfg, scheme
        self.agents = nn.ModuleList(Agent(n_agents, obs_dim, act_dim, cfg, scheme) for _ in range(n_agents))
        self.target_agents = copy.deepcopy(self.agents).requires_grad_(False)
        self._make_optimizers()

    def _make_optimizers(self):
        cfg = self.cfg
        self.actor_optimizers, self.critic_optimizers, self.aux_optimizers = [], [], []
        for ag in self.agents:
            actor_params = list(ag.actor.parameters()) + (ag.message_parameters() if self.scheme == "is" else [])
            self.actor_optimizers.append(torch.optim.Adam(actor_params, lr=cfg.actor_lr))
            self.critic_optimizers.append(torch.optim.Adam(ag.critic.parameters(), lr=cfg.critic_lr))
            if self.scheme == "is":
                self.aux_optimizers.append(torch.optim.Adam(ag.predictor_parameters(), lr=cfg.predictor_lr))

    # ------------------------------------------------------------------ acting and messages
    def policy(self, agents, i, obs_i, received):
        """Agent ``i``'s action from its observation and every agent's previous message."""
        return agents[i].actor(torch.cat([obs_i, *received], dim=-1) if received else obs_i)

    def message(self, agents, i, obs_i, act_i, received):
        """Agent ``i``'s message ``m_i^t`` and attention weights (IS, eqs. 1-8)."""
        ag, cfg = agents[i], self.cfg
        with torch.no_grad():  # the imagined trajectory is stop-gradient
            received_sg = [m.detach() for m in received]
            o, a = obs_i.detach(), act_i.detach()
            steps = [torch.cat([o, a], dim=-1)]
            for _ in range(cfg.horizon - 1):
                a_others = ag.action_predictor(o)
                o = o + ag.observation_predictor(torch.cat([o, a, a_others], dim=-1))
                a = self.policy(agents, i, o, received_sg)
                steps.append(torch.cat([o, a], dim=-1))
            tau = torch.stack(steps, dim=1)                                  # [B, H, O + A]
        values = ag.w_v(tau)
        if cfg.attention:
            query = ag.w_q(torch.cat([m.detach() for m in received], dim=-1))  # [B, d_k]
            keys = ag.w_k(tau)
            alpha = torch.softmax((keys * query.unsqueeze(1)).sum(-1) / math.sqrt(keys.shape[-1]), dim=-1)
        else:
            alpha = tau.new_full(tau.shape[:2], 1.0 / cfg.horizon)
        return torch.tanh((alpha.unsqueeze(-1) * values).sum(1)), alpha

    # ------------------------------------------------------------------ losses
    def losses(self, batch):
        """Per-agent losses of one gradient step.

        ``batch`` holds replay rows of one seed, ``[B, N, F]`` per field (flags ``[B, 1]``,
        reward ``[B, N]``). Returns lists of N scalars: ``critic_loss``, ``actor_loss`` and,
        for IS, ``auxiliary_loss``.
        """
        n, cfg = self.n, self.cfg
        per = lambda k: [batch[k][:, i] for i in range(n)]
        obs, act, next_obs = per("obs"), per("act"), per("next_obs")
        reward = [batch["reward"][:, i:i + 1] for i in range(n)]
        done = batch["done"]
        if self.scheme == "is":
            keep = 1.0 - batch["first"]
            obs_prev, act_prev, msg_pp = per("obs_prev"), per("act_prev"), per("msg_pp")
            m_prev = [self.message(self.agents, i, obs_prev[i], act_prev[i], msg_pp)[0] * keep for i in range(n)]
            with torch.no_grad():
                m_t = [self.message(self.target_agents, i, obs[i], act[i], [m.detach() for m in m_prev])[0] for i in range(n)]
            scale = 1.0 / n  # eq. 11: every receiver's gradient to a sender's message, averaged
            received = [m * scale + (m * (1.0 - scale)).detach() for m in m_prev]
        else:
            m_t, received = [], []
        with torch.no_grad():
            next_act = [self.policy(self.target_agents, i, next_obs[i], m_t) for i in range(n)]
        out = {"critic_loss": [], "actor_loss": [], "auxiliary_loss": []}
        for i in range(n):
            ag = self.agents[i]
            with torch.no_grad():
                next_q = self.target_agents[i].critic(torch.cat(next_obs + next_act, dim=-1))
                y = reward[i] + cfg.gamma * (1.0 - done) * next_q
            q = ag.critic(torch.cat(obs + act, dim=-1))
            out["critic_loss"].append(F.mse_loss(q, y))
            own = self.policy(self.agents, i, obs[i], received)
            joint = [own if j == i else act[j] for j in range(n)]
            out["actor_loss"].append(-ag.critic(torch.cat(obs + joint, dim=-1)).mean())
            if self.scheme == "is":
                predicted = ag.action_predictor(obs[i])
                others = torch.cat([act[j] for j in range(n) if j != i], dim=-1)
                loss_a = F.mse_loss(predicted, others)
                delta = ag.observation_predictor(torch.cat([obs[i], act[i], predicted.detach()], dim=-1))
                loss_o = F.mse_loss(delta, next_obs[i] - obs[i])
                out["auxiliary_loss"].append(loss_a + loss_o)
        return out

    # ------------------------------------------------------------------ update
    def update(self, batch):
        """One gradient step of every agent's critic, actor (+ attention) and predictors, then the targets."""
        out = self.losses(batch)
        for opt in self.critic_optimizers + self.actor_optimizers + self.aux_optimizers:
            opt.zero_grad()
        for i, ag in enumerate(self.agents):
            out["critic_loss"][i].backward(inputs=list(ag.critic.parameters()))
        actor_params = [p for opt in self.actor_optimizers for g in opt.param_groups for p in g["params"]]
        # the receivers share the senders' messages: one backward of the summed actor losses
        torch.stack(out["actor_loss"]).sum().backward(inputs=actor_params)
        for i, ag in enumerate(self.agents):
            if self.scheme == "is":
                out["auxiliary_loss"][i].backward(inputs=ag.predictor_parameters())
        for opt in self.critic_optimizers + self.actor_optimizers + self.aux_optimizers:
            opt.step()
        with torch.no_grad():
            for ag, tg in zip(self.agents, self.target_agents):
                for p, tp in zip(ag.parameters(), tg.parameters()):
                    tp.mul_(self.cfg.polyak).add_(p, alpha=1.0 - self.cfg.polyak)
        return out

    # ------------------------------------------------------------------ weights from is_core
    @torch.no_grad()
    def load_is_core(self, learner, seed_index: int = 0) -> "ReferenceMADDPG":
        """Copy member ``(seed_index, i)`` of every stacked network of ``learner`` (an
        :class:`is_core.maddpg.MADDPG`) into agent ``i``'s ``nn.Linear`` layers, online and target;
        the optimisers start afresh."""
        s = seed_index

        def mlp(dst: MLP, src, i):
            for lin, st in zip(dst.layers, src.layers):
                lin.weight.copy_(st.weight[s, i].T)
                lin.bias.copy_(st.bias[s, i, 0])

        def linear(dst: nn.Linear, src, i):
            dst.weight.copy_(src.weight[s, i].T)

        for agents, src, critics in ((self.agents, learner.agents, learner.critics),
                                     (self.target_agents, learner.target_agents, learner.target_critics)):
            for i, ag in enumerate(agents):
                mlp(ag.actor, src.actor, i)
                mlp(ag.critic, critics.q, i)
                if self.scheme == "is":
                    sc = src.scheme
                    mlp(ag.action_predictor, sc.itgm.action_predictor, i)
                    mlp(ag.observation_predictor, sc.itgm.observation_predictor, i)
                    linear(ag.w_q, sc.w_q, i)
                    linear(ag.w_k, sc.w_k, i)
                    linear(ag.w_v, sc.w_v, i)
        self._make_optimizers()
        return self
