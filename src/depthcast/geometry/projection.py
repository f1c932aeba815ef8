"""Back-projection of depth maps to camera-frame points, rigid transforms of point maps, projection to pixels.

Point maps are channel-first ``(B, 3, H, W)`` so that they line up with depth ``(B, 1, H, W)``;
pixel coordinates come out as ``(B, H, W, 2)`` holding ``(u, v)``, the layout ``grid_sample``
takes. ``(u, v)`` is the pixel centre (see the package docstring).
"""

from __future__ import annotations

import functools

import torch

#: Points with z below this are "behind the camera": :func:`project` divides by ``max(z, eps)``.
EPS_DEPTH = 1e-6


def batched(M: torch.Tensor, B: int, tail: tuple[int, ...], name: str) -> torch.Tensor:
    """``M`` as ``(B, *tail)``: a ``tail``-shaped or ``(1, *tail)`` tensor is broadcast over the batch."""
    if not isinstance(M, torch.Tensor):
        raise ValueError(f"{name} must be a tensor, got {type(M).__name__}")
    if M.dim() == len(tail):
        M = M.unsqueeze(0)
    if M.dim() == len(tail) + 1 and M.shape[0] == 1 and B != 1:
        M = M.expand(B, *tail)
    if tuple(M.shape) != (B, *tail):
        want = ", ".join(str(x) for x in (B, *tail))
        raise ValueError(f"{name} must have shape ({want}) (or broadcast to it), got {tuple(M.shape)}")
    return M


def pixel_grid(H: int, W: int, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None):
    """The pixel-centre coordinates of an ``H x W`` image: ``(H, W, 2)``, ``grid[v, u] == (u, v)``."""
    v, u = torch.meshgrid(
        torch.arange(H, dtype=dtype, device=device), torch.arange(W, dtype=dtype, device=device), indexing="ij"
    )
    return torch.stack([u, v], dim=-1)


@functools.lru_cache(maxsize=16)
def _homogeneous_pixels(H: int, W: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``(3, H, W)`` ``[u, v, 1]`` of every pixel, built once per size (a training step backprojects
    at every scale and for every source); read-only, do not modify."""
    grid = pixel_grid(H, W, dtype, device)
    return torch.cat([grid.permute(2, 0, 1), torch.ones_like(grid[None, ..., 0])], dim=0)


def backproject(depth: torch.Tensor, K_inv: torch.Tensor) -> torch.Tensor:
    """Camera-frame 3D points of every pixel: ``X = D(p) K^-1 [u, v, 1]^T``.

    Args:
        depth: ``(B, 1, H, W)`` z-depth.
        K_inv: ``(B, 3, 3)`` inverse intrinsics (``(3, 3)`` broadcasts); see
            :func:`~depthcast.geometry.camera.invert_intrinsics`.

    Returns:
        ``(B, 3, H, W)`` points in the camera frame (their z equals ``depth``).
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    B, _, H, W = depth.shape
    K_inv = batched(K_inv, B, (3, 3), "K_inv").to(depth.dtype)
    rays = torch.einsum("bij,jhw->bihw", K_inv, _homogeneous_pixels(H, W, depth.dtype, depth.device))
    return rays * depth


def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply rigid transforms to point maps: ``X_a = R X_b + t`` for ``T = T_a_b``.

    Args:
        T: ``(B, 4, 4)`` (``(4, 4)`` broadcasts).
        points: ``(B, 3, *)`` channel-first points in frame *b*, any spatial shape.

    Returns:
        ``(B, 3, *)`` points in frame *a*.
    """
    if points.dim() < 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (B, 3, ...), got {tuple(points.shape)}")
    B = points.shape[0]
    T = batched(T, B, (4, 4), "T").to(points.dtype)
    flat = points.reshape(B, 3, -1)
    out = T[:, :3, :3] @ flat + T[:, :3, 3:]
    return out.reshape(points.shape)


def project(
    points: torch.Tensor, K: torch.Tensor, T: torch.Tensor | None = None, eps: float = EPS_DEPTH
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pinhole projection ``p = pi(K T X)`` of point maps, with the depth of the projected points.

    Args:
        points: ``(B, 3, *)`` points (``(B, 3, H, W)`` for a point map).
        K: ``(B, 3, 3)`` intrinsics of the camera projected into (``(3, 3)`` broadcasts).
        T: optional ``(B, 4, 4)`` transform applied first, from the points' frame to the
            camera's frame (``None``: the points are in the camera's frame already).
        eps: the division uses ``max(z, eps)``, so points at or behind the camera get finite
            (meaningless) pixels; mask them with ``z > eps``.

    Returns:
        ``pixels`` ``(B, *, 2)`` — ``(u, v)`` in the pixel-centre convention — and ``z``
        ``(B, 1, *)``, the depth of the points in the camera's frame (``<= eps``: behind it).
    """
    if points.dim() < 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (B, 3, ...), got {tuple(points.shape)}")
    B = points.shape[0]
    K = batched(K, B, (3, 3), "K").to(points.dtype)
    if T is not None:
        points = transform_points(T, points)
    flat = points.reshape(B, 3, -1)
    z = flat[:, 2:3]
    xy1 = torch.cat([flat[:, :2] / z.clamp(min=eps), torch.ones_like(z)], dim=1)  # normalised image coords
    uv = K[:, :2, :] @ xy1  # (B, 2, N)
    spatial = points.shape[2:]
    pixels = uv.reshape(B, 2, *spatial).movedim(1, -1)
    return pixels, z.reshape(B, 1, *spatial)
