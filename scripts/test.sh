#!/usr/bin/env bash
# Run the whole test suite: pytest over tests/ (which includes the strict book build and
# the headless-browser checks) and every notebook with its default parameters under
# `pytest --nbval-lax`, in one pytest run so there is one summary and one exit code.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -x -k book`.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
cd "$ROOT"

"$PY" -m pytest tests/ notebooks/ --nbval-lax --nbval-current-env "$@"
