"""How well `sweep --dry-run` estimates a job's CPU time: each stored run left out in turn.

Every finished run below ``--results`` of the recipe ``--recipe`` is estimated from all the other
stored runs, by the log-linear model the dry run uses (``is_core.sweep.loglinear_rate``) and by
the nearest-runs median it falls back to (``is_core.sweep.pick_rate``), and compared with the rate
it measured (whole run: environment steps over all seeds per second). Prints a markdown table per
run and a summary (median error as a factor, share of runs within 1.5x, worst case).

    .venv/bin/python benchmarks/bench_estimate.py [--results book/results] [--recipe short]
        [--out book/results/bench/estimate.md]

It reads files only (seconds); the runs' own rates carry whatever load they were trained under.
"""
from __future__ import annotations

import argparse

import numpy as np

from is_core.bench import publish
from is_core.runs import load_all_metrics
from is_core.sweep import estimate_errors, run_rates


def summary(x) -> str:
    e = np.abs(np.log(x.dropna().to_numpy()))
    if not len(e):
        return "no estimate"
    return (f"median error {np.exp(np.median(e)):.2f}x, {np.mean(e < np.log(1.5)):.0%} within 1.5x, "
            f"worst {np.exp(e.max()):.2f}x ({len(e)} runs)")


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default="book/results")
    ap.add_argument("--recipe", default="short", help="the recipe whose runs are estimated (all runs serve as data)")
    ap.add_argument("--out", default="book/results/bench/estimate.md")
    args = ap.parse_args(argv)
    rates = run_rates(load_all_metrics(args.results, complete_only=True))
    err = estimate_errors(rates, args.recipe)
    lines = [f"Each finished run of the `{args.recipe}` recipe below `{args.results}` estimated from the other "
             f"{len(rates) - 1} stored runs (estimate / measured rate). Written by `python benchmarks/bench_estimate.py`.", "",
             "| run | measured env-steps/s | log-linear (the dry run's) | nearest runs' median |",
             "| --- | ---: | ---: | ---: |"]
    lines += [f"| `{r.run}` | {r.rate:.0f} | {r.loglinear:.2f} | {r.nearest:.2f} |" for r in err.itertuples()]
    lines += ["", f"- log-linear: {summary(err['loglinear'])}", f"- nearest runs' median: {summary(err['nearest'])}"]
    return publish("\n".join(lines) + "\n", args.out)


if __name__ == "__main__":
    main()
