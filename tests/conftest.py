"""Fixtures shared by several test modules."""

from pathlib import Path

import pytest

from depthcast.config import preset
from depthcast.data.synth.datasets import render_kitti


@pytest.fixture(scope="session")
def smoke_root(tmp_path_factory) -> Path:
    """The smoke preset's synthetic KITTI (what `prepare kitti` renders), in a tmp folder; read
    only (a test that breaks files works on a copy)."""
    root = tmp_path_factory.mktemp("kitti")
    p = preset("smoke")
    render_kitti(p.synth.kitti, root, p.synth.seed, workers=1)
    return root
