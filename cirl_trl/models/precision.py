"""The number formats a network can run in: scored (MP's net) or trained (imitation)."""

from __future__ import annotations

import torch

# bfloat16 pays on a CPU with bfloat16 instructions (AVX512-BF16, AMX; elsewhere it is
# emulated, and slower): MP's net 1.6x faster there, under 1 % of its pixels changed (E67),
# about 10x slower on an AVX2-only CPU (E77)
PRECISIONS: dict[str, torch.dtype] = {"float32": torch.float32, "bfloat16": torch.bfloat16}


def cpu_has_bfloat16() -> bool:
    """Whether this CPU computes in bfloat16 natively (AVX512-BF16 or AMX)."""
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def native_precisions() -> tuple[str, ...]:
    """The keys of ``PRECISIONS`` this CPU computes in natively: float32, and bfloat16 where
    it has the instructions."""
    return tuple(p for p in PRECISIONS if p != "bfloat16" or cpu_has_bfloat16())


def resolve_precision(precision: str) -> str:
    """``precision`` as a key of ``PRECISIONS``: ``auto`` is bfloat16 on a CPU that computes in
    it natively, float32 elsewhere (where bfloat16 is emulated and slower)."""
    if precision == "auto":
        return "bfloat16" if cpu_has_bfloat16() else "float32"
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r}: must be one of auto, {', '.join(PRECISIONS)}")
    return precision


def precision_autocast(device: torch.device | str, precision: str) -> torch.autocast:
    """The autocast context a network runs in at ``precision`` (a key of ``PRECISIONS``)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r}: must be one of {', '.join(PRECISIONS)}")
    return torch.autocast(torch.device(device).type, dtype=PRECISIONS[precision],
                          enabled=precision != "float32")
