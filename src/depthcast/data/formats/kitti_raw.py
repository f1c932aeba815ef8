"""KITTI raw: reader and writer of the original layout (Geiger et al., IJRR 2013).

Layout under a root folder::

    <date>/calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt
    <date>/<date>_drive_XXXX_sync/
        image_0N/data/%010d.png, image_0N/timestamps.txt     N = 0, 1 (grey), 2, 3 (colour L/R)
        velodyne_points/data/%010d.bin, velodyne_points/timestamps.txt   float32 x y z reflectance
        oxts/data/%010d.txt (30 fields), oxts/timestamps.txt, oxts/dataformat.txt
        proj_depth/groundtruth/image_0N/%010d.png     improved depth GT, uint16 metres*256, 0 invalid

Conventions: camera frames are OpenCV (x right, y down, z forward); velodyne and IMU frames are
x forward, y left, z up. Poses are 4x4 float64 arrays and ``T_a_b`` maps points from frame b to
frame a. Integer pixel indices (u, v) are pixel *centres*: a point projecting to u = 3.0 lies at
the centre of column 3.

Every reader failure raises :class:`DatasetFormatError` with a one-line message naming the file.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from depthcast.io import atomic_write, atomic_write_text

from .common import (
    DatasetFormatError,
    read_depth_png,
    read_png,
    require_dir,
    require_file,
    write_depth_png,
    write_png,
)

CAMS = (0, 1, 2, 3)  # 0/1 grey left/right, 2/3 colour left/right
SIDE_TO_CAM = {"l": 2, "r": 3}

CAM_TO_CAM = "calib_cam_to_cam.txt"
VELO_TO_CAM = "calib_velo_to_cam.txt"
IMU_TO_VELO = "calib_imu_to_velo.txt"
# Written into the calib files' ``calib_time:`` line (readers ignore it, as the community's do).
CALIB_TIME = "01-Jan-2000 00:00:00"

# OXTS / devkit constants (convertOxtsToPose, latToScale, latlonToMercator).
EARTH_RADIUS_M = 6378137.0
# Where the writer places frame 0 of a synthetic drive (Karlsruhe, where KITTI was recorded).
REF_LAT_DEG = 49.0
REF_LON_DEG = 8.4
REF_ALT_M = 110.0
GRAVITY_M_S2 = 9.81
# Timestamps given as float seconds are written relative to this instant, unless told otherwise.
SYNTH_START = np.datetime64("2011-09-26T12:00:00", "ns")

OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu",
    "ax", "ay", "az", "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu",
    "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode",
)  # fmt: skip
OXTS_INDEX = {name: i for i, name in enumerate(OXTS_FIELDS)}

_OXTS_DATAFORMAT = """\
lat:   latitude of the oxts-unit (deg)
lon:   longitude of the oxts-unit (deg)
alt:   altitude of the oxts-unit (m)
roll:  roll angle (rad),    0 = level, positive = left side up,      range: -pi   .. +pi
pitch: pitch angle (rad),   0 = level, positive = front down,        range: -pi/2 .. +pi/2
yaw:   heading (rad),       0 = east,  positive = counter clockwise, range: -pi   .. +pi
vn:    velocity towards north (m/s)
ve:    velocity towards east (m/s)
vf:    forward velocity, i.e. parallel to earth-surface (m/s)
vl:    leftward velocity, i.e. parallel to earth-surface (m/s)
vu:    upward velocity, i.e. perpendicular to earth-surface (m/s)
ax:    acceleration in x, i.e. in direction of vehicle front (m/s^2)
ay:    acceleration in y, i.e. in direction of vehicle left (m/s^2)
az:    acceleration in z, i.e. in direction of vehicle top (m/s^2)
af:    forward acceleration (m/s^2)
al:    leftward acceleration (m/s^2)
au:    upward acceleration (m/s^2)
wx:    angular rate around x (rad/s)
wy:    angular rate around y (rad/s)
wz:    angular rate around z (rad/s)
wf:    angular rate around forward axis (rad/s)
wl:    angular rate around leftward axis (rad/s)
wu:    angular rate around upward axis (rad/s)
pos_accuracy:  position accuracy (north/east in m)
vel_accuracy:  velocity accuracy (north/east in m/s)
navstat:       navigation status
numsats:       number of satellites tracked by primary GPS receiver
posmode:       position mode of primary GPS receiver
velmode:       velocity mode of primary GPS receiver
orimode:       orientation mode of primary GPS receiver
"""
# Constant fields of synthetic packets: accuracies, then the five integer status fields.
_OXTS_CONSTANTS = {"pos_accuracy": 0.02, "vel_accuracy": 0.02, "navstat": 4, "numsats": 10,
                   "posmode": 4, "velmode": 4, "orimode": 4}  # fmt: skip


# --------------------------------------------------------------------------------------------
# number formatting


def _fmt(x: float) -> str:
    """Shortest scientific notation that reads back to the same float64 (``7.215377e+02``)."""
    return np.format_float_scientific(float(x), unique=True, trim="0", exp_digits=2)


def _fmt_row(values: Iterable[float]) -> str:
    return " ".join(_fmt(v) for v in np.asarray(list(values), dtype=np.float64).ravel())


# --------------------------------------------------------------------------------------------
# paths


def drive_name(date: str, drive: int | str) -> str:
    """``("2011_09_26", 1)`` -> ``"2011_09_26_drive_0001_sync"``."""
    if not re.fullmatch(r"\d{4}_\d{2}_\d{2}", str(date)):
        raise ValueError(f"KITTI dates look like 2011_09_26, got {date!r}")
    if isinstance(drive, str):
        if not drive.isdigit():
            raise ValueError(f"drive numbers are digits, got {drive!r}")
        drive = int(drive)
    if not 0 <= int(drive) <= 9999:
        raise ValueError(f"drive numbers have at most 4 digits, got {drive}")
    return f"{date}_drive_{int(drive):04d}_sync"


def drive_folder(date: str, drive: int | str) -> str:
    """``("2011_09_26", 1)`` -> ``"2011_09_26/2011_09_26_drive_0001_sync"`` (the split-file folder)."""
    return f"{date}/{drive_name(date, drive)}"


def parse_drive_folder(folder: str) -> tuple[str, int]:
    """``"2011_09_26/2011_09_26_drive_0001_sync"`` -> ``("2011_09_26", 1)``; ValueError otherwise."""
    m = re.fullmatch(r"(\d{4}_\d{2}_\d{2})/(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync/?", str(folder))
    if not m or m.group(1) != m.group(2):
        raise ValueError(f"not a KITTI raw drive folder: {folder!r}")
    return m.group(1), int(m.group(3))


def side_to_cam(side: str) -> int:
    """Split-file side ``'l'`` -> colour camera 2, ``'r'`` -> 3."""
    try:
        return SIDE_TO_CAM[side]
    except KeyError:
        raise ValueError(f"side must be 'l' or 'r', got {side!r}") from None


def _check_cam(cam: int) -> int:
    if cam not in CAMS:
        raise ValueError(f"KITTI raw cameras are 0..3, got {cam!r}")
    return int(cam)


def _check_frame(frame: int) -> int:
    if isinstance(frame, bool) or int(frame) != frame or frame < 0:
        raise ValueError(f"frame indices are non-negative integers, got {frame!r}")
    return int(frame)


def image_path(drive_dir: str | Path, frame: int, cam: int = 2) -> Path:
    """``<drive>/image_0<cam>/data/%010d.png``."""
    return Path(drive_dir) / f"image_{_check_cam(cam):02d}" / "data" / f"{_check_frame(frame):010d}.png"


def velodyne_path(drive_dir: str | Path, frame: int) -> Path:
    """``<drive>/velodyne_points/data/%010d.bin``."""
    return Path(drive_dir) / "velodyne_points" / "data" / f"{_check_frame(frame):010d}.bin"


def oxts_path(drive_dir: str | Path, frame: int) -> Path:
    """``<drive>/oxts/data/%010d.txt``."""
    return Path(drive_dir) / "oxts" / "data" / f"{_check_frame(frame):010d}.txt"


def depth_gt_path(drive_dir: str | Path, frame: int, cam: int = 2) -> Path:
    """``<drive>/proj_depth/groundtruth/image_0<cam>/%010d.png`` (improved GT, as monodepth2 expects)."""
    folder = Path(drive_dir) / "proj_depth" / "groundtruth" / f"image_{_check_cam(cam):02d}"
    return folder / f"{_check_frame(frame):010d}.png"


# --------------------------------------------------------------------------------------------
# calibration


def _parse_key_values(path: Path) -> dict[str, list[str]]:
    """``key: v v v`` lines -> {key: tokens}; blank lines skipped."""
    path = require_file(path, "calibration file")
    entries: dict[str, list[str]] = {}
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetFormatError(f"{path}: unreadable calibration file ({e.__class__.__name__})") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise DatasetFormatError(f"{path}:{lineno}: expected 'key: values', got {line.strip()[:40]!r}")
        entries[key.strip()] = value.split()
    return entries


def _numbers(path: Path, entries: dict[str, list[str]], key: str, count: int) -> np.ndarray:
    if key not in entries:
        raise DatasetFormatError(f"{path}: key {key!r} missing")
    tokens = entries[key]
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        raise DatasetFormatError(f"{path}: key {key!r} is not numeric") from None
    if values.size != count:
        raise DatasetFormatError(f"{path}: key {key!r} needs {count} numbers, got {values.size}")
    return values


def read_calib_file(path: str | Path) -> dict[str, np.ndarray]:
    """All numeric entries of a KITTI ``key: v v v`` file as float64 vectors (``calib_time`` skipped).

    The same dictionary as the community's ``read_calib_file``; keys whose value is not numeric
    are left out.
    """
    path = Path(path)
    out = {}
    for key, tokens in _parse_key_values(path).items():
        try:
            out[key] = np.array([float(t) for t in tokens], dtype=np.float64)
        except ValueError:
            continue
    return out


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64).reshape(3, 3)
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def projection_intrinsics(P: np.ndarray) -> np.ndarray:
    """3x3 intrinsics K of a rectified projection matrix P = K [I | t] (3x4)."""
    return np.array(P, dtype=np.float64)[:, :3].copy()


def projection_offset(P: np.ndarray) -> np.ndarray:
    """Offset t (3,) of the camera of P = K [I | t] from the rectified reference camera:
    X_cam = X_ref + t, t = K^-1 P[:, 3]."""
    P = np.asarray(P, dtype=np.float64)
    return np.linalg.solve(P[:, :3], P[:, 3])


def stereo_baseline(P_left: np.ndarray, P_right: np.ndarray) -> float:
    """Baseline (metres) between two rectified cameras, positive when the right one is to the right."""
    return float(projection_offset(P_left)[0] - projection_offset(P_right)[0])


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (or a stack (..., 4, 4)): [R t]^-1 = [R^T  -R^T t]."""
    T = np.asarray(T, dtype=np.float64)
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _as4x4(T: np.ndarray, what: str) -> np.ndarray:
    T = np.array(T, dtype=np.float64)
    if T.shape == (3, 4):
        T = np.vstack([T, [0.0, 0.0, 0.0, 1.0]])
    if T.shape != (4, 4):
        raise ValueError(f"{what} must be 4x4 (or 3x4), got {T.shape}")
    return T


@dataclass(eq=False)
class KittiCalib:
    """What the pipeline needs from a KITTI raw date's three calibration files.

    - ``P_rect[cam]``: 3x4 projection of rectified camera ``cam`` (``P_rect_0N``); maps points in
      the *rectified camera-0* frame to pixels, ``P = K [I | t]`` with ``t`` the camera's offset.
      Cameras 2 and 3 are required, 0 and 1 optional.
    - ``image_size[cam]``: rectified image size ``(W, H)`` in pixels (``S_rect_0N``).
    - ``R_rect_00``: 3x3 rotation from (unrectified) camera 0 to rectified camera 0.
    - ``T_cam0_velo``: 4x4 velodyne -> camera 0 (``calib_velo_to_cam.txt`` R, T), metres.
    - ``T_velo_imu``: 4x4 IMU -> velodyne (``calib_imu_to_velo.txt`` R, T), metres.
    - ``extra``: the other ``calib_cam_to_cam.txt`` entries (S_xx, K_xx, D_xx, R_xx, T_xx,
      R_rect_xx, corner_dist, ...), kept so that a file read and written again is unchanged;
      :func:`write_calib` derives consistent values for any that are absent.
    """

    P_rect: dict[int, np.ndarray]
    image_size: dict[int, tuple[int, int]]
    R_rect_00: np.ndarray
    T_cam0_velo: np.ndarray
    T_velo_imu: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.P_rect = {int(c): np.array(P, dtype=np.float64).reshape(3, 4) for c, P in self.P_rect.items()}
        self.image_size = {int(c): (int(s[0]), int(s[1])) for c, s in self.image_size.items()}
        for cam in (2, 3):
            if cam not in self.P_rect or cam not in self.image_size:
                raise ValueError(f"KittiCalib needs P_rect and image_size of camera {cam}")
        if set(self.P_rect) != set(self.image_size) or not set(self.P_rect) <= set(CAMS):
            raise ValueError("KittiCalib: P_rect and image_size must cover the same cameras among 0..3")
        self.R_rect_00 = np.array(self.R_rect_00, dtype=np.float64).reshape(3, 3)
        self.T_cam0_velo = _as4x4(self.T_cam0_velo, "T_cam0_velo")
        self.T_velo_imu = _as4x4(self.T_velo_imu, "T_velo_imu")
        self.extra = {str(k): np.array(v, dtype=np.float64).ravel() for k, v in self.extra.items()}

    @classmethod
    def from_rig(
        cls,
        K: np.ndarray,
        image_size: tuple[int, int],
        baseline_m: float,
        T_cam0_velo: np.ndarray,
        T_velo_imu: np.ndarray,
    ) -> KittiCalib:
        """An ideal rectified stereo rig: colour cam 2 at the rectified cam-0 position
        (``P_rect_02 = K [I | 0]``), cam 3 ``baseline_m`` to its right
        (``P_rect_03 = K [I | (-fx*b, 0, 0)]``), ``R_rect_00 = I``; grey cams 0/1 = cams 2/3.

        ``K``: 3x3 intrinsics in pixels; ``image_size``: (W, H); ``T_cam0_velo``: velo -> cam 0;
        ``T_velo_imu``: IMU -> velo.
        """
        K = np.array(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.allclose(K[2], [0.0, 0.0, 1.0]):
            raise ValueError(f"K must be 3x3 with last row (0, 0, 1), got {K.tolist()}")
        left = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
        right = K @ np.hstack([np.eye(3), np.array([[-float(baseline_m)], [0.0], [0.0]])])
        size = (int(image_size[0]), int(image_size[1]))
        return cls(
            P_rect={0: left, 1: right, 2: left, 3: right},
            image_size={c: size for c in CAMS},
            R_rect_00=np.eye(3),
            T_cam0_velo=T_cam0_velo,
            T_velo_imu=T_velo_imu,
        )

    def K(self, cam: int = 2) -> np.ndarray:
        """3x3 intrinsics of rectified camera ``cam`` (pixels)."""
        return projection_intrinsics(self.P_rect[_check_cam(cam)])

    def offset(self, cam: int = 2) -> np.ndarray:
        """Position offset t (3,) of rectified camera ``cam``: X_cam = X_rect0 + t."""
        return projection_offset(self.P_rect[_check_cam(cam)])

    @property
    def baseline_m(self) -> float:
        """Stereo baseline between colour cameras 2 and 3 (metres, positive: 3 is right of 2)."""
        return stereo_baseline(self.P_rect[2], self.P_rect[3])

    def T_cam_velo(self, cam: int = 2) -> np.ndarray:
        """4x4 velodyne -> rectified camera ``cam`` (so that ``P_rect = K [I|0] T_cam_velo`` on velo points)."""
        T_cam_rect0 = _rigid(np.eye(3), self.offset(cam))
        return T_cam_rect0 @ _rigid(self.R_rect_00, np.zeros(3)) @ self.T_cam0_velo

    def T_cam_imu(self, cam: int = 2) -> np.ndarray:
        """4x4 IMU -> rectified camera ``cam``."""
        return self.T_cam_velo(cam) @ self.T_velo_imu

    def P_velo_to_image(self, cam: int = 2) -> np.ndarray:
        """3x4 ``P_rect_cam @ R_rect_00 (4x4) @ T_cam0_velo``: homogeneous velo points -> (u*z, v*z, z)."""
        return self.P_rect[_check_cam(cam)] @ _rigid(self.R_rect_00, np.zeros(3)) @ self.T_cam0_velo


def write_calib(date_dir: str | Path, calib: KittiCalib) -> None:
    """Write the three calibration files of a date folder (exact: floats in shortest round-trip form)."""
    date_dir = Path(date_dir)
    extra = dict(calib.extra)
    lines = [f"calib_time: {CALIB_TIME}", f"corner_dist: {_fmt_row(extra.pop('corner_dist', [9.95e-02]))}"]
    for cam in CAMS:
        # cameras 0/1 are optional in memory, but real files always have all four
        src = cam if cam in calib.P_rect else cam + 2
        P, size = calib.P_rect[src], calib.image_size[src]
        xx = f"{cam:02d}"
        K = P[:, :3]
        R_rect = calib.R_rect_00 if cam == 0 else extra.get(f"R_rect_{xx}", calib.R_rect_00)
        defaults = {
            f"S_{xx}": size,
            f"K_{xx}": K,
            f"D_{xx}": np.zeros(5),
            f"R_{xx}": np.eye(3),
            f"T_{xx}": np.linalg.solve(K, P[:, 3]),
        }
        for key, value in defaults.items():
            lines.append(f"{key}: {_fmt_row(extra.pop(key, value))}")
        for key in (f"R_rect_{xx}", f"S_rect_{xx}", f"P_rect_{xx}"):
            extra.pop(key, None)
        lines.append(f"S_rect_{xx}: {_fmt_row(size)}")
        lines.append(f"R_rect_{xx}: {_fmt_row(R_rect)}")
        lines.append(f"P_rect_{xx}: {_fmt_row(P)}")
    lines += [f"{key}: {_fmt_row(value)}" for key, value in extra.items()]
    atomic_write_text(date_dir / CAM_TO_CAM, "\n".join(lines) + "\n")

    T = calib.T_cam0_velo
    velo = [f"calib_time: {CALIB_TIME}", f"R: {_fmt_row(T[:3, :3])}", f"T: {_fmt_row(T[:3, 3])}",
            f"delta_f: {_fmt_row([0, 0])}", f"delta_c: {_fmt_row([0, 0])}"]  # fmt: skip
    atomic_write_text(date_dir / VELO_TO_CAM, "\n".join(velo) + "\n")
    T = calib.T_velo_imu
    imu = [f"calib_time: {CALIB_TIME}", f"R: {_fmt_row(T[:3, :3])}", f"T: {_fmt_row(T[:3, 3])}"]
    atomic_write_text(date_dir / IMU_TO_VELO, "\n".join(imu) + "\n")


def read_calib(date_dir: str | Path) -> KittiCalib:
    """Read ``<date>/calib_{cam_to_cam,velo_to_cam,imu_to_velo}.txt`` (real or written here)."""
    date_dir = require_dir(date_dir, "KITTI raw date folder")
    path = date_dir / CAM_TO_CAM
    entries = _parse_key_values(path)
    P_rect, sizes = {}, {}
    for cam in CAMS:
        xx = f"{cam:02d}"
        if cam in (2, 3) or f"P_rect_{xx}" in entries:
            P_rect[cam] = _numbers(path, entries, f"P_rect_{xx}", 12).reshape(3, 4)
            size = _numbers(path, entries, f"S_rect_{xx}", 2)
            if np.any(size != np.round(size)) or np.any(size <= 0):
                raise DatasetFormatError(f"{path}: key 'S_rect_{xx}' is not a positive integer size")
            sizes[cam] = (int(size[0]), int(size[1]))
    R_rect_00 = _numbers(path, entries, "R_rect_00", 9).reshape(3, 3)
    used = {f"{p}_{c:02d}" for c in P_rect for p in ("P_rect", "S_rect")} | {"R_rect_00", "calib_time"}
    extra = {}
    for key in entries:
        if key not in used:
            try:
                extra[key] = np.array([float(t) for t in entries[key]], dtype=np.float64)
            except ValueError:
                continue

    transforms = []
    for name in (VELO_TO_CAM, IMU_TO_VELO):
        p = date_dir / name
        e = _parse_key_values(p)
        transforms.append(_rigid(_numbers(p, e, "R", 9), _numbers(p, e, "T", 3)))
    return KittiCalib(P_rect, sizes, R_rect_00, transforms[0], transforms[1], extra)


# --------------------------------------------------------------------------------------------
# velodyne


def write_velodyne(path: str | Path, points: np.ndarray) -> Path:
    """Write an (N, 4) cloud (x, y, z metres in the velodyne frame, reflectance) as little-endian float32."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f"{path}: velodyne points must be (N, 4), got {points.shape}")
    data = np.ascontiguousarray(points, dtype="<f4").tobytes()
    return atomic_write(path, lambda f: f.write(data))


def read_velodyne(path: str | Path) -> np.ndarray:
    """(N, 4) float32 x, y, z (metres, velodyne frame), reflectance; a size not a multiple of 16 bytes raises."""
    path = require_file(path, "velodyne scan")
    size = path.stat().st_size
    if size % 16:
        raise DatasetFormatError(f"{path}: truncated velodyne scan ({size} bytes, not a multiple of 16)")
    return np.fromfile(path, dtype="<f4").astype(np.float32, copy=False).reshape(-1, 4)


def project_velodyne(
    points: np.ndarray,
    calib: KittiCalib,
    cam: int = 2,
    image_size: tuple[int, int] | None = None,
    *,
    matlab_offset: bool = False,
    depth: str = "camera",
) -> np.ndarray:
    """Sparse depth map (H, W) float32 metres (0 = no point) of a velodyne cloud in camera ``cam``.

    The projection of monodepth2's ``generate_depth_map``: ``P_rect_cam @ R_rect_00 @ T_cam0_velo``
    on homogeneous points, keep points with velo x > 0 (in front of the car; also camera z > 0),
    divide by camera z, ``np.round`` to the nearest pixel (ties to even, like numpy), keep those
    inside the image, and on a pixel hit by several points keep the smallest depth.

    ``depth`` is the value stored: ``"camera"`` (default) the third row of that projection, the
    camera's z; ``"forward"`` the point's forward distance in the LiDAR frame (velo x), which is
    what the community's ground-truth export stores (monodepth2 ``export_gt_depth.py`` calls
    ``generate_depth_map(..., vel_depth=True)``). On the KITTI rig the two differ by about 0.27 m,
    the LiDAR sitting behind the cameras.

    ``matlab_offset=True`` also subtracts 1 from u and v after rounding, as the community code
    does (a carry-over from MATLAB's 1-based indices). The default is False because our pixels
    are indexed at their centres (a point projecting to u = 3.0 belongs to column 3); with the
    offset the projected GT is shifted one pixel up and left of the image content.
    ``image_size`` (W, H) defaults to the calibration's ``S_rect`` of ``cam``.
    """
    if depth not in ("camera", "forward"):
        raise ValueError(f"depth must be 'camera' or 'forward', got {depth!r}")
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"velodyne points must be (N, 3+), got {points.shape}")
    W, H = calib.image_size[_check_cam(cam)] if image_size is None else image_size
    xyz = points[:, :3].astype(np.float64)
    xyz = xyz[np.isfinite(xyz).all(axis=1) & (xyz[:, 0] > 0)]
    proj = np.hstack([xyz, np.ones((len(xyz), 1))]) @ calib.P_velo_to_image(cam).T
    z = proj[:, 2]
    proj, z, forward = proj[z > 0], z[z > 0], xyz[z > 0, 0]
    value = z if depth == "camera" else forward
    u = np.round(proj[:, 0] / z)
    v = np.round(proj[:, 1] / z)
    if matlab_offset:
        u, v = u - 1, v - 1
    inside = (u >= 0) & (v >= 0) & (u < W) & (v < H)
    flat = v[inside].astype(np.int64) * W + u[inside].astype(np.int64)
    nearest = np.full(H * W, np.inf)
    np.minimum.at(nearest, flat, value[inside])
    nearest[np.isinf(nearest)] = 0.0
    return nearest.reshape(H, W).astype(np.float32)


# --------------------------------------------------------------------------------------------
# improved depth ground truth


def write_depth_gt(drive_dir: str | Path, frame: int, depth: np.ndarray, cam: int = 2) -> Path:
    """Write the improved depth GT of a frame: (H, W) metres, 0/non-finite = invalid (uint16 metres*256)."""
    return write_depth_png(depth_gt_path(drive_dir, frame, cam), depth)


def read_depth_gt(drive_dir: str | Path, frame: int, cam: int = 2) -> np.ndarray:
    """Improved depth GT of a frame: (H, W) float32 metres, 0 where invalid; missing file raises."""
    return read_depth_png(require_file(depth_gt_path(drive_dir, frame, cam), "improved depth ground truth"))


# --------------------------------------------------------------------------------------------
# timestamps


def to_datetime64(times: Sequence | np.ndarray, start: np.datetime64 | str | None = None) -> np.ndarray:
    """datetime64[ns] array from datetime64 values, or from float seconds after ``start`` (default SYNTH_START)."""
    times = np.asarray(times)
    if np.issubdtype(times.dtype, np.datetime64):
        return times.astype("datetime64[ns]")
    start = SYNTH_START if start is None else np.datetime64(start, "ns")
    seconds = times.astype(np.float64)
    if not np.isfinite(seconds).all():
        raise ValueError("timestamps must be finite")
    return start + np.round(seconds * 1e9).astype(np.int64).astype("timedelta64[ns]")


def write_timestamps(path: str | Path, times: Sequence | np.ndarray, start: np.datetime64 | str | None = None) -> Path:
    """One line per frame, ``2011-09-26 13:02:25.964389445`` (ns); float seconds count from ``start``."""
    stamps = to_datetime64(times, start)
    lines = [str(t).replace("T", " ") for t in stamps]
    return atomic_write_text(path, "".join(line + "\n" for line in lines))


def read_timestamps(path: str | Path) -> np.ndarray:
    """(N,) datetime64[ns], one per line of a KITTI raw ``timestamps.txt``."""
    path = require_file(path, "timestamps file")
    out = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        text = line.strip()
        if not re.fullmatch(r"\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2}(\.\d{1,9})?", text):
            raise DatasetFormatError(f"{path}:{lineno}: not a timestamp 'YYYY-MM-DD HH:MM:SS.fffffffff': {text[:40]!r}")
        try:
            out.append(np.datetime64(text.replace(" ", "T"), "ns"))
        except ValueError:
            raise DatasetFormatError(f"{path}:{lineno}: invalid timestamp {text!r}") from None
    return np.array(out, dtype="datetime64[ns]")


def timestamps_to_seconds(stamps: np.ndarray) -> np.ndarray:
    """(N,) float64 seconds since the first timestamp."""
    stamps = np.asarray(stamps, dtype="datetime64[ns]")
    if stamps.size == 0:
        return np.zeros(0)
    return (stamps - stamps[0]).astype(np.int64) / 1e9


# --------------------------------------------------------------------------------------------
# OXTS


def lat_to_scale(lat_deg: float) -> float:
    """Mercator scale of the devkit: cos(lat * pi / 180)."""
    return math.cos(lat_deg * math.pi / 180.0)


def latlon_to_mercator(lat_deg, lon_deg, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Devkit ``latlonToMercator``: (mx, my) metres = (s r lon pi/180, s r log tan((90 + lat) pi / 360))."""
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    mx = scale * lon * np.pi * EARTH_RADIUS_M / 180.0
    my = scale * EARTH_RADIUS_M * np.log(np.tan((90.0 + lat) * np.pi / 360.0))
    return mx, my


def mercator_to_latlon(mx, my, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`latlon_to_mercator` (degrees)."""
    mx = np.asarray(mx, dtype=np.float64)
    my = np.asarray(my, dtype=np.float64)
    lon = mx * 180.0 / (np.pi * EARTH_RADIUS_M * scale)
    lat = np.arctan(np.exp(my / (scale * EARTH_RADIUS_M))) * 360.0 / np.pi - 90.0
    return lat, lon


def rotation_zyx(roll, pitch, yaw) -> np.ndarray:
    """(..., 3, 3) R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (OXTS convention, radians): IMU -> world (x E, y N, z up)."""
    roll, pitch, yaw = (np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    R = np.empty(np.broadcast(roll, pitch, yaw).shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def euler_zyx(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) radians with R = Rz(yaw) Ry(pitch) Rx(roll); pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=np.float64)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return roll, pitch, yaw


def oxts_to_poses(oxts: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_imu0_imui from OXTS packets (N, 30), exactly as the devkit's ``convertOxtsToPose``.

    Mercator scale s = cos(lat_0) from the FIRST packet, t = (s r lon pi/180,
    s r log tan((90 + lat) pi / 360), alt), R = Rz(yaw) Ry(pitch) Rx(roll), and every pose is
    expressed relative to the first one: ``inv(T_0) @ T_i`` (so the first is the identity).
    The frame is the IMU's (x forward, y left, z up) at frame 0.
    """
    oxts = np.asarray(oxts, dtype=np.float64)
    if oxts.ndim != 2 or oxts.shape[1] < 6 or len(oxts) == 0:
        raise ValueError(f"oxts must be (N, 30) with N >= 1, got {oxts.shape}")
    scale = lat_to_scale(oxts[0, 0])
    mx, my = latlon_to_mercator(oxts[:, 0], oxts[:, 1], scale)
    T = np.zeros((len(oxts), 4, 4))
    T[:, :3, :3] = rotation_zyx(oxts[:, 3], oxts[:, 4], oxts[:, 5])
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = mx, my, oxts[:, 2]
    T[:, 3, 3] = 1.0
    return invert_rigid(T[0]) @ T


def _gradient(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    if len(t) < 2:
        return np.zeros_like(values)
    return np.gradient(values, t, axis=0)


def poses_to_oxts(
    T_world_imu: np.ndarray,
    times_s: np.ndarray,
    velocities: np.ndarray | None = None,
    *,
    ref_lat_deg: float = REF_LAT_DEG,
    ref_lon_deg: float = REF_LON_DEG,
    ref_alt_m: float = REF_ALT_M,
) -> np.ndarray:
    """(N, 30) OXTS packets whose :func:`oxts_to_poses` is ``inv(T_world_imu[0]) @ T_world_imu[i]``.

    ``T_world_imu``: (N, 4, 4) IMU -> world, world x east, y north, z up (origin arbitrary);
    ``times_s``: (N,) strictly increasing seconds; ``velocities``: (N, 3) world-frame m/s of the
    IMU, central finite differences of the positions when None. Frame 0 is placed at
    (``ref_lat_deg``, ``ref_lon_deg``, ``ref_alt_m``) and world offsets are laid out in that
    latitude's Mercator metres, so the devkit reads the trajectory back exactly.

    Derived fields: vn/ve (world), vf/vl/vu in the heading frame (level, rotated by yaw, as the
    OXTS defines them), accelerations as an accelerometer measures them (specific force,
    including +g up; ax/ay/az IMU frame, af/al/au heading frame), angular rates (wx/wy/wz IMU
    frame, wf/wl/wu heading frame), all by finite differences; the rest are constants.
    """
    T = np.asarray(T_world_imu, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) == 0:
        raise ValueError(f"T_world_imu must be (N, 4, 4) with N >= 1, got {T.shape}")
    t = np.asarray(times_s, dtype=np.float64).ravel()
    if t.shape != (len(T),) or (len(t) > 1 and np.any(np.diff(t) <= 0)):
        raise ValueError("times_s must be (N,) strictly increasing seconds")
    R = T[:, :3, :3]
    # float32-composed poses pass; their non-orthonormality (<= 1e-6) becomes a rotation error of that size
    if np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max() > 1e-6 or np.any(np.linalg.det(R) <= 0):
        raise ValueError("T_world_imu rotations must be orthonormal (to 1e-6) and proper")
    p = T[:, :3, 3]
    scale = lat_to_scale(ref_lat_deg)
    mx0, my0 = latlon_to_mercator(ref_lat_deg, ref_lon_deg, scale)
    d = p - p[0]
    lat, lon = mercator_to_latlon(mx0 + d[:, 0], my0 + d[:, 1], scale)
    lat[0], lon[0] = ref_lat_deg, ref_lon_deg  # frame 0 sets the scale: keep it exactly
    roll, pitch, yaw = euler_zyx(R)

    v = _gradient(p, t) if velocities is None else np.asarray(velocities, dtype=np.float64)
    if v.shape != (len(T), 3):
        raise ValueError(f"velocities must be (N, 3), got {v.shape}")
    Rz = rotation_zyx(np.zeros_like(yaw), np.zeros_like(yaw), yaw)  # heading frame -> world
    RzT, Rt = np.swapaxes(Rz, 1, 2), np.swapaxes(R, 1, 2)
    v_heading = np.einsum("nij,nj->ni", RzT, v)
    force = _gradient(v, t) + np.array([0.0, 0.0, GRAVITY_M_S2])
    Omega = Rt @ _gradient(R, t)  # skew(omega_body) to first order
    w_body = 0.5 * np.stack([Omega[:, 2, 1] - Omega[:, 1, 2], Omega[:, 0, 2] - Omega[:, 2, 0],
                             Omega[:, 1, 0] - Omega[:, 0, 1]], axis=1)  # fmt: skip
    w_world = np.einsum("nij,nj->ni", R, w_body)

    out = np.zeros((len(T), len(OXTS_FIELDS)))
    cols = {
        "lat": lat, "lon": lon, "alt": ref_alt_m + d[:, 2], "roll": roll, "pitch": pitch, "yaw": yaw,
        "vn": v[:, 1], "ve": v[:, 0], "vf": v_heading[:, 0], "vl": v_heading[:, 1], "vu": v_heading[:, 2],
    }  # fmt: skip
    for name, value in cols.items():
        out[:, OXTS_INDEX[name]] = value
    i = OXTS_INDEX
    out[:, i["ax"] : i["az"] + 1] = np.einsum("nij,nj->ni", Rt, force)
    out[:, i["af"] : i["au"] + 1] = np.einsum("nij,nj->ni", RzT, force)
    out[:, i["wx"] : i["wz"] + 1] = w_body
    out[:, i["wf"] : i["wu"] + 1] = np.einsum("nij,nj->ni", RzT, w_world)
    for name, value in _OXTS_CONSTANTS.items():
        out[:, OXTS_INDEX[name]] = value
    return out


def _oxts_line(packet: np.ndarray) -> str:
    floats = [repr(float(x)) for x in packet[:25]]
    ints = [str(int(round(x))) for x in packet[25:]]
    return " ".join(floats + ints) + "\n"


def write_oxts_packets(drive_dir: str | Path, oxts: np.ndarray, timestamps: Sequence | np.ndarray,
                       start: np.datetime64 | str | None = None) -> None:  # fmt: skip
    """Write raw (N, 30) packets as ``oxts/data/%010d.txt`` + ``timestamps.txt`` + ``dataformat.txt``."""
    oxts = np.asarray(oxts, dtype=np.float64)
    if oxts.ndim != 2 or oxts.shape[1] != len(OXTS_FIELDS):
        raise ValueError(f"oxts packets must be (N, 30), got {oxts.shape}")
    if len(timestamps) != len(oxts):
        raise ValueError(f"{len(oxts)} oxts packets but {len(timestamps)} timestamps")
    drive_dir = Path(drive_dir)
    for frame, packet in enumerate(oxts):
        atomic_write_text(oxts_path(drive_dir, frame), _oxts_line(packet))
    write_timestamps(drive_dir / "oxts" / "timestamps.txt", timestamps, start)
    atomic_write_text(drive_dir / "oxts" / "dataformat.txt", _OXTS_DATAFORMAT)


def write_oxts(
    drive_dir: str | Path,
    T_world_imu: np.ndarray,
    timestamps: Sequence | np.ndarray,
    velocities: np.ndarray | None = None,
    *,
    start: np.datetime64 | str | None = None,
    ref_lat_deg: float = REF_LAT_DEG,
    ref_lon_deg: float = REF_LON_DEG,
    ref_alt_m: float = REF_ALT_M,
) -> np.ndarray:
    """Write a drive's OXTS from IMU poses (see :func:`poses_to_oxts`); returns the (N, 30) packets.

    ``timestamps``: datetime64 values or float seconds after ``start`` (default SYNTH_START).
    """
    stamps = to_datetime64(timestamps, start)
    seconds = (stamps - stamps[0]).astype(np.int64) / 1e9 if len(stamps) else np.zeros(0)
    oxts = poses_to_oxts(T_world_imu, seconds, velocities,
                         ref_lat_deg=ref_lat_deg, ref_lon_deg=ref_lon_deg, ref_alt_m=ref_alt_m)  # fmt: skip
    write_oxts_packets(drive_dir, oxts, stamps)
    return oxts


def read_oxts_packet(path: str | Path) -> np.ndarray:
    """One ``oxts/data/%010d.txt`` -> (30,) float64."""
    path = require_file(path, "oxts packet")
    tokens = path.read_text(encoding="utf-8", errors="replace").split()
    if len(tokens) != len(OXTS_FIELDS):
        raise DatasetFormatError(f"{path}: oxts packet needs {len(OXTS_FIELDS)} numbers, got {len(tokens)}")
    try:
        return np.array([float(x) for x in tokens], dtype=np.float64)
    except ValueError:
        raise DatasetFormatError(f"{path}: oxts packet is not numeric") from None


def _frame_files(folder: Path, suffix: str, what: str) -> list[int]:
    folder = require_dir(folder, what)
    frames = sorted(int(p.stem) for p in folder.glob(f"*{suffix}") if p.stem.isdigit())
    return frames


def read_oxts(drive_dir: str | Path) -> np.ndarray:
    """(N, 30) float64 packets of ``oxts/data/``, row i = frame i (frames must be 0..N-1)."""
    folder = Path(drive_dir) / "oxts" / "data"
    frames = _frame_files(folder, ".txt", "oxts folder")
    if not frames:
        raise DatasetFormatError(f"{folder}: no oxts packets")
    for expected, frame in enumerate(frames):
        if frame != expected:
            raise DatasetFormatError(f"{oxts_path(drive_dir, expected)}: oxts packet missing")
    return np.stack([read_oxts_packet(oxts_path(drive_dir, f)) for f in frames])


# --------------------------------------------------------------------------------------------
# split files


class SplitEntry(NamedTuple):
    """One split line: drive folder (``2011_09_26/2011_09_26_drive_0001_sync``), frame, side l|r."""

    folder: str
    frame: int
    side: str

    @property
    def cam(self) -> int:
        return side_to_cam(self.side)


def write_split(path: str | Path, entries: Iterable[tuple[str, int, str]]) -> Path:
    """Lines ``<folder> <frame %010d> <l|r>`` (monodepth2's ``test_files.txt`` style)."""
    lines = []
    for folder, frame, side in entries:
        side_to_cam(side)
        if not folder or any(c.isspace() for c in str(folder)):
            raise ValueError(f"split folders cannot be empty or contain spaces: {folder!r}")
        lines.append(f"{folder} {_check_frame(frame):010d} {side}\n")
    return atomic_write_text(path, "".join(lines))


def read_split(path: str | Path, root: str | Path | None = None, *, image_ext: str = ".png") -> list[SplitEntry]:
    """Split entries; ``<folder> <frame>`` without a side means ``'l'``.

    With ``root``, each line's image ``root/<folder>/image_0{2|3}/data/%010d<image_ext>`` must exist,
    or the error names the split file, the line number and the missing image.
    """
    path = require_file(path, "split file")
    entries = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) not in (2, 3) or not tokens[1].isdigit() or (len(tokens) == 3 and tokens[2] not in SIDE_TO_CAM):
            raise DatasetFormatError(f"{path}:{lineno}: expected '<folder> <frame> [l|r]', got {line.strip()[:60]!r}")
        entry = SplitEntry(tokens[0], int(tokens[1]), tokens[2] if len(tokens) == 3 else "l")
        if root is not None:
            image = image_path(Path(root) / entry.folder, entry.frame, entry.cam).with_suffix(image_ext)
            if not image.is_file():
                raise DatasetFormatError(f"{path}:{lineno}: names a frame that does not exist ({image} not found)")
        entries.append(entry)
    return entries


# --------------------------------------------------------------------------------------------
# drive-level reader and writer


class KittiRawDrive:
    """Reader of one drive ``<root>/<date>/<date>_drive_XXXX_sync`` (real or synthetic)."""

    side_to_cam = staticmethod(side_to_cam)

    def __init__(self, root: str | Path, date: str, drive: int | str) -> None:
        self.root = Path(root)
        self.date = date
        self.name = drive_name(date, drive)
        self.drive = int(drive)
        self.date_dir = require_dir(self.root / date, "KITTI raw date folder")
        self.path = require_dir(self.date_dir / self.name, "KITTI raw drive folder")
        self._calib: KittiCalib | None = None

    @classmethod
    def from_folder(cls, root: str | Path, folder: str) -> KittiRawDrive:
        """From a split-file folder ``2011_09_26/2011_09_26_drive_0001_sync``."""
        try:
            date, drive = parse_drive_folder(folder)
        except ValueError as e:
            raise DatasetFormatError(str(e)) from None
        return cls(root, date, drive)

    @property
    def folder(self) -> str:
        return f"{self.date}/{self.name}"

    @property
    def calib(self) -> KittiCalib:
        if self._calib is None:
            self._calib = read_calib(self.date_dir)
        return self._calib

    def K(self, cam: int = 2) -> np.ndarray:
        """3x3 rectified intrinsics of camera ``cam`` (pixels, full-resolution image)."""
        return self.calib.K(cam)

    def frame_ids(self, cam: int = 2) -> list[int]:
        """Sorted frame indices present in ``image_0<cam>/data``."""
        return _frame_files(self.path / f"image_{_check_cam(cam):02d}" / "data", ".png", "image folder")

    def image(self, frame: int, cam: int = 2) -> np.ndarray:
        """(H, W, 3) uint8 RGB for colour cams 2/3; (H, W) uint8 for grey cams 0/1."""
        return read_png(image_path(self.path, frame, cam), rgb=cam in (2, 3))

    def velodyne(self, frame: int) -> np.ndarray:
        """(N, 4) float32 x, y, z (metres, velodyne frame), reflectance."""
        return read_velodyne(velodyne_path(self.path, frame))

    def lidar_depth(self, frame: int, cam: int = 2, *, matlab_offset: bool = False,
                    depth: str = "camera") -> np.ndarray:
        """(H, W) float32 metres, the scan projected into camera ``cam`` (see :func:`project_velodyne`)."""
        return project_velodyne(self.velodyne(frame), self.calib, cam, matlab_offset=matlab_offset, depth=depth)

    def has_depth_gt(self, frame: int, cam: int = 2) -> bool:
        return depth_gt_path(self.path, frame, cam).is_file()

    def depth_gt(self, frame: int, cam: int = 2) -> np.ndarray:
        """(H, W) float32 metres improved GT (0 = invalid); raises if the frame has none."""
        return read_depth_gt(self.path, frame, cam)

    def timestamps(self, sensor: str = "image_02") -> np.ndarray:
        """(N,) datetime64[ns] of ``<sensor>/timestamps.txt`` (image_0N, velodyne_points, oxts)."""
        return read_timestamps(self.path / sensor / "timestamps.txt")

    def oxts(self) -> np.ndarray:
        """(N, 30) OXTS packets (see OXTS_FIELDS)."""
        return read_oxts(self.path)

    def poses_imu(self) -> np.ndarray:
        """(N, 4, 4) T_imu0_imui from the OXTS (devkit ``convertOxtsToPose``)."""
        return oxts_to_poses(self.oxts())

    def poses_cam(self, cam: int = 2) -> np.ndarray:
        """(N, 4, 4) T_cam0_cami: rectified camera ``cam`` at frame i -> the same camera at frame 0."""
        T_cam_imu = self.calib.T_cam_imu(cam)
        return T_cam_imu @ self.poses_imu() @ invert_rigid(T_cam_imu)


class KittiRawWriter:
    """Writes one drive in the KITTI raw layout: calib at construction, frames, then :meth:`finish`.

    >>> w = KittiRawWriter(root, "2011_09_26", 1, calib)
    >>> w.write_frame(0, image_02=left, image_03=right, velodyne=scan, depth_gt_02=gt)
    >>> w.finish(T_world_imu, times_s)      # timestamps of every sensor written + OXTS

    Frames should be 0..N-1 (as in the ``_sync`` data), N = len(times).
    """

    def __init__(self, root: str | Path, date: str, drive: int | str, calib: KittiCalib,
                 *, start: np.datetime64 | str | None = None) -> None:  # fmt: skip
        self.root = Path(root)
        self.date_dir = self.root / date
        self.path = self.date_dir / drive_name(date, drive)
        self.folder = drive_folder(date, drive)
        self.calib = calib
        # float times count from noon of the drive's date unless told otherwise
        self.start = np.datetime64(f"{date.replace('_', '-')}T12:00:00", "ns") if start is None else start
        self._frames: dict[str, set[int]] = {}
        write_calib(self.date_dir, calib)
        self.path.mkdir(parents=True, exist_ok=True)

    def _mark(self, sensor: str, frame: int) -> None:
        self._frames.setdefault(sensor, set()).add(frame)

    def write_frame(
        self,
        frame: int,
        image_02: np.ndarray | None = None,
        image_03: np.ndarray | None = None,
        velodyne: np.ndarray | None = None,
        *,
        depth_gt_02: np.ndarray | None = None,
        depth_gt_03: np.ndarray | None = None,
        image_00: np.ndarray | None = None,
        image_01: np.ndarray | None = None,
    ) -> None:
        """Write what is given of one frame: colour (H, W, 3) uint8 RGB images 2/3, grey (H, W)
        uint8 images 0/1, the (N, 4) float32 velodyne scan, improved depth GT (H, W) metres."""
        frame = _check_frame(frame)
        for cam, image in ((0, image_00), (1, image_01), (2, image_02), (3, image_03)):
            if image is not None:
                image = np.asarray(image)
                if (image.ndim == 3) != (cam in (2, 3)):
                    shape = "(H, W, 3)" if cam in (2, 3) else "(H, W)"
                    raise ValueError(f"image_0{cam} must be {shape}, got {image.shape}")
                W, H = self.calib.image_size.get(cam) or self.calib.image_size[cam + 2]
                if image.shape[:2] != (H, W):
                    raise ValueError(f"image_0{cam} is {image.shape[1]}x{image.shape[0]}, calib says {W}x{H}")
                write_png(image_path(self.path, frame, cam), image)
                self._mark(f"image_{cam:02d}", frame)
        if velodyne is not None:
            write_velodyne(velodyne_path(self.path, frame), velodyne)
            self._mark("velodyne_points", frame)
        for cam, depth in ((2, depth_gt_02), (3, depth_gt_03)):
            if depth is not None:
                write_depth_gt(self.path, frame, depth, cam)

    def finish(self, T_world_imu: np.ndarray, timestamps: Sequence | np.ndarray,
               velocities: np.ndarray | None = None, **oxts_kw) -> None:  # fmt: skip
        """Write ``timestamps.txt`` of every sensor written and the OXTS of all N frames.

        ``T_world_imu``: (N, 4, 4) IMU -> world (x east, y north, z up); ``timestamps``: (N,)
        float seconds after ``start`` or datetime64; extra keywords go to :func:`write_oxts`.
        """
        stamps = to_datetime64(timestamps, self.start)
        for sensor, frames in self._frames.items():
            if max(frames) >= len(stamps):
                raise ValueError(f"{sensor}: frame {max(frames)} written but only {len(stamps)} timestamps")
            write_timestamps(self.path / sensor / "timestamps.txt", stamps)
        write_oxts(self.path, T_world_imu, stamps, velocities, **oxts_kw)
