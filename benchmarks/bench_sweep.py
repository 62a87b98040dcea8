"""Wall time of a sweep of equal jobs: the local backend with 1 and with W workers, and Ray.

A grid of ``--jobs`` equal jobs (MADDPG on PP-N2-v0, the ``smoke`` preset, one seed each, a
different seed per job so that no two share a folder) is trained into fresh temporary results
roots by ``is_core.sweep.run_sweep``, in rounds: per round, once with the local backend and one
worker, once with ``--workers`` workers, and once on a local Ray instance with ``--workers`` CPUs
(its start and shutdown included: that is what a user waits for). Prints a markdown table of the
medians over the rounds and the ratios the issue names:

    local, W workers / local, 1 worker   (target: at most 1 / 1.8 with 2 workers and 4 jobs)
    Ray, W CPUs / local, W workers        (target: within 10%)

    .venv/bin/python benchmarks/bench_sweep.py [--jobs 4] [--workers 2] [--steps 3000] [--rounds 2] [--no-ray]
        [--out book/results/bench/sweep.md]

Run it on an otherwise idle machine: the ratio measures how well the jobs share the cores.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch

from is_core.bench import publish
from is_core import sweep
from is_core.config import preset
from is_core.experiments import run_name


def grid(root: Path, jobs: int, steps: int) -> list[sweep.Job]:
    out = []
    for k in range(jobs):
        cfg = preset("smoke", env="PP-N2-v0", scheme="maddpg", seeds=(k,), total_steps=steps, warmup_steps=steps // 4,
                     eval_every=steps // 2, checkpoint_every=steps // 2, progress=False, threads=1).resolve()
        out.append(sweep.Job("bench", cfg, root / run_name(cfg)))
    return out


def timed(backend: str, workers: int, jobs: int, steps: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        job_list = grid(Path(tmp), jobs, steps)
        t0 = time.perf_counter()
        rows = sweep.run_sweep(job_list, backend=backend, workers=workers, progress=False, echo=lambda *_: None)
        dt = time.perf_counter() - t0
        bad = [r for r in rows if r["result"] != "done"]
        if bad:
            raise RuntimeError(f"{backend} x{workers}: {bad}")
        return dt


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=3000, help="environment steps per job")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--no-ray", action="store_true", help="time the local backend only")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "book" / "results" / "bench" / "sweep.md"))
    args = ap.parse_args(argv)
    kinds = [("local", 1), ("local", args.workers)] + ([] if args.no_ray else [("ray", args.workers)])
    times: dict[tuple, list[float]] = {k: [] for k in kinds}
    for _ in range(args.rounds):
        for backend, workers in kinds:  # round-robin: every variant sees the same drift of the machine
            times[(backend, workers)].append(timed(backend, workers, args.jobs, args.steps))
    med = {k: statistics.median(v) for k, v in times.items()}
    one, many = med[("local", 1)], med[("local", args.workers)]
    lines = [f"{args.jobs} equal jobs (MADDPG, PP-N2-v0, smoke preset, 1 seed, {args.steps:,} steps each, one torch thread "
             f"per job), median of {args.rounds} round-robin rounds; torch {torch.__version__}, "
             f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average before "
             f"{os.getloadavg()[0]:.1f}. Written by `python benchmarks/bench_sweep.py`.", "",
             "| backend | workers | wall s (median) | runs | vs local, 1 worker | target |",
             "| --- | ---: | ---: | --- | ---: | --- |"]
    for (backend, workers), m in med.items():
        target = ""
        if backend == "local" and workers > 1:
            target = f"<= {1 / 1.8:.3f} ({'met' if m / one <= 1 / 1.8 else 'missed'})"
        if backend == "ray":
            target = f"within 10% of local x{workers}: {m / many:.2f} ({'met' if m / many <= 1.10 else 'missed'})"
        runs = ", ".join(f"{t:.1f}" for t in times[(backend, workers)])
        lines.append(f"| {backend} | {workers} | {m:.1f} | {runs} | {m / one:.3f} | {target} |")
    publish("\n".join(lines) + "\n", args.out)


if __name__ == "__main__":
    main()
