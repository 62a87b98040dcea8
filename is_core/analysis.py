"""Beyond the paper: do the receivers act on the messages, and how good is the imagined trajectory?

Message ablation (:func:`message_ablation`): the deterministic evaluation of a trained run, once
with the messages as trained and once per ablation of what the agents receive at ``t + 1``
(:data:`ABLATIONS`): zeroed, shuffled between agents (a random derangement of the senders per
step and episode), the messages of ``k`` steps earlier, and for IS the message made from the true
step repeated H times in place of the imagined trajectory. Every variant plays the same
evaluation episodes, so the drop ``intact - ablated`` is paired per seed.

Imagined-trajectory accuracy (:func:`imagination_accuracy`): on recorded evaluation episodes, the
error of the imagined observation and action ``k`` steps ahead against what the agent then
observed and did, over the error of "stand still" (predicting ``o_{t+k} = o_t``, ``a_{t+k} = a_t``).

Cross-evaluation (:func:`cross_evaluation`): a run's trained policies played on tasks other than
their own (same observation and action shapes), e.g. the fully and the partially observable PP
N=3 policies each on the other's task: does a policy's return come with its task or with it?
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd
import torch

from .experiments import mean_ci95, variant_label

#: the ablations of what the agents receive; ``true-step`` only for IS
ABLATIONS = ("zeroed", "shuffled", "delayed-1", "delayed-5", "true-step")
#: the schemes that communicate (MADDPG and MADDPG-p send nothing)
COMMUNICATING = ("is", "dial", "tarmac", "atoc", "comm_oa")


def zeroed(msg: torch.Tensor) -> torch.Tensor:
    """Every agent receives zeros."""
    return torch.zeros_like(msg)


def derangement(rows: int, n: int, generator: torch.Generator) -> torch.Tensor:
    """``[rows, n]`` permutations of ``0..n-1`` with no fixed point, uniform among those (rejection);
    for ``n = 1`` the identity (there is no other agent)."""
    perm = torch.argsort(torch.rand(rows, n, generator=generator), dim=1)
    if n == 1:
        return perm
    ident = torch.arange(n)
    bad = (perm == ident).any(1)
    while bad.any():
        perm[bad] = torch.argsort(torch.rand(int(bad.sum()), n, generator=generator), dim=1)
        bad = (perm == ident).any(1)
    return perm


class Shuffled:
    """Agent ``i`` receives, in sender ``j``'s slot, the message that sender ``perm[j]`` sent; one
    derangement per step and per (seed, episode) row, drawn from ``seed``."""

    def __init__(self, seed: int = 0):
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, msg: torch.Tensor) -> torch.Tensor:
        s, n, e, d = msg.shape
        perm = derangement(s * e, n, self.generator).reshape(s, e, n).transpose(1, 2).to(msg.device)  # [S, N, E]
        return torch.gather(msg, 1, perm.unsqueeze(-1).expand(s, n, e, d))


class Delayed:
    """The agents receive at ``t + 1`` the messages of ``t - k`` (zeros before the episode's start)."""

    def __init__(self, k: int):
        self.k, self.history = k, []

    def __call__(self, msg: torch.Tensor) -> torch.Tensor:
        self.history.append(msg)
        if len(self.history) > self.k:
            return self.history[-1 - self.k]
        return torch.zeros_like(msg)


def true_step_send(learner) -> Callable:
    """IS's ``send`` with the imagined trajectory replaced by the true step ``tau_t`` repeated H times
    (the attention module and its weights unchanged)."""
    from .schemes.intention_sharing import attention_message

    scheme = learner.agents.scheme
    h = scheme.itgm.horizon

    def send(obs, act, received, *, training):
        tau = scheme.itgm.rollout(obs, act, received, learner.agents.policy, horizon=1)  # [S,N,B,1,O+A]
        traj = tau.expand(-1, -1, -1, h, -1)
        message, alpha = attention_message(traj, received, scheme.w_q, scheme.w_k, scheme.w_v, scheme.attention)
        return message, {"attention": alpha}

    return send


def ablation_hooks(variant: str, learner, seed: int = 0) -> dict:
    """The ``send``/``deliver`` keywords of :func:`is_core.train.evaluate` for ``variant``
    (``intact`` or one of :data:`ABLATIONS`)."""
    if variant == "intact":
        return {}
    if variant == "zeroed":
        return {"deliver": zeroed}
    if variant == "shuffled":
        return {"deliver": Shuffled(seed)}
    if variant.startswith("delayed-"):
        return {"deliver": Delayed(int(variant.split("-", 1)[1]))}
    if variant == "true-step":
        if learner.agents.scheme.name != "is":
            raise ValueError("the true-step ablation replaces IS's imagined trajectory; it applies to scheme 'is' only")
        return {"send": true_step_send(learner)}
    raise ValueError(f"unknown message ablation {variant!r}; allowed: intact, {', '.join(ABLATIONS)}")


def ablation_returns(learner, env_id: str, seeds: Sequence[int], episodes: int, eval_seed: int,
                     variants: Sequence[str], seed: int = 0) -> pd.DataFrame:
    """Evaluation return per seed of ``learner`` for ``intact`` and each of ``variants`` (same episodes):
    columns ``seed, variant, eval_return, drop`` (``drop = intact - variant``, per seed)."""
    from .train import evaluate

    rows, intact = [], None
    for variant in ("intact", *[v for v in variants if v != "intact"]):
        ret = evaluate(learner, env_id, seeds, episodes, eval_seed, **ablation_hooks(variant, learner, seed))["return"]
        intact = ret if intact is None else intact
        rows += [{"seed": s, "variant": variant, "eval_return": float(r), "drop": float(i - r)}
                 for s, r, i in zip(seeds, ret, intact)]
    return pd.DataFrame(rows)


def message_ablation(results: str | Path, runs: Sequence[str], episodes: int = 10, eval_seed: int | None = None,
                     seed: int = 0) -> pd.DataFrame:
    """:func:`ablation_returns` for each run folder of ``runs`` below ``results`` (every ablation that
    applies to its scheme), with the run's ``run, env, scheme, recipe, step`` columns and a ``label``
    naming scheme, recipe and budget ("IS (paper, 100k)")."""
    from .config import recipe_name
    from .experiments import resolve_results
    from .runs import load_metrics
    from .train import load_learner

    frames = []
    root = resolve_results(results)
    for run in runs:
        learner, cfg = load_learner(root / run)
        variants = [v for v in ABLATIONS if v != "true-step" or cfg.scheme == "is"]
        df = ablation_returns(learner, cfg.env, cfg.seeds, episodes, cfg.eval_seed if eval_seed is None else eval_seed,
                              variants, seed)
        step, recipe = int(load_metrics(root / run)["step"].max()), recipe_name(cfg)
        label = f"{variant_label(cfg.scheme, cfg.horizon, cfg.attention)} ({recipe or 'paper'}, {step // 1000}k)"
        frames.append(df.assign(run=run, env=cfg.env, scheme=cfg.scheme, recipe=recipe, step=step, label=label))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def ablation_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per setting, scheme and ablation: the intact return, the mean drop with its 95% Student-t
    interval over seeds, and ``significant`` (the interval excludes zero)."""
    rows = []
    for (env, label, variant), g in df[df["variant"] != "intact"].groupby(["env", "label", "variant"], sort=False):
        m, lo, hi = mean_ci95(g["drop"].tolist())
        intact = df[(df["env"] == env) & (df["label"] == label) & (df["variant"] == "intact")]["eval_return"]
        rows.append({"env": env, "label": label, "variant": variant, "intact": float(intact.mean()), "drop": m, "low": lo,
                     "high": hi, "n_seeds": len(g), "significant": bool(lo > 0 or hi < 0)})
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- imagination
def imagination_accuracy(record: dict) -> pd.DataFrame:
    """Per seed and imagined step ``k = 1..H-1``: the mean Euclidean error of the imagined
    observation and action against the agent's true ``o_{t+k}`` and ``a_{t+k}`` (its own policy,
    the other agents' real actions), over every agent, episode and time ``t <= T - 1 - k``; the same
    for "stand still" (``o_t``, ``a_t``); and their ratio (below 1: better than standing still).

    ``record`` from :func:`is_core.train.evaluate` with ``record=True``: ``obs[T+1,S,E,N,O]``,
    ``actions[T,S,E,N,A]``, ``trajectory[T,S,N,E,H,O+A]``. Columns ``seed, k, quantity, error,
    standstill, ratio``."""
    obs = torch.as_tensor(record["obs"]).transpose(2, 3)          # [T+1, S, N, E, O]
    act = torch.as_tensor(record["actions"]).transpose(2, 3)      # [T, S, N, E, A]
    traj = torch.as_tensor(record["trajectory"])                  # [T, S, N, E, H, O+A]
    t_len, h, o_dim = traj.shape[0], traj.shape[4], obs.shape[-1]
    rows = []
    for k in range(1, h):
        t = t_len - k  # times 0..T-1-k
        for quantity, imagined, truth in (("observation", traj[:t, ..., k, :o_dim], obs[k:k + t]),
                                          ("action", traj[:t, ..., k, o_dim:], act[k:k + t])):
            still = (obs if quantity == "observation" else act)[:t]
            err = (imagined - truth).norm(dim=-1).mean(dim=(0, 2, 3))      # [S]
            base = (still - truth).norm(dim=-1).mean(dim=(0, 2, 3))
            for s in range(err.shape[0]):
                rows.append({"seed": s, "k": k, "quantity": quantity, "error": float(err[s]), "standstill": float(base[s]),
                             "ratio": float(err[s] / base[s]) if base[s] > 0 else float("nan")})
    return pd.DataFrame(rows)


def accuracy_summary(acc: pd.DataFrame) -> pd.DataFrame:
    """Mean ratio per ``quantity`` and ``k`` with its 95% interval over seeds (plus any grouping columns)."""
    keys = [c for c in ("env", "run") if c in acc.columns] + ["quantity", "k"]
    rows = []
    for key, g in acc.groupby(keys, sort=False):
        m, lo, hi = mean_ci95(g["ratio"].tolist())
        rows.append({**dict(zip(keys, key)), "ratio": m, "low": lo, "high": hi, "error": float(g["error"].mean()),
                     "standstill": float(g["standstill"].mean()), "n_seeds": len(g)})
    return pd.DataFrame(rows)


def attention_over_time(record: dict) -> pd.DataFrame:
    """IS's attention weights per episode step ``t`` and imagined step ``k`` (``k = 0`` the true step),
    averaged over agents and episodes, per seed: columns ``seed, t, k, weight``."""
    alpha = torch.as_tensor(record["attention"]).mean(dim=(2, 3))  # [T, S, H]
    t_len, s, h = alpha.shape
    t, seed, k = np.meshgrid(np.arange(t_len), np.arange(s), np.arange(h), indexing="ij")
    return pd.DataFrame({"seed": seed.ravel(), "t": t.ravel(), "k": k.ravel(), "weight": alpha.numpy().ravel()})


def own_imagined_positions(trajectory: torch.Tensor, n_agents: int) -> torch.Tensor:
    """Predator-prey: agent ``i``'s imagined position of itself, from IS's ``trajectory[T, S, N, E, H, O+A]`` (each
    imagined observation begins with the absolute positions of all predators): ``[T, S, N, E, H, 2]``."""
    n = n_agents
    return torch.diagonal(trajectory[..., :2 * n].unflatten(-1, (n, 2)), dim1=2, dim2=5).permute(0, 1, 5, 2, 3, 4)


def message_plan_shift(learner, env_id: str, seeds: Sequence[int], episodes: int, eval_seed: int,
                       deliver: Callable | None = None) -> pd.DataFrame:
    """Fig. 5's "plans that change when messages arrive", measured on predator-prey: the evaluation episodes played
    as usual, and at every step IS's imagined trajectory rolled out a second time with the received messages
    ``m^{t-1}`` replaced by zeros (same observation, same action, the policy's imagined actions read the messages).
    Per seed and imagined step ``k = 1..H-1``, over every agent and step ``t >= 1`` (at ``t = 0`` nothing has been
    received): ``shift``, the mean distance between the agent's own imagined position with and without the
    messages, and ``reach``, the mean distance from its true position to its imagined one (how far the plan goes).
    ``deliver`` is :func:`is_core.train.evaluate`'s (say :func:`zeroed`: nothing is received, and nothing shifts)."""
    scheme = learner.agents.scheme

    def send(obs, act, received, *, training):
        message, extras = learner.agents.send(obs, act, received, training=training)
        silent = scheme.itgm.rollout(obs, act, torch.zeros_like(received), learner.agents.policy)
        return message, {**extras, "trajectory_without_messages": silent}

    from .train import evaluate

    record = evaluate(learner, env_id, seeds, episodes, eval_seed, record=True, send=send, deliver=deliver)
    n = learner.ctx.n_agents
    told, silent = (own_imagined_positions(torch.as_tensor(record[key]), n)[1:] for key in ("trajectory", "trajectory_without_messages"))
    shift = (told - silent).norm(dim=-1).mean(dim=(0, 2, 3))         # [S, H]
    reach = (told - told[..., :1, :]).norm(dim=-1).mean(dim=(0, 2, 3))
    return pd.DataFrame([{"seed": s, "k": k, "shift": float(shift[s, k]), "reach": float(reach[s, k])}
                         for s in range(shift.shape[0]) for k in range(1, shift.shape[1])])


def others_prediction(record: dict, n_agents: int, window: int = 10) -> pd.DataFrame:
    """Fig. 5's "each agent roughly predicts other agents' future actions" and "the mismatch will gradually decrease as
    the episode progresses", measured on predator-prey: per seed and imagined step ``k = 1..H-1``, the mean distance
    between agent ``i``'s imagined position of every other agent ``j`` at ``t + k`` and ``j``'s true position there
    (``error``), the same for "they stand still" (their positions at ``t``, ``standstill``), their ``ratio``, and both
    errors over the first and the last ``window`` times ``t`` whose ``t + k`` is in the episode (``early``, ``late``,
    ``early_standstill``, ``late_standstill``: whether the agents simply move less late in the episode).

    ``record`` from :func:`is_core.train.evaluate` with ``record=True`` on a fully observable predator-prey task
    (observations begin with the absolute positions of all predators; the true ones are read from agent 0's)."""
    obs = torch.as_tensor(record["obs"])                              # [T+1, S, E, N, O]
    traj = torch.as_tensor(record["trajectory"])                      # [T, S, N, E, H, O+A]
    t_len, s, h = traj.shape[0], traj.shape[1], traj.shape[4]
    n = n_agents
    true = obs[..., 0, :2 * n].unflatten(-1, (n, 2))                  # [T+1, S, E, N(j), 2], every agent's position
    imagined = traj[..., :2 * n].unflatten(-1, (n, 2))                # [T, S, N(i), E, H, N(j), 2]
    others = ~torch.eye(n, dtype=torch.bool)                          # [i, j]: j is another agent than i
    rows = []
    for k in range(1, h):
        t = t_len - k                                                 # times 0..T-1-k
        dist = (imagined[:t, :, :, :, k] - true[k:k + t].unsqueeze(2)).norm(dim=-1)   # [t, S, i, E, j]
        still = (true[:t] - true[k:k + t]).norm(dim=-1).unsqueeze(2).expand_as(dist)  # j's standing still
        mask = others[:, None, :].expand(n, dist.shape[3], n)        # [i, E, j]
        err = dist[..., mask].mean(-1)                                # [t, S]
        base = still[..., mask].mean(-1)
        w = min(window, t)
        for seed in range(s):
            e, b = float(err[:, seed].mean()), float(base[:, seed].mean())
            rows.append({"seed": seed, "k": k, "error": e, "standstill": b, "ratio": e / b if b > 0 else float("nan"),
                         "early": float(err[:w, seed].mean()), "late": float(err[-w:, seed].mean()),
                         "early_standstill": float(base[:w, seed].mean()), "late_standstill": float(base[-w:, seed].mean())})
    return pd.DataFrame(rows)


def prey_attention(record: dict, env_id: str) -> pd.DataFrame:
    """Fig. 5's "the attention weight is highest at the imagined step where the agent reaches a prey", measured on
    predator-prey: for every agent and step ``t`` whose imagined trajectory reaches a prey (its imagined own position,
    at some step ``k = 0..H-1``, within touching distance of a prey alive at ``t``), ``k*`` is the first such step.
    Per seed: ``samples`` (such agent-steps) and their ``share`` of all agent-steps; ``hit``, the share of them whose
    most attended step is ``k*``, beside ``chance``, what that share is when the most attended step does not depend on
    ``k*`` (the sum over ``k`` of the two steps' marginal frequencies); and ``excess``, the mean of the weight at ``k*``
    less the weight the same agent-step gives a step drawn from ``k*``'s marginal (0 when attention ignores where a
    prey is reached, whatever its profile over ``k``).

    ``record`` from :func:`is_core.train.evaluate` with ``record=True`` on a predator-prey task (observations hold
    the absolute positions of all predators, then all prey; a removed prey reads ``(0, 0)``)."""
    from .envs import make

    env = make(env_id)
    n, touch = env.n_agents, env.radius + env.prey_radius
    obs = torch.as_tensor(record["obs"])[:-1].transpose(2, 3)        # [T, S, N, E, O], the observation at t
    traj = torch.as_tensor(record["trajectory"])                     # [T, S, N, E, H, O+A]
    alpha = torch.as_tensor(record["attention"])                     # [T, S, N, E, H]
    h = traj.shape[4]
    own = own_imagined_positions(traj, n)                            # [T, S, N, E, H, 2]
    prey = obs[..., 2 * n:].unflatten(-1, (-1, 2))                   # [T, S, N, E, P, 2]
    alive = prey.abs().sum(-1) > 0
    dist = (own.unsqueeze(-2) - prey.unsqueeze(-3)).norm(dim=-1)     # [T, S, N, E, H, P]
    reach = ((dist <= touch) & alive.unsqueeze(-2)).any(-1)          # [T, S, N, E, H]
    has = reach.any(-1)
    kstar = reach.to(torch.int64).argmax(-1)                          # the first step that reaches one
    top = alpha.argmax(-1)
    rows = []
    for s in range(traj.shape[1]):
        m = has[:, s]
        k, a, w = kstar[:, s][m], top[:, s][m], alpha[:, s][m]       # [samples], [samples], [samples, H]
        if k.numel() == 0:
            rows.append({"seed": s, "samples": 0, "share": 0.0, "hit": float("nan"), "chance": float("nan"), "excess": float("nan")})
            continue
        pk = torch.bincount(k, minlength=h).to(w.dtype) / k.numel()
        pa = torch.bincount(a, minlength=h).to(w.dtype) / a.numel()
        excess = w.gather(-1, k.unsqueeze(-1)).squeeze(-1) - (w * pk).sum(-1)
        rows.append({"seed": s, "samples": int(k.numel()), "share": float(m.to(w.dtype).mean()),
                     "hit": float((a == k).to(w.dtype).mean()), "chance": float((pa * pk).sum()), "excess": float(excess.mean())})
    return pd.DataFrame(rows)


def stored_runs(results: str | Path, envs: Sequence[str], schemes: Sequence[str] = COMMUNICATING,
                recipes: Sequence[str] | None = None) -> list[str]:
    """The finished run folders (with their final ``weights.pt``) below ``results`` of ``schemes`` on
    ``envs`` (H = 5 with attention: the Fig. 4 variants are left out), of ``recipes`` only when given
    (``""`` is the paper preset's), in the order envs x schemes."""
    from .experiments import resolve_results
    from .runs import find_runs, load_config
    from .config import recipe_name

    found = []
    for run in find_runs(resolve_results(results)):
        cfg = load_config(run)
        if cfg.env in envs and cfg.scheme in schemes and cfg.horizon == 5 and cfg.attention \
                and (recipes is None or recipe_name(cfg) in recipes) and (run / "weights.pt").exists():
            found.append((list(envs).index(cfg.env), list(schemes).index(cfg.scheme), run.name))
    return [name for *_, name in sorted(found)]


def cross_evaluation(results: str | Path, runs: Sequence[str], envs: Sequence[str], episodes: int = 5,
                     eval_seed: int | None = None, settings: dict | None = None) -> pd.DataFrame:
    """Each run folder of ``runs`` (its final weights, :func:`~is_core.train.load_learner`) evaluated
    deterministically on each task of ``envs``, every seed on the same episodes (``eval_seed``, default
    the run's own); ``settings`` replace those tasks' preset settings (``{"sensor_range": 0.25}``:
    :func:`is_core.envs.make`'s overrides). Columns ``run, trained_on, evaluated_on, settings`` (the
    replaced settings as ``"name=value"``, ``""`` for none) ``, seed, eval_return``. A task whose
    observation or action shape differs from the run's own is refused (the policy could not read it)."""
    from . import envs as env_registry
    from .experiments import resolve_results
    from .train import evaluate, load_learner

    rows = []
    root = resolve_results(results)
    over = dict(settings or {})
    named = ", ".join(f"{k}={v}" for k, v in over.items())
    for run in runs:
        learner, cfg = load_learner(root / run)
        own = env_registry.make(cfg.env, 1)
        for env_id in envs:
            other = env_registry.make(env_id, 1, **over)
            shapes = ((own.n_agents, own.obs_dim, own.action_dim), (other.n_agents, other.obs_dim, other.action_dim))
            if shapes[0] != shapes[1]:
                raise ValueError(f"{run} was trained on {cfg.env} (agents, observation, action: {shapes[0]}); "
                                 f"{env_id} has {shapes[1]}, which its policies cannot read")
            ret = evaluate(learner, env_id, cfg.seeds, episodes, cfg.eval_seed if eval_seed is None else eval_seed,
                           settings=over)["return"]
            rows += [{"run": run, "trained_on": cfg.env, "evaluated_on": env_id, "settings": named, "seed": s,
                      "eval_return": float(r)} for s, r in zip(cfg.seeds, ret)]
    return pd.DataFrame(rows)


def cross_summary(df: pd.DataFrame) -> pd.DataFrame:
    """:func:`cross_evaluation` per trained-on task, evaluated-on task and settings: the mean return with its
    95% Student-t interval over seeds (columns ``trained_on, evaluated_on, settings, mean, low, high, n_seeds``)."""
    rows = []
    for (trained, evaluated, named), g in df.groupby(["trained_on", "evaluated_on", "settings"], sort=False):
        m, lo, hi = mean_ci95(g["eval_return"].tolist())
        rows.append({"trained_on": trained, "evaluated_on": evaluated, "settings": named, "mean": m, "low": lo, "high": hi,
                     "n_seeds": len(g)})
    return pd.DataFrame(rows)


def sensing_range_sweep(results: str | Path, runs: Sequence[str], env: str, ranges: Sequence[float],
                        episodes: int = 5, eval_seed: int | None = None) -> pd.DataFrame:
    """:func:`cross_evaluation` of ``runs`` on ``env`` with its sensing range replaced by each of ``ranges``
    (predator-prey's ``sensor_range``: entities at a distance ``< range`` are seen, the rest read
    ``(0, 0)``; the own position is always seen), summarised per run's task and range: the
    :func:`cross_summary` columns and ``sensor_range``."""
    out = cross_summary(pd.concat([cross_evaluation(results, runs, [env], episodes, eval_seed, settings={"sensor_range": float(r)})
                                   for r in ranges], ignore_index=True))
    return out.assign(sensor_range=[float(x.split("=", 1)[1]) for x in out["settings"]])


def save_table(df: pd.DataFrame, name: str, directory: str | Path | None = None) -> Path:
    """Write ``df`` as ``<directory>/<name>.csv`` (default ``book/executed/data``, beside the executed
    notebooks, where the book's pages link it) and return the path."""
    from .experiments import project_root

    directory = project_root() / "book" / "executed" / "data" if directory is None else Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.csv"
    df.to_csv(path, index=False)
    return path


def imagination_study(results: str | Path, runs: Sequence[str], episodes: int = 10) -> tuple[pd.DataFrame, pd.DataFrame]:
    """For each IS run folder of ``runs``: its final weights' evaluation episodes recorded, then
    :func:`imagination_accuracy` and :func:`attention_over_time`, each with ``run, env`` columns."""
    from .experiments import resolve_results
    from .train import evaluate, load_learner

    accs, atts = [], []
    root = resolve_results(results)
    for run in runs:
        learner, cfg = load_learner(root / run)
        if cfg.scheme != "is":
            raise ValueError(f"{run} is a {cfg.scheme} run; the imagined trajectory exists only in scheme 'is'")
        record = evaluate(learner, cfg.env, cfg.seeds, episodes, cfg.eval_seed, record=True)
        accs.append(imagination_accuracy(record).assign(run=run, env=cfg.env))
        atts.append(attention_over_time(record).assign(run=run, env=cfg.env))
    return pd.concat(accs, ignore_index=True), pd.concat(atts, ignore_index=True)


def steps_table(acc: pd.DataFrame, attention: pd.DataFrame) -> pd.DataFrame:
    """Per run and imagined step ``k``: the mean attention weight beside the observation's and the
    action's error ratio (k = 0 is the true step: ratio 0 by definition, left empty)."""
    w = attention.groupby(["run", "k"])["weight"].mean().rename("attention")
    r = acc.groupby(["run", "quantity", "k"])["ratio"].mean().unstack("quantity")
    r.columns = [f"{q}_ratio" for q in r.columns]
    return w.to_frame().join(r, how="left").reset_index()


def reading_check(table: pd.DataFrame) -> pd.DataFrame:
    """Per run: the most attended imagined step, the best-predicted one (lowest observation ratio),
    and whether the farthest step is both the most attended and better than standing still (the
    paper's reading of Table 1: it says where the agent is going)."""
    rows = []
    for run, g in table.groupby("run", sort=False):
        future = g[g["k"] > 0]
        far = future.loc[future["k"].idxmax()]
        rows.append({"run": run, "most_attended_k": int(g.loc[g["attention"].idxmax(), "k"]),
                     "best_predicted_k": int(future.loc[future["observation_ratio"].idxmin(), "k"]),
                     "farthest_k": int(far["k"]), "farthest_attention": float(far["attention"]),
                     "farthest_observation_ratio": float(far["observation_ratio"]),
                     "reading_holds": bool(g["attention"].idxmax() == far.name and far["observation_ratio"] < 1.0)})
    return pd.DataFrame(rows)
