"""The one replay layout shared by every scheme.

One circular buffer per seed, stored stacked: every field is ``[S, capacity, N, F]``.
A row is one environment step ``t`` of one environment and keeps what the message protocol
needs to *recompute* ``m^{t-1}`` at update time with the current parameters
(``../shared/BASELINES.md``, "Gradient through the channel"):

=============  ==============  =======================================================
field          shape per row   meaning
=============  ==============  =======================================================
``obs_prev``   ``[N, O]``      o^{t-1} (zeros when ``first``)
``act_prev``   ``[N, A]``      a^{t-1}, the executed action (zeros when ``first``)
``msg_pp``     ``[N, d_m]``    m^{t-2}, the messages received at t-1 (zeros when t <= 1)
``first``      ``[1]``         1.0 when t = 0: no previous step, m^{t-1} = 0
``obs``        ``[N, O]``      o^t
``act``        ``[N, A]``      a^t, the executed action (with exploration noise)
``msg_prev``   ``[N, d_m]``    m^{t-1} as received at t when the step was collected
``reward``     ``[N]``         r^t
``next_obs``   ``[N, O]``      o^{t+1}; at a time limit the final observation
``done``       ``[1]``         1.0 only at a true terminal state (a time limit bootstraps)
=============  ==============  =======================================================
"""
from __future__ import annotations

from collections.abc import Sequence

import torch

FIELDS = ("obs_prev", "act_prev", "msg_pp", "first", "obs", "act", "msg_prev", "reward", "next_obs", "done")


class ReplayBuffer:
    """Stacked per-seed circular replay. ``add`` takes ``[S, E, ...]`` (E rows per seed),
    ``sample`` returns ``[S, batch, ...]`` drawn uniformly per seed from that seed's generator."""

    def __init__(self, n_seeds: int, capacity: int, n_agents: int, obs_dim: int, action_dim: int, message_dim: int,
                 device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32):
        self.n_seeds, self.capacity = n_seeds, capacity
        self.device = torch.device(device)
        per_row = {
            "obs_prev": (n_agents, obs_dim), "act_prev": (n_agents, action_dim), "msg_pp": (n_agents, message_dim),
            "first": (1,), "obs": (n_agents, obs_dim), "act": (n_agents, action_dim), "msg_prev": (n_agents, message_dim),
            "reward": (n_agents,), "next_obs": (n_agents, obs_dim), "done": (1,),
        }
        self.data = {k: torch.zeros(n_seeds, capacity, *shape, device=self.device, dtype=dtype) for k, shape in per_row.items()}
        self.ptr = 0  # next row to write (the same for every seed: seeds add in lockstep)
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, **rows: torch.Tensor) -> None:
        """Write ``E`` rows per seed; every field ``[S, E, ...]``. Wraps around at capacity."""
        missing = set(FIELDS) - set(rows)
        if missing:
            raise ValueError(f"replay rows miss fields {sorted(missing)}; a row needs {FIELDS}")
        e = rows["obs"].shape[1]
        if e > self.capacity:
            raise ValueError(f"cannot add {e} rows per seed to a buffer of capacity {self.capacity}")
        if self.ptr + e <= self.capacity:  # the usual case: one contiguous slice, no index tensor
            at = slice(self.ptr, self.ptr + e)
        else:
            at = (self.ptr + torch.arange(e, device=self.device)) % self.capacity
        for k in FIELDS:
            v = rows[k]
            if v.dim() == 2:  # [S, E] flags
                v = v.unsqueeze(-1)
            self.data[k][:, at] = v.to(self.data[k].dtype)
        self.ptr = (self.ptr + e) % self.capacity
        self.size = min(self.size + e, self.capacity)

    def sample_indices(self, batch_size: int, generators: Sequence[torch.Generator]) -> torch.Tensor:
        """``[S, batch]`` row indices, seed ``s`` drawn from ``generators[s]``."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return torch.stack([torch.randint(0, self.size, (batch_size,), generator=g, device=g.device) for g in generators]).to(self.device)

    def gather(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """Rows ``idx[S, batch]`` of every field, ``[S, batch, ...]``."""
        seeds = torch.arange(self.n_seeds, device=self.device).unsqueeze(1)
        return {k: v[seeds, idx] for k, v in self.data.items()}

    def sample(self, batch_size: int, generators: Sequence[torch.Generator]) -> dict[str, torch.Tensor]:
        return self.gather(self.sample_indices(batch_size, generators))

    def state_dict(self) -> dict:
        """The filled part of the buffer (a buffer that has not wrapped saves only ``size`` rows)."""
        n = self.size
        return {"ptr": self.ptr, "size": n, "data": {k: v[:, :n].clone() for k, v in self.data.items()}}

    def load_state_dict(self, state: dict) -> None:
        n = state["size"]
        for k, v in state["data"].items():
            self.data[k][:, :n] = v.to(self.device)
        self.ptr, self.size = state["ptr"], n
