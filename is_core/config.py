"""One frozen, typed configuration per run, validated once.

Every number the training uses is a named field of :class:`TrainConfig` with its meaning in
``help``. Settings that depend on the environment (message and attention dimensions of the
paper's Table 2) are ``None`` in a preset and filled in by :meth:`TrainConfig.resolve`, which
also validates everything. The paper's settings are named presets (:data:`PRESETS`).

>>> cfg = preset("paper", env="PP-N3-v0", scheme="is").resolve()
>>> cfg.message_dim, cfg.attention_dim, cfg.horizon
(5, 5, 5)
"""
from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field, fields
from typing import Any


def _f(default, help: str, **kw):
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata={"help": help, **kw})
    return field(default=default, metadata={"help": help, **kw})


#: message dimension d_m and attention dimension d_k by environment family (paper Table 2)
MESSAGE_DIM = {"PP": 5, "CN": 3, "TJ": 3}
ATTENTION_DIM = {"PP": 5, "CN": 3, "TJ": 3}


@dataclass(frozen=True)
class TrainConfig:
    """Everything one training run needs. Build with :func:`preset` and ``dataclasses.replace``
    or :meth:`from_dict`; call :meth:`resolve` before use."""

    # ---- what is trained
    env: str = _f("PP-N3-v0", "registered environment id (is_core.envs.registered_ids())")
    scheme: str = _f("is", "communication scheme (is_core.schemes.registered_schemes())")
    seeds: tuple = _f((0,), "training seeds; all of them train in one process as stacked members")
    # ---- budget and schedule (authors' code)
    total_steps: int = _f(3_010_000, "environment steps per seed (paper: 301 x 10,000)")
    num_envs: int = _f(1, "training environments per seed stepped together (the authors' code uses 1)")
    warmup_steps: int = _f(10_000, "steps per seed with uniform random actions before the policy acts (updates run from the first full batch on, as in the code)")
    update_every: int = _f(4, "environment steps per gradient step; the steps are done at episode ends")
    eval_every: int = _f(10_000, "evaluate every this many steps per seed")
    eval_episodes: int = _f(10, "evaluation episodes (no exploration noise, fixed evaluation seeds)")
    eval_seed: int = _f(1_000_003, "seed of the evaluation environments, the same at every evaluation and for every training seed")
    checkpoint_every: int = _f(100_000, "write a checkpoint every this many steps per seed (a multiple of eval_every)")
    # ---- MADDPG (paper Table 2, appendix A; authors' code where the paper is silent)
    buffer_size: int = _f(200_000, "replay capacity in environment steps per seed")
    batch_size: int = _f(128, "minibatch size per seed and gradient step")
    gamma: float = _f(0.99, "discount factor")
    polyak: float = _f(0.995, "target networks: target <- polyak * target + (1 - polyak) * online, every gradient step")
    actor_lr: float = _f(3e-4, "Adam learning rate of the actors and of the message parameters trained through them (code 3e-4; paper 5e-4)")
    critic_lr: float = _f(3e-4, "Adam learning rate of the centralized critics (code 3e-4; paper 5e-4)")
    predictor_lr: float = _f(1e-4, "Adam learning rate of the ITGM predictors f_a and f_o (code 1e-4)")
    hidden: tuple = _f((128, 128), "hidden layer sizes of actors, critics and message networks (ReLU)")
    exploration_sigma: float = _f(0.15, "std of the Gaussian noise added to the tanh actions (then clipped to [-1, 1])")
    # ---- communication (paper Table 2 and section 4)
    message_dim: typing.Optional[int] = _f(None, "message dimension d_m; None: Table 2's value for the environment (PP 5, CN/TJ 3)")
    attention_dim: typing.Optional[int] = _f(None, "attention dimension d_k; None: Table 2's value for the environment (PP 5, CN/TJ 3)")
    horizon: int = _f(5, "H, the length of the imagined trajectory (including the true step t)")
    attention: bool = _f(True, "IS: attention module on; False replaces it by the average alpha = 1/H (Fig. 4 ablation)")
    predictor_hidden: tuple = _f((128, 64, 128), "hidden sizes of the observation predictor f_o (code 128-64-128)")
    action_predictor_hidden: tuple = _f((128, 128), "hidden sizes of the action predictor f_a")
    dial_sigma: float = _f(2.0, "DIAL: std of the channel noise added to the message logits in training")
    # ---- how the update is done (../shared/testdata/AUTHORS_UPDATE.md, checked number by number in
    #      tests/test_authors_parity.py). Defaults: the paper's text where it speaks, the authors' code
    #      where it is silent (PAPER_DECISIONS); the preset "authors" follows their code in every field,
    #      "paper_r1" is the reading of round 1 (ROUND1_VALUES), with which the first stored runs were made.
    init: str = _f("glorot", "initialisation of every linear layer: torch (PyTorch's default, uniform +-1/sqrt(fan_in) weights and biases) or glorot (glorot-uniform kernels, zero biases: TensorFlow's tf.layers.dense default, the authors' code)")
    critic: str = _f("own_others", "critic architecture: joint (one MLP on all observations and actions) or own_others (the authors' two branches, relu(L1[o_i, a_i]) and relu(L2[o_-i, a_-i]), merged by one hidden layer)")
    actor_loss_actions: str = _f("replay", "the other agents' actions inside Q_i of the actor loss: replay (stored actions, eq. 10 as written) or policy (every agent's current policy action, as the authors' code)")
    per_agent_gradients: bool = _f(False, "True: each agent's actor and action-predictor parameters get the gradient of that agent's own loss only, and every sender's message parameters get one Adam step per receiver's actor loss, each with its own Adam state (the authors' N optimizers); False: one summed loss with eq. 11's 1/N over receivers")
    adam_epsilon: str = _f("tensorflow", "where Adam's epsilon goes: torch (eps added to the bias-corrected sqrt(v_hat)) or tensorflow (eps added to sqrt(v) before the bias correction, TF's ApplyAdam)")
    target_message: str = _f("authors", "message read by the target policy at o^{t+1}: target (m^t recomputed by the target networks from o^t, a^t, m^{t-1}) or authors (the online recomputed m^{t-1}, no second rollout, as the authors' code)")
    recompute_action: str = _f("previous", "action fed to the recomputation of m^{t-1} at update time: previous (a^{t-1}, what was sent) or current (a^t, the authors' slip)")
    reset_stored_message: bool = _f(True, "zero the stored m^{t-2} at an episode start; False keeps the authors' slip (the t = 1 row carries the message of step T-2 of the previous episode)")
    store_first_step: bool = _f(True, "store the first transition of every episode; False as the authors' code (it skips the row of t = 0)")
    warmup_messages: str = _f("zero", "messages during the random warm-up: computed (the scheme sends as usual) or zero (the authors' code sets them to 0)")
    update_after: typing.Optional[int] = _f(1, "stored rows per seed before the first gradient step; None: batch_size (a full batch without repeats); the authors' code updates from the first episode end on (1)")
    updates_per_episode: str = _f("ceil", "gradient steps per ended episode: fraction (episode_length / update_every, the remainder carried over) or ceil (the authors' `for j in range(ep_len): if j % update_every == 0`, 13 per 50-step episode)")
    # ---- levers of the short-budget study (issue "short runs"): off in the paper and authors presets
    action_reg: float = _f(0.0, "weight of the penalty action_reg * mean(pre-tanh action^2) added to the actor loss (Lowe et al.'s MADDPG code: 1e-3); 0 = off")
    grad_clip: typing.Optional[float] = _f(None, "max L2 norm of each member's actor and critic gradient (clipped per seed and agent before Adam; Lowe et al.: 0.5); None = off")
    # ---- IS / ITGM details of the authors' code
    imagination_gradient: bool = _f(False, "IS: let the actor loss reach the policy and predictor weights through the imagined trajectory (the authors' code: only the policy's inputs inside the rollout are stop-gradient); False: the whole rollout is stop-gradient")
    first_step_action: str = _f("executed", "IS: action of step k = 0 in the attention's keys and values: executed (a^t) or policy (pi_i(o^t, m^{t-1}), the authors' code)")
    action_predictor_heads: str = _f("others", "IS: the action predictor f_a: others (one network predicting the N-1 other agents' actions, eq. 2) or authors (N separate heads on o_i, head h predicting the h-th other agent; the last head has no target; all N feed f_o)")
    action_predictor_target: str = _f("replay", "IS: target of the action predictor's loss (eq. 12): replay (the others' stored actions) or policy (their current policy actions on o^t with the recomputed messages, not stop-gradient, as the authors' code)")
    rollout_action_input: str = _f("imagined", "IS: observation the action predictor reads at imagined steps: imagined (o_hat_k) or true (always the true o_i^t, the authors' code)")
    observation_predictor_output: str = _f("tanh", "IS: output activation of the observation predictor f_o: linear or tanh (the authors' code)")
    predictor_loss_reduction: str = _f("mean", "IS: reduction of the observation predictor's loss (eq. 13) over the batch: mean, or sum (the authors' per-sample vector loss masked by 1 - done, whose gradient is batch_size times the mean's)")
    # ---- machinery
    preset: str = _f("custom", "name of the preset the config was built from (recorded in config.json; run folder names derive the recipe from the training fields, see is_core.experiments.recipe_name)")
    device: str = _f("cpu", "torch device, e.g. cpu or cuda")
    threads: typing.Optional[int] = _f(None, "torch intra-op threads; None leaves torch's default")
    progress: bool = _f(True, "show a tqdm progress bar")

    # ------------------------------------------------------------------ construction
    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls, values: dict[str, Any], base: "TrainConfig | None" = None) -> "TrainConfig":
        """A config from ``values`` on top of ``base`` (default: the class defaults).

        Unknown keys are errors listing the allowed ones; values are converted to the
        field's type (so JSON and command-line strings work) or refused.
        """
        allowed = cls.field_names()
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise ValueError(f"unknown config field(s) {unknown}; allowed fields: {', '.join(allowed)}")
        base = base or cls()
        hints = typing.get_type_hints(cls)
        converted = {k: _convert(k, v, hints[k]) for k, v in values.items()}
        return dataclasses.replace(base, **converted)

    def replace(self, **changes) -> "TrainConfig":
        return TrainConfig.from_dict(changes, base=self)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(getattr(self, f.name)) if isinstance(getattr(self, f.name), tuple) else getattr(self, f.name)) for f in fields(self)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=False)

    # ------------------------------------------------------------------ validation
    def resolve(self) -> "TrainConfig":
        """Fill the environment-dependent fields and validate every field; returns a new config."""
        from . import envs, schemes

        if self.env not in envs.registered_ids():
            raise ValueError(f"env: unknown environment id {self.env!r}; allowed: {', '.join(envs.registered_ids())}")
        if self.scheme not in schemes.registered_schemes():
            raise ValueError(f"scheme: unknown scheme {self.scheme!r}; allowed: {', '.join(schemes.registered_schemes())}")
        family = self.env.split("-")[0]
        for name, table in (("message_dim", MESSAGE_DIM), ("attention_dim", ATTENTION_DIM)):
            if getattr(self, name) is None and family not in table:
                raise ValueError(f"{name}: None means Table 2's value, but {self.env!r} is not a paper environment; give {name} explicitly")
        cfg = dataclasses.replace(
            self,
            message_dim=self.message_dim if self.message_dim is not None else MESSAGE_DIM[family],
            attention_dim=self.attention_dim if self.attention_dim is not None else ATTENTION_DIM[family],
        )
        cfg._validate()
        schemes.scheme_class(cfg.scheme).check_config(cfg)
        return cfg

    def _validate(self) -> None:
        def need(ok: bool, name: str, allowed: str) -> None:
            if not ok:
                raise ValueError(f"{name}: {getattr(self, name)!r} is not allowed; {allowed}")

        need(len(self.seeds) >= 1 and all(isinstance(s, int) and s >= 0 for s in self.seeds), "seeds", "give one or more non-negative integers")
        need(len(set(self.seeds)) == len(self.seeds), "seeds", "seeds must be distinct")
        for name in ("total_steps", "num_envs", "update_every", "eval_every", "eval_episodes", "checkpoint_every",
                     "buffer_size", "batch_size", "horizon", "message_dim", "attention_dim"):
            need(getattr(self, name) >= 1, name, "must be an integer >= 1")
        need(self.horizon >= 1, "horizon", "H must be >= 1")
        need(self.warmup_steps >= 0, "warmup_steps", "must be >= 0")
        need(self.eval_seed >= 0, "eval_seed", "must be >= 0")
        need(self.batch_size <= self.buffer_size, "batch_size", f"must not exceed buffer_size ({self.buffer_size})")
        need(0.0 <= self.gamma <= 1.0, "gamma", "must be in [0, 1]")
        need(0.0 <= self.polyak < 1.0, "polyak", "must be in [0, 1)")
        for name in ("actor_lr", "critic_lr", "predictor_lr"):
            need(self.__dict__[name] > 0.0, name, "a learning rate must be > 0")
        need(self.exploration_sigma >= 0.0, "exploration_sigma", "must be >= 0")
        need(self.dial_sigma >= 0.0, "dial_sigma", "must be >= 0")
        for name in ("hidden", "predictor_hidden", "action_predictor_hidden"):
            need(len(getattr(self, name)) >= 1 and all(h >= 1 for h in getattr(self, name)), name, "give one or more layer sizes >= 1")
        need(self.checkpoint_every % self.eval_every == 0, "checkpoint_every", f"must be a multiple of eval_every ({self.eval_every}) so a resumed run logs the same evaluations")
        need(self.threads is None or self.threads >= 1, "threads", "None or an integer >= 1")
        need(self.update_after is None or self.update_after >= 1, "update_after", "None (= batch_size) or an integer >= 1")
        need(self.action_reg >= 0.0, "action_reg", "must be >= 0 (0 = off)")
        self._check_device()
        need(self.grad_clip is None or self.grad_clip > 0.0, "grad_clip", "None (off) or a norm > 0")
        for name, allowed in CHOICES.items():
            need(getattr(self, name) in allowed, name, f"allowed: {', '.join(allowed)}")

    def _check_device(self) -> None:
        check_device(self.device)

    @property
    def min_replay_rows(self) -> int:
        """Stored rows per seed before the first gradient step (``update_after``, default ``batch_size``)."""
        return self.batch_size if self.update_after is None else self.update_after


#: the allowed values of every field that is a choice (checked by :meth:`TrainConfig.resolve`)
CHOICES: dict[str, tuple[str, ...]] = {
    "init": ("torch", "glorot"),
    "critic": ("joint", "own_others"),
    "actor_loss_actions": ("replay", "policy"),
    "adam_epsilon": ("torch", "tensorflow"),
    "target_message": ("target", "authors"),
    "recompute_action": ("previous", "current"),
    "warmup_messages": ("computed", "zero"),
    "updates_per_episode": ("fraction", "ceil"),
    "first_step_action": ("executed", "policy"),
    "action_predictor_heads": ("others", "authors"),
    "action_predictor_target": ("replay", "policy"),
    "rollout_action_input": ("imagined", "true"),
    "observation_predictor_output": ("linear", "tanh"),
    "predictor_loss_reduction": ("mean", "sum"),
}

#: where the paper is silent, the paper preset follows the authors' code: these fields, whose values
#: before round 2 (ROUND1_VALUES) were this project's own choices (the book's differences page)
PAPER_DECISIONS: dict[str, Any] = {
    "init": "glorot", "critic": "own_others", "adam_epsilon": "tensorflow", "target_message": "authors",
    "warmup_messages": "zero", "update_after": 1, "updates_per_episode": "ceil", "observation_predictor_output": "tanh",
}
#: the values of round 1, before these fields existed: a run folder whose config.json lacks a field
#: was trained with this value (:func:`is_core.runs.load_config` fills them in)
ROUND1_VALUES: dict[str, Any] = {
    "init": "torch", "critic": "joint", "adam_epsilon": "torch", "target_message": "target",
    "warmup_messages": "computed", "update_after": None, "updates_per_episode": "fraction",
    "observation_predictor_output": "linear",
}

#: every field that the "authors" preset changes from the paper's reading, with the authors' value
#: (../shared/testdata/AUTHORS_UPDATE.md; the book's page "Matching the authors' code")
AUTHORS_UPDATE: dict[str, Any] = {
    "init": "glorot", "critic": "own_others", "actor_loss_actions": "policy", "per_agent_gradients": True,
    "adam_epsilon": "tensorflow", "target_message": "authors", "recompute_action": "current",
    "reset_stored_message": False, "store_first_step": False, "warmup_messages": "zero", "update_after": 1,
    "updates_per_episode": "ceil", "imagination_gradient": True, "first_step_action": "policy",
    "action_predictor_heads": "authors", "action_predictor_target": "policy", "rollout_action_input": "true",
    "observation_predictor_output": "tanh", "predictor_loss_reduction": "sum",
}


def _convert(name: str, value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Union and type(None) in args:
        if value is None or (isinstance(value, str) and value.lower() == "none"):
            return None
        hint = next(a for a in args if a is not type(None))
    try:
        if hint is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "1", "yes", "false", "0", "no"):
                return value.lower() in ("true", "1", "yes")
            raise TypeError
        if hint is int:
            if isinstance(value, bool):
                raise TypeError
            if isinstance(value, float) and not value.is_integer():
                raise TypeError
            if isinstance(value, str):
                value = float(value) if any(c in value for c in ".eE") else int(value)
                if isinstance(value, float) and not value.is_integer():
                    raise TypeError
            return int(value)
        if hint is float:
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if hint is str:
            if not isinstance(value, str):
                raise TypeError
            return value
        if hint is tuple:
            if isinstance(value, str):
                value = [v for v in value.replace(",", " ").split()]
            if not isinstance(value, (list, tuple)):
                raise TypeError
            return tuple(_convert(name, v, int) for v in value)
    except (TypeError, ValueError):
        pass
    else:
        return value
    raise ValueError(f"{name}: {value!r} has the wrong type; expected {getattr(hint, '__name__', hint)}")


#: the paper's settings (Table 2 + the authors' code), and small ones for tests and CI
PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(),
    # The paper's settings with a denser evaluation (every 2,500 steps) for the short runs
    # stored with the book (book/results); everything else is the paper's.
    "book": TrainConfig(eval_every=2_500, checkpoint_every=10_000, progress=False, threads=1),
    # A configuration that shrinks the paper's budget so every scheme x environment runs for
    # real in seconds (tests, the ci book profile). Network sizes stay the paper's.
    "tiny": TrainConfig(total_steps=2_000, warmup_steps=500, eval_every=1_000, checkpoint_every=1_000,
                        buffer_size=5_000, batch_size=32, eval_episodes=2, progress=False),
}
# Round 1's reading of the paper (the defaults before the authors' update was matched), with which the
# first stored runs were made; kept so that those runs keep their recipe's name.
PRESETS["paper_r1"] = dataclasses.replace(PRESETS["paper"], **ROUND1_VALUES)
PRESETS["book_r1"] = dataclasses.replace(PRESETS["book"], **ROUND1_VALUES)
# The authors' code, detail by detail (AUTHORS_UPDATE), with the book's denser evaluation: the
# update that tests/test_authors_parity.py checks against the recording of their TensorFlow graph.
PRESETS["authors"] = dataclasses.replace(PRESETS["book"], **AUTHORS_UPDATE)
# The short-budget recipe (book/short_budget.md): the `paper` preset with the candidate of the
# short-budget study that met its bar, Lowe et al.'s penalty on the actors' pre-activations, no
# gradient step before the random warm-up's 10,000 steps are stored (update_after = warmup_steps)
# and one gradient step per 2 environment steps instead of 4, with the book's evaluation. The
# study's table (notebooks/short_budget.ipynb) is the measured reason.
SHORT_RECIPE: dict[str, Any] = {"action_reg": 1e-3, "update_after": 10_000, "update_every": 2}
PRESETS["short"] = dataclasses.replace(PRESETS["book"], **SHORT_RECIPE)
# The notebooks' default (CI) runs: the tiny budget with small networks, so that every figure
# notebook trains what it draws in seconds; the book and full profiles use "book"/"paper".
PRESETS["smoke"] = dataclasses.replace(PRESETS["tiny"], total_steps=1_000, threads=1, hidden=(32, 32), predictor_hidden=(32, 32),
                                      action_predictor_hidden=(32, 32))


for _name, _cfg in PRESETS.items():
    PRESETS[_name] = dataclasses.replace(_cfg, preset=_name)

#: fields that do not change the training maths (budget, evaluation, bookkeeping, machinery); every
#: other field is part of the recipe (see :func:`recipe_fields`)
NON_RECIPE_FIELDS = ("env", "scheme", "seeds", "total_steps", "eval_every", "eval_episodes", "eval_seed", "checkpoint_every",
                     "preset", "device", "threads", "progress", "horizon", "attention", "message_dim", "attention_dim")


def recipe_fields(cfg: TrainConfig) -> dict[str, Any]:
    """The fields of ``cfg`` that make its training maths (everything but :data:`NON_RECIPE_FIELDS`)."""
    return {k: v for k, v in cfg.to_dict().items() if k not in NON_RECIPE_FIELDS}


def check_device(device: str) -> None:
    """Refuse a device this machine cannot use, with a ValueError that says why and what to use."""
    import torch

    try:
        dev = torch.device(device)
    except RuntimeError as e:
        raise ValueError(f"device: {device!r} is not a torch device ({e}); e.g. cpu or cuda") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device: {device!r} is not available on this machine (torch.cuda.is_available() is False: "
                         f"no CUDA device or a CPU-only torch build); use device=cpu")


def recipe_name(cfg: TrainConfig) -> str:
    """The recipe of a run: ``""`` when its training maths are the paper preset's (``book`` is the
    paper's recipe with a denser evaluation, so it is ``""`` too), else the name of the first preset
    (in :data:`~is_core.config.PRESETS` order) whose maths it has, else the fields that differ from
    the paper's (``action_reg=0.001+grad_clip=0.5``, up to three of them), else
    ``custom-<hash of those fields>``."""
    fields = recipe_fields(cfg)
    if fields == recipe_fields(PRESETS["paper"]):
        return ""
    for name in PRESETS:
        if fields == recipe_fields(PRESETS[name]):
            return name
    import hashlib

    paper = recipe_fields(PRESETS["paper"])
    diff = {k: v for k, v in fields.items() if paper.get(k) != v}
    readable = "+".join(f"{k}={v if not isinstance(v, list) else '-'.join(map(str, v))}" for k, v in sorted(diff.items()))
    if len(diff) <= 3 and len(readable) <= 60:
        return readable
    return "custom-" + hashlib.sha256(json.dumps(diff, sort_keys=True, default=str).encode()).hexdigest()[:8]


def preset(name: str, **overrides) -> TrainConfig:
    """The named preset with ``overrides`` applied (validated when resolved)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
    return TrainConfig.from_dict(overrides, base=PRESETS[name])
