"""Shared test settings."""
import torch

# The CI machine has 2 cores and the suite runs small tensors: one intra-op thread avoids
# oversubscription (two threads on a busy 2-core machine are many times slower).
torch.set_num_threads(1)
