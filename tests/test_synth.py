"""The synthetic world is exact: analytic depth and silhouettes, photometric consistency under GT
warps, LiDAR that the KITTI reader projects onto the dense depth, and the real-data checks."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from depthcast.config import SynthCityscapesConfig, SynthKittiConfig, SynthOdometryConfig, preset
from depthcast.data.formats import kitti_raw, synth_gt
from depthcast.data.synth import appearance as A
from depthcast.data.synth import world as W
from depthcast.data.synth.datasets import render_cityscapes, render_kitti, render_kitti_odometry
from depthcast.data.synth.render import RoadIndex, render_view
from depthcast.geometry import inverse_warp, instance_warp, sample_image, source_pixel_coords

H, WD = 48, 160


def _single_box_world(centre, half, yaw=0.0) -> tuple[W.World, W.Boxes]:
    boxes = W.Boxes(centre=np.array([centre], float), yaw=np.array([yaw]), half=np.array([half], float),
                    material=np.array([W.MAT_FACADE]), colour=np.array([[0.5, 0.5, 0.5]]),
                    train_id=np.array([2]), track=np.zeros(1, int), moving=np.zeros(1, bool),
                    tex_seed=np.array([1]))
    world = W.World(seed=0, style=W.Style(), rig=W.Rig(), road=None, static=boxes, actors=[], ego=None)
    return world, boxes


def _camera_at_origin(height=1.5):
    # looking along world +x from (0, 0, height), level
    return W.camera_pose((0.0, 0.0), 0.0, height)


def test_fronto_parallel_plane_renders_its_distance():
    Z = 12.5
    world, boxes = _single_box_world((Z + 0.5, 0.0, 1.5), (0.5, 50.0, 50.0))  # face at x = Z
    K = world.rig.K(H, WD)
    view = render_view(world, boxes, _camera_at_origin(), K, (H, WD), A.CONDITIONS["day"], ground=False)
    assert np.allclose(view.depth, Z, atol=1e-4)


def test_ground_plane_depth_is_analytic():
    h = 1.65
    world, boxes = _single_box_world((500.0, 0, -10), (0.1, 0.1, 0.1))  # nothing in view
    K = world.rig.K(H, WD)
    view = render_view(world, boxes, _camera_at_origin(h), K, (H, WD), A.CONDITIONS["day"])
    v = np.arange(H)[:, None].repeat(WD, 1)
    below = v > K[1, 2] + 0.5
    expected = K[1, 1] * h / (v - K[1, 2])
    ok = below & (expected < 250)
    assert np.allclose(view.depth[ok], expected[ok], rtol=1e-5)
    assert (view.depth[v < K[1, 2]] == 0).all()  # sky above the horizon: no depth


def test_box_occupies_the_analytic_pixels():
    Z, X, Y, a, b = 10.0, 1.2, 0.4, 1.5, 0.8  # face at depth Z, centred X right and Y down, half sizes a, b
    h = 1.5
    # world: x forward, y left, z up; camera x right = -world y, camera y down = -world z
    world, boxes = _single_box_world((Z + 1.0, -X, h - Y), (1.0, a, b))
    K = world.rig.K(H, WD)
    view = render_view(world, boxes, _camera_at_origin(h), K, (H, WD), A.CONDITIONS["day"], ground=False)
    u = (np.arange(WD) - K[0, 2]) / K[0, 0] * Z
    v = (np.arange(H) - K[1, 2]) / K[1, 1] * Z
    inside = (np.abs(v[:, None] - Y) < b) & (np.abs(u[None, :] - X) < a)
    edge = (np.abs(np.abs(v[:, None] - Y) - b) < 1e-4) | (np.abs(np.abs(u[None, :] - X) - a) < 1e-4)
    hit = view.depth > 0
    assert inside.sum() > 50
    assert np.array_equal(hit[~edge], inside[~edge])
    assert np.allclose(view.depth[inside], Z, atol=1e-4)


def test_rendering_is_deterministic_from_the_seed():
    def frame(seed):
        w = W.generate_street(seed, 3)
        return render_view(w, w.boxes_at(2), w.ego.T_world_cam[2], w.rig.K(H, WD), (H, WD), A.CONDITIONS["day"],
                           road_index=RoadIndex(w.road)).rgb
    assert np.array_equal(frame(5), frame(5))
    assert not np.array_equal(frame(5), frame(6))


def warp_previous_into(world: W.World, f: int, size=(96, 320), shift_px: float = 0.0, images: bool = False):
    """Warp frame f-1 into f with GT depth, ego pose and object poses; return errors and masks.

    With ``images``, also the target, the instance-aware and the rigid reconstructions (B = 1).

    ``shift_px`` moves every sampling location right by that much (a pixel-convention error):
    the negative control.
    """
    K = world.rig.K(*size)
    ri = RoadIndex(world.road)
    day = A.CONDITIONS["day"]
    vt = render_view(world, world.boxes_at(f), world.ego.T_world_cam[f], K, size, day, road_index=ri)
    vs = render_view(world, world.boxes_at(f - 1), world.ego.T_world_cam[f - 1], K, size, day, road_index=ri)
    T_c = world.ego.T_world_cam
    T_s_t = np.linalg.inv(T_c[f - 1]) @ T_c[f]
    masks, poses = [], []
    for actor in world.actors:
        m = vt.track == actor.track
        if m.any():
            # a point of the object: target camera -> world -> object -> world at f-1 -> source camera
            T_total = np.linalg.inv(T_c[f - 1]) @ world.actor_pose(actor, f - 1) @ \
                np.linalg.inv(world.actor_pose(actor, f)) @ T_c[f]
            masks.append(m)
            poses.append(T_total @ np.linalg.inv(T_s_t))  # object motion in the source frame
    tensor = lambda img: torch.as_tensor(img).permute(2, 0, 1)[None].float() / 255  # noqa: E731
    src, tgt = tensor(vs.rgb), tensor(vt.rgb)
    depth = torch.as_tensor(vt.depth)[None, None]
    Kt = torch.as_tensor(K, dtype=torch.float32)
    Tt = torch.as_tensor(T_s_t, dtype=torch.float32)
    M = torch.as_tensor(np.stack(masks))[None].float()
    P = torch.as_tensor(np.stack(poses), dtype=torch.float32)[None]
    warped, valid = instance_warp(src, depth, Tt, Kt, M, P)
    rigid, _ = inverse_warp(src, depth, Tt, Kt)
    # non-occluded: the warped point is the surface the source camera sees there
    pix, z = source_pixel_coords(depth, Kt, Tt, M, P)
    if shift_px:
        warped = sample_image(src, pix + torch.tensor([shift_px, 0.0]), "zeros", "bilinear")
    seen = sample_image(torch.as_tensor(vs.depth)[None, None], pix, "zeros", "nearest")
    visible = valid & (depth > 0) & (seen > 0) & ((z - seen).abs() < 0.02 * z)
    dynamic = torch.as_tensor(vt.dynamic)[None, None] & visible
    err = (warped - tgt).abs().mean(1, keepdim=True)
    err_rigid = (rigid - tgt).abs().mean(1, keepdim=True)
    if images:
        return err, err_rigid, visible, dynamic, (tgt, warped, rigid)
    return err, err_rigid, visible, dynamic


# The issue asks for < 0.02. Smooth renders do 0.006-0.008; the detailed textures
# (Style.texture_detail = 1, the KITTI stand-in's) carry more contrast near the 2-pixel limit of
# the pre-filter, so bilinear resampling leaves 0.009-0.011 (seeds 0-3). A warp half a pixel off
# is ~1.5x worse in both (the negative control compares the two).
PHOTOMETRIC_BAR = {0.0: 0.01, 1.0: 0.013}


@pytest.mark.parametrize("detail", [0.0, 1.0], ids=["smooth", "detailed"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gt_warp_reconstructs_the_next_frame(seed, detail):
    world = W.generate_street(seed, 22, style=W.Style(lead_car_probability=1.0, texture_detail=detail))  # lead car
    err, err_rigid, visible, dynamic = warp_previous_into(world, 21)
    assert visible.float().mean() > 0.6
    assert err[visible].mean() < PHOTOMETRIC_BAR[detail]
    if dynamic.sum() > 50:  # object poses matter: the rigid warp is worse on moving objects
        assert err[dynamic].mean() < err_rigid[dynamic].mean()


@pytest.mark.parametrize("detail", [0.0, 1.0], ids=["smooth", "detailed"])
@pytest.mark.parametrize("seed", [0, 3])
def test_a_warp_half_a_pixel_off_is_clearly_worse(seed, detail):
    world = W.generate_street(seed, 22, style=W.Style(texture_detail=detail))
    exact, _, visible, _ = warp_previous_into(world, 21)
    off, _, visible_off, _ = warp_previous_into(world, 21, shift_px=0.5)
    assert exact[visible].mean() < 0.8 * off[visible_off].mean()


@pytest.fixture(scope="module")
def tiny_kitti(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("kitti")
    cfg = SynthKittiConfig(height=H, width=WD, train_drives=1, test_drives=1, frames=16, test_every=1, texture_detail=1.0,
                           stop_drives=1)
    render_kitti(cfg, root, seed=3, workers=1)
    return root


def _digests(root: Path) -> dict[str, str]:
    import hashlib
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_output_does_not_depend_on_the_number_of_workers(tiny_kitti, tmp_path):
    cfg = SynthKittiConfig(height=H, width=WD, train_drives=1, test_drives=1, frames=16, test_every=1, texture_detail=1.0,
                           stop_drives=1)
    render_kitti(cfg, tmp_path, seed=3, workers=2)
    assert _digests(tmp_path) == _digests(tiny_kitti)


def test_kitti_reader_projects_lidar_onto_the_dense_depth(tiny_kitti):
    test = kitti_raw.read_split(tiny_kitti / "splits/eigen/test_files.txt", tiny_kitti)
    assert len(test) == 16 - 3 - 10
    diffs = []
    for e in test:
        drive = kitti_raw.KittiRawDrive.from_folder(tiny_kitti, e.folder)
        lidar = drive.lidar_depth(e.frame)
        dense = synth_gt.read_dense_depth(drive.path, e.frame, 2)
        has = lidar > 0
        assert has.mean() > 0.1
        diffs.append(np.abs(lidar[has] - dense[has]))
    diffs = np.concatenate(diffs)
    assert np.median(diffs) < 0.01 and diffs.max() < 0.01  # the dense PNG's quantisation: 1/512 m


def test_lidar_scan_is_an_hdl64_sector_with_reflectance(tiny_kitti):
    e = kitti_raw.read_split(tiny_kitti / "splits/eigen/test_files.txt")[0]
    points = kitti_raw.KittiRawDrive.from_folder(tiny_kitti, e.folder).velodyne(e.frame)
    x, y, z, refl = points.T
    elevation = np.degrees(np.arctan2(z, np.hypot(x, y)))
    # +2° .. -24.8°, widened by the snap to pixel centres (one pixel is ~0.3° here)
    assert elevation.max() < 2.0 + 0.5 and elevation.min() > -24.8 - 0.5
    assert elevation.max() - elevation.min() > 15   # the beams fan out over the vertical field
    assert (x > 0).all() and np.median(z) < 0        # ahead, mostly below the sensor (the road)
    assert ((refl >= 0) & (refl <= 1)).all() and refl.std() > 0.02


def test_zhou_list_drops_the_standing_frames(tiny_kitti):
    train = kitti_raw.read_split(tiny_kitti / "splits/eigen_zhou/train_files.txt", tiny_kitti)
    drive = kitti_raw.KittiRawDrive.from_folder(tiny_kitti, train[0].folder)
    poses = synth_gt.read_camera_poses(drive.path)
    frames = sorted({e.frame for e in train})
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)  # metres per frame
    assert 0 not in frames and 15 not in frames   # no neighbours
    assert all(min(step[f - 1], step[f]) >= 0.1 for f in frames)  # the ego moves into and out of each
    dropped = [f for f in range(1, 15) if f not in frames]
    assert dropped and all(min(step[f - 1], step[f]) < 0.1 for f in dropped)  # each for a reason
    assert np.array_equal(poses[0], poses[1])  # standing still is standing exactly still


def test_third_party_cityscapes_reader_reads_the_domain_world(tmp_path):
    torchvision = pytest.importorskip("torchvision")
    render_cityscapes(SynthCityscapesConfig(height=32, width=64, train=2, val=1, context=1), tmp_path, 0, 1)
    ds = torchvision.datasets.Cityscapes(str(tmp_path), split="train", mode="fine",
                                         target_type=["semantic", "instance"])
    image, (semantic, instance) = ds[0]
    assert image.size == (64, 32) and np.asarray(semantic).shape == (32, 64)
    assert len(ds) == 2


# ------------------------------------------------------------------ real-data switch: clear errors
def _run_prepare_real(tmp_path: Path, root: Path, dataset: str = "kitti") -> subprocess.CompletedProcess:
    params = preset("smoke").model_dump()
    params["data"][f"{dataset}_root"] = str(root)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return subprocess.run([sys.executable, "-m", "depthcast", "prepare", dataset, "--params", str(path)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)


def _first_test(root: Path):
    e = kitti_raw.read_split(root / "splits/eigen/test_files.txt")[0]
    return root / e.folder, e.frame


def _truncate_bin(root):
    drive, f = _first_test(root)
    p = kitti_raw.velodyne_path(drive, f)
    p.write_bytes(p.read_bytes()[:-5])
    return p


def _corrupt_png(root):
    drive, f = _first_test(root)
    p = kitti_raw.image_path(drive, f, 2)
    p.write_bytes(p.read_bytes()[:40])
    return p


def _drop_calib(root):
    p = next(root.glob("*/calib_velo_to_cam.txt"))
    p.unlink()
    return p


def _bad_split_line(root):
    p = root / "splits/eigen/test_files.txt"
    folder = p.read_text().split()[0]
    p.write_text(p.read_text() + f"{folder} 0000009999 l\n")
    return p


def _missing_neighbour(root):
    last = kitti_raw.read_split(root / "splits/eigen_zhou/train_files.txt")[-1]
    kitti_raw.image_path(root / last.folder, last.frame + 1, last.cam).unlink()
    return root / "splits/eigen_zhou/train_files.txt"


def _empty_split(root):
    p = root / "splits/eigen/test_files.txt"
    p.write_text("")
    return p


def _edit_calib(root: Path, name: str, key: str, values: str) -> Path:
    p = next(root.glob(f"*/{name}"))
    lines = [f"{key}: {values}" if line.startswith(f"{key}:") else line for line in p.read_text().splitlines()]
    p.write_text("\n".join(lines) + "\n")
    return p


def _nan_projection(root):
    return _edit_calib(root, "calib_cam_to_cam.txt", "P_rect_02", "nan 0 10 0 0 20 5 0 0 0 1 0")


def _zero_projection(root):
    return _edit_calib(root, "calib_cam_to_cam.txt", "P_rect_02", " ".join(["0"] * 12))


def _inf_velodyne_offset(root):
    return _edit_calib(root, "calib_velo_to_cam.txt", "T", "0 inf 0")


def _zero_velodyne_rotation(root):
    return _edit_calib(root, "calib_velo_to_cam.txt", "R", " ".join(["0"] * 9))


def _write_scan(root, points):
    drive, f = _first_test(root)
    return kitti_raw.write_velodyne(kitti_raw.velodyne_path(drive, f), points)


def _empty_scan(root):
    return _write_scan(root, np.zeros((0, 4), np.float32))


def _nan_scan(root):
    return _write_scan(root, np.full((100, 4), np.nan, np.float32))


def _scan_behind_the_car(root):
    return _write_scan(root, np.array([[-5.0, 0.0, 0.0, 1.0]] * 10, np.float32))


def _test_image_of_another_size(root):
    import cv2
    drive, f = _first_test(root)
    p = kitti_raw.image_path(drive, f, 2)
    cv2.imwrite(str(p), np.zeros((H // 2, WD, 3), np.uint8))
    return p


@pytest.mark.parametrize("breakage, expect", [
    (_truncate_bin, ".bin"), (_corrupt_png, ".png"), (_drop_calib, "calib_velo_to_cam.txt"),
    (_bad_split_line, "test_files.txt"), (_missing_neighbour, "neighbour"), (_empty_split, "empty"),
    (_nan_projection, "P_rect_02 is not a rectified projection"),
    (_zero_projection, "P_rect_02 is not a rectified projection"),
    (_inf_velodyne_offset, "velodyne to camera T is not finite"),
    (_zero_velodyne_rotation, "velodyne to camera R is not a rotation"),
    (_empty_scan, "no LiDAR point lands in the image (0 points"),
    (_nan_scan, "no LiDAR point lands in the image (100 points, 0 finite)"),
    (_scan_behind_the_car, "no LiDAR point lands in the image (10 points, 10 finite)"),
    (_test_image_of_another_size, f"image is {WD}x{H // 2}, but S_rect_02"),
])
def test_real_kitti_problems_stop_with_the_file_named(tmp_path, tiny_kitti, breakage, expect):
    root = tmp_path / "real_kitti"
    shutil.copytree(tiny_kitti, root)
    named = breakage(root)
    proc = _run_prepare_real(tmp_path, root)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and str(named.name) in lines[0], proc.stderr


def test_real_kitti_missing_folder_and_intact_copy(tmp_path, tiny_kitti):
    proc = _run_prepare_real(tmp_path, tmp_path / "nowhere")
    assert proc.returncode == 1 and "nowhere" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    root = tmp_path / "real_kitti"
    shutil.copytree(tiny_kitti, root)
    proc = _run_prepare_real(tmp_path, root)
    assert proc.returncode == 0, proc.stderr
    manifest = yaml.safe_load((tmp_path / "data/synth/kitti/MANIFEST.json").read_text())
    assert manifest["source"] == "real" and manifest["summary"]["test_frames"] == 3
    assert sorted(p.name for p in (tmp_path / "data/synth/kitti").iterdir()) == ["MANIFEST.json"]


def test_a_real_dataset_inside_the_stage_folder_is_refused_and_left_alone(tmp_path, tiny_kitti):
    root = tmp_path / "data/synth/kitti/mykitti"
    shutil.copytree(tiny_kitti, root)
    before = _digests(root)
    proc = _run_prepare_real(tmp_path, Path("data/synth/kitti/mykitti"))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr  # 2: bad parameters
    assert "data.kitti_root" in lines[0] and "is inside data/synth/kitti" in lines[0]
    assert _digests(root) == before


def test_a_synthetic_render_does_not_empty_a_folder_of_someone_elses_files(tmp_path):
    out = tmp_path / "data/synth/kitti"
    out.mkdir(parents=True)
    (out / "my_notes.txt").write_text("not a render")
    proc = _run_prepare_real(tmp_path, Path("data/synth/kitti"))  # the default root: render there
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "holds files but no MANIFEST.json" in lines[0]
    assert (out / "my_notes.txt").read_text() == "not a render"


def test_real_odometry_is_checked_in_place(tmp_path):
    root = tmp_path / "odometry"
    render_kitti_odometry(SynthOdometryConfig(height=32, width=96, sequences=11, frames=16, texture_detail=1.0), root, 0, 1)
    proc = _run_prepare_real(tmp_path, root, "kitti_odometry")
    assert proc.returncode == 0, proc.stderr
    (root / "poses" / "04.txt").write_text("1 0 0\n")
    proc = _run_prepare_real(tmp_path, root, "kitti_odometry")
    assert proc.returncode == 1 and "04.txt" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_snippets_of_the_synthetic_kitti_through_its_reader(tiny_kitti):
    """The pieces fit: split files -> snippet index -> frames read by the KITTI reader."""
    from depthcast.data.sequences import CH4, CH6, SnippetAugment, SnippetDataset, build_index, ch5

    train = kitti_raw.read_split(tiny_kitti / "splits/eigen_zhou/train_files.txt", tiny_kitti)
    test = kitti_raw.read_split(tiny_kitti / "splits/eigen/test_files.txt", tiny_kitti)
    drives = {e.folder: kitti_raw.KittiRawDrive.from_folder(tiny_kitti, e.folder) for e in train + test}
    frames = {f: d.frame_ids() for f, d in drives.items()}
    # every Eigen test frame has the context of every chapter; Zhou frames have t-1 and t+1
    for spec in (CH4, ch5(10), CH6):
        index = build_index({e.folder: frames[e.folder] for e in test}, spec,
                            {e.folder: [x.frame for x in test] for e in test})
        assert len(index) == len(test), spec.name
    index = build_index({e.folder: frames[e.folder] for e in train}, CH4,
                        {e.folder: [x.frame for x in train] for e in train})
    assert len(index) == len({(e.folder, e.frame) for e in train})

    def load(folder, frame):
        d = drives[folder]
        return {"image": d.image(frame), "K": d.K(2), "depth": synth_gt.read_dense_depth(d.path, frame, 2)}

    ds = SnippetDataset(index, CH4, load, augment=SnippetAugment(), seed=0)
    sample = ds[0]
    assert sample["image"].shape == (3, 3, H, WD) and sample["depth"].shape == (3, 1, H, WD)
    assert torch.equal(sample["offsets"], torch.tensor([-1, 0, 1]))
