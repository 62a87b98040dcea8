"""Predator-prey (PP): the authors' environment, batched in torch.

``N`` predators hunt 9 fixed prey in the unit square (Kim, Park, Sung, ICLR 2021, section 5.1).
Everything below follows the authors' ``madrl_environments/predator_prey.py`` with the settings
of their ``main.py`` (``obs_type=5``, ``action_scale=0.2``, ``food_reward=1``,
``touch_reward=0``, ``reward_type=2``) and is checked step by step against trajectories recorded
from that code (``tests/data/pp/*.npz``, ``tests/test_env_predator_prey.py``):

* prey: ``M = n_prey = m^2`` (9) points on a lattice, prey ``k`` at
  ``(0.1 + 0.8 (k // m) / (m - 1), 0.1 + 0.8 (k % m) / (m - 1))``; prey never move.
  Predator radius ``radius`` (0.1, or 0.15 when ``N >= 4``), prey radius ``radius / 4``;
* move: ``p <- clip(p + action_scale * a, 0, 1)`` with ``a`` in ``[-1, 1]^2``;
* capture: predator ``i`` touches prey ``k`` when ``|p_i - q_k| <= radius + radius / 4``; an
  alive prey touched by at least ``n_coop`` (C) predators in the same step is captured and
  removed. When the last prey is captured, all ``M`` respawn on the lattice and the capture
  reward ``R1`` (``bonus``, starts at 1) grows by one;
* reward, shared: every predator gets ``R1 * (number of prey captured this step)``, with the
  ``R1`` in force *before* the step: the capture that completes a round is paid at the old
  value, and only the captures after the respawn get the increased one (the authors' code
  pays, then increments; the recorded data confirm it);
* start (reset): C = 1: all predators share one uniform random position; C >= 2: independent
  uniform positions. A position is re-drawn while it is within ``1.5 * radius`` of any prey
  (accepted when farther than that from every prey, as the authors' ``d > 1.5 r``). The
  draws are vectorised: every pending slot tries 16 candidates per round and keeps the first
  good one; rounds repeat until no slot is pending (same distribution as one-at-a-time
  rejection);
* observation of predator ``i``, ``2 (N + M)`` numbers: absolute ``(x, y)`` of predators
  ``0..N-1`` then prey ``0..M-1``; an entity farther than the sensing range
  (``distance < sensor_range`` is sensed, strict) reads ``(0, 0)``, and so does a removed prey.
  The range applies to the other predators too (the data of the partially observable case
  show it); the own position is always sensed (distance 0). Fully observable: range 5;
* the observation after a step is taken *before* that step's captures are removed: a prey
  captured in step ``t`` still shows in the observation returned by step ``t`` and reads
  ``(0, 0)`` from step ``t + 1`` on; after the round-completing capture, the observation shows
  the prey that were alive before it, and the respawned ones show from the next step (the
  authors compute the observation from the positions before removal). The state keeps that
  set as ``prey_shown``;
* reset: the authors' ``reset`` ends with one step of zero actions and returns its
  observation. That step cannot move anyone, and cannot capture (a start is farther than
  ``1.5 r`` from every prey, capture needs ``<= 1.25 r``), so here reset just returns the
  observation of the fresh state (which equals that step's observation) and the episode's
  ``t`` starts at 0;
* episode: 50 steps (100 when ``N >= 4``), no terminal state; time-limit truncation and the
  auto-reset come from :class:`~is_core.envs.base.BatchedEnv`.

``info`` extras of :meth:`step` (values after the step, before any auto-reset):
``prey_alive[B, M]`` (bool), ``bonus[B]`` (long, R1 in force for the next capture),
``captured[B]`` (long, prey captured in this step).
"""
from __future__ import annotations

import math
import numbers

import torch

from .base import BatchedEnv, register

#: candidates drawn per pending start position and round of the rejection sampler
_START_CANDIDATES = 16
#: a start is rejected when it is within this many predator radii of a prey (authors: 1.5)
_START_CLEARANCE = 1.5


def _check_int(name: str, value, minimum: int, what: str | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be {what or f'an integer >= {minimum}'}, got {value!r}")
    return int(value)


def _check_positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or not value > 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


class PredatorPrey(BatchedEnv):
    """``B`` copies of predator-prey with ``N`` predators and ``M`` fixed prey.

    Shapes: ``obs[B, N, 2(N+M)]``, ``actions[B, N, 2]``, ``reward[B, N]``. State (see
    :meth:`get_state`): ``pred_pos[B, N, 2]`` (float), ``prey_alive[B, M]`` (bool),
    ``prey_shown[B, M]`` (bool, prey present in the last observation), ``bonus[B]`` (long).
    The module docstring lists every rule.

    Settings:
        n_agents: number of predators ``N``, ``>= 2``.
        n_coop: predators needed to capture a prey ``C``, ``1 <= C <= N``.
        radius: predator radius (``None``: 0.1, or 0.15 when ``N >= 4``); prey radius is a quarter.
        sensor_range: entities at distance ``< sensor_range`` are observed (5 covers the square).
        episode_length: steps per episode (``None``: 50, or 100 when ``N >= 4``).
        action_scale: displacement of a full action per step.
        n_prey: number of prey ``M``, a square ``m^2`` with ``m >= 2`` (lattice ``m x m``).
    """

    name = "PP"
    rows_independent = True  # every draw goes through the generator groups; row-wise exact operations
    action_dim = 2

    def __init__(self, num_envs: int = 1, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
                 seed: int | None = None, *, n_agents: int, n_coop: int, radius: float | None = None,
                 sensor_range: float = 5.0, episode_length: int | None = None, action_scale: float = 0.2,
                 n_prey: int = 9):
        n = _check_int("n_agents", n_agents, 2)
        c = _check_int("n_coop", n_coop, 1, what=f"an integer with 1 <= n_coop <= n_agents = {n}")
        if c > n:
            raise ValueError(f"n_coop must be an integer with 1 <= n_coop <= n_agents = {n}, got {n_coop!r}")
        radius = (0.15 if n >= 4 else 0.1) if radius is None else _check_positive("radius", radius)
        sensor_range = _check_positive("sensor_range", sensor_range)
        episode_length = (100 if n >= 4 else 50) if episode_length is None else _check_int("episode_length", episode_length, 1)
        action_scale = _check_positive("action_scale", action_scale)
        m_side = math.isqrt(n_prey) if isinstance(n_prey, numbers.Integral) and not isinstance(n_prey, bool) and n_prey > 0 else 0
        if m_side < 2 or m_side * m_side != n_prey:
            raise ValueError(f"n_prey must be a square number m*m with m >= 2 (prey sit on an m x m lattice; the paper uses 9), got {n_prey!r}")
        # The point of the square farthest from every prey is a lattice cell centre, a border
        # point between two prey or a corner; starts must be farther than 1.5 radius.
        h = 0.8 / (m_side - 1)
        farthest = max(h / math.sqrt(2.0), math.hypot(h / 2, 0.1), math.hypot(0.1, 0.1))
        if _START_CLEARANCE * radius >= farthest:
            raise ValueError(f"radius must be < {farthest / _START_CLEARANCE:.4f} with n_prey = {n_prey} (a start must be "
                             f"farther than 1.5 radius from every prey; no point of the square is), got {radius!r}")
        self.n_agents = n
        self.n_coop = c
        self.n_prey = int(n_prey)
        self.episode_length = episode_length
        self.obs_dim = 2 * (n + self.n_prey)
        self._settings = dict(n_agents=n, n_coop=c, radius=radius, sensor_range=sensor_range,
                              episode_length=episode_length, action_scale=action_scale, n_prey=self.n_prey)
        self._init_common(num_envs, device, dtype, seed)

        self.radius = radius
        self.prey_radius = radius / 4.0
        self.sensor_range = sensor_range
        self.action_scale = action_scale
        self._touch = radius + radius / 4.0  # the authors' pursuer._radius + evader._radius
        # Every point of the square is closer than sqrt(2): a larger range senses everything.
        self._full_obs = sensor_range > math.sqrt(2.0) + 1e-9
        kw = dict(device=self.device, dtype=self.dtype)
        #: prey positions ``[M, 2]``, the authors' ``pos_sq`` (x from the outer loop, same float operations)
        coords = [p * 0.8 / (m_side - 1) + 0.1 for p in range(m_side)]
        self.prey_pos = torch.tensor([[x, y] for x in coords for y in coords], **kw)
        self._prey_x, self._prey_y = self.prey_pos[:, 0].clone(), self.prey_pos[:, 1].clone()
        self._lattice = torch.tensor(coords, **kw)  # the m coordinates of the lattice, [m]
        self._lattice_step = h

        b = self.num_envs
        self.pred_pos = torch.zeros(b, n, 2, **kw)
        self.prey_alive = torch.ones(b, self.n_prey, dtype=torch.bool, device=self.device)
        self.prey_shown = torch.ones(b, self.n_prey, dtype=torch.bool, device=self.device)
        self.bonus = torch.ones(b, dtype=torch.long, device=self.device)
        self._own = torch.ones(b, n, dtype=torch.bool, device=self.device)  # predators are always present

    def observation_bounds(self) -> tuple[float, float]:
        return 0.0, 1.0

    # ------------------------------------------------------------------ contract
    def _draw_starts(self, count: int, generator: torch.Generator) -> torch.Tensor:
        """``count`` start positions ``[count, 2]``, each farther than ``1.5 radius`` from every prey."""
        out = torch.zeros(count, 2, device=self.device, dtype=self.dtype)
        pending = torch.arange(count, device=self.device)
        limit_sq = (_START_CLEARANCE * self.radius) ** 2
        m = self._lattice.numel()
        while pending.numel() > 0:  # rounds of redraws (one host sync per round), never a loop over envs
            cand = torch.rand(pending.numel(), _START_CANDIDATES, 2, generator=generator, device=self.device, dtype=self.dtype)
            # the lattice is a product grid: the nearest prey is the nearest lattice coordinate on each axis
            k = ((cand - self._lattice[0]) / self._lattice_step).round().clamp(0, m - 1).long()
            gap = cand - self._lattice[k]
            good = (gap * gap).sum(dim=-1) > limit_sq  # [P, K]
            found = good.any(dim=-1)
            first = good.to(torch.uint8).argmax(dim=-1)  # first good candidate (argmax returns the first maximum)
            chosen = cand[torch.arange(pending.numel(), device=self.device), first]
            out[pending[found]] = chosen[found]
            pending = pending[~found]
        return out

    def _reset_envs(self, mask: torch.Tensor) -> None:
        n = self.n_agents
        for gen, rows in self._group_rows(mask):  # each generator group draws its own starts
            k = rows.numel()
            if k == 0:
                continue
            if self.n_coop == 1:  # one common start for all predators
                self.pred_pos[rows] = self._draw_starts(k, gen).unsqueeze(1).expand(k, n, 2)
            else:  # independent starts
                self.pred_pos[rows] = self._draw_starts(k * n, gen).view(k, n, 2)
        self.prey_alive[mask] = True
        self.prey_shown[mask] = True
        self.bonus[mask] = 1

    def _step(self, actions: torch.Tensor):
        pos = (self.pred_pos + self.action_scale * actions).clamp_(0.0, 1.0)
        self.pred_pos.copy_(pos)
        dx = pos[..., 0].unsqueeze(2) - self._prey_x  # [B, N, M]
        dy = pos[..., 1].unsqueeze(2) - self._prey_y
        dist = (dx * dx + dy * dy).sqrt()  # as scipy's cdist: sqrt of the sum of squares
        touching = (dist <= self._touch).sum(dim=1)  # [B, M]
        alive = self.prey_alive
        captured = (touching >= self.n_coop) & alive
        n_captured = captured.sum(dim=-1)  # [B]
        # reward at the R1 in force before this step (the round-completing capture gets the old value)
        reward = (self.bonus * n_captured).to(self.dtype).unsqueeze(1).expand(-1, self.n_agents).contiguous()
        self.prey_shown.copy_(alive)  # this step's observation is taken before the removal
        alive = alive & ~captured
        cleared = ~alive.any(dim=-1)  # [B]
        self.prey_alive.copy_(alive | cleared.unsqueeze(1))
        self.bonus.add_(cleared.long())
        terminated = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        extra = {"prey_alive": self.prey_alive.clone(), "bonus": self.bonus.clone(), "captured": n_captured}
        return reward, terminated, extra

    def _observe(self) -> torch.Tensor:
        b, n = self.num_envs, self.n_agents
        ents = torch.cat([self.pred_pos, self.prey_pos.expand(b, -1, -1)], dim=1)  # [B, N+M, 2]
        present = torch.cat([self._own, self.prey_shown], dim=1)  # [B, N+M]
        if self._full_obs:
            seen = present.unsqueeze(1)  # [B, 1, N+M]
        else:
            dx = self.pred_pos[..., 0].unsqueeze(2) - ents[..., 0].unsqueeze(1)  # [B, N, N+M]
            dy = self.pred_pos[..., 1].unsqueeze(2) - ents[..., 1].unsqueeze(1)
            seen = ((dx * dx + dy * dy).sqrt() < self.sensor_range) & present.unsqueeze(1)
        obs = ents.unsqueeze(1) * seen.unsqueeze(-1).to(self.dtype)  # [B, N, N+M, 2]
        return obs.expand(b, n, -1, -1).reshape(b, n, self.obs_dim)

    def _state_tensors(self) -> dict[str, torch.Tensor]:
        return {"pred_pos": self.pred_pos, "prey_alive": self.prey_alive, "prey_shown": self.prey_shown, "bonus": self.bonus}

    def _load_state_tensors(self, state: dict[str, torch.Tensor]) -> None:
        targets = self._state_tensors()
        unknown = sorted(set(state) - set(targets))
        if unknown:
            raise ValueError(f"unknown state key(s) {unknown} for PP; allowed: {sorted(set(targets) | {'t', 'generator'})}")
        for key, value in state.items():
            target = targets[key]
            if tuple(value.shape) != tuple(target.shape):
                raise ValueError(f"state[{key!r}] must have shape {list(target.shape)}, got {list(value.shape)}")
            target.copy_(value)

    def heuristic(self, obs: torch.Tensor) -> torch.Tensor:
        """Greedy hunters that spread out: each predator heads at full speed to a visible prey.

        ``obs[B, N, 2(N+M)] -> actions[B, N, 2]``. Targets are assigned greedily in agent order
        (a loop over the ``N`` agents, batched over environments): with ``C = 1`` each predator
        takes the nearest visible prey not yet taken by a lower-numbered predator (the nearest
        visible one if all are taken); with ``C >= 2`` predators form groups of ``C``
        (``0..C-1``, ``C..2C-1``, ...; leftovers join the last group), the group leader picks as
        above and the others follow it to the same prey. A predator that sees no prey heads to
        the point mirrored through the centre of the square. The action is
        ``clip((target - p) / action_scale, -1, 1)``, which stops on the target.
        """
        b, n, m = obs.shape[0], self.n_agents, self.n_prey
        ar = torch.arange(n, device=obs.device)
        ents = obs.unflatten(-1, (n + m, 2))  # [B, N, N+M, 2]
        own = ents[:, ar, ar]  # [B, N, 2]
        prey = ents[:, :, n:]  # [B, N, M, 2]
        visible = prey.abs().sum(dim=-1) > 0  # lattice points are never (0, 0)
        dist = torch.linalg.vector_norm(prey - own.unsqueeze(2), dim=-1)  # [B, N, M]
        big = torch.full_like(dist, 1e6)
        taken = torch.zeros(b, m, dtype=torch.bool, device=obs.device)
        target = 1.0 - own  # mirrored point when nothing is visible
        targets = []
        group = min(self.n_coop, n)
        n_groups = max(n // group, 1)
        for i in range(n):
            gi = min(i // group, n_groups - 1)
            leader = gi * group
            if i != leader:  # follow the leader's prey
                targets.append(targets[leader])
                continue
            cost = torch.where(visible[:, i], dist[:, i], big[:, i])
            free_cost = torch.where(taken, big[:, i], cost)
            use_free = (free_cost < 1e5).any(dim=-1, keepdim=True)
            k = torch.where(use_free, free_cost, cost).argmin(dim=-1)  # [B]
            seen_any = visible[:, i].any(dim=-1, keepdim=True)
            t_i = torch.where(seen_any, prey[torch.arange(b, device=obs.device), i, k], target[:, i])
            taken = taken | (torch.nn.functional.one_hot(k, m).bool() & seen_any)
            targets.append(t_i)
        tgt = torch.stack(targets, dim=1)
        return ((tgt - own) / self.action_scale).clamp(-1.0, 1.0)


register("PP-N2-v0", PredatorPrey, "predator-prey, 2 predators, C = 1 (one needed per capture), common random start, "
         "9 fixed prey, fully observable, 50 steps (paper section 5.1, Fig. 3a)", n_agents=2, n_coop=1)
register("PP-N3-v0", PredatorPrey, "predator-prey, 3 predators, C = 1, common random start, 9 fixed prey, "
         "fully observable, 50 steps (paper section 5.1, Fig. 3b)", n_agents=3, n_coop=1)
register("PP-N4-v0", PredatorPrey, "predator-prey, 4 predators, C = 2 (two needed per capture), independent random "
         "starts, radius 0.15, 9 fixed prey, fully observable, 100 steps (paper section 5.1, Fig. 3c)", n_agents=4, n_coop=2)
register("PP-N3-PO-v0", PredatorPrey, "predator-prey, 3 predators, C = 1, partially observable: entities farther than "
         "0.5 read (0, 0) (paper Table 1; the range is not in the paper, 0.5 is this project's choice)",
         n_agents=3, n_coop=1, sensor_range=0.5)
