"""The notebook driver: parameters reach the notebooks, and bad requests are refused.

Executing ``notebooks/environments.ipynb`` with different ``-p`` overrides must change
what it computes (the table it prints, the parameters papermill injected); unknown
notebooks, unknown parameters and values of the wrong type must be refused before
anything runs, with a message that names what is allowed.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from is_core import book

ROOT = Path(__file__).resolve().parents[1]


def _run_driver(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "is_core.book", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def _outputs(nb_path: Path) -> list[str]:
    """Every text output of the executed notebook (stream text and text/plain results)."""
    nb = json.loads(nb_path.read_text(encoding="utf-8"))
    texts = []
    for cell in nb["cells"]:
        for out in cell.get("outputs", []):
            if "text" in out:
                texts.append("".join(out["text"]))
            plain = out.get("data", {}).get("text/plain")
            if plain:
                texts.append("".join(plain))
    return texts


def _injected(nb_path: Path) -> str:
    nb = json.loads(nb_path.read_text(encoding="utf-8"))
    cells = [c for c in nb["cells"] if "injected-parameters" in c.get("metadata", {}).get("tags", [])]
    return "".join(cells[0]["source"]) if cells else ""


# ------------------------------------------------------------------------------ execution
@pytest.fixture(scope="module")
def two_runs(tmp_path_factory) -> tuple[Path, Path]:
    out_a = tmp_path_factory.mktemp("run-a")
    out_b = tmp_path_factory.mktemp("run-b")
    a = _run_driver("--profile", "ci", "--only", "environments", "--output-dir", str(out_a),
                    "-p", "env_ids", "[PP-N2-v0]", "-p", "num_envs", "4", "-p", "trail_steps", "3")
    assert a.returncode == 0, a.stderr[-6000:]
    b = _run_driver("--profile", "ci", "--only", "environments", "--output-dir", str(out_b),
                    "-p", "env_ids", "[CN-N3-v0, TJ-N3-v0]", "-p", "num_envs", "8", "-p", "environments.seed", "3")
    assert b.returncode == 0, b.stderr[-6000:]
    return out_a / "environments.ipynb", out_b / "environments.ipynb"


def test_overrides_are_injected(two_runs):
    a, b = two_runs
    assert "num_envs = 4" in _injected(a) and 'env_ids = ["PP-N2-v0"]' in _injected(a)
    assert "num_envs = 8" in _injected(b) and "seed = 3" in _injected(b)


def test_overrides_change_what_the_notebook_computes(two_runs):
    a, b = (" ".join(_outputs(p)) for p in two_runs)
    assert "1 environments" in a and "PP-N2-v0" in a
    assert "CN-N3-v0" not in a and "TJ-N3-v0" not in a
    assert "2 environments" in b and "CN-N3-v0" in b and "TJ-N3-v0" in b
    assert "PP-N2-v0" not in b
    assert "all checks passed" in a and "all checks passed" in b


# ------------------------------------------------------------------------------ refusals
def test_unknown_notebook_is_refused():
    with pytest.raises(book.DriverError, match=r"unknown notebook.*'nope'.*allowed: .*environments"):
        book.plan("ci", only=["nope"])
    proc = _run_driver("--only", "nope")
    assert proc.returncode == 2
    assert "unknown notebook" in proc.stderr and "environments" in proc.stderr


def test_unknown_parameter_is_refused():
    with pytest.raises(book.DriverError, match=r"no selected notebook declares parameter 'num_env'.*num_envs"):
        book.plan("ci", overrides=[("num_env", "8")])
    with pytest.raises(book.DriverError, match=r"unknown parameter 'nope' for notebook 'environments'; allowed: env_ids"):
        book.plan("ci", overrides=[("environments.nope", "8")])
    proc = _run_driver("--only", "environments", "-p", "num_env", "8")
    assert proc.returncode == 2 and "num_envs" in proc.stderr
    assert not list((ROOT / "book" / "executed").glob("nope*"))


def test_unknown_profile_is_refused():
    with pytest.raises(book.DriverError, match=r"unknown profile 'fast'; allowed: ci, book, full"):
        book.plan("fast")


def test_wrong_type_is_refused():
    with pytest.raises(book.DriverError, match=r"'num_envs' of notebook 'environments' is declared int"):
        book.plan("ci", overrides=[("num_envs", "many")])
    with pytest.raises(book.DriverError, match=r"declared int"):
        book.plan("ci", overrides=[("num_envs", "true")])


def test_profile_entries_are_checked(tmp_path):
    bad = {"ci": {"environments": {"num_envz": 3}}}
    with pytest.raises(book.DriverError, match=r"profile 'ci'.*unknown parameter 'num_envz'.*allowed: env_ids"):
        book.plan("ci", profiles=bad)
    with pytest.raises(book.DriverError, match=r"profile 'ci' lists unknown notebook 'ghost'"):
        book.plan("ci", profiles={"ci": {"ghost": {}}})


def test_values_are_parsed_and_coerced():
    todo = book.plan("ci", overrides=[("env_ids", "PP-N3-v0"), ("num_envs", "16"), ("environments.seed", "2")])
    assert todo["environments"] == {"env_ids": ["PP-N3-v0"], "num_envs": 16, "seed": 2}
    todo = book.plan("ci", overrides=[("env_ids", "[PP-N2-v0, CN-N3-v0]")])
    assert todo["environments"]["env_ids"] == ["PP-N2-v0", "CN-N3-v0"]
    p = book.Parameter("x", float, 0.5)
    assert book.coerce("nb", p, 2) == 2.0 and isinstance(book.coerce("nb", p, 2), float)


# ------------------------------------------------------------------------------ profiles and sources
def test_every_profile_is_valid():
    assert set(book.PROFILES) == {"ci", "book", "full"}
    for profile in book.PROFILES:
        todo = book.plan(profile)
        assert set(todo) == set(book.notebook_names())


def test_ci_profile_is_the_notebook_defaults():
    assert all(not params for params in book.PROFILES["ci"].values())


def test_notebook_sources_are_clean_and_parametrised():
    for name in book.notebook_names():
        path = ROOT / "notebooks" / f"{name}.ipynb"
        nb = json.loads(path.read_text(encoding="utf-8"))
        code = [c for c in nb["cells"] if c["cell_type"] == "code"]
        assert "parameters" in code[0].get("metadata", {}).get("tags", []), f"{name}: first code cell is not tagged 'parameters'"
        params = book.notebook_parameters(path)
        assert params and all(p.type is not None for p in params.values()), f"{name}: give every parameter a type"
        for cell in code:
            assert not cell.get("outputs") and cell.get("execution_count") is None, f"{name}: commit the notebook without outputs"
            assert len("".join(cell["source"]).splitlines()) <= 15, f"{name}: keep cells short; move long code into is_core"


@pytest.mark.parametrize("path", sorted((ROOT / "notebooks").glob("*.ipynb")), ids=lambda p: p.stem)
def test_papermill_infers_every_parameter_the_driver_declares(path):
    """papermill's own parser of the `parameters` cell (``--help-notebook``) finds every parameter
    the driver reads from it: a comment it cannot parse (quotes or ``[] =`` in it, as the reproduction
    and environments notebooks once had) makes papermill skip the line and warn "Passed unknown
    parameter" on every build, though the value is still injected."""
    import nbformat
    from papermill.translators import PythonTranslator

    nb = nbformat.read(path, as_version=4)
    cell = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    inferred = {p.name for p in PythonTranslator.inspect(cell)}
    assert inferred == set(book.notebook_parameters(path))


def test_profile_comments_list_every_sweep_profile():
    """A notebook's ``profile`` comment names the sweep profiles it may be given; the list once
    stopped at ``full`` while ``short-100k``, ``short-200k`` and ``paper-300k`` were added."""
    import re

    from is_core.sweep import PROFILES

    commented = 0
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        nb = json.loads(path.read_text(encoding="utf-8"))
        cell = next(c for c in nb["cells"] if "parameters" in c.get("metadata", {}).get("tags", []))
        for line in "".join(cell["source"]).splitlines():
            m = re.search(r"is_core\.sweep\.PROFILES \(([^)]*)\)", line)
            if m:
                commented += 1
                assert [p.strip() for p in m.group(1).split(",")] == list(PROFILES), f"{path.stem}: {line}"
    assert commented >= 5
