"""Batched multi-agent environments (predator-prey, cooperative navigation, traffic junction).

The contract is documented once, in :mod:`is_core.envs.base`. Build an environment with
:func:`make` from a registered id (:func:`registered_ids` lists them).
"""
from .base import BatchedEnv, EnvSpec, make, parse_id, register, registered_ids, spec
from . import predator_prey, cooperative_navigation, traffic_junction  # noqa: F401  (registration)

__all__ = ["BatchedEnv", "EnvSpec", "make", "parse_id", "register", "registered_ids", "spec"]
