"""End-to-end training speed of this version against the last version before the throughput
round 2 (commit f639b94), timed side by side in one process.

The old code is checked out into a temporary git worktree and imported from there under another
package name (its modules import each other relatively), so both versions train in the same
process, round-robin over the rows, under the same load. A row is the training phase of Algorithm 1
after the warm-up: the policy acting with exploration noise, the messages sent, the environments
stepped and the rows stored at every step, and the owed gradient steps (the preset's ratio) at
every episode end; one timing is a whole number of episodes. PP N=3, the ``paper`` preset of each
version (warm-up and replay shortened so that the updates start at once), one torch thread.

    .venv/bin/python benchmarks/bench_end_to_end.py            # about 5 minutes, on an idle machine
    .venv/bin/python benchmarks/bench_end_to_end.py --quick    # a smoke run

Writes book/results/bench/end_to_end.md (the performance page includes it).
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OLD = "f639b94"
OUT = ROOT / "book" / "results" / "bench" / "end_to_end.md"


def import_as(name: str, package_dir: Path):
    """Import the package in ``package_dir`` under the module name ``name``."""
    spec = importlib.util.spec_from_file_location(name, package_dir / "__init__.py", submodule_search_locations=[str(package_dir)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def submodule(pkg, name: str):
    return importlib.import_module(f"{pkg.__name__}.{name}")


class Row:
    def __init__(self, version: str, pkg, scheme: str, seeds: int, env: str, overrides: dict, label: str):
        self.version, self.scheme, self.seeds, self.label = version, scheme, seeds, label
        config, train = submodule(pkg, "config"), submodule(pkg, "train")
        cfg = config.preset("paper", env=env, scheme=scheme, seeds=tuple(range(seeds)), warmup_steps=0, buffer_size=20_000,
                            eval_every=10_000, checkpoint_every=10_000, progress=False, threads=1, **overrides)
        self.trainer = train.Trainer(cfg)
        batch = cfg.batch_size
        while len(self.trainer.replay) < 2 * batch:  # past the first full minibatch: every episode end trains
            self.episode()
        self.rates: list[float] = []

    def episode(self) -> int:
        """Collect to the next episode end and take the owed gradient steps; env steps of all seeds."""
        tr = self.trainer
        before = tr.step
        while True:
            done = tr.collect()
            ended = tr.episode_ended if hasattr(tr, "episode_ended") else bool(done.any())
            if ended:
                tr.train_updates()
                return (tr.step - before) * self.seeds

    def time_once(self, seconds: float) -> None:
        t0, steps = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            steps += self.episode()
        self.rates.append(steps / (time.perf_counter() - t0))


def seed_env_table(seeds_list=(1, 5, 10), env_ids=("PP-N3-v0", "TJ-N3-v0"), repeats: int = 5, seconds: float = 0.5) -> str:
    """One environment step of S stacked seeds (one environment each): ``SeedEnvs`` (one batched
    call, a generator group per seed) against a loop over per-seed environments (the layout before)."""
    from is_core import envs
    from is_core.collect import SeedEnvs

    rows = []
    for env_id in env_ids:
        for s in seeds_list:
            batched = SeedEnvs(env_id, range(s), 1, "cpu")
            batched.check_finite = False
            alone = [envs.make(env_id, 1, seed=k) for k in range(s)]
            batched.reset(), [e.reset() for e in alone]
            act = torch.zeros(s, 1, batched.n_agents, batched.action_dim)

            def step_batched(b=batched, a=act):
                b.step(a)

            def step_loop(es=alone, a=act):
                outs = [e.step(x, check_finite=False) for e, x in zip(es, a)]
                torch.stack([o[0] for o in outs]), torch.stack([o[1] for o in outs])

            rows.append([env_id, s, step_batched, step_loop, [], []])
    for _ in range(repeats):
        for row in rows:
            for fn, out in ((row[2], row[4]), (row[3], row[5])):
                t0, n = time.perf_counter(), 0
                while time.perf_counter() - t0 < seconds:
                    fn()
                    n += 1
                out.append((time.perf_counter() - t0) / n)
    lines = ["| environment | seeds | one batch (us per step) | loop over seeds (us per step) | speed-up |",
             "| --- | --- | --- | --- | --- |"]
    for env_id, s, _, _, tb, tl in rows:
        ratio = statistics.median(b_ / a_ for a_, b_ in zip(tb, tl))
        lines.append(f"| {env_id} | {s} | {statistics.median(tb) * 1e6:,.0f} | {statistics.median(tl) * 1e6:,.0f} | {ratio:.2f}x |")
    return "\n".join(lines)


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=4.0, help="length of one timing")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
    ap.add_argument("--env", default="PP-N3-v0")
    ap.add_argument("--quick", action="store_true", help="2 repeats of 0.5 s, one seed count")
    ap.add_argument("--out", default=str(OUT), help="markdown file ('-' to print only)")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats, args.seconds, args.seeds = 2, 0.5, [1]
    torch.set_num_threads(1)
    import is_core
    from is_core.bench import publish
    from is_core.runs import cpu_name
    from is_core.config import ROUND1_VALUES

    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / OLD
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(wt), OLD], check=True, capture_output=True)
        try:
            old = import_as("is_core_f639b94", wt / "is_core")
            rows = []
            for scheme in ("maddpg", "is"):
                for s in args.seeds:
                    rows.append(Row(OLD, old, scheme, s, args.env, {}, "paper (of f639b94)"))
                    # the same maths as the old preset: what the implementation alone changed
                    rows.append(Row("this", is_core, scheme, s, args.env, dict(ROUND1_VALUES), "paper, round-1 values (same maths)"))
                    if scheme == "is":
                        for tm in ("authors", "target"):
                            rows.append(Row("this", is_core, scheme, s, args.env, {"target_message": tm}, f"paper, target_message={tm}"))
                    else:
                        rows.append(Row("this", is_core, scheme, s, args.env, {}, "paper"))
            for r in range(args.repeats):
                for row in rows:
                    row.time_once(args.seconds)
                print(f"round {r + 1}/{args.repeats} done", file=sys.stderr, flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], capture_output=True)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    base = {(r.scheme, r.seeds): r for r in rows if r.version == OLD}
    lines = ["| scheme | seeds | version | recipe | env-steps/s, all seeds | vs f639b94 | spread |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        ref = base[(row.scheme, row.seeds)]
        ratio = statistics.median(a / b for a, b in zip(row.rates, ref.rates))
        med = statistics.median(row.rates)
        spread = (max(row.rates) - min(row.rates)) / med
        version = OLD if row.version == OLD else f"this ({head})"
        lines.append(f"| {row.scheme} | {row.seeds} | {version} | {row.label} | {med:,.0f} | {ratio:.2f}x | {spread:.0%} |")
    note = (f"The training phase after the warm-up on {args.env} (policy acting, messages, environment steps, replay rows, "
            f"and the owed gradient steps at each episode end), whole episodes per timing; medians of {args.repeats} timings "
            f"of {args.seconds:g} s per row, round-robin over the rows in one process, both versions imported side by side; "
            "*vs f639b94*: the median of the per-round ratios to the old version's row with the same scheme and seeds. "
            f"One torch thread; CPU {cpu_name()}; torch {torch.__version__}. Written by `benchmarks/bench_end_to_end.py`.")
    envs_note = ("One environment step of all stacked seeds, one environment per seed as in training: `is_core.collect.SeedEnvs` "
                 "(one batched call, a generator group per seed) against a loop over one environment per seed (the layout before "
                 "round 2); medians of the same rounds; *speed-up*: median of the per-round ratios.")
    text = ("\n".join(lines) + "\n\n" + note + "\n\n" + seed_env_table(repeats=args.repeats, seconds=min(args.seconds, 0.5))
            + "\n\n" + envs_note + "\n")
    return publish(text, args.out)


if __name__ == "__main__":
    main()
