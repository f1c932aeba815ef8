"""Where the pipeline's outputs live: run folders under ``runs/``, result files under ``results/``.

The one home of these paths in the code. ``dvc.yaml`` still spells them out (DVC needs literal
outs); ``tests/test_layout.py`` checks that its outs are the paths named here. Paths are relative
to the repository root, where every stage command runs; each function takes a ``root`` so that a
test (or a staging folder) can put the same layout elsewhere.

Results of chapter ``ch`` (``ch3`` .. ``ch6``, also ``data``, ``background``, ``ch3_adapter``,
``claims``)::

    results/<ch>/metrics/<name>.json      a DVC metric: written last, its presence means complete
    results/<ch>/per_image/<name>.csv     one row per test item (the claims ledger's evidence)
    results/<ch>/per_seed/<name>.csv      one row per seed
    results/<ch>/samples/<name>.npz       maps kept for the figures
    results/<ch>/<kind>/...               a chapter's own kinds (ch4 diagnosis, ch5 pose, ...)
    results/<ch>/{tables,figures}/        the notebook's rendered artefacts
    results/bench/<name>.json             benchmarks and the stages' wall times

Replicates (a model trained again under another seed, ``ch4.replicates``): the same layout under
``results/replicates/`` (``results/replicates/ch4/per_image/A6_seed1.csv``).

Run folders: ``runs/<ch>/<name>/`` (``runs/pretrain/<encoder>``, ``runs/references``, ...; a
replicate's ``runs/<ch>/seeds/<name>_seed<s>/``).
"""

from __future__ import annotations

from pathlib import Path

RESULTS = Path("results")
RUNS = Path("runs")

REFERENCE_RUNS = RUNS / "references"       # the fitted reference predictors (train_mean, copy_last_scan)
# models trained again under other seeds (ch4.replicates): their results in the same layout under
# results/replicates/ (the claims ledger pairs them with the main runs), their runs under runs/<ch>/seeds/
REPLICATES = "replicates"
REPLICATE_RESULTS = RESULTS / REPLICATES

# the kinds of result every evaluated model leaves (evaluation_paths)
METRICS, PER_IMAGE, SAMPLES, PER_SEED = "metrics", "per_image", "samples", "per_seed"


def bench_dir(root: Path = RESULTS) -> Path:
    """Benchmarks' JSON and the stages' wall times (``stage_times_<group>.json``)."""
    return Path(root) / "bench"


def claims_path(root: Path = RESULTS) -> Path:
    """The claims ledger's verdicts."""
    return Path(root) / "claims.json"


def index_path(root: Path = RESULTS) -> Path:
    """The page a reader starts from."""
    return Path(root) / "index.html"


BENCH = bench_dir()
CLAIMS = claims_path()


def result_dir(chapter: str, kind: str | None = None, root: Path = RESULTS) -> Path:
    """``results/<chapter>`` or ``results/<chapter>/<kind>``."""
    folder = Path(root) / chapter
    return folder / kind if kind else folder


def metrics_path(chapter: str, name: str, root: Path = RESULTS) -> Path:
    return result_dir(chapter, METRICS, root) / f"{name}.json"


def per_image_path(chapter: str, name: str, root: Path = RESULTS) -> Path:
    return result_dir(chapter, PER_IMAGE, root) / f"{name}.csv"


def per_seed_path(chapter: str, name: str, root: Path = RESULTS) -> Path:
    return result_dir(chapter, PER_SEED, root) / f"{name}.csv"


def samples_path(chapter: str, name: str, root: Path = RESULTS) -> Path:
    return result_dir(chapter, SAMPLES, root) / f"{name}.npz"


def evaluation_paths(chapter: str, name: str, root: Path = RESULTS) -> dict[str, Path]:
    """The three files ``python -m depthcast evaluate`` writes for model ``name`` (evaluation/depth.py)."""
    return {METRICS: metrics_path(chapter, name, root), PER_IMAGE: per_image_path(chapter, name, root),
            SAMPLES: samples_path(chapter, name, root)}


def run_dir(chapter: str, name: str | None = None, root: Path = RUNS) -> Path:
    """``runs/<chapter>`` (a chapter's run folders) or ``runs/<chapter>/<name>`` (one run)."""
    folder = Path(root) / chapter
    return folder / name if name else folder
