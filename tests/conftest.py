"""Shared test settings."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # test helpers such as sanity_env
import torch

# The CI machine has 2 cores and the suite runs small tensors: one intra-op thread avoids
# oversubscription (two threads on a busy 2-core machine are many times slower).
torch.set_num_threads(1)
