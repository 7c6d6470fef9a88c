"""Drivers of the engine on an interaction graph (:mod:`beamswarm.engine._kernels.graph`).

The same two drivers as the complete graph's (:mod:`beamswarm.engine._runner`), with the same
random streams consumed in the same order (so a graph run draws exactly the normals the
complete graph's run of the same seed draws): whole replicates in lockstep per thread-pool
task, or one replicate whose agent chunks are spread over numba's threads. Both call the same
per-chunk pass, so they agree bitwise.
"""

from __future__ import annotations

import numba
import numpy as np

from ..budget import PATH_VALUES
from ..errors import SimulationError
from ._kernels import graph as kg
from ._kernels.layout import ChunkStreams
from ._rng import CHUNK
from ._runner import _BUFFER, _STEPS_PER_CALL, _Store, initial_draws, step_draws

#: Largest ``R N`` of the per-replicate per-agent costs kept in a result (:data:`beamswarm.budget.PATH_VALUES`).
AGENT_COST_LIMIT = PATH_VALUES


def graph_arrays(network) -> kg.Graph:
    """The kernels' CSR arrays of a :class:`beamswarm.network.Network` (not complete)."""
    W = network.weights
    if not W.has_sorted_indices:
        raise SimulationError(f"network '{network.label}': weights must have sorted indices")
    return kg.Graph(indptr=np.ascontiguousarray(W.indptr, dtype=np.int64),
                    indices=np.ascontiguousarray(W.indices, dtype=np.int64),
                    weights=np.ascontiguousarray(W.data, dtype=np.float64))


class _GraphStore(_Store):
    """:class:`beamswarm.engine._runner._Store` plus every agent's cost ``(count, N)``."""

    def __init__(self, plan, count, keep_final):
        super().__init__(plan, count, keep_final)
        self.agents = np.zeros((count, plan.N))


class GraphRunner:
    """The graph drivers of one run: ``store``, ``run_replicates`` and ``run_chunked`` with the
    signatures of the complete graph's (:func:`beamswarm.engine._runner._run_replicates`,
    :func:`beamswarm.engine._runner._run_chunked`)."""

    def __init__(self, plan, network):
        self.plan = plan
        self.network = network
        self.graph = graph_arrays(network)
        #: the drivers' ``spec``: selects (and compiles) the one graph pass of these sizes
        self.spec = kg.graph_spec(plan.no, plan.qo, plan.n, plan.m)

    def store(self, count, keep_final):
        return _GraphStore(self.plan, count, keep_final)

    def _batch(self, store, a, b):
        plan = self.plan
        return kg.new_graph_batch(b - a, plan.N, plan.no, plan.n, plan.nchunks, store.agents[a:b], store.grid[a:b],
                                  store.scalars[a:b], store.status[a:b])

    def _final(self, gb, out):
        plan = self.plan
        cur = plan.steps % 2
        out[...] = gb.shared[:, cur, None, :]
        out[:, :, plan.own] = gb.x[:, cur]

    # ------------------------------------------------------------------ whole replicates
    def _run_batch(self, streams_of, lo, hi, store, s_lo, tick):
        plan = self.plan
        Rb = hi - lo
        N, steps = plan.N, plan.steps
        kb = int(min(steps, max(1, _BUFFER // (Rb * max(1, N * plan.qo)))))
        a, b = lo - s_lo, hi - s_lo
        gb = self._batch(store, a, b)
        streams = streams_of(lo, hi)
        kg.graph_init(plan.kernel_model, plan.init_mean, plan.init_F, initial_draws(plan, streams), gb)
        z = np.empty((Rb, kb, N, plan.qo))
        dW0 = np.zeros((Rb, kb, plan.q0e))
        for i0 in range(0, steps, kb):
            i1 = min(steps, i0 + kb)
            step_draws(plan, streams, i0, i1, z, dW0)
            kg.graph_run_block(self.spec, plan.kernel_model, plan.kernel_plan, self.graph, gb, i0, i1, z, dW0)
            tick(Rb * (i1 - i0))
        if store.final is not None:
            self._final(gb, store.final[a:b])

    def run_replicates(self, plan, streams_of, s_lo, s_hi, store, pool, threads, tick):
        count = s_hi - s_lo
        size = max(1, min(256, -(-4096 // plan.N), -(-count // (2 * threads))))
        batches = [(lo, min(s_hi, lo + size)) for lo in range(s_lo, s_hi, size)]
        if pool is None:
            for lo, hi in batches:
                self._run_batch(streams_of, lo, hi, store, s_lo, tick)
        else:
            for f in [pool.submit(self._run_batch, streams_of, lo, hi, store, s_lo, tick) for lo, hi in batches]:
                f.result()

    # ------------------------------------------------------------------ chunk-parallel
    def run_chunked(self, plan, streams, r_local, store, threads, tick):
        steps = plan.steps
        G = min(threads, plan.nchunks)
        gb = self._batch(store, r_local, r_local + 1)
        zi = np.empty((1, plan.N, plan.rank))
        for c, (ca, cb) in enumerate(plan.bounds):
            streams.init(c, zi[0, ca:cb])
        kg.graph_init(plan.kernel_model, plan.init_mean, plan.init_F, zi, gb)
        del zi
        chunk_streams = ChunkStreams(
            groups=np.array([g * plan.nchunks // G for g in range(G + 1)], dtype=np.int64),
            states=streams.own,
            common=streams.common_state if streams.common_state is not None else np.zeros(4, dtype=np.uint64),
            bufs=np.empty((G, CHUNK * plan.qo)), z0=np.zeros((1, 1, 1, plan.qo)), dW0=np.zeros((1, 1, plan.q0e)))
        previous = numba.get_num_threads()
        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
        try:
            for i0 in range(0, steps, _STEPS_PER_CALL):
                i1 = min(steps, i0 + _STEPS_PER_CALL)
                kg.graph_run_chunked(self.spec, plan.kernel_model, plan.kernel_plan, self.graph, gb, i0, i1, chunk_streams)
                tick(i1 - i0)
                if gb.status[0] >= 0:
                    return
        finally:
            numba.set_num_threads(previous)
        if store.final is not None:
            self._final(gb, store.final[r_local:r_local + 1])


def agent_cost_summary(stores, replicates):
    """``(cost_agents (R, N) or None, replicate mean (N,), standard error (N,))`` of the stores' per-agent costs."""
    J = np.concatenate([s.agents for s in stores], axis=0)
    mean = J.mean(axis=0)
    se = J.std(axis=0, ddof=1) / np.sqrt(replicates) if replicates > 1 else np.full(J.shape[1], np.nan)
    return (J if J.size <= AGENT_COST_LIMIT else None), mean, se
