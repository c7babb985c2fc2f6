"""What this CPU can do: its feature flags and the vector instruction set that result files name."""

from __future__ import annotations

import functools
import platform
from pathlib import Path


@functools.cache
def cpu_flags() -> frozenset[str]:
    """This CPU's feature flags as Linux names them in /proc/cpuinfo (empty where it cannot be read)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    line = next((line for line in text.splitlines() if line.startswith("flags")), "flags:")
    return frozenset(line.split(":", 1)[1].split())


def cpu_isa(flags: frozenset[str] | None = None) -> str:
    """The widest vector instruction set of this CPU (or of one with these /proc/cpuinfo `flags`), as
    result files name it: 'AMX, AVX-512 bf16', 'AVX-512 bf16', 'AVX-512', 'AVX2' or the machine name."""
    flags = cpu_flags() if flags is None else flags
    if "amx_bf16" in flags:
        return "AMX, AVX-512 bf16"
    if "avx512f" in flags:
        return "AVX-512 bf16" if "avx512_bf16" in flags else "AVX-512"
    return "AVX2" if "avx2" in flags else platform.machine()
