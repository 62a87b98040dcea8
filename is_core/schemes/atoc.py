"""ATOC (Jiang & Lu 2018) for ``N <= 4`` fully connected agents, on the MADDPG backbone.

Per agent ``i`` (stacked over seeds and agents, member-major ``[S, N, B, F]``):

* thought ``h_i = tanh(MLP_I(o_i))`` (``d_m`` numbers), the first part of ATOC's actor;
* initiator ("attention unit") ``p_i = sigmoid(MLP_p(h_i))``, fed the thought stop-gradient;
* when some ``p_i > 0.5``, all agents form one group (``N <= 4``: everyone is a neighbour of
  everyone). The initiator is the agent with the largest ``p``; the group is ordered
  initiator first, then by the distance of each agent's position to the initiator's position
  (:func:`agent_positions`; ties and environments without positions: by agent index);
* a bidirectional LSTM over the ordered thoughts (:class:`StackedBiLSTM`) gives every member an
  integrated thought ``h~_j = tanh(W_out [fwd_j ; bwd_j] + b)`` (``d_m`` numbers);
* the policy of agent ``j`` reads ``(o_j, h~_j)``, or ``(o_j, h_j)`` when nobody initiates.

Timing (``../shared/BASELINES.md``): ATOC integrates the thoughts within one step; here, like
every other scheme, the thoughts, the initiator decisions and the integration come from
``o^{t-1}`` (in :meth:`ATOC.send`), and the policy at ``t`` reads the result. So the "message"
of slot ``j`` is what the channel hands to agent ``j`` (its integrated or own thought) and
:meth:`ATOC.deliver` gives every agent its own slot.

Training: ``MLP_I``, the LSTM and ``W_out`` through the actor losses (the backbone recomputes the
thoughts of ``t - 1`` at update time; receiver ``j``'s actor loss reaches every sender's
thought network through the LSTM). The initiator is trained separately
(:meth:`ATOC.auxiliary_loss`) by binary cross-entropy towards the min-max-normalised gain

    dQ_i = mean_j Q_j(o^t, mu(o^t, h~ with i as initiator)) - mean_j Q_j(o^t, mu(o^t, h)),

every agent's action from the current policy, thoughts from ``o^{t-1}``, the online critics;
the normalisation is over the minibatch, per (seed, candidate initiator), over the rows with a
previous step (rows at ``t = 0`` carry no message and are left out).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..nn import StackedLinear, StackedMLP, member_generators
from . import register_scheme
from .base import Scheme, SchemeContext, all_agents

MAX_AGENTS = 4
_THOUGHT_STREAM, _INITIATOR_STREAM, _LSTM_STREAM = 400, 401, 402


# ----------------------------------------------------------------------------- positions
def _absolute_all(obs: torch.Tensor) -> torch.Tensor:
    """PP and TJ: an observation starts with the absolute (x, y) of all N agents; agent j's own
    position is numbers ``2j, 2j+1`` of its own observation."""
    s, n, b, _ = obs.shape
    all_pos = obs[..., : 2 * n].reshape(s, n, b, n, 2)               # [S, N(observer), B, N(entity), 2]
    return torch.diagonal(all_pos, dim1=1, dim2=3).permute(0, 3, 1, 2)  # [S, N, B, 2]


def _cn(obs: torch.Tensor) -> torch.Tensor:
    """CN: own velocity (2), then own absolute position (2)."""
    return obs[..., 2:4]


#: environment class name -> ``obs[S,N,B,O] -> own position[S,N,B,2]`` (what each agent reports)
POSITION_READERS = {"PP": _absolute_all, "TJ": _absolute_all, "CN": _cn}


def agent_positions(obs: torch.Tensor, family: str | None) -> torch.Tensor | None:
    """Every agent's own position ``[S,N,B,2]`` read from its own observation, or ``None`` when the
    environment family has no known layout (the group is then ordered by agent index)."""
    reader = POSITION_READERS.get(family) if family is not None else None
    return reader(obs) if reader is not None else None


def group_order(initiator: torch.Tensor, positions: torch.Tensor | None, n_agents: int) -> torch.Tensor:
    """``order[S, B, N]``: the agents of the group, initiator first, then by distance to it.

    ``initiator[S, B]`` (long); ``positions[S,N,B,2]`` or ``None`` (then by agent index).
    Ties are broken by agent index (stable sort)."""
    s, b = initiator.shape
    idx = torch.arange(n_agents, device=initiator.device)
    if positions is None:
        key = idx.view(1, 1, n_agents).expand(s, b, n_agents).to(torch.float32)
    else:
        pos = positions.permute(0, 2, 1, 3)                            # [S, B, N, 2]
        own = pos.gather(2, initiator.view(s, b, 1, 1).expand(s, b, 1, 2))
        key = torch.linalg.vector_norm(pos - own, dim=-1).to(torch.float32)
    is_init = idx.view(1, 1, n_agents) == initiator.unsqueeze(-1)
    key = torch.where(is_init, torch.full_like(key, -1.0), key)
    return torch.argsort(key, dim=-1, stable=True)


# ----------------------------------------------------------------------------- integrator
class StackedBiLSTM(nn.Module):
    """A bidirectional LSTM with a seed axis, shared by all agents of a seed (as in ATOC).

    ``nn.LSTM`` has no member axis, so the cell is written out: both directions are the two
    members of :class:`~is_core.nn.StackedLinear` layers ``[S, 2, ...]`` and step together (one
    batched matmul per sequence position; the recurrence over the ``N <= 4`` group positions is
    the only loop). Gates ``i, f, g, o`` as ``nn.LSTM``; zero initial state; output
    ``tanh(W_out [h_fwd ; h_bwd] + b)``. Initialisation: :class:`StackedLinear`'s, uniform in
    ``+-1/sqrt(fan_in)`` per seed (``nn.LSTM`` uses ``+-1/sqrt(hidden)``).
    """

    def __init__(self, n_seeds: int, in_features: int, hidden: int, out_features: int):
        super().__init__()
        self.hidden = hidden
        self.ih = StackedLinear(n_seeds, 2, in_features, 4 * hidden)
        self.hh = StackedLinear(n_seeds, 2, hidden, 4 * hidden, bias=False)
        self.out = StackedLinear(n_seeds, 1, 2 * hidden, out_features)

    def reset_parameters(self, seeds, stream: int) -> None:
        for k, layer in enumerate((self.ih, self.hh, self.out)):
            layer.reset_parameters(member_generators(seeds, stream + k))

    def hidden_states(self, seq: torch.Tensor) -> torch.Tensor:
        """``seq[S, L, B, F]`` (position-major) -> ``[h_fwd ; h_bwd]`` per position ``[S, L, B, 2H]``
        (what ``nn.LSTM(bidirectional=True)`` returns)."""
        s, length, b, _ = seq.shape
        h = seq.new_zeros(s, 2, b, self.hidden)
        c = torch.zeros_like(h)
        fwd, bwd = [None] * length, [None] * length
        for k in range(length):
            x = torch.stack([seq[:, k], seq[:, length - 1 - k]], dim=1)   # [S, 2, B, F]
            i, f, g, o = (self.ih(x) + self.hh(h)).chunk(4, dim=-1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            fwd[k], bwd[length - 1 - k] = h[:, 0], h[:, 1]
        return torch.cat([torch.stack(fwd, 1), torch.stack(bwd, 1)], dim=-1)

    def forward(self, seq: torch.Tensor) -> torch.Tensor:
        """``seq[S, L, B, F]`` (position-major) -> integrated ``[S, L, B, out]``."""
        s, length, b, _ = seq.shape
        both = self.hidden_states(seq)                                     # [S, L, B, 2H]
        out = self.out(both.reshape(s, 1, length * b, 2 * self.hidden))
        return torch.tanh(out).reshape(s, length, b, -1)


# ----------------------------------------------------------------------------- the scheme
@register_scheme
class ATOC(Scheme):
    """ATOC: initiator-gated bidirectional-LSTM integration of the thoughts of ``t - 1``."""

    name = "atoc"
    differentiable = True
    messages_per_sender = False  # the integrator mixes the thoughts of a group into every member's message

    def __init__(self, ctx: SchemeContext):
        super().__init__(ctx)
        cfg = ctx.config
        if ctx.n_agents > MAX_AGENTS:
            raise ValueError(f"ATOC here supports N <= {MAX_AGENTS} fully connected agents, got N = {ctx.n_agents}")
        self.d_m, self.d_k = cfg.message_dim, cfg.attention_dim
        self.family = _env_family(cfg.env)
        s, n = ctx.n_seeds, ctx.n_agents
        self.thought = StackedMLP(s, n, ctx.obs_dim, cfg.hidden, self.d_m, "tanh")
        self.initiator = StackedMLP(s, n, self.d_m, cfg.hidden, 1, "sigmoid")
        self.integrator = StackedBiLSTM(s, self.d_m, self.d_k, self.d_m)
        self.reset_parameters(ctx.seeds)

    @property
    def message_dim(self) -> int:
        return self.d_m

    @property
    def extra_dim(self) -> int:
        return self.d_m

    @classmethod
    def check_config(cls, cfg) -> None:
        from .. import envs

        n = envs.make(cfg.env, 1).n_agents
        if n > MAX_AGENTS:
            raise ValueError(f"scheme 'atoc' supports N <= {MAX_AGENTS} fully connected agents (one group); "
                             f"env {cfg.env!r} has N = {n}")

    def reset_parameters(self, seeds) -> None:
        self.thought.reset_parameters(member_generators(seeds, _THOUGHT_STREAM))
        self.initiator.reset_parameters(member_generators(seeds, _INITIATOR_STREAM))
        self.integrator.reset_parameters(seeds, _LSTM_STREAM)

    # building blocks --------------------------------------------------------------------
    def integrate(self, thoughts: torch.Tensor, positions: torch.Tensor | None, initiator: torch.Tensor) -> torch.Tensor:
        """Integrated thoughts ``[S,N,B,d_m]`` of the group led by ``initiator[S, B]``."""
        s, n, b, d = thoughts.shape
        order = group_order(initiator, positions, n)                       # [S, B, N]
        gather_idx = order.permute(0, 2, 1).unsqueeze(-1).expand(s, n, b, d)
        out = self.integrator(thoughts.gather(1, gather_idx))              # position-major
        inverse = torch.argsort(order, dim=-1).permute(0, 2, 1).unsqueeze(-1).expand(s, n, b, d)
        return out.gather(1, inverse)                                      # agent-major

    def decide(self, thoughts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``p[S,N,B]``, ``initiate[S,N,B]`` (bool), ``communicate[S,B]`` (bool), ``initiator[S,B]``."""
        p = self.initiator(thoughts.detach()).squeeze(-1)
        initiate = p > 0.5
        communicate = initiate.any(dim=1)
        initiator = torch.where(initiate, p, torch.full_like(p, -1.0)).argmax(dim=1)
        return p, initiate, communicate, initiator

    # the protocol -----------------------------------------------------------------------
    def deliver(self, messages, obs):
        return messages  # slot j: what the channel handed to agent j

    def send(self, obs, act, received, policy, *, training):
        h = self.thought(obs)
        p, initiate, communicate, initiator = self.decide(h)
        integrated = self.integrate(h, agent_positions(obs, self.family), initiator)
        message = torch.where(communicate[:, None, :, None], integrated, h)
        return message, {"p": p.detach(), "initiate": initiate.to(obs.dtype), "communicate": communicate.to(obs.dtype)}

    def initiator_targets(self, batch, policy, critic) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(thoughts[S,N,B,d_m], target[S,N,B], mask[S,1,B], gain[S,N,B])`` for the BCE, no gradient.

        ``gain[s, c, b]`` is ``dQ`` with agent ``c`` as the initiator; ``target`` its min-max
        normalisation over the valid rows (``mask``) of the minibatch."""
        with torch.no_grad():
            obs_prev, obs = batch["obs_prev"], batch["obs"]
            h = self.thought(obs_prev)
            s, n, b, d = h.shape
            pos = agent_positions(obs_prev, self.family)
            # candidates c = 0..N-1 folded into the batch axis, candidate-major: row c * B + k
            hc = h.repeat(1, 1, n, 1)
            posc = pos.repeat(1, 1, n, 1) if pos is not None else None
            cand = torch.arange(n, device=h.device).repeat_interleave(b).expand(s, n * b)
            integrated = self.integrate(hc, posc, cand)
            obs_c = obs.repeat(1, 1, n, 1)
            q_with = critic(obs_c, all_agents(policy(obs_c, integrated))).mean(dim=1)   # [S, N*B, 1]
            q_without = critic(obs, all_agents(policy(obs, h))).mean(dim=1)           # [S, B, 1]
            gain = q_with.reshape(s, n, b) - q_without.reshape(s, 1, b)
            mask = (1.0 - batch["first"]).reshape(s, 1, b) > 0.5
            big = torch.finfo(gain.dtype).max
            lo = torch.where(mask, gain, torch.full_like(gain, big)).amin(dim=-1, keepdim=True)
            hi = torch.where(mask, gain, torch.full_like(gain, -big)).amax(dim=-1, keepdim=True)
            target = ((gain - lo) / (hi - lo).clamp(min=1e-8)).clamp(0.0, 1.0)
            target = torch.where(mask, target, torch.zeros_like(target))
        return h, target, mask, gain

    def auxiliary_loss(self, batch, *, policy, critic=None, messages_prev=None, policy_actions=None):
        if critic is None:
            raise ValueError("ATOC's initiator loss needs the critics (auxiliary_loss(..., critic=...))")
        h, target, mask, gain = self.initiator_targets(batch, policy, critic)
        p = self.initiator(h).squeeze(-1)                                              # [S, N, B]
        bce = F.binary_cross_entropy(p, target, reduction="none")
        w = mask.to(p.dtype)
        count = w.sum(dim=-1).clamp(min=1.0)
        loss = (bce * w).sum(dim=-1) / count                                          # [S, N]
        metrics = {"initiator_bce": loss.detach(), "initiate_rate": ((p.detach() > 0.5).to(p.dtype) * w).sum(-1) / count,
                   "initiator_gain": (gain * w).sum(-1) / count}
        return loss, metrics

    def auxiliary_parameters(self):
        return list(self.initiator.parameters())


def _env_family(env_id: str) -> str | None:
    from .. import envs

    try:
        return envs.spec(env_id).cls.name
    except ValueError:
        return None
