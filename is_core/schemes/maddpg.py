"""MADDPG (Lowe et al. 2017): no messages. The policy reads its own observation only."""
from . import register_scheme
from .base import Scheme


@register_scheme
class NoCommunication(Scheme):
    """No channel: ``message_dim = extra_dim = 0``."""

    name = "maddpg"
