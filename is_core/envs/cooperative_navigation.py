"""Cooperative navigation (CN): MPE's ``simple_spread`` as the paper modifies it, batched in torch.

``N`` agents and ``N`` landmarks on the plane; agent ``i`` must cover landmark ``i`` (the paper's
"landmark of the same colour") while the agents avoid colliding with each other
(Kim, Park, Sung, ICLR 2021, section 5.1; Lowe et al. 2017).

Physics (MPE's, checked against ``mpe2`` 1.1.1 ``simple_spread_v3`` by
``tests/test_env_cooperative_navigation.py``):

* point masses (mass 1), ``dt = 0.1``, damping 0.25, no maximum speed (``simple_spread`` sets none);
* action ``a`` in ``[-1, 1]^2`` (the contract's range) is the force direction; force ``= 5 a``
  (MPE's sensitivity). mpe2's continuous 5-vector ``[noop, left, right, down, up]`` gives
  ``u = (right - left, up - down)``, so ours equals mpe2's
  ``[0, max(-ax, 0), max(ax, 0), max(-ay, 0), max(ay, 0)]``;
* soft contact between every pair of agents (landmarks do not collide, as in ``simple_spread``):
  force on ``i`` from ``j`` is ``100 * (p_i - p_j) / d_ij * k * log(1 + exp(-(d_ij - 2 size) / k))``
  with margin ``k = 1e-3``, computed from the positions before the move; the force is applied
  to every pair (it is negligible once ``d_ij > 2 size + 20 k``);
* integration, ``integrator="semi_implicit"`` (default): ``v <- 0.75 v + F dt``, then
  ``p <- p + v dt``, as the original MPE (``openai/multiagent-particle-envs``) that the paper
  used. ``integrator="explicit"`` moves the position with the old velocity first
  (``p <- p + v dt`` then ``v <- 0.75 v + F dt``), which is what PettingZoo's MPE and
  ``mpe2`` do since PettingZoo issue #962;
* start: agents uniform in ``[-1, 1]^2`` at rest, landmarks uniform in ``[-1, 1]^2`` and fixed
  for the episode (mpe2's ``reset_world``); no walls.

Paper changes and the choices the paper leaves open (defaults of the keyword settings):

* ``n_agents = 3`` agents and as many landmarks; landmark ``i`` belongs to agent ``i``;
* ``agent_size = 0.25`` (MPE: 0.15; the paper only says "increased"), so two agents collide
  when their centres are closer than ``0.5``;
* a landmark is covered when its own agent's centre is closer than ``cover_radius``
  (default: ``agent_size``, i.e. the agent's disc contains the landmark's centre);
* reward of agent ``i`` after each step, all distances measured after the move:
  ``- distance_weight * sum_j |p_j - l_j| + cover_reward * N' + collision_reward * c_i``
  with ``distance_weight = R1 = 1/3``, ``cover_reward = R2 = 1``, ``collision_reward = R3 = -5``;
  ``N'`` is the number of covered landmarks and ``c_i`` is 1 when agent ``i`` overlaps at
  least one other agent (``d_ij < 2 size``, MPE's ``is_collision``), else 0. The first two
  terms are shared, the collision term is each agent's own, once per step however many agents
  it touches (the paper: "agents who collide with other agents receive negative reward R3");
* ``episode_length = 25`` steps (MPE's ``max_cycles``), no terminal state;
* observation of agent ``i`` (``4N + 2`` numbers, 14 for ``N = 3``):
  own velocity (2), own position (2), positions of the landmarks relative to agent ``i`` in the
  order ``i, i+1, ..., i+N-1 (mod N)`` (own landmark first, 2N), positions of the other agents
  relative to agent ``i`` in the order ``i+1, ..., i+N-1 (mod N)`` (2(N-1)). mpe2 lists
  landmarks and agents in absolute order and appends communication; there is no
  communication channel in the environment here (messages belong to the learning scheme).

``info`` extras of :meth:`step`: ``collisions[B, N]`` (bool, agent overlaps another after the
move), ``covered[B, N]`` (bool, landmark ``i`` covered by agent ``i``).

Implementation: the state of each environment is one row of ``S[B, 6N]`` (agent positions,
landmark positions, velocities), so the task's small linear maps (the pairwise and landmark
offsets, the sum of the pair forces per agent, the observation) are each one matrix product
over the whole batch; the ``N(N-1)/2`` agent pairs are handled together, with no Python loop
over environments, agents or pairs. One ``step`` is about 20 tensor operations at any ``B``.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .base import BatchedEnv, _check_positive_int, register

#: MPE's world constants (``mpe2._mpe_utils.core.World`` and ``SimpleEnv._set_action``).
DT = 0.1
DAMPING = 0.25
MASS = 1.0
SENSITIVITY = 5.0
CONTACT_FORCE = 100.0
CONTACT_MARGIN = 1e-3

INTEGRATORS = ("semi_implicit", "explicit")


def _check_float(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if ok and positive and not value > 0:
        ok = False
    if ok and nonnegative and value < 0:
        ok = False
    if not ok:
        what = "a finite number > 0" if positive else "a finite number >= 0" if nonnegative else "a finite number"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


class CooperativeNavigation(BatchedEnv):
    """``B`` copies of cooperative navigation with ``N`` agents, each with its own landmark.

    Shapes: ``obs[B, N, 4N+2]``, ``actions[B, N, 2]``, ``reward[B, N]``. State (see
    :meth:`get_state`): ``agent_pos[B, N, 2]``, ``agent_vel[B, N, 2]``, ``landmark_pos[B, N, 2]``.
    The module docstring lists the physics, the reward and every choice.

    Settings:
        n_agents: number of agents and of landmarks, ``>= 2``.
        agent_size: agent radius; two agents collide closer than ``2 * agent_size``.
        cover_radius: a landmark is covered when its agent is closer than this
            (``None``: ``agent_size``).
        episode_length: steps per episode.
        distance_weight: R1, weight of the summed agent-to-own-landmark distance (a cost).
        cover_reward: R2, reward per covered landmark (shared).
        collision_reward: R3, added to each agent that overlaps another agent (negative).
        integrator: ``"semi_implicit"`` (original MPE) or ``"explicit"`` (PettingZoo/mpe2).
    """

    name = "CN"
    # not rows_independent: the soft contact's softplus rounds differently in its vectorised and
    # scalar paths, so a row's result depends on where it sits in the batch (each seed's
    # environments step on their own); its draws go through the generator groups all the same
    action_dim = 2

    def __init__(self, num_envs: int = 1, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
                 seed: int | None = None, *, n_agents: int = 3, agent_size: float = 0.25,
                 cover_radius: float | None = None, episode_length: int = 25, distance_weight: float = 1.0 / 3.0,
                 cover_reward: float = 1.0, collision_reward: float = -5.0, integrator: str = "semi_implicit"):
        self.n_agents = _check_positive_int("n_agents", n_agents, 2)
        self.episode_length = _check_positive_int("episode_length", episode_length, 1)
        agent_size = _check_float("agent_size", agent_size, positive=True)
        cover_radius = agent_size if cover_radius is None else _check_float("cover_radius", cover_radius, positive=True)
        distance_weight = _check_float("distance_weight", distance_weight, nonnegative=True)
        cover_reward = _check_float("cover_reward", cover_reward)
        collision_reward = _check_float("collision_reward", collision_reward)
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")
        self._settings = dict(n_agents=self.n_agents, agent_size=agent_size, cover_radius=cover_radius,
                              episode_length=self.episode_length, distance_weight=distance_weight,
                              cover_reward=cover_reward, collision_reward=collision_reward, integrator=integrator)
        n = self.n_agents
        self.obs_dim = 4 * n + 2
        self._init_common(num_envs, device, dtype, seed)
        self._dist_min = 2.0 * agent_size
        self._cover_radius = cover_radius
        self._w_dist, self._r_cover, self._r_coll = distance_weight, cover_reward, collision_reward
        self._semi_implicit = integrator == "semi_implicit"

        # The whole state of an environment is one row of S[B, 6N]: agent positions (x0, y0, x1, ...),
        # landmark positions, agent velocities. The small linear maps of the task (pair differences,
        # summing pair forces per agent, the observation) are then single matrix products over
        # the batch, and every tensor stays batch-first and contiguous.
        kw = dict(device=self.device, dtype=self.dtype)
        self._state = torch.zeros(self.num_envs, 6 * n, **kw)
        self._agent_pos = self._state[:, : 2 * n]  # views, updated in place
        self._landmark_pos = self._state[:, 2 * n: 4 * n]
        self._vel = self._state[:, 4 * n:]
        # Offsets S[:, :4N] @ diff_map, x block then y block: [x of the P agent pairs (p_i - p_j,
        # i < j), x of the N agent-to-own-landmark offsets (p_i - l_i), then the same for y]. Pair
        # forces f (x block, y block) go back to the agents as f @ force_map: agent i gets +f_p
        # from each pair where it is first and -f_p where it is second.
        first, second = torch.triu_indices(n, n, 1).tolist()
        self._n_pairs = n_pairs = len(first)
        m = n_pairs + n
        diff = torch.zeros(4 * n, 2 * m, dtype=torch.float64)
        back = torch.zeros(2 * n_pairs, 2 * n, dtype=torch.float64)
        for c in range(2):
            for p, (i, j) in enumerate(zip(first, second)):
                diff[2 * i + c, c * m + p], diff[2 * j + c, c * m + p] = 1.0, -1.0
                back[c * n_pairs + p, 2 * i + c], back[c * n_pairs + p, 2 * j + c] = 1.0, -1.0
            for i in range(n):
                diff[2 * i + c, c * m + n_pairs + i], diff[2 * n + 2 * i + c, c * m + n_pairs + i] = 1.0, -1.0
        self._diff_map, self._force_map = diff.to(**kw), back.to(**kw)
        # Row i: the pairs agent i belongs to (for its collision flag).
        pair_of = {frozenset(ij): p for p, ij in enumerate(zip(first, second))}
        self._pairs_of_agent = torch.tensor([[pair_of[frozenset((i, j))] for j in range(n) if j != i] for i in range(n)],
                                            dtype=torch.long, device=self.device).reshape(-1)
        # Observation as one product: obs[B, N * O] = S @ W.
        self._obs_map = self._observation_matrix().to(**kw)
        # Differences [B, 2(P+N)] and distances [B, P+N] of the current positions: the reward of a
        # move and the contact force of the next step share them.
        self._diff, self._dist = self._distances()

    def _observation_matrix(self) -> torch.Tensor:
        """``W[6N, N * O]`` with ``obs_i = [v_i, p_i, l_i - p_i, l_{i+1} - p_i, ..., p_{i+1} - p_i, ...]``."""
        n, o = self.n_agents, self.obs_dim
        w = torch.zeros(6 * n, n * o, dtype=torch.float64)
        agent, landmark, vel = (lambda j, c: 2 * j + c), (lambda j, c: 2 * n + 2 * j + c), (lambda j, c: 4 * n + 2 * j + c)
        for i in range(n):
            for c in range(2):
                w[vel(i, c), i * o + c] = 1.0
                w[agent(i, c), i * o + 2 + c] = 1.0
                for k in range(n):
                    w[landmark((i + k) % n, c), i * o + 4 + 2 * k + c] += 1.0
                    w[agent(i, c), i * o + 4 + 2 * k + c] -= 1.0
                for k in range(n - 1):
                    w[agent((i + 1 + k) % n, c), i * o + 4 + 2 * n + 2 * k + c] += 1.0
                    w[agent(i, c), i * o + 4 + 2 * n + 2 * k + c] -= 1.0
        return w

    # ------------------------------------------------------------------ views of the state
    @property
    def agent_pos(self) -> torch.Tensor:
        """``[B, N, 2]`` (a view of the state)."""
        return self._agent_pos.view(self.num_envs, self.n_agents, 2)

    @property
    def agent_vel(self) -> torch.Tensor:
        """``[B, N, 2]`` (a view of the state)."""
        return self._vel.view(self.num_envs, self.n_agents, 2)

    @property
    def landmark_pos(self) -> torch.Tensor:
        """``[B, N, 2]`` (a view of the state)."""
        return self._landmark_pos.view(self.num_envs, self.n_agents, 2)

    # ------------------------------------------------------------------ contract
    def _reset_envs(self, mask: torch.Tensor) -> None:
        # Draw for every environment and keep the draws where ``mask``: no host sync, and the
        # stream consumed does not depend on which environments ended.
        n = self.n_agents
        positions = self._state[:, : 4 * n]
        fresh = self._rand(positions.shape[1]) * 2.0 - 1.0
        m = mask.unsqueeze(1)
        positions.copy_(torch.where(m, fresh, positions))
        self._vel.masked_fill_(m, 0.0)
        self._diff, self._dist = self._distances()

    def _distances(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Differences ``[B, 2(P+N)]`` (see ``_diff_map``) and their lengths ``[B, P+N]``: the
        agent pairs' distances (at least 1e-12), then each agent's distance to its landmark."""
        diff = torch.mm(self._state[:, : 4 * self.n_agents], self._diff_map)
        m = diff.shape[1] // 2
        dx, dy = diff[:, :m], diff[:, m:]
        dist = (dx * dx).addcmul_(dy, dy).sqrt_()
        dist[:, : self._n_pairs].clamp_min_(1e-12)
        return diff, dist

    def _step(self, actions: torch.Tensor):
        b, n, n_pairs = self.num_envs, self.n_agents, self._n_pairs
        # MPE's soft contact k log(1 + exp(-(d - d_min) / k)) is softplus with beta = 1 / k; pair p
        # pushes its first agent with 100 (penetration_p / d_p) (p_i - p_j) and its second with
        # the opposite force. Damping, the sums over pairs and dt / m fuse into one addmm.
        d_pair = self._dist[:, :n_pairs]
        coef = F.softplus(self._dist_min - d_pair, beta=1.0 / CONTACT_MARGIN).div_(d_pair)
        pair_force = (self._diff.view(b, 2, n_pairs + n)[:, :, :n_pairs] * coef.unsqueeze(1)).view(b, 2 * n_pairs)
        if not self._semi_implicit:
            self._agent_pos.add_(self._vel, alpha=DT)
        self._vel.addmm_(pair_force, self._force_map, beta=1.0 - DAMPING, alpha=CONTACT_FORCE * DT / MASS)
        self._vel.add_(actions.view(b, 2 * n), alpha=SENSITIVITY * DT / MASS)
        if self._semi_implicit:
            self._agent_pos.add_(self._vel, alpha=DT)

        self._diff, self._dist = self._distances()
        d_pair, to_landmark = self._dist[:, :n_pairs], self._dist[:, n_pairs:]
        collisions = (d_pair.index_select(1, self._pairs_of_agent).view(b, n, n - 1) < self._dist_min).any(dim=-1)
        covered = to_landmark < self._cover_radius
        shared = to_landmark.mul(-self._w_dist).add_(covered, alpha=self._r_cover).sum(dim=-1, keepdim=True)
        reward = torch.add(shared, collisions, alpha=self._r_coll)
        terminated = torch.zeros(b, dtype=torch.bool, device=self.device)
        return reward, terminated, {"collisions": collisions, "covered": covered}

    def _observe(self) -> torch.Tensor:
        return torch.mm(self._state, self._obs_map).view(self.num_envs, self.n_agents, self.obs_dim)

    def _state_tensors(self) -> dict[str, torch.Tensor]:
        return {"agent_pos": self.agent_pos, "agent_vel": self.agent_vel, "landmark_pos": self.landmark_pos}

    def _load_state_tensors(self, state: dict[str, torch.Tensor]) -> None:
        targets = self._state_tensors()
        unknown = sorted(set(state) - set(targets))
        if unknown:
            raise ValueError(f"unknown state key(s) {unknown} for CN; allowed: {sorted(set(targets) | {'t', 'generator'})}")
        for key, value in state.items():
            target = targets[key]
            if tuple(value.shape) != tuple(target.shape):
                raise ValueError(f"state[{key!r}] must have shape {list(target.shape)}, got {list(value.shape)}")
            target.copy_(value)
        self._diff, self._dist = self._distances()

    def heuristic(self, obs: torch.Tensor) -> torch.Tensor:
        """Steer to the own landmark with velocity damping, pushed away from agents that come close.

        ``obs[B, N, 4N+2] -> actions[B, N, 2]``: ``a = clip(4 r - 0.5 v + 5 push)`` with ``r`` the
        own landmark's relative position, ``v`` the own velocity and ``push`` the sum over other
        agents closer than ``2 size + 0.2`` of the unit vector away from them, weighted linearly
        from 1 (touching centres) to 0 (at that range). Gains tuned on 4096 episodes of
        ``CN-N3-v0``: mean episode return about +35 per agent, uniform random actions about -32.
        """
        n = self.n_agents
        vel, to_own = obs[..., 0:2], obs[..., 4:6]
        others = obs[..., 4 + 2 * n:].unflatten(-1, (n - 1, 2))
        d = torch.linalg.vector_norm(others, dim=-1, keepdim=True).clamp_min(1e-6)
        reach = self._dist_min + 0.2
        push = -(others / d * (1.0 - d / reach).clamp_min(0.0)).sum(dim=-2)
        return (4.0 * to_own - 0.5 * vel + 5.0 * push).clamp(-1.0, 1.0)


register("CN-N3-v0", CooperativeNavigation, "cooperative navigation, 3 agents with own landmarks (paper section 5.1)",
         n_agents=3)
