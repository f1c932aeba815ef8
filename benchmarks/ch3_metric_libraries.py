"""Chapter 3's metrics from the field's libraries, checked against the formulas they replace.

``depthcast.metrics.gan`` takes FID, KID and IS from torchmetrics and the NDB bins from
scikit-learn's K-means; ``metrics.segmentation`` takes its confusion matrix from torchmetrics.
Before and after that switch the numbers must agree, or differ by what the library does
differently. This benchmark holds the plain formulas (the yardstick, not for use) and scores both
on fixed fixtures: Gaussian feature sets, random label maps with ignored pixels, and the NDB bins
of the synthetic NYUv2 depth maps the chapter-3 depth stage bins (train vs test, as in
``results/ch3/metrics/depth.json``'s ``real_test_ndb_k``). Timings are not its point.

``python -m depthcast bench ch3_metric_libraries`` → ``results/bench/ch3_metric_libraries.json``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import torch

from depthcast.config import load_params
from depthcast.experiments.ch3.depth import load_nyu
from depthcast.metrics.gan import fit_bins, frechet_distance, kernel_distance, ndb, patches, split_inception_score
from depthcast.metrics.segmentation import confusion_matrix


def fid_formula(a: np.ndarray, b: np.ndarray) -> float:
    mu_a, mu_b = a.mean(0), b.mean(0)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    covmean = np.real(scipy.linalg.sqrtm(cov_a @ cov_b))
    return float(((mu_a - mu_b) ** 2).sum() + np.trace(cov_a + cov_b - 2 * covmean))


def kid_formula(a: np.ndarray, b: np.ndarray) -> float:
    """Unbiased MMD² with k(x, y) = (x·y / D + 1)³ over every sample (one subset: all of them)."""
    k = lambda x, y: (x @ y.T / a.shape[1] + 1) ** 3  # noqa: E731
    m = len(a)
    kxx, kyy, kxy = k(a, a), k(b, b), k(a, b)
    return float((kxx.sum() - np.trace(kxx) + kyy.sum() - np.trace(kyy)) / (m * (m - 1)) - 2 * kxy.mean())


def is_formula(logits: np.ndarray, order: np.ndarray, splits: int = 10) -> tuple[float, float, float]:
    """Mean, unbiased std and biased std of exp(mean KL(p(c|x) ‖ p(c))) over the parts of ``order``."""
    p = torch.as_tensor(logits).softmax(1).numpy()[order]
    scores = []
    for part in np.array_split(p, splits):
        marginal = part.mean(0, keepdims=True)
        scores.append(float(np.exp((part * (np.log(part) - np.log(marginal))).sum(1).mean())))
    return float(np.mean(scores)), float(np.std(scores, ddof=1)), float(np.std(scores))


def lloyd_kmeans(x: np.ndarray, k: int, seed: int = 0, iters: int = 50) -> np.ndarray:
    """Lloyd's K-means with one k-means++ seeding (the project's own, before scikit-learn)."""
    rng = np.random.default_rng(seed)
    centres = [x[rng.integers(len(x))]]
    for _ in range(1, k):
        d2 = np.min(((x[:, None] - np.asarray(centres)[None]) ** 2).sum(-1), axis=1)
        centres.append(x[rng.choice(len(x), p=d2 / d2.sum())])
    c = np.asarray(centres)
    for _ in range(iters):
        assign = nearest(x, c)
        new = np.array([x[assign == j].mean(0) if np.any(assign == j) else c[j] for j in range(k)])
        if np.allclose(new, c):
            break
        c = new
    return c


def nearest(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    return torch.cdist(torch.as_tensor(x), torch.as_tensor(c)).argmin(1).numpy()


def run(cfg, timeit) -> dict:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(2000, 32))
    b = rng.normal(0.2, 1.3, size=(1500, 32)) + 0.1 * a[:1500, ::-1]
    fid = {"library": frechet_distance(a, b), "formula": fid_formula(a, b)}
    kid = {"library": kernel_distance(a[:1500], b, subsets=3, subset_size=1500)[0], "formula": kid_formula(a[:1500], b)}
    logits = rng.normal(0, 3, size=(1000, 10))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        order = torch.randperm(len(logits)).numpy()   # the permutation the library draws under seed 0
    lib_is = split_inception_score(logits, seed=0)
    ref_mean, ref_std, ref_std_biased = is_formula(logits, order)
    old_order = np.random.default_rng(0).permutation(len(logits))   # the project's own draw
    old_mean, _, old_std_biased = is_formula(logits, old_order)
    inception = {"library": list(lib_is), "formula_same_permutation": [ref_mean, ref_std],
                 "before_switch_own_permutation_biased_std": [old_mean, old_std_biased],
                 "note": "same permutation: equal; the parts differ from the project's own draw, and the std is "
                         "torch's unbiased one (the project used numpy's biased std)"}
    t = rng.integers(0, 19, size=(4, 96, 128))
    t[rng.random(t.shape) < 0.1] = 255
    pred = rng.integers(0, 19, size=t.shape)
    keep = t != 255
    counts = np.bincount(t[keep] * 19 + pred[keep], minlength=19 * 19).reshape(19, 19)
    cm_equal = bool((confusion_matrix(pred, t, 19) == counts).all())

    p = load_params()
    c = p.ch3.depth
    data = load_nyu(p)
    train = patches((data["train"][1] / c.max_depth).clamp(0, 1).numpy(), c.ndb_patch)
    test = patches((data["test"][1] / c.max_depth).clamp(0, 1).numpy(), c.ndb_patch)
    bins = fit_bins(train, c.ndb_bins, seed=p.ch3.seed)
    own = lloyd_kmeans(train, c.ndb_bins, seed=p.ch3.seed)
    own_train = nearest(train, own)
    ndb_real = {
        "patches": [len(train), len(test)], "bins": c.ndb_bins,
        "library_ndb_k": ndb(bins.predict(train), bins.predict(test), c.ndb_bins)[1],
        "before_switch_ndb_k": ndb(own_train, nearest(test, own), c.ndb_bins)[1],
        "library_inertia_per_patch": float(bins.inertia_ / len(train)),
        "before_switch_inertia_per_patch": float(((train - own[own_train]) ** 2).sum() / len(train)),
    }
    return {"fid": fid, "kid": kid, "inception_score": inception, "confusion_matrix_equal": cm_equal,
            "ndb_nyu_train_vs_test": ndb_real,
            "fid_relative_difference": abs(fid["library"] - fid["formula"]) / fid["formula"],
            "kid_relative_difference": abs(kid["library"] - kid["formula"]) / abs(kid["formula"])}
