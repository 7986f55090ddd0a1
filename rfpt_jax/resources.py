"""What the machine can hold: available memory and free disk, read before work starts.

Commands compare their estimates with these numbers and refuse, with one line naming both
sizes, work that cannot fit (``rfpt run``'s trajectories, a sweep's ``--chunk``), instead of
growing until the kernel kills them or XLA fails half-way.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path


def _cgroup_room() -> int | None:
    """Memory left under this process's cgroup (v2) limit, if there is one."""
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit == "max":
            return None
        used = int(Path("/sys/fs/cgroup/memory.current").read_text().strip())
        return max(int(limit) - used, 0)
    except (OSError, ValueError):
        return None


def available_memory() -> int | None:
    """Bytes of memory a new allocation can get without swapping (``MemAvailable``, bounded by
    a cgroup limit), or ``None`` where the system does not say."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    room = _cgroup_room()
    if room is not None:
        avail = room if avail is None else min(avail, room)
    return avail


def free_disk(path: str | os.PathLike) -> int:
    """Free bytes on the file system that ``path`` (or its nearest existing ancestor) is on."""
    here = Path(path).absolute()
    while not here.exists():
        here = here.parent
    return shutil.disk_usage(here).free


def human_bytes(n: float) -> str:
    """``1536`` -> ``'1.5 KiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024:
            return f"{int(n)} B" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"
