"""Refuse allocations that cannot fit, before making them, with the estimate in the message."""

from __future__ import annotations

import os

__all__ = ["available_memory", "check_fits", "format_bytes", "AllocationRefused"]


class AllocationRefused(MemoryError):
    """An allocation refused before it was made: the message has the estimate and the fix."""


def available_memory() -> int:
    """Bytes of memory this machine can still give (MemAvailable of /proc/meminfo, else the
    physical memory)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 2 ** 62  # unknown: nothing is refused


def format_bytes(n: float) -> str:
    """``n`` bytes as a short figure (kB, MB, GB, TB)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000.0 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"


def check_fits(what: str, nbytes: float, fix: str) -> None:
    """AllocationRefused (a MemoryError) unless ``nbytes`` (the estimate for ``what``) fits in the
    available memory; the message gives the estimate, what is available and ``fix``."""
    free = available_memory()
    if nbytes > free:
        raise AllocationRefused(f"{what} needs about {format_bytes(nbytes)} of memory, more than the "
                          f"{format_bytes(free)} available: {fix}")
