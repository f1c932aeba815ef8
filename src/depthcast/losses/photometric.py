"""Photometric reconstruction error and edge-aware smoothness (thesis chapter 4, sec:loss_function_ch3).

Images are ``(B, 3, H, W)`` in [0, 1]; every function returns a per-pixel map ``(B, 1, H, W)``
unless it says otherwise, so that masking and the minimum over sources happen outside.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

# SSIM stabilisers for a dynamic range of 1 (Wang et al. 2004: K1 = 0.01, K2 = 0.03).
C1 = 0.01**2
C2 = 0.03**2


def _box3(x: torch.Tensor) -> torch.Tensor:
    """3x3 mean of a (1-pixel padded) map, valid region only: ``F.avg_pool2d(x, 3, 1)``'s numbers
    as a depthwise convolution, about 3x faster than the pooling op on CPU (forward + backward,
    benchmarks/ch4_train_step.py)."""
    C = x.shape[1]
    weight = torch.full((C, 1, 3, 3), 1.0 / 9.0, dtype=x.dtype, device=x.device)
    return F.conv2d(x, weight, groups=C)


def ssim_dissimilarity(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel ``(1 - SSIM(x, y)) / 2`` in [0, 1], channels kept: ``(B, C, H, W)``.

    Local statistics over 3x3 windows (box filter, reflection padding), the window of the
    self-supervised depth literature (Godard et al. 2017/2019); not kornia's Gaussian 11x11.
    """
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    # One pooling call for all five local moments (fewer kernel launches than five calls).
    C = x.shape[1]
    moments = _box3(torch.cat([x, y, x * x, y * y, x * y], dim=1))
    mu_x, mu_y, xx, yy, xy = moments.split(C, dim=1)
    sigma_x = xx - mu_x * mu_x
    sigma_y = yy - mu_y * mu_y
    sigma_xy = xy - mu_x * mu_y
    num = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    den = (mu_x * mu_x + mu_y * mu_y + C1) * (sigma_x + sigma_y + C2)
    return ((1 - num / den) / 2).clamp(0, 1)


def photometric_error(target: torch.Tensor, reconstruction: torch.Tensor, alpha: float = 0.15) -> torch.Tensor:
    """Thesis eq:ssim: ``pe = (1 - alpha) SSIM-dissimilarity + alpha |I_t - I_hat_t|``, mean over channels.

    ``alpha = 0.15`` weighs the L1 term (the thesis's value, i.e. 0.85 on SSIM). Works on any
    leading batch layout that ``F.avg_pool2d`` accepts: ``(B, 3, H, W)`` -> ``(B, 1, H, W)``.
    """
    l1 = (target - reconstruction).abs().mean(1, keepdim=True)
    ssim = ssim_dissimilarity(target, reconstruction).mean(1, keepdim=True)
    return (1 - alpha) * ssim + alpha * l1


def edge_aware_smoothness(disp: torch.Tensor, image: torch.Tensor, normalise: bool = True) -> torch.Tensor:
    """Thesis eq:loss-disp-smoothness: ``|d_x D| e^{-|d_x I|} + |d_y D| e^{-|d_y I|}``, averaged to a scalar.

    ``disp`` ``(B, 1, H, W)``, ``image`` ``(B, 3, H, W)`` at the same size; the image gradient is the
    channel mean of absolute differences. With ``normalise`` the disparity is divided by its
    per-image mean first (Wang et al. 2018), so the penalty cannot be lowered by shrinking the
    disparity (depth is only known up to scale).
    """
    if normalise:
        disp = disp / (disp.mean(dim=(2, 3), keepdim=True) + 1e-7)
    grad_disp_x = (disp[..., :, :-1] - disp[..., :, 1:]).abs()
    grad_disp_y = (disp[..., :-1, :] - disp[..., 1:, :]).abs()
    grad_img_x = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    grad_img_y = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (grad_disp_x * torch.exp(-grad_img_x)).mean() + (grad_disp_y * torch.exp(-grad_img_y)).mean()
