"""Experiments of the paper as run folders: train what is missing, load what exists, summarise.

The figure notebooks call :func:`ensure_runs` with the settings of a figure; every run is a
folder under a results root named after its settings (:func:`run_name`), so a figure is
re-drawn from files without re-running a simulation, and a run is trained only when its
folder is missing or incomplete (an interrupted one resumes from its checkpoint).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .config import TrainConfig, preset, recipe_name
from .runs import load_all_metrics, load_config, load_metrics, reached_total_steps, run_seconds

#: the paper's names of the schemes, in the legend order of Fig. 3
SCHEME_LABELS = {"maddpg": "MADDPG", "dial": "DIAL", "tarmac": "TarMAC", "comm_oa": "Comm-OA", "atoc": "ATOC",
                 "is": "IS", "maddpg_p": "MADDPG-p"}
#: the paper's colours (Fig. 3 caption: blue, green, red, purple, cyan, black; Fig. 6: orange)
SCHEME_COLORS = {"MADDPG": "tab:blue", "DIAL": "tab:green", "TarMAC": "tab:red", "Comm-OA": "tab:purple",
                 "ATOC": "tab:cyan", "IS": "black", "MADDPG-p": "tab:orange"}

#: Table 1 of the paper: attention weight per imagined step k..k+4, PP N=3
PAPER_TABLE1 = pd.DataFrame(
    [[0.33, 0.18, 0.15, 0.14, 0.20], [0.32, 0.22, 0.17, 0.15, 0.14]],
    index=["Fully observable PP (N=3)", "Partially observable PP (N=3)"],
    columns=["k", "k+1", "k+2", "k+3", "k+4"],
)


def variant_label(scheme: str, horizon: int = 5, attention: bool = True) -> str:
    """The legend label of a run: ``IS``, ``IS (H=3)``, ``IS (no attention)``, ``MADDPG``..."""
    base = SCHEME_LABELS.get(scheme, scheme)
    if scheme != "is":
        return base
    parts = []
    if horizon != 5:
        parts.append(f"H={horizon}")
    if not attention:
        parts.append("no attention")
    return f"{base} ({', '.join(parts)})" if parts else base


def run_name(cfg: TrainConfig) -> str:
    """Folder name of a run: environment, scheme variant, budget, seeds, and the recipe when its
    training maths differ from the paper's (:func:`recipe_name`), so that runs of different recipes
    never share a folder."""
    variant = cfg.scheme
    if cfg.scheme in ("is", "maddpg_p"):
        variant += f"-H{cfg.horizon}"
    if cfg.scheme == "is" and not cfg.attention:
        variant += "-noatt"
    seeds = "-".join(map(str, cfg.seeds))
    recipe = recipe_name(cfg)
    return f"{cfg.env}__{variant}__{cfg.total_steps}steps__seeds{seeds}" + (f"__{recipe}" if recipe else "")


@dataclass(frozen=True)
class RunRequest:
    """One run a figure needs."""

    env: str
    scheme: str
    horizon: int = 5
    attention: bool = True

    def config(self, base: TrainConfig, seeds: Sequence[int], steps: int) -> TrainConfig:
        return base.replace(env=self.env, scheme=self.scheme, horizon=self.horizon, attention=self.attention,
                            seeds=tuple(seeds), total_steps=steps)


def is_complete(run_dir: Path, cfg: TrainConfig) -> bool:
    if not (run_dir / "metrics.csv").exists():
        return False
    return reached_total_steps(load_metrics(run_dir), cfg.total_steps)


def ensure_runs(requests: Iterable[RunRequest], root: str | Path, *, seeds: Sequence[int], steps: int,
                base: TrainConfig | None = None, train_missing: bool = True, progress: bool = False) -> pd.DataFrame:
    """Make sure every requested run exists under ``root`` and return their metrics together.

    A complete run folder is loaded; an incomplete one is resumed; a missing one is trained when
    ``train_missing`` (else skipped, and the returned frame lacks it). The frame has the columns
    of :data:`is_core.runs.METRIC_COLUMNS` plus ``run``, ``horizon``, ``attention``, ``label``
    and ``source`` ("loaded" or "trained").
    """
    from .train import train

    base = base or preset("paper")
    root = Path(root)
    frames = []
    for req in requests:
        cfg = req.config(base, seeds, steps).replace(progress=progress)
        run_dir = root / run_name(cfg)
        source = "loaded"
        if not is_complete(run_dir, cfg):
            if not train_missing:
                continue
            resume = (run_dir / "checkpoint.pt").exists()
            if not resume and run_dir.exists():
                import shutil

                shutil.rmtree(run_dir)  # killed before its first checkpoint: nothing to resume
            train(cfg, run_dir, resume=resume)
            source = "trained"
        df = load_metrics(run_dir)
        stored = load_config(run_dir)
        df["run"], df["horizon"], df["attention"] = run_dir.name, stored.horizon, stored.attention
        df["label"] = variant_label(stored.scheme, stored.horizon, stored.attention)
        df["source"] = source
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _t975(dof: int) -> float:
    """97.5% quantile of Student's t with ``dof`` degrees of freedom (``scipy.stats.t``)."""
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


def mean_ci95(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean and the two-sided 95% Student-t interval ``(mean, low, high)`` over seeds."""
    x = np.asarray([v for v in values if not math.isnan(v)], dtype=float)
    if len(x) == 0:
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    if len(x) == 1:
        return m, math.nan, math.nan
    half = _t975(len(x) - 1) * float(x.std(ddof=1)) / math.sqrt(len(x))
    return m, m - half, m + half


def learning_curves(df: pd.DataFrame, value: str = "eval_return", by: Sequence[str] = ("env", "label")) -> pd.DataFrame:
    """Mean and 95% interval over seeds of ``value`` per step: columns ``by + [step, mean, low, high, n_seeds]``.
    A seed stored by two runs (a 3-seed run beside the 5-seed one) counts once
    (:func:`is_core.report.one_run_per_seed`), so it does not narrow the interval."""
    from .report import one_run_per_seed

    if {"env", "label", "seed", "run"} <= set(df.columns):
        df = one_run_per_seed(df)
    rows = []
    for keys, g in (df.groupby(list(by) + ["step"], sort=True) if len(df) else []):
        m, lo, hi = mean_ci95(g[value].tolist())
        rows.append({**dict(zip(list(by) + ["step"], keys)), "mean": m, "low": lo, "high": hi, "n_seeds": g["seed"].nunique()})
    return pd.DataFrame(rows, columns=[*by, "step", "mean", "low", "high", "n_seeds"])  # the columns even with no run


def final_performance(df: pd.DataFrame, value: str = "eval_return", last: int = 1, by: Sequence[str] = ("env", "label")) -> pd.DataFrame:
    """Per seed, the mean of ``value`` over the last ``last`` evaluations; then mean and 95% interval over seeds."""
    rows = []
    for keys, g in df.groupby(list(by)):
        steps = sorted(g["step"].unique())[-last:]
        per_seed = g[g["step"].isin(steps)].groupby("seed")[value].mean()
        m, lo, hi = mean_ci95(per_seed.tolist())
        rows.append({**dict(zip(by, keys if isinstance(keys, tuple) else (keys,))), "mean": m, "low": lo, "high": hi,
                     "n_seeds": len(per_seed), "steps": int(max(steps))})
    return pd.DataFrame(rows)


def attention_by_step(attention) -> np.ndarray:
    """Average attention weight per imagined step over every agent, time step and episode.

    ``attention`` is IS's per-step extra ``[T, S, N, E, H]`` (from ``evaluate(record=True)``);
    returns ``[H]`` (sums to 1), the quantity of the paper's Table 1.
    """
    a = np.asarray(attention, dtype=float)
    return a.reshape(-1, a.shape[-1]).mean(axis=0)


def project_root() -> Path:
    """The checkout's root (where ``_toc.yml`` is), else the current folder."""
    here = Path(__file__).resolve().parent.parent
    return here if (here / "_toc.yml").exists() or (here / "pyproject.toml").exists() else Path.cwd()


def resolve_results(path: str | Path) -> Path:
    """A results root; a relative path is taken from the project root (so notebooks run from anywhere)."""
    p = Path(path)
    return p if p.is_absolute() else project_root() / p


def describe_runs(df: pd.DataFrame) -> str:
    """One sentence for a caption: how many steps and seeds the runs hold and whether they were loaded or trained."""
    if df.empty:
        return "No runs."
    parts = []
    for (env, label), g in df.groupby(["env", "label"], sort=False):
        parts.append(f"{label} on {env}: {g['seed'].nunique()} seeds, {int(g['step'].max()):,} steps, {g['source'].iloc[0]}")
    return "; ".join(parts) + "."


def describe_budgets(df: pd.DataFrame, requested: int) -> str:
    """A caption's count of the curves (setting, scheme) stored, by the budget each reached:
    "36 of 36 curves stored (29 at 50,000 steps, 7 at 100,000 steps)"."""
    ends = df.groupby(["env", "label"])["step"].max().value_counts().sort_index() if len(df) else pd.Series(dtype=int)
    at = ", ".join(f"{n} at {s:,} steps" for s, n in ends.items())
    return f"{int(ends.sum())} of {requested} curves stored" + (f" ({at})" if at else "")


def imagination_error(record: dict, n_agents: int) -> np.ndarray:
    """How far agents' imagined positions are from where every agent really was (PP).

    For each time ``t`` and imagined step ``k >= 1``: the distance between agent ``i``'s imagined
    position of agent ``j`` at ``t + k`` and ``j``'s true position at ``t + k``, averaged over
    ``i``, ``j``, seeds and episodes. Returns ``[T - H + 1, H - 1]`` (times whose future is in the episode).
    The paper (section 5.3) expects it to shrink as the episode goes on.
    """
    obs = np.asarray(record["obs"])            # [T+1, S, E, N, O]
    traj = np.asarray(record["trajectory"])    # [T, S, N, E, H, O+A]
    t_len, h = traj.shape[0], traj.shape[4]
    true_pos = obs[:, :, :, 0, : 2 * n_agents].reshape(obs.shape[0], obs.shape[1], obs.shape[2], n_agents, 2)
    out = np.zeros((t_len - h + 1, h - 1))
    for t in range(t_len - h + 1):
        for k in range(1, h):
            imagined = traj[t, :, :, :, k, : 2 * n_agents].reshape(traj.shape[1], n_agents, traj.shape[3], n_agents, 2)
            truth = true_pos[t + k][:, None]                                    # [S, 1, E, N, 2]
            out[t, k - 1] = np.linalg.norm(imagined - truth, axis=-1).mean()
    return out


def attention_table(weights: dict[str, np.ndarray]) -> pd.DataFrame:
    """Table 1's layout: one row per setting, columns k, k+1, ... (our averaged weights)."""
    rows = {name: list(w) for name, w in weights.items()}
    h = len(next(iter(rows.values())))
    return pd.DataFrame.from_dict(rows, orient="index", columns=["k"] + [f"k+{j}" for j in range(1, h)])


def load_results(root: str | Path, recipe: str | None = None) -> pd.DataFrame:
    """Metrics of every run folder below ``root`` with their ``label``, ``recipe``
    (:func:`recipe_name`) and ``source`` = "loaded"; ``recipe`` given: only the runs of that recipe
    (``""`` is the paper preset's), so that runs of different recipes are never compared."""
    root = resolve_results(root)
    df = load_all_metrics(root)
    if df.empty:
        return df.assign(label=pd.Series(dtype=str), recipe=pd.Series(dtype=str), source=pd.Series(dtype=str))
    df["label"] = [variant_label(s, h, a) for s, h, a in zip(df["scheme"], df["horizon"], df["attention"])]
    df["source"] = "loaded"
    if recipe is not None:
        df = df[df["recipe"] == recipe].reset_index(drop=True)
    return df


TABLE1_NAMES = {"PP-N3-v0": "Fully observable PP (N=3)", "PP-N3-PO-v0": "Partially observable PP (N=3)"}


def longest_run(df: pd.DataFrame, label: str) -> pd.Series:
    """Per environment (the index), the run folder of ``label`` in ``df`` that reached the most
    steps (ties: the first name)."""
    ends = df[df["label"] == label].groupby(["env", "run"], as_index=False)["step"].max()
    return ends.sort_values(["env", "step", "run"], ascending=[True, False, True]).groupby("env")["run"].first()


def at_equal_steps(df: pd.DataFrame, label: str) -> pd.Series:
    """Per environment (the index), the longest run of ``label`` in ``df`` among those that end at
    or before the budget every environment reaches (the shortest of the environments' longest runs),
    so that the cases of Table 1 are compared at equal steps: with IS stored at 200,000 steps fully
    observable and at 100,000 partially observable, both cases' 100,000-step runs. An environment
    with no run that short gives its shortest (the nearest to equal steps)."""
    ends = df[df["label"] == label].groupby(["env", "run"], as_index=False)["step"].max()
    if ends.empty:
        return longest_run(df, label)
    common = ends.groupby("env")["step"].max().min()
    fits = ends[ends["step"] <= common]
    short = ends[~ends["env"].isin(fits["env"])].sort_values(["env", "step", "run"]).groupby("env")["run"].first()
    return pd.concat([longest_run(df[df["run"].isin(fits["run"])], label), short]).sort_index()


def table1_weights(root: str | Path, df: pd.DataFrame, episodes: int = 10) -> pd.DataFrame:
    """Our Table 1: the averaged attention weights of the IS runs in ``df`` (one row per environment:
    its run at the longest budget both cases reach, :func:`at_equal_steps`, whose weights
    :func:`weights_kept` keeps)."""
    from .train import evaluate, load_learner

    root = resolve_results(root)
    weights = {}
    runs = at_equal_steps(df, "IS")
    for env, run in runs.items():
        learner, cfg = load_learner(root / run)
        record = evaluate(learner, env, cfg.seeds, episodes, cfg.eval_seed, record=True)
        weights[TABLE1_NAMES.get(env, env)] = attention_by_step(record["attention"])
    return attention_table(weights) if weights else pd.DataFrame()


def missing_runs(requests: Iterable[RunRequest], df: pd.DataFrame) -> str:
    """A caption sentence naming the requested runs that are not stored (empty when none is missing)."""
    have = set(zip(df["env"], df["label"])) if not df.empty else set()
    missing = [f"{variant_label(r.scheme, r.horizon, r.attention)} on {r.env}" for r in requests
               if (r.env, variant_label(r.scheme, r.horizon, r.attention)) not in have]
    return f" Not stored yet, so not shown: {', '.join(missing)}." if missing else ""


def run_costs(df: pd.DataFrame) -> pd.DataFrame:
    """What each run in ``df`` (from :func:`load_results`) cost: one row per run with its
    ``env``, ``label``, ``seeds``, environment ``steps`` per seed, gradient ``updates`` per seed,
    ``wall_hours`` (training and evaluation, all stacked seeds together) and ``env_steps_per_s``
    (over all seeds). ``wall_time_s`` of the last row of a run is the run's wall time (kept in the
    checkpoint, so a resumed run adds up its processes, less the work lost at a kill; a run merged
    from seed shards adds up its shards', :func:`is_core.runs.run_seconds`)."""
    if df.empty:
        return pd.DataFrame(columns=["run", "env", "label", "seeds", "steps", "updates", "wall_hours", "env_steps_per_s"])
    rows = []
    for run, g in df.groupby("run", sort=True):
        last = g[g["step"] == g["step"].max()]
        seeds, steps, wall = g["seed"].nunique(), int(last["step"].iloc[0]), run_seconds(g, "wall_time_s")
        rows.append({"run": run, "env": g["env"].iloc[0], "label": g["label"].iloc[0], "seeds": seeds, "steps": steps,
                     "updates": int(last["updates"].iloc[0]), "wall_hours": wall / 3600,
                     "env_steps_per_s": seeds * steps / wall if wall > 0 else float("nan")})
    return pd.DataFrame(rows)


#: settings on which every stored run keeps its ``weights.pt``: the message-ablation page evaluates
#: each communicating scheme there, and the stored-runs test evaluates one run of each scheme
WEIGHTS_ON_EVERY_RUN = ("PP-N2-v0",)


#: Table 1's two tasks (fully and partially observable PP N=3) and the one budget at which its pages
#: evaluate IS on both: the longest budget both are stored at (the book profile's ``longer_profile`` of
#: the table1 and fig5 notebooks, ``short-200k``; a test checks the two agree). An IS run on either
#: task past that budget is drawn from its metrics only (Fig. 3, the verdicts), so that Table 1, Fig. 5
#: and the imagination analysis keep comparing the two tasks at equal steps; raise it once both are
#: stored further.
TABLE1_TASKS, TABLE1_STEPS = ("PP-N3-v0", "PP-N3-PO-v0"), 200_000


def book_reads_weights(cfg: TrainConfig) -> bool:
    """Whether a page of the book evaluates this run's weights, so that ``book/results`` keeps them:
    every run on :data:`WEIGHTS_ON_EVERY_RUN`, and IS with H = 5 and attention on every setting (the
    imagination analysis, Table 1, Fig. 5 and the reproduction page's message ablation read it), on
    :data:`TABLE1_TASKS` up to :data:`TABLE1_STEPS` only. Every other run is drawn from its
    ``config.json`` and ``metrics.csv`` alone."""
    if cfg.env in WEIGHTS_ON_EVERY_RUN:
        return True
    return (cfg.scheme == "is" and cfg.horizon == 5 and cfg.attention
            and (cfg.env not in TABLE1_TASKS or cfg.total_steps <= TABLE1_STEPS))


def supersedes(longer: TrainConfig, shorter: TrainConfig) -> bool:
    """Whether run ``longer`` makes run ``shorter`` redundant for the book's pages that evaluate
    weights: the same setting, scheme variant and recipe, every seed of ``shorter`` among its seeds,
    and more steps (a 100,000-step run beside the 50,000-step run it continued)."""
    return (longer.total_steps > shorter.total_steps and set(shorter.seeds) <= set(longer.seeds)
            and (longer.env, longer.scheme, longer.horizon, longer.attention, recipe_name(longer))
            == (shorter.env, shorter.scheme, shorter.horizon, shorter.attention, recipe_name(shorter)))


def weights_kept(runs: Iterable[Path]) -> dict[str, bool]:
    """For each finished run folder of ``runs``: does ``book/results`` keep its ``weights.pt``?
    Where :func:`book_reads_weights`, unless a longer stored run whose weights a page reads too
    :func:`supersedes` it (the pages evaluate the longest run of a variant, and two copies of its
    networks would double the weight the book carries in git)."""
    configs = {Path(r).name: load_config(r) for r in runs}
    read = [cfg for cfg in configs.values() if book_reads_weights(cfg)]
    return {name: book_reads_weights(cfg) and not any(supersedes(other, cfg) for other in read)
            for name, cfg in configs.items()}


def store_runs(results: str | Path, keep: str | Path, dry_run: bool = False) -> list[dict]:
    """Prepare the finished runs below ``results`` for git: move each ``checkpoint.pt``, and each
    ``weights.pt`` that no page reads (:func:`weights_kept`), to ``keep/<run>/`` (a
    git-ignored folder; a checkpoint there continues the run once moved back). Unfinished runs are
    left alone. Returns one row per file moved (``run``, ``file``, ``to``); ``dry_run`` moves nothing."""
    import shutil

    results, keep = resolve_results(results), Path(keep)
    moved = []
    finished = find_runs_complete(results)
    kept = weights_kept(finished)
    for run in finished:
        names = ["checkpoint.pt"] + ([] if kept[run.name] else ["weights.pt"])
        for name in names:
            src = run / name
            if not src.exists():
                continue
            dst = keep / run.relative_to(results) / name
            if dst.exists():
                raise FileExistsError(f"{dst} exists already; move it away before storing {src}")
            if not dry_run:
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(src), str(dst))
            moved.append({"run": run.name, "file": name, "to": str(dst)})
    return moved


def find_runs_complete(root: str | Path) -> list[Path]:
    """The run folders below ``root`` whose metrics reach their config's ``total_steps``."""
    from .runs import find_runs

    return [r for r in find_runs(root) if is_complete(r, load_config(r))]
