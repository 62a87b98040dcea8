"""Cooperative navigation: physics parity with mpe2's simple_spread, reward, observation, settings."""
from __future__ import annotations

import json
import math
import types

import numpy as np
import pytest
import torch

from is_core.envs import make
from is_core.envs.cooperative_navigation import CooperativeNavigation

N = 3
T = 25


# ---------------------------------------------------------------------------------- parity
def _original_mpe_integrate_state(self, p_force):
    """``World.integrate_state`` of the original MPE (openai/multiagent-particle-envs, the paper's):
    velocity first, then position with the new velocity. mpe2 moves the position first."""
    for i, entity in enumerate(self.entities):
        if not entity.movable:
            continue
        entity.state.p_vel = entity.state.p_vel * (1 - self.damping)
        if p_force[i] is not None:
            entity.state.p_vel += (p_force[i] / entity.mass) * self.dt
        entity.state.p_pos += entity.state.p_vel * self.dt


def _starts(rng: np.random.Generator, episodes: int):
    """Agent positions, velocities and landmark positions ``[E, N, 2]``; odd episodes start with
    the agents piled up (so they overlap and push each other), some with nonzero velocities."""
    agent_pos = rng.uniform(-1, 1, (episodes, N, 2))
    centre = rng.uniform(-0.5, 0.5, (episodes, 1, 2))
    piled = centre + rng.uniform(-0.15, 0.15, (episodes, N, 2))
    agent_pos[1::2] = piled[1::2]
    agent_vel = np.zeros((episodes, N, 2))
    agent_vel[2::4] = rng.uniform(-1, 1, (len(agent_vel[2::4]), N, 2))
    landmark_pos = rng.uniform(-1, 1, (episodes, N, 2))
    return agent_pos, agent_vel, landmark_pos


def _to_mpe2_action(a: np.ndarray) -> np.ndarray:
    """Our 2-D force direction as mpe2's continuous ``[noop, left, right, down, up]``;
    mpe2 sets ``u = (right - left, up - down)``."""
    ax, ay = float(a[0]), float(a[1])
    return np.array([0.0, max(-ax, 0.0), max(ax, 0.0), max(-ay, 0.0), max(ay, 0.0)], dtype=np.float32)


@pytest.mark.parametrize("integrator", ["explicit", "semi_implicit"])
def test_physics_matches_mpe2_simple_spread(integrator):
    """Full episodes from the same states with the same continuous actions: positions and
    velocities agree to 1e-5 at every step. ``explicit`` is mpe2 as shipped; ``semi_implicit``
    is mpe2 with the original MPE's integrator swapped in."""
    simple_spread_v3 = pytest.importorskip("mpe2.simple_spread_v3")
    episodes = 8
    rng = np.random.default_rng(2021)
    agent_pos, agent_vel, landmark_pos = _starts(rng, episodes)
    # float32 actions so mpe2's float32 Box accepts them as they are; ours gets the same values in float64.
    actions = rng.uniform(-1, 1, (episodes, T, N, 2)).astype(np.float32)
    actions[:, :, 1] *= 1.5  # out of range for agent 1: both sides clip to [-1, 1]

    env = make("CN-N3-v0", episodes, dtype=torch.float64, seed=0, integrator=integrator)
    size = env.settings()["agent_size"]
    env.reset()
    env.set_state({"agent_pos": torch.from_numpy(agent_pos), "agent_vel": torch.from_numpy(agent_vel),
                   "landmark_pos": torch.from_numpy(landmark_pos)})
    ours_pos = np.zeros((episodes, T, N, 2))
    ours_vel = np.zeros((episodes, T, N, 2))
    ours_collide = np.zeros((episodes, T, N), dtype=bool)
    for t in range(T):
        _, _, _, truncated, info = env.step(torch.from_numpy(actions[:, t].astype(np.float64)))
        last = info["final_obs"]  # equals obs until the time limit, the episode's last observation there
        ours_vel[:, t], ours_pos[:, t] = last[..., 0:2].numpy(), last[..., 2:4].numpy()
        ours_collide[:, t] = info["collisions"].numpy()
    assert bool(truncated.all())

    ref = simple_spread_v3.parallel_env(N=N, continuous_actions=True, max_cycles=T)
    world = ref.unwrapped.world
    if integrator == "semi_implicit":
        world.integrate_state = types.MethodType(_original_mpe_integrate_state, world)
    collisions_seen = 0
    for e in range(episodes):
        ref.reset(seed=e)
        for i, agent in enumerate(world.agents):
            agent.size = size
            agent.state.p_pos = agent_pos[e, i].copy()
            agent.state.p_vel = agent_vel[e, i].copy()
        for i, landmark in enumerate(world.landmarks):
            landmark.state.p_pos = landmark_pos[e, i].copy()
        for t in range(T):
            ref.step({f"agent_{i}": _to_mpe2_action(np.clip(actions[e, t, i], -1, 1)) for i in range(N)})
            pos = np.stack([a.state.p_pos for a in world.agents])
            vel = np.stack([a.state.p_vel for a in world.agents])
            np.testing.assert_allclose(ours_pos[e, t], pos, rtol=0, atol=1e-5, err_msg=f"positions, episode {e} step {t}")
            np.testing.assert_allclose(ours_vel[e, t], vel, rtol=0, atol=1e-5, err_msg=f"velocities, episode {e} step {t}")
            scenario = ref.unwrapped.scenario
            collide = [any(scenario.is_collision(a, b) for b in world.agents if b is not a) for a in world.agents]
            np.testing.assert_array_equal(ours_collide[e, t], collide, err_msg=f"collisions, episode {e} step {t}")
            collisions_seen += sum(collide)
        assert not ref.agents  # mpe2's episode ended after T steps too
    assert collisions_seen >= 10, f"the parity run must exercise the contact force; only {collisions_seen} collisions"


def test_collision_force_is_mpe2_softplus_and_landmarks_do_not_collide():
    """One step from rest with zero actions, agents overlapping a landmark and each other:
    the velocity change is exactly the hand-computed contact force (no landmark force)."""
    env = make("CN-N3-v0", 1, dtype=torch.float64, integrator="explicit")
    env.reset()
    p = torch.tensor([[[0.0, 0.0], [0.3, 0.0], [2.0, 2.0]]], dtype=torch.float64)
    env.set_state({"agent_pos": p, "agent_vel": torch.zeros(1, 3, 2, dtype=torch.float64),
                   "landmark_pos": p.clone()})  # landmarks exactly under the agents
    env.step(torch.zeros(1, 3, 2, dtype=torch.float64))
    vel = env.get_state()["agent_vel"][0]
    k, d, d_min = 1e-3, 0.3, 0.5
    push = 100.0 * k * math.log1p(math.exp(-(d - d_min) / k)) * 0.1  # force * dt / mass
    expected = torch.tensor([[-push, 0.0], [push, 0.0], [0.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(vel, expected, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------- reward, observation
def test_reward_by_hand():
    # explicit integrator from rest: the first step does not move the agents, so the reward is
    # that of the positions set here
    env = make("CN-N3-v0", 2, dtype=torch.float64, integrator="explicit")
    env.reset()
    agent_pos = torch.tensor([[[0.0, 0.0], [0.4, 0.0], [-0.9, 0.9]],
                              [[0.5, 0.5], [-0.5, -0.5], [0.9, -0.9]]], dtype=torch.float64)
    landmark_pos = torch.tensor([[[0.1, 0.0], [0.4, 0.3], [0.9, 0.9]],
                                 [[0.5, 0.5], [-0.5, -0.5], [0.9, -0.9]]], dtype=torch.float64)
    env.set_state({"agent_pos": agent_pos, "agent_vel": torch.zeros(2, 3, 2, dtype=torch.float64),
                   "landmark_pos": landmark_pos})
    _, reward, terminated, _, info = env.step(torch.zeros(2, 3, 2, dtype=torch.float64))
    pos = env.get_state()["agent_pos"]
    torch.testing.assert_close(pos, agent_pos, rtol=0, atol=0)
    dist = (pos - landmark_pos).norm(dim=-1)
    covered = dist < 0.25
    pair = (pos.unsqueeze(2) - pos.unsqueeze(1)).norm(dim=-1) + torch.eye(3, dtype=torch.float64) * 10
    collided = (pair < 0.5).any(-1)
    expected = (-dist.sum(-1, keepdim=True) / 3 + covered.sum(-1, keepdim=True)) - 5.0 * collided
    torch.testing.assert_close(reward, expected)
    assert collided[0].tolist() == [True, True, False] and not collided[1].any()
    assert covered[0].tolist() == [True, False, False] and covered[1].all()
    assert torch.equal(info["collisions"], collided) and torch.equal(info["covered"], covered)
    assert not terminated.any()
    # env 1 sits on its landmarks without collisions: reward = N' x R2 = 3 for every agent
    torch.testing.assert_close(reward[1], torch.full((3,), 3.0, dtype=torch.float64))


def test_observation_layout():
    env = make("CN-N3-v0", 1, dtype=torch.float64)
    env.reset()
    agent_pos = torch.tensor([[[0.1, 0.2], [0.3, -0.4], [-0.5, 0.6]]], dtype=torch.float64)
    agent_vel = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]], dtype=torch.float64)
    landmark_pos = torch.tensor([[[0.7, 0.8], [-0.9, 0.1], [0.2, -0.3]]], dtype=torch.float64)
    env.set_state({"agent_pos": agent_pos, "agent_vel": agent_vel, "landmark_pos": landmark_pos})
    obs = env._observe()[0]
    assert obs.shape == (3, 14)
    for i in range(3):
        p = agent_pos[0, i]
        expected = [agent_vel[0, i], p]
        expected += [landmark_pos[0, (i + k) % 3] - p for k in range(3)]  # own landmark first
        expected += [agent_pos[0, (i + 1 + k) % 3] - p for k in range(2)]
        torch.testing.assert_close(obs[i], torch.cat(expected))


@pytest.mark.parametrize("n", [2, 5])
def test_other_agent_counts(n):
    env = make("CN-N3-v0", 64, n_agents=n, seed=3)
    obs = env.reset()
    assert obs.shape == (64, n, 4 * n + 2)
    ret_h = torch.zeros(64, n)
    for _ in range(env.episode_length):
        obs, r, _, _, info = env.step(env.heuristic(obs))
        ret_h += r
        assert info["collisions"].shape == (64, n) and info["covered"].shape == (64, n)
    assert ret_h.mean() > -5.0  # the heuristic reaches its landmarks for any N


def test_starts_uniform_at_rest_and_landmarks_fixed():
    env = make("CN-N3-v0", 4096, seed=9)
    env.reset()
    start = env.get_state()
    for key in ("agent_pos", "landmark_pos"):
        x = start[key]
        assert x.min() >= -1 and x.max() <= 1
        torch.testing.assert_close(x.mean(dim=(0, 1)), torch.zeros(2), atol=0.02, rtol=0)
        torch.testing.assert_close(x.std(dim=(0, 1)), torch.full((2,), 1 / math.sqrt(3)), atol=0.02, rtol=0)
    assert torch.count_nonzero(start["agent_vel"]) == 0
    obs = env._observe()
    for _ in range(env.episode_length - 1):
        obs, *_ = env.step(env.heuristic(obs))
        assert torch.equal(env.get_state()["landmark_pos"], start["landmark_pos"])
    env.step(env.heuristic(obs))  # the time limit: new landmarks
    assert not torch.equal(env.get_state()["landmark_pos"], start["landmark_pos"])


def test_partial_reset_leaves_other_envs_alone():
    env = make("CN-N3-v0", 3, dtype=torch.float64, seed=5)
    env.reset()
    state = env.get_state()
    state["t"] = torch.tensor([env.episode_length - 1, 0, 3])
    env.set_state(state)
    twin = make("CN-N3-v0", 3, dtype=torch.float64, seed=5)
    twin.reset()
    twin.set_state({**state, "t": torch.zeros(3, dtype=torch.long)})  # no env at its limit
    actions = torch.rand(3, 3, 2, dtype=torch.float64) * 2 - 1
    obs, _, _, truncated, info = env.step(actions)
    obs_twin, *_ = twin.step(actions)
    assert truncated.tolist() == [True, False, False] and info["t"].tolist() == [0, 1, 4]
    torch.testing.assert_close(obs[1:], obs_twin[1:], rtol=0, atol=0)
    torch.testing.assert_close(info["final_obs"][0], obs_twin[0], rtol=0, atol=0)
    assert torch.count_nonzero(obs[0, :, 0:2]) == 0  # the restarted env is at rest
    assert not torch.equal(obs[0], obs_twin[0])


# ---------------------------------------------------------------------------------- settings
def test_settings_json_and_round_trip():
    env = make("CN-N3-v0", 2)
    settings = env.settings()
    assert json.loads(json.dumps(settings)) == settings
    assert settings == dict(n_agents=3, agent_size=0.25, cover_radius=0.25, episode_length=25,
                            distance_weight=1 / 3, cover_reward=1.0, collision_reward=-5.0, integrator="semi_implicit")
    assert make("CN-N3-v0", 2, **settings).settings() == settings
    assert make("CN-N3-v0", 1, agent_size=0.3).settings()["cover_radius"] == 0.3  # follows the size
    assert sorted(CooperativeNavigation.setting_names()) == sorted(settings)


@pytest.mark.parametrize("setting,value,match", [
    ("n_agents", 1, r"n_agents must be an integer >= 2"),
    ("n_agents", 2.0, r"n_agents must be an integer"),
    ("n_agents", True, r"n_agents must be an integer"),
    ("agent_size", -0.1, r"agent_size must be a finite number > 0"),
    ("agent_size", 0.0, r"agent_size must be a finite number > 0"),
    ("agent_size", float("nan"), r"agent_size must be a finite number > 0"),
    ("cover_radius", -1.0, r"cover_radius must be a finite number > 0"),
    ("episode_length", 0, r"episode_length must be an integer >= 1"),
    ("distance_weight", -1.0, r"distance_weight must be a finite number >= 0"),
    ("cover_reward", float("inf"), r"cover_reward must be a finite number"),
    ("collision_reward", "a lot", r"collision_reward must be a finite number"),
    ("integrator", "rk4", r"integrator must be one of \['semi_implicit', 'explicit'\]"),
])
def test_bad_settings(setting, value, match):
    with pytest.raises(ValueError, match=match):
        make("CN-N3-v0", 1, **{setting: value})


def test_bad_state_keys_and_shapes():
    env = make("CN-N3-v0", 2)
    env.reset()
    with pytest.raises(ValueError, match="unknown state key"):
        env.set_state({"agent_position": torch.zeros(2, 3, 2)})
    with pytest.raises(ValueError, match=r"state\['agent_pos'\] must have shape \[2, 3, 2\]"):
        env.set_state({"agent_pos": torch.zeros(3, 3, 2)})
