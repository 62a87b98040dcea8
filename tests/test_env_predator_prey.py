"""Predator-prey (``is_core/envs/predator_prey.py``): parity with the authors' environment and its rules.

The parity tests replay trajectories recorded from the authors' TensorFlow-era environment
(``tests/data/pp/README.md``) and compare every observation, reward, prey flag and bonus.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from is_core.envs import make, spec
from is_core.envs.predator_prey import PredatorPrey

DATA = Path(__file__).parent / "data" / "pp"
FILES = sorted(DATA.glob("*.npz"))
TOL = 1e-9


def _load(path: Path):
    d = np.load(path)
    return d, json.loads(str(d["meta"]))


def _env_from_meta(meta: dict, num_envs: int, dtype=torch.float64, seed: int = 0) -> PredatorPrey:
    return PredatorPrey(num_envs=num_envs, dtype=dtype, seed=seed, n_agents=meta["n_agents"], n_coop=meta["n_coop"],
                        radius=meta["radius"], sensor_range=meta["sensor_range"],
                        episode_length=meta["episode_length"], action_scale=meta["action_scale"],
                        n_prey=meta["n_prey"])


def test_data_files_are_there():
    assert [p.name for p in FILES] == ["pp_n2_full.npz", "pp_n3_full.npz", "pp_n3_partial05.npz", "pp_n4_full.npz"]


# ---------------------------------------------------------------------------------- parity
@pytest.mark.parametrize("groups", [False, True], ids=["one generator", "a generator group per episode"])
@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_parity_with_the_authors_environment(path, groups):
    """All recorded episodes in one batch, float64: every array at every step to 1e-9 (also with one
    generator group per episode, the layout of stacked training seeds)."""
    d, meta = _load(path)
    n_ep, n_steps = d["actions"].shape[:2]
    assert n_ep == meta["episodes"] and n_steps == meta["episode_length"]
    env = _env_from_meta(meta, n_ep, seed=list(range(n_ep)) if groups else 0)
    assert env.prey_radius == pytest.approx(meta["prey_radius"], abs=0)
    env.reset()
    env.set_state({"pred_pos": torch.from_numpy(d["init_pred"])})
    # the authors' reset returns the observation of one zero-action step
    np.testing.assert_allclose(env._observe().numpy(), d["obs"][:, 0], rtol=0, atol=TOL)
    bonus_before = torch.ones(n_ep, dtype=torch.long)
    for t in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(torch.from_numpy(d["actions"][:, t]))
        where = f"{path.stem} step {t}"
        np.testing.assert_allclose(info["final_obs"].numpy(), d["obs"][:, t + 1], rtol=0, atol=TOL, err_msg=where)
        np.testing.assert_allclose(reward.numpy(), d["rewards"][:, t], rtol=0, atol=TOL, err_msg=where)
        np.testing.assert_array_equal(info["prey_alive"].numpy(), d["prey_alive"][:, t], err_msg=where)
        np.testing.assert_array_equal(info["bonus"].numpy(), d["bonus"][:, t], err_msg=where)
        # captured this step, paid at the bonus in force before the step
        np.testing.assert_allclose(reward.numpy(), (bonus_before * info["captured"]).unsqueeze(1).double().expand_as(reward).numpy(),
                                   rtol=0, atol=TOL, err_msg=where)
        bonus_before = info["bonus"]
        assert not bool(terminated.any())
        assert bool(truncated.all()) == (t == n_steps - 1), where
    # after the limit every env restarted: fresh prey, bonus 1, t = 0
    assert bool(env.prey_alive.all()) and bool((env.bonus == 1).all()) and bool((info["t"] == 0).all())


def test_the_data_exercise_the_rules():
    """The recorded episodes contain full-capture rounds, wall clipping and unsensed entities."""
    for path in FILES:
        d, meta = _load(path)
        assert d["bonus"].max() >= 3, path.stem  # at least two full rounds in some episode
        pred = d["obs"][:, 1:, 0, :2]  # agent 0's own position
        assert ((pred == 0.0) | (pred == 1.0)).any(), f"{path.stem}: no wall contact"
    d, _ = _load(DATA / "pp_n3_partial05.npz")
    n = 3
    others = d["obs"][..., : 2 * n].reshape(*d["obs"].shape[:3], n, 2)
    own = np.stack([others[:, :, i, i] for i in range(n)], axis=2)
    assert (np.abs(own).sum(-1) > 0).all(), "the own position is always observed"
    unseen_other = [(np.abs(others[:, :, i, j]).sum(-1) == 0).sum() for i in range(n) for j in range(n) if i != j]
    assert sum(unseen_other) > 100, "the sensing range applies to the other predators too"


def _bare(n_agents=3, n_coop=1, num_envs=1, **kw) -> PredatorPrey:
    env = PredatorPrey(num_envs=num_envs, dtype=torch.float64, seed=0, n_agents=n_agents, n_coop=n_coop, **kw)
    env.reset()
    return env


def _place(env: PredatorPrey, pos, alive=None, bonus=None):
    state = {"pred_pos": torch.tensor(pos, dtype=torch.float64).reshape(env.num_envs, env.n_agents, 2)}
    if alive is not None:
        a = torch.tensor(alive, dtype=torch.bool).reshape(env.num_envs, env.n_prey)
        state["prey_alive"] = a
        state["prey_shown"] = a.clone()
    if bonus is not None:
        state["bonus"] = torch.tensor([bonus] * env.num_envs)
    env.set_state(state)


def _zeros(env):
    return torch.zeros(env.num_envs, env.n_agents, 2, dtype=env.dtype)


def test_lattice_and_sizes():
    env = _bare()
    k = np.arange(9)
    expected = np.stack([0.1 + 0.4 * (k // 3), 0.1 + 0.4 * (k % 3)], -1)
    np.testing.assert_allclose(env.prey_pos.numpy(), expected, atol=1e-15)
    assert env.radius == 0.1 and env.prey_radius == 0.025 and env.episode_length == 50
    env4 = _bare(n_agents=4, n_coop=2)
    assert env4.radius == 0.15 and env4.prey_radius == 0.0375 and env4.episode_length == 100
    assert env.obs_dim == 24 and env4.obs_dim == 26 and env.action_dim == 2


def test_capture_needs_n_coop_predators_touching_and_the_boundary_counts():
    touch = 0.1 + 0.025
    env = _bare(n_agents=4, n_coop=2, radius=0.1)
    # predator 0 exactly at the touch distance of prey 4 (0.5, 0.5), the others far from every prey
    far = [0.3, 0.3]
    _place(env, [[0.5 + touch, 0.5], far, far, far])
    _, reward, _, _, info = env.step(_zeros(env))
    assert int(info["captured"][0]) == 0 and bool(info["prey_alive"][0, 4]), "one predator is not enough with C = 2"
    assert torch.equal(reward, torch.zeros(1, 4, dtype=torch.float64))
    _place(env, [[0.5 + touch, 0.5], [0.5, 0.5 - touch], far, far])
    _, reward, _, _, info = env.step(_zeros(env))
    assert int(info["captured"][0]) == 1 and not bool(info["prey_alive"][0, 4])
    assert torch.equal(reward, torch.ones(1, 4, dtype=torch.float64)), "shared reward R1 = 1 for every predator"
    # just outside the touch distance: no capture, even with all four
    env = _bare(n_agents=4, n_coop=2, radius=0.1)
    out = 0.5 + touch + 1e-9
    _place(env, [[out, 0.5], [out, 0.5], [out, 0.5], [out, 0.5]])
    _, reward, _, _, info = env.step(_zeros(env))
    assert int(info["captured"][0]) == 0 and float(reward.abs().sum()) == 0.0


def test_two_captures_in_one_step_are_both_paid():
    env = _bare(n_agents=2, n_coop=1)
    _place(env, [[0.1, 0.1], [0.9, 0.9]], bonus=3)
    _, reward, _, _, info = env.step(_zeros(env))
    assert int(info["captured"][0]) == 2
    assert torch.equal(reward, torch.full((1, 2), 6.0, dtype=torch.float64)), "R1 x captured = 3 x 2"
    # a removed prey is not captured again
    _, reward, _, _, info = env.step(_zeros(env))
    assert int(info["captured"][0]) == 0 and float(reward.abs().sum()) == 0.0


def test_round_completion_pays_the_old_bonus_then_respawns():
    env = _bare(n_agents=2, n_coop=1)
    alive = [False] * 9
    alive[8] = True  # only prey 8 at (0.9, 0.9) is left
    _place(env, [[0.9, 0.9], [0.3, 0.3]], alive=alive, bonus=4)
    obs, reward, _, _, info = env.step(_zeros(env))
    assert torch.equal(reward, torch.full((1, 2), 4.0, dtype=torch.float64)), "the completing capture is paid at the old R1"
    assert int(info["bonus"][0]) == 5 and bool(info["prey_alive"].all())
    prey = obs[0, 0, 4:].reshape(9, 2)
    # this step's observation still shows the prey as they were before the capture
    assert torch.equal(prey[8], torch.tensor([0.9, 0.9], dtype=torch.float64))
    assert float(prey[:8].abs().sum()) == 0.0
    obs, reward, _, _, info = env.step(_zeros(env))
    # the respawned prey show from the next step; the predator on prey 8 captures it again at R1 = 5
    assert torch.allclose(obs[0, 0, 4:].reshape(9, 2), env.prey_pos)
    assert torch.equal(reward, torch.full((1, 2), 5.0, dtype=torch.float64))
    assert int(info["captured"][0]) == 1 and not bool(info["prey_alive"][0, 8])


def test_a_captured_prey_shows_in_the_capture_step_and_reads_zero_after():
    env = _bare(n_agents=2, n_coop=1)
    _place(env, [[0.5, 0.5], [0.3, 0.3]])
    obs, *_ = env.step(_zeros(env))
    assert torch.equal(obs[0, 1, 4 + 8: 4 + 10], torch.tensor([0.5, 0.5], dtype=torch.float64))
    obs, *_ = env.step(_zeros(env))
    assert torch.equal(obs[0, 1, 4 + 8: 4 + 10], torch.zeros(2, dtype=torch.float64))


def test_sensing_is_strict_and_applies_to_predators():
    env = _bare(n_agents=3, n_coop=1, sensor_range=0.5)
    # predator 0 at (0.5, 1.0): prey 4 (0.5, 0.5) at exactly 0.5 is not sensed, prey 5 (0.5, 0.9) is;
    # predator 1 at (0.5, 0.6) (distance 0.4) is sensed, predator 2 at (1.0, 0.6) (0.64) is not
    _place(env, [[0.5, 1.0], [0.5, 0.6], [1.0, 0.6]])
    obs = env._observe()[0, 0].reshape(12, 2)
    assert torch.equal(obs[0], torch.tensor([0.5, 1.0], dtype=torch.float64))
    assert torch.equal(obs[1], torch.tensor([0.5, 0.6], dtype=torch.float64))
    assert torch.equal(obs[2], torch.zeros(2, dtype=torch.float64))
    assert torch.equal(obs[3 + 4], torch.zeros(2, dtype=torch.float64))
    assert torch.allclose(obs[3 + 5], torch.tensor([0.5, 0.9], dtype=torch.float64))
    assert torch.equal(obs[3 + 0], torch.zeros(2, dtype=torch.float64))
    seen = (obs.abs().sum(-1) > 0).tolist()
    # prey 2 (0.1, 0.9) at 0.41, prey 8 (0.9, 0.9) at 0.41 sensed; prey 1, 7 (y = 0.5) farther than 0.5
    assert seen == [True, True, False] + [False, False, True, False, False, True, False, False, True]


def test_moves_are_scaled_and_clipped_to_the_square():
    env = _bare(n_agents=2, n_coop=1)
    _place(env, [[0.3, 0.3], [0.95, 0.02]])
    act = torch.tensor([[[0.5, -1.0], [1.0, -1.0]]], dtype=torch.float64)
    env.step(act)
    assert torch.allclose(env.pred_pos[0], torch.tensor([[0.4, 0.1], [1.0, 0.0]], dtype=torch.float64), atol=1e-15)


# ---------------------------------------------------------------------------------- reset
def test_reset_start_rules():
    for n, c in ((2, 1), (3, 1), (4, 2)):
        env = PredatorPrey(num_envs=2048, seed=7, n_agents=n, n_coop=c)
        obs = env.reset()
        pos = env.pred_pos
        assert bool(((pos >= 0) & (pos <= 1)).all())
        d = torch.linalg.vector_norm(pos.unsqueeze(2) - env.prey_pos, dim=-1)
        assert float(d.min()) > 1.5 * env.radius, f"N={n}: a start within 1.5 radius of a prey"
        same = (pos == pos[:, :1]).all(dim=-1).all(dim=-1)
        if c == 1:
            assert bool(same.all()), "C = 1: all predators share one start"
        else:
            assert not bool(same.any()), "C >= 2: independent starts"
            # independent: predator 0 and 1 starts are uncorrelated
            x0, x1 = pos[:, 0, 0], pos[:, 1, 0]
            assert abs(float(torch.corrcoef(torch.stack([x0, x1]))[0, 1])) < 0.1
        # the starts fill the allowed region: spread over the square
        assert float(pos[..., 0].std()) > 0.15 and float(pos[..., 1].std()) > 0.15
        assert bool(env.prey_alive.all()) and bool((env.bonus == 1).all()) and bool((env.t == 0).all())
        # the reset observation equals the observation after one zero-action step (the authors'
        # reset), and that step captures nothing
        obs1, reward, _, _, info = env.step(torch.zeros(env.num_envs, n, 2))
        assert torch.equal(obs1, obs) and float(reward.abs().sum()) == 0 and int(info["captured"].sum()) == 0


def test_auto_reset_only_touches_finished_envs():
    env = PredatorPrey(num_envs=4, dtype=torch.float64, seed=3, n_agents=2, n_coop=1, episode_length=5)
    env.reset()
    env.set_state({"t": torch.tensor([0, 4, 0, 4])})
    before = env.get_state()
    obs, _, _, truncated, info = env.step(torch.zeros(4, 2, 2, dtype=torch.float64))
    assert truncated.tolist() == [False, True, False, True]
    assert torch.equal(env.pred_pos[[0, 2]], before["pred_pos"][[0, 2]])
    assert not torch.equal(env.pred_pos[[1, 3]], before["pred_pos"][[1, 3]])
    assert info["t"].tolist() == [1, 0, 1, 0]


# ---------------------------------------------------------------------------------- heuristic
@pytest.mark.parametrize("env_id", ["PP-N2-v0", "PP-N3-v0", "PP-N4-v0", "PP-N3-PO-v0"])
def test_heuristic_captures_far_more_than_random(env_id):
    env = make(env_id, 256, seed=0)
    returns = {}
    for name in ("heuristic", "random"):
        obs = env.reset(seed=1)
        total = torch.zeros(256)
        g = torch.Generator().manual_seed(2)
        for _ in range(env.episode_length):
            act = env.heuristic(obs) if name == "heuristic" else env.random_actions(g)
            obs, reward, *_ = env.step(act)
            total += reward[:, 0]
        returns[name] = float(total.mean())
    assert returns["heuristic"] > 3.0 * returns["random"] + 5.0, returns


def test_heuristic_spreads_from_a_common_start():
    env = PredatorPrey(num_envs=64, seed=0, n_agents=3, n_coop=1)
    obs = env.reset()
    obs, *_ = env.step(env.heuristic(obs))
    pos = env.pred_pos
    # different targets: after one step the three predators are no longer all at one point
    assert bool((torch.linalg.vector_norm(pos[:, 0] - pos[:, 1], dim=-1) > 1e-3).all())


# ---------------------------------------------------------------------------------- contract
def _rollout(env, steps):
    out = [env.reset()]
    obs = out[0]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.heuristic(obs) * 0.7 + 0.3 * env.random_actions())
        out += [obs, reward, truncated, info["prey_alive"], info["bonus"]]
    return out


def _same(a, b):
    return len(a) == len(b) and all(torch.equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("env_id", ["PP-N3-v0", "PP-N4-v0"])
def test_determinism(env_id):
    steps = make(env_id).episode_length + 5
    a = _rollout(make(env_id, 8, seed=4), steps)
    b = _rollout(make(env_id, 8, seed=4), steps)
    c = _rollout(make(env_id, 8, seed=5), steps)
    assert _same(a, b) and not _same(a, c)


@pytest.mark.parametrize("env_id", ["PP-N3-PO-v0", "PP-N4-v0"])
def test_state_round_trip_continues_exactly(env_id):
    env = make(env_id, 8, dtype=torch.float64, seed=9)
    obs = env.reset()
    for _ in range(env.episode_length - 3):
        obs, *_ = env.step(env.heuristic(obs) * 0.5 + 0.5 * env.random_actions())
    state = env.get_state()
    assert set(state) == {"pred_pos", "prey_alive", "prey_shown", "bonus", "t", "generator"}

    def go(e, o):
        out = []
        for _ in range(8):  # crosses the time limit: the reset uses the generator
            o, r, _, tr, info = e.step(e.heuristic(o) * 0.5 + 0.5 * e.random_actions())
            out += [o, r, tr, info["final_obs"], info["bonus"]]
        return out

    later = go(env, obs)
    fresh = make(env_id, 8, dtype=torch.float64, seed=123)
    fresh.reset()
    fresh.set_state(state)
    assert _same(go(fresh, obs), later)


def test_float32_and_float64_agree():
    e32 = make("PP-N3-v0", 16, dtype=torch.float32, seed=2)
    e64 = make("PP-N3-v0", 16, dtype=torch.float64, seed=2)
    o32, o64 = e32.reset(), e64.reset()
    assert o32.dtype == torch.float32 and o64.dtype == torch.float64
    e32.set_state(e64.get_state())  # the random streams differ by dtype: start from one state
    o32 = e32._observe()
    assert o32.dtype == torch.float32 and torch.allclose(o32.double(), o64, atol=1e-6)
    for _ in range(5):
        a = e64.heuristic(o64)
        o32, r32, *_ = e32.step(a.float())
        o64, r64, *_ = e64.step(a)
        assert r32.dtype == torch.float32
        assert torch.allclose(o32.double(), o64, atol=1e-5) and torch.equal(r32.double(), r64)


# ---------------------------------------------------------------------------------- settings
def test_registered_ids():
    expect = {
        "PP-N2-v0": dict(n_agents=2, n_coop=1, radius=0.1, sensor_range=5.0, episode_length=50),
        "PP-N3-v0": dict(n_agents=3, n_coop=1, radius=0.1, sensor_range=5.0, episode_length=50),
        "PP-N4-v0": dict(n_agents=4, n_coop=2, radius=0.15, sensor_range=5.0, episode_length=100),
        "PP-N3-PO-v0": dict(n_agents=3, n_coop=1, radius=0.1, sensor_range=0.5, episode_length=50),
    }
    for env_id, settings in expect.items():
        env = make(env_id)
        assert isinstance(env, PredatorPrey) and len(spec(env_id).description) > 40
        got = env.settings()
        assert {k: got[k] for k in settings} == settings, env_id
        assert got["action_scale"] == 0.2 and got["n_prey"] == 9
        assert json.loads(json.dumps(got)) == got
        # the settings rebuild the same environment
        assert PredatorPrey(**got).settings() == got


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_agents=1, n_coop=1), "n_agents"),
    (dict(n_agents=2.5, n_coop=1), "n_agents"),
    (dict(n_agents=3, n_coop=4), "n_coop"),
    (dict(n_agents=3, n_coop=0), "n_coop"),
    (dict(n_agents=3, n_coop=1, radius=0.0), "radius"),
    (dict(n_agents=3, n_coop=1, radius=-0.1), "radius"),
    (dict(n_agents=3, n_coop=1, radius=0.19), "radius"),  # no start can be 1.5 radius from every prey
    (dict(n_agents=3, n_coop=1, sensor_range=-1.0), "sensor_range"),
    (dict(n_agents=3, n_coop=1, sensor_range=float("nan")), "sensor_range"),
    (dict(n_agents=3, n_coop=1, episode_length=0), "episode_length"),
    (dict(n_agents=3, n_coop=1, action_scale=0.0), "action_scale"),
    (dict(n_agents=3, n_coop=1, n_prey=8), "n_prey"),
    (dict(n_agents=3, n_coop=1, n_prey=1), "n_prey"),
])
def test_bad_settings(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PredatorPrey(**kwargs)


def test_bad_state():
    env = _bare()
    with pytest.raises(ValueError, match="pred_pos"):
        env.set_state({"pred_pos": torch.zeros(2, 3, 2)})
    with pytest.raises(ValueError, match="unknown state key"):
        env.set_state({"predators": torch.zeros(1, 3, 2)})


def test_largest_possible_radius_still_resets():
    env = PredatorPrey(num_envs=64, seed=0, n_agents=4, n_coop=2, radius=0.18)
    env.reset()
    d = torch.linalg.vector_norm(env.pred_pos.unsqueeze(2) - env.prey_pos, dim=-1)
    assert float(d.min()) > 1.5 * 0.18


def test_other_lattice_sizes():
    env = PredatorPrey(num_envs=3, seed=0, n_agents=2, n_coop=1, n_prey=16)
    obs = env.reset()
    assert obs.shape == (3, 2, 2 * (2 + 16)) and env.prey_pos.shape == (16, 2)
    assert torch.allclose(env.prey_pos[5], torch.full((2,), 0.1 + 0.8 / 3), atol=1e-7)
    env.step(env.heuristic(obs))
