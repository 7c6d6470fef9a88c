"""Memory and time estimates before allocating: a run that cannot fit is refused in one line.

Every entry point that allocates in proportion to a user's sizes (agents, replicates, steps)
estimates its largest arrays first and compares them with the memory the machine has free
(``MemAvailable`` of ``/proc/meminfo``, else the physical memory). The error names the setting
whose arrays dominate, the estimate and what is available; the CLI names the flag.

Where a size makes the work itself explode (the exact theory on a large irregular graph: one
eigendecomposition O(N^3) and O(N^2) mode pairs), :func:`check_time` refuses an estimate beyond
:data:`MAX_SECONDS`, from a stated rate per unit of work (:data:`RATES`, measured on the
development machine, a 2-core AMD EPYC, and rounded down so that the estimate errs long).

Where each rule lives (each calls :func:`check` or :func:`check_time`):

* the Monte Carlo engine, ``beamswarm.engine.check_size``; the sweep's units and the batches it
  holds, ``beamswarm.sweeps.core.check_plan_size`` (a study checks every point's sweep before
  it starts, and has at most ``beamswarm.sweeps.study.MAX_POINTS`` points);
* the link report, ``beamswarm.link.check_link_size``;
* graphs: :func:`beamswarm.network.check_graph_size` (edges of a family before drawing it; an
  edge file's size, ``beamswarm.network.MAX_EDGE_FILE_BYTES``), and the exact theory on a graph,
  ``beamswarm.exact.graph.check_graph_theory`` (the dense method beyond ``DENSE_LIMIT`` is refused);
* schedules: ``beamswarm.model.timevar.MAX_BREAKPOINTS``;
* local dask workers: at most the CPUs (``beamswarm.sweeps.cluster.check_workers``).
"""

from __future__ import annotations

import os

from .errors import SizeError

#: Share of the available memory a single computation may plan to use.
SHARE = 0.8
#: Most values a result keeps in one family of per-replicate arrays (the save-grid mean paths of a
#: run, a sweep batch's paths, per-replicate per-agent costs on a graph): 32 MiB of float64. Past it
#: the engine keeps averages only, and a sweep splits its replicates into batches that fit.
PATH_VALUES = 2 ** 22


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


#: Longest computation a single step of a command may plan (seconds) before it is refused.
MAX_SECONDS = 600.0
#: Seconds per unit of work: ``eigh`` per N^3 (LAPACK, dense symmetric with vectors); ``pair_step`` per
#: mode pair and Euler step of the graph theory at n = 2 (numpy on stacks of n x n matrices; x n^3/8).
RATES = {"eigh": 1e-9, "pair_step": 1e-6}


def _human_time(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("hours", 3600.0), ("minutes", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


def check_time(what: str, seconds: float, field: str, value) -> None:
    """Refuse a computation estimated to take more than :data:`MAX_SECONDS` (``field = value`` names the
    setting that makes it so)."""
    if seconds <= MAX_SECONDS:
        return
    raise SizeError(f"{field} = {value}: {what} would take about {_human_time(seconds)} (estimate), more than the "
                    f"{_human_time(MAX_SECONDS)} a step may plan; reduce it", field=field)


__all__ = ["available_bytes", "check", "check_time", "SHARE", "MAX_SECONDS", "RATES"]
