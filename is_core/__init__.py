"""is_core: reference reproduction of Intention Sharing (Kim, Park, Sung, ICLR 2021)."""
__version__ = "0.1.0"
