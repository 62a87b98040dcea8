#!/usr/bin/env bash
# Build the book: execute the notebooks with the `book` profile, then a strict
# jupyter-book build into _build/html. Extra arguments go to the notebook driver,
# e.g. `bash scripts/build_book.sh --profile ci` or `... --only environments -p num_envs 8`.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
cd "$ROOT"

"$PY" -m is_core.book --profile book "$@"
"$VENV/bin/jupyter-book" build . -W -n --keep-going
echo "[build_book.sh] open $ROOT/_build/html/index.html"
