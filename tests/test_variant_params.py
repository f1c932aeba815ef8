"""An ablation is a params entry: changing one variant's key makes exactly that variant's stages stale.

``dvc exp run -S chN.variants.NAME.KEY=VALUE`` edits params.yaml and reruns what ``dvc status``
then finds changed. Each case edits one key in a copy of the committed tree (params.yaml, dvc.yaml,
dvc.lock, the code) and compares the stages whose *params* changed, before and after, with the
stages that read that variant: its training, its evaluation, and the chapter's notebook (which
reads the chapter's whole section to describe the variants). Nothing is run or trained.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from smoke_pipeline import copy_tree  # noqa: E402  (the files a fresh clone has)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]   # hang guard: ~15 s per dvc status here

CASES = {
    # dvc exp run -S ch4.variants.A6.ego_level=8: A6 with its ego pose read from P8
    # (and its replicates under the other seeds of ch4.replicates)
    "ch4.variants.A6.ego_level": (8, {"train_ch4_instance@A6", "evaluate_ch4_instance@A6", "object_poses_ch4@A6",
                                      "diagnose_ch4@A6", "notebook_ch4",
                                      *(f"{stage}_ch4_replicate@A6-{seed}" for stage in ("train", "evaluate")
                                        for seed in (1, 2))}),
    "ch5.variants.ablation_d.automask": (True, {"train_ch5@ablation_d", "evaluate_ch5@ablation_d", "notebook_ch5"}),
    "ch6.variants.e2_vae.steps": (100, {"train_ch6@e2_vae", "evaluate_ch6@e2_vae", "notebook_ch6"}),
    # the generalisation study scores the inference-only model too
    "ch6.variants.inference_only.steps": (100, {"train_ch6@inference_only", "evaluate_ch6@inference_only",
                                                "generalise_ch6", "notebook_ch6"}),
}


@pytest.fixture(scope="module")
def committed_tree(tmp_path_factory):
    """The committed tree (dvc.lock and results included) in a fresh git repo, and the stages whose
    params ``dvc status`` already finds changed there."""
    dest = tmp_path_factory.mktemp("tree")
    copy_tree(dest, with_results=True)
    subprocess.run(["git", "init", "-q"], cwd=dest, check=True)
    return dest, _params_changed(dest)


def _params_changed(repo: Path) -> set[str]:
    """Stages ``dvc status`` reports with a changed params.yaml value."""
    proc = subprocess.run([sys.executable, "-m", "dvc", "status", "--json"], cwd=repo, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    status = json.loads(proc.stdout or "{}")
    return {stage for stage, changes in status.items()
            if any(isinstance(c, dict) and "params.yaml" in c.get("changed deps", {}) for c in changes)}


def _set(params: dict, dotted: str, value) -> None:
    *path, key = dotted.split(".")
    node = params
    for part in path:
        node = node[part]
    assert key in node, f"{dotted} is not in params.yaml"
    assert node[key] != value, f"{dotted} is already {value!r}"
    node[key] = value


@pytest.mark.parametrize("key", sorted(CASES))
def test_one_variant_key_makes_only_that_variants_stages_stale(committed_tree, key):
    tree, before = committed_tree
    value, expected = CASES[key]
    params_file = tree / "params.yaml"
    original = params_file.read_text()
    params = yaml.safe_load(original)
    _set(params, key, value)
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    try:
        assert _params_changed(tree) - before == expected
    finally:
        params_file.write_text(original)
