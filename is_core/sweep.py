"""Named experiments as data, and the sweep that trains them (``python -m is_core sweep``).

An experiment is a list of run requests (setting, scheme variant, and for a recipe study the
recipe's overrides); a profile sets the budget, the seeds and the preset. :func:`jobs` turns
``(experiment, profile)`` into jobs, one run folder each (seeds stacked inside the job), named by
:func:`is_core.experiments.run_name`, so a sweep, a figure notebook and the book find the same
folders. :func:`run_sweep` skips finished runs, resumes partial ones from their checkpoints and
trains the missing ones, on a local process pool (one worker per core, one torch thread each) or
as Ray tasks. A lock file beside each run folder keeps two sweeps on the same results root from
training the same run at once.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import TrainConfig, preset
from .experiments import RunRequest, resolve_results, run_name


@dataclass(frozen=True)
class Request:
    """One run an experiment needs: a :class:`~is_core.experiments.RunRequest` plus, for a recipe
    study, the overrides of the recipe (``(field, value)`` pairs) and, where the experiment fixes
    them whatever the profile, its own preset, steps and seeds (``None``: the profile's)."""

    env: str
    scheme: str
    horizon: int = 5
    attention: bool = True
    overrides: tuple = ()
    preset: str | None = None
    steps: int | None = None
    seeds: tuple | None = None


@dataclass(frozen=True)
class Experiment:
    name: str
    description: str
    requests: tuple


@dataclass(frozen=True)
class Profile:
    """Budget of a sweep: the preset, steps and seeds of every request that does not fix its own.
    ``force`` makes the profile's values win over the requests' own (the ``ci`` profile: every job
    runs for seconds)."""

    preset: str
    steps: int
    seeds: tuple
    force: bool = False


#: Where ``python -m is_core store`` moves finished runs' checkpoints (git-ignored), and where a
#: sweep looks for the checkpoint of a shorter run to continue (:func:`shorter_run`).
DEFAULT_KEEP = "runs/checkpoints"

PROFILES: dict[str, Profile] = {
    "ci": Profile("smoke", 1_000, (0,), force=True),
    "book_r1": Profile("book_r1", 30_000, (0, 1, 2)),
    "book": Profile("book", 100_000, (0, 1, 2, 3, 4)),
    # the short-budget recipe at the study's budget (book/short_budget.md)
    "short": Profile("short", 50_000, (0, 1, 2, 3, 4)),
    # the same recipe at twice the budget (issue 14's bar: >= 100,000 steps); each job continues its
    # 50,000-step run where that run's checkpoint is on disk (:func:`shorter_run`)
    "short-100k": Profile("short", 100_000, (0, 1, 2, 3, 4)),
    # and at four times the study's budget, where the 100,000-step curves are still rising (issue 14: "more where
    # the curves are still rising"); continues each 100,000-step run from its checkpoint likewise
    "short-200k": Profile("short", 200_000, (0, 1, 2, 3, 4)),
    # and at 300,000 steps, continuing the 200,000-step runs likewise: PP N=4's MADDPG, still rising at 200,000
    # steps and not yet above random actions there (issue 14's bar)
    "short-300k": Profile("short", 300_000, (0, 1, 2, 3, 4)),
    # issue 14's fallback where the short recipe misses its bar: the paper's recipe (matched to the
    # authors' update) at 300,000 steps, by which the authors' own code learned PP N=2 here
    "paper-300k": Profile("paper", 300_000, (0, 1, 2, 3, 4)),
    "full": Profile("paper", 3_010_000, tuple(range(10))),
}

FIG3_SCHEMES = ("maddpg", "dial", "tarmac", "comm_oa", "atoc", "is")
#: the candidate recipes of the short-budget study, screened on MADDPG first (name -> overrides).
#: Not screened, for want of CPU time: ``update_every=2`` alone (1.6x the cost of a run), n-step
#: returns, TD3's smoothing and delay, layer normalisation, several environments per seed.
SHORT_CANDIDATES: dict[str, tuple] = {
    "paper": (),
    "action-reg": (("action_reg", 1e-3),),
    "grad-clip": (("grad_clip", 0.5),),
    "sigma-0.3": (("exploration_sigma", 0.3),),
    "actor-lr-1e-4": (("actor_lr", 1e-4),),
    "reg-clip": (("action_reg", 1e-3), ("grad_clip", 0.5)),
    # added after the first screen results (action-reg the only lever that helped): the penalty
    # with twice the gradient steps per environment step
    "reg-updates-x2": (("action_reg", 1e-3), ("update_every", 2)),
    # added after the diagnosis (book/short_budget.md): with update_after=1 the actor is trained
    # for 10,000 steps on the random warm-up's data and is saturated before it first acts; these
    # start the gradient steps when the warm-up ends
    "reg-warmup": (("action_reg", 1e-3), ("update_after", 10_000)),
    "warmup": (("update_after", 10_000),),
    # and the best of these with twice the gradient steps per environment step
    "reg-warmup-x2": (("action_reg", 1e-3), ("update_after", 10_000), ("update_every", 2)),
}

#: the candidates that the second stage runs with IS (the paper preset and the screen's best)
SHORT_IS_CANDIDATES: tuple = ("paper", "action-reg", "reg-warmup", "reg-warmup-x2")


def _experiments() -> dict[str, Experiment]:
    ex: list[Experiment] = []
    for env, name in (("PP-N2-v0", "pp-n2"), ("PP-N3-v0", "pp-n3"), ("PP-N4-v0", "pp-n4"), ("CN-N3-v0", "cn-n3"),
                      ("TJ-N3-v0", "tj-n3"), ("TJ-N4-v0", "tj-n4")):
        ex.append(Experiment(f"fig3-{name}", f"Fig. 3: the six schemes on {env}", tuple(Request(env, s) for s in FIG3_SCHEMES)))
    for env, name in (("PP-N4-v0", "pp-n4"), ("TJ-N3-v0", "tj-n3")):
        ex.append(Experiment(f"fig4-{name}", f"Fig. 4: IS with H = 3, 5, 7 and without attention on {env} "
                             "(MADDPG, Fig. 3's run, drawn beside them as the reference)",
                             (Request(env, "maddpg"),) + tuple(Request(env, "is", h) for h in (3, 5, 7))
                             + (Request(env, "is", 5, False),)))
    for env, name in (("PP-N2-v0", "pp-n2"), ("PP-N3-v0", "pp-n3")):
        ex.append(Experiment(f"fig6-{name}", f"Fig. 6: MADDPG, MADDPG-p and IS on {env}",
                             tuple(Request(env, s) for s in ("maddpg", "maddpg_p", "is"))))
    ex.append(Experiment("table1", "Table 1 and Fig. 5: IS on PP N=3, fully and partially observable",
                         (Request("PP-N3-v0", "is"), Request("PP-N3-PO-v0", "is"))))
    # beyond the paper: IS ends higher partially observable than fully observable (book/beyond_the_paper.md);
    # the same two tasks with MADDPG, which sends no message, tell whether that gap is IS's own
    ex.append(Experiment("table1-maddpg", "Beyond the paper: MADDPG on PP N=3, fully and partially observable "
                         "(is Table 1's return gap IS's own?)",
                         (Request("PP-N3-v0", "maddpg"), Request("PP-N3-PO-v0", "maddpg"))))
    ex.append(Experiment("short-budget", "The short-budget study, screening: MADDPG on PP-N2, 5 seeds, 50,000 steps, "
                         "the paper preset against each candidate recipe",
                         tuple(Request("PP-N2-v0", "maddpg", overrides=o, preset="book", steps=50_000, seeds=(0, 1, 2, 3, 4))
                               for o in SHORT_CANDIDATES.values())))
    ex.append(Experiment("short-budget-is", "The short-budget study, second stage: IS on PP-N2, 5 seeds, 50,000 steps, "
                         "the paper preset and the best candidates of the MADDPG screen",
                         tuple(Request("PP-N2-v0", "is", overrides=SHORT_CANDIDATES[c], preset="book", steps=50_000,
                                       seeds=(0, 1, 2, 3, 4)) for c in SHORT_IS_CANDIDATES)))
    ex.append(Experiment("short-budget-100k", "The short-budget study at twice the budget: MADDPG and IS with the short "
                         "recipe on PP-N2, 5 seeds, 100,000 steps (continuing the 50,000-step runs where their checkpoints exist)",
                         tuple(Request("PP-N2-v0", s, preset="short", steps=100_000, seeds=(0, 1, 2, 3, 4)) for s in ("maddpg", "is"))))
    ex.append(Experiment("short-budget-confirm", "The short recipe where the paper preset is compared: MADDPG on PP-N3 and "
                         "CN-N3, the paper and short presets, 3 seeds, 50,000 steps",
                         tuple(Request(env, "maddpg", preset=p, steps=50_000, seeds=(0, 1, 2))
                               for env in ("PP-N3-v0", "CN-N3-v0") for p in ("book", "short"))))
    ex.append(Experiment("authors-parity", "IS on PP-N2 beside the authors' curve: the authors and paper presets, 3 seeds, "
                         "100,000 steps (the authors' curve's length), and MADDPG with the paper preset beside them",
                         tuple(Request("PP-N2-v0", "is", preset=p, steps=100_000, seeds=(0, 1, 2)) for p in ("authors", "book"))
                         + (Request("PP-N2-v0", "maddpg", preset="book", steps=100_000, seeds=(0, 1, 2)),)))
    return {e.name: e for e in ex}


#: every named experiment; notebooks, the book driver and the sweep command read runs from here
EXPERIMENTS: dict[str, Experiment] = _experiments()


@dataclass(frozen=True)
class Job:
    """One run folder to make: its config (seeds stacked) and where it goes."""

    experiment: str
    config: TrainConfig
    run_dir: Path

    @property
    def name(self) -> str:
        return self.run_dir.name


def _profile_of(names: Sequence[str], profile: str) -> Profile:
    """The profile, once the experiment names and the profile name are checked (errors name the allowed ones)."""
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; allowed: {', '.join(EXPERIMENTS)}")
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; allowed: {', '.join(PROFILES)}")
    return PROFILES[profile]


def jobs(names: Sequence[str], profile: str = "book", results: str | Path = "book/results", device: str = "cpu",
         seeds: Sequence[int] | None = None) -> list[Job]:
    """The jobs of the named experiments under ``profile``, without duplicates (two experiments
    that need the same run share its job), each to train on ``device`` (not part of a run's recipe
    or folder name: a run trained on a GPU is stored where its CPU twin would be).

    ``seeds``: train these seeds in place of each job's own, a seed shard of it (:mod:`is_core.shards`:
    ``python -m is_core merge`` makes the run of all the seeds from its finished shards)."""
    prof = _profile_of(names, profile)
    if seeds is not None:
        seeds = tuple(int(s) for s in seeds)
        if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
            raise ValueError(f"--seeds: give distinct non-negative integers (got {list(seeds)})")
    root = resolve_results(results)
    out: dict[str, Job] = {}
    for name in names:
        for r in EXPERIMENTS[name].requests:
            own = not prof.force
            base = preset(r.preset if (own and r.preset) else prof.preset)
            steps = r.steps if (own and r.steps) else prof.steps
            members = seeds if seeds is not None else (r.seeds if (own and r.seeds) else prof.seeds)
            cfg = RunRequest(r.env, r.scheme, r.horizon, r.attention).config(base, members, steps)
            cfg = cfg.replace(progress=False, threads=1, device=device, **dict(r.overrides)).resolve()
            run_dir = root / run_name(cfg)
            out.setdefault(run_dir.name, Job(name, cfg, run_dir))
    return list(out.values())


def figure_runs(names: Sequence[str], profile: str = "book", envs: Sequence[str] = (),
                schemes: Sequence[str] = ()) -> tuple[list, list, int, TrainConfig]:
    """What a figure notebook loads (or trains) for the named experiments under ``profile``: the
    :class:`~is_core.experiments.RunRequest` s in the experiments' order without repeats, the seeds,
    the steps and the base config. ``envs``/``schemes`` narrow the selection (empty: all); a study
    experiment (requests with their own recipe or budget) is refused, its notebook reads it."""
    prof = _profile_of(names, profile)
    out: list = []
    for name in names:
        for r in EXPERIMENTS[name].requests:
            if r.overrides or r.preset or r.steps or r.seeds:
                raise ValueError(f"experiment {name!r} is a study with its own recipe or budget, not a figure's grid")
            rr = RunRequest(r.env, r.scheme, r.horizon, r.attention)
            if (not envs or r.env in envs) and (not schemes or r.scheme in schemes) and rr not in out:
                out.append(rr)
    if not out:
        raise ValueError(f"no run of {list(names)} is on envs {list(envs)} with schemes {list(schemes)}")
    return out, list(prof.seeds), prof.steps, preset(prof.preset)


def command(names: Sequence[str], profile: str = "book", match: Sequence[str] = ()) -> str:
    """The one ``sweep`` command line that (re)trains the runs of ``names`` under ``profile``
    (what every figure page prints under its figure)."""
    _profile_of(names, profile)
    return " ".join(["python -m is_core sweep", *names, "--profile", profile, *(f"--match {m}" for m in match)])


def stored_at_longest(names: Sequence[str], profiles: Sequence[str], root: str | Path,
                      schemes: Sequence[str] = ()):
    """The stored runs of the experiments ``names`` under each sweep profile of ``profiles``
    (nothing is trained), every seed of a scheme read from its longest run
    (:func:`is_core.report.one_run_per_seed`): a panel drawn from them shows each scheme at the
    longest budget stored for it, say 100,000 steps where the ``short-100k`` run is stored and
    50,000 where only the ``short`` one is. Returns the metrics frame, the number of runs of the
    grid (the requests of ``names``) and the base config of the first profile."""
    import pandas as pd

    from .experiments import ensure_runs
    from .report import one_run_per_seed

    if not profiles:
        raise ValueError("stored_at_longest needs at least one sweep profile, e.g. ['short', 'short-100k']")
    frames = []
    for profile in profiles:
        requests, seeds, steps, base = figure_runs(names, profile, schemes=schemes)
        frames.append(ensure_runs(requests, resolve_results(root), seeds=seeds, steps=steps, base=base,
                                  train_missing=False))
    stored = [f for f in frames if len(f)]
    first, _, _, base0 = figure_runs(names, profiles[0], schemes=schemes)
    return one_run_per_seed(pd.concat(stored, ignore_index=True) if stored else frames[0]), len(first), base0


def runs_to_evaluate(names: Sequence[str], profile: str, root: str | Path, longer_profile: str = "",
                     schemes: Sequence[str] = ("is",), envs: Sequence[str] = (), train_missing: bool = True):
    """The metrics of the runs whose weights a page evaluates (Table 1, Fig. 5): with
    ``longer_profile``, each seed from its longest stored run under ``profile`` and ``longer_profile``
    (:func:`stored_at_longest`, nothing trained), the run whose ``weights.pt`` ``store`` keeps; without
    it, the runs of ``profile`` (:func:`is_core.experiments.ensure_runs`, training the missing ones when
    ``train_missing``). ``envs`` keeps only those environments."""
    from .experiments import ensure_runs

    if longer_profile:
        df, _, _ = stored_at_longest(names, [profile, longer_profile], root, schemes=schemes)
    else:
        requests, seeds, steps, base = figure_runs(names, profile, envs=envs, schemes=schemes)
        df = ensure_runs(requests, resolve_results(root), seeds=seeds, steps=steps, base=base, train_missing=train_missing)
    return df[df["env"].isin(envs)] if envs and len(df) else df


@dataclass(frozen=True)
class LongerRuns:
    """What a figure page draws a second time at a longer budget (:func:`longer_runs`)."""

    df: Any  # the stored runs' evaluations (empty when none is stored, or no experiment is named)
    steps: int  # the longer profile's budget (0 when no experiment is named)
    envs: list  # the settings of the requested runs, in the experiments' order
    base: TrainConfig | None  # the profile's base config (evaluation episodes and seed of the references)
    caption: str  # which runs are stored, which are missing, and the sweep command that trains them


def longer_runs(names: Sequence[str], profile: str, root: str | Path, schemes: Sequence[str] = ()) -> LongerRuns:
    """The stored runs of the experiments ``names`` under the longer ``profile`` (say ``short-100k``),
    for a page that draws its panels again at that budget where runs are stored; nothing is trained.
    ``names`` empty: nothing (the page draws no second figure)."""
    import pandas as pd

    from .experiments import describe_runs, ensure_runs, missing_runs

    if not names:
        return LongerRuns(pd.DataFrame(), 0, [], None, "")
    requests, seeds, steps, base = figure_runs(names, profile, schemes=schemes)
    df = ensure_runs(requests, resolve_results(root), seeds=seeds, steps=steps, base=base, train_missing=False)
    caption = (f"Profile `{profile}`, {steps:,} steps. " + describe_runs(df) + missing_runs(requests, df)
               + f" Train them: `{command(names, profile)}`")
    return LongerRuns(df, steps, list(dict.fromkeys(r.env for r in requests)), base, caption)


def select(job_list: Sequence[Job], match: Sequence[str] = ()) -> list[Job]:
    """The jobs whose run folder name contains every text of ``match`` (all jobs when it is empty);
    an empty selection is an error naming the folders there were."""
    out = [j for j in job_list if all(m in j.run_dir.name for m in match)]
    if not out:
        names = ", ".join(j.run_dir.name for j in job_list)
        raise ValueError(f"no job's run folder contains all of {list(match)}; the jobs are: {names}")
    return out


def job_state(job: Job) -> str:
    """``done`` (reached its total steps), ``partial`` (a checkpoint to resume from) or ``missing``."""
    from .runs import load_metrics, reached_total_steps

    d = job.run_dir
    if (d / "metrics.csv").exists() and reached_total_steps(load_metrics(d), job.config.total_steps):
        return "done"
    if (d / "checkpoint.pt").exists():
        return "partial"
    return "missing"


def _readable(run_dir: Path) -> bool:
    """Whether the run's checkpoint loads (a damaged one is never continued)."""
    from .runs import CorruptCheckpoint, load_checkpoint

    try:
        load_checkpoint(run_dir)
    except CorruptCheckpoint:
        return False
    return True


def shorter_run(job: Job, keep: str | Path | None = None) -> tuple[int, Path, Path] | None:
    """The longest finished run beside ``job``'s folder that differs from it only in ``total_steps``
    (fewer) and the recorded ``preset`` name, and whose final ``checkpoint.pt`` still exists: in its
    own folder, or in ``keep/<run>/`` where ``python -m is_core store`` moved it (checkpoints are
    not stored in git, so this helps on the machine that trained it). Returns ``(its total steps,
    its folder, the folder holding its checkpoint)``, or ``None``; a damaged checkpoint is never
    chosen."""
    from .runs import load_config

    same = lambda c: {k: v for k, v in c.to_dict().items() if k not in ("total_steps", "preset")}  # noqa: E731
    parent, want = job.run_dir.parent, same(job.config)
    best = None
    for cand in sorted(parent.iterdir()) if parent.exists() else []:
        if cand == job.run_dir or not cand.is_dir() or not (cand / "config.json").exists():
            continue
        held = next((d for d in (cand, Path(keep) / cand.name if keep is not None else None)
                     if d is not None and (d / "checkpoint.pt").exists()), None)
        if held is None:
            continue
        cfg = load_config(cand)
        if cfg.total_steps >= job.config.total_steps or same(cfg) != want:
            continue
        if job_state(Job("", cfg, cand)) == "done" and (best is None or cfg.total_steps > best[0]) and _readable(held):
            best = (cfg.total_steps, cand, held)
    return best


def continue_from_shorter(job: Job, keep: str | Path | None = None) -> Path | None:
    """Seed a missing job's run folder from :func:`shorter_run`: its checkpoint, metrics and config
    (with the new ``total_steps``) are copied (the stored checkpoint stays where it is), and the job
    then resumes from there. Nothing in training depends on ``total_steps``, so the result is the
    run a fresh start would give (tests/test_sweep.py). Returns the folder it continued, or ``None``."""
    from .runs import atomic_write_bytes

    found = shorter_run(job, keep)
    if found is None:
        return None
    _, src, held = found
    job.run_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src / "metrics.csv", job.run_dir / "metrics.csv")
    shutil.copy2(held / "checkpoint.pt", job.run_dir / "checkpoint.pt")
    record = json.loads((src / "config.json").read_text())
    record["config"]["total_steps"] = job.config.total_steps
    record["continued_from"] = src.name
    atomic_write_bytes(job.run_dir / "config.json", lambda f: f.write(json.dumps(record, indent=2).encode()))
    return src


# ----------------------------------------------------------------------------- estimates
def measured_rate(job: Job, results: str | Path, rates: "pd.DataFrame | None" = None) -> float | None:
    """Estimated environment steps per second over all seeds of ``job``, from the finished runs
    below ``results`` (or their :func:`run_rates`, ``rates``): :func:`loglinear_rate` where the
    stored runs have seen the job's variant and task family, else :func:`pick_rate`; ``None`` if
    no run of the scheme is stored. For a job that continues a shorter run the whole-run rate is
    optimistic: the nearly free random warm-up is in the part already trained, and the stored
    `short` runs' whole-run rates are 1.11x (100,000 steps) and 1.24x (50,000 steps) their rates
    after it (:func:`warmup_rates`)."""
    from .config import recipe_name
    from .experiments import variant_label
    from .runs import load_all_metrics

    cfg = job.config
    if rates is None:
        rates = run_rates(load_all_metrics(resolve_results(results), complete_only=True))
    variant = variant_label(cfg.scheme, cfg.horizon, cfg.attention)
    fitted = loglinear_rate(rates, variant, cfg.env, recipe_name(cfg))
    return fitted if fitted is not None else pick_rate(rates, cfg.scheme, recipe_name(cfg), cfg.env)


def run_rates(df) -> "pd.DataFrame":
    """One row per run of ``df`` (metrics of :func:`is_core.runs.load_all_metrics`): ``run``, ``scheme``,
    ``variant`` (the legend label, :func:`is_core.experiments.variant_label`), ``recipe``, ``env``,
    ``rate``, the environment steps over all seeds per second of the whole run (last step x seeds
    / the run's training time), and ``clock``, which time that is: ``cpu`` (the training process's
    CPU seconds, ``cpu_time_s``: what the dry run's CPU hours estimate, and not inflated by time spent
    waiting for a core another process holds) where the run logged it for its whole length (runs
    trained before the column existed did not), else ``wall`` (``wall_time_s``, which a busy machine
    inflates). The whole run, not the
    logged per-interval rate: the random warm-up without updates runs several times faster than
    the rest. A ``df`` that is already such a table (it has a ``rate`` column) is returned as it is."""
    import math

    import pandas as pd

    from .experiments import variant_label
    from .runs import run_seconds

    cols = ["run", "scheme", "variant", "recipe", "env", "rate", "clock"]
    if "rate" in getattr(df, "columns", ()):  # already rates
        return df

    def seconds(g) -> tuple[float, str]:
        cpu = run_seconds(g, "cpu_time_s") if "cpu_time_s" in g.columns else math.nan
        return (cpu, "cpu") if math.isfinite(cpu) and cpu > 0 else (run_seconds(g, "wall_time_s"), "wall")

    rows = []
    for name, g in (df.groupby("run") if len(df) else []):
        secs, clock = seconds(g)
        if not secs > 0:
            continue
        rows.append({"run": name, "scheme": g["scheme"].iloc[0], "recipe": g["recipe"].iloc[0], "env": g["env"].iloc[0],
                     "variant": variant_label(g["scheme"].iloc[0], int(g["horizon"].iloc[0]), bool(g["attention"].iloc[0]))
                     if {"horizon", "attention"} <= set(g.columns) else g["scheme"].iloc[0],
                     "rate": g["step"].max() * g["seed"].nunique() / secs, "clock": clock})
    return pd.DataFrame(rows, columns=cols)


def warmup_rates(df, warmup_steps: int | None = None) -> "pd.DataFrame":
    """What the random warm-up does to a run's rate, per finished run of ``df`` (metrics of
    :func:`is_core.runs.load_all_metrics`) that logged the warm-up's last step: ``run``, ``steps``,
    ``warmup_steps``, ``clock`` (as :func:`run_rates` times it), ``whole_over_after`` (the whole-run
    rate over the rate of the steps after the warm-up; a warm-up that cost nothing would give steps /
    (steps - warmup_steps)) and ``warmup_speedup`` (the warm-up's rate over the rate after it). The
    dry run prices every remaining step at the whole-run rate, so a job whose steps all come after
    the warm-up (one that continues a shorter run) is priced low by about ``whole_over_after``.

    ``warmup_steps``: each run's own ``TrainConfig.warmup_steps`` (the ``warmup_steps`` column that
    :func:`is_core.runs.load_all_metrics` adds) unless given here for every run."""
    import pandas as pd

    if warmup_steps is None and "warmup_steps" not in getattr(df, "columns", ()):
        raise ValueError("warmup_rates needs each run's warm-up length: pass metrics from "
                         "is_core.runs.load_all_metrics (they carry a warmup_steps column) or warmup_steps=<int>")
    clocks = run_rates(df).set_index("run")["clock"]
    rows = []
    for name, g in (df.groupby("run") if len(df) else []):
        w = int(g["warmup_steps"].iloc[0]) if warmup_steps is None else int(warmup_steps)
        g = g[g["seed"] == g["seed"].min()].set_index("step").sort_index()
        last = int(g.index.max())
        if name not in clocks.index or w <= 0 or w not in g.index or last <= w:
            continue
        t = g["cpu_time_s" if clocks[name] == "cpu" else "wall_time_s"]
        after = (last - w) / (t[last] - t[w])
        rows.append({"run": name, "steps": last, "warmup_steps": w, "clock": clocks[name],
                     "whole_over_after": last / t[last] / after, "warmup_speedup": w / t[w] / after})
    return pd.DataFrame(rows, columns=["run", "steps", "warmup_steps", "clock", "whole_over_after", "warmup_speedup"])


def _family_and_agents(env: str) -> tuple[str, int]:
    """``PP-N3-PO-v0`` -> ``("PP-PO", 3)``; an id without ``-N<k>`` is its own family with one agent."""
    from .envs import parse_id

    parts = parse_id(env)
    return (parts[0] + ("-PO" if parts[2] else ""), parts[1]) if parts else (env, 1)


#: the fewest runs of each clock a pool must hold for :func:`loglinear_rate` to fit the clock as a factor
MIN_RUNS_PER_CLOCK = 5


def loglinear_rate(rates: "pd.DataFrame", variant: str, env: str, recipe: str, clock: str = "cpu") -> float | None:
    """The rate of ``variant`` on ``env`` under ``recipe`` from a multiplicative model fitted to the
    stored runs' rates (:func:`run_rates`): log rate = constant + variant + task family (PP, PP-PO,
    CN, TJ) + b log(agents) (+ recipe) (+ clock), least squares over the runs of the same recipe
    when they include the variant and the family, else over all runs with the recipe as a factor; ``None``
    when no pool has both. A variant's cost measured on one setting and a setting's cost measured
    with other schemes combine, and a new agent count is extrapolated along ``b`` (fitted on this
    project's runs: about -1.2, a step with 4 agents costs 1.4x one with 3) when some family of the
    pool has two agent counts; otherwise the environment itself must be in the pool. ``clock`` is
    the clock the estimate is for (:func:`run_rates`' column): ``cpu``, the dry run's CPU hours, by
    default. Where the pool holds runs timed by both clocks, at least :data:`MIN_RUNS_PER_CLOCK` of
    each (one run of a clock would set the factor by its own residual: the `paper` recipe's pool,
    with one CPU-timed MADDPG run, priced IS on PP N=4 ten times faster than its wall-timed runs),
    it is a factor, so that the wall-clock rates of older runs, which carry the load they ran
    under and the machines they ran on, do not drag the estimate for a run timed by its CPU
    seconds (left out in turn, the clock factor took the share of stored runs estimated within
    1.5x from 65% to 79%, 2026-12-21). How well it
    predicts the stored runs, each left out in turn, beside :func:`pick_rate`:
    ``benchmarks/bench_estimate.py`` (:func:`estimate_errors`; the performance page quotes it)."""
    import numpy as np
    import pandas as pd

    r = run_rates(rates)
    if r.empty:
        return None
    fam, n = zip(*map(_family_and_agents, r["env"]))
    r = r.assign(family=list(fam), log_agents=np.log(np.asarray(n, dtype=float)))
    qfam, qn = _family_and_agents(env)
    for pool in (r[r["recipe"] == recipe], r):
        if not ((pool["variant"] == variant).any() and (pool["family"] == qfam).any()):
            continue
        if not (pool["env"] == env).any() and not (pool.groupby("family")["log_agents"].nunique() > 1).any():
            continue  # a new agent count, and no family shows how the cost grows with it
        factors = (["variant", "family"] + (["recipe"] if pool["recipe"].nunique() > 1 else [])
                   + (["clock"] if "clock" in pool.columns and pool["clock"].nunique() > 1
                      and pool["clock"].value_counts().min() >= MIN_RUNS_PER_CLOCK else []))
        query = pd.DataFrame([{"variant": variant, "family": qfam, "recipe": recipe, "clock": clock, "log_agents": np.log(qn)}])
        both = pd.concat([pool[factors + ["log_agents"]], query[factors + ["log_agents"]]], ignore_index=True)
        x = pd.get_dummies(both, columns=factors, dtype=float)
        x.insert(0, "constant", 1.0)
        x = x.to_numpy(dtype=float)
        w, *_ = np.linalg.lstsq(x[:-1], np.log(pool["rate"].to_numpy(dtype=float)), rcond=None)
        return float(np.exp(x[-1] @ w))
    return None


def estimate_errors(rates: "pd.DataFrame", recipe: str | None = None) -> "pd.DataFrame":
    """How well the two rate estimates predict the stored runs: each run of ``recipe`` (all runs:
    ``None``) is left out in turn and estimated from the others, by :func:`loglinear_rate` and by
    :func:`pick_rate` (the log-linear one for the clock the run was timed by). One row per run:
    ``run`` (its ``env`` and ``variant``), the measured ``rate`` and each estimate over it (``loglinear``, ``nearest``; NaN where it has nothing to go
    on)."""
    import math

    import pandas as pd

    r = run_rates(rates).reset_index(drop=True)
    rows = []
    for i, row in r.iterrows():
        if recipe is not None and row["recipe"] != recipe:
            continue
        rest = r.drop(index=i)
        fit = loglinear_rate(rest, row["variant"], row["env"], row["recipe"], row.get("clock", "cpu"))
        near = pick_rate(rest, row["scheme"], row["recipe"], row["env"])
        rows.append({"run": row.get("run", ""), "env": row["env"], "variant": row["variant"], "rate": row["rate"],
                     "loglinear": fit / row["rate"] if fit else math.nan, "nearest": near / row["rate"] if near else math.nan})
    return pd.DataFrame(rows, columns=["run", "env", "variant", "rate", "loglinear", "nearest"])


def pick_rate(df, scheme: str, recipe: str, env: str) -> float | None:
    """The median whole-run rate (:func:`run_rates`) of the first non-empty pool of finished runs of
    ``scheme``: same recipe and environment, then same environment (any recipe), then same recipe,
    then any. The environment comes before the recipe: the agent count changes the cost of a step
    more than the recipe does."""
    if df.empty:
        return None
    r = run_rates(df)
    same = r[r["scheme"] == scheme]
    pools = (same[(same["recipe"] == recipe) & (same["env"] == env)], same[same["env"] == env],
             same[same["recipe"] == recipe], same)
    for pool in pools:
        if len(pool):
            return float(pool["rate"].median())
    return None


def remaining_steps(job: Job, keep: str | Path | None = None) -> int:
    """Environment steps per seed still to train (from the last checkpoint's step, or from the
    shorter run it will continue, :func:`shorter_run`)."""
    from .runs import load_metrics

    state = job_state(job)
    if state == "done":
        return 0
    found = shorter_run(job, keep) if state == "missing" else None
    done = found[0] if found else 0
    if state == "partial" and (job.run_dir / "metrics.csv").exists():
        m = load_metrics(job.run_dir)
        done = int(m["step"].max()) if len(m) else 0
        done -= done % job.config.checkpoint_every  # a resume restarts from the last checkpoint
    return job.config.total_steps - done


def rate_pool(results: str | Path, rates_from: Sequence[str | Path] = ()) -> "pd.DataFrame":
    """:func:`run_rates` of the finished runs below ``results`` and below each root of ``rates_from``
    (the CLI's ``--rates-from``, by default the book's stored runs), so that a sweep into a results
    root of its own is priced from runs measured elsewhere; a run folder found in several roots
    counts once, from the first root that holds it."""
    import pandas as pd

    from .runs import load_all_metrics

    tables, seen, roots = [], set(), []
    for root in (results, *rates_from):
        path = resolve_results(root).resolve()
        if path in roots or not path.is_dir():
            continue
        roots.append(path)
        r = run_rates(load_all_metrics(path, complete_only=True))
        r = r[~r["run"].isin(seen)]
        seen.update(r["run"])
        tables.append(r)
    tables = [t for t in tables if len(t)]
    return pd.concat(tables, ignore_index=True) if tables else run_rates([])


def plan(job_list: Sequence[Job], results: str | Path, keep: str | Path | None = None,
         rates_from: Sequence[str | Path] = ()) -> list[dict[str, Any]]:
    """One row per job for ``--dry-run``: folder, steps, seeds, state (``missing (from N)``: it
    will continue the finished N-step run, :func:`shorter_run`) and the estimated CPU hours
    (remaining seed-steps over the estimated rate of :func:`measured_rate`, one core per job),
    priced from the finished runs of :func:`rate_pool` (``results`` and ``rates_from``)."""
    rates = rate_pool(results, rates_from)
    rows = []
    for j in job_list:
        rate = measured_rate(j, results, rates)
        state = job_state(j)
        found = shorter_run(j, keep) if state == "missing" else None
        seed_steps = remaining_steps(j, keep) * len(j.config.seeds)
        rows.append({"experiment": j.experiment, "run": j.name, "steps": j.config.total_steps,
                     "seeds": " ".join(map(str, j.config.seeds)), "state": state + (f" (from {found[0]})" if found else ""),
                     "cpu_hours": seed_steps / rate / 3600 if rate else math.nan})
    return rows


# ----------------------------------------------------------------------------- locks
class RunLocked(RuntimeError):
    """Another live process trains this run folder."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass
class RunLock:
    """``<run folder>.lock`` beside the run folder, created exclusively; holds pid, host and time.
    A lock whose process is gone (same host) is stale and taken over."""

    run_dir: Path
    path: Path = field(init=False)

    def __post_init__(self):
        self.path = self.run_dir.with_name(self.run_dir.name + ".lock")

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    held = json.loads(self.path.read_text())
                except (OSError, ValueError):
                    held = {}
                if held.get("host") == me["host"] and isinstance(held.get("pid"), int) and not _alive(held["pid"]):
                    self.path.unlink(missing_ok=True)  # stale: its process is gone
                    continue
                raise RunLocked(f"{self.run_dir.name}: locked by process {held.get('pid')} on {held.get('host')} "
                                f"({self.path}); skipped") from None
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            return
        raise RunLocked(f"{self.run_dir.name}: could not take the lock {self.path}")

    def release(self) -> None:
        self.path.unlink(missing_ok=True)

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()


# ----------------------------------------------------------------------------- running
def run_job(config: dict, run_dir: str, log: Sequence[str] = (), keep: str | None = None) -> dict[str, Any]:
    """Train one job to its end in this process (skip if done, resume if partial, else continue a
    shorter finished run whose checkpoint is in its folder or in ``keep``, :func:`shorter_run`);
    what a worker runs (``log``: optional loggers, :data:`is_core.tblog.LOGGERS`). Returns ``{"run", "result": done|skipped, "steps", "seconds"}``; raises on failure."""
    import torch

    torch.set_num_threads(1)
    from .train import train

    cfg = TrainConfig.from_dict(config).resolve()
    job = Job("", cfg, Path(run_dir))
    t0 = time.perf_counter()
    with RunLock(job.run_dir):
        state = job_state(job)
        if state == "done":
            return {"run": job.name, "result": "skipped", "steps": cfg.total_steps, "seconds": 0.0}
        if state == "missing" and job.run_dir.exists():
            shutil.rmtree(job.run_dir)  # killed before its first checkpoint: nothing to resume
        if state == "missing" and continue_from_shorter(job, keep) is not None:
            state = "partial"
        trainer = train(cfg, job.run_dir, resume=state == "partial", log=log)
    return {"run": job.name, "result": "done", "steps": trainer.step, "seconds": time.perf_counter() - t0}


def _failure(job: Job, exc: BaseException) -> dict[str, Any]:
    last = (str(exc).strip().splitlines() or [type(exc).__name__])[-1]
    result = "locked" if isinstance(exc, RunLocked) else "failed"
    return {"run": job.name, "result": result, "steps": None, "seconds": None, "detail": f"{type(exc).__name__}: {last}"}


def run_sweep(job_list: Sequence[Job], backend: str = "local", workers: int | None = None, address: str | None = None,
              progress: bool = True, echo=print, log: Sequence[str] = (), keep: str | Path | None = None) -> list[dict[str, Any]]:
    """Run every job; a failing job is reported and the others go on (``keep``: where ``python -m
    is_core store`` put finished runs' checkpoints, so that a longer job can continue one, see
    :func:`shorter_run`). Returns one row per job (``result``: done, skipped, failed or locked,
    with ``detail`` for the last two)."""
    keep = str(Path(keep).resolve()) if keep is not None else None
    todo = [j for j in job_list if job_state(j) != "done"]
    rows = [{"run": j.name, "result": "skipped", "steps": j.config.total_steps, "seconds": 0.0} for j in job_list if j not in todo]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(job_list), initial=len(rows), unit="job", desc="sweep")

    def finished(row):
        rows.append(row)
        echo(f"[{row['result']}] {row['run']}" + (f" ({row['detail']})" if row.get("detail") else
                                                  f" ({row['seconds']:.0f} s)" if row.get("seconds") else ""))
        if bar is not None:
            bar.update(1)

    if backend == "local":
        _run_local(todo, workers or os.cpu_count() or 1, finished, tuple(log), keep)
    elif backend == "ray":
        _run_ray(todo, workers, address, finished, tuple(log), keep)
    else:
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    if bar is not None:
        bar.close()
    order = {j.name: k for k, j in enumerate(job_list)}
    return sorted(rows, key=lambda r: order.get(r["run"], 0))


def _run_local(todo: Sequence[Job], workers: int, finished, log: tuple = (), keep: str | None = None) -> None:
    import concurrent.futures as cf
    import multiprocessing as mp

    if not todo:
        return
    with cf.ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_job, j.config.to_dict(), str(j.run_dir), log, keep): j for j in todo}
        for fut in cf.as_completed(futures):
            job = futures[fut]
            try:
                finished(fut.result())
            except BaseException as e:  # noqa: BLE001 - a worker's failure is a row, not the end of the sweep
                finished(_failure(job, e))


def _run_ray(todo: Sequence[Job], workers: int | None, address: str | None, finished, log: tuple = (),
             keep: str | None = None) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError("the ray backend needs Ray: pip install 'ray>=2,<3' (requirements.txt pins it)") from None
    if not todo:
        return
    started = not ray.is_initialized()
    if started:
        _init_ray(ray, workers, address)
    try:
        _run_ray_tasks(ray, todo, finished, log, keep)
    finally:
        if started:
            ray.shutdown()


def _init_ray(ray, workers: int | None, address: str | None) -> None:
    """Start (no address) or join (address) a Ray instance for a sweep.

    A local instance's processes inherit the driver's environment when ``ray.init`` starts them,
    so the checkout's path is put on ``PYTHONPATH`` for that moment only (the workers then import
    this checkout's is_core even where it is not installed). A ``runtime_env`` would do the same
    but makes Ray start a second set of workers for it, beside the ones it prestarts (measured on
    this 2-core machine beside two training jobs: 4 tasks importing is_core took 5.9 s with the
    runtime_env, 3.2 s without; not yet re-measured by benchmarks/bench_sweep.py). On a cluster is_core must be installed
    on every node (or shipped with a runtime_env of the user's own ``ray.init``)."""
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "RAY_worker_niceness")}
    if address is None:
        # Ray starts its workers at nice 15 (its `worker_niceness`); beside any other work on the
        # machine they then get almost no CPU and a job seems to hang. Our tasks are the work.
        os.environ.setdefault("RAY_worker_niceness", "0")
        os.environ["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(Path(__file__).resolve().parents[1]), saved["PYTHONPATH"] or "") if p)
    try:
        ray.init(address=address, num_cpus=None if address else (workers or os.cpu_count()),
                 include_dashboard=False, log_to_driver=False)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_ray_tasks(ray, todo: Sequence[Job], finished, log: tuple = (), keep: str | None = None) -> None:
    """One Ray task per job (one CPU each); a task whose worker dies is retried by Ray (up to 3
    times) and resumes from the run's last checkpoint, since :func:`run_job` resumes partial runs."""
    task = ray.remote(num_cpus=1, max_retries=3, retry_exceptions=False)(run_job)
    refs = {task.remote(j.config.to_dict(), str(j.run_dir), log, keep): j for j in todo}
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        job = refs[ready[0]]
        try:
            finished(ray.get(ready[0]))
        except BaseException as e:  # noqa: BLE001
            cause = getattr(e, "cause", None) or e
            finished(_failure(job, cause))


def summary_table(rows: Sequence[dict[str, Any]]) -> str:
    """A plain-text summary of :func:`run_sweep`'s rows (counts, then the failed and locked jobs)."""
    counts = {k: sum(r["result"] == k for r in rows) for k in ("done", "skipped", "failed", "locked")}
    lines = ["sweep: " + ", ".join(f"{v} {k}" for k, v in counts.items())]
    for r in rows:
        if r["result"] in ("failed", "locked"):
            lines.append(f"  {r['result']:7s} {r['run']}: {r.get('detail', '')}")
    return "\n".join(lines)


def format_plan(rows: Sequence[dict[str, Any]]) -> str:
    import pandas as pd

    df = pd.DataFrame(rows)
    total = df["cpu_hours"].sum()  # NaN (no stored run to measure) counts as 0 here, and is named below
    text = df.to_string(index=False, float_format=lambda x: f"{x:.2f}")
    unknown = int(df["cpu_hours"].isna().sum())
    return text + f"\nestimated CPU time: {total:.2f} h" + (f" (+ {unknown} job(s) of a scheme with no stored run to measure)" if unknown else "")


#: the header lines of a saved plan (:func:`save_plan`), in order
PLAN_FIELDS = ("command", "date", "git_commit", "machine", "total_cpu_hours")


def save_plan(rows: Sequence[dict[str, Any]], path: str | Path, command: str) -> Path:
    """Write :func:`plan`'s rows to ``path`` as CSV (``--dry-run --save-plan``), after ``# field: value`` header lines
    saying what priced them: the command, the UTC date, the commit, the machine (:func:`is_core.runs.machine_facts`) and
    the total, so that a price a page quotes is read from the file its dry run wrote, not copied from a terminal.
    Refuses to overwrite a plan (a dry run is a dated record)."""
    import datetime

    import pandas as pd

    from .runs import git_commit, machine_facts

    path = Path(path)
    if path.exists():
        raise FileExistsError(f"--save-plan: {path} exists; a saved plan is a record of one dry run, never overwritten")
    df = pd.DataFrame(list(rows), columns=["experiment", "run", "steps", "seeds", "state", "cpu_hours"])
    facts = machine_facts()
    meta = {"command": command, "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%MZ"),
            "git_commit": git_commit() or "unknown",
            "machine": f"{facts['cpu']}, torch kernels {facts['cpu_capability']}, {facts['cores']} cores",
            "total_cpu_hours": f"{df['cpu_hours'].sum():.2f}"}
    path.parent.mkdir(parents=True, exist_ok=True)
    header = "".join(f"# {k}: {meta[k]}\n" for k in PLAN_FIELDS)
    path.write_text(header + df.to_csv(index=False, float_format="%.4f"))
    return path


def load_plan(path: str | Path) -> "tuple[pd.DataFrame, dict[str, str]]":
    """A plan :func:`save_plan` wrote: its rows (``cpu_hours`` as float) and its header fields."""
    import io

    import pandas as pd

    text = Path(path).read_text()
    meta = {}
    for line in text.splitlines():
        if not line.startswith("# "):
            break
        key, _, value = line[2:].partition(": ")
        meta[key] = value
    if tuple(meta) != PLAN_FIELDS:
        raise ValueError(f"{path}: not a saved plan (its header fields are {list(meta)}, a plan's are {list(PLAN_FIELDS)})")
    df = pd.read_csv(io.StringIO(text), comment="#", dtype={"seeds": str})
    return df, meta


def list_experiments(profile: str = "book", results: str | Path = "book/results") -> str:
    """One line per experiment: its name, job count under ``profile`` and description."""
    lines = []
    for name, e in EXPERIMENTS.items():
        n = len(jobs([name], profile, results))
        lines.append(f"{name:16s} {n:3d} job(s)  {e.description}")
    return "\n".join(lines)
