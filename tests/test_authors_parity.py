"""The ``authors`` preset's update against the recording of the authors' TensorFlow graph.

tests/data/authors/authors_update_pp_n2.npz is a copy of ../shared/testdata (its
AUTHORS_UPDATE.md beside it): initial variables, two batches, every forward tensor and gradient
of one update, the weights after 1 and 5 race-free updates, the acting function.
"""
import dataclasses
import math

import numpy as np
import pytest
import torch

from is_core import parity
from is_core.config import AUTHORS_UPDATE, CHOICES, PAPER_DECISIONS, PRESETS, ROUND1_VALUES, TrainConfig, preset
from is_core.optim import TFAdam
from is_core.train import Trainer

TOL = 1e-5


@pytest.fixture(scope="module")
def errors():
    return parity.parity_errors()


@pytest.fixture(scope="module")
def recording():
    return parity.load_recording()


GROUPS = {"fwd": 50, "fwd2": 50, "grad": 80, "grad2": 80, "seq_step1": 142, "seq_step5": 142, "seq_b2step1": 142,
          "seq_b2step5": 142, "seq_losses": 5, "seq_losses2": 5, "act": 8}


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_every_recorded_tensor_matches_within_1e_5(errors, group):
    rows = [r for r in errors if r["group"] == group]
    # every recorded tensor of the group is compared (fwd: plus the two summed model losses)
    assert len([r for r in rows if not r["name"].startswith("model_loss_sum")]) == GROUPS[group]
    ok, why = parity.group_within_tolerance(rows)
    assert ok, why


def test_the_tolerance_refuses_a_large_error_and_many_small_ones():
    row = lambda g, err, over=0, size=1000: {"group": g, "name": "x", "max_abs_err": err, "n_over_tol": over, "size": size}
    assert parity.group_within_tolerance([row("grad", 9e-6)])[0]
    assert not parity.group_within_tolerance([row("grad", 2e-5)])[0]  # one update: 1e-5 everywhere
    assert not parity.group_within_tolerance([row("seq_losses", 2e-5)])[0]
    assert parity.group_within_tolerance([row("seq_b2step5", 3e-5, over=1)])[0]  # one Adam-sensitive element
    assert not parity.group_within_tolerance([row("seq_b2step5", 2e-4, over=1)])[0]  # beyond 1e-4
    assert not parity.group_within_tolerance([row("seq_step5", 5e-5, over=2)])[0]  # 2 of 1000 beyond 1e-5
    assert not parity.group_within_tolerance([])[0]


def test_the_comparison_covers_every_recorded_key(errors, recording):
    arrays, _ = recording
    compared = {f"{r['group']}/{r['name']}" for r in errors}
    for key in arrays:
        group = key.split("/", 1)[0]
        if group in ("fwd", "fwd2", "grad", "grad2", "seq_step1", "seq_step5", "seq_b2step1", "seq_b2step5"):
            if key.split("/", 1)[1].startswith("target/attention"):
                continue  # unused by any loss; ours follows polyak (parity module docstring)
            assert key in compared, key
        if group in ("seq_losses", "seq_losses2"):
            assert key in compared, key


def test_seq_step1_is_not_trivially_equal_to_init(recording):
    """The weights do move (one Adam step is +-lr per element), so equality after an update is a real check."""
    arrays, _ = recording
    moved = [k for k in arrays if k.startswith("seq_step1/main/") and not np.array_equal(arrays[k], arrays["init/" + k.split("/", 1)[1]])]
    assert len(moved) > 60


def test_name_map_loads_every_variable_exactly(recording):
    arrays, meta = recording
    learner = parity.authors_learner()
    parity.load_variables(learner, arrays)
    names = [k.split("/", 1)[1] for k in arrays if k.startswith("init/")]
    assert len(names) == 148
    vmap = parity.variable_map(learner)
    assert set(vmap) == set(names)
    for name, (param, i) in vmap.items():
        np.testing.assert_array_equal(parity.member_slice(param.detach(), i).numpy(), arrays["init/" + name])
    # every one of our learner's parameters is reached by the map (nothing left at our own init)
    mapped = {id(p) for p, _ in vmap.values()}
    for module in (learner.agents, learner.critics, learner.target_agents, learner.target_critics):
        for p in module.parameters():
            assert id(p) in mapped


def test_authors_init_is_glorot_with_zero_biases():
    learner = parity.authors_learner()
    for name, (param, i) in parity.variable_map(learner).items():
        t = parity.member_slice(param.detach(), i)
        if name.endswith("bias"):
            assert torch.count_nonzero(t) == 0, name
        else:
            fan_in, fan_out = t.shape
            bound = math.sqrt(6.0 / (fan_in + fan_out))
            assert float(t.abs().max()) <= bound + 1e-7, name
            assert float(t.abs().max()) > 0.8 * bound, name  # drawn over the whole range


@pytest.mark.parametrize("field,value", [("per_agent_gradients", False), ("imagination_gradient", False),
                                         ("first_step_action", "executed"), ("recompute_action", "previous")])
def test_parity_fails_without_one_authors_detail(recording, field, value):
    """The comparison can fail: drop one detail and some gradient moves by far more than the tolerance."""
    arrays, _ = recording
    cfg = dataclasses.replace(parity.authors_learner().cfg, **{field: value})
    from is_core.maddpg import MADDPG
    from is_core.schemes.base import SchemeContext

    ctx = SchemeContext(seeds=(0,), n_agents=2, obs_dim=22, action_dim=2, config=cfg)
    learner = MADDPG(ctx)
    parity.load_variables(learner, arrays)
    batch = parity.recorded_batch(arrays, "batch2")
    if cfg.per_agent_gradients:
        ours = parity.gradients(learner, batch)
        worst = max(float(np.max(np.abs(v - arrays["grad2/" + k]))) for k, v in ours.items())
    else:
        learner.update(batch)
        worst = max(float(np.max(np.abs(v - arrays["seq_b2step1/" + k]))) for k, v in parity.weights(learner).items()
                    if k.startswith("main/"))
    assert worst > 1e-4, f"{field}={value!r} should break parity, worst error {worst}"


# ----------------------------------------------------------------------------- the fields themselves
def test_authors_preset_sets_every_authors_field_and_nothing_else_of_the_recipe():
    paper, authors, r1 = PRESETS["paper"], PRESETS["authors"], PRESETS["paper_r1"]
    for k, v in AUTHORS_UPDATE.items():
        assert getattr(authors, k) == v
        if k in PAPER_DECISIONS:  # the paper is silent: the paper preset follows the code since round 2
            assert getattr(paper, k) == v == PAPER_DECISIONS[k], k
            assert getattr(r1, k) == ROUND1_VALUES[k] != v, k
        else:  # the paper's text, or a slip of the code: the paper preset keeps its own reading
            assert getattr(paper, k) != v, f"{k}: the paper preset should keep its own reading"
    assert set(PAPER_DECISIONS) == set(ROUND1_VALUES) <= set(AUTHORS_UPDATE)
    # the recipe numbers stay the paper's (lr, batch, polyak, noise, ...): only the update details differ
    for f in ("actor_lr", "critic_lr", "predictor_lr", "batch_size", "polyak", "gamma", "exploration_sigma", "warmup_steps",
              "update_every", "hidden", "predictor_hidden", "horizon"):
        assert getattr(authors, f) == getattr(paper, f), f


@pytest.mark.parametrize("name", sorted(CHOICES))
def test_choice_fields_refuse_unknown_values(name):
    with pytest.raises(ValueError, match=name):
        preset("paper", **{name: "nonsense"}).resolve()


def test_update_after_must_be_positive():
    with pytest.raises(ValueError, match="update_after"):
        preset("paper", update_after=0).resolve()
    assert preset("paper_r1").resolve().min_replay_rows == 128  # round 1: a full batch
    assert preset("paper").resolve().min_replay_rows == 1  # since round 2, as the authors' code
    assert preset("authors").resolve().min_replay_rows == 1


def test_tf_adam_matches_tensorflows_formula():
    torch.manual_seed(0)
    p = torch.nn.Parameter(torch.randn(50))
    start = p.detach().clone()
    opt = TFAdam([p], lr=1e-3)
    m = torch.zeros(50, dtype=torch.float64)
    v = torch.zeros(50, dtype=torch.float64)
    ref = start.double()
    for t in range(1, 4):
        g = torch.randn(50) * 10 ** (-t * 3)  # down to 1e-9: where the epsilon form matters
        p.grad = g.clone()
        opt.step()
        m = m + (g.double() - m) * 0.1
        v = v + (g.double() ** 2 - v) * 0.001
        alpha = 1e-3 * math.sqrt(1 - 0.999 ** t) / (1 - 0.9 ** t)
        ref = ref - alpha * m / (v.sqrt() + 1e-8)
    torch.testing.assert_close(p.detach().double(), ref, atol=1e-9, rtol=1e-6)
    # and it is not torch's Adam: TF's form is torch's with epsilon eps / sqrt(1 - beta2^t), 30 times
    # larger at t = 1, so a 1e-9 gradient moves the weight by lr * 0.0032 here and by lr * 0.091 in torch
    a, b = torch.nn.Parameter(torch.zeros(1, dtype=torch.float64)), torch.nn.Parameter(torch.zeros(1, dtype=torch.float64))
    ta, tb = TFAdam([a], lr=1.0), torch.optim.Adam([b], lr=1.0)
    a.grad, b.grad = torch.full((1,), 1e-9, dtype=torch.float64), torch.full((1,), 1e-9, dtype=torch.float64)
    ta.step(), tb.step()
    r = math.sqrt(0.001) * 1e-9
    assert float(a.detach()) == pytest.approx(-r / (r + 1e-8), rel=1e-9)
    assert float(b.detach()) == pytest.approx(-1e-9 / (1e-9 + 1e-8), rel=1e-9)


# ----------------------------------------------------------------------------- the authors' schedule
def _trainer(**kw):
    base = dict(env="PP-N2-v0", scheme="is", seeds=(0,), total_steps=150, warmup_steps=120, eval_every=50,
                checkpoint_every=50, buffer_size=1000, batch_size=16, progress=False, threads=1)
    base.update(kw)
    return Trainer(preset("authors", **base))


def test_authors_schedule_skips_first_rows_and_updates_from_the_first_episode():
    tr = _trainer()
    for _ in range(50):
        tr.collect()
    assert len(tr.replay) == 49  # the t = 0 row is not stored
    tr.train_updates()
    assert tr.updates == 13  # ceil(50 / 4), from a 49-row buffer
    for _ in range(50):
        tr.collect()
    assert len(tr.replay) == 98
    tr.train_updates()
    assert tr.updates == 26


def test_round1_schedule_is_unchanged():
    tr = Trainer(preset("paper_r1", env="PP-N2-v0", scheme="is", seeds=(0,), total_steps=150, warmup_steps=120, eval_every=50,
                        checkpoint_every=50, buffer_size=1000, batch_size=16, progress=False, threads=1))
    for _ in range(50):
        tr.collect()
    assert len(tr.replay) == 50
    tr.train_updates()
    assert tr.updates == 12  # 50 / 4 = 12.5: the half carries over
    for _ in range(50):
        tr.collect()
    tr.train_updates()
    assert tr.updates == 25


def test_authors_warmup_sends_zero_messages_and_keeps_the_stale_message():
    tr = _trainer(warmup_steps=0, warmup_messages="computed")
    rows = []
    for _ in range(100):
        before = tr.collector.received.clone()
        tr.collect()
        rows.append(before)  # m^{t-1} received at each step
    d = tr.replay.data
    # row of (episode 1, t = 1) is replay row 49: its m^{t-2} is the message received at t = 49 of
    # episode 0, i.e. the one emitted at t = 48 (the authors' slip), not zeros
    stale = d["msg_pp"][0, 49]
    assert torch.count_nonzero(stale) > 0
    torch.testing.assert_close(stale, rows[49][0, :, 0])
    # and the paper's reading zeroes it
    tr2 = _trainer(warmup_steps=0, warmup_messages="computed", reset_stored_message=True, store_first_step=True)
    for _ in range(100):
        tr2.collect()
    assert torch.count_nonzero(tr2.replay.data["msg_pp"][0, 51]) == 0  # (episode 1, t = 1)
    # zero messages during the warm-up
    tr3 = _trainer()
    for _ in range(60):
        tr3.collect()
    assert torch.count_nonzero(tr3.replay.data["msg_prev"][0, :59]) == 0


def test_authors_preset_trains_and_resumes(tmp_path):
    cfg = preset("authors", env="PP-N2-v0", scheme="is", seeds=(0, 1), total_steps=200, warmup_steps=100, eval_every=100,
                 checkpoint_every=100, buffer_size=1000, batch_size=16, progress=False, threads=1)
    full = Trainer(cfg, tmp_path / "a")
    full.run()
    part = Trainer(cfg.replace(total_steps=100), tmp_path / "b")
    part.run()
    resumed = Trainer(cfg, tmp_path / "b", resume=True)
    resumed.run()
    a = [(r["step"], r["seed"], r["eval_return"], r["critic_loss"], r["q_mean"]) for r in full.metrics]
    b = [(r["step"], r["seed"], r["eval_return"], r["critic_loss"], r["q_mean"]) for r in resumed.metrics]
    assert a == b
    assert all(np.isfinite(r["q_mean"]) for r in full.metrics)


def _round1_metrics_of_f639b94():
    """The same runs trained by the code of commit f639b94 itself, on this machine (a git worktree of
    that commit, run in a subprocess): float32 rounding differs between CPUs' kernels, so the bitwise
    check is against the old code here. None where git or the commit is not available (then the
    recording made with it, tests/data/round1_metrics_f639b94.json, is the reference)."""
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "f639b94"
        if subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(wt), "f639b94"],
                          capture_output=True).returncode != 0:
            return None
        try:
            code = (
                "import json, torch\n"
                "from is_core.config import preset\n"
                "from is_core.train import Trainer\n"
                "out = {}\n"
                "for scheme in ('maddpg', 'is'):\n"
                "    cfg = preset('tiny', env='PP-N2-v0', scheme=scheme, seeds=(0, 1), total_steps=1000, warmup_steps=300,\n"
                "                 eval_every=500, checkpoint_every=500, threads=1)\n"
                "    tr = Trainer(cfg); tr.run(); out[scheme] = tr.metrics\n"
                "print(json.dumps(out))\n")
            res = subprocess.run([sys.executable, "-c", code], cwd=wt, capture_output=True, text=True,
                                 env={**__import__("os").environ, "PYTHONPATH": str(wt)})
            if res.returncode != 0:
                raise RuntimeError(res.stderr[-2000:])
            got = json.loads(res.stdout.strip().splitlines()[-1])
            keys = json.loads((root / "tests" / "data" / "round1_metrics_f639b94.json").read_text())
            return {s: [{k: r[k] for k in keys[s][0]} for r in rows] for s, rows in got.items()}
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(wt)], capture_output=True)


def test_round1_reading_is_bitwise_the_code_before_round_2():
    """The presets with ROUND1_VALUES reproduce, bit for bit, the metrics the code of commit f639b94
    (before the round-2 fields existed) wrote for the same runs (tests/data/round1_metrics_f639b94.json:
    tiny preset, PP-N2, MADDPG and IS, seeds 0 and 1, 1,000 steps)."""
    import json
    from pathlib import Path

    from is_core.config import ROUND1_VALUES

    expected = _round1_metrics_of_f639b94() or json.loads((Path(__file__).parent / "data" / "round1_metrics_f639b94.json").read_text())
    for scheme, rows in expected.items():
        cfg = preset("tiny", env="PP-N2-v0", scheme=scheme, seeds=(0, 1), total_steps=1000, warmup_steps=300, eval_every=500,
                     checkpoint_every=500, threads=1, **ROUND1_VALUES)
        tr = Trainer(cfg)
        tr.run()
        got = [{k: r[k] for k in rows[0]} for r in tr.metrics]
        assert json.dumps(got) == json.dumps(rows), scheme


@pytest.mark.parametrize("scheme", ["maddpg", "is", "dial", "tarmac", "comm_oa", "atoc", "maddpg_p"])
def test_authors_preset_trains_every_scheme(scheme):
    """The authors' update details apply to every scheme (per-agent gradients, their schedule): 300 steps of
    PP-N3 with 50-step episodes give 6 episode ends x 13 updates, and finite losses and Q."""
    cfg = preset("authors", env="PP-N3-v0", scheme=scheme, seeds=(0, 1), total_steps=300, warmup_steps=150, eval_every=150,
                 checkpoint_every=150, buffer_size=1000, batch_size=16, hidden=(16, 16), predictor_hidden=(16, 16),
                 action_predictor_hidden=(16, 16), eval_episodes=1, progress=False, threads=1)
    tr = Trainer(cfg)
    tr.run()
    assert tr.updates == 6 * 13
    last = tr.metrics[-1]
    assert np.isfinite(last["q_mean"]) and np.isfinite(last["critic_loss"]) and np.isfinite(last["actor_grad_norm"])


def _curve_run(root, name, preset_name, scheme, total, seeds):
    from is_core.runs import write_config, write_metrics

    cfg = preset(preset_name, env="PP-N2-v0", scheme=scheme, seeds=seeds, total_steps=total).resolve()
    run = root / name
    run.mkdir(parents=True)
    write_config(run, cfg, {})
    write_metrics(run, [{"step": st, "seed": s, "scheme": scheme, "env": "PP-N2-v0", "eval_return": float(total),
                         "train_return": 1.0, "q_mean": 2.0} for s in seeds for st in (total // 2, total)])


def test_the_authors_curve_is_drawn_beside_our_is_recipes_and_paper_maddpg(tmp_path):
    """One source per recipe, each from its longest run: IS with the authors and paper presets, and
    MADDPG with the paper preset only (not its shorter paper-preset run, not a longer `short` run)."""
    _curve_run(tmp_path, "is_book", "book", "is", 100_000, (0, 1, 2))
    _curve_run(tmp_path, "is_authors", "authors", "is", 100_000, (0, 1, 2))
    _curve_run(tmp_path, "maddpg_book_50k", "book", "maddpg", 50_000, (0, 1, 2, 3, 4))
    _curve_run(tmp_path, "maddpg_book_100k", "book", "maddpg", 100_000, (0, 1, 2))
    _curve_run(tmp_path, "maddpg_short", "short", "maddpg", 200_000, (0, 1, 2))
    c = parity.curves_beside_authors(tmp_path)
    assert list(dict.fromkeys(c["source"])) == ["authors", "ours, authors preset", "ours, paper preset",
                                                "ours, MADDPG, paper preset"]
    m = c[c["source"] == "ours, MADDPG, paper preset"]
    assert set(m["seed"]) == {0, 1, 2} and sorted(set(m["step"])) == [50_000, 100_000] and (m["eval_return"] == 100_000).all()
    a = c[c["source"] == "authors"].reset_index(drop=True)
    assert a[["seed", "step", *parity.CURVE_COLUMNS]].equals(parity.load_anchors()[["seed", "step", *parity.CURVE_COLUMNS]])
