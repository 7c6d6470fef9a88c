"""The engine's first-call compile: say it before it happens, time it apart from the run, and
compile ahead (:func:`beamswarm.engine.warmup.warmup`).

numba compiles a kernel on its first call in a process unless its on-disk cache holds machine
code for the same sources (:mod:`beamswarm.engine._jit`). What a run compiles depends only on
its *kernel types*: which driver (whole replicates, or one replicate split over agent chunks),
the complete graph or an interaction network, and the case of the bulk pass
(:func:`beamswarm.engine._kernels.bulk.pass_spec`). :func:`first_call` runs, once per process
and kind, a throwaway run of a few agents and steps of the same kind (the same types, so the
same compiled code), timed: that time is the run's ``compile_time``, never counted in its
``wall_time`` or rate. A marker file beside the kernel cache records kinds compiled on this
machine with these sources (cleared with the cache), so that a kind never compiled here prints
one line on stderr first.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from numba.core import event

from . import _kernels as kn
from ._jit import source_stamp
from ._rng import CHUNK

#: Seconds the first compile of one kind takes when this machine has compiled none yet (the
#: paper model's whole-replicate kind, empty cache: 33 s, 29 s of CPU, on an AMD EPYC, 2 cores,
#: load 2-2.8).
DEFAULT_ESTIMATE_S = 30.0

_done: dict[str, float] = {}
#: True while a throwaway run is running (it compiles, it does not warm up itself)
inside = False


def kind_key(plan, network: bool, chunked: bool, serial: bool = False) -> str:
    """What a run compiles: driver (``serial``: the chunked driver in one thread), graph and pass case."""
    spec = plan.pass_spec.ndim if not network else kn_graph_spec(plan).ndim
    driver = "block" if not chunked else "chunked-serial" if serial and not network else "chunked"
    return f"{'graph' if network else 'complete'}-{driver}-{spec}"


def kn_graph_spec(plan):
    from ._kernels import graph as kg

    return kg.graph_spec(plan.no, plan.qo, plan.n, plan.m)


def _marker() -> Path | None:
    try:
        folder = Path(kn.run_block._cache._cache_path)
    except AttributeError:
        return None
    return folder / f"beamswarm-compiled-{source_stamp()[:16]}.json"


def _read(path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


class _CompileCounter(event.Listener):
    """Counts numba compiles (to tell a compile from a load of the cache)."""

    def __init__(self):
        self.count = 0

    def on_start(self, ev):
        self.count += 1

    def on_end(self, ev):
        pass


def first_call(key: str, run) -> float:
    """Run ``run()`` (a tiny run of kind ``key``) once per process and return its seconds (0 if
    done before); print one line on stderr first when this machine never compiled ``key``."""
    if key in _done:
        return 0.0
    path = _marker()
    seen = _read(path) if path is not None else {}
    if key not in seen:
        estimate = max((s for s in seen.values() if s > 0), default=DEFAULT_ESTIMATE_S)
        print(f"compiling the engine for this machine, once: about {estimate:.0f} s", file=sys.stderr, flush=True)
    global inside
    counter = _CompileCounter()
    t0 = time.perf_counter()
    inside = True
    try:
        with event.install_listener("numba:compile", counter):
            run()
    finally:
        inside = False
    seconds = time.perf_counter() - t0
    _done[key] = seconds
    if path is not None and key not in seen:
        seen = _read(path)
        seen[key] = round(seconds, 1) if counter.count else 0.0  # 0: loaded from the cache, no estimate
        try:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(seen))
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only cache: the notice is printed again next time
    return seconds


def tiny_sizes(chunked: bool, network: bool = False) -> dict:
    """Agents, replicates and steps of the throwaway run of a kind (two chunks when chunked)."""
    return {"n_agents": CHUNK + 2 if chunked else (4 if network else 2), "replicates": 1, "steps": 2}


def tiny_network():
    """The graph of a throwaway run on an interaction network (any graph compiles the same code)."""
    from ..network import NetworkSpec

    return NetworkSpec(kind="ring", degree=2)
