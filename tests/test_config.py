"""params.yaml schema: presets are complete and valid; bad values stop with one line naming the key."""

import subprocess
import sys

import pytest
import yaml

from depthcast.config import PRESETS, ConfigError, dump_params, load_params, preset, validate


@pytest.mark.parametrize("name", PRESETS)
def test_preset_roundtrips_through_yaml(tmp_path, name):
    path = tmp_path / "params.yaml"
    path.write_text(dump_params(preset(name)))
    assert load_params(path) == preset(name)


def test_committed_params_are_the_cpu_preset():
    assert load_params("params.yaml") == preset("cpu")


def _cpu_with(dotted: str, value):
    raw = preset("cpu").model_dump()
    *parents, leaf = dotted.split(".")
    node = raw
    for p in parents:
        node = node[p]
    if value is KeyError:
        del node[leaf]
    else:
        node[leaf] = value
    return raw


@pytest.mark.parametrize(
    "key, value, expected",
    [
        ("ch4.train.lr", -1e-3, "ch4.train.lr: Input should be greater than 0"),
        ("ch4.train.batch_size", 0, "ch4.train.batch_size: Input should be greater than 0"),
        ("ch4.train.batch_size", 8.0, "ch4.train.batch_size: Input should be a valid integer"),
        ("ch4.train.lr", "0.001", "ch4.train.lr: Input should be a valid number"),
        ("eval.max_depth", float("inf"), "eval.max_depth: Input should be a finite number"),
        ("data.width", 330, "data.width: must be a multiple of 32"),
        ("synth.kitti.frames", 4, "synth.kitti.frames: Input should be greater than or equal to 16"),
        ("synth.kitti.stop_drives", 99, "synth.kitti: stop_drives (99) cannot exceed train_drives"),
        ("eval.max_depth", 1e-4, "eval: max_depth (0.0001) must exceed min_depth"),
        ("ch4.train.learning_rate", 1e-3, "ch4.train.learning_rate: unknown key"),
        ("ch4.train.lr", KeyError, "ch4.train.lr: missing key"),
        ("seed", 2**63, "seed: Input should be less than 9223372036854775808"),   # torch.manual_seed would overflow
        # one runtime section for every stage; its keys are gone from the per-model sections
        ("runtime.threads", 0, "runtime.threads: Input should be greater than 0"),
        ("runtime.threads", 2.0, "runtime.threads: Input should be a valid integer"),
        ("runtime.num_workers", -1, "runtime.num_workers: Input should be greater than or equal to 0"),
        ("runtime.device", "gpu", "runtime.device: Input should be 'auto', 'cpu' or 'cuda'"),
        ("runtime.deterministic", "yes", "runtime.deterministic: Input should be a valid boolean"),
        ("runtime.cpu_capability", "avx1024", "runtime.cpu_capability: Input should be 'auto', 'default', 'avx2' or"),
        ("runtime.cpu_capability", "AVX2", "runtime.cpu_capability: Input should be 'auto', 'default', 'avx2' or"),
        ("runtime.cpu_capability", KeyError, "runtime.cpu_capability: missing key"),
        ("runtime", KeyError, "runtime: missing key"),
        ("ch4.train.device", "cpu", "ch4.train.device: unknown key"),
        ("ch3.depth.train.num_workers", 0, "ch3.depth.train.num_workers: unknown key"),
        ("ch5.threads", 2, "ch5.threads: unknown key"),
        ("train", {"device": "cpu"}, "train: unknown key"),
        ("ch3.seed", -1, "ch3.seed: Input should be greater than or equal to 0"),
        # chapter 5 starts from the chapter-4 decoder: another depth range would change its units
        ("ch5.model.min_depth", 0.1, "<root>: ch5.model.min_depth / max_depth (0.1, 100.0) must be ch4.model's"),
        # the chapter-4 model sections are typed like every other (their keys: the options dataclasses)
        ("ch4.instance.ours.ego_widht", 64, "ch4.instance.ours.ego_widht: unknown key"),
        ("ch4.instance.ours.fpn.channels", "64", "ch4.instance.ours.fpn.channels: Input should be a valid integer"),
        ("ch4.instance.ours.ego_level", 2, "ch4.instance.ours.ego_level: Input should be 4, 8, 16 or 32"),
        ("ch4.instance.larger_fpn.repeats", 0, "ch4.instance.larger_fpn.repeats: Input should be greater than 0"),
        ("ch4.instance.insta_dm.min_depth", float("nan"), "ch4.instance.insta_dm.min_depth: Input should be a finite"),
        ("ch4.instance.manydepth.binning", "log", "ch4.instance.manydepth.binning: Input should be 'linear' or"),
        ("ch4.instance.segmenter.train.lr", 0, "ch4.instance.segmenter.train.lr: Input should be greater than 0"),
        ("ch4.instance.segmenter.model", {"fpn_chanels": 8}, "ch4.instance.segmenter.model.fpn_chanels: unknown key"),
        # the instance study's variants: typed switches that apply to their family only
        ("ch4.variants.A6.piecewise", "yes", "ch4.variants.A6.piecewise: Input should be a valid boolean"),
        ("ch4.variants.A6.pyramid", "huge", "ch4.variants.A6.pyramid: Input should be 'base', 'resnet' or 'larger'"),
        ("ch4.variants.A6.piecewise", None, "ch4.variants.A6: an instance_depth variant sets piecewise"),
        ("ch4.variants.insta_dm.ego_level", 4, "ch4.variants.insta_dm: insta_dm has none of the instance_depth switches"),
        ("ch4.variants.A 6", dict(family="manydepth", ego_level=None, shared_backbone=None, piecewise=None, pyramid=None),
         "ch4.variants.A 6.[key]: String should match pattern"),
        ("ch4.variants.ours", KeyError, "ch4: variants: 'ours' (the thesis's full model, A7) must be an instance_depth"),
        # the variants that the object-pose and diagnosis stages iterate over
        ("ch4.object_pose_variants", ["ours", "A9"], "ch4: object_pose_variants: A9 not in ch4.variants"),
        ("ch4.object_pose_variants", ["ours", "A5"], "ch4: object_pose_variants: without object poses: A5"),
        ("ch4.diagnosis_variants", ["A5", "A5"], "ch4: diagnosis_variants: a variant is named twice"),
        ("ch4.diagnosis_variants", [], "ch4.diagnosis_variants: List should have at least 1 item"),
        ("ch4.variants.A7", dict(family="manydepth", ego_level=None, shared_backbone=None, piecewise=None, pyramid=None),
         "ch4: variants: 'A7' is ours"),
        # the arms trained again under other seeds
        ("ch4.replicates.variants", ["A6", "A9"], "ch4: replicates.variants: A9 not in ch4.variants"),
        ("ch4.replicates.seeds", [1, 1], "ch4.replicates: seeds: a value is named twice"),
        ("ch4.replicates.seeds", [-1], "ch4.replicates.seeds.0: Input should be greater than or equal to 0"),
        ("ch4.replicates.seeds", [2**63], "ch4.replicates.seeds.0: Input should be less than"),
        ("ch4.replicates.seeds", [0, 1], "<root>: ch4.replicates.seeds: 0 is the top-level seed"),
    ],
)
def test_bad_values_name_the_key(key, value, expected):
    with pytest.raises(ConfigError) as err:
        validate(_cpu_with(key, value))
    msg = str(err.value)
    assert msg.startswith(expected), msg
    assert "\n" not in msg


def test_cli_rejects_bad_params_before_any_work(tmp_path):
    raw = _cpu_with("ch4.train.lr", -0.5)
    bad = tmp_path / "params.yaml"
    bad.write_text(yaml.safe_dump(raw))
    out = tmp_path / "results"
    proc = subprocess.run([sys.executable, "-m", "depthcast", "background", "--params", str(bad)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "ch4.train.lr" in lines[0] and "greater than 0" in lines[0], proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("chapter", ["ch4", "ch4_instance"])
def test_an_unknown_model_name_is_a_one_line_error(chapter, capsys, tmp_path):
    from depthcast.cli import main

    # in-process, torch is already imported: the smoke preset's runtime (cpu_capability auto) runs
    # on any CPU, where the cpu preset's avx2 pin is refused on an AVX-512 host before the name is read
    params = tmp_path / "params.yaml"
    assert main(["params", "--preset", "smoke", "-o", str(params)]) == 0
    capsys.readouterr()
    assert main(["train", chapter, "nosuch", "--params", str(params)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'nosuch'" in err and "choose one of" in err, err


def test_params_command_writes_a_complete_file(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "depthcast", "params", "--preset", "smoke", "-o", "p.yaml"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert load_params(tmp_path / "p.yaml") == preset("smoke")


def test_help_lists_the_commands():
    proc = subprocess.run([sys.executable, "-m", "depthcast", "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    for command in ("params", "validate", "background", "notebook", "claims", "bench", "kernel"):
        assert command in proc.stdout


def test_missing_and_malformed_files_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_params(tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("train: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_params(broken)
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"preset: cpu\nnote: caf\xe9\n")
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 0xe9 on line 2\)"):
        load_params(latin)


def test_params_are_read_as_yaml_1_2_like_dvc(tmp_path):
    # `dvc exp run -S ch4.train.lr=2e-5` writes "2e-05", which YAML 1.1 would read as a string
    path = tmp_path / "params.yaml"
    path.write_text(dump_params(preset("cpu")).replace("lr: 0.0002\n", "lr: 2e-05\n"))
    assert load_params(path).ch4.train.lr == 2e-5
    # ... and YAML 1.1 would read `yes` as true where DVC (YAML 1.2) sees the string "yes"
    path.write_text(dump_params(preset("cpu")).replace("deterministic: true", "deterministic: yes"))
    with pytest.raises(ConfigError, match="runtime.deterministic: Input should be a valid boolean"):
        load_params(path)
    path.write_text(dump_params(preset("cpu")) + "seed: 3\n")
    with pytest.raises(ConfigError, match='duplicate key "seed"'):
        load_params(path)


RUNTIME_KEYS = {"device", "num_workers", "deterministic", "threads", "cpu_capability"}


@pytest.mark.parametrize("name", PRESETS)
def test_the_runtime_keys_live_in_the_runtime_section_only(name):
    """One runtime section for every stage (issue 19): none of its keys under any other section."""
    def keys_outside_runtime(node, path=""):
        if isinstance(node, dict):
            for k, v in node.items():
                here = f"{path}.{k}" if path else k
                if here == "runtime":
                    continue
                if k in RUNTIME_KEYS:
                    yield here
                yield from keys_outside_runtime(v, here)

    raw = preset(name).model_dump()
    assert list(keys_outside_runtime(raw)) == []
    assert set(raw["runtime"]) == RUNTIME_KEYS


def test_the_presets_runtime():
    """cpu: the committed results' set-up (two threads, AVX2 kernels); smoke runs on any CPU; paper on GPUs."""
    cpu, smoke, paper = (preset(n).runtime for n in ("cpu", "smoke", "paper"))
    assert (cpu.device, cpu.num_workers, cpu.deterministic, cpu.threads, cpu.cpu_capability) == ("cpu", 0, True, 2, "avx2")
    assert smoke.model_copy(update=dict(cpu_capability="avx2")) == cpu and smoke.cpu_capability == "auto"
    assert (paper.device, paper.deterministic, paper.cpu_capability) == ("auto", False, "auto")


def test_the_cpu_depth_floor_reaches_every_model_that_starts_from_the_baseline():
    """ch4.model.min_depth (the cpu floor, README "The depth floor") in every chapter-4 family and chapter 5;
    the paper preset keeps the thesis's 0.1."""
    from depthcast.models.instance_depth import InstanceDepthOptions
    from depthcast.models.insta_dm import InstaDMOptions
    from depthcast.models.manydepth import ManyDepthOptions

    for name, floor in (("cpu", 0.01), ("smoke", 0.01), ("paper", 0.1)):
        p = preset(name)
        assert p.ch4.model.min_depth == floor
        assert p.ch5.model.min_depth == floor
        if name != "paper":   # paper's instance models start from nothing: their own defaults (the thesis's)
            inst = p.ch4.instance
            assert InstanceDepthOptions.from_mapping(inst.ours).min_depth == floor
            assert InstaDMOptions.from_mapping(inst.insta_dm).min_depth == floor
            many = ManyDepthOptions.from_mapping(inst.manydepth)
            assert (many.min_depth, many.init_min_depth) == (floor, floor)


def test_real_kitti_is_scored_as_the_published_rows_and_the_synthetic_scans_exactly():
    assert preset("paper").eval.gt == "lidar_export"   # the community's GT export (evaluation/kitti_gt.py)
    assert preset("cpu").eval.gt == preset("smoke").eval.gt == "lidar"


def test_the_typed_model_sections_have_the_options_dataclasses_keys():
    """Each chapter-4 model section is typed in the schema; its keys are its options dataclass's fields."""
    import dataclasses

    from depthcast import config
    from depthcast.experiments.ch4_segmenter import SegmenterStageConfig
    from depthcast.models.fpn import FPNOptions
    from depthcast.models.insta_dm import InstaDMOptions
    from depthcast.models.instance_depth import InstanceDepthOptions
    from depthcast.models.instance_pose import InstancePoseOptions
    from depthcast.models.instance_segmenter import SegmenterOptions
    from depthcast.models.manydepth import ManyDepthOptions

    added_by_the_stage = {"kitti_root", "seed"}
    for typed, options, less in [
        (config.FPNOptionsMap, FPNOptions, set()),
        (config.InstancePoseOptionsMap, InstancePoseOptions, set()),
        (config.InstanceDepthOptionsMap, InstanceDepthOptions, set()),
        (config.InstaDMOptionsMap, InstaDMOptions, set()),
        (config.ManyDepthOptionsMap, ManyDepthOptions, set()),
        (config.SegmenterOptionsMap, SegmenterOptions, set()),
        (config.SegmenterStageMap, SegmenterStageConfig, added_by_the_stage),
    ]:
        fields = {f.name for f in dataclasses.fields(options)} - less
        assert set(typed.__annotations__) == fields, typed.__name__
    for section in ("ours", "resnet_fpn", "larger_fpn", "insta_dm", "manydepth", "segmenter"):
        hint = config.Ch4InstanceConfig.model_fields[section].annotation
        assert hint is not dict and "Any" not in str(hint), section


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_builds_its_chapter4_models_options(name):
    """The typed sections still reach the models' own checks as plain mappings (every preset's)."""
    from depthcast.experiments.ch4_instance import ours_options
    from depthcast.experiments.ch4_segmenter import SegmenterStageConfig
    from depthcast.models.insta_dm import InstaDMOptions
    from depthcast.models.manydepth import ManyDepthOptions

    p = preset(name)
    inst = p.ch4.instance
    assert isinstance(inst.ours, dict) and isinstance(inst.ours["fpn"], dict)
    for variant in ("ours", "A1", "A6", "A7"):
        assert ours_options(p.ch4, variant).fpn.backbone
    assert InstaDMOptions.from_mapping(inst.insta_dm).encoder
    assert ManyDepthOptions.from_mapping(inst.manydepth).num_bins > 0
    stage = SegmenterStageConfig.from_section(dict(inst.segmenter, kitti_root="data/synth/kitti", seed=0))
    assert stage.height == inst.segmenter["height"]
