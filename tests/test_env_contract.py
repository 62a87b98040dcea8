"""The batched-environment contract (``is_core/envs/base.py``), checked on every registered id."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from is_core.envs import make, registered_ids, spec

IDS = [i for i in registered_ids() if spec(i).cls.__module__.startswith("is_core.")]  # the package's own tasks (not the tests' Reach-v0)
B = 6


def _random_rollout(env, steps: int, seed: int = 123):
    """Observations, rewards and dones of ``steps`` steps of uniform random actions from a
    generator of its own (so the environment's stream is used by the environment only)."""
    g = torch.Generator(device=env.device).manual_seed(seed)
    out = [env.reset()]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.random_actions(g))
        out += [obs, reward, terminated, truncated, info["final_obs"], info["t"]]
    return out


def _equal(a, b) -> bool:
    return len(a) == len(b) and all(torch.equal(x, y) for x, y in zip(a, b))


@pytest.fixture(params=IDS)
def env_id(request):
    return request.param


def test_registry_has_every_environment():
    assert {spec(i).cls.name for i in IDS} >= {"CN"}
    for i in IDS:
        assert i.startswith(spec(i).cls.name + "-"), f"id {i!r} should start with its class name"


def test_shapes_and_dtypes(env_id):
    env = make(env_id, B, seed=0)
    n, o, a = env.n_agents, env.obs_dim, env.action_dim
    obs = env.reset()
    assert obs.shape == (B, n, o) and obs.dtype == torch.float32
    out = env.step(env.random_actions())
    assert len(out) == 5
    obs, reward, terminated, truncated, info = out
    assert obs.shape == (B, n, o) and obs.dtype == torch.float32
    assert reward.shape == (B, n) and reward.dtype == torch.float32
    assert terminated.shape == (B,) and terminated.dtype == torch.bool
    assert truncated.shape == (B,) and truncated.dtype == torch.bool
    assert info["final_obs"].shape == (B, n, o) and info["final_obs"].dtype == torch.float32
    assert info["t"].shape == (B,) and info["t"].dtype == torch.long
    assert env.random_actions().shape == (B, n, a)
    assert env.heuristic(obs).shape == (B, n, a)
    for x in (obs, reward):
        assert bool(torch.isfinite(x).all())


def test_auto_reset_at_the_time_limit(env_id):
    """At the limit: truncated, ``t`` back to 0, ``final_obs`` = the observation the finished
    episode would have shown (checked on a twin whose limit is one step later)."""
    env = make(env_id, B, seed=1)
    twin = make(env_id, B, seed=1)
    twin.episode_length = env.episode_length + 1  # the twin does not end at the limit
    g = torch.Generator().manual_seed(7)
    obs, obs_twin = env.reset(), twin.reset()
    t_expected = torch.zeros(B, dtype=torch.long)
    for step in range(env.episode_length):
        actions = env.random_actions(g)
        obs, reward, terminated, truncated, info = env.step(actions)
        obs_twin, reward_twin, terminated_twin, truncated_twin, _ = twin.step(actions)
        done = terminated | truncated
        t_expected = torch.where(done, 0, t_expected + 1)
        assert torch.equal(info["t"], t_expected), f"step {step}"
        assert not bool((terminated & truncated).any()), "an episode is either terminated or truncated"
        assert torch.equal(info["final_obs"][~done], obs[~done]), "final_obs must equal obs where nothing ended"
        assert torch.equal(reward, reward_twin) and torch.equal(terminated, terminated_twin)
        if step < env.episode_length - 1:
            assert not bool(truncated.any())
            assert torch.equal(obs, obs_twin)
    # last step: every environment not terminated on this step is truncated
    assert torch.equal(truncated, ~terminated)
    assert not bool(truncated_twin.any())
    assert bool(truncated.any()), "some episode should reach the time limit"
    assert torch.equal(info["final_obs"][truncated], obs_twin[truncated])
    assert not torch.equal(obs[truncated], obs_twin[truncated]), "a new episode should start after the limit"
    assert torch.equal(info["t"], torch.zeros(B, dtype=torch.long))


def test_determinism(env_id):
    steps = make(env_id, 1).episode_length + 3  # across an auto-reset
    first = _random_rollout(make(env_id, B, seed=11), steps)
    again = _random_rollout(make(env_id, B, seed=11), steps)
    other = _random_rollout(make(env_id, B, seed=12), steps)
    assert _equal(first, again), "same seed must give the same trajectory"
    assert not _equal(first, other), "a different seed must give a different trajectory"
    # reset(seed) reseeds: what was built with which seed, or stepped before, no longer matters
    env = make(env_id, B, seed=99)
    _random_rollout(env, 3)
    assert torch.equal(env.reset(seed=11), make(env_id, B, seed=5).reset(seed=11))


def test_state_round_trip(env_id):
    env = make(env_id, B, seed=3)
    env.reset()
    g = torch.Generator().manual_seed(5)
    for _ in range(env.episode_length - 2):
        env.step(env.random_actions(g))
    state = env.get_state()
    g_state = g.get_state()
    later = _continue(env, g, 5)  # crosses the time limit: the generator is used by the reset
    env.set_state(state)
    g.set_state(g_state)
    assert _equal(_continue(env, g, 5), later)
    # into a fresh env
    fresh = make(env_id, B, seed=1234)
    fresh.reset()
    fresh.set_state(state)
    g.set_state(g_state)
    assert _equal(_continue(fresh, g, 5), later)
    # get_state returns copies, set_state copies in
    for target in (env, fresh):
        before = list(_flat(target.get_state()))
        _scribble(target.get_state())
        assert _equal(list(_flat(target.get_state())), before), "get_state must return copies"
    state = env.get_state()
    fresh.set_state(state)
    before = list(_flat(fresh.get_state()))
    _scribble(state)
    assert _equal(list(_flat(fresh.get_state())), before), "set_state must copy the tensors in"


def _continue(env, g, steps):
    out = []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.random_actions(g))
        out += [obs, reward, terminated, truncated, info["final_obs"], info["t"]]
    return out


def _scribble(state):
    for key, value in state.items():
        if key == "generator":
            continue
        if value.dtype == torch.bool:
            value.logical_not_()
        else:
            value.add_(1)


def _flat(state):
    for key in sorted(state):
        yield state[key]


def test_float64(env_id):
    env = make(env_id, B, dtype=torch.float64, seed=0)
    obs = env.reset()
    assert obs.dtype == torch.float64
    for _ in range(3):
        obs, reward, _, _, info = env.step(env.heuristic(obs))
        assert obs.dtype == reward.dtype == info["final_obs"].dtype == torch.float64
    assert env.random_actions().dtype == torch.float64
    assert env.observation_space().dtype == np.float64 and env.action_space().dtype == np.float64
    # float32 actions are accepted and converted
    env.step(env.random_actions().float())


def test_spaces_contain_observations(env_id):
    env = make(env_id, B, seed=2)
    obs = env.reset()
    spaces = [env.observation_space(i) for i in range(env.n_agents)]
    action_space = env.action_space(0)
    assert action_space.shape == (env.action_dim,)
    assert np.all(action_space.low == -1.0) and np.all(action_space.high == 1.0)
    for step in range(env.episode_length + 2):
        arr = obs.numpy()
        for b in range(B):
            for i, space in enumerate(spaces):
                assert space.contains(arr[b, i]), f"step {step}, env {b}, agent {i}: {arr[b, i]} not in {space}"
        actions = env.heuristic(obs) if step % 2 else env.random_actions()
        assert all(action_space.contains(a) for a in actions.reshape(-1, env.action_dim).numpy())
        obs, *_ = env.step(actions)


def _episode_returns(env, policy) -> torch.Tensor:
    """Return of each environment's first episode, averaged over agents: ``[B]``."""
    obs = env.reset(seed=2021)
    total = torch.zeros(env.num_envs, dtype=torch.float64)
    running = torch.ones(env.num_envs, dtype=torch.bool)
    for _ in range(env.episode_length):
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += torch.where(running, reward.double().mean(-1), 0.0)
        running &= ~(terminated | truncated)
        if not bool(running.any()):
            break
    assert not bool(running.any())
    return total


def test_heuristic_beats_random(env_id):
    n_envs = 512
    env = make(env_id, n_envs, seed=0)
    heuristic = _episode_returns(env, env.heuristic)
    g = torch.Generator().manual_seed(1)
    random = _episode_returns(env, lambda obs: env.random_actions(g))
    diff = heuristic.mean() - random.mean()
    stderr = math.sqrt(heuristic.var() / n_envs + random.var() / n_envs)
    scale = float(heuristic.abs().mean() + random.abs().mean()) / 2
    assert diff > 5 * stderr, f"heuristic {heuristic.mean():.3f} vs random {random.mean():.3f} (s.e. {stderr:.3f})"
    assert diff > 0.2 * scale, f"heuristic {heuristic.mean():.3f} vs random {random.mean():.3f}: margin too small"


# ---------------------------------------------------------------------------------- bad input
def test_bad_actions(env_id):
    env = make(env_id, B, seed=0)
    env.reset()
    n, a = env.n_agents, env.action_dim
    good = torch.zeros(B, n, a)
    with pytest.raises(ValueError, match=r"shape \[B, N, A\] = \[%d, %d, %d\]" % (B, n, a)):
        env.step(torch.zeros(B, n, a + 1))
    with pytest.raises(ValueError, match=r"shape"):
        env.step(torch.zeros(B + 1, n, a))
    with pytest.raises(ValueError, match=r"floating-point.*got torch.int64"):
        env.step(torch.zeros(B, n, a, dtype=torch.long))
    with pytest.raises(ValueError, match=r"torch.Tensor"):
        env.step(np.zeros((B, n, a), dtype=np.float32))
    other = "meta" if not torch.cuda.is_available() else "cuda"
    with pytest.raises(ValueError, match=rf"on {other}.*environment is on cpu"):
        env.step(torch.zeros(B, n, a, device=other))
    for bad in (float("nan"), float("inf"), -float("inf")):
        x = good.clone()
        x[1, 0, 0] = bad
        with pytest.raises(ValueError, match=r"NaN or infinite.*allowed: finite values"):
            env.step(x)
    env.step(good)  # still usable after the errors


def test_out_of_range_actions_are_clipped(env_id):
    for big, edge in ((5.0, 1.0), (-5.0, -1.0)):
        e1, e2 = make(env_id, B, seed=4), make(env_id, B, seed=4)
        e1.reset(), e2.reset()
        g = torch.Generator().manual_seed(0)
        for _ in range(4):
            base = e1.random_actions(g)
            mask = torch.rand(base.shape, generator=g) < 0.5
            r1 = e1.step(torch.where(mask, big, base))
            r2 = e2.step(torch.where(mask, edge, base))
            for x, y in zip(r1[:4], r2[:4]):
                assert torch.equal(x, y)


def test_unknown_id_and_setting(env_id):
    with pytest.raises(ValueError, match=r"unknown environment id 'NOPE-v0'; registered ids: .*" + env_id):
        make("NOPE-v0")
    allowed = spec(env_id).cls.setting_names()
    with pytest.raises(ValueError, match=r"unknown setting\(s\) \['n_agentz'\].*allowed: .*" + allowed[0]):
        make(env_id, 1, n_agentz=3)


# Settings that no environment of that kind can have, by class name. Each key must be a real
# setting of the class (so a rename shows up here instead of passing as "unknown setting").
IMPOSSIBLE = {
    "CN": [dict(n_agents=1), dict(agent_size=-0.1)],
    "PP": [dict(n_agents=1), dict(n_agents=2, n_coop=3), dict(sensor_range=-1.0)],
    "TJ": [dict(n_agents=1)],
}


def test_impossible_settings(env_id):
    cls = spec(env_id).cls
    cases = IMPOSSIBLE.get(cls.name, [dict(n_agents=1)])
    for case in cases:
        missing = set(case) - set(cls.setting_names())
        assert not missing, f"{cls.name} has no setting {sorted(missing)}; its settings are {cls.setting_names()}"
        named = [k for k in case if k != "n_agents" or len(case) == 1]
        with pytest.raises(ValueError, match="|".join(named)):
            make(env_id, 1, **case)


def test_bad_common_arguments(env_id):
    with pytest.raises(ValueError, match="num_envs"):
        make(env_id, 0)
    with pytest.raises(ValueError, match="dtype"):
        make(env_id, 1, dtype=torch.float16)


def test_settings_are_json_friendly(env_id):
    import json

    env = make(env_id, 1)
    settings = env.settings()
    assert json.loads(json.dumps(settings)) == settings
    assert set(settings) <= set(env.setting_names())


# ------------------------------------------------------------------ generator groups
def _same(a: torch.Tensor, b: torch.Tensor, exact: bool) -> bool:
    return torch.equal(a, b) if exact else torch.allclose(a, b, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("per_group", [1, 3])
def test_generator_groups_follow_separate_copies_exactly(env_id, per_group):
    """``seed=[s_1..s_G]``: block g of the batch is the trajectory of a separate copy of
    ``per_group`` environments seeded s_g (through auto-resets, with the env's own random actions):
    bitwise where the task declares ``rows_independent``, else to float32 rounding."""
    seeds = [4, 0, 9]
    exact = spec(env_id).cls.rows_independent
    grouped = make(env_id, len(seeds) * per_group, seed=seeds)
    alone = [make(env_id, per_group, seed=s) for s in seeds]
    assert grouped.group_size == per_group and len(grouped.generators) == len(seeds)
    obs = grouped.reset()
    assert torch.equal(obs, torch.cat([e.reset() for e in alone]))
    for t in range(2 * grouped.episode_length + 2):
        act = grouped.random_actions()  # each block from its own generator
        assert torch.equal(act, torch.cat([e.random_actions() for e in alone]))
        out = grouped.step(act)
        outs = [e.step(a) for e, a in zip(alone, act.split(per_group))]
        for k in range(4):
            assert _same(out[k], torch.cat([o[k] for o in outs]), exact), (t, k)
        assert _same(out[4]["final_obs"], torch.cat([o[4]["final_obs"] for o in outs]), exact)
        if t == grouped.episode_length // 2:
            states = grouped.group_states()
            for st, e in zip(states, alone):
                ref = e.get_state()
                assert set(st) == set(ref)
                assert all(_same(st[k], ref[k], exact or k in ("generator", "t")) for k in ref)
    # reseeding on reset: one seed per group; the group states restore the whole batch
    obs = grouped.reset(seed=seeds[::-1])
    assert torch.equal(obs, torch.cat([make(env_id, per_group, seed=s).reset() for s in seeds[::-1]]))  # draws only
    saved = grouped.group_states()
    a = grouped.random_actions()
    first = grouped.step(a)[0]
    grouped.load_group_states(saved)
    assert torch.equal(grouped.step(a)[0], first)


def test_generator_groups_refuse_bad_seeds():
    with pytest.raises(ValueError, match="multiple of the number of seeds"):
        make(IDS[0], 5, seed=[0, 1])
    with pytest.raises(ValueError, match="one per generator group"):
        make(IDS[0], 4, seed=[0, 1.5])
    env = make(IDS[0], 4, seed=[0, 1])
    with pytest.raises(ValueError, match="give 2 seed"):
        env.reset(seed=3)
    with pytest.raises(ValueError, match="expected 2 group state"):
        env.load_group_states(env.group_states()[:1])


def test_which_tasks_step_as_one_batch():
    """CN's soft contact is a softplus, whose vectorised and scalar kernels round differently on
    this project's CPUs (8134 of 100,000 float32 values differed between one call and calls on 3
    at a time, when this was written): the same inputs give other results at another batch size,
    so CN is not rows_independent. The difference is rounding only."""
    x = torch.randn(10_000, generator=torch.Generator().manual_seed(0)) * 0.05
    whole = torch.nn.functional.softplus(x, beta=100.0)
    parts = torch.cat([torch.nn.functional.softplus(p, beta=100.0) for p in x.split(3)])
    assert torch.allclose(whole, parts, rtol=1e-6, atol=1e-9)
    assert not spec("CN-N3-v0").cls.rows_independent
    assert all(spec(i).cls.rows_independent for i in IDS if spec(i).cls.name in ("PP", "TJ"))
    from is_core.envs.base import BatchedEnv

    assert not BatchedEnv.rows_independent  # opt-in: a task of one's own keeps one environment per seed
