"""What the random warm-up does to a run's rate, measured on the stored runs (the dry run's bias).

For every finished run of the recipe ``--recipe`` below ``--results`` that logged the warm-up's
last step, ``is_core.sweep.warmup_rates``: the whole-run rate (what the dry run prices every step
at) over the rate of the steps after the warm-up, and the warm-up's rate over that. Prints a
markdown table per run and a summary per run length.

    .venv/bin/python benchmarks/bench_warmup.py [--results book/results] [--recipe short]
        [--out book/results/bench/warmup.md]

It reads files only (seconds).
"""
from __future__ import annotations

import argparse

from is_core.bench import publish
from is_core.runs import load_all_metrics
from is_core.sweep import warmup_rates


def summary(r) -> list[str]:
    lines = []
    for steps, g in r.groupby("steps"):
        x = g["whole_over_after"]
        lines.append(f"- {steps:,}-step runs: whole-run rate over the rate after the warm-up a median {x.median():.3f} "
                     f"({x.min():.3f} to {x.max():.3f}; {len(x)} runs)")
    s = r["warmup_speedup"]
    lines.append(f"- the warm-up ran a median {s.median():.0f}x faster than the steps after it ({s.min():.0f}x to {s.max():.0f}x; {len(s)} runs)")
    return lines


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default="book/results")
    ap.add_argument("--recipe", default="short")
    ap.add_argument("--out", default="book/results/bench/warmup.md")
    args = ap.parse_args(argv)
    df = load_all_metrics(args.results, complete_only=True)
    r = warmup_rates(df[df["recipe"] == args.recipe])
    lengths = " or ".join(f"{w:,}" for w in sorted(set(r["warmup_steps"]))) or "no run's"
    lines = [f"Every finished run of the `{args.recipe}` recipe below `{args.results}` that logged the end of its warm-up "
             f"({lengths} steps per seed, each run's own `warmup_steps`). Written by `python benchmarks/bench_warmup.py`.", "",
             "| run | clock | whole-run rate / rate after the warm-up | warm-up rate / rate after it |", "| --- | --- | ---: | ---: |"]
    lines += [f"| `{x.run}` | {x.clock} | {x.whole_over_after:.3f} | {x.warmup_speedup:.1f} |" for x in r.itertuples()]
    return publish("\n".join(lines + [""] + summary(r)) + "\n", args.out)


if __name__ == "__main__":
    main()
