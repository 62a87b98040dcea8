"""PettingZoo ``ParallelEnv`` view of one batched environment (``num_envs == 1``).

For tools that speak PettingZoo's parallel API (its API and seed tests, its wrappers,
other libraries' training loops). Training in ``is_core`` steps the batched environments
directly; this view adds numpy conversion and dictionaries on top and is not meant to be fast.

* agents are ``agent_0 .. agent_{N-1}``; observations are numpy arrays of the environment's
  dtype, actions numpy arrays (or anything ``numpy.asarray`` takes) of shape ``(A,)`` in
  ``[-1, 1]`` (validated and clipped by the batched environment);
* spaces are the batched environment's gymnasium ``Box`` spaces, one object per agent;
* at the end of an episode (terminated or truncated) the returned observations are the last
  ones of the finished episode (the batched environment's ``info["final_obs"]``) and
  ``agents`` becomes empty; call :meth:`ParallelView.reset` to start the next one;
* ``infos[agent]`` holds the batched environment's extra info (``t`` and what the
  environment adds) as numpy values; a tensor whose second axis has one entry per agent is
  split by agent, any other is given to every agent whole.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from pettingzoo.utils.env import ParallelEnv

from .base import BatchedEnv, make


class ParallelView(ParallelEnv):
    """PettingZoo parallel API over a :class:`~is_core.envs.base.BatchedEnv` with one environment."""

    def __init__(self, env: BatchedEnv, name: str | None = None):
        if not isinstance(env, BatchedEnv):
            raise ValueError(f"env must be an is_core BatchedEnv, got {type(env).__name__}")
        if env.num_envs != 1:
            raise ValueError(f"ParallelView shows one environment: build the batched env with num_envs=1, got {env.num_envs}")
        self.env = env
        self.metadata = {"name": name or env.name, "render_modes": [], "is_parallelizable": True}
        self.render_mode = None
        self.possible_agents = [f"agent_{i}" for i in range(env.n_agents)]
        self.agents: list[str] = []
        self._observation_spaces = {a: env.observation_space(i) for i, a in enumerate(self.possible_agents)}
        self._action_spaces = {a: env.action_space(i) for i, a in enumerate(self.possible_agents)}

    def observation_space(self, agent: str):
        return self._observation_spaces[agent]

    def action_space(self, agent: str):
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Reset (reseeding the environment's generator when ``seed`` is given); ``options`` is ignored."""
        obs = self.env.reset(seed)
        self.agents = list(self.possible_agents)
        infos = self._infos({"t": self.env.t})
        return self._split_obs(obs), infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise ValueError("the episode has ended (agents is empty): call reset() before step()")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(f"actions must have one entry per live agent {self.agents}; missing {missing}, unknown {unknown}")
        batch = torch.as_tensor(np.stack([np.asarray(actions[a]) for a in self.possible_agents]), device=self.env.device)
        obs, reward, terminated, truncated, info = self.env.step(batch.unsqueeze(0))
        done = bool(terminated[0] or truncated[0])
        observations = self._split_obs(info["final_obs"] if done else obs)
        rewards = {a: float(r) for a, r in zip(self.possible_agents, reward[0].tolist())}
        term = {a: bool(terminated[0]) for a in self.possible_agents}
        trunc = {a: bool(truncated[0]) for a in self.possible_agents}
        infos = self._infos({k: v for k, v in info.items() if k != "final_obs"})
        if done:
            self.agents = []
        return observations, rewards, term, trunc, infos

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ helpers
    def _split_obs(self, obs: torch.Tensor) -> dict[str, np.ndarray]:
        arr = obs[0].cpu().numpy()
        return {a: arr[i] for i, a in enumerate(self.possible_agents)}

    def _infos(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        n = len(self.possible_agents)
        out: dict[str, dict[str, Any]] = {a: {} for a in self.possible_agents}
        for key, value in info.items():
            if isinstance(value, torch.Tensor):
                arr = value[0].cpu().numpy()
                for i, a in enumerate(self.possible_agents):
                    part = arr[i] if arr.ndim >= 1 and arr.shape[0] == n else arr
                    out[a][key] = part.item() if part.ndim == 0 else part
            else:
                for a in self.possible_agents:
                    out[a][key] = value
        return out


def parallel_env(id: str, *, seed: int | None = None, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32, **settings) -> ParallelView:
    """A :class:`ParallelView` of one environment of the registered ``id`` (settings as in :func:`make`)."""
    return ParallelView(make(id, 1, device=device, dtype=dtype, seed=seed, **settings), name=id)
