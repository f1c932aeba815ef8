"""Atomic file writes: readers see the old file or the new one, never half of one.

Every output a stage leaves must not look complete when it is not (DESIGN §8).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable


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
