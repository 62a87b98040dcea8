"""The benchmark's analytic FLOP count (what its "of peak" column divides by) is what the update computes."""
from __future__ import annotations

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from is_core.bench import _filled_trainer, rollout_flops, update_flops


@pytest.mark.parametrize("scheme", ["maddpg", "is"])
@pytest.mark.parametrize("seeds", [1, 2])
def test_update_flops_match_torch_flop_counter(scheme, seeds):
    trainer = _filled_trainer("PP-N3-v0", scheme, seeds, 128, "cpu", warmup=10**9)
    while len(trainer.replay) < 128:
        trainer.collect()
    batch = trainer.replay.sample(128, trainer.sample_gens)
    with FlopCounterMode(display=False) as counter:
        trainer.learner.update(batch)
    ctx = trainer.ctx
    expected = update_flops(scheme, ctx.n_agents, ctx.obs_dim, ctx.action_dim, trainer.cfg) * seeds
    assert counter.get_total_flops() == expected


def test_one_imagined_trajectory_is_29_percent_of_an_is_update():
    """The book's performance page quotes this share (two rollouts per IS update)."""
    trainer = _filled_trainer("PP-N3-v0", "is", 1, 128, "cpu", warmup=10**9)
    c = trainer.ctx
    share = rollout_flops(c.n_agents, c.obs_dim, c.action_dim, trainer.cfg) / update_flops("is", c.n_agents, c.obs_dim, c.action_dim, trainer.cfg)
    assert 0.28 < share < 0.31


def test_end_to_end_benchmark_imports_a_second_version_side_by_side():
    """benchmarks/bench_end_to_end.py imports the old code under another package name: the copy is
    a separate package (its own modules, its own environment registry) that trains like is_core."""
    import importlib.util
    import sys
    from pathlib import Path

    import is_core
    from is_core.config import preset
    from is_core.train import Trainer

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("bench_end_to_end", root / "benchmarks" / "bench_end_to_end.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    try:
        copy = bench.import_as("is_core_copy_for_test", root / "is_core")
        config, train = bench.submodule(copy, "config"), bench.submodule(copy, "train")
        assert copy is not is_core and train.Trainer is not Trainer
        assert train.__name__ == "is_core_copy_for_test.train"
        kw = dict(env="PP-N2-v0", scheme="maddpg", seeds=(0,), total_steps=200, warmup_steps=50, eval_every=100,
                  checkpoint_every=200, eval_episodes=2, progress=False)
        a = train.Trainer(config.preset("smoke", **kw))
        b = Trainer(preset("smoke", **kw))
        for _ in range(60):
            a.collect(), b.collect()
        assert torch.equal(a.collector.obs, b.collector.obs)
    finally:
        for name in [m for m in sys.modules if m.startswith("is_core_copy_for_test")]:
            del sys.modules[name]


def test_compile_cost_table_is_first_call_difference_and_break_even():
    """The compile-cost table: compilation = compiled first call minus the eager twin's; it is won
    back after cost / (seconds saved per unit of work) units; a compiled row that is slower: never."""
    from is_core.bench import Case, compile_cost_table

    def case(kind, scheme, seeds, variant, first, rate):
        c = Case(kind, scheme, 3, seeds, lambda: 1.0, "x", variant=variant)
        c.first_s, c.wall = first, [rate]
        return c

    cases = [case("update", "is", 5, "", 0.5, 10.0), case("update", "is", 5, "torch.compile", 20.5, 12.5),
             case("end-to-end", "maddpg", 1, "", 3.0, 100.0), case("end-to-end", "maddpg", 1, "torch.compile", 13.0, 80.0),
             case("update", "is", 1, "", 0.1, 10.0)]            # no compiled twin: no row
    rows = [r for r in compile_cost_table(cases).splitlines() if r.startswith("| update") or r.startswith("| training")]
    assert len(rows) == 2
    # update, 5 seeds: 20 s of compilation; per seed-update 1/50 - 1/62.5 = 0.004 s saved -> 5,000 seed-updates
    assert rows[0].split(" | ")[4:] == ["20.5", "0.5", "20.0", "5,000 seed-updates |"]
    assert rows[1].split(" | ")[-2:] == ["10.0", "never |"]
    assert compile_cost_table(cases[:1]) == ""


def test_run_cases_compiles_every_compiled_case_from_scratch_before_its_first_call(monkeypatch):
    """The warm-up: each case's preparation runs just before its first call (both in ``first_s``);
    before a compiled case the compile caches are reset, so no case's first call reuses a graph an
    earlier case compiled; the compiled cases run once more after the warm-up (their graphs dropped
    by later resets), before any timing; the eager cases are not reset for."""
    from is_core import bench
    from is_core.bench import Case, run_cases

    log = []
    monkeypatch.setattr(bench, "_compile_from_scratch", lambda: log.append("reset"))

    def case(name, compiles, prepare=True):
        c = Case("update", name, 3, 1, lambda: log.append(name) or 1.0, "x", compiles=compiles,
                 prepare=(lambda: log.append(f"prepare {name}")) if prepare else None)
        c.calibrate = lambda seconds, sync, name=name: log.append(f"calibrate {name}")
        c.time_once = lambda sync, c=c: c.wall.append(1.0)
        return c

    cases = [case("eager", False), case("compiled-a", True), case("compiled-b", True, prepare=False)]
    peak = Case("matmul peak", "-", 8, 1, lambda: 1.0, "FLOP/s")
    run_cases(cases, peak, repeats=1, seconds=0.01, sync=lambda: None)
    assert log == ["prepare eager", "eager", "calibrate eager",
                   "reset", "prepare compiled-a", "compiled-a", "calibrate compiled-a",
                   "reset", "compiled-b", "calibrate compiled-b",
                   "compiled-a", "compiled-b"]                      # recompiled before the rounds
    assert all(c.first_s >= c.setup_s >= 0 for c in cases) and cases[2].setup_s < 0.01  # nothing to prepare
