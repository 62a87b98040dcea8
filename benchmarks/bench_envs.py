"""Environment throughput: env-steps per second (steps x B / s) of every registered environment.

Prints one markdown table: each registered id at B = 1, 32, 1024, 8192, and, for cooperative
navigation, mpe2's ``simple_spread_v3`` parallel env (one environment, continuous actions,
N = 3) and VMAS's ``simple_spread`` (CPU, continuous actions, N = 3) in the same run. A
competitor that is not installed is skipped with a message
(``pip install -r benchmarks/requirements-bench.txt``).

What is timed: ``step`` only, with actions made beforehand (uniform in the action range),
auto-resets included (ours reset themselves; mpe2 is reset when its agents list empties; VMAS,
which has no auto-reset, gets one batched ``reset()`` every 25 steps, the episode length of
``simple_spread``). Each cell is the median of ``--repeats`` timed runs of at least
``--seconds`` each (and 3 steps) after a warm-up; the runs go round all cells in turn, so a
change of the machine's load during the benchmark touches every cell alike.

    python benchmarks/bench_envs.py [--repeats 5] [--seconds 0.3] [--threads N] [--sizes 1 32 1024 8192]

On a machine shared with other work (load average above the number of cores) use
``--threads 1``: torch's and MKL's thread pools wait for descheduled threads at every parallel
operation, and the multi-threaded numbers then fall by an order of magnitude for everyone.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import importlib
import os
import platform
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from is_core.bench import publish  # noqa: E402
from is_core.envs import make, registered_ids  # noqa: E402

CN_ID = "CN-N3-v0"
MPE2_ROW = "mpe2 simple_spread_v3 (1 env)"
VMAS_ROW = "VMAS simple_spread"
MPE_EPISODE = 25  # simple_spread's episode length in mpe2 and VMAS


def ours(env_id: str, batch: int):
    """One step of our environment ``env_id`` with ``batch`` copies (auto-resets included)."""
    env = make(env_id, batch, seed=0)
    g = torch.Generator().manual_seed(0)
    actions = [env.random_actions(g) for _ in range(16)]
    env.reset()
    k = 0

    def step():
        nonlocal k
        env.step(actions[k % 16])
        k += 1

    return step


def optional(module: str):
    """The competitor's module, or ``None`` with a message when it is not installed."""
    try:
        return importlib.import_module(module)
    except ImportError:
        print(f"{module} is not installed: its row is skipped (pip install -r benchmarks/requirements-bench.txt)",
              file=sys.stderr)
        return None


def mpe2_simple_spread(simple_spread_v3):
    """One step of mpe2's simple_spread_v3 parallel env (N = 3, continuous), reset at its end."""
    import numpy as np

    env = simple_spread_v3.parallel_env(N=3, continuous_actions=True, max_cycles=MPE_EPISODE)
    rng = np.random.default_rng(0)
    actions = [{f"agent_{i}": rng.random(5, dtype=np.float32) for i in range(3)} for _ in range(16)]
    env.reset(seed=0)
    k = 0

    def step():
        nonlocal k
        if not env.agents:
            env.reset()
        env.step(actions[k % 16])
        k += 1

    return step


def vmas_simple_spread(vmas, batch: int):
    """One step of VMAS's simple_spread (N = 3, continuous, CPU), all reset every 25 steps."""
    env = vmas.make_env("simple_spread", num_envs=batch, device="cpu", continuous_actions=True, seed=0, n_agents=3)
    g = torch.Generator().manual_seed(0)
    actions = [[torch.rand(batch, 2, generator=g) * 2 - 1 for _ in range(3)] for _ in range(16)]
    k = 0

    def step():
        nonlocal k
        if k % MPE_EPISODE == 0:
            env.reset()
        env.step(actions[k % 16])
        k += 1

    return step


def rate(step, batch: int, seconds: float) -> float:
    """env-steps/s of ``step`` over at least ``seconds`` (and at least 3 steps)."""
    n, start = 0, time.perf_counter()
    while True:
        step()
        n += 1
        elapsed = time.perf_counter() - start
        if n >= 3 and elapsed >= seconds:
            return n * batch / elapsed


def _fmt(rate: float | None) -> str:
    if rate is None:
        return "-"
    if rate >= 1e6:
        return f"{rate / 1e6:.2f} M"
    if rate >= 1e3:
        return f"{rate / 1e3:.1f} k"
    return f"{rate:.0f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per cell (the median is shown)")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 32, 1024, 8192], help="batch sizes B")
    parser.add_argument("--ids", nargs="+", default=None, help="registered ids (default: all)")
    parser.add_argument("--seconds", type=float, default=0.3, help="length of one timed run of a cell")
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "book" / "results" / "bench" / "envs.md"),
                        help="markdown file the table also goes to (the book's performance page includes it; '-' skips)")
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    sizes, ids = args.sizes, args.ids or registered_ids()

    # Every cell gets one timed run per round, round after round, so that a change in the
    # machine's load during the run touches all cells alike.
    cells: dict[tuple[str, int], tuple] = {}
    for env_id in ids:
        for b in sizes:
            cells[(env_id, b)] = (ours(env_id, b), b)
    simple_spread_v3, vmas = optional("mpe2.simple_spread_v3"), optional("vmas")
    if simple_spread_v3 is not None and 1 in sizes:
        cells[(MPE2_ROW, 1)] = (mpe2_simple_spread(simple_spread_v3), 1)
    if vmas is not None:
        for b in sizes:
            cells[(VMAS_ROW, b)] = (vmas_simple_spread(vmas, b), b)
    for step, b in cells.values():  # warm-up
        rate(step, b, args.seconds / 4)
    runs: dict[tuple[str, int], list[float]] = {key: [] for key in cells}
    for _ in range(args.repeats):
        for key, (step, b) in cells.items():
            runs[key].append(rate(step, b, args.seconds))
    median = {key: statistics.median(r) for key, r in runs.items()}

    rows: dict[str, list[float | None]] = {}
    for name in [*ids, MPE2_ROW, VMAS_ROW]:
        if any((name, b) in median for b in sizes):
            rows[name] = [median.get((name, b)) for b in sizes]
    if CN_ID in rows and VMAS_ROW in rows:
        rows[f"{CN_ID} / VMAS"] = [a / v for a, v in zip(rows[CN_ID], rows[VMAS_ROW])]
    if CN_ID in rows and MPE2_ROW in rows:
        rows[f"{CN_ID} / mpe2"] = [None if m is None else a / m for a, m in zip(rows[CN_ID], rows[MPE2_ROW])]

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [f"env-steps/s (steps x B / s), median of {args.repeats}; torch {torch.__version__}, "
             f"{torch.get_num_threads()} thread(s), CPU, {platform.processor() or platform.machine()}, "
             f"{os.cpu_count()} logical cores, load average {load:.1f} at the end. Written by `python benchmarks/bench_envs.py`.", "",
             "| environment | " + " | ".join(f"B = {b}" for b in sizes) + " |",
             "| --- |" + " ---: |" * len(sizes)]
    for name, rates in rows.items():
        ratio = " / " in name
        cells = [("-" if r is None else f"{r:.1f}x") if ratio else _fmt(r) for r in rates]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    publish("\n".join(lines) + "\n", args.out)

if __name__ == "__main__":
    main()
