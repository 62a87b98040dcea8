"""The training and evaluation loop (paper Algorithm 1 on the MADDPG backbone).

All seeds of a run train together: their networks are stacked members (:mod:`is_core.nn`),
each seed has its own environments, replay rows, exploration noise and minibatch draws
(independent random streams), and the update is one batched computation for all of them.

Schedule (authors' code): ``warmup_steps`` of uniform random actions (the updates already
run then, as soon as the replay holds a batch), then Gaussian noise
``exploration_sigma`` on the tanh actions, clipped to ``[-1, 1]``; at the end of every
episode, one gradient step per ``update_every`` environment steps of that episode; every
``eval_every`` steps an evaluation on separate environments (no noise, the same
``eval_seed`` every time, ``eval_episodes`` episodes). The logged return is the per-agent
mean of the reward, summed over the episode.
"""
from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from . import envs, maddpg
from .collect import Collector, SeedEnvs, generators, to_members
from .config import TrainConfig
from .maddpg import MADDPG
from .replay import ReplayBuffer
from .runs import atomic_write_bytes, load_checkpoint, load_config, machine_differences, save_checkpoint, write_config, write_metrics
from .schemes.base import SchemeContext


#: an action component counts as saturated when ``|a| > SATURATION`` (tanh' < 0.02 there)
SATURATION = 0.99


@torch.no_grad()
def evaluate(learner: MADDPG, env_id: str, seeds, episodes: int, eval_seed: int, device="cpu",
             record: bool = False, *, send: Callable | None = None,
             deliver: Callable[[torch.Tensor], torch.Tensor] | None = None, settings: dict | None = None) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes per seed with the deterministic policy.

    Every seed plays the same episodes (its environments are reset with ``eval_seed``).
    Returns ``{"return": [S] per-agent mean of the summed reward, averaged over episodes,
    "action_saturation": [S] share of the deterministic action components with |a| > 0.99,
    "pre_tanh_abs": [S] mean |pre-activation| of those actions}``;
    with ``record=True`` also the per-step ``obs[T+1,S,E,N,O]``, ``actions``, ``rewards`` and the
    scheme's extras (e.g. IS attention ``[T,S,N,E,H]`` and trajectories).

    The message ablations of :mod:`is_core.analysis` replace two steps: ``send(o, a, m^{t-1},
    training=False) -> (m^t, extras)`` (default ``learner.agents.send``) and ``deliver(m^t)``, what
    the agents receive at ``t + 1`` (default the messages themselves). ``settings`` replace the task's
    preset settings (:func:`is_core.envs.make`'s overrides; :func:`is_core.analysis.cross_evaluation`).
    """
    send = learner.agents.send if send is None else send
    ev = SeedEnvs(env_id, seeds, episodes, device, same_seed=eval_seed, settings=settings)
    obs = ev.reset()
    s, e, n, _ = obs.shape
    m_dim = learner.scheme.message_dim
    received = obs.new_zeros(s, n, e, m_dim)
    total = obs.new_zeros(s)
    saturated, pre_abs = obs.new_zeros(s), obs.new_zeros(s)
    log: dict[str, list] = {"obs": [obs], "actions": [], "rewards": [], "messages": []}
    for t in range(ev.episode_length):
        o = to_members(obs)
        pre = learner.agents.policy(o, received, pre_activation=True)
        act = torch.tanh(pre)
        saturated += (act.abs() > SATURATION).flatten(1).to(obs.dtype).mean(-1)
        pre_abs += pre.abs().flatten(1).mean(-1)
        msg, extras = send(o, act, received, training=False)
        obs, reward, term, trunc, final = ev.step(to_members(act))
        total += reward.mean(dim=-1).mean(dim=-1)  # per-agent mean, averaged over episodes
        if record:
            log["obs"].append(final)
            log["actions"].append(to_members(act))
            log["rewards"].append(reward)
            log["messages"].append(to_members(msg))
            for k, v in extras.items():
                log.setdefault(k, []).append(v)
        received = msg if deliver is None else deliver(msg)
    steps = ev.episode_length
    out: dict[str, Any] = {"return": total.cpu(), "action_saturation": (saturated / steps).cpu(), "pre_tanh_abs": (pre_abs / steps).cpu()}
    if record:
        out.update({k: torch.stack(v).cpu() for k, v in log.items() if v})
    return out


class Trainer:
    """Trains ``cfg.seeds`` together and writes the run folder ``run_dir``."""

    def __init__(self, cfg: TrainConfig, run_dir: str | Path | None = None, *, resume: bool = False,
                 log: Sequence[str] = ()):
        from .tblog import check_loggers

        self.cfg = cfg = cfg.resolve()
        self.log = check_loggers(log)  # optional views of metrics.csv (is_core.tblog), opened by run()
        if cfg.threads is not None:
            torch.set_num_threads(cfg.threads)
        self.device = torch.device(cfg.device)
        self.run_dir = Path(run_dir) if run_dir is not None else None
        seeds = list(cfg.seeds)
        self.envs = SeedEnvs(cfg.env, seeds, cfg.num_envs, self.device)
        self.envs.check_finite = False
        e = self.envs
        self.ctx = SchemeContext(seeds=tuple(seeds), n_agents=e.n_agents, obs_dim=e.obs_dim, action_dim=e.action_dim, config=cfg)
        self.learner = MADDPG(self.ctx).to(self.device)
        self._policy, self._send = self.learner.agents.policy, self._messages
        if maddpg.COMPILE_MODE is not None:  # the collection step's networks, compiled like the update
            self._policy = torch.compile(self._policy, mode=maddpg.COMPILE_MODE, dynamic=False)
            self._send = torch.compile(self._send, mode=maddpg.COMPILE_MODE, dynamic=False)
        self.replay = ReplayBuffer(len(seeds), cfg.buffer_size, e.n_agents, e.obs_dim, e.action_dim,
                                   self.learner.scheme.message_dim, device=self.device)
        self.noise_gens = generators(seeds, 11, self.device)
        self.sample_gens = generators(seeds, 23, self.device)
        self.metrics: list[dict[str, Any]] = []
        self.updates = 0
        self._reset_accumulators()
        self.collector = Collector(cfg, self.envs, self.replay, self._policy, self._send, self.learner.scheme.message_dim,
                                   self.noise_gens, self.device, self._add_returns)
        self.wall_time = 0.0
        self.cpu_time = 0.0  # this process's CPU seconds of training (NaN when resumed from a checkpoint without it)
        if self.run_dir is not None:
            has_run = (self.run_dir / "config.json").exists()
            if resume:
                if not (self.run_dir / "checkpoint.pt").exists():
                    raise ValueError(f"--resume: {self.run_dir} holds no checkpoint.pt to resume from")
                self.load(load_checkpoint(self.run_dir, map_location=self.device))
                if has_run and (diff := machine_differences(self.run_dir)):
                    warnings.warn(f"{self.run_dir.name}: resumed on another machine than the one that trained it: "
                                  + "; ".join(diff) + ". The steps from here on may round differently from a run trained "
                                  "there throughout (float rounding grows into different policies).", stacklevel=2)
            elif has_run:
                raise ValueError(f"run folder {self.run_dir} already holds a run; pass resume=True (--resume) to continue it, or choose another folder")
            else:
                self.run_dir.mkdir(parents=True, exist_ok=True)
                write_config(self.run_dir, cfg, self.envs.envs[0].settings())

    # ------------------------------------------------------------------ state
    def _reset_accumulators(self) -> None:
        s = len(self.cfg.seeds)
        # on the training device: adding a loss in never waits for the device (read once per evaluation)
        z = lambda: torch.zeros(s, dtype=torch.float64, device=self.device)
        self.acc = {"return_sum": z(), "return_count": z(), "critic_loss": z(), "actor_loss": z(), "auxiliary_loss": z(),
                    "q_mean": z(), "actor_grad_norm": z(), "n": 0}

    def state_dict(self) -> dict:
        return {
            "learner": self.learner.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.learner.optimizers().items()},
            "replay": self.replay.state_dict(),
            "envs": self.envs.get_state(),
            "loop": {**self.collector.state(), "updates": self.updates, "wall_time": self.wall_time, "cpu_time": self.cpu_time},
            "acc": self.acc,
            "generators": {"noise": [g.get_state() for g in self.noise_gens], "sample": [g.get_state() for g in self.sample_gens]},
            "metrics": self.metrics,
            "config": self.cfg.to_dict(),
        }

    def load(self, state: dict) -> None:
        self.learner.load_state_dict(state["learner"])
        optimizers = self.learner.optimizers()
        for k, v in state["optimizers"].items():
            optimizers[k].load_state_dict(v)
        self.replay.load_state_dict(state["replay"])
        self.envs.set_state(state["envs"])
        self.collector.load_state(state["loop"])
        self.updates, self.wall_time = state["loop"]["updates"], state["loop"]["wall_time"]
        self.cpu_time = state["loop"].get("cpu_time", math.nan)  # a checkpoint of an older version did not count it
        self.acc = state["acc"]
        for g, st in zip(self.noise_gens, state["generators"]["noise"]):
            g.set_state(st)
        for g, st in zip(self.sample_gens, state["generators"]["sample"]):
            g.set_state(st)
        self.metrics = state["metrics"]
        if self.run_dir is not None:
            write_metrics(self.run_dir, self.metrics)

    # ------------------------------------------------------------------ one environment step
    def _messages(self, obs: torch.Tensor, act: torch.Tensor, received: torch.Tensor) -> torch.Tensor:
        return self.learner.agents.send(obs, act, received, training=True)[0]

    def collect(self) -> torch.Tensor:
        """One step of every training environment (:class:`is_core.collect.Collector`); returns ``done[S, E]``."""
        return self.collector.collect()

    @property
    def step(self) -> int:
        """Environment steps per seed so far."""
        return self.collector.step

    @property
    def episode_ended(self) -> bool:
        """Whether the last step ended the episodes (all environments run in lockstep)."""
        return self.collector.episode_ended

    def _add_returns(self, return_sum: torch.Tensor, count: torch.Tensor) -> None:
        self.acc["return_sum"] += return_sum
        self.acc["return_count"] += count

    def train_updates(self) -> None:
        """The gradient steps owed for the episode(s) that just ended."""
        cfg = self.cfg
        k = self.collector.take_updates()
        if len(self.replay) < cfg.min_replay_rows:
            return  # updates run during the warm-up too, from update_after stored rows on (as in the authors' code)
        for _ in range(k):
            out = self.learner.update(self.replay.sample(cfg.batch_size, self.sample_gens))
            self.updates += 1
            self._accumulate(out)

    def _accumulate(self, out: dict) -> None:
        self.acc["n"] += 1
        for k in ("critic_loss", "actor_loss", "auxiliary_loss", "q_mean", "actor_grad_norm"):
            if k in out and k in self.acc:  # [S, N] per member -> per-seed mean over agents
                self.acc[k] += out[k].mean(-1).double()

    # ------------------------------------------------------------------ the loop
    def run(self) -> list[dict[str, Any]]:
        """Train until ``total_steps``; returns the metrics rows. The schedule of Algorithm 1:

        - every environment step: :meth:`collect` (act, send the messages, step, store the row);
        - at every episode end: the owed gradient steps, :meth:`train_updates` (critic, actor and,
          for IS, the ITGM's predictors, then the targets);
        - every ``eval_every`` steps: the deterministic evaluation and a metrics row per seed, and
          every ``checkpoint_every`` steps a checkpoint (always at the end, with ``weights.pt``).
        """
        cfg = self.cfg
        bar = None
        if cfg.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=cfg.total_steps, initial=self.step, unit="step", desc=f"{cfg.scheme} {cfg.env} x{len(cfg.seeds)}")
        last_eval_return = math.nan
        from .tblog import make_loggers

        loggers = make_loggers(self.log, self.run_dir, start=len(self.metrics))
        t0, c0, steps0 = time.perf_counter(), time.process_time(), self.step
        while self.step < cfg.total_steps:
            before = self.step
            self.collect()
            if self.episode_ended:
                self.train_updates()
            if bar is not None:
                bar.update(self.step - before)
            if self.step // cfg.eval_every > before // cfg.eval_every:
                now = time.perf_counter()
                self.wall_time += now - t0
                self.cpu_time += time.process_time() - c0
                rate = (self.step - steps0) * len(cfg.seeds) / max(now - t0, 1e-9)
                last_eval_return = self._evaluate_and_log(rate)
                if self.run_dir is not None:
                    write_metrics(self.run_dir, self.metrics)
                    for lg in loggers:
                        lg.write(self.metrics)
                    if self.step // cfg.checkpoint_every > before // cfg.checkpoint_every or self.step >= cfg.total_steps:
                        save_checkpoint(self.run_dir, self.state_dict())
                t0, c0, steps0 = time.perf_counter(), time.process_time(), self.step
                if bar is not None:
                    bar.set_postfix(eval_return=f"{last_eval_return:.2f}", saturation=f"{self.last_saturation:.2f}", steps_per_s=f"{rate:.0f}")
        if bar is not None:
            bar.close()
        for lg in loggers:
            lg.close()
        if self.run_dir is not None:
            save_checkpoint(self.run_dir, self.state_dict())
            # what evaluation and the analyses need (small, kept with stored runs; the checkpoint holds the rest)
            atomic_write_bytes(self.run_dir / "weights.pt", lambda f: torch.save(evaluation_state(self.learner), f))
        return self.metrics

    def _evaluate_and_log(self, env_steps_per_s: float) -> float:
        cfg = self.cfg
        res = evaluate(self.learner, cfg.env, cfg.seeds, cfg.eval_episodes, cfg.eval_seed, self.device)
        n = self.acc["n"]
        acc = {k: v.cpu() if torch.is_tensor(v) else v for k, v in self.acc.items()}
        for i, seed in enumerate(cfg.seeds):
            count = float(acc["return_count"][i])
            self.metrics.append({
                "step": self.step, "seed": seed, "scheme": cfg.scheme, "env": cfg.env,
                "eval_return": float(res["return"][i]),
                "train_return": float(acc["return_sum"][i]) / count if count else math.nan,
                "critic_loss": float(acc["critic_loss"][i]) / n if n else math.nan,
                "actor_loss": float(acc["actor_loss"][i]) / n if n else math.nan,
                "auxiliary_loss": float(acc["auxiliary_loss"][i]) / n if n and self.learner.aux_optimizer is not None else math.nan,
                "q_mean": float(acc["q_mean"][i]) / n if n and "q_mean" in acc else math.nan,
                "actor_grad_norm": float(acc["actor_grad_norm"][i]) / n if n and "actor_grad_norm" in acc else math.nan,
                "action_saturation": float(res["action_saturation"][i]), "pre_tanh_abs": float(res["pre_tanh_abs"][i]),
                "updates": self.updates, "env_steps_per_s": env_steps_per_s, "wall_time_s": self.wall_time,
                "cpu_time_s": self.cpu_time,
            })
        self._reset_accumulators()
        self.last_saturation = float(res["action_saturation"].mean())
        return float(res["return"].mean())


def train(cfg: TrainConfig, run_dir: str | Path | None = None, *, resume: bool = False, log: Sequence[str] = ()) -> Trainer:
    """Build a :class:`Trainer`, run it to ``total_steps`` and return it (``log``: optional loggers,
    :data:`is_core.tblog.LOGGERS`)."""
    trainer = Trainer(cfg, run_dir, resume=resume, log=log)
    trainer.run()
    return trainer


@torch.no_grad()
def reference_returns(env_id: str, episodes: int = 10, eval_seed: int = 1_000_003, device="cpu",
                      settings: dict | None = None) -> dict[str, float]:
    """Evaluation return of uniform random actions and of the environment's scripted heuristic,
    on the same evaluation episodes as :func:`evaluate` (reference lines for the figures); ``settings``
    replace the task's preset settings as in :func:`evaluate` (the heuristic reads the same observations)."""
    out = {}
    for name in ("random", "heuristic"):
        env = envs.make(env_id, episodes, device=device, **(settings or {}))
        obs = env.reset(seed=eval_seed)
        act_gen = torch.Generator(device=device).manual_seed(eval_seed)
        total = 0.0
        for _ in range(env.episode_length):
            act = env.random_actions(act_gen) if name == "random" else env.heuristic(obs)
            obs, reward, *_ = env.step(act)
            total += float(reward.mean())
        out[name] = total
    return out


#: the part of a learner's state that ``weights.pt`` keeps: the decentralised agents (actors, message
#: networks, the ITGM's predictors, ATOC's initiator); critics, targets and optimisers stay in the checkpoint
EVALUATION_PREFIX = "agents."


def evaluation_state(learner: MADDPG) -> dict[str, torch.Tensor]:
    """The entries of ``learner.state_dict()`` that evaluation and the analysis notebooks read."""
    return {k: v for k, v in learner.state_dict().items() if k.startswith(EVALUATION_PREFIX)}


def slim_weights(run_dir: str | Path) -> bool:
    """Rewrite a run's ``weights.pt`` to :func:`evaluation_state` (runs stored before the weight
    diet kept the whole learner); returns whether the file changed."""
    path = Path(run_dir) / "weights.pt"
    state = torch.load(path, map_location="cpu", weights_only=True)
    if all(k.startswith(EVALUATION_PREFIX) for k in state):
        return False
    slim = {k: v for k, v in state.items() if k.startswith(EVALUATION_PREFIX)}
    atomic_write_bytes(path, lambda f: torch.save(slim, f))
    return True


def load_learner(run_dir: str | Path, device="cpu") -> tuple[MADDPG, TrainConfig]:
    """The trained learner of a run folder (``weights.pt``, else the last ``checkpoint.pt``) and its
    config. From ``weights.pt`` only the agents are trained weights (:data:`EVALUATION_PREFIX`): the
    critics and targets are those of a fresh learner, enough for evaluation, not for training."""
    run_dir = Path(run_dir)
    cfg = load_config(run_dir).resolve()
    env = envs.make(cfg.env, 1)
    ctx = SchemeContext(seeds=tuple(cfg.seeds), n_agents=env.n_agents, obs_dim=env.obs_dim, action_dim=env.action_dim, config=cfg)
    learner = MADDPG(ctx).to(device)
    if (run_dir / "weights.pt").exists():
        state = torch.load(run_dir / "weights.pt", map_location=device, weights_only=True)
        if all(k.startswith(EVALUATION_PREFIX) for k in state):
            learner.agents.load_state_dict({k[len(EVALUATION_PREFIX):]: v for k, v in state.items()})
            return learner, cfg
    else:
        state = load_checkpoint(run_dir, map_location=device)["learner"]
    learner.load_state_dict(state)
    return learner, cfg
