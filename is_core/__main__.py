"""Command line: ``python -m is_core train|evaluate ...``.

Every :class:`~is_core.config.TrainConfig` field is an option (``--total-steps``,
``--exploration-sigma``, ...); ``python -m is_core train --help`` lists them with their meaning
and default. Values are converted and validated before anything runs.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
from pathlib import Path

from .config import PRESETS, TrainConfig
from .sweep import DEFAULT_KEEP, PROFILES as SWEEP_PROFILES
from .tblog import LOGGERS


def _add_config_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("config fields (default: the preset's value)")
    defaults = TrainConfig()
    for f in dataclasses.fields(TrainConfig):
        if f.name == "preset":
            continue  # set by --preset
        default = getattr(defaults, f.name)
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        kw = {"nargs": "+"} if isinstance(default, tuple) else {}
        g.add_argument("--" + f.name.replace("_", "-"), dest=f.name, default=None, metavar=f.name.upper(),
                       help=f"{f.metadata['help']} (default {shown})".replace("%", "%%"), **kw)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m is_core", description="Train and evaluate Intention Sharing and its baselines.")
    sub = parser.add_subparsers(dest="command", required=True)
    tr = sub.add_parser("train", help="train one scheme on one environment, all seeds stacked in one process")
    tr.add_argument("--out", required=True, type=Path, help="run folder to create (never overwritten), or to continue with --resume")
    tr.add_argument("--preset", default="paper", choices=list(PRESETS), help="named settings the fields below override (default paper)")
    tr.add_argument("--steps", dest="steps_alias", default=None, help="alias of --total-steps")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    tr.add_argument("--log", action="append", default=[], choices=list(LOGGERS),
                    help="also log every metrics.csv column per seed to OUT/tensorboard (needs the tensorboard package)")
    _add_config_options(tr)
    ev = sub.add_parser("evaluate", help="evaluate the last checkpoint of a run folder")
    ev.add_argument("run", type=Path, help="run folder")
    ev.add_argument("--episodes", type=int, default=None, help="evaluation episodes (default: the run's eval_episodes)")
    ev.add_argument("--eval-seed", type=int, default=None, help="evaluation seed (default: the run's eval_seed)")
    sw = sub.add_parser("sweep", help="train the runs of named experiments (skip finished, resume partial), locally or on Ray",
                        description="Train the runs of named experiments: finished runs are skipped, partial ones resume from "
                                    "their checkpoints, missing ones are trained; one job = one run folder with its seeds stacked.")
    sw.add_argument("names", nargs="*", metavar="NAME", help="experiments (see --list)")
    sw.add_argument("--list", action="store_true", help="print the experiments with their job counts and exit")
    sw.add_argument("--profile", default="book", choices=list(SWEEP_PROFILES),
                    help="budget, seeds and preset (is_core.sweep.PROFILES; default book)")
    sw.add_argument("--backend", default="local", choices=["local", "ray"], help="local: a process pool; ray: one Ray task per job (default local)")
    sw.add_argument("--workers", type=int, default=None, help="parallel jobs (local: default one per core; ray: CPUs of a local Ray instance)")
    sw.add_argument("--address", default=None, help="Ray cluster address for ray.init (default: start a local Ray instance)")
    sw.add_argument("--results", default="book/results", help="results root; with Ray on a cluster it must be a path every node sees (default book/results)")
    sw.add_argument("--match", action="append", default=[], metavar="TEXT",
                    help="keep only the jobs whose run folder name contains TEXT (repeatable: all must match)")
    sw.add_argument("--log", action="append", default=[], choices=list(LOGGERS),
                    help="also log each run's metrics to <run folder>/tensorboard (needs the tensorboard package)")
    sw.add_argument("--keep", default=DEFAULT_KEEP,
                    help=f"where `store` put finished runs' checkpoints: a longer job continues a shorter finished run "
                         f"whose checkpoint is in its folder or here (default {DEFAULT_KEEP})")
    sw.add_argument("--device", default="cpu", help="torch device every job trains on, e.g. cuda (default cpu; refused up front "
                    "where this machine has no such device)")
    sw.add_argument("--seeds", type=int, nargs="+", default=None, metavar="SEED",
                    help="train these seeds in place of each job's own: a seed shard of the run, which `merge` joins with "
                         "the other shards into the run of all its seeds (is_core.shards)")
    sw.add_argument("--dry-run", action="store_true", help="print the jobs, their state and an estimated CPU time; train nothing")
    sw.add_argument("--rates-from", action="append", default=None, metavar="DIR",
                    help="with --dry-run: price the jobs from the finished runs below --results and below DIR too "
                         "(repeatable; default book/results, the book's stored runs)")
    sw.add_argument("--save-plan", default=None, type=Path, metavar="CSV",
                    help="with --dry-run: also write the jobs and their prices to CSV, headed by the command, date, commit "
                         "and machine (is_core.sweep.save_plan; never overwritten), for the pages to quote")
    st = sub.add_parser("store", help="before committing a results root: move the finished runs' checkpoints, and the "
                                      "weights no page of the book reads, to a git-ignored folder",
                        description="Move checkpoint.pt of every finished run below --results, and weights.pt where no page "
                                    "of the book evaluates it (is_core.experiments.book_reads_weights), to KEEP/<run>/; "
                                    "a checkpoint moved back continues its run.")
    st.add_argument("--results", default="book/results", help="results root (default book/results)")
    st.add_argument("--keep", default=DEFAULT_KEEP, help=f"where the files go, git-ignored (default {DEFAULT_KEEP})")
    st.add_argument("--dry-run", action="store_true", help="print what would move; move nothing")
    mg = sub.add_parser("merge", help="make the run folder of all the seeds from finished seed shards of one run",
                        description="Merge finished run folders of one config that differ in their seeds only (made with "
                                    "`sweep --seeds`) into the run folder of all their seeds: metrics rows, weights.pt "
                                    "concatenated along the seed axis, config.json listing the shards (is_core.shards).")
    mg.add_argument("shards", nargs="+", type=Path, metavar="RUN", help="the shards' run folders")
    mg.add_argument("--results", default=None, type=Path, help="where the merged run folder goes (default: the first shard's parent)")
    return parser


def _config_from_args(args: argparse.Namespace) -> TrainConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
              if f.name != "preset" and getattr(args, f.name) is not None}
    if args.steps_alias is not None:
        values["total_steps"] = args.steps_alias
    return TrainConfig.from_dict(values, base=PRESETS[args.preset]).resolve()


def without_option(argv: list[str], option: str) -> list[str]:
    """``argv`` less ``option`` and its value (``--opt VALUE`` or ``--opt=VALUE``)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == option:
            skip = True
        elif not a.startswith(option + "="):
            out.append(a)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    if args.command == "train":
        from .runs import load_config

        try:
            if args.resume:
                if not (args.out / "config.json").exists():
                    raise ValueError(f"--resume: {args.out} is not a run folder (no config.json)")
                cfg = load_config(args.out).resolve()
            else:
                cfg = _config_from_args(args)
                if (args.out / "config.json").exists():
                    raise ValueError(f"run folder {args.out} already holds a run; use --resume to continue it or choose another --out")
        except ValueError as e:
            parser.error(str(e))
        from .tblog import check_loggers
        from .train import train

        try:
            check_loggers(args.log)
        except ValueError as e:
            parser.error(str(e))
        trainer = train(cfg, args.out, resume=args.resume, log=args.log)
        last = [r for r in trainer.metrics if r["step"] == trainer.step]
        print(json.dumps({"run": str(args.out), "step": trainer.step, "eval_return": {r["seed"]: r["eval_return"] for r in last}}))
        return 0
    if args.command == "evaluate":
        import torch

        from .train import evaluate, load_learner

        try:
            learner, cfg = load_learner(args.run)
        except (FileNotFoundError, ValueError) as e:
            parser.error(f"{args.run}: {e}")
        res = evaluate(learner, cfg.env, cfg.seeds, args.episodes or cfg.eval_episodes,
                       cfg.eval_seed if args.eval_seed is None else args.eval_seed)
        ret = res["return"].tolist()
        print(json.dumps({"run": str(args.run), "eval_return": dict(zip(cfg.seeds, ret)), "mean": float(torch.tensor(ret).mean())}))
        return 0
    if args.command == "store":
        from .experiments import store_runs

        try:
            moved = store_runs(args.results, args.keep, dry_run=args.dry_run)
        except FileExistsError as e:
            parser.error(str(e))
        for m in moved:
            print(f"{'would move' if args.dry_run else 'moved'} {m['run']}/{m['file']} -> {m['to']}")
        print(f"{len(moved)} files {'to move' if args.dry_run else 'moved'}")
        return 0
    if args.command == "merge":
        from .shards import merge_seed_shards

        try:
            out = merge_seed_shards(args.shards, args.results)
        except (ValueError, FileExistsError) as e:
            parser.error(f"merge: {e}")
        print(f"merged {len(args.shards)} shards into {out}")
        return 0
    if args.command == "sweep":
        from . import sweep

        try:
            if args.list:
                print(sweep.list_experiments(args.profile, args.results))
                return 0
            if not args.names:
                parser.error("sweep: name one or more experiments (see --list)")
            job_list = sweep.select(sweep.jobs(args.names, args.profile, args.results, args.device, args.seeds), args.match)
        except ValueError as e:
            parser.error(str(e))
        if args.save_plan is not None and not args.dry_run:
            parser.error("sweep: --save-plan saves a dry run's prices; give it with --dry-run")
        if args.dry_run:
            rates_from = ["book/results"] if args.rates_from is None else args.rates_from
            rows = sweep.plan(job_list, args.results, args.keep, rates_from)
            print(sweep.format_plan(rows))
            if args.save_plan is not None:
                line = " ".join(["python -m is_core", *map(shlex.quote, without_option(argv, "--save-plan"))])
                try:
                    print(f"plan saved to {sweep.save_plan(rows, args.save_plan, line)}")
                except FileExistsError as e:
                    parser.error(str(e))
            return 0
        from .tblog import check_loggers

        try:
            check_loggers(args.log)
        except ValueError as e:
            parser.error(str(e))
        rows = sweep.run_sweep(job_list, backend=args.backend, workers=args.workers, address=args.address, log=args.log,
                               keep=args.keep)
        print(sweep.summary_table(rows))
        return 1 if any(r["result"] == "failed" for r in rows) else 0
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
