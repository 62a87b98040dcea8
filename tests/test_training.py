"""The training loop end to end: run files, resume after a kill, determinism, learning, CLI refusals."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import torch

from is_core.__main__ import main
from is_core.config import preset
from is_core.runs import TIMING_COLUMNS, load_metrics
from is_core.train import Trainer, reference_returns, train

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(env="PP-N2-v0", seeds=(0, 1), total_steps=1500, warmup_steps=400, eval_every=500,
             checkpoint_every=500, batch_size=32, buffer_size=3000, eval_episodes=2)


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "is_core", *args]


def small_args(out: Path, scheme: str = "is", steps: int = 1500) -> list[str]:
    return cli("train", "--preset", "tiny", "--env", "PP-N2-v0", "--scheme", scheme, "--seeds", "0", "1",
               "--total-steps", str(steps), "--warmup-steps", "400", "--eval-every", "500", "--checkpoint-every", "500",
               "--batch-size", "32", "--buffer-size", "3000", "--eval-episodes", "2", "--threads", "1", "--out", str(out))


def test_run_folder_files(tmp_path):
    trainer = train(preset("tiny", scheme="is", **SMALL), tmp_path / "run")
    run = tmp_path / "run"
    record = json.loads((run / "config.json").read_text())
    assert record["config"]["scheme"] == "is" and record["config"]["message_dim"] == 5  # resolved from Table 2
    assert record["env_settings"]["n_agents"] == 2 and "torch" in record["versions"]
    import torch

    assert record["machine"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability() and record["machine"]["cores"] >= 1
    assert isinstance(record["machine"]["cpu"], str) and record["machine"]["cpu"]
    df = load_metrics(run)
    assert list(df["step"].unique()) == [500, 1000, 1500]
    assert sorted(df["seed"].unique()) == [0, 1]
    assert df[["eval_return", "critic_loss", "actor_loss", "auxiliary_loss"]].iloc[2:].notna().all().all()
    assert (df["updates"].iloc[-1] == trainer.updates) and trainer.updates > 0
    assert (run / "checkpoint.pt").exists()


def test_existing_run_folder_is_never_overwritten(tmp_path):
    cfg = preset("tiny", scheme="maddpg", **{**SMALL, "total_steps": 500})
    train(cfg, tmp_path / "run")
    before = (tmp_path / "run" / "metrics.csv").read_text()
    with pytest.raises(ValueError, match="already holds a run"):
        Trainer(cfg, tmp_path / "run")
    assert (tmp_path / "run" / "metrics.csv").read_text() == before


def test_same_seed_same_metrics_other_seed_differs():
    cfg = preset("tiny", scheme="is", **{**SMALL, "total_steps": 1000})
    a = pd.DataFrame(train(cfg).metrics).drop(columns=TIMING_COLUMNS)
    b = pd.DataFrame(train(cfg).metrics).drop(columns=TIMING_COLUMNS)
    pd.testing.assert_frame_equal(a, b)
    c = pd.DataFrame(train(cfg.replace(seeds=(2, 3))).metrics).drop(columns=TIMING_COLUMNS)
    assert not a["critic_loss"].iloc[2:].reset_index(drop=True).equals(c["critic_loss"].iloc[2:].reset_index(drop=True))


def test_killed_run_resumes_to_the_same_metrics(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    full = tmp_path / "full"
    subprocess.run(small_args(full) + ["--progress", "false"], check=True, env=env, cwd=ROOT, timeout=600)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(small_args(killed) + ["--progress", "false"], env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not (killed / "checkpoint.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.3)  # let it run on past the checkpoint, then kill it hard
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = load_metrics(killed)
    assert partial["step"].max() < 1500, "the run finished before it could be killed; make it longer"
    subprocess.run(cli("train", "--out", str(killed), "--resume"), check=True, env=env, cwd=ROOT, timeout=600)
    a = load_metrics(full).drop(columns=TIMING_COLUMNS)
    b = load_metrics(killed).drop(columns=TIMING_COLUMNS)
    pd.testing.assert_frame_equal(a, b)
    # the training time kept in the checkpoint goes on counting after the resume: it grows, on both clocks
    times = load_metrics(killed).groupby("step")[["wall_time_s", "cpu_time_s"]].max()
    assert times.notna().all().all() and (times.diff().iloc[1:] > 0).all().all()


@pytest.mark.parametrize("args, message", [
    (["--horizon", "0"], "horizon"),
    (["--actor-lr=-1e-3"], "actor_lr"),
    (["--batch-size", "500", "--buffer-size", "100"], "batch_size"),
    (["--batch-size", "abc"], "batch_size: 'abc' has the wrong type"),
    (["--env", "PP-N9-v0"], "unknown environment id"),
    (["--scheme", "isx"], "unknown scheme"),
    (["--gamma", "1.5"], "gamma"),
    (["--checkpoint-every", "750"], "multiple of eval_every"),
    (["--seeds", "0", "0"], "distinct"),
])
def test_cli_refuses_bad_values_before_running(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        main(["train", "--preset", "tiny", "--out", str(out), *args])
    assert e.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_cli_refuses_unknown_field(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["train", "--out", str(tmp_path / "r"), "--hoizon", "3"])
    assert "unrecognized arguments: --hoizon" in capsys.readouterr().err


def test_cli_refuses_existing_folder_and_bad_resume(tmp_path, capsys):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "config.json").write_text("{}")
    with pytest.raises(SystemExit):
        main(["train", "--preset", "tiny", "--out", str(tmp_path / "r")])
    assert "already holds a run" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--out", str(tmp_path / "nothing"), "--resume"])
    assert "not a run folder" in capsys.readouterr().err


def test_help_lists_every_field(capsys):
    from is_core.config import TrainConfig

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    for name in TrainConfig.field_names():
        assert "--" + name.replace("_", "-") in text, name
    assert "the length of the imagined trajectory" in text


def test_cli_train_and_evaluate(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--env", "PP-N2-v0", "--scheme", "maddpg", "--seeds", "3",
                 "--total-steps", "500", "--eval-every", "500", "--checkpoint-every", "500", "--out", str(out)]) == 0
    trained = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert main(["evaluate", str(out)]) == 0
    evaluated = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # the same deterministic policy on the same evaluation episodes gives the same return
    assert evaluated["eval_return"]["3"] == pytest.approx(trained["eval_return"]["3"])


# ------------------------------------------------------------------ learning
from sanity_env import LEARN  # noqa: E402  (importing it registers Reach-v0)


@pytest.mark.parametrize("scheme", ["maddpg", "is"])
def test_learning_beats_random_actions(scheme):
    """End to end through the real trainer: every seed closes most of the gap from random to the heuristic."""
    cfg = preset("paper", scheme=scheme, **LEARN)
    ref = reference_returns("Reach-v0", episodes=10, eval_seed=cfg.eval_seed)
    trainer = train(cfg)
    last = pd.DataFrame(trainer.metrics).query("step == @trainer.step")["eval_return"]
    gap = ref["heuristic"] - ref["random"]
    assert gap > 10
    # every seed, not only the mean, closes at least half of the gap between random and scripted
    assert last.min() > ref["random"] + 0.5 * gap, (last.tolist(), ref)


def test_evaluation_diagnostics_come_from_the_evaluation_actions():
    """A hand-made actor whose pre-activation is (3, 0.1) everywhere: tanh(3) = 0.995 is saturated,
    tanh(0.1) is not, so half the action components are saturated and the mean |pre-tanh| is 1.55."""
    from is_core.config import preset
    from is_core.train import Trainer, evaluate

    tr = Trainer(preset("tiny", env="PP-N2-v0", scheme="maddpg", seeds=(0, 1), threads=1))
    with torch.no_grad():
        for layer in tr.learner.agents.actor.layers:
            layer.weight.zero_()
            layer.bias.zero_()
        tr.learner.agents.actor.layers[-1].bias[..., 0] = 3.0
        tr.learner.agents.actor.layers[-1].bias[..., 1] = 0.1
    res = evaluate(tr.learner, "PP-N2-v0", (0, 1), 2, 7)
    assert res["action_saturation"].tolist() == [0.5, 0.5]
    torch.testing.assert_close(res["pre_tanh_abs"], torch.full((2,), 1.55))


def test_metrics_rows_carry_the_diagnostics():
    from is_core.config import preset
    from is_core.train import Trainer

    tr = Trainer(preset("tiny", env="PP-N2-v0", scheme="is", seeds=(0,), total_steps=1000, warmup_steps=200, threads=1))
    tr.run()
    for row in tr.metrics:
        assert 0.0 <= row["action_saturation"] <= 1.0
        assert row["pre_tanh_abs"] > 0
        assert row["actor_grad_norm"] > 0 and row["q_mean"] == row["q_mean"]  # updates ran: finite, positive


def test_train_help_prints_each_default_once(capsys):
    import pytest as _pytest

    from is_core.__main__ import main

    with _pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines at the terminal width
    import re

    assert "(default: None)" not in text and not re.search(r"\(default [^)]*\) \(default", text)  # argparse's own no longer added
    assert text.count("(default 0.15)") == 1  # exploration_sigma


def test_the_cpu_time_of_training_is_logged_and_a_checkpoint_without_it_gives_nan():
    """``cpu_time_s``: the training process's CPU seconds so far, evaluations left out (as
    ``wall_time_s``); a checkpoint written before it was counted resumes with NaN, not with a count
    that starts again at the resume (which would make the run look faster than it was)."""
    cfg = preset("tiny", scheme="maddpg", **{**SMALL, "total_steps": 1000})
    trainer = Trainer(cfg)
    trainer.run()
    df = pd.DataFrame(trainer.metrics)
    last = df[df["step"] == 1000]
    assert (last["cpu_time_s"] > 0).all() and (df.groupby("step")["cpu_time_s"].max().diff().iloc[1:] > 0).all()
    state = trainer.state_dict()
    del state["loop"]["cpu_time"]
    again = Trainer(cfg)
    again.load(state)
    assert math.isnan(again.cpu_time) and again.wall_time == trainer.wall_time


def test_resuming_on_another_machine_warns_with_what_differs(tmp_path):
    """A run folder records the machine that trained it; resuming it where torch's kernels dispatch to
    another instruction set (or the CPU differs) warns, naming both and the variable that selects
    the recorded set, since the remaining steps may round differently. Same machine: no warning."""
    import warnings

    from is_core.runs import machine_differences, machine_facts

    cfg = preset("tiny", scheme="maddpg", **{**SMALL, "total_steps": 1000})
    run = tmp_path / "run"
    train(cfg, run)
    assert machine_differences(run) == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Trainer(cfg, run, resume=True)  # the same machine: silent
    record = json.loads((run / "config.json").read_text())
    here = machine_facts()
    other = "AVX2" if here["cpu_capability"] != "AVX2" else "AVX512"
    record["machine"] = {**here, "cpu_capability": other, "cpu": "Some Other CPU"}
    (run / "config.json").write_text(json.dumps(record))
    diff = machine_differences(run)
    assert len(diff) == 2 and f"ran {other} there and run {here['cpu_capability']} here" in diff[0]
    assert f"ATEN_CPU_CAPABILITY={other.lower()}" in diff[0] and "'Some Other CPU'" in diff[1]
    with pytest.warns(UserWarning, match=f"resumed on another machine.*{other}"):
        Trainer(cfg, run, resume=True)
    del record["machine"]  # a folder from before the record: nothing to compare
    (run / "config.json").write_text(json.dumps(record))
    assert machine_differences(run) == []
