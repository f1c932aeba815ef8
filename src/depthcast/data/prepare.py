"""Stage ``prepare_<dataset>``: render a synthetic stand-in, or check a real dataset in place.

Either way the stage leaves ``data/synth/<dataset>/MANIFEST.json`` (its DVC output): what the
later stages will read, from where, and how much of it. A real dataset is read where it lies and
never copied. The checks are cheap but catch what would otherwise fail half-way through
training: for KITTI, every test frame's calib, image and LiDAR scan are read and their values
checked (finite calibration with positive focal lengths and orthonormal rotations, an image of
the calibrated size, a scan with points that land in the image), every training frame and its
two neighbours must exist, and the first training image is decoded; the other datasets are
listed and their first sample read.

Nothing here deletes a user's files: a real dataset inside ``data/synth/<dataset>`` (the
folder this stage writes) is refused, and so is a synthetic render over a folder that holds
files but no manifest of an earlier render. The stage's output is ``persist`` in ``dvc.yaml``,
so that DVC does not remove the folder before these checks run.
"""

from __future__ import annotations

import csv
import shutil
import json
import time
from pathlib import Path

import numpy as np

from depthcast.config import SYNTH_ROOT, ConfigError, Params
from depthcast.data.formats import cifar10, cityscapes, kitti_odometry, kitti_raw, nyu_v2, robotcar
from depthcast.data.formats.common import DatasetFormatError, read_png, require_dir, require_file
from depthcast.io import atomic_write_json

MANIFEST = "MANIFEST.json"
KITTI_TRAIN_SPLIT = Path("splits/eigen_zhou/train_files.txt")
KITTI_TEST_SPLIT = Path("splits/eigen/test_files.txt")
STANDS_IN_FOR = {
    "kitti": "KITTI raw, Eigen test split / Zhou training split",
    "kitti_odometry": "KITTI odometry 00-10",
    "cityscapes": "Cityscapes (another city and rig)",
    "nyu_v2": "NYU Depth V2 labeled",
    "cifar10": "CIFAR-10 (python batches)",
    "robotcar": "Oxford RobotCar day/night and weather traversals",
}


def _read_split(root: Path, split: Path, what: str) -> list:
    path = require_file(root / split, f"{what} (monodepth2 layout)")
    entries = kitti_raw.read_split(path, root)
    if not entries:
        raise DatasetFormatError(f"{path}: {what} is empty")
    return entries


def _require_rotation(R: np.ndarray, path: Path, what: str) -> None:
    if not np.isfinite(R).all() or not np.allclose(R.T @ R, np.eye(3), atol=1e-3):
        raise DatasetFormatError(f"{path}: {what} is not a rotation (non-finite, zero or not orthonormal: "
                                 f"{np.round(R, 6).tolist()})")


def _require_rigid(T: np.ndarray, path: Path, what: str) -> None:
    _require_rotation(T[:3, :3], path, f"{what} R")
    if not np.isfinite(T[:3, 3]).all():
        raise DatasetFormatError(f"{path}: {what} T is not finite ({T[:3, 3].tolist()})")


def _require_usable_calib(drive: kitti_raw.KittiRawDrive) -> kitti_raw.KittiCalib:
    """The drive's calibration, refused (the file named) if a projection could not use its values."""
    calib = drive.calib
    cam_file = drive.date_dir / kitti_raw.CAM_TO_CAM
    for cam, P in sorted(calib.P_rect.items()):
        if not np.isfinite(P).all() or P[0, 0] <= 0 or P[1, 1] <= 0 or P[2, 2] != 1:
            raise DatasetFormatError(f"{cam_file}: P_rect_0{cam} is not a rectified projection (non-finite, "
                                     f"focal lengths not > 0 or P[2, 2] not 1: {P.tolist()})")
    _require_rotation(calib.R_rect_00, cam_file, "R_rect_00")
    _require_rigid(calib.T_cam0_velo, drive.date_dir / kitti_raw.VELO_TO_CAM, "velodyne to camera")
    _require_rigid(calib.T_velo_imu, drive.date_dir / kitti_raw.IMU_TO_VELO, "IMU to velodyne")
    return calib


def _check_test_frame(drive: kitti_raw.KittiRawDrive, calib: kitti_raw.KittiCalib, frame: int, cam: int) -> None:
    """The image has the calibrated size; the LiDAR scan has points that project into it."""
    path = kitti_raw.image_path(drive.path, frame, cam)
    height, width = read_png(path, rgb=True).shape[:2]
    if (width, height) != calib.image_size[cam]:
        raise DatasetFormatError(f"{path}: image is {width}x{height}, but S_rect_0{cam} of "
                                 f"{drive.date_dir / kitti_raw.CAM_TO_CAM} says {calib.image_size[cam][0]}x"
                                 f"{calib.image_size[cam][1]}")
    scan = drive.velodyne(frame)
    if not np.count_nonzero(kitti_raw.project_velodyne(scan, calib, cam)):
        finite = int(np.isfinite(scan[:, :3]).all(axis=1).sum())
        raise DatasetFormatError(f"{kitti_raw.velodyne_path(drive.path, frame)}: no LiDAR point lands in the "
                                 f"image ({len(scan)} points, {finite} finite): no ground truth for this test frame")


def _check_kitti(root: Path) -> dict:
    train = _read_split(root, KITTI_TRAIN_SPLIT, "training split")
    test = _read_split(root, KITTI_TEST_SPLIT, "test split")
    for line, e in enumerate(train, start=1):  # self-supervision warps the neighbours t-1, t+1 into t
        for n in (e.frame - 1, e.frame + 1):
            if not kitti_raw.image_path(root / e.folder, n, e.cam).is_file():
                raise DatasetFormatError(f"{root / KITTI_TRAIN_SPLIT}: line {line}: neighbour frame {n} missing "
                                         f"({kitti_raw.image_path(root / e.folder, n, e.cam)})")
    drives: dict[str, tuple[kitti_raw.KittiRawDrive, kitti_raw.KittiCalib]] = {}
    for e in test:  # every test frame must have its calib, image and LiDAR scan intact
        if e.folder not in drives:
            drive = kitti_raw.KittiRawDrive.from_folder(root, e.folder)
            drives[e.folder] = drive, _require_usable_calib(drive)
        _check_test_frame(*drives[e.folder], e.frame, e.cam)
    first = train[0]
    read_png(kitti_raw.image_path(root / first.folder, first.frame, first.cam), rgb=True)
    return {"train_entries": len(train), "test_frames": len(test), "test_drives": len(drives)}


def _check_odometry(root: Path) -> dict:
    frames = 0
    for seq in range(11):
        s = kitti_odometry.KittiOdometrySequence(root, seq)
        ids = s.frame_ids()
        if not ids:
            raise DatasetFormatError(f"{kitti_odometry.sequence_dir(root, seq)}: no images in image_2")
        poses = s.poses()
        if len(poses) != len(ids):
            raise DatasetFormatError(
                f"{kitti_odometry.poses_path(root, seq)}: {len(poses)} poses for {len(ids)} images")
        s.calib  # noqa: B018
        s.image(ids[0])
        frames += len(ids)
    return {"sequences": 11, "frames": frames}


def _check_cityscapes(root: Path) -> dict:
    out = {}
    for split in ("train", "val"):
        r = cityscapes.CityscapesReader(root, split)
        if not len(r):
            raise DatasetFormatError(f"{root / 'leftImg8bit' / split}: no images")
        r.image(0), r.train_ids(0), r.depth(0)
        out[split] = len(r)
    return out


def _check_nyu(root: Path) -> dict:
    path = require_file(root / "nyu_depth_v2_labeled.mat", "NYUv2 labeled file")
    train, test = nyu_v2.read_nyu_splits(require_file(root / "splits.mat", "NYUv2 split file"))
    n = nyu_v2.nyu_labeled_count(path)
    nyu_v2.read_nyu_labeled(path, [0])
    return {"images": n, "train": len(train), "test": len(test)}


def _check_cifar(root: Path) -> dict:
    train = cifar10.read_cifar10(root, True)[1]
    test = cifar10.read_cifar10(root, False)[1]
    return {"train": len(train), "test": len(test), "classes": cifar10.read_label_names(root)}


def _check_robotcar(root: Path) -> dict:
    table = require_file(root / "traversals.csv", "traversal table (traversal,condition,role,paired_with)")
    with open(table, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or set(rows[0]) != {"traversal", "condition", "role", "paired_with"}:
        raise DatasetFormatError(f"{table}: expected the columns traversal,condition,role,paired_with")
    out = {}
    for row in rows:
        t = robotcar.RobotCarTraversal(require_dir(root / row["traversal"], "traversal"))
        stamps = t.timestamps()
        t.image(stamps[0])
        out[f"{row['condition']}-{row['role']}"] = len(stamps)
    return out


CHECKS = {"kitti": _check_kitti, "kitti_odometry": _check_odometry, "cityscapes": _check_cityscapes,
          "nyu_v2": _check_nyu, "cifar10": _check_cifar, "robotcar": _check_robotcar}


def _is_inside(path: Path, folder: Path) -> bool:
    return path.resolve().is_relative_to(folder.resolve())


def _refuse_to_delete_user_files(dataset: str, params: Params, out: Path) -> None:
    """This stage empties ``out``: refuse when that would remove files it did not write."""
    key = f"data.{dataset}_root"
    if params.data.is_synthetic(dataset):
        if out.is_dir() and any(out.iterdir()):
            manifest = out / MANIFEST
            try:
                source = json.loads(manifest.read_text()).get("source")
            except (OSError, ValueError, AttributeError):
                source = None
            if source not in ("synthetic", "real"):
                raise ConfigError(f"{key}: {out} holds files but no {MANIFEST} of an earlier prepare stage; this "
                                  f"stage would delete them to render the synthetic {dataset} there. Move them "
                                  f"elsewhere (a real dataset: then set {key} to its folder)")
    elif _is_inside(params.data.root(dataset), out):
        raise ConfigError(f"{key}: {params.data.root(dataset)} is inside {out}, the folder this stage empties; "
                          f"move the dataset elsewhere and set {key} to its new folder")


def prepare(dataset: str, params: Params) -> Path:
    """Render or check ``dataset``; return the path of the manifest written."""
    root = params.data.root(dataset)
    out = SYNTH_ROOT / dataset
    start = time.perf_counter()
    _refuse_to_delete_user_files(dataset, params, out)
    if params.data.is_synthetic(dataset):
        from depthcast.data.synth.datasets import render

        cfg = getattr(params.synth, dataset)
        summary = render(dataset, cfg, out, params.synth.seed, params.synth.workers)
        source, extra = "synthetic", {"config": cfg.model_dump(), "seed": params.synth.seed}
    else:
        summary = CHECKS[dataset](require_dir(root, f"{dataset} root (data.{dataset}_root)"))
        shutil.rmtree(out, ignore_errors=True)  # an earlier synthetic render is not this dataset
        out.mkdir(parents=True)
        source, extra = "real", {}
    # no timings in the manifest: it is a DVC output and must be identical on every rerun
    manifest = {"dataset": dataset, "stands_in_for": STANDS_IN_FOR[dataset], "source": source,
                "root": str(root), "summary": summary, **extra}
    path = atomic_write_json(out / MANIFEST, manifest)
    print(f"{dataset}: {source} data at {root} ready in {time.perf_counter() - start:.1f} s")
    return path
