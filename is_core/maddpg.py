"""The MADDPG backbone every scheme shares (paper appendix A, section 4.3).

Per agent ``i`` (stacked over seeds and agents, member-major ``[S, N, B, F]``):

* a deterministic tanh actor ``mu_i(o_i, deliver(m^{t-1})_i)``;
* a centralized critic ``Q_i(o_1..o_N, a_1..a_N)`` that sees no message;
* target copies of both (the scheme's networks included), updated by polyak averaging.

The losses are small functions of tensors: :func:`td_target`, :func:`critic_loss` (eq. 9/14),
:func:`actor_loss` (eq. 10/15; through the recomputed messages also eq. 11) and
:func:`polyak_update`. :class:`MADDPG` wires them to the networks and optimisers.
"""
from __future__ import annotations

import copy

import torch
from torch import nn

from .nn import StackedLinear, StackedMLP, member_generators, reinitialise, stacked_linear
from .optim import TFAdam
from .schemes import scheme_class
from .schemes.base import SchemeContext, all_agents, gather_others, others_index


#: Options of every Adam of the learner. ``foreach=True`` (a few multi-tensor kernels instead of
#: a loop over the parameters) gives bitwise the same steps as torch's default CPU loop;
#: ``{"fused": True}`` is faster still but rounds differently (about 1 ulp).
ADAM_OPTIONS: dict = {"foreach": True}


def make_adam(params, lr: float, epsilon: str = "torch") -> torch.optim.Optimizer:
    """The learner's Adam: PyTorch's (``epsilon="torch"``, with :data:`ADAM_OPTIONS`) or
    TensorFlow's epsilon form (``epsilon="tensorflow"``, :class:`is_core.optim.TFAdam`)."""
    if epsilon == "tensorflow":
        return TFAdam(params, lr=lr)
    return torch.optim.Adam(params, lr=lr, **ADAM_OPTIONS)


# ----------------------------------------------------------------------------- losses
def td_target(reward: torch.Tensor, done: torch.Tensor, next_q: torch.Tensor, gamma: float) -> torch.Tensor:
    """``y = r + gamma * (1 - done) * Q'(x', a')``; ``done`` is 1 only at a true terminal state."""
    return reward + gamma * (1.0 - done) * next_q


def critic_loss(q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Eq. (9): ``E[(y - Q(x, a))^2]``; ``q, y[S,N,B,1] -> [S,N]`` (one value per member)."""
    return (y.detach() - q).pow(2).mean(dim=(-2, -1))


def actor_loss(q_own_action: torch.Tensor) -> torch.Tensor:
    """Eq. (10): minimise ``-Q_i(x, a_1.., mu_i(o_i, m), ..a_N)``; ``[S,N,B,1] -> [S,N]``."""
    return (-q_own_action).mean(dim=(-2, -1))


def action_penalty(pre_activation: torch.Tensor, weight: float) -> torch.Tensor:
    """``weight * E[u^2]`` of the actor's pre-tanh outputs ``u[S,N,B,A]`` -> ``[S,N]`` (``action_reg``)."""
    return weight * pre_activation.pow(2).mean(dim=(-2, -1))


@torch.no_grad()
def clip_member_gradients(params: list[torch.Tensor], max_norm: float) -> torch.Tensor:
    """Scale each member's gradient over ``params`` (stacked ``[S, N, ...]``) to an L2 norm of at most
    ``max_norm`` (``grad_clip``); returns the norms before clipping, ``[S, N]``."""
    norm = member_grad_norm(params)
    scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
    for p in params:
        p.grad.mul_(scale.view(*scale.shape, *([1] * (p.dim() - 2))))
    return norm


@torch.no_grad()
def polyak_update(target: list[torch.Tensor], online: list[torch.Tensor], polyak: float) -> None:
    """``target <- polyak * target + (1 - polyak) * online``, in place."""
    torch._foreach_lerp_(target, online, 1.0 - polyak)


def scale_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    """Identity forward; gradient multiplied by ``scale`` (eq. 11's 1/N over receivers)."""
    return x * scale + (x * (1.0 - scale)).detach()


def joint_actions_with_own(act: torch.Tensor, own: torch.Tensor) -> torch.Tensor:
    """For member ``i``: every agent's replay action except agent ``i``'s, which is ``own_i``.

    ``act[S,N,B,A]`` (replay), ``own[S,N,B,A]`` (policy outputs) -> ``[S,N,B,N*A]``.
    """
    s, n, b, a = act.shape
    eye = torch.eye(n, device=act.device, dtype=act.dtype).view(1, n, 1, n, 1)
    replay = act.permute(0, 2, 1, 3).unsqueeze(1)              # [S,1,B,N,A]
    mine = own.permute(0, 2, 1, 3).unsqueeze(1)                # [S,1,B,N,A]; slot i of member i is used
    return (eye * mine + (1.0 - eye) * replay).reshape(s, n, b, n * a)


def to_members(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Replay rows ``[S, B, N, F]`` -> member-major ``[S, N, B, F]``; flags ``[S, B, 1]`` -> ``[S, 1, B, 1]``.

    The fields are copied once into member-major memory, so that the networks read them
    without a copy per use."""
    out = {}
    for k, v in batch.items():
        out[k] = (v.transpose(1, 2) if v.dim() == 4 else (v.unsqueeze(1) if v.dim() == 3 and v.shape[-1] == 1 else v)).contiguous()
    out["reward"] = batch["reward"].transpose(1, 2).unsqueeze(-1)   # [S,N,B,1]
    return out


# ----------------------------------------------------------------------------- networks
class Agents(nn.Module):
    """The decentralised part: stacked actors plus the message scheme."""

    def __init__(self, ctx: SchemeContext):
        super().__init__()
        cfg = ctx.config
        self.scheme = scheme_class(cfg.scheme)(ctx)
        self.actor = StackedMLP(ctx.n_seeds, ctx.n_agents, ctx.obs_dim + self.scheme.extra_dim, cfg.hidden, ctx.action_dim, "tanh")
        self.actor.reset_parameters(member_generators(ctx.seeds, stream=1))

    def policy(self, obs: torch.Tensor, received: torch.Tensor, pre_activation: bool = False) -> torch.Tensor:
        """``a = mu(o, deliver(m^{t-1}, o))``: ``[S,N,B,O], [S,N,B,d_m] -> [S,N,B,A]``
        (``pre_activation``: the actor's output before its tanh)."""
        extra = self.scheme.deliver(received, obs)
        return self.actor(torch.cat([obs, extra], dim=-1) if extra.shape[-1] else obs, pre_activation=pre_activation)

    def send(self, obs: torch.Tensor, act: torch.Tensor, received: torch.Tensor, *, training: bool):
        return self.scheme.send(obs, act, received, self.policy, training=training)


class Critics(nn.Module):
    """Stacked centralized critics ``Q_i(o_1..o_N, a_1..a_N)``.

    ``critic="joint"``: one MLP on every observation and action (``hidden`` layers).
    ``critic="own_others"`` (the authors' code): ``relu(L1 [o_i, a_i])`` and
    ``relu(L2 [o_-i, a_-i])`` (the other agents' observations in index order, then their actions),
    both ``hidden[0]`` wide, concatenated and merged by the remaining hidden layers into ``Q``.
    """

    def __init__(self, ctx: SchemeContext):
        super().__init__()
        n, o, a = ctx.n_agents, ctx.obs_dim, ctx.action_dim
        cfg = ctx.config
        self.structure = cfg.critic
        if self.structure == "own_others":
            h = cfg.hidden[0]
            self.own = StackedLinear(ctx.n_seeds, n, o + a, h)
            self.others = StackedLinear(ctx.n_seeds, n, (n - 1) * (o + a), h)
            self.merge = StackedMLP(ctx.n_seeds, n, 2 * h, cfg.hidden[1:], 1, "none")
            gens = member_generators(ctx.seeds, stream=2)
            for layer in (self.own, self.others, *self.merge.layers):
                layer.reset_parameters(gens)
            self.register_buffer("others_idx", others_index(n), persistent=False)
        else:
            self.q = StackedMLP(ctx.n_seeds, n, n * (o + a), cfg.hidden, 1, "none")
            self.q.reset_parameters(member_generators(ctx.seeds, stream=2))

    def forward(self, obs: torch.Tensor, joint_act: torch.Tensor, *, detach_weights: bool = False) -> torch.Tensor:
        """``obs[S,N,B,O]`` and joint actions ``[S,1 or N,B,N*A]`` -> ``Q[S,N,B,1]``.

        ``detach_weights=True``: the critics as fixed functions of their input (the gradient
        reaches ``joint_act``, never the critics' weights), as the actor loss uses them."""
        if self.structure == "own_others":
            return self._two_branch(obs, joint_act, detach_weights)
        joint_obs = all_agents(obs)
        if joint_act.shape[1] != 1:
            joint_obs = joint_obs.expand(-1, joint_act.shape[1], -1, -1)
        return self.q(torch.cat([joint_obs, joint_act], dim=-1), detach_weights=detach_weights)

    def _two_branch(self, obs: torch.Tensor, joint_act: torch.Tensor, detach_weights: bool) -> torch.Tensor:
        s, n, b, _ = obs.shape
        acts = joint_act.reshape(s, joint_act.shape[1], b, n, -1).expand(s, n, b, n, -1).transpose(2, 3)  # [S,N(member),N(slot),B,A]
        members = torch.arange(n, device=obs.device)
        own_act = acts[:, members, members]                                            # [S,N,B,A]
        other_act = acts[:, members.unsqueeze(1), self.others_idx]                       # [S,N,N-1,B,A]
        other_act = other_act.permute(0, 1, 3, 2, 4).reshape(s, n, b, -1)
        w = (lambda t: t.detach()) if detach_weights else (lambda t: t)
        h_own = torch.relu(stacked_linear(torch.cat([obs, own_act], -1), w(self.own.weight), w(self.own.bias)))
        others_in = torch.cat([gather_others(obs, self.others_idx), other_act], -1)
        h_others = torch.relu(stacked_linear(others_in, w(self.others.weight), w(self.others.bias)))
        return self.merge(torch.cat([h_own, h_others], -1), detach_weights=detach_weights)


class MADDPG(nn.Module):
    """Networks, targets, optimisers and the update of one stacked (seeds x agents) learner."""

    def __init__(self, ctx: SchemeContext):
        super().__init__()
        cfg = ctx.config
        self.ctx, self.cfg = ctx, cfg
        self.agents = Agents(ctx)
        self.critics = Critics(ctx)
        if cfg.init != "torch":  # every linear layer of the learner, each from its own per-seed stream
            reinitialise(self.agents, ctx.seeds, cfg.init, stream=1000)
            reinitialise(self.critics, ctx.seeds, cfg.init, stream=2000)
        self.target_agents = copy.deepcopy(self.agents).requires_grad_(False)
        self.target_critics = copy.deepcopy(self.critics).requires_grad_(False)
        scheme = self.agents.scheme
        eps = cfg.adam_epsilon
        message_params = scheme.actor_parameters()
        if cfg.per_agent_gradients:
            # the authors' N actor optimisers: agent i's own policy, and (all of) the message
            # parameters once per receiver i, each receiver with its own Adam state
            self.actor_optimizer = make_adam(self.agents.actor.parameters(), cfg.actor_lr, eps)
            self.message_optimizers = [make_adam(message_params, cfg.actor_lr, eps) for _ in range(ctx.n_agents)] if message_params else []
        else:
            self.actor_optimizer = make_adam(list(self.agents.actor.parameters()) + message_params, cfg.actor_lr, eps)
            self.message_optimizers = []
        self.critic_optimizer = make_adam(self.critics.parameters(), cfg.critic_lr, eps)
        aux = scheme.auxiliary_parameters()
        self.aux_optimizer = make_adam(aux, cfg.predictor_lr, eps) if aux else None
        self._compiled_losses = None
        self._online = [p for p in list(self.agents.parameters()) + list(self.critics.parameters())]
        self._target = [p for p in list(self.target_agents.parameters()) + list(self.target_critics.parameters())]

    @property
    def scheme(self):
        return self.agents.scheme

    def recompute_messages(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict]:
        """``m^{t-1}`` from the stored ``o^{t-1}, a^{t-1}, m^{t-2}`` with the current parameters (zero at t = 0).

        ``recompute_action="current"`` feeds ``a^t`` in place of ``a^{t-1}`` (the authors' slip)."""
        act = b["act"] if self.cfg.recompute_action == "current" else b["act_prev"]
        m_prev, extras = self.agents.send(b["obs_prev"], act, b["msg_pp"], training=True)
        return m_prev * (1.0 - b["first"]), extras

    def losses(self, b: dict[str, torch.Tensor], m_prev: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Every loss of one gradient step on the member-major batch ``b`` (see :func:`to_members`);
        each loss is ``[S, N]``, one value per member. ``m_prev``: the recomputed ``m^{t-1}`` when the
        caller already has it (default: :meth:`recompute_messages`)."""
        cfg, n = self.cfg, self.ctx.n_agents
        if m_prev is None:
            m_prev, _ = self.recompute_messages(b)
        with torch.no_grad():
            if cfg.target_message == "authors":  # the target policy reads the online m^{t-1}
                m_next = m_prev.detach()
            else:
                m_next, _ = self.target_agents.send(b["obs"], b["act"], m_prev.detach(), training=True)
            next_act = self.target_agents.policy(b["next_obs"], m_next)
            next_q = self.target_critics(b["next_obs"], all_agents(next_act))
            y = td_target(b["reward"], b["done"], next_q, cfg.gamma)
        q = self.critics(b["obs"], all_agents(b["act"]))
        out = {"critic_loss": critic_loss(q, y)}
        if self.scheme.differentiable:
            received = m_prev if cfg.per_agent_gradients else scale_gradient(m_prev, 1.0 / n)
        else:
            received = m_prev.detach()
        if cfg.action_reg > 0:
            own_pre = self.agents.policy(b["obs"], received, pre_activation=True)
            own = torch.tanh(own_pre)
        else:
            own = self.agents.policy(b["obs"], received)
        # the actor loss trains the actors only: the critics' weights are constants here
        if cfg.actor_loss_actions == "policy":
            # every agent's current action; with one summed loss the others' are constants for member i
            joint = all_agents(own) if cfg.per_agent_gradients else joint_actions_with_own(own.detach(), own)
        else:
            joint = joint_actions_with_own(b["act"], own)
        q_pi = self.critics(b["obs"], joint, detach_weights=True)
        out["actor_loss"] = actor_loss(q_pi)
        if cfg.action_reg > 0:  # Lowe et al.'s p_reg: keeps the pre-activations (and tanh') away from saturation
            out["actor_loss"] = out["actor_loss"] + action_penalty(own_pre, cfg.action_reg)
        policy_actions = own if cfg.per_agent_gradients else own.detach()
        aux = self.scheme.auxiliary_loss(b, policy=self.agents.policy, critic=self.critics, messages_prev=m_prev.detach(),
                                         policy_actions=policy_actions)
        if aux is not None:
            out["auxiliary_loss"], metrics = aux
            out.update(metrics)
        out["q_mean"] = q.detach().mean(dim=(-2, -1))
        return out

    def _summed_losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """:meth:`losses` and their sum over members and groups (what one backward pass differentiates)."""
        out = self.losses(b)
        total = out["critic_loss"].sum() + out["actor_loss"].sum()
        if self.aux_optimizer is not None:
            total = total + out["auxiliary_loss"].sum()
        return total, out

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One gradient step of critics, actors (+ message parameters) and auxiliary networks, then polyak.

        All three losses are computed with the parameters before the step; each loss is
        differentiated only with respect to its own parameter group (so the actor loss leaves
        the critics untouched), then the three Adam steps run and the targets follow.
        Where the scheme is known to keep the groups apart (:data:`SINGLE_BACKWARD_SCHEMES`:
        no loss reaches another group's parameters once the critics are constants in the actor
        loss), the three gradients come from one backward pass of the summed losses: the same
        gradients, bit for bit, from one traversal of the graph instead of three.
        """
        b = to_members(batch)
        if self.cfg.per_agent_gradients:
            return self._update_per_agent(b)
        optimizers = [o for o in (self.critic_optimizer, self.actor_optimizer, self.aux_optimizer) if o is not None]
        if self.single_backward:
            params = [p for o in optimizers for g in o.param_groups for p in g["params"]]
            if self.compile_mode is not None:
                if self._compiled_losses is None:
                    self._compiled_losses = torch.compile(self._summed_losses, mode=self.compile_mode, dynamic=False)
                total, out = self._compiled_losses(b)
            else:
                total, out = self._summed_losses(b)
            _set_grads(params, torch.autograd.grad(total, params, allow_unused=True))
        else:
            out = self.losses(b)
            losses = [out["critic_loss"], out["actor_loss"]] + ([out["auxiliary_loss"]] if self.aux_optimizer is not None else [])
            for loss, opt in zip(losses, optimizers):
                params = [p for g in opt.param_groups for p in g["params"]]
                # members are independent: summing keeps each member's own gradient
                _set_grads(params, torch.autograd.grad(loss.sum(), params, allow_unused=True))
        out["actor_grad_norm"] = member_grad_norm(list(self.agents.actor.parameters()))
        self._clip_gradients()
        for opt in optimizers:
            opt.step()
        polyak_update(self._target, self._online, self.cfg.polyak)
        return {k: v.detach() for k, v in out.items() if torch.is_tensor(v)}

    def _update_per_agent(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The authors' update (``per_agent_gradients``): every gradient from the weights before the
        step, each agent's parameters moved by its own loss only, then all Adam steps, then polyak.

        Their code has one Adam per (agent, network). Elementwise Adams over stacked members are
        the same thing, so one optimiser serves a network of all agents, provided agent ``i``'s
        slice gets the gradient of agent ``i``'s loss alone: agent ``j``'s actor loss reaches agent
        ``i``'s policy too (through ``Q_j``'s input ``mu_i`` and through ``i``'s recomputed message),
        and the authors never apply that part. The message parameters are in every agent's actor
        optimiser there, so they take one Adam step per receiver ``l`` with the gradient of
        ``l``'s actor loss and ``l``'s own Adam state. Per-agent gradients come from one batched
        backward pass (``is_grads_batched``: a vmap over the one-hot output gradients)."""
        out, message_grads = self.per_agent_gradients(b)
        out["actor_grad_norm"] = member_grad_norm(list(self.agents.actor.parameters()))
        self._clip_gradients()
        self.critic_optimizer.step()
        self.actor_optimizer.step()
        if self.aux_optimizer is not None:
            self.aux_optimizer.step()
        message_params = self.scheme.actor_parameters()
        for opt, grads in zip(self.message_optimizers, message_grads):  # one step per receiver, in agent order
            _set_grads(message_params, grads)
            opt.step()
        polyak_update(self._target, self._online, self.cfg.polyak)
        return {k: v.detach() for k, v in out.items() if torch.is_tensor(v)}

    def per_agent_gradients(self, b: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], list[list[torch.Tensor]]]:
        """The losses of :meth:`losses` on ``b``, and the gradients of :meth:`_update_per_agent`: sets
        ``.grad`` of every critic, actor and auxiliary parameter and returns the message parameters'
        gradients per receiver, ``grads[l][k]`` for receiver ``l`` and ``scheme.actor_parameters()[k]``.

        How (all from one forward pass): the separable losses (critics; the observation predictor)
        take one plain backward pass. The per-agent losses take a batched one (a vmap over one-hot
        output gradients, ``is_grads_batched``) over the graph *after* the recomputed message
        ``m~``, with ``m~`` cut off as a leaf; the message graph behind ``m~`` is then traversed with
        those rows' ``dloss/dm~`` as output gradients: once per receiver for the message parameters
        (their part of the graph is only the last layers), and once per loss group for the per-agent
        parameters inside it. That last step uses that each sender's message depends on the sender's
        own per-agent parameters only (``Scheme.messages_per_sender``), so that every sender's slot
        can carry its own agent's loss; schemes without that property take the batched backward
        through the whole graph instead."""
        n = self.ctx.n_agents
        scheme = self.scheme
        split = scheme.differentiable and scheme.messages_per_sender
        m_graph, _ = self.recompute_messages(b)
        m_in = m_graph.detach().requires_grad_(True) if split else m_graph
        out = self.losses(b, m_prev=m_in)
        aux_groups = scheme.auxiliary_loss_groups() if self.aux_optimizer is not None else []
        # separable losses (agent i's loss touches only agent i's parameters): one plain backward
        shared = [(out["critic_loss"], list(self.critics.parameters()))]
        shared += [(out[k], ps) for k, ps, per_agent in aux_groups if not per_agent]
        params = [p for _, ps in shared for p in ps]
        _set_grads(params, torch.autograd.grad(sum(l.sum() for l, _ in shared), params, allow_unused=True, retain_graph=True))
        # per-agent losses: row r * n + l of the batched backward is d(loss r of agent l)/d(inputs)
        message_params = scheme.actor_parameters() if self.message_optimizers else []
        rows = [(out["actor_loss"], list(self.agents.actor.parameters()))]
        rows += [(out[k], ps) for k, ps, per_agent in aux_groups if per_agent]
        outputs = torch.stack([loss[:, l].sum() for loss, _ in rows for l in range(n)])
        own_params = list(dict.fromkeys(p for _, ps in rows for p in ps))
        inputs = list(dict.fromkeys(own_params + message_params)) + ([m_in] if split else [])
        eye = torch.eye(len(outputs), device=outputs.device, dtype=outputs.dtype)
        grads = _rows_grad(outputs, inputs, eye, retain_graph=split)
        batched = {id(p): g for p, g in zip(inputs, grads)}
        agents = torch.arange(n, device=outputs.device)
        through_messages: dict[int, torch.Tensor] = {}
        if split and batched[id(m_in)] is not None:
            dm = batched[id(m_in)]                                     # [R*n, S, N, B, d_m]
            if message_params:  # every receiver's actor loss, through every sender's message
                g = _rows_grad(m_graph, message_params, dm[:n], retain_graph=True)
                for p, gp in zip(message_params, g):
                    if gp is not None:
                        batched[id(p)] = gp if batched[id(p)] is None else batched[id(p)] + gp
            # per loss group r: sender k's slot carries d(loss r of agent k)/dm~_k
            own_slots = torch.stack([dm[r * n + agents, :, agents].transpose(0, 1) for r in range(len(rows))])
            g = _rows_grad(m_graph, own_params, own_slots, retain_graph=False)
            group_of = {id(p): r for r, (_, ps) in enumerate(rows) for p in ps}
            through_messages = {id(p): gp[group_of[id(p)]] for p, gp in zip(own_params, g) if gp is not None}
        for r, (_, ps) in enumerate(rows):
            for p in ps:  # agent l's slice (axis 1) from row r * n + l
                g = batched[id(p)]
                grad = torch.zeros_like(p) if g is None else g[r * n + agents, :, agents].transpose(0, 1).contiguous()
                p.grad = grad + through_messages[id(p)] if id(p) in through_messages else grad
        zeros = lambda p: torch.zeros_like(p)
        message_grads = [[zeros(p) if batched[id(p)] is None else batched[id(p)][l] for p in message_params]
                         for l in range(len(self.message_optimizers))]
        return out, message_grads

    def _clip_gradients(self) -> None:
        """``grad_clip``: each member's actor and critic gradients to at most that norm."""
        if self.cfg.grad_clip is not None:
            clip_member_gradients(list(self.agents.actor.parameters()), self.cfg.grad_clip)
            clip_member_gradients(list(self.critics.parameters()), self.cfg.grad_clip)

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser by name (for checkpoints)."""
        named = {"actor_optimizer": self.actor_optimizer, "critic_optimizer": self.critic_optimizer, "aux_optimizer": self.aux_optimizer}
        named.update({f"message_optimizer_{l}": o for l, o in enumerate(self.message_optimizers)})
        return {k: v for k, v in named.items() if v is not None}

    @property
    def single_backward(self) -> bool:
        # with a differentiable rollout or the policies as eq. 12's target, the losses reach each
        # other's parameter groups, so each group needs its own backward pass
        crossing = self.cfg.imagination_gradient or self.cfg.action_predictor_target == "policy"
        return SINGLE_BACKWARD and self.scheme.name in SINGLE_BACKWARD_SCHEMES and not crossing

    @property
    def compile_mode(self) -> str | None:
        """The ``torch.compile`` mode of the update's losses, or ``None`` (eager); see :data:`COMPILE_MODE`."""
        return COMPILE_MODE if self.single_backward else None


@torch.no_grad()
def member_grad_norm(params: list[torch.Tensor]) -> torch.Tensor:
    """``[S, N]``: the L2 norm of each member's gradient over ``params`` (stacked ``[S, N, ...]``)."""
    return torch.stack([p.grad.pow(2).flatten(2).sum(-1) for p in params]).sum(0).sqrt()


def _rows_grad(outputs: torch.Tensor, inputs: list[torch.Tensor], grad_outputs: torch.Tensor, retain_graph: bool) -> list:
    """``[d(sum(outputs * grad_outputs[r]))/d(input) for every row r]`` stacked per input (``None`` where
    unused): the vector-Jacobian products of the rows of ``grad_outputs``, by vmap
    (``is_grads_batched``) when :data:`BATCHED_ROWS`, else one backward pass per row."""
    if BATCHED_ROWS:
        return list(torch.autograd.grad(outputs, inputs, grad_outputs=grad_outputs, is_grads_batched=True,
                                        allow_unused=True, retain_graph=retain_graph))
    rows = [torch.autograd.grad(outputs, inputs, grad_outputs=g, allow_unused=True, retain_graph=retain_graph or r < len(grad_outputs) - 1)
            for r, g in enumerate(grad_outputs)]
    return [None if rows[0][k] is None else torch.stack([row[k] if row[k] is not None else torch.zeros_like(rows[0][k]) for row in rows])
            for k in range(len(inputs))]


#: how :meth:`MADDPG.per_agent_gradients` takes its rows of vector-Jacobian products: one vmapped
#: backward pass (``True``) or one backward pass per row
BATCHED_ROWS = True


def _set_grads(params: list[torch.Tensor], grads) -> None:
    for p, g in zip(params, grads):
        p.grad = g if g is not None else torch.zeros_like(p)


#: Schemes whose losses touch only their own parameter group (``tests/test_reference_equivalence.py``
#: checks it), so one backward pass of the summed losses gives every group's gradient; the other
#: schemes take one ``torch.autograd.grad`` per group.
SINGLE_BACKWARD_SCHEMES = frozenset({"maddpg", "is"})
#: Switch for the single backward pass (``False``: always one pass per group).
SINGLE_BACKWARD = True
#: ``torch.compile`` mode (e.g. ``"default"``) for the losses of :meth:`MADDPG.update` (forward,
#: and through AOTAutograd the backward; read at every update of a scheme in
#: :data:`SINGLE_BACKWARD_SCHEMES`) and for the policy and messages of
#: :meth:`is_core.train.Trainer.collect` (read when the trainer is built); ``None`` runs eager.
#: Off by default: on the 2-core CPU of ``book/performance.md`` it paid for one IS seed only,
#: not for MADDPG or ten stacked seeds (``python -m is_core.bench --ablations --compile``), costs minutes of compilation, and rounds
#: differently from eager (relative 1e-5 after one update).
COMPILE_MODE: str | None = None
