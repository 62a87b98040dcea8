# shellcheck shell=bash
# Sourced by scripts/build_book.sh and scripts/test.sh (not run on its own).
#
# Makes sure the project's virtual environment exists and is up to date:
#   * creates .venv with `python3 -m venv` when it is missing (PYTHON=... picks another
#     interpreter, IS_CORE_VENV=... another location);
#   * installs requirements.txt and the package itself (`pip install -e .`) whenever
#     requirements.txt or pyproject.toml changed since the last install (a stamp file
#     inside the venv records their hash), so a fresh clone and a stale venv both work;
#   * registers the venv's interpreter as the Jupyter kernel "python3" inside the venv
#     (`ipykernel install --sys-prefix`), so papermill and nbval run notebooks with it.
# Afterwards $ROOT is the repository root and $PY the venv's python.

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${IS_CORE_VENV:-$ROOT/.venv}"
PY="$VENV/bin/python"

if [ ! -x "$PY" ]; then
    echo "[_venv.sh] creating $VENV" >&2
    "${PYTHON:-python3}" -m venv "$VENV"
fi

_is_core_stamp="$(cat "$ROOT/requirements.txt" "$ROOT/pyproject.toml" | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$VENV/.is_core-install-stamp" 2>/dev/null || true)" != "$_is_core_stamp" ]; then
    echo "[_venv.sh] installing requirements.txt and is_core into $VENV" >&2
    "$PY" -m pip install --quiet --disable-pip-version-check -r "$ROOT/requirements.txt"
    "$PY" -m pip install --quiet --disable-pip-version-check -e "$ROOT"
    "$PY" -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (is_core)" >/dev/null
    echo "$_is_core_stamp" > "$VENV/.is_core-install-stamp"
elif [ ! -f "$VENV/share/jupyter/kernels/python3/kernel.json" ]; then
    "$PY" -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (is_core)" >/dev/null
fi
unset _is_core_stamp

# Notebooks and tests must find the venv's tools (jupyter-book, papermill) first.
export PATH="$VENV/bin:$PATH"
export JUPYTER_PREFER_ENV_PATH=1
