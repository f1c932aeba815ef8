"""Wall-clock minutes of each pipeline stage, measured by running them with ``dvc repro``.

``python benchmarks/stage_times.py STAGE [STAGE ...] [--out results/bench/stage_times_ch4.json]``
reproduces the named stages one at a time, in the order given (``dvc repro --single-item``:
upstream stages are not pulled in, so list them in DAG order), timing each. So the committed
results are what ``dvc repro`` itself produced, and each stage's time is on record (a stage DVC
finds up to date takes seconds). Entries of the JSON for stages not run this time are kept
(with their date), so one file covers a chapter reproduced in parts.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import time
from pathlib import Path

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stages", nargs="+")
    ap.add_argument("--out", type=Path, default=Path("results/bench/stage_times_ch4.json"))
    args = ap.parse_args(argv)
    stages = args.stages
    record = json.loads(args.out.read_text()) if args.out.is_file() else {"stages": {}}
    record["machine"] = {"cpu_count": os.cpu_count(), "cpu": _cpu()}
    print(f"{len(stages)} stages to run: {', '.join(stages)}", flush=True)
    for stage in stages:
        start = time.perf_counter()
        done = subprocess.run(["dvc", "repro", "--single-item", stage])
        seconds = time.perf_counter() - start
        if done.returncode != 0:
            print(f"stage_times: {stage} failed (exit {done.returncode}); times so far in {args.out}", file=sys.stderr)
            _write(args.out, record)
            return done.returncode
        record["stages"][stage] = {"minutes": round(seconds / 60, 2),
                                   "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M")}
        _write(args.out, record)
    total = sum(v["minutes"] for v in record["stages"].values())
    record["total_minutes"] = round(total, 1)
    _write(args.out, record)
    print(f"wrote {args.out}: {total:.1f} min over {len(record['stages'])} stages")
    return 0


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def _write(path: Path, record: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    tmp.replace(path)


if __name__ == "__main__":
    raise SystemExit(main())
