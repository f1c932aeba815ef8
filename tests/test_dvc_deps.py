"""dvc.yaml's code dependencies against each stage's import closure (``depthcast.pipeline_deps``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from depthcast import pipeline_deps as pd_

ROOT = Path(__file__).resolve().parents[1]
TREE = pd_.Tree(ROOT)


def _rel(paths) -> set[str]:
    return {TREE.rel(p) for p in paths}


def test_the_closure_follows_lazy_relative_and_table_driven_imports():
    # a relative import (training/__init__ imports .loop, .checkpoint)
    assert {"src/depthcast/training/__init__.py", "src/depthcast/training/loop.py",
            "src/depthcast/training/checkpoint.py"} <= _rel(pd_.closure(TREE, {"depthcast.training"}))
    # a lazy import inside a cli handler, and ch3's step table (importlib on a name from a dict)
    modules, _ = pd_.entry_points(TREE, "python -m depthcast ch3 classifier")
    assert {"depthcast.experiments.ch3", "depthcast.experiments.ch3.single_label"} <= modules
    modules, _ = pd_.entry_points(TREE, "python -m depthcast train ch4_instance A6")
    assert "depthcast.experiments.ch4_instance" in modules
    # the registry's dynamic import: the --family's loader; every family's for a non-literal name
    modules, _ = pd_.entry_points(TREE, "python -m depthcast evaluate --chapter ch4 --model monodepth2 "
                                        "--family monodepth2 --run-dir runs/ch4/monodepth2")
    assert "depthcast.experiments.ch4" in modules and "depthcast.experiments.ch5" not in modules
    families = {TREE.module_file(m) for m in pd_.depth_families(TREE).values()}   # ch5_references: a variable
    assert families <= pd_.closure(TREE, {"depthcast.experiments.ch5_references"})
    # a notebook runs its own imports
    modules, files = pd_.entry_points(TREE, "python -m depthcast notebook ch4")
    assert "depthcast.report.notebooks" in modules and "depthcast.evaluation.intervals" in modules
    assert files == {ROOT / "notebooks" / "ch4.py"}
    # exempt and inert modules are never needed; the package's docstring-only __init__ is inert
    needed = pd_.needed_files(TREE, "python -m depthcast ch3-adapter evaluate")
    assert "src/depthcast/cli.py" not in needed and "src/depthcast/__init__.py" not in needed
    assert {"src/depthcast/metrics/image.py", "src/depthcast/io.py"} <= needed
    with pytest.raises(ValueError, match="not a `python -m depthcast COMMAND` stage"):
        pd_.entry_points(TREE, "dvc repro")


def test_the_check_finds_a_missing_and_an_unused_dep():
    cmd = "python -m depthcast ch3-adapter evaluate"
    full = sorted(pd_.needed_files(TREE, cmd))
    assert pd_.check(TREE, cmd, full + ["data/synth/robotcar"]) == ([], [])
    dropped = "src/depthcast/metrics/image.py"
    missing, unused = pd_.check(TREE, cmd, [d for d in full if d != dropped] + ["src/depthcast/models/pose.py"])
    assert missing == [dropped] and unused == ["src/depthcast/models/pose.py"]
    assert pd_.check(TREE, cmd, pd_.compact(TREE, set(full))) == ([], [])   # folders cover their files


def test_write_makes_a_stale_dvc_yaml_pass_and_keeps_the_other_deps(tmp_path):
    # a copy of the sources with a two-stage dvc.yaml whose code deps are wrong
    shutil.copytree(ROOT / "src", tmp_path / "src")
    (tmp_path / "notebooks").mkdir()
    shutil.copy(ROOT / "notebooks" / "claims.py", tmp_path / "notebooks" / "claims.py")
    (tmp_path / ".dvc").mkdir()
    (tmp_path / ".dvc" / "config").write_text("[core]\n    no_scm = true\n")
    (tmp_path / "dvc.yaml").write_text(
        "stages:\n"
        "  evaluate:\n"
        "    cmd: python -m depthcast ch3-adapter evaluate\n"
        "    deps:\n"
        "      - src/depthcast/models/pose.py   # wrong\n"
        "      - data/synth/robotcar\n"
        "  train:\n"
        "    foreach: [a, b]\n"
        "    do:\n"
        "      cmd: python -m depthcast notebook claims\n"
        "      deps:\n"
        "        - runs/${item}\n")
    changed = pd_.write(tmp_path)
    assert changed == ["evaluate", "train"]
    pd_.dvc_stages.cache_clear()
    tree = pd_.Tree(tmp_path)
    for name, (cmd, deps) in pd_.dvc_stages(tmp_path).items():
        assert pd_.check(tree, cmd, deps) == ([], []), name
        assert ("data/synth/robotcar" in deps) == (name == "evaluate")
    assert "runs/a" in pd_.dvc_stages(tmp_path)["train@a"][1]
    assert pd_.write(tmp_path) == []          # idempotent
    pd_.dvc_stages.cache_clear()


@pytest.mark.parametrize("name", sorted(pd_.dvc_stages(ROOT)))
def test_stage_code_deps_are_its_import_closure(name):
    cmd, deps = pd_.dvc_stages(ROOT)[name]
    missing, unused = pd_.check(TREE, cmd, deps)
    assert not missing, f"{name}: dvc.yaml deps miss modules the stage runs: {', '.join(missing)} " \
                        "(python -m depthcast deps --write)"
    assert not unused, f"{name}: dvc.yaml lists code the stage never imports: {', '.join(unused)}"
