"""The ``runtime`` section of ``params.yaml`` applied to a stage's process.

``cli.main`` calls :func:`apply` before any stage's work (``cli.RUNTIME_COMMANDS``). The CPU-kernel
pin is an environment variable that torch reads once, when it is imported, so :func:`apply` sets
the environment first and only then imports torch; the thread count and determinism are set
through torch. Child processes inherit the environment (the renderer's spawned workers, DataLoader
workers): the kernel pin, and OpenMP / MKL thread counts equal to ``runtime.threads``.

This module imports torch only inside its functions: the entry point imports it before torch.
What is bit-identical, and what is not: README, "Reproducibility".
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

from depthcast.config import ConfigError, RuntimeConfig

# runtime.cpu_capability -> the environment of the CPU kernel libraries it pins: ATen's own
# vectorised kernels (ATEN_CPU_CAPABILITY) and oneDNN's, which run the convolutions (its ISA cap;
# SSE4.1 is the lowest it has). MKL's matrix products are not pinned: its per-ISA code paths
# (MKL_CBWR=AVX2, ...) apply on Intel processors only (on the AMD EPYC of the committed results
# MKL reports MKL_CBWR=AVX2 as AUTO), and its portable path (COMPATIBLE) is several times slower.
KERNEL_ENV: dict[str, dict[str, str]] = {
    "default": {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41"},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"},
    "avx512": {"ATEN_CPU_CAPABILITY": "avx512", "ONEDNN_MAX_CPU_ISA": "AVX512_CORE"},
}
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")

# What ATen itself requires of the CPU before it picks a capability (aten/src/ATen/native/DispatchStub.cpp),
# in the names of torch.cpu.get_capabilities(). ATen trusts ATEN_CPU_CAPABILITY blindly: AVX-512
# pinned on a CPU without it dies of SIGILL at the first vectorised kernel, so it is checked here.
REQUIRED_CPU_FLAGS: dict[str, tuple[str, ...]] = {
    "default": (),
    "avx2": ("avx2", "fma3"),
    "avx512": ("avx512_vl", "avx512_bw", "avx512_dq", "fma3"),
}


def pin_environment(runtime: RuntimeConfig, env: MutableMapping[str, str] | None = None) -> None:
    """Write the kernel pin and the thread counts into ``env`` (default ``os.environ``).

    ``auto`` removes an inherited pin, so that params.yaml alone decides which kernels run.
    Must run before torch is imported to take effect in this process (:func:`check_cpu_capability`
    finds out when it did not).
    """
    env = os.environ if env is None else env
    for name in {name for pins in KERNEL_ENV.values() for name in pins}:
        env.pop(name, None)
    env.update(KERNEL_ENV.get(runtime.cpu_capability, {}))
    for name in THREAD_ENV:
        env[name] = str(runtime.threads)


def supported_capabilities(cpu_flags: dict) -> list[str]:
    """The pins (``default`` .. ``avx512``) this CPU can run, from ``torch.cpu.get_capabilities()``."""
    return [pin for pin, flags in REQUIRED_CPU_FLAGS.items() if all(cpu_flags.get(f, False) for f in flags)]


def check_cpu_capability(pin: str, *, torch_was_imported: bool = False) -> None:
    """Refuse a pin this CPU cannot run, and one that did not reach torch; one line naming the key."""
    if pin == "auto":
        return
    import torch

    flags = torch.cpu.get_capabilities()
    runnable = supported_capabilities(flags)
    if pin not in runnable:
        cpu = flags.get("cpu_name") or flags.get("architecture") or "this CPU"
        missing = [f for f in REQUIRED_CPU_FLAGS[pin] if not flags.get(f, False)]
        raise ConfigError(f"runtime.cpu_capability: {pin} needs {', '.join(missing)}, which this CPU ({cpu}) lacks; "
                          f"choose one of {', '.join(runnable + ['auto'])} (results then differ in the last digits)")
    running = torch.backends.cpu.get_cpu_capability()
    if running != pin.upper():
        why = (" because torch was imported before the pin was set" if torch_was_imported
               else "; this torch build may not have those kernels")
        raise ConfigError(f"runtime.cpu_capability: {pin} did not apply (torch runs its {running} kernels){why}")


def set_deterministic(deterministic: bool) -> None:
    """Deterministic algorithms only (an op without one raises), cuDNN's autotuner off; False: torch's defaults."""
    if not deterministic:
        return
    import torch

    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # required by deterministic cuBLAS
    torch.use_deterministic_algorithms(True)
    torch.backends.cudnn.benchmark = False


def apply(runtime: RuntimeConfig) -> None:
    """Apply ``runtime`` to this process (and, through the environment, to its children)."""
    torch_was_imported = "torch" in sys.modules
    pin_environment(runtime)
    import torch

    check_cpu_capability(runtime.cpu_capability, torch_was_imported=torch_was_imported)
    torch.set_num_threads(runtime.threads)
    set_deterministic(runtime.deterministic)
