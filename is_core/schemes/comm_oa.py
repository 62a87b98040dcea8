"""Comm-OA (paper section 5): every agent sends its observation and executed action.

``m_i^t = (o_i^t, a_i^t)`` with ``a^t`` the executed action (exploration noise included during
data collection, the deterministic action in evaluation); nothing is learned in the channel and
no gradient flows through it (``differentiable = False``). The policy of every agent reads all
``N`` messages of ``t - 1``, own included (the common protocol).
"""
from __future__ import annotations

import torch

from . import register_scheme
from .base import Scheme, SchemeContext, all_agents


@register_scheme
class CommOA(Scheme):
    """Comm-OA: ``m_i = (o_i, a_i)``, received by everyone."""

    name = "comm_oa"
    differentiable = False

    def __init__(self, ctx: SchemeContext):
        super().__init__(ctx)
        self.d = ctx.obs_dim + ctx.action_dim

    @property
    def message_dim(self) -> int:
        return self.d

    @property
    def extra_dim(self) -> int:
        return self.n_agents * self.d

    def deliver(self, messages, obs):
        s, n, b, _ = obs.shape
        return all_agents(messages.detach()).expand(s, n, b, -1)

    def send(self, obs, act, received, policy, *, training):
        return torch.cat([obs, act], dim=-1).detach(), {}
