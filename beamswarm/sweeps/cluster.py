"""dask.distributed for sweeps: connecting to a cluster (or starting a local one), warming workers.

Imported only on the client path (:func:`beamswarm.sweeps.execute.run_units` with ``client=``,
the CLI's ``--workers/--scheduler/--scheduler-file``): ``import beamswarm`` never imports dask.

Numba on workers
----------------
Each worker process compiles the engine's kernels once: :func:`warm_up` registers a worker
plugin that runs a tiny unit of the sweep's model (2 agents, 2 replicates, 2 steps) on every
worker, present and future (a replacement worker is warmed when it joins), off the worker's
event loop. The kernels are compiled with numba's on-disk cache (``cache=True``): workers that
share the package's file system (every ``LocalCluster``, most clusters with a shared home)
load the first worker's compiled code instead of compiling again. Workers of a
:func:`connect` ``LocalCluster`` run one task at a time (``threads_per_worker=1``) with
``NUMBA_NUM_THREADS`` set to the engine's ``threads`` (1 by default), so W workers use W
cores; start external workers the same way (``NUMBA_NUM_THREADS=1 dask worker ...
--nthreads 1``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from distributed.diagnostics.plugin import WorkerPlugin

from .core import SweepError, SweepPlan, compute_unit, model_fingerprint

#: Seconds to wait for a scheduler (and for a local cluster's workers) before giving up.
CONNECT_TIMEOUT = 20.0


class NumbaWarmup(WorkerPlugin):
    """Run a tiny unit of ``model`` on each worker as it starts, so numba compiles before the first task."""

    idempotent = True

    def __init__(self, model, policy: str, threads: int = 1):
        self.model, self.policy, self.threads = model, policy, threads

    async def setup(self, worker):
        await asyncio.to_thread(self.warm)

    def warm(self):
        plan = SweepPlan.make(agents=[2], replicates=2, steps=2, rng=0, policy=self.policy, batch_size=2)
        compute_unit(self.model, self.policy, plan, 2, 0, self.threads)


def warm_up(client, model, policy: str, *, threads: int = 1) -> None:
    """Compile the engine for ``model`` and solve its ``policy`` (a name) on every worker of
    ``client``, now and as workers join."""
    name = f"beamswarm-warmup-{model_fingerprint(model)[:12]}-{policy}-t{threads}"
    client.register_plugin(NumbaWarmup(model, policy, threads), name=name)


#: Largest scheduler file read (dask writes a few hundred bytes of JSON).
MAX_SCHEDULER_FILE_BYTES = 1 << 20


def read_scheduler_file(path) -> dict:
    """The JSON object a dask scheduler wrote with ``--scheduler-file``, checked: a regular file of at
    most :data:`MAX_SCHEDULER_FILE_BYTES`, UTF-8 JSON, an object whose ``address`` is a string."""
    import json

    from .._files import MISSING, NOT_REGULAR, TOO_LARGE, FileProblem, read_small_file

    flag = f"--scheduler-file {path}"
    try:
        raw = read_small_file(path, MAX_SCHEDULER_FILE_BYTES)
    except FileProblem as exc:
        if exc.kind == MISSING:
            raise SweepError(f"{flag}: no such file (the scheduler writes it with --scheduler-file)") from None
        if exc.kind == NOT_REGULAR:
            raise SweepError(f"{flag}: not a regular file ({exc.detail}); give the JSON file the scheduler wrote"
                             ) from None
        if exc.kind == TOO_LARGE:
            raise SweepError(f"{flag}: larger than {MAX_SCHEDULER_FILE_BYTES} bytes; a scheduler file is a few "
                             f"hundred bytes of JSON") from None
        raise SweepError(f"{flag}: cannot read it ({exc.detail})") from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        why = "it is empty" if not raw.strip() else f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        raise SweepError(f"{flag}: not the JSON a dask scheduler writes ({why})") from None
    if not isinstance(data, dict) or not isinstance(data.get("address"), str) or not data["address"].strip():
        got = type(data).__name__ if not isinstance(data, dict) else f"address {data.get('address')!r}"
        raise SweepError(f"{flag}: expected a JSON object with the scheduler's \"address\" (a string such as "
                         f"\"tcp://127.0.0.1:8786\"), got {got}")
    return data


def check_workers(workers) -> int:
    """A local cluster's worker count: a positive integer, at most the CPUs of this machine (more
    single-threaded processes than cores only compete for them; use ``scheduler`` for a cluster)."""
    import os

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise SweepError(f"workers = {workers!r}: expected a positive integer", field="workers")
    cores = os.cpu_count() or 1
    if workers > cores:
        raise SweepError(f"workers = {workers}: more worker processes than the {cores} CPUs here; give at most "
                         f"{cores}, or run the workers elsewhere and pass --scheduler", field="workers")
    return workers


@contextlib.contextmanager
def connect(*, workers: int | None = None, scheduler: str | None = None, scheduler_file=None,
            threads: int = 1, timeout: float = CONNECT_TIMEOUT):
    """A ``distributed.Client``: on a new ``LocalCluster`` of ``workers`` processes, or connected to
    a running scheduler (``scheduler="tcp://host:port"`` or its ``scheduler_file``).

    The local cluster has single-threaded worker processes (``processes=True,
    threads_per_worker=1``), no dashboard, and ``NUMBA_NUM_THREADS=threads`` on each worker.
    A scheduler that cannot be reached within ``timeout`` seconds is a one-line
    :class:`~beamswarm.sweeps.SweepError`. Closes what it opened on exit.
    """
    import dask
    from distributed import Client, LocalCluster

    given = [x for x in (workers, scheduler, scheduler_file) if x is not None]
    if len(given) != 1:
        raise SweepError("give exactly one of workers, scheduler or scheduler_file")
    timeout = float(timeout)
    config = {"distributed.comm.timeouts.connect": f"{timeout}s", "distributed.worker.daemon": False}
    with contextlib.ExitStack() as stack:
        stack.enter_context(dask.config.set(config))
        if workers is not None:
            workers = check_workers(workers)
            env = {"NUMBA_NUM_THREADS": str(int(threads)), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                   "MKL_NUM_THREADS": "1"}
            cluster = stack.enter_context(LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.ERROR, env=env))
            client = stack.enter_context(Client(cluster, timeout=timeout))
        else:
            where = f"the dask scheduler at {scheduler}" if scheduler is not None else \
                f"the dask scheduler of {scheduler_file}"
            if scheduler_file is not None:
                read_scheduler_file(scheduler_file)
            try:
                client = Client(scheduler, scheduler_file=None if scheduler_file is None else str(scheduler_file),
                                timeout=timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                text = " ".join(str(exc).split())
                raise SweepError(f"cannot reach {where} within {timeout:g} s ({type(exc).__name__}: {text})") \
                    from None
            stack.enter_context(client)
        yield client


__all__ = ["connect", "warm_up", "NumbaWarmup", "CONNECT_TIMEOUT", "read_scheduler_file", "check_workers"]
