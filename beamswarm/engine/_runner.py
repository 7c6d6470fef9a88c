"""Drivers of the engine: the random (or given) noise streams, the thread-pool batch driver and
the chunk-parallel driver; they allocate, seed and call the kernels of
:mod:`beamswarm.engine._kernels`."""

from __future__ import annotations

import numba
import numpy as np

from ..errors import SimulationError
from . import _kernels as kn
from ._normal import fill_standard_normal
from ._rng import CHUNK, common_streams, own_streams

#: Normals per buffer of one batch of replicates with given noise (8 MiB).
_BUFFER = 2 ** 20
#: Normals per draw buffer of one batch with random streams (512 KiB, in a core's L2 cache:
#: drawn by the kernel just before the steps that read them).
_DRAWS = 2 ** 16
#: Steps per kernel call with random streams (between progress ticks).
_STEPS_PER_BLOCK_CALL = 64


# --------------------------------------------------------------------------- noise sources
class _RandomStreams:
    """The random streams of one replicate (see :mod:`beamswarm.engine._rng`): ``own`` the
    chunks' SFC64 states ``(chunks, 4)``, ``common_state`` the common noise's (or None)."""

    def __init__(self, own, common_state):
        self.own = own
        self.common_state = common_state

    @classmethod
    def block(cls, plan, seed, first, count):
        """The streams of the replicates ``first .. first + count - 1`` (global indices), seeded together."""
        own = own_streams(seed, first, count, plan.nchunks, plan.sampler)
        common = common_streams(seed, first, count, plan.sampler) if plan.q0e else [None] * count
        return [cls(own[j], common[j]) for j in range(count)]

    def init(self, c, out):
        fill_standard_normal(self.own[c], out)

    def own_noise(self, c, i0, out):
        fill_standard_normal(self.own[c], out)

    def common(self, i0, out):
        if self.common_state is not None:
            fill_standard_normal(self.common_state, out)


class _InjectedStreams:
    """Given increments of one replicate, served in the shape of the random streams."""

    def __init__(self, plan, noise, r_local):
        self.plan = plan
        self.noise = noise
        self.r = r_local

    def init(self, c, out):
        lo, hi = self.plan.bounds[c]
        out[...] = self.noise.x_init[self.r, lo:hi][:, self.plan.own]

    def own_noise(self, c, i0, out):
        lo, hi = self.plan.bounds[c]
        out[...] = self.noise.dW[self.r, i0:i0 + out.shape[0], lo:hi][..., self.plan.cols]

    def common(self, i0, out):
        if self.plan.q0e:
            out[...] = self.noise.dW0[self.r, i0:i0 + out.shape[0]][:, self.plan.cols0]


# --------------------------------------------------------------------------- output store
class _Store:
    """Per-replicate outputs of one superblock of replicates."""

    def __init__(self, plan, count, keep_final):
        self.grid = np.zeros((count, plan.n_saves, plan.grid_width))
        self.scalars = np.zeros((count, kn.N_SCALARS))
        self.status = np.full(count, -1, dtype=np.int64)
        self.final = np.zeros((count, plan.N, plan.n)) if keep_final else None
        self.final_twin = np.zeros((count, plan.N, plan.n)) if keep_final and plan.coupling else None

    def grid_arrays(self, n):
        """``(mean (R, S, n), mean |theta|^2, power, chaos, limit mean (R, S, n))`` as contiguous arrays."""
        g = self.grid
        return (np.ascontiguousarray(g[..., :n]), np.ascontiguousarray(g[..., n]),
                np.ascontiguousarray(g[..., n + 1]), np.ascontiguousarray(g[..., n + 2]),
                np.ascontiguousarray(g[..., n + 3:]))


def _final_states(plan, xa, x, out):
    """Full final states (R_b, N, n) from agent 0's vector and the bulk's own components."""
    out[:, 0, :] = xa
    out[:, 1:, :] = xa[:, None, :]
    out[:, 1:, plan.own] = x


def _segments(steps, per_call, stops):
    """``(i0, i1)`` pieces of steps ``0 .. steps``: at most ``per_call`` steps, also cut at the
    snapshot steps ``stops`` (without stops, the pieces ``range(0, steps, per_call)``)."""
    cuts = sorted(set(range(per_call, steps, per_call)) | {int(s) for s in stops if 0 < s < steps} | {steps})
    i0 = 0
    for i1 in cuts:
        yield i0, i1
        i0 = i1


def _snapshot(plan, store, batch, step, rows):
    """Every agent's state at ``step`` into ``store.states[rows]`` when ``step`` is a snapshot step."""
    stops = getattr(store, "state_steps", None)
    if stops is None or not stops.size:
        return
    j = int(np.searchsorted(stops, step))
    if j < stops.size and stops[j] == step:
        _final_states(plan, batch.st[:, :plan.n], batch.x, store.states[rows, j])


# --------------------------------------------------------------------------- single-chunk driver
def initial_draws(plan, streams) -> np.ndarray:
    """The standard normals of the initial states of a batch of replicates, ``(R_b, N, rank)``."""
    zi = np.empty((len(streams), plan.N, plan.rank))
    for j, stream in enumerate(streams):
        for c, (ca, cb) in enumerate(plan.bounds):
            stream.init(c, zi[j, ca:cb])
    return zi


def step_draws(plan, streams, i0, i1, z, dW0) -> None:
    """The own and common noise of steps ``i0 .. i1-1`` of a batch, into ``z`` and ``dW0``."""
    for j, stream in enumerate(streams):
        if plan.nchunks == 1:
            stream.own_noise(0, i0, z[j, :i1 - i0])
        else:  # each chunk's stream, step by step
            for k in range(i1 - i0):
                for c, (ca, cb) in enumerate(plan.bounds):
                    stream.own_noise(c, i0 + k, z[j, k:k + 1, ca:cb])
        stream.common(i0, dW0[j, :i1 - i0])


def _run_batch(plan, streams_of, lo, hi, store, s_lo, tick):
    """Replicates ``lo .. hi-1`` (local indices), whole, in lockstep, in one thread."""
    Rb = hi - lo
    N, n, steps = plan.N, plan.n, plan.steps
    a, b = lo - s_lo, hi - s_lo
    batch = plan.batch(Rb, store.grid[a:b], store.scalars[a:b], store.status[a:b])
    streams = streams_of(lo, hi)
    random = isinstance(streams[0], _RandomStreams)
    if random:   # the streams of the batch as arrays, drawn from in the kernels
        own = np.ascontiguousarray(np.stack([s.own for s in streams]))
        common = (np.stack([s.common_state for s in streams]) if plan.q0e
                  else np.zeros((Rb, own.shape[2]), dtype=np.uint64))
        zi = np.empty((Rb, N, plan.rank))
        kn.draw_initial(own, zi)
    else:
        zi = initial_draws(plan, streams)
    kn.init_block(plan.kernel_model, plan.kernel_plan, plan.init_mean, plan.init_F, zi, batch)
    stops = getattr(store, "state_steps", ())
    _snapshot(plan, store, batch, 0, slice(a, b))
    if random:
        # drawn inside the kernel, a cache-sized buffer at a time
        kb = int(min(steps, max(1, _DRAWS // (Rb * max(1, N * plan.qo)))))
        z = np.empty((Rb, kb, N, plan.qo))
        dW0 = np.zeros((Rb, kb, plan.q0e))
        per_call = kb * max(1, _STEPS_PER_BLOCK_CALL // kb)
        for i0, i1 in _segments(steps, per_call, stops):
            kn.run_block(plan.pass_spec, plan.kernel_model, plan.kernel_plan, batch, i0, i1, z, dW0, own, common)
            tick(Rb * (i1 - i0))
            _snapshot(plan, store, batch, i1, slice(a, b))
    else:
        kb = int(min(steps, max(1, _BUFFER // (Rb * max(1, N * plan.qo)))))
        z = np.empty((Rb, kb, N, plan.qo))
        dW0 = np.zeros((Rb, kb, plan.q0e))
        none, no_common = np.zeros((0, 1, 4), dtype=np.uint64), np.zeros((0, 4), dtype=np.uint64)
        for i0, i1 in _segments(steps, kb, stops):
            step_draws(plan, streams, i0, i1, z, dW0)
            kn.run_block(plan.pass_spec, plan.kernel_model, plan.kernel_plan, batch, i0, i1, z, dW0, none, no_common)
            tick(Rb * (i1 - i0))
            _snapshot(plan, store, batch, i1, slice(a, b))
    if store.final is not None:
        _final_states(plan, batch.st[:, :n], batch.x, store.final[a:b])
        if store.final_twin is not None:
            _final_states(plan, batch.st[:, n:2 * n], batch.y, store.final_twin[a:b])


# --------------------------------------------------------------------------- chunked driver
#: Steps per call of the compiled chunk-parallel driver (between progress ticks).
_STEPS_PER_CALL = 8


def _run_chunked(plan, streams, r_local, store, threads, tick):
    """One replicate with several agent chunks, each step split over the chunks in numba
    (:func:`beamswarm.engine._kernels.run_chunked`); only random streams (injected noise runs whole)."""
    n, steps = plan.n, plan.steps
    G = min(threads, plan.nchunks)
    r = slice(r_local, r_local + 1)
    batch = plan.batch(1, store.grid[r], store.scalars[r], store.status[r])
    chunk_streams = kn.ChunkStreams(
        groups=np.array([g * plan.nchunks // G for g in range(G + 1)], dtype=np.int64),
        states=np.ascontiguousarray(streams.own),
        common=streams.common_state if streams.common_state is not None else np.zeros(4, dtype=np.uint64),
        bufs=np.empty((G, kn.PIECE * plan.qo)), z0=np.zeros((1, 1, 1, plan.qo)), dW0=np.zeros((1, 1, plan.q0e)))
    serial = G == 1  # one thread: the serial kernels (no parallel region, nothing to wait for)
    init, run = (kn.init_chunked_serial, kn.run_chunked_serial) if serial else (kn.init_chunked, kn.run_chunked)
    previous = numba.get_num_threads()
    if not serial:
        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    try:
        init(plan.kernel_model, plan.kernel_plan, plan.init_mean, plan.init_F, chunk_streams,
                        np.empty((G, CHUNK * max(plan.rank, 1))), np.zeros((1, plan.rank)), batch)
        _snapshot(plan, store, batch, 0, r)
        for i0, i1 in _segments(steps, _STEPS_PER_CALL, getattr(store, "state_steps", ())):
            run(plan.pass_spec, plan.kernel_model, plan.kernel_plan, batch, i0, i1, chunk_streams)
            tick(i1 - i0)
            if batch.status[0] >= 0:
                return
            _snapshot(plan, store, batch, i1, r)
    finally:
        if not serial:
            numba.set_num_threads(previous)
    if store.final is not None:
        _final_states(plan, batch.st[:, :n], batch.x, store.final[r])
        if store.final_twin is not None:
            _final_states(plan, batch.st[:, n:2 * n], batch.y, store.final_twin[r])


def _run_replicates(plan, streams_of, s_lo, s_hi, store, pool, threads, tick):
    """Replicates of one superblock, batches of whole replicates per task.

    A batch steps its replicates in lockstep, so the fixed cost of a kernel call per step is
    shared by ``~4096 / N`` replicates; batches are small enough to keep every thread busy.
    """
    count = s_hi - s_lo
    size = max(1, min(256, -(-4096 // plan.N), -(-count // (2 * threads))))
    batches = [(lo, min(s_hi, lo + size)) for lo in range(s_lo, s_hi, size)]
    if pool is None:
        for lo, hi in batches:
            _run_batch(plan, streams_of, lo, hi, store, s_lo, tick)
    else:
        for f in [pool.submit(_run_batch, plan, streams_of, lo, hi, store, s_lo, tick) for lo, hi in batches]:
            f.result()


#: A per-replicate cost beyond this is refused: its square (in the standard error) would overflow.
COST_BOUND = 1e150


def _instability(plan) -> str:
    """Why a run diverged: the explicit Euler map's growth at this step, or the closed loop itself."""
    Phi = np.asarray(plan.kernel_plan.Phi)
    if Phi.size:
        # An eigenvalue mu = 1 + lambda dt of the Euler map grows by |mu| per step where the exact
        # flow grows by exp(Re lambda dt) = exp(Re mu - 1): the scheme is to blame where |mu| > 1
        # exceeds that (a stiff, strongly damped closed loop), the closed loop itself otherwise.
        mu = np.linalg.eigvals(Phi).ravel()
        with np.errstate(over="ignore"):
            euler = (np.abs(mu) > 1.0) & (np.abs(mu) > np.exp(mu.real - 1.0))
        if np.any(euler):
            rho = float(np.max(np.abs(mu[euler])))
            return (f"the explicit Euler map I + dt (A - B K) has an eigenvalue of modulus {rho:.3g} at dt = "
                    f"{plan.dt:.3g} where the exact flow decays: the scheme is unstable at this step; use more steps")
    return "the closed loop is unstable on [0, T]; reduce T or use more steps"


def _check_status(plan, store, first_global):
    bad = np.flatnonzero(store.status >= 0)
    if bad.size:
        j = int(bad[0])
        i = int(store.status[j])
        raise SimulationError(
            f"state overflowed at step {i} (t={i * plan.dt:.6g}) in replicate {first_global + j}: {_instability(plan)}"
        )
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(store.scalars) & (np.abs(store.scalars) <= COST_BOUND), axis=1)
    if not np.all(ok):
        j = int(np.flatnonzero(~ok)[0])
        worst = float(np.max(np.abs(store.scalars[j])))
        raise SimulationError(
            f"cost reached {worst:.3g} in replicate {first_global + j} (beyond {COST_BOUND:.0e}, where its statistics "
            f"overflow): {_instability(plan)}"
        )