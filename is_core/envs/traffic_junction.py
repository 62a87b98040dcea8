"""Traffic junction (TJ): the paper's continuous version of Sukhbaatar et al. (2016), batched in torch.

``N`` cars drive along fixed routes through a four-way junction and must not overlap
(Kim, Park, Sung, ICLR 2021, section 5.1). The paper gives the rewards, the observation and
the restart rule; the geometry, the overlap distance, the speed scale and ``T`` are not in the
paper and are this project's choices, listed here (and in the book's "Differences from the
paper"):

Geometry (the map is ``[-1, 1]^2``):

* two perpendicular two-lane roads, the horizontal one over ``|y| <= 0.2`` and the vertical one
  over ``|x| <= 0.2`` (``ROAD_HALF_WIDTH``); the junction is their crossing ``[-0.2, 0.2]^2``.
  Right-hand traffic: each lane's centre line is ``0.1`` (``LANE_OFFSET``) right of the road's
  centre line;
* four entries on the map border, numbered counter-clockwise by heading:
  0 west ``(-1, -0.1)`` heading east, 1 south ``(0.1, -1)`` heading north,
  2 east ``(1, 0.1)`` heading west, 3 north ``(-0.1, 1)`` heading south.
  Entry ``e`` is entry 0 rotated by ``e * 90`` degrees;
* three routes from each entry, in the one-hot order 0 left, 1 right, 2 straight. Straight:
  along the lane to the opposite border, length 2. A turn: along the lane to the junction's
  edge (length 0.8), a quarter circle inside the junction, then along the exit lane to the
  border (0.8). The right turn's arc has radius ``0.2 - 0.1 = 0.1`` (length ``0.05 pi``), the
  left turn's ``0.2 + 0.1 = 0.3`` (length ``0.15 pi``); route lengths ``1.6 + 0.05 pi ~ 1.757``
  (right), ``1.6 + 0.15 pi ~ 2.071`` (left), 2 (straight). From entry 0: right exits south at
  ``(-0.1, -1)``, left exits north at ``(0.1, 1)``, straight exits east at ``(1, -0.1)``;
* conflicts (two routes conflict when some of their points are closer than the overlap
  distance; listed for entry 0, west, the others by rotation; default overlap 0.15):
  west straight crosses both perpendicular straights and the left turns from south and east,
  and merges with the south right turn and the north left turn (they leave on its lane);
  west left crosses every straight and left turn of the other entries and merges with the
  east right turn; west right only merges, with the north straight and the east left turn.
  Conflict-free: west straight with east straight, east right, north right; west left with
  south right (closest 0.17) and north right (0.2); west right with everything else (north
  left at 0.17). Cars in the two lanes of one road are ``0.2`` apart and never overlap;
  ``overlap_distance`` must stay below that. Cars from one entry share its lane and can
  run into each other.

Dynamics and rewards:

* state of each car: entry, route, progress ``s`` (arc length along the route), ``tau``
  (steps since it started this trip) and a flag "overlapped during this trip";
* action ``a`` in ``[-1, 1]`` (the contract's range; the paper's action is a distance in
  ``(0, 1)``): the car advances ``(a + 1) / 2 * max_step`` along its route, ``max_step = 0.1``
  by default, so ``-1`` waits and ``+1`` goes full speed (a straight trip takes 20 steps);
* after the move, with positions measured after it (an arriving car sits at its exit point):
  ``R2 = collision_reward = -10`` to every car closer than ``overlap_distance = 0.15`` to
  another car (once per step however many it overlaps), ``R3 = -time_penalty * tau = -0.01 tau``
  to every car (``tau`` counted after the increment: ``-0.01`` in the first step of a trip),
  ``R1 = arrival_reward = +20`` to a car that reaches the end of its route (``s >= length``,
  with a tolerance of ``1e-6`` so that float32 and float64 agree on trips of whole steps)
  when it has not overlapped anyone during the trip, the arrival step included;
* restart: an arrived car restarts in the same step at ``s = 0`` with ``tau = 0`` and a cleared
  flag, at a random entry with a uniform random route. Entries whose start point has a
  non-arriving car closer than ``overlap_distance`` count as occupied; the arriving cars of one
  environment take the free entries in a random order first (distinct entries while there are
  at most four of them), and only when there are not enough free entries an occupied one;
* reset: the ``N`` cars start at ``N`` distinct random entries (``2 <= N <= 4``), uniform
  random routes, ``s = 0``;
* episode: ``T = episode_length = 50`` steps, no terminal state;
* observation of car ``i`` (``2N + 7`` numbers): the ``(x, y)`` of all cars ``0..N-1`` (not
  their routes), then a one-hot of its own entry (4) and of its own route (3).

Waiting pays: mean return per car over one episode (512 environments; measured when the
settings were chosen, checked with margins by ``tests/test_env_traffic_junction.py``):
always full speed -32.6 (N = 3) / -55.8 (N = 4), with about 5 / 7 overlapping steps per car;
uniform random actions -44.8 / -67.5; never moving -12.75; :meth:`TrafficJunction.heuristic`,
which yields at the junction, +26.0 / +17.5 with no overlap.

``info`` extras of :meth:`step` (before any auto-reset): ``overlap[B, N]`` (the car overlapped
another after the move), ``arrived[B, N]`` (it reached its exit this step and restarted) and
``success[B, N]`` (arrived without overlapping during the trip, i.e. got ``R1``).
"""
from __future__ import annotations

import math
import numbers

import torch
import torch.nn.functional as F

from .base import BatchedEnv, register

#: half width of each road; the junction is ``[-ROAD_HALF_WIDTH, ROAD_HALF_WIDTH]^2``
ROAD_HALF_WIDTH = 0.2
#: distance of a lane's centre line from its road's centre line (right-hand traffic)
LANE_OFFSET = 0.1
ENTRIES = ("west", "south", "east", "north")
ROUTES = ("left", "right", "straight")
N_ENTRIES = len(ENTRIES)
N_ROUTES = len(ROUTES)
#: a car has arrived when ``s >= length - _ARRIVAL_TOL``: 20 steps of 0.1 make 2 in float32 too
_ARRIVAL_TOL = 1e-6

# columns of the route table
_P0, _U, _L1, _ARC, _RHO, _C, _PHI0, _SIG, _END, _V2, _LEN = 0, 2, 4, 5, 6, 7, 9, 10, 11, 13, 15


def _check_int(name: str, value, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum or (maximum is not None and value > maximum):
        allowed = f"an integer >= {minimum}" if maximum is None else f"an integer in [{minimum}, {maximum}]"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return int(value)


def _check_float(name: str, value, *, low: float | None = None, high: float | None = None,
                 low_open: bool = True, what: str | None = None) -> float:
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high
    if not ok:
        raise ValueError(f"{name} must be {what or 'a finite number'}, got {value!r}")
    return float(value)


def _rot(theta: float, x: float, y: float) -> list[float]:
    """``(x, y)`` rotated by ``theta``, rounded to 12 decimals (exact multiples of 0.1 stay exact)."""
    c, s = math.cos(theta), math.sin(theta)
    return [round(c * x - s * y, 12) + 0.0, round(s * x + c * y, 12) + 0.0]


def route_table() -> list[list[float]]:
    """Rows ``entry * 3 + route`` of the route geometry, in float64 Python numbers.

    Columns: start point (2), entry heading (2), length of the first straight piece,
    arc length, arc radius, arc centre (2), arc start angle, arc direction (+1
    counter-clockwise, -1 clockwise, 0 none), exit point (2), exit heading (2), route length.
    Built for entry 0 (west, heading east) and rotated; points and directions are rounded to
    12 decimals so that the rotations leave exact border coordinates (``1``, not
    ``1 + 1e-16``).
    """
    w, d = ROAD_HALF_WIDTH, LANE_OFFSET
    canonical = {
        # route: (l1, rho, centre, phi0, sigma, exit point, exit heading)
        "left": (1.0 - w, w + d, (-w, w), -math.pi / 2, 1.0, (d, 1.0), (0.0, 1.0)),
        "right": (1.0 - w, w - d, (-w, -w), math.pi / 2, -1.0, (-d, -1.0), (0.0, -1.0)),
        "straight": (2.0, 1.0, (0.0, 0.0), 0.0, 0.0, (1.0, -d), (1.0, 0.0)),  # no arc (radius 1: no 0 division)
    }

    rows = []
    for e in range(N_ENTRIES):
        th = e * math.pi / 2
        for r in ROUTES:
            l1, rho, c, phi0, sig, q, v2 = canonical[r]
            arc = 0.0 if r == "straight" else rho * math.pi / 2
            length = 2.0 if r == "straight" else l1 + arc + (1.0 - w)
            rows.append([*_rot(th, -1.0, -d), *_rot(th, 1.0, 0.0), l1, arc, rho, *_rot(th, *c),
                         phi0 + th, sig, *_rot(th, *q), *_rot(th, *v2), length])
    return rows


class TrafficJunction(BatchedEnv):
    """``B`` copies of the continuous traffic junction with ``N`` cars.

    Shapes: ``obs[B, N, 2N+7]``, ``actions[B, N, 1]``, ``reward[B, N]``. State (see
    :meth:`get_state`): ``entry[B, N]`` (long, 0..3), ``route[B, N]`` (long, 0 left, 1 right,
    2 straight), ``progress[B, N]`` (float, arc length ``s``), ``tau[B, N]`` (long),
    ``collided[B, N]`` (bool, overlapped during this trip). The module docstring gives the
    geometry, the rules and every choice.

    Settings:
        n_agents: number of cars ``N``, 2 to 4 (one entry each at reset).
        episode_length: steps per episode ``T``.
        max_step: distance advanced with action ``+1``; action ``a`` advances ``(a+1)/2 * max_step``.
        overlap_distance: two cars overlap when their centres are closer than this (below 0.2,
            the distance between the two lanes of a road).
        arrival_reward: R1, paid on arrival when the car did not overlap during the trip.
        collision_reward: R2, added to each overlapping car each step (negative).
        time_penalty: R3 is ``-time_penalty * tau`` each step.
    """

    name = "TJ"
    rows_independent = True  # every draw goes through the generator groups; row-wise exact operations
    action_dim = 1

    def __init__(self, num_envs: int = 1, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
                 seed: int | None = None, *, n_agents: int = 3, episode_length: int = 50, max_step: float = 0.1,
                 overlap_distance: float = 0.15, arrival_reward: float = 20.0, collision_reward: float = -10.0,
                 time_penalty: float = 0.01):
        self.n_agents = _check_int("n_agents", n_agents, 2, N_ENTRIES)
        self.episode_length = _check_int("episode_length", episode_length, 1)
        max_step = _check_float("max_step", max_step, low=0.0, what="a finite number > 0")
        lanes = 2 * LANE_OFFSET
        overlap_distance = _check_float("overlap_distance", overlap_distance, low=0.0, high=lanes,
                                        what=f"a number in (0, {lanes:g}) (below the distance between the two lanes of a road)")
        arrival_reward = _check_float("arrival_reward", arrival_reward)
        collision_reward = _check_float("collision_reward", collision_reward)
        time_penalty = _check_float("time_penalty", time_penalty, low=0.0, low_open=False, what="a finite number >= 0")
        self._settings = dict(n_agents=self.n_agents, episode_length=self.episode_length, max_step=max_step,
                              overlap_distance=overlap_distance, arrival_reward=arrival_reward,
                              collision_reward=collision_reward, time_penalty=time_penalty)
        self._init_common(num_envs, device, dtype, seed)
        n = self.n_agents
        self.obs_dim = 2 * n + N_ENTRIES + N_ROUTES
        self.max_step = max_step
        self.overlap_distance = overlap_distance
        self._r_arrive, self._r_coll, self._tpen = arrival_reward, collision_reward, time_penalty
        self._overlap_sq = overlap_distance * overlap_distance

        kw = dict(device=self.device, dtype=self.dtype)
        #: route geometry ``[12, 16]``, row ``entry * 3 + route`` (see :func:`route_table`)
        self.routes = torch.tensor(route_table(), **kw)
        #: start point of each entry ``[4, 2]``, its heading ``[4, 2]`` and right-hand normal ``[4, 2]``
        self.entry_pos = self.routes[0::N_ROUTES, _P0:_P0 + 2].clone()
        self.entry_dir = self.routes[0::N_ROUTES, _U:_U + 2].clone()
        self.entry_right = torch.stack([self.entry_dir[:, 1], -self.entry_dir[:, 0]], dim=-1)
        self.route_length = self.routes[:N_ROUTES, _LEN].clone()  # [3], the same for every entry
        self._not_self = ~torch.eye(n, dtype=torch.bool, device=self.device)
        self._entry_ids = torch.arange(N_ENTRIES, device=self.device)
        self._route_ids = torch.arange(N_ROUTES, device=self.device)

        b = self.num_envs
        self.entry = torch.zeros(b, n, dtype=torch.long, device=self.device)
        self.route = torch.zeros(b, n, dtype=torch.long, device=self.device)
        self.progress = torch.zeros(b, n, **kw)
        self.tau = torch.zeros(b, n, dtype=torch.long, device=self.device)
        self.collided = torch.zeros(b, n, dtype=torch.bool, device=self.device)
        self._pos: torch.Tensor | None = None  # positions of the current state, cached between step and observe

    def observation_bounds(self) -> tuple[float, float]:
        return -1.0, 1.0

    # ------------------------------------------------------------------ geometry
    def route_positions(self, entry: torch.Tensor, route: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """Points at arc length ``s`` along the routes ``(entry, route)``: ``[...] -> [..., 2]``.

        ``s`` is clipped to ``[0, length]`` (an arrived car sits at its exit point).
        """
        idx = entry * N_ROUTES + route
        return self._route_points(self.routes.index_select(0, idx.reshape(-1)).view(*idx.shape, -1), s)

    @staticmethod
    def _route_points(tab: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        s = torch.minimum(s.clamp(min=0.0), tab[..., _LEN])
        l1, arc = tab[..., _L1], tab[..., _ARC]
        p1 = tab[..., _P0:_P0 + 2] + s.unsqueeze(-1) * tab[..., _U:_U + 2]
        phi = tab[..., _PHI0] + tab[..., _SIG] * (s - l1) / tab[..., _RHO]
        p_arc = tab[..., _C:_C + 2] + tab[..., _RHO].unsqueeze(-1) * torch.stack([phi.cos(), phi.sin()], dim=-1)
        p2 = tab[..., _END:_END + 2] - (tab[..., _LEN] - s).unsqueeze(-1) * tab[..., _V2:_V2 + 2]
        return torch.where((s < l1).unsqueeze(-1), p1, torch.where((s < l1 + arc).unsqueeze(-1), p_arc, p2))

    def positions(self) -> torch.Tensor:
        """Current positions of all cars ``[B, N, 2]`` (a copy)."""
        return self._positions().clone()

    def _positions(self) -> torch.Tensor:
        # Cached from the last step; reset and set_state drop the cache. Change the state only
        # through set_state (writing into ``progress`` & co. directly would leave it stale).
        if self._pos is None:
            self._pos = self.route_positions(self.entry, self.route, self.progress)
        return self._pos

    # ------------------------------------------------------------------ contract
    def _reset_envs(self, mask: torch.Tensor) -> None:
        # Draw for every environment and keep the draws where ``mask``: no host sync.
        n = self.n_agents
        keys = self._rand(N_ENTRIES, dtype=torch.float32)
        entry = keys.argsort(dim=1)[:, :n]  # N distinct entries
        route = self._randint(N_ROUTES, n)
        m = mask.unsqueeze(1)
        self.entry.copy_(torch.where(m, entry, self.entry))
        self.route.copy_(torch.where(m, route, self.route))
        self.progress.masked_fill_(m, 0.0)
        self.tau.masked_fill_(m, 0)
        self.collided.masked_fill_(m, False)
        self._pos = None

    def _step(self, actions: torch.Tensor):
        self.progress.add_((actions[..., 0] + 1.0) * (0.5 * self.max_step))
        idx = (self.entry * N_ROUTES + self.route).view(-1)
        tab = self.routes.index_select(0, idx).view(self.num_envs, self.n_agents, -1)  # [B, N, 16]
        arrived = self.progress >= tab[..., _LEN] - _ARRIVAL_TOL
        pos = self._route_points(tab, self.progress)  # [B, N, 2], arrived cars at their exit
        x, y = pos[..., 0], pos[..., 1]
        dx, dy = x.unsqueeze(2) - x.unsqueeze(1), y.unsqueeze(2) - y.unsqueeze(1)  # [B, N, N]
        overlap = ((dx * dx + dy * dy < self._overlap_sq) & self._not_self).any(dim=-1)
        self.collided |= overlap
        self.tau += 1
        success = arrived & ~self.collided
        reward = (overlap.to(self.dtype) * self._r_coll + success.to(self.dtype) * self._r_arrive
                  - self._tpen * self.tau.to(self.dtype))
        self._restart(arrived, pos)
        terminated = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        return reward, terminated, {"overlap": overlap, "arrived": arrived, "success": success}

    def _restart(self, arrived: torch.Tensor, pos: torch.Tensor) -> None:
        """Restart the ``arrived[B, N]`` cars at free entries (random order), new random routes."""
        b, n = self.num_envs, self.n_agents
        dx = pos[..., 0].unsqueeze(-1) - self.entry_pos[:, 0]  # [B, N, 4]
        dy = pos[..., 1].unsqueeze(-1) - self.entry_pos[:, 1]
        near = dx * dx + dy * dy < self._overlap_sq
        occupied = (near & ~arrived.unsqueeze(-1)).any(dim=1)  # [B, 4]
        keys = self._rand(N_ENTRIES, dtype=torch.float32) + 2.0 * occupied
        order = keys.argsort(dim=1)  # free entries first, each group in random order
        rank = (arrived.long().cumsum(dim=1) - 1).clamp(min=0) % N_ENTRIES  # k-th arriving car of its env
        entry = torch.where(arrived, order.gather(1, rank), self.entry)
        route = self._randint(N_ROUTES, n)
        self.entry.copy_(entry)
        self.route.copy_(torch.where(arrived, route, self.route))
        self.progress.masked_fill_(arrived, 0.0)
        self.tau.masked_fill_(arrived, 0)
        self.collided &= ~arrived
        start = self.entry_pos.index_select(0, entry.view(-1)).view(b, n, 2)
        self._pos = torch.where(arrived.unsqueeze(-1), start, pos)

    def _observe(self) -> torch.Tensor:
        b, n = self.num_envs, self.n_agents
        pos = self._positions().reshape(b, 1, 2 * n).expand(b, n, 2 * n)
        entry = (self.entry.unsqueeze(-1) == self._entry_ids).to(self.dtype)  # one-hot [B, N, 4]
        route = (self.route.unsqueeze(-1) == self._route_ids).to(self.dtype)  # one-hot [B, N, 3]
        return torch.cat([pos, entry, route], dim=-1)

    def _state_tensors(self) -> dict[str, torch.Tensor]:
        return {"entry": self.entry, "route": self.route, "progress": self.progress, "tau": self.tau, "collided": self.collided}

    def _load_state_tensors(self, state: dict[str, torch.Tensor]) -> None:
        targets = self._state_tensors()
        unknown = sorted(set(state) - set(targets))
        if unknown:
            raise ValueError(f"unknown state key(s) {unknown} for TJ; allowed: {sorted(set(targets) | {'t', 'generator'})}")
        for key, value in state.items():
            target = targets[key]
            if tuple(value.shape) != tuple(target.shape):
                raise ValueError(f"state[{key!r}] must have shape {list(target.shape)}, got {list(value.shape)}")
            if key in ("entry", "route"):
                limit = N_ENTRIES if key == "entry" else N_ROUTES
                if bool(((value < 0) | (value >= limit)).any()):
                    raise ValueError(f"state[{key!r}] values must be in [0, {limit - 1}]")
            target.copy_(value)
        self._pos = None

    def heuristic(self, obs: torch.Tensor) -> torch.Tensor:
        """Yield at the junction: one car at a time crosses, the others wait at a stop line.

        ``obs[B, N, 2N+7] -> actions[B, N, 1]``, from the observation only. With ``w_c =
        ROAD_HALF_WIDTH + overlap_distance`` (the junction grown by one overlap distance, so a
        car that has just left it cannot be hit by the next one), the stop line of an entry lies
        ``w_c`` before the centre along the entry's lane (a car waiting there is farther than
        ``overlap_distance`` from every route of the other entries). A car that has not yet
        passed its stop line goes at most up to the line when

        * another car is inside the junction ``max(|x|, |y|) < w_c``, or
        * another car is on the approach of some entry within ``max_step`` of that entry's stop
          line and closer to its line than this car (ties: the lower index goes first).

        Every car keeps ``overlap_distance + 0.01`` behind a car ahead on its own lane. Otherwise
        (and always once past its stop line) it goes full speed. The order is strict, so the
        cars never all wait for each other.
        """
        n = self.n_agents
        eps, lane_tol = 1e-6, 0.02
        wc = ROAD_HALF_WIDTH + self.overlap_distance
        ar = torch.arange(n, device=obs.device)
        q = obs[..., : 2 * n].unflatten(-1, (n, 2))  # [B, N(observer), N(car), 2]
        e = obs[..., 2 * n: 2 * n + N_ENTRIES].argmax(dim=-1)  # own entry [B, N]
        u, rt = self.entry_dir.to(obs.dtype), self.entry_right.to(obs.dtype)
        # Along/lateral coordinates of every car in every entry's lane frame: [B, N, N, 4]
        along = q @ u.T
        lateral = q @ rt.T
        on_lane = (lateral - LANE_OFFSET).abs() < lane_tol
        to_line = -wc - along  # distance to each entry's stop line (>= 0 before it)
        approaching = on_lane & (to_line >= -eps)
        gap = torch.where(approaching, to_line, torch.full_like(to_line, math.inf)).amin(dim=-1)  # [B, N, N]
        mine = F.one_hot(e, N_ENTRIES).to(torch.bool).unsqueeze(2)  # [B, N, 1, 4]
        own_gap = to_line[:, ar, ar].gather(-1, e.unsqueeze(-1)).squeeze(-1)  # own distance to own line [B, N]
        own_along = -wc - own_gap
        before = (own_gap >= -eps).unsqueeze(-1)
        others = self._not_self.unsqueeze(0)
        inside = (q.abs().amax(dim=-1) < wc - eps) & others  # [B, N, N]
        g_i = own_gap.unsqueeze(-1)
        first = (gap < g_i) | ((gap == g_i) & (ar.view(1, 1, n) < ar.view(1, n, 1)))
        ahead_in_queue = (gap <= self.max_step + eps) & first & others
        blocked = before.squeeze(-1) & (inside | ahead_in_queue).any(dim=-1)
        adv = torch.where(blocked, own_gap.clamp(0.0, self.max_step), torch.full_like(own_gap, self.max_step))
        # keep a distance behind cars ahead on the own lane line
        my_along = (along * mine).sum(-1)  # [B, N, N]: every car's coordinate along my heading
        my_lane = (on_lane & mine).any(-1) & others
        ahead = my_lane & (my_along > own_along.unsqueeze(-1) + eps)
        room = torch.where(ahead, my_along - own_along.unsqueeze(-1) - (self.overlap_distance + 0.01),
                           torch.full_like(my_along, math.inf)).amin(dim=-1).clamp(min=0.0)
        adv = torch.minimum(adv, room)
        return (2.0 * adv / self.max_step - 1.0).clamp(-1.0, 1.0).unsqueeze(-1)


register("TJ-N3-v0", TrafficJunction, "traffic junction, 3 cars on fixed left/right/straight routes through a four-way "
         "junction of two two-lane roads, restart on arrival, 50 steps (paper section 5.1, Fig. 3e; geometry is this "
         "project's choice)", n_agents=3)
register("TJ-N4-v0", TrafficJunction, "traffic junction, 4 cars on fixed left/right/straight routes through a four-way "
         "junction of two two-lane roads, restart on arrival, 50 steps (paper section 5.1, Fig. 3f; geometry is this "
         "project's choice)", n_agents=4)
