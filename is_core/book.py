"""The notebook driver of the book: run ``notebooks/*.ipynb`` with papermill.

Usage::

    python -m is_core.book [--profile ci|book|full] [--only NAME ...] [-p KEY VALUE ...]

Each notebook is executed with the parameters of the chosen profile (:data:`PROFILES`)
and the ``-p`` overrides on top, and the executed copy is written to
``book/executed/<name>.ipynb``, which the book's pages include.
``jupyter-book build`` never executes anything: a figure is recreated from the stored
outputs, never by re-running a simulation.

A notebook's default parameters (its cell tagged ``parameters``) are the short ``ci``
ones, so ``pytest --nbval-lax notebooks/`` and the ``ci`` profile run the same thing.
Unknown notebook names, unknown parameter names and values of the wrong type are errors
that name what is allowed.

``-p KEY VALUE``: ``VALUE`` is read as YAML (``64`` is an int, ``0.5`` a float, ``true``
a bool, ``[PP-N2-v0, CN-N3-v0]`` a list, anything else a string).
``KEY`` may be ``NAME.KEY`` to set the parameter of one notebook only; a plain ``KEY``
applies to every selected notebook that declares it, and it is an error when none does.
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

#: The repository root (``is_core/..``); notebooks and the book live there.
REPO_ROOT: Path = Path(__file__).resolve().parents[1]
#: Where the source notebooks are (clean, no outputs).
NOTEBOOK_DIR: Path = REPO_ROOT / "notebooks"
#: Where the executed copies go (git-ignored); the book's ``_toc.yml`` lists them.
OUTPUT_DIR: Path = REPO_ROOT / "book" / "executed"
#: The kernel papermill starts; ``scripts/_venv.sh`` registers it for the venv's interpreter.
KERNEL_NAME: str = "python3"
#: The matplotlib backend of the kernels: figures go into the executed notebook as PNG.
INLINE_BACKEND: str = "module://matplotlib_inline.backend_inline"

#: A parameter value a notebook accepts (what its ``parameters`` cell can declare).
ParamValue = Union[bool, int, float, str, list, dict, None]
#: ``{profile: {notebook name: {parameter: value}}}``.
ProfileTable = dict[str, dict[str, dict[str, ParamValue]]]

PROFILES: ProfileTable = {
    # The notebooks' own defaults: seconds per notebook, for CI and nbval.
    "ci": {
        "environments": {},
    },
    # What the published book shows: more environments in parallel, longer averages.
    "book": {
        "environments": {"num_envs": 256, "episodes": 2},
        # the runs stored in book/results: the figure notebooks read their grids from is_core.sweep.EXPERIMENTS,
        # under the sweep profile of the stored runs
        # Fig. 3-6 and Table 1: the runs of the short recipe (50,000 steps, 5 seeds), the first that learned;
        # round 1's 30,000-step runs are judged in the reproduction report's second table
        "fig3": {"experiments": ["fig3-pp-n2", "fig3-pp-n3", "fig3-pp-n4", "fig3-cn-n3", "fig3-tj-n3", "fig3-tj-n4"],
                 "schemes": [], "profile": "short", "results": "book/results", "train_missing": False,
                 # the panels stored at 100,000 steps too, drawn a second time at that budget
                 "longer_profile": "short-100k", "longer_experiments": ["fig3-pp-n2", "fig3-pp-n3", "fig3-pp-n4", "fig3-cn-n3", "fig3-tj-n3",
                                                                             "fig3-tj-n4"],
                 # and the panel with runs stored past 100,000 steps, each scheme at its longest budget
                 "longest_profile": "short-300k", "longest_experiments": ["fig3-pp-n2", "fig3-pp-n3", "fig3-pp-n4"],
                 "between_profiles": ["short-200k"]},
        # Table 1 and Fig. 5 evaluate the weights of each seed's longest stored IS run up to short-200k (the ones store
        # keeps: is_core.experiments.TABLE1_STEPS, the longest budget both of Table 1's tasks are stored at)
        "fig5": {"experiments": ["table1"], "env": "PP-N3-v0", "profile": "short", "results": "book/results",
                 "train_missing": False, "longer_profile": "short-200k"},
        "table1": {"experiments": ["table1"], "profile": "short", "results": "book/results", "train_missing": False,
                   "longer_profile": "short-200k"},
        "fig4": {"experiments": ["fig4-pp-n4", "fig4-tj-n3"], "horizons": [], "no_attention": True, "profile": "short",
                 "results": "book/results", "train_missing": False,
                 # both panels again at 100,000 steps, with the variants stored there (the caption names the rest)
                 "longer_profile": "short-100k", "longer_experiments": ["fig4-pp-n4", "fig4-tj-n3"]},
        "fig6": {"experiments": ["fig6-pp-n2", "fig6-pp-n3"], "schemes": [], "profile": "short", "results": "book/results",
                 "train_missing": False, "longer_profile": "short-100k", "longer_experiments": ["fig6-pp-n2", "fig6-pp-n3"],
                 # and both panels with each scheme at its longest stored run (PP N=2's three at 300,000 steps, PP N=3's at
                 # 200,000)
                 "longest_profile": "short-300k", "longest_experiments": ["fig6-pp-n2", "fig6-pp-n3"],
                 "between_profiles": ["short-200k"]},
        # the analyses of issue 11 over every stored run of the settings with learned runs
        "imagination": {"envs": ["PP-N2-v0", "PP-N3-v0", "PP-N3-PO-v0"]},
        # the message ablation replays every stored run of PP-N2 (CI's default: the short recipe's only)
        "message_ablation": {"recipes": []},
        # one table per recipe of stored runs: the short recipe's PP-N2 grid, then round 1's 30,000-step runs
        "reproduction": {"results": "book/results", "recipes": ["short", "paper_r1"], "fig3_profiles": ["short", "short-100k", "short-200k", "short-300k"]},
    },
    # Everything at the paper's scale (hours for the training notebooks).
    "full": {
        "environments": {"num_envs": 1024, "episodes": 10},
    },
}
"""Parameters of every notebook for each profile of the driver.

``PROFILES[profile][notebook][parameter] = value``, with ``profile`` one of ``"ci"``,
``"book"``, ``"full"``, ``notebook`` the file name in ``notebooks/`` without ``.ipynb``
and ``parameter`` a name declared in that notebook's ``parameters`` cell.
A notebook not listed in a profile runs with its defaults (which are the ``ci`` ones);
a parameter not listed keeps its default.
:func:`run` checks every entry against the notebook before it executes anything.
"""

_TYPES: dict[str, type] = {"bool": bool, "int": int, "float": float, "str": str, "list": list, "dict": dict}


class DriverError(ValueError):
    """A request the driver refuses: unknown notebook, unknown parameter, wrong type."""


@dataclass(frozen=True)
class Parameter:
    """One parameter declared in a notebook's ``parameters`` cell."""

    name: str
    type: type | None  # from the annotation, or from the default's type; None when unknown
    default: Any


# ---------------------------------------------------------------------------------- notebooks
def notebook_names(notebook_dir: Path = NOTEBOOK_DIR) -> list[str]:
    """Names (file stems) of the notebooks the driver can run, sorted."""
    return sorted(p.stem for p in Path(notebook_dir).glob("*.ipynb") if not p.name.startswith("."))


def notebook_parameters(path: Path) -> dict[str, Parameter]:
    """The parameters declared in the cell tagged ``parameters`` of the notebook at ``path``.

    Each top-level ``name: type = value`` (or ``name = value``) of that cell is one
    parameter; the type comes from the annotation, else from the literal default.
    Raises :class:`DriverError` when the notebook has no such cell.
    """
    nb = json.loads(Path(path).read_text(encoding="utf-8"))
    cells = [c for c in nb.get("cells", []) if "parameters" in c.get("metadata", {}).get("tags", [])]
    if not cells:
        raise DriverError(f"{path} has no code cell tagged 'parameters'; tag the cell that holds the defaults")
    src = cells[0]["source"]
    src = "".join(src) if isinstance(src, list) else src
    params: dict[str, Parameter] = {}
    for node in ast.parse(src).body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            ann = node.annotation
            base = ann.value if isinstance(ann, ast.Subscript) else ann  # list[str] -> list
            typ = _TYPES.get(base.id) if isinstance(base, ast.Name) else None
            default = _literal(node.value)
            params[node.target.id] = Parameter(node.target.id, typ, default)
        elif isinstance(node, ast.Assign):
            default = _literal(node.value)
            for target in node.targets:
                if isinstance(target, ast.Name):
                    typ = type(default) if type(default) in _TYPES.values() else None
                    params[target.id] = Parameter(target.id, typ, default)
    return params


def _literal(node: ast.expr | None) -> Any:
    if node is None:
        return None
    try:
        return ast.literal_eval(node)
    except ValueError:
        return None


def coerce(notebook: str, param: Parameter, value: Any) -> ParamValue:
    """``value`` converted to the declared type of ``param``, or :class:`DriverError`.

    Allowed conversions: int to float; a single value to a one-element list; a scalar to
    its text for a ``str`` parameter. Nothing else (a bool is not an int).
    """
    want = param.type
    if want is None or value is None:
        return value
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if want is list and not isinstance(value, list):
        return [value] if isinstance(value, (str, int, float)) else _type_error(notebook, param, value)
    if want is str and isinstance(value, (int, float, bool)):
        return str(value).lower() if isinstance(value, bool) else str(value)
    if want is int and isinstance(value, bool):
        return _type_error(notebook, param, value)
    if not isinstance(value, want):
        return _type_error(notebook, param, value)
    return value


def _type_error(notebook: str, param: Parameter, value: Any):
    raise DriverError(
        f"parameter {param.name!r} of notebook {notebook!r} is declared {param.type.__name__} "
        f"(default {param.default!r}); got {type(value).__name__} {value!r}"
    )


def parse_value(text: str) -> ParamValue:
    """A ``-p`` value read as YAML; text YAML cannot read stays a string."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


# ---------------------------------------------------------------------------------- planning
def plan(
    profile: str = "book",
    only: Sequence[str] | None = None,
    overrides: Sequence[tuple[str, str | ParamValue]] = (),
    notebook_dir: Path = NOTEBOOK_DIR,
    profiles: Mapping[str, Mapping[str, Mapping[str, ParamValue]]] = PROFILES,
) -> dict[str, dict[str, ParamValue]]:
    """``{notebook: parameters}`` that :func:`run` would execute, validated, in run order.

    ``overrides`` are ``(KEY, VALUE)`` pairs as given to ``-p`` (``VALUE`` text is parsed
    by :func:`parse_value`; a non-string value is taken as it is).
    Raises :class:`DriverError` naming what is allowed when a profile, notebook or
    parameter name is unknown or a value has the wrong type.
    """
    if profile not in profiles:
        raise DriverError(f"unknown profile {profile!r}; allowed: {', '.join(profiles)}")
    available = notebook_names(notebook_dir)
    if not available:
        raise DriverError(f"no notebooks found in {notebook_dir}")
    selected = list(dict.fromkeys(only)) if only else available
    unknown = [n for n in selected if n not in available]
    if unknown:
        raise DriverError(f"unknown notebook(s) {unknown}; allowed: {', '.join(available)}")

    declared = {n: notebook_parameters(Path(notebook_dir) / f"{n}.ipynb") for n in available}
    for name, params in profiles[profile].items():
        if name not in available:
            raise DriverError(f"profile {profile!r} lists unknown notebook {name!r}; allowed: {', '.join(available)}")
        for key in params:
            if key not in declared[name]:
                raise DriverError(_unknown_param_msg(name, key, declared[name], f"profile {profile!r}"))

    result: dict[str, dict[str, ParamValue]] = {}
    for name in selected:
        result[name] = {k: coerce(name, declared[name][k], v) for k, v in profiles[profile].get(name, {}).items()}

    for key, raw in overrides:
        value = parse_value(raw) if isinstance(raw, str) else raw
        if "." in key and key.split(".", 1)[0] in available:
            name, pkey = key.split(".", 1)
            if name not in selected:
                raise DriverError(f"-p {key}: notebook {name!r} is not selected (selected: {', '.join(selected)})")
            if pkey not in declared[name]:
                raise DriverError(_unknown_param_msg(name, pkey, declared[name], f"-p {key}"))
            result[name][pkey] = coerce(name, declared[name][pkey], value)
            continue
        targets = [n for n in selected if key in declared[n]]
        if not targets:
            allowed = "; ".join(f"{n}: {', '.join(declared[n]) or '(none)'}" for n in selected)
            raise DriverError(f"-p {key}: no selected notebook declares parameter {key!r}; allowed: {allowed}")
        for name in targets:
            result[name][key] = coerce(name, declared[name][key], value)
    return result


def _unknown_param_msg(notebook: str, key: str, declared: Mapping[str, Parameter], where: str) -> str:
    return (
        f"{where}: unknown parameter {key!r} for notebook {notebook!r}; "
        f"allowed: {', '.join(declared) or '(none)'}"
    )


# ---------------------------------------------------------------------------------- running
def check_kernel(kernel_name: str = KERNEL_NAME) -> None:
    """Fail early, with the fix, when ``kernel_name`` would start another Python than this one."""
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        spec = KernelSpecManager().get_kernel_spec(kernel_name)
    except NoSuchKernel as err:
        raise DriverError(
            f"no Jupyter kernel named {kernel_name!r}; register this interpreter with "
            f"`{sys.executable} -m ipykernel install --sys-prefix`"
        ) from err
    exe = spec.argv[0] if spec.argv else ""
    if os.path.isabs(exe) and os.path.abspath(exe) != os.path.abspath(sys.executable):
        raise DriverError(
            f"the Jupyter kernel {kernel_name!r} runs {exe}, not this interpreter {sys.executable}; "
            f"register this one with `{sys.executable} -m ipykernel install --sys-prefix`"
        )


def run(
    profile: str = "book",
    only: Sequence[str] | None = None,
    overrides: Sequence[tuple[str, str | ParamValue]] = (),
    notebook_dir: Path = NOTEBOOK_DIR,
    output_dir: Path = OUTPUT_DIR,
    kernel_name: str = KERNEL_NAME,
    timeout: int | None = 3600,
    log=print,
) -> dict[str, Path]:
    """Execute the planned notebooks; returns ``{notebook: executed copy}``.

    Everything is validated (:func:`plan`) before the first notebook starts. Each notebook
    runs with its own folder as working directory; the executed copy records the
    parameters papermill injected. The kernels use matplotlib's inline backend whatever
    ``MPLBACKEND`` says, so every figure is stored in the executed notebook.
    """
    todo = plan(profile, only, overrides, notebook_dir)
    check_kernel(kernel_name)
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    # The kernel inherits this environment: a non-interactive MPLBACKEND (Agg, as headless
    # shells set) would make plt.show() draw nothing into the executed notebook.
    saved_backend = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = INLINE_BACKEND
    try:
        for name, params in todo.items():
            written[name] = _execute(name, params, profile, Path(notebook_dir), output_dir, kernel_name, timeout, log)
    finally:
        if saved_backend is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = saved_backend
    return written


def _execute(name: str, params: dict[str, ParamValue], profile: str, notebook_dir: Path, output_dir: Path,
             kernel_name: str, timeout: int | None, log) -> Path:
    """Run one notebook with papermill; returns the executed copy."""
    import papermill

    src = notebook_dir / f"{name}.ipynb"
    dst = output_dir / f"{name}.ipynb"
    log(f"[is_core.book] {name}: profile {profile}, parameters {params or '{}'} -> {dst}")
    start = time.perf_counter()
    papermill.execute_notebook(
        str(src), str(dst), parameters=params, kernel_name=kernel_name, cwd=str(src.parent),
        progress_bar=False, request_save_on_cell_execute=False, execution_timeout=timeout,
    )
    log(f"[is_core.book] {name}: done in {time.perf_counter() - start:.1f} s")
    return dst


def build_parser() -> argparse.ArgumentParser:
    """The driver's command line (``python -m is_core.book --help``)."""
    parser = argparse.ArgumentParser(
        prog="python -m is_core.book",
        description="Execute the book's notebooks with papermill into book/executed/.",
    )
    parser.add_argument("--profile", default="book", help=f"parameter profile: {', '.join(PROFILES)} (default: book)")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these notebooks (names without .ipynb)")
    parser.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("KEY", "VALUE"),
                        help="override a parameter (KEY or NAME.KEY; VALUE read as YAML); repeatable")
    parser.add_argument("--notebook-dir", type=Path, default=NOTEBOOK_DIR, help=argparse.SUPPRESS)
    parser.add_argument("--output-dir", type=Path, default=OUTPUT_DIR, help="where executed copies go (default: book/executed)")
    parser.add_argument("--list", action="store_true", help="list the notebooks and their parameters, then exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.list:
            for name in notebook_names(args.notebook_dir):
                params = notebook_parameters(args.notebook_dir / f"{name}.ipynb")
                print(name)
                for p in params.values():
                    tname = p.type.__name__ if p.type else "?"
                    print(f"    {p.name}: {tname} = {p.default!r}")
            return 0
        run(args.profile, args.only, [tuple(kv) for kv in args.parameter], args.notebook_dir, args.output_dir)
    except DriverError as err:
        parser.exit(2, f"python -m is_core.book: error: {err}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
