"""Entry points of the engine's kernels: initial states and the step loops of the two drivers.

:func:`run_block` steps a batch of whole replicates in lockstep (one thread; the Python layer
runs batches on a thread pool). :func:`run_chunked` steps one replicate whose agents span
several chunks: every step runs the replicate-level first half, then each agent chunk's
own-noise draws (from the chunk's SFC64 stream) and its pass, the chunks spread over threads
by a numba ``prange`` over groups of consecutive chunks, then the second half. A chunk's draws
are made :data:`PIECE` agents at a time, each piece stepped at once while its normals are in
the core's cache (fused draws; the numbers are those of one fill and one pass). The step loop is
compiled, so a step costs one parallel launch (a few microseconds with OpenMP) instead of
several Python calls per chunk. Each chunk writes its sums to its own row of ``part`` and the
second half combines them in chunk order: the numbers depend neither on the thread count nor
on the groups, and both drivers agree bitwise (tests).
"""

from __future__ import annotations

import types

import numpy as np
from numba import prange

from .._jit import kernel
from .._normal import fill_normals
from .._rng import CHUNK
from .bulk import bulk_pass, init_rows
from .replicate import begin_step, end_step, init_replicate, terminal, theta_shared

#: Agents per piece of a chunk's step in :func:`run_chunked`: 128 KiB of draws for two noise
#: columns, in the core's L2 cache when the pass reads them. Measured (paper model, N = 1e5, 2
#: threads): pieces of 2048 agents (32 KiB, L1) ran 3-8% slower than whole chunks, from a piece's
#: fixed costs; 8192 runs as fast as whole chunks.
PIECE = 8192


@kernel
def init_block(model, plan, init_mean, init_F, zi, batch):
    """Initial states of a batch of replicates from the draws of all their agents, ``zi[r, k]``
    for agent ``k`` (``x_o = init_mean + init_F z``)."""
    own, x0, chunk_rows, coupling = model.own, model.x0, plan.chunk_rows, plan.coupling
    x, y, st, part = batch.x, batch.y, batch.st, batch.part
    no = own.shape[0]
    ref0 = np.empty(no)
    for j in range(no):
        ref0[j] = x0[own[j]]
    for r in range(x.shape[0]):
        for c in range(chunk_rows.shape[0] - 1):
            lo, hi = chunk_rows[c], chunk_rows[c + 1]
            init_rows(zi[r, lo + 1:hi + 1], init_mean, init_F, ref0, coupling, x[r, lo:hi],
                      y[r, lo:hi] if coupling else y[r], part[r, c])
        init_replicate(model, coupling, init_mean, init_F, zi[r], st[r:r + 1], part[r:r + 1])


@kernel
def draw_initial(own, zi):
    """The initial-state draws ``zi[r]`` (``(N, rank)``) of a batch of replicates, chunk ``c``'s
    agents from its stream ``own[r, c]`` (the first thing each stream gives)."""
    n_agents, rank = zi.shape[1], zi.shape[2]
    zf = zi.reshape(-1)
    for r in range(zi.shape[0]):
        for c in range(own.shape[1]):
            lo = c * CHUNK
            hi = min(n_agents, lo + CHUNK)
            o = (r * n_agents + lo) * rank
            fill_normals(own[r, c], zf[o:o + (hi - lo) * rank])


@kernel
def draw_steps(own, common, z, dW0, k):
    """The draws of ``k`` steps of a batch of replicates: ``z[r, :k]`` from the chunk streams
    ``own[r]`` (each chunk's agents, step by step; one fill when there is one chunk) and
    ``dW0[r, :k]`` from ``common[r]`` (if the model has common noise)."""
    kb, n_agents, qo, q0 = z.shape[1], z.shape[2], z.shape[3], dW0.shape[2]
    chunks = own.shape[1]
    zf = z.reshape(-1)
    wf = dW0.reshape(-1)
    for r in range(z.shape[0]):
        if chunks == 1:
            o = r * kb * n_agents * qo
            fill_normals(own[r, 0], zf[o:o + k * n_agents * qo])
        else:
            for s in range(k):
                for c in range(chunks):
                    lo = c * CHUNK
                    hi = min(n_agents, lo + CHUNK)
                    o = ((r * kb + s) * n_agents + lo) * qo
                    fill_normals(own[r, c], zf[o:o + (hi - lo) * qo])
        if q0 > 0:
            fill_normals(common[r], wf[r * kb * q0:(r * kb + k) * q0])


@kernel
def run_block(spec, model, plan, batch, i0, i1, z, dW0, own, common):
    """Steps ``i0 .. i1-1`` of a batch of replicates, in lockstep (and the terminal step if
    ``i1 == plan.n_steps``).

    Every step runs the replicate-level first half, the pass over the bulk chunk by chunk
    (each chunk's sums in its own row of ``part``) and the second half. ``z[r, i - i0]`` holds
    the own-noise draws of the N agents at step ``i`` (agent 0 first), ``dW0[r, i - i0]`` the
    common-noise draw; with random streams (``own`` of one row per replicate, else empty) they
    are drawn here, ``z.shape[1]`` steps at a time into the (cache-sized) buffers, just before
    those steps. ``status[r]`` is set to the index of the first state that overflowed (and the
    replicate stops), -1 otherwise.
    """
    R = batch.st.shape[0]
    chunk_rows = plan.chunk_rows
    chunks = chunk_rows.shape[0] - 1
    random = own.shape[0] > 0
    kb = z.shape[1]
    for step in range(i0, i1):
        draw = step - i0
        if random:
            draw = draw % kb
            if draw == 0:
                draw_steps(own, common, z, dW0, min(kb, i1 - step))
        begin_step(model, plan, batch, step, dW0, draw, 0, R)
        save = plan.save_slot[step] >= 0
        for c in range(chunks):
            rows = chunk_rows[c + 1] - chunk_rows[c]
            bulk_pass(spec, model, plan, batch, step, 0, R, c, z, draw, chunk_rows[c] + 1, True, save, 0, rows)
        end_step(model, plan, batch, step, z, dW0, draw, 0, R)
    if i1 == plan.n_steps:
        theta_shared(model, batch, 0, R)
        for c in range(chunks):
            rows = chunk_rows[c + 1] - chunk_rows[c]
            bulk_pass(spec, model, plan, batch, 0, 0, R, c, z, 0, chunk_rows[c] + 1, False, True, 0, rows)
        terminal(model, plan, batch)


def _named(f, name):
    """``f`` under another name (numba keys its cache and symbols by name: a serial and a
    parallel kernel of one source must not share them)."""
    g = types.FunctionType(f.__code__, f.__globals__, name, f.__defaults__, f.__closure__)
    g.__qualname__ = name
    g.__doc__ = f.__doc__
    return g


def _init_chunked(model, plan, init_mean, init_F, streams, bufs, zi0, batch):
    """Initial states of one replicate: chunk ``c`` draws its agents' normals (``rank`` each)
    from ``streams.states[c]`` into its group's row of ``bufs``; agent 0's, the first of
    chunk 0, go to ``zi0``."""
    own, x0, chunk_rows, coupling = model.own, model.x0, plan.chunk_rows, plan.coupling
    groups, states = streams.groups, streams.states
    x, y, part = batch.x, batch.y, batch.part
    n_agents = int(plan.n_agents)
    rank = init_F.shape[1]
    no = own.shape[0]
    ref0 = np.empty(no)
    for j in range(no):
        ref0[j] = x0[own[j]]
    G = groups.shape[0] - 1
    for g in prange(G):
        buf = bufs[g]
        for c in range(groups[g], groups[g + 1]):
            lo = c * CHUNK
            hi = min(n_agents, lo + CHUNK)
            cnt = (hi - lo) * rank
            zi = buf[:cnt].reshape((hi - lo, rank))
            fill_normals(states[c], buf[:cnt])
            skip = 0
            if c == 0:
                skip = 1
                for l in range(rank):
                    zi0[0, l] = zi[0, l]
            rlo, rhi = chunk_rows[c], chunk_rows[c + 1]
            init_rows(zi[skip:], init_mean, init_F, ref0, coupling, x[0, rlo:rhi], y[0, rlo:rhi], part[0, c])
    init_replicate(model, coupling, init_mean, init_F, zi0, batch.st, part)


def _chunk_passes(spec, model, plan, batch, streams, step, update, save):
    """Every chunk's pass, the groups in parallel; with ``update``, piece by piece, each piece's
    :data:`PIECE` agents drawn just before it is stepped (agent 0, the first of chunk 0, is not a
    bulk row: its draws go to ``z0``)."""
    groups, states, bufs, z0 = streams.groups, streams.states, streams.bufs, streams.z0
    chunk_rows = plan.chunk_rows
    n_agents = int(plan.n_agents)
    qo = model.qo
    G = groups.shape[0] - 1
    for g in prange(G):
        buf = bufs[g]
        z = buf.reshape((1, 1, PIECE, qo))
        for c in range(groups[g], groups[g + 1]):
            rows = chunk_rows[c + 1] - chunk_rows[c]
            if not update:
                bulk_pass(spec, model, plan, batch, step, 0, 1, c, z, 0, 0, False, save, 0, rows)
                continue
            lo = c * CHUNK
            hi = min(n_agents, lo + CHUNK)
            first = 1 if c == 0 else 0  # bulk row of agent a: a - lo - first
            for a0 in range(lo, hi, PIECE):
                a1 = min(hi, a0 + PIECE)
                fill_normals(states[c], buf[:(a1 - a0) * qo])
                skip = 0
                if a0 == 0:
                    skip = 1
                    for l in range(qo):
                        z0[0, 0, 0, l] = buf[l]
                bulk_pass(spec, model, plan, batch, step, 0, 1, c, z, 0, skip, True, save, a0 - lo - first + skip,
                          a1 - lo - first)


init_chunked = kernel(_named(_init_chunked, "init_chunked"), parallel=True)
init_chunked_serial = kernel(_named(_init_chunked, "init_chunked_serial"))
#: the chunk passes with the groups in parallel (numba ``prange``), and one group after the
#: other in the calling thread (``prange`` is ``range`` in a serial kernel): the same code
_chunk_passes_parallel = kernel(_named(_chunk_passes, "_chunk_passes_parallel"), parallel=True)
_chunk_passes_serial = kernel(_named(_chunk_passes, "_chunk_passes_serial"))


@kernel
def run_chunked(spec, model, plan, batch, i0, i1, streams):
    """Steps ``i0 .. i1-1`` of one replicate (and its terminal step if ``i1 == plan.n_steps``),
    the chunks in parallel. Stops after a step that overflowed (``status[0] >= 0``)."""
    status = batch.status
    for step in range(i0, i1):
        if model.q0 > 0:
            fill_normals(streams.common, streams.dW0[0, 0])
        begin_step(model, plan, batch, step, streams.dW0, 0, 0, 1)
        _chunk_passes_parallel(spec, model, plan, batch, streams, step, True, plan.save_slot[step] >= 0)
        end_step(model, plan, batch, step, streams.z0, streams.dW0, 0, 0, 1)
        if status[0] >= 0:
            return
    if i1 == plan.n_steps:
        theta_shared(model, batch, 0, 1)
        _chunk_passes_parallel(spec, model, plan, batch, streams, 0, False, True)
        terminal(model, plan, batch)


@kernel
def run_chunked_serial(spec, model, plan, batch, i0, i1, streams):
    """:func:`run_chunked` with the chunks one after the other in the calling thread, for
    replicates run side by side (one per thread): no barrier between threads, the same numbers."""
    status = batch.status
    for step in range(i0, i1):
        if model.q0 > 0:
            fill_normals(streams.common, streams.dW0[0, 0])
        begin_step(model, plan, batch, step, streams.dW0, 0, 0, 1)
        _chunk_passes_serial(spec, model, plan, batch, streams, step, True, plan.save_slot[step] >= 0)
        end_step(model, plan, batch, step, streams.z0, streams.dW0, 0, 0, 1)
        if status[0] >= 0:
            return
    if i1 == plan.n_steps:
        theta_shared(model, batch, 0, 1)
        _chunk_passes_serial(spec, model, plan, batch, streams, 0, False, True)
        terminal(model, plan, batch)
