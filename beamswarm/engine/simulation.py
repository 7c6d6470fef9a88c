"""Euler-Maruyama Monte Carlo of the N-agent linear-quadratic system.

Scheme
------
On the grid ``t_i = i dt``, ``dt = T / n_steps``, every agent ``k`` of every replicate follows

.. math::

    x_{i+1}^k = x_i^k + (A x_i^k + B u_i^k + \\Gamma \\bar x_i^{-k})\\,dt + D\\,\\Delta W_i^k
                + D_0\\,\\Delta W_i^0,
    \\qquad u_i^k = -K_i x_i^k - L_i \\bar x_i^{-k} - k_i,

with ``xbar^{-k} = (sum_j x^j - x^k)/(N-1)`` from the running sum, own increments
``Delta W^k`` and one common increment ``Delta W^0`` per replicate and step. The realized cost
is the left-point rule ``sum_i c(t_i) dt`` of the stage cost plus the terminal cost, summed on
the fly. Shared states (``model.shared``) are stepped once per replicate, and own noise is drawn
only for the columns of ``D`` that drive an agent's own states.

With ``coupling=True`` every agent also carries its mean field twin ``y^k``: the same noise and
initial state, with the mean field limit ``m`` in place of ``xbar^{-k}`` (in dynamics, control
and cost), where ``m_{i+1} = m_i + ((A + Gamma - B K_i - B L_i) m_i - B k_i) dt + D_0 dW_i^0``.

Parallelism and reproducibility
-------------------------------
Random streams are keyed by the global replicate index and a fixed-size agent chunk (see
:mod:`beamswarm.engine._rng`), so the numbers never depend on the thread count or on how steps
are blocked. Every sum over agents is formed per chunk, in agent order, and the chunks' sums
are combined in chunk order, whoever computed them. Two drivers share that arithmetic:

* whole replicates per thread (batches stepped in lockstep by numba ``nogil`` kernels on a
  :class:`concurrent.futures.ThreadPoolExecutor`), when ``N <= CHUNK``, when there are at least
  ``4 * threads`` replicates, or with injected noise;
* otherwise the whole step loop of a replicate compiled, with its chunks' draws fused into their
  passes: one replicate per thread, its chunks in turn
  (:func:`beamswarm.engine._kernels.drivers.run_chunked_serial`), when there are at least as many
  replicates as threads (no barrier between threads: a descheduled thread delays only its own
  replicate) or one thread; else replicate after replicate, each step's chunks shared out over
  numba's threads (:func:`beamswarm.engine._kernels.drivers.run_chunked`, ``prange``; ``threads``
  sets ``numba.set_num_threads`` for the call).

A process's first run of each kind (driver, graph, pass case) is preceded by a throwaway run of a
few agents of that kind, timed apart (``compile_times``, :mod:`beamswarm.engine._warm`).

So ``threads=1`` and ``threads=2``, and one call or several with ``replicate_offset``, give
bitwise identical per-replicate results.

Interaction networks
--------------------
With ``network`` (not complete), ``xbar^{-k} = sum_j W_kj x^j`` is every agent's own
neighbour mean, so the moments above do not apply: :mod:`beamswarm.engine._kernels.graph`
keeps every agent's state, sums each neighbour mean in its CSR row's order, and steps the
agents chunk by chunk with the same two drivers and the same random streams (``O(N x
degree)`` per step, the same reproducibility). The normals come from the ``nogil`` numba ziggurat
:func:`beamswarm.engine._normal.fill_standard_normal`, so the drawing runs in parallel too.
"""

from __future__ import annotations

import functools
import numbers
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .. import budget
from ..defaults import SAMPLER, SIMULATION_STEPS, THREADS, default_save_every
from ..errors import SimulationError
from ..policy import resolve_policy
from . import _warm
from ._plan import _Plan
from ..seeding import resolve_seed
from ._rng import check_sampler
from ..model.timevar import is_time_varying
from ._graph_runner import GraphRunner, agent_cost_summary
from ._runner import _check_status, _InjectedStreams, _RandomStreams, _run_chunked, _run_replicates, _Store
from .result import SimulationResult, grid_sums

#: Steps when neither the caller nor a scenario gives any (:data:`beamswarm.defaults.SIMULATION_STEPS`).
DEFAULT_STEPS = SIMULATION_STEPS
#: Most values of per-replicate save-grid arrays kept in a result (:data:`beamswarm.budget.PATH_VALUES`).
_PATH_LIMIT = budget.PATH_VALUES


@dataclass(frozen=True)
class SimulationNoise:
    """Given noise for :func:`simulate` (no random numbers are drawn then).

    Parameters
    ----------
    dW : array_like (R, n_steps, N, q)
        Brownian increments of each agent's own noise (variance ``dt`` each, not standardized).
    dW0 : array_like (R, n_steps, q0), optional
        Common Brownian increments; required when the model has common noise.
    x_init : array_like (R, N, n), optional
        Initial states; default ``x0`` for every agent. Shared components must equal ``x0``.
    """

    dW: np.ndarray
    dW0: np.ndarray | None = None
    x_init: np.ndarray | None = None


# --------------------------------------------------------------------------- validation
def _count(name: str, value, minimum: int) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or int(value) < minimum:
        raise SimulationError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_noise(noise, model, R, n_steps, N):
    """Validate injected noise; returns a :class:`SimulationNoise` of float arrays."""
    get = noise.get if isinstance(noise, dict) else (lambda key, default=None: getattr(noise, key, default))
    unknown = set(noise) - {"dW", "dW0", "x_init"} if isinstance(noise, dict) else set()
    if unknown:
        raise SimulationError(f"noise: unknown keys {sorted(unknown)} (expected dW, dW0, x_init)")

    def arr(name, shape, required):
        value = get(name)
        if value is None:
            if required:
                raise SimulationError(f"noise: field '{name}' is required, expected shape {shape}")
            return None
        a = np.asarray(value, dtype=float)
        if a.shape != shape:
            raise SimulationError(f"noise: field '{name}': expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise SimulationError(f"noise: field '{name}' has non-finite entries")
        return a

    dW = arr("dW", (R, n_steps, N, model.q), True)
    dW0 = arr("dW0", (R, n_steps, model.q0), model.has_common_noise)
    x_init = arr("x_init", (R, N, model.n), False)
    if x_init is None:
        x_init = np.broadcast_to(model.x0, (R, N, model.n))
    shr = np.flatnonzero(np.array(model.shared, dtype=bool))
    if shr.size and not np.array_equal(x_init[..., shr], np.broadcast_to(model.x0[shr], (R, N, shr.size))):
        raise SimulationError("noise: field 'x_init': shared states must start at x0 for every agent")
    return SimulationNoise(dW=dW, dW0=dW0, x_init=x_init)


# --------------------------------------------------------------------------- public entry point
def _undefined(values):
    return None if values is None else np.full_like(values, np.nan)


def resolve_threads(threads):
    """``threads``, or every CPU of the process when it is None (:data:`beamswarm.defaults.THREADS`)."""
    return (os.cpu_count() or 1) if threads is None else threads


def check_size(model, *, n_agents, replicates, steps, coupling=False, threads=THREADS, save_every=None,
               injected=False) -> None:
    """Refuse a run whose arrays would not fit in memory (:class:`~beamswarm.errors.SizeError`).

    The largest arrays: per step the gains and bulk maps (``steps``); per agent the states of a
    batch of replicates and their twins (``n_agents``); per replicate the costs, means and the
    kept save-grid paths (``replicates``); given noise is the caller's own.
    """
    n_agents = _count("n_agents", n_agents, 2)
    replicates = _count("replicates", replicates, 1)
    steps = _count("steps", steps, 1)
    n, m = model.n, model.m
    no = n - int(sum(bool(s) for s in model.shared))
    every = default_save_every(steps) if save_every is None else save_every
    saves = steps // every + 2
    per_step = 8 * (2 * m * (2 * n + 1) + 2 * no * no + 2 * no * no)
    agents_batch = (8 * no * (2 if coupling else 1) * max(1, resolve_threads(threads))
                    * max(1, min(replicates, -(-4096 // n_agents))))
    per_replicate = 8 * (16 + 3 * n) + min(8 * saves * (2 * n + 3), 8 * budget.PATH_VALUES // max(1, replicates))
    budget.check("the Monte Carlo run", {"steps": steps * per_step, "n_agents": n_agents * agents_batch,
                                          "replicates": replicates * per_replicate},
                 {"steps": steps, "n_agents": n_agents, "replicates": replicates})


def simulate(model, policy, *, n_agents, replicates, steps=None, rng=None, threads=THREADS, deviator=None,
             coupling=False, save_every=None, noise=None, replicate_offset=0, progress=False,
             return_final_states=False, network=None, sampler=SAMPLER, state_steps=None) -> SimulationResult:
    """Monte Carlo of ``n_agents`` agents playing ``policy``, ``replicates`` independent times.

    Parameters
    ----------
    model : LQModel
        The model.
    policy : AffinePolicy or str
        The feedback ``u = -K x - L xbar^{-k} - k`` of every agent, or the name of a mean field
        policy (``"mfg"``, ``"mfg-feedback"``, ``"mfc"``, ``"mfc-feedback"``) built with
        :func:`beamswarm.policy.build_policy`.
    n_agents : int
        ``N >= 2``.
    replicates : int
        Independent replicates ``R >= 1`` in this call.
    steps : int, optional
        Euler steps ``n_steps`` on ``[0, T]`` (default :data:`DEFAULT_STEPS`).
    rng : None, int, numpy.random.SeedSequence or numpy.random.Generator
        Seed (:func:`beamswarm.seeding.resolve_seed`); the integer seed used is recorded in the result.
    threads : int, optional
        Worker threads (default :data:`beamswarm.defaults.THREADS`: every CPU); results are
        bitwise identical for any thread count.
    deviator : AffinePolicy or str, optional
        A different feedback for agent 0 (the others keep ``policy``).
    coupling : bool
        Also simulate every agent's mean field twin (synchronous coupling) and report the
        propagation-of-chaos distance and the pathwise cost gap.
    save_every : int, optional
        Save-grid spacing in steps (default :func:`beamswarm.defaults.default_save_every`); ``0`` and ``T`` are
        always on the grid.
    noise : SimulationNoise or dict, optional
        Given increments ``dW (R, n_steps, N, q)``, ``dW0 (R, n_steps, q0)`` and initial states
        ``x_init (R, N, n)``; then no random numbers are drawn.
    replicate_offset : int
        Global index of this call's first replicate (it selects the random streams), so that
        ``[0, R)`` in one call equals ``[0, R/2)`` and ``[R/2, R)`` in two; join them with
        :func:`concat_results`.
    progress : bool
        Show a tqdm progress bar (only when stderr is a terminal).
    return_final_states : bool
        Keep every agent's state at ``T`` (and its twin's), ``(R, N, n)``; for small runs.
    network : Network, NetworkSpec, adjacency or networkx graph, optional
        The interaction graph (anything :func:`beamswarm.network.as_network` accepts; a
        :class:`~beamswarm.network.NetworkSpec` is drawn at ``n_agents``): agent k's
        ``xbar^{-k}`` is its neighbour mean ``sum_j W_kj x^j``, in the dynamics, the control and
        the cost, ``O(N x degree)`` work per step (:mod:`beamswarm.engine._kernels.graph`). None,
        or any graph with ``W = (11' - I)/(N-1)``, is the complete graph: today's ``O(N)``
        leave-one-out path, bitwise. A graph run also reports every agent's cost
        (``cost_agents_mean``, ``cost_agents_stderr``); ``coupling`` is refused (the twins'
        synchronous coupling is defined for the complete graph only).
    sampler : {"lanes", "sfc64"}
        The normal sampler of the random streams (:mod:`beamswarm.engine._normal`): ``"lanes"``
        (default, vectorised SFC64 lanes) or ``"sfc64"`` (the original scalar sampler, whose raw
        stream is numpy's SFC64 bit for bit). Both are exact ziggurats; for the same seed they
        give different numbers.
    state_steps : array_like of int, optional
        Step indices in ``0 .. n_steps`` at which every agent's state is kept (``states``,
        ``(R, S, N, n)``, at ``state_times``), from this very run: the link metrics over time are
        computed from them. Complete graph only; ``R S N n`` at most 2**27 values.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        Bad sizes or noise, or a state that overflowed (``|x| > 1e150`` or not finite).
    ModelError
        Non-finite policy gains.
    """
    N = _count("n_agents", n_agents, 2)
    R = _count("replicates", replicates, 1)
    n_steps = DEFAULT_STEPS if steps is None else _count("steps", steps, 1)
    threads = _count("threads", resolve_threads(threads), 1)
    offset = _count("replicate_offset", replicate_offset, 0)
    every = default_save_every(n_steps) if save_every is None else _count("save_every", save_every, 1)
    policy = resolve_policy(model, policy, "policy", n_agents=N)
    deviator = None if deviator is None else resolve_policy(model, deviator, "deviator", n_agents=N)
    injected = noise is not None
    if injected:
        noise = _check_noise(noise, model, R, n_steps, N)
        seed = None
    else:
        seed = resolve_seed(rng)
    if return_final_states and R * N * model.n > 2 ** 27:
        raise SimulationError(
            f"return_final_states: {R} x {N} x {model.n} states are too many to keep (limit 2**27 values)"
        )
    check_size(model, n_agents=N, replicates=R, steps=n_steps, coupling=coupling, threads=threads,
               save_every=every, injected=injected)
    snaps = _state_steps(state_steps, n_steps, R * N * model.n)
    net = _interaction_graph(network, N)
    if net is not None and snaps.size:
        raise SimulationError(f"state_steps: the agents' states over time are kept on the complete graph only, not "
                              f"on the interaction network '{net.label}'")
    if net is not None and coupling:
        raise SimulationError(
            f"coupling: the mean field twins are not available on the interaction network '{net.label}' "
            f"(their synchronous coupling is defined for the complete graph); run with coupling=False, or "
            f"network=None"
        )
    if net is not None and is_time_varying(model):
        raise SimulationError(f"network: time-varying coefficients are not available on the interaction network "
                              f"'{net.label}' (its kernels read constant matrices); use network=None")
    sampler = check_sampler(sampler)
    plan = _Plan(model, policy, deviator, N, n_steps, every, coupling, injected, sampler)
    if net is None:
        new_store = lambda count: _with_states(_Store(plan, count, return_final_states), snaps, N, model.n)  # noqa: E731
        run_replicates, run_chunked = _run_replicates, _run_chunked
    else:
        runner = GraphRunner(plan, net)
        new_store = lambda count: runner.store(count, return_final_states)  # noqa: E731
        run_replicates, run_chunked = runner.run_replicates, runner.run_chunked
    S = plan.n_saves
    keep_paths = R * S * plan.grid_width <= _PATH_LIMIT
    block = R if keep_paths else max(1, _PATH_LIMIT // (S * plan.grid_width))
    def whole_replicates(count):
        """Whether ``count`` replicates run as whole-replicate batches (else chunked, one by one)."""
        return plan.nchunks == 1 or count >= 4 * threads or injected

    def side_by_side(count):
        """Whether ``count`` chunked replicates run one per thread (else each split over the threads)."""
        return net is None and threads > 1 and count >= threads

    compile_times = {}
    if not _warm.inside:  # the first call of each kind of run, timed apart (compile or cache load)
        for size in sorted({min(R, block), R % block or block}):
            chunked = not whole_replicates(size)
            key = _warm.kind_key(plan, net is not None, chunked, chunked and (threads == 1 or side_by_side(size)))
            tiny = _warm.tiny_sizes(chunked, net is not None)
            tiny_net = None if net is None else _warm.tiny_network()
            compile_times[key] = _warm.first_call(key, functools.partial(
                simulate, model, policy, rng=0, threads=1 if "serial" in key else threads, deviator=deviator,
                coupling=coupling, network=tiny_net, sampler=sampler, **tiny))
    t_start = time.perf_counter()

    def streams_of(lo, hi):
        """The streams of the local replicates ``lo .. hi-1``."""
        if injected:
            return [_InjectedStreams(plan, noise, r) for r in range(lo, hi)]
        return _RandomStreams.block(plan, seed, offset + lo, hi - lo)

    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=R * n_steps, unit="step", desc=f"simulate N={N}", file=sys.stderr)
    tick = bar.update if bar is not None else (lambda count: None)
    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    stores = []
    sums = None
    try:
        for s_lo in range(0, R, block):
            s_hi = min(R, s_lo + block)
            store = new_store(s_hi - s_lo)
            if whole_replicates(s_hi - s_lo):
                run_replicates(plan, streams_of, s_lo, s_hi, store, pool, threads, tick)
            elif side_by_side(s_hi - s_lo):
                # one replicate per thread, its chunks in turn: no barrier between threads (a
                # descheduled thread delays only its own replicate)
                jobs = [pool.submit(run_chunked, plan, streams_of(r, r + 1)[0], r - s_lo, store, 1, tick)
                        for r in range(s_lo, s_hi)]
                for job in jobs:
                    job.result()
            else:
                for r in range(s_lo, s_hi):
                    run_chunked(plan, streams_of(r, r + 1)[0], r - s_lo, store, threads, tick)
                    if store.status[r - s_lo] >= 0:
                        break
            _check_status(plan, store, s_lo + offset)
            arrays = store.grid_arrays(plan.n)
            store.mean_path, store.theta_sq, store.power, store.chaos, store.limit = arrays
            part_sums = grid_sums(*arrays[:3], arrays[3] if coupling else None)
            store.mean_T = np.ascontiguousarray(store.grid[:, -1, :plan.n])
            store.theta_sq_T, store.power_T = arrays[1][:, -1].copy(), arrays[2][:, -1].copy()
            store.grid = None
            sums = part_sums if sums is None else tuple(
                None if a is None else a + b for a, b in zip(sums, part_sums)
            )
            stores.append(store)
            if not keep_paths:
                store.mean_path = store.theta_sq = store.power = store.chaos = store.limit = None
    finally:
        if pool is not None:
            pool.shutdown()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t_start

    def cat(name):
        parts = [getattr(s, name) for s in stores]
        return None if any(p is None for p in parts) else np.concatenate(parts, axis=0)

    scalars = cat("scalars")
    graph_fields = {}
    if net is not None:
        agents, agents_mean, agents_se = agent_cost_summary(stores, R)
        graph_fields = dict(network=net.to_dict(), cost_agents=agents, cost_agents_mean=agents_mean,
                            cost_agents_stderr=agents_se)
    mean_sum, outer_sum, tsq_sum, pw_sum, ch_sum = sums
    mean_avg = mean_sum / R
    theta_sq, power = tsq_sum / R, pw_sum / R
    theta_sq_paths = cat("theta_sq") if keep_paths else None
    power_paths = cat("power") if keep_paths else None
    theta_sq_T, power_T = cat("theta_sq_T"), cat("power_T")
    # a model without an output map or a divergence has no tracking-error or power metrics: NaN, not 0 or 1
    if not model.has_tracking_error:
        theta_sq, theta_sq_paths, theta_sq_T = _undefined(theta_sq), _undefined(theta_sq_paths), _undefined(theta_sq_T)
    if not model.has_power_factor:
        power, power_paths, power_T = _undefined(power), _undefined(power_paths), _undefined(power_T)
    return SimulationResult(
        policy=plan.policy_name,
        deviator=plan.deviator_name,
        n_agents=N,
        replicates=R,
        replicate_offset=offset,
        steps=n_steps,
        dt=plan.dt,
        T=model.T,
        save_every=every,
        seed=seed,
        threads=threads,
        coupling=plan.coupling,
        state_names=model.state_names,
        output_map=model.C,
        save_times=plan.save_idx * plan.dt,
        cost=scalars[:, 0].copy(),
        cost_agent0=scalars[:, 1].copy(),
        mean_T=cat("mean_T"),
        mean_avg=mean_avg,
        mean_second=outer_sum / R,
        theta_mean=mean_avg @ model.C.T,
        theta_sq_mean=theta_sq,
        power_mean=power,
        mean_paths=cat("mean_path") if keep_paths else None,
        theta_sq_paths=theta_sq_paths,
        power_paths=power_paths,
        twin_cost=scalars[:, 2].copy() if coupling else None,
        twin_cost_agent0=scalars[:, 3].copy() if coupling else None,
        chaos_T_replicates=scalars[:, 4].copy() if coupling else None,
        chaos=ch_sum / R if coupling else None,
        chaos_paths=cat("chaos") if keep_paths and coupling else None,
        limit_paths=cat("limit") if keep_paths and coupling else None,
        final_states=cat("final") if return_final_states else None,
        final_twin_states=cat("final_twin") if return_final_states and coupling else None,
        normals=0 if injected else plan.normals(R),
        wall_time=wall,
        agent_steps_per_s=N * R * n_steps / wall if wall > 0 else float("inf"),
        compile_times=compile_times,
        sampler=None if injected else sampler,
        theta_sq_T_replicates=theta_sq_T,
        power_T_replicates=power_T,
        states=cat("states") if snaps.size else None,
        state_times=snaps * plan.dt if snaps.size else None,
        **graph_fields,
    )


def _state_steps(state_steps, n_steps, values_per_snapshot):
    """The validated snapshot steps (sorted, unique, in ``0 .. n_steps``), empty for None."""
    if state_steps is None:
        return np.zeros(0, dtype=np.int64)
    raw = np.atleast_1d(np.asarray(state_steps))
    if raw.ndim != 1 or not (np.issubdtype(raw.dtype, np.integer) or raw.size == 0):
        raise SimulationError(f"state_steps: expected step indices (integers), got {state_steps!r}")
    steps = np.unique(raw.astype(np.int64))
    if steps.size and (steps[0] < 0 or steps[-1] > n_steps):
        raise SimulationError(f"state_steps: expected steps in 0 .. {n_steps}, got {steps[0]} .. {steps[-1]}")
    if steps.size * values_per_snapshot > 2 ** 27:
        raise SimulationError(f"state_steps: {steps.size} snapshots of {values_per_snapshot} values are too many to "
                              f"keep (limit 2**27 values); use fewer save times, agents or replicates")
    return steps


def _with_states(store, steps, n_agents, n):
    """``store`` with room for the snapshots at ``steps`` (the drivers fill ``store.states``)."""
    store.state_steps = steps
    store.states = np.zeros((store.scalars.shape[0], steps.size, n_agents, n)) if steps.size else None
    return store


def _interaction_graph(network, n_agents):
    """The :class:`beamswarm.network.Network` of a run, or None for the complete graph (today's path)."""
    if network is None:
        return None
    from ..network import as_network

    net = as_network(network, n_agents)
    return None if net.all_to_all else net


