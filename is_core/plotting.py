"""Figures and tables the book draws from environments (and, later, from stored runs).

The notebooks stay a page long by calling these functions:

* :func:`draw_env` draws one environment of a batch (``env.name`` in ``"PP"``, ``"CN"``, ``"TJ"``)
  from ``env.get_state()``;
* :func:`draw_layouts` puts one panel per registered id in a figure;
* :func:`episode_returns` runs a policy for whole episodes and returns the logged return of
  each, the per-agent mean of the reward summed over the episode (as the learner logs it);
* :func:`environment_table` gathers each environment's sizes, settings and the mean return of
  the scripted heuristic and of uniform random actions into one :class:`pandas.DataFrame`,
  and :func:`returns_summary` formats it for a page.

Nothing here trains or changes an environment's rules; drawing reads the state only.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:  # pragma: no cover
    import matplotlib.axes
    import matplotlib.figure
    import pandas

#: one colour per agent (agent i gets AGENT_COLOURS[i % len]); matplotlib's tab10 order
AGENT_COLOURS: tuple[str, ...] = (
    "#d62728", "#2ca02c", "#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
)

#: ``policy(env, obs[B, N, O]) -> actions[B, N, A]``
EnvPolicy = Callable[[Any, torch.Tensor], torch.Tensor]


def agent_colour(i: int) -> str:
    """The colour of agent ``i`` in every figure of the book."""
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


# ------------------------------------------------------------------------------ drawing
def draw_env(env, ax: "matplotlib.axes.Axes", index: int = 0, title: str | None = None,
             trail: torch.Tensor | None = None) -> "matplotlib.axes.Axes":
    """Draw environment ``index`` of the batch ``env`` on ``ax``, from ``env.get_state()``.

    Dispatches on ``env.name``: ``"PP"`` (prey lattice, predators with their capture radius,
    the sensing range when it is partial), ``"CN"`` (agents as discs of their size, each
    agent's own landmark in its colour), ``"TJ"`` (the two roads, all twelve routes, each car's
    own route and exit in its colour, the cars as discs of half the overlap distance).
    ``trail[T, N, 2]``, when given, is drawn as each agent's path before the current state
    (for example the ``[T, B, N, 2]`` output of :func:`rollout_positions` at ``index``).
    Raises :class:`ValueError` for another name or an ``index`` outside the batch.
    Returns ``ax``.
    """
    drawers = {"PP": _draw_pp, "CN": _draw_cn, "TJ": _draw_tj}
    if env.name not in drawers:
        raise ValueError(f"draw_env: no drawing for environment {env.name!r}; allowed: {', '.join(drawers)}")
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < env.num_envs:
        raise ValueError(f"draw_env: index must be an integer in [0, {env.num_envs}), got {index!r}")
    state = env.get_state()
    if trail is not None:
        path = _np(torch.as_tensor(trail))
        if path.ndim != 3 or path.shape[1:] != (env.n_agents, 2):
            raise ValueError(f"draw_env: trail must have shape [T, N={env.n_agents}, 2], got {list(path.shape)}")
        jump = (abs(path[1:] - path[:-1]).max(axis=-1) > 0.5)  # a restart (TJ arrival) breaks the path
        for i in range(env.n_agents):
            xy = path[:, i].copy()
            xy[1:][jump[:, i]] = float("nan")
            ax.plot(xy[:, 0], xy[:, 1], color=agent_colour(i), linewidth=1, alpha=0.7, zorder=4)
    drawers[env.name](env, state, ax, index)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title is not None:
        ax.set_title(title, fontsize=10)
    return ax


def _np(x: torch.Tensor):
    return x.detach().to("cpu", torch.float64).numpy()


def _draw_pp(env, state: dict, ax, index: int) -> None:
    from matplotlib.patches import Circle, Rectangle

    prey = _np(env.prey_pos)                      # [M, 2]
    alive = _np(state["prey_alive"][index]) > 0   # [M]
    pred = _np(state["pred_pos"][index])          # [N, 2]
    ax.add_patch(Rectangle((0, 0), 1, 1, fill=False, edgecolor="0.3", linewidth=1))
    side = 2 * env.prey_radius
    for k, (x, y) in enumerate(prey):
        ax.add_patch(Rectangle((x - side / 2, y - side / 2), side, side,
                               facecolor="black" if alive[k] else "white", edgecolor="black", linewidth=0.8))
    partial = env.sensor_range < math.sqrt(2.0)
    for i, (x, y) in enumerate(pred):
        c = agent_colour(i)
        ax.add_patch(Circle((x, y), env.radius, facecolor=c, alpha=0.35, edgecolor=c, linewidth=1.2))
        ax.plot([x], [y], marker="x", color=c, markersize=6)
        if partial:
            ax.add_patch(Circle((x, y), env.sensor_range, fill=False, edgecolor=c, linestyle="--", linewidth=0.8))
    pad = env.sensor_range if partial else 0.05
    lo, hi = min(-0.05, pred.min() - pad), max(1.05, pred.max() + pad)
    ax.set_xlim(max(lo, -0.6), min(hi, 1.6))
    ax.set_ylim(max(lo, -0.6), min(hi, 1.6))


def _draw_cn(env, state: dict, ax, index: int) -> None:
    from matplotlib.patches import Circle

    agents = _np(state["agent_pos"][index])       # [N, 2]
    marks = _np(state["landmark_pos"][index])     # [N, 2]
    settings = env.settings()
    size = float(settings.get("agent_size", 0.15))
    cover = float(settings.get("cover_radius") or size)
    for i in range(len(agents)):
        c = agent_colour(i)
        lx, ly = marks[i]
        ax.add_patch(Circle((lx, ly), cover, fill=False, edgecolor=c, linestyle=":", linewidth=1))
        ax.plot([lx], [ly], marker="*", color=c, markersize=11, markeredgecolor="black", markeredgewidth=0.5)
        ax.add_patch(Circle(tuple(agents[i]), size, facecolor=c, alpha=0.45, edgecolor=c, linewidth=1.2))
        ax.annotate("", xy=(lx, ly), xytext=tuple(agents[i]),
                    arrowprops=dict(arrowstyle="->", color=c, alpha=0.6, linewidth=0.8))
    pts = [agents, marks]
    lo = min(min(p.min() for p in pts) - size, -1.0) - 0.1
    hi = max(max(p.max() for p in pts) + size, 1.0) + 0.1
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)


def _draw_tj(env, state: dict, ax, index: int) -> None:
    """The two roads, every route as a thin line, each car's own route in its colour, the cars."""
    from matplotlib.patches import Circle, Rectangle

    from .envs import traffic_junction as tj

    w = tj.ROAD_HALF_WIDTH
    road = dict(facecolor="0.88", edgecolor="none", zorder=0)
    ax.add_patch(Rectangle((-1, -w), 2, 2 * w, **road))
    ax.add_patch(Rectangle((-w, -1), 2 * w, 2, **road))
    for xy in ([(-1, 1), (0, 0)], [(0, 0), (-1, 1)]):
        ax.plot(*xy, color="white", linewidth=1, linestyle="--", zorder=1)
    s = torch.linspace(0.0, 1.0, 60, dtype=env.routes.dtype)
    for e in range(tj.N_ENTRIES):
        for r in range(tj.N_ROUTES):
            pts = _np(_route_path(env, e, r, s))
            ax.plot(pts[:, 0], pts[:, 1], color="0.6", linewidth=0.6, zorder=1)
    entry, route, progress = state["entry"][index], state["route"][index], state["progress"][index]
    pos = _np(env.route_positions(entry, route, progress))
    for i in range(env.n_agents):
        c = agent_colour(i)
        pts = _np(_route_path(env, int(entry[i]), int(route[i]), s))
        ax.plot(pts[:, 0], pts[:, 1], color=c, linewidth=2, alpha=0.8, zorder=2)
        ax.plot([pts[-1, 0]], [pts[-1, 1]], marker="s", color=c, markersize=5, zorder=2)
        ax.add_patch(Circle(tuple(pos[i]), env.overlap_distance / 2, facecolor=c, edgecolor="black",
                            linewidth=0.6, zorder=3))
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)


def _route_path(env, entry: int, route: int, fraction: torch.Tensor) -> torch.Tensor:
    """Points ``[K, 2]`` along route ``(entry, route)`` at the given fractions of its length."""
    e = torch.full_like(fraction, entry, dtype=torch.long)
    r = torch.full_like(fraction, route, dtype=torch.long)
    length = env.route_length[route]
    return env.route_positions(e, r, fraction.to(env.routes.dtype) * length)


def draw_layouts(envs: Mapping[str, Any], ncols: int = 4, panel_size: float = 3.0,
                 trails: Mapping[str, torch.Tensor] | None = None) -> "matplotlib.figure.Figure":
    """One panel per environment of ``envs`` (``{title: env}``), each drawn at batch index 0.

    ``trails[title]``, when given, is that environment's ``[T, B, N, 2]`` positions (see
    :func:`rollout_positions`); batch index 0 is drawn as the agents' paths.
    """
    import matplotlib.pyplot as plt

    if not envs:
        raise ValueError("draw_layouts: give at least one environment")
    ncols = max(1, min(ncols, len(envs)))
    nrows = math.ceil(len(envs) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(panel_size * ncols, panel_size * nrows), squeeze=False)
    for ax in axes.flat[len(envs):]:
        ax.set_axis_off()
    for (title, env), ax in zip(envs.items(), axes.flat):
        trail = None if trails is None or title not in trails else trails[title][:, 0]
        draw_env(env, ax, 0, title=title, trail=trail)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------ numbers
def agent_positions(env) -> torch.Tensor:
    """Current ``(x, y)`` of every agent ``[B, N, 2]`` (predators, agents or cars)."""
    if env.name == "PP":
        return env.get_state()["pred_pos"]
    if env.name == "CN":
        return env.get_state()["agent_pos"]
    if env.name == "TJ":
        return env.positions()
    raise ValueError(f"agent_positions: unknown environment {env.name!r}; allowed: PP, CN, TJ")


def rollout_positions(env, policy: "EnvPolicy", steps: int, seed: int = 0) -> torch.Tensor:
    """Reset ``env`` with ``seed``, step ``policy`` ``steps`` times; positions ``[steps + 1, B, N, 2]``.

    The environment is left in the state after the last step (so :func:`draw_env` then shows
    where the path ends). ``steps`` must be shorter than an episode, so no auto-reset cuts a path.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or not 0 <= steps < env.episode_length:
        raise ValueError(f"steps must be an integer in [0, {env.episode_length}) (shorter than an episode), got {steps!r}")
    obs = env.reset(seed=seed)
    out = [agent_positions(env).clone()]
    for _ in range(steps):
        obs, *_ = env.step(policy(env, obs))
        out.append(agent_positions(env).clone())
    return torch.stack(out)


def heuristic_policy(env, obs: torch.Tensor) -> torch.Tensor:
    """The environment's scripted policy, ``env.heuristic(obs)``."""
    return env.heuristic(obs)


def random_policy(env, obs: torch.Tensor) -> torch.Tensor:
    """Uniform random actions in ``[-1, 1]`` from the environment's generator."""
    return env.random_actions()


def episode_returns(env, policy: EnvPolicy, episodes: int = 1, seed: int = 0) -> torch.Tensor:
    """Logged returns of ``episodes`` complete episodes in each of the ``B`` environments.

    Resets ``env`` with ``seed``, then steps ``policy(env, obs)`` until every environment has
    finished ``episodes`` episodes (ended by the time limit or a terminal state; the
    environments restart themselves). The return of an episode is the per-agent mean of the
    reward summed over its steps, as the learner logs it. Returns ``[B, episodes]`` (float64).
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    obs = env.reset(seed=seed)
    b = env.num_envs
    out = torch.zeros(b, episodes, dtype=torch.float64)
    running = torch.zeros(b, dtype=torch.float64)
    done_count = torch.zeros(b, dtype=torch.long)
    limit = episodes * env.episode_length * 10 + 10  # guards against an environment that never ends
    for _ in range(limit):
        if bool((done_count >= episodes).all()):
            break
        obs, reward, terminated, truncated, _ = env.step(policy(env, obs))
        running += reward.detach().to("cpu", torch.float64).mean(dim=1)
        ended = (terminated | truncated).to("cpu")
        record = ended & (done_count < episodes)
        rows = record.nonzero(as_tuple=True)[0]
        out[rows, done_count[rows]] = running[rows]
        done_count += ended.long()
        running[ended] = 0.0
    else:
        raise RuntimeError(f"episode_returns: environments did not finish {episodes} episode(s) in {limit} steps")
    return out


def environment_table(env_ids: Sequence[str], num_envs: int = 64, seed: int = 0, episodes: int = 1,
                      make: Callable | None = None) -> "pandas.DataFrame":
    """One row per environment id: sizes, settings and heuristic vs random mean return.

    Columns: ``id``, ``N`` (agents), ``obs_dim``, ``action_dim``, ``episode_length``,
    ``settings`` (the non-default-looking keyword settings as ``key=value`` text),
    ``heuristic`` and ``random`` (mean logged return over ``num_envs x episodes`` episodes,
    both started from the same seeded resets) and ``heuristic_ci`` / ``random_ci``
    (half-width of a normal 95% interval of that mean).
    """
    import pandas as pd

    if make is None:
        from .envs import make
    rows = []
    for env_id in env_ids:
        env = make(env_id, num_envs, seed=seed)
        row: dict[str, Any] = {
            "id": env_id, "N": env.n_agents, "obs_dim": env.obs_dim, "action_dim": env.action_dim,
            "episode_length": env.episode_length,
            "settings": ", ".join(f"{k}={_fmt(v)}" for k, v in env.settings().items()),
        }
        for label, policy in (("heuristic", heuristic_policy), ("random", random_policy)):
            ret = episode_returns(env, policy, episodes=episodes, seed=seed).flatten()
            row[label] = float(ret.mean())
            row[f"{label}_ci"] = float(1.96 * ret.std(unbiased=True) / math.sqrt(ret.numel())) if ret.numel() > 1 else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def returns_summary(table: "pandas.DataFrame", digits: int = 2) -> "pandas.DataFrame":
    """A compact view of :func:`environment_table` for a page: one row per id (the index),
    columns ``N``, ``obs``, ``act``, ``T`` and ``heuristic`` / ``random`` as ``mean ± half-width``."""
    import pandas as pd

    def pm(mean: float, ci: float) -> str:
        return f"{mean:.{digits}f}" if math.isnan(ci) else f"{mean:.{digits}f} ± {ci:.{digits}f}"

    out = pd.DataFrame({
        "N": table["N"].to_numpy(), "obs": table["obs_dim"].to_numpy(), "act": table["action_dim"].to_numpy(),
        "T": table["episode_length"].to_numpy(),
        "heuristic": [pm(m, c) for m, c in zip(table["heuristic"], table["heuristic_ci"])],
        "random": [pm(m, c) for m, c in zip(table["random"], table["random_ci"])],
    }, index=pd.Index(table["id"], name="id"))
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
