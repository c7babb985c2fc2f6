"""Device selection and precision: bf16 autocast on CUDA and on CPUs with native bf16 (AMX or
AVX-512 BF16), fp32 elsewhere (MPS, older CPUs) or when asked."""

from __future__ import annotations

import contextlib

import torch

from slam_prior.cpu import cpu_flags
from slam_prior.errors import SlamPriorError


def resolve_device(device: str | torch.device) -> torch.device:
    """A torch.device for 'cpu', 'cuda[:i]', 'mps' or a torch.device, checked to be available."""
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise SlamPriorError(f"device {device!r} is not a torch device; use 'cpu', 'cuda' or 'mps'") from exc
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SlamPriorError("device 'cuda' requested but no CUDA GPU is available; use device='cpu'")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise SlamPriorError("device 'mps' requested but Metal is not available; use device='cpu'")
    if device.type not in ("cpu", "cuda", "mps"):
        raise SlamPriorError(f"device {device} is not supported; use 'cpu', 'cuda' or 'mps'")
    return device


PRECISIONS = ("auto", "bf16", "fp32")


def cpu_has_native_bf16() -> bool:
    """True when this CPU computes bf16 matmuls natively (Linux flags amx_bf16 or avx512_bf16)."""
    flags = cpu_flags()
    return "amx_bf16" in flags or "avx512_bf16" in flags


def uses_bf16(device: torch.device, precision: str = "auto") -> bool:
    """Whether `precision` ('auto', 'bf16', 'fp32') means bf16 autocast on `device`."""
    if precision not in PRECISIONS:
        raise SlamPriorError(f"precision {precision!r} is not one of {PRECISIONS}")
    if precision == "auto":
        return device.type == "cuda" or (device.type == "cpu" and cpu_has_native_bf16())
    return precision == "bf16"


def autocast(device: torch.device, precision: str = "auto"):
    """Context manager: bf16 autocast on `device` when `uses_bf16`, else plain fp32."""
    if uses_bf16(device, precision):
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()
