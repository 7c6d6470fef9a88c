"""Layout of the engine's packed arrays: offsets, widths, index constants and the named
tuples every kernel takes (see :mod:`beamswarm.engine._kernels` for the conventions)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import kernel

#: A state component beyond this magnitude (or not finite) counts as an overflow.
OVERFLOW = 1e150
HALF_OVERFLOW = 0.5 * OVERFLOW

# model matrices, the leading index of ``Model.mats``
MAT_A, MAT_B, MAT_GAMMA, MAT_Q, MAT_R, MAT_QBAR, MAT_S, MAT_Q_T, MAT_QBAR_T, MAT_S_T, MAT_C, MAT_D0, MAT_DO = range(13)
N_MATS = 13
#: The running and the terminal stage cost's matrices ``(Q, R, Qbar, S)`` (``R`` unused at T).
RUNNING_COST = (MAT_Q, MAT_R, MAT_QBAR, MAT_S)
TERMINAL_COST = (MAT_Q_T, MAT_R, MAT_QBAR_T, MAT_S_T)
#: Per-replicate scalars written at T: cost, cost of agent 0, twin cost, agent 0's twin cost, chaos.
N_SCALARS = 5
# scratch vectors (each ``Model.width`` long, side by side in a row of ``Batch.vec``)
V_XR, V_XBR, V_TMP, V_BU, V_BD, V_NOISE, V_OWN_NOISE, V_ZERO = range(8)
N_VEC = 8
# the bulk's totals of one step (``Batch.totals``): sum of exp(-pw |theta|^2), of |x - y|^2, overflow flag
TOTAL_POWER, TOTAL_CHAOS, TOTAL_OVERFLOW = range(3)
N_TOTALS = 3


def state_width(n: int, no: int) -> int:
    """Length of a row of ``Batch.st``."""
    return 3 * n + 4 * no + 2 * no * no + 4


def work_width(n: int, no: int, p: int) -> int:
    """Length of a row of ``Batch.work``."""
    return 4 * no + n + p


def part_width(no: int) -> int:
    """Length of one chunk's row of partial sums."""
    return 2 * no + 2 * no * no + 3


def scratch_width(n: int, m: int, p: int) -> int:
    """Length of one scratch vector (``Model.width``): every state, control or output vector fits."""
    return max(n, m, p, 1)


@kernel
def st_offsets(n, no):
    """Offsets of ``xa, ya, mf, ref, S1, S2, refy, T1, T2, acc`` in a row of ``st``."""
    q = no * no
    o = 3 * n
    return 0, n, 2 * n, o, o + no, o + 2 * no, o + 2 * no + q, o + 3 * no + q, o + 4 * no + q, o + 4 * no + 2 * q


@kernel
def work_offsets(n, no):
    """Offsets of ``c, cy, ref', refy', xbar0, theta_c`` in a row of ``work``."""
    return 0, no, 2 * no, 3 * no, 4 * no, 4 * no + n


@kernel
def part_offsets(no):
    """Offsets of ``S1, S2, T1, T2, power, chaos, overflow`` in a chunk's row of ``part``."""
    q = no * no
    return 0, no, no + q, 2 * no + q, 2 * no + 2 * q, 2 * no + 2 * q + 1, 2 * no + 2 * q + 2


class Model(NamedTuple):
    """The model as the kernels see it (fixed for a run)."""

    mats: np.ndarray  #: (N_MATS, W, W) model matrices, zero padded, ``MAT_*`` order
    own: np.ndarray  #: int64 (no,) indices of the own state components
    shr: np.ndarray  #: int64 indices of the shared components
    x0: np.ndarray  #: (n,) initial state
    n: int  #: states
    m: int  #: controls
    p: int  #: outputs (rows of C)
    q0: int  #: common noise columns (those that act)
    qo: int  #: own noise columns (those that reach the own states)
    pw: float  #: ``2 / divergence^2``, the power factor is ``exp(-pw |theta|^2)``
    width: int  #: length of a scratch vector, :func:`scratch_width`


class Plan(NamedTuple):
    """The time grid, the feedback and the agent chunks of a run (fixed for a run)."""

    dt: float
    n_agents: float  #: N (a float: it divides)
    n_steps: int  #: Euler steps on [0, T]
    coupling: bool  #: also step the mean field twins
    gains: np.ndarray  #: (n_steps, 2, m, 2n+1) ``[K | L | k]``, ``[:, 0]`` the policy, ``[:, 1]`` agent 0's
    Phi: np.ndarray  #: (n_steps, no, no) bulk update matrix
    Phiy: np.ndarray  #: (n_steps, no, no) twins' update matrix
    H: np.ndarray  #: (n_steps + 1, 2, no, no) quadratic part of the bulk's stage cost
    save_slot: np.ndarray  #: int64 (n_steps + 1,) save-grid row of each step, -1 if none
    chunk_rows: np.ndarray  #: int64 (chunks + 1,) chunk ``c`` is bulk rows ``chunk_rows[c] .. chunk_rows[c+1]-1``
    #: (n_steps, N_MATS, W, W) the model matrices at ``t_i`` for time-varying coefficients (terminal
    #: weights at T); no rows for a constant model, which reads ``Model.mats`` (:func:`step_mats`)
    mats: np.ndarray = np.zeros((0, N_MATS, 1, 1))


@kernel
def step_mats(model, plan, step):
    """The padded model matrices of Euler step ``step``: ``plan.mats[step]`` when the coefficients
    vary in time, else ``model.mats`` (so a constant model reads exactly today's array)."""
    if plan.mats.shape[0] == 0:
        return model.mats
    return plan.mats[step]


class Batch(NamedTuple):
    """The state and outputs of a batch of replicates (leading axis: replicate)."""

    x: np.ndarray  #: (R, N-1, no) the bulk agents' own components
    y: np.ndarray  #: (R, N-1 or 0, no) their twins (no rows without coupling)
    st: np.ndarray  #: (R, state_width) agent 0, its twin, the limit, the moments, the costs
    work: np.ndarray  #: (R, work_width) between the two halves of a step
    part: np.ndarray  #: (R, chunks, part_width) each chunk's partial sums
    vec: np.ndarray  #: (R, N_VEC * width) scratch vectors
    totals: np.ndarray  #: (R, N_TOTALS) the bulk's power, chaos and overflow flag of a step
    grid: np.ndarray  #: (R, S, 2n+3) save-grid rows
    scalars: np.ndarray  #: (R, N_SCALARS) per-replicate results at T
    status: np.ndarray  #: int64 (R,) -1 while running, else the step whose state overflowed


def new_batch(replicates, n_bulk, no, coupling, chunks, n, m, p, grid, scalars, status) -> Batch:
    """Zeroed work arrays for ``replicates`` replicates writing into ``grid, scalars, status``."""
    return Batch(x=np.empty((replicates, n_bulk, no)), y=np.empty((replicates, n_bulk if coupling else 0, no)),
                 st=np.zeros((replicates, state_width(n, no))), work=np.zeros((replicates, work_width(n, no, p))),
                 part=np.zeros((replicates, chunks, part_width(no))),
                 vec=np.zeros((replicates, N_VEC * scratch_width(n, m, p))), totals=np.zeros((replicates, N_TOTALS)),
                 grid=grid, scalars=scalars, status=status)


class ChunkStreams(NamedTuple):
    """The random streams of one replicate run chunk-parallel, and their buffers."""

    groups: np.ndarray  #: int64 (G + 1,) group ``g`` (one thread) is chunks ``groups[g] .. groups[g+1]-1``
    states: np.ndarray  #: uint64 (chunks, 4) each chunk's SFC64 state
    common: np.ndarray  #: uint64 (4,) the common noise's state (drawn from only if ``Model.q0 > 0``)
    bufs: np.ndarray  #: (G, PIECE qo) group ``g``'s draws of one piece of a chunk (graph path: (G, CHUNK qo))
    z0: np.ndarray  #: (1, 1, 1, qo) agent 0's own draws of the step
    dW0: np.ndarray  #: (1, 1, q0) the common draws of the step
