"""Message-generation schemes behind one interface (:mod:`is_core.schemes.base`)."""
from __future__ import annotations

from .base import Scheme, SchemeContext

_SCHEMES: dict[str, type] = {}


def register_scheme(cls: type) -> type:
    """Class decorator: make ``cls`` selectable by ``cls.name``."""
    if cls.name in _SCHEMES:
        raise ValueError(f"scheme {cls.name!r} is already registered")
    _SCHEMES[cls.name] = cls
    return cls


def registered_schemes() -> list[str]:
    return list(_SCHEMES)


def scheme_class(name: str) -> type:
    if name not in _SCHEMES:
        raise ValueError(f"unknown scheme {name!r}; allowed: {', '.join(_SCHEMES)}")
    return _SCHEMES[name]


from . import maddpg, intention_sharing, dial, tarmac, comm_oa, atoc, maddpg_p  # noqa: E402,F401  (registration)

__all__ = ["Scheme", "SchemeContext", "register_scheme", "registered_schemes", "scheme_class"]
