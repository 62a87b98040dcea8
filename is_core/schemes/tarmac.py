"""TarMAC (Das et al. 2019), single communication round, on the MADDPG backbone.

* Sender ``i`` (in :meth:`TarMAC.send`, at ``t - 1``): an MLP encoding of ``o_i`` whose last
  (linear) layer gives the signature ``k_i`` (``d_k``) and the value ``v_i`` (``d_m``). Signature
  and value travel together: the message is ``m_i = [k_i ; v_i]``, ``message_dim = d_k + d_m``.
* Receiver ``j`` (in :meth:`TarMAC.deliver`, at ``t``): a query ``q_j`` (``d_k``) from an MLP of
  its own ``o_j^t``; ``alpha_ji = softmax_i(q_j . k_i / sqrt(d_k))`` over all senders, self
  included; the policy reads ``(o_j, c_j)`` with ``c_j = sum_i alpha_ji v_i`` (``extra_dim = d_m``).

Gradient: receiver ``j``'s actor loss reaches its own query network directly and every
sender's encoder through ``k_i`` and ``v_i`` (the backbone recomputes ``m^{t-1}``).

The attention weights are computed where they are used, in ``deliver``; ``send`` at step ``t``
gets the same inputs (``received = m^{t-1}``, ``obs = o^t``) and returns those weights again
as the extra ``attention[S, N_receiver, B, N_sender]``: the weights the policy used for ``a^t``.
At ``t = 0`` the received messages are zeros, so the weights are uniform and ``c = 0``.
"""
from __future__ import annotations

import math

import torch

from ..nn import StackedMLP, member_generators
from . import register_scheme
from .base import Scheme, SchemeContext

_SENDER_STREAM, _QUERY_STREAM = 300, 301


def targeted_attention(query: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
    """``query[S,N,B,d_k]`` of the receivers, ``keys[S,N,B,d_k]`` of the senders ->
    ``alpha[S, N_receiver, B, N_sender]`` (softmax over senders, self included)."""
    logits = torch.einsum("sjbd,sibd->sjbi", query, keys) / math.sqrt(keys.shape[-1])
    return torch.softmax(logits, dim=-1)


def aggregate(alpha: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``c_j = sum_i alpha_ji v_i``: ``alpha[S,N,B,N]``, ``values[S,N,B,d_m] -> [S,N,B,d_m]``."""
    return torch.einsum("sjbi,sibd->sjbd", alpha, values)


@register_scheme
class TarMAC(Scheme):
    """TarMAC: signature-based soft attention over the messages of ``t - 1``."""

    name = "tarmac"
    differentiable = True

    def __init__(self, ctx: SchemeContext):
        super().__init__(ctx)
        cfg = ctx.config
        self.d_m, self.d_k = cfg.message_dim, cfg.attention_dim
        self.sender = StackedMLP(ctx.n_seeds, ctx.n_agents, ctx.obs_dim, cfg.hidden, self.d_k + self.d_m, "none")
        self.query = StackedMLP(ctx.n_seeds, ctx.n_agents, ctx.obs_dim, cfg.hidden, self.d_k, "none")
        self.reset_parameters(ctx.seeds)

    @property
    def message_dim(self) -> int:
        return self.d_k + self.d_m

    @property
    def extra_dim(self) -> int:
        return self.d_m

    def reset_parameters(self, seeds) -> None:
        self.sender.reset_parameters(member_generators(seeds, _SENDER_STREAM))
        self.query.reset_parameters(member_generators(seeds, _QUERY_STREAM))

    def split(self, messages: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[S,N,B,d_k+d_m] -> (keys[S,N,B,d_k], values[S,N,B,d_m])``."""
        return messages[..., : self.d_k], messages[..., self.d_k:]

    def attend(self, messages: torch.Tensor, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(c[S,N,B,d_m], alpha[S,N,B,N])`` for receivers with observations ``obs`` (of ``t``)."""
        keys, values = self.split(messages)
        alpha = targeted_attention(self.query(obs), keys)
        return aggregate(alpha, values), alpha

    def deliver(self, messages, obs):
        return self.attend(messages, obs)[0]

    def send(self, obs, act, received, policy, *, training):
        message = self.sender(obs)
        with torch.no_grad():
            _, alpha = self.attend(received, obs)
        return message, {"attention": alpha}
