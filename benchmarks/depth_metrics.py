"""Depth-metric evaluation throughput on sparse KITTI-sized (375×1242) GT maps.

``depthcast.metrics.depth.evaluate_images`` (torch, vectorised per image) against a plain
per-pixel Python reference of the same protocol; both must agree before any time counts.
"""

from __future__ import annotations

import math

import numpy as np

from depthcast.metrics.depth import CROPS, METRIC_NAMES, EvalProtocol, evaluate_images

H, W, DENSITY = 375, 1242, 0.05  # KITTI's projected HDL-64 GT covers about 5 % of pixels


def _maps(n: int, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    gts, preds = [], []
    for _ in range(n):
        dense = rng.uniform(2, 79, size=(H, W))
        gts.append(np.where(rng.random((H, W)) < DENSITY, dense, 0.0).astype(np.float32))
        preds.append((dense * rng.lognormal(0, 0.15, size=(H, W)) / 3).astype(np.float32))
    return gts, preds


def reference_image(gt: np.ndarray, pred: np.ndarray, p: EvalProtocol) -> dict[str, float]:
    """The protocol pixel by pixel, in plain Python: the yardstick, not for use."""
    top, bottom, left, right = CROPS[p.crop]
    pairs = []
    for r in range(int(top * H), int(bottom * H)):
        for c in range(int(left * W), int(right * W)):
            g = float(gt[r, c])
            if p.min_depth < g < p.max_depth:
                pairs.append((g, float(pred[r, c])))
    gs = sorted(g for g, _ in pairs)
    ps = sorted(q for _, q in pairs)
    n = len(pairs)

    def median(xs):  # sorted input; mean of the two middle values for even counts
        return xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2

    s = median(gs) / median(ps)
    acc = dict.fromkeys(["abs_rel", "sq_rel", "se", "sle", "a1", "a2", "a3"], 0.0)
    for g, q in pairs:
        q = min(max(q * s, p.min_depth), p.max_depth)
        acc["abs_rel"] += abs(g - q) / g
        acc["sq_rel"] += (g - q) ** 2 / g
        acc["se"] += (g - q) ** 2
        acc["sle"] += (math.log(g) - math.log(q)) ** 2
        ratio = max(g / q, q / g)
        for k in (1, 2, 3):
            acc[f"a{k}"] += ratio < 1.25**k
    return {"abs_rel": acc["abs_rel"] / n, "sq_rel": acc["sq_rel"] / n, "rmse": math.sqrt(acc["se"] / n),
            "rmse_log": math.sqrt(acc["sle"] / n), "a1": acc["a1"] / n, "a2": acc["a2"] / n, "a3": acc["a3"] / n}


def run(cfg, timeit) -> dict:
    protocol = EvalProtocol()
    gts, preds = _maps(cfg.n_images)
    n_ref = min(2, cfg.n_images)  # the reference is slow; per-image times are compared
    per_image, _ = evaluate_images(gts, preds, protocol)
    for i in range(n_ref):
        ref = reference_image(gts[i], preds[i], protocol)
        for k in METRIC_NAMES:
            if not math.isclose(ref[k], per_image[i][k], rel_tol=1e-6, abs_tol=1e-9):
                raise AssertionError(f"image {i} {k}: vectorised {per_image[i][k]} != reference {ref[k]}")
    fast = timeit(lambda: evaluate_images(gts, preds, protocol))
    slow = timeit(lambda: [reference_image(g, p, protocol) for g, p in zip(gts[:n_ref], preds[:n_ref])])
    fast_per_image = fast["median_s"] / cfg.n_images
    slow_per_image = slow["median_s"] / n_ref
    return {
        "gt_shape": [H, W], "gt_density": DENSITY, "n_images": cfg.n_images, "n_images_reference": n_ref,
        "vectorised": fast, "reference_per_pixel": slow,
        "vectorised_images_per_s": 1 / fast_per_image, "reference_images_per_s": 1 / slow_per_image,
        "speedup_ratio": slow_per_image / fast_per_image,
    }
