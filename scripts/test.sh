#!/usr/bin/env bash
# Run the whole test suite: pytest over tests/ (which includes the strict book build and
# the headless-browser checks) and every notebook with its default parameters under
# `pytest --nbval-lax`, in one pytest run so there is one summary and one exit code.
# The tests run in parallel worker processes (pytest-xdist, one per CPU; IS_CORE_TEST_WORKERS=N
# sets the number, 0 runs everything in this process); everything that executes the notebooks
# stays together in one worker (tests/conftest.py).
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -x -k book`.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
cd "$ROOT"

"$PY" -m pytest tests/ notebooks/ --nbval-lax --nbval-current-env \
    -n "${IS_CORE_TEST_WORKERS:-auto}" --dist loadgroup "$@"
