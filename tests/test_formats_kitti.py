"""KITTI raw and odometry readers/writers: known answers, exact round trips, and one-line errors."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from depthcast.data.formats import kitti_odometry as odo
from depthcast.data.formats import kitti_raw as kr
from depthcast.data.formats.common import DatasetFormatError, write_png

W, H = 12, 8
K_SMALL = np.array([[10.0, 0.0, 6.0], [0.0, 10.0, 4.0], [0.0, 0.0, 1.0]])
# KITTI axis swap velo (x fwd, y left, z up) -> camera (x right, y down, z fwd), plus an offset
R_SWAP = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_CAM0_VELO = kr._rigid(R_SWAP, [0.1, 0.2, -0.5])


def _small_calib(T_velo_imu=np.eye(4)) -> kr.KittiCalib:
    return kr.KittiCalib.from_rig(K_SMALL, (W, H), 0.5, T_CAM0_VELO, T_velo_imu)


def _velo_of_cam(X, Y, Z):
    """Velodyne point whose camera-0 coordinates are (X, Y, Z) under T_CAM0_VELO (inverted by hand)."""
    return [Z + 0.5, -(X - 0.1), -(Y - 0.2), 0.7]


def _rot(rx, ry, rz):
    return kr.rotation_zyx(rx, ry, rz)


def _raises(path, *fragments):
    """pytest.raises for a DatasetFormatError whose message names ``path`` then each fragment."""
    pattern = re.escape(str(path)) + ".*" + ".*".join(re.escape(f) for f in fragments)
    return pytest.raises(DatasetFormatError, match=pattern)


# ------------------------------------------------------------------------------------- paths


def test_paths():
    assert kr.drive_folder("2011_09_26", 1) == "2011_09_26/2011_09_26_drive_0001_sync"
    assert kr.drive_name("2011_09_26", "0048") == "2011_09_26_drive_0048_sync"
    assert kr.parse_drive_folder("2011_09_26/2011_09_26_drive_0048_sync") == ("2011_09_26", 48)
    assert kr.image_path("d", 5, 3).as_posix() == "d/image_03/data/0000000005.png"
    assert kr.velodyne_path("d", 5).as_posix() == "d/velodyne_points/data/0000000005.bin"
    assert kr.depth_gt_path("d", 5, 2).as_posix() == "d/proj_depth/groundtruth/image_02/0000000005.png"
    assert odo.image_path(odo.sequence_dir("r", 3), 7).as_posix() == "r/sequences/03/image_2/000007.png"
    assert kr.side_to_cam("l") == 2 and kr.KittiRawDrive.side_to_cam("r") == 3
    with pytest.raises(ValueError):
        kr.drive_folder("2011-09-26", 1)


# -------------------------------------------------------------------------------- projection

POINTS = np.array(
    [
        _velo_of_cam(0.0, 0.0, 10.0),  # A -> (u, v) = (6, 4), z 10
        _velo_of_cam(0.02, 0.0, 4.0),  # D -> u 6.05 -> (6, 4), z 4: nearest on A's pixel
        _velo_of_cam(0.0, 0.0, 20.0),  # E -> (6, 4), z 20
        _velo_of_cam(2.0, -1.0, 5.0),  # B -> (10, 2), z 5
        _velo_of_cam(-3.0, 1.4, 10.0),  # C -> (3, 5.4 -> 5), z 10
        _velo_of_cam(-6.0, -4.0, 10.0),  # I -> (0, 0), z 10
        _velo_of_cam(5.6, 0.0, 10.0),  # J -> (11.6 -> 12, 4): outside
        _velo_of_cam(5.0, 0.0, 5.0),  # H -> (16, 4): outside
        [-5.0, 0.0, 0.0, 0.3],  # behind the car (velo x < 0)
        [0.3, 0.0, 0.0, 0.3],  # velo x > 0 but behind the camera (z = -0.2)
    ],
    dtype=np.float32,
)


def test_project_velodyne_known_pixels():
    calib = _small_calib()
    depth = kr.project_velodyne(POINTS, calib, cam=2)
    expected = np.zeros((H, W), np.float32)
    expected[4, 6], expected[2, 10], expected[5, 3], expected[0, 0] = 4.0, 5.0, 10.0, 10.0
    assert depth.dtype == np.float32 and depth.shape == (H, W)
    np.testing.assert_allclose(depth, expected, atol=1e-5)
    # right camera, 0.5 m to the right: B at X = 1.5 -> u = 6 + 10 * 1.5 / 5 = 9
    right = kr.project_velodyne(POINTS, calib, cam=3)
    assert right[2, 9] == pytest.approx(5.0) and right[2, 10] == 0
    # image_size overrides S_rect
    assert kr.project_velodyne(POINTS, calib, cam=2, image_size=(7, 5)).shape == (5, 7)


def test_project_velodyne_matlab_offset_shifts_one_pixel():
    depth = kr.project_velodyne(POINTS, _small_calib(), cam=2, matlab_offset=True)
    expected = np.zeros((H, W), np.float32)
    # everything moves up-left by one; I leaves at (-1, -1), J enters at (11, 3)
    expected[3, 5], expected[1, 9], expected[4, 2], expected[3, 11] = 4.0, 5.0, 10.0, 10.0
    np.testing.assert_allclose(depth, expected, atol=1e-5)


def test_project_velodyne_forward_depth_keeps_the_pixels_and_stores_velo_x():
    calib = _small_calib()
    camera = kr.project_velodyne(POINTS, calib, cam=2)
    forward = kr.project_velodyne(POINTS, calib, cam=2, depth="forward")
    # T_CAM0_VELO puts the LiDAR 0.5 m behind the camera: forward distance = camera z + 0.5
    np.testing.assert_array_equal(forward > 0, camera > 0)
    np.testing.assert_allclose(forward[camera > 0], camera[camera > 0] + 0.5, atol=1e-5)
    assert forward[4, 6] == pytest.approx(4.5)   # D, the nearest of A, D, E on that pixel either way
    with pytest.raises(ValueError, match="'camera' or 'forward'"):
        kr.project_velodyne(POINTS, calib, depth="range")


def _export_gt_depth(points: np.ndarray, calib: kr.KittiCalib, cam: int) -> np.ndarray:
    """The community's ground-truth export, step by step as monodepth2 describes it (the test's
    oracle): points with velo x >= 0, projected by P_rect @ R_rect_00 @ T_cam0_velo, pixel = round
    after dividing by the projection's z, minus 1 (MATLAB), depth = velo x, the smallest on a pixel."""
    W, H = calib.image_size[cam]
    depth = np.zeros((H, W))
    for x, y, z in points[:, :3].astype(np.float64):
        if x < 0:
            continue
        p = calib.P_velo_to_image(cam) @ np.array([x, y, z, 1.0])
        u, v = int(np.round(p[0] / p[2])) - 1, int(np.round(p[1] / p[2])) - 1
        if 0 <= u < W and 0 <= v < H and (depth[v, u] == 0 or x < depth[v, u]):
            depth[v, u] = x
    return depth.astype(np.float32)


def test_the_export_convention_is_the_community_gt_on_a_real_kitti_calibration(tmp_path):
    """eval.gt lidar_export against the oracle above, on KITTI's own calibration and a random scan
    in front of the car; the exact convention (eval.gt lidar) differs by the LiDAR's 0.27 m offset."""
    from depthcast.evaluation.kitti_gt import ground_truth

    date_dir = tmp_path / "2011_09_26"
    _write_real_calib(date_dir)
    calib = kr.read_calib(date_dir)
    rng = np.random.default_rng(0)
    n = 4000
    points = np.c_[rng.uniform(3, 60, n), rng.uniform(-20, 20, n), rng.uniform(-2, 1, n), rng.uniform(0, 1, n)]
    points = points.astype(np.float32)
    drive_dir = date_dir / kr.drive_name("2011_09_26", 1)
    kr.write_velodyne(kr.velodyne_path(drive_dir, 0), points)
    drive = kr.KittiRawDrive(tmp_path, "2011_09_26", 1)
    export = ground_truth(drive, 0, 2, "lidar_export")
    np.testing.assert_allclose(export, _export_gt_depth(points, calib, 2), rtol=0, atol=1e-5)
    assert (export > 0).sum() > 500
    exact = ground_truth(drive, 0, 2, "lidar")
    shifted = exact[1:, 1:]   # the export's pixel (u - 1, v - 1) is the exact map's (u, v)
    both = (shifted > 0) & (export[:-1, :-1] > 0)
    assert both.sum() > 0.9 * (export > 0).sum()
    offset = export[:-1, :-1][both] - shifted[both]
    assert 0.25 < np.median(offset) < 0.30   # T_cam0_velo's 0.27 m, give or take the rotation
    with pytest.raises(ValueError, match="lidar, lidar_export or improved"):
        ground_truth(drive, 0, 2, "velodyne")


# ------------------------------------------------------------------------------------- calib

CAM_TO_CAM_REAL = """\
calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_02: 1.392000e+03 5.120000e+02
K_02: 9.597910e+02 0.000000e+00 6.960217e+02 0.000000e+00 9.569251e+02 2.241806e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_02: -3.691481e-01 1.968681e-01 1.353473e-03 5.677587e-04 -6.770705e-02
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_rect_02: 1.242000e+03 3.750000e+02
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_rect_03: 1.242000e+03 3.750000e+02
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""
VELO_TO_CAM_REAL = """\
calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
delta_f: 0.000000e+00 0.000000e+00
delta_c: 0.000000e+00 0.000000e+00
"""
IMU_TO_VELO_REAL = """\
calib_time: 25-May-2012 16:47:16
R: 9.999976e-01 7.553071e-04 -2.035826e-03 -7.854027e-04 9.998898e-01 -1.482298e-02 2.024406e-03 1.482454e-02 9.998881e-01
T: -8.086759e-01 3.195559e-01 -7.997231e-01
"""


def _write_real_calib(date_dir):
    date_dir.mkdir(parents=True, exist_ok=True)
    (date_dir / kr.CAM_TO_CAM).write_text(CAM_TO_CAM_REAL)
    (date_dir / kr.VELO_TO_CAM).write_text(VELO_TO_CAM_REAL)
    (date_dir / kr.IMU_TO_VELO).write_text(IMU_TO_VELO_REAL)


def test_read_real_style_calib(tmp_path):
    _write_real_calib(tmp_path / "2011_09_26")
    calib = kr.read_calib(tmp_path / "2011_09_26")
    assert calib.image_size[2] == (1242, 375) and set(calib.P_rect) == {0, 2, 3}
    np.testing.assert_array_equal(calib.K(2), [[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
    assert calib.T_cam0_velo[0, 1] == -9.999714e-01 and calib.T_cam0_velo[2, 3] == -2.717806e-01
    np.testing.assert_array_equal(calib.T_cam0_velo[3], [0, 0, 0, 1])
    assert calib.T_velo_imu[:3, 3].tolist() == [-8.086759e-01, 3.195559e-01, -7.997231e-01]
    # t = K^-1 p4: cam 2 is 6.0 cm right of cam 0, cam 3 47.3 cm left: baseline 0.5327 m
    assert calib.offset(2)[0] == pytest.approx(0.05985, abs=1e-4)
    assert calib.baseline_m == pytest.approx(0.5327, abs=2e-4)
    # the velo->cam rotation is the KITTI axis swap, nearly: velo forward -> camera z
    assert (calib.T_cam_velo(2)[:3, :3] @ [1, 0, 0])[2] > 0.999
    assert "K_02" in calib.extra and "D_02" in calib.extra
    # the community's reader: numeric entries only
    entries = kr.read_calib_file(tmp_path / "2011_09_26" / kr.VELO_TO_CAM)
    assert set(entries) == {"R", "T", "delta_f", "delta_c"}
    # written again (complete four-camera file), read back identical
    kr.write_calib(tmp_path / "copy", calib)
    again = kr.read_calib(tmp_path / "copy")
    for cam in (0, 2, 3):
        np.testing.assert_array_equal(again.P_rect[cam], calib.P_rect[cam])
    np.testing.assert_array_equal(again.extra["D_02"], calib.extra["D_02"])
    np.testing.assert_array_equal(again.T_velo_imu, calib.T_velo_imu)


def test_calib_round_trip_exact(tmp_path):
    rng = np.random.default_rng(0)
    K = np.array([[721.5377 / 3, 0.0, 609.5593 / 7], [0.0, 721.5377 / 3 * 1.0001, 172.854 / 3], [0.0, 0.0, 1.0]])
    T_cv = kr._rigid(_rot(*rng.normal(0, 0.02, 3)) @ R_SWAP, rng.normal(0, 0.3, 3))
    T_vi = kr._rigid(_rot(*rng.normal(0, 0.01, 3)), [-0.8086759, 0.3195559, -0.7997231])
    calib = kr.KittiCalib.from_rig(K, (640, 192), 0.54, T_cv, T_vi)
    assert calib.baseline_m == pytest.approx(0.54, abs=1e-12)
    np.testing.assert_array_equal(calib.P_rect[3][:, 3], [-K[0, 0] * 0.54, 0, 0])
    kr.write_calib(tmp_path, calib)
    text = (tmp_path / kr.CAM_TO_CAM).read_text()
    assert text.startswith("calib_time: ") and "\nP_rect_03: " in text and "\nR_rect_00: " in text
    got = kr.read_calib(tmp_path)
    for cam in range(4):
        np.testing.assert_array_equal(got.P_rect[cam], calib.P_rect[cam])
        assert got.image_size[cam] == (640, 192)
    np.testing.assert_array_equal(got.R_rect_00, np.eye(3))
    np.testing.assert_array_equal(got.T_cam0_velo, T_cv)
    np.testing.assert_array_equal(got.T_velo_imu, T_vi)
    np.testing.assert_array_equal(got.K(3), K)
    kr.write_calib(tmp_path / "again", got)  # read -> write leaves the files byte-identical
    for name in (kr.CAM_TO_CAM, kr.VELO_TO_CAM, kr.IMU_TO_VELO):
        assert (tmp_path / "again" / name).read_text() == (tmp_path / name).read_text()


def test_calib_errors(tmp_path):
    date_dir = tmp_path / "2011_09_26"
    with _raises(date_dir, "not found"):
        kr.read_calib(date_dir)
    _write_real_calib(date_dir)
    (date_dir / kr.IMU_TO_VELO).unlink()
    with _raises(date_dir / kr.IMU_TO_VELO, "not found"):
        kr.read_calib(date_dir)
    _write_real_calib(date_dir)
    text = "".join(line + "\n" for line in CAM_TO_CAM_REAL.splitlines() if not line.startswith("P_rect_03"))
    (date_dir / kr.CAM_TO_CAM).write_text(text)
    with _raises(date_dir / kr.CAM_TO_CAM, "'P_rect_03' missing"):
        kr.read_calib(date_dir)
    (date_dir / kr.VELO_TO_CAM).write_text(VELO_TO_CAM_REAL.replace("T: -4.069766e-03 ", "T: "))
    (date_dir / kr.CAM_TO_CAM).write_text(CAM_TO_CAM_REAL)
    with _raises(date_dir / kr.VELO_TO_CAM, "'T' needs 3 numbers, got 2"):
        kr.read_calib(date_dir)


# ---------------------------------------------------------------------------- velodyne, PNGs


def test_velodyne_round_trip_and_truncated(tmp_path):
    path = tmp_path / "0000000000.bin"
    kr.write_velodyne(path, POINTS)
    assert path.stat().st_size == 16 * len(POINTS)
    got = kr.read_velodyne(path)
    assert got.dtype == np.float32 and got.shape == (len(POINTS), 4)
    np.testing.assert_array_equal(got, POINTS)
    path.write_bytes(path.read_bytes()[:-6])
    with _raises(path, "truncated"):
        kr.read_velodyne(path)
    with _raises(tmp_path / "nope.bin", "not found"):
        kr.read_velodyne(tmp_path / "nope.bin")


# --------------------------------------------------------------------------------- timestamps


def test_timestamps(tmp_path):
    path = tmp_path / "timestamps.txt"
    path.write_text("2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.068000000\n")
    stamps = kr.read_timestamps(path)
    assert stamps[0] == np.datetime64("2011-09-26T13:02:25.964389445", "ns")
    np.testing.assert_allclose(kr.timestamps_to_seconds(stamps), [0.0, 0.103610555], atol=1e-12)
    kr.write_timestamps(tmp_path / "copy.txt", stamps)
    assert (tmp_path / "copy.txt").read_text() == path.read_text()
    kr.write_timestamps(path, [0.0, 0.1, 0.25], start="2011-09-26T13:00:00")
    assert path.read_text().splitlines()[2] == "2011-09-26 13:00:00.250000000"
    path.write_text("2011-09-26 13:02:25.964389445\n13:02:26\n")
    with _raises(path, ":2:", "not a timestamp"):
        kr.read_timestamps(path)


# ------------------------------------------------------------------------------------- OXTS


def test_oxts_to_poses_hand_computed():
    # frame 0 heads north (yaw = 90 deg); frame 1 is 0.0001 deg further north, same longitude
    oxts = np.zeros((3, 30))
    oxts[:, 0], oxts[:, 1], oxts[:, 2], oxts[:, 5] = 49.0, 8.4, 110.0, math.pi / 2
    oxts[1, 0] = 49.0001
    oxts[2, 1] = 8.4001  # frame 2: 0.0001 deg further east, same latitude
    poses = kr.oxts_to_poses(oxts)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    s, r = math.cos(math.radians(49.0)), 6378137.0
    dy = s * r * (math.log(math.tan(math.radians(90 + 49.0001) / 2)) - math.log(math.tan(math.radians(90 + 49.0) / 2)))
    # d/dlat log tan(pi/4 + lat/2) = 1 / cos(lat): dy ~= r * dlat = 11.13195 m (2nd order: 1e-5 m)
    assert dy == pytest.approx(11.131949, abs=5e-5)
    # north is the first IMU frame's forward (x) axis; east is its right, i.e. -y
    np.testing.assert_allclose(poses[1][:3, 3], [dy, 0.0, 0.0], atol=1e-6)
    dx = s * r * math.radians(0.0001)  # 0.0001 deg of longitude at 49 N: cos(49) * 11.13195 = 7.30322 m
    assert dx == pytest.approx(7.30322, abs=1e-5)
    np.testing.assert_allclose(poses[2][:3, 3], [0.0, -dx, 0.0], atol=1e-6)
    np.testing.assert_allclose(poses[1][:3, :3], np.eye(3), atol=1e-12)


def _curved_trajectory(n=25, dt=0.1):
    t = np.arange(n) * dt
    yaw = 0.4 + 0.6 * t  # turning left at 0.6 rad/s
    pitch = 0.03 * np.sin(2.0 * t)
    roll = 0.02 * np.cos(3.0 * t)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = _rot(roll, pitch, yaw)
    speed = 10.0
    T[:, 0, 3] = 1000.0 + np.cumsum(speed * dt * np.cos(yaw))
    T[:, 1, 3] = -500.0 + np.cumsum(speed * dt * np.sin(yaw))
    T[:, 2, 3] = 30.0 + 0.5 * np.sin(t)
    return T, t


def _rotation_angle(R):
    return np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1))


def test_oxts_round_trip_curved(tmp_path):
    T, t = _curved_trajectory()
    drive = tmp_path / "2011_09_26" / "2011_09_26_drive_0001_sync"
    written = kr.write_oxts(drive, T, t)
    packets = kr.read_oxts(drive)
    assert packets.shape == (len(T), 30)
    np.testing.assert_array_equal(packets, written)  # repr floats read back exactly
    assert packets[0, 0] == kr.REF_LAT_DEG and packets[0, 1] == kr.REF_LON_DEG
    expected = kr.invert_rigid(T[0]) @ T
    poses = kr.oxts_to_poses(packets)
    assert np.abs(poses[:, :3, 3] - expected[:, :3, 3]).max() < 1e-3
    rel = np.swapaxes(poses[:, :3, :3], 1, 2) @ expected[:, :3, :3]
    assert _rotation_angle(rel).max() < 1e-6
    # heading-frame velocity ~ 10 m/s forward, ~0 left; accelerometer ~ +g up; yaw rate ~ 0.6 rad/s
    i = kr.OXTS_INDEX
    mid = packets[2:-2]
    np.testing.assert_allclose(mid[:, i["vf"]], 10.0, atol=0.05)
    np.testing.assert_allclose(mid[:, i["vl"]], 0.0, atol=0.4)
    np.testing.assert_allclose(np.hypot(mid[:, i["ve"]], mid[:, i["vn"]]), 10.0, atol=0.05)
    np.testing.assert_allclose(mid[:, i["au"]], kr.GRAVITY_M_S2, atol=0.5)
    np.testing.assert_allclose(mid[:, i["wu"]], 0.6, atol=0.01)
    assert set(packets[:, i["navstat"]]) == {4.0} and set(packets[:, i["numsats"]]) == {10.0}
    assert len(kr.read_timestamps(drive / "oxts" / "timestamps.txt")) == len(T)
    assert "yaw:" in (drive / "oxts" / "dataformat.txt").read_text()


def test_oxts_errors(tmp_path):
    drive = tmp_path / "d"
    with _raises(drive / "oxts" / "data", "not found"):
        kr.read_oxts(drive)
    T, t = _curved_trajectory(3)
    kr.write_oxts(drive, T, t)
    kr.oxts_path(drive, 1).write_text("49.0 8.4 110\n")
    with _raises(kr.oxts_path(drive, 1), "30 numbers, got 3"):
        kr.read_oxts(drive)
    kr.oxts_path(drive, 1).unlink()
    with _raises(kr.oxts_path(drive, 1), "missing"):
        kr.read_oxts(drive)


# ------------------------------------------------------------------------------------ splits


def test_split_round_trip_and_missing_frame(tmp_path):
    folder = kr.drive_folder("2011_09_26", 2)
    path = tmp_path / "splits" / "test_files.txt"
    kr.write_split(path, [(folder, 69, "l"), (folder, 3, "r")])
    assert path.read_text() == f"{folder} 0000000069 l\n{folder} 0000000003 r\n"
    entries = kr.read_split(path)
    assert entries == [(folder, 69, "l"), (folder, 3, "r")] and entries[1].cam == 3
    # monodepth2's train lists: unpadded frames; and the 2-token form (side 'l')
    path.write_text(f"{folder} 1036 r\n\n{folder} 7\n")
    assert kr.read_split(path) == [(folder, 1036, "r"), (folder, 7, "l")]
    # with a root, every image must exist
    image = rng_image(0)
    write_png(kr.image_path(tmp_path / folder, 69, 2), image)
    kr.write_split(path, [(folder, 69, "l"), (folder, 70, "l")])
    missing = kr.image_path(tmp_path / folder, 70, 2)
    with _raises(path, ":2:", str(missing), "not found"):
        kr.read_split(path, root=tmp_path)
    path.write_text(f"{folder} 0000000069 x\n")
    with _raises(path, ":1:", "expected"):
        kr.read_split(path)
    with pytest.raises(ValueError):
        kr.write_split(path, [(folder, 1, "left")])


def rng_image(seed, h=H, w=W):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


# ------------------------------------------------------------------- drive writer and reader


def test_drive_writer_and_reader(tmp_path):
    T_velo_imu = kr._rigid(_rot(0.01, -0.02, 0.03), [-0.81, 0.32, -0.8])
    calib = _small_calib(T_velo_imu)
    T, t = _curved_trajectory(4)
    writer = kr.KittiRawWriter(tmp_path, "2011_09_26", 1, calib)
    gt = np.full((H, W), 7.25, np.float32)
    gt[0, 0] = 0.0
    for frame in range(4):
        writer.write_frame(frame, image_02=rng_image(frame), image_03=rng_image(10 + frame), velodyne=POINTS,
                           depth_gt_02=gt if frame == 1 else None)  # fmt: skip
    writer.finish(T, t)
    assert writer.folder == "2011_09_26/2011_09_26_drive_0001_sync"

    drive = kr.KittiRawDrive.from_folder(tmp_path, writer.folder)
    assert drive.frame_ids() == [0, 1, 2, 3] and drive.frame_ids(3) == [0, 1, 2, 3]
    np.testing.assert_array_equal(drive.image(2, cam=3), rng_image(12))
    np.testing.assert_array_equal(drive.velodyne(0), POINTS)
    np.testing.assert_array_equal(drive.lidar_depth(0), kr.project_velodyne(POINTS, calib, 2))
    np.testing.assert_array_equal(drive.K(3), K_SMALL)
    assert drive.calib.baseline_m == pytest.approx(0.5)
    assert drive.has_depth_gt(1) and not drive.has_depth_gt(0)
    np.testing.assert_array_equal(drive.depth_gt(1), gt)  # 7.25 * 256 is an integer
    with _raises(kr.depth_gt_path(drive.path, 0), "not found"):
        drive.depth_gt(0)
    for sensor in ("image_02", "image_03", "velodyne_points", "oxts"):
        np.testing.assert_allclose(kr.timestamps_to_seconds(drive.timestamps(sensor)), t, atol=1e-9)
    assert not (drive.path / "image_00").exists()
    np.testing.assert_allclose(drive.poses_imu(), kr.invert_rigid(T[0]) @ T, atol=1e-6)
    # camera poses: T_world_cam = T_world_imu @ T_imu_cam; relative to frame 0
    T_world_cam = T @ kr.invert_rigid(calib.T_cam_imu(3))
    np.testing.assert_allclose(drive.poses_cam(3), kr.invert_rigid(T_world_cam[0]) @ T_world_cam, atol=1e-6)
    with pytest.raises(ValueError, match="calib says"):
        writer.write_frame(9, image_02=rng_image(0, h=4))


def test_drive_reader_errors(tmp_path):
    with _raises(tmp_path / "2011_09_26", "not found"):
        kr.KittiRawDrive(tmp_path, "2011_09_26", 1)
    writer = kr.KittiRawWriter(tmp_path, "2011_09_26", 1, _small_calib())
    writer.write_frame(0, image_02=rng_image(0))
    with _raises(tmp_path / "2011_09_26" / "2011_09_26_drive_0002_sync", "not found"):
        kr.KittiRawDrive(tmp_path, "2011_09_26", 2)
    drive = kr.KittiRawDrive(tmp_path, "2011_09_26", 1)
    png = kr.image_path(drive.path, 0, 2)
    png.write_bytes(png.read_bytes()[:40])
    with _raises(png, "corrupt"):
        drive.image(0)
    with _raises(kr.image_path(drive.path, 5, 2), "not found"):
        drive.image(5)
    with _raises(drive.path / "image_03" / "data", "not found"):
        drive.frame_ids(3)


# ---------------------------------------------------------------------------------- odometry


def test_odometry_round_trip(tmp_path):
    raw = kr.KittiCalib.from_rig(K_SMALL, (W, H), 0.54, T_CAM0_VELO, np.eye(4))
    calib = odo.OdometryCalib.from_kitti_raw(raw)
    T, t = _curved_trajectory(3)
    poses = kr.invert_rigid(T[0]) @ T
    writer = odo.KittiOdometryWriter(tmp_path, 4, calib)
    for frame in range(3):
        writer.write_frame(frame, image_2=rng_image(frame), image_3=rng_image(5 + frame), velodyne=POINTS)
    writer.finish(t, poses)
    assert (tmp_path / "poses" / "04.txt").is_file()
    assert (tmp_path / "sequences" / "04" / "image_2" / "000002.png").is_file()
    lines = (tmp_path / "sequences" / "04" / "calib.txt").read_text().splitlines()
    assert [line.split(":")[0] for line in lines] == ["P0", "P1", "P2", "P3", "Tr"]
    assert all(len(line.split()) == 13 for line in lines)

    seq = odo.KittiOdometrySequence(tmp_path, "04")
    for cam in range(4):
        np.testing.assert_array_equal(seq.calib.P[cam], calib.P[cam])
    np.testing.assert_array_equal(seq.calib.T_cam0_velo, T_CAM0_VELO)
    assert seq.calib.baseline_m == pytest.approx(0.54, abs=1e-12)
    np.testing.assert_array_equal(odo.read_poses(tmp_path, 4), poses)
    np.testing.assert_allclose(seq.times(), t, rtol=1e-6)
    assert seq.frame_ids() == [0, 1, 2]
    np.testing.assert_array_equal(seq.image(1, cam=3), rng_image(6))
    np.testing.assert_array_equal(seq.velodyne(2), POINTS)
    # camera 3 poses: same rotation, translation seen from a camera 0.54 m to the right
    p3 = seq.poses_cam(3)
    np.testing.assert_allclose(p3[:, :3, :3], poses[:, :3, :3])
    offset = np.array([-0.54, 0, 0])
    expected = poses[:, :3, 3] + offset - np.einsum("nij,j->ni", poses[:, :3, :3], offset)
    np.testing.assert_allclose(p3[:, :3, 3], expected)


def test_odometry_errors(tmp_path):
    with _raises(tmp_path / "sequences" / "00", "not found"):
        odo.KittiOdometrySequence(tmp_path, 0)
    T, _ = _curved_trajectory(3)
    odo.write_poses(tmp_path, 0, T)
    path = odo.poses_path(tmp_path, 0)
    lines = path.read_text().splitlines()
    lines[1] = " ".join(lines[1].split()[:11])
    path.write_text("\n".join(lines) + "\n")
    with _raises(path, ":2:", "expected 12 numbers", "got 11"):
        odo.read_poses(tmp_path, 0)
    seq_dir = odo.sequence_dir(tmp_path, 0)
    seq_dir.mkdir(parents=True)
    (seq_dir / "calib.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP1: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with _raises(seq_dir / "calib.txt", "'P2' missing"):
        odo.read_calib(seq_dir)
    with _raises(seq_dir / "times.txt", "not found"):
        odo.read_times(seq_dir)
    (seq_dir / "times.txt").write_text("0.000000e+00\n1.0 2.0\n")
    with _raises(seq_dir / "times.txt", ":2:", "one number"):
        odo.read_times(seq_dir)
