"""Render the stand-in datasets and write them in the real datasets' formats.

One function per dataset (``render_<name>(cfg, root, seed, workers)``). Work is split into
independent units (a drive, a sequence, a batch of samples), each seeded from
(synth seed, dataset, unit index) only, so the output does not depend on the number of worker
processes or their scheduling.
"""

from __future__ import annotations

import multiprocessing
import shutil
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm import tqdm

from depthcast.data.formats import cifar10, cityscapes, kitti_odometry, kitti_raw, nyu_v2, robotcar, synth_gt
from depthcast.data.synth import appearance as A
from depthcast.data.synth import world as W
from depthcast.data.synth.render import (LIDAR_ELEVATION_DEG, T_CAM_VELO, T_VELO_IMU, RoadIndex, lidar_scan,
                                          pixel_rays, render_view)
from depthcast.data.synth.scenes import NYU_CLASS, OBJECT_CLASSES, nyu_intrinsics, render_object, render_room
from depthcast.io import atomic_write_json, atomic_write_text

KITTI_DATE = "2011_09_26"
IMPROVED_GT_MAX_DEPTH = 80.0   # the improved KITTI GT covers what the LiDAR accumulates: <= 80 m
STATIC_SPEED = 1.0             # m/s: a frame the ego reaches or leaves slower is static (Zhou et al. drop those)
FORECAST_CONTEXT = (3, 10)     # frames before/after a test frame that every chapter may need
_DATASET_ID = {"kitti": 1, "kitti_odometry": 2, "cityscapes": 3, "nyu_v2": 4, "cifar10": 5, "robotcar": 6}


def unit_seed(seed: int, dataset: str, unit: int) -> int:
    return int(np.random.SeedSequence([seed, _DATASET_ID[dataset], unit]).generate_state(1)[0])


def _run_units(fn: Callable, args: list, workers: int, desc: str) -> list:
    """Run ``fn(*a)`` for every a in ``args``, in worker processes when workers > 1, in order."""
    if workers <= 1 or len(args) <= 1:
        torch.set_num_threads(1)
        return [fn(*a) for a in tqdm(args, desc=desc, unit="unit")]
    # spawn, not fork: a forked child of a process whose torch thread pool already ran can hang
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=torch.set_num_threads, initargs=(1,)) as pool:
        futures = [pool.submit(fn, *a) for a in args]
        return [f.result() for f in tqdm(futures, desc=desc, unit="unit")]


def _instance_ids(view) -> np.ndarray:
    """Cityscapes instanceIds: labelId*1000 + track on instance pixels, labelId elsewhere."""
    index = np.where(view.track > 0, view.track, -1)
    return cityscapes.encode_instance_ids(view.semantic, index)


# ------------------------------------------------------------------------------------ KITTI raw
def _improved_gt(depth: np.ndarray, K: np.ndarray, T_cam2_cam: np.ndarray) -> np.ndarray:
    """KITTI-style "improved" GT: the dense depth where the LiDAR can see (<= 80 m, below its top
    beam), i.e. what accumulating scans over neighbouring frames covers; empty above."""
    H, Wd = depth.shape
    rays = pixel_rays(K, H, Wd).numpy().astype(np.float64)
    p_cam2 = (rays * depth.reshape(-1, 1)) @ T_cam2_cam[:3, :3].T + T_cam2_cam[:3, 3]
    T_velo_cam = np.linalg.inv(T_CAM_VELO)
    p = p_cam2 @ T_velo_cam[:3, :3].T + T_velo_cam[:3, 3]
    elevation = np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))).reshape(H, Wd)
    seen = (depth > 0) & (depth <= IMPROVED_GT_MAX_DEPTH) & (elevation <= LIDAR_ELEVATION_DEG[0])
    return np.where(seen, depth, 0).astype(np.float32)


def _kitti_drive(root: str, drive: int, seed: int, cfg, stop: bool) -> dict:
    world = W.generate_street(seed, cfg.frames, stop_frames=max(2, cfg.frames // 6) if stop else 0,
                              style=W.Style(texture_detail=cfg.texture_detail))
    size = (cfg.height, cfg.width)
    K = world.rig.K(*size)
    calib = kitti_raw.KittiCalib.from_rig(K, (cfg.width, cfg.height), world.rig.baseline, T_CAM_VELO, T_VELO_IMU)
    writer = kitti_raw.KittiRawWriter(root, KITTI_DATE, drive, calib)
    drive_dir = writer.path
    road_index = RoadIndex(world.road)
    day = A.CONDITIONS["day"]
    objects, dynamic_points, lidar_points = [], 0, 0
    for f in range(cfg.frames):
        boxes = world.boxes_at(f)
        T = world.ego.T_world_cam[f]
        left = render_view(world, boxes, T, K, size, day, road_index=road_index)
        right = render_view(world, boxes, world.rig.right_camera(T), K, size, day, road_index=road_index)
        scan = lidar_scan(boxes, T, K, size, left)
        writer.write_frame(f, image_02=left.rgb, image_03=right.rgb, velodyne=scan,
                           depth_gt_02=_improved_gt(left.depth, K, np.eye(4)),
                           depth_gt_03=_improved_gt(right.depth, K, world.rig.right_camera(np.eye(4))))
        synth_gt.write_frame_gt(drive_dir, f, depth={2: left.depth, 3: right.depth}, semantic=left.semantic,
                                instance=_instance_ids(left), dynamic=left.dynamic)
        for a in world.actors:
            objects.append(synth_gt.object_row(f, a.track, a.cls, a.moving, a.size, world.actor_pose(a, f)))
    T_world_imu = world.ego.T_world_cam @ T_CAM_VELO @ T_VELO_IMU
    writer.finish(T_world_imu, np.arange(cfg.frames) / world.rig.fps)
    synth_gt.write_objects(drive_dir, objects)
    synth_gt.write_camera_poses(drive_dir, world.ego.T_world_cam)
    return {"folder": writer.folder, "positions": world.ego.T_world_cam[:, :3, 3], "fps": world.rig.fps}


def render_kitti(cfg, root: Path, seed: int, workers: int) -> dict:
    """Synthetic KITTI raw: train drives (Zhou-style list) and test drives (Eigen-style list)."""
    n = cfg.train_drives + cfg.test_drives
    args = [(str(root), d + 1, unit_seed(seed, "kitti", d), cfg, d < cfg.stop_drives) for d in range(n)]
    drives = _run_units(_kitti_drive, args, workers, "kitti drives")
    train, test, static = [], [], 0
    before, after = FORECAST_CONTEXT
    for i, d in enumerate(drives):
        if i < cfg.train_drives:
            step = np.linalg.norm(np.diff(d["positions"], axis=0), axis=1)  # metres per frame
            for f in range(1, cfg.frames - 1):
                if min(step[f - 1], step[f]) < STATIC_SPEED / d["fps"]:
                    static += 1
                    continue
                train += [(d["folder"], f, "l"), (d["folder"], f, "r")]
        else:
            test += [(d["folder"], f, "l") for f in range(before, cfg.frames - after, cfg.test_every)]
    kitti_raw.write_split(root / "splits" / "eigen_zhou" / "train_files.txt", train)
    kitti_raw.write_split(root / "splits" / "eigen" / "test_files.txt", test)
    return {"drives": n, "frames": n * cfg.frames, "train_entries": len(train), "test_frames": len(test),
            "static_frames_dropped": static}


# --------------------------------------------------------------------------------- odometry
def _odometry_sequence(root: str, seq: int, seed: int, cfg) -> int:
    world = W.generate_street(seed, cfg.frames, style=W.Style(texture_detail=cfg.texture_detail))
    size = (cfg.height, cfg.width)
    K = world.rig.K(*size)
    raw = kitti_raw.KittiCalib.from_rig(K, (cfg.width, cfg.height), world.rig.baseline, T_CAM_VELO, T_VELO_IMU)
    writer = kitti_odometry.KittiOdometryWriter(root, seq, kitti_odometry.OdometryCalib.from_kitti_raw(raw))
    road_index = RoadIndex(world.road)
    for f in range(cfg.frames):
        view = render_view(world, world.boxes_at(f), world.ego.T_world_cam[f], K, size, A.CONDITIONS["day"],
                           road_index=road_index)
        writer.write_frame(f, image_2=view.rgb)
    T0_inv = np.linalg.inv(world.ego.T_world_cam[0])
    writer.finish(np.arange(cfg.frames) / world.rig.fps, T0_inv @ world.ego.T_world_cam)
    return cfg.frames


def render_kitti_odometry(cfg, root: Path, seed: int, workers: int) -> dict:
    """Sequences 00..N-1 (image_2, calib, times, poses); 00–08 train and 09–10 test, as in the thesis."""
    args = [(str(root), s, unit_seed(seed, "kitti_odometry", s), cfg) for s in range(cfg.sequences)]
    frames = _run_units(_odometry_sequence, args, workers, "odometry sequences")
    return {"sequences": cfg.sequences, "frames": int(sum(frames))}


# ------------------------------------------------------------------------------- cityscapes
CITIES = {"train": ("synthaachen", "synthbremen", "synthkoeln"), "val": ("synthmunster",)}


def _cityscapes_sample(root: str, split: str, index: int, seed: int, cfg) -> int:
    n = cfg.context + 1 if split == "val" else 1
    world = W.generate_street(seed, n, style=W.DOMAIN_STYLE, rig=W.DOMAIN_RIG)
    size = (cfg.height, cfg.width)
    K = world.rig.K(*size)
    road_index = RoadIndex(world.road)
    city = CITIES[split][index % len(CITIES[split])]
    annotated = cityscapes.ANNOTATED_FRAME
    for f in range(n):
        view = render_view(world, world.boxes_at(f), world.ego.T_world_cam[f], K, size, A.CONDITIONS["day"],
                           road_index=road_index)
        frame_no = annotated - (n - 1 - f)
        cityscapes.write_sequence_frame(root, split, city, index, frame_no, view.rgb)
        if f == n - 1:
            disparity = np.where(view.depth > 0, K[0, 0] * world.rig.baseline / np.maximum(view.depth, 1e-6), 0)
            camera = cityscapes.make_camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], world.rig.baseline,
                                            z=world.rig.height)
            cityscapes.write_sample(root, split, city, index, annotated, view.rgb, view.semantic,
                                    _instance_ids(view), disparity, camera)
    return n


def render_cityscapes(cfg, root: Path, seed: int, workers: int) -> dict:
    """The `domain` world (other rig, palette, city style) in the Cityscapes layout."""
    args = [(str(root), "train", i, unit_seed(seed, "cityscapes", i), cfg) for i in range(cfg.train)]
    args += [(str(root), "val", i, unit_seed(seed, "cityscapes", 100_000 + i), cfg) for i in range(cfg.val)]
    frames = _run_units(_cityscapes_sample, args, workers, "cityscapes samples")
    return {"train": cfg.train, "val": cfg.val, "frames": int(sum(frames))}


# ------------------------------------------------------------------------------------ NYU v2
def _rooms(seeds: list[int], size) -> list:
    return [render_room(s, size) for s in seeds]


def render_nyu_v2(cfg, root: Path, seed: int, workers: int) -> dict:
    n = cfg.train + cfg.test
    seeds = [unit_seed(seed, "nyu_v2", i) for i in range(n)]
    chunks = [seeds[i:i + 32] for i in range(0, n, 32)]
    rendered = _run_units(_rooms, [(c, (cfg.height, cfg.width)) for c in chunks], workers, "nyu rooms")
    views = [v for chunk in rendered for v in chunk]
    nyu_v2.write_nyu_labeled(root / "nyu_depth_v2_labeled.mat", np.stack([v.rgb for v in views]),
                             np.stack([v.depth for v in views]),
                             np.stack([v.semantic for v in views]).astype(np.uint16))
    nyu_v2.write_nyu_splits(root / "splits.mat", np.arange(cfg.train), np.arange(cfg.train, n))
    # labels hold NYU-40 class ids (the real file indexes its 894-name table; not written here)
    atomic_write_json(root / "classes.json", {str(v): k for k, v in sorted(NYU_CLASS.items(), key=lambda kv: kv[1])})
    K = nyu_intrinsics(cfg.height, cfg.width)
    atomic_write_text(root / "camera.txt", " ".join(f"{v:.6f}" for v in K.ravel()) + "\n")
    return {"train": cfg.train, "test": cfg.test, "classes": sorted(NYU_CLASS)}


# ----------------------------------------------------------------------------------- CIFAR-10
def _objects(items: list[tuple[int, int]]) -> np.ndarray:
    return np.stack([render_object(s, c) for s, c in items])


def render_cifar10(cfg, root: Path, seed: int, workers: int) -> dict:
    def items(per_class, offset):
        return [(unit_seed(seed, "cifar10", offset + i), i % 10) for i in range(per_class * 10)]

    train, test = items(cfg.train_per_class, 0), items(cfg.test_per_class, 10_000_000)
    every = train + test
    chunks = [every[i:i + 100] for i in range(0, len(every), 100)]
    images = np.concatenate(_run_units(_objects, [(c,) for c in chunks], workers, "object crops"))
    labels = np.array([c for _, c in every])
    n = len(train)
    cifar10.write_cifar10(root, images[:n], labels[:n], images[n:], labels[n:], list(OBJECT_CLASSES),
                          n_train_batches=min(5, n))
    return {"train": n, "test": len(test), "classes": list(OBJECT_CLASSES)}


# ----------------------------------------------------------------------------------- RobotCar
ROBOTCAR_RIG = W.Rig(fx=0.768, fy=1.024, height=1.5, baseline=0.24, fps=16.0)   # Bumblebee XB3-like
# traversals are named by date-time as in RobotCar; `traversals.csv` at the root gives their roles
ROBOTCAR_TRAVERSALS = {   # name: (condition, world unit, role)
    "2014-11-18-13-20-12": ("day", 0, "train"), "2014-12-10-18-10-50": ("night", 1, "train"),
    "2014-12-09-13-21-02": ("day", 2, "test"),
    "2014-12-09-21-21-02": ("night", 2, "test"),   # the same drive as the day test, rendered at night
    "2014-11-25-09-18-32": ("overcast", 3, "test"), "2014-11-21-16-07-03": ("rain", 4, "test"),
    "2015-02-03-08-45-10": ("snow", 5, "test"), "2014-12-16-09-14-09": ("fog", 6, "test"),
}
ROBOTCAR_T0_US = 1_418_400_000_000_000
# camera axes (x right, y down, z forward) -> RobotCar vehicle axes (x forward, y right, z down)
R_ROBOTCAR_CAM = np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)


def _robotcar_traversal(root: str, name: str, condition: str, seed: int, n: int, cfg) -> int:
    world = W.generate_street(seed, n, rig=ROBOTCAR_RIG)
    size = (cfg.height, cfg.width)
    K = world.rig.K(*size)
    calib = kitti_raw.KittiCalib.from_rig(K, (cfg.width, cfg.height), world.rig.baseline, T_CAM_VELO, T_VELO_IMU)
    road_index = RoadIndex(world.road)
    light = A.CONDITIONS[condition]
    with robotcar.RobotCarWriter(root, name, condition=condition) as writer:
        times = []
        for f in range(n):
            boxes = world.boxes_at(f)
            T = world.ego.T_world_cam[f]
            view = render_view(world, boxes, T, K, size, light, noise_seed=seed + f, road_index=road_index)
            # GT depth as RobotCar's: the LiDAR scan projected into the image (here of the day scene)
            depth = kitti_raw.project_velodyne(lidar_scan(boxes, T, K, size, view), calib, 2, (cfg.width, cfg.height))
            ts = ROBOTCAR_T0_US + int(round(f * 1e6 / world.rig.fps))
            writer.add_frame(ts, view.rgb, depth=depth, semantic=view.semantic)
            times.append(ts)
        # relative motion in RobotCar's vehicle axes (x forward, y right, z down), not the camera's
        rel = [R_ROBOTCAR_CAM @ np.linalg.inv(world.ego.T_world_cam[i]) @ world.ego.T_world_cam[i + 1]
               @ R_ROBOTCAR_CAM.T for i in range(n - 1)]
        xyzrpy = np.array([[*T[:3, 3], *kitti_raw.euler_zyx(T[:3, :3])] for T in rel])
        writer.write_vo(times[1:], times[:-1], xyzrpy)
    return n


def render_robotcar(cfg, root: Path, seed: int, workers: int) -> dict:
    """Unpaired day/night training traversals, paired day/night test traversals, weather tests."""
    args = []
    for name, (condition, unit, role) in ROBOTCAR_TRAVERSALS.items():
        n = cfg.train_frames if role == "train" else cfg.test_frames
        args.append((str(root), name, condition, unit_seed(seed, "robotcar", unit), n, cfg))
    frames = _run_units(_robotcar_traversal, args, workers, "robotcar traversals")
    rows = ["traversal,condition,role,paired_with"]
    pairs = {"2014-12-09-13-21-02": "2014-12-09-21-21-02", "2014-12-09-21-21-02": "2014-12-09-13-21-02"}
    for name, (condition, _, role) in ROBOTCAR_TRAVERSALS.items():
        rows.append(f"{name},{condition},{role},{pairs.get(name, '')}")
    atomic_write_text(root / "traversals.csv", "\n".join(rows) + "\n")
    return {f"{c}-{r}": n for (c, _, r), n in zip(ROBOTCAR_TRAVERSALS.values(), frames)}


RENDERERS = {"kitti": render_kitti, "kitti_odometry": render_kitti_odometry, "cityscapes": render_cityscapes,
             "nyu_v2": render_nyu_v2, "cifar10": render_cifar10, "robotcar": render_robotcar}


def render(dataset: str, cfg, root: Path, seed: int, workers: int) -> dict:
    """Render ``dataset`` into an empty ``root`` (anything there before is removed)."""
    root = Path(root)
    if root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    return RENDERERS[dataset](cfg, root, seed, workers)
