"""Numba kernels of the Monte Carlo engine (private: arrays and scalars in, preallocated out).

Modules: :mod:`.layout` (offsets, widths, the named tuples), :mod:`.fastexp` (the power
factor's exponential), :mod:`.bulk` (passes over the bulk agents), :mod:`.replicate` (the
replicate-level halves of a step, the terminal step) and :mod:`.drivers` (the entry points).
Every kernel is compiled by :func:`beamswarm.engine._jit.kernel` (cached, ``nogil``).

Conventions
-----------
The state of an agent splits into its *own* components (indices ``own``, ``no`` of them) and
the *shared* components (indices ``shr``), which are one process per replicate (the shared line
of sight). Agent 0 is carried separately as a full state vector ``xa`` because it may play a
deviating feedback; its shared components *are* the replicate's shared state. Agents
``1..N-1`` (the *bulk*) are the rows of ``x`` (own components only) and enter the mean, the
cost and the statistics through shifted moments

.. math::

    S_1 = \\sum_{k \\ge 1} (x^k - r), \\qquad S_2 = \\sum_{k \\ge 1} (x^k - r)(x^k - r)',

with the shift ``r`` the bulk mean of the previous step. Every quantity the engine reports is
an affine or quadratic function of one agent's state given the replicate's sums, so its sum
over the bulk is exact in these moments,

.. math::

    \\sum_k (M e_k + b)' W (M e_k + b) = \\operatorname{tr}(M'WM S_2) + 2 b'WM S_1 + N_b\\, b'Wb,

and the shift keeps that formula free of cancellation. Only the attenuation factor (not
quadratic) needs a per-agent pass, at save times.

The bulk update is the Euler-Maruyama step written as an affine map of the agent's own state,
``x' = Phi x + c + D_o z`` with ``Phi = I + dt (A - B K - (Gamma - B L)/(N-1))_oo`` precomputed
per step and ``c`` the drift at ``x_o = 0`` (it carries the running sum, the shared state and
the common noise), computed once per replicate and step.

Kernel contract
---------------
A kernel takes three named tuples (:mod:`.layout`) and a few named scalars and arrays:
``model`` (:class:`~.layout.Model`: the padded model matrices, own/shared indices, sizes),
``plan`` (:class:`~.layout.Plan`: the time grid, the sampled gains, the per-step update and
cost matrices, the save grid, the agent chunks) and ``batch`` (:class:`~.layout.Batch`: the
state and outputs of a batch of replicates). It writes only into ``batch`` (and given draw
buffers), allocates nothing that outlives it, holds no Python objects or globals (read-only
tables aside), and ``step`` always means an Euler step index ``0 <= step < plan.n_steps``.

Packed arrays, offsets and batches
----------------------------------
In compiled code every array view, and every array passed to a function, costs reference
counting (atomic operations) that the compiler does not always remove; per replicate and step
that would cost more than the arithmetic for small N. So the replicate-level code works on a
few packed arrays addressed by integer offsets (a vector is an ``(array, offset)`` pair
meaning ``array[r, offset:]``), creates no views, and every kernel loops over a batch of
replicates ``r0..r1-1`` itself, so that entering it costs once per step and batch. The arrays:

``Model.mats`` (13, W, W)
    model matrices, zero padded, indexed by the ``MAT_*`` constants (``D0`` and ``Do`` already
    scaled for standard-normal or for given increments);
``Plan.gains`` (n_steps, 2, m, 2n+1)
    ``[K | L | k]`` of the policy (``[:, 0]``) and of agent 0 (``[:, 1]``) at ``t_i``;
``Batch.st`` (replicates, 3n + 4no + 2no^2 + 4)
    ``xa, ya, mf`` (agent 0, its twin, the mean field limit), ``ref, S1, S2`` (bulk moments),
    ``refy, T1, T2`` (the twins' moments), ``acc`` (bulk cost sum, agent 0's cost, the twins'
    bulk cost sum, agent 0's twin's cost); offsets from :func:`~.layout.st_offsets`;
``Batch.work`` (replicates, 4no + n + p)
    between the two halves of a step: ``c, cy, ref', refy'`` (bulk update and next shifts),
    agent 0's leave-one-out mean and the shared part of theta;
``Batch.grid`` (replicates, S, 2n+3)
    save-grid rows ``[mean (n), mean |theta|^2, mean power, chaos, limit mean m (n)]`` (``m``
    only with coupling);
``Batch.part`` (replicates, chunks, 2no + 2no^2 + 3)
    each chunk's partial sums ``[S1, S2, T1, T2, power, chaos, overflow]``, combined in chunk
    order so results do not depend on how chunks are spread over threads;
``Batch.totals`` (replicates, 3)
    the combined bulk power, chaos and overflow flag of the step;
``Plan.H`` (n_steps+1, 2, no, no)
    the quadratic part of the bulk's stage cost per step (``[:, 0]`` the agents, ``[:, 1]`` the
    twins; row ``n_steps`` the terminal cost), see :func:`.replicate._bulk_cost`;
``Batch.vec`` (replicates, 8 W)
    scratch vectors, ``V_*`` times ``W = Model.width`` their offsets.
"""

from .bulk import pass_spec
from .drivers import (PIECE, draw_initial, init_block, init_chunked, init_chunked_serial, run_block, run_chunked,
                      run_chunked_serial)
from .layout import (MAT_A, MAT_B, MAT_C, MAT_D0, MAT_DO, MAT_GAMMA, MAT_Q, MAT_Q_T, MAT_QBAR, MAT_QBAR_T, MAT_R,
                     MAT_S, MAT_S_T, N_MATS, N_SCALARS, OVERFLOW, Batch, ChunkStreams, Model, Plan, new_batch,
                     part_width, scratch_width, state_width, work_width)

__all__ = ["pass_spec", "PIECE", "draw_initial", "init_block", "init_chunked", "init_chunked_serial", "run_block", "run_chunked", "run_chunked_serial", "Batch", "ChunkStreams", "Model", "Plan",
           "new_batch", "part_width", "scratch_width", "state_width", "work_width", "OVERFLOW", "N_MATS",
           "N_SCALARS", "MAT_A", "MAT_B", "MAT_C", "MAT_D0", "MAT_DO", "MAT_GAMMA", "MAT_Q", "MAT_Q_T", "MAT_QBAR",
           "MAT_QBAR_T", "MAT_R", "MAT_S", "MAT_S_T"]
