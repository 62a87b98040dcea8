"""The one contract every batched environment of ``is_core`` follows.

A :class:`BatchedEnv` holds ``B`` independent copies of one multi-agent task and steps
them together with torch tensors, so the same code runs on CPU and GPU.

Shapes (``B`` environments, ``N`` agents, ``O`` observation features, ``A`` action features):

* ``reset(seed) -> obs[B, N, O]``
* ``step(actions[B, N, A]) -> (obs[B, N, O], reward[B, N], terminated[B], truncated[B], info)``

Rules shared by all environments:

* Actions live in ``[-1, 1]^A`` for every environment (deterministic tanh actors output that
  range). Finite actions outside it are clipped to it; wrong shape, dtype, device, NaN or
  infinite values raise :class:`ValueError`.
* Every environment resets itself automatically when its episode reaches the time limit
  (``truncated``) or a terminal state (``terminated``). The observation returned for it is
  then the first observation of the new episode, and ``info["final_obs"]`` ``[B, N, O]``
  holds the last observation of the finished one (equal to ``obs`` where nothing ended),
  so a learner can bootstrap through a time limit.
* ``info["t"]`` ``[B]`` (long) is the step counter inside the current episode *after* the
  auto-reset (0 for an environment that just restarted).
* All randomness comes from ``self.generator``, a :class:`torch.Generator` the environment
  owns on its device. ``get_state()`` returns every tensor of the state (generator included)
  and ``set_state()`` restores it exactly.
* Generator groups: ``seed`` may be a list of ``G`` seeds (``B`` a multiple of ``G``). The
  environments are then ``G`` contiguous blocks of ``B / G``, each drawing from its own generator,
  so block ``g`` follows exactly the trajectory of a separate ``B / G``-environment copy seeded
  with ``seed[g]``: the stacked seeds of a training run step as one batch
  (``is_core.collect.SeedEnvs``) while each seed keeps its own random stream.
  :meth:`group_states` / :meth:`load_group_states` give the state of each block in the layout of
  a separate copy's ``get_state()``.
* ``dtype`` is float32 by default; float64 is used by the parity tests.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, ClassVar

import torch


def _check_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


class BatchedEnv:
    """Base class of the batched environments. Subclasses implement the task.

    Subclasses set ``n_agents``, ``obs_dim``, ``action_dim``, ``episode_length`` in their
    ``__init__`` and implement :meth:`_reset_envs`,
    :meth:`_step`, :meth:`_observe`, :meth:`_state_tensors` / :meth:`_load_state_tensors`
    and :meth:`heuristic`. Their ``__init__(self, num_envs, device, dtype, seed, **settings)``
    validates the settings (``ValueError`` naming the setting and what is allowed), stores them
    as ``self._settings`` (a JSON-friendly dict) and calls :meth:`_init_common` first.
    """

    #: short name used in ids and files, e.g. ``"PP"``
    name: ClassVar[str] = "base"
    n_agents: int
    obs_dim: int
    action_dim: int
    episode_length: int
    #: episodes end only by truncation at ``episode_length`` (``terminated`` is always False), so
    #: environments reset together stay in lockstep and the trainer knows an episode's end from its
    #: step counter; a task with terminal states sets this to False
    fixed_length: ClassVar[bool] = True
    #: opt-in: the task draws every random number through :meth:`_rand` / :meth:`_randint` /
    #: :meth:`_group_rows` (so each generator group draws from its own generator) and computes a
    #: row's step by operations whose float result does not depend on how many rows the batch has,
    #: so the environments of several seeds can step as one batch and each seed still follows,
    #: bitwise, its trajectory alone (PP and TJ; not CN, whose softplus rounds a row differently at
    #: other batch sizes). A task that leaves it False gets one environment object per seed.
    rows_independent: ClassVar[bool] = False

    def _init_common(self, num_envs: int, device: str | torch.device, dtype: torch.dtype, seed: int | None) -> None:
        self.num_envs = _check_positive_int("num_envs", num_envs)
        self.device = torch.device(device)
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
        self.dtype = dtype
        seeds = self._group_seeds(seed)
        self.generators = [torch.Generator(device=self.device) for _ in seeds]
        for g, s in zip(self.generators, seeds):
            g.manual_seed(0 if s is None else s)
        self.generator = self.generators[0]
        self.group_size = self.num_envs // len(self.generators)  # environments per generator group
        self.t = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        # the common t of every environment while they step in lockstep (fixed-length tasks after a
        # full reset), known on the host; None when it must be read from ``self.t``
        self._lockstep_t: int | None = 0 if self.fixed_length else None

    def _group_seeds(self, seed) -> list[int | None]:
        """``seed`` as one seed per generator group (an int or None: one group)."""
        def integer(x) -> bool:
            return isinstance(x, numbers.Integral) and not isinstance(x, bool)

        if seed is None or integer(seed):
            seeds = [None if seed is None else int(seed)]
        elif isinstance(seed, (list, tuple)) and seed and all(integer(s) for s in seed):
            seeds = [int(s) for s in seed]
        else:
            raise ValueError(f"seed must be an integer, None or a non-empty list of integers (one per generator group), got {seed!r}")
        if hasattr(self, "generators") and len(seeds) != len(self.generators):
            raise ValueError(f"this environment has {len(self.generators)} generator group(s): give {len(self.generators)} seed(s), got {seed!r}")
        if self.num_envs % len(seeds):
            raise ValueError(f"num_envs ({self.num_envs}) must be a multiple of the number of seeds ({len(seeds)}): one block of environments per seed")
        return seeds

    def _rand(self, *tail: int, dtype: torch.dtype | None = None) -> torch.Tensor:
        """Uniform ``[B, *tail]``: each generator group's rows from its own generator."""
        dtype = self.dtype if dtype is None else dtype
        return torch.cat([torch.rand(self.group_size, *tail, generator=g, device=self.device, dtype=dtype) for g in self.generators])

    def _randint(self, high: int, *tail: int) -> torch.Tensor:
        """Integers in ``[0, high)`` ``[B, *tail]``: each generator group's rows from its own generator."""
        return torch.cat([torch.randint(0, high, (self.group_size, *tail), generator=g, device=self.device) for g in self.generators])

    def _group_rows(self, mask: torch.Tensor) -> list[tuple[torch.Generator, torch.Tensor]]:
        """The rows where ``mask[B]``, split by generator group: ``[(generator, its rows)]``."""
        k = self.group_size
        return [(g, mask[i * k:(i + 1) * k].nonzero(as_tuple=True)[0] + i * k) for i, g in enumerate(self.generators)]

    @classmethod
    def setting_names(cls) -> list[str]:
        """Keyword settings of this environment: the ``__init__`` parameters beyond the common ones."""
        import inspect

        common = {"self", "num_envs", "device", "dtype", "seed"}
        return [p for p in inspect.signature(cls.__init__).parameters if p not in common]

    # ------------------------------------------------------------------ public API
    def reset(self, seed: int | None = None) -> torch.Tensor:
        """Reset all ``B`` environments; reseed the generator first when ``seed`` is given
        (with generator groups, a list of one seed per group).

        Returns ``obs[B, N, O]``.
        """
        if seed is not None:
            for g, s in zip(self.generators, self._group_seeds(seed)):
                g.manual_seed(s)
        every = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self._reset_envs(every)
        self.t.zero_()
        self._lockstep_t = 0 if self.fixed_length else None
        return self._observe()

    def step(self, actions: torch.Tensor, *, check_finite: bool = True):
        """Advance every environment by one step.

        ``actions[B, N, A]`` in ``[-1, 1]`` (clipped). Returns ``obs[B, N, O]``,
        ``reward[B, N]``, ``terminated[B]``, ``truncated[B]`` and ``info`` with
        ``final_obs[B, N, O]`` and ``t[B]`` (see the module docstring).
        ``check_finite=False`` skips the NaN check of the actions (a read from the device: the
        trainer's actions are tanh outputs); while the environments are in lockstep the episode end
        is known from a host-side counter, so a step then reads nothing back from the device.
        """
        actions = self.check_actions(actions, check_finite=check_finite)
        reward, terminated, extra = self._step(actions)
        self.t += 1
        truncated = (self.t >= self.episode_length) & ~terminated
        obs = self._observe()
        done = terminated | truncated
        final_obs = obs
        if self._lockstep_t is not None:
            self._lockstep_t += 1
            ended = self._lockstep_t >= self.episode_length
            if ended:
                self._lockstep_t = 0
        else:
            ended = bool(done.any())
        if ended:
            final_obs = obs.clone()
            self._reset_envs(done)
            self.t[done] = 0
            obs = self._observe()
        info = {"final_obs": final_obs, "t": self.t.clone(), **extra}
        return obs, reward, terminated, truncated, info

    def check_actions(self, actions: torch.Tensor, check_finite: bool = True) -> torch.Tensor:
        """Validate ``actions`` and clip finite values to ``[-1, 1]`` (``check_finite``: refuse NaN/inf)."""
        shape = (self.num_envs, self.n_agents, self.action_dim)
        if not isinstance(actions, torch.Tensor):
            raise ValueError(f"actions must be a torch.Tensor of shape {shape}, got {type(actions).__name__}")
        if tuple(actions.shape) != shape:
            raise ValueError(f"actions must have shape [B, N, A] = {list(shape)}, got {list(actions.shape)}")
        if actions.dtype not in (torch.float32, torch.float64):
            raise ValueError(f"actions must be a floating-point tensor (float32 or float64), got {actions.dtype}")
        if actions.device != self.device:
            raise ValueError(f"actions are on {actions.device} but the environment is on {self.device}; move them with .to({str(self.device)!r})")
        if check_finite and not bool(torch.isfinite(actions).all()):
            raise ValueError("actions contain NaN or infinite values; allowed: finite values, clipped to [-1, 1]")
        return actions.to(self.dtype).clamp(-1.0, 1.0).contiguous()

    def get_state(self) -> dict[str, torch.Tensor]:
        """Every tensor of the state, the generator's state included (copies)."""
        state = {k: v.clone() for k, v in self._state_tensors().items()}
        state["t"] = self.t.clone()
        if len(self.generators) == 1:
            state["generator"] = self.generator.get_state()
        else:
            state["generators"] = [g.get_state() for g in self.generators]
        return state

    def group_states(self) -> list[dict[str, torch.Tensor]]:
        """The state of each generator group's block, each as ``get_state()`` of a separate copy."""
        whole = self.get_state()
        gens = whole.pop("generators", None) or [whole.pop("generator")]
        k = self.group_size
        return [{**{key: v[i * k:(i + 1) * k].clone() for key, v in whole.items()}, "generator": gen}
                for i, gen in enumerate(gens)]

    def load_group_states(self, states: list[dict[str, torch.Tensor]]) -> None:
        """Restore the blocks from :meth:`group_states` (or from separate copies' ``get_state()``)."""
        if len(states) != len(self.generators):
            raise ValueError(f"expected {len(self.generators)} group state(s), got {len(states)}")
        keys = set(states[0]) - {"generator"}
        whole = {key: torch.cat([st[key] for st in states]) for key in keys}
        if all("generator" in st for st in states):
            whole["generators"] = [st["generator"] for st in states]
        self.set_state(whole)

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        """Restore a state produced by :meth:`get_state`, or a partial one built by hand for tests
        (the tensors it does not name keep their values). Change the state only through here:
        environments may cache values derived from it."""
        state = dict(state)
        if "generator" in state:
            self.generator.set_state(state.pop("generator"))
        if "generators" in state:
            gens = state.pop("generators")
            if len(gens) != len(self.generators):
                raise ValueError(f"state has {len(gens)} generator states, this environment {len(self.generators)} groups")
            for g, st in zip(self.generators, gens):
                g.set_state(st)
        if "t" in state:
            self.t.copy_(state.pop("t").to(self.device))
            same = bool((self.t == self.t[0]).all())  # once per restore, not per step
            self._lockstep_t = int(self.t[0]) if self.fixed_length and same else None
        self._load_state_tensors({k: v.to(self.device) for k, v in state.items()})

    def observe(self) -> torch.Tensor:
        """The current observation ``[B, N, O]`` (e.g. after :meth:`set_state`), without stepping."""
        return self._observe()

    def observation_space(self, agent: int = 0):
        """Gymnasium ``Box`` of one agent's observation."""
        import gymnasium as gym
        import numpy as np

        low, high = self.observation_bounds()
        return gym.spaces.Box(low=low, high=high, shape=(self.obs_dim,), dtype=np.float32 if self.dtype == torch.float32 else np.float64)

    def action_space(self, agent: int = 0):
        """Gymnasium ``Box`` of one agent's action, ``[-1, 1]^A``."""
        import gymnasium as gym
        import numpy as np

        return gym.spaces.Box(low=-1.0, high=1.0, shape=(self.action_dim,), dtype=np.float32 if self.dtype == torch.float32 else np.float64)

    def observation_bounds(self) -> tuple[float, float]:
        return -math.inf, math.inf

    def random_actions(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """Uniform random actions ``[B, N, A]`` in ``[-1, 1]`` (from ``generator``, default the env's own:
        each group's from its generator)."""
        if generator is None:
            u = self._rand(self.n_agents, self.action_dim)
        else:
            u = torch.rand(self.num_envs, self.n_agents, self.action_dim, generator=generator, device=self.device, dtype=self.dtype)
        return 2.0 * u - 1.0

    def settings(self) -> dict[str, Any]:
        """The settings this environment was built with (JSON-friendly)."""
        return dict(self._settings)

    # ------------------------------------------------------------------ to implement
    def _reset_envs(self, mask: torch.Tensor) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, dict]:  # pragma: no cover
        """Apply clipped ``actions[B,N,A]``; return ``reward[B,N]``, ``terminated[B]``, extra info."""
        raise NotImplementedError

    def _observe(self) -> torch.Tensor:  # pragma: no cover
        raise NotImplementedError

    def _state_tensors(self) -> dict[str, torch.Tensor]:  # pragma: no cover
        raise NotImplementedError

    def _load_state_tensors(self, state: dict[str, torch.Tensor]) -> None:  # pragma: no cover
        raise NotImplementedError

    def heuristic(self, obs: torch.Tensor) -> torch.Tensor:  # pragma: no cover
        """A scripted policy: ``obs[B, N, O] -> actions[B, N, A]``."""
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """One registered environment id: a class and the preset keyword arguments."""

    id: str
    cls: type
    kwargs: dict
    description: str


_REGISTRY: dict[str, EnvSpec] = {}


def register(id: str, cls: type, description: str, **kwargs) -> None:
    if id in _REGISTRY:
        raise ValueError(f"environment id {id!r} is already registered")
    _REGISTRY[id] = EnvSpec(id=id, cls=cls, kwargs=dict(kwargs), description=description)


def parse_id(id: str) -> tuple[str, int, bool] | None:
    """The parts of a paper-style id: ``"PP-N3-PO-v0"`` -> ``("PP", 3, True)`` (task family, number
    of agents, partially observable); ``None`` for an id of another form."""
    import re

    m = re.fullmatch(r"([A-Za-z]+)-N(\d+)(-PO)?-v\d+", id)
    return (m.group(1), int(m.group(2)), bool(m.group(3))) if m else None


def registered_ids() -> list[str]:
    return list(_REGISTRY)


def spec(id: str) -> EnvSpec:
    if id not in _REGISTRY:
        raise ValueError(f"unknown environment id {id!r}; registered ids: {', '.join(_REGISTRY)}")
    return _REGISTRY[id]


def make(id: str, num_envs: int = 1, *, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
         seed: int | None = None, **overrides) -> BatchedEnv:
    """Build ``num_envs`` copies of the registered environment ``id``.

    ``overrides`` replace preset settings; a keyword the environment does not know raises
    :class:`ValueError` listing the allowed ones.
    """
    s = spec(id)
    kwargs = {**s.kwargs, **overrides}
    allowed = s.cls.setting_names()
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown} for {id!r}; allowed: {sorted(allowed)}")
    return s.cls(num_envs=num_envs, device=device, dtype=dtype, seed=seed, **kwargs)
