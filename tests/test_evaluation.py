"""The depth-evaluation entry point against an independent implementation of the KITTI/Eigen
protocol, oracles with known answers, hand-computed subsets, the train-set-mean reference, and
the failure modes (no synth_gt, unknown family, stale reference)."""

from __future__ import annotations

import json
import shutil
import zlib
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from depthcast import cli
from depthcast.config import dump_params, preset, validate
from depthcast.data.formats import kitti_raw, synth_gt
from depthcast.evaluation import depth as ev
from depthcast.evaluation import references
from depthcast.metrics.depth import EvalProtocol
from depthcast.models import registry

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
TOP_KEYS = {"all", "static", "dynamic", "per_category_mean", "static_class", "dynamic_class", "per_category_mean_class",
            "ranges", "static_share", "static_class_share", "_meta"}


# ----------------------------------------------------------------------------------- fixtures

# smoke_root: the smoke preset's synthetic KITTI (tests/conftest.py)

def _params(root: Path, **eval_overrides):
    raw = preset("smoke").model_dump()
    raw["data"]["kitti_root"] = str(root)
    raw["eval"].update(eval_overrides)
    return validate(raw)


def _write_params(tmp_path: Path, params) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(dump_params(params))
    return path


def _test_entries(root: Path) -> list[tuple[str, int, int]]:
    """(folder, frame, cam) of the test split, read without the production code."""
    out = []
    for line in (root / "splits/eigen/test_files.txt").read_text().splitlines():
        folder, frame, side = line.split()
        out.append((folder, int(frame), {"l": 2, "r": 3}[side]))
    return out


def _lidar(root: Path, folder: str, frame: int, cam: int = 2) -> np.ndarray:
    return kitti_raw.KittiRawDrive.from_folder(root, folder).lidar_depth(frame, cam).astype(np.float64)


def _dynamic(root: Path, folder: str, frame: int) -> np.ndarray:
    return synth_gt.read_dynamic(root / folder, frame)


def _movable(root: Path, folder: str, frame: int) -> np.ndarray:
    """Every instance of a movable class, from the instance PNG itself (labelId * 1000 + track)."""
    ids = cv2.imread(str(root / folder / "synth_gt/instance/image_02" / f"{frame:010d}.png"), cv2.IMREAD_UNCHANGED)
    return ids.astype(np.int64) >= 1000


# --------------------------------------------------- test families (registered with monkeypatch)

def _settings(run_dir: Path) -> dict:
    return json.loads((run_dir / "family.json").read_text())


def _item_seed(folder: str, frame: int) -> int:
    return zlib.crc32(f"{folder}/{frame}".encode())


def random_map(folder: str, frame: int, h: int, w: int) -> np.ndarray:
    """Log-uniform depths in [0.5, 150] m: after median scaling some exceed 80 m (clamped)."""
    rng = np.random.default_rng(_item_seed(folder, frame))
    return np.exp(rng.uniform(np.log(0.5), np.log(150.0), (h, w))).astype(np.float32)


def load_random(run_dir: Path, params) -> registry.DepthModel:
    """Random maps at half the GT resolution (the evaluation upsamples their disparity)."""
    s = _settings(run_dir)

    def predict(frames, *, entries):
        _, _, _, h, w = frames.shape
        maps = [random_map(e.folder, e.frame, h // 2, w // 2) for e in entries]
        return torch.from_numpy(np.stack(maps))[:, None]

    return registry.DepthModel("test_random", predict, (0,), s["median_scaling"])


def load_oracle(run_dir: Path, params) -> registry.DepthModel:
    """GT x factor at GT resolution (positive filler where the GT has no point)."""
    s = _settings(run_dir)
    root = params.data.root("kitti")

    def predict(frames, *, entries):
        gts = [_lidar(root, e.folder, e.frame, e.cam) for e in entries]
        maps = [np.where(g > 0, g * s["factor"], 1.0) for g in gts]
        return torch.from_numpy(np.stack(maps).astype(np.float32))[:, None]

    return registry.DepthModel("test_oracle", predict, (0,), s["median_scaling"])


def load_bad_shape(run_dir: Path, params) -> registry.DepthModel:
    return registry.DepthModel("test_bad", lambda frames: torch.ones(frames.shape[0], 5, 5), (0,), True)


@pytest.fixture
def families(monkeypatch):
    for name, fn in (("test_random", "load_random"), ("test_oracle", "load_oracle"), ("test_bad", "load_bad_shape")):
        monkeypatch.setitem(registry.FAMILIES, name, f"{__name__}:{fn}")


def _run_dir(tmp_path: Path, **settings) -> Path:
    d = tmp_path / "run"
    d.mkdir(exist_ok=True)
    (d / "family.json").write_text(json.dumps(settings))
    return d


def _evaluate(family, run_dir, params, results, name="m"):
    model = registry.load_depth_model(family, run_dir, params)
    return ev.evaluate(model, params, chapter="ch4", name=name, results=results, progress=False)


# ------------------------------------------------ (a) an independent KITTI/Eigen implementation

GARG = (0.40810811, 0.99189189, 0.03594771, 0.96405229)  # Garg et al. crop, fractions of H and W


def np_bilinear(x: np.ndarray, H: int, W: int) -> np.ndarray:
    """Half-pixel bilinear resize with edge clamping (OpenCV INTER_LINEAR / align_corners=False)."""
    def axis(n_out, n_in):
        src = np.maximum((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0.0)
        i0 = np.minimum(np.floor(src).astype(int), n_in - 1)
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, src - i0
    r0, r1, wr = axis(H, x.shape[0])
    c0, c1, wc = axis(W, x.shape[1])
    top = x[r0][:, c0] * (1 - wc) + x[r0][:, c1] * wc
    bottom = x[r1][:, c0] * (1 - wc) + x[r1][:, c1] * wc
    return top * (1 - wr[:, None]) + bottom * wr[:, None]


def eigen_metrics(g: np.ndarray, p: np.ndarray) -> dict[str, float]:
    ratio = np.maximum(g / p, p / g)
    return {"abs_rel": np.mean(np.abs(g - p) / g), "sq_rel": np.mean((g - p) ** 2 / g),
            "rmse": np.sqrt(np.mean((g - p) ** 2)), "rmse_log": np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2)),
            "a1": np.mean(ratio < 1.25), "a2": np.mean(ratio < 1.25 ** 2), "a3": np.mean(ratio < 1.25 ** 3)}


def valid_mask(gt: np.ndarray, min_d=1e-3, max_d=80.0) -> np.ndarray:
    """GT inside the valid range and the Garg crop (rows/cols truncated to integers)."""
    H, W = gt.shape
    crop = np.zeros_like(gt, dtype=bool)
    crop[int(GARG[0] * H):int(GARG[1] * H), int(GARG[2] * W):int(GARG[3] * W)] = True
    return (gt > min_d) & (gt < max_d) & crop


def _valid_gt(gt: np.ndarray) -> np.ndarray:
    return gt[valid_mask(gt)]


def eigen_image(gt, pred, dynamic, movable, median_scaling, min_d=1e-3, max_d=80.0):
    """{subset: (metrics or None, n points)}, scale — written from the protocol's definition."""
    valid = valid_mask(gt, min_d, max_d)
    g, p = gt[valid], pred[valid].astype(np.float64)
    scale = np.median(g) / np.median(p) if median_scaling else 1.0
    p = np.clip(p * scale, min_d, max_d)
    d, c = dynamic[valid], movable[valid]
    subsets = {"all": np.ones_like(g, bool), "static": ~d, "dynamic": d, "static_class": ~c, "dynamic_class": c,
               "0-10m": g < 10, "10-30m": (g >= 10) & (g < 30), "30-80m": (g >= 30) & (g <= 80)}
    return {k: (eigen_metrics(g[m], p[m]) if m.any() else None, int(m.sum())) for k, m in subsets.items()}, scale


@pytest.mark.parametrize("median_scaling", [True, False])
def test_pipeline_agrees_with_an_independent_eigen_protocol(smoke_root, tmp_path, families, median_scaling):
    params = _params(smoke_root)
    got = _evaluate("test_random", _run_dir(tmp_path, median_scaling=median_scaling), params, tmp_path / "results")
    per_image = pd.read_csv(tmp_path / "results/ch4/per_image/m.csv")

    rows, scales = {}, {}
    for folder, frame, cam in _test_entries(smoke_root):
        gt = _lidar(smoke_root, folder, frame, cam)
        low = random_map(folder, frame, params.data.height // 2, params.data.width // 2).astype(np.float64)
        pred = 1.0 / np_bilinear(1.0 / low, *gt.shape)
        rows[(folder, frame)], scales[(folder, frame)] = eigen_image(
            gt, pred, _dynamic(smoke_root, folder, frame), _movable(smoke_root, folder, frame), median_scaling)
    # per image
    assert len(per_image.query("subset == 'all'")) == len(rows) == got["_meta"]["n_images"]
    for r in per_image.itertuples():
        want, n = rows[(r.sequence, r.frame)][r.subset]
        assert r.n_points == n and r.scale == pytest.approx(scales[(r.sequence, r.frame)], rel=1e-9)
        for m in METRICS:
            assert getattr(r, m) == pytest.approx(want[m], rel=1e-7, abs=1e-9), (r.item, r.subset, m)
    # aggregates: mean over the images that have the subset; shares pooled over points
    def mean_over(subset):
        present = [v[subset][0] for v in rows.values() if v[subset][0] is not None]
        return {m: np.mean([x[m] for x in present]) for m in METRICS}
    total = sum(v["all"][1] for v in rows.values())
    for subset in ("all", "static", "dynamic", "static_class", "dynamic_class"):
        assert got[subset] == pytest.approx(mean_over(subset), rel=1e-7), subset
    for mean, static, dynamic in (("per_category_mean", "static", "dynamic"),
                                  ("per_category_mean_class", "static_class", "dynamic_class")):
        assert got[mean] == pytest.approx(
            {m: (mean_over(static)[m] + mean_over(dynamic)[m]) / 2 for m in METRICS}, rel=1e-7)
    for label in ("0-10m", "10-30m", "30-80m"):
        share = sum(v[label][1] for v in rows.values()) / total
        assert got["ranges"][label] == pytest.approx(mean_over(label) | {"share": share}, rel=1e-7), label
    assert got["static_share"] == pytest.approx(sum(v["static"][1] for v in rows.values()) / total, rel=1e-12)
    assert got["static_class_share"] == pytest.approx(sum(v["static_class"][1] for v in rows.values()) / total,
                                                      rel=1e-12)
    assert sum(r["share"] for r in got["ranges"].values()) == pytest.approx(1.0)
    assert got["_meta"]["protocol"]["median_scaling"] is median_scaling
    # the smoke test drive has moving objects in view and clamped predictions: the test means something
    assert got["_meta"]["images_with_points"]["dynamic"] > 0
    # and parked objects: the class definition holds more points than the motion one
    assert sum(v["dynamic_class"][1] for v in rows.values()) > sum(v["dynamic"][1] for v in rows.values())
    assert (per_image["scale"] != 1).all() if median_scaling else (per_image["scale"] == 1).all()


# -------------------------------------------------------------------------------- (b) oracles

def test_oracle_is_perfect_with_median_scaling_and_off_by_its_factor_without(smoke_root, tmp_path, families):
    params = _params(smoke_root)
    scaled = _evaluate("test_oracle", _run_dir(tmp_path, factor=0.5, median_scaling=True), params, tmp_path / "r1")
    for row in (scaled["all"], scaled["static"], scaled["dynamic"], scaled["per_category_mean"]):
        assert row["abs_rel"] == pytest.approx(0, abs=1e-6) and row["rmse"] == pytest.approx(0, abs=1e-4)
        assert row["a1"] == row["a2"] == row["a3"] == 1.0
    assert np.allclose(pd.read_csv(tmp_path / "r1/ch4/per_image/m.csv")["scale"], 2.0, rtol=1e-6)

    metric = _evaluate("test_oracle", _run_dir(tmp_path, factor=0.5, median_scaling=False), params, tmp_path / "r2")
    # pred = gt / 2 everywhere: |d - d/2| / d = 1/2, log ratio log 2, ratio 2 > 1.25^3 = 1.95
    for row in (metric["all"], metric["static"], metric["dynamic"]):
        assert row["abs_rel"] == pytest.approx(0.5, rel=1e-6)
        assert row["rmse_log"] == pytest.approx(np.log(2), rel=1e-6)
        assert row["a1"] == row["a2"] == row["a3"] == 0.0
    # sq_rel = mean((d/2)^2 / d) = mean(d) / 4 and rmse = sqrt(mean(d^2)) / 2, per image, then averaged
    sq_rel, rmse = [], []
    for folder, frame, cam in _test_entries(smoke_root):
        d = _valid_gt(_lidar(smoke_root, folder, frame, cam))
        sq_rel.append(d.mean() / 4)
        rmse.append(np.sqrt(np.mean(d ** 2)) / 2)
    assert metric["all"]["sq_rel"] == pytest.approx(np.mean(sq_rel), rel=1e-6)
    assert metric["all"]["rmse"] == pytest.approx(np.mean(rmse), rel=1e-6)


# ---------------------------------------------------------------- (c) a handmade static/dynamic case

def test_static_dynamic_and_ranges_on_a_handmade_case():
    protocol = EvalProtocol(crop="none", median_scaling=False)
    one = ev.score_image(np.array([[5.0, 20.0, 40.0, 0.0]]), np.array([[5.0, 10.0, 40.0, 7.0]]), protocol,
                         dynamic=np.array([[False, True, False, False]]))
    two = ev.score_image(np.array([[8.0, 12.0, 15.0, 50.0]]), np.array([[4.0, 12.0, 15.0, 50.0]]), protocol,
                         dynamic=np.zeros((1, 4), bool))
    assert one.counts == {"all": 3, "static": 2, "dynamic": 1, "0-10m": 1, "10-30m": 1, "30-80m": 1}
    assert two.metrics["dynamic"] == {}  # no moving point in image two: it does not enter the dynamic mean
    got = ev.aggregate([one, two], masks=True)
    # by hand: image one abs_rel all (0 + 1/2 + 0)/3, static 0, dynamic 1/2; image two all = static = (1/2)/4
    assert got["all"]["abs_rel"] == pytest.approx((1 / 6 + 1 / 8) / 2)
    assert got["static"]["abs_rel"] == pytest.approx((0 + 1 / 8) / 2)
    assert got["dynamic"]["abs_rel"] == pytest.approx(1 / 2)
    assert got["dynamic"]["sq_rel"] == pytest.approx(100 / 20) and got["dynamic"]["rmse"] == pytest.approx(10)
    assert got["dynamic"]["a1"] == 0.0 and got["static"]["a1"] == pytest.approx((1 + 3 / 4) / 2)
    assert got["per_category_mean"]["abs_rel"] == pytest.approx((1 / 16 + 1 / 2) / 2)
    # ranges: [0,10) holds 5 (exact) and 8 (half), [10,30) 20 (half), 12 and 15 (exact), [30,80] 40 and 50
    assert got["ranges"]["0-10m"]["abs_rel"] == pytest.approx((0 + 1 / 2) / 2)
    assert got["ranges"]["10-30m"]["abs_rel"] == pytest.approx((1 / 2 + 0) / 2)
    assert got["ranges"]["30-80m"]["abs_rel"] == 0.0
    shares = {k: v["share"] for k, v in got["ranges"].items()}
    assert shares == pytest.approx({"0-10m": 2 / 7, "10-30m": 3 / 7, "30-80m": 2 / 7})
    assert sum(shares.values()) == pytest.approx(1.0)
    assert got["static_share"] == pytest.approx(6 / 7)
    assert got["static_class"] is got["dynamic_class"] is got["static_class_share"] is None  # no instance map given
    assert set(got) == TOP_KEYS - {"_meta"}
    # without masks (real KITTI): nulls, not zeros
    nulls = ev.aggregate([one, two], masks=False)
    assert nulls["static"] is nulls["dynamic"] is nulls["per_category_mean"] is nulls["static_share"] is None
    assert nulls["static_class"] is nulls["dynamic_class"] is nulls["per_category_mean_class"] is None
    assert nulls["all"] == got["all"] and nulls["ranges"] == got["ranges"]


def test_the_class_definition_counts_parked_objects_as_dynamic():
    """The thesis's dynamic points are every instance of a movable class (a parked car too); the
    renderer's are the objects that move. Image: a moving car (ids 26001), a parked car (26002),
    road (0) and a building (11, labelIds below 1000 carry no track)."""
    protocol = EvalProtocol(crop="none", median_scaling=False)
    instance = np.array([[26001, 26002, 7, 11]])
    assert ev.movable_mask(instance).tolist() == [[True, True, False, False]]
    gt = np.array([[10.0, 20.0, 5.0, 40.0]])
    pred = np.array([[15.0, 30.0, 5.0, 40.0]])       # both cars 1.5x too far, the rest exact
    score = ev.score_image(gt, pred, protocol, dynamic=np.array([[True, False, False, False]]),
                           movable=ev.movable_mask(instance))
    assert score.counts["dynamic"] == 1 and score.counts["dynamic_class"] == 2
    got = ev.aggregate([score], masks=True)
    assert got["dynamic"]["abs_rel"] == pytest.approx(0.5) and got["dynamic_class"]["abs_rel"] == pytest.approx(0.5)
    assert got["static"]["abs_rel"] == pytest.approx(0.5 / 3)       # the parked car is static for the renderer
    assert got["static_class"]["abs_rel"] == 0.0                   # and dynamic for the thesis
    assert got["per_category_mean_class"]["abs_rel"] == pytest.approx(0.25)
    assert got["static_share"] == pytest.approx(3 / 4) and got["static_class_share"] == pytest.approx(2 / 4)


def test_range_bounds_are_half_open_except_the_last():
    gt = torch.tensor([[9.999, 10.0, 29.999, 30.0, 80.0]])
    masks = {k: m[0].tolist() for k, m in ev.range_masks(gt).items()}
    assert masks == {"0-10m": [True, False, False, False, False], "10-30m": [False, True, True, False, False],
                     "30-80m": [False, False, False, True, True]}


# -------------------------------------------------------------------------- (d) train-set mean

def test_train_mean_is_the_pooled_mean_of_the_training_gt(smoke_root, tmp_path, monkeypatch):
    params = _params(smoke_root)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["reference", "train_mean", "--params", str(_write_params(tmp_path, params))]) == 0
    fitted = json.loads((tmp_path / "runs/references/train_mean.json").read_text())

    total, count, lines = 0.0, 0, (smoke_root / "splits/eigen_zhou/train_files.txt").read_text().splitlines()
    for line in lines:
        folder, frame, side = line.split()
        d = _valid_gt(_lidar(smoke_root, folder, int(frame), {"l": 2, "r": 3}[side]))
        total, count = total + d.sum(), count + d.size
    assert fitted["mean_depth"] == pytest.approx(total / count, rel=1e-12)
    assert fitted["n_points"] == count and fitted["n_images"] == len(lines)
    assert {"kitti_root", "gt", "crop"} <= set(fitted) and fitted["gt"] == "lidar"

    # evaluated through the CLI: a constant metric map (no median scaling), the metrics file's keys
    args = ["evaluate", "--chapter", "ch4", "--model", "train_mean", "--family", "train_mean",
            "--run-dir", "runs/references", "--params", str(tmp_path / "params.yaml")]
    assert cli.main(args) == 0
    got = json.loads((tmp_path / "results/ch4/metrics/train_mean.json").read_text())
    assert set(got) == TOP_KEYS
    for row in (got["all"], got["static"], got["dynamic"], got["per_category_mean"]):
        assert set(row) == set(METRICS)
    for row in got["ranges"].values():
        assert set(row) == {*METRICS, "share"}
    assert got["_meta"]["protocol"]["median_scaling"] is False and got["_meta"]["family"] == "train_mean"
    samples = np.load(tmp_path / "results/ch4/samples/train_mean.npz")
    n = min(params.eval.samples, got["_meta"]["n_images"])
    assert samples["rgb"].shape[0] == samples["pred"].shape[0] == samples["dynamic"].shape[0] == n
    assert np.allclose(samples["pred"].astype(np.float64), fitted["mean_depth"], rtol=1e-3)
    assert samples["gt"].shape == samples["semantic"].shape == samples["rgb"].shape[:3]
    assert bool(samples["has_synth_gt"])
    # reruns give identical files (committed outputs must not churn)
    digests = {p: p.read_bytes() for p in (tmp_path / "results/ch4").rglob("*.*")}
    assert cli.main(args) == 0
    assert all(p.read_bytes() == b for p, b in digests.items())


def test_a_reference_fitted_under_other_params_is_refused(smoke_root, tmp_path):
    params = _params(smoke_root)
    references.fit_reference("train_mean", params, tmp_path, progress=False)
    with pytest.raises(Exception, match=r"fitted with gt='lidar' but params say 'improved'.*reference train_mean"):
        references.load_train_mean(tmp_path, _params(smoke_root, gt="improved"))


def test_fill_nearest_copies_the_nearest_point():
    sparse = np.zeros((3, 5), np.float32)
    sparse[0, 0], sparse[2, 3] = 4.0, 9.0  # 4r + 6c = 13 has no integer solution: no ties
    r, c = np.mgrid[:3, :5]
    want = np.where(r**2 + c**2 < (r - 2) ** 2 + (c - 3) ** 2, 4.0, 9.0)
    assert np.array_equal(references.fill_nearest(sparse), want)
    with pytest.raises(Exception, match="no point"):
        references.fill_nearest(np.zeros((2, 2), np.float32))


def test_copy_last_scan_forecasts_t_plus_n_with_the_scan_of_t(smoke_root, tmp_path):
    params = _params(smoke_root)
    references.fit_reference("copy_last_scan", params, tmp_path, progress=False)
    model = ev.as_forecast(registry.load_depth_model("copy_last_scan", tmp_path, params), 5)
    assert model.median_scaling is False and model.target_offset == 5 and model.input_offsets == (0,)
    folder, frame, cam = _test_entries(smoke_root)[0]
    entry = kitti_raw.SplitEntry(folder=folder, frame=frame, side="l" if cam == 2 else "r")
    pred = model.predict(torch.zeros(1, 1, 3, 8, 8), entries=[entry])[0, 0].numpy()
    now = _lidar(smoke_root, folder, frame, cam)
    assert pred.shape == now.shape and (pred > 0).all()
    assert np.allclose(pred[now > 0], now[now > 0])  # the present scan, copied where it has points
    later = _lidar(smoke_root, folder, frame + 5, cam)
    both = (now > 0) & (later > 0)
    assert not np.allclose(pred[both], later[both], atol=0.5)   # ... which is not the future's


def test_a_forecast_is_scored_against_the_gt_of_t_plus_n(smoke_root, tmp_path, families):
    params = _params(smoke_root)
    oracle = registry.load_depth_model("test_oracle", _run_dir(tmp_path, factor=1.0, median_scaling=False), params)
    future = ev.evaluate(ev.as_forecast(oracle, 3), params, chapter="ch5", name="m",
                                 results=tmp_path / "r", progress=False)
    # the oracle predicts the GT of t; scored against t+3 it is wrong, yet every item keeps t's split line
    assert future["all"]["abs_rel"] > 0.01 and future["_meta"]["target_offset"] == 3
    present = ev.evaluate(oracle, params, chapter="ch5", name="p", results=tmp_path / "r", progress=False)
    assert present["all"]["abs_rel"] == pytest.approx(0, abs=1e-6) and "target_offset" not in present["_meta"]
    items = lambda name: set(pd.read_csv(tmp_path / f"r/ch5/per_image/{name}.csv")["item"])  # noqa: E731
    assert items("m") == items("p")
    with pytest.raises(Exception, match=r"forecast target frame .* \(t\+40\) does not exist"):
        ev.evaluate(ev.as_forecast(oracle, 40), params, chapter="ch5", name="x",
                            results=tmp_path / "r", progress=False)
    with pytest.raises(Exception, match="forecasts 3 frames ahead"):
        ev.as_forecast(ev.as_forecast(oracle, 3), 5)


# --------------------------------------------------------------------- (e) no synth_gt: nulls

def test_without_synth_gt_motion_subsets_are_null_with_a_note(smoke_root, tmp_path, families, monkeypatch, capsys):
    root = tmp_path / "real_kitti"
    shutil.copytree(smoke_root, root)
    for folder in {f for f, _, _ in _test_entries(root)}:
        shutil.rmtree(root / folder / synth_gt.FOLDER)
    params = _params(root)
    run_dir = _run_dir(tmp_path, factor=1.0, median_scaling=True)
    monkeypatch.chdir(tmp_path)
    args = ["evaluate", "--chapter", "ch4", "--model", "oracle", "--family", "test_oracle", "--run-dir", str(run_dir),
            "--params", str(_write_params(tmp_path, params))]
    assert cli.main(args) == 0
    got = json.loads((tmp_path / "results/ch4/metrics/oracle.json").read_text())
    assert set(got) == TOP_KEYS
    assert got["static"] is got["dynamic"] is got["per_category_mean"] is got["static_share"] is None
    assert got["static_class"] is got["dynamic_class"] is got["static_class_share"] is None
    assert got["all"]["a1"] == 1.0 and all(r["a1"] == 1.0 for r in got["ranges"].values())
    assert got["_meta"]["notes"] == [ev.NO_MASKS_NOTE] and got["_meta"]["synth_gt"] is False
    assert f"note: {ev.NO_MASKS_NOTE}" in capsys.readouterr().out
    assert set(pd.read_csv(tmp_path / "results/ch4/per_image/oracle.csv")["subset"]) == {"all", "0-10m", "10-30m",
                                                                                         "30-80m"}
    assert not bool(np.load(tmp_path / "results/ch4/samples/oracle.npz")["has_synth_gt"])


# ----------------------------------------------------------------- (f) bad input: one clear line

def test_unknown_family_is_one_line_and_nothing_is_written(smoke_root, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _write_params(tmp_path, _params(smoke_root))
    rc = cli.main(["evaluate", "--chapter", "ch4", "--model", "m", "--family", "nope", "--run-dir", "x",
                   "--params", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "unknown depth-model family 'nope'" in err[0] and "train_mean" in err[0]
    assert not (tmp_path / "results").exists()
    assert cli.main(["reference", "nope", "--params", str(path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown reference 'nope'" in err[0]


def test_a_malformed_prediction_is_one_line(smoke_root, tmp_path, families, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _write_params(tmp_path, _params(smoke_root))
    rc = cli.main(["evaluate", "--chapter", "ch4", "--model", "m", "--family", "test_bad", "--run-dir", ".",
                   "--params", str(path)])
    err = [line for line in capsys.readouterr().err.replace("\r", "\n").splitlines() if line.strip()]
    errors = [line for line in err if line.startswith("depthcast:")]  # the rest is the progress bar
    assert rc == 1 and len(errors) == 1 and errors[0] == err[-1] and "test_bad" in errors[0] and "(B=" in errors[0]
    assert not (tmp_path / "results/ch4/metrics/m.json").exists()


def test_improved_gt_is_scored_when_asked(smoke_root, tmp_path):
    params = _params(smoke_root, gt="improved")
    references.fit_reference("train_mean", params, tmp_path / "refs", progress=False)
    got = ev.evaluate(references.load_train_mean(tmp_path / "refs", params), params, chapter="ch4", name="tm",
                      results=tmp_path / "results", progress=False)
    assert got["_meta"]["gt"] == "improved"
    rows = pd.read_csv(tmp_path / "results/ch4/per_image/tm.csv").query("subset == 'all'")
    for folder, frame, cam in _test_entries(smoke_root):
        dense = kitti_raw.KittiRawDrive.from_folder(smoke_root, folder).depth_gt(frame, cam)
        n = int(rows.query("sequence == @folder and frame == @frame")["n_points"].iloc[0])
        assert n == valid_mask(dense).sum() > _valid_gt(_lidar(smoke_root, folder, frame, cam)).size


def test_the_instance_id_encoding_has_one_home_the_format_that_defines_it():
    """Evaluation, training and the renderer's maps share Cityscapes' instanceIds base (one constant)."""
    import numpy as np

    from depthcast.data.formats import cityscapes
    from depthcast.depthkit import instances

    assert ev.INSTANCE_ID_BASE is instances.INSTANCE_ID_BASE is cityscapes.INSTANCE_ID_BASE == 1000
    car = cityscapes.LABEL_BY_ID[26]   # car: a class with instances
    train_id = np.full((1, 2), car.train_id, np.uint8)
    ids = cityscapes.encode_instance_ids(train_id, np.array([[3, -1]]))
    assert ids.tolist() == [[26 * 1000 + 3, 26]]
    assert ev.movable_mask(ids).tolist() == [[True, False]]   # an instance pixel, and the class's own id
