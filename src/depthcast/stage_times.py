"""Wall-clock minutes of every pipeline stage, recorded by the stage itself.

When ``dvc repro`` runs a stage's ``python -m depthcast …`` command it sets ``DVC_STAGE`` (the
stage's name, ``train_ch4_instance@A5`` for a ``foreach`` item) and ``DVC_ROOT``; the command line
then times itself and, when it succeeds, merges ``{"minutes", "date"}`` under that name into
``results/bench/stage_times_<group>.json`` (``group_of``: the chapter, ``data`` or ``reports``).
A stage DVC finds up to date does not run, so its last measurement stays, with its date.

The files are tracked by git, not by DVC: a run time inside a stage's outputs would change their
hash at every run and make everything downstream stale.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import re
from pathlib import Path

from depthcast.bench import OUT as BENCH
from depthcast.bench import machine
from depthcast.io import atomic_write_json

# stages whose name names no chapter: the chapter that first uses them
_GROUP_OF = {"reference_train_mean": "ch4", "reference_copy_last_scan": "ch5", "pretrain_encoder": "ch4"}


def group_of(stage: str) -> str:
    """``data`` for the dataset renders, the chapter a stage belongs to, else ``reports``."""
    base = stage.split("@", 1)[0]
    if base.startswith("prepare_"):
        return "data"
    if base in _GROUP_OF:
        return _GROUP_OF[base]
    chapter = re.search(r"ch[3-6]", base)
    return chapter.group(0) if chapter else "reports"


def record(stage: str, seconds: float, bench: Path = BENCH, now: dt.datetime | None = None) -> Path:
    """Merge one stage's run time into its group's file (atomically); returns the file."""
    path = bench / f"stage_times_{group_of(stage)}.json"
    entry = json.loads(path.read_text()) if path.is_file() else {"stages": {}}
    entry["machine"] = machine()
    now = now or dt.datetime.now(dt.timezone.utc)
    entry["stages"][stage] = {"minutes": round(seconds / 60, 2), "date": now.strftime("%Y-%m-%d %H:%M")}
    entry["total_minutes"] = round(sum(v["minutes"] for v in entry["stages"].values()), 1)
    return atomic_write_json(path, entry, indent=1, sort_keys=True)


def record_from_dvc(seconds: float) -> Path | None:
    """``record`` for the stage ``dvc repro`` is running, if it is running one (else nothing)."""
    stage = os.environ.get("DVC_STAGE")
    if not stage:
        return None
    return record(stage, seconds, Path(os.environ.get("DVC_ROOT", ".")) / BENCH)


def training_times(chapter: str, runs: Path, bench: Path = BENCH) -> dict[str, dict]:
    """Per run folder ``runs/<chapter>/<name>``: its steps (``train_metrics.json``) and the wall
    minutes and date that ``dvc repro`` recorded for its training stage (``train_<chapter>@<name>``,
    ``train_<chapter>_<name>``, or for ``<kind>_<item>`` ``train_<chapter>_<kind>@<item>``, e.g.
    ``runs/ch5/pose_ours`` by ``train_ch5_pose@ours``; absent for a run trained outside ``dvc repro``).
    The minutes are the last invocation's: a resumed run's cover only what it trained then.

    What the notebooks show as training time: measured time lives here, not in the run folders.
    """
    path = Path(bench) / f"stage_times_{chapter}.json"
    stages = json.loads(path.read_text())["stages"] if path.is_file() else {}
    out = {}
    for metrics in sorted((Path(runs) / chapter).glob("*/train_metrics.json")):
        name = metrics.parent.name
        candidates = [f"train_{chapter}@{name}", f"train_{chapter}_{name}"]
        kind, _, item = name.partition("_")
        if item:
            candidates.append(f"train_{chapter}_{kind}@{item}")
        timed = next((stages[c] for c in candidates if c in stages), {})
        out[name] = {"steps": int(json.loads(metrics.read_text())["steps"]), **timed}
    return out
