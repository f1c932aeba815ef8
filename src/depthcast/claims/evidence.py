"""Generic tests of a claim over result files, shared by the ledger's claims.

Result-file conventions the chapters write (read here, nowhere else):

* per-item metrics: ``results/<ch>/per_image/<run>.csv`` with an ``item`` column (image or
  sample id), an optional ``subset`` column (``all`` / ``static`` / ``dynamic`` / range ...)
  and one column per metric; the subset :data:`PER_CATEGORY_MEAN` is derived from the
  ``static`` and ``dynamic`` rows;
* per-seed metrics: ``results/<ch>/per_seed/<run>.csv`` with a ``seed`` column and metrics.

Verdict rule (one home): the 95 % bootstrap interval of the effect, signed so that > 0 is the
thesis's direction, lies above 0 → reproduced; below 0 → not reproduced; else inconclusive.
With several metrics, all must agree for "reproduced"; any opposite one gives "not reproduced".
A claim's headline effect and interval are those of the part that decides its verdict
(:func:`deciding`): the first failing part of a "not reproduced" claim, the first undecided one
of an "inconclusive" claim.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from depthcast import layout
from depthcast.claims.bootstrap import (Interval, bootstrap_items, bootstrap_mean, bootstrap_seeds_and_items,
                                        paired_bootstrap)
from depthcast.claims.registry import ClaimResult
from depthcast.metrics.depth import METRICS

LOWER_IS_BETTER = {m.name: m.lower_is_better for m in METRICS} | {
    "miou": False, "pixel_acc": False, "accuracy": False, "is": False, "fid": True,
    "ndb_k": True, "ate": True, "si_log": True, "log10": True,
}


def per_image(ch: str, run: str) -> str:
    return f"{ch}/per_image/{run}.csv"


def per_seed(ch: str, run: str) -> str:
    return f"{ch}/per_seed/{run}.csv"


#: a run trained again under other seeds: ``replicates/<ch>/per_image/<run>_seed<s>.csv``, the
#: results layout under ``replicates/`` (the run's own file, under the top-level seed, is keyed
#: ``main`` here)
REPLICATES = layout.REPLICATES


def seed_runs(root: Path, rel: str) -> dict[str, str]:
    """The per-image file ``rel`` (``<ch>/per_image/<run>.csv``) and those of its replicates,
    keyed ``main`` and ``seed<s>`` (in seed order)."""
    path = Path(rel)
    pattern = f"{path.stem}_seed*.csv"
    found = {p.stem[len(path.stem) + 1:]: f"{REPLICATES}/{path.parent}/{p.name}"
             for p in (root / REPLICATES / path.parent).glob(pattern)}
    numbered = {k: v for k, v in found.items() if k[len("seed"):].isdigit()}
    return {"main": rel} | {k: numbered[k] for k in sorted(numbered, key=lambda k: int(k[len("seed"):]))}


def not_measured(files: Sequence[str], why: str = "") -> ClaimResult:
    return ClaimResult("not measured yet", detail=why or "result files do not exist yet", files=tuple(files))


def _absent(root: Path, files: Sequence[str]) -> ClaimResult | None:
    """"not measured yet" when any of ``files`` does not exist yet, else None."""
    missing = [f for f in files if not (root / f).is_file()]
    return not_measured(files, f"missing: {', '.join(missing)}") if missing else None


#: the thesis's "per static/dynamic category mean": per image, the mean of its static and dynamic
#: rows (images with both), so its mean over images is (static + dynamic) / 2 on those images
PER_CATEGORY_MEAN = "per_category_mean"
#: the same under the thesis's definition of dynamic points (every movable-class instance)
PER_CATEGORY_MEAN_CLASS = "per_category_mean_class"
#: the (static, dynamic) subsets each per-category mean averages
_CATEGORIES = {PER_CATEGORY_MEAN: ("static", "dynamic"), PER_CATEGORY_MEAN_CLASS: ("static_class", "dynamic_class")}


def _read(root: Path, rel: str, key: str, subset: str | None) -> pd.DataFrame:
    """Rows of one subset (a file without a ``subset`` column holds only ``all``)."""
    df = pd.read_csv(root / rel)
    if subset in _CATEGORIES:
        if "subset" not in df.columns:
            raise ValueError(f"{rel}: no 'subset' column, so no static / dynamic rows for the per-category mean")
        static, dynamic = (df[df["subset"] == s].set_index(key) for s in _CATEGORIES[subset])
        both = static.index.intersection(dynamic.index)
        numeric = static.select_dtypes("number").columns.intersection(dynamic.select_dtypes("number").columns)
        return ((static.loc[both, numeric] + dynamic.loc[both, numeric]) / 2).sort_index()
    if subset is not None:
        if "subset" in df.columns:
            df = df[df["subset"] == subset]
        elif subset != "all":
            raise ValueError(f"{rel}: no 'subset' column, so no '{subset}' rows to test")
    return df.set_index(key).sort_index()


def _paired_items(root: Path, files: Sequence[str], subset: str | None) -> tuple[list[pd.DataFrame], pd.Index]:
    """The files' rows and the items they all share (a paired test needs the same items)."""
    frames = [_read(root, f, "item", subset) for f in files]
    common = frames[0].index
    for f in frames[1:]:
        common = common.intersection(f.index)
    return frames, common


def _no_common_items(files: Sequence[str]) -> ClaimResult:
    return ClaimResult("inconclusive", detail="the result files share no item to pair", files=tuple(files))


VERDICT_OF_SIGN = {1: "reproduced", -1: "not reproduced", 0: "inconclusive"}


def combined_verdict(verdicts: Sequence[str]) -> str:
    """Reproduced only if every part is; any part not reproduced makes the claim not reproduced."""
    return ("reproduced" if all(v == "reproduced" for v in verdicts) else
            "not reproduced" if "not reproduced" in verdicts else "inconclusive")


def deciding(verdicts: Sequence[str]) -> int:
    """Index of the part whose verdict is the combined one (the first such part)."""
    return list(verdicts).index(combined_verdict(verdicts))


def _combine(intervals: dict[str, Interval], files: Sequence[str], extra: str = "") -> ClaimResult:
    verdicts = [VERDICT_OF_SIGN[iv.excludes_zero()] for iv in intervals.values()]
    head = list(intervals.values())[deciding(verdicts)]
    detail = "; ".join(f"{k}: {iv.effect:+.4g} [{iv.low:+.4g}, {iv.high:+.4g}] (n={iv.n})" for k, iv in intervals.items())
    return ClaimResult(combined_verdict(verdicts), head.effect, (head.low, head.high), (detail + " " + extra).strip(),
                       tuple(files))


def paired_improvement(root: Path, baseline: str, method: str, metrics: Sequence[str],
                       subset: str | None = "all", extra: str = "") -> ClaimResult:
    """``method`` beats ``baseline`` on the same items, paired bootstrap per metric."""
    files = [baseline, method]
    if absent := _absent(root, files):
        return absent
    (a, b), common = _paired_items(root, files, subset)
    if len(common) == 0:
        return _no_common_items(files)
    ivs = {m: paired_bootstrap(a.loc[common, m], b.loc[common, m], LOWER_IS_BETTER[m]) for m in metrics}
    return _combine(ivs, files, extra)


def paired_improvement_over_seeds(root: Path, baseline: str, method: str, metrics: Sequence[str],
                                  subset: str | None = "all", extra: str = "") -> ClaimResult:
    """:func:`paired_improvement` over every seed both arms were trained under (:func:`seed_runs`):
    the differences are paired by seed and by item, and the interval resamples seeds and items
    (:func:`~depthcast.claims.bootstrap.bootstrap_seeds_and_items`), so one lucky training run
    cannot decide the verdict. With one run per arm it is :func:`paired_improvement`."""
    if absent := _absent(root, [baseline, method]):
        return absent
    a_runs, b_runs = seed_runs(root, baseline), seed_runs(root, method)
    seeds = [s for s in a_runs if s in b_runs]
    if len(seeds) == 1:
        return paired_improvement(root, baseline, method, metrics, subset, f"(one run per arm) {extra}".strip())
    files = [f for s in seeds for f in (a_runs[s], b_runs[s])]
    frames, common = _paired_items(root, files, subset)
    if len(common) == 0:
        return _no_common_items(files)
    ivs, per_seed_effects = {}, []
    for m in metrics:
        a = np.stack([frames[2 * k].loc[common, m].to_numpy(dtype=float) for k in range(len(seeds))])
        b = np.stack([frames[2 * k + 1].loc[common, m].to_numpy(dtype=float) for k in range(len(seeds))])
        d = a - b if LOWER_IS_BETTER[m] else b - a
        ivs[m] = bootstrap_seeds_and_items(d)
        per_seed_effects.append(f"{m} " + ", ".join(f"{s} {e:+.4g}" for s, e in zip(seeds, d.mean(axis=1))))
    note = (f"(paired by seed over {len(seeds)} seeds x {len(common)} items; the interval resamples both; "
            f"per seed: {'; '.join(per_seed_effects)})")
    return _combine(ivs, files, f"{note} {extra}".strip())


def paired_values(baseline: Sequence[float], method: Sequence[float], metric: str, files: Sequence[str],
                  extra: str = "") -> ClaimResult:
    """``method`` beats ``baseline`` on values already paired (e.g. a training curve's evaluation
    steps, read from a stage's summary), paired bootstrap."""
    if len(baseline) == 0:
        return _no_common_items(files)
    iv = paired_bootstrap(np.asarray(baseline, dtype=float), np.asarray(method, dtype=float), LOWER_IS_BETTER[metric])
    return _combine({metric: iv}, files, extra)


def seeds_needed(differences: np.ndarray, power_z: float = 0.84, alpha_z: float = 1.96) -> int | None:
    """Seeds a paired comparison needs for an interval that excludes 0 at this effect and spread:
    ``((z_{1-a/2} + z_power) sd / mean)^2`` (95 % interval, 80 % power; normal approximation).
    None when the mean difference is 0."""
    mean, sd = float(np.mean(differences)), float(np.std(differences, ddof=1))
    if mean == 0:
        return None
    return max(2, int(np.ceil(((alpha_z + power_z) * sd / abs(mean)) ** 2)))


def seed_improvement(root: Path, baseline: str, method: str, metrics: Sequence[str], extra: str = "") -> ClaimResult:
    """``method`` beats ``baseline`` over training seeds, paired by ``seed`` (each seed trains both
    arms from the same initialisation and data). An undecided metric's detail says how many
    seeds its measured effect and spread would need (:func:`seeds_needed`)."""
    files = [baseline, method]
    if absent := _absent(root, files):
        return absent
    a, b = (pd.read_csv(root / f).set_index("seed") for f in files)
    common = a.index.intersection(b.index)
    if len(common) == 0:
        return _no_common_items(files)
    ivs = {m: paired_bootstrap(a.loc[common, m], b.loc[common, m], LOWER_IS_BETTER[m]) for m in metrics}
    needs = []
    for m, iv in ivs.items():
        if iv.excludes_zero() == 0:
            diff = (a.loc[common, m] - b.loc[common, m]).to_numpy()
            n = seeds_needed(diff) if len(common) > 1 else None
            needs.append(f"{m}: {'no measured effect' if n is None else f'~{n} seeds'} for an interval off 0")
    note = f"(paired by seed; {'; '.join(needs)})" if needs else "(paired by seed)"
    return _combine(ivs, files, f"{note} {extra}".strip())


def grows_with(root: Path, runs_in_order: Sequence[str], metric: str, subset: str | None = "all",
               extra: str = "") -> ClaimResult:
    """The error grows from each run to the next (e.g. over forecast horizons), paired per item."""
    files = list(runs_in_order)
    if absent := _absent(root, files):
        return absent
    frames, common = _paired_items(root, files, subset)
    if len(common) == 0:
        return _no_common_items(files)
    ivs = {}
    for (fa, a), (fb, b) in zip(zip(files, frames), zip(files[1:], frames[1:])):
        # effect > 0 when the later run is worse: "improvement" of the earlier one over the later
        ivs[f"{Path(fa).stem}→{Path(fb).stem}"] = paired_bootstrap(b.loc[common, metric], a.loc[common, metric],
                                                                   LOWER_IS_BETTER[metric])
    return _combine(ivs, files, extra)


def share_of_items(root: Path, rel: str, column: str, expect_above_half: bool, extra: str = "") -> ClaimResult:
    """The share of items with ``column`` = 1 is above (or below) one half. Effect: share − 0.5,
    signed towards the claim."""
    if absent := _absent(root, [rel]):
        return absent
    x = pd.read_csv(root / rel)[column].to_numpy(dtype=float)
    return share_of_flags(x, column, expect_above_half, [rel], extra)


def share_of_flags(flags: np.ndarray, what: str, expect_above_half: bool, files: Sequence[str],
                   extra: str = "") -> ClaimResult:
    """:func:`share_of_items` on 0/1 flags already read (e.g. counts a stage summarised:
    ``k`` ones among ``n`` items)."""
    x = np.asarray(flags, dtype=float)
    iv = bootstrap_mean(x - 0.5 if expect_above_half else 0.5 - x)
    return _combine({f"share {what}{'' if expect_above_half else ' (rejected)'} − 0.5": iv}, files, extra)


def equivalent(root: Path, baseline: str, method: str, metric: str, rel_margin: float, extra: str = "") -> ClaimResult:
    """``method`` is within ±``rel_margin`` of ``baseline``'s mean on the same items.

    Effect: margin − |mean difference|; the interval is the bootstrap interval of that quantity.
    """
    files = [baseline, method]
    if absent := _absent(root, files):
        return absent
    (a, b), common = _paired_items(root, files, None)
    if len(common) == 0:
        return _no_common_items(files)
    margin = rel_margin * float(np.mean(a.loc[common, metric]))
    d = paired_bootstrap(a.loc[common, metric], b.loc[common, metric], lower_is_better=True)
    # |Δ| over the interval [d.low, d.high]: largest at an end, smallest at 0 if it straddles 0
    largest = max(abs(d.low), abs(d.high))
    smallest = 0.0 if d.excludes_zero() == 0 else min(abs(d.low), abs(d.high))
    iv = Interval(margin - abs(d.effect), margin - largest, margin - smallest, d.n)
    return _combine({f"{metric} margin ±{rel_margin:.0%} − |Δ|": iv}, files, extra)


def subset_gap(root: Path, rel: str, metric: str, worse: str, better: str, extra: str = "") -> ClaimResult:
    """``metric`` is worse on subset ``worse`` than on ``better`` of the same images (paired)."""
    if absent := _absent(root, [rel]):
        return absent
    w, b = _read(root, rel, "item", worse), _read(root, rel, "item", better)
    common = w.index.intersection(b.index)
    if len(common) == 0:
        return _no_common_items([rel])
    # "improvement" of `better` over `worse`: > 0 when `worse` really is worse
    iv = paired_bootstrap(w.loc[common, metric], b.loc[common, metric], LOWER_IS_BETTER[metric])
    return _combine({f"{metric} {worse} − {better}": iv}, [rel], extra)


def rankings_differ(root: Path, runs: Sequence[str], metric: str, first: str = "all",
                    second: str = PER_CATEGORY_MEAN, extra: str = "") -> ClaimResult:
    """The runs ranked by their mean ``metric`` on subset ``first`` and on ``second`` (the same
    images) come out in different orders.

    Effect: the number of run pairs the two rankings order oppositely (Kendall distance) minus one
    half, so > 0 when at least one pair swaps; its interval by resampling the images. Reproduced
    when nearly every resample swaps a pair, not reproduced when nearly none does."""
    files = list(runs)
    if absent := _absent(root, files):
        return absent
    frames_a, common_a = _paired_items(root, files, first)
    frames_b, common_b = _paired_items(root, files, second)
    common = common_a.intersection(common_b)
    if len(common) == 0:
        return _no_common_items(files)
    a = np.stack([f.loc[common, metric].to_numpy(dtype=float) for f in frames_a], axis=1)   # (images, runs)
    b = np.stack([f.loc[common, metric].to_numpy(dtype=float) for f in frames_b], axis=1)
    upper = np.triu_indices(len(files), k=1)

    def swapped_pairs(idx: np.ndarray) -> float:
        ma, mb = a[idx].mean(axis=0), b[idx].mean(axis=0)
        da, db = np.sign(ma[:, None] - ma[None]), np.sign(mb[:, None] - mb[None])
        return float((da[upper] * db[upper] < 0).sum()) - 0.5

    iv = bootstrap_items(swapped_pairs, len(common))
    order = lambda m: ", ".join(Path(files[i]).stem for i in np.argsort(m))  # noqa: E731  (best first)
    lower = LOWER_IS_BETTER[metric]
    ranked = [order(x if lower else -x) for x in (a.mean(axis=0), b.mean(axis=0))]
    detail = f"best first, {first}: {ranked[0]}; {second}: {ranked[1]}"
    return _combine({f"{metric} run pairs swapped − 0.5": iv}, files, f"({detail}) {extra}".strip())


def all_of(results: Sequence[ClaimResult]) -> ClaimResult:
    """A claim made of several parts: reproduced only if every part is; the headline effect is
    that of the part that decides the verdict (:func:`deciding`)."""
    files = tuple(dict.fromkeys(f for r in results for f in r.files))
    if any(r.verdict == "not measured yet" for r in results):
        return not_measured(files, "; ".join(r.detail for r in results if r.verdict == "not measured yet"))
    verdicts = [r.verdict for r in results]
    head = results[deciding(verdicts)]
    return ClaimResult(combined_verdict(verdicts), head.effect, head.interval, " | ".join(r.detail for r in results),
                       files)
