"""params.yaml's ``runtime`` section reaches every stage's process (``depthcast.runtime``, ``cli.main``).

The subprocess tests run a real stage command (``bench`` on a probe benchmark written here), so the
pin goes through the same path as under ``dvc repro``: params.yaml read, the environment set, torch
imported after it.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from depthcast import runtime as rt
from depthcast.config import CPU_CAPABILITIES, ConfigError, RuntimeConfig, preset

ROOT = Path(__file__).resolve().parents[1]
X86 = platform.machine().lower() in ("x86_64", "amd64")

PROBE = '''
import os
import torch


def run(cfg, timeit):
    torch.nn.functional.conv2d(torch.rand(2, 3, 64, 64), torch.rand(8, 3, 3, 3))   # a oneDNN kernel
    return {"capability": torch.backends.cpu.get_cpu_capability(), "threads": torch.get_num_threads(),
            "deterministic": torch.are_deterministic_algorithms_enabled(),
            "env": {k: os.environ.get(k) for k in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "OMP_NUM_THREADS")}}
'''


def _runtime(**changes) -> RuntimeConfig:
    return preset("smoke").runtime.model_copy(update=changes)


def _probe(tmp_path: Path, runtime: RuntimeConfig, env: dict | None = None) -> tuple[subprocess.CompletedProcess, dict]:
    """Run ``python -m depthcast bench probe`` under ``runtime``; (the process, the probe's findings)."""
    (tmp_path / "bench").mkdir(exist_ok=True)
    (tmp_path / "bench" / "probe.py").write_text(PROBE)
    raw = preset("smoke").model_dump()
    raw["runtime"] = runtime.model_dump()
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    proc = subprocess.run([sys.executable, "-m", "depthcast", "bench", "probe", "--dir", "bench"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})})
    out = tmp_path / "results" / "bench" / "probe.json"
    return proc, (json.loads(out.read_text())["results"] if out.is_file() else {})


def _own_capability() -> str:
    """What torch picks on this CPU when nothing is pinned."""
    env = {k: v for k, v in os.environ.items() if k != "ATEN_CPU_CAPABILITY"}
    return subprocess.run([sys.executable, "-c", "import torch; print(torch.backends.cpu.get_cpu_capability())"],
                          capture_output=True, text=True, env=env, check=True, timeout=120).stdout.strip()


# ------------------------------------------------------------------------------- known answers, no torch

def test_the_environment_of_each_pin():
    env = {"ATEN_CPU_CAPABILITY": "avx512", "ONEDNN_MAX_CPU_ISA": "AVX512_CORE", "PATH": "/bin"}
    rt.pin_environment(_runtime(cpu_capability="avx2", threads=3), env)
    assert env == {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "OMP_NUM_THREADS": "3",
                   "MKL_NUM_THREADS": "3", "PATH": "/bin"}
    rt.pin_environment(_runtime(cpu_capability="default", threads=1), env)
    assert (env["ATEN_CPU_CAPABILITY"], env["ONEDNN_MAX_CPU_ISA"], env["OMP_NUM_THREADS"]) == ("default", "SSE41", "1")
    # auto: an inherited pin is removed, so that params.yaml alone decides
    rt.pin_environment(_runtime(cpu_capability="auto", threads=2), env)
    assert "ATEN_CPU_CAPABILITY" not in env and "ONEDNN_MAX_CPU_ISA" not in env and env["OMP_NUM_THREADS"] == "2"
    assert set(rt.KERNEL_ENV) | {"auto"} == set(rt.REQUIRED_CPU_FLAGS) | {"auto"} == set(CPU_CAPABILITIES)


def test_which_pins_a_cpu_can_run():
    amd_epyc = {"avx2": True, "fma3": True, "avx512_vl": False, "avx512_bw": False, "avx512_dq": False}
    skylake_x = dict(amd_epyc, avx512_vl=True, avx512_bw=True, avx512_dq=True)
    arm = {"architecture": "aarch64"}
    assert rt.supported_capabilities(amd_epyc) == ["default", "avx2"]
    assert rt.supported_capabilities(skylake_x) == ["default", "avx2", "avx512"]
    assert rt.supported_capabilities(arm) == ["default"]
    assert rt.supported_capabilities(dict(amd_epyc, fma3=False)) == ["default"]   # ATen's AVX2 needs FMA too


def test_a_pin_the_cpu_lacks_is_refused_in_one_line(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: {"cpu_name": "Old CPU", "avx2": True, "fma3": True})
    with pytest.raises(ConfigError) as err:
        rt.check_cpu_capability("avx512")
    assert str(err.value) == ("runtime.cpu_capability: avx512 needs avx512_vl, avx512_bw, avx512_dq, which this CPU "
                              "(Old CPU) lacks; choose one of default, avx2, auto (results then differ in the last digits)")
    rt.check_cpu_capability("auto")   # never refused


def test_a_pin_set_after_torch_was_imported_is_refused():
    import torch

    running = torch.backends.cpu.get_cpu_capability()
    other = [p for p in rt.supported_capabilities(torch.cpu.get_capabilities()) if p.upper() != running]
    if not other:
        pytest.skip(f"this CPU runs one capability only ({running})")
    with pytest.raises(ConfigError, match=rf"runtime.cpu_capability: {other[0]} did not apply \(torch runs its "
                                          rf"{running} kernels\) because torch was imported before"):
        rt.check_cpu_capability(other[0], torch_was_imported=True)


def test_the_entry_point_imports_torch_only_after_the_pin():
    code = "import sys, depthcast.cli, depthcast.runtime; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------------- through the stage command

def test_a_stage_runs_with_the_pinned_kernels_threads_and_determinism(tmp_path):
    proc, found = _probe(tmp_path, _runtime(cpu_capability="default", threads=1, deterministic=True),
                         env={"ONEDNN_VERBOSE": "1"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert found["capability"] == "DEFAULT" and found["threads"] == 1 and found["deterministic"] is True
    assert found["env"] == {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41", "OMP_NUM_THREADS": "1"}
    if X86:   # oneDNN names the ISA it dispatched to
        assert "isa:Intel SSE4.1" in proc.stdout + proc.stderr


def test_auto_ignores_an_inherited_pin(tmp_path):
    proc, found = _probe(tmp_path, _runtime(cpu_capability="auto", threads=2, deterministic=False),
                         env={"ATEN_CPU_CAPABILITY": "default"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert found["capability"] == _own_capability() and found["threads"] == 2 and found["deterministic"] is False
    assert found["env"]["ATEN_CPU_CAPABILITY"] is None


@pytest.mark.skipif(not X86, reason="the x86 pins")
def test_avx512_on_a_cpu_without_it_is_one_line_not_a_crash(tmp_path):
    import torch

    if "avx512" in rt.supported_capabilities(torch.cpu.get_capabilities()):
        pytest.skip("this CPU has AVX-512")
    proc, found = _probe(tmp_path, _runtime(cpu_capability="avx512"))
    assert proc.returncode == 2 and not found          # not -4 (SIGILL), nothing written
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("depthcast: bad parameters: runtime.cpu_capability: avx512 needs")


# ------------------------------------------------------------------------------------- dvc.yaml agrees

def test_every_computing_command_applies_the_runtime():
    """A command with a params file either applies ``runtime`` or is one of the two that compute nothing."""
    from depthcast.cli import RUNTIME_COMMANDS, build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    with_params = {name for name, p in sub.choices.items() if any(a.dest == "params" for a in p._actions)}
    assert with_params - RUNTIME_COMMANDS == {"validate", "notebook"}
    assert RUNTIME_COMMANDS <= with_params


def test_each_stage_declares_the_runtime_it_runs_under():
    """A stage whose command applies ``runtime`` declares the section (a change reruns it); no stage
    declares the keys that moved there (chN.threads, chN...train.device, the old top-level train)."""
    import shlex

    from depthcast import pipeline_deps
    from depthcast.cli import RUNTIME_COMMANDS

    doc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    moved = ("threads", "device", "num_workers", "deterministic")
    for name, stage in doc["stages"].items():
        body = stage.get("do", stage)
        params = [str(p) for p in body.get("params", [])]
        command = shlex.split(body["cmd"])[3]
        assert ("runtime" in params) == (command in RUNTIME_COMMANDS), name
        stale = [p for p in params if p.split(".")[-1] in moved and not p.startswith("runtime")]
        assert not stale and not any(p == "train" or p.startswith("train.") for p in params), (name, stale)
    # and the deps machinery counts runtime.py as code of exactly those stages
    tree = pipeline_deps.Tree(ROOT)
    assert "src/depthcast/runtime.py" in pipeline_deps.needed_files(tree, "python -m depthcast prepare kitti")
    assert "depthcast.runtime" not in pipeline_deps.entry_points(tree, "python -m depthcast notebook claims")[0]

