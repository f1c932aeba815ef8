"""Atomic file writes: readers see the old file or the new one, never half of one; and the one
CSV writer and the one NPZ writer of the stages' results, deterministic to the byte.

Every output a stage leaves must not look complete when it is not (DESIGN §8).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np


def _fsync_dir(directory: Path) -> None:
    # The rename itself must reach the disk, or a power cut can leave the old directory entry.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[Any], None]) -> Path:
    """Write ``path`` through ``write(binary_file)``.

    The temporary file lives in the same directory (``os.replace`` is atomic only within one
    file system), is fsynced, then renamed over ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def atomic_write_json(path: str | Path, obj: Any, **dump_kw: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, **({"indent": 2} | dump_kw)) + "\n")


def remove_stale_temporaries(directory: str | Path) -> None:
    """Delete temporaries left by a process killed mid-write (they are never read)."""
    for p in Path(directory).glob(".*.tmp-*"):
        p.unlink(missing_ok=True)


# ------------------------------------------------------------------------------ result tables, arrays

def format_cell(value: Any) -> str:
    """One CSV cell. Floats as Python's ``repr``: the shortest text that reads back as the same
    float (round-trip exact, the same on every platform; 0.1 stays ``0.1``, where ``%.17g`` writes
    ``0.10000000000000001``); float32 / float16 values as the float64 they equal. NaN and None are
    an empty cell, which pandas reads back as missing; infinities ``inf`` / ``-inf``."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return "" if math.isnan(value) else repr(value)
    if isinstance(value, np.integer):
        return str(int(value))
    return str(value)


def csv_text(rows: Iterable[Mapping[str, Any]] | Any, columns: Sequence[str] | None = None) -> str:
    """``rows`` (mappings, or a pandas DataFrame) as CSV text: a header, ``\\n`` line ends, cells by
    :func:`format_cell`. ``columns``: their order (default: the DataFrame's, or the first row's keys)."""
    if hasattr(rows, "itertuples"):   # a DataFrame: its missing values (NaN, pd.NA, NaT) become None
        frame = rows.astype(object).where(rows.notna(), None)
        columns = list(frame.columns) if columns is None else list(columns)
        records: Iterable[Sequence[Any]] = frame[columns].itertuples(index=False, name=None)
    else:
        rows = list(rows)
        if columns is None:
            if not rows:
                raise ValueError("no rows and no columns: nothing to write")
            columns = list(rows[0])
        records = ([row[c] for c in columns] for row in rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([format_cell(v) for v in record] for record in records)
    return buf.getvalue()


def write_csv(path: str | Path, rows: Iterable[Mapping[str, Any]] | Any, columns: Sequence[str] | None = None) -> Path:
    """The one CSV writer of the stages' results: :func:`csv_text`, written atomically."""
    return atomic_write_text(path, csv_text(rows, columns))


def npz_bytes(arrays: Mapping[str, Any]) -> bytes:
    """``np.savez_compressed``'s format, byte-identical for equal arrays: entries in the mapping's
    order, every zip timestamp 1980-01-01 (numpy stamps the current time), no pickled objects.
    Deflate at zlib's default level; another zlib version may compress to other (equally valid) bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in arrays.items():
            array = np.asarray(value)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            # zip64 headers only where an entry needs them (over 2 GiB), so small files keep the plain format
            with zf.open(info, "w", force_zip64=array.nbytes >= zipfile.ZIP64_LIMIT - 2**16) as out:   # header < 64 KiB
                np.lib.format.write_array(out, array, allow_pickle=False)
    return buf.getvalue()


def write_npz(path: str | Path, arrays: Mapping[str, Any]) -> Path:
    """The one NPZ writer of the stages' results: :func:`npz_bytes`, written atomically."""
    data = npz_bytes(arrays)   # built first: a bad array fails before the file is touched
    return atomic_write(path, lambda f: f.write(data))
