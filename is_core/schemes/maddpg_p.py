"""MADDPG-p (paper appendix C): no communication; the policy also reads its own imagined trajectory.

Each agent owns an ITGM (:class:`~is_core.schemes.intention_sharing.ImaginedTrajectoryModule`,
the same action and observation predictors as IS, trained by the same eqs. 12-13 on replay
data). Nothing is sent to anyone else.

How it fits the one message interface: MADDPG-p's "message" ``m_i^t`` is agent ``i``'s own
flattened imagined trajectory rolled out from ``(o_i^t, a_i^t)`` (``H`` steps of ``O + A``
numbers, stop-gradient), and :meth:`MADDPGp.deliver` hands every agent its *own* slot only. So
the policy at ``t`` reads ``(o_i^t, tau_i)`` with ``tau_i`` the trajectory imagined at ``t - 1``:

* it is exactly what IS computes before its attention module, with the same timing (IS's
  message at ``t`` is also built from the trajectory rolled out at ``t - 1``); MADDPG-p differs
  from IS only in *who* reads the trajectory (only its owner) and in the missing attention
  encoding, which is the comparison appendix C makes ("sharing intention" vs "having a
  prediction of the future");
* a trajectory from ``o^t`` would need ``a^t`` as its first step, which is the very action the
  policy is about to choose from it (circular); the IS rollout starts at the executed action;
* the replay, the update's recomputation of ``m^{t-1}`` with the current predictors and policy,
  the zero input at ``t = 0`` and the evaluation recorder all work unchanged.

Inside the rollout the policy reads its received input ``m^{t-1}`` of the send step, here the
agent's own previous trajectory, fixed over the rollout (footnote 1 of the paper, as in IS).
Stop-gradient: the rollout runs under ``no_grad`` (``differentiable = False``), so the actor loss
does not reach the predictors, which learn only from eqs. 12-13.
"""
from __future__ import annotations

from . import register_scheme
from .base import Scheme, SchemeContext
from .intention_sharing import ImaginedTrajectoryModule

_ITGM_STREAM = 500


@register_scheme
class MADDPGp(Scheme):
    """MADDPG-p: the own stop-gradient imagined trajectory of ``t - 1`` as extra policy input."""

    name = "maddpg_p"
    differentiable = False

    def __init__(self, ctx: SchemeContext):
        super().__init__(ctx)
        self.horizon = ctx.config.horizon
        self.step_dim = ctx.obs_dim + ctx.action_dim
        self.itgm = ImaginedTrajectoryModule(ctx)
        self.reset_parameters(ctx.seeds)

    @property
    def message_dim(self) -> int:
        return self.horizon * self.step_dim

    @property
    def extra_dim(self) -> int:
        return self.horizon * self.step_dim

    def reset_parameters(self, seeds) -> None:
        self.itgm.reset_parameters(seeds, stream=_ITGM_STREAM)

    def deliver(self, messages, obs):
        return messages.detach()  # slot i of agent i: its own trajectory only

    def send(self, obs, act, received, policy, *, training):
        trajectory = self.itgm.rollout(obs, act, received, policy)  # [S,N,B,H,O+A], no grad
        s, n, b = obs.shape[:3]
        return trajectory.reshape(s, n, b, self.horizon * self.step_dim), {"trajectory": trajectory}

    def auxiliary_loss(self, batch, *, policy, critic=None, messages_prev=None, policy_actions=None):
        return self.itgm.loss(batch["obs"], batch["act"], batch["next_obs"], batch["done"], policy_actions)

    def auxiliary_loss_groups(self):
        return self.itgm.loss_groups()

    def auxiliary_parameters(self):
        return list(self.itgm.parameters())

    def actor_parameters(self):
        return []
