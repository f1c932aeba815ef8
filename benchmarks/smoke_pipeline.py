"""Wall-clock seconds of every stage of the ``smoke`` pipeline, from one ``dvc repro`` in a fresh copy.

``python benchmarks/smoke_pipeline.py [--stage-server] [--out FILE]`` copies the
project's files (tracked or not ignored, without results or ``dvc.lock``, as the end-to-end test
does) into a temporary folder, writes the smoke ``params.yaml`` there and runs ``dvc repro`` once,
timing each stage from DVC's "Running stage" line to the next one. So the per-stage start-up
cost (interpreter, torch, DVC's own bookkeeping) is inside each stage's time, as it is for a user.
Beside it, the command's own time (``stage_times``: from the entry point's start, torch's import
included, to its end) splits each stage into the command and the rest (the interpreter's start,
DVC's hashing and its rewrite of ``dvc.lock``). The JSON keeps the slowest stages first and a
total beside the issue's 5-minute bar.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from depthcast.bench import machine
from depthcast.io import atomic_write_json
from depthcast.stage_server import ENV as STAGE_SERVER_ENV

ROOT = Path(__file__).resolve().parents[1]
RUNNING = re.compile(r"^Running stage '([^']+)'")


def copy_tree(dest: Path, with_results: bool = False) -> None:
    """The files a fresh clone would have, less every result (the bench JSONs are notebook inputs)
    unless ``with_results`` (then ``dvc.lock`` and the committed results too: the committed tree)."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        is_result = rel == "dvc.lock" or (rel.startswith("results/") and not rel.startswith("results/bench/"))
        if src.is_file() and (with_results or not is_result):
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


# Measured footprint of one smoke `dvc repro`: 6.7 GB on 2026-12-24 (23 GB while finished runs kept
# their checkpoints), half of it the run folders (~30 small trainings), half their copies in the DVC
# cache (`dvc repro` copies outputs into the cache whatever cache.type says). Retained failed runs of
# it once filled a CI disk.
SMOKE_FREE_GB = 10


def smoke_copy(dest: Path, needs_gb: float = SMOKE_FREE_GB) -> dict[str, str]:
    """A fresh copy of the project in ``dest`` on the smoke preset, ready for ``dvc repro``; its environment.

    Less than ``needs_gb`` free (default: what the whole smoke pipeline needs) is refused up front
    with one line rather than failing half-way through a stage."""
    dest.mkdir(parents=True, exist_ok=True)
    free_gb = shutil.disk_usage(dest).free / 1e9
    if free_gb < needs_gb:
        raise RuntimeError(f"{dest}: {free_gb:.1f} GB free; this smoke run needs about {needs_gb} GB")
    copy_tree(dest)
    env = dict(os.environ, PYTHONPATH=str(dest / "src"), PYTHONUNBUFFERED="1",
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as on a user's machine: __pycache__ in the deps' folders
    for cmd in (["git", "init", "-q"],
                [sys.executable, "-m", "depthcast", "params", "--preset", "smoke"]):
        subprocess.run(cmd, cwd=dest, env=env, check=True, capture_output=True)
    return env


@contextlib.contextmanager
def stage_server(repo: Path, env: dict[str, str]):
    """A ``depthcast stage-server`` for the copy (torch imported once for all its stages); yields the
    environment that routes ``python -m depthcast`` through it (``depthcast.stage_server``)."""
    folder = Path(tempfile.mkdtemp(prefix="depthcast-server-"))   # a short path: AF_UNIX caps its length
    sock, log = folder / "stage.sock", folder / "server.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "depthcast", "stage-server", str(sock)], cwd=repo, env=env,
                                stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 300   # hang guard: the imports take ~5 s
        while not sock.exists():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the stage server did not start: {log.read_text()[-2000:]}")
            time.sleep(0.1)
        yield {**env, STAGE_SERVER_ENV: str(sock)}
    finally:
        proc.terminate()
        proc.wait(timeout=60)
        shutil.rmtree(folder, ignore_errors=True)


def timed_repro(repo: Path, env: dict[str, str]) -> tuple[dict[str, float], float, int]:
    """Run ``dvc repro`` in ``repo``; seconds per stage (start line to the next start line or the end)."""
    start = time.perf_counter()
    stages: dict[str, float] = {}
    current, since = None, start
    proc = subprocess.Popen([sys.executable, "-m", "dvc", "repro"], cwd=repo, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=1)
    assert proc.stdout is not None
    for line in proc.stdout:
        match = RUNNING.match(line)
        if match:
            now = time.perf_counter()
            if current is not None:
                stages[current] = round(now - since, 1)
            current, since = match.group(1), now
            print(f"[{now - start:7.1f} s] {current}", flush=True)
    code = proc.wait()
    end = time.perf_counter()
    if current is not None:
        stages[current] = round(end - since, 1)
    return stages, end - start, code


def command_seconds(repo: Path) -> dict[str, float]:
    """Each stage's own wall time, as its command recorded it in the copy (``stage_times``)."""
    seconds = {}
    for path in (repo / "results/bench").glob("stage_times_*.json"):
        seconds.update({k: round(v["minutes"] * 60, 1) for k, v in json.loads(path.read_text())["stages"].items()})
    return seconds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="default: results/bench/smoke_pipeline.json, "
                    "or smoke_pipeline_stage_server.json with --stage-server")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy (its path is printed)")
    ap.add_argument("--stage-server", action="store_true",
                    help="run the stages through one `depthcast stage-server`, as the end-to-end test does")
    args = ap.parse_args(argv)
    args.out = args.out or ROOT / "results/bench" / (
        "smoke_pipeline_stage_server.json" if args.stage_server else "smoke_pipeline.json")
    work = Path(tempfile.mkdtemp(prefix="depthcast-smoke-"))
    try:
        repo = work / "repo"
        env = smoke_copy(repo)
        for old in (repo / "results/bench").glob("stage_times_*.json"):
            old.unlink()   # the copy's own measurements only
        with stage_server(repo, env) if args.stage_server else contextlib.nullcontext(env) as run_env:
            stages, total, code = timed_repro(repo, run_env)
        commands = command_seconds(repo)
    finally:
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    if code != 0:
        print(f"smoke_pipeline: dvc repro failed (exit {code}) after {total / 60:.1f} min", file=sys.stderr)
        return code
    record = {
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M"),
        # the host: the same pipeline's minutes differ 2x between hosts
        "machine": {**machine(), "load_avg_1min_at_end": round(os.getloadavg()[0], 2)},
        "total_minutes": round(total / 60, 2),
        "bar_minutes": 5,
        "stage_server": args.stage_server,
        "n_stages": len(stages),
        "stages_seconds": dict(sorted(stages.items(), key=lambda kv: -kv[1])),
        # the command's own share (stage_times, 0.6 s resolution) and the rest, summed over the stages
        "commands_minutes": round(sum(commands.get(k, 0.0) for k in stages) / 60, 2),
        "outside_commands_minutes": round(sum(v - commands.get(k, 0.0) for k, v in stages.items()) / 60, 2),
        "command_seconds": {k: commands.get(k) for k in sorted(stages, key=lambda k: -stages[k])},
    }
    atomic_write_json(args.out, record, indent=1)
    print(f"wrote {args.out}: {total / 60:.1f} min over {len(stages)} stages")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
