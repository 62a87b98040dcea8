"""Seed shards: one run's seeds trained as several run folders, merged into the run folder of all of them.

A run's seeds are independent members of stacked networks, so a job too long for one process (a
machine that is lent for a few hours, two cores that would otherwise wait on one job) can train its
seeds in parts: ``python -m is_core sweep ... --seeds 0 1 2`` and ``--seeds 3 4`` make two run
folders of the same config, and :func:`merge_seed_shards` (``python -m is_core merge``) makes the
run folder of seeds 0-4 from them, the folder the sweep and the book look for.

What a merged run is. Each seed's environments, noise and minibatches come from generators of its own,
whatever else is stacked (``tests/test_collect.py``); the stacked networks' updates agree with separate
ones to float32 rounding (``tests/test_learner.py``), not bit for bit. So a merged run is a replicate
of the stacked run of the same seeds, as a rerun on another machine is (book: how to re-run), not a
copy of it. Its ``config.json`` lists the shards (``shards``: run folder, seeds, commit, machine), and
the cost of the run is the sum of the shards' (:func:`is_core.runs.run_seconds`).

A merged run has no ``checkpoint.pt`` (so no longer job continues it): a longer budget runs
``sweep --seeds`` per shard again, each continuing its shard's checkpoint where that is on disk
beside it or in the keep folder (:func:`is_core.sweep.shorter_run`), and merges again.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Sequence

import torch

from .runs import atomic_write_bytes, load_config, load_metrics, reached_total_steps, read_record, write_metrics


def shard_seeds(run_dir: str | Path) -> list[tuple[int, ...]]:
    """The seeds of each shard a run folder was merged from (its ``config.json`` ``shards``);
    one shard of all its seeds for a run trained in one process."""
    return seeds_of_shards(read_record(run_dir))


def seeds_of_shards(record: dict) -> list[tuple[int, ...]]:
    """:func:`shard_seeds` of a ``config.json`` already read."""
    if record.get("shards"):
        return [tuple(s["seeds"]) for s in record["shards"]]
    return [tuple(record["config"]["seeds"])]


def _but_seeds(cfg) -> dict:
    """A config's fields but its seeds: what the shards of one run share."""
    return {k: v for k, v in cfg.to_dict().items() if k != "seeds"}


def _check_same_config(dirs: Sequence[Path], cfgs: Sequence) -> None:
    ref = _but_seeds(cfgs[0])
    for d, c in zip(dirs[1:], cfgs[1:]):
        mine = _but_seeds(c)
        diff = sorted(k for k in ref if ref[k] != mine.get(k))
        if diff:
            raise ValueError(f"{d.name} is not a shard of the same run as {dirs[0].name}: its config differs in "
                             + ", ".join(f"{k} ({mine.get(k)!r} against {ref[k]!r})" for k in diff)
                             + "; shards may differ in their seeds only")


def merge_seed_shards(shards: Sequence[str | Path], results: str | Path | None = None) -> Path:
    """Write the run folder of the union of the shards' seeds (named as :func:`is_core.experiments.run_name`
    names it, below ``results``, default the first shard's parent) and return it.

    The shards must be finished run folders of one config but for their seeds, with no seed in two of
    them. The merged folder holds the shards' metrics rows (ordered by step, then seed), their
    ``weights.pt`` concatenated along the seed axis in the merged seed order (where every shard has
    one; none where none has), and a ``config.json`` whose ``shards`` record says where each part was
    trained. Refused with a message: fewer than two shards, a config that differs beyond the seeds, a
    seed in two shards, an unfinished shard, weights in some shards only, an existing output folder."""
    from .experiments import run_name

    dirs = [Path(s) for s in shards]
    if len(dirs) < 2:
        raise ValueError(f"merge needs two or more shards (run folders of the same config with other seeds); got {len(dirs)}")
    for d in dirs:
        if not (d / "config.json").exists() or not (d / "metrics.csv").exists():
            raise ValueError(f"{d} is not a run folder (no config.json or metrics.csv)")
    cfgs = [load_config(d) for d in dirs]
    _check_same_config(dirs, cfgs)
    seen: dict[int, str] = {}
    for d, c in zip(dirs, cfgs):
        for s in c.seeds:
            if s in seen:
                raise ValueError(f"seed {s} is in two shards ({seen[s]} and {d.name}); each seed must be trained once")
            seen[s] = d.name
    metrics = [load_metrics(d) for d in dirs]
    for d, c, m in zip(dirs, cfgs, metrics):
        if not reached_total_steps(m, c.total_steps):
            last = int(m["step"].max()) if len(m) else 0
            raise ValueError(f"{d.name} has not finished ({last:,} of {c.total_steps:,} steps); merge finished shards only")
    with_weights = [(d / "weights.pt").exists() for d in dirs]
    if any(with_weights) and not all(with_weights):
        raise ValueError("weights.pt is in " + ", ".join(d.name for d, w in zip(dirs, with_weights) if w) + " but not in "
                         + ", ".join(d.name for d, w in zip(dirs, with_weights) if not w)
                         + "; bring the missing ones back (store moved them to its keep folder) or remove them all")

    seeds = tuple(sorted(seen))
    merged = cfgs[0].replace(seeds=seeds)
    out = Path(results) if results is not None else dirs[0].parent
    out = out / run_name(merged)
    if out.exists():
        raise FileExistsError(f"{out} exists already; remove it to merge again")

    import pandas as pd

    rows = pd.concat(metrics, ignore_index=True)
    rows["_order"] = rows["seed"].map({s: k for k, s in enumerate(seeds)})
    rows = rows.sort_values(["step", "_order"], kind="stable").drop(columns="_order")
    records = [read_record(d) for d in dirs]
    record = dict(records[0])
    record["config"] = merged.to_dict()
    record["shards"] = [{"run": d.name, "seeds": list(c.seeds), "git_commit": r.get("git_commit"), "machine": r.get("machine"),
                         "versions": r.get("versions")} for d, c, r in zip(dirs, cfgs, records)]

    tmp = out.with_name(out.name + ".merging")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    if all(with_weights):
        states = [torch.load(d / "weights.pt", map_location="cpu", weights_only=True) for d in dirs]
        atomic_write_bytes(tmp / "weights.pt", lambda f: torch.save(_stack_states(states, cfgs, dirs), f))
    write_metrics(tmp, rows.to_dict("records"))
    atomic_write_bytes(tmp / "config.json", lambda f: f.write(json.dumps(record, indent=2).encode()))
    tmp.rename(out)
    return out


def _stack_states(states, cfgs, dirs) -> dict[str, torch.Tensor]:
    """The shards' state dicts as one, every tensor concatenated along its leading seed axis and
    put in ascending seed order (the merged run's)."""
    keys = list(states[0])
    for d, s in zip(dirs[1:], states[1:]):
        if list(s) != keys:
            raise ValueError(f"{d.name}'s weights.pt holds other tensors than {dirs[0].name}'s")
    stacked = [seed for c in cfgs for seed in c.seeds]  # the rows of the concatenation, shard after shard
    order = sorted(range(len(stacked)), key=stacked.__getitem__)  # -> the rows in ascending seed order
    out = {}
    for key in keys:
        parts = []
        for d, c, s in zip(dirs, cfgs, states):
            t = s[key]
            if t.dim() == 0 or t.shape[0] != len(c.seeds):
                raise ValueError(f"{d.name}'s weights.pt: {key} has shape {tuple(t.shape)}, not a leading axis of its "
                                 f"{len(c.seeds)} seed(s); it cannot be merged along the seeds")
            parts.append(t)
        out[key] = torch.cat(parts)[order].clone()
    return out


def carried_shard_problems(shard: str | Path, results: str | Path, seeds: Sequence[int] = (0, 1, 2, 3, 4)) -> list[str]:
    """What is wrong with a shard kept in git while its partners are trained on another machine
    (``runs/shards``): empty when it is finished, has its ``weights.pt`` (the merge needs every
    shard's or none), holds some of the run's ``seeds`` but not all, and no run of its config below
    ``results`` holds its seeds yet (a merged run makes the shard stale)."""
    from .runs import find_runs

    shard = Path(shard)
    cfg = load_config(shard)
    problems = []
    end = int(load_metrics(shard)["step"].max()) if (shard / "metrics.csv").exists() else 0
    if end < cfg.total_steps:
        problems.append(f"{shard.name}: not finished ({end:,} of {cfg.total_steps:,} steps)")
    if not (shard / "weights.pt").exists():
        problems.append(f"{shard.name}: no weights.pt (its partners will have theirs)")
    if not set(cfg.seeds) < set(seeds):
        problems.append(f"{shard.name}: holds every seed of its run, {tuple(seeds)}: not a shard")
    for run in find_runs(results) if Path(results).exists() else []:
        other = load_config(run)
        if set(cfg.seeds) <= set(other.seeds) and _but_seeds(other) == _but_seeds(cfg):
            problems.append(f"{shard.name}: merged already into {run.name}; git rm -r it")
    return problems
