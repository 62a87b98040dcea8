"""The batched collection step of Algorithm 1: every seed's environments take one step together.

:class:`SeedEnvs` steps the environments of all seeds as one batch, each seed's from its own generator; :class:`Collector` is one environment
step of the training loop for all of them at once:

1. the actions: uniform random in ``[-1, 1]`` during the ``warmup_steps``, else the policy's
   tanh actions plus Gaussian noise ``exploration_sigma``, clipped to ``[-1, 1]`` (each seed's
   draws from its own generator);
2. the messages ``m^t = send(o^t, a^t, m^{t-1})`` (zeros during the warm-up under
   ``warmup_messages="zero"``, as the authors' code sends nothing then);
3. one environment step, and the replay row
   ``(o^{t-1}, a^{t-1}, m^{t-2}, first | o^t, a^t, m^{t-1}, r^t, o^{t+1}, done)``, the inputs the
   update needs to recompute ``m^{t-1}`` with the current parameters;
4. where episodes end: the per-episode state reset (received message, previous observation and
   action, ``m^{t-2}``), the episode returns handed to ``on_episodes_end``, and the gradient steps
   owed counted (``updates_per_episode``).

Fixed-length episodes in lockstep end on the step counter, so a step never reads a value back from
the device (``tests/test_hot_path.py``).
"""
from __future__ import annotations

import math
from typing import Callable

import torch

from . import envs
from .config import TrainConfig
from .replay import ReplayBuffer


def to_members(x: torch.Tensor) -> torch.Tensor:
    """Env layout ``[S, E, N, F]`` -> member-major ``[S, N, E, F]`` (and back: the same transpose)."""
    return x.transpose(1, 2)


class SeedEnvs:
    """The environments of every stacked seed, ``E`` per seed, stepped together.

    Where the task's step is row-independent (``BatchedEnv.rows_independent``: PP, TJ) they are one
    batched environment of ``S x E`` copies with one generator group per seed: a step is one call,
    and seed ``s``'s block follows, bitwise, the trajectory of its environments alone. Otherwise
    (CN) each seed keeps an environment of its own, stepped in a loop.

    ``reset() -> obs[S, E, N, O]``; ``step(actions[S, E, N, A])`` -> stacked outputs.
    """

    def __init__(self, env_id: str, seeds, num_envs: int, device, seed_offset: int = 0, same_seed: int | None = None,
                 settings: dict | None = None):
        self.seeds, self.num_envs = list(seeds), num_envs
        self._env_seeds = [same_seed if same_seed is not None else s + seed_offset for s in self.seeds]
        self.batched = envs.spec(env_id).cls.rows_independent
        over = dict(settings or {})  # the task's preset settings replaced (envs.make's overrides), e.g. a sensing range
        if self.batched:  # one environment, a generator group per seed
            self.envs = [envs.make(env_id, num_envs * len(self.seeds), device=device, seed=self._env_seeds, **over)]
        else:
            self.envs = [envs.make(env_id, num_envs, device=device, seed=s, **over) for s in self._env_seeds]
        e = self.envs[0]
        self.n_agents, self.obs_dim, self.action_dim, self.episode_length = e.n_agents, e.obs_dim, e.action_dim, e.episode_length
        self.fixed_length = e.fixed_length
        self.check_finite = True  # the trainer turns it off: its actions are tanh outputs, and the check reads the device

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        return x.view(len(self.seeds), self.num_envs, *x.shape[1:])

    def settings(self) -> dict:
        return self.envs[0].settings()

    def reset(self) -> torch.Tensor:
        if self.batched:
            return self._split(self.envs[0].reset(seed=self._env_seeds))
        return torch.stack([e.reset(seed=s) for e, s in zip(self.envs, self._env_seeds)])

    def step(self, actions: torch.Tensor):
        if self.batched:
            obs, reward, term, trunc, info = self.envs[0].step(actions.reshape(-1, *actions.shape[2:]), check_finite=self.check_finite)
            return self._split(obs), self._split(reward), self._split(term), self._split(trunc), self._split(info["final_obs"])
        outs = [e.step(a, check_finite=self.check_finite) for e, a in zip(self.envs, actions)]
        return tuple(torch.stack([o[k] for o in outs]) for k in range(4)) + (torch.stack([o[4]["final_obs"] for o in outs]),)

    def get_state(self) -> list[dict]:
        """One state per seed, in the layout of that seed's environment alone (checkpoints keep it)."""
        return self.envs[0].group_states() if self.batched else [e.get_state() for e in self.envs]

    def set_state(self, states: list[dict]) -> None:
        if self.batched:
            self.envs[0].load_group_states(states)
        else:
            for e, s in zip(self.envs, states):
                e.set_state(s)


def generators(seeds, offset: int, device) -> list[torch.Generator]:
    """One generator per seed, seeded from the seed and a stream ``offset`` (noise 11, minibatches 23)."""
    gens = []
    for s in seeds:
        g = torch.Generator(device=device)
        g.manual_seed(int(s) * 7_777_777 + offset)
        gens.append(g)
    return gens


Policy = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
Send = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


class Collector:
    """One step of every training environment of every seed (module docstring), with the state
    between steps. ``policy(o[S,N,E,O], m^{t-1}) -> a`` and ``send(o, a, m^{t-1}) -> m^t`` are the
    stacked agents'; ``on_episodes_end(return_sum[S], count[S])`` receives the summed per-agent-mean
    returns of the episodes that just ended and their number."""

    #: what a checkpoint keeps of it (``state()``/``load_state()``)
    STATE = ("obs", "received", "obs_prev", "act_prev", "msg_pp", "first", "episode_t", "episode_return",
             "pending_updates", "step")

    def __init__(self, cfg: TrainConfig, seed_envs: SeedEnvs, replay: ReplayBuffer, policy: Policy, send: Send,
                 message_dim: int, noise_gens: list[torch.Generator], device,
                 on_episodes_end: Callable[[torch.Tensor, torch.Tensor], None]):
        self.cfg, self.envs, self.replay = cfg, seed_envs, replay
        self.policy, self.send, self.message_dim = policy, send, message_dim
        self.noise_gens, self.device, self.on_episodes_end = noise_gens, device, on_episodes_end
        self.step = 0  # environment steps per seed so far
        self.reset()

    def reset(self) -> None:
        """New episodes everywhere, with the state of their first step."""
        obs = to_members(self.envs.reset())
        s, n, b, _ = obs.shape
        a, d = self.envs.action_dim, self.message_dim
        self.obs = obs
        self.received = obs.new_zeros(s, n, b, d)       # m^{t-1}
        self.obs_prev = torch.zeros_like(obs)           # o^{t-1}
        self.act_prev = obs.new_zeros(s, n, b, a)       # a^{t-1}
        self.msg_pp = obs.new_zeros(s, n, b, d)         # m^{t-2}
        self.first = obs.new_ones(s, 1, b, 1)           # t == 0
        self.episode_t = 0                              # t of the current episodes (all envs step in lockstep)
        self.episode_ended = False
        self.episode_return = obs.new_zeros(s, b)
        self.pending_updates = 0.0

    def state(self) -> dict:
        return {k: getattr(self, k) for k in self.STATE}

    def load_state(self, state: dict) -> None:
        for k in self.STATE:
            setattr(self, k, state[k])

    def actions(self) -> torch.Tensor:
        """``a^t[S, N, E, A]``: random in the warm-up, else the policy's with exploration noise."""
        cfg = self.cfg
        n, e, a = self.envs.n_agents, cfg.num_envs, self.envs.action_dim
        if self.step < cfg.warmup_steps:
            return torch.stack([2 * torch.rand(n, e, a, generator=g, device=self.device) - 1 for g in self.noise_gens])
        act = self.policy(self.obs, self.received)
        if cfg.exploration_sigma > 0:
            noise = torch.stack([torch.randn(n, e, a, generator=g, device=self.device) for g in self.noise_gens])
            act = (act + cfg.exploration_sigma * noise).clamp(-1.0, 1.0)
        return act

    @torch.no_grad()
    def collect(self) -> torch.Tensor:
        """One environment step of every seed; stores the rows; returns ``done[S, E]``."""
        cfg, e = self.cfg, self.cfg.num_envs
        warmup = self.step < cfg.warmup_steps
        act = self.actions()
        if warmup and cfg.warmup_messages == "zero":  # the authors' warm-up sends nothing
            msg = torch.zeros_like(self.received)
        else:
            msg = self.send(self.obs, act, self.received)
        next_obs, reward, term, trunc, final = self.envs.step(to_members(act))
        t = to_members  # member-major [S,N,E,F] -> replay rows [S,E,N,F]
        first_step = self.episode_t == 0
        if cfg.store_first_step or not first_step:
            self.replay.add(obs_prev=t(self.obs_prev), act_prev=t(self.act_prev), msg_pp=t(self.msg_pp), first=self.first[:, 0],
                            obs=t(self.obs), act=t(act), msg_prev=t(self.received), reward=reward, next_obs=final,
                            done=term.to(reward.dtype).unsqueeze(-1))
        self.episode_return += reward.mean(-1)
        done = term | trunc
        if cfg.reset_stored_message or not first_step:
            self.msg_pp = self.received
        # else the authors' slip: m^{t-2} of the t = 1 row stays the message of step T-2 of the last episode
        self.obs_prev, self.act_prev, self.received = self.obs, act, msg
        self.obs = to_members(next_obs)
        self.first = torch.zeros_like(self.first)
        self.episode_t += 1
        # fixed-length episodes in lockstep end on the step counter: no read of ``done`` from the device
        self.episode_ended = (self.episode_t >= self.envs.episode_length if self.envs.fixed_length
                              else bool(done.any()))
        if self.episode_ended:
            self._end_episodes(done)
        self.step += e
        if cfg.updates_per_episode == "fraction":
            self.pending_updates += e / cfg.update_every
        return done

    def _end_episodes(self, done: torch.Tensor) -> None:
        cfg, s, e = self.cfg, len(self.cfg.seeds), self.cfg.num_envs
        d = done.view(s, 1, e, 1).to(self.obs.dtype)
        keep = 1.0 - d
        self.received, self.act_prev, self.obs_prev = self.received * keep, self.act_prev * keep, self.obs_prev * keep
        if cfg.reset_stored_message:
            self.msg_pp = self.msg_pp * keep
        self.first = d
        self.episode_t = 0
        self.on_episodes_end((self.episode_return * done).sum(-1).double(), done.sum(-1).double())
        self.episode_return = self.episode_return * (~done)
        if cfg.updates_per_episode == "ceil":  # the authors' `for j in range(ep_len): if j % update_every == 0`
            self.pending_updates += e * math.ceil(self.envs.episode_length / cfg.update_every)

    def take_updates(self) -> int:
        """The whole gradient steps owed so far (the fraction stays owed)."""
        k = int(self.pending_updates)
        self.pending_updates -= k
        return k
