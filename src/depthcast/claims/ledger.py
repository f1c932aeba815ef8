"""The thesis's claims (DESIGN §7), each tested on the result files its chapter writes.

A claim whose files do not exist yet reads "not measured yet". The file names below are the
contract with the chapters' evaluation stages (see :mod:`depthcast.claims.evidence`).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from depthcast.claims.evidence import (
    PER_CATEGORY_MEAN,
    PER_CATEGORY_MEAN_CLASS,
    VERDICT_OF_SIGN,
    all_of,
    combined_verdict,
    deciding,
    equivalent,
    grows_with,
    not_measured,
    paired_improvement,
    paired_improvement_over_seeds,
    paired_values,
    per_image,
    per_seed,
    rankings_differ,
    seed_improvement,
    share_of_flags,
    share_of_items,
    subset_gap,
)
from depthcast.claims.registry import REGISTRY, ClaimResult, claim
from depthcast.layout import RESULTS

DEPTH = ["abs_rel", "rmse", "rmse_log"]


def _summary(root: Path, rel: str) -> dict | None:
    """A stage's JSON summary under ``root`` (its metrics file), or None if it is not there."""
    path = root / rel
    return json.loads(path.read_text()) if path.is_file() else None


def _only_if(result: ClaimResult, precondition: ClaimResult, failed: str) -> ClaimResult:
    """``result``, if ``precondition`` (a comparison that makes it informative) is reproduced;
    else "inconclusive", saying why (``failed``); "not measured yet" while either lacks its files."""
    if result.verdict == "not measured yet" or precondition.verdict == "not measured yet":
        return all_of([result, precondition])
    if precondition.verdict != "reproduced":
        return ClaimResult("inconclusive", result.effect, result.interval,
                           f"{result.detail} | but {failed}: {precondition.detail}",
                           tuple(dict.fromkeys(result.files + precondition.files)))
    return result


# ------------------------------------------------------------------------------------ chapter 3
@claim("C3.1", "ch3", "An optimal baseline D accepts most real a-contrario pairs (thesis: 99.9 % wrongly "
       "classified); the a contrario D rejects most (thesis: 91.9 %).")
def _c3_1(root: Path) -> ClaimResult:
    # items: validation images' real-a-contrario pairs (x̃, y), judged real when most of their
    # patches are, by each model's optimal D at the end of training (depthcast.experiments.ch3).
    # Rejecting them is only conditionality if the same D accepts the real conditional pairs (x, y):
    # a D that calls everything fake must fail this claim
    note = "(optimal D, end of training; the AUC between the two pairings is in tab:ch3_conditionality)"
    return all_of([
        share_of_items(root, "ch3/per_image/conditionality_acontrario.csv", "judged_real", expect_above_half=False,
                       extra=note),
        _real_conditional_accepted(root, "strategy1", "(the a contrario D accepts the real conditional pairs)"),
        share_of_items(root, "ch3/per_image/conditionality_baseline.csv", "judged_real", expect_above_half=True,
                       extra="(the baseline's optimal D accepts the real a-contrario pairs)"),
    ])


def _real_conditional_accepted(root: Path, model: str, extra: str) -> ClaimResult:
    """The share of validation images whose real conditional pair ``model``'s optimal D judges
    real, above one half (``ch3/metrics/conditionality.json``: the stage summarises them as a share
    of ``val_images``)."""
    rel = "ch3/metrics/conditionality.json"
    if (data := _summary(root, rel)) is None:
        return not_measured([rel], f"missing: {rel}")
    try:
        last = data["models"][model]["lengths"][-1]["optimal"]["summary"]["real_conditional"]
        n = int(data["_meta"]["val_images"])
    except (KeyError, IndexError, TypeError):
        return not_measured([rel], f"{rel} has no optimal-D summary of the real conditional pairs of {model!r}")
    k = round(float(last["images_judged_real"]) * n)
    return share_of_flags(np.r_[np.ones(k), np.zeros(n - k)], "real conditional judged real", True, [rel], extra)


@claim("C3.2", "ch3", "A contrario improves pix2pix image→depth (RMSE log, si-log, log10, AbsRel; 6 seeds).")
def _c3_2(root: Path) -> ClaimResult:
    return seed_improvement(root, per_seed("ch3", "depth_pix2pix"), per_seed("ch3", "depth_pix2pix_acontrario"),
                            ["rmse_log", "si_log", "log10", "abs_rel"])


@claim("C3.3", "ch3", "A contrario improves label→image mIoU and converges faster.")
def _c3_3(root: Path) -> ClaimResult:
    final = paired_improvement(root, per_image("ch3", "label2image_baseline"), per_image("ch3", "label2image_acontrario"),
                               ["miou"], extra="(final mIoU, per validation image)")
    return all_of([final, _curve_gain(root, "ch3/metrics/label2image.json", "baseline", "strategy1", "miou")])


def _curve_gain(root: Path, rel: str, baseline: str, method: str, metric: str) -> ClaimResult:
    """Converges faster: ``method``'s validation curve (``models.<name>.history`` of ``rel``) lies
    above ``baseline``'s, paired by evaluation step (the mean gain over the steps after the first
    is the gain in area under the curve; step 0 is the shared initialisation)."""
    if (data := _summary(root, rel)) is None:
        return not_measured([rel], f"missing: {rel}")
    models = data.get("models", {})
    try:
        curves = [{int(h["step"]): float(h[metric]) for h in models[name]["history"]} for name in (baseline, method)]
    except (KeyError, TypeError, ValueError):
        return not_measured([rel], f"{rel} has no {metric} history of {baseline!r} and {method!r}")
    steps = sorted(s for s in set(curves[0]) & set(curves[1]) if s > 0)
    return paired_values([curves[0][s] for s in steps], [curves[1][s] for s in steps], metric, [rel],
                         extra=f"(area under the {metric} curve, paired by evaluation step: steps {steps})")


@claim("C3.4", "ch3", "A contrario improves class-conditional accuracy without worse IS/FID.")
def _c3_4(root: Path) -> ClaimResult:
    accuracy = paired_improvement(root, per_image("ch3", "single_label_baseline"),
                                  per_image("ch3", "single_label_acontrario"), ["accuracy"])
    return all_of([accuracy, _set_level(root, "ch3/metrics/single_label.json", ("is_improvement", "fid_improvement"),
                                        "(IS/FID: paired bootstrap over the generated images, computed by the stage; "
                                        "'without worse' is read as 'better': an interval across 0 is inconclusive)")])


def _set_level(root: Path, rel: str, keys: tuple[str, ...], extra: str) -> ClaimResult:
    """Set-level effects whose bootstrap intervals the stage computed (``comparison`` in ``rel``),
    under the ledger's verdict rule (interval above 0 → reproduced, below → not reproduced)."""
    if (data := _summary(root, rel)) is None:
        return not_measured([rel], f"missing: {rel}")
    comp = data.get("comparison", {})
    if not all(k in comp for k in keys):
        return not_measured([rel], f"{rel} has no comparison.{'/'.join(keys)}")
    verdicts = [VERDICT_OF_SIGN[1 if comp[k]["low"] > 0 else -1 if comp[k]["high"] < 0 else 0] for k in keys]
    head = comp[keys[deciding(verdicts)]]
    detail = "; ".join(f"{k}: {comp[k]['effect']:+.4g} [{comp[k]['low']:+.4g}, {comp[k]['high']:+.4g}] (n={comp[k]['n']})"
                       for k in keys)
    return ClaimResult(combined_verdict(verdicts), head["effect"], (head["low"], head["high"]), f"{detail} {extra}",
                       (rel,))


@claim("C3.5", "ch3", "A contrario improves image→label mIoU.")
def _c3_5(root: Path) -> ClaimResult:
    return paired_improvement(root, per_image("ch3", "image2label_baseline"), per_image("ch3", "image2label_acontrario"),
                              ["miou"])


@claim("C3.6", "ch3", "A contrario lowers NDB/K (less mode collapse).")
def _c3_6(root: Path) -> ClaimResult:
    return seed_improvement(root, per_seed("ch3", "depth_pix2pix"), per_seed("ch3", "depth_pix2pix_acontrario"), ["ndb_k"],
                            extra="(NDB/K of the generated test depth maps at the end of training, one per seed)")


@claim("C3.7", "ch3", "The adapter improves night segmentation; end-to-end training improves it further.")
def _c3_7(root: Path) -> ClaimResult:
    # per-frame mIoU on two night test sets — the rendered night test traversal (night_<system>*)
    # and the thesis's protocol, the day test frames translated by a held-out CycleGAN
    # (night_<system>_generated*) — each under both label sources: the renderer's labels and the
    # thesis's ground truth, M on the paired day frame (*_m_day.csv)
    parts = []
    for images, infix in (("rendered night", ""), ("generated night", "_generated")):
        for suffix, labels in (("", "renderer's labels"), ("_m_day", "labels of M on the paired day frame")):
            night = {s: per_image("ch3", f"night_{s}{infix}{suffix}") for s in ("no_adapter", "two_phase", "end_to_end")}
            parts += [
                paired_improvement(root, night["no_adapter"], night["two_phase"], ["miou"],
                                   extra=f"(two-phase adapter vs none; {images}, {labels})"),
                paired_improvement(root, night["two_phase"], night["end_to_end"], ["miou"],
                                   extra=f"(end-to-end vs two-phase; {images}, {labels})"),
            ]
    return all_of(parts)


@claim("C3.8", "ch3", "The a contrario variants of pix2pixHD, SPADE and CC-FPSE improve label→image mIoU "
       "(tab:high_resolution).")
def _c3_8(root: Path) -> ClaimResult:
    # the stage summarises each model on the validation set (no per-image file): the pairs are the
    # three architectures, each trained with and without the a contrario term
    rel = "ch3/metrics/high_resolution.json"
    if (data := _summary(root, rel)) is None:
        return not_measured([rel], f"missing: {rel}")
    models = data.get("models", {})
    archs = [a for a in ("pix2pixhd", "spade", "cc_fpse") if a in models and f"{a}_acontrario" in models]
    if not archs:
        return not_measured([rel], f"{rel} has no architecture trained both ways")
    return paired_values([models[a]["miou"] for a in archs], [models[f"{a}_acontrario"]["miou"] for a in archs], "miou",
                         [rel], extra=f"(paired by architecture: {', '.join(archs)}; validation-set mIoU of each)")


# ------------------------------------------------------------------------------------ chapter 4
#: the thesis's metrics in its chapter-4 static / dynamic comparison (tab:staticVSdynamic)
CH4_METRICS = ["abs_rel", "sq_rel"]
#: the methods of tab:staticVSdynamic measured here
CH4_STATIC_VS_DYNAMIC = ("manydepth", "insta_dm", "ours", "monodepth2")
#: the two definitions of dynamic points (evaluation/depth.py), each tested: (dynamic subset, static
#: subset, per-category mean, note)
CH4_DEFINITIONS = (
    ("dynamic", "static", PER_CATEGORY_MEAN, "(dynamic = the renderer's moving objects)"),
    ("dynamic_class", "static_class", PER_CATEGORY_MEAN_CLASS,
     "(dynamic = the thesis's definition: every instance of a movable class, parked ones included)"),
)


@claim("C4.1", "ch4", "Piece-wise rigid instance poses improve depth, mostly on dynamic objects (A5 vs A6).")
def _c4_1(root: Path) -> ClaimResult:
    a5, a6 = per_image("ch4", "A5"), per_image("ch4", "A6")
    return all_of([paired_improvement_over_seeds(root, a5, a6, CH4_METRICS, subset=dynamic, extra=note)
                   for dynamic, _, _, note in CH4_DEFINITIONS])


@claim("C4.2", "ch4", "Rigid-scene models are much worse on dynamic than static points; static points dominate "
       "the all-points mean, so the per-category mean ranks methods differently.")
def _c4_2(root: Path) -> ClaimResult:
    runs = [per_image("ch4", m) for m in CH4_STATIC_VS_DYNAMIC]
    return all_of([part for dynamic, static, mean, note in CH4_DEFINITIONS for part in (
        subset_gap(root, per_image("ch4", "monodepth2"), "abs_rel", worse=dynamic, better=static, extra=note),
        rankings_differ(root, runs, "abs_rel", second=mean,
                        extra=f"(the methods of tab:staticVSdynamic; all points vs the per-category mean) {note}"),
    )])


@claim("C4.3", "ch4", "The ego-pose head is sensitive to its input feature level (P4 best).")
def _c4_3(root: Path) -> ClaimResult:
    # tab:ablations A1-A4 differ in the ego-pose input (the backbone's last stage, P16, P8, P4;
    # separate pose backbone): "P4 best" is A4 against each of the other three. A1 also has the
    # ResNet pyramid (ch4.variants.A1.pyramid), as in the thesis, where Layer5 is a ResNet's
    return all_of([
        paired_improvement_over_seeds(root, per_image("ch4", "A1"), per_image("ch4", "A4"), ["abs_rel"],
                                      extra="(A4, P4, against A1, the backbone's last stage)"),
        paired_improvement_over_seeds(root, per_image("ch4", "A3"), per_image("ch4", "A4"), ["abs_rel"],
                                      extra="(A4, ego pose from P4, against A3, from P8)"),
        paired_improvement_over_seeds(root, per_image("ch4", "A2"), per_image("ch4", "A4"), ["abs_rel"],
                                      extra="(A4, P4, against A2, P16)"),
    ])


@claim("C4.4", "ch4", "The full model (A7, the larger pyramid) is better than A6 (tab:ablations).")
def _c4_4(root: Path) -> ClaimResult:
    return paired_improvement_over_seeds(root, per_image("ch4", "A6"), per_image("ch4", "ours"), CH4_METRICS,
                                         extra="(ours = A7; all points)")


@claim("C4.5", "ch4", "Ours is better than the ManyDepth-style baseline on dynamic points and in the per-category "
       "mean (tab:staticVSdynamic).")
def _c4_5(root: Path) -> ClaimResult:
    ours, manydepth = per_image("ch4", "ours"), per_image("ch4", "manydepth")
    return all_of([part for dynamic, static, mean, note in CH4_DEFINITIONS for part in (
        paired_improvement_over_seeds(root, manydepth, ours, CH4_METRICS, subset=dynamic, extra=note),
        paired_improvement_over_seeds(root, manydepth, ours, CH4_METRICS, subset=mean,
                                      extra=f"(per-category mean: per image, ({static} + {dynamic}) / 2) {note}"))])


# ------------------------------------------------------------------------------------ chapter 5
@claim("C5.1", "ch5", "The TAM forecaster beats ForecastMonodepth2, copy-last-scan and train-set-mean at 0.5 s.")
def _c5_1(root: Path) -> ClaimResult:
    return all_of([paired_improvement(root, per_image("ch5", f"{b}_500ms"), per_image("ch5", "ours_500ms"), DEPTH)
                   for b in ("forecast_monodepth2", "copy_last", "train_mean")])


@claim("C5.2", "ch5", "Each of TAM, separate encoders, multi-scale and auto-masking helps (ablations a–d).")
def _c5_2(root: Path) -> ClaimResult:
    return all_of([paired_improvement(root, per_image("ch5", f"ablation_{k}"), per_image("ch5", "ours_500ms"), ["abs_rel"])
                   for k in "abcd"])


@claim("C5.3", "ch5", "Error grows with horizon (1 s worse than 0.5 s); gains are largest at short/mid range.")
def _c5_3(root: Path) -> ClaimResult:
    return grows_with(root, [per_image("ch5", "ours_500ms"), per_image("ch5", "ours_1s")], "abs_rel",
                      extra="(the range part is read from tab:distance_filtred)")


@claim("C5.4", "ch5", "Forecast ego-motion ATE is close to a non-forecasting pose network's.")
def _c5_4(root: Path) -> ClaimResult:
    close = equivalent(root, per_image("ch5", "pose_monodepth2_ate"), per_image("ch5", "pose_ours_ate"), "ate", 0.2,
                       extra="(close = within ±20 % of the pose network's mean ATE)")
    # "close to a pose network" says something only of a pose network that found the motion: one
    # that does not beat the mean odometry step makes the comparison uninformative
    works = paired_improvement(root, per_image("ch5", "pose_mean_odometry_ate"), per_image("ch5", "pose_monodepth2_ate"),
                               ["ate"], subset=None, extra="(the pose network against mean odometry)")
    return _only_if(close, works, "the pose network does not beat mean odometry")


@claim("C5.5", "ch5", "At 0.5 s the forecaster improves AbsRel over ForecastMonodepth2 most at short and mid range "
       "(thesis: −16.7 % in [0, 10) m, −8.8 % in [10, 30) m).")
def _c5_5(root: Path) -> ClaimResult:
    # per-image rows of each range subset (depthcast.evaluation.depth); the relative size is in tab:distance_filtred
    return all_of([paired_improvement(root, per_image("ch5", "forecast_monodepth2_500ms"), per_image("ch5", "ours_500ms"),
                                      ["abs_rel"], subset=subset, extra=f"({subset})")
                   for subset in ("0-10m", "10-30m")])


# ------------------------------------------------------------------------------------ chapter 6
def _if_the_scene_is_learned(root: Path, result: ClaimResult, run: str = "ours/t0") -> ClaimResult:
    """A chapter-6 comparison says something only of models that learned the scene: unless the
    STDepthFormer ``run``'s D(t) beats the median-scaled constant map (chapter 4's reference) on the
    same test frames, a verdict is between near-constant maps and reads "inconclusive"."""
    learned = paired_improvement(root, per_image("ch4", "train_mean_scaled"), per_image("ch6", run), ["abs_rel"],
                                 extra=f"(STDepthFormer {run} against the median-scaled constant)")
    return _only_if(result, learned, "STDepthFormer has not learned the scene")


@claim("C6.1", "ch6", "STDepthFormer's D(t+5) beats the chapter-5 forecaster at 0.5 s.")
def _c6_1(root: Path) -> ClaimResult:
    return _if_the_scene_is_learned(
        root, paired_improvement(root, per_image("ch5", "ours_500ms"), per_image("ch6", "ours/t5"), DEPTH))


@claim("C6.2", "ch6", "Error grows monotonically over t, t+1, t+3, t+5.")
def _c6_2(root: Path) -> ClaimResult:
    return _if_the_scene_is_learned(
        root, grows_with(root, [per_image("ch6", f"ours/t{n}") for n in (0, 1, 3, 5)], "abs_rel"))


@claim("C6.3", "ch6", "The stereo-trained variant is best on dynamic objects.")
def _c6_3(root: Path) -> ClaimResult:
    # tab:stdepth_staticVSdynamic's other rows: the ManyDepth-style model, chapter 4's method, ours (mono)
    return _if_the_scene_is_learned(root, all_of([
        paired_improvement(root, per_image(ch, run), per_image("ch6", "e3_stereo/t0"), DEPTH, subset="dynamic",
                           extra=f"(against {ch} {run})")
        for ch, run in (("ch4", "manydepth"), ("ch4", "ours"), ("ch6", "ours/t0"))]))


@claim("C6.4", "ch6", "It generalises better than a cost-volume (ManyDepth-style) model under a domain gap, "
       "wrong intrinsics and weather.")
def _c6_4(root: Path) -> ClaimResult:
    # one part per shifted test set of depthcast.experiments.ch6_generalisation (every set but the
    # unshifted "kitti" reference), each pairing the inference-only STDepthFormer with the
    # ManyDepth-style model on the same images
    ours = "ch6/per_image/generalisation/inference_only"
    shifted = sorted(p.stem for p in (root / ours).glob("*.csv") if p.stem != "kitti")
    if not shifted:
        return not_measured([f"{ours}/*.csv"], "the generalisation study has not run (stage generalise_ch6)")
    parts = [paired_improvement(root, per_image("ch6", f"generalisation/manydepth/{name}"),
                                per_image("ch6", f"generalisation/inference_only/{name}"), ["abs_rel"], extra=f"({name})")
             for name in shifted]
    return _if_the_scene_is_learned(root, all_of(parts), run="inference_only/t0")


@claim("C6.5", "ch6", "A shared state predictor beats an unshared one (E1).")
def _c6_5(root: Path) -> ClaimResult:
    return _if_the_scene_is_learned(
        root, paired_improvement(root, per_image("ch6", "e1_unshared/t5"), per_image("ch6", "ours/t5"), ["abs_rel"]))


def evaluate_all(results_root: str | Path = RESULTS) -> dict[str, dict]:
    """Every claim of the ledger, evaluated: JSON-ready dicts keyed by claim id."""
    root = Path(results_root)
    out = {}
    for cid in sorted(REGISTRY, key=_claim_order):
        c = REGISTRY[cid]
        res = c.evaluate(root)
        out[cid] = {"chapter": c.chapter, "statement": c.statement, **asdict(res)}
    return out


def _claim_order(cid: str) -> tuple[int, int]:
    major, minor = cid.removeprefix("C").split(".")
    return int(major), int(minor)
