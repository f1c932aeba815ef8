"""Image statistics used to diagnose generated and adapted images.

``finest_detail_energy`` is the energy of the finest level of an orthonormal 2×2 Haar transform
on the grid of even pixel offsets: per 2×2 block ``(a b; c d)`` the three detail coefficients
``(a + b − c − d)/2``, ``(a − b + c − d)/2`` and ``(a − b − c + d)/2``, squared, summed and divided
by the block's four pixels. Because the transform is orthonormal this is the share of an image's
per-pixel energy that lives inside its 2×2 blocks — exactly where a stride-2 transposed
convolution without overlap paints its period-2 checkerboard (the blocks are those of its
output grid). A ±1 checkerboard has energy 1; a constant image 0; a ramp of slope 1 per pixel
along one axis 1/4. ``finest_detail_share`` divides by the image's whole (mean-removed) energy,
so that a network that only brightens its input scores as its input.
"""

from __future__ import annotations

import torch


def finest_detail_energy(images: torch.Tensor) -> torch.Tensor:
    """Per-image finest-scale Haar detail energy per pixel of ``(N, C, H, W)`` images → ``(N,)``.

    ``H`` and ``W`` must be even (the 2×2 blocks tile the image).
    """
    if images.ndim != 4:
        raise ValueError(f"expected (N, C, H, W) images, got shape {tuple(images.shape)}")
    h, w = images.shape[-2:]
    if h % 2 or w % 2:
        raise ValueError(f"finest_detail_energy needs an even height and width, got {h}x{w}")
    x = images.double()
    a, b = x[..., 0::2, 0::2], x[..., 0::2, 1::2]
    c, d = x[..., 1::2, 0::2], x[..., 1::2, 1::2]
    details = ((a + b - c - d) / 2) ** 2 + ((a - b + c - d) / 2) ** 2 + ((a - b - c + d) / 2) ** 2
    return (details.flatten(1).sum(1) / x[0].numel()).float()


def _variance_energy(images: torch.Tensor) -> torch.Tensor:
    """Per-image energy per pixel of the image less its per-channel mean → ``(N,)``."""
    x = images.double()
    return ((x - x.mean(dim=(-2, -1), keepdim=True)) ** 2).flatten(1).sum(1).div(x[0].numel()).float()


def finest_detail_share(images: torch.Tensor) -> float:
    """Share of a set of images' (mean-removed) energy that lives at the finest 2×2 scale.

    Summed over the images before the division, and invariant to a gain: brightening a night
    image scales both energies alike. A ±1 checkerboard has share 1.
    """
    total = float(_variance_energy(images).sum())
    if total <= 0:
        raise ValueError("the images are constant: their finest-detail share is undefined")
    return float(finest_detail_energy(images).sum()) / total


def detail_share_ratio(output: torch.Tensor, reference: torch.Tensor) -> float:
    """``finest_detail_share(output) / finest_detail_share(reference)``.

    1 = a network (an adapter, a generator) keeps its input's balance of fine detail, whatever
    gain it applies; a large ratio with a visible grid in the images is a checkerboard artefact.
    """
    if output.shape != reference.shape:
        raise ValueError(f"output {tuple(output.shape)} and reference {tuple(reference.shape)} differ in shape")
    ref = finest_detail_share(reference)
    if ref <= 0:
        raise ValueError("the reference images have no finest-scale detail: ratio undefined")
    return finest_detail_share(output) / ref
