"""Each stage records its own wall time when dvc repro runs it (stage_times.py)."""

import datetime as dt
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from depthcast.stage_times import group_of, record, training_times


@pytest.mark.parametrize("stage, group", [
    ("prepare_kitti", "data"), ("train_ch4_instance@A5", "ch4"), ("ch3_adapter_cyclegan", "ch3"),
    ("evaluate_ch5@ours_1s", "ch5"), ("notebook_ch6", "ch6"), ("reference_copy_last_scan", "ch5"),
    ("reference_train_mean", "ch4"), ("claims", "reports"), ("index", "reports"),
])
def test_stages_are_grouped_by_chapter(stage, group):
    assert group_of(stage) == group


def test_record_merges_and_keeps_other_stages(tmp_path):
    t0 = dt.datetime(2026, 1, 2, 3, 4, tzinfo=dt.timezone.utc)
    record("train_ch4_instance@A1", 90, tmp_path, now=t0)
    path = record("train_ch4_segmenter", 30, tmp_path, now=t0)
    record("train_ch4_instance@A1", 150, tmp_path, now=t0)   # a rerun replaces its own entry only
    entry = json.loads(path.read_text())
    assert path.name == "stage_times_ch4.json"
    assert entry["stages"] == {"train_ch4_instance@A1": {"minutes": 2.5, "date": "2026-01-02 03:04"},
                               "train_ch4_segmenter": {"minutes": 0.5, "date": "2026-01-02 03:04"}}
    assert entry["total_minutes"] == 3.0 and entry["machine"]["cpu_count"] == os.cpu_count()


def test_training_times_join_each_run_folder_with_its_stage_record(tmp_path):
    t0 = dt.datetime(2026, 1, 2, 3, 4, tzinfo=dt.timezone.utc)
    record("train_ch6@e2", 120, tmp_path / "bench", now=t0)
    record("train_ch6_single_frame", 30, tmp_path / "bench", now=t0)
    record("train_ch6_pose@ours", 60, tmp_path / "bench", now=t0)
    for name, steps in (("e2", 60), ("single_frame", 35), ("by_hand", 10), ("pose_ours", 20)):
        (tmp_path / "runs/ch6" / name).mkdir(parents=True)
        (tmp_path / "runs/ch6" / name / "train_metrics.json").write_text(json.dumps({"steps": steps}))
    times = training_times("ch6", tmp_path / "runs", tmp_path / "bench")
    assert times == {"by_hand": {"steps": 10},   # trained outside dvc repro: steps only, no time
                     "e2": {"steps": 60, "minutes": 2.0, "date": "2026-01-02 03:04"},
                     "single_frame": {"steps": 35, "minutes": 0.5, "date": "2026-01-02 03:04"},
                     "pose_ours": {"steps": 20, "minutes": 1.0, "date": "2026-01-02 03:04"}}
    assert training_times("ch5", tmp_path / "runs", tmp_path / "bench") == {}


@pytest.mark.timeout(120)
def test_a_command_run_by_dvc_records_its_time_and_a_failed_one_does_not(tmp_path):
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "DVC_STAGE": "notebook_ch6", "DVC_ROOT": str(tmp_path)}
    done = subprocess.run([sys.executable, "-m", "depthcast", "validate", "--params", str(root / "params.yaml")],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    entry = json.loads((tmp_path / "results/bench/stage_times_ch6.json").read_text())
    assert list(entry["stages"]) == ["notebook_ch6"] and entry["stages"]["notebook_ch6"]["minutes"] >= 0
    env["DVC_STAGE"] = "claims"
    failed = subprocess.run([sys.executable, "-m", "depthcast", "validate", "--params", str(tmp_path / "none.yaml")],
                            cwd=tmp_path, env=env, capture_output=True, text=True)
    assert failed.returncode != 0
    assert not (tmp_path / "results/bench/stage_times_reports.json").exists()
    outside = {k: v for k, v in env.items() if k not in ("DVC_STAGE", "DVC_ROOT")}   # not under dvc: nothing
    subprocess.run([sys.executable, "-m", "depthcast", "validate", "--params", str(root / "params.yaml")],
                   cwd=tmp_path, env=outside, check=True, capture_output=True)
    assert sorted(p.name for p in (tmp_path / "results/bench").iterdir()) == ["stage_times_ch6.json"]


def test_no_stage_depends_on_the_records_stages_write():
    """Every stage rewrites its group's record, so a stage depending on one (or on results/bench
    as a whole) would be stale after each `dvc repro`."""
    import yaml

    stages = yaml.safe_load((Path(__file__).resolve().parents[1] / "dvc.yaml").read_text())["stages"]
    offending = [(name, dep) for name, stage in stages.items()
                 for dep in (stage.get("do", stage).get("deps") or [])
                 if isinstance(dep, str) and (dep.rstrip("/") in ("results", "results/bench")
                                              or dep.startswith("results/bench/stage_times"))]
    assert stages and offending == []
