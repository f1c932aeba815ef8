"""End to end: the tracked tree, the smoke preset, `dvc repro` from nothing, every output there."""

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from smoke_pipeline import smoke_copy, stage_server  # noqa: E402  (the same copy the smoke timing benchmark makes)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]


def _run(cmd, cwd, env, timeout=480):
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def _declared_outputs(dvc_yaml: Path) -> list[str]:
    """Every stage's outs, metrics and plots as DVC resolves them (foreach and matrix stages
    expanded with the copy's params)."""
    from dvc.repo import Repo

    with Repo(str(dvc_yaml.parent)) as repo:
        return sorted({str(o.def_path) for stage in repo.index.stages for o in stage.outs})


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def smoke_repo(tmp_path_factory):
    """A copy of the project's files (tracked or not ignored), without any result, on the smoke preset.

    The committed benchmark JSONs (results/bench/) are kept: they are inputs the notebooks render,
    measured outside the pipeline."""
    repo = tmp_path_factory.mktemp("repo")
    dvc = [sys.executable, "-m", "dvc"]
    # the stages run through one stage server (torch imported once, not ~100 times); the fresh-copy
    # test below trains without it and compares the bytes
    with stage_server(repo, smoke_copy(repo)) as env:
        # hang guard: the smoke `dvc repro` of 103 stages took 13 minutes here through the server
        _run([*dvc, "repro"], repo, env, timeout=3600)
        yield repo, env, dvc
    # ~7 GB (run folders and their DVC cache copies): removed even when a test failed, so that failed
    # runs kept by pytest cannot fill the disk (`benchmarks/smoke_pipeline.py --keep` keeps a copy to look at)
    shutil.rmtree(repo, ignore_errors=True)


def test_every_declared_output_exists_and_status_is_clean(smoke_repo):
    repo, env, dvc = smoke_repo
    outs = _declared_outputs(repo / "dvc.yaml")
    assert outs
    for out in outs:
        path = repo / out
        assert path.exists(), out
        if path.is_dir():
            assert any(path.iterdir()), f"{out} is empty"
    assert list((repo / "src/depthcast/report").glob("__pycache__/*.pyc")), "byte-code was not written"
    assert "up to date" in _run([*dvc, "status"], repo, env)
    assert (repo / "results/background/tables/tab_depth_metrics.md").read_text().count("thesis (reported)") == 7
    for name in ("kitti", "kitti_odometry", "cityscapes", "nyu_v2", "cifar10", "robotcar"):  # rendered
        manifest = (repo / "data/synth" / name / "MANIFEST.json").read_text()
        assert '"source": "synthetic"' in manifest, name
    for nb in ("background/background.ipynb", "claims/claims.ipynb", "data/data.ipynb",
               "ch4/ch4.ipynb"):  # figures show inline
        assert '"image/png"' in (repo / "results" / nb).read_text(), nb
    # the depth evaluation's metrics file (every model's has these keys; train_mean is the first)
    metrics = json.loads((repo / "results/ch4/metrics/train_mean.json").read_text())
    assert set(metrics) == {"all", "static", "dynamic", "per_category_mean", "static_class", "dynamic_class",
                            "per_category_mean_class", "ranges", "static_share", "static_class_share", "_meta"}
    assert metrics["static"] is not None and 0 < metrics["static_share"] < 1  # the synthetic drives have synth_gt
    # parked cars count as dynamic under the thesis's definition only
    assert 0 < metrics["static_class_share"] < metrics["static_share"]
    assert sum(r["share"] for r in metrics["ranges"].values()) == pytest.approx(1.0)
    # chapter 3 adapter: every system on both night test sets under both label sources, the table
    # (2 test sets x 2 label sources) beside the thesis row, C3.7 measured
    ch3 = json.loads((repo / "results/ch3/metrics/adapter.json").read_text())
    for test_set in ("night", "generated_night"):
        assert set(ch3[test_set]) == {"no_adapter", "two_phase", "end_to_end"}
        assert all(set(v) == {"exact", "m_day"} for v in ch3[test_set].values())
    table = (repo / "results/ch3_adapter/tables/tab_results_adaptation.md").read_text()
    assert table.count("thesis (reported)") == 1 and table.count("measured here") == 4
    assert '"image/png"' in (repo / "results/ch3_adapter/ch3_adapter.ipynb").read_text()
    assert json.loads((repo / "results/claims.json").read_text())["C3.7"]["verdict"] != "not measured yet"
    # chapter 3 a contrario cGAN: the conditionality test of both models, tables beside the thesis, C3.1-C3.6 measured
    cond = json.loads((repo / "results/ch3/metrics/conditionality.json").read_text())
    assert set(cond["models"]) == {"baseline", "strategy1"}
    for model in cond["models"].values():
        assert 0 <= model["lengths"][-1]["optimal"]["share_real_acontrario_rejected"] <= 1
    for tab, thesis_rows in (("tab_Depth_stat", 2), ("tab_high_resolution", 6), ("tab_biggan_table", 2),
                             ("tab_seg_table", 2)):
        md = (repo / "results/ch3/tables" / f"{tab}.md").read_text()
        assert md.count("thesis (reported)") == thesis_rows and "measured here" in md, tab
    assert '"image/png"' in (repo / "results/ch3/ch3.ipynb").read_text()
    ledger = json.loads((repo / "results/claims.json").read_text())
    assert all(ledger[f"C3.{i}"]["verdict"] != "not measured yet" for i in range(1, 7))
    # the trained baseline went through the same evaluation, and its table names both sources
    baseline = json.loads((repo / "results/ch4/metrics/monodepth2.json").read_text())
    assert baseline["_meta"]["family"] == "monodepth2" and baseline["all"]["abs_rel"] > 0
    table = (repo / "results/ch4/tables/tab_results.md").read_text()
    assert "measured here" in table and "thesis (reported)" in table
    # chapter 4's instance-aware study: every model through the same evaluation, the object
    # motions scored against the renderer's, the segmenter's mask quality, C4.1-C4.5 measured
    for name in ("ours", "insta_dm", "manydepth", *(f"A{i}" for i in range(1, 8))):
        result = json.loads((repo / f"results/ch4/metrics/{name}.json").read_text())
        assert result["_meta"]["family"] in (name, "ours") and result["all"]["abs_rel"] > 0, name
    assert json.loads((repo / "results/ch4/metrics/manydepth.json").read_text())["_meta"]["input_offsets"] == [-1, 0]
    poses = json.loads((repo / "results/ch4/object_poses/ours.json").read_text())
    assert poses["n_images"] > 0 and poses["n_pairs"] > 0
    assert set(json.loads((repo / "results/ch4/segmenter/mask_quality.json").read_text())["per_class"]) == {
        "car", "pedestrian", "cyclist"}
    assert all(ledger[f"C4.{i}"]["verdict"] != "not measured yet" for i in range(1, 6))
    # chapter 5: every variant and reference scored against the GT of t+n, tab:pose's ATE, C5.1-C5.5 measured
    for name, offset in (("ours_500ms", 5), ("ours_1s", 10), ("forecast_monodepth2_500ms", 5), ("ablation_a", 5),
                         ("copy_last_1s", 10), ("train_mean_500ms", 5), ("depth_t_500ms", 5)):
        result = json.loads((repo / f"results/ch5/metrics/{name}.json").read_text())
        assert result["_meta"]["target_offset"] == offset and result["all"]["abs_rel"] > 0, name
    assert json.loads((repo / "results/ch5/metrics/ours_500ms.json").read_text())["_meta"]["input_offsets"] == [
        -3, -2, -1, 0]
    for name in ("ours", "monodepth2", "mean_odometry"):
        pose = json.loads((repo / f"results/ch5/pose/{name}.json").read_text())
        assert set(pose["sequences"]) == {"09", "10"} and all(s["n_snippets"] > 0 for s in pose["sequences"].values())
    table = (repo / "results/ch5/tables/tab_depth-accuracy.md").read_text()
    assert "measured here" in table and "thesis (reported)" in table
    assert '"image/png"' in (repo / "results/ch5/ch5.ipynb").read_text()
    assert all(ledger[f"C5.{i}"]["verdict"] != "not measured yet" for i in range(1, 6))
    # chapter 6: every variant's scored states against the GT of t+n, the stereo variant metric, E2's
    # spread, the tables beside the thesis, the generalisation study on every shifted set, C6.1-C6.5 measured
    for variant, targets in (("ours", (0, 1, 3, 5)), ("e1_unshared", (5,)), ("e2_vae", (5,)), ("e3_stereo", (0, 5)),
                             ("inference_only", (0,))):
        for n in targets:
            result = json.loads((repo / f"results/ch6/metrics/{variant}/t{n}.json").read_text())
            assert result["_meta"].get("target_offset", 0) == n and result["all"]["abs_rel"] > 0, (variant, n)
            assert result["_meta"]["protocol"]["median_scaling"] == (variant != "e3_stereo"), (variant, n)
    for n in (1, 3, 5):   # the horizon diagnosis: ours's D(t) against each later GT
        reused = json.loads((repo / f"results/ch6/metrics/ours/t0_as_t{n}.json").read_text())
        assert reused["_meta"]["target_offset"] == n and reused["_meta"]["input_offsets"] == [-3, -2, -1, 0]
    horizon = json.loads((repo / "results/ch6/metrics/ours/horizon.json").read_text())
    assert set(horizon["relative_change_from_t"]) == {"1", "3", "5"} and horizon["images"] > 0
    stereo = json.loads((repo / "runs/ch6/e3_stereo/model.json").read_text())["stereo_scale"]   # searched, no GT
    assert stereo["factor"] in stereo["candidates"] and len(stereo["photometric"]) == len(stereo["candidates"])
    assert json.loads((repo / "results/ch6/metrics/e2_vae/vae_spread.json").read_text())["samples"] >= 2
    assert "D(t) reused" in (repo / "results/ch6/tables/tab_ch6_horizon.md").read_text()
    for tab in ("tab_results-1", "tab_stdepth_staticVSdynamic"):
        md = (repo / "results/ch6/tables" / f"{tab}.md").read_text()
        assert "measured here" in md and "thesis (reported)" in md, tab
    sets = {"kitti", "kitti_f1", "cityscapes", "robotcar_overcast", "robotcar_rain", "robotcar_snow"}
    for model in ("inference_only", "single_frame", "manydepth", "constant"):
        result = json.loads((repo / f"results/ch6/metrics/generalisation/{model}.json").read_text())
        assert set(result["sets"]) == sets and all(v["all"]["abs_rel"] > 0 for v in result["sets"].values()), model
        assert {p.stem for p in (repo / f"results/ch6/per_image/generalisation/{model}").glob("*.csv")} == sets
    assert json.loads((repo / "results/ch6/metrics/generalisation/single_frame.json").read_text())["_meta"][
        "input_offsets"] == [0]
    started = json.loads((repo / "runs/ch6/ours/model.json").read_text())["warm_start"]   # from the single-frame model
    assert started["from"] == "runs/ch6/single_frame/model.safetensors" and started["loaded"] > started["kept"] > 0
    notebook = (repo / "results/ch6/ch6.ipynb").read_text()
    assert '"image/png"' in notebook and "fig:generalization_study" in notebook
    assert (repo / "results/ch6/figures/fig_generalization_study.png").is_file()
    assert all(ledger[f"C6.{i}"]["verdict"] != "not measured yet" for i in range(1, 6))
    # the start page: every claim linked, every notebook rendered, no dead link
    from depthcast.index_page import broken_links

    index = (repo / "results/index.html").read_text(encoding="utf-8")
    assert index.count("<tr><td>C") == len(ledger) and "Not rendered yet" not in index and "not rendered yet" not in index
    assert broken_links(repo / "results/index.html") == []


def test_notebook_reruns_give_identical_files(smoke_repo):
    repo, env, dvc = smoke_repo
    files = [repo / "results/background/background.ipynb", repo / "results/background/background.html",
             repo / "results/background/figures/fig_depth_metrics_example.png"]
    before = [_digest(f) for f in files]
    _run([*dvc, "repro", "--force", "--single-item", "notebook_background"], repo, env)
    assert [_digest(f) for f in files] == before
    ipynb = files[0].read_text()
    assert "start_time" not in ipynb and "end_time" not in ipynb


def test_a_fresh_copy_trains_the_same_weights(smoke_repo, tmp_path):
    """A second fresh copy, from nothing, renders the same KITTI world and trains the baseline to the
    same bytes, every file of the run folder included: measured speed is kept out of run folders, so
    the folder's hash in dvc.lock is reproducible (issue 19 item 3). This copy runs its stages as
    plain processes, the first one through the stage server: so this also shows that the server
    changes no byte."""
    repo, _, dvc = smoke_repo
    fresh = tmp_path / "fresh"
    env = smoke_copy(fresh, needs_gb=2)   # one dataset and one run folder (~1 GB with its cache copy)
    _run([*dvc, "repro", "train_ch4_monodepth2"], fresh, env, timeout=900)
    for folder in ("data/synth/kitti", "runs/ch4/monodepth2"):
        ours, theirs = repo / folder, fresh / folder
        names = sorted(str(p.relative_to(ours)) for p in ours.rglob("*") if p.is_file())
        assert names == sorted(str(p.relative_to(theirs)) for p in theirs.rglob("*") if p.is_file()), folder
        differ = {n for n in names if _digest(ours / n) != _digest(theirs / n)}
        assert not differ, (folder, sorted(differ))
    # so both copies' dvc.lock record the same hashes for the stage's outputs
    locked = [{o["path"]: o["md5"] for o in yaml.safe_load((r / "dvc.lock").read_text())["stages"]
               ["train_ch4_monodepth2"]["outs"]} for r in (repo, fresh)]
    assert locked[0] == locked[1]
