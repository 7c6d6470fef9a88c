"""Memory estimates before allocating: a run that cannot fit is refused in one line.

Every entry point that allocates in proportion to a user's sizes (agents, replicates, steps)
estimates its largest arrays first and compares them with the memory the machine has free
(``MemAvailable`` of ``/proc/meminfo``, else the physical memory). The error names the setting
whose arrays dominate, the estimate and what is available; the CLI names the flag.
"""

from __future__ import annotations

import os

from .errors import SizeError

#: Share of the available memory a single computation may plan to use.
SHARE = 0.8


def available_bytes() -> int:
    """Memory this process can still allocate without swapping (best estimate)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):   # pragma: no cover - not POSIX
        return 1 << 62


def _human(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"   # pragma: no cover


def check(what: str, parts: dict, values: dict) -> None:
    """Refuse when the arrays ``parts`` (``{setting: bytes}``) exceed :data:`SHARE` of the free memory.

    ``values`` gives each setting's value for the message; the largest part names the setting.
    """
    need = float(sum(parts.values()))
    have = available_bytes()
    if need <= SHARE * have:
        return
    field = max(parts, key=parts.get)
    raise SizeError(f"{field} = {values[field]}: {what} needs about {_human(need)} of memory, more than the "
                    f"{_human(SHARE * have)} it may use here ({_human(have)} free); reduce it", field=field)


__all__ = ["available_bytes", "check", "SHARE"]
