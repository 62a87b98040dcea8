"""Stacked networks: every agent's (and every seed's) copy of a network in one module.

A *member* is one (seed, agent) pair. Weights carry two leading member axes ``[S, N]`` and a
forward pass is one batched matmul per layer, with no Python loop over agents or seeds.
Inputs are laid out member-major, ``x[S, N, B, F]`` (``S`` seeds, ``N`` agents, ``B`` batch);
an input shared by all agents of a seed may be given as ``[S, 1, B, F]`` and is broadcast.

Each member's parameters are its own slice of the stacked tensor, so any elementwise
optimiser (Adam included) applied to the stacked tensor is exactly the same as applying it
to each member separately, provided the loss is a *sum* over members.

Initialisation follows :class:`torch.nn.Linear` (uniform in ``+-1/sqrt(fan_in)`` for
weights and biases), drawn per seed from that seed's generator, so seed ``s`` starts from
the same weights whether it trains alone or stacked with others.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


class StackedLinear(nn.Module):
    """``y[s, i] = x[s, i] @ W[s, i] + b[s, i]`` for every member ``(s, i)``.

    ``weight[S, N, in, out]``, ``bias[S, N, 1, out]`` (or no bias).
    """

    def __init__(self, n_seeds: int, n_agents: int, in_features: int, out_features: int, bias: bool = True):
        super().__init__()
        self.n_seeds, self.n_agents = n_seeds, n_agents
        self.in_features, self.out_features = in_features, out_features
        self.weight = nn.Parameter(torch.empty(n_seeds, n_agents, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n_seeds, n_agents, 1, out_features)) if bias else None

    def reset_parameters(self, generators: Sequence[torch.Generator], init: str = "torch") -> None:
        """Draw every seed's slice from ``generators[s]`` (on CPU, then copied to the device).

        ``init="torch"``: :class:`torch.nn.Linear`'s default (weights and biases uniform in
        ``+-1/sqrt(fan_in)``); ``init="glorot"``: glorot-uniform weights in
        ``+-sqrt(6 / (fan_in + fan_out))`` and zero biases (TensorFlow's ``tf.layers.dense``).
        """
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        if init == "glorot":
            bound = math.sqrt(6.0 / (self.in_features + self.out_features))
        else:
            bound = 1.0 / math.sqrt(self.in_features) if self.in_features > 0 else 0.0
        with torch.no_grad():
            for s, g in enumerate(generators):
                w = torch.rand(self.n_agents, self.in_features, self.out_features, generator=g, dtype=torch.float64)
                self.weight[s].copy_((2 * w - 1) * bound)
                if self.bias is not None:
                    if init == "glorot":
                        self.bias[s].zero_()
                    else:
                        b = torch.rand(self.n_agents, 1, self.out_features, generator=g, dtype=torch.float64)
                        self.bias[s].copy_((2 * b - 1) * bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x[S, N or 1, B, in] -> [S, N, B, out]`` (more batch axes after ``B`` are allowed)."""
        return stacked_linear(x, self.weight, self.bias)

    def extra_repr(self) -> str:
        return f"members=[{self.n_seeds}, {self.n_agents}], in={self.in_features}, out={self.out_features}, bias={self.bias is not None}"


#: the initialisations :meth:`StackedLinear.reset_parameters` knows (the config field ``init``)
INITS = ("torch", "glorot")


def reinitialise(module: nn.Module, seeds: Sequence[int], init: str, stream: int) -> None:
    """Re-draw every :class:`StackedLinear` inside ``module`` with ``init``, each layer from its own
    per-seed stream (numbered by its position in ``module``), so that a seed's weights do not
    depend on the other seeds stacked with it."""
    layers = [m for m in module.modules() if isinstance(m, StackedLinear)]
    for k, layer in enumerate(layers):
        layer.reset_parameters(member_generators(seeds, stream + k), init=init)


_ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "none": None, "sigmoid": torch.sigmoid}


class StackedMLP(nn.Module):
    """An MLP per member: ``in -> hidden... (ReLU) -> out (output activation)``.

    ``forward(x[S, N or 1, B, in]) -> [S, N, B, out]``.
    """

    def __init__(self, n_seeds: int, n_agents: int, in_features: int, hidden: Sequence[int], out_features: int,
                 out_activation: str = "none"):
        super().__init__()
        if out_activation not in _ACTIVATIONS:
            raise ValueError(f"out_activation must be one of {sorted(_ACTIVATIONS)}, got {out_activation!r}")
        sizes = [in_features, *hidden, out_features]
        self.layers = nn.ModuleList(StackedLinear(n_seeds, n_agents, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out_activation = out_activation
        self._out = _ACTIVATIONS[out_activation]

    def reset_parameters(self, generators: Sequence[torch.Generator]) -> None:
        for layer in self.layers:
            layer.reset_parameters(generators)

    def forward(self, x: torch.Tensor, detach_weights: bool = False, pre_activation: bool = False) -> torch.Tensor:
        """``x[S, N or 1, B, in] -> [S, N, B, out]``.

        ``detach_weights=True`` uses the weights as constants: the output still carries the
        gradient to ``x``, but no gradient reaches the weights (how the actor loss uses the critic).
        ``pre_activation=True`` returns the last layer's output before the output activation.
        """
        s, n = x.shape[0], self.layers[0].n_agents
        batch_shape = x.shape[2:-1]
        h = _member_rows(x, n)  # reshaped once; then one batched matmul per layer
        last = len(self.layers) - 1
        for k, layer in enumerate(self.layers):
            w, b = layer.weight, layer.bias
            if detach_weights:
                w, b = w.detach(), (b.detach() if b is not None else None)
            h = _members_matmul(h, w, b)
            if k < last:
                h = torch.relu_(h)  # in place on the fresh GEMM output: its backward needs only the GEMM's inputs
        if self._out is not None and not pre_activation:
            h = self._out(h)
        return h.reshape(s, n, *batch_shape, h.shape[-1])


def _member_rows(x: torch.Tensor, n: int) -> torch.Tensor:
    """``x[S, N or 1, *B, in]`` -> ``[S*N, rows, in]``; a shared input (``1``) is copied to every member."""
    s, f = x.shape[0], x.shape[-1]
    return (x if x.shape[1] == n else x.expand(s, n, *x.shape[2:])).reshape(s * n, -1, f)


def _members_matmul(h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """``h[S*N, rows, in] @ W[S*N, in, out] + b`` for every member, as one batched GEMM."""
    g, fi, fo = h.shape[0], weight.shape[-2], weight.shape[-1]
    w = weight.reshape(g, fi, fo)
    return torch.baddbmm(bias.reshape(g, 1, fo), h, w) if bias is not None else torch.bmm(h, w)


def stacked_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """:class:`StackedLinear`'s product: ``x[S, N or 1, *B, in]``, ``weight[S, N, in, out]`` -> ``[S, N, *B, out]``."""
    s, n = weight.shape[0], weight.shape[1]
    return _members_matmul(_member_rows(x, n), weight, bias).reshape(s, n, *x.shape[2:-1], weight.shape[-1])


def member_generators(seeds: Sequence[int], stream: int) -> list[torch.Generator]:
    """One CPU generator per seed for initialising network number ``stream`` of that seed."""
    gens = []
    for s in seeds:
        g = torch.Generator()
        g.manual_seed((int(s) * 1_000_003 + 7919 * int(stream)) % (2**63 - 1))
        gens.append(g)
    return gens


def select_members(module: nn.Module, seeds: Sequence[int]) -> dict[str, torch.Tensor]:
    """State dict of ``module`` restricted to the seed positions ``seeds`` (axis 0 of every tensor)."""
    idx = torch.as_tensor(list(seeds), dtype=torch.long)
    return {k: v.index_select(0, idx.to(v.device)).clone() for k, v in module.state_dict().items()}
