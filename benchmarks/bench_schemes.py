"""Gradient updates per second of every registered scheme next to MADDPG's.

One seed (S = 1), PP-N3-v0 (N = 3), minibatch 128, the paper's network sizes. The replay is
filled with real rows (random warm-up actions) first; each timed update is the full
``MADDPG.update`` (messages recomputed, critic, actor, auxiliary losses, three Adam steps,
polyak). Prints a markdown table (median of ``--repeats`` timings of ``--updates`` updates):
updates per wall-clock second and per CPU second of this process (``time.process_time``; on a
shared, busy machine the wall-clock rate mostly measures the other processes, the CPU rate much
less so).

    .venv/bin/python benchmarks/bench_schemes.py [--updates 100] [--repeats 5] [--threads 1] [--out FILE]

The table also goes to ``--out`` (default ``book/results/bench/schemes.md``, which the book's
performance page includes; ``-`` skips it).
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import torch

from is_core.bench import publish
from is_core.config import preset
from is_core.schemes import registered_schemes
from is_core.train import Trainer


def bench(scheme: str, env: str, batch: int, updates: int, repeats: int, device: str, overrides: dict) -> dict:
    cfg = preset("tiny", env=env, scheme=scheme, seeds=(0,), batch_size=batch, warmup_steps=10**9, buffer_size=5_000,
                 device=device, **overrides)
    trainer = Trainer(cfg)
    for _ in range(4 * batch):
        trainer.collect()
    learner = trainer.learner
    batches = [trainer.replay.sample(batch, trainer.sample_gens) for _ in range(updates)]
    for b in batches[:5]:  # warm-up (allocator, autograd graph caches)
        learner.update(b)
    rates, cpu_rates = [], []
    for _ in range(repeats):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t0, c0 = time.perf_counter(), time.process_time()
        for b in batches:
            learner.update(b)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        rates.append(updates / (time.perf_counter() - t0))
        cpu_rates.append(updates / max(time.process_time() - c0, 1e-9))
    scheme_params = sum(p.numel() for p in learner.scheme.parameters())
    return {"scheme": scheme, "rate": statistics.median(rates), "spread": (min(rates), max(rates)),
            "cpu_rate": statistics.median(cpu_rates),
            "message_dim": learner.scheme.message_dim, "extra_dim": learner.scheme.extra_dim, "params": scheme_params}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="PP-N3-v0")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--updates", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--schemes", nargs="*", default=None, help="default: every registered scheme")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "book" / "results" / "bench" / "schemes.md"))
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    schemes = args.schemes or registered_schemes()
    if "maddpg" not in schemes:
        schemes = ["maddpg", *schemes]
    variants = {"is": [("is", {}), ("is H=3", {"horizon": 3}), ("is H=7", {"horizon": 7}),
                       ("is no attention", {"attention": False})]}
    rows = []
    for s in schemes:
        for label, overrides in variants.get(s, [(s, {})]):
            r = bench(s, args.env, args.batch, args.updates, args.repeats, args.device, overrides)
            r["label"] = label
            rows.append(r)
    base = next(r["rate"] for r in rows if r["scheme"] == "maddpg")
    cpu_base = next(r["cpu_rate"] for r in rows if r["scheme"] == "maddpg")
    lines = [f"{args.env}, S = 1, batch {args.batch}, {args.updates} updates x {args.repeats} repeats (median), "
             f"device {args.device}, {args.threads} thread(s), torch {torch.__version__}, "
             f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}. "
             "Written by `python benchmarks/bench_schemes.py`.", "",
             "| scheme | updates/s (wall) | range | vs MADDPG | updates per CPU s | vs MADDPG | message dim "
             "| policy extra input | scheme parameters |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lo, hi = r["spread"]
        lines.append(f"| {r['label']} | {r['rate']:.0f} | {lo:.0f}-{hi:.0f} | {r['rate'] / base:.2f} | {r['cpu_rate']:.0f} | "
                     f"{r['cpu_rate'] / cpu_base:.2f} | {r['message_dim']} | {r['extra_dim']} | {r['params']:,} |")
    publish("\n".join(lines) + "\n", args.out)

if __name__ == "__main__":
    main()
