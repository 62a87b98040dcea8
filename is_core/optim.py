"""TensorFlow's Adam (``tf.train.AdamOptimizer`` / ``ApplyAdam``), for the authors' update.

PyTorch's Adam adds epsilon to the bias-corrected ``sqrt(v_hat)``; TensorFlow folds the bias
correction into the step size and adds epsilon to the raw ``sqrt(v)``::

    alpha_t = lr * sqrt(1 - beta2^t) / (1 - beta1^t)
    m <- m + (g - m) (1 - beta1);   v <- v + (g^2 - v) (1 - beta2)
    theta <- theta - alpha_t * m / (sqrt(v) + eps)

This is PyTorch's Adam with epsilon ``eps / sqrt(1 - beta2^t)`` (30 times ``eps`` at ``t = 1``), so
the two differ where ``sqrt(v_hat)`` is not large against that: tiny gradients move less here.
"""
from __future__ import annotations

import math

import torch


class TFAdam(torch.optim.Optimizer):
    """Adam with TensorFlow's epsilon form (see the module docstring); elementwise, so one
    instance over stacked member tensors is exactly one optimiser per member."""

    def __init__(self, params, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        if lr <= 0:
            raise ValueError(f"lr must be > 0, got {lr}")
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            beta1, beta2 = group["betas"]
            for p in params:
                st = self.state[p]
                if not st:
                    st["step"] = torch.zeros((), dtype=torch.float64)
                    st["exp_avg"] = torch.zeros_like(p)
                    st["exp_avg_sq"] = torch.zeros_like(p)
            steps = [self.state[p]["step"] for p in params]
            torch._foreach_add_(steps, 1.0)
            # every parameter of a group steps together; the count is mirrored on the host so that a
            # step reads nothing back (read once from the state after a load)
            t = group["t"] + 1.0 if "t" in group else float(steps[0])
            group["t"] = t
            grads = [p.grad for p in params]
            ms = [self.state[p]["exp_avg"] for p in params]
            vs = [self.state[p]["exp_avg_sq"] for p in params]
            torch._foreach_lerp_(ms, grads, 1.0 - beta1)
            torch._foreach_mul_(vs, beta2)
            torch._foreach_addcmul_(vs, grads, grads, value=1.0 - beta2)
            alpha = group["lr"] * math.sqrt(1.0 - beta2 ** t) / (1.0 - beta1 ** t)
            denom = torch._foreach_sqrt(vs)
            torch._foreach_add_(denom, group["eps"])
            torch._foreach_addcdiv_(params, ms, denom, value=-alpha)
