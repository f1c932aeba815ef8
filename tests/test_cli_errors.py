"""A full disk, a read-only file system, a file where an output folder belongs: one line naming the
file, a non-zero exit, no complete-looking output, and (for a folder) before any long work."""

import errno
import os

import pytest

from depthcast import cli, io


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
    params = tmp_path / "params.yaml"
    assert cli.main(["params", "--preset", "smoke", "-o", str(params)]) == 0
    capsys.readouterr()
    code = cli.main(["evaluate", "--params", str(params), "--chapter", "ch4", "--model", "m", "--family", "monodepth2",
                     "--run-dir", "runs/ch4/m"])
    assert code == 1
    line = _one_line(capsys)
    assert line.startswith("depthcast: results/ch4/metrics: cannot write the results there") and "nothing was computed" in line


def test_check_writable_creates_missing_folders_and_refuses_an_unwritable_one(tmp_path, monkeypatch):
    cli.check_writable(tmp_path / "a/b")
    assert (tmp_path / "a/b").is_dir() and list((tmp_path / "a/b").iterdir()) == []   # the probe is gone

    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))   # root ignores chmod: simulate it

    monkeypatch.setattr(cli.tempfile, "TemporaryFile", denied)
    with pytest.raises(cli.UserError, match=r"a/b: cannot write the results there \(Permission denied\)"):
        cli.check_writable(tmp_path / "a/b")
