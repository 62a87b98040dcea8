"""Traffic junction (``is_core/envs/traffic_junction.py``): geometry, rewards, restarts, heuristic."""
from __future__ import annotations

import json
import math

import pytest
import torch

from is_core.envs import make, spec
from is_core.envs.traffic_junction import LANE_OFFSET, ROUTES, TrafficJunction

LEFT, RIGHT, STRAIGHT = 0, 1, 2
W, S, E, N = 0, 1, 2, 3
D = LANE_OFFSET
# (entry) -> start point, and (entry, route) -> exit point, written out by hand
STARTS = {W: (-1.0, -D), S: (D, -1.0), E: (1.0, D), N: (-D, 1.0)}
EXITS = {
    (W, LEFT): (D, 1.0), (W, RIGHT): (-D, -1.0), (W, STRAIGHT): (1.0, -D),
    (S, LEFT): (-1.0, D), (S, RIGHT): (1.0, -D), (S, STRAIGHT): (D, 1.0),
    (E, LEFT): (-D, -1.0), (E, RIGHT): (D, 1.0), (E, STRAIGHT): (-1.0, D),
    (N, LEFT): (1.0, -D), (N, RIGHT): (-1.0, D), (N, STRAIGHT): (-D, -1.0),
}
LENGTHS = {LEFT: 1.6 + 0.15 * math.pi, RIGHT: 1.6 + 0.05 * math.pi, STRAIGHT: 2.0}
# routes of the other entries that conflict with each route from the west (entry offset, route)
CONFLICTS_FROM_WEST = {
    STRAIGHT: {(1, LEFT), (1, RIGHT), (1, STRAIGHT), (2, LEFT), (3, LEFT), (3, STRAIGHT)},
    LEFT: {(1, LEFT), (1, STRAIGHT), (2, LEFT), (2, RIGHT), (2, STRAIGHT), (3, LEFT), (3, STRAIGHT)},
    RIGHT: {(2, LEFT), (3, STRAIGHT)},
}


def _env(n=3, num_envs=1, **kw) -> TrafficJunction:
    env = TrafficJunction(num_envs=num_envs, dtype=torch.float64, seed=0, n_agents=n, **kw)
    env.reset()
    return env


def _set(env, entry, route, progress, tau=None, collided=None):
    b, n = env.num_envs, env.n_agents
    state = {
        "entry": torch.tensor(entry).reshape(b, n),
        "route": torch.tensor(route).reshape(b, n),
        "progress": torch.tensor(progress, dtype=torch.float64).reshape(b, n),
        "tau": torch.tensor(tau if tau is not None else [0] * (b * n)).reshape(b, n),
        "collided": torch.tensor(collided if collided is not None else [False] * (b * n)).reshape(b, n),
    }
    env.set_state(state)


def _act(env, values):
    return torch.tensor(values, dtype=env.dtype).reshape(env.num_envs, env.n_agents, 1)


def _path(env, e, r, samples=4001):
    s = torch.linspace(0.0, LENGTHS[r], samples, dtype=torch.float64)
    return env.route_positions(torch.full((samples,), e), torch.full((samples,), r), s)


# ---------------------------------------------------------------------------------- geometry
def test_routes_start_at_their_entry_and_end_at_the_right_exit():
    env = _env()
    assert [env.route_length[r].item() for r in range(3)] == pytest.approx([LENGTHS[r] for r in range(3)], abs=1e-12)
    assert ROUTES == ("left", "right", "straight")
    for (e, r), end in EXITS.items():
        p = _path(env, e, r)
        assert p[0].tolist() == pytest.approx(list(STARTS[e]), abs=1e-12), (e, r)
        assert p[-1].tolist() == pytest.approx(list(end), abs=1e-12), (e, r)
        # beyond the end the car stays at the exit
        beyond = env.route_positions(torch.tensor([e]), torch.tensor([r]), torch.tensor([LENGTHS[r] + 0.3], dtype=torch.float64))
        assert beyond[0].tolist() == pytest.approx(list(end), abs=1e-12)
        # arc-length parametrisation: consecutive samples are ds apart (continuous, unit speed)
        step = torch.linalg.vector_norm(p[1:] - p[:-1], dim=-1)
        ds = LENGTHS[r] / (p.shape[0] - 1)
        assert float((step - ds).abs().max()) < 1e-6, (e, r)
        # inside the map and on the roads
        assert float(p.abs().max()) <= 1.0
        assert bool(((p[:, 0].abs() <= 0.2 + 1e-12) | (p[:, 1].abs() <= 0.2 + 1e-12)).all())
        # the turn is made inside the junction: outside it the car is on a lane centre line
        outside = (p.abs().amax(dim=-1) > 0.2 + 1e-9)
        lane = torch.minimum(p[:, 0].abs(), p[:, 1].abs())
        assert float((lane[outside] - D).abs().max()) < 1e-12, (e, r)


def test_right_hand_traffic_and_lane_directions():
    env = _env()
    # halfway to the junction every car is on the right half of its road
    for e, (hx, hy) in enumerate([(1, 0), (0, 1), (-1, 0), (0, -1)]):
        p0 = env.route_positions(torch.tensor([e]), torch.tensor([STRAIGHT]), torch.tensor([0.0], dtype=torch.float64))[0]
        p1 = env.route_positions(torch.tensor([e]), torch.tensor([STRAIGHT]), torch.tensor([0.4], dtype=torch.float64))[0]
        heading = (p1 - p0) / 0.4
        assert heading.tolist() == pytest.approx([hx, hy], abs=1e-12)
        right = torch.tensor([heading[1], -heading[0]], dtype=torch.float64)
        assert float(p1 @ right) == pytest.approx(D, abs=1e-12)


def test_conflicts_are_as_designed():
    env = _env()
    od = env.overlap_distance
    paths = {(e, r): _path(env, e, r, 1501) for e in range(4) for r in range(3)}

    def closest(a, b):
        return float(torch.cdist(paths[a], paths[b]).min())

    for e in range(4):  # every entry, by rotation of the west table
        for r in range(3):
            for k in (1, 2, 3):
                for r2 in range(3):
                    d = closest((e, r), ((e + k) % 4, r2))
                    expected = (k, r2) in CONFLICTS_FROM_WEST[r]
                    assert (d < od) == expected, f"entry {e} route {ROUTES[r]} vs entry {(e + k) % 4} {ROUTES[r2]}: {d:.3f}"
    # the two lanes of a road never overlap
    assert closest((W, STRAIGHT), (E, STRAIGHT)) == pytest.approx(2 * D, abs=1e-9)
    assert closest((S, STRAIGHT), (N, STRAIGHT)) == pytest.approx(2 * D, abs=1e-9)


# ---------------------------------------------------------------------------------- dynamics
def test_action_maps_to_advance():
    env = _env(n=3)
    _set(env, [W, S, E], [STRAIGHT] * 3, [0.0, 0.0, 0.0])
    env.step(_act(env, [-1.0, 0.0, 1.0]))
    assert env.progress[0].tolist() == pytest.approx([0.0, 0.05, 0.1], abs=1e-15)
    env.step(_act(env, [7.0, -3.0, 0.5]))  # clipped to [-1, 1]
    assert env.progress[0].tolist() == pytest.approx([0.1, 0.05, 0.175], abs=1e-15)


def test_time_penalty_counts_steps_since_start():
    env = _env(n=2)
    _set(env, [W, E], [STRAIGHT, STRAIGHT], [0.0, 0.0], tau=[4, 0])
    _, reward, _, _, info = env.step(_act(env, [1.0, 1.0]))
    assert reward[0].tolist() == pytest.approx([-0.05, -0.01], abs=1e-12)
    assert env.tau[0].tolist() == [5, 1]
    assert not bool(info["overlap"].any())


def test_overlap_gives_minus_ten_to_each_overlapping_car():
    env = _env(n=3)
    # W straight and S straight both 1.0 along: (0, -0.1) and (0.1, 0) are 0.141 apart;
    # N straight car far away at its entry
    _set(env, [W, S, N], [STRAIGHT, STRAIGHT, STRAIGHT], [0.95, 0.95, 0.0])
    _, reward, _, _, info = env.step(_act(env, [0.0, 0.0, -1.0]))
    assert info["overlap"][0].tolist() == [True, True, False]
    assert reward[0].tolist() == pytest.approx([-10.01, -10.01, -0.01], abs=1e-12)
    assert env.collided[0].tolist() == [True, True, False]
    # exactly at the overlap distance is not an overlap (strict <): same lane, 0.125 apart
    # (binary-exact numbers)
    env = _env(n=2, overlap_distance=0.125)
    _set(env, [W, W], [STRAIGHT, STRAIGHT], [0.5, 0.375])
    _, reward, _, _, info = env.step(_act(env, [-1.0, -1.0]))
    assert not bool(info["overlap"].any()) and reward[0].tolist() == pytest.approx([-0.01, -0.01], abs=1e-12)


def test_arrival_reward_only_without_collision_and_restart():
    env = _env(n=3)
    # car 0 arrives clean, car 1 arrives after an earlier overlap, car 2 waits at the east entry
    _set(env, [W, S, E], [STRAIGHT, LEFT, LEFT], [1.95, LENGTHS[LEFT] - 0.01, 0.0], tau=[19, 17, 3],
         collided=[False, True, False])
    obs, reward, _, _, info = env.step(_act(env, [1.0, 1.0, -1.0]))
    assert info["arrived"][0].tolist() == [True, True, False]
    assert info["success"][0].tolist() == [True, False, False]
    assert reward[0].tolist() == pytest.approx([20.0 - 0.2, -0.18, -0.04], abs=1e-12)
    # restart: s = 0, tau = 0, cleared flag, at an entry start, not on the occupied east entry
    assert env.progress[0, :2].tolist() == [0.0, 0.0] and env.tau[0].tolist() == [0, 0, 4]
    assert env.collided[0].tolist() == [False, False, False]
    new = env.entry[0, :2].tolist()
    assert E not in new and len(set(new)) == 2
    pos = env.positions()[0]
    for i in range(2):
        assert pos[i].tolist() == pytest.approx(list(STARTS[new[i]]), abs=1e-12)
    # the observation already shows the restarted cars
    assert obs[0, 0, :6].tolist() == pytest.approx(pos.reshape(-1).tolist(), abs=1e-12)


def test_arrival_in_an_overlap_pays_no_success():
    env = _env(n=2)
    # two cars from the west in one lane, 0.1 apart, the first arrives this step
    _set(env, [W, W], [STRAIGHT, STRAIGHT], [1.95, 1.85])
    _, reward, _, _, info = env.step(_act(env, [1.0, 1.0]))
    assert info["arrived"][0].tolist() == [True, False] and info["overlap"][0].tolist() == [True, True]
    assert reward[0].tolist() == pytest.approx([-10.01, -10.01], abs=1e-12)


def test_restart_avoids_occupied_entries():
    b = 256
    env = TrafficJunction(num_envs=b, dtype=torch.float64, seed=1, n_agents=4)
    env.reset()
    # three cars wait at entries W, S, E; car 3 arrives: it must restart at N
    _set(env, [[W, S, E, E]] * b, [[0, 1, 2, STRAIGHT]] * b, [[0.0, 0.0, 0.0, 1.95]] * b)
    _, _, _, _, info = env.step(_act(env, [[-1.0, -1.0, -1.0, 1.0]] * b))
    assert bool(info["arrived"][:, 3].all())
    assert bool((env.entry[:, 3] == N).all())
    # two cars arrive together, two entries occupied: they take the two free ones
    _set(env, [[W, S, E, N]] * b, [[0, 0, 2, 2]] * b, [[0.0, 0.0, 1.95, 1.95]] * b)
    env.step(_act(env, [[-1.0, -1.0, 1.0, 1.0]] * b))
    new = env.entry[:, 2:]
    assert bool(((new == E) | (new == N)).all()) and bool((new[:, 0] != new[:, 1]).all())
    # both orders occur (random assignment)
    assert 0 < int((new[:, 0] == E).sum()) < b
    assert bool((env.route >= 0).all() & (env.route < 3).all())


def test_reset_gives_distinct_entries():
    env = TrafficJunction(num_envs=512, seed=3, n_agents=4)
    obs = env.reset()
    assert bool((env.entry.sort(dim=1).values == torch.arange(4)).all())
    assert bool((env.progress == 0).all() & (env.tau == 0).all() & ~env.collided.any())
    env3 = TrafficJunction(num_envs=512, seed=3, n_agents=3)
    env3.reset()
    ent = env3.entry.sort(dim=1).values
    assert bool((ent[:, 1:] > ent[:, :-1]).all())
    counts = torch.bincount(env3.route.reshape(-1), minlength=3).float() / env3.route.numel()
    assert float((counts - 1 / 3).abs().max()) < 0.05
    assert obs.shape == (512, 4, 15)


def test_observation_layout():
    env = _env(n=4, num_envs=2)
    _set(env, [[W, S, E, N], [N, E, S, W]], [[0, 1, 2, 0], [2, 2, 1, 1]], [[0.3, 1.0, 1.9, 0.0], [0.1, 0.2, 0.3, 1.2]])
    obs = env.step(_act(env, [[-1.0] * 4] * 2))[0]
    assert obs.shape == (2, 4, 2 * 4 + 7)
    pos = env.positions()
    for b in range(2):
        for i in range(4):
            assert torch.equal(obs[b, i, :8], pos[b].reshape(-1))
            assert torch.equal(obs[b, i, 8:12], torch.nn.functional.one_hot(env.entry[b, i], 4).double())
            assert torch.equal(obs[b, i, 12:15], torch.nn.functional.one_hot(env.route[b, i], 3).double())
    assert obs[0, 0, 8:15].tolist() == [1, 0, 0, 0, 1, 0, 0]
    assert obs[1, 3, 8:15].tolist() == [1, 0, 0, 0, 0, 1, 0]
    assert env.observation_bounds() == (-1.0, 1.0)


# ---------------------------------------------------------------------------------- heuristic
def _evaluate(env_id, policy, b=256, seed=1):
    env = make(env_id, b, seed=0)
    obs = env.reset(seed=seed)
    total = torch.zeros(b, env.n_agents)
    overlaps = torch.zeros(())
    g = torch.Generator().manual_seed(seed)
    for _ in range(env.episode_length):
        if policy == "full":
            act = torch.ones(b, env.n_agents, 1)
        elif policy == "random":
            act = env.random_actions(g)
        else:
            act = env.heuristic(obs)
        obs, reward, _, _, info = env.step(act)
        total += reward
        overlaps += info["overlap"].float().sum()
    return float(total.mean()), float(overlaps) / (b * env.n_agents)


@pytest.mark.parametrize("env_id", ["TJ-N3-v0", "TJ-N4-v0"])
def test_waiting_pays_heuristic_beats_full_speed_and_random(env_id):
    heur, heur_ov = _evaluate(env_id, "heuristic")
    full, full_ov = _evaluate(env_id, "full")
    rand, _ = _evaluate(env_id, "random")
    assert full_ov > 2.0, f"full speed should overlap often, got {full_ov:.2f} steps per car"
    assert heur_ov < 0.05 * full_ov, (heur_ov, full_ov)
    assert heur > full + 30.0 and heur > rand + 30.0, dict(heuristic=heur, full=full, random=rand)
    assert heur > 10.0 and heur > -12.75 + 20.0  # standing still: -0.01 (1 + ... + 50) = -12.75


def test_heuristic_waits_at_the_stop_line():
    env = _env(n=2)
    # W straight car near its stop line, S straight car inside the junction: W waits at the line
    wc = 0.2 + env.overlap_distance
    _set(env, [W, S], [STRAIGHT, STRAIGHT], [1.0 - wc - 0.05, 0.95])
    act = env.heuristic(env._observe())
    assert act[0, 1, 0].item() == 1.0, "the car in the junction goes on at full speed"
    assert act[0, 0, 0].item() == pytest.approx(2 * 0.05 / env.max_step - 1.0, abs=1e-9), "advance to the line"
    env.step(act)
    assert float(env.progress[0, 0]) == pytest.approx(1.0 - wc, abs=1e-12)
    act = env.heuristic(env._observe())
    assert act[0, 0, 0].item() == pytest.approx(-1.0, abs=1e-9), "wait at the line"
    # a free junction: full speed
    _set(env, [W, S], [STRAIGHT, STRAIGHT], [1.0 - wc - 0.05, 0.0])
    assert env.heuristic(env._observe())[0].tolist() == [[1.0], [1.0]]
    # both at their lines: the lower index goes first, the other waits
    _set(env, [W, S], [LEFT, RIGHT], [1.0 - wc, 1.0 - wc])
    assert env.heuristic(env._observe())[0].tolist() == [[1.0], [-1.0]]
    # a car behind another in the same lane keeps its distance
    _set(env, [W, W], [STRAIGHT, STRAIGHT], [0.4, 0.2])
    act = env.heuristic(env._observe())
    assert act[0, 0, 0].item() == 1.0
    assert (act[0, 1, 0].item() + 1) / 2 * env.max_step == pytest.approx(0.2 - env.overlap_distance - 0.01, abs=1e-9)


# ---------------------------------------------------------------------------------- contract
def _rollout(env, steps):
    obs = env.reset()
    out = [obs]
    for _ in range(steps):
        act = torch.where(env.random_actions() > 0.0, env.heuristic(obs), env.random_actions())
        obs, reward, _, truncated, info = env.step(act)
        out += [obs, reward, truncated, info["arrived"], info["overlap"]]
    return out


def _same(a, b):
    return len(a) == len(b) and all(torch.equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("env_id", ["TJ-N3-v0", "TJ-N4-v0"])
def test_determinism(env_id):
    steps = make(env_id).episode_length + 5
    a = _rollout(make(env_id, 8, seed=4), steps)
    b = _rollout(make(env_id, 8, seed=4), steps)
    c = _rollout(make(env_id, 8, seed=5), steps)
    assert _same(a, b) and not _same(a, c)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_state_round_trip_continues_exactly(dtype):
    env = make("TJ-N4-v0", 8, dtype=dtype, seed=9)
    obs = env.reset()
    for _ in range(env.episode_length - 4):
        obs, *_ = env.step(env.random_actions())
    state = env.get_state()
    assert set(state) == {"entry", "route", "progress", "tau", "collided", "t", "generator"}

    def go(e, o):
        out = []
        for _ in range(10):  # crosses arrivals and the time limit
            o, r, _, tr, info = e.step(e.random_actions())
            out += [o, r, tr, info["final_obs"], info["arrived"]]
        return out

    later = go(env, obs)
    fresh = make("TJ-N4-v0", 8, dtype=dtype, seed=123)
    fresh.reset()
    fresh.set_state(state)
    assert _same(go(fresh, obs), later)
    assert later[1].dtype == dtype


def test_float32_and_float64_agree():
    e32 = make("TJ-N3-v0", 32, dtype=torch.float32, seed=2)
    e64 = make("TJ-N3-v0", 32, dtype=torch.float64, seed=2)
    e32.reset(), e64.reset()
    e32.set_state(e64.get_state())
    o32, o64 = e32._observe(), e64._observe()
    for _ in range(30):
        a = e64.heuristic(o64)
        o32, r32, *_ = e32.step(a.float())
        o64, r64, *_ = e64.step(a)
        assert o32.dtype == r32.dtype == torch.float32
        assert torch.allclose(o32.double(), o64, atol=1e-5) and torch.allclose(r32.double(), r64, atol=1e-4)


# ---------------------------------------------------------------------------------- settings
def test_registered_ids():
    for env_id, n in (("TJ-N3-v0", 3), ("TJ-N4-v0", 4)):
        env = make(env_id)
        assert isinstance(env, TrafficJunction) and len(spec(env_id).description) > 40
        got = env.settings()
        assert got == dict(n_agents=n, episode_length=50, max_step=0.1, overlap_distance=0.15, arrival_reward=20.0,
                           collision_reward=-10.0, time_penalty=0.01)
        assert json.loads(json.dumps(got)) == got and TrafficJunction(**got).settings() == got
        assert env.obs_dim == 2 * n + 7 and env.action_dim == 1


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_agents=1), "n_agents"),
    (dict(n_agents=5), "n_agents"),
    (dict(n_agents=3.0), "n_agents"),
    (dict(episode_length=0), "episode_length"),
    (dict(max_step=0.0), "max_step"),
    (dict(max_step=float("inf")), "max_step"),
    (dict(overlap_distance=0.0), "overlap_distance"),
    (dict(overlap_distance=0.2), "overlap_distance"),
    (dict(time_penalty=-0.01), "time_penalty"),
    (dict(arrival_reward=float("nan")), "arrival_reward"),
    (dict(collision_reward="x"), "collision_reward"),
])
def test_bad_settings(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TrafficJunction(**kwargs)


def test_bad_state():
    env = _env()
    with pytest.raises(ValueError, match="entry"):
        env.set_state({"entry": torch.full((1, 3), 4)})
    with pytest.raises(ValueError, match="progress"):
        env.set_state({"progress": torch.zeros(2, 3)})
    with pytest.raises(ValueError, match="unknown state key"):
        env.set_state({"speed": torch.zeros(1, 3)})
