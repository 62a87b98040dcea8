"""The sweep: experiments as data, skip / resume / train, locks, failures, damaged checkpoints."""
from __future__ import annotations

import json
import re
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from is_core import sweep
from is_core.config import preset
from is_core.runs import CorruptCheckpoint, load_checkpoint, load_metrics
from is_core.train import Trainer

ROOT = Path(__file__).resolve().parents[1]
COMPARED = ["step", "seed", "eval_return", "train_return", "critic_loss", "actor_loss", "q_mean", "action_saturation", "updates"]


def _job(tmp_path, name="a", scheme="maddpg", **kw) -> sweep.Job:
    cfg = preset("smoke", **{"env": "PP-N2-v0", "scheme": scheme, "seeds": (0, 1), "total_steps": 1000, "warmup_steps": 300,
                             "eval_every": 250, "checkpoint_every": 250, "progress": False, "threads": 1, **kw}).resolve()
    return sweep.Job("test", cfg, tmp_path / name)


def test_every_named_experiment_of_the_issue_exists_and_lists_its_grid():
    names = {"fig3-pp-n2", "fig3-pp-n3", "fig3-pp-n4", "fig3-cn-n3", "fig3-tj-n3", "fig3-tj-n4", "fig4-pp-n4", "fig4-tj-n3",
             "fig6-pp-n2", "fig6-pp-n3", "table1", "short-budget"}
    assert names <= set(sweep.EXPERIMENTS)
    jobs = sweep.jobs(["fig3-pp-n3"], "book_r1", "book/results")
    assert [j.config.scheme for j in jobs] == list(sweep.FIG3_SCHEMES)
    assert all(j.config.total_steps == 30_000 and j.config.seeds == (0, 1, 2) for j in jobs)
    # the book_r1 profile names exactly the stored round-1 folders: the dry run finds them done
    rows = sweep.plan(jobs, "book/results")
    assert [r["state"] for r in rows] == ["done"] * 6
    assert all(r["cpu_hours"] == 0 for r in rows)
    fig4 = sweep.jobs(["fig4-pp-n4"], "ci", "runs/x")
    assert [(j.config.scheme, j.config.horizon, j.config.attention) for j in fig4] == [
        ("maddpg", 5, True), ("is", 3, True), ("is", 5, True), ("is", 7, True), ("is", 5, False)]
    assert all(j.config.total_steps == 1_000 and j.config.preset == "smoke" for j in fig4)  # ci forces its budget


def test_shared_runs_are_one_job_and_unknown_names_are_refused():
    both = sweep.jobs(["fig6-pp-n2", "fig3-pp-n2"], "book", "runs/x")
    assert len(both) == 6 + 1  # MADDPG and IS are in both experiments; MADDPG-p is extra
    with pytest.raises(ValueError, match="unknown experiment"):
        sweep.jobs(["fig9"], "book")
    with pytest.raises(ValueError, match="unknown profile"):
        sweep.jobs(["table1"], "huge")


def test_figure_notebooks_read_their_runs_from_the_experiments():
    from is_core.experiments import RunRequest

    reqs, seeds, steps, base = sweep.figure_runs(["fig3-pp-n2", "fig6-pp-n2"], "book_r1")
    # the experiments' order, the run both need (MADDPG, IS) once
    assert reqs == [RunRequest("PP-N2-v0", s) for s in sweep.FIG3_SCHEMES] + [RunRequest("PP-N2-v0", "maddpg_p")]
    assert (seeds, steps, base.preset) == ([0, 1, 2], 30_000, "book_r1")
    # the notebook loads exactly the folders the sweep makes
    folders = {j.run_dir.name for j in sweep.jobs(["fig3-pp-n2", "fig6-pp-n2"], "book_r1", "book/results")}
    from is_core.experiments import run_name
    assert {run_name(r.config(base, seeds, steps).resolve()) for r in reqs} == folders
    reqs, *_ = sweep.figure_runs(["table1"], "ci", envs=["PP-N3-PO-v0"], schemes=["is"])
    assert reqs == [RunRequest("PP-N3-PO-v0", "is")]
    with pytest.raises(ValueError, match="study"):
        sweep.figure_runs(["short-budget"], "book")
    with pytest.raises(ValueError, match="no run of"):
        sweep.figure_runs(["table1"], "book", schemes=["dial"])
    with pytest.raises(ValueError, match="unknown experiment"):
        sweep.figure_runs(["fig7"], "book")


def test_each_figure_prints_the_sweep_command_that_retrains_it(capsys):
    from is_core.__main__ import main

    cmd = sweep.command(["fig6-pp-n2", "fig6-pp-n3"], "ci")
    assert cmd == "python -m is_core sweep fig6-pp-n2 fig6-pp-n3 --profile ci"
    assert main(cmd.split()[3:] + ["--dry-run", "--results", "runs/none"]) == 0  # the line is one the CLI takes
    assert capsys.readouterr().out.count(" missing ") == 6
    with pytest.raises(ValueError, match="unknown experiment"):
        sweep.command(["fig9"])


def test_match_keeps_the_jobs_whose_folder_contains_every_text():
    all_jobs = sweep.jobs(["short-budget"], "book", "runs/x")
    picked = sweep.select(all_jobs, ["update_after"])
    assert [dict(j.config.to_dict())["update_after"] for j in picked] == [10_000, 10_000]
    both = sweep.select(all_jobs, ["update_after", "action_reg"])
    assert len(both) == 1 and both[0].config.action_reg == 1e-3 and both[0].config.update_after == 10_000
    assert sweep.select(all_jobs, []) == all_jobs
    with pytest.raises(ValueError, match="no job's run folder contains"):
        sweep.select(all_jobs, ["nothing-like-this"])


def test_sweep_trains_missing_then_skips_finished(tmp_path):
    jobs = [_job(tmp_path, "a"), _job(tmp_path, "b", scheme="is")]
    rows = sweep.run_sweep(jobs, workers=2, progress=False, echo=lambda *_: None)
    assert [r["result"] for r in rows] == ["done", "done"]
    assert [sweep.job_state(j) for j in jobs] == ["done", "done"]
    again = sweep.run_sweep(jobs, workers=2, progress=False, echo=lambda *_: None)
    assert [r["result"] for r in again] == ["skipped", "skipped"]
    assert not any(p.suffix == ".lock" for p in tmp_path.iterdir())  # locks are released


def test_partial_run_resumes_to_the_metrics_of_an_uninterrupted_run(tmp_path):
    full = _job(tmp_path, "full")
    Trainer(full.config, full.run_dir).run()
    part = _job(tmp_path, "part")
    Trainer(part.config.replace(total_steps=500), part.run_dir).run()  # stops after its checkpoint at 500
    assert sweep.job_state(part) == "partial"
    rows = sweep.run_sweep([part], workers=1, progress=False, echo=lambda *_: None)
    assert rows[0]["result"] == "done"
    a, b = load_metrics(full.run_dir)[COMPARED], load_metrics(part.run_dir)[COMPARED]
    pd.testing.assert_frame_equal(a, b)


def test_job_killed_with_sigkill_ends_with_the_same_metrics_after_a_rerun(tmp_path):
    job = _job(tmp_path, "killed")
    ref = _job(tmp_path, "ref")
    Trainer(ref.config, ref.run_dir).run()
    code = (f"import json; from is_core.sweep import run_job; "
            f"run_job(json.loads({json.dumps(json.dumps(job.config.to_dict()))}), {str(job.run_dir)!r})")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, start_new_session=True)
    deadline = time.time() + 300
    while not (job.run_dir / "checkpoint.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert sweep.job_state(job) in ("partial", "done")
    rows = sweep.run_sweep([job], workers=1, progress=False, echo=lambda *_: None)  # the dead process's lock is stale
    assert rows[0]["result"] in ("done", "skipped")
    pd.testing.assert_frame_equal(load_metrics(ref.run_dir)[COMPARED], load_metrics(job.run_dir)[COMPARED])


def test_a_failing_job_is_reported_and_the_others_finish(tmp_path):
    good = _job(tmp_path, "good")
    (tmp_path / "blocked").write_text("a file where the run folder should be")
    bad = _job(tmp_path, "blocked")
    rows = sweep.run_sweep([bad, good], workers=2, progress=False, echo=lambda *_: None)
    by = {r["run"]: r for r in rows}
    assert by["good"]["result"] == "done"
    assert by["blocked"]["result"] == "failed" and by["blocked"]["detail"]
    assert "1 failed" in sweep.summary_table(rows)


def test_the_lock_refuses_a_second_trainer_and_a_stale_lock_is_taken_over(tmp_path):
    job = _job(tmp_path, "locked")
    with sweep.RunLock(job.run_dir):
        with pytest.raises(sweep.RunLocked, match=f"locked by process {os.getpid()}"):
            sweep.run_job(job.config.to_dict(), str(job.run_dir))
        rows = sweep.run_sweep([job], workers=1, progress=False, echo=lambda *_: None)
        assert rows[0]["result"] == "locked" and str(os.getpid()) in rows[0]["detail"]
    assert not job.run_dir.exists()
    # a lock left by a process that is gone does not block
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock = sweep.RunLock(job.run_dir)
    lock.path.write_text(json.dumps({"pid": dead.pid, "host": __import__("socket").gethostname(), "since": 0}))
    lock.acquire()
    assert json.loads(lock.path.read_text())["pid"] == os.getpid()
    lock.release()


def test_a_truncated_checkpoint_is_refused_with_its_file_name(tmp_path):
    job = _job(tmp_path, "trunc")
    Trainer(job.config.replace(total_steps=500), job.run_dir).run()
    ck = job.run_dir / "checkpoint.pt"
    ck.write_bytes(ck.read_bytes()[:1000])
    with pytest.raises(CorruptCheckpoint, match=str(ck)):
        load_checkpoint(job.run_dir)
    with pytest.raises(CorruptCheckpoint, match="cannot be read"):
        Trainer(job.config, job.run_dir, resume=True)
    rows = sweep.run_sweep([job, _job(tmp_path, "fine")], workers=2, progress=False, echo=lambda *_: None)
    by = {r["run"]: r for r in rows}
    assert by["trunc"]["result"] == "failed" and "checkpoint.pt" in by["trunc"]["detail"]
    assert by["fine"]["result"] == "done"


def test_cli_list_and_dry_run(tmp_path, capsys):
    from is_core.__main__ import main

    assert main(["sweep", "--list"]) == 0
    out = capsys.readouterr().out
    assert "short-budget" in out and "fig3-tj-n4" in out
    assert main(["sweep", "fig6-pp-n3", "--profile", "ci", "--results", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert out.count("missing") == 3 and "estimated CPU time" in out
    assert not any(tmp_path.iterdir())  # a dry run trains nothing
    assert main(["sweep", "fig6-pp-n3", "--profile", "ci", "--results", str(tmp_path), "--match", "maddpg_p", "--dry-run"]) == 0
    assert capsys.readouterr().out.count("missing") == 1


def test_sweep_device_reaches_every_job_and_leaves_the_folders_alone(tmp_path, monkeypatch, capsys):
    """``--device cuda`` trains every job on the GPU, in the folder its CPU twin would have (the device
    is not part of a recipe); on a machine without CUDA the sweep refuses it before any job starts."""
    import torch

    from is_core.__main__ import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "fig6-pp-n3", "--profile", "ci", "--results", str(tmp_path), "--device", "cuda", "--dry-run"])
    assert exit_.value.code == 2 and "device: 'cuda' is not available on this machine" in capsys.readouterr().err
    cpu = sweep.jobs(["fig6-pp-n3"], "ci", tmp_path)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    gpu = sweep.jobs(["fig6-pp-n3"], "ci", tmp_path, device="cuda")
    assert [j.config.device for j in cpu] == ["cpu"] * 3 and [j.config.device for j in gpu] == ["cuda"] * 3
    assert [j.run_dir for j in gpu] == [j.run_dir for j in cpu]
    assert [j.config.replace(device="cpu") for j in gpu] == [j.config for j in cpu]


def test_cli_profile_choices_are_the_sweep_profiles(capsys):
    from is_core.__main__ import main
    from is_core.sweep import PROFILES

    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = capsys.readouterr().out
    assert "{" + ",".join(PROFILES) + "}" in out and "short" in PROFILES  # every profile, from the one table
    with pytest.raises(SystemExit):
        main(["sweep", "fig3-pp-n2", "--profile", "nope"])
    assert "invalid choice: 'nope'" in capsys.readouterr().err


def test_ray_backend_runs_a_real_sweep_on_a_local_instance(tmp_path):
    """Two jobs on a local Ray instance (``ray.init(num_cpus=2)``), one partial (resumed) and one
    missing, plus one with a damaged checkpoint: the two train to the metrics of uninterrupted local
    runs, the damaged one is reported as failed with its file, and Ray is shut down afterwards."""
    import ray

    ref = _job(tmp_path, "ref")
    Trainer(ref.config, ref.run_dir).run()
    part = _job(tmp_path, "part")
    Trainer(part.config.replace(total_steps=500), part.run_dir).run()
    fresh = _job(tmp_path, "fresh", scheme="is")
    fresh_ref = _job(tmp_path, "fresh_ref", scheme="is")
    Trainer(fresh_ref.config, fresh_ref.run_dir).run()
    bad = _job(tmp_path, "bad")
    Trainer(bad.config.replace(total_steps=500), bad.run_dir).run()
    ck = bad.run_dir / "checkpoint.pt"
    ck.write_bytes(ck.read_bytes()[:1000])
    lines = []
    rows = sweep.run_sweep([part, fresh, bad], backend="ray", workers=2, progress=False, echo=lines.append)
    by = {r["run"]: r for r in rows}
    assert by["part"]["result"] == "done" and by["fresh"]["result"] == "done"
    assert by["bad"]["result"] == "failed" and "checkpoint.pt" in by["bad"]["detail"]
    assert len(lines) == 3 and not ray.is_initialized()
    pd.testing.assert_frame_equal(load_metrics(ref.run_dir)[COMPARED], load_metrics(part.run_dir)[COMPARED])
    pd.testing.assert_frame_equal(load_metrics(fresh_ref.run_dir)[COMPARED], load_metrics(fresh.run_dir)[COMPARED])
    assert not any(p.suffix == ".lock" for p in tmp_path.iterdir())


def test_a_ray_task_whose_worker_is_killed_is_retried_and_ends_with_the_same_metrics(tmp_path):
    """SIGKILL the Ray worker that trains a job (its pid is in the run's lock file) once the first
    checkpoint is written: Ray retries the task (``max_retries``), the retry takes over the dead
    worker's stale lock and resumes from the checkpoint, and the run ends with the metrics of an
    uninterrupted one."""
    import threading

    ref = _job(tmp_path, "ref", total_steps=1500)
    Trainer(ref.config, ref.run_dir).run()
    job = _job(tmp_path, "killed", total_steps=1500)
    rows: list = []
    runner = threading.Thread(target=lambda: rows.extend(
        sweep.run_sweep([job], backend="ray", workers=1, progress=False, echo=lambda *_: None)))
    runner.start()
    lock = job.run_dir.with_name(job.run_dir.name + ".lock")
    deadline = time.time() + 300
    while not ((job.run_dir / "checkpoint.pt").exists() and lock.exists()) and time.time() < deadline and runner.is_alive():
        time.sleep(0.05)
    pid = json.loads(lock.read_text())["pid"]
    assert pid != os.getpid()
    os.kill(pid, signal.SIGKILL)
    assert load_metrics(job.run_dir)["step"].max() < 1500, "the job finished before it could be killed; make it longer"
    runner.join(timeout=600)
    assert not runner.is_alive() and [r["result"] for r in rows] == ["done"], rows
    assert not sweep._alive(pid)                                   # the killed worker stayed dead: a retry finished it
    pd.testing.assert_frame_equal(load_metrics(ref.run_dir)[COMPARED], load_metrics(job.run_dir)[COMPARED])
    assert not lock.exists()


def test_a_local_ray_instance_gets_the_checkout_on_its_path_without_a_runtime_env(monkeypatch):
    """The local instance's processes inherit PYTHONPATH (with this checkout first) and worker
    niceness 0 at ``ray.init``; no runtime_env is passed (it would start a second set of workers),
    and the driver's environment is as before afterwards. On a cluster nothing is changed."""
    import os
    from pathlib import Path

    seen = []

    class FakeRay:
        def init(self, **kw):
            seen.append((kw, os.environ.get("PYTHONPATH"), os.environ.get("RAY_worker_niceness")))

    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    monkeypatch.delenv("RAY_worker_niceness", raising=False)
    sweep._init_ray(FakeRay(), 2, None)
    kw, path, nice = seen[-1]
    checkout = str(Path(sweep.__file__).resolve().parents[1])
    assert path.split(os.pathsep) == [checkout, "/elsewhere"] and nice == "0"
    assert "runtime_env" not in kw and kw["num_cpus"] == 2 and kw["address"] is None
    assert os.environ["PYTHONPATH"] == "/elsewhere" and "RAY_worker_niceness" not in os.environ
    sweep._init_ray(FakeRay(), 2, "ray://head:10001")
    kw, path, nice = seen[-1]
    assert path == "/elsewhere" and nice is None and kw["num_cpus"] is None and kw["address"] == "ray://head:10001"


def test_a_longer_job_continues_a_finished_shorter_run_to_the_metrics_of_a_fresh_start(tmp_path):
    short = _job(tmp_path / "root", "short").config.replace(total_steps=500)
    short_job = sweep.Job("test", short, tmp_path / "root" / "short")
    Trainer(short, short_job.run_dir).run()
    long = _job(tmp_path / "root", "long")  # the same config with 1,000 steps, beside it
    rows = sweep.run_sweep([long], workers=1, progress=False, echo=lambda *_: None)
    assert rows[0]["result"] == "done"
    assert json.loads((long.run_dir / "config.json").read_text())["continued_from"] == "short"
    fresh = _job(tmp_path / "other", "fresh")
    Trainer(fresh.config, fresh.run_dir).run()
    pd.testing.assert_frame_equal(load_metrics(fresh.run_dir)[COMPARED], load_metrics(long.run_dir)[COMPARED])
    # a shorter run that differs in anything else is not continued
    other = _job(tmp_path / "root", "other_sigma", exploration_sigma=0.3)
    assert sweep.continue_from_shorter(other) is None


def test_a_longer_job_continues_a_stored_run_whose_checkpoint_store_moved_away(tmp_path):
    """`python -m is_core store` moves a finished run's checkpoint.pt to the keep folder; the sweep
    still continues that run from there (copying, so the stored checkpoint stays), the dry run says
    so and counts only the remaining steps, and the metrics equal a fresh start's."""
    from is_core.experiments import store_runs

    root, keep = tmp_path / "root", tmp_path / "keep"
    short = _job(root, "short").config.replace(total_steps=500)
    Trainer(short, root / "short").run()
    moved = store_runs(root, keep)
    assert {m["file"] for m in moved} == {"checkpoint.pt"} and not (root / "short" / "checkpoint.pt").exists()
    long = _job(root, "long")
    assert sweep.shorter_run(long) is None  # without the keep folder there is nothing to continue
    steps, src, held = sweep.shorter_run(long, keep)
    assert (steps, src, held) == (500, root / "short", keep / "short")
    row = sweep.plan([long], root, keep)[0]
    assert row["state"] == "missing (from 500)" and sweep.remaining_steps(long, keep) == 500
    assert sweep.remaining_steps(long) == 1000
    rows = sweep.run_sweep([long], workers=1, progress=False, echo=lambda *_: None, keep=keep)
    assert rows[0]["result"] == "done" and (keep / "short" / "checkpoint.pt").exists()
    assert json.loads((long.run_dir / "config.json").read_text())["continued_from"] == "short"
    fresh = _job(tmp_path / "other", "fresh")
    Trainer(fresh.config, fresh.run_dir).run()
    pd.testing.assert_frame_equal(load_metrics(fresh.run_dir)[COMPARED], load_metrics(long.run_dir)[COMPARED])
    # a damaged checkpoint in the keep folder is never continued
    (keep / "short" / "checkpoint.pt").write_bytes(b"not a checkpoint")
    assert sweep.shorter_run(_job(root, "longer"), keep) is None


def test_the_loglinear_rate_combines_a_variants_cost_with_a_settings_and_extrapolates_the_agent_count():
    from is_core.sweep import loglinear_rate

    base = {"IS": 100.0, "MADDPG": 300.0}
    family = {"PP": 1.0, "TJ": 1.5}
    rate = lambda v, f, n: base[v] * family[f] * n ** -1.2  # noqa: E731 - the model's own form, exactly
    seen = [("IS", "PP", 2), ("IS", "PP", 3), ("MADDPG", "PP", 2), ("MADDPG", "PP", 3), ("MADDPG", "TJ", 3)]
    rates = pd.DataFrame([{"scheme": v.lower(), "variant": v, "recipe": "short", "env": f"{f}-N{n}-v0", "rate": rate(v, f, n)}
                          for v, f, n in seen])
    # IS never ran on TJ, and nothing ran with 4 agents: the model still gives the exact rate
    assert loglinear_rate(rates, "IS", "TJ-N3-v0", "short") == pytest.approx(rate("IS", "TJ", 3))
    assert loglinear_rate(rates, "IS", "PP-N4-v0", "short") == pytest.approx(rate("IS", "PP", 4))
    assert loglinear_rate(rates, "IS", "TJ-N4-v0", "short") == pytest.approx(rate("IS", "TJ", 4))
    # another recipe's runs are used, with the recipe as a factor, when the recipe has none
    other = rates.assign(recipe="", rate=rates["rate"] * 0.5)
    assert loglinear_rate(pd.concat([rates.iloc[:2], other]), "MADDPG", "PP-N2-v0", "short") == pytest.approx(rate("MADDPG", "PP", 2))
    # nothing to go on: an unseen variant or family, or a new agent count with no family showing the slope
    assert loglinear_rate(rates, "DIAL", "PP-N2-v0", "short") is None
    assert loglinear_rate(rates, "IS", "CN-N3-v0", "short") is None
    assert loglinear_rate(rates[rates["env"] != "PP-N2-v0"], "IS", "PP-N4-v0", "short") is None
    assert loglinear_rate(rates.iloc[:0], "IS", "PP-N2-v0", "short") is None


def test_the_loglinear_rate_estimates_for_the_clock_asked_and_scores_a_left_out_run_by_its_own_clock(monkeypatch):
    """Runs timed by the wall clock (older runs, on other machines and under load) and runs timed by
    their CPU seconds differ by a constant factor here: with the clock as a factor the fit gives
    each clock's rate exactly; without it (the model before 2026-12-21) the estimate is a blend."""
    from is_core.sweep import estimate_errors, loglinear_rate

    base = {"IS": 100.0, "MADDPG": 300.0}
    rate = lambda v, n, c: base[v] * n ** -1.2 * (2.0 if c == "cpu" else 1.0)  # noqa: E731
    seen = [("IS", 2, "wall"), ("IS", 3, "wall"), ("MADDPG", 2, "wall"), ("MADDPG", 3, "wall"), ("MADDPG", 3, "cpu"),
            ("MADDPG", 2, "cpu")]
    rates = pd.DataFrame([{"run": f"{v}{n}{c}", "scheme": v.lower(), "variant": v, "recipe": "short", "env": f"PP-N{n}-v0",
                           "rate": rate(v, n, c), "clock": c} for v, n, c in seen])
    monkeypatch.setattr(sweep, "MIN_RUNS_PER_CLOCK", 1)  # a pool without noise: one run of a clock sets its factor exactly
    # IS was only ever timed by the wall clock; its CPU-clock rate comes from MADDPG's two clocks
    assert loglinear_rate(rates, "IS", "PP-N3-v0", "short") == pytest.approx(rate("IS", 3, "cpu"))
    assert loglinear_rate(rates, "IS", "PP-N3-v0", "short", clock="wall") == pytest.approx(rate("IS", 3, "wall"))
    assert loglinear_rate(rates.drop(columns="clock"), "IS", "PP-N3-v0", "short") != pytest.approx(rate("IS", 3, "cpu"))
    # one clock in the pool: no factor, the same fit as before
    walls = rates[rates["clock"] == "wall"]
    assert loglinear_rate(walls, "IS", "PP-N4-v0", "short") == pytest.approx(rate("IS", 4, "wall"))
    # left out in turn, every run is estimated for the clock it was timed by: exact here
    assert estimate_errors(rates, "short")["loglinear"].to_numpy() == pytest.approx(1.0)
    blind = estimate_errors(rates.drop(columns="clock"), "short").set_index("run")["loglinear"]
    assert blind["MADDPG2cpu"] < 0.6 and blind["MADDPG2wall"] > 1.8  # without the factor: off by the clocks' ratio
    # too few runs of a clock to fit it (one CPU-timed run would set the factor by its own residual, exact only
    # in a pool without noise like this one): below the threshold, no factor
    few = pd.concat([walls, rates[rates["run"] == "MADDPG2cpu"]])
    assert loglinear_rate(few, "IS", "PP-N3-v0", "short") == pytest.approx(rate("IS", 3, "cpu"))
    monkeypatch.undo()
    assert sweep.MIN_RUNS_PER_CLOCK == 5
    assert loglinear_rate(few, "IS", "PP-N3-v0", "short") == pytest.approx(loglinear_rate(few.drop(columns="clock"), "IS", "PP-N3-v0", "short"))


def test_the_estimate_rate_prefers_runs_of_the_same_environment():
    from is_core.sweep import pick_rate

    def run(name, scheme, recipe, env, rate):
        # two seeds, 1,000 then 2,000 steps; the warm-up interval is fast, the whole run's rate is what counts
        return pd.DataFrame({"run": name, "scheme": scheme, "recipe": recipe, "env": env, "seed": [0, 1, 0, 1],
                             "step": [1000, 1000, 2000, 2000], "env_steps_per_s": 10_000.0,
                             "wall_time_s": [1.0, 1.0, 4000 / rate, 4000 / rate]})

    df = pd.concat([run("a", "is", "short", "PP-N2-v0", 150.0), run("b", "is", "short", "PP-N2-v0", 170.0),
                    run("c", "is", "", "PP-N3-v0", 90.0), run("d", "is", "", "PP-N3-v0", 110.0),
                    run("e", "maddpg", "short", "PP-N3-v0", 400.0)])
    assert pick_rate(df, "is", "short", "PP-N2-v0") == pytest.approx(160.0)  # same recipe and environment
    assert pick_rate(df, "is", "short", "PP-N3-v0") == pytest.approx(100.0)  # same environment, another recipe
    assert pick_rate(df, "is", "short", "CN-N3-v0") == pytest.approx(160.0)  # same recipe
    assert pick_rate(df, "is", "book", "CN-N3-v0") == pytest.approx(130.0)  # any run of the scheme
    assert pick_rate(df, "dial", "short", "PP-N2-v0") is None
    assert pick_rate(df.iloc[:0], "is", "short", "PP-N2-v0") is None


def test_run_rates_read_the_cpu_time_where_the_run_logged_it():
    """A run that logged ``cpu_time_s`` to its end is timed by it (what a busy machine barely moves);
    one that did not, or whose resumed part lacks it (NaN), by its wall time."""
    from is_core.sweep import run_rates

    def run(name, wall, cpu):
        return pd.DataFrame({"run": name, "scheme": "is", "recipe": "short", "env": "PP-N2-v0", "seed": [0, 1, 0, 1],
                             "step": [1000, 1000, 2000, 2000], "wall_time_s": [1.0, 1.0, wall, wall],
                             "cpu_time_s": [0.5, 0.5, cpu, cpu]})

    r = run_rates(pd.concat([run("busy", 40.0, 20.0), run("old", 40.0, float("nan"))])).set_index("run")
    assert r.loc["busy", "rate"] == pytest.approx(4000 / 20.0) and r.loc["busy", "clock"] == "cpu"
    assert r.loc["old", "rate"] == pytest.approx(4000 / 40.0) and r.loc["old", "clock"] == "wall"
    legacy = run("legacy", 40.0, 1.0).drop(columns="cpu_time_s")  # metrics written before the column existed
    assert run_rates(legacy)["clock"].tolist() == ["wall"]


def test_stored_at_longest_draws_each_scheme_from_its_longest_stored_run():
    """The reproduction page's Fig. 3 glance reads PP-N4 and CN-N3 from book/results under the
    short and short-100k profiles: each seed of a scheme comes from one run, the longest stored."""
    root = Path(__file__).resolve().parents[1] / "book" / "results"
    names = ["fig3-pp-n4", "fig3-cn-n3"]
    df, grid, base = sweep.stored_at_longest(names, ["short", "short-100k"], root)
    assert grid == 12 and base == preset("short")
    assert not df.duplicated(["env", "label", "seed", "step"]).any()  # no evaluation counted twice
    assert (df.groupby(["env", "label", "seed"])["run"].nunique() == 1).all()
    short, _, _ = sweep.stored_at_longest(names, ["short"], root)
    longer, _, _ = sweep.stored_at_longest(names, ["short-100k"], root)
    end = df.groupby(["env", "label"])["step"].max()
    assert (end == pd.concat([short, longer]).groupby(["env", "label"])["step"].max()).all()
    assert set(end[end == 100_000].index) == set(longer.groupby(["env", "label"]).groups)  # every 100k run drawn
    assert (end >= 50_000).all() and len(end) == 12
    mad = df[(df["env"] == "PP-N4-v0") & (df["label"] == "MADDPG")]
    assert mad["run"].unique().tolist() == ["PP-N4-v0__maddpg__100000steps__seeds0-1-2-3-4__short"]
    from is_core.experiments import describe_budgets

    n100 = int((end == 100_000).sum())
    parts = [f"{n} at {s:,} steps" for s, n in ((50_000, 12 - n100), (100_000, n100)) if n]  # a budget with no curve is not named
    assert describe_budgets(df, grid) == f"12 of 12 curves stored ({', '.join(parts)})"
    assert describe_budgets(df.iloc[:0], 36) == "0 of 36 curves stored"
    with pytest.raises(ValueError, match="at least one sweep profile"):
        sweep.stored_at_longest(names, [], root)


def test_the_paper_300k_profile_trains_the_paper_recipe_to_300000_steps_with_five_seeds(tmp_path):
    """Issue 14's fallback where the short recipe misses its bar (PP N=4): the `paper` preset as
    matched to the authors' update, 300,000 steps, seeds 0-4, in folders apart from the short runs'."""
    from is_core.config import PRESETS, recipe_fields, recipe_name

    jobs = sweep.jobs(["fig3-pp-n4"], "paper-300k", tmp_path)
    assert len(jobs) == 6
    for j in jobs:
        assert j.config.total_steps == 300_000 and tuple(j.config.seeds) == (0, 1, 2, 3, 4)
        assert recipe_fields(j.config) == recipe_fields(PRESETS["paper"]) and recipe_name(j.config) == ""
        assert j.run_dir.name.startswith("PP-N4-v0__") and j.run_dir.name.endswith("__300000steps__seeds0-1-2-3-4")
    short = sweep.jobs(["fig3-pp-n4"], "short-100k", tmp_path)
    assert not {j.run_dir for j in jobs} & {j.run_dir for j in short}


@pytest.mark.parametrize("experiment", ["fig3-pp-n2", "fig3-pp-n4"])
@pytest.mark.parametrize("longer_profile, shorter_profile, steps", [("short-200k", "short-100k", 200_000), ("short-300k", "short-200k", 300_000)])
def test_each_longer_short_profile_continues_the_one_before(tmp_path, experiment, longer_profile, shorter_profile, steps):
    """short-200k continues short-100k's runs (PP N=2's and N=3's curves still rise at 100,000 steps), short-300k short-200k's (PP N=4's MADDPG, not above random actions
    at 200,000 steps): the same recipe, seeds and folder names but the budget, so that the shorter finished run
    is the one the longer job continues."""
    from is_core.config import recipe_fields

    longer = sweep.jobs([experiment], longer_profile, tmp_path)
    shorter = sweep.jobs([experiment], shorter_profile, tmp_path)
    assert [j.config.total_steps for j in longer] == [steps] * 6
    for a, b in zip(longer, shorter):
        assert a.config.replace(total_steps=b.config.total_steps) == b.config and recipe_fields(a.config) == recipe_fields(b.config)
        assert a.run_dir.parent == b.run_dir.parent
        assert a.run_dir.name == b.run_dir.name.replace(f"{b.config.total_steps}steps", f"{steps}steps")


def test_longer_runs_loads_what_is_stored_at_the_longer_budget_and_names_the_rest(tmp_path):
    """The second figure of Fig. 3 and Fig. 6: the runs of the longer profile that are stored (here a
    1,000-step `ci` run beside a missing one), never training; the caption names the missing run and
    the command that trains it; no experiment named, nothing."""
    from is_core.experiments import ensure_runs
    from is_core.sweep import longer_runs

    requests, seeds, steps, base = sweep.figure_runs(["fig6-pp-n2"], "ci")
    ensure_runs([r for r in requests if r.scheme == "maddpg"], tmp_path, seeds=seeds, steps=steps, base=base)
    got = longer_runs(["fig6-pp-n2"], "ci", tmp_path)
    assert got.steps == steps == 1_000 and got.envs == ["PP-N2-v0"] and got.base.eval_episodes == base.eval_episodes
    assert set(got.df["label"]) == {"MADDPG"} and got.df.groupby("run")["step"].max().min() == 1_000
    assert "Not stored yet, so not shown: MADDPG-p on PP-N2-v0, IS on PP-N2-v0" in got.caption
    assert got.caption.endswith("Train them: `python -m is_core sweep fig6-pp-n2 --profile ci`")
    folders = [p.name for p in tmp_path.iterdir() if p.is_dir()]
    assert folders and all("__maddpg__" in f for f in folders)  # nothing else was trained
    none = longer_runs([], "ci", tmp_path)
    assert none.df.empty and none.steps == 0 and none.caption == "" and none.envs == []


def test_a_dry_run_into_a_results_root_of_its_own_is_priced_from_the_books_stored_runs(tmp_path, capsys):
    """A sweep into an empty results root has no finished run to measure; ``--rates-from`` (by default
    book/results) prices it from the stored runs, as a dry run over book/results itself would."""
    import math

    from is_core.__main__ import main

    # a job of the book's profiles that book/results does not hold yet (its scheme variant and setting are stored)
    names = ["table1", "fig4-tj-n3", "fig4-pp-n4", "fig3-pp-n4"]
    todo = next(j for j in sweep.jobs(names, "short-100k", "book/results") + sweep.jobs(names, "short-200k", "book/results")
                if sweep.job_state(j) == "missing")
    experiment, profile, match = todo.experiment, "short-100k" if "__100000steps__" in todo.name else "short-200k", todo.name
    mine = sweep.select(sweep.jobs([experiment], profile, tmp_path), [match])
    stored = sweep.select(sweep.jobs([experiment], profile, "book/results"), [match])
    assert len(mine) == len(stored) == 1 and sweep.job_state(stored[0]) == "missing"
    alone = sweep.plan(mine, tmp_path)[0]["cpu_hours"]
    priced = sweep.plan(mine, tmp_path, rates_from=["book/results"])[0]["cpu_hours"]
    there = sweep.plan(stored, "book/results")[0]["cpu_hours"]
    assert math.isnan(alone) and priced == there and 0.1 < priced < 10
    # a root named twice, or as both --results and --rates-from, counts each run once
    once = sweep.rate_pool("book/results")
    assert len(once) > 50 and once["run"].is_unique
    assert sweep.rate_pool("book/results", ["book/results", tmp_path]).equals(once)
    # the CLI's default is the book's stored runs; an explicit --rates-from replaces it
    args = ["sweep", experiment, "--profile", profile, "--results", str(tmp_path), "--match", match, "--dry-run"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"estimated CPU time: {there:.2f} h" in out and "no stored run" not in out
    assert main(args + ["--rates-from", str(tmp_path / "none")]) == 0
    assert "(+ 1 job(s) of a scheme with no stored run to measure)" in capsys.readouterr().out
    assert not any(tmp_path.iterdir())  # a dry run trains nothing


def test_a_dry_run_saves_its_plan_with_what_priced_it_and_never_overwrites_one(tmp_path, capsys):
    """``--dry-run --save-plan CSV`` writes the printed jobs and prices, headed by the command (less the option), the
    date, commit and machine and the total; load_plan reads them back; an existing plan is refused, as is the option
    without --dry-run."""
    import math

    from is_core.__main__ import main, without_option
    from is_core.runs import machine_facts

    results, saved = tmp_path / "results", tmp_path / "plans" / "pp-n3.csv"
    args = ["sweep", "fig3-pp-n3", "--profile", "short-300k", "--results", str(results), "--match", "__maddpg__", "--dry-run"]
    assert main(args + ["--save-plan", str(saved)]) == 0
    out = capsys.readouterr().out
    expected = sweep.plan(sweep.select(sweep.jobs(["fig3-pp-n3"], "short-300k", results), ["__maddpg__"]), results,
                          rates_from=["book/results"])
    df, meta = sweep.load_plan(saved)
    assert list(meta) == list(sweep.PLAN_FIELDS) and meta["command"] == "python -m is_core " + " ".join(args)
    assert meta["machine"].startswith(machine_facts()["cpu"]) and meta["date"][:2] == "20" and meta["date"].endswith("Z")
    assert df["run"].tolist() == [r["run"] for r in expected] == ["PP-N3-v0__maddpg__300000steps__seeds0-1-2-3-4__short"]
    assert df["seeds"].tolist() == ["0 1 2 3 4"] and df["state"].tolist() == ["missing"] and df["steps"].tolist() == [300_000]
    assert math.isclose(df["cpu_hours"].iloc[0], expected[0]["cpu_hours"], abs_tol=1e-4) and 0.1 < df["cpu_hours"].iloc[0] < 10
    assert meta["total_cpu_hours"] == f"{expected[0]['cpu_hours']:.2f}" and f"estimated CPU time: {meta['total_cpu_hours']} h" in out
    assert f"plan saved to {saved}" in out and not results.exists()  # a dry run trains nothing
    before = saved.read_text()
    for extra in (["--save-plan", str(saved)], [f"--save-plan={saved}"]):
        with pytest.raises(SystemExit) as exit_:
            main(args + extra)
        assert exit_.value.code == 2 and "never overwritten" in capsys.readouterr().err
    assert saved.read_text() == before
    with pytest.raises(SystemExit) as exit_:
        main(args[:-1] + ["--save-plan", str(tmp_path / "other.csv")])
    assert exit_.value.code == 2 and "give it with --dry-run" in capsys.readouterr().err and not (tmp_path / "other.csv").exists()
    assert without_option(["a", "--save-plan", "x", "b", "--save-plan=y", "--save-planner", "z"], "--save-plan") == ["a", "b", "--save-planner", "z"]
    (tmp_path / "not_a_plan.csv").write_text("run,cpu_hours\nx,1.0\n")
    with pytest.raises(ValueError, match="not a saved plan"):
        sweep.load_plan(tmp_path / "not_a_plan.csv")


def test_warmup_rates_on_a_synthetic_run_and_the_stored_ones():
    """A run whose warm-up cost nothing has a whole-run rate steps / (steps - warm-up) times its rate
    after the warm-up; the stored `short` runs come close to that bound (the warm-up is nearly free)."""
    import pandas as pd

    from is_core.runs import load_all_metrics

    steps = [2_500 * k for k in range(1, 21)]  # 50,000 steps, warm-up to 10,000 at 10x the speed after it
    cpu = [s / 1000 if s <= 10_000 else 10 + (s - 10_000) / 100 for s in steps]
    df = pd.DataFrame({"run": "r", "seed": 0, "scheme": "maddpg", "env": "PP-N2-v0", "recipe": "short", "step": steps,
                       "wall_time_s": [c * 1.5 for c in cpu], "cpu_time_s": cpu, "warmup_steps": 10_000})
    w = sweep.warmup_rates(df).iloc[0]
    assert w["clock"] == "cpu" and w["steps"] == 50_000 and w["warmup_speedup"] == pytest.approx(10.0)
    assert w["whole_over_after"] == pytest.approx((50_000 / 410) / 100)  # 410 CPU seconds in all, 100 steps/s after
    assert sweep.warmup_rates(df[df["step"] != 10_000]).empty  # the warm-up's end not logged: nothing to say
    # the run's own warm-up length is read from its config column, not assumed: a 5,000-step warm-up
    # logged at 5,000 is measured there, and an explicit length overrides the column
    short = df.assign(warmup_steps=5_000)
    assert sweep.warmup_rates(short).iloc[0]["warmup_steps"] == 5_000
    assert sweep.warmup_rates(short).iloc[0]["warmup_speedup"] == pytest.approx((5_000 / 5) / ((50_000 - 5_000) / 405))
    assert sweep.warmup_rates(short, warmup_steps=10_000).iloc[0]["warmup_speedup"] == pytest.approx(10.0)
    with pytest.raises(ValueError, match="warmup_steps"):
        sweep.warmup_rates(df.drop(columns="warmup_steps"))
    stored = load_all_metrics("book/results", complete_only=True)
    r = sweep.warmup_rates(stored[stored["recipe"] == "short"])
    for steps, bound in ((50_000, 1.25), (100_000, 100 / 90)):
        x = r.loc[r["steps"] == steps, "whole_over_after"]
        assert len(x) >= 30 and (x < bound).all() and (x > 0.96 * bound).all()
    # book/results/bench/warmup.md (benchmarks/bench_warmup.py) says what these runs give, and the
    # performance page's rounded figures are its medians
    book = Path(__file__).parents[1] / "book"
    table = (book / "results" / "bench" / "warmup.md").read_text()
    listed = dict(re.findall(r"^\| `([^`]+)` \| \w+ \| ([\d.]+) \|", table, flags=re.M))
    assert len(listed) >= 80 and set(listed) <= set(r["run"])
    mine = r[r["run"].isin(listed)]
    assert all(f"{v:.3f}" == listed[k] for k, v in zip(mine["run"], mine["whole_over_after"]))
    med = mine.groupby("steps")["whole_over_after"].median()
    text = " ".join((book / "performance.md").read_text().split())
    assert f"about {med[100_000]:.2f} for the runs of 100,000 steps and {med[50_000]:.2f} for those of 50,000" in text
    assert f"at about {1 / med[100_000]:.2f}x of its CPU time" in text and f"and {1 / med[50_000]:.2f}x where" in text
    assert f"some {round(mine['warmup_speedup'].median(), -1):.0f} times faster" in text
