"""Benchmark runner: ``python -m depthcast bench NAME`` runs ``benchmarks/NAME.py``.

A benchmark module defines ``run(cfg: BenchConfig, timeit) -> dict``; ``timeit(fn)`` returns the
median wall time of ``cfg.repeats`` calls (after one warm-up). The JSON written under
``results/bench/`` records the machine, the torch thread count and those medians, so that
ratios, not absolute times, are what gets quoted.
"""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Callable

from depthcast.config import BenchConfig
from depthcast.io import atomic_write_json
from depthcast.layout import BENCH

OUT = BENCH


def machine() -> dict:
    import torch

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(),
        "python": platform.python_version(), "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),   # the kernels runtime.cpu_capability pins
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def make_timer(repeats: int) -> Callable[[Callable[[], object]], dict]:
    def timeit(fn: Callable[[], object]) -> dict:
        fn()  # warm-up: first-call allocations and lazy imports are not what we measure
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        return {"median_s": statistics.median(times), "min_s": min(times), "repeats": repeats}

    return timeit


TRAIN_SECONDS = "bench_seconds.json"   # in a benchmark's own run folder, which is no DVC output


def train_once(run_dir: Path, train: Callable[[], object], weights: str) -> float | None:
    """Train into ``run_dir`` unless its final ``weights`` exist; the training's minutes.

    The seconds are kept beside the weights, so a rerun of the benchmark reuses the run and still
    reports its cost; None for a run trained elsewhere (no record of its time)."""
    record = run_dir / TRAIN_SECONDS
    if not (run_dir / weights).is_file():
        start = time.perf_counter()
        train()
        atomic_write_json(record, {"seconds": round(time.perf_counter() - start, 1)})
    if not record.is_file():
        return None
    return round(json.loads(record.read_text())["seconds"] / 60, 2)


def selected_arms(variable: str, arms, recorded: Path) -> tuple[list[str], dict]:
    """The arms to run, and the rows to keep, for ``$variable`` = ``name[,name...]``.

    Unset: every arm runs (each reuses its run folder when one exists) and nothing is kept. Set:
    those arms run, and every other arm's row is taken from the benchmark's recorded JSON
    ``recorded`` (``results.arms``), so that one arm can be added without retraining the rest; a
    kept row without a ``machine`` of its own gets the recorded file's, the host it ran on."""
    only = [name for name in os.environ.get(variable, "").split(",") if name]
    unknown = sorted(set(only) - set(arms))
    if unknown:
        raise SystemExit(f"{variable}: no arm {', '.join(unknown)} (known: {', '.join(arms)})")
    if not only:
        return list(arms), {}
    record = json.loads(recorded.read_text()) if recorded.is_file() else {"results": {"arms": {}}}
    kept = {name: {"machine": record.get("machine"), **row} for name, row in record["results"]["arms"].items()
            if name in arms and name not in only}
    return only, kept


def load_module(path: Path):
    """The benchmark file ``path`` as a module: benchmarks are files, not a package, so this is also
    how one benchmark uses another's pieces (``load_module(Path(__file__).with_name("other.py"))``)."""
    spec = importlib.util.spec_from_file_location(f"benchmarks.{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(name: str, cfg: BenchConfig, benchmarks_dir: Path = Path("benchmarks"), out_dir: Path = OUT) -> Path:
    path = benchmarks_dir / f"{name}.py"
    if not path.is_file():
        known = sorted(p.stem for p in benchmarks_dir.glob("*.py") if not p.stem.startswith("_"))
        raise FileNotFoundError(f"{path}: no such benchmark (known: {', '.join(known) or 'none'})")
    module = load_module(path)
    result = {"benchmark": name, "machine": machine(), "config": cfg.model_dump(),
              "results": module.run(cfg, make_timer(cfg.repeats))}
    return atomic_write_json(out_dir / f"{name}.json", result)
