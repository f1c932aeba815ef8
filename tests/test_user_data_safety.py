"""Under ``dvc repro`` itself, a prepare stage never deletes a user's files.

DVC removes a stage's outputs before its command runs, unless they ``persist``; the prepare
stages' outputs do, so that ``data/prepare.py`` can refuse before anything is removed. These run
the real ``dvc repro prepare_<dataset>`` in a fresh copy of the project (the refusal comes before
any rendering, so each takes seconds).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from smoke_pipeline import copy_tree  # noqa: E402  (the files a fresh clone has)

DATASETS = ("kitti", "kitti_odometry", "cityscapes", "nyu_v2", "cifar10", "robotcar")
pytestmark = pytest.mark.timeout(600)  # hang guard: about 15 s each here


@pytest.fixture
def project(tmp_path):
    copy_tree(tmp_path)
    # the stage commands' `python` must be this interpreter (a clean clone's .venv), as in smoke_copy
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "src"),
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    for cmd in (["git", "init", "-q"], [sys.executable, "-m", "depthcast", "params", "--preset", "smoke"]):
        subprocess.run(cmd, cwd=tmp_path, env=env, check=True, capture_output=True)
    return tmp_path, env


def _users_files(folder: Path) -> dict[str, str]:
    folder.mkdir(parents=True)
    (folder / "2011_09_26").mkdir()
    (folder / "2011_09_26" / "calib_cam_to_cam.txt").write_text("a user's calibration\n")
    (folder / "notes.txt").write_text("a user's notes\n")
    return _digests(folder)


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _repro(repo: Path, env: dict, stage: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dvc", "repro", stage], cwd=repo, env=env, capture_output=True,
                          text=True, timeout=300)


def test_every_prepare_stage_output_persists():
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    for name in DATASETS:
        outs = stages[f"prepare_{name}"]["outs"]
        assert outs == [{f"data/synth/{name}": {"persist": True}}], name


def test_dvc_repro_keeps_a_real_dataset_placed_inside_the_stage_folder(project):
    repo, env = project
    before = _users_files(repo / "data/synth/kitti/mykitti")
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["data"]["kitti_root"] = "data/synth/kitti/mykitti"
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    proc = _repro(repo, env, "prepare_kitti")
    assert proc.returncode != 0
    assert "data.kitti_root: data/synth/kitti/mykitti is inside data/synth/kitti" in proc.stderr + proc.stdout
    assert _digests(repo / "data/synth/kitti/mykitti") == before


def test_dvc_repro_keeps_someone_elses_files_where_the_synthetic_world_would_be_rendered(project):
    repo, env = project
    before = _users_files(repo / "data/synth/cifar10")
    proc = _repro(repo, env, "prepare_cifar10")
    assert proc.returncode != 0
    assert "data/synth/cifar10 holds files but no MANIFEST.json" in proc.stderr + proc.stdout
    assert _digests(repo / "data/synth/cifar10") == before
