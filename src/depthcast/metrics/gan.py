"""GAN metrics of chapter 3 (DESIGN §5): FID, Inception Score, NDB/K, and the NYU depth errors
the thesis's tab:Depth_stat reports (si-log, log10) besides RMSE log and AbsRel.

* FID (Heusel et al. 2017): ``|μ₁ − μ₂|² + Tr(Σ₁ + Σ₂ − 2 (Σ₁ Σ₂)^{1/2})`` between Gaussian fits
  of two sets of features. The feature extractor is the caller's (here a network trained on the
  real images: no Inception weights offline), so values are not comparable with the thesis's.
* IS (Salimans et al. 2016): ``exp E_x KL(p(c|x) ‖ p(c))`` over ``splits`` parts, mean ± std.
* NDB/K (Richardson & Weiss 2018): K-means with ``K`` bins on training samples; a bin is
  *statistically different* when a two-proportion z-test between the share of training samples
  and of generated samples falling in it rejects equality at level α (0.05); NDB/K is the share
  of such bins (lower is better).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.stats
import torch


def fid(feats_a: np.ndarray, feats_b: np.ndarray) -> float:
    a, b = np.asarray(feats_a, np.float64), np.asarray(feats_b, np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise ValueError(f"FID needs (N, D) features of the same D, got {a.shape} and {b.shape}")
    if len(a) < 2 or len(b) < 2:
        raise ValueError("FID needs at least two samples per set")
    mu_a, mu_b = a.mean(0), b.mean(0)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    covmean = scipy.linalg.sqrtm(cov_a @ cov_b)
    covmean = np.real(covmean)
    return float(((mu_a - mu_b) ** 2).sum() + np.trace(cov_a + cov_b - 2 * covmean))


def inception_score(probs: np.ndarray, splits: int = 10, seed: int = 0) -> tuple[float, float]:
    """Mean and std over ``splits`` parts of ``exp(mean KL(p(c|x) || p(c)))``; ``probs`` (N, C).

    The rows are shuffled (fixed ``seed``) before splitting: a set ordered by class (as generated
    per class) would otherwise give parts of a single class, and an IS near 1.
    """
    p = np.asarray(probs, np.float64)
    if p.ndim != 2 or len(p) < splits:
        raise ValueError(f"IS needs (N, C) probabilities with N ≥ splits ({splits}), got {p.shape}")
    p = p[np.random.default_rng(seed).permutation(len(p))]
    scores = []
    for part in np.array_split(p, splits):
        marginal = part.mean(0, keepdims=True)
        kl = (part * (np.log(part + 1e-12) - np.log(marginal + 1e-12))).sum(1)
        scores.append(float(np.exp(kl.mean())))
    return float(np.mean(scores)), float(np.std(scores))


def kmeans(x: np.ndarray, k: int, seed: int = 0, iters: int = 50) -> np.ndarray:
    """Lloyd's K-means with k-means++ seeding; returns the ``(k, D)`` centres (deterministic)."""
    x = np.asarray(x, np.float64)
    if len(x) < k:
        raise ValueError(f"K-means with {k} bins needs at least {k} samples, got {len(x)}")
    rng = np.random.default_rng(seed)
    centres = [x[rng.integers(len(x))]]
    for _ in range(1, k):
        d2 = np.min(((x[:, None] - np.asarray(centres)[None]) ** 2).sum(-1), axis=1)
        centres.append(x[rng.choice(len(x), p=d2 / d2.sum())] if d2.sum() > 0 else x[rng.integers(len(x))])
    c = np.asarray(centres)
    for _ in range(iters):
        assign = assign_bins(x, c)
        new = np.array([x[assign == j].mean(0) if np.any(assign == j) else c[j] for j in range(k)])
        if np.allclose(new, c):
            break
        c = new
    return c


def assign_bins(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
    x, c = torch.as_tensor(np.asarray(x, np.float64)), torch.as_tensor(np.asarray(centres, np.float64))
    return torch.cdist(x, c).argmin(1).numpy()


def ndb(train_bins: np.ndarray, sample_bins: np.ndarray, k: int, alpha: float = 0.05) -> tuple[int, float]:
    """(NDB, NDB/K): bins whose training and sample proportions differ (two-proportion z-test)."""
    n1, n2 = len(train_bins), len(sample_bins)
    if n1 == 0 or n2 == 0:
        raise ValueError("NDB needs training and generated samples")
    c1 = np.bincount(train_bins, minlength=k).astype(float)
    c2 = np.bincount(sample_bins, minlength=k).astype(float)
    p1, p2 = c1 / n1, c2 / n2
    pooled = (c1 + c2) / (n1 + n2)
    se = np.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(se > 0, (p1 - p2) / se, 0.0)
    pvals = 2 * scipy.stats.norm.sf(np.abs(z))
    different = int((pvals < alpha).sum())
    return different, different / k


def patches(maps: np.ndarray, size: int) -> np.ndarray:
    """Non-overlapping ``size × size`` patches of ``(N, H, W)`` maps, flattened: ``(N·P, size²)``."""
    n, h, w = maps.shape
    hh, ww = h // size, w // size
    if hh == 0 or ww == 0:
        raise ValueError(f"patch size {size} exceeds the maps' size {h}x{w}")
    m = maps[:, : hh * size, : ww * size].reshape(n, hh, size, ww, size)
    return m.transpose(0, 1, 3, 2, 4).reshape(n * hh * ww, size * size)


def nyu_depth_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """RMSE log, si-log (×100, KITTI benchmark's definition), log10 and AbsRel over valid points
    (1-D arrays of positive metric depths)."""
    gt, pred = np.asarray(gt, np.float64), np.asarray(pred, np.float64)
    if gt.shape != pred.shape or gt.ndim != 1 or gt.size == 0:
        raise ValueError("gt and pred must be non-empty 1-D arrays of equal length")
    d = np.log(pred) - np.log(gt)
    return {
        "rmse_log": float(np.sqrt(np.mean(d**2))),
        "si_log": float(np.sqrt(max(np.mean(d**2) - np.mean(d) ** 2, 0.0)) * 100),
        "log10": float(np.mean(np.abs(np.log10(pred) - np.log10(gt)))),
        "abs_rel": float(np.mean(np.abs(pred - gt) / gt)),
        "rmse": float(np.sqrt(np.mean((pred - gt) ** 2))),
    }
