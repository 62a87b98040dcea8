"""DIAL (Foerster et al. 2016), adapted to the MADDPG backbone (``../shared/BASELINES.md``).

Every agent ``i`` has a message network ``f_i(o_i) -> l_i`` (an MLP with ``d_m`` outputs, the
logits of ``d_m`` binary channels). DIAL's *discretise/regularise unit* (DRU):

* training (``training=True``: data collection and the update): ``m_i = sigmoid(l_i + N(0, sigma^2))``,
  real-valued and differentiable, so the receivers' actor losses reach ``f_i``;
* execution and evaluation (``training=False``): ``m_i = 1[l_i > 0]``, exactly binary.

The policy of agent ``j`` reads its observation and all ``N`` messages of ``t - 1`` (the common
protocol, own included), but agent ``j``'s own message enters its own policy stop-gradient:
``f_i`` is trained *only through the other agents' actor losses*, as DIAL prescribes (the
gradient of a message comes from the agents that receive it).

The channel noise comes from a scheme-owned generator per seed (so seed ``s`` draws the same
noise whether it trains alone or stacked with others). Its state is part of the module's
``state_dict`` (``_extra_state``, a ``[S, L]`` uint8 tensor, one generator state per seed), so a
resumed run continues the same noise stream. Noise is drawn on the CPU and moved to the
device, which keeps the stream identical on every device.
"""
from __future__ import annotations

import torch

from ..nn import StackedMLP, member_generators
from . import register_scheme
from .base import Scheme, SchemeContext

#: ``member_generators`` streams of DIAL's networks and noise
_NET_STREAM, _NOISE_STREAM = 200, 250


def dru(logits: torch.Tensor, noise: torch.Tensor | None, sigma: float, training: bool) -> torch.Tensor:
    """DIAL's discretise/regularise unit: ``sigmoid(l + sigma * noise)`` in training, ``1[l > 0]`` otherwise.

    ``noise`` is standard normal, shaped like ``logits``.
    """
    if training:
        return torch.sigmoid(logits + sigma * noise) if sigma > 0 else torch.sigmoid(logits)
    return (logits > 0).to(logits.dtype)


def own_detached(messages: torch.Tensor) -> torch.Tensor:
    """All ``N`` messages for every receiver, the receiver's own one stop-gradient.

    ``messages[S,N,B,d] -> [S,N,B,N*d]``; slot ``j`` of receiver ``j`` carries no gradient.
    """
    s, n, b, d = messages.shape
    eye = torch.eye(n, device=messages.device, dtype=messages.dtype).view(1, n, 1, n, 1)
    live = messages.permute(0, 2, 1, 3).unsqueeze(1)             # [S,1,B,N,d]
    return (eye * live.detach() + (1.0 - eye) * live).reshape(s, n, b, n * d)


@register_scheme
class DIAL(Scheme):
    """DIAL: ``m_i = DRU(f_i(o_i))``; receivers read all ``N`` messages, the own one stop-gradient."""

    name = "dial"
    differentiable = True

    def __init__(self, ctx: SchemeContext):
        super().__init__(ctx)
        cfg = ctx.config
        self.d_m, self.sigma = cfg.message_dim, float(cfg.dial_sigma)
        self.logits = StackedMLP(ctx.n_seeds, ctx.n_agents, ctx.obs_dim, cfg.hidden, self.d_m, "none")
        self.noise_generators: list[torch.Generator] = []
        self.reset_parameters(ctx.seeds)

    @property
    def message_dim(self) -> int:
        return self.d_m

    @property
    def extra_dim(self) -> int:
        return self.n_agents * self.d_m

    def reset_parameters(self, seeds) -> None:
        self.logits.reset_parameters(member_generators(seeds, _NET_STREAM))
        self.noise_generators = member_generators(seeds, _NOISE_STREAM)

    # generator state travels with the state_dict --------------------------------------
    def get_extra_state(self) -> torch.Tensor:
        return torch.stack([g.get_state() for g in self.noise_generators])

    def set_extra_state(self, state: torch.Tensor) -> None:
        state = torch.as_tensor(state).cpu()
        if state.shape[0] != len(self.noise_generators):
            raise ValueError(f"DIAL noise state holds {state.shape[0]} seeds, the scheme has {len(self.noise_generators)}")
        for g, st in zip(self.noise_generators, state):
            g.set_state(st.clone().to(torch.uint8))

    def channel_noise(self, like: torch.Tensor) -> torch.Tensor:
        """Standard normal ``[S,N,B,d_m]``, seed ``s`` from its own generator."""
        _, n, b, d = like.shape
        noise = torch.stack([torch.randn(n, b, d, generator=g) for g in self.noise_generators])
        return noise.to(device=like.device, dtype=like.dtype)

    # the protocol -----------------------------------------------------------------------
    def deliver(self, messages, obs):
        return own_detached(messages)

    def send(self, obs, act, received, policy, *, training):
        logits = self.logits(obs)
        noise = self.channel_noise(logits) if training and self.sigma > 0 else None
        message = dru(logits, noise, self.sigma, training)
        return message, {"logits": logits.detach(), "binary": (logits.detach() > 0).to(logits.dtype)}
