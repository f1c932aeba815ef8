"""A full disk, a read-only file system, a file where an output folder belongs: one line naming the
file, a non-zero exit, no complete-looking output, and (for a folder) before any long work."""

import errno
import os
from pathlib import Path

import pytest

from depthcast import cli, io


def _smoke_params(tmp_path, capsys) -> str:
    """A complete params file (the smoke preset) in ``tmp_path``; its command's output discarded."""
    params = tmp_path / "params.yaml"
    assert cli.main(["params", "--preset", "smoke", "-o", str(params)]) == 0
    capsys.readouterr()
    return str(params)


def _evaluate_m(params: str) -> int:
    return cli.main(["evaluate", "--params", params, "--chapter", "ch4", "--model", "m", "--family", "monodepth2",
                     "--run-dir", "runs/ch4/m"])


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_a_full_disk_names_the_file_being_written_and_leaves_no_output(tmp_path, monkeypatch, capsys):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")    # as a write through a file object: no name

    monkeypatch.setattr(io.os, "fsync", full)
    out = tmp_path / "claims.json"
    assert cli.main(["claims", "--results", str(tmp_path / "results"), "-o", str(out)]) == 1
    assert _one_line(capsys) == f"depthcast: No space left on device: {out} (free space on that disk, then rerun)"
    assert list(tmp_path.iterdir()) == []      # neither the file nor its temporary


def test_a_read_only_file_system_names_the_file(tmp_path, monkeypatch, capsys):
    def read_only(src, dst):
        raise OSError(errno.EROFS, "Read-only file system", str(dst))

    monkeypatch.setattr(io.os, "replace", read_only)
    out = tmp_path / "claims.json"
    assert cli.main(["claims", "--results", str(tmp_path), "-o", str(out)]) == 1
    assert _one_line(capsys) == f"depthcast: Read-only file system: {out} (the file system is read-only)"
    assert not out.exists()


def test_other_os_errors_are_not_swallowed(monkeypatch):
    def broken(args):
        raise OSError(errno.EIO, "Input/output error")   # not the user's to fix: a traceback, as for a bug

    monkeypatch.setattr(cli, "_claims", broken)
    with pytest.raises(OSError, match="Input/output error"):
        cli.main(["claims"])


def test_evaluate_fails_before_loading_the_model_when_its_results_folder_cannot_be_written(tmp_path, monkeypatch,
                                                                                           capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results").mkdir()
    (tmp_path / "results/ch4").write_text("a file where the chapter's folder belongs")

    def load_depth_model(*args, **kwargs):
        raise AssertionError("the model was loaded before the output folders were checked")

    import depthcast.models.registry as registry
    monkeypatch.setattr(registry, "load_depth_model", load_depth_model)
    assert _evaluate_m(_smoke_params(tmp_path, capsys)) == 1
    line = _one_line(capsys)
    assert line.startswith("depthcast: results/ch4/metrics: cannot write there (results/ch4 is a file, not a folder)")
    assert "nothing was computed" in line


def test_check_writable_creates_nothing_and_refuses_an_unwritable_folder(tmp_path, monkeypatch):
    cli.check_writable(tmp_path / "a/b")
    assert list(tmp_path.iterdir()) == []      # neither the folders nor the probe

    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))   # root ignores chmod: simulate it

    monkeypatch.setattr(cli.tempfile, "TemporaryFile", denied)
    with pytest.raises(cli.UserError, match=r"a/b: cannot write there \(Permission denied\)"):
        cli.check_writable(tmp_path / "a/b")


def test_train_fails_before_training_when_the_run_folder_cannot_be_written(tmp_path, monkeypatch, capsys):
    from depthcast.experiments import ch4

    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").write_text("a file where the run folders belong")
    monkeypatch.setattr(ch4, "train", lambda *a: (_ for _ in ()).throw(AssertionError("trained first")))
    assert cli.main(["train", "--params", _smoke_params(tmp_path, capsys), "ch4", "monodepth2"]) == 1
    assert _one_line(capsys).startswith("depthcast: runs/ch4: cannot write there")


@pytest.mark.parametrize("damage", ["truncated", "not_safetensors"])
def test_a_damaged_weights_file_is_named(tmp_path, monkeypatch, capsys, damage):
    import torch
    from safetensors.torch import save_file

    monkeypatch.chdir(tmp_path)
    weights = tmp_path / "runs/ch4/m/model.safetensors"
    weights.parent.mkdir(parents=True)
    save_file({"w": torch.zeros(256)}, str(weights))
    whole = weights.read_bytes()
    weights.write_bytes(whole[: len(whole) // 2] if damage == "truncated" else b"<html>a saved error page</html>")
    assert _evaluate_m(_smoke_params(tmp_path, capsys)) == 1
    line = _one_line(capsys)
    assert line.startswith("depthcast: runs/ch4/m/model.safetensors: not a readable weights file (")
    assert not (tmp_path / "results/ch4/metrics/m.json").exists()


def test_a_truncated_encoder_weights_file_named_in_the_params_is_named(tmp_path, monkeypatch, capsys):
    import torch
    import yaml

    monkeypatch.chdir(tmp_path)
    weights = tmp_path / "encoder.pt"
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, weights)
    weights.write_bytes(weights.read_bytes()[:300])
    params = _smoke_params(tmp_path, capsys)
    doc = yaml.safe_load(Path(params).read_text())
    doc["ch4"]["model"]["encoder_weights"] = "encoder.pt"
    Path(params).write_text(yaml.safe_dump(doc, sort_keys=False))
    assert cli.main(["train", "--params", params, "ch4", "monodepth2"]) == 1
    assert _one_line(capsys).startswith("depthcast: encoder.pt: not a readable weights file (")
    assert not (tmp_path / "runs/ch4/monodepth2/model.safetensors").exists()


@pytest.mark.parametrize("extra, expected", [
    ([], "--seed 1: name the replicate's --run-dir (runs/ch4/A6 is the run under params' seed)"),
    (["--run-dir", "runs/ch4/seeds/A6_seed-1"], "--seed -1: a seed is an integer in [0, 2**63)"),
])
def test_a_replicate_seed_without_its_own_run_folder_is_refused(tmp_path, monkeypatch, capsys, extra, expected):
    # a replicate trained into the main run's folder would overwrite (or resume) that run
    monkeypatch.chdir(tmp_path)
    params = _smoke_params(tmp_path, capsys)
    seed = "-1" if extra else "1"
    assert cli.main(["train", "--params", params, "ch4_instance", "A6", "--seed", seed, *extra]) == 1
    assert _one_line(capsys) == f"depthcast: {expected}"
    assert not (tmp_path / "runs").exists()
