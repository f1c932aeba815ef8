"""The fixed cost every pipeline stage pays before and after its own work (issue 19 item 7).

The smoke pipeline trains every model for a few steps, yet takes 23 minutes over ~100 stages:
most of a smoke stage is overhead that does not shrink with the preset. Two parts are measured:

- ``dvc_lock_rewrite``: after each stage DVC rewrites ``dvc.lock`` with ruamel.yaml's round-trip
  loader and dumper (``dvc/dvcfile.py``: ``modify_yaml`` keeps the file's formatting), so each
  stage pays time proportional to the *whole* lock file (every stage's deps and params). Timed on
  the committed ``dvc.lock``: one round-trip load plus one dump, the work of one lock update;
- ``imports``: a fresh interpreter importing what a stage's command imports before it can start:
  the CLI alone, torch, torchvision (which imports ``torch._dynamo`` through ``torchvision.ops``),
  and timm (the encoders), each in its own subprocess, median of ``repeats``.

Run: ``python -m depthcast bench stage_overhead`` (about a minute).
"""

from __future__ import annotations

import io
import statistics
import subprocess
import sys
import time
from pathlib import Path

from ruamel.yaml import YAML

LOCK = Path("dvc.lock")
IMPORTS = {"cli": "import depthcast.cli", "torch": "import torch", "torchvision": "import torch, torchvision",
           "timm": "import torch, torchvision, timm"}


def _lock_rewrite(text: str) -> float:
    start = time.perf_counter()
    yaml = YAML()
    data = yaml.load(text)
    yaml.dump(data, io.StringIO())
    return time.perf_counter() - start


def _import_seconds(statement: str) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", statement], check=True)
    return time.perf_counter() - start


def run(cfg, timeit) -> dict:
    text = LOCK.read_text()
    rewrites = [_lock_rewrite(text) for _ in range(cfg.repeats)]
    imports = {}
    for name, statement in IMPORTS.items():
        _import_seconds(statement)  # warm-up: byte-code and the page cache
        imports[name] = statistics.median(_import_seconds(statement) for _ in range(cfg.repeats))
    return {
        "dvc_lock": {"bytes": len(text.encode()), "lines": text.count("\n"),
                     "stages": sum(1 for line in text.splitlines() if line.startswith("  ") and not line.startswith("   ")),
                     "rewrite_median_s": statistics.median(rewrites), "rewrite_min_s": min(rewrites)},
        "imports_median_s": imports,
    }
