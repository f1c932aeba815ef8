"""Resume under ``dvc repro`` (``depthcast.stage_resume``): the decision rules, then a real kill -9."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from depthcast import stage_resume
from depthcast.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
CONFIG = {"cmd": "python -m depthcast train ch4 monodepth2", "params": {"ch4.train.lr": 0.0001, "seed": 0},
          "deps": {"data/synth/kitti": {"a.png": [10, 1]}}}


def _with(config: dict, section: str, key: str, value) -> dict:
    return {**config, section: {**config[section], key: value}}


def test_the_first_difference_names_the_key_or_the_file():
    assert stage_resume.first_difference(CONFIG, CONFIG) is None
    assert stage_resume.first_difference(CONFIG, _with(CONFIG, "params", "ch4.train.lr", 0.0002)) == \
        "ch4.train.lr: 0.0002 now, 0.0001 when it started"
    assert "data/synth/kitti changed" in stage_resume.first_difference(
        CONFIG, _with(CONFIG, "deps", "data/synth/kitti", {"a.png": [10, 2]}))
    assert "<unset>" in stage_resume.first_difference(CONFIG, _with(CONFIG, "params", "ch4.train.extra", 1))
    assert "the command changed" in stage_resume.first_difference(CONFIG, {**CONFIG, "cmd": "python -m x"})


@pytest.fixture
def run(tmp_path, monkeypatch):
    """A run folder of a fake stage whose configuration the test sets."""
    run = tmp_path / "runs" / "ch4" / "m"
    current = {"config": CONFIG}
    monkeypatch.setattr(stage_resume, "configuration", lambda root, name: (current["config"], [run]))
    return tmp_path, run, current


def test_a_finished_run_is_removed_and_an_unfinished_one_of_the_same_configuration_kept(run):
    root, folder, _ = run
    stage_resume.prepare(root, "train_ch4_m")           # nothing there yet: the start is recorded
    assert (root / stage_resume.STORE / "train_ch4_m.json").is_file()
    folder.mkdir(parents=True)
    (folder / "checkpoint.pt").write_bytes(b"step 2")
    stage_resume.prepare(root, "train_ch4_m")           # killed, same configuration: kept for the trainer
    assert (folder / "checkpoint.pt").read_bytes() == b"step 2"
    (folder / stage_resume.FINISHED).write_text("{}")
    stage_resume.prepare(root, "train_ch4_m")           # finished: DVC reruns it, so it is the old output
    assert not folder.exists()


def test_an_unfinished_run_of_another_configuration_is_refused_and_left_alone(run):
    root, folder, current = run
    stage_resume.prepare(root, "train_ch4_m")
    folder.mkdir(parents=True)
    (folder / "checkpoint.pt").write_bytes(b"step 2")
    current["config"] = _with(CONFIG, "params", "ch4.train.lr", 0.0002)
    with pytest.raises(UserError, match=r"another configuration \(ch4.train.lr: 0.0002 now, 0.0001 when it started\)"):
        stage_resume.prepare(root, "train_ch4_m")
    assert (folder / "checkpoint.pt").read_bytes() == b"step 2"


def test_an_unfinished_run_this_stage_did_not_start_is_refused(run):
    root, folder, _ = run
    folder.mkdir(parents=True)
    (folder / "checkpoint.pt").write_bytes(b"someone's")
    with pytest.raises(UserError, match="did not start under dvc repro"):
        stage_resume.prepare(root, "train_ch4_m")
    assert (folder / "checkpoint.pt").read_bytes() == b"someone's"


def test_every_train_stage_persists_its_run_folder_and_nothing_else_does():
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    for name, stage in stages.items():
        body = stage.get("do", stage)
        persisted = [next(iter(o)) for o in body.get("outs", []) if isinstance(o, dict)
                     and next(iter(o.values())).get("persist")]
        if body["cmd"].startswith("python -m depthcast train "):
            assert len(persisted) == 1 and persisted[0].startswith("runs/"), name
        elif not name.startswith("prepare_"):
            assert not persisted, name


# --------------------------------------------------------------------------- kill -9 under dvc repro

STAGE = "train_ch4_monodepth2"
RUN = Path("runs/ch4/monodepth2")


def _smoke_project(dest: Path) -> dict:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from smoke_pipeline import copy_tree

    copy_tree(dest)
    env = dict(os.environ, PYTHONPATH=str(dest / "src"), PYTHONUNBUFFERED="1",
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    for cmd in (["git", "init", "-q"], [sys.executable, "-m", "depthcast", "params", "--preset", "smoke"]):
        subprocess.run(cmd, cwd=dest, env=env, check=True, capture_output=True)
    params = yaml.safe_load((dest / "params.yaml").read_text())
    params["ch4"]["train"].update(max_steps=12, checkpoint_every=2)   # a window to kill it in
    (dest / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    return env


def _repro(repo: Path, env: dict, *extra: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "dvc", "repro", *extra, STAGE], cwd=repo, env=env,
                          capture_output=True, text=True, timeout=900)
    return proc


def _weights(repo: Path) -> str:
    return hashlib.sha256((repo / RUN / "model.safetensors").read_bytes()).hexdigest()


def _kill_at_first_checkpoint(repo: Path, env: dict) -> None:
    """``dvc repro -f`` of the stage, killed (SIGKILL, its whole process group) once a checkpoint exists."""
    proc = subprocess.Popen([sys.executable, "-m", "dvc", "repro", "-f", STAGE], cwd=repo, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 600
    # first the finished run goes (stage_resume removes it), then the new run's first checkpoint comes
    for reached in (lambda: not (repo / RUN / stage_resume.FINISHED).exists(),
                 lambda: (repo / RUN / "checkpoint.pt").is_file()):
        while not reached():
            assert proc.poll() is None, "the stage ended before its first checkpoint"
            assert time.monotonic() < deadline, "no checkpoint in 10 minutes"
            time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (repo / RUN / stage_resume.FINISHED).is_file(), "killed too late: the run had finished"


@pytest.mark.slow
@pytest.mark.timeout(1800)   # hang guard: about 2 minutes here
def test_a_killed_dvc_repro_resumes_and_ends_with_the_uninterrupted_weights(tmp_path):
    repo = tmp_path / "repo"
    env = _smoke_project(repo)
    proc = _repro(repo, env)                   # prepare_kitti, then the uninterrupted training
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    uninterrupted = _weights(repo)

    _kill_at_first_checkpoint(repo, env)       # the finished run is removed, training restarts, killed
    proc = _repro(repo, env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    log = proc.stdout + proc.stderr
    assert "an unfinished run of this configuration: resuming it" in log
    step = int(log.split("resuming from ")[1].split(" at step ")[1].split()[0])
    assert 2 <= step < 12, log[-2000:]
    assert _weights(repo) == uninterrupted
    assert "up to date" in subprocess.run([sys.executable, "-m", "dvc", "status", STAGE], cwd=repo, env=env,
                                          capture_output=True, text=True).stdout

    _kill_at_first_checkpoint(repo, env)       # killed again; then the learning rate changes
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["ch4"]["train"]["lr"] *= 2
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    checkpoint = (repo / RUN / "checkpoint.pt").read_bytes()
    proc = _repro(repo, env)
    assert proc.returncode != 0
    assert "an unfinished run of another configuration (ch4.train.lr:" in proc.stdout + proc.stderr
    assert (repo / RUN / "checkpoint.pt").read_bytes() == checkpoint   # left for its owner
