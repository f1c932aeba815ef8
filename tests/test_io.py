"""The one CSV writer and the one NPZ writer of the stages' results (``depthcast.io``): known
answers, exact round trips, the same bytes twice, and nothing half-written on an error."""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pandas as pd
import pytest

from depthcast.io import csv_text, format_cell, npz_bytes, write_csv, write_npz


def test_cells_are_written_as_documented():
    assert [format_cell(v) for v in (0.1, 1.0, -2.5e-07, 1e22, float("inf"), -math.inf)] == \
        ["0.1", "1.0", "-2.5e-07", "1e+22", "inf", "-inf"]
    assert [format_cell(v) for v in (float("nan"), None, np.nan)] == ["", "", ""]     # missing, as pandas reads it
    assert [format_cell(v) for v in (3, np.int64(-4), True, np.bool_(False), "A6", "")] == \
        ["3", "-4", "True", "False", "A6", ""]
    # float32 / float16 as the float64 they equal (round-trips to the same value in their own type)
    assert format_cell(np.float32(0.1)) == "0.10000000149011612"
    assert format_cell(np.float16(0.5)) == "0.5"


def test_csv_text_known_answer_from_rows_and_from_a_frame():
    rows = [{"item": "a b,c", "n": 2, "x": 0.1, "y": None}, {"item": "d", "n": 3, "x": float("nan"), "y": 1 / 3}]
    expected = 'item,n,x,y\n"a b,c",2,0.1,\nd,3,,0.3333333333333333\n'
    assert csv_text(rows) == expected
    assert csv_text(pd.DataFrame(rows)) == expected                     # NaN and None in a frame: empty too
    assert csv_text(rows, ["x", "item"]) == 'x,item\n0.1,"a b,c"\n,d\n'
    assert csv_text([], ["item", "x"]) == "item,x\n"                     # no rows, still a header
    with pytest.raises(ValueError, match="no rows and no columns"):
        csv_text([])


def test_csv_floats_read_back_exactly(tmp_path):
    rng = np.random.default_rng(0)
    values = np.concatenate([rng.standard_normal(500) * 10.0 ** rng.integers(-12, 12, 500),
                             [np.nextafter(1.0, 2.0), 5e-324, 1.7976931348623157e308, -0.0]])
    frame = pd.DataFrame({"v": values, "k": np.arange(len(values))})
    path = write_csv(tmp_path / "t.csv", frame)
    back = pd.read_csv(path)
    assert back["v"].to_numpy().tobytes() == values.tobytes() and (back["k"] == frame["k"]).all()
    assert [float(line.split(",")[0]) for line in path.read_text().splitlines()[1:]] == values.tolist()
    assert path.read_text().splitlines()[-1] == f"-0.0,{len(values) - 1}"   # the sign of zero kept


def test_two_csv_writes_are_byte_identical_and_an_error_leaves_the_old_file(tmp_path):
    rows = [{"a": i / 7, "b": f"r{i}"} for i in range(50)]
    first = write_csv(tmp_path / "out.csv", rows).read_bytes()
    assert write_csv(tmp_path / "out.csv", rows).read_bytes() == first

    class Exploding:   # a cell whose text cannot be made: the write fails before a byte reaches the file
        def __str__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        write_csv(tmp_path / "out.csv", rows + [{"a": 1.0, "b": Exploding()}])
    assert (tmp_path / "out.csv").read_bytes() == first
    with pytest.raises(RuntimeError, match="boom"):
        write_csv(tmp_path / "new.csv", [{"a": Exploding()}])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]     # no partial file, no temporary left


def test_npz_reads_back_equal_and_is_the_same_bytes_every_time(tmp_path):
    arrays = {"depth": np.linspace(0, 80, 24, dtype=np.float16).reshape(2, 3, 4),
              "rgb": np.arange(2 * 3 * 4 * 3, dtype=np.uint8).reshape(2, 3, 4, 3),
              "items": np.array(["2011_09_26_drive_0002 69 l", "x"]), "scale": np.array([1.5, np.nan]),
              "has_synth_gt": np.array(True)}
    path = write_npz(tmp_path / "s.npz", arrays)
    with np.load(path, allow_pickle=False) as back:
        assert list(back.files) == list(arrays)                           # entries in the given order
        for k, v in arrays.items():
            assert back[k].dtype == v.dtype and np.array_equal(back[k], v, equal_nan=v.dtype.kind == "f")
    first = path.read_bytes()
    assert npz_bytes(arrays) == first and write_npz(tmp_path / "s.npz", arrays).read_bytes() == first
    with zipfile.ZipFile(path) as zf:                                     # fixed stamps, plain (not zip64) entries
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        assert all(i.compress_type == zipfile.ZIP_DEFLATED and not i.extra for i in zf.infolist())


def test_a_bad_array_leaves_no_npz(tmp_path):
    good = write_npz(tmp_path / "s.npz", {"a": np.zeros(3)}).read_bytes()
    with pytest.raises(ValueError, match="allow_pickle"):                  # object arrays would need pickle
        write_npz(tmp_path / "s.npz", {"a": np.zeros(3), "b": np.array([{}, None], dtype=object)})
    assert (tmp_path / "s.npz").read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npz"]
