"""The opt-in stage server (``depthcast.stage_server``): a command run through it behaves as the
command run on its own — same output streams, same exit code, same files — and a killed client
takes its stage down with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from depthcast.config import preset
from depthcast.stage_server import ENV

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from smoke_pipeline import stage_server  # noqa: E402  (the helper the end-to-end test uses)

pytestmark = pytest.mark.timeout(300)   # hang guard: about 15 s in all here


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A project folder with the smoke params, and a server for it; (folder, plain env, served env)."""
    repo = tmp_path_factory.mktemp("served")
    (repo / "params.yaml").write_text(yaml.safe_dump(preset("smoke").model_dump()))
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    with stage_server(repo, env) as served_env:
        yield repo, env, served_env


def _run(argv, cwd, env):
    return subprocess.run([sys.executable, "-m", "depthcast", *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


def test_output_and_exit_codes_are_the_commands_own(served, tmp_path):
    repo, env, served_env = served
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: not a number\n")
    for argv in (["validate"], ["validate", "--params", str(bad)], ["no-such-command"]):
        plain, through = _run(argv, repo, env), _run(argv, repo, served_env)
        assert (through.returncode, through.stdout, through.stderr) == (plain.returncode, plain.stdout, plain.stderr)
    assert _run(["validate"], repo, served_env).stdout.strip() == "params.yaml: valid (preset smoke)"
    assert _run(["validate", "--params", str(bad)], repo, served_env).returncode == 2


def test_the_child_runs_in_the_clients_folder_and_environment(served, tmp_path):
    repo, env, served_env = served
    (tmp_path / "params.yaml").write_text((repo / "params.yaml").read_text())
    proc = _run(["params", "--preset", "smoke", "-o", "written.yaml"], tmp_path, dict(served_env, TZ="UTC"))
    assert proc.returncode == 0, proc.stderr
    assert yaml.safe_load((tmp_path / "written.yaml").read_text())["preset"] == "smoke"
    assert not (repo / "written.yaml").exists()


def test_another_source_tree_is_refused_and_the_client_runs_it_itself(served, tmp_path):
    repo, env, served_env = served
    other = dict(served_env, PYTHONPATH=f"{ROOT / 'src'}{os.pathsep}{tmp_path}")   # not the server's path
    proc = _run(["validate"], repo, other)
    assert proc.returncode == 0 and "valid" in proc.stdout


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def test_a_killed_client_takes_its_stage_down(served, tmp_path):
    """kill -9 of the client (as of a `dvc repro` killed with its process group) kills the forked stage."""
    repo, env, served_env = served
    params = preset("smoke").model_dump()
    params["synth"]["kitti"].update(train_drives=8, frames=64)   # a render that takes far longer than the kill
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    client = subprocess.Popen([sys.executable, "-m", "depthcast", "prepare", "kitti"], cwd=tmp_path, env=served_env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    (server,) = map(int, subprocess.run(["pgrep", "-f", f"stage-server {served_env[ENV]}"], capture_output=True,
                                        text=True).stdout.split())
    deadline = time.monotonic() + 60
    while not _children(server):
        assert time.monotonic() < deadline and client.poll() is None, "the stage never started in the server"
        time.sleep(0.05)
    (child,) = _children(server)
    time.sleep(1.0)
    client.send_signal(signal.SIGKILL)
    client.wait()
    deadline = time.monotonic() + 30
    while _children(server):
        assert time.monotonic() < deadline, "the stage outlived its killed client"
        time.sleep(0.05)
    with pytest.raises(ProcessLookupError):
        os.kill(child, 0)
    assert not (tmp_path / "data/synth/kitti/MANIFEST.json").exists()
    assert _run(["validate"], repo, served_env).returncode == 0   # and the server still serves
