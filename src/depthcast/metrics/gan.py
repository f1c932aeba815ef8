"""GAN metrics of chapter 3 (DESIGN §5): FID, KID, Inception Score, NDB/K, and the NYU depth
errors the thesis's tab:Depth_stat reports (si-log, log10) besides RMSE log and AbsRel.

FID, KID and IS are torchmetrics' (``torchmetrics.image``), K-means is scikit-learn's; this module
only adapts them to features the caller computed once (so that bootstraps resample features, not
images). The feature extractor is the caller's (here a network trained on the real images: no
Inception weights offline), so values are not comparable with the thesis's.

* FID (Heusel et al. 2017): ``|μ₁ − μ₂|² + Tr(Σ₁ + Σ₂ − 2 (Σ₁ Σ₂)^{1/2})`` between Gaussian fits
  of two sets of features.
* KID (Bińkowski et al. 2018): the unbiased squared MMD with the cubic polynomial kernel
  ``(xᵀy / D + 1)³``, mean ± std over random subsets.
* IS (Salimans et al. 2016): ``exp E_x KL(p(c|x) ‖ p(c))`` over ``splits`` parts of a random
  permutation, mean ± std (torch's unbiased std).
* NDB/K (Richardson & Weiss 2018): K-means with ``K`` bins on training samples; a bin is
  *statistically different* when a two-proportion z-test between the share of training samples
  and of generated samples falling in it rejects equality at level α (0.05); NDB/K is the share
  of such bins (lower is better). The z-test is ours (no library has NDB).
"""

from __future__ import annotations

import numpy as np
import scipy.stats
import torch
from sklearn.cluster import KMeans
from torch import nn

# K-means restarts for the NDB bins (scikit-learn keeps the lowest-inertia run)
KMEANS_N_INIT = 10


class _PrecomputedFeatures(nn.Module):
    """torchmetrics' feature-extractor slot filled by features computed beforehand: the identity,
    with the ``num_features`` attribute torchmetrics reads instead of probing with a dummy image."""

    def __init__(self, num_features: int):
        super().__init__()
        self.num_features = num_features

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return features


def _quiet(metric_class, **kwargs):
    """A torchmetrics metric built without its warning that it keeps every feature in memory
    (the features here are already in memory)."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*will save all extracted features in buffer")
        return metric_class(**kwargs)


def _as_features(x, name: str) -> torch.Tensor:
    t = torch.as_tensor(np.ascontiguousarray(x, np.float64))
    if t.ndim != 2:
        raise ValueError(f"{name} must be (N, D) features, got shape {tuple(t.shape)}")
    return t


def frechet_distance(real_feats, fake_feats) -> float:
    """FID between two ``(N, D)`` feature sets (torchmetrics' ``FrechetInceptionDistance``)."""
    from torchmetrics.image.fid import FrechetInceptionDistance

    a, b = _as_features(real_feats, "real features"), _as_features(fake_feats, "generated features")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"FID needs features of the same D, got {tuple(a.shape)} and {tuple(b.shape)}")
    if len(a) < 2 or len(b) < 2:
        raise ValueError("FID needs at least two samples per set")
    metric = FrechetInceptionDistance(feature=_PrecomputedFeatures(a.shape[1])).double()
    metric.update(a, real=True)
    metric.update(b, real=False)
    return float(metric.compute())


def kernel_distance(real_feats, fake_feats, subsets: int = 100, subset_size: int = 1000,
                    seed: int = 0) -> tuple[float, float]:
    """KID mean and std over ``subsets`` random subsets of ``min(subset_size, N)`` samples per set
    (torchmetrics' ``KernelInceptionDistance``; its subsets drawn under a fixed ``seed``)."""
    from torchmetrics.image.kid import KernelInceptionDistance

    a, b = _as_features(real_feats, "real features"), _as_features(fake_feats, "generated features")
    size = min(subset_size, len(a), len(b))
    if size < 2:
        raise ValueError("KID needs at least two samples per set")
    metric = _quiet(KernelInceptionDistance, feature=_PrecomputedFeatures(a.shape[1]), subsets=subsets,
                    subset_size=size)
    metric.update(a, real=True)
    metric.update(b, real=False)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        mean, std = metric.compute()
    return float(mean), float(std)


def split_inception_score(logits, splits: int = 10, seed: int = 0) -> tuple[float, float]:
    """Inception Score mean and std over ``splits`` parts, from classifier ``logits`` (N, C)
    (torchmetrics' ``InceptionScore``, its permutation drawn under a fixed ``seed``).

    The permutation matters: a set ordered by class (as generated, class by class) split in order
    would give parts of a single class, and an IS near 1.
    """
    from torchmetrics.image.inception import InceptionScore

    x = _as_features(logits, "logits")
    if len(x) < splits:
        raise ValueError(f"IS needs at least splits ({splits}) samples, got {len(x)}")
    metric = _quiet(InceptionScore, feature=_PrecomputedFeatures(x.shape[1]), splits=splits).double()
    metric.update(x)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        mean, std = metric.compute()
    return float(mean), float(std)


def fit_bins(x: np.ndarray, k: int, seed: int = 0) -> KMeans:
    """The NDB bins: scikit-learn's K-means (k-means++ seeding, ``KMEANS_N_INIT`` restarts, fixed
    ``seed``) fitted on training samples; ``.predict`` assigns each sample its nearest centre."""
    x = np.asarray(x, np.float64)
    if len(x) < k:
        raise ValueError(f"K-means with {k} bins needs at least {k} samples, got {len(x)}")
    return KMeans(n_clusters=k, n_init=KMEANS_N_INIT, random_state=seed).fit(x)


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
    """Non-overlapping ``size × size`` patches of ``(N, H, W)`` maps, flattened: ``(N·P, size²)``
    float64 (the dtype of the NDB bins' centres)."""
    n, h, w = maps.shape
    hh, ww = h // size, w // size
    if hh == 0 or ww == 0:
        raise ValueError(f"patch size {size} exceeds the maps' size {h}x{w}")
    m = maps[:, : hh * size, : ww * size].reshape(n, hh, size, ww, size)
    return m.transpose(0, 1, 3, 2, 4).reshape(n * hh * ww, size * size).astype(np.float64)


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
