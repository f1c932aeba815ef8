"""Tests of the shared training loop ``depthcast.training`` (DESIGN §8: torchrun, atomic
checkpoints, exact resume after a kill, weights_only loading, NaN handling)."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import training_toy as toy
from depthcast.config import ConfigError
from depthcast.training import (
    CHECKPOINT_NAME,
    METRICS_NAME,
    WEIGHTS_NAME,
    CheckpointError,
    NonFiniteLossError,
    capture_rng,
    fit,
    load_checkpoint,
    local_batch_size,
    restore_rng,
    save_checkpoint,
    state_dict_sha256,
)
from depthcast.io import atomic_write
from depthcast.training.checkpoint import FORMAT_VERSION

TOY = Path(__file__).with_name("training_toy.py")
SRC = Path(__file__).resolve().parents[1] / "src"
SUBPROCESS_TIMEOUT = 90


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("TOY_", "RANK", "WORLD_SIZE", "LOCAL_RANK"))}
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["OMP_NUM_THREADS"] = "1"
    env.update(extra)
    return env


def _start(args: list[str], *, torchrun: int = 0, **env: str) -> subprocess.Popen:
    launcher = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={torchrun}"] \
        if torchrun else [sys.executable]
    # own session: on a timeout the whole group (torchrun and its ranks) can be killed
    return subprocess.Popen(launcher + [str(TOY), *args], env=_env(**env), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"toy run timed out after {SUBPROCESS_TIMEOUT}s\n{err[-3000:]}")
    return proc.returncode, out, err


def _result(out: str) -> dict:
    lines = [ln for ln in out.splitlines() if ln.startswith("RESULT ")]
    assert len(lines) == 1, out  # printed by rank 0 only
    return json.loads(lines[0].removeprefix("RESULT "))


def _ok(proc: subprocess.Popen) -> dict:
    rc, out, err = _finish(proc)
    assert rc == 0, err[-3000:]
    return _result(out)


def _without_resume(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k != "resumed_from_step"}


@pytest.fixture(autouse=True)
def _in_tmp_dir(tmp_path, monkeypatch):
    # Runs (and their subprocesses) start outside the project's git repository.
    monkeypatch.chdir(tmp_path)


# ------------------------------------------------------------------------------------ unit tests


def test_local_batch_size_splits_global_batch():
    assert local_batch_size(8, 1) == 8
    assert local_batch_size(8, 2) == 4
    with pytest.raises(ConfigError, match=r"batch_size: global batch 6 is not divisible by the 4"):
        local_batch_size(6, 4)


def _toy_state(step: int) -> dict:
    model = toy.build_model(0.0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    model(torch.randn(3, toy.N_IN)).sum().backward()
    opt.step()
    return {"format": FORMAT_VERSION, "step": step, "epoch": 0, "batch_in_epoch": step, "model": model.state_dict(),
            "optimizer": opt.state_dict(), "scheduler": None, "rng": [capture_rng()], "loss": 0.5}


def test_checkpoint_roundtrip_is_atomic_and_weights_only(tmp_path):
    path = tmp_path / "ckpt" / CHECKPOINT_NAME
    state = _toy_state(3)
    save_checkpoint(path, state)
    assert sorted(p.name for p in path.parent.iterdir()) == [CHECKPOINT_NAME]  # no temporaries left
    raw = torch.load(path, weights_only=True)  # plain tensors/numbers only
    loaded = load_checkpoint(path)
    assert loaded["step"] == raw["step"] == 3
    assert state_dict_sha256(loaded["model"]) == state_dict_sha256(state["model"])
    assert torch.equal(loaded["optimizer"]["state"][0]["exp_avg"], state["optimizer"]["state"][0]["exp_avg"])

    # A writer that dies half-way leaves the previous checkpoint intact and no temporary behind.
    def broken(f):
        f.write(b"half a checkpoint")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, broken)
    assert load_checkpoint(path)["step"] == 3
    assert sorted(p.name for p in path.parent.iterdir()) == [CHECKPOINT_NAME]


def test_rng_state_roundtrip_through_weights_only_file(tmp_path):
    torch.manual_seed(1), np.random.seed(2), random.seed(3)
    np.random.randn()  # leave a cached Gaussian in NumPy's state
    path = tmp_path / "rng.pt"
    torch.save(capture_rng(), path)
    first = (torch.rand(4), np.random.randn(4), [random.random() for _ in range(4)])
    restore_rng(torch.load(path, weights_only=True))
    again = (torch.rand(4), np.random.randn(4), [random.random() for _ in range(4)])
    assert torch.equal(first[0], again[0]) and np.array_equal(first[1], again[1]) and first[2] == again[2]


class _Evil:
    pass


def test_load_checkpoint_refuses_arbitrary_objects(tmp_path):
    path = tmp_path / CHECKPOINT_NAME
    torch.save({"format": FORMAT_VERSION, "payload": _Evil()}, path)
    with pytest.raises(CheckpointError, match=CHECKPOINT_NAME):
        load_checkpoint(path)
    path.write_bytes(b"not a zip file")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(path)


# ------------------------------------------------------------------------------ in-process runs


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path):
    run = tmp_path / "nan"
    with pytest.raises(NonFiniteLossError, match=r"step 8: loss is nan.*step 5"):
        toy.main(["--run-dir", str(run), "--checkpoint-every", "5", "--nan-at-step", "8"])
    ckpt = torch.load(run / CHECKPOINT_NAME, weights_only=True)
    assert ckpt["step"] == 5  # not overwritten at the NaN step
    assert not (run / METRICS_NAME).exists() and not (run / WEIGHTS_NAME).exists()
    # ... and it holds exactly the weights of a clean 5-step run.
    clean = toy.main(["--run-dir", str(tmp_path / "clean"), "--max-steps", "5", "--checkpoint-every", "5"])
    assert state_dict_sha256(ckpt["model"]) == clean["weights_sha256"]


def test_run_touches_neither_git_nor_dvc(tmp_path):
    """dvclive alone would `dvc init` + `git add` in a git repo without .dvc; ours must not."""
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    result = toy.main(["--run-dir", "runs/toy", "--max-steps", "2", "--log-every", "1"])
    assert result["steps"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [".git", "runs"]
    status = subprocess.run(["git", "status", "--porcelain"], cwd=tmp_path, check=True, capture_output=True,
                            text=True).stdout
    assert status.splitlines() == ["?? runs/"]
    assert (tmp_path / "runs/toy/dvclive/plots/metrics/train/loss.tsv").read_text().splitlines()[0] == "step\tloss"


@pytest.mark.timeout(120)
def test_resume_is_exact_with_loader_workers(tmp_path, monkeypatch):
    """Mid-epoch stop and resume with a worker process and random augmentation in the dataset."""
    args = ["--augment", "--num-workers", "1", "--max-steps", "12", "--checkpoint-every", "5"]
    full = toy.main(["--run-dir", str(tmp_path / "full"), *args])
    monkeypatch.setenv("TOY_STOP_AT_STEP", "7")
    with pytest.raises(toy.ToyStop):
        toy.main(["--run-dir", str(tmp_path / "cut"), *args])
    monkeypatch.delenv("TOY_STOP_AT_STEP")
    resumed = toy.main(["--run-dir", str(tmp_path / "cut"), *args])
    assert resumed["resumed_from_step"] == 5
    assert _without_resume(resumed) == _without_resume(full)


# ------------------------------------------------------------------------------- subprocess runs


@pytest.mark.timeout(3 * SUBPROCESS_TIMEOUT)
def test_resume_after_sigkill_matches_uninterrupted_run(tmp_path):
    # 64 samples / batch 8 = 8 steps per epoch: the kill at 13 comes mid-epoch, after the step-10 checkpoint.
    args = ["--augment", "--max-steps", "20", "--checkpoint-every", "5", "--log-every", "2"]
    full_dir, cut_dir = tmp_path / "full", tmp_path / "cut"
    full_proc = _start(["--run-dir", str(full_dir), *args])
    killed = _start(["--run-dir", str(cut_dir), *args], TOY_KILL_AT_STEP="13")
    rc, out, _ = _finish(killed)
    assert rc == -9 and "RESULT" not in out
    assert torch.load(cut_dir / CHECKPOINT_NAME, weights_only=True)["step"] == 10
    assert not (cut_dir / METRICS_NAME).exists() and not (cut_dir / WEIGHTS_NAME).exists()

    resumed = _ok(_start(["--run-dir", str(cut_dir), *args]))  # the same command, without the kill
    full = _ok(full_proc)
    assert full["resumed_from_step"] == 0 and resumed["resumed_from_step"] == 10
    assert _without_resume(resumed) == _without_resume(full)
    assert json.loads((cut_dir / METRICS_NAME).read_text()) == json.loads((full_dir / METRICS_NAME).read_text())
    assert (cut_dir / WEIGHTS_NAME).read_bytes() == (full_dir / WEIGHTS_NAME).read_bytes()
    # Curves logged between the last checkpoint and the kill are not duplicated.
    curve = Path("dvclive/plots/metrics/train/loss.tsv")
    assert (cut_dir / curve).read_text() == (full_dir / curve).read_text()


@pytest.mark.slow
@pytest.mark.timeout(2 * SUBPROCESS_TIMEOUT)
def test_torchrun_two_processes_match_one(tmp_path):
    # No dropout/augmentation: then 2 ranks x 4 samples see the same samples per step as 1 x 8.
    args = ["--dropout", "0", "--max-steps", "12", "--checkpoint-every", "5"]
    one = _start(["--run-dir", str(tmp_path / "one"), *args])
    two = _start(["--run-dir", str(tmp_path / "two"), "--per-rank-dir", *args], torchrun=2)
    res_two, res_one = _ok(two), _ok(one)
    assert res_two["world_size"] == 2 and res_two["steps"] == 12
    # Each rank was given its own run directory: only rank 0's exists.
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == ["rank0"]
    assert sorted(p.name for p in (tmp_path / "two" / "rank0").iterdir()) == \
        sorted([METRICS_NAME, WEIGHTS_NAME, "dvclive"])
    w1, w2 = load_file(tmp_path / "one" / WEIGHTS_NAME), load_file(tmp_path / "two" / "rank0" / WEIGHTS_NAME)
    assert w1.keys() == w2.keys()
    for k in w1:
        torch.testing.assert_close(w2[k], w1[k], atol=1e-5, rtol=0)
    assert res_two["final_loss"] == pytest.approx(res_one["final_loss"], abs=1e-5)


@pytest.mark.timeout(120)
def test_curves_are_read_by_dvc_plots(tmp_path):
    """The loss curve a run logs is what `dvc plots` shows, at the loop's global steps."""
    toy.main(["--run-dir", "runs/toy", "--max-steps", "6", "--log-every", "2"])
    (tmp_path / "dvc.yaml").write_text("plots:\n  - runs/toy/dvclive/plots/metrics/train/loss.tsv:\n"
                                       "      x: step\n      y: loss\n")
    dvc = [sys.executable, "-m", "dvc"]
    subprocess.run([*dvc, "init", "--no-scm", "-q"], check=True, timeout=60)
    shown = subprocess.run([*dvc, "plots", "show", "--json"], check=True, capture_output=True, text=True, timeout=60)
    (plot,) = json.loads(shown.stdout)["data"].values()
    values = plot[0]["content"]["data"]["values"]
    assert [int(v["step"]) for v in values] == [2, 4, 6]
    assert all(float(v["loss"]) > 0 for v in values)


def test_resume_refuses_another_seed_or_batch_size(tmp_path, monkeypatch):
    run = str(tmp_path / "run")
    monkeypatch.setenv("TOY_STOP_AT_STEP", "3")
    with pytest.raises(toy.ToyStop):   # unfinished: the step-2 checkpoint is its resume state
        toy.main(["--run-dir", run, "--max-steps", "8", "--checkpoint-every", "2"])
    monkeypatch.delenv("TOY_STOP_AT_STEP")
    with pytest.raises(ConfigError, match=r"^seed: 1 differs from 0 in .*checkpoint.pt"):
        toy.main(["--run-dir", run, "--max-steps", "8", "--seed", "1"])
    with pytest.raises(ConfigError, match=r"^batch_size: 4 differs from 8"):
        toy.main(["--run-dir", run, "--max-steps", "8", "--batch-size", "4"])


def test_a_finished_run_drops_its_resume_state_and_reruns_as_a_load(tmp_path):
    """Known answer: the rerun returns the recorded metrics and holds the final weights without training;
    any other seed, batch or step count is refused naming train_metrics.json."""
    run = tmp_path / "run"
    first = toy.main(["--run-dir", str(run), "--max-steps", "4", "--checkpoint-every", "2"])
    assert sorted(p.name for p in run.iterdir()) == sorted([METRICS_NAME, WEIGHTS_NAME, "dvclive"])
    weights = (run / WEIGHTS_NAME).read_bytes()
    again = toy.main(["--run-dir", str(run), "--max-steps", "4", "--checkpoint-every", "2"])
    assert again["resumed_from_step"] == 4 and _without_resume(again) == _without_resume(first)
    assert (run / WEIGHTS_NAME).read_bytes() == weights
    for flag, value, key in (("--seed", "1", "seed"), ("--batch-size", "4", "batch_size"),
                             ("--max-steps", "8", "max_steps")):
        with pytest.raises(ConfigError, match=rf"^{key}: .* differs from .*train_metrics.json, a finished run"):
            toy.main(["--run-dir", str(run), "--max-steps", "4", flag, value])

    from depthcast.config import TrainConfig
    from depthcast.training import distributed as dd
    from depthcast.training.loop import finished_run

    model = toy.build_model(0.0)
    cfg = TrainConfig(batch_size=8, lr=1e-2, weight_decay=1e-4, max_steps=4, checkpoint_every=2, log_every=1)
    assert finished_run(dd.setup("cpu"), run, model, cfg, seed=0) is not None
    assert state_dict_sha256(model.state_dict()) == first["weights_sha256"]   # the final weights, loaded


def test_on_step_start_gets_the_steps_done_also_after_a_resume(tmp_path):
    from depthcast.config import TrainConfig

    def loss_fn(model, batch):
        x, y = batch
        return ((model(x) - y) ** 2).mean(), {}

    seen: list[int] = []

    def stop_at_three(steps_done: int) -> None:
        if steps_done == 3:
            raise toy.ToyStop("stopped")   # after the step-3 checkpoint: the second call resumes there
        seen.append(steps_done)

    cfg = TrainConfig(batch_size=8, lr=1e-2, weight_decay=0.0, max_steps=5, checkpoint_every=1, log_every=1)
    for hook in (stop_at_three, seen.append):
        torch.manual_seed(0)
        try:
            fit(toy.build_model(0.0), loss_fn, toy.ToyDataset(), cfg, tmp_path / "run", seed=0,
                runtime=toy.RUNTIME, on_step_start=hook)
        except toy.ToyStop:
            pass
    assert seen == [0, 1, 2, 3, 4]


# ------------------------------------------------------------------------------- weight EMA
def test_ema_is_the_exponential_average_of_the_steps_and_lives_in_the_checkpoint(tmp_path):
    """Known answer: with decay d the averaged weights are W_1 after step 1, then d W_ema + (1 - d) W_k."""
    from depthcast.config import TrainConfig
    from depthcast.training import RAW_WEIGHTS_NAME

    cfg = TrainConfig(batch_size=8, lr=1e-2, weight_decay=0.0, max_steps=4, checkpoint_every=2, log_every=1)
    torch.manual_seed(0)
    model = toy.build_model(0.0)
    history = []
    metrics = fit(model, lambda net, b: (torch.nn.functional.mse_loss(net(b[0]), b[1]), {}), toy.ToyDataset(), cfg,
                  tmp_path / "run", seed=0, runtime=toy.RUNTIME, ema_decay=0.5,
                  on_step_end=lambda step, loss: history.append({k: v.clone() for k, v in model.state_dict().items()}))
    expected = dict(history[0])
    for state in history[1:]:
        expected = {k: 0.5 * expected[k] + 0.5 * state[k] for k in expected}
    ema, raw = load_file(tmp_path / "run" / WEIGHTS_NAME), load_file(tmp_path / "run" / RAW_WEIGHTS_NAME)
    for k in expected:
        torch.testing.assert_close(ema[k], expected[k], rtol=1e-6, atol=1e-7)
        assert torch.equal(raw[k], history[-1][k])
    assert metrics["ema_weights_sha256"] == state_dict_sha256(ema) and metrics["weights_sha256"] == state_dict_sha256(raw)
    assert not (tmp_path / "run" / CHECKPOINT_NAME).exists()   # a finished run keeps no resume state
    with pytest.raises(ConfigError, match="ema_decay"):   # rerunning with another decay is refused
        fit(model, lambda net, b: (net(b[0]).mean(), {}), toy.ToyDataset(), cfg,
            tmp_path / "run", seed=0, runtime=toy.RUNTIME, ema_decay=0.9)


INSTANCE_TOY = Path(__file__).with_name("instance_study_toy.py")


@pytest.fixture(scope="module")
def ema_kitti(tmp_path_factory):
    from depthcast.config import SynthKittiConfig
    from depthcast.data.synth.datasets import render_kitti

    root = tmp_path_factory.mktemp("kitti_ema")
    render_kitti(SynthKittiConfig(height=64, width=96, train_drives=1, test_drives=1, frames=16, test_every=4,
                                  texture_detail=1.0, stop_drives=0), root, seed=5, workers=1)
    return root


def _instance_run(root: Path, run_dir: Path, **env: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(INSTANCE_TOY), str(root), str(run_dir)], env=_env(**env),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


@pytest.mark.timeout(8 * SUBPROCESS_TIMEOUT)
def test_instance_study_with_ema_resumes_after_sigkill_to_the_uninterrupted_weights(ema_kitti, tmp_path):
    """ch4_instance.train (A6, renderer masks, EMA 0.9; 4 steps, checkpoints at 2 and 4) killed by a real
    SIGKILL in step 4, after step 3 was trained past the step-2 checkpoint; the same command again ends
    with the uninterrupted run's EMA weights, raw weights and metrics, byte for byte."""
    from depthcast.training import RAW_WEIGHTS_NAME

    full_dir, cut_dir = tmp_path / "full", tmp_path / "cut"
    full = _instance_run(ema_kitti, full_dir)
    rc, out, err = _finish(_instance_run(ema_kitti, cut_dir, TOY_KILL_AFTER_CHECKPOINT="1"))
    assert rc == -signal.SIGKILL and "RESULT" not in out, err[-3000:]
    assert torch.load(cut_dir / CHECKPOINT_NAME, weights_only=True)["step"] == 2
    assert not (cut_dir / WEIGHTS_NAME).exists() and not (cut_dir / METRICS_NAME).exists()
    resumed = _ok(_instance_run(ema_kitti, cut_dir))
    uninterrupted = _ok(full)
    assert resumed["resumed_from_step"] == 2 and uninterrupted["resumed_from_step"] == 0
    assert _without_resume(resumed) == _without_resume(uninterrupted)
    for name in (WEIGHTS_NAME, RAW_WEIGHTS_NAME, METRICS_NAME):
        assert (cut_dir / name).read_bytes() == (full_dir / name).read_bytes(), name
    ema, raw = load_file(full_dir / WEIGHTS_NAME), load_file(full_dir / RAW_WEIGHTS_NAME)
    assert state_dict_sha256(ema) != state_dict_sha256(raw)   # the EMA is not the raw weights
    assert uninterrupted["ema_weights_sha256"] == state_dict_sha256(ema)


# ------------------------------------------------------------------------------- no measured time
def test_neither_loop_writes_measured_time_into_its_run_folder(tmp_path):
    """A run folder is a DVC output: the same run must write the same bytes, so the measured
    speed goes to the progress bar only. Known answer: the exact set of curve files of each loop."""
    from depthcast.config import TrainConfig
    from depthcast.training.adversarial import fit_alternating

    cfg = TrainConfig(batch_size=8, lr=1e-2, weight_decay=0.0, max_steps=2, checkpoint_every=2, log_every=1)
    mse = torch.nn.functional.mse_loss
    torch.manual_seed(0)
    fit(toy.build_model(0.0), lambda net, b: (mse(net(b[0]), b[1]), {"abs_err": (net(b[0]) - b[1]).abs().mean()}),
        toy.ToyDataset(), cfg, tmp_path / "one", seed=0, runtime=toy.RUNTIME)

    torch.manual_seed(0)
    modules = torch.nn.ModuleDict({"g": toy.build_model(0.0), "d": toy.build_model(0.0)})
    optimizers = {k: torch.optim.Adam(m.parameters(), lr=1e-2) for k, m in modules.items()}

    def step_fn(m, batch, update):
        x, y = batch
        update("g", mse(m["g"](x), y))
        update("d", mse(m["d"](x), y))
        return {}

    fit_alternating(modules, optimizers, step_fn, toy.ToyDataset(), cfg, tmp_path / "two", seed=0, runtime=toy.RUNTIME)

    def curves(run):
        folder = tmp_path / run / "dvclive" / "plots" / "metrics"
        return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*.tsv"))

    assert curves("one") == ["train/abs_err.tsv", "train/loss.tsv", "train/lr.tsv"]
    assert curves("two") == ["train/d_loss.tsv", "train/g_loss.tsv", "train/loss.tsv", "train/lr_d.tsv",
                             "train/lr_g.tsv"]
    for run in ("one", "two"):
        written = [p for p in (tmp_path / run).rglob("*") if p.is_file()]
        assert not [p for p in written if b"samples_per_s" in p.read_bytes()], run


def test_a_finished_run_with_unreadable_weights_is_named(tmp_path):
    run = tmp_path / "run"
    toy.main(["--run-dir", str(run), "--max-steps", "2", "--checkpoint-every", "2"])
    (run / WEIGHTS_NAME).write_bytes(b"truncated")
    with pytest.raises(CheckpointError, match=r"model.safetensors: unreadable, in a finished run"):
        toy.main(["--run-dir", str(run), "--max-steps", "2", "--checkpoint-every", "2"])
