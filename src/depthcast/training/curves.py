"""dvclive curves and a tqdm bar for rank 0; other ranks get a silent stand-in.

dvclive writes ``<dir>/plots/metrics/<name>.tsv`` (what ``dvc plots`` reads). It is told not to
write a ``dvc.yaml`` nor to create DVC experiments: the project's own ``dvc.yaml`` declares plots,
and a training run must not touch git.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from tqdm import tqdm

from depthcast.io import atomic_write_text


def _trim_tsv(path: Path, last_step: int) -> None:
    """Drop rows logged after ``last_step`` (by a run killed after its last checkpoint)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f, delimiter="\t"))
    if not rows or "step" not in rows[0]:
        return
    col = rows[0].index("step")
    keep = [rows[0]] + [r for r in rows[1:] if len(r) > col and int(r[col]) <= last_step]
    if len(keep) == len(rows):
        return
    out = io.StringIO()
    csv.writer(out, delimiter="\t", lineterminator="\n").writerows(keep)
    atomic_write_text(path, out.getvalue())


def _local_live_class():
    """``dvclive.Live`` with its DVC, git and Studio integration switched off.

    Stock dvclive 3.x runs ``dvc init`` (and ``git add``) in a git repository that has no ``.dvc``
    yet, and posts to DVC Studio when a token is configured. A training run writes its own files
    only, and nothing reaches the network at run time (DESIGN §8). ``tests/test_training.py``
    checks this still holds when dvclive is upgraded.
    """
    from dvclive import Live  # heavy import (pulls in dvc); only rank 0 pays it

    class LocalLive(Live):
        def _init_dvc(self) -> None:
            self._dvc_file = "dvc.yaml"  # never written: dvcyaml=None

        def _init_studio(self) -> None:
            self._dvc_studio_config = {}
            self._studio_events_to_skip = {"start", "data", "done"}

        def post_data_to_studio(self) -> None:
            pass

    return LocalLive


class Curves:
    """Progress bar plus dvclive metrics, written only where ``enabled`` (rank 0)."""

    def __init__(self, directory: str | Path, *, enabled: bool, total: int, start_step: int, resume: bool):
        self.enabled = enabled
        self.live = None
        self.bar = tqdm(total=total, initial=start_step, desc="train", unit="step", dynamic_ncols=True,
                        disable=not enabled)
        if not enabled:
            return
        directory = Path(directory)
        if resume:
            for tsv in (directory / "plots" / "metrics").rglob("*.tsv"):
                _trim_tsv(tsv, start_step)
        self.live = _local_live_class()(dir=str(directory), resume=resume, save_dvc_exp=False, dvcyaml=None)

    def log(self, step: int, metrics: dict[str, float]) -> None:
        if not self.enabled:
            return
        self.live.step = step  # our global step, not dvclive's own counter, so resumed curves line up
        for name, value in metrics.items():
            self.live.log_metric(name, value)
        self.live.sync()

    def show(self, loss: float, samples_per_s: float) -> None:
        """The bar's postfix. The measured rate is shown, never logged: a speed in the run folder
        would change the folder's hash at every rerun (a stage's wall time: depthcast.stage_times)."""
        self.bar.set_postfix(loss=f"{loss:.4g}", samples_per_s=f"{samples_per_s:.3g}", refresh=False)

    def advance(self, n: int = 1) -> None:
        self.bar.update(n)

    def close(self, summary: dict[str, Any] | None = None) -> None:
        self.bar.close()
        if self.live is not None:
            for k, v in (summary or {}).items():
                if isinstance(v, (int, float)):
                    self.live.summary[k] = v
            self.live.end()
            self.live = None
