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
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from . import envs, maddpg
from .config import TrainConfig
from .maddpg import MADDPG
from .replay import ReplayBuffer
from .runs import atomic_write_bytes, load_checkpoint, load_config, save_checkpoint, write_config, write_metrics
from .schemes.base import SchemeContext


def _to_members(x: torch.Tensor) -> torch.Tensor:
    """Env layout ``[S, E, N, F]`` -> member-major ``[S, N, E, F]``."""
    return x.transpose(1, 2)


def _to_env(x: torch.Tensor) -> torch.Tensor:
    return x.transpose(1, 2)


class SeedEnvs:
    """One batched environment per seed (independent generators), stepped together.

    ``reset() -> obs[S, E, N, O]``; ``step(actions[S, E, N, A])`` -> stacked outputs.
    """

    def __init__(self, env_id: str, seeds, num_envs: int, device, seed_offset: int = 0, same_seed: int | None = None):
        self.envs = [envs.make(env_id, num_envs, device=device, seed=(same_seed if same_seed is not None else s + seed_offset)) for s in seeds]
        self.same_seed, self.seeds, self.seed_offset = same_seed, list(seeds), seed_offset
        e = self.envs[0]
        self.n_agents, self.obs_dim, self.action_dim, self.episode_length = e.n_agents, e.obs_dim, e.action_dim, e.episode_length
        self.fixed_length = e.fixed_length
        self.check_finite = True  # the trainer turns it off: its actions are tanh outputs, and the check reads the device

    def reset(self) -> torch.Tensor:
        if self.same_seed is not None:
            return torch.stack([e.reset(seed=self.same_seed) for e in self.envs])
        return torch.stack([e.reset(seed=s + self.seed_offset) for e, s in zip(self.envs, self.seeds)])

    def step(self, actions: torch.Tensor):
        outs = [e.step(a, check_finite=self.check_finite) for e, a in zip(self.envs, actions)]
        obs = torch.stack([o[0] for o in outs])
        reward = torch.stack([o[1] for o in outs])
        term = torch.stack([o[2] for o in outs])
        trunc = torch.stack([o[3] for o in outs])
        final = torch.stack([o[4]["final_obs"] for o in outs])
        return obs, reward, term, trunc, final

    def get_state(self) -> list[dict]:
        return [e.get_state() for e in self.envs]

    def set_state(self, states: list[dict]) -> None:
        for e, s in zip(self.envs, states):
            e.set_state(s)


def _generators(seeds, offset: int, device) -> list[torch.Generator]:
    gens = []
    for s in seeds:
        g = torch.Generator(device=device)
        g.manual_seed(int(s) * 7_777_777 + offset)
        gens.append(g)
    return gens


#: an action component counts as saturated when ``|a| > SATURATION`` (tanh' < 0.02 there)
SATURATION = 0.99


@torch.no_grad()
def evaluate(learner: MADDPG, env_id: str, seeds, episodes: int, eval_seed: int, device="cpu",
             record: bool = False, *, send: Callable | None = None,
             deliver: Callable[[torch.Tensor], torch.Tensor] | None = None) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes per seed with the deterministic policy.

    Every seed plays the same episodes (its environments are reset with ``eval_seed``).
    Returns ``{"return": [S] per-agent mean of the summed reward, averaged over episodes,
    "action_saturation": [S] share of the deterministic action components with |a| > 0.99,
    "pre_tanh_abs": [S] mean |pre-activation| of those actions}``;
    with ``record=True`` also the per-step ``obs[T+1,S,E,N,O]``, ``actions``, ``rewards`` and the
    scheme's extras (e.g. IS attention ``[T,S,N,E,H]`` and trajectories).

    The message ablations of :mod:`is_core.analysis` replace two steps: ``send(o, a, m^{t-1},
    training=False) -> (m^t, extras)`` (default ``learner.agents.send``) and ``deliver(m^t)``, what
    the agents receive at ``t + 1`` (default the messages themselves).
    """
    send = learner.agents.send if send is None else send
    ev = SeedEnvs(env_id, seeds, episodes, device, same_seed=eval_seed)
    obs = ev.reset()
    s, e, n, _ = obs.shape
    m_dim = learner.scheme.message_dim
    received = obs.new_zeros(s, n, e, m_dim)
    total = obs.new_zeros(s)
    saturated, pre_abs = obs.new_zeros(s), obs.new_zeros(s)
    log: dict[str, list] = {"obs": [obs], "actions": [], "rewards": [], "messages": []}
    for t in range(ev.episode_length):
        o = _to_members(obs)
        pre = learner.agents.policy(o, received, pre_activation=True)
        act = torch.tanh(pre)
        saturated += (act.abs() > SATURATION).flatten(1).to(obs.dtype).mean(-1)
        pre_abs += pre.abs().flatten(1).mean(-1)
        msg, extras = send(o, act, received, training=False)
        obs, reward, term, trunc, final = ev.step(_to_env(act))
        total += reward.mean(dim=-1).mean(dim=-1)  # per-agent mean, averaged over episodes
        if record:
            log["obs"].append(final)
            log["actions"].append(_to_env(act))
            log["rewards"].append(reward)
            log["messages"].append(_to_env(msg))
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
        self.noise_gens = _generators(seeds, 11, self.device)
        self.sample_gens = _generators(seeds, 23, self.device)
        self.metrics: list[dict[str, Any]] = []
        self.step = 0  # environment steps per seed
        self.updates = 0
        self._reset_episode_state()
        self._reset_accumulators()
        self.wall_time = 0.0
        if self.run_dir is not None:
            has_run = (self.run_dir / "config.json").exists()
            if resume:
                if not (self.run_dir / "checkpoint.pt").exists():
                    raise ValueError(f"--resume: {self.run_dir} holds no checkpoint.pt to resume from")
                self.load(load_checkpoint(self.run_dir, map_location=self.device))
            elif has_run:
                raise ValueError(f"run folder {self.run_dir} already holds a run; pass resume=True (--resume) to continue it, or choose another folder")
            else:
                self.run_dir.mkdir(parents=True, exist_ok=True)
                write_config(self.run_dir, cfg, self.envs.envs[0].settings())

    # ------------------------------------------------------------------ state
    def _reset_episode_state(self) -> None:
        obs = _to_members(self.envs.reset())
        s, n, b, o = obs.shape
        a, d = self.ctx.action_dim, self.learner.scheme.message_dim
        self.obs = obs
        self.received = obs.new_zeros(s, n, b, d)       # m^{t-1}
        self.obs_prev = torch.zeros_like(obs)           # o^{t-1}
        self.act_prev = obs.new_zeros(s, n, b, a)       # a^{t-1}
        self.msg_pp = obs.new_zeros(s, n, b, d)         # m^{t-2}
        self.first = obs.new_ones(s, 1, b, 1)           # t == 0
        self.episode_t = 0                              # t of the current episodes (all envs step in lockstep)
        self.episode_ended = False
        self.episode_return = obs.new_zeros(s, b)
        self.pending_updates = 0.0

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
            "loop": {k: getattr(self, k) for k in ("obs", "received", "obs_prev", "act_prev", "msg_pp", "first", "episode_t", "episode_return", "pending_updates", "step", "updates", "wall_time")},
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
        for k, v in state["loop"].items():
            setattr(self, k, v)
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

    @torch.no_grad()
    def collect(self) -> torch.Tensor:
        """One step of every training environment; stores the rows; returns ``done[S, E]``."""
        cfg, s = self.cfg, len(self.cfg.seeds)
        n, e, a = self.ctx.n_agents, self.cfg.num_envs, self.ctx.action_dim
        warmup = self.step < cfg.warmup_steps
        if warmup:
            act = torch.stack([2 * torch.rand(n, e, a, generator=g, device=self.device) - 1 for g in self.noise_gens])
        else:
            act = self._policy(self.obs, self.received)
            if cfg.exploration_sigma > 0:
                noise = torch.stack([torch.randn(n, e, a, generator=g, device=self.device) for g in self.noise_gens])
                act = (act + cfg.exploration_sigma * noise).clamp(-1.0, 1.0)
        if warmup and cfg.warmup_messages == "zero":  # the authors' warm-up sends nothing
            msg = torch.zeros_like(self.received)
        else:
            msg = self._send(self.obs, act, self.received)
        next_obs, reward, term, trunc, final = self.envs.step(_to_env(act))
        t = lambda x: x.transpose(1, 2)  # member-major [S,N,E,F] -> replay rows [S,E,N,F]
        first_step = self.episode_t == 0
        if cfg.store_first_step or not first_step:
            self.replay.add(obs_prev=t(self.obs_prev), act_prev=t(self.act_prev), msg_pp=t(self.msg_pp), first=self.first[:, 0],
                            obs=t(self.obs), act=t(act), msg_prev=t(self.received), reward=reward, next_obs=final,
                            done=term.to(reward.dtype).unsqueeze(-1))
        self.episode_return += reward.mean(-1)
        done = term | trunc
        if cfg.reset_stored_message or not first_step:
            self.msg_pp = self.received
        # else the authors' slip: m^{t-2} of the t = 1 row stays the message of step T-2 of the last episode
        self.obs_prev, self.act_prev, self.received = self.obs, act, msg
        self.obs = _to_members(next_obs)
        self.first = torch.zeros_like(self.first)
        self.episode_t += 1
        # fixed-length episodes in lockstep end on the step counter: no read of ``done`` from the device
        self.episode_ended = (self.episode_t >= self.envs.episode_length if self.envs.fixed_length
                              else bool(done.any()))
        if self.episode_ended:
            d = done.view(s, 1, e, 1).to(self.obs.dtype)
            keep = 1.0 - d
            self.received, self.act_prev, self.obs_prev = self.received * keep, self.act_prev * keep, self.obs_prev * keep
            if cfg.reset_stored_message:
                self.msg_pp = self.msg_pp * keep
            self.first = d
            self.episode_t = 0
            self.acc["return_sum"] += (self.episode_return * done).sum(-1).double()
            self.acc["return_count"] += done.sum(-1).double()
            self.episode_return = self.episode_return * (~done)
            if cfg.updates_per_episode == "ceil":  # the authors' `for j in range(ep_len): if j % update_every == 0`
                self.pending_updates += e * math.ceil(self.envs.episode_length / cfg.update_every)
        self.step += e
        if cfg.updates_per_episode == "fraction":
            self.pending_updates += e / cfg.update_every
        return done

    def train_updates(self) -> None:
        """The gradient steps owed for the episode(s) that just ended."""
        cfg = self.cfg
        k = int(self.pending_updates)
        self.pending_updates -= k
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
        """Train until ``total_steps``; evaluate, log and checkpoint on schedule. Returns the metrics rows."""
        cfg = self.cfg
        bar = None
        if cfg.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=cfg.total_steps, initial=self.step, unit="step", desc=f"{cfg.scheme} {cfg.env} x{len(cfg.seeds)}")
        last_eval_return = math.nan
        from .tblog import make_loggers

        loggers = make_loggers(self.log, self.run_dir, start=len(self.metrics))
        t0, steps0 = time.perf_counter(), self.step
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
                rate = (self.step - steps0) * len(cfg.seeds) / max(now - t0, 1e-9)
                last_eval_return = self._evaluate_and_log(rate)
                if self.run_dir is not None:
                    write_metrics(self.run_dir, self.metrics)
                    for lg in loggers:
                        lg.write(self.metrics)
                    if self.step // cfg.checkpoint_every > before // cfg.checkpoint_every or self.step >= cfg.total_steps:
                        save_checkpoint(self.run_dir, self.state_dict())
                t0, steps0 = time.perf_counter(), self.step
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
def reference_returns(env_id: str, episodes: int = 10, eval_seed: int = 1_000_003, device="cpu") -> dict[str, float]:
    """Evaluation return of uniform random actions and of the environment's scripted heuristic,
    on the same evaluation episodes as :func:`evaluate` (reference lines for the figures)."""
    out = {}
    for name in ("random", "heuristic"):
        env = envs.make(env_id, episodes, device=device)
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
