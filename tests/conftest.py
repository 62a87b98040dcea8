"""Shared test settings."""
import os
import sys
from pathlib import Path

# The CI machine has 2 cores and the suite runs small tensors: one intra-op thread avoids
# oversubscription (two threads on a busy 2-core machine are many times slower). The
# variables are set before torch is imported, so that every process the tests start inherits
# them too: the Jupyter kernels of nbval and of the book's notebook driver, sweep workers.
# Without them a kernel ran with two threads beside the other test worker: measured with one
# training job on the other core, the message-ablation notebook took 100 s instead of 10 s.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).parent))  # test helpers such as sanity_env
import torch

torch.set_num_threads(1)


# Under pytest-xdist (scripts/test.sh runs `-n auto --dist loadgroup`): everything that executes
# the notebooks (nbval over notebooks/, the strict book build, the papermill checks) shares the
# run folder runs/notebooks and the Jupyter kernel set-up, so it all runs in one worker, in
# order; every other test is distributed over the workers.
NOTEBOOK_GROUP = "notebooks"
_NOTEBOOK_FILES = {"test_book.py", "test_notebooks_papermill.py"}


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        path = Path(str(item.fspath))
        if path.suffix == ".ipynb" or path.name in _NOTEBOOK_FILES:
            item.add_marker(pytest.mark.xdist_group(NOTEBOOK_GROUP))
