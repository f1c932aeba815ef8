"""Appearance of the synthetic world: textures anchored to surfaces, Lambertian light, weather.

Textures are functions of a surface point's coordinates in the frame of the box it belongs to
(world coordinates for the ground), so a moving car carries its texture with it. Shading is
Lambertian under a fixed sun plus an ambient term (no view dependence): static surfaces are
photometrically consistent between frames, the premise of self-supervision. One deliberate
exception: texture octaves finer than about two pixels fade to their mean, and stripes (lane
markings, windows) are box-filtered over the pixel footprint (an anti-aliasing pre-filter). The
footprint grows with distance, so a surface seen from farther away looks slightly smoother;
without the pre-filter, aliasing would cost far more photometric consistency than it does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from depthcast.data.synth import world as W


@dataclass(frozen=True)
class Lighting:
    """One lighting / weather condition."""

    name: str
    sun: float = 0.75                # direct light strength
    ambient: float = 0.45
    sky_zenith: tuple = (0.33, 0.52, 0.85)
    sky_horizon: tuple = (0.78, 0.84, 0.92)
    clouds: float = 0.25
    exposure: float = 1.0
    night: bool = False              # street lamps, headlights, lit windows, car lights
    fog_visibility: float | None = None   # metres (Koschmieder: contrast 5 % at this distance)
    fog_colour: tuple = (0.75, 0.77, 0.80)
    rain: bool = False
    snow: bool = False
    noise: float = 0.0               # sensor noise std (images in [0, 1])
    wet: float = 0.0                 # darkens the road (wet asphalt)


CONDITIONS = {
    "day": Lighting("day"),
    "overcast": Lighting("overcast", sun=0.1, ambient=0.8, sky_zenith=(0.62, 0.64, 0.67),
                         sky_horizon=(0.78, 0.79, 0.80), clouds=0.1, exposure=0.95),
    "rain": Lighting("rain", sun=0.05, ambient=0.6, sky_zenith=(0.45, 0.47, 0.50),
                     sky_horizon=(0.6, 0.61, 0.63), clouds=0.15, rain=True, wet=0.4, exposure=0.9,
                     noise=0.01, fog_visibility=250.0, fog_colour=(0.55, 0.57, 0.6)),
    "snow": Lighting("snow", sun=0.2, ambient=0.75, sky_zenith=(0.72, 0.74, 0.78),
                     sky_horizon=(0.85, 0.86, 0.88), clouds=0.1, snow=True, exposure=0.95,
                     fog_visibility=300.0, fog_colour=(0.85, 0.86, 0.88)),
    "fog": Lighting("fog", sun=0.1, ambient=0.75, sky_zenith=(0.78, 0.79, 0.80),
                    sky_horizon=(0.8, 0.81, 0.82), clouds=0.0, fog_visibility=60.0),
    "night": Lighting("night", sun=0.0, ambient=0.025, sky_zenith=(0.01, 0.012, 0.03),
                      sky_horizon=(0.05, 0.05, 0.08), clouds=0.0, night=True, noise=0.035,
                      exposure=1.0),
}
WEATHER = ("overcast", "rain", "snow", "fog")


# ------------------------------------------------------------------------------------ noise
def _hash(ix: torch.Tensor, iy: torch.Tensor, seed: torch.Tensor | int) -> torch.Tensor:
    """Deterministic hash of integer lattice points -> float in [0, 1)."""
    h = ix * 73856093 + iy * 19349663 + torch.as_tensor(seed, dtype=torch.long) * 83492791
    h = (h ^ (h >> 13)) * 0x5BD1E995
    h = (h ^ (h >> 15)) * 0x27D4EB2D
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).to(torch.float32) / float(1 << 24)


def value_noise(p: torch.Tensor, seed) -> torch.Tensor:
    """Smooth 2-D value noise at points (P,2): values in [0,1], lattice spacing 1."""
    f = torch.floor(p)
    i = f.long()
    u = p - f
    u = u * u * (3 - 2 * u)
    ix, iy = i[:, 0], i[:, 1]
    # the four lattice corners in one hash call (per-op overhead dominates on small inputs)
    a, b, c, d = _hash(torch.stack([ix, ix + 1, ix, ix + 1]), torch.stack([iy, iy, iy + 1, iy + 1]), seed)
    return (a * (1 - u[:, 0]) + b * u[:, 0]) * (1 - u[:, 1]) + (c * (1 - u[:, 0]) + d * u[:, 0]) * u[:, 1]


def fbm(p: torch.Tensor, seed, wavelength: float, octaves: int, footprint: torch.Tensor) -> torch.Tensor:
    """Multi-octave noise in [0,1] (mean 0.5); octaves below ~2 pixels fade to the mean."""
    total = torch.zeros(p.shape[0])
    norm = 0.0
    for k in range(octaves):
        lam = wavelength / 2 ** k
        amp = 0.5 ** k
        fade = ((lam / footprint - 2.0) / 2.0).clamp(0, 1)
        n = value_noise(p / lam + 17.3 * k, seed * 31 + k)
        total = total + amp * (fade * n + (1 - fade) * 0.5)
        norm += amp
    return total / norm


def band(x: torch.Tensor, lo: float | torch.Tensor, hi: float | torch.Tensor, fp: torch.Tensor) -> torch.Tensor:
    """Area coverage of the interval [lo, hi] by a pixel of width ``fp`` centred at x (box filter)."""
    a = ((x - lo) / fp + 0.5).clamp(0, 1)
    b = ((hi - x) / fp + 0.5).clamp(0, 1)
    return (a + b - 1).clamp(0, 1)


def periodic_band(x: torch.Tensor, period: float, lo: float, hi: float, fp: torch.Tensor) -> torch.Tensor:
    """Coverage of [lo, hi] repeated with ``period`` (0 <= lo < hi <= period)."""
    r = torch.remainder(x, period)
    return band(r, lo, hi, fp) + band(r, lo - period, hi - period, fp) + band(r, lo + period, hi + period, fp)


def fade_with_footprint(size: float | torch.Tensor, fp: torch.Tensor) -> torch.Tensor:
    """1 where a detail of ``size`` metres spans >= 4 pixels, 0 below 2 (the fbm octave rule)."""
    return ((size / fp - 2.0) / 2.0).clamp(0, 1)


def cells(u: torch.Tensor, v: torch.Tensor, width: float, height: float, joint: float, seed, fp: torch.Tensor,
          stagger: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """A wall of bricks / blocks / slabs: (joint coverage (P,), per-cell tone (P,) in [0, 1]).

    Rows of ``height``, cells of ``width`` (every other row shifted by half a cell when
    ``stagger``), joints ``joint`` wide and box-filtered like the stripes. A cell's tone is a
    hash of its index, faded to 0.5 where cells get smaller than a few pixels: the tone jumps
    only inside a joint, and never aliases.
    """
    row = torch.floor(v / height)
    shifted = u + (torch.remainder(row, 2) * (width / 2) if stagger else 0.0)
    col = torch.floor(shifted / width)
    joints = torch.maximum(periodic_band(v, height, 0.0, joint, fp), periodic_band(shifted, width, 0.0, joint, fp))
    tone = _hash(col.long(), row.long(), seed)
    return joints, 0.5 + (tone - 0.5) * fade_with_footprint(height, fp)


def soft_step(x: torch.Tensor, edge: float, fp: torch.Tensor, slope: float) -> torch.Tensor:
    """Anti-aliased ``x > edge`` for a field that changes by about ``slope`` per metre."""
    return ((x - edge) / (0.02 + slope * fp) + 0.5).clamp(0, 1)


# --------------------------------------------------------------------------------- albedo
def _lerp(a, b, w):
    a = torch.as_tensor(a, dtype=torch.float32)
    b = torch.as_tensor(b, dtype=torch.float32)
    return a + (b - a) * w[..., None]


def _asphalt_detail(xy: torch.Tensor, fp: torch.Tensor, seed: int, k: float) -> torch.Tensor:
    """Brightness factor (P,) of detailed asphalt: fine grain, repair patches, tar-sealed cracks."""
    grain = fbm(xy, seed + 11, 0.8, 5, fp)
    patches = soft_step(fbm(xy, seed + 12, 5.0, 3, fp), 0.6, fp, 0.2)
    crack = fbm(xy, seed + 13, 3.0, 2, fp)
    cracks = band(crack, 0.49, 0.51, fp / 3.0 + 1e-3)   # the noise moves ~1/3 per metre: about 6 cm wide
    return 1 + k * (1.3 * (grain - 0.5) - 0.3 * patches - 0.5 * cracks)


def ground_albedo(s: torch.Tensor, d: torch.Tensor, xy: torch.Tensor, fp: torch.Tensor, style: W.Style,
                  light: Lighting, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground albedo (P,3) and trainId (P,) from road coordinates (s, d) and world xy.

    Road, sidewalk and terrain blend by their area coverage of the pixel; each texture is only
    evaluated where its material covers some of the pixel.
    """
    ad = d.abs()
    road_half = style.lane_width + style.parking_width
    kerb_out = road_half + style.sidewalk_width
    w_sidewalk = band(ad, road_half, kerb_out, fp)
    w_terrain = ((ad - kerb_out) / fp + 0.5).clamp(0, 1)
    w_road = (1 - w_sidewalk - w_terrain).clamp(0, 1)
    albedo = torch.zeros(len(s), 3)
    snow = (lambda i, k: (fbm(xy[i], seed + 5, 1.5, 4, fp[i]) > 0.42).float()[:, None] * k) if light.snow else None

    i = torch.nonzero(w_road > 0)[:, 0]
    if len(i):
        grain = fbm(xy[i], seed + 1, 3.0, 5, fp[i])
        asphalt = style.asphalt * (0.75 + 0.5 * grain) * (1 - light.wet)
        if style.texture_detail:
            asphalt = asphalt * _asphalt_detail(xy[i], fp[i], seed, style.texture_detail)
        road = torch.stack([asphalt, asphalt, asphalt * 1.04], -1)
        # lane markings: dashed centre line, solid lane edges (at the parking strip)
        centre = band(d[i], -0.075, 0.075, fp[i]) * periodic_band(s[i], 9.0, 0.0, 3.0, fp[i])
        edge = band(ad[i], style.lane_width - 0.06, style.lane_width + 0.06, fp[i])
        paint = (centre + edge).clamp(0, 1) * (0.85 + 0.1 * grain)
        road = road * (1 - paint[:, None]) + 0.82 * paint[:, None]
        if snow:
            cover = snow(i, 0.35)
            road = road * (1 - cover) + 0.8 * cover
        albedo[i] += road * w_road[i, None]
    i = torch.nonzero(w_sidewalk > 0)[:, 0]
    if len(i):
        joints = periodic_band(s[i], 0.8, 0.0, 0.04, fp[i]) + periodic_band(d[i], 0.8, 0.0, 0.04, fp[i])
        sw = 0.52 * (0.85 + 0.3 * fbm(xy[i], seed + 2, 2.0, 4, fp[i])) * (1 - 0.25 * joints.clamp(0, 1))
        if style.texture_detail:  # paving slabs of their own tone, darker joints
            k = style.texture_detail
            slab_joints, tone = cells(s[i], d[i], 0.8, 0.8, 0.04, seed + 7, fp[i], stagger=False)
            sw = sw * (1 + k * (0.5 * (tone - 0.5) - 0.3 * slab_joints))
        sidewalk = torch.stack([sw, sw * 0.98, sw * 0.95], -1)
        if snow:
            cover = snow(i, 1.0)
            sidewalk = sidewalk * (1 - cover) + 0.9 * cover
        albedo[i] += sidewalk * w_sidewalk[i, None]
    i = torch.nonzero(w_terrain > 0)[:, 0]
    if len(i):
        veg = fbm(xy[i], seed + 3, 4.0, 5, fp[i])
        terrain = _lerp((0.25, 0.34, 0.14), (0.38, 0.32, 0.2), veg) * \
            (0.8 + 0.4 * fbm(xy[i], seed + 4, 0.8, 3, fp[i]))[:, None]
        if style.texture_detail:  # grass tufts and bare patches
            k = style.texture_detail
            terrain = terrain * (1 + k * (0.8 * fbm(xy[i], seed + 8, 0.4, 4, fp[i]) - 0.4))[:, None]
        if light.snow:
            terrain = terrain * 0.1 + 0.85
        albedo[i] += terrain * w_terrain[i, None]
    train_id = torch.where(ad < road_half, W.TRAIN_ID["road"],
                           torch.where(ad < kerb_out, W.TRAIN_ID["sidewalk"], W.TRAIN_ID["terrain"]))
    return albedo, train_id


def face_coords(local: torch.Tensor, axis: torch.Tensor, half: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """2-D texture coordinates on a box face: (horizontal along the face, height above the bottom)."""
    horiz = torch.where(axis == 0, local[:, 1], local[:, 0])
    height = local[:, 2] + half[:, 2]
    roof = axis == 2
    uv = torch.stack([horiz, torch.where(roof, local[:, 1], height)], -1)
    return uv, height


def box_albedo(local: torch.Tensor, axis: torch.Tensor, sign: torch.Tensor, fp: torch.Tensor,
               material: torch.Tensor, colour: torch.Tensor, half: torch.Tensor, seed: torch.Tensor,
               light: Lighting, detail: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Albedo (P,3) and emitted light (P,3) of box surfaces from their box-frame hit points.

    ``detail`` is :attr:`Style.texture_detail` (0: the smooth look).
    """
    uv, height = face_coords(local, axis, half)
    base = colour.to(torch.float32)
    out = base * (0.85 + 0.3 * fbm(uv + seed[:, None].float() * 0.01, seed, 1.5, 4, fp))[:, None]
    emit = torch.zeros_like(out)
    vertical = axis != 2
    if detail:
        out = _box_detail(out, uv, axis, sign, fp, material, half, seed, detail)
    # façades: a grid of windows above the ground floor; at night some are lit
    fac = (material == W.MAT_FACADE) & vertical
    if bool(fac.any()):
        hz, vt = uv[fac, 0] + half[fac, 0] + half[fac, 1], uv[fac, 1]
        win = periodic_band(hz, 3.0, 0.8, 2.2, fp[fac]) * periodic_band(vt, 3.2, 0.9, 2.5, fp[fac])
        win = win * (vt > 2.8).float() * (vt < 2 * half[fac, 2] - 0.6).float()
        glass = torch.tensor([0.10, 0.12, 0.16]) * (0.8 + 0.4 * value_noise(
            torch.stack([torch.floor(hz / 3.0), torch.floor(vt / 3.2)], -1), seed[fac] + 11))[:, None]
        out[fac] = out[fac] * (1 - win[:, None]) + glass * win[:, None]
        if light.night:
            lit = (value_noise(torch.stack([torch.floor(hz / 3.0) + 0.5, torch.floor(vt / 3.2) + 0.5], -1),
                               seed[fac] + 12) > 0.62).float()
            emit[fac] = torch.tensor([0.9, 0.75, 0.45]) * (win * lit)[:, None]
    # car cabins are mostly glass; car bodies get dark tyres/bumpers and, at night, lights
    cab = (material == W.MAT_CABIN) & vertical
    if bool(cab.any()):
        g = band(uv[cab, 1], 0.08, 2 * half[cab, 2] - 0.06, fp[cab])
        out[cab] = out[cab] * (1 - g[:, None]) + torch.tensor([0.08, 0.09, 0.11]) * g[:, None]
    car = (material == W.MAT_CAR) & vertical
    if bool(car.any()):
        low = band(uv[car, 1], -1.0, 0.32, fp[car])
        out[car] = out[car] * (1 - low[:, None]) + torch.tensor([0.05, 0.05, 0.05]) * low[:, None]
        tall = half[car, 2] > 1.0   # buses and trucks: a band of side windows
        wband = band(uv[car, 1], 1.6, 2 * half[car, 2] - 0.4, fp[car]) * tall.float() * (axis[car] == 1).float()
        out[car] = out[car] * (1 - wband[:, None]) + torch.tensor([0.08, 0.09, 0.11]) * wband[:, None]
        if light.night:
            ends = axis[car] == 0   # front (+x) and rear (-x) faces
            y = uv[car, 0].abs()
            lamp = band(uv[car, 1], 0.5, 0.75, fp[car]) * band(y, half[car, 1] - 0.45, half[car, 1] - 0.1, fp[car])
            lamp = lamp * ends.float()
            front = (sign[car] > 0).float()
            head, tail = torch.tensor([2.5, 2.4, 2.1]), torch.tensor([1.6, 0.1, 0.05])  # white ahead, red behind
            colour_l = front[:, None] * head + (1 - front)[:, None] * tail
            emit[car] = colour_l * lamp[:, None]
    crown = material == W.MAT_CROWN
    if bool(crown.any()):
        leaf = fbm(uv[crown] * 1.7, seed[crown] + 5, 0.6, 3, fp[crown])
        out[crown] = base[crown] * (0.6 + 0.8 * leaf)[:, None]
    wood = material == W.MAT_FLOOR
    if bool(wood.any()):
        plank = periodic_band(local[wood, 0], 0.18, 0.0, 0.012, fp[wood])
        out[wood] = out[wood] * (1 - 0.4 * plank)[:, None]
    if light.snow:
        roof = (axis == 2) & (sign > 0)
        out[roof] = 0.9
    return out.clamp(0, 1), emit


def _box_detail(out: torch.Tensor, uv: torch.Tensor, axis: torch.Tensor, sign: torch.Tensor, fp: torch.Tensor,
                material: torch.Tensor, half: torch.Tensor, seed: torch.Tensor, k: float) -> torch.Tensor:
    """Street detail on boxes (before windows and car parts are painted over it).

    Façades are brick, stone blocks or plaster (by their texture seed), with a dark plinth,
    shop fronts and coloured shop signs on the ground floor; trunks get bark, crowns finer
    leaves, car bodies a waist-line highlight and door seams, car ends a number plate.
    """
    out = out.clone()
    vertical = axis != 2
    fac = (material == W.MAT_FACADE) & vertical
    if bool(fac.any()):
        u = uv[fac, 0] + half[fac, 0] + half[fac, 1]   # >= 0 along the face
        v, f, sd = uv[fac, 1], fp[fac], seed[fac]
        kind = torch.remainder(sd, 3)
        brick_j, brick_t = cells(u, v, 0.5, 0.25, 0.03, sd + 21, f)
        stone_j, stone_t = cells(u, v, 1.2, 0.6, 0.05, sd + 22, f)
        plaster = fbm(torch.stack([u, v], -1), sd + 23, 1.0, 6, f) - 0.5
        stains = fbm(torch.stack([u * 0.5, v], -1), sd + 24, 4.0, 2, f) - 0.5
        factor = torch.where(kind == 0, 1 + 0.7 * (brick_t - 0.5) - 0.45 * brick_j,
                             torch.where(kind == 1, 1 + 0.5 * (stone_t - 0.5) - 0.5 * stone_j,
                                         1 + 1.1 * plaster)) + 0.5 * stains
        plinth = band(v, -1.0, 0.5, f)
        factor = factor * (1 - 0.45 * plinth)
        # ground floor (0.6-3.0 m): per 3-m bay a shop window below a sign, or a plain wall
        bay = torch.floor(u / 3.0)
        shop = _hash(bay.long(), torch.zeros_like(bay).long(), sd + 25) > 0.45
        front = band(v, 0.6, 2.3, f) * periodic_band(u, 3.0, 0.4, 2.6, f) * shop.float()
        sign = band(v, 2.45, 2.95, f) * periodic_band(u, 3.0, 0.2, 2.8, f) * shop.float()
        hue = _hash(bay.long(), torch.ones_like(bay).long(), sd + 26)
        sign_rgb = torch.stack([0.2 + 0.7 * hue, 0.9 - 0.6 * hue, 0.3 + 0.5 * (1 - (2 * hue - 1).abs())], -1)
        letters = periodic_band(u, 0.35, 0.0, 0.18, f) * band(v, 2.6, 2.8, f) * fade_with_footprint(0.18, f)
        sign_rgb = sign_rgb * (1 - 0.7 * letters[:, None])
        albedo = out[fac] * (1 + k * (factor - 1))[:, None]
        glass = torch.tensor([0.12, 0.14, 0.17]) * (0.7 + 0.6 * fbm(torch.stack([u, v], -1), sd + 27, 2.0, 3, f))[:, None]
        albedo = albedo * (1 - k * front[:, None]) + glass * (k * front[:, None])
        albedo = albedo * (1 - k * sign[:, None]) + sign_rgb * (k * sign[:, None])
        # window frames and sills (the windows are painted on top, inside the frames)
        frame = periodic_band(u, 3.0, 0.7, 2.3, f) * periodic_band(v, 3.2, 0.8, 2.6, f) * (v > 2.8).float()
        albedo = albedo * (1 - 0.8 * k * frame[:, None]) + 0.85 * (0.8 * k * frame[:, None])
        out[fac] = albedo
    trunk = material == W.MAT_TRUNK
    if bool(trunk.any()):
        bark = fbm(uv[trunk] * torch.tensor([4.0, 0.7]), seed[trunk] + 28, 0.5, 4, fp[trunk])
        out[trunk] = out[trunk] * (1 + k * (1.0 * bark - 0.5))[:, None]
    crown = material == W.MAT_CROWN
    if bool(crown.any()):
        leaves = fbm(uv[crown], seed[crown] + 29, 0.25, 4, fp[crown])
        out[crown] = out[crown] * (1 + k * (1.2 * leaves - 0.6))[:, None]
    car = (material == W.MAT_CAR) & vertical
    if bool(car.any()):
        u, v, f = uv[car, 0], uv[car, 1], fp[car]
        side = (axis[car] == 1).float()
        ends = (axis[car] == 0).float()
        waist = band(v, 0.55, 0.68, f) * side
        seams = (band(u, -0.35, -0.32, f) + band(u, 0.55, 0.58, f)) * band(v, 0.3, 0.8, f) * side
        plate = band(u, -0.26, 0.26, f) * band(v, 0.35, 0.47, f) * ends
        dirt = fbm(torch.stack([u, v], -1), seed[car] + 30, 0.6, 4, f) - 0.5
        tall = (half[car, 2] > 1.0).float() * side   # lorries and buses: ribbed panels
        ribs = periodic_band(u, 1.1, 0.0, 0.08, f) * tall
        factor = 1 + 0.35 * waist - 0.5 * seams.clamp(0, 1) + 0.6 * dirt - 0.35 * ribs
        albedo = out[car] * (1 + k * (factor - 1))[:, None]
        out[car] = albedo * (1 - k * plate[:, None]) + 0.9 * (k * plate[:, None])
    return out.clamp(0, 1)


# --------------------------------------------------------------------------------- light
def sky_colour(directions: torch.Tensor, light: Lighting, seed: int) -> torch.Tensor:
    """Sky (P,3) as a function of the viewing direction only (it lies at infinity)."""
    d = directions / directions.norm(dim=1, keepdim=True)
    elev = d[:, 2].clamp(min=0)
    w = (elev * 2.5).clamp(0, 1)
    sky = _lerp(light.sky_horizon, light.sky_zenith, w)
    if light.clouds:
        p = d[:, :2] / (d[:, 2:3].clamp(min=0.03)) * 4.0
        c = fbm(p, seed + 9, 6.0, 4, torch.full_like(elev, 0.05))
        cover = ((c - 0.5) * 3).clamp(0, 1) * light.clouds * 2
        sky = sky * (1 - cover[:, None]) + 0.95 * cover[:, None]
    return sky


def irradiance(points: torch.Tensor, normals: torch.Tensor, sun: np.ndarray, light: Lighting,
               lamps: np.ndarray, headlight: tuple[np.ndarray, np.ndarray] | None) -> torch.Tensor:
    """Lambertian irradiance (P,): ambient + sun, and at night street lamps and headlights."""
    e = light.ambient + light.sun * (normals @ torch.as_tensor(sun, dtype=torch.float32)).clamp(min=0)
    if light.night:
        for L in lamps:
            v = torch.as_tensor(L, dtype=torch.float32) - points
            r2 = (v * v).sum(1).clamp(min=1.0)
            e = e + 14.0 * ((normals * v).sum(1) / r2.sqrt()).clamp(min=0) / r2
        if headlight is not None:
            pos, fwd = (torch.as_tensor(a, dtype=torch.float32) for a in headlight)
            v = pos - points
            r2 = (v * v).sum(1).clamp(min=1.0)
            vn = v / r2.sqrt()[:, None]
            cone = ((-vn @ fwd) - 0.85).clamp(min=0) / 0.15
            e = e + 60.0 * cone ** 2 * (normals * vn).sum(1).clamp(min=0) / r2
    return e


def finish(rgb_linear: torch.Tensor, distance: torch.Tensor, light: Lighting, rng: np.random.Generator,
           shape: tuple[int, int]) -> np.ndarray:
    """Fog, precipitation, sensor noise and gamma: linear (H·W,3) -> uint8 image (H,W,3).

    ``distance`` (H·W,) along each pixel's ray, 0 for sky.
    """
    H, Wd = shape
    img = rgb_linear.reshape(H, Wd, 3)
    if light.fog_visibility:
        beta = 3.0 / light.fog_visibility
        dist = torch.where(distance > 0, distance, torch.full_like(distance, 1e4)).reshape(H, Wd, 1)
        trans = torch.exp(-beta * dist)
        img = img * trans + torch.tensor(light.fog_colour) * (1 - trans)
    img = img.clamp(0, 1) ** (1 / 2.2)
    if light.rain:
        n = int(0.004 * H * Wd)
        ys, xs = rng.integers(0, H, n), rng.integers(0, Wd, n)
        length = max(2, H // 24)
        for k in range(length):
            yy = np.clip(ys + k, 0, H - 1)
            xx = np.clip(xs + k // 3, 0, Wd - 1)
            img[yy, xx] = img[yy, xx] * 0.6 + 0.35
    if light.snow:
        n = int(0.006 * H * Wd)
        ys, xs = rng.integers(0, H, n), rng.integers(0, Wd, n)
        img[ys, xs] = 0.95
    if light.noise:
        img = img + torch.as_tensor(rng.normal(0, light.noise, img.shape), dtype=torch.float32)
    return (img.clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()
