"""The one message interface every communication scheme plugs into.

All tensors here are member-major, ``[S, N, B, F]`` (seed, agent, batch, feature).

Protocol (``../shared/BASELINES.md``): a message sent at step ``t`` is received at ``t + 1``;
messages at ``t = 0`` are zeros. The policy of agent ``i`` reads its observation and what the
scheme *delivers* to it from the messages of ``t - 1``::

    a_i^t = mu_i(o_i^t, deliver(m^{t-1}, o^t)_i)
    m^t   = send(o^t, a^t, m^{t-1})

The replay keeps ``o^{t-1}, a^{t-1}, m^{t-2}`` (:mod:`is_core.replay`), so at update time the
learner calls ``send`` again with the current parameters and the gradient of every agent's
actor loss reaches every sender's message parameters (one-step truncated backpropagation).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar

import torch
from torch import nn

#: ``policy(obs[S,N,B,O], received[S,N,B,d_m]) -> actions[S,N,B,A]``
Policy = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclasses.dataclass(frozen=True)
class SchemeContext:
    """What a scheme needs to size itself."""

    seeds: tuple
    n_agents: int
    obs_dim: int
    action_dim: int
    config: Any  # the resolved TrainConfig

    @property
    def n_seeds(self) -> int:
        return len(self.seeds)


class Scheme(nn.Module):
    """Base class: no communication (what MADDPG uses). Subclasses override what they need."""

    name: ClassVar[str] = "base"
    #: whether the scheme's messages carry gradient from the receivers' actor losses
    differentiable: ClassVar[bool] = False
    #: whether sender ``k``'s message depends on no other agent's per-agent parameters (actor,
    #: auxiliary networks); lets ``per_agent_gradients`` traverse the message graph once per loss
    #: group instead of once per agent and loss (see :meth:`is_core.maddpg.MADDPG.per_agent_gradients`)
    messages_per_sender: ClassVar[bool] = True

    def __init__(self, ctx: SchemeContext):
        super().__init__()
        self.ctx = ctx
        self.n_agents = ctx.n_agents

    # sizes -------------------------------------------------------------------------
    @property
    def message_dim(self) -> int:
        """Width of one agent's message, as stored in the replay."""
        return 0

    @property
    def extra_dim(self) -> int:
        """Width of what the scheme delivers to each policy besides its observation."""
        return 0

    @classmethod
    def check_config(cls, cfg) -> None:
        """Raise ``ValueError`` before training when this scheme cannot run with ``cfg``."""

    def reset_parameters(self, seeds) -> None:
        """(Re)initialise the scheme's networks per seed (see :func:`is_core.nn.member_generators`)."""

    # the protocol ----------------------------------------------------------------------
    def deliver(self, messages: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """``messages[S,N,B,d_m]`` of ``t-1`` and ``obs[S,N,B,O]`` of ``t`` -> policy extra input ``[S,N,B,E]``."""
        s, n, b, _ = obs.shape
        return obs.new_zeros(s, n, b, 0)

    def send(self, obs: torch.Tensor, act: torch.Tensor, received: torch.Tensor, policy: Policy, *,
             training: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Messages ``m^t[S,N,B,d_m]`` from ``o^t``, the executed ``a^t`` and ``m^{t-1}``, plus per-step extras
        (attention weights, imagined trajectories, ...) for the figures."""
        s, n, b, _ = obs.shape
        return obs.new_zeros(s, n, b, 0), {}

    def auxiliary_loss(self, batch: dict[str, torch.Tensor], *, policy: Policy, critic: Callable | None = None,
                       messages_prev: torch.Tensor | None = None,
                       policy_actions: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]] | None:
        """A loss of the scheme's own (ITGM predictors, ATOC's initiator), or ``None``.

        ``batch`` is member-major (see :mod:`is_core.maddpg`); ``policy_actions[S,N,B,A]`` are every
        agent's current policy actions on ``o^t``; returns (loss ``[S, N]`` per member, metrics)."""
        return None

    def auxiliary_loss_groups(self) -> list[tuple[str, list, bool]]:
        """How an update with ``per_agent_gradients`` differentiates the auxiliary loss: a list of
        ``(loss name, parameters, per agent)``; ``per agent`` means that agent ``i``'s slice of the
        parameters gets the gradient of agent ``i``'s loss only. Default: one group."""
        return [("auxiliary_loss", self.auxiliary_parameters(), True)]

    def auxiliary_parameters(self) -> list[nn.Parameter]:
        """Parameters trained by :meth:`auxiliary_loss` (not by the actor loss)."""
        return []

    def actor_parameters(self) -> list[nn.Parameter]:
        """Parameters trained through the receivers' actor losses (eq. 11)."""
        aux = {id(p) for p in self.auxiliary_parameters()}
        return [p for p in self.parameters() if id(p) not in aux]


def others_index(n_agents: int) -> torch.Tensor:
    """``[N, N-1]``: for each agent ``i`` the indices of the other agents, in order."""
    return torch.tensor([[j for j in range(n_agents) if j != i] for i in range(n_agents)], dtype=torch.long)


def gather_others(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x[S,N,B,F] -> [S,N,B,(N-1)*F]``: for agent ``i`` the features of the other agents."""
    s, n, b, f = x.shape
    o = x[:, idx.to(x.device)]  # [S, N, N-1, B, F]
    return o.permute(0, 1, 3, 2, 4).reshape(s, n, b, (n - 1) * f)


def all_agents(x: torch.Tensor) -> torch.Tensor:
    """``x[S,N,B,F] -> [S,1,B,N*F]``: every agent's features concatenated (broadcast to all members)."""
    s, n, b, f = x.shape
    return x.permute(0, 2, 1, 3).reshape(s, 1, b, n * f)
