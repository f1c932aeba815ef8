"""``depthcast.layout`` names the paths that dvc.yaml spells out: the two must agree, or a stage
writes where DVC does not look (and DVC caches a folder the stage never fills)."""

from __future__ import annotations

import importlib
import shlex
from pathlib import Path

import pytest

from depthcast import layout

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def stages() -> dict[str, tuple[list[str], set[str]]]:
    """Every resolved stage (``foreach`` expanded): name → (its command's argv, its outs and metrics)."""
    from dvc.repo import Repo

    with Repo(str(ROOT)) as repo:
        return {s.name: (shlex.split(s.cmd), {str(o.def_path) for o in s.outs}) for s in repo.index.stages}


def _option(argv: list[str], name: str) -> str:
    return argv[argv.index(name) + 1]


def test_known_answers():
    assert layout.evaluation_paths("ch4", "A6") == {"metrics": Path("results/ch4/metrics/A6.json"),
                                                    "per_image": Path("results/ch4/per_image/A6.csv"),
                                                    "samples": Path("results/ch4/samples/A6.npz")}
    assert layout.per_seed_path("ch3", "depth_pix2pix") == Path("results/ch3/per_seed/depth_pix2pix.csv")
    assert layout.result_dir("ch5", "pose", Path("/tmp/r")) == Path("/tmp/r/ch5/pose")
    assert layout.run_dir("ch6", "ours") == Path("runs/ch6/ours") and layout.run_dir("pretrain") == Path("runs/pretrain")
    assert (layout.BENCH, layout.CLAIMS, layout.REFERENCE_RUNS) == (Path("results/bench"), Path("results/claims.json"),
                                                                      Path("runs/references"))


def test_every_evaluate_stage_writes_where_dvc_yaml_says(stages):
    evaluate = {name: (argv, outs) for name, (argv, outs) in stages.items() if argv[3] == "evaluate"}
    assert len(evaluate) >= 10, sorted(stages)
    for name, (argv, outs) in evaluate.items():
        root = Path(_option(argv, "--results")) if "--results" in argv else layout.RESULTS
        expected = {p.as_posix() for p in layout.evaluation_paths(_option(argv, "--chapter"), _option(argv, "--model"),
                                                                  root).values()}
        assert outs == expected, name
    replicates = [name for name, (argv, _) in evaluate.items() if "--results" in argv]
    assert replicates and all(Path(_option(evaluate[n][0], "--results")) == layout.REPLICATE_RESULTS
                              for n in replicates)


def test_every_training_stage_trains_into_its_run_folder(stages):
    """``train CHAPTER MODEL`` writes ``<module>.RUNS / MODEL``, which must be the stage's (persisting) out."""
    train = {name: (argv, outs) for name, (argv, outs) in stages.items() if argv[3] == "train"}
    assert len(train) >= 20
    for name, (argv, outs) in train.items():
        module = importlib.import_module(f"depthcast.experiments.{argv[4]}")
        run = Path(_option(argv, "--run-dir")) if "--run-dir" in argv else module.RUNS / argv[5]
        assert run.as_posix() in outs, name
        assert module.RUNS.parent == layout.RUNS, name


def test_the_other_stages_outputs_are_named_in_the_layout(stages):
    from depthcast.evaluation import lidar_points
    from depthcast.evaluation.references import reference_path
    from depthcast.experiments import background, ch3_adapter, pretrain
    from depthcast.experiments.ch3 import common as ch3

    def outs(stage: str) -> set[str]:
        return stages[stage][1]

    assert background.OUT.as_posix() in outs("background")
    assert {(lidar_points.OUT / f).as_posix() for f in ("lidar_points.csv", "lidar_points.json")} == outs("lidar_points")
    assert reference_path("train_mean").as_posix() in outs("reference_train_mean")
    assert pretrain.RUNS.as_posix() in outs("pretrain_encoder")
    assert layout.CLAIMS.as_posix() in outs("claims")
    assert {ch3_adapter.METRICS.as_posix(), ch3_adapter.SAMPLES.as_posix(),
            ch3_adapter.per_image_path("two_phase", "m_day", "generated").as_posix()} <= outs("ch3_adapter_evaluate")
    assert {ch3.metrics_path("single_label").as_posix(), ch3.samples_path("single_label").as_posix(),
            ch3.per_image_path("single_label_acontrario").as_posix()} <= outs("ch3_single_label")
    assert ch3.per_seed_path("depth_pix2pix").as_posix() in outs("ch3_depth")
    assert {(layout.result_dir("ch4", "object_poses") / f"ours.{ext}").as_posix() for ext in ("csv", "json")} \
        <= outs("object_poses_ch4@ours")
    assert {(layout.result_dir("ch4", "diagnosis") / f"A5.{ext}").as_posix() for ext in ("csv", "json")} \
        <= outs("diagnose_ch4@A5")
