"""Run folders: the resolved config, tidy metrics, checkpoints. Figures are made from these files.

A run folder holds

* ``config.json``: the resolved :class:`~is_core.config.TrainConfig`, the environment's
  settings, the git commit and the package versions;
* ``metrics.csv``: one row per (evaluation, seed) with the columns of :data:`METRIC_COLUMNS`;
* ``checkpoint.pt``: the latest checkpoint (written atomically: a temporary file, then rename).
"""
from __future__ import annotations

import csv
import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

import torch

from .config import TrainConfig

METRIC_COLUMNS = ["step", "seed", "scheme", "env", "eval_return", "train_return", "critic_loss", "actor_loss",
                  "auxiliary_loss", "q_mean", "actor_grad_norm", "action_saturation", "pre_tanh_abs", "updates", "env_steps_per_s", "wall_time_s",
                  "cpu_time_s"]
#: columns that depend on the machine's speed, not on the computation: ``wall_time_s`` and
#: ``cpu_time_s`` are the run's training time so far (evaluations left out) on the clock and in
#: the training process's CPU seconds, which time spent waiting for a busy core does not inflate
TIMING_COLUMNS = ["env_steps_per_s", "wall_time_s", "cpu_time_s"]


def git_commit(path: str | Path = ".") -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except Exception:  # pragma: no cover - git missing
        return None


def package_versions() -> dict[str, str]:
    from importlib import metadata

    versions = {"python": platform.python_version()}
    for name in ("torch", "numpy", "pandas", "gymnasium", "pettingzoo", "is_core"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return versions


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``; elsewhere what :mod:`platform` says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_count() -> int:
    """The logical CPUs this process may run on (its affinity where the OS tells it)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def machine_facts() -> dict[str, Any]:
    """What of the machine can change a run's float rounding: the CPU's model name, the vector
    instruction set torch's kernels dispatch to (``torch.backends.cpu.get_cpu_capability()``) and
    the logical CPUs this process may use. Two machines can give the same config different metrics after the first
    updates (book: how to re-run), so a run folder says where it was trained."""
    return {"cpu": cpu_name(), "cpu_capability": torch.backends.cpu.get_cpu_capability(), "cores": cpu_count()}


def machine_differences(run_dir: str | Path) -> list[str]:
    """How this machine differs from the one that trained ``run_dir`` (its ``config.json``
    ``machine`` record), in the facts that can change float rounding: the vector instruction set
    of torch's kernels and the CPU's model. ``[]`` when they agree or the folder predates the record.
    Measured (book: how to re-run): PP N=2's DIAL, stored from a machine whose kernels ran AVX2,
    repeats bit for bit here only with ``ATEN_CPU_CAPABILITY=avx2``."""
    recorded = json.loads((Path(run_dir) / "config.json").read_text()).get("machine")
    if not recorded:
        return []
    here = machine_facts()
    out = []
    if recorded.get("cpu_capability") != here["cpu_capability"]:
        out.append(f"torch's CPU kernels ran {recorded.get('cpu_capability')} there and run {here['cpu_capability']} here "
                   f"(ATEN_CPU_CAPABILITY={str(recorded.get('cpu_capability')).lower()} selects the recorded one, where this CPU has it)")
    if recorded.get("cpu") != here["cpu"]:
        out.append(f"the CPU was {recorded.get('cpu')!r} there and is {here['cpu']!r} here")
    return out


def atomic_write_bytes(path: Path, write) -> None:
    """Write through ``write(file_object)`` into ``path`` atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_config(run_dir: Path, cfg: TrainConfig, env_settings: dict) -> None:
    record = {"config": cfg.to_dict(), "env_settings": env_settings, "git_commit": git_commit(), "versions": package_versions(),
              "machine": machine_facts()}
    atomic_write_bytes(run_dir / "config.json", lambda f: f.write(json.dumps(record, indent=2).encode()))


def write_metrics(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    def write(f):
        import io

        text = io.StringIO()
        w = csv.DictWriter(text, fieldnames=METRIC_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in METRIC_COLUMNS})
        f.write(text.getvalue().encode())

    atomic_write_bytes(Path(run_dir) / "metrics.csv", write)


def save_checkpoint(run_dir: Path, state: dict) -> None:
    atomic_write_bytes(Path(run_dir) / "checkpoint.pt", lambda f: torch.save(state, f))


class CorruptCheckpoint(ValueError):
    """A checkpoint file that cannot be read back (truncated, overwritten, not a checkpoint)."""


def load_checkpoint(run_dir: Path, map_location="cpu") -> dict:
    """The state :func:`save_checkpoint` wrote; a damaged file raises :class:`CorruptCheckpoint`
    naming it (instead of torch's unpickling traceback)."""
    path = Path(run_dir) / "checkpoint.pt"
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except FileNotFoundError:
        raise
    except Exception as e:  # torch raises RuntimeError, EOFError, UnpicklingError, ... on a damaged file
        raise CorruptCheckpoint(f"{path}: the checkpoint cannot be read ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'no detail'}); "
                                f"delete the run folder to train it again, or restore the file") from None
    if not isinstance(state, dict) or "learner" not in state or "loop" not in state:
        raise CorruptCheckpoint(f"{path}: not a checkpoint of is_core.train.Trainer (keys: {sorted(state)[:8] if isinstance(state, dict) else type(state).__name__})")
    return state


def load_config(run_dir: str | Path) -> TrainConfig:
    """The config a run folder was trained with. Fields its ``config.json`` lacks did not exist
    then: they take the value that reproduces the code of that time (:data:`ROUND1_VALUES`),
    every other missing field its default."""
    return config_of(read_record(run_dir))


def read_record(run_dir: str | Path) -> dict:
    """A run folder's ``config.json`` as it is stored (its config, the machine, seed shards)."""
    return json.loads((Path(run_dir) / "config.json").read_text())


def config_of(record: dict) -> TrainConfig:
    """:func:`load_config` of a ``config.json`` already read (:func:`read_record`)."""
    from .config import ROUND1_VALUES

    stored = record["config"]
    missing = {k: v for k, v in ROUND1_VALUES.items() if k not in stored}
    return TrainConfig.from_dict({**missing, **stored})


def load_metrics(run_dir: str | Path):
    """``metrics.csv`` of one run folder as a pandas DataFrame."""
    import pandas as pd

    return pd.read_csv(Path(run_dir) / "metrics.csv")


def find_runs(root: str | Path) -> list[Path]:
    """Every run folder (a folder with ``config.json`` and ``metrics.csv``) below ``root``."""
    root = Path(root)
    return sorted(p.parent for p in root.rglob("metrics.csv") if (p.parent / "config.json").exists())


def reached_total_steps(metrics, total_steps: int) -> bool:
    """A run's metrics (from :func:`load_metrics`) reach ``total_steps``: the run finished."""
    return len(metrics) > 0 and int(metrics["step"].max()) >= total_steps


def pending_run_problems(run_dir: str | Path, results: str | Path) -> list[str]:
    """What is wrong with a finished run kept in git until the pages that read it are written (``runs/pending``,
    its README): empty when the run reached its ``total_steps`` and ``results`` (``book/results``) holds no run
    of its name yet (a landed run makes the pending copy stale)."""
    run_dir = Path(run_dir)
    cfg = load_config(run_dir)
    end = int(load_metrics(run_dir)["step"].max()) if (run_dir / "metrics.csv").exists() else 0
    problems = [] if end >= cfg.total_steps else [f"{run_dir.name}: not finished ({end:,} of {cfg.total_steps:,} steps)"]
    if (Path(results) / run_dir.name).exists():
        problems.append(f"{run_dir.name}: landed already in {results}; git rm -r it")
    return problems


def load_all_metrics(root: str | Path, complete_only: bool = True):
    """Concatenated metrics of every run below ``root``, with a ``run`` column (folder name)
    the config fields ``horizon`` and ``attention`` (to tell ablations apart), ``total_steps`` and
    ``warmup_steps``, the run's ``recipe`` (:func:`is_core.config.recipe_name`), and ``shard``, the
    index of the process that trained the row's seed (0 everywhere but in a run merged from seed
    shards, :mod:`is_core.shards`).

    ``complete_only``: leave out runs that have not reached their ``total_steps`` (still
    training, or killed), so that no comparison mixes budgets without saying so."""
    import pandas as pd

    from .config import recipe_name
    from .shards import seeds_of_shards

    frames = []
    for run in find_runs(root):
        df = load_metrics(run)
        record = read_record(run)
        cfg = config_of(record)
        if complete_only and not reached_total_steps(df, cfg.total_steps):
            continue
        df["run"] = run.name
        df["horizon"] = cfg.horizon
        df["attention"] = cfg.attention
        df["total_steps"] = cfg.total_steps
        df["warmup_steps"] = cfg.warmup_steps
        df["shard"] = df["seed"].map({seed: k for k, part in enumerate(seeds_of_shards(record)) for seed in part})
        df["recipe"] = recipe_name(cfg)
        frames.append(df)
    if not frames:
        return pd.DataFrame(columns=METRIC_COLUMNS + ["run", "horizon", "attention", "total_steps", "warmup_steps", "shard", "recipe"])
    return pd.concat(frames, ignore_index=True)


def run_seconds(g, column: str = "cpu_time_s") -> float:
    """What one run's metrics ``g`` (rows of one run folder) cost on ``column``'s clock: its value at
    the last step, the training time of the process that trained the run's stacked seeds, summed
    over the processes of a run merged from seed shards (the ``shard`` column of
    :func:`load_all_metrics`; each shard logged its own process's time)."""
    last = g[g["step"] == g["step"].max()]
    if "shard" not in last.columns:
        return float(last[column].max())
    return float(last.groupby("shard")[column].max().sum())
