"""Running a sweep's units of work: in this process, on any executor, or on a dask cluster.

A unit ``(N, b)`` of a sweep is a pure function of (model, policy, plan, N, b)
(:func:`beamswarm.sweeps.core.compute_unit`); it returns its batch's arrays and nothing else. So
where it runs does not change its numbers, and the caller combines the arrays by key, never by
completion order: the table is bitwise identical for any number of workers and any order of
completion. Three ways to run them, one generator (:func:`run_units`):

* in this process (``executor=None, client=None``), in plan order;
* on any :class:`concurrent.futures.Executor` (``executor=``): a
  :class:`~concurrent.futures.ProcessPoolExecutor`, ``distributed.Client.get_executor()``,
  ``mpi4py.futures.MPIPoolExecutor``; a failed unit is submitted again up to ``retries`` times;
* on a ``distributed.Client`` (``client=``): each unit is a task with a stable key
  (:func:`~beamswarm.sweeps.core.unit_key`), ``retries`` passed to the scheduler, results
  collected with ``distributed.as_completed``; the workers are warmed first (numba compiled
  once per worker process, :mod:`beamswarm.sweeps.cluster`). A worker lost mid-run costs only
  its running tasks, which the scheduler runs again on another worker.

A unit that still fails (a model that blows up, retries exhausted, a task whose workers all
died) ends the run with one :class:`~beamswarm.sweeps.core.SweepError` naming the unit; the units
not yet finished are cancelled. dask is imported only on the client path.
"""

from __future__ import annotations

import concurrent.futures as cf

from ..defaults import SAMPLER
from ..policy import NASH_POLICIES, default_policy, resolve_policy
from .core import (ExactColumns, SweepError, SweepPlan, assemble, check_plan_size, compute_unit, model_fingerprint,
                   unit_key)


def run_units(model, policy, plan: SweepPlan, units, *, executor=None, client=None, retries: int = 0,
              threads: int | None = None, _delay=None):
    """Run ``units`` (pairs ``(N, b)`` of ``plan``) and yield ``(N, b, arrays)`` as each finishes.

    Parameters
    ----------
    model : LQModel
    policy : AffinePolicy or str
        ``resolve_policy(model, plan.policy)``, used here; workers resolve ``plan.policy`` themselves
        (once per process, :func:`~beamswarm.sweeps.core.worker_policy`); a Nash policy's name, resolved
        at each unit's N.
    plan : SweepPlan
    units : list of (int, int)
    executor : concurrent.futures.Executor, optional
    client : distributed.Client, optional
        At most one of ``executor`` and ``client``; neither runs the units here, in order.
    retries : int
        Further attempts of a failed unit on an executor or a cluster (client: the scheduler's
        ``retries``); in this process a failure is final.
    threads : int, optional
        Engine threads per unit (numbers do not depend on it); default every CPU for the units run
        here one after the other, 1 per unit on an executor or a cluster (units side by side).

    Yields
    ------
    (N, b, dict)
        In completion order: combine by key.
    """
    units = [(int(N), int(b)) for N, b in units]
    retries = int(retries)
    if retries < 0:
        raise SweepError(f"retries: expected a non-negative integer, got {retries}")
    if executor is not None and client is not None:
        raise SweepError("give an executor or a dask client, not both")
    if threads is None and (executor is not None or client is not None):
        threads = 1
    # elsewhere, the policy travels by name and is solved once per worker process
    if client is not None:
        yield from _on_client(client, model, plan.policy, plan, units, retries, threads, _delay)
    elif executor is not None:
        yield from _on_executor(executor, model, plan.policy, plan, units, retries, threads, _delay)
    else:
        # here a failure is deterministic: no retries
        for N, b in units:
            try:
                data = compute_unit(model, policy, plan, N, b, threads, _delay)
            except Exception as exc:
                raise unit_failed(N, b, 1, exc) from exc
            yield N, b, data


def unit_failed(N: int, b: int, attempts: int, exc: BaseException) -> SweepError:
    """One line naming the unit and why it failed (the cause's own text, on one line)."""
    text = " ".join(str(exc).split())
    if len(text) > 300:
        text = text[:297] + "..."
    tries = f" after {attempts} attempts" if attempts > 1 else ""
    return SweepError(f"unit N={N} batch {b} failed{tries}: {type(exc).__name__}: {text}")


def _on_executor(executor, model, policy, plan, units, retries, threads, delay):
    tries = {u: 0 for u in units}
    pending = {}

    def submit(u):
        tries[u] += 1
        pending[executor.submit(compute_unit, model, policy, plan, u[0], u[1], threads, delay)] = u

    try:
        for u in sorted(units, key=lambda u: -_work(plan, *u)):   # longest first: the last ones are short
            submit(u)
        while pending:
            done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
            for fut in done:
                u = pending.pop(fut)
                exc = fut.exception()
                if exc is None:
                    yield u[0], u[1], fut.result()
                elif tries[u] <= retries:
                    submit(u)
                else:
                    raise unit_failed(u[0], u[1], tries[u], exc) from exc
    finally:
        for fut in pending:
            fut.cancel()


def _on_client(client, model, policy, plan, units, retries, threads, delay):
    from distributed import as_completed

    from .cluster import warm_up

    warm_up(client, model, policy, threads=threads)
    fingerprint = model_fingerprint(model)
    futures = {}
    for N, b in units:
        key = unit_key(fingerprint, plan, N, b) + ("" if delay is None else f"-delay{delay.seed}")
        fut = client.submit(compute_unit, model, policy, plan, N, b, threads, delay, key=key, retries=retries,
                            pure=False, priority=_work(plan, N, b))   # longest first: a short tail

        futures[fut.key] = (fut, (N, b))
    try:
        pending = as_completed([f for f, _ in futures.values()])
        for fut in pending:
            N, b = futures[fut.key][1]
            if fut.status == "lost":
                # it finished on a worker that died before its result was fetched: the scheduler
                # computes it again (this client still holds it); wait for it again
                pending.add(fut)
                continue
            if fut.status != "finished":
                exc = fut.exception()
                raise unit_failed(N, b, retries + 1, exc) from exc
            data = fut.result()
            del futures[fut.key]
            fut.release()
            yield N, b, data
    finally:
        if futures:
            client.cancel([f for f, _ in futures.values()])


def _work(plan, N, b) -> int:
    """A unit's cost in agent-replicate-steps (which units to start first; no effect on numbers)."""
    return N * plan.batch_replicates(b) * plan.steps


def sweep(model, policy=None, *, n_agents, replicates, steps=None, rng=0, batch_size=None, threads=None,
          progress=None, executor=None, client=None, retries=0, network=None, sampler=SAMPLER, _delay=None):
    """Run an N-sweep and return its :class:`~beamswarm.sweeps.SweepResult` (nothing is written; see
    :func:`beamswarm.sweeps.run_sweep`).

    Parameters
    ----------
    model : LQModel
    policy : str, optional
        A mean field policy name (:data:`beamswarm.policy.POLICIES`) or a Nash policy's
        (:data:`beamswarm.policy.NASH_POLICIES`: the N-player equilibrium at each N); default
        :func:`beamswarm.policy.default_policy`, the limit equilibrium (``mfg-feedback`` under
        common noise, else ``mfg``).
    n_agents : iterable of int or str
        Agent counts, e.g. ``[2, 5, 10]`` or ``"2,5,10"``.
    replicates : int
        Replicates per N (``>= 2``).
    steps : int, optional
        Euler steps (default :data:`beamswarm.defaults.SIMULATION_STEPS`).
    rng : int or numpy.random.SeedSequence
        Base seed (default 0; :func:`beamswarm.seeding.resolve_seed`, a Generator is refused: the
        seeds are keyed per point and batch); batch ``b`` of ``N`` runs with
        :func:`~beamswarm.sweeps.point_seed` ``(seed, N, b)``. Kept as the plan's ``seed``.
    batch_size : int, optional
        Replicates per unit of work (default :func:`~beamswarm.sweeps.core.default_batch_size`: all
        of them when their mean paths fit the memory budget, else the fewest equal batches that fit).
    threads : int
        Engine threads per unit (results do not depend on it).
    progress : bool, optional
        Progress bar over batches; default: only when stderr is a terminal.
    executor : concurrent.futures.Executor, optional
        Run the units on it (a process pool, ``Client.get_executor()``, ``mpi4py.futures``).
    client : distributed.Client, optional
        Run the units as tasks of a dask cluster (:func:`beamswarm.sweeps.cluster.connect`).
    retries : int
        Further attempts of a failed unit.
    network : NetworkSpec, Network or adjacency, optional
        The interaction graph (a family is drawn at each N; an edge list's N is the file's). There
        are no mean field twins on a graph: the units run without coupling, the gap column is each
        replicate's cost minus the exact limit cost at the same dt (``gap_method``
        ``"cost-minus-exact-limit"``), the exact columns are the graph's exact theory
        (:func:`beamswarm.exact.graph_exact_cost`) and the chaos column is NaN.
    sampler : str
        The engine's normal sampler (:data:`beamswarm.defaults.SAMPLERS`; part of the settings).

    The table is bitwise identical for every choice of ``executor``/``client``, worker count and
    completion order.
    """
    from ..defaults import simulation_steps

    plan = SweepPlan.make(agents=n_agents, replicates=replicates, steps=simulation_steps(steps), rng=rng,
                          policy=default_policy(model) if policy is None else policy, batch_size=batch_size,
                          n_states=model.n, network=network, sampler=sampler)
    check_plan_size(model, plan)
    # a Nash policy is the equilibrium at each N: it travels by name and is solved per N
    pol = plan.policy if plan.policy in NASH_POLICIES else resolve_policy(model, plan.policy)
    exact = ExactColumns(model, pol, plan.steps, plan)
    done = {}
    with progress_bar(len(plan.units()), progress) as bar:
        for N, b, data in run_units(model, pol, plan, plan.units(), executor=executor, client=client,
                                    retries=retries, threads=threads, _delay=_delay):
            if not done and (executor is not None or client is not None):
                exact.precompute(plan.agents)    # here, while the workers run the other units
            done[(N, b)] = data
            bar.set_postfix_str(f"N={N} batch {b + 1}/{plan.batches}")
            bar.update(1)
    return assemble(model, plan, exact, lambda N: [done[(N, b)] for b in range(plan.batches)])


def progress_bar(total: int, show=None):
    """A tqdm bar over batches (units of work), shown on a terminal (or when ``show`` is True)."""
    import sys

    from tqdm.auto import tqdm

    show = sys.stderr.isatty() if show is None else bool(show)
    return tqdm(total=total, disable=not show, desc="sweep", unit="batch")


__all__ = ["run_units", "sweep", "unit_failed", "progress_bar"]
