"""A killed ``dvc repro`` resumes its training where it stopped, and never mixes configurations.

DVC removes a stage's outputs before running it, unless they ``persist``. The training stages'
run folders persist (``dvc.yaml``), so a rerun after a kill finds the last checkpoint and the
trainer resumes from it (``training/loop.py``; a resumed run ends with the weights of an
uninterrupted one). Before a training command runs under ``dvc repro`` (``cli.main``), this
module decides what the run folder may hold:

- a **finished** run (its ``train_metrics.json`` written) is the output of an earlier run that
  DVC now reruns because a dependency or a param changed (or ``-f``): it is removed, as DVC would
  have removed it (DVC's cache keeps it: ``dvc checkout`` brings it back);
- an **unfinished** run is resumed only if this stage started it under the same configuration:
  the stage's declared params with their values, and the size and modification time of every
  file it depends on. Otherwise the command stops with one line naming the first difference (a
  changed ``lr``, say) and leaves the folder as it is, for its owner to restore the value or
  remove it.

The configuration of each start is kept in ``.dvc/tmp/depthcast-resume/<stage>.json``: outside
the stage's outputs (so it cannot change them), where a kill leaves it.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from depthcast.errors import UserError
from depthcast.io import atomic_write_json
from depthcast.layout import RUNS

FINISHED = "train_metrics.json"   # written last by training.loop.write_final
STORE = Path(".dvc/tmp/depthcast-resume")


def _flat(value, prefix: str) -> dict[str, object]:
    if isinstance(value, dict):
        out: dict[str, object] = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def _digest(path: Path) -> dict[str, list[int]]:
    """Size and mtime (ns) of a file, or of every file under a folder: what a change touches."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {p.relative_to(path).as_posix() if p != path else ".": [p.stat().st_size, p.stat().st_mtime_ns]
            for p in files}


def configuration(root: Path, stage_name: str) -> tuple[dict, list[Path]]:
    """(the stage's configuration, its persisted run folders), read through DVC's own view of dvc.yaml."""
    from dvc.repo import Repo
    from dvc.stage.exceptions import StageNotFound

    with Repo(str(root)) as repo:
        try:   # this stage only (foreach resolved): half the time of building the whole index
            (stage,) = repo.stage.collect(stage_name)
        except StageNotFound as err:
            raise UserError(f"DVC_STAGE={stage_name}: no such stage in {root / 'dvc.yaml'} ({err})") from None
        params: dict[str, object] = {}
        deps: dict[str, object] = {}
        for dep in stage.deps:
            if type(dep).__name__ == "ParamsDependency":
                params.update(_flat(dep.read_params(), ""))
            else:
                path = root / str(dep.def_path)
                deps[str(dep.def_path)] = _digest(path) if path.exists() else None
        runs = [root / str(o.def_path) for o in stage.outs
                if o.persist and str(o.def_path).startswith(f"{RUNS.as_posix()}/")]
    # as it will read back from the store (JSON: lists for tuples, str for anything exotic)
    return json.loads(json.dumps({"cmd": stage.cmd, "params": params, "deps": deps}, default=str)), runs


def first_difference(then: dict, now: dict) -> str | None:
    """The first param (by key) or dependency that differs between two configurations, in words."""
    if then.get("cmd") != now.get("cmd"):
        return f"the command changed ({then.get('cmd')!r} → {now.get('cmd')!r})"
    for key in sorted(set(then["params"]) | set(now["params"])):
        a, b = then["params"].get(key, "<unset>"), now["params"].get(key, "<unset>")
        if a != b:
            return f"{key}: {b!r} now, {a!r} when it started"
    for path in sorted(set(then["deps"]) | set(now["deps"])):
        if then["deps"].get(path) != now["deps"].get(path):
            return f"{path} changed since it started"
    return None


def prepare(root: Path, stage_name: str) -> None:
    """Make the stage's run folders safe to resume or to start afresh (module doc), then record this start."""
    now, runs = configuration(root, stage_name)
    if not runs:
        return
    store = root / STORE / f"{stage_name.replace('@', '__')}.json"
    then = json.loads(store.read_text()) if store.is_file() else None
    for run in runs:
        if not run.is_dir() or not any(run.iterdir()):
            continue
        if (run / FINISHED).is_file():
            shutil.rmtree(run)
            print(f"{run}: removed the finished run of the previous configuration (dvc checkout restores it); "
                  f"training afresh", flush=True)
            continue
        if then is None:
            raise UserError(f"{run}: an unfinished run that this stage did not start under dvc repro; remove the "
                            f"folder to train afresh")
        difference = first_difference(then, now)
        if difference:
            raise UserError(f"{run}: an unfinished run of another configuration ({difference}); restore it to "
                            f"resume, or remove the folder to train afresh")
        print(f"{run}: an unfinished run of this configuration: resuming it", flush=True)
    atomic_write_json(store, now)


def prepare_from_dvc() -> None:
    """:func:`prepare` for the stage DVC is running (``DVC_STAGE``); nothing outside ``dvc repro``."""
    stage = os.environ.get("DVC_STAGE")
    if stage:
        prepare(Path(os.environ.get("DVC_ROOT", ".")), stage)
