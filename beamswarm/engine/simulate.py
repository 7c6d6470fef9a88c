"""Euler-Maruyama Monte Carlo of the N-agent linear-quadratic system.

Scheme
------
On the grid ``t_i = i dt``, ``dt = T/K``, every agent ``k`` of every replicate follows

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
* otherwise replicate after replicate, the whole step loop compiled
  (:func:`beamswarm.engine._kernels.run_chunked`): each step's chunks, draws included, shared
  out over numba's threads (``prange``; ``threads`` sets ``numba.set_num_threads`` for the call).

So ``threads=1`` and ``threads=2``, and one call or several with ``replicate_offset``, give
bitwise identical per-replicate results. The normals come from the ``nogil`` numba ziggurat
:func:`beamswarm.engine._normal.fill_standard_normal`, so the drawing runs in parallel too.
"""

from __future__ import annotations

import math
import numbers
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import ModelError, SimulationError
from ..policy import AffinePolicy, resolve_policy
from . import _kernels as kn
from ._normal import fill_standard_normal
from ._rng import CHUNK, common_streams, own_streams, resolve_seed
from .result import SimulationResult, grid_sums

#: Steps when neither the caller nor a scenario gives any.
DEFAULT_STEPS = 1000
#: Normals per buffer of one batch of replicates (8 MiB).
_BUFFER = 2 ** 20
#: Most values of per-replicate save-grid arrays kept in a result (32 MiB per array family).
_PATH_LIMIT = 2 ** 22
#: Scalars per replicate written by the terminal kernel.
_N_SCALARS = 5


@dataclass(frozen=True)
class SimulationNoise:
    """Given noise for :func:`simulate` (no random numbers are drawn then).

    Parameters
    ----------
    dW : array_like (R, K, N, q)
        Brownian increments of each agent's own noise (variance ``dt`` each, not standardized).
    dW0 : array_like (R, K, q0), optional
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


def _sample(policy: AffinePolicy, times, what: str):
    try:
        K, L, k = policy.sample(times)
    except ModelError as exc:
        raise ModelError(f"{what}: {exc}") from exc
    return K, L, k


# --------------------------------------------------------------------------- the plan
class _Plan:
    """Everything the kernels need, derived once from model, policies and sizes."""

    def __init__(self, model, policy, deviator, n_agents, steps, save_every, coupling, injected):
        self.model = model
        self.N = n_agents
        self.K = steps
        self.dt = dt = model.T / steps
        self.coupling = bool(coupling)
        n, m = model.n, model.m
        self.n, self.m, self.p = n, m, model.C.shape[0]
        shared = np.array(model.shared, dtype=bool)
        self.own = np.flatnonzero(~shared).astype(np.int64)
        self.shr = np.flatnonzero(shared).astype(np.int64)
        own = self.own
        self.no = no = own.size
        # own noise: only the columns of D that reach an agent's own states
        D_o = model.D[own]
        self.cols = np.flatnonzero(np.any(D_o != 0.0, axis=0))
        self.qo = self.cols.size
        self.cols0 = np.flatnonzero(np.any(model.D0 != 0.0, axis=0)) if model.q0 else np.zeros(0, dtype=np.int64)
        self.q0e = self.cols0.size
        scale = 1.0 if injected else math.sqrt(dt)
        self.Do = np.ascontiguousarray(D_o[:, self.cols] * scale)
        self.D0 = np.ascontiguousarray(model.D0[:, self.cols0] * scale) if self.q0e else np.zeros((n, 0))
        # initial states x_o = mean_o + F z (a square root of Sigma0 on the own block)
        if injected:
            self.init_mean = np.zeros(no)
            self.init_F = np.eye(no)
        else:
            Sig = model.Sigma0[np.ix_(own, own)]
            lam, V = np.linalg.eigh(Sig) if no else (np.zeros(0), np.zeros((0, 0)))
            keep = lam > 1e-14 * max(1.0, float(lam.max(initial=0.0)))
            self.init_mean = np.ascontiguousarray(model.x0[own])
            self.init_F = np.ascontiguousarray(V[:, keep] * np.sqrt(lam[keep]))
        self.r0 = self.init_F.shape[1]
        self.x0 = np.ascontiguousarray(model.x0)
        self.C = np.ascontiguousarray(model.C)
        self.pw = 2.0 / model.divergence ** 2
        # gains on the left points t_0 .. t_{K-1}
        times = np.arange(steps) * dt
        self.policy_name = policy.name
        Kg, Lg, kg = _sample(policy, times, "policy")
        if deviator is None:
            self.deviator_name = None
            K0, L0, k0 = Kg, Lg, kg
        else:
            self.deviator_name = deviator.name
            K0, L0, k0 = _sample(deviator, times, "deviator")
        self.gains = np.zeros((steps, 2, m, 2 * n + 1))
        for who, (Kx, Lx, kx) in enumerate(((Kg, Lg, kg), (K0, L0, k0))):
            self.gains[:, who, :, :n] = Kx
            self.gains[:, who, :, n:2 * n] = Lx
            self.gains[:, who, :, 2 * n] = kx
        # model matrices, stacked and zero padded (see beamswarm.engine._kernels)
        self.dims = np.array([n, m, self.p, self.q0e, self.qo], dtype=np.int64)
        W = max(n, m, self.p, self.q0e, self.qo, 1)
        self.mats = np.zeros((kn.N_MATS, W, W))
        for index, mat in ((kn.MAT_A, model.A), (kn.MAT_B, model.B), (kn.MAT_GAMMA, model.Gamma), (kn.MAT_Q, model.Q),
                           (kn.MAT_R, model.R), (kn.MAT_QBAR, model.Qbar), (kn.MAT_S, model.S),
                           (kn.MAT_Q_T, model.Q_T), (kn.MAT_QBAR_T, model.Qbar_T), (kn.MAT_S_T, model.S_T),
                           (kn.MAT_C, model.C), (kn.MAT_D0, self.D0), (kn.MAT_DO, self.Do)):
            self.mats[index, :mat.shape[0], :mat.shape[1]] = mat
        # the bulk update x_o <- Phi x_o + c + Do z: Phi = I + dt d(drift_o)/d(x_o)
        AK = model.A[None] - model.B[None] @ Kg
        GL = model.Gamma[None] - model.B[None] @ Lg
        I = np.eye(no)
        ix = np.ix_(np.arange(steps), own, own)
        self.Phi = np.ascontiguousarray(I + dt * (AK[ix] - GL[ix] / (n_agents - 1)))
        self.Phiy = np.ascontiguousarray(I + dt * AK[ix])
        # quadratic part of the bulk's stage cost, per step (see beamswarm.engine._kernels._bulk_cost)
        E = np.eye(n)[:, own]
        slope = -1.0 / (n_agents - 1)
        Md = E - slope * model.S @ E
        Mu = -(Kg @ E + slope * Lg @ E)
        KE = Kg @ E
        MdT = E - slope * model.S_T @ E
        self.H = np.zeros((steps + 1, 2, no, no))
        self.H[:steps, 0] = E.T @ model.Q @ E + Md.T @ model.Qbar @ Md + np.swapaxes(Mu, 1, 2) @ model.R @ Mu
        self.H[:steps, 1] = E.T @ (model.Q + model.Qbar) @ E + np.swapaxes(KE, 1, 2) @ model.R @ KE
        self.H[steps, 0] = E.T @ model.Q_T @ E + MdT.T @ model.Qbar_T @ MdT
        self.H[steps, 1] = E.T @ (model.Q_T + model.Qbar_T) @ E
        # save grid
        idx = np.arange(0, steps + 1, save_every)
        if idx[-1] != steps:
            idx = np.append(idx, steps)
        self.save_idx = idx
        self.save_slot = np.full(steps + 1, -1, dtype=np.int64)
        self.save_slot[idx] = np.arange(idx.size)
        self.S_ = idx.size
        # chunks of agents (global indices) and their rows among the bulk agents 1..N-1
        self.nchunks = -(-n_agents // CHUNK)
        self.bounds = [(c * CHUNK, min((c + 1) * CHUNK, n_agents)) for c in range(self.nchunks)]
        self.chunk_rows = np.array([max(lo, 1) - 1 for lo, _ in self.bounds] + [n_agents - 1], dtype=np.int64)
        self.P = kn.part_width(no)
        self.state_width = kn.state_width(n, no)
        self.grid_width = 2 * n + 3
        self.work_width = kn.work_width(n, no, self.p)

    def normals(self, replicates: int) -> int:
        """Standard normals one run of ``replicates`` replicates draws."""
        return replicates * (self.N * self.r0 + self.K * (self.N * self.qo + self.q0e))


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
        own = own_streams(seed, first, count, plan.nchunks)
        common = common_streams(seed, first, count) if plan.q0e else [None] * count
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


def _check_noise(noise, model, R, K, N):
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

    dW = arr("dW", (R, K, N, model.q), True)
    dW0 = arr("dW0", (R, K, model.q0), model.has_common_noise)
    x_init = arr("x_init", (R, N, model.n), False)
    if x_init is None:
        x_init = np.broadcast_to(model.x0, (R, N, model.n))
    shr = np.flatnonzero(np.array(model.shared, dtype=bool))
    if shr.size and not np.array_equal(x_init[..., shr], np.broadcast_to(model.x0[shr], (R, N, shr.size))):
        raise SimulationError("noise: field 'x_init': shared states must start at x0 for every agent")
    return SimulationNoise(dW=dW, dW0=dW0, x_init=x_init)


# --------------------------------------------------------------------------- output store
class _Store:
    """Per-replicate outputs of one superblock of replicates."""

    def __init__(self, plan, count, keep_final):
        self.grid = np.zeros((count, plan.S_, plan.grid_width))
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


# --------------------------------------------------------------------------- single-chunk driver
def _run_batch(plan, streams_of, lo, hi, store, s_lo, tick):
    """Replicates ``lo .. hi-1`` (local indices), whole, in lockstep, in one thread."""
    Rb = hi - lo
    N, no, n, K = plan.N, plan.no, plan.n, plan.K
    nb = N - 1
    kb = int(min(K, max(1, _BUFFER // (Rb * max(1, N * plan.qo)))))
    x = np.empty((Rb, nb, no))
    y = np.empty((Rb, nb if plan.coupling else 0, no))
    st = np.zeros((Rb, plan.state_width))
    work = np.zeros((Rb, plan.work_width))
    part = np.zeros((Rb, plan.nchunks, plan.P))
    streams = streams_of(lo, hi)
    zi = np.empty((Rb, N, plan.r0))
    for j, stream in enumerate(streams):
        for c, (a, b) in enumerate(plan.bounds):
            stream.init(c, zi[j, a:b])
    kn.init_block(zi, plan.init_mean, plan.init_F, plan.x0, plan.own, plan.coupling, plan.chunk_rows, x, y, st, part)
    del zi
    z = np.empty((Rb, kb, N, plan.qo))
    dW0 = np.zeros((Rb, kb, plan.q0e))
    a, b = lo - s_lo, hi - s_lo
    for i0 in range(0, K, kb):
        i1 = min(K, i0 + kb)
        for j, stream in enumerate(streams):
            if plan.nchunks == 1:
                stream.own_noise(0, i0, z[j, :i1 - i0])
            else:  # each chunk's stream, step by step
                for k in range(i1 - i0):
                    for c, (ca, cb) in enumerate(plan.bounds):
                        stream.own_noise(c, i0 + k, z[j, k:k + 1, ca:cb])
            stream.common(i0, dW0[j, :i1 - i0])
        kn.run_block(i0, i1, K, plan.dt, float(N), plan.own, plan.shr, plan.mats, plan.dims, plan.pw, plan.Phi,
                     plan.Phiy, plan.gains, plan.H, plan.save_slot, plan.coupling, plan.chunk_rows, z, dW0, x, y, st,
                     work, part, store.grid[a:b], store.scalars[a:b], store.status[a:b])
        tick(Rb * (i1 - i0))
    if store.final is not None:
        _final_states(plan, st[:, :n], x, store.final[a:b])
        if store.final_twin is not None:
            _final_states(plan, st[:, n:2 * n], y, store.final_twin[a:b])


# --------------------------------------------------------------------------- chunked driver
#: Steps per call of the compiled chunk-parallel driver (between progress ticks).
_STEPS_PER_CALL = 8


def _run_chunked(plan, streams, r_local, store, threads, tick):
    """One replicate with several agent chunks, each step split over the chunks in numba
    (:func:`beamswarm.engine._kernels.run_chunked`); only random streams (injected noise runs whole)."""
    N, no, n, K = plan.N, plan.no, plan.n, plan.K
    coupling = plan.coupling
    x = np.empty((1, N - 1, no))
    y = np.empty((1, N - 1 if coupling else 0, no))
    st = np.zeros((1, plan.state_width))
    work = np.zeros((1, plan.work_width))
    part = np.zeros((1, plan.nchunks, plan.P))
    z0 = np.zeros((1, 1, 1, plan.qo))
    dW0 = np.zeros((1, 1, plan.q0e))
    G = min(threads, plan.nchunks)
    groups = np.array([g * plan.nchunks // G for g in range(G + 1)], dtype=np.int64)
    states = np.ascontiguousarray(streams.own)
    common = streams.common_state if streams.common_state is not None else np.zeros(4, dtype=np.uint64)
    grid, scalars = store.grid[r_local:r_local + 1], store.scalars[r_local:r_local + 1]
    status = store.status[r_local:r_local + 1]
    previous = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    try:
        bufs = np.empty((G, CHUNK * max(plan.r0, 1)))
        zi0 = np.zeros((1, plan.r0))
        kn.init_chunked(N, groups, states, plan.r0, plan.init_mean, plan.init_F, plan.x0, plan.own, coupling,
                        plan.chunk_rows, bufs, zi0, x, y, st, part)
        bufs = np.empty((G, CHUNK * plan.qo))
        for i0 in range(0, K, _STEPS_PER_CALL):
            i1 = min(K, i0 + _STEPS_PER_CALL)
            kn.run_chunked(i0, i1, K, plan.dt, float(N), plan.own, plan.shr, plan.mats, plan.dims, plan.pw, plan.Phi,
                           plan.Phiy, plan.gains, plan.H, plan.save_slot, coupling, plan.chunk_rows, groups, states,
                           common, bufs, z0, dW0, x, y, st, work, part, grid, scalars, status)
            tick(i1 - i0)
            if status[0] >= 0:
                return
    finally:
        numba.set_num_threads(previous)
    if store.final is not None:
        _final_states(plan, st[:, :n], x, store.final[r_local:r_local + 1])
        if store.final_twin is not None:
            _final_states(plan, st[:, n:2 * n], y, store.final_twin[r_local:r_local + 1])


# --------------------------------------------------------------------------- public entry point
def simulate(model, policy, *, n_agents, replicates, steps=None, rng=None, threads=1, deviator=None,
             coupling=False, save_every=None, noise=None, replicate_offset=0, progress=False,
             return_final_states=False) -> SimulationResult:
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
        Euler steps ``K`` on ``[0, T]`` (default :data:`DEFAULT_STEPS`).
    rng : None, int or numpy.random.Generator
        Seed (SPEC 7); the integer seed used is recorded in the result.
    threads : int
        Worker threads; results are bitwise identical for any thread count.
    deviator : AffinePolicy or str, optional
        A different feedback for agent 0 (the others keep ``policy``).
    coupling : bool
        Also simulate every agent's mean field twin (synchronous coupling) and report the
        propagation-of-chaos distance and the pathwise cost gap.
    save_every : int, optional
        Save-grid spacing in steps (default ``max(1, steps // 50)``); ``0`` and ``T`` are
        always on the grid.
    noise : SimulationNoise or dict, optional
        Given increments ``dW (R, K, N, q)``, ``dW0 (R, K, q0)`` and initial states
        ``x_init (R, N, n)``; then no random numbers are drawn.
    replicate_offset : int
        Global index of this call's first replicate (it selects the random streams), so that
        ``[0, R)`` in one call equals ``[0, R/2)`` and ``[R/2, R)`` in two; join them with
        :func:`concat_results`.
    progress : bool
        Show a tqdm progress bar (only when stderr is a terminal).
    return_final_states : bool
        Keep every agent's state at ``T`` (and its twin's), ``(R, N, n)``; for small runs.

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
    K = DEFAULT_STEPS if steps is None else _count("steps", steps, 1)
    threads = _count("threads", threads, 1)
    offset = _count("replicate_offset", replicate_offset, 0)
    every = max(1, K // 50) if save_every is None else _count("save_every", save_every, 1)
    policy = resolve_policy(model, policy, "policy")
    deviator = None if deviator is None else resolve_policy(model, deviator, "deviator")
    injected = noise is not None
    if injected:
        noise = _check_noise(noise, model, R, K, N)
        seed = None
    else:
        seed = resolve_seed(rng)
    if return_final_states and R * N * model.n > 2 ** 27:
        raise SimulationError(
            f"return_final_states: {R} x {N} x {model.n} states are too many to keep (limit 2**27 values)"
        )
    plan = _Plan(model, policy, deviator, N, K, every, coupling, injected)
    t_start = time.perf_counter()

    def streams_of(lo, hi):
        """The streams of the local replicates ``lo .. hi-1``."""
        if injected:
            return [_InjectedStreams(plan, noise, r) for r in range(lo, hi)]
        return _RandomStreams.block(plan, seed, offset + lo, hi - lo)

    S = plan.S_
    keep_paths = R * S * plan.grid_width <= _PATH_LIMIT
    block = R if keep_paths else max(1, _PATH_LIMIT // (S * plan.grid_width))
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=R * K, unit="step", desc=f"simulate N={N}", file=sys.stderr)
    tick = bar.update if bar is not None else (lambda count: None)
    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    stores = []
    sums = None
    try:
        for s_lo in range(0, R, block):
            s_hi = min(R, s_lo + block)
            store = _Store(plan, s_hi - s_lo, return_final_states)
            if plan.nchunks == 1 or s_hi - s_lo >= 4 * threads or injected:
                _run_replicates(plan, streams_of, s_lo, s_hi, store, pool, threads, tick)
            else:
                for r in range(s_lo, s_hi):
                    _run_chunked(plan, streams_of(r, r + 1)[0], r - s_lo, store, threads, tick)
                    if store.status[r - s_lo] >= 0:
                        break
            _check_status(plan, store, s_lo + offset)
            arrays = store.grid_arrays(plan.n)
            store.mean_path, store.theta_sq, store.power, store.chaos, store.limit = arrays
            part_sums = grid_sums(*arrays[:3], arrays[3] if coupling else None)
            store.mean_T = np.ascontiguousarray(store.grid[:, -1, :plan.n])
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
    mean_sum, outer_sum, tsq_sum, pw_sum, ch_sum = sums
    mean_avg = mean_sum / R
    return SimulationResult(
        policy=plan.policy_name,
        deviator=plan.deviator_name,
        n_agents=N,
        replicates=R,
        replicate_offset=offset,
        steps=K,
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
        theta_sq_mean=tsq_sum / R,
        power_mean=pw_sum / R,
        mean_paths=cat("mean_path") if keep_paths else None,
        theta_sq_paths=cat("theta_sq") if keep_paths else None,
        power_paths=cat("power") if keep_paths else None,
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
        agent_steps_per_s=N * R * K / wall if wall > 0 else float("inf"),
    )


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


def _check_status(plan, store, first_global):
    bad = np.flatnonzero(store.status >= 0)
    if bad.size:
        j = int(bad[0])
        i = int(store.status[j])
        raise SimulationError(
            f"state overflowed at step {i} (t={i * plan.dt:.6g}) in replicate {first_global + j}: "
            f"the closed loop is unstable; reduce T or the step"
        )
    finite = np.all(np.isfinite(store.scalars), axis=1)
    if not np.all(finite):
        j = int(np.flatnonzero(~finite)[0])
        raise SimulationError(
            f"cost overflowed in replicate {first_global + j}: the closed loop is unstable; reduce T or the step"
        )
