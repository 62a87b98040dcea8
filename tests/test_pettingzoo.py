"""The PettingZoo view: PettingZoo's own parallel API and seed tests on every registered id."""
from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test, parallel_seed_test

from is_core.envs import make, registered_ids
from is_core.envs.pettingzoo import ParallelView, parallel_env

IDS = registered_ids()


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_api(env_id):
    env = parallel_env(env_id, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the API test reports most problems as warnings
        parallel_api_test(env, num_cycles=3 * make(env_id).episode_length)


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_seed(env_id):
    parallel_seed_test(functools.partial(parallel_env, env_id))


@pytest.mark.parametrize("env_id", IDS)
def test_view_follows_the_batched_env(env_id):
    """An episode through the view is the batched env's episode with B = 1, numpy side."""
    view = parallel_env(env_id, seed=3)
    batched = make(env_id, 1, seed=3)
    obs, infos = view.reset(seed=8)
    obs_b = batched.reset(seed=8)
    assert view.agents == [f"agent_{i}" for i in range(batched.n_agents)]
    assert all(infos[a]["t"] == 0 for a in view.agents)
    g = torch.Generator().manual_seed(0)
    steps = 0
    while view.agents:
        actions = batched.random_actions(g)
        for i, a in enumerate(view.possible_agents):
            np.testing.assert_array_equal(obs[a], obs_b[0, i].numpy())
            assert obs[a].dtype == np.float32 and view.observation_space(a).contains(obs[a])
        obs, rewards, terms, truncs, infos = view.step({a: actions[0, i].numpy() for i, a in enumerate(view.agents)})
        obs_b, reward_b, term_b, trunc_b, info_b = batched.step(actions)
        steps += 1
        assert [rewards[a] for a in view.possible_agents] == reward_b[0].tolist()
        assert all(terms[a] == bool(term_b[0]) and truncs[a] == bool(trunc_b[0]) for a in view.possible_agents)
        obs_b = info_b["final_obs"] if (term_b[0] or trunc_b[0]) else obs_b
    assert steps <= batched.episode_length
    for i, a in enumerate(view.possible_agents):  # the last observation of the episode
        np.testing.assert_array_equal(obs[a], obs_b[0, i].numpy())
    with pytest.raises(ValueError, match="call reset"):
        view.step({})


def test_view_errors():
    with pytest.raises(ValueError, match="num_envs=1"):
        ParallelView(make(IDS[0], 2))
    view = parallel_env(IDS[0])
    view.reset(seed=0)
    with pytest.raises(ValueError, match=r"missing \['agent_1'"):
        view.step({"agent_0": view.action_space("agent_0").sample()})
    actions = {a: view.action_space(a).sample() for a in view.agents}
    with pytest.raises(ValueError, match=r"unknown \['agent_99'\]"):
        view.step({**actions, "agent_99": actions["agent_0"]})
    actions["agent_0"] = np.full_like(actions["agent_0"], np.nan)
    with pytest.raises(ValueError, match="NaN"):
        view.step(actions)
    with pytest.raises(ValueError, match="unknown setting"):
        parallel_env(IDS[0], n_agentz=2)


def test_float64_view():
    view = parallel_env("CN-N3-v0", dtype=torch.float64, seed=1)
    obs, _ = view.reset()
    assert all(o.dtype == np.float64 and view.observation_space(a).contains(o) for a, o in obs.items())
    obs, *_ = view.step({a: view.action_space(a).sample() for a in view.agents})
    assert all(o.dtype == np.float64 for o in obs.values())
