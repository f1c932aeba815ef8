"""Render one view of a world with all its ground truth, and the LiDAR scan of a frame.

A view is ray-cast through every pixel centre (pixel index u is the centre of column u, the
monodepth2 convention): ray direction R_world_cam · K⁻¹ [u, v, 1], so the hit parameter is the
z-depth. Outputs per view: RGB, dense depth (0 = sky), Cityscapes trainIds, track ids (0 = no
instance) and the dynamic mask (pixels of actors that move in this clip).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from depthcast.data.synth import appearance as A
from depthcast.data.synth import world as W
from depthcast.data.synth.raycast import GROUND, SKY, cast, world_normals

# Ground hits beyond this are far horizon: drawn, but with no valid depth (KITTI GT stops at 80 m).
MAX_VALID_DEPTH = 250.0


@dataclass
class View:
    rgb: np.ndarray        # (H,W,3) uint8
    depth: np.ndarray      # (H,W) float32 z-depth in metres, 0 where no surface (sky, horizon)
    semantic: np.ndarray   # (H,W) uint8 Cityscapes trainId
    track: np.ndarray      # (H,W) int32 actor track id, 0 = none
    dynamic: np.ndarray    # (H,W) bool, pixels of moving actors
    albedo: np.ndarray     # (H,W,3) float32 reflectance (LiDAR intensity, debugging)


def pixel_rays(K: np.ndarray, height: int, width: int) -> torch.Tensor:
    """Camera-frame ray directions K⁻¹[u, v, 1] through every pixel centre, (H·W, 3)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1)
    return torch.as_tensor(pix @ np.linalg.inv(K).T, dtype=torch.float32)


class RoadIndex:
    """Nearest-neighbour lookup of road coordinates (s, d) for ground points."""

    def __init__(self, road: W.Road):
        self.road = road
        self.tree = cKDTree(road.xy)
        self.tangent = np.stack([np.cos(road.heading), np.sin(road.heading)], 1)

    def coords(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, i = self.tree.query(xy)
        rel = xy - self.road.xy[i]
        t = self.tangent[i]
        s = i * self.road.step + (rel * t).sum(1)
        d = rel[:, 1] * t[:, 0] - rel[:, 0] * t[:, 1]
        return s, d


def shade(world: W.World, boxes: W.Boxes, origin: np.ndarray, dirs_world: torch.Tensor, hit, fx: float,
          light: A.Lighting, road_index: RoadIndex | None, headlight=None):
    """Linear RGB (P,3), albedo (P,3) and trainId (P,) of every ray's hit."""
    P = dirs_world.shape[0]
    ray_len = dirs_world.norm(dim=1)
    finite = torch.isfinite(hit.t)
    t = torch.where(finite, hit.t, torch.zeros_like(hit.t))
    points = torch.as_tensor(origin, dtype=torch.float32)[None] + t[:, None] * dirs_world
    normals = world_normals(hit, boxes)
    cos_inc = ((normals * dirs_world).sum(1).abs() / ray_len).clamp(min=0.08)
    # pixel footprint on the surface (metres): distance / focal length, stretched by the slant
    footprint = (t * ray_len / fx / cos_inc).clamp(min=1e-3)
    albedo = torch.zeros(P, 3)
    emit = torch.zeros(P, 3)
    train_id = torch.full((P,), W.TRAIN_ID["sky"], dtype=torch.long)

    g = hit.index == GROUND
    if bool(g.any()):
        xy = points[g, :2]
        if road_index is not None:
            s, d = road_index.coords(xy.numpy().astype(np.float64))
            s, d = torch.as_tensor(s, dtype=torch.float32), torch.as_tensor(d, dtype=torch.float32)
        else:  # no road: a plain floor-like plane
            s, d = xy[:, 0], torch.full_like(xy[:, 0], 1e3)
        albedo[g], train_id[g] = A.ground_albedo(s, d, xy, footprint[g], world.style, light, world.seed)
    b = hit.index >= 0
    if bool(b.any()):
        bi = hit.index[b].numpy()
        albedo[b], emit[b] = A.box_albedo(
            hit.local[b], hit.axis[b], hit.sign[b], footprint[b],
            torch.as_tensor(boxes.material[bi]), torch.as_tensor(boxes.colour[bi], dtype=torch.float32),
            torch.as_tensor(boxes.half[bi], dtype=torch.float32), torch.as_tensor(boxes.tex_seed[bi]), light,
            world.style.texture_detail)
        train_id[b] = torch.as_tensor(boxes.train_id[bi])
    e = A.irradiance(points, normals, world.sun, light, world.lamps, headlight)
    rgb = albedo * e[:, None] * light.exposure + emit
    sky = hit.index == SKY
    if bool(sky.any()):
        rgb[sky] = A.sky_colour(dirs_world[sky], light, world.seed)
    return rgb, albedo, train_id


def render_view(world: W.World, boxes: W.Boxes, T_world_cam: np.ndarray, K: np.ndarray, size: tuple[int, int],
                light: A.Lighting, *, noise_seed: int = 0, road_index: RoadIndex | None = None,
                ground: bool = True) -> View:
    """Render the view of a camera at ``T_world_cam`` with pixel intrinsics ``K``; size (H, W)."""
    H, Wd = size
    R, origin = T_world_cam[:3, :3], T_world_cam[:3, 3]
    dirs = pixel_rays(K, H, Wd) @ torch.as_tensor(R.T, dtype=torch.float32)
    hit = cast(origin, dirs, boxes, ground=ground, forward=R[:, 2], max_range=MAX_VALID_DEPTH)
    head = (origin, R[:, 2]) if light.night else None
    rgb, albedo, train_id = shade(world, boxes, origin, dirs, hit, float(K[0, 0]), light, road_index, head)
    depth = torch.where(torch.isfinite(hit.t) & (hit.t < MAX_VALID_DEPTH), hit.t, torch.zeros_like(hit.t))
    idx = hit.index.numpy()
    is_box = idx >= 0
    track = np.zeros(idx.shape, np.int32)
    track[is_box] = boxes.track[idx[is_box]]
    dynamic = np.zeros(idx.shape, bool)
    dynamic[is_box] = boxes.moving[idx[is_box]]
    distance = depth * dirs.norm(dim=1)  # along the ray, for fog
    image = A.finish(rgb, distance, light, np.random.default_rng(noise_seed), (H, Wd))
    return View(rgb=image, depth=depth.reshape(H, Wd).numpy().astype(np.float32),
                semantic=train_id.reshape(H, Wd).numpy().astype(np.uint8),
                track=track.reshape(H, Wd), dynamic=dynamic.reshape(H, Wd),
                albedo=albedo.reshape(H, Wd, 3).numpy())


# ------------------------------------------------------------------------------------------ LiDAR
# HDL-64E-like: 64 beams from +2.0° to -24.8° elevation (KITTI's Velodyne); 10 Hz.
LIDAR_ELEVATION_DEG = (2.0, -24.8)
LIDAR_BEAMS = 64
LIDAR_MAX_RANGE = 120.0
# Mounting, as in KITTI: the Velodyne sits 0.27 m behind and 0.08 m above the left camera.
# T_cam_velo maps Velodyne points (x forward, y left, z up) into the camera frame.
T_CAM_VELO = np.array([[0, -1, 0, 0.0], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1]], dtype=np.float64)
# The IMU/GPS sits behind and below the Velodyne (KITTI: about 0.81 m back, 0.32 m left, 0.80 m down).
T_VELO_IMU = np.array([[1, 0, 0, -0.81], [0, 1, 0, 0.32], [0, 0, 1, -0.80], [0, 0, 0, 1]], dtype=np.float64)


def lidar_scan(boxes: W.Boxes, T_world_cam: np.ndarray, K: np.ndarray, size: tuple[int, int],
               view: View, *, azimuth_step_px: float = 1.0, fov_margin_deg: float = 2.0) -> np.ndarray:
    """A 64-beam scan of the camera's field of view, (N,4) float32 x, y, z, reflectance (velo frame).

    The beams follow the HDL-64 elevation pattern, azimuth steps of about ``azimuth_step_px``
    image columns. Each beam's return is snapped to the centre of the camera pixel it projects
    to (the point the camera sees there, from ``view.depth``) and kept only if the Velodyne sees
    that same point (no occlusion from the LiDAR's slightly different viewpoint). Snapping makes
    the projected scan agree with the dense depth exactly; real KITTI scans are not so aligned.
    """
    H, Wd = size
    fx = K[0, 0]
    T_world_velo = T_world_cam @ T_CAM_VELO
    half_fov = np.degrees(np.arctan(max(K[0, 2], Wd - 1 - K[0, 2]) / fx)) + fov_margin_deg
    step = np.degrees(np.arctan(azimuth_step_px / fx))
    az = np.radians(np.arange(-half_fov, half_fov + 1e-9, step))
    el = np.radians(np.linspace(*LIDAR_ELEVATION_DEG, LIDAR_BEAMS))
    A_, E_ = np.meshgrid(az, el)
    d_velo = np.stack([np.cos(E_) * np.cos(A_), np.cos(E_) * np.sin(A_), np.sin(E_)], -1).reshape(-1, 3)
    origin = T_world_velo[:3, 3]
    dirs = torch.as_tensor(d_velo @ T_world_velo[:3, :3].T, dtype=torch.float32)
    forward = T_world_velo[:3, 0]   # every beam of the scanned sector points forward
    hit = cast(origin, dirs, boxes, ground=True, max_range=LIDAR_MAX_RANGE, forward=forward)
    ok = torch.isfinite(hit.t) & (hit.t < LIDAR_MAX_RANGE)
    p_world = origin[None] + hit.t[ok].numpy()[:, None].astype(np.float64) * dirs[ok].numpy()
    # into the camera, round to the nearest pixel centre
    T_cam_world = np.linalg.inv(T_world_cam)
    p_cam = p_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    front = p_cam[:, 2] > 0.1
    uvw = p_cam[front] @ K.T
    u = np.round(uvw[:, 0] / uvw[:, 2]).astype(int)
    v = np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
    inside = (u >= 0) & (u < Wd) & (v >= 0) & (v < H)
    pix = np.unique(v[inside] * Wd + u[inside])
    v, u = pix // Wd, pix % Wd
    z = view.depth[v, u].astype(np.float64)
    keep = z > 0
    v, u, z = v[keep], u[keep], z[keep]
    p_cam = (np.stack([u, v, np.ones_like(u)], 1).astype(np.float64) @ np.linalg.inv(K).T) * z[:, None]
    p_world = p_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    # occlusion test from the LiDAR centre: the first hit along the ray must be this point
    to = p_world - origin
    dist = np.linalg.norm(to, axis=1)
    check = cast(origin, torch.as_tensor(to / dist[:, None], dtype=torch.float32), boxes, ground=True,
                 max_range=LIDAR_MAX_RANGE, forward=forward)
    visible = check.t.numpy() >= dist * (1 - 2e-3) - 0.02
    visible &= dist < LIDAR_MAX_RANGE
    p_velo = (p_world[visible] - T_world_velo[:3, 3]) @ T_world_velo[:3, :3]
    refl = view.albedo[v[visible], u[visible]].mean(1)
    return np.column_stack([p_velo, refl]).astype(np.float32)
