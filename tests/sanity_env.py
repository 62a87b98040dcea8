"""A task every correct actor-critic learns in a few thousand updates, for the learning checks.

``Reach-v0``: each agent moves its point by ``0.1 * a`` towards its own random goal in
``[-1, 1]^2`` and all agents share ``-mean_i |p_i - g_i|`` per step; the observation is the
agent's position and the vector to its goal, so the best policy is a simple function of the
observation. The paper's tasks need far more than a CI budget before MADDPG or IS beat random
actions (see the book's reproduction report), so the end-to-end learning checks run here,
through the same trainer, replay, schemes and evaluation as every paper run.
"""
from __future__ import annotations

import torch

from is_core.envs.base import BatchedEnv, register, registered_ids


class Reach(BatchedEnv):
    name = "Reach"

    def __init__(self, num_envs=1, device="cpu", dtype=torch.float32, seed=None, n_agents=2):
        if n_agents < 2:
            raise ValueError(f"n_agents must be >= 2, got {n_agents}")
        self.n_agents, self.obs_dim, self.action_dim, self.episode_length = n_agents, 4, 2, 25
        self._init_common(num_envs, device, dtype, seed)
        self._settings = {"n_agents": n_agents}
        self.pos = torch.zeros(num_envs, n_agents, 2, device=self.device, dtype=dtype)
        self.goal = torch.zeros_like(self.pos)

    def _draw(self):
        return torch.rand(self.pos.shape, generator=self.generator, device=self.device, dtype=self.dtype) * 2 - 1

    def _reset_envs(self, mask):
        m = mask.view(-1, 1, 1)
        self.pos = torch.where(m, self._draw(), self.pos)
        self.goal = torch.where(m, self._draw(), self.goal)

    def _step(self, a):
        self.pos = (self.pos + 0.1 * a).clamp(-1.5, 1.5)
        r = -(self.pos - self.goal).norm(dim=-1).mean(-1, keepdim=True).expand(-1, self.n_agents)
        return r.contiguous(), torch.zeros(self.num_envs, dtype=torch.bool, device=self.device), {}

    def _observe(self):
        return torch.cat([self.pos, self.goal - self.pos], -1)

    def _state_tensors(self):
        return {"pos": self.pos, "goal": self.goal}

    def _load_state_tensors(self, s):
        self.pos, self.goal = s.get("pos", self.pos), s.get("goal", self.goal)

    def heuristic(self, obs):
        return (obs[..., 2:] * 10).clamp(-1, 1)


#: The learning checks' settings (with the ``paper`` preset): 2 seeds, 1,500 environment steps
#: (as many gradient steps: updates run from the first minibatch on, warm-up included), 64-unit
#: networks; message and attention size 5. Measured with evaluations every 500 steps (all seven
#: schemes, both seeds): the bar (half the gap from random actions, -25.8, to the heuristic, -5.3:
#: -15.6) is passed from 1,000 steps on, by 3.1 or more at 1,000 steps, 4.2 or more at 1,500
#: (-11.4 at worst, MADDPG-p's seed 0), 5.5 at 2,000 and 6.1 at 3,000 (the budget before);
#: 1,500 keeps most of that margin with half its gradient steps.
LEARN = dict(env="Reach-v0", message_dim=5, attention_dim=5, seeds=(0, 1), total_steps=1_500, warmup_steps=1_000,
             update_every=1, eval_every=750, checkpoint_every=1_500, buffer_size=20_000, batch_size=64,
             eval_episodes=10, hidden=(64, 64), predictor_hidden=(64, 64), action_predictor_hidden=(64, 64))


if "Reach-v0" not in registered_ids():
    register("Reach-v0", Reach, "sanity task for the learning checks (tests only)")
