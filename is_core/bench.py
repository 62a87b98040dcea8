"""How fast one gradient step and one training step run: ``python -m is_core.bench``.

Measures, side by side in one process, with one thread count, minibatch 128 and ``H = 5``:

* gradient updates per second of MADDPG and IS on PP-N3-v0 and PP-N4-v0, with 1, 2, 5 and 10
  stacked seeds (``MADDPG.update`` on a minibatch sampled from a replay of real rows);
* the same update written the way typical MADDPG repositories write it
  (``benchmarks/reference_maddpg.py``: one ``nn.Module`` per agent, a Python loop over agents,
  plain ``nn.Linear``; it computes the same losses, ``tests/test_reference_equivalence.py``);
  several seeds of the reference are separate runs, so its rate per seed does not depend on
  the number of seeds and it is timed with one;
* the achieved matrix-multiply FLOP rate of the update: FLOPs counted from the layer sizes
  (forward ``2 * in * out * rows`` per linear layer; backward ``2 * in * out * rows`` for the
  weight gradient where the loss trains the layer, and as much again for the input gradient
  where the gradient flows on), against the machine's fp32 matmul peak measured with one
  large matrix product (``--peak-size``) in the same process and thread count;
* end-to-end training environment steps per second on PP-N3-v0 at the paper's update ratio
  (one gradient step per 4 environment steps, done at episode ends), through
  :class:`is_core.train.Trainer`'s ``collect()`` and ``train_updates()``, after the warm-up.

Every case is timed ``--repeats`` times, round-robin over all cases (so a change of machine
load hits every case alike); the table gives medians. Prints one markdown table and writes it
to ``--out`` (default ``book/results/bench/training_step.md``).

    .venv/bin/python -m is_core.bench [--threads 1] [--repeats 5] [--seconds 1.0] [--quick]
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from . import maddpg
from .config import ROUND1_VALUES, check_device, preset
from .maddpg import MADDPG
from .runs import cpu_count, cpu_name
from .schemes.base import SchemeContext
from .train import Trainer

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "book" / "results" / "bench" / "training_step.md"
ENVS = {"PP-N3-v0": 3, "PP-N4-v0": 4}


def load_reference():
    """``benchmarks/reference_maddpg.py`` as a module (``benchmarks`` is not a package)."""
    for base in (Path.cwd(), ROOT):
        path = base / "benchmarks" / "reference_maddpg.py"
        if path.exists():
            spec = importlib.util.spec_from_file_location("reference_maddpg", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            return module
    raise FileNotFoundError("benchmarks/reference_maddpg.py not found; run from the repository root")


# ----------------------------------------------------------------------------- FLOP count
def linear_flops(sizes, rows: int, *, forward: bool = True, weight_grad: bool = False, input_grad: bool = False,
                 first_input_grad: bool = False) -> int:
    """Multiply-add FLOPs (2 per multiply-add) of an MLP with layer ``sizes`` applied to ``rows`` rows.

    ``weight_grad``: the backward computes every layer's weight gradient; ``input_grad``: it
    computes the input gradient of every layer but the first (``first_input_grad`` for that one)."""
    total = 0
    for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        unit = 2 * a * b * rows
        total += unit * (int(forward) + int(weight_grad) + int(input_grad and (k > 0 or first_input_grad)))
    return total


def rollout_flops(n: int, obs_dim: int, act_dim: int, cfg) -> int:
    """Matmul FLOPs of one imagined trajectory of every agent for one minibatch of one seed:
    ``H - 1`` steps of the action predictor, the observation predictor and the policy."""
    rows = n * cfg.batch_size
    actor = [obs_dim + n * cfg.message_dim, *cfg.hidden, act_dim]
    f_a = [obs_dim, *cfg.action_predictor_hidden, (n - 1) * act_dim]
    f_o = [obs_dim + n * act_dim, *cfg.predictor_hidden, obs_dim]
    return (cfg.horizon - 1) * (linear_flops(f_a, rows) + linear_flops(f_o, rows) + linear_flops(actor, rows))


def update_flops(scheme: str, n: int, obs_dim: int, act_dim: int, cfg) -> int:
    """Matmul FLOPs of one ``MADDPG.update`` of one seed (elementwise work and Adam not counted)."""
    b, h = cfg.batch_size, cfg.horizon
    rows = n * b  # every member applies its network to the batch
    d_m = cfg.message_dim if scheme == "is" else 0
    actor = [obs_dim + n * d_m, *cfg.hidden, act_dim]
    critic = [n * (obs_dim + act_dim), *cfg.hidden, 1]
    f = 0
    f += linear_flops(critic, rows)                                         # target critic
    f += linear_flops(actor, rows)                                          # target policy on o'
    f += linear_flops(critic, rows, weight_grad=True, input_grad=True)      # critic loss
    f += linear_flops(actor, rows, weight_grad=True, input_grad=True, first_input_grad=d_m > 0)  # actor loss
    f += linear_flops(critic, rows, input_grad=True, first_input_grad=True)  # dQ/da through the critic
    if scheme == "is":
        f_a = [obs_dim, *cfg.action_predictor_hidden, (n - 1) * act_dim]
        f_o = [obs_dim + n * act_dim, *cfg.predictor_hidden, obs_dim]
        f += 2 * rollout_flops(n, obs_dim, act_dim, cfg)                   # online and target rollouts
        tau = obs_dim + act_dim
        attention = linear_flops([tau, cfg.message_dim], rows * h) + linear_flops([tau, cfg.attention_dim], rows * h) \
            + linear_flops([n * d_m, cfg.attention_dim], rows)
        f += 2 * attention + attention                                      # forward twice, weight grads once
        f += linear_flops(f_a, rows, weight_grad=True, input_grad=True)      # eq. (12)
        f += linear_flops(f_o, rows, weight_grad=True, input_grad=True)      # eq. (13)
    return f


# ----------------------------------------------------------------------------- timing
@dataclass
class Case:
    """One timed thing: ``run()`` does ``work`` units (updates, env steps, FLOPs)."""

    kind: str
    scheme: str
    n: int
    seeds: int
    run: Callable[[], float]      # returns the units done
    unit: str
    flops_per_unit: float = 0.0   # per call unit, all seeds together
    variant: str = ""             # the switches of an ablation ("" for the defaults)
    iters: int = 1
    wall: list = field(default_factory=list)
    cpu: list = field(default_factory=list)
    peak_wall: list = field(default_factory=list)  # the matmul peak, timed just before each timing
    prepare: Callable[[], None] | None = None  # the case's own preparation, run by run_cases just before its first call
    compiles: bool = False        # a torch.compile case: run_cases compiles it from scratch (its first call's cost is its own)
    setup_s: float = 0.0          # wall seconds of ``prepare`` (end-to-end: the replay fill), set by run_cases
    first_s: float = math.nan     # wall seconds of setup plus the first call (compilation included), set by run_cases

    def time_once(self, sync: Callable[[], None]) -> None:
        sync()
        t0, c0 = time.perf_counter(), time.process_time()
        units = 0.0
        for _ in range(self.iters):
            units += self.run()
        sync()
        self.wall.append(units / (time.perf_counter() - t0))
        self.cpu.append(units / max(time.process_time() - c0, 1e-9))

    def calibrate(self, seconds: float, sync) -> None:
        sync()
        t0 = time.perf_counter()
        self.run()
        sync()
        dt = time.perf_counter() - t0
        self.iters = max(1, math.ceil(seconds / max(dt, 1e-6)))

    @property
    def rate(self) -> float:
        return statistics.median(self.wall)

    @property
    def cpu_rate(self) -> float:
        return statistics.median(self.cpu)

    @property
    def spread(self) -> float:
        return (max(self.wall) - min(self.wall)) / self.rate if self.wall else math.nan


def _filled_trainer(env: str, scheme: str, seeds: int, batch: int, device: str, warmup: int, **kw) -> Trainer:
    # the update of round 1 (ROUND1_VALUES), which benchmarks/reference_maddpg.py implements per agent
    kw = {**ROUND1_VALUES, **kw}
    cfg = preset("tiny", env=env, scheme=scheme, seeds=tuple(range(seeds)), batch_size=batch, horizon=5,
                 buffer_size=max(4 * batch, 5_000), warmup_steps=warmup, device=device, progress=False, **kw)
    return Trainer(cfg)


@contextlib.contextmanager
def switches(values: dict):
    """Set module-level switches (``{"SINGLE_BACKWARD": False, ...}`` of :mod:`is_core.maddpg`) for a block."""
    old = {k: getattr(maddpg, k) for k in values}
    try:
        for k, v in values.items():
            setattr(maddpg, k, v)
        yield
    finally:
        for k, v in old.items():
            setattr(maddpg, k, v)


def update_cases(scheme: str, env: str, seeds_list, batch: int, device: str, reference, n_batches: int = 8,
                 variants: dict | None = None):
    """is_core updates at every stacked-seed count, and the per-agent reference at one seed.

    ``variants``: ``{name: switches}``; each adds one is_core case per seed count with those
    :mod:`is_core.maddpg` switches set while the learner is built and while it updates."""
    trainer = _filled_trainer(env, scheme, 1, batch, device, warmup=10**9)
    for _ in range(4 * batch):
        trainer.collect()
    rows = [trainer.replay.sample(batch, trainer.sample_gens) for _ in range(n_batches)]
    n, ctx1 = trainer.ctx.n_agents, trainer.ctx
    flops1 = update_flops(scheme, n, ctx1.obs_dim, ctx1.action_dim, trainer.cfg)
    cases = []
    for variant, flags in (variants or {"": {}}).items():
        for s in seeds_list:
            cfg = trainer.cfg.replace(seeds=tuple(range(s)))
            ctx = SchemeContext(seeds=cfg.seeds, n_agents=n, obs_dim=ctx1.obs_dim, action_dim=ctx1.action_dim, config=cfg)
            with switches(flags):
                learner = MADDPG(ctx).to(device)
            # the same real rows for every seed (the cost does not depend on the values)
            batches = [{k: v.expand(s, *v.shape[1:]).contiguous() for k, v in r.items()} for r in rows]
            state = {"k": 0}

            def run(learner=learner, batches=batches, state=state, flags=flags):
                with switches(flags):
                    learner.update(batches[state["k"] % len(batches)])
                state["k"] += 1
                return 1.0

            cases.append(Case("update", scheme, n, s, run, "updates/s", flops_per_unit=flops1 * s, variant=variant,
                              compiles=bool(flags.get("COMPILE_MODE"))))
    if reference is not None:
        ref = reference.ReferenceMADDPG(n, ctx1.obs_dim, ctx1.action_dim, trainer.cfg, scheme).to(device)
        ref.load_is_core(trainer.learner, 0)
        ref_batches = [{k: v[0] for k, v in r.items()} for r in rows]
        state = {"k": 0}

        def run_ref(ref=ref, batches=ref_batches, state=state):
            ref.update(batches[state["k"] % len(batches)])
            state["k"] += 1
            return 1.0

        cases.append(Case("reference", scheme, n, 1, run_ref, "updates/s", flops_per_unit=flops1))
    return cases


def end_to_end_case(scheme: str, seeds: int, batch: int, device: str, env: str = "PP-N3-v0", variant: str = "",
                    flags: dict | None = None) -> Case:
    """Collection plus the owed updates (1 per ``update_every`` steps, at episode ends), policy acting."""
    flags = flags or {}
    with switches(flags):
        trainer = _filled_trainer(env, scheme, seeds, batch, device, warmup=0)

    def fill(trainer=trainer):  # run_cases calls it first: a compiled variant compiles its collection step and update here
        with switches(flags):
            while len(trainer.replay) < 2 * batch:  # fill past one batch, so every episode end trains
                if bool(trainer.collect().any()):
                    trainer.train_updates()

    def run(trainer=trainer):
        before = trainer.step
        with switches(flags):
            while True:
                done = trainer.collect()
                if bool(done.any()):
                    trainer.train_updates()
                    break
        return float((trainer.step - before) * seeds)

    return Case("end-to-end", scheme, ENVS[env], seeds, run, "env-steps/s", variant=variant, prepare=fill,
                compiles=bool(flags.get("COMPILE_MODE")))


def peak_case(size: int, device: str) -> Case:
    a = torch.randn(size, size, device=device)
    b = torch.randn(size, size, device=device)
    out = torch.empty(size, size, device=device)

    def run():
        torch.mm(a, b, out=out)
        return 2.0 * size ** 3

    return Case("matmul peak", "-", size, 1, run, "FLOP/s")


# ----------------------------------------------------------------------------- report
def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "-"
    return f"{x:,.0f}" if x >= 100 else (f"{x:.1f}" if x >= 10 else f"{x:.2f}")


def paired(a: Case, b: Case, per_unit_a: float = 1.0, per_unit_b: float = 1.0, cpu: bool = False) -> float:
    """Median over the rounds of ``(rate of a) / (rate of b)``, each round's two timings taken
    moments apart: a ratio that a change of machine load between rounds does not move."""
    xs, ys = (a.cpu, b.cpu) if cpu else (a.wall, b.wall)
    return statistics.median(x * per_unit_a / (y * per_unit_b) for x, y in zip(xs, ys))


def table(cases: list[Case], peak: Case, note: str) -> str:
    """The markdown table: one row per case, then the matmul peak, then ``note``.

    The rates are medians over the rounds; every ratio (against the reference or the
    default, against one seed, against the peak) is the median of the per-round ratios."""
    ref = {(c.scheme, c.n): c for c in cases if c.kind == "reference"}
    one = {(c.kind, c.scheme, c.n, c.variant): c for c in cases if c.kind in ("update", "end-to-end") and c.seeds == 1}
    default = {(c.kind, c.scheme, c.n, c.seeds): c for c in cases if not c.variant}
    ablations = any(c.variant for c in cases)
    versus = "vs default" if ablations else "vs reference"
    lines = [f"| measured | scheme | N | seeds | work/s, all seeds | calls/s | {versus} | time vs 1 seed | GFLOP/s | of peak | spread |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in cases:
        work_per_call = c.seeds if c.kind != "end-to-end" else 1.0  # end-to-end rates already count every seed
        work = c.rate * work_per_call
        unit = {"update": "seed-updates/s", "reference": "seed-updates/s", "end-to-end": "env-steps/s"}[c.kind]
        if ablations:
            other = default.get((c.kind, c.scheme, c.n, c.seeds)) if c.variant else None
            vs = f"{paired(c, other):.2f}x" if other else "-"
        else:
            other = ref.get((c.scheme, c.n)) if c.kind == "update" else None
            vs = f"{paired(c, other, work_per_call):.1f}x" if other else "-"
        base = one.get((c.kind, c.scheme, c.n, c.variant))
        # wall time of one call (one step of all seeds) relative to the same call for one seed
        if base is None:
            rel = "-"
        elif c.kind == "update":
            rel = f"{paired(base, c):.2f}x"
        else:
            rel = f"{paired(base, c, c.seeds, 1.0):.2f}x"  # env-steps/s: time of one step of every seed
        gflops = c.rate * c.flops_per_unit / 1e9 if c.flops_per_unit else math.nan
        of_peak = (f"{statistics.median(w * c.flops_per_unit / p for w, p in zip(c.wall, c.peak_wall)):.0%}"
                   if c.flops_per_unit else "-")
        name = {"update": "update (is_core)", "reference": "update (per-agent reference)", "end-to-end": "training (collect + updates)"}[c.kind]
        if c.variant:
            name += f", {c.variant}"
        cells = [name, c.scheme, str(c.n), str(c.seeds), f"{_fmt(work)} {unit}",
                 _fmt(c.rate) if c.kind != "end-to-end" else "-", vs, rel, _fmt(gflops), of_peak, f"{c.spread:.0%}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append(f"| matmul peak (one {peak.n}x{peak.n} fp32 product) | - | - | - | - | - | - | - "
                 f"| {peak.rate / 1e9:.1f} | 100% | {peak.spread:.0%} |")
    return "\n".join(lines) + "\n\n" + note + "\n"


def compile_cost_table(cases: list[Case], variant: str = "torch.compile") -> str:
    """What compiling costs, per compiled shape: one row per case of ``variant`` with its eager
    twin (same kind, scheme, agents and stacked seeds): the first call of each (the end-to-end
    case: the replay fill before it too, where its collection step and update first run), their
    difference (the compilation, since the eager first call does the same work), and how much
    work the compiled case must do before it has won that time back (``never`` where it is not
    faster). ``""`` when no case has ``variant``."""
    eager = {(c.kind, c.scheme, c.n, c.seeds): c for c in cases if not c.variant}
    lines = []
    for c in cases:
        e = eager.get((c.kind, c.scheme, c.n, c.seeds))
        if c.variant != variant or e is None:
            continue
        cost = c.first_s - e.first_s
        work = c.seeds if c.kind != "end-to-end" else 1.0   # rates per call unit -> work units (as in table())
        unit = "seed-updates" if c.kind != "end-to-end" else "env-steps"
        gain = 1.0 / (e.rate * work) - 1.0 / (c.rate * work)  # seconds saved per unit of work
        even = f"{cost / gain:,.0f} {unit}" if gain > 0 and cost > 0 else ("at once" if cost <= 0 else "never")
        name = {"update": "update", "end-to-end": "training (collect + updates)"}.get(c.kind, c.kind)
        lines.append(f"| {name} | {c.scheme} | {c.n} | {c.seeds} | {c.first_s:.1f} | {e.first_s:.1f} | {cost:.1f} | {even} |")
    if not lines:
        return ""
    head = ["| compiled | scheme | N | seeds | first call, compiled (s) | first call, eager (s) | compilation (s) | won back after |",
            "| --- | --- | --- | --- | ---: | ---: | ---: | --- |"]
    return "\n".join(head + lines) + "\n"


# ----------------------------------------------------------------------------- profile
def profile(scheme: str = "is", env: str = "PP-N3-v0", seeds: int = 1, updates: int = 40, steps: int = 400,
            device: str = "cpu", top: int = 12) -> str:
    """torch.profiler over ``updates`` IS updates and over ``steps`` collection steps (policy acting,
    messages sent, environment, replay): the ``top`` operators by self CPU time of each, as markdown."""
    from torch.profiler import ProfilerActivity, profile as torch_profile

    trainer = _filled_trainer(env, scheme, seeds, 128, device, warmup=0)
    while len(trainer.replay) < 4 * 128:
        trainer.collect()
    batches = [trainer.replay.sample(128, trainer.sample_gens) for _ in range(8)]
    for b in batches:                                        # warm-up
        trainer.learner.update(b)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.startswith("cuda") else [])
    sections = []
    for title, work in ((f"`MADDPG.update`, {scheme}, {env}, {seeds} seed(s), {updates} updates",
                         lambda: [trainer.learner.update(batches[k % 8]) for k in range(updates)]),
                        (f"`Trainer.collect`, {scheme}, {env}, {seeds} seed(s), {steps} steps",
                         lambda: [trainer.collect() for _ in range(steps)])):
        with torch_profile(activities=activities) as prof:
            t0 = time.perf_counter()
            work()
            wall = time.perf_counter() - t0
        events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
        total = sum(e.self_cpu_time_total for e in events) or 1.0
        lines = [f"**{title}**: {wall:.2f} s under the profiler.", "",
                 "| operator | calls | self CPU | share |", "| --- | ---: | ---: | ---: |"]
        for e in events[:top]:
            lines.append(f"| `{e.key}` | {e.count} | {e.self_cpu_time_total / 1e3:.0f} ms | {e.self_cpu_time_total / total:.0%} |")
        sections.append("\n".join(lines))
    ctx, cfg = trainer.ctx, trainer.cfg
    total = update_flops(scheme, ctx.n_agents, ctx.obs_dim, ctx.action_dim, cfg)
    flops = f"Matmul FLOPs of one update, counted from the layer sizes: {total / 1e6:.0f} MFLOP per seed"
    if scheme == "is":
        share = rollout_flops(ctx.n_agents, ctx.obs_dim, ctx.action_dim, cfg) / total
        flops += (f", of which each of the two imagined trajectories (online from $o^{{t-1}}$, target from $o^t$) "
                  f"is {share:.0%}, both together {2 * share:.0%}")
    return "\n\n".join(sections) + f"\n\n{flops}.\n\nWritten by `python -m is_core.bench --profile`.\n"


#: the ablations of ``--ablations``: is_core's update with one switch of :mod:`is_core.maddpg` changed
ABLATIONS = {
    "one grad call per loss": {"SINGLE_BACKWARD": False},
    "Adam for-loop": {"ADAM_OPTIONS": {"foreach": False}},
    "Adam fused": {"ADAM_OPTIONS": {"fused": True}},
}


def _compile_from_scratch() -> None:
    """Forget every graph compiled so far (dynamo's cache) and keep inductor from reusing compiled
    code from disk (its FX-graph and autograd caches, warm from any earlier run on this machine):
    the next compiled call pays what a first run on a fresh machine pays."""
    import torch._dynamo
    import torch._functorch.config as functorch_config
    import torch._inductor.config as inductor_config

    inductor_config.fx_graph_cache = False
    if hasattr(functorch_config, "enable_autograd_cache"):
        functorch_config.enable_autograd_cache = False
    torch._dynamo.reset()


def run_cases(cases: list[Case], peak: Case, repeats: int, seconds: float, sync) -> None:
    """Warm every case up, then ``repeats`` rounds over all cases; a short peak timing goes right
    before each case's, so that each case has a peak measured under the same load.

    The warm-up times each case's preparation and first call (``first_s``). A compiled case
    (``compiles``) starts from scratch (:func:`_compile_from_scratch`), so its first call pays its
    own whole compilation, not a remainder after a graph of the same shapes compiled by an earlier
    case; the compiled cases whose graphs those resets dropped are then compiled again before any
    timing round."""
    reset = False
    for c in cases:  # warm-up (allocator, lazy initialisation, compilation) and iterations per timing
        if c.compiles:
            _compile_from_scratch()
            reset = True
        sync()
        t0 = time.perf_counter()
        if c.prepare is not None:
            c.prepare()
        c.setup_s = time.perf_counter() - t0
        c.run()
        sync()
        c.first_s = time.perf_counter() - t0
        c.calibrate(seconds, sync)
    if reset:
        for c in cases:
            if c.compiles:
                c.run()  # recompiles where a later case's reset dropped this case's graphs, outside the timings
    peak.run()
    peak.calibrate(seconds / 4, sync)
    for r in range(repeats):
        for c in cases:
            peak.time_once(sync)
            c.peak_wall.append(peak.wall[-1])
            c.time_once(sync)
        print(f"round {r + 1}/{repeats} done", file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    """The benchmark's command line (``python -m is_core.bench --help``)."""
    ap = argparse.ArgumentParser(prog="python -m is_core.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads for every case (default 1)")
    ap.add_argument("--repeats", type=int, default=5, help="timings per case, round-robin over the cases")
    ap.add_argument("--seconds", type=float, default=1.0, help="target length of one timing")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 5, 10], help="stacked seed counts of the update")
    ap.add_argument("--end-to-end-seeds", type=int, nargs="+", default=[1, 10])
    ap.add_argument("--peak-size", type=int, default=1024, help="side of the square matmul that measures the peak")
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 repeats of 0.2 s, seeds 1 and 2")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="markdown file to write ('-' to skip)")
    ap.add_argument("--ablations", action="store_true",
                    help="instead: IS on PP-N3-v0 with each switch of ABLATIONS off/on (and --compile), to ablations.md "
                         "next to the default --out (an --out given is used as it is)")
    ap.add_argument("--profile", action="store_true",
                    help="instead: torch.profiler tables of the IS update and of the collection step, to profile.md next to --out")
    ap.add_argument("--compile", action="store_true", help="with --ablations: also torch.compile (COMPILE_MODE='default'; minutes of compilation)")
    return ap


def main(argv=None) -> str:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        check_device(args.device)
    except ValueError as e:
        ap.error(str(e))
    if args.quick:
        args.repeats, args.seconds, args.seeds, args.end_to_end_seeds = 2, 0.2, [1, 2], [1]
    torch.set_num_threads(args.threads)
    device = args.device
    sync = (lambda: torch.cuda.synchronize()) if device.startswith("cuda") else (lambda: None)
    if args.profile:
        text = profile(device=device)
        print(text)
        if str(args.out) != "-":
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.with_name("profile.md").write_text(text)
        return text
    reference = load_reference()
    cases: list[Case] = []
    if args.ablations:
        variants = {"": {}, **ABLATIONS}
        if args.compile:
            variants["torch.compile"] = {"COMPILE_MODE": "default"}
        seeds = sorted({args.seeds[0], args.seeds[-1]})
        cases += update_cases("is", "PP-N3-v0", seeds, 128, device, None, variants=variants)
        cases += update_cases("maddpg", "PP-N3-v0", seeds, 128, device, None, variants=variants)
        if args.compile:
            for scheme in ("maddpg", "is"):
                for s in seeds:
                    for flags, name in (({}, ""), ({"COMPILE_MODE": "default"}, "torch.compile")):
                        cases.append(end_to_end_case(scheme, s, 128, device, variant=name, flags=flags))
        out = args.out.with_name("ablations.md") if args.out == DEFAULT_OUT else args.out  # an explicit --out is kept
    else:
        for scheme in ("maddpg", "is"):
            for env in ENVS:
                cases += update_cases(scheme, env, args.seeds, 128, device, reference)
        for scheme in ("maddpg", "is"):
            for s in args.end_to_end_seeds:
                cases.append(end_to_end_case(scheme, s, 128, device))
        out = args.out
    peak = peak_case(args.peak_size, device)
    run_cases(cases, peak, args.repeats, args.seconds, sync)
    order = {"update": 0, "reference": 1, "end-to-end": 2}
    cases.sort(key=lambda c: (order[c.kind] > 1, c.scheme, c.n, order[c.kind], c.variant != "", c.variant, c.seeds))
    where = device if device != "cpu" else f"CPU ({cpu_name()}, {cpu_count()} logical CPUs)"
    note = (f"Medians of {args.repeats} timings per row, taken round-robin over all rows in one process; "
            f"{args.threads} torch thread(s); {where}; torch {torch.__version__}; minibatch 128 per seed, H = 5. "
            "*work/s*: seed-updates (one gradient step of one seed) or environment steps, summed over the stacked seeds; "
            "*calls/s*: `MADDPG.update` calls; "
            + ("*vs default*: work/s against the same row without the change; " if args.ablations else
               "*vs reference*: work/s against the per-agent reference, whose seeds run one after another; ")
            + "*time vs 1 seed*: wall time of one call (one training step of all seeds) relative to one seed's; "
            "*GFLOP/s*: matmul FLOPs counted from the layer sizes; *of peak*: against the matmul peak, timed right before each timing of the row; "
            "every ratio is the median of the ratios within a round; "
            "*spread*: (max - min) / median of a row's timings. Written by `python -m is_core.bench"
            + (" --ablations" + (" --compile" if args.compile else "") if args.ablations else "") + "`.")
    text = table(cases, peak, note)
    cost = compile_cost_table(cases)
    if cost:
        text += ("\n" + cost + "\nThe compile cost of each shape (every stacked-seed count compiles anew, `dynamic=False`): "
                 "the first call of the compiled row and of its eager twin in the same process, wall seconds; for the "
                 "training rows the first call includes filling the replay past two minibatches (collection steps and "
                 "updates), where the compiled step is traced; *compilation* is their difference; *won back after*: "
                 "the work at the two rows' median rates after which the compiled row has saved its compilation time. "
                 "Each compiled row compiles from scratch: dynamo's cache is reset and inductor's on-disk caches are off "
                 "before its first call, so its compilation is its own whole cost (a training row's includes compiling "
                 "its update), as on a first run on a fresh machine; a second run with the caches warm pays less.\n")
    return publish(text, out)


def publish(text: str, out) -> str:
    """Print a benchmark's table and write it to ``out`` (a path; ``"-"``: print only), where the
    book's performance page includes it. Every benchmark script ends with this."""
    print(text)
    if str(out) != "-":
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return text


if __name__ == "__main__":
    main()
