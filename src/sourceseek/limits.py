"""Budgets checked **before** work starts, so that a typo never turns into an hour of CPU or an
out-of-memory kill. Each check raises :class:`sourceseek.errors.LimitError` naming the field, the
number asked for and the limit.

The budgets are module constants (documented defaults, not hidden): change them for a bigger
machine, e.g. ``sourceseek.limits.MAX_STEPS = 10**9``.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

from .errors import LimitError

__all__ = ["MAX_IMAGE_PIXELS", "MAX_STEPS", "MAX_OCCLUSION_BUBBLES", "MEMORY_FRACTION", "available_memory_bytes",
           "check_memory", "check_disk", "check_steps", "check_threads", "check_image_pixels", "human_bytes"]

MAX_IMAGE_PIXELS = 50_000_000
"""Largest decoded image (width x height) accepted as a background: 50 Mpx, about 150 MB as RGB.
The decoded size counts, not the file size (a 389 KB PNG can decode to 400 Mpx)."""

MAX_STEPS = 20_000_000
"""Largest number of fixed integration steps, t_final / dt (the paper's 60 s at 1e-3 s is 60 000)."""

MAX_OCCLUSION_BUBBLES = 1000
"""Most occlusion bubbles per frame (each is drawn per frame; the paper uses 3)."""

MEMORY_FRACTION = 0.5
"""Share of the currently available memory a single planned allocation may take."""


def human_bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if abs(n) < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    return f"{n:.1f} TB"


def available_memory_bytes() -> int:
    """Memory available to new allocations now (MemAvailable on Linux; physical memory elsewhere)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8 * 1024**3


def check_memory(field: str, nbytes: float, what: str, fix: str) -> None:
    """Refuse a planned allocation of ``nbytes`` larger than MEMORY_FRACTION of the available memory."""
    budget = MEMORY_FRACTION * available_memory_bytes()
    if not math.isfinite(nbytes) or nbytes > budget:
        raise LimitError(field, f"{what} needs about {human_bytes(nbytes)} of memory, more than the "
                         f"{human_bytes(budget)} budget ({MEMORY_FRACTION:.0%} of the memory available now)", fix)


def check_disk(field: str, folder: str | Path, nbytes: float, what: str, fix: str) -> None:
    """Refuse to start writing about ``nbytes`` into ``folder`` when the disk has less free space."""
    p = Path(folder)
    while not p.exists() and p != p.parent:
        p = p.parent
    free = shutil.disk_usage(p).free
    if nbytes > free:
        raise LimitError(field, f"{what} needs about {human_bytes(nbytes)} of disk, but only {human_bytes(free)} "
                         f"is free under {p}", fix)


def check_steps(t_final: float, dt: float, *, field: str = "sim.dt", states: int = 16) -> int:
    """The number of integration steps t_final / dt, refused above MAX_STEPS or the memory budget
    (the solution stores about ``states`` float64 per step)."""
    steps = t_final / dt
    if not math.isfinite(steps) or steps > MAX_STEPS:
        raise LimitError(field, f"t_final / dt = {t_final:g} / {dt:g} = {steps:.3g} integration steps, more than "
                         f"the limit of {MAX_STEPS:,} (sourceseek.limits.MAX_STEPS)",
                         "use a larger dt (1e-3 s works for the paper's gains) or a shorter t_final")
    check_memory(field, steps * states * 8, f"the solution of {steps:,.0f} steps",
                 "use a larger dt or a shorter t_final")
    return int(math.ceil(steps))


def check_threads(field: str, threads: int) -> int:
    """A thread count: a positive integer, at most the number of CPU cores (more only slows down)."""
    if isinstance(threads, bool) or int(threads) != threads or threads < 1:
        raise LimitError(field, f"must be a positive integer, got {threads!r}", "use 1 or the number of cores")
    cores = os.cpu_count() or 1
    if threads > cores:
        raise LimitError(field, f"{threads} threads on a machine with {cores} CPU cores oversubscribes it "
                         "(each thread then waits for a core; a 2 s run took over 120 s with 1000)",
                         f"use at most {cores}")
    return int(threads)


def check_image_pixels(field: str, width: int, height: int, what: str) -> None:
    """Refuse a decoded image larger than MAX_IMAGE_PIXELS (before it is decoded)."""
    px = int(width) * int(height)
    if px > MAX_IMAGE_PIXELS:
        raise LimitError(field, f"{what} is {width} x {height} = {px / 1e6:.0f} Mpx when decoded, more than "
                         f"the limit of {MAX_IMAGE_PIXELS / 1e6:.0f} Mpx (sourceseek.limits.MAX_IMAGE_PIXELS)",
                         "downscale the image (the camera renders the map at 100 x 60 px times the scale)")
