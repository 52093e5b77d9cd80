"""What this machine can hold: the one place budgets are measured (memory, disk).

Every layer checks an estimated size against these before it allocates or writes
(docs/running.md, "Estimates before work"); ``analysis`` is the bottom layer, so the
engine, the runners and the readers all use this module.

* memory: ``MemAvailable`` of ``/proc/meminfo`` (memory the kernel can give without
  swapping), capped by a cgroup v2/v1 limit when the process runs under one; without
  ``/proc`` (not Linux), ``os.sysconf`` physical pages. ``TAPSUITE_MEMORY_LIMIT`` (bytes,
  e.g. ``2e9``) overrides the measurement (tests, shared machines).
* disk: ``shutil.disk_usage`` of the nearest existing folder.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

__all__ = ["ResourceError", "available_memory", "free_disk", "format_bytes", "check_memory", "cpu_model"]


class ResourceError(ValueError):
    """An estimate exceeds what the machine has; the message carries the estimate."""


def format_bytes(n: float) -> str:
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} EiB"  # pragma: no cover


def _cgroup_limit() -> float | None:
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 1 << 60:
            try:  # what the cgroup still has room for
                used_path = Path(path).with_name("memory.current" if path.endswith("max")
                                                 else "memory.usage_in_bytes")
                used = int(used_path.read_text().strip())
            except (OSError, ValueError):
                used = 0
            return max(0.0, float(int(text) - used))
    return None


def available_memory() -> float:
    """Bytes this process can still allocate without swapping (see the module doc)."""
    env = os.environ.get("TAPSUITE_MEMORY_LIMIT")
    if env:
        try:
            return float(env)
        except ValueError:
            raise ResourceError(f"TAPSUITE_MEMORY_LIMIT must be a number of bytes, got {env!r}") from None
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = float(line.split()[1]) * 1024.0
                break
    except OSError:
        pass
    if avail is None:
        try:
            avail = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
        except (ValueError, OSError, AttributeError):  # pragma: no cover
            avail = float("inf")
    cg = _cgroup_limit()
    return min(avail, cg) if cg is not None else avail


def free_disk(path, *, field: str = "free") -> float:
    """Free (or, with ``field="total"``, all) bytes of the file system that would hold
    ``path`` (its nearest existing folder)."""
    p = Path(path).absolute()
    for q in (p, *p.parents):
        if q.exists():
            try:
                return float(getattr(shutil.disk_usage(q if q.is_dir() else q.parent), field))
            except OSError:
                return float("inf")
    return float("inf")  # pragma: no cover


def check_memory(estimate: float, what: str, remedy: str) -> None:
    """Raise :class:`ResourceError` when ``estimate`` bytes exceed the available memory."""
    have = available_memory()
    if not estimate <= have:
        raise ResourceError(f"{what} needs about {format_bytes(estimate)} of memory; this machine has "
                            f"{format_bytes(have)} available; {remedy}")


def cpu_model() -> str | None:
    """The CPU's model name (Linux: /proc/cpuinfo), None where it cannot be read. CPU seconds
    measured on different models are not comparable (the shared development machine's host
    has changed between days); benchmarks and study logs record it beside their timings."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None
