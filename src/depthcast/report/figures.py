"""Figures named after their thesis label, saved byte-for-byte reproducibly."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt  # no backend forced: inline in notebooks, Agg when headless

from depthcast.layout import RESULTS
from depthcast.report.tables import label_to_name

STYLE = {
    "figure.dpi": 100,
    "savefig.dpi": 120,
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "image.cmap": "magma",
}
# PNG metadata would otherwise carry the matplotlib version and nothing time-based; pin it so
# reruns give identical bytes whatever matplotlib writes by default.
_METADATA = {"Software": None}


def apply_style() -> None:
    plt.rcParams.update(STYLE)


def save_figure(fig, chapter: str, label: str, root: Path = RESULTS) -> Path:
    """Write ``results/<chapter>/figures/<label>.png`` with deterministic metadata."""
    out = root / chapter / "figures"
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{label_to_name(label)}.png"
    fig.savefig(path, metadata=_METADATA, bbox_inches="tight")
    return path
