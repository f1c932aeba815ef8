"""Procedural street worlds: a curved road, static scenery, moving actors and the ego trajectory.

World frame: x, y horizontal, z up, ground at z = 0. A street is described in road coordinates
(s, d): arc length s along the centre line and signed lateral offset d (positive to the left of
the driving direction). Traffic drives on the right: the ego lane is d < 0, oncoming d > 0.

Everything in a scene is an oriented box (rotation about z only): façades, poles, signs, tree
trunks and crowns, cars, pedestrians, cyclists. An *actor* is a rigid group of boxes with one
trajectory and one track id; its SE(3) pose per frame is the ground truth object pose.

Generation is deterministic from ``seed``: the same seed gives the same world, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from depthcast.geometry import kitti_normalised_intrinsics

# --------------------------------------------------------------------------------------- classes
# Cityscapes trainIds (the subset the world contains) — semantic labels are written in these.
TRAIN_ID = {
    "road": 0, "sidewalk": 1, "building": 2, "pole": 5, "traffic sign": 7, "vegetation": 8,
    "terrain": 9, "sky": 10, "person": 11, "rider": 12, "car": 13, "truck": 14, "bus": 15,
    "bicycle": 18,
}
IGNORE_ID = 255
# Cityscapes label ids of the instance classes (instance maps encode labelId * 1000 + track).
LABEL_ID = {"person": 24, "rider": 25, "car": 26, "truck": 27, "bus": 28, "bicycle": 33}

# Material ids drive the appearance model (appearance.py); ground materials are derived per pixel.
(MAT_SKY, MAT_ROAD, MAT_SIDEWALK, MAT_TERRAIN, MAT_FACADE, MAT_CAR, MAT_PERSON, MAT_BICYCLE,
 MAT_POLE, MAT_SIGN, MAT_TRUNK, MAT_CROWN, MAT_CABIN, MAT_WALL, MAT_FLOOR, MAT_FURNITURE) = range(16)


@dataclass
class Style:
    """What distinguishes one city (and one rig) from another: the `domain` variant changes it."""

    lane_width: float = 3.5
    parking_width: float = 2.0      # parked cars stand here, between lane and kerb
    sidewalk_width: float = 3.0
    facade_setback: tuple[float, float] = (0.5, 4.0)
    facade_width: tuple[float, float] = (8.0, 22.0)
    facade_height: tuple[float, float] = (6.0, 18.0)
    facade_gap: tuple[float, float] = (0.0, 6.0)
    facade_palette: tuple[tuple[float, float, float], ...] = (
        (0.70, 0.66, 0.58), (0.62, 0.58, 0.55), (0.76, 0.72, 0.64), (0.55, 0.52, 0.50),
        (0.66, 0.60, 0.50), (0.72, 0.70, 0.70),
    )
    car_palette: tuple[tuple[float, float, float], ...] = (
        (0.75, 0.10, 0.08), (0.10, 0.20, 0.55), (0.85, 0.85, 0.85), (0.08, 0.08, 0.08),
        (0.50, 0.52, 0.55), (0.15, 0.40, 0.20), (0.80, 0.60, 0.10),
    )
    asphalt: float = 0.24
    # 0: the smooth look (+-15 % low-frequency noise); 1: street detail at every scale (brick,
    # stone and plaster façades, shop signs, paving slabs, asphalt patches, stronger grain), which
    # is what gives self-supervision a photometric signal (appearance.py)
    texture_detail: float = 0.0
    trees_per_100m: float = 5.0
    poles_per_100m: float = 4.0
    signs_per_100m: float = 1.5
    parked_per_100m: float = 5.0
    # moving actors per 100 m of road
    lead_cars: int = 1              # cars ahead in the ego lane at about the ego speed, at most
    lead_car_probability: float = 0.4  # share of drives that have each of them (KITTI: some, not all)
    same_lane_per_100m: float = 0.8
    oncoming_per_100m: float = 2.2
    pedestrians_per_100m: float = 3.0
    cyclists_per_100m: float = 0.8


@dataclass
class Rig:
    """KITTI-like camera rig: normalised intrinsics, mounting height, stereo baseline, 10 Hz."""

    fx: float = 0.58   # times image width  (monodepth2's normalised KITTI intrinsics)
    fy: float = 1.92   # times image height
    cx: float = 0.5
    cy: float = 0.5
    height: float = 1.65
    baseline: float = 0.54
    fps: float = 10.0

    def right_camera(self, T_world_left: np.ndarray) -> np.ndarray:
        """T_world_cam of the right camera: ``baseline`` metres along the left camera's x axis."""
        shift = np.eye(4)
        shift[0, 3] = self.baseline
        return T_world_left @ shift

    def K(self, height: int, width: int) -> np.ndarray:
        """Pixel intrinsics (pixel index u is the centre of column u; principal point at the
        image centre), the project's one definition in ``geometry.kitti_normalised_intrinsics``."""
        return kitti_normalised_intrinsics(height, width, self.fx, self.fy, self.cx, self.cy,
                                           dtype=torch.float64).numpy()


DOMAIN_STYLE = Style(
    lane_width=3.2, parking_width=2.2, sidewalk_width=2.5, facade_setback=(0.0, 1.5),
    facade_width=(10.0, 30.0), facade_height=(12.0, 26.0), facade_gap=(0.0, 1.0),
    facade_palette=((0.62, 0.36, 0.28), (0.78, 0.70, 0.52), (0.50, 0.40, 0.36), (0.82, 0.80, 0.74),
                    (0.58, 0.46, 0.30)),
    car_palette=((0.90, 0.90, 0.92), (0.20, 0.22, 0.25), (0.30, 0.05, 0.05), (0.05, 0.25, 0.45)),
    asphalt=0.30, trees_per_100m=2.0, poles_per_100m=6.0, parked_per_100m=8.0,
    pedestrians_per_100m=6.0, cyclists_per_100m=1.5,
)
# Cityscapes-like rig: lower camera, wider field of view (fx ≈ 2262/2048 · W), 2:1 images.
DOMAIN_RIG = Rig(fx=1.10, fy=2.21, height=1.22, baseline=0.21, fps=17.0)


# ------------------------------------------------------------------------------------------ road
@dataclass
class Road:
    """Centre line sampled every ``step`` metres: positions (M, 2), headings (M,)."""

    xy: np.ndarray
    heading: np.ndarray
    step: float

    @staticmethod
    def generate(rng: np.random.Generator, length: float, step: float = 0.5) -> "Road":
        # piecewise-constant curvature: straights and gentle curves (radius >= 60 m)
        n = int(np.ceil(length / step)) + 1
        kappa = np.zeros(n)
        s = 0
        while s < n:
            seg = int(rng.uniform(30, 90) / step)
            if rng.random() < 0.55:
                kappa[s:s + seg] = rng.choice([-1, 1]) / rng.uniform(60, 250)
            s += seg
        heading = rng.uniform(-np.pi, np.pi) + np.concatenate([[0], np.cumsum(kappa[:-1] * step)])
        xy = np.concatenate([[[0.0, 0.0]], np.cumsum(step * np.stack([np.cos(heading[:-1]),
                                                                        np.sin(heading[:-1])], 1), 0)])
        return Road(xy=xy, heading=heading, step=step)

    @property
    def length(self) -> float:
        return (len(self.xy) - 1) * self.step

    def frame_at(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Centre-line position (…, 2) and heading (…) at arc length s (linear interpolation).

        Beyond either end the road continues straight, so actors driving past an end keep moving.
        """
        s = np.asarray(s, dtype=np.float64)
        inside = np.clip(s, 0, self.length)
        f = inside / self.step
        i = np.minimum(np.floor(f).astype(int), len(self.xy) - 2)
        a = (f - i)[..., None]
        xy = self.xy[i] * (1 - a) + self.xy[i + 1] * a
        h = self.heading[i] * (1 - a[..., 0]) + self.heading[i + 1] * a[..., 0]
        beyond = (s - inside)[..., None]
        xy = xy + beyond * np.stack([np.cos(h), np.sin(h)], -1)
        return xy, h

    def to_world(self, s, d) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates -> world xy (…, 2) and the local road heading (…)."""
        xy, h = self.frame_at(s)
        d = np.asarray(d, dtype=np.float64)
        normal = np.stack([-np.sin(h), np.cos(h)], -1)
        return xy + d[..., None] * normal, h


# ------------------------------------------------------------------------------------------ boxes
@dataclass
class Boxes:
    """N oriented boxes: centre (N,3), yaw (N,), half extents (N,3), appearance and labels."""

    centre: np.ndarray
    yaw: np.ndarray
    half: np.ndarray
    material: np.ndarray      # (N,) int
    colour: np.ndarray        # (N,3) float albedo in [0,1]
    train_id: np.ndarray      # (N,) int, Cityscapes trainId
    track: np.ndarray         # (N,) int, 0 = no instance (stuff)
    moving: np.ndarray        # (N,) bool: the box belongs to an actor that moves in this clip
    tex_seed: np.ndarray      # (N,) int

    @staticmethod
    def empty() -> "Boxes":
        return Boxes(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros(0, int),
                     np.zeros((0, 3)), np.zeros(0, int), np.zeros(0, int), np.zeros(0, bool),
                     np.zeros(0, int))

    def __len__(self) -> int:
        return len(self.yaw)

    @staticmethod
    def concat(parts: list["Boxes"]) -> "Boxes":
        parts = [p for p in parts if len(p)] or [Boxes.empty()]
        return Boxes(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in Boxes.__dataclass_fields__))


@dataclass
class Part:
    """One box of an actor, in the actor's frame (x forward, y left, z up; origin on the ground)."""

    offset: tuple[float, float, float]
    half: tuple[float, float, float]
    material: int
    colour: tuple[float, float, float]
    cls: str


@dataclass
class Actor:
    """A rigid object with a track id, a class and a trajectory in road coordinates.

    Position at time τ (seconds): s = s0 + v_s·τ, d = d0 + v_d·τ; yaw = road heading + yaw_offset.
    """

    track: int
    cls: str
    parts: list[Part]
    s0: float
    d0: float
    v_s: float = 0.0
    v_d: float = 0.0
    yaw_offset: float = 0.0   # 0 = along the driving direction, pi = oncoming, ±pi/2 = crossing

    @property
    def moving(self) -> bool:
        return abs(self.v_s) > 1e-6 or abs(self.v_d) > 1e-6

    @property
    def size(self) -> np.ndarray:
        """Length, width, height of the actor's bounding box."""
        lo = np.min([np.subtract(p.offset, p.half) for p in self.parts], 0)
        hi = np.max([np.add(p.offset, p.half) for p in self.parts], 0)
        return hi - lo


def car_parts(colour, kind: str = "car") -> list[Part]:
    if kind == "truck":
        body = Part((-1.0, 0, 1.75), (3.2, 1.25, 1.45), MAT_CAR, (0.82, 0.82, 0.80), "truck")
        cab = Part((2.9, 0, 1.35), (0.8, 1.2, 1.05), MAT_CAR, colour, "truck")
        return [body, cab]
    if kind == "bus":
        return [Part((0, 0, 1.6), (5.5, 1.25, 1.45), MAT_CAR, colour, "bus")]
    body = Part((0, 0, 0.55), (2.1, 0.9, 0.4), MAT_CAR, colour, "car")
    cabin = Part((-0.25, 0, 1.2), (1.2, 0.8, 0.28), MAT_CABIN, colour, "car")
    return [body, cabin]


def person_parts(rng: np.random.Generator) -> list[Part]:
    shirt = tuple(rng.uniform(0.1, 0.9, 3))
    trousers = tuple(rng.uniform(0.05, 0.4, 3))
    return [Part((0, 0, 0.45), (0.15, 0.2, 0.45), MAT_PERSON, trousers, "person"),
            Part((0, 0, 1.2), (0.14, 0.24, 0.32), MAT_PERSON, shirt, "person"),
            Part((0, 0, 1.65), (0.1, 0.1, 0.12), MAT_PERSON, (0.80, 0.62, 0.50), "person")]


def cyclist_parts(rng: np.random.Generator) -> list[Part]:
    shirt = tuple(rng.uniform(0.1, 0.9, 3))
    return [Part((0, 0, 0.5), (0.85, 0.06, 0.38), MAT_BICYCLE, (0.15, 0.15, 0.18), "bicycle"),
            Part((-0.1, 0, 1.25), (0.25, 0.22, 0.38), MAT_PERSON, shirt, "rider"),
            Part((-0.05, 0, 1.72), (0.11, 0.11, 0.11), MAT_PERSON, (0.80, 0.62, 0.50), "rider")]


# ------------------------------------------------------------------------------------------ world
@dataclass
class Trajectory:
    """Ego motion over a clip: road position per frame and the resulting camera poses."""

    s: np.ndarray            # (F,) arc length of the ego
    d: np.ndarray            # (F,) lateral offset
    speed: np.ndarray        # (F,) m/s
    T_world_cam: np.ndarray  # (F,4,4) left camera (cam 2) to world


@dataclass
class World:
    """A street, its static scenery, its actors, and the ego trajectory of one clip."""

    seed: int
    style: Style
    rig: Rig
    road: Road
    static: Boxes
    actors: list[Actor]
    ego: Trajectory
    sun: np.ndarray = field(default_factory=lambda: np.array([0.35, -0.45, 0.82]))
    lamps: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # street light positions

    @property
    def n_frames(self) -> int:
        return len(self.ego.s)

    def time(self, frame: int) -> float:
        return frame / self.rig.fps

    def actor_pose(self, actor: Actor, frame: int) -> np.ndarray:
        """T_world_actor (4,4) at ``frame``."""
        tau = self.time(frame)
        xy, h = self.road.to_world(actor.s0 + actor.v_s * tau, actor.d0 + actor.v_d * tau)
        return _pose_xy_yaw(xy, 0.0, h + actor.yaw_offset)

    def boxes_at(self, frame: int) -> Boxes:
        """All boxes of the scene at ``frame``: static scenery followed by the actors' parts."""
        parts = [self.static]
        for actor in self.actors:
            T = self.actor_pose(actor, frame)
            yaw = np.arctan2(T[1, 0], T[0, 0])
            off = np.array([p.offset for p in actor.parts])
            centre = off @ T[:3, :3].T + T[:3, 3]
            n = len(actor.parts)
            parts.append(Boxes(
                centre=centre, yaw=np.full(n, yaw), half=np.array([p.half for p in actor.parts]),
                material=np.array([p.material for p in actor.parts]),
                colour=np.array([p.colour for p in actor.parts]),
                train_id=np.array([TRAIN_ID[p.cls] for p in actor.parts]),
                track=np.full(n, actor.track), moving=np.full(n, actor.moving),
                tex_seed=np.full(n, actor.track * 7 + 3)))
        return Boxes.concat(parts)

    def instance_class(self) -> dict[int, str]:
        return {a.track: a.cls for a in self.actors}


def _pose_xy_yaw(xy, z, yaw) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [xy[0], xy[1], z]
    return T


# Camera axes (x right, y down, z forward) in a vehicle frame (x forward, y left, z up).
R_VEHICLE_CAM = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=np.float64)


def camera_pose(xy, heading, height, pitch=0.0, roll=0.0, yaw=0.0) -> np.ndarray:
    """T_world_cam for a camera at ``height`` above ``xy`` looking along ``heading``.

    Positive pitch tilts the view down.
    """
    T = _pose_xy_yaw(xy, height, heading + yaw)
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    R_pitch = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])   # about the vehicle y (left) axis
    R_roll = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    T[:3, :3] = T[:3, :3] @ R_pitch @ R_roll @ R_VEHICLE_CAM
    return T


def ego_trajectory(rng: np.random.Generator, road: Road, style: Style, rig: Rig, n_frames: int,
                   *, start_s: float, stop_frames: int = 0) -> Trajectory:
    """Ego drives in the right lane at 5–15 m/s with gentle speed changes, small body motion.

    ``stop_frames`` frames at the start are standing still (KITTI drives have such frames; the
    Zhou-style training list drops them). Lane wobble and body motion (pitch, roll, yaw, height)
    are functions of the distance driven, so a standing car stands exactly still.
    """
    v0 = rng.uniform(5, 15)
    t = np.arange(n_frames) / rig.fps
    speed = np.clip(v0 * (1 + 0.12 * np.sin(2 * np.pi * t / rng.uniform(8, 20) + rng.uniform(0, 6))), 4, 16)
    if stop_frames:
        ramp = np.clip((np.arange(n_frames) - stop_frames) / 5.0, 0, 1)  # pulls away within 0.5 s
        speed = speed * ramp
    s = start_s + np.concatenate([[0], np.cumsum(speed[:-1] / rig.fps)])
    x = s - start_s  # metres driven
    d = -style.lane_width / 2 + 0.15 * np.sin(2 * np.pi * x / rng.uniform(60, 120))
    xy, h = road.to_world(s, d)
    phase = rng.uniform(0, 2 * np.pi, 3)
    pitch = 0.006 * np.sin(2 * np.pi * x / 11.0 + phase[0])
    roll = 0.004 * np.sin(2 * np.pi * x / 14.0 + phase[1])
    yaw = 0.01 * np.sin(2 * np.pi * x / 33.0 + phase[2])
    height = rig.height + 0.01 * np.sin(2 * np.pi * x / 7.5 + phase[0])
    T = np.stack([camera_pose(xy[i], h[i], height[i], pitch[i], roll[i], yaw[i]) for i in range(n_frames)])
    return Trajectory(s=s, d=d, speed=speed, T_world_cam=T)


def generate_street(seed: int, n_frames: int, *, style: Style | None = None, rig: Rig | None = None,
                    stop_frames: int = 0, moving_actors: bool = True) -> World:
    """A street clip of ``n_frames`` frames: road, scenery along it, actors, ego trajectory."""
    rng = np.random.default_rng(seed)
    style = style or Style()
    rig = rig or Rig()
    margin = 120.0  # scenery beyond the last ego position stays visible up to ~80 m
    ego_len = 16.0 * n_frames / rig.fps
    road = Road.generate(rng, ego_len + 2 * margin)
    start_s = margin * 0.5
    ego = ego_trajectory(rng, road, style, rig, n_frames, start_s=start_s, stop_frames=stop_frames)
    lo, hi = 0.0, road.length
    static, lamps = _scenery(rng, road, style, lo, hi)
    actors = _actors(rng, road, style, ego, rig, moving=moving_actors)
    return World(seed=seed, style=style, rig=rig, road=road, static=static, actors=actors, ego=ego,
                 sun=_unit(np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(0.5, 0.9)])),
                 lamps=lamps)


def _unit(v):
    return v / np.linalg.norm(v)


def _box_rows(rng, road: Road, s, d, half, z_centre, material, colour, train_id, yaw_offset=0.0):
    xy, h = road.to_world(s, d)
    n = len(np.atleast_1d(s))
    return Boxes(centre=np.column_stack([xy.reshape(n, 2), np.broadcast_to(z_centre, n)]),
                 yaw=(h + yaw_offset).reshape(n), half=np.asarray(half, float).reshape(n, 3),
                 material=np.full(n, material), colour=np.asarray(colour, float).reshape(n, 3),
                 train_id=np.full(n, train_id), track=np.zeros(n, int), moving=np.zeros(n, bool),
                 tex_seed=rng.integers(0, 2**20, n))


def _scenery(rng: np.random.Generator, road: Road, st: Style, lo: float, hi: float):
    kerb = st.lane_width + st.parking_width
    outer = kerb + st.sidewalk_width
    boxes = []
    # façades: both sides, consecutive blocks with gaps
    for side in (-1, 1):
        s = lo
        while s < hi:
            w = rng.uniform(*st.facade_width)
            depth = rng.uniform(8, 15)
            setback = rng.uniform(*st.facade_setback)
            height = rng.uniform(*st.facade_height)
            d = side * (outer + setback + depth / 2)
            colour = np.array(st.facade_palette[rng.integers(len(st.facade_palette))]) * rng.uniform(0.85, 1.1)
            boxes.append(_box_rows(rng, road, s + w / 2, d, [w / 2, depth / 2, height / 2], height / 2,
                                   MAT_FACADE, np.clip(colour, 0, 1), TRAIN_ID["building"]))
            s += w + rng.uniform(*st.facade_gap)
    length = hi - lo

    def along(rate):
        n = rng.poisson(rate * length / 100)
        return np.sort(rng.uniform(lo, hi, n)), rng.choice([-1, 1], n)

    # poles (some carry a street lamp) and traffic signs on the sidewalk, near the kerb
    s, side = along(st.poles_per_100m)
    d = side * (kerb + 0.5)
    boxes.append(_box_rows(rng, road, s, d, np.tile([0.1, 0.1, 3.5], (len(s), 1)), 3.5, MAT_POLE,
                           np.tile([0.45, 0.45, 0.47], (len(s), 1)), TRAIN_ID["pole"]))
    xy, _ = road.to_world(s, side * (kerb + 0.2))
    lamps = np.column_stack([xy, np.full(len(s), 6.8)]) if len(s) else np.zeros((0, 3))
    s, side = along(st.signs_per_100m)
    d = side * (kerb + 0.4)
    boxes.append(_box_rows(rng, road, s, d, np.tile([0.05, 0.05, 1.2], (len(s), 1)), 1.2, MAT_POLE,
                           np.tile([0.5, 0.5, 0.5], (len(s), 1)), TRAIN_ID["pole"]))
    sign_colours = np.array([(0.8, 0.1, 0.1), (0.1, 0.2, 0.7), (0.9, 0.75, 0.1), (0.95, 0.95, 0.95)])
    boxes.append(_box_rows(rng, road, s, d, np.tile([0.04, 0.35, 0.35], (len(s), 1)), 2.6, MAT_SIGN,
                           sign_colours[rng.integers(0, 4, len(s))], TRAIN_ID["traffic sign"],
                           yaw_offset=0.0))
    # trees on the sidewalk's outer half: trunk + crown
    s, side = along(st.trees_per_100m)
    d = side * (kerb + st.sidewalk_width * rng.uniform(0.55, 0.85, len(s)))
    crown = rng.uniform(1.2, 2.2, len(s))
    trunk_h = rng.uniform(1.5, 2.5, len(s))
    boxes.append(_box_rows(rng, road, s, d, np.column_stack([np.full(len(s), 0.15), np.full(len(s), 0.15),
                                                              trunk_h / 2]), trunk_h / 2, MAT_TRUNK,
                           np.tile([0.35, 0.25, 0.15], (len(s), 1)), TRAIN_ID["vegetation"]))
    greens = np.column_stack([rng.uniform(0.12, 0.3, len(s)), rng.uniform(0.35, 0.55, len(s)),
                              rng.uniform(0.08, 0.2, len(s))])
    boxes.append(_box_rows(rng, road, s, d, np.column_stack([crown, crown, crown * 0.9]),
                           trunk_h + crown * 0.9, MAT_CROWN, greens, TRAIN_ID["vegetation"],
                           yaw_offset=rng.uniform(0, np.pi / 2)))
    return Boxes.concat(boxes), lamps


def _actors(rng: np.random.Generator, road: Road, st: Style, ego: Trajectory, rig: Rig, *, moving: bool):
    """Parked cars, and (if ``moving``) traffic, pedestrians and cyclists around the ego's path."""
    actors: list[Actor] = []
    track = iter(range(1, 10_000))
    kerb = st.lane_width + st.parking_width
    s_lo, s_hi = 0.0, road.length
    length = s_hi - s_lo
    duration = len(ego.s) / rig.fps
    v_ego = float(np.mean(ego.speed))

    def palette():
        return tuple(np.array(st.car_palette[rng.integers(len(st.car_palette))]) * rng.uniform(0.85, 1.1))

    # parked cars in the parking strip, both sides, in rows with gaps
    for s in np.sort(rng.uniform(s_lo, s_hi, rng.poisson(st.parked_per_100m * length / 100))):
        side = rng.choice([-1, 1])
        kind = "truck" if rng.random() < 0.08 else "car"
        actors.append(Actor(next(track), kind, car_parts(palette(), kind), s0=s,
                            d0=side * (st.lane_width + st.parking_width / 2), yaw_offset=0.0 if side < 0 else np.pi))
    # pedestrians standing on the sidewalk (instances, not dynamic)
    for s in rng.uniform(s_lo, s_hi, rng.poisson(0.3 * st.pedestrians_per_100m * length / 100)):
        side = rng.choice([-1, 1])
        actors.append(Actor(next(track), "person", person_parts(rng), s0=s,
                            d0=side * (kerb + rng.uniform(0.8, st.sidewalk_width - 0.3)),
                            yaw_offset=rng.uniform(-np.pi, np.pi)))
    if not moving:
        return actors
    s_ego0 = ego.s[0]
    # lead cars: ahead in the ego lane, about the ego's speed (the "infinite depth" case). Only some
    # drives have one: a car glued to the image centre in every frame teaches a monocular network
    # that the centre is infinitely far (on curves the auto-mask keeps it: rotation explains it
    # better than the identity). Whether a drive has one comes from its own stream, so every
    # other draw of the world is the same with or without it.
    keep = rng.spawn(1)[0]
    for i in range(st.lead_cars):
        kind = "car" if rng.random() < 0.8 else "truck"
        lead = Actor(next(track), kind, car_parts(palette(), kind), s0=s_ego0 + rng.uniform(9, 22) + 18 * i,
                     d0=-st.lane_width / 2, v_s=v_ego * rng.uniform(0.97, 1.03))
        if keep.random() < st.lead_car_probability:
            actors.append(lead)
    # other traffic in the ego lane, slower or faster, and oncoming traffic
    # (no slower than the ego, so neither the ego nor the lead car drives through them)
    for s in rng.uniform(s_ego0 + 45, s_hi, rng.poisson(st.same_lane_per_100m * length / 100)):
        kind = rng.choice(["car", "car", "car", "truck", "bus"])
        actors.append(Actor(next(track), kind, car_parts(palette(), kind), s0=s, d0=-st.lane_width / 2,
                            v_s=v_ego * rng.uniform(1.05, 1.3)))
    for s in rng.uniform(s_lo, s_hi + 15 * duration, rng.poisson(st.oncoming_per_100m * length / 100)):
        kind = rng.choice(["car", "car", "car", "truck", "bus"])
        v = rng.uniform(6, 14)
        actors.append(Actor(next(track), kind, car_parts(palette(), kind), s0=s, d0=st.lane_width / 2,
                            v_s=-v, yaw_offset=np.pi))
    # pedestrians walking along the sidewalk or crossing the road
    for s in rng.uniform(s_lo, s_hi, rng.poisson(st.pedestrians_per_100m * length / 100)):
        side = rng.choice([-1, 1])
        if rng.random() < 0.35:   # crossing
            v = rng.uniform(0.8, 1.6) * -side
            actors.append(Actor(next(track), "person", person_parts(rng), s0=s, d0=side * (kerb + 0.5),
                                v_d=v, yaw_offset=np.pi / 2 * np.sign(v)))
        else:
            v = rng.uniform(0.8, 1.8) * rng.choice([-1, 1])
            actors.append(Actor(next(track), "person", person_parts(rng), s0=s,
                                d0=side * (kerb + rng.uniform(0.5, st.sidewalk_width - 0.5)), v_s=v,
                                yaw_offset=0.0 if v > 0 else np.pi))
    # cyclists at the right edge of each lane
    for s in rng.uniform(s_lo, s_hi, rng.poisson(st.cyclists_per_100m * length / 100)):
        if rng.random() < 0.5:
            actors.append(Actor(next(track), "rider", cyclist_parts(rng), s0=s, d0=-st.lane_width + 0.6,
                                v_s=rng.uniform(3, 7)))
        else:
            actors.append(Actor(next(track), "rider", cyclist_parts(rng), s0=s, d0=st.lane_width - 0.6,
                                v_s=-rng.uniform(3, 7), yaw_offset=np.pi))
    return [a for a in actors if not _collides_with_ego(a, ego, rig)]


def _collides_with_ego(actor: Actor, ego: Trajectory, rig: Rig) -> bool:
    """True if the actor ever comes within the ego car's footprint (plus a margin)."""
    if not actor.moving:
        return False
    tau = np.arange(len(ego.s)) / rig.fps
    ds = actor.s0 + actor.v_s * tau - ego.s
    dd = actor.d0 + actor.v_d * tau - ego.d
    return bool(np.any((np.abs(ds) < 7.0) & (np.abs(dd) < 2.2)))
