"""Intention Sharing (paper section 4): the message-generation network MGN = ITGM + AM.

Shapes are member-major ``[S, N, B, F]``; ``O`` observation, ``A`` action, ``d_m`` message,
``d_k`` attention dimension, ``H`` the imagined trajectory length (true step included).

* ITGM (eqs. 1-3): the action predictor ``f_a(o_i) -> a_-i`` and the observation predictor
  ``f_o(o_i, a_i, a_-i) -> o_i' - o_i`` roll out ``H - 1`` imagined steps from the true
  ``tau_t = (o_t, a_t)``; the next imagined action comes from the current policy with the
  *same* received messages ``m^{t-1}`` at every step (footnote 1).
  :func:`imagine_trajectory`.
* AM (eqs. 4-8): query ``W_Q [m_1^{t-1} .. m_N^{t-1}]``, keys ``W_K tau_k``, values
  ``W_V tau_k``, ``alpha = softmax(q . k / sqrt(d_k))``, message
  ``m_i^t = tanh(sum_k alpha_k v_k)`` (tanh as in the authors' code). :func:`attention_message`.
* Predictor losses (eqs. 12-13): :func:`action_predictor_loss`, :func:`observation_predictor_loss`.

Stop-gradients (SPEC.md; the paper's reading, the defaults): the imagined trajectory is computed without gradient (the rollout's
policy inputs are stop-gradient, and the predictors learn only from eqs. 12-13), and the query's
input, the received messages, is stop-gradient. So the receivers' actor losses train exactly
the attention parameters ``W = (W_Q, W_K, W_V)`` of every sender, as eq. 11 writes.
The authors' code (preset ``authors``) lets the gradient through the rollout's weights
(``imagination_gradient``) and differs in the ITGM details listed in
:class:`ImaginedTrajectoryModule`.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import torch

from ..nn import StackedLinear, StackedMLP, member_generators
from . import register_scheme
from .base import Policy, Scheme, SchemeContext, all_agents, gather_others, others_index


def imagine_trajectory(obs: torch.Tensor, act: torch.Tensor, received: torch.Tensor, policy: Policy,
                       action_predictor: Callable[[torch.Tensor], torch.Tensor],
                       observation_predictor: Callable[[torch.Tensor], torch.Tensor],
                       horizon: int, *, first_action: torch.Tensor | None = None,
                       actions_from_true_obs: bool = False, detach_policy_input: bool = False) -> torch.Tensor:
    """The imagined trajectory of eq. (1), ``tau = (tau_t, tau_hat_{t+1}, ..., tau_hat_{t+H-1})``.

    ``obs[S,N,B,O]``, ``act[S,N,B,A]`` the true step; ``received[S,N,B,d_m]`` the messages
    ``m^{t-1}``, fixed over the rollout. ``action_predictor(o[S,N,B,O]) -> a_hat_-i`` (eq. 2),
    ``observation_predictor(cat(o, a_i, a_hat_-i)) -> delta o`` (eq. 3).
    Returns ``[S, N, B, H, O + A]``.

    The authors' code differs in three details, each a keyword: ``first_action`` replaces the
    action recorded at step 0 (their keys and values read ``pi_i(o_t, m^{t-1})`` there, while the
    first predictor step still uses ``act``); ``actions_from_true_obs`` makes the action predictor
    read the true ``o_t`` at every imagined step; ``detach_policy_input`` stops the gradient at the
    policy's inputs only (their rollout is differentiable in every weight). Without them, call it
    under ``torch.no_grad()`` for the paper's stop-gradient.
    """
    o, a = obs, act
    steps = [torch.cat([o, a if first_action is None else first_action], dim=-1)]
    a_others_true = action_predictor(obs) if actions_from_true_obs and horizon > 1 else None
    for _ in range(horizon - 1):
        a_others = a_others_true if a_others_true is not None else action_predictor(o)   # eq. (2)
        o = o + observation_predictor(torch.cat([o, a, a_others], dim=-1))             # eq. (3)
        a = policy(o.detach(), received.detach()) if detach_policy_input else policy(o, received)  # a_hat = pi(o_hat, m^{t-1})
        steps.append(torch.cat([o, a], dim=-1))
    return torch.stack(steps, dim=3)


def attention_message(trajectory: torch.Tensor, received: torch.Tensor, w_q: StackedLinear | None,
                      w_k: StackedLinear | None, w_v: StackedLinear, attention: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """The attention module, eqs. (4)-(8), with the code's tanh on the message.

    ``trajectory[S,N,B,H,O+A]``, ``received[S,N,B,d_m]`` (``m^{t-1}``; the query reads all N
    of them, stop-gradient). Returns ``message[S,N,B,d_m]`` and ``alpha[S,N,B,H]``. With
    ``attention=False`` the weights are ``1/H`` (the "no attention" ablation of Fig. 4).
    """
    s, n, b, h, d_tau = trajectory.shape
    flat = trajectory.reshape(s, n, b * h, d_tau)
    values = w_v(flat).reshape(s, n, b, h, -1)                                # eq. (6)
    if attention:
        query = w_q(all_agents(received.detach()).expand(s, n, b, -1))        # eq. (4)
        keys = w_k(flat).reshape(s, n, b, h, -1)                              # eq. (5)
        logits = (keys * query.unsqueeze(3)).sum(-1) / math.sqrt(keys.shape[-1])
        alpha = torch.softmax(logits, dim=-1)                                 # eq. (8)
    else:
        alpha = trajectory.new_full((s, n, b, h), 1.0 / h)
    message = torch.tanh((alpha.unsqueeze(-1) * values).sum(3))              # eq. (7) + tanh
    return message, alpha


def action_predictor_loss(predicted_others: torch.Tensor, other_actions: torch.Tensor) -> torch.Tensor:
    """Eq. (12): ``E[(f_a(o_i) - a_-i)^2]``, mean over batch and features: ``[S,N,B,F] -> [S,N]``."""
    return (predicted_others - other_actions).pow(2).mean(dim=(-2, -1))


def observation_predictor_loss(predicted_delta: torch.Tensor, obs: torch.Tensor, next_obs: torch.Tensor,
                               not_done: torch.Tensor | None = None) -> torch.Tensor:
    """Eq. (13): ``E[((o' - o) - f_o(o, a_i, a_hat_-i))^2]``, mean over batch and features: ``[S,N,B,F] -> [S,N]``.

    With ``not_done[S,1,B,1]`` it is the authors' vector loss instead: that mean times
    ``1 - done_b`` for every sample ``b``, a ``[B]`` vector that TensorFlow differentiates as its
    *sum*, so the loss is the mean times ``sum_b (1 - done_b)`` (``B`` times the mean when nothing
    is terminal, and so is its gradient)."""
    mse = ((next_obs - obs) - predicted_delta).pow(2).mean(dim=(-2, -1))
    if not_done is None:
        return mse
    return mse * not_done.sum(dim=(-2, -1))


class ActionPredictorHeads(torch.nn.Module):
    """The authors' action predictor: ``N`` separate heads ``f_{i,h}(o_i)``, each an MLP to one action
    (tanh). Head ``h < N - 1`` is trained towards the ``h``-th other agent; the last head has no
    target of its own, but all ``N`` feed the observation predictor. ``forward -> [S,N,B,N*A]``."""

    def __init__(self, n_seeds: int, n_agents: int, obs_dim: int, hidden, action_dim: int):
        super().__init__()
        self.heads = torch.nn.ModuleList(StackedMLP(n_seeds, n_agents, obs_dim, hidden, action_dim, "tanh") for _ in range(n_agents))

    def reset_parameters(self, generators) -> None:
        for head in self.heads:
            head.reset_parameters(generators)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.cat([head(obs) for head in self.heads], dim=-1)


class ImaginedTrajectoryModule(torch.nn.Module):
    """ITGM: the two predictors of one (seed, agent) member each, stacked.

    The config fields ``action_predictor_heads``, ``action_predictor_target``,
    ``rollout_action_input``, ``observation_predictor_output``, ``predictor_loss_reduction``,
    ``first_step_action`` and ``imagination_gradient`` switch between the paper's reading
    (defaults) and the authors' code."""

    def __init__(self, ctx: SchemeContext):
        super().__init__()
        cfg, n, o, a = ctx.config, ctx.n_agents, ctx.obs_dim, ctx.action_dim
        self.cfg, self.n_agents, self.action_dim = cfg, n, a
        self.horizon = cfg.horizon
        if cfg.action_predictor_heads == "authors":
            self.action_predictor = ActionPredictorHeads(ctx.n_seeds, n, o, cfg.action_predictor_hidden, a)
            predicted = n * a
        else:
            self.action_predictor = StackedMLP(ctx.n_seeds, n, o, cfg.action_predictor_hidden, (n - 1) * a, "tanh")
            predicted = (n - 1) * a
        out = "tanh" if cfg.observation_predictor_output == "tanh" else "none"
        self.observation_predictor = StackedMLP(ctx.n_seeds, n, o + a + predicted, cfg.predictor_hidden, o, out)
        self.register_buffer("others", others_index(n), persistent=False)

    def reset_parameters(self, seeds, stream: int) -> None:
        self.action_predictor.reset_parameters(member_generators(seeds, stream))
        self.observation_predictor.reset_parameters(member_generators(seeds, stream + 1))

    @property
    def differentiable(self) -> bool:
        """Whether the rollout carries gradient to the weights (``imagination_gradient``)."""
        return self.cfg.imagination_gradient

    def rollout(self, obs: torch.Tensor, act: torch.Tensor, received: torch.Tensor, policy: Policy,
                horizon: int | None = None) -> torch.Tensor:
        """Imagined trajectory ``[S,N,B,H,O+A]`` (see :func:`imagine_trajectory`); stop-gradient unless
        ``imagination_gradient``, in which case only the policy's inputs are stopped."""
        cfg = self.cfg
        grad = self.differentiable and torch.is_grad_enabled()
        with torch.enable_grad() if grad else torch.no_grad():
            if not grad:
                obs, act, received = obs.detach(), act.detach(), received.detach()
            first = policy(obs, received) if cfg.first_step_action == "policy" else None
            return imagine_trajectory(obs, act, received, policy, self.action_predictor, self.observation_predictor,
                                      self.horizon if horizon is None else horizon, first_action=first,
                                      actions_from_true_obs=cfg.rollout_action_input == "true",
                                      detach_policy_input=grad)

    def loss(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor, done: torch.Tensor | None = None,
             policy_actions: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
        """Eqs. (12) + (13) on replay data; ``f_o`` reads the *predicted* ``a_hat_-i`` (eq. 13), detached.

        ``policy_actions[S,N,B,A]``: every agent's current policy action on ``o^t``, the target of
        eq. (12) when ``action_predictor_target == "policy"``. The two terms are also returned
        (with their graphs) as ``action_predictor_loss`` and ``observation_predictor_loss``, for
        updates that differentiate them separately."""
        cfg, n, a = self.cfg, self.n_agents, self.action_dim
        predicted = self.action_predictor(obs)
        if cfg.action_predictor_target == "policy":
            if policy_actions is None:
                raise ValueError("action_predictor_target='policy' needs the current policy actions (policy_actions=...)")
            target = gather_others(policy_actions, self.others)
        else:
            target = gather_others(act, self.others)
        k = (n - 1) * a
        loss_a = action_predictor_loss(predicted[..., :k], target)
        if cfg.action_predictor_heads == "authors":
            loss_a = loss_a * (n - 1)  # a sum over the N - 1 heads with a target, each a mean
        delta = self.observation_predictor(torch.cat([obs, act, predicted.detach()], dim=-1))
        not_done = None if cfg.predictor_loss_reduction == "mean" else 1.0 - done
        loss_o = observation_predictor_loss(delta, obs, next_obs, not_done)
        return loss_a + loss_o, {"action_predictor_loss": loss_a, "observation_predictor_loss": loss_o}

    def loss_groups(self) -> list[tuple[str, list, bool]]:
        """``(loss name, parameters, per agent)`` for an update that differentiates each term by itself."""
        return [("action_predictor_loss", list(self.action_predictor.parameters()), True),
                ("observation_predictor_loss", list(self.observation_predictor.parameters()), False)]


@register_scheme
class IntentionSharing(Scheme):
    """IS: every agent sends the attention-encoded imagined trajectory; the policy reads all N messages."""

    name = "is"
    differentiable = True

    def __init__(self, ctx: SchemeContext):
        super().__init__(ctx)
        cfg, n, o, a = ctx.config, ctx.n_agents, ctx.obs_dim, ctx.action_dim
        self.d_m, self.d_k, self.attention = cfg.message_dim, cfg.attention_dim, cfg.attention
        self.itgm = ImaginedTrajectoryModule(ctx)
        self.w_q = StackedLinear(ctx.n_seeds, n, n * self.d_m, self.d_k, bias=False)
        self.w_k = StackedLinear(ctx.n_seeds, n, o + a, self.d_k, bias=False)
        self.w_v = StackedLinear(ctx.n_seeds, n, o + a, self.d_m, bias=False)
        self.reset_parameters(ctx.seeds)

    @property
    def message_dim(self) -> int:
        return self.d_m

    @property
    def extra_dim(self) -> int:
        return self.n_agents * self.d_m

    def reset_parameters(self, seeds) -> None:
        self.itgm.reset_parameters(seeds, stream=100)
        for k, layer in enumerate((self.w_q, self.w_k, self.w_v)):
            layer.reset_parameters(member_generators(seeds, 110 + k))

    def deliver(self, messages: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        s, n, b, _ = obs.shape
        return all_agents(messages).expand(s, n, b, -1)

    def send(self, obs, act, received, policy, *, training):
        trajectory = self.itgm.rollout(obs, act, received, policy)
        message, alpha = attention_message(trajectory, received, self.w_q, self.w_k, self.w_v, self.attention)
        return message, {"attention": alpha.detach(), "trajectory": trajectory}

    def auxiliary_loss(self, batch, *, policy, critic=None, messages_prev=None, policy_actions=None):
        return self.itgm.loss(batch["obs"], batch["act"], batch["next_obs"], batch["done"], policy_actions)

    def auxiliary_parameters(self):
        return list(self.itgm.parameters())

    def auxiliary_loss_groups(self):
        return self.itgm.loss_groups()

    def actor_parameters(self):
        params = [self.w_v]
        if self.attention:
            params += [self.w_q, self.w_k]
        return [p for layer in params for p in layer.parameters()]
