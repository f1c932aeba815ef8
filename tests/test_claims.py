"""Bootstrap helper on data with known answers, and claim verdicts on constructed result files."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from depthcast.claims import REGISTRY, evaluate_all
from depthcast.claims.bootstrap import bootstrap_mean, bootstrap_seeds_and_items, paired_bootstrap, unpaired_bootstrap
from depthcast.claims.evidence import (
    all_of,
    equivalent,
    grows_with,
    paired_improvement,
    paired_improvement_over_seeds,
    rankings_differ,
    seed_improvement,
    seed_runs,
    share_of_items,
    subset_gap,
)
from depthcast.claims.registry import ClaimResult


def test_constant_sample_has_a_degenerate_interval():
    iv = bootstrap_mean(np.full(30, 2.5))
    assert (iv.effect, iv.low, iv.high) == (2.5, 2.5, 2.5)


def test_two_point_sample_has_the_exact_percentiles():
    # resampled means of [0, 1] are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    iv = bootstrap_mean([0.0, 1.0], n_boot=20_000)
    assert (iv.low, iv.high) == (0.0, 1.0)
    iv = bootstrap_mean([0.0, 1.0], n_boot=20_000, confidence=0.4)  # 30 % and 70 % quantiles
    assert (iv.low, iv.high) == (0.5, 0.5)


def test_interval_width_matches_the_standard_error_of_the_mean():
    x = np.random.default_rng(1).normal(3.0, 2.0, size=400)
    iv = bootstrap_mean(x)
    half_width = (iv.high - iv.low) / 2
    assert half_width == pytest.approx(1.96 * x.std(ddof=1) / np.sqrt(x.size), rel=0.1)
    assert iv.low < 3.0 < iv.high


def test_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(2)
    covered = 0
    for i in range(200):
        iv = bootstrap_mean(rng.normal(0.0, 1.0, size=60), n_boot=1000, seed=i)
        covered += iv.low < 0.0 < iv.high
    assert 0.88 <= covered / 200 <= 0.99


def test_paired_bootstrap_signs_the_effect_towards_the_better_method():
    base = np.array([0.20, 0.30, 0.25, 0.40])
    better = base - 0.05
    assert paired_bootstrap(base, better, lower_is_better=True).effect == pytest.approx(0.05)
    assert paired_bootstrap(base, better, lower_is_better=False).effect == pytest.approx(-0.05)
    iv = paired_bootstrap(base, better, lower_is_better=True)
    assert iv.low == pytest.approx(0.05) and iv.high == pytest.approx(0.05)


def test_unpaired_bootstrap_effect_is_the_difference_of_means():
    iv = unpaired_bootstrap([1.0, 1.2, 0.8], [0.5, 0.7, 0.3], lower_is_better=True)
    assert iv.effect == pytest.approx(0.5)
    assert iv.low > 0


def _write(root, rel, values, subset=None, metric="abs_rel"):
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame({"item": range(len(values)), metric: values})
    if subset:
        df["subset"] = subset
    df.to_csv(path, index=False)
    return rel


def test_verdicts_follow_the_interval(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.uniform(0.1, 0.2, 200)
    b = _write(tmp_path, "ch/per_image/base.csv", base)
    better = _write(tmp_path, "ch/per_image/better.csv", base - 0.02 + rng.normal(0, 0.005, 200))
    worse = _write(tmp_path, "ch/per_image/worse.csv", base + 0.02 + rng.normal(0, 0.005, 200))
    same = _write(tmp_path, "ch/per_image/same.csv", base + rng.normal(0, 0.01, 200))
    assert paired_improvement(tmp_path, b, better, ["abs_rel"], subset=None).verdict == "reproduced"
    assert paired_improvement(tmp_path, b, worse, ["abs_rel"], subset=None).verdict == "not reproduced"
    assert paired_improvement(tmp_path, b, same, ["abs_rel"], subset=None).verdict == "inconclusive"
    assert paired_improvement(tmp_path, b, "ch/per_image/absent.csv", ["abs_rel"]).verdict == "not measured yet"
    assert grows_with(tmp_path, [better, b, worse], "abs_rel", subset=None).verdict == "reproduced"
    assert grows_with(tmp_path, [worse, b], "abs_rel", subset=None).verdict == "not reproduced"


def test_equivalence_within_a_margin(tmp_path):
    rng = np.random.default_rng(0)
    ate = rng.uniform(0.01, 0.02, 300)
    a = _write(tmp_path, "p/base.csv", ate, metric="ate")
    close = _write(tmp_path, "p/close.csv", ate * 1.02, metric="ate")
    far = _write(tmp_path, "p/far.csv", ate * 1.6, metric="ate")
    assert equivalent(tmp_path, a, close, "ate", 0.2).verdict == "reproduced"
    assert equivalent(tmp_path, a, far, "ate", 0.2).verdict == "not reproduced"


def test_ledger_without_results_is_all_not_measured(tmp_path):
    ledger = evaluate_all(tmp_path)
    assert set(ledger) == set(REGISTRY) and len(ledger) == 23
    for cid, c in ledger.items():
        assert c["verdict"] == "not measured yet", cid
        assert c["effect"] is None and c["interval"] is None and c["files"], cid


def test_the_claims_stage_depends_on_every_file_the_ledger_reads(tmp_path):
    """A result file the ledger reads but dvc.yaml does not list lets `dvc repro` run the claims
    stage before (or without) the stage that writes it."""
    import yaml

    root = Path(__file__).resolve().parents[1]
    deps = [d for d in yaml.safe_load((root / "dvc.yaml").read_text())["stages"]["claims"]["deps"]
            if d.startswith("results/")]
    committed = json.loads((root / "results/claims.json").read_text())
    read = {f for c in [*evaluate_all(tmp_path).values(), *committed.values()] for f in c["files"]}
    uncovered = sorted(f for f in read if not any(f"results/{f}" == d or f"results/{f}".startswith(d.rstrip("/") + "/")
                                                  for d in deps))
    assert len(read) > 40 and uncovered == []


def test_a_measured_claim_gets_a_real_verdict(tmp_path):
    rng = np.random.default_rng(3)
    a5 = rng.uniform(0.2, 0.3, 100)

    def write(class_factor: float) -> None:
        # C4.1 is tested under both definitions of dynamic points: moving objects and movable classes
        (tmp_path / "ch4/per_image").mkdir(parents=True, exist_ok=True)
        for run, factor in {"A5": 1.0, "A6": 0.8}.items():
            moving = pd.DataFrame({"item": range(100), "subset": "dynamic", "abs_rel": a5 * factor,
                                   "sq_rel": a5 * factor * 2})
            classes = moving.assign(subset="dynamic_class", abs_rel=a5 * (class_factor if run == "A6" else 1.0),
                                    sq_rel=a5 * (class_factor if run == "A6" else 1.0) * 2)
            pd.concat([moving, classes]).to_csv(tmp_path / f"ch4/per_image/{run}.csv", index=False)

    write(class_factor=0.9)
    c41 = evaluate_all(tmp_path)["C4.1"]
    assert c41["verdict"] == "reproduced"
    assert c41["effect"] in (pytest.approx(float(np.mean(a5 * 0.2))), pytest.approx(float(np.mean(a5 * 0.1))))
    assert list(c41["files"]) == ["ch4/per_image/A5.csv", "ch4/per_image/A6.csv"]
    assert "every instance of a movable class" in c41["detail"] and "moving objects" in c41["detail"]
    write(class_factor=1.2)   # better on moving objects, worse on the thesis's dynamic points
    assert evaluate_all(tmp_path)["C4.1"]["verdict"] == "not reproduced"


def _conditionality_results(root, acontrario_rejects: int, conditional_accepted: float, n: int = 60):
    """ch3's conditionality files: the a contrario D rejects ``acontrario_rejects`` of ``n`` real
    a-contrario pairs and accepts a share ``conditional_accepted`` of the real conditional ones;
    the baseline's D accepts every pair."""
    import json

    (root / "ch3/per_image").mkdir(parents=True, exist_ok=True)
    (root / "ch3/metrics").mkdir(parents=True, exist_ok=True)
    judged = [0] * acontrario_rejects + [1] * (n - acontrario_rejects)
    pd.DataFrame({"item": range(n), "judged_real": judged}).to_csv(root / "ch3/per_image/conditionality_acontrario.csv",
                                                                   index=False)
    pd.DataFrame({"item": range(n), "judged_real": 1}).to_csv(root / "ch3/per_image/conditionality_baseline.csv",
                                                              index=False)
    summary = lambda share: {"optimal": {"summary": {"real_conditional": {"images_judged_real": share}}}}  # noqa: E731
    (root / "ch3/metrics/conditionality.json").write_text(json.dumps({
        "_meta": {"val_images": n},
        "models": {"baseline": {"lengths": [summary(1.0)]}, "strategy1": {"lengths": [summary(conditional_accepted)]}}}))


def test_c3_1_needs_the_a_contrario_d_to_accept_the_real_conditional_pairs(tmp_path):
    _conditionality_results(tmp_path / "good", acontrario_rejects=57, conditional_accepted=0.95)
    good = evaluate_all(tmp_path / "good")["C3.1"]
    assert good["verdict"] == "reproduced", good
    # a D that calls every pair fake rejects the a-contrario pairs just as well: the claim must fail
    _conditionality_results(tmp_path / "fake", acontrario_rejects=60, conditional_accepted=0.0)
    fake = evaluate_all(tmp_path / "fake")["C3.1"]
    assert fake["verdict"] == "not reproduced" and fake["effect"] == pytest.approx(-0.5), fake
    assert "real conditional judged real" in fake["detail"]


def test_c3_3_tests_convergence_on_the_curves_paired_by_step(tmp_path):
    import json

    (tmp_path / "ch3/per_image").mkdir(parents=True)
    (tmp_path / "ch3/metrics").mkdir(parents=True)
    items = pd.DataFrame({"item": range(30), "miou": np.linspace(0.3, 0.4, 30)})
    items.to_csv(tmp_path / "ch3/per_image/label2image_baseline.csv", index=False)
    items.assign(miou=items["miou"] + 0.02).to_csv(tmp_path / "ch3/per_image/label2image_acontrario.csv", index=False)

    def curves(gain):   # step 0 shared; the a contrario curve `gain` above at every later step
        base = {0: 0.1, 50: 0.2, 100: 0.3, 150: 0.33, 200: 0.35}
        return {"models": {"baseline": {"history": [{"step": s, "miou": v} for s, v in base.items()]},
                           "strategy1": {"history": [{"step": s, "miou": v + (gain(s) if s else 0.0)}
                                                     for s, v in base.items()]}}}

    (tmp_path / "ch3/metrics/label2image.json").write_text(json.dumps(curves(lambda s: 0.05)))
    faster = evaluate_all(tmp_path)["C3.3"]
    assert faster["verdict"] == "reproduced" and "steps [50, 100, 150, 200]" in faster["detail"]
    # the same final gain, but a slower start: the convergence part fails and heads the verdict
    (tmp_path / "ch3/metrics/label2image.json").write_text(json.dumps(curves(lambda s: -0.05)))
    slower = evaluate_all(tmp_path)["C3.3"]
    assert slower["verdict"] == "not reproduced" and slower["effect"] == pytest.approx(-0.05)


def test_c3_8_pairs_the_high_resolution_models_by_architecture(tmp_path):
    import json

    (tmp_path / "ch3/metrics").mkdir(parents=True)
    miou = {"pix2pixhd": 0.20, "spade": 0.30, "cc_fpse": 0.25}
    models = {**{a: {"miou": v} for a, v in miou.items()}, **{f"{a}_acontrario": {"miou": v - 0.01} for a, v in miou.items()}}
    (tmp_path / "ch3/metrics/high_resolution.json").write_text(json.dumps({"models": models}))
    c38 = evaluate_all(tmp_path)["C3.8"]
    assert c38["verdict"] == "not reproduced" and c38["effect"] == pytest.approx(-0.01)
    assert "pix2pixhd, spade, cc_fpse" in c38["detail"]


def test_subset_gap_is_positive_when_the_worse_subset_is_worse(tmp_path):
    rng = np.random.default_rng(4)
    static = rng.uniform(0.08, 0.12, 120)
    df = pd.concat([pd.DataFrame({"item": range(120), "subset": "static", "abs_rel": static}),
                    pd.DataFrame({"item": range(120), "subset": "dynamic", "abs_rel": static * 2.5})])
    (tmp_path / "ch4/per_image").mkdir(parents=True)
    df.to_csv(tmp_path / "ch4/per_image/run.csv", index=False)
    res = subset_gap(tmp_path, "ch4/per_image/run.csv", "abs_rel", worse="dynamic", better="static")
    assert res.verdict == "reproduced"
    assert res.effect == pytest.approx(float(np.mean(static * 1.5)))
    flipped = subset_gap(tmp_path, "ch4/per_image/run.csv", "abs_rel", worse="static", better="dynamic")
    assert flipped.verdict == "not reproduced"


def _static_dynamic(root, rel: str, static, dynamic, all_points=None, class_rows=None):
    """A per-image file with static, dynamic (and all-points) rows of the same images; the thesis's
    definition (static_class, dynamic_class) gets ``class_rows`` = (static, dynamic), else the same values."""
    n = len(static)
    static_c, dynamic_c = class_rows or (static, dynamic)
    parts = [pd.DataFrame({"item": range(n), "subset": name, "abs_rel": v, "sq_rel": np.asarray(v) * 2})
             for name, v in (("static", static), ("dynamic", dynamic), ("static_class", static_c),
                             ("dynamic_class", dynamic_c))]
    if all_points is not None:
        parts.append(pd.DataFrame({"item": range(n), "subset": "all", "abs_rel": all_points,
                                   "sq_rel": np.asarray(all_points) * 2}))
    (root / rel).parent.mkdir(parents=True, exist_ok=True)
    pd.concat(parts).to_csv(root / rel, index=False)
    return rel


def test_the_per_category_mean_is_the_mean_of_each_image_s_static_and_dynamic_rows(tmp_path):
    a = _static_dynamic(tmp_path, "ch4/per_image/a.csv", [0.1, 0.1, 0.1], [0.5, 0.3, 0.7])
    b = _static_dynamic(tmp_path, "ch4/per_image/b.csv", [0.1, 0.1, 0.1], [0.3, 0.3, 0.3])
    # per image (0.1 + d) / 2: a 0.3, 0.2, 0.4; b 0.2, 0.2, 0.2 -> mean improvement (0.1 + 0 + 0.2) / 3
    res = paired_improvement(tmp_path, a, b, ["abs_rel"], subset="per_category_mean")
    assert res.effect == pytest.approx(0.1)
    # the class definition's mean reads its own rows: a's class rows (0.1 + 0.9) / 2, b's (0.1 + 0.3) / 2
    a = _static_dynamic(tmp_path, "ch4/per_image/a.csv", [0.1] * 3, [0.5, 0.3, 0.7], class_rows=([0.1] * 3, [0.9] * 3))
    res = paired_improvement(tmp_path, a, b, ["abs_rel"], subset="per_category_mean_class")
    assert res.effect == pytest.approx(0.3)


def test_rankings_differ_counts_the_run_pairs_that_swap(tmp_path):
    rng = np.random.default_rng(5)
    n = 80
    noise = lambda: rng.normal(0, 0.005, n)  # noqa: E731
    # all points: p best, then q, then r; per-category mean (static + dynamic) / 2: r best, then q, then p
    runs = {"p": (0.10, 0.60, 0.12), "q": (0.12, 0.40, 0.14), "r": (0.14, 0.20, 0.16)}
    files = [_static_dynamic(tmp_path, f"ch4/per_image/{k}.csv", s + noise(), d + noise(), a + noise())
             for k, (s, d, a) in runs.items()]
    res = rankings_differ(tmp_path, files, "abs_rel")
    assert res.verdict == "reproduced" and res.effect == pytest.approx(3 - 0.5)   # every pair of the three swaps
    assert "all: p, q, r" in res.detail and "per_category_mean: r, q, p" in res.detail
    same = {k: (s, d, s + 0.02) for k, (s, d, _) in {"p": (0.10, 0.20, 0), "q": (0.12, 0.40, 0),
                                                       "r": (0.14, 0.60, 0)}.items()}
    files = [_static_dynamic(tmp_path, f"ch4/per_image/{k}.csv", s + noise(), d + noise(), a + noise())
             for k, (s, d, a) in same.items()]
    assert rankings_differ(tmp_path, files, "abs_rel").verdict == "not reproduced"


def test_c4_5_needs_ours_better_on_dynamic_points_and_in_the_per_category_mean(tmp_path):
    rng = np.random.default_rng(6)
    static, dynamic = rng.uniform(0.1, 0.2, 60), rng.uniform(0.3, 0.5, 60)
    _static_dynamic(tmp_path, "ch4/per_image/manydepth.csv", static, dynamic)
    _static_dynamic(tmp_path, "ch4/per_image/ours.csv", static * 0.9, dynamic * 0.8)
    assert evaluate_all(tmp_path)["C4.5"]["verdict"] == "reproduced"
    _static_dynamic(tmp_path, "ch4/per_image/ours.csv", static * 1.5, dynamic * 0.99)   # dynamic better, mean worse
    assert evaluate_all(tmp_path)["C4.5"]["verdict"] == "not reproduced"


def test_a_missing_subset_column_is_not_silently_all_points(tmp_path):
    a = _write(tmp_path, "c/a.csv", [0.1, 0.2])
    b = _write(tmp_path, "c/b.csv", [0.1, 0.1])
    assert paired_improvement(tmp_path, a, b, ["abs_rel"], subset="all").effect == pytest.approx(0.05)
    with pytest.raises(ValueError, match="no 'subset' column"):
        paired_improvement(tmp_path, a, b, ["abs_rel"], subset="dynamic")


def test_share_of_items(tmp_path):
    (tmp_path / "c").mkdir()
    pd.DataFrame({"judged_real": [1] * 95 + [0] * 5}).to_csv(tmp_path / "c/mostly.csv", index=False)
    pd.DataFrame({"judged_real": [1] * 5 + [0] * 95}).to_csv(tmp_path / "c/rarely.csv", index=False)
    above = share_of_items(tmp_path, "c/mostly.csv", "judged_real", expect_above_half=True)
    assert above.verdict == "reproduced" and above.effect == pytest.approx(0.45)
    assert share_of_items(tmp_path, "c/rarely.csv", "judged_real", expect_above_half=True).verdict == "not reproduced"
    assert share_of_items(tmp_path, "c/rarely.csv", "judged_real", expect_above_half=False).verdict == "reproduced"


def test_seed_improvement_over_six_seeds(tmp_path):
    (tmp_path / "c").mkdir()
    base = pd.DataFrame({"seed": range(6), "rmse_log": [0.30, 0.31, 0.29, 0.32, 0.30, 0.31]})
    base.to_csv(tmp_path / "c/base.csv", index=False)
    base.assign(rmse_log=base["rmse_log"] - 0.05).to_csv(tmp_path / "c/ours.csv", index=False)
    res = seed_improvement(tmp_path, "c/base.csv", "c/ours.csv", ["rmse_log"])
    assert res.verdict == "reproduced" and res.effect == pytest.approx(0.05)


def test_seed_improvement_pairs_by_seed_and_says_how_many_seeds_an_undecided_effect_needs(tmp_path):
    (tmp_path / "c").mkdir()
    # the seeds differ a lot, the method is 0.01 better on every one: only pairing sees it
    base = pd.DataFrame({"seed": [0, 1, 2, 3, 4, 5], "fid": [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]})
    base.to_csv(tmp_path / "c/base.csv", index=False)
    base.assign(fid=base["fid"] - 0.01).iloc[::-1].to_csv(tmp_path / "c/ours.csv", index=False)   # rows reordered
    res = seed_improvement(tmp_path, "c/base.csv", "c/ours.csv", ["fid"])
    assert res.verdict == "reproduced" and res.effect == pytest.approx(0.01) and res.interval[0] > 0
    assert "paired by seed" in res.detail
    # differences +1, -1, +1, -1, +1, +0.5: mean 0.25, sd sqrt(4.875 / 5) = 0.987;
    # ((1.96 + 0.84) 0.987 / 0.25)^2 = 122.3 -> 123 seeds
    noisy = base.assign(fid=base["fid"] - np.array([1.0, -1.0, 1.0, -1.0, 1.0, 0.5]))
    noisy.to_csv(tmp_path / "c/noisy.csv", index=False)
    res = seed_improvement(tmp_path, "c/base.csv", "c/noisy.csv", ["fid"])
    assert res.verdict == "inconclusive" and "fid: ~123 seeds" in res.detail, res.detail
    pd.DataFrame({"seed": [7, 8], "fid": [1.0, 2.0]}).to_csv(tmp_path / "c/other.csv", index=False)
    unpaired = seed_improvement(tmp_path, "c/base.csv", "c/other.csv", ["fid"])   # no seed in common
    assert unpaired.verdict == "inconclusive" and "share no item" in unpaired.detail


def test_a_claim_s_headline_is_the_part_that_decides_its_verdict():
    yes = ClaimResult("reproduced", 0.1, (0.05, 0.15), "a", ("x.csv",))
    no = ClaimResult("not reproduced", -0.3, (-0.4, -0.2), "b", ("y.csv",))
    maybe = ClaimResult("inconclusive", 0.01, (-0.1, 0.1), "c", ("z.csv",))
    assert (all_of([yes, no]).effect, all_of([yes, no]).interval) == (-0.3, (-0.4, -0.2))   # the failing part
    assert all_of([yes, maybe, no]).effect == -0.3
    assert all_of([yes, maybe]).effect == 0.01                                              # the undecided part
    assert all_of([yes, yes]).effect == 0.1


def test_a_multi_metric_claim_shows_the_failing_metric(tmp_path):
    (tmp_path / "c").mkdir()
    items = pd.DataFrame({"item": range(20), "abs_rel": 0.5, "rmse": 5.0})
    items.to_csv(tmp_path / "c/base.csv", index=False)
    # better AbsRel (lower by 0.1), worse RMSE (higher by 1)
    items.assign(abs_rel=0.4 + 0.001 * np.arange(20), rmse=6.0 + 0.01 * np.arange(20)).to_csv(
        tmp_path / "c/ours.csv", index=False)
    res = paired_improvement(tmp_path, "c/base.csv", "c/ours.csv", ["abs_rel", "rmse"])
    assert res.verdict == "not reproduced" and res.effect < -0.9 and res.interval[1] < 0   # RMSE's -1.1, not AbsRel's


def test_all_of_needs_every_part():
    yes = ClaimResult("reproduced", 0.1, (0.05, 0.15), "a", ("x.csv",))
    no = ClaimResult("not reproduced", -0.1, (-0.15, -0.05), "b", ("y.csv",))
    maybe = ClaimResult("inconclusive", 0.0, (-0.1, 0.1), "c", ("z.csv",))
    missing = ClaimResult("not measured yet", files=("w.csv",))
    assert all_of([yes, yes]).verdict == "reproduced"
    assert all_of([yes, maybe]).verdict == "inconclusive"
    assert all_of([maybe, no]).verdict == "not reproduced"
    assert all_of([yes, missing]).verdict == "not measured yet"
    assert all_of([yes, no]).files == ("x.csv", "y.csv")


def test_c5_4_is_inconclusive_when_the_pose_network_does_not_beat_mean_odometry(tmp_path):
    import depthcast.claims.ledger  # noqa: F401  (its import registers the claims)
    from depthcast.claims.registry import REGISTRY

    rng = np.random.default_rng(0)
    items = [f"09 {i:06d}" for i in range(60)]
    (tmp_path / "ch5/per_image").mkdir(parents=True)

    def write(name, values):
        pd.DataFrame({"item": items, "ate": values}).to_csv(tmp_path / f"ch5/per_image/pose_{name}_ate.csv", index=False)

    good = rng.uniform(0.01, 0.02, 60)
    write("ours", good * 1.02)
    write("monodepth2", good)
    write("mean_odometry", good * 3)      # the pose network works: "close" is a real verdict
    assert REGISTRY["C5.4"].evaluate(tmp_path).verdict == "reproduced"
    write("mean_odometry", good / 3)      # both networks far worse than the mean step
    result = REGISTRY["C5.4"].evaluate(tmp_path)
    assert result.verdict == "inconclusive" and "does not beat mean odometry" in result.detail


def test_chapter_6_verdicts_need_a_model_that_beats_the_constant_map(tmp_path):
    import depthcast.claims.ledger  # noqa: F401  (its import registers the claims)
    from depthcast.claims.registry import REGISTRY

    rng = np.random.default_rng(0)
    constant = rng.uniform(0.4, 0.5, 80)
    _write(tmp_path, "ch4/per_image/train_mean_scaled.csv", constant, subset="all")
    _write(tmp_path, "ch6/per_image/e1_unshared/t5.csv", constant - 0.05, subset="all")
    _write(tmp_path, "ch6/per_image/ours/t5.csv", constant - 0.10 + rng.normal(0, 0.005, 80), subset="all")
    _write(tmp_path, "ch6/per_image/ours/t0.csv", constant - 0.15, subset="all")   # learned: a real verdict
    assert REGISTRY["C6.5"].evaluate(tmp_path).verdict == "reproduced"
    _write(tmp_path, "ch6/per_image/ours/t0.csv", constant + 0.001, subset="all")  # no better than a constant
    result = REGISTRY["C6.5"].evaluate(tmp_path)
    assert result.verdict == "inconclusive" and "has not learned the scene" in result.detail


def test_c6_4_has_one_part_per_shifted_set_and_needs_a_learned_inference_model(tmp_path):
    import depthcast.claims.ledger  # noqa: F401  (its import registers the claims)
    from depthcast.claims.registry import REGISTRY

    assert REGISTRY["C6.4"].evaluate(tmp_path).verdict == "not measured yet"
    rng = np.random.default_rng(1)
    constant = rng.uniform(0.4, 0.5, 60)
    _write(tmp_path, "ch4/per_image/train_mean_scaled.csv", constant, subset="all")
    _write(tmp_path, "ch6/per_image/inference_only/t0.csv", constant - 0.15, subset="all")   # learned
    for name in ("kitti", "cityscapes", "robotcar_rain"):
        _write(tmp_path, f"ch6/per_image/generalisation/manydepth/{name}.csv", constant, subset="all")
        _write(tmp_path, f"ch6/per_image/generalisation/inference_only/{name}.csv", constant - 0.1, subset="all")
    result = REGISTRY["C6.4"].evaluate(tmp_path)
    assert result.verdict == "reproduced"
    assert "(cityscapes)" in result.detail and "(robotcar_rain)" in result.detail and "(kitti)" not in result.detail
    # ManyDepth-style better under rain: one part fails, the claim is not reproduced
    _write(tmp_path, "ch6/per_image/generalisation/inference_only/robotcar_rain.csv", constant + 0.1, subset="all")
    assert REGISTRY["C6.4"].evaluate(tmp_path).verdict == "not reproduced"
    _write(tmp_path, "ch6/per_image/inference_only/t0.csv", constant + 0.001, subset="all")   # not learned
    result = REGISTRY["C6.4"].evaluate(tmp_path)
    assert result.verdict == "inconclusive" and "has not learned the scene" in result.detail


# ---- arms trained under several seeds (ch4.replicates) ------------------------------------------
def test_seed_and_item_bootstrap_of_a_constant_table_is_degenerate():
    iv = bootstrap_seeds_and_items(np.full((3, 50), 0.25))
    assert (iv.effect, iv.low, iv.high, iv.n) == (0.25, 0.25, 0.25, 150)


def test_seed_and_item_bootstrap_widens_with_the_spread_between_seeds():
    # the seeds' differences +0.03, 0, -0.03 on every item: the items alone are exact, so the whole
    # width comes from resampling seeds. The mean of 3 drawn seeds is -0.03 with probability 1/27
    # (3.7 %) and -0.02 with 3/27: the 2.5 % quantile is -0.03, the 5 % one -0.02
    table = np.array([[0.03] * 40, [0.0] * 40, [-0.03] * 40])
    iv = bootstrap_seeds_and_items(table, n_boot=20_000)
    assert iv.effect == pytest.approx(0.0)
    assert (iv.low, iv.high) == pytest.approx((-0.03, 0.03))
    iv = bootstrap_seeds_and_items(table, n_boot=20_000, confidence=0.9)
    assert (iv.low, iv.high) == pytest.approx((-0.02, 0.02))
    one_seed = bootstrap_seeds_and_items(table[:1])
    assert (one_seed.low, one_seed.high) == pytest.approx((0.03, 0.03))


def test_seed_and_item_bootstrap_refuses_a_flat_or_empty_table():
    for bad in (np.zeros(5), np.zeros((0, 3)), np.array([[0.0, np.nan]])):
        with pytest.raises(ValueError):
            bootstrap_seeds_and_items(bad)


def test_seed_runs_finds_the_replicates_in_seed_order(tmp_path):
    for rel in ("ch4/per_image/A6.csv", "replicates/ch4/per_image/A6_seed10.csv",
                "replicates/ch4/per_image/A6_seed2.csv", "replicates/ch4/per_image/A60_seed1.csv",
                "replicates/ch4/per_image/A6_seedx.csv"):
        _write(tmp_path, rel, [0.1])
    assert seed_runs(tmp_path, "ch4/per_image/A6.csv") == {
        "main": "ch4/per_image/A6.csv", "seed2": "replicates/ch4/per_image/A6_seed2.csv",
        "seed10": "replicates/ch4/per_image/A6_seed10.csv"}


def test_seeds_decide_a_verdict_one_run_per_arm_would_get_wrong(tmp_path):
    # the main runs differ by -0.02 on every image (method better, exactly); the replicates by
    # +0.04 and +0.03 (method worse): paired by seed the mean is worse, and the test says so
    rng = np.random.default_rng(0)
    base = rng.uniform(0.1, 0.3, 100)
    for seed, delta in (("", -0.02), ("_seed1", 0.04), ("_seed2", 0.03)):
        folder = ("replicates/" if seed else "") + "ch4/per_image"
        _write(tmp_path, f"{folder}/base{seed}.csv", base)
        _write(tmp_path, f"{folder}/method{seed}.csv", base + delta)
    single = paired_improvement(tmp_path, "ch4/per_image/base.csv", "ch4/per_image/method.csv", ["abs_rel"], None)
    assert single.verdict == "reproduced"
    over = paired_improvement_over_seeds(tmp_path, "ch4/per_image/base.csv", "ch4/per_image/method.csv",
                                         ["abs_rel"], None)
    assert over.effect == pytest.approx(-(-0.02 + 0.04 + 0.03) / 3)
    assert "3 seeds x 100 items" in over.detail and "seed1 -0.04" in over.detail
    assert len(over.files) == 6
    # resampling seeds keeps the main seed's sign in reach: 3 seeds cannot exclude it
    assert over.verdict == "inconclusive" and over.interval[0] < 0 < over.interval[1]


def test_seed_pairing_uses_only_the_seeds_both_arms_have(tmp_path):
    base = np.linspace(0.1, 0.3, 60)
    _write(tmp_path, "ch4/per_image/base.csv", base)
    _write(tmp_path, "ch4/per_image/method.csv", base - 0.01)
    _write(tmp_path, "replicates/ch4/per_image/method_seed1.csv", base + 0.5)   # the baseline has no seed 1
    result = paired_improvement_over_seeds(tmp_path, "ch4/per_image/base.csv", "ch4/per_image/method.csv",
                                           ["abs_rel"], None)
    assert result.verdict == "reproduced" and result.effect == pytest.approx(0.01)
    assert "one run per arm" in result.detail
