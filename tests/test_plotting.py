"""The book's drawing and table helpers (``is_core.plotting``) on the real environments."""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from is_core import envs, plotting  # noqa: E402

ONE_PER_FAMILY = ("PP-N3-v0", "PP-N3-PO-v0", "CN-N3-v0", "TJ-N4-v0")


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.mark.parametrize("env_id", ONE_PER_FAMILY)
def test_draw_env_draws_every_agent(env_id):
    env = envs.make(env_id, 3, seed=1)
    env.reset(seed=1)
    before = {k: v.clone() for k, v in env.get_state().items() if torch.is_tensor(v)}
    fig, ax = plt.subplots()
    assert plotting.draw_env(env, ax, index=2, title=env_id) is ax
    assert ax.get_title() == env_id
    assert len(ax.patches) >= env.n_agents, "one patch per agent at least"
    colours = {matplotlib.colors.to_hex(p.get_facecolor()) for p in ax.patches}
    for i in range(env.n_agents):
        assert plotting.agent_colour(i) in colours or env_id.startswith("CN"), f"agent {i} is not drawn"
    after = env.get_state()
    for k, v in before.items():
        assert torch.equal(v, after[k]), f"drawing changed the state {k!r}"


def test_draw_env_draws_the_positions_of_the_state():
    env = envs.make("PP-N2-v0", 1, seed=0)
    env.reset(seed=0)
    state = env.get_state()
    state["pred_pos"] = torch.tensor([[[0.3, 0.7], [0.8, 0.2]]])
    env.set_state(state)
    fig, ax = plt.subplots()
    plotting.draw_env(env, ax)
    centres = sorted(tuple(round(c, 6) for c in p.center) for p in ax.patches if hasattr(p, "center") and p.get_radius() == env.radius)
    assert centres == [(0.3, 0.7), (0.8, 0.2)]
    prey_squares = [p for p in ax.patches if p.get_width() == 2 * env.prey_radius]
    assert len(prey_squares) == 9


def test_draw_env_refuses_what_it_cannot_draw():
    env = envs.make("PP-N2-v0", 2, seed=0)
    fig, ax = plt.subplots()
    with pytest.raises(ValueError, match=r"index must be an integer in \[0, 2\)"):
        plotting.draw_env(env, ax, index=2)
    with pytest.raises(ValueError, match=r"trail must have shape \[T, N=2, 2\]"):
        plotting.draw_env(env, ax, trail=torch.zeros(5, 3, 2))

    class Other:
        name, num_envs = "XX", 1

    with pytest.raises(ValueError, match=r"no drawing for environment 'XX'; allowed: PP, CN, TJ"):
        plotting.draw_env(Other(), ax)


def test_rollout_positions_and_layout_figure():
    made = {i: envs.make(i, 2, seed=0) for i in ("PP-N4-v0", "CN-N3-v0", "TJ-N3-v0")}
    trails = {i: plotting.rollout_positions(e, plotting.heuristic_policy, 4, seed=0) for i, e in made.items()}
    for i, e in made.items():
        assert trails[i].shape == (5, 2, e.n_agents, 2)
        assert torch.equal(trails[i][-1], plotting.agent_positions(e)), "the env is left at the end of the path"
    fig = plotting.draw_layouts(made, ncols=2, trails=trails)
    axes = fig.get_axes()
    assert len(axes) == 4 and [a.get_title() for a in axes[:3]] == list(made)
    assert not axes[3].axison, "the spare panel is hidden"
    with pytest.raises(ValueError, match="shorter than an episode"):
        plotting.rollout_positions(made["CN-N3-v0"], plotting.random_policy, 25)


def test_episode_returns_is_the_per_agent_mean_summed_over_the_episode():
    env = envs.make("CN-N3-v0", 4, seed=5)
    got = plotting.episode_returns(env, plotting.heuristic_policy, episodes=2, seed=5)
    assert got.shape == (4, 2) and bool(torch.isfinite(got).all())

    env2 = envs.make("CN-N3-v0", 4, seed=5)
    obs = env2.reset(seed=5)
    want = torch.zeros(4, 2, dtype=torch.float64)
    for k in range(2):
        for _ in range(env2.episode_length):
            obs, reward, *_ = env2.step(env2.heuristic(obs))
            want[:, k] += reward.double().mean(dim=1)
    torch.testing.assert_close(got, want)


def test_episode_returns_validates_episodes():
    env = envs.make("PP-N2-v0", 1, seed=0)
    with pytest.raises(ValueError, match="episodes must be an integer >= 1"):
        plotting.episode_returns(env, plotting.random_policy, episodes=0)


def test_environment_table():
    table = plotting.environment_table(["PP-N2-v0", "TJ-N3-v0"], num_envs=8, seed=0, episodes=1)
    assert list(table["id"]) == ["PP-N2-v0", "TJ-N3-v0"]
    for col in ("N", "obs_dim", "action_dim", "episode_length", "settings", "heuristic", "random", "heuristic_ci", "random_ci"):
        assert col in table.columns
    pp = table.iloc[0]
    assert (pp["N"], pp["obs_dim"], pp["action_dim"], pp["episode_length"]) == (2, 22, 2, 50)
    assert "n_coop=1" in pp["settings"]
    assert (table["heuristic"] > table["random"]).all()
    assert all(math.isfinite(v) for v in table["heuristic_ci"])


def test_returns_summary_formats_mean_and_interval():
    import pandas as pd

    table = pd.DataFrame({"id": ["A", "B"], "N": [2, 3], "obs_dim": [4, 5], "action_dim": [2, 1], "episode_length": [50, 25],
                          "heuristic": [1.234, 2.0], "heuristic_ci": [0.1, float("nan")], "random": [-1.0, 0.5], "random_ci": [0.25, 0.0]})
    out = plotting.returns_summary(table)
    assert list(out.index) == ["A", "B"] and list(out.columns) == ["N", "obs", "act", "T", "heuristic", "random"]
    assert out.loc["A", "heuristic"] == "1.23 ± 0.10" and out.loc["B", "heuristic"] == "2.00"
    assert out.loc["B", "T"] == 25
