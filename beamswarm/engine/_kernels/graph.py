"""Kernels of the engine on an interaction graph: every agent's own state, its neighbour mean
``xbar^{-k} = sum_j W_kj x^j`` from the CSR weights, its stage cost and its Euler step.

The moment trick of the complete graph (:mod:`.replicate`) does not apply when every agent
sees a different mean, so this path keeps every agent's own components, ``O(N x degree)``
work per step. The conventions are the engine's (:mod:`beamswarm.engine._kernels`):

* the agents are all in one array ``x`` (agent 0, possibly the deviator, is row 0, playing the
  gains ``plan.gains[:, 1]``); ``x[r, i % 2]`` is the state at step ``i`` and the step writes
  ``x[r, (i + 1) % 2]``, so every neighbour mean of a step reads the states before it;
* the shared components are one process per replicate (``GraphBatch.shared``, the same
  double buffer): a row of ``W`` sums to 1, so every agent's neighbour mean of a shared
  component is that component, and it is stepped exactly as the complete graph steps agent
  0's shared components (same arithmetic, same bits under the same common noise);
* agents are processed by chunks of :data:`beamswarm.engine._rng.CHUNK` (the random streams'
  chunks); a chunk's save-time sums are formed in agent order in its own row of ``part`` and
  the rows are combined in chunk order, and a neighbour mean is summed in the CSR row's order
  (sorted column indices), so the numbers depend neither on the thread count nor on how
  replicates are batched;
* agent ``k``'s cost is accumulated in ``cost[r, k]`` (left-point rule, ``0.5 dt`` times the
  stage cost, plus half the terminal cost), and the replicate's per-agent average is summed in
  agent order at ``T``.

A stage of agent ``k`` at step ``i`` (before its update), with ``x = (own, shared)`` and
``xbar`` its neighbour mean:

.. math::

    u = -K_i x - L_i \\bar x - k_i, \\qquad
    c = x'Qx + (x - S\\bar x)'\\bar Q(x - S\\bar x) + u'Ru, \\qquad
    x_o \\leftarrow x_o + dt\\,(Ax + Bu + \\Gamma\\bar x)_o + (D_0 dW^0)_o + D_o z .
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numba import prange
from numba.extending import overload

from .._jit import kernel
from .._normal import fill_normals
from .._rng import CHUNK
from .bulk import _stack_buffer
from .layout import (MAT_A, MAT_B, MAT_C, MAT_D0, MAT_DO, MAT_GAMMA, MAT_Q, MAT_Q_T, MAT_QBAR, MAT_QBAR_T, MAT_R,
                     MAT_S, MAT_S_T, OVERFLOW)


class Graph(NamedTuple):
    """The row-normalised weights ``W`` in CSR form (rows sorted by column)."""

    indptr: np.ndarray  #: int64 (N + 1,) row ``k`` is entries ``indptr[k] .. indptr[k+1]-1``
    indices: np.ndarray  #: int64 (nnz,) the neighbour ``j`` of each entry
    weights: np.ndarray  #: (nnz,) ``W_kj``


class GraphBatch(NamedTuple):
    """The state and outputs of a batch of replicates on a graph (leading axis: replicate)."""

    x: np.ndarray  #: (R, 2, N, no) own components, ``x[r, i % 2]`` at step ``i``
    shared: np.ndarray  #: (R, 2, n) the shared components (at ``shr``; other entries unused)
    noise: np.ndarray  #: (R, n) ``D0 dW0`` of the step
    cost: np.ndarray  #: (R, N) each agent's accumulated cost
    part: np.ndarray  #: (R, chunks, no + 3) each chunk's ``[sum x_o, sum |theta|^2, sum power, overflow]``
    grid: np.ndarray  #: (R, S, 2n+3) save-grid rows (as :class:`.layout.Batch`; chaos and limit stay 0)
    scalars: np.ndarray  #: (R, N_SCALARS) per-replicate results at T (cost, agent 0's cost)
    status: np.ndarray  #: int64 (R,) -1 while running, else the step whose state overflowed


def new_graph_batch(replicates, n_agents, no, n, chunks, cost, grid, scalars, status) -> GraphBatch:
    """Work arrays for ``replicates`` replicates writing into ``cost, grid, scalars, status``."""
    return GraphBatch(x=np.zeros((replicates, 2, n_agents, no)), shared=np.zeros((replicates, 2, n)),
                      noise=np.zeros((replicates, n)), cost=cost, part=np.zeros((replicates, chunks, no + 3)),
                      grid=grid, scalars=scalars, status=status)


@kernel
def graph_init(model, init_mean, init_F, zi, gb):
    """Initial states ``x_o = init_mean + init_F z`` (``zi[r, k]`` agent ``k``'s draws) and the
    shared components at ``x0``."""
    own, x0 = model.own, model.x0
    x, shared = gb.x, gb.shared
    rank = zi.shape[2]
    for r in range(x.shape[0]):
        for a in range(model.n):
            shared[r, 0, a] = x0[a]
        for k in range(x.shape[2]):
            for j in range(own.shape[0]):
                v = init_mean[j]
                for l in range(rank):
                    v += init_F[j, l] * zi[r, k, l]
                x[r, 0, k, j] = v


@kernel
def graph_begin(model, gb, dW0, draw, r0, r1):
    """``noise[r] = D0 dW0[r, draw]`` of every running replicate."""
    mats, n, q0 = model.mats, model.n, model.q0
    noise, status = gb.noise, gb.status
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for a in range(n):
            v = 0.0
            for l in range(q0):
                v += mats[MAT_D0, a, l] * dW0[r, draw, l]
            noise[r, a] = v


#: ``(no, qo, n, m)`` cases compiled with constant sizes (the paper model and its shared-LoS
#: variant); any other model runs the generic pass.
SPECIALISED = ((2, 2, 2, 1), (1, 1, 2, 1))


def make_graph_pass(NO, QO, NN, MM):
    """The graph pass compiled for ``NO`` own components, ``QO`` own noise columns, ``NN`` states
    and ``MM`` controls (``NO = 0``: any sizes, read from the arrays); every case does the same
    arithmetic in the same order (tests), the fixed ones with constant trip counts and their
    coefficients and sums in a stack buffer (as :func:`.bulk.make_pass`).

    Returns ``graph_pass(model, plan, graph, gb, step, r0, r1, chunk, z, z_step, z_row, terminal,
    save)``: chunk ``chunk`` (agents ``chunk * CHUNK ..``) of the replicates ``r0..r1-1`` still
    running. Stage costs at ``t_step`` into ``cost`` (the terminal cost if ``terminal``), the
    chunk's save-time sums into ``part[r, chunk]`` if ``save``, and, unless ``terminal``, the
    Euler step of its agents (agent ``k`` draws ``z[r, z_step, z_row + k - lo]``) with the
    overflow flag.
    """
    fixed = NO > 0
    # coefficients (read-only in the agent loop): Q, Qbar, S (n^2 each), R (m^2), A_o, Gamma_o
    # (no n each), B_o (no m), Do (no qo), gains (2 m (2n+1)); vectors, in a buffer of their own so
    # that their stores (at the own indices) do not clobber the coefficients: xk, xb, d (n each),
    # u (m), save sums (no); the neighbour sums (no) in a third
    COEFFS = 3 * NN * NN + MM * MM + 2 * NO * NN + NO * MM + NO * QO + 2 * MM * (2 * NN + 1)
    VECTORS = 3 * NN + MM + NO

    def graph_pass(model, plan, graph, gb, step, r0, r1, chunk, z, z_step, z_row, terminal, save):
        mats, gains, own, p, pw = model.mats, plan.gains, model.own, model.p, model.pw
        indptr, indices, weights = graph.indptr, graph.indices, graph.weights
        x, shared, noise, cost, part, status = gb.x, gb.shared, gb.noise, gb.cost, gb.part, gb.status
        no = NO if fixed else own.shape[0]
        qo = QO if fixed else model.qo
        n = NN if fixed else model.n
        m = MM if fixed else model.m
        dt = plan.dt
        n_agents = x.shape[2]
        lo = chunk * CHUNK
        hi = min(n_agents, lo + CHUNK)
        cur = step % 2
        nxt = 1 - cur
        if terminal:
            iq, iqb, isg, scale = MAT_Q_T, MAT_QBAR_T, MAT_S_T, 0.5
        else:
            iq, iqb, isg, scale = MAT_Q, MAT_QBAR, MAT_S, 0.5 * dt
        coeffs = 3 * n * n + m * m + 2 * no * n + no * m + no * qo + 2 * m * (2 * n + 1)
        s = numba.carray(_stack_buffer(COEFFS), COEFFS) if fixed else np.empty(coeffs)
        vs = numba.carray(_stack_buffer(VECTORS), VECTORS) if fixed else np.empty(3 * n + m + no)
        nb = numba.carray(_stack_buffer(NO), NO) if fixed else np.empty(no)   # neighbour sums
        f_q, f_qb, f_s = 0, n * n, 2 * n * n
        f_r = 3 * n * n
        f_a = f_r + m * m
        f_g = f_a + no * n
        f_b = f_g + no * n
        f_do = f_b + no * m
        f_k = f_do + no * qo
        gw = 2 * n + 1
        f_xk = 0
        f_xb, f_d = f_xk + n, f_xk + 2 * n
        f_u = f_xk + 3 * n
        f_sum = f_u + m
        for a in range(n):
            for b in range(n):
                s[f_q + a * n + b] = mats[iq, a, b]
                s[f_qb + a * n + b] = mats[iqb, a, b]
                s[f_s + a * n + b] = mats[isg, a, b]
        for a in range(m):
            for b in range(m):
                s[f_r + a * m + b] = mats[MAT_R, a, b]
        for j in range(no):
            o = own[j]
            for l in range(n):
                s[f_a + j * n + l] = mats[MAT_A, o, l]
                s[f_g + j * n + l] = mats[MAT_GAMMA, o, l]
            for l in range(m):
                s[f_b + j * m + l] = mats[MAT_B, o, l]
            for l in range(qo):
                s[f_do + j * qo + l] = mats[MAT_DO, j, l]
        if not terminal:
            for who in range(2):
                for j in range(m):
                    for l in range(gw):
                        s[f_k + (who * m + j) * gw + l] = gains[step, who, j, l]
        for r in range(r0, r1):
            if status[r] >= 0:
                continue
            # views from row 0, so that no index below needs a negative-index check
            xc = x[r, cur]
            xn = x[r, nxt]
            cr = cost[r]
            zr = z[r, z_step]
            for a in range(n):
                vs[f_xk + a] = shared[r, cur, a]
                vs[f_xb + a] = shared[r, cur, a]
            for j in range(no):
                vs[f_sum + j] = 0.0
            th_sum = 0.0
            pw_sum = 0.0
            flag = 0.0
            for k in range(lo, hi):
                gk = f_k + (m * gw if k == 0 else 0)   # agent 0 plays the gains of [:, 1]
                # neighbour mean, each component summed in the CSR row's order
                for j in range(no):
                    nb[j] = 0.0
                for e in range(indptr[k], indptr[k + 1]):
                    w = weights[e]
                    i = indices[e]
                    for j in range(no):
                        nb[j] += w * xc[i, j]
                for j in range(no):
                    vs[f_xk + own[j]] = xc[k, j]
                    vs[f_xb + own[j]] = nb[j]
                # stage cost
                c = 0.0
                for a in range(n):
                    for b in range(n):
                        c += s[f_q + a * n + b] * vs[f_xk + a] * vs[f_xk + b]
                for a in range(n):
                    v = vs[f_xk + a]
                    for b in range(n):
                        v -= s[f_s + a * n + b] * vs[f_xb + b]
                    vs[f_d + a] = v
                for a in range(n):
                    for b in range(n):
                        c += s[f_qb + a * n + b] * vs[f_d + a] * vs[f_d + b]
                if not terminal:
                    for j in range(m):
                        v = -s[gk + j * gw + 2 * n]
                        for l in range(n):
                            v -= s[gk + j * gw + l] * vs[f_xk + l] + s[gk + j * gw + n + l] * vs[f_xb + l]
                        vs[f_u + j] = v
                    for a in range(m):
                        for b in range(m):
                            c += s[f_r + a * m + b] * vs[f_u + a] * vs[f_u + b]
                cr[k] += scale * c
                if save:
                    th2 = 0.0
                    for pp in range(p):
                        th = 0.0
                        for a in range(n):
                            th += mats[MAT_C, pp, a] * vs[f_xk + a]
                        th2 += th * th
                    th_sum += th2
                    pw_sum += np.exp(-pw * th2)
                    for j in range(no):
                        vs[f_sum + j] += xc[k, j]
                if terminal:
                    continue
                row = z_row + k - lo
                for j in range(no):
                    dr = 0.0
                    for l in range(m):
                        dr += s[f_b + j * m + l] * vs[f_u + l]
                    for l in range(n):
                        dr += s[f_a + j * n + l] * vs[f_xk + l] + s[f_g + j * n + l] * vs[f_xb + l]
                    v = xc[k, j] + (dt * dr + noise[r, own[j]])
                    for l in range(qo):
                        v += s[f_do + j * qo + l] * zr[row, l]
                    xn[k, j] = v
                    if not abs(v) <= OVERFLOW:
                        flag = 1.0
            for j in range(no):
                part[r, chunk, j] = vs[f_sum + j]
            part[r, chunk, no] = th_sum
            part[r, chunk, no + 1] = pw_sum
            part[r, chunk, no + 2] = flag

    # A name of its own per case: numba names compiled functions by qualified name and a counter
    # of the compiling process, so two cases compiled by different processes could otherwise
    # carry the same symbol, and the second loaded from the cache would run the first's code.
    graph_pass.__name__ = graph_pass.__qualname__ = "graph_pass_" + "_".join(map(str, (NO, QO, NN, MM)))
    return kernel(graph_pass)


graph_pass_generic = make_graph_pass(0, 0, 0, 0)
#: The fixed-size graph passes, by ``(no, qo, n, m)`` (compiled when a run first needs one).
_FIXED = {case: make_graph_pass(*case) for case in SPECIALISED}


def graph_spec(no: int, qo: int, n: int, m: int) -> np.ndarray:
    """The type marker of the graph pass for these sizes: an empty array of ``2 + i``
    dimensions for case ``i`` of :data:`SPECIALISED`, of 1 for the generic pass (see
    :func:`.bulk.pass_spec`)."""
    case = (no, qo, n, m)
    return np.zeros((0,) * (SPECIALISED.index(case) + 2 if case in SPECIALISED else 1))


def _graph_pass_of(ndim):
    return _FIXED[SPECIALISED[ndim - 2]] if ndim >= 2 else graph_pass_generic


def graph_pass(spec, model, plan, graph, gb, step, r0, r1, chunk, z, z_step, z_row, terminal, save):
    """:func:`make_graph_pass`'s pass for the sizes of ``spec`` (:func:`graph_spec`)."""
    _graph_pass_of(spec.ndim)(model, plan, graph, gb, step, r0, r1, chunk, z, z_step, z_row, terminal, save)


@overload(graph_pass)
def _graph_pass_typed(spec, model, plan, graph, gb, step, r0, r1, chunk, z, z_step, z_row, terminal, save):
    """In compiled code: the pass chosen from ``spec``'s type, the others never compiled."""
    chosen = _graph_pass_of(spec.ndim)

    def impl(spec, model, plan, graph, gb, step, r0, r1, chunk, z, z_step, z_row, terminal, save):
        chosen(model, plan, graph, gb, step, r0, r1, chunk, z, z_step, z_row, terminal, save)

    return impl


@kernel
def graph_end(model, plan, gb, step, terminal, r0, r1):
    """After every chunk's pass of step ``step``: combine the chunks in chunk order (the save-grid
    row if ``step`` is a save step), step the shared components (unless ``terminal``; the
    complete graph's arithmetic for agent 0's shared components) and flag overflows
    (``status[r] = step + 1``); at ``terminal``, the per-replicate costs."""
    mats, own, shr, n = model.mats, model.own, model.shr, model.n
    shared, noise, cost, part, grid, scalars, status = (gb.shared, gb.noise, gb.cost, gb.part, gb.grid, gb.scalars,
                                                        gb.status)
    dt = plan.dt
    no = own.shape[0]
    n_agents = gb.x.shape[2]
    nf = float(n_agents)
    cur = step % 2
    nxt = 1 - cur
    slot = plan.save_slot[step]
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        flag = 0.0
        th_sum = 0.0
        pw_sum = 0.0
        for c in range(part.shape[1]):
            flag = max(flag, part[r, c, no + 2])
            th_sum += part[r, c, no]
            pw_sum += part[r, c, no + 1]
        if slot >= 0:
            for j in range(no):
                s = 0.0
                for c in range(part.shape[1]):
                    s += part[r, c, j]
                grid[r, slot, own[j]] = s / nf
            for j in range(shr.shape[0]):
                grid[r, slot, shr[j]] = shared[r, cur, shr[j]]
            grid[r, slot, n] = th_sum / nf
            grid[r, slot, n + 1] = pw_sum / nf
            grid[r, slot, n + 2] = 0.0
        if terminal:
            total = 0.0
            for k in range(n_agents):
                total += cost[r, k]
            scalars[r, 0] = total / nf
            scalars[r, 1] = cost[r, 0]
            continue
        bad = flag > 0.0
        for ja in range(shr.shape[0]):
            a = shr[ja]
            acc = 0.0
            for jl in range(shr.shape[0]):
                l = shr[jl]
                acc += mats[MAT_A, a, l] * shared[r, cur, l] + mats[MAT_GAMMA, a, l] * shared[r, cur, l]
            v = shared[r, cur, a] + (dt * acc + noise[r, a])
            shared[r, nxt, a] = v
            bad = bad or not abs(v) <= OVERFLOW
        if bad:
            status[r] = step + 1


@kernel
def graph_run_block(spec, model, plan, graph, gb, i0, i1, z, dW0):
    """Steps ``i0 .. i1-1`` of a batch of replicates in lockstep, chunk after chunk (and the
    terminal step if ``i1 == plan.n_steps``); ``z[r, i - i0]`` holds the own-noise draws of the
    N agents at step ``i`` (agent 0 first), ``dW0[r, i - i0]`` the common-noise draw."""
    R = gb.x.shape[0]
    chunks = gb.part.shape[1]
    for step in range(i0, i1):
        draw = step - i0
        graph_begin(model, gb, dW0, draw, 0, R)
        save = plan.save_slot[step] >= 0
        for c in range(chunks):
            graph_pass(spec, model, plan, graph, gb, step, 0, R, c, z, draw, c * CHUNK, False, save)
        graph_end(model, plan, gb, step, False, 0, R)
    if i1 == plan.n_steps:
        for c in range(chunks):
            graph_pass(spec, model, plan, graph, gb, plan.n_steps, 0, R, c, z, 0, 0, True, True)
        graph_end(model, plan, gb, plan.n_steps, True, 0, R)


@kernel(parallel=True)
def _graph_chunk_passes(spec, model, plan, graph, gb, streams, step, terminal, save):
    """Every chunk's draws (unless ``terminal``) and pass for one replicate, the groups in parallel."""
    groups, states, bufs = streams.groups, streams.states, streams.bufs
    n_agents = gb.x.shape[2]
    qo = model.qo
    G = groups.shape[0] - 1
    for g in prange(G):
        buf = bufs[g]
        z = buf.reshape((1, 1, CHUNK, qo))
        for c in range(groups[g], groups[g + 1]):
            lo = c * CHUNK
            hi = min(n_agents, lo + CHUNK)
            if not terminal:
                fill_normals(states[c], buf[:(hi - lo) * qo])
            graph_pass(spec, model, plan, graph, gb, step, 0, 1, c, z, 0, 0, terminal, save)


@kernel
def graph_run_chunked(spec, model, plan, graph, gb, i0, i1, streams):
    """Steps ``i0 .. i1-1`` of one replicate (and its terminal step if ``i1 == plan.n_steps``),
    the chunks in parallel, each drawing from its own stream. Stops after a step that
    overflowed (``status[0] >= 0``)."""
    status = gb.status
    for step in range(i0, i1):
        if model.q0 > 0:
            fill_normals(streams.common, streams.dW0[0, 0])
        graph_begin(model, gb, streams.dW0, 0, 0, 1)
        _graph_chunk_passes(spec, model, plan, graph, gb, streams, step, False, plan.save_slot[step] >= 0)
        graph_end(model, plan, gb, step, False, 0, 1)
        if status[0] >= 0:
            return
    if i1 == plan.n_steps:
        _graph_chunk_passes(spec, model, plan, graph, gb, streams, plan.n_steps, True, True)
        graph_end(model, plan, gb, plan.n_steps, True, 0, 1)
