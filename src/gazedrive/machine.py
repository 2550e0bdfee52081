"""What CPU this is: its model name and the instruction-set features that decide precision.

The project runs on CPUs of several kinds (with AMX and native bf16, with AVX-512 only, with
AVX2 only); every report, benchmark and run config names the one it ran on, and training
picks bf16 only where the CPU computes it natively.
"""

from __future__ import annotations

import functools
import os
import platform
from pathlib import Path

# Flags that change which kernels are fast: native bf16 (AVX512-BF16, AMX), int8 dot
# products (VNNI), and the vector widths.
FEATURES = ("avx2", "avx512f", "avx512_bf16", "avx512_vnni", "avx_vnni", "amx_bf16", "amx_int8")


@functools.lru_cache(maxsize=1)
def _cpuinfo() -> tuple[str, frozenset[str]]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine(), frozenset()
    name, flags = platform.machine(), frozenset()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and name == platform.machine():
            name = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = frozenset(value.split())
    return name, flags


def cpu_name() -> str:
    return _cpuinfo()[0]


def cpu_features() -> dict[str, bool]:
    flags = _cpuinfo()[1]
    return {f: f in flags for f in FEATURES}


def native_bf16() -> bool:
    """True where the CPU computes bf16 in hardware (AVX512-BF16 or AMX); elsewhere oneDNN
    emulates it and bf16 training is slower than fp32."""
    features = cpu_features()
    return features["avx512_bf16"] or features["amx_bf16"]


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, which a container or ``taskset``
    narrows), not all the machine has: the default number of simulator workers."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity on this OS
        return max(1, os.cpu_count() or 1)


def describe() -> str:
    """One line for reports and benchmarks: CPU model, its relevant flags, core count."""
    present = [f for f, on in cpu_features().items() if on]
    return f"{cpu_name()} ({', '.join(present) or 'no AVX2'}; {os.cpu_count()} cores)"
