"""Numba kernels of the Monte Carlo engine (private: arrays and scalars in, preallocated out).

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

Packed arrays, offsets and batches
----------------------------------
In compiled code every array view, and every array passed to a function, costs reference
counting (atomic operations) that the compiler does not always remove; per replicate and step
that would cost more than the arithmetic for small N. So the replicate-level code works on a
few packed arrays addressed by integer offsets (a vector is an ``(array, offset)`` pair
meaning ``array[r, offset:]``), creates no views, and every kernel loops over a batch of
replicates ``r0..r1-1`` itself, so that entering it costs once per step and batch. The arrays:

``mats`` (13, W, W)
    model matrices, zero padded, indexed by the ``MAT_*`` constants (``D0`` and ``Do`` already
    scaled for standard-normal or for given increments);
``dims`` int (5,)
    ``n, m, p, q0, qo`` (states, controls, outputs, common and own noise columns);
``gains`` (K, 2, m, 2n+1)
    ``[K | L | k]`` of the policy (``[:, 0]``) and of agent 0 (``[:, 1]``) at ``t_i``;
``st`` (replicates, 3n + 4no + 2no^2 + 4)
    ``xa, ya, mf`` (agent 0, its twin, the mean field limit), ``ref, S1, S2`` (bulk moments),
    ``refy, T1, T2`` (the twins' moments), ``acc`` (bulk cost sum, agent 0's cost, the twins'
    bulk cost sum, agent 0's twin's cost); offsets from :func:`_st_offsets`;
``work`` (replicates, 4no + n + p)
    between the two halves of a step: ``c, cy, ref', refy'`` (bulk update and next shifts),
    agent 0's leave-one-out mean and the shared part of theta;
``grid`` (replicates, S, 2n+3)
    save-grid rows ``[mean (n), mean |theta|^2, mean power, chaos, limit mean m (n)]`` (``m``
    only with coupling);
``part`` (replicates, chunks, 2no + 2no^2 + 3)
    each chunk's partial sums ``[S1, S2, T1, T2, power, chaos, overflow]``, combined in chunk
    order so results do not depend on how chunks are spread over threads;
``H`` (K+1, 2, no, no)
    the quadratic part of the bulk's stage cost per step (``[:, 0]`` the agents, ``[:, 1]`` the
    twins; row ``K`` the terminal cost), see :func:`_bulk_cost`;
``vec`` (replicates, 9 W)
    scratch vectors, ``V_*`` times ``W`` their offsets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._normal import _FI, _KI, _WI, _fill
from ._rng import CHUNK

#: A state component beyond this magnitude (or not finite) counts as an overflow.
OVERFLOW = 1e150
_HALF_OVERFLOW = 0.5 * OVERFLOW

MAT_A, MAT_B, MAT_GAMMA, MAT_Q, MAT_R, MAT_QBAR, MAT_S, MAT_Q_T, MAT_QBAR_T, MAT_S_T, MAT_C, MAT_D0, MAT_DO = range(13)
N_MATS = 13
DIM_N, DIM_M, DIM_P, DIM_Q0, DIM_QO = range(5)
#: Per-replicate scalars written at T: cost, cost of agent 0, twin cost, agent 0's twin cost, chaos.
N_SCALARS = 5
# scratch vectors (each W long, side by side in a row of ``vec``)
V_XR, V_XBR, V_TMP, V_BU, V_BD, V_NOISE, V_OWN_NOISE, V_ZERO, V_COMB = range(9)
N_VEC = 9


def state_width(n: int, no: int) -> int:
    return 3 * n + 4 * no + 2 * no * no + 4


def work_width(n: int, no: int, p: int) -> int:
    return 4 * no + n + p


def part_width(no: int) -> int:
    """Length of one chunk's row of partial sums."""
    return 2 * no + 2 * no * no + 3


_JIT = dict(cache=True, nogil=True)


@njit(**_JIT)
def _st_offsets(n, no):
    """Offsets of ``xa, ya, mf, ref, S1, S2, refy, T1, T2, acc`` in a row of ``st``."""
    q = no * no
    o = 3 * n
    return 0, n, 2 * n, o, o + no, o + 2 * no, o + 2 * no + q, o + 3 * no + q, o + 4 * no + q, o + 4 * no + 2 * q


@njit(**_JIT)
def _work_offsets(n, no):
    """Offsets of ``c, cy, ref', refy', xbar0, theta_c`` in a row of ``work``."""
    return 0, no, 2 * no, 3 * no, 4 * no, 4 * no + n


# --------------------------------------------------------------------------- small helpers
# Every replicate-level helper loops over the replicates r0..r1-1 itself (skipping those with
# status >= 0), so that entering it costs once per step and batch, not once per replicate.
# Vectors are (array, offset) pairs addressing array[r, offset:offset + length].

@njit(**_JIT)
def _drift(mats, gains, i, who, n, m, xv, xo, bv, bo, out, oo, r0, r1, status):
    """``out[r, oo:oo+n] = A x + B u + Gamma xbar``, ``u = -K x - L xbar - k`` (gains ``who``),
    with ``x = xv[r, xo:xo+n]`` and ``xbar = bv[r, bo:bo+n]``."""
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for a in range(n):
            out[r, oo + a] = 0.0
        for j in range(m):
            u = -gains[i, who, j, 2 * n]
            for l in range(n):
                u -= gains[i, who, j, l] * xv[r, xo + l] + gains[i, who, j, n + l] * bv[r, bo + l]
            for a in range(n):
                out[r, oo + a] += mats[MAT_B, a, j] * u
        for a in range(n):
            acc = out[r, oo + a]
            for l in range(n):
                acc += mats[MAT_A, a, l] * xv[r, xo + l] + mats[MAT_GAMMA, a, l] * bv[r, bo + l]
            out[r, oo + a] = acc


@njit(**_JIT)
def _agent_cost(mats, iq, ir, iqb, isg, gains, i, n, m, with_control, xv, xo, bv, bo, vec, acc, ao, scale, r0, r1,
                status):
    """``acc[r, ao] += scale (x'Qx + u'Ru + (x - S xbar)'Qbar(x - S xbar))`` for agent 0
    (matrices ``mats[iq]``...; ``u`` with agent 0's gains at step ``i``, only ``with_control``)."""
    w = vec.shape[1] // N_VEC
    t = V_TMP * w
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        c = 0.0
        for a in range(n):
            for b in range(n):
                c += mats[iq, a, b] * xv[r, xo + a] * xv[r, xo + b]
        for a in range(n):
            d = xv[r, xo + a]
            for b in range(n):
                d -= mats[isg, a, b] * bv[r, bo + b]
            vec[r, t + a] = d
        for a in range(n):
            for b in range(n):
                c += mats[iqb, a, b] * vec[r, t + a] * vec[r, t + b]
        if with_control:
            for j in range(m):
                u = -gains[i, 1, j, 2 * n]
                for l in range(n):
                    u -= gains[i, 1, j, l] * xv[r, xo + l] + gains[i, 1, j, n + l] * bv[r, bo + l]
                vec[r, t + j] = u
            for a in range(m):
                for b in range(m):
                    c += mats[ir, a, b] * vec[r, t + a] * vec[r, t + b]
        acc[r, ao] += scale * c


@njit(**_JIT)
def _bulk_cost(own, mats, iq, ir, iqb, isg, gains, i, n, m, with_control, slope, bv, bo, st, o1, o2, nb, H, hi, hw,
               vec, ao, scale, r0, r1, status):
    """``st[r, ao] += scale *`` (sum over the bulk of the stage cost).

    A bulk agent has ``x^k = xr + E e_k`` (``xr`` in ``vec``, ``E`` embeds the own components)
    and ``xbar^{-k} = xbar_r + slope E e_k`` with ``xbar_r = bv[r, bo:bo+n]`` (``slope =
    -1/(N-1)`` for the leave-one-out mean, 0 for the mean field), so every term is
    ``(M e + b)' W (M e + b)`` and its bulk sum is ``tr(H S2) + 2 g'S1 + N_b b'Wb`` with the
    per-step matrix ``H = sum M'WM = H[hi, hw]`` precomputed and ``g = sum M'W b``; moments
    ``S1, S2`` at ``st[r, o1]``, ``st[r, o2]`` (flat).
    """
    no = own.shape[0]
    w = vec.shape[1] // N_VEC
    xr, bd, bu, qx, qd, ru = V_XR * w, V_BD * w, V_BU * w, V_NOISE * w, V_OWN_NOISE * w, V_ZERO * w
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        total = 0.0
        for j in range(no):
            for l in range(no):
                total += H[hi, hw, j, l] * st[r, o2 + j * no + l]
        # b vectors: bd = xr - S xbar_r, bu = -K xr - L xbar_r - k, and W b
        for a in range(n):
            d = vec[r, xr + a]
            for l in range(n):
                d -= mats[isg, a, l] * bv[r, bo + l]
            vec[r, bd + a] = d
        const = 0.0
        for a in range(n):
            s1 = 0.0
            s2 = 0.0
            for b in range(n):
                s1 += mats[iq, a, b] * vec[r, xr + b]
                s2 += mats[iqb, a, b] * vec[r, bd + b]
            vec[r, qx + a] = s1
            vec[r, qd + a] = s2
            const += vec[r, xr + a] * s1 + vec[r, bd + a] * s2
        if with_control:
            for j in range(m):
                u = -gains[i, 0, j, 2 * n]
                for l in range(n):
                    u -= gains[i, 0, j, l] * vec[r, xr + l] + gains[i, 0, j, n + l] * bv[r, bo + l]
                vec[r, bu + j] = u
            for a in range(m):
                s1 = 0.0
                for b in range(m):
                    s1 += mats[ir, a, b] * vec[r, bu + b]
                vec[r, ru + a] = s1
                const += vec[r, bu + a] * s1
        lin = 0.0
        for j in range(no):
            o = own[j]
            g = vec[r, qx + o] + vec[r, qd + o]
            for a in range(n):
                g -= slope * mats[isg, a, o] * vec[r, qd + a]
            if with_control:
                for c in range(m):
                    g -= (gains[i, 0, c, o] + slope * gains[i, 0, c, n + o]) * vec[r, ru + c]
            lin += g * st[r, o1 + j]
        st[r, ao] += scale * (total + 2.0 * lin + nb * const)


@njit(**_JIT)
def _set_own(own, dst, do, src, so, r0, r1, status):
    """``dst[r, do + own[j]] = src[r, so + j]`` (scatter own components)."""
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(own.shape[0]):
            dst[r, do + own[j]] = src[r, so + j]


# --------------------------------------------------------------------------- per-agent passes
@njit(cache=True, nogil=True)
def init_rows(zi, mean_o, F, ref, coupling, x, y, part):
    """Initial own states ``x = mean_o + F z`` of a block of bulk agents, and their moments."""
    nrow, no = x.shape
    r0 = zi.shape[1]
    o2 = no
    o3 = no + no * no
    for j in range(part.shape[0]):
        part[j] = 0.0
    for kk in range(nrow):
        for a in range(no):
            v = mean_o[a]
            for j in range(r0):
                v += F[a, j] * zi[kk, j]
            x[kk, a] = v
            if coupling:
                y[kk, a] = v
        for a in range(no):
            ea = x[kk, a] - ref[a]
            part[a] += ea
            for b in range(no):
                part[o2 + a * no + b] += ea * (x[kk, b] - ref[b])
    if coupling:
        for j in range(no + no * no):
            part[o3 + j] = part[j]


# --------------------------------------------------------------------------- exp and statistics
def _exp_tables():
    """``(hi, lo, inv, T)``: ``ln(2)/64`` split as ``hi + lo`` (``hi`` with 32 significant bits,
    so ``k hi`` is exact for ``|k| < 2**20``), ``64/ln 2``, and ``T[j] = 2**(j/64)`` correctly
    rounded (from 40-digit decimals)."""
    import decimal

    with decimal.localcontext() as ctx:
        ctx.prec = 40
        step = decimal.Decimal(2).ln() / 64
        mant, expo = math.frexp(float(step))
        hi = math.ldexp(math.floor(mant * 2.0 ** 32) / 2.0 ** 32, expo)
        lo = float(step - decimal.Decimal(hi))
        inv = float(1 / step)
        T = np.array([float(decimal.Decimal(2) ** (decimal.Decimal(j) / 64)) for j in range(64)])
    T.setflags(write=False)
    return hi, lo, inv, T


_EXP_HI, _EXP_LO, _EXP_INV, _EXP_T = _exp_tables()
#: ``2**-j`` for ``j = 0 .. 1099`` (subnormal past 1022, zero past 1074).
_POW2 = np.ldexp(1.0, -np.arange(1100))
_POW2.setflags(write=False)
#: Exponents per buffer of the save-time statistics (see :func:`_start_pass`).
_BLOCK = 1024
#: Agents from which a replicate's exponents fill buffers of their own (below: shared buffers).
_OWN_SLAB = 32


@njit(cache=True, nogil=True, fastmath={"contract"})
def exp_nonpositive(buf, m):
    """``buf[:m] <- exp(buf[:m])`` for arguments ``<= 0`` (a loop the compiler vectorizes).

    ``x = (64 k + j) ln(2)/64 + r`` with ``64 k + j = round(64 x / ln 2)``, ``0 <= j < 64``,
    ``|r| <= ln(2)/128`` (exact to about ``1e-20``: ``ln(2)/64`` is split in two parts), then
    ``exp(x) = 2**k T[j] (1 + p(r))`` with ``p`` the Taylor polynomial of ``e^r - 1`` of degree 6
    (truncation below ``4e-20`` relative) and ``2**k`` from a table. Measured: within one ulp
    of numpy's ``exp`` on ``[-700, 0]`` (tests), about 1.5x faster than the libm call here.
    Arguments below ``-745`` (and NaN) give 0 (or the smallest subnormal); positive arguments
    are clipped to 0 (not used: the callers pass ``-pw |theta|^2``).
    """
    for i in range(m):
        x = buf[i]
        x = x if x >= -745.0 else -745.0
        x = x if x <= 0.0 else 0.0
        kf = np.floor(x * _EXP_INV + 0.5)
        r = (x - kf * _EXP_HI) - kf * _EXP_LO
        ki = np.int32(kf)
        j = ki & 63
        k = (ki - j) >> 6
        q = 1.0 / 720.0
        q = q * r + 1.0 / 120.0
        q = q * r + 1.0 / 24.0
        q = q * r + 1.0 / 6.0
        q = q * r + 0.5
        q = q * r + 1.0
        q = q * r
        t = _EXP_T[j]
        buf[i] = (t + t * q) * _POW2[-k]


@njit(**_JIT)
def _start_pass(x, y, r0, r1, lo, hi, own, mats, p, work, pw, coupling, save, part, pc, status):
    """Zero the chunk's row ``part[r, pc]`` of every running replicate and, if ``save``, put
    there ``sum exp(-pw |theta|^2)`` and ``sum |x - y|^2`` over its rows ``lo..hi-1`` of ``x[r]``.

    ``theta = theta_c + C_o x`` (``theta_c`` the shared states' part, in ``work[r]``). Agent
    ``lo + j``'s term goes to partial sum ``j mod 4`` of its replicate, in agent order, and the
    four are added as ``(s0 + s1) + (s2 + s3)``. The exponentials are taken by the vectorized
    :func:`exp_nonpositive`, a buffer of :data:`_BLOCK` at a time: blocks of one replicate when
    it has :data:`_OWN_SLAB` agents or more, else the terms of consecutive replicates share a
    buffer (one call per buffer however few agents each has). Either way each term and each partial sum is the
    same (``exp_nonpositive`` does not depend on an argument's position, tests), so the result
    depends neither on the batch nor on the path.
    """
    no = x.shape[2]
    oth = work.shape[1] - p  # theta_c, the last p entries of a work row (see _work_offsets)
    opw = 2 * no + 2 * no * no
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(part.shape[2]):
            part[r, pc, j] = 0.0
    if not save:
        return
    buf = np.empty(_BLOCK)
    slab = np.empty(_BLOCK)
    slot = np.empty(_BLOCK, dtype=np.int64)  # where each buffered term is summed
    lanes = np.zeros(4 * (r1 - r0))
    fill = 0
    unrolled = p == 1 and no <= 2  # the usual sizes (the same arithmetic as the general loop)
    k0 = mats[MAT_C, 0, own[0]] if unrolled else 0.0
    k1 = mats[MAT_C, 0, own[1]] if unrolled and no == 2 else 0.0
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        t_c = work[r, oth]
        base = 4 * (r - r0)
        if unrolled and hi - lo >= _OWN_SLAB:
            l0 = l1 = l2 = l3 = 0.0
            for b0 in range(lo, hi, _BLOCK):  # b0 - lo is a multiple of 4
                m = min(hi, b0 + _BLOCK) - b0
                xr = x[r, b0:b0 + m]
                if no == 2:
                    for j in range(m):
                        th = t_c
                        th += k0 * xr[j, 0]
                        th += k1 * xr[j, 1]
                        slab[j] = -pw * (th * th)
                else:
                    for j in range(m):
                        th = t_c
                        th += k0 * xr[j, 0]
                        slab[j] = -pw * (th * th)
                exp_nonpositive(slab, m)
                q = m - m % 4
                for j in range(0, q, 4):
                    l0 += slab[j]
                    l1 += slab[j + 1]
                    l2 += slab[j + 2]
                    l3 += slab[j + 3]
                for j in range(q, m):
                    if j % 4 == 0:
                        l0 += slab[j]
                    elif j % 4 == 1:
                        l1 += slab[j]
                    else:
                        l2 += slab[j]
            lanes[base] = l0
            lanes[base + 1] = l1
            lanes[base + 2] = l2
            lanes[base + 3] = l3
        else:
            for kk in range(lo, hi):
                if unrolled:
                    th = t_c
                    th += k0 * x[r, kk, 0]
                    if no == 2:
                        th += k1 * x[r, kk, 1]
                    th2 = th * th
                else:
                    th2 = 0.0
                    for pp in range(p):
                        th = work[r, oth + pp]
                        for a in range(no):
                            th += mats[MAT_C, pp, own[a]] * x[r, kk, a]
                        th2 += th * th
                buf[fill] = -pw * th2
                slot[fill] = base + ((kk - lo) & 3)
                fill += 1
                if fill == _BLOCK:
                    exp_nonpositive(buf, fill)
                    for j in range(fill):
                        lanes[slot[j]] += buf[j]
                    fill = 0
        if coupling:
            chaos = 0.0
            for kk in range(lo, hi):
                for a in range(no):
                    d = x[r, kk, a] - y[r, kk, a]
                    chaos += d * d
            part[r, pc, opw + 1] = chaos
    exp_nonpositive(buf, fill)
    for j in range(fill):
        lanes[slot[j]] += buf[j]
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        b = 4 * (r - r0)
        part[r, pc, opw] = (lanes[b] + lanes[b + 1]) + (lanes[b + 2] + lanes[b + 3])


@njit(**_JIT)
def _any_overflow(x, r, lo, hi):
    """Whether a component of the rows ``lo..hi-1`` of ``x[r]`` is beyond :data:`OVERFLOW` or not finite."""
    for kk in range(lo, hi):
        for a in range(x.shape[2]):
            if not abs(x[r, kk, a]) <= OVERFLOW:
                return True
    return False


@njit(**_JIT)
def _moments_bound(part, pr, pc, o2, no, work, wr, oref):
    """Whether ``sqrt(S2_aa) + |ref_a| <= OVERFLOW / 2`` for every component ``a``, with the
    second moments ``S2`` at ``part[pr, pc, o2:]`` (flat) about ``ref = work[wr, oref:]``.

    Every agent's ``|x_a| <= |x_a - ref_a| + |ref_a| <= sqrt(S2_aa) + |ref_a|``, so this
    clears a chunk of overflow without looking at its agents (the factor 1/2 covers rounding;
    NaN or an infinite sum fails the test).
    """
    for a in range(no):
        if not np.sqrt(part[pr, pc, o2 + a * no + a]) + abs(work[wr, oref + a]) <= _HALF_OVERFLOW:
            return False
    return True


@njit(**_JIT)
def _overflow_flag(x, y, r, lo, hi, part, pr, pc, no, work, wr, oref, orefy, coupling):
    """1.0 if a new state of the chunk overflowed, else 0.0: the moments clear the usual case;
    otherwise the chunk's states are looked at one by one (so the verdict is exact)."""
    o3 = no + no * no
    clear = _moments_bound(part, pr, pc, no, no, work, wr, oref)
    if coupling:
        clear = clear and _moments_bound(part, pr, pc, o3 + no, no, work, wr, orefy)
    return 0.0 if clear else _scan_overflow(x, y, r, lo, hi, coupling)


@njit(**_JIT)
def _scan_overflow(x, y, r, lo, hi, coupling):
    """1.0 if a state of the rows ``lo..hi-1`` of ``x[r]`` (or, with coupling, ``y[r]``) overflowed, else 0.0."""
    return 1.0 if _any_overflow(x, r, lo, hi) or (coupling and _any_overflow(y, r, lo, hi)) else 0.0


@njit(**_JIT)
def _pass_generic(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save,
        part, pc, status):
    """Any sizes; see :func:`chunk_pass` (rows ``lo..hi-1`` of ``x[r]``, noise rows from
    ``z[r, zk, zlo]`` on, coefficients from ``work[r]``, sums into ``part[r, pc]``)."""
    _start_pass(x, y, r0, r1, lo, hi, own, mats, p, work, pw, coupling, save, part, pc, status)
    if not update:
        return
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        no = x.shape[2]
        n = work.shape[1] - 4 * no - p
        oc, ocy, oref, orefy, _oxb, _oth = _work_offsets(n, no)
        o2 = no
        o3 = no + no * no
        o4 = 2 * no + no * no
        opw = 2 * no + 2 * no * no
        xn = np.empty(no)
        yn = np.empty(no)
        for kk in range(lo, hi):
            zz = zlo + kk - lo
            for a in range(no):
                w = 0.0
                if qo > 0:
                    w = mats[MAT_DO, a, 0] * z[r, zk, zz, 0]
                    for j in range(1, qo):
                        w += mats[MAT_DO, a, j] * z[r, zk, zz, j]
                v = work[r, oc + a] + w
                for b in range(no):
                    v += Phi[i, a, b] * x[r, kk, b]
                xn[a] = v
                if coupling:
                    v = work[r, ocy + a] + w
                    for b in range(no):
                        v += Phiy[i, a, b] * y[r, kk, b]
                    yn[a] = v
            for a in range(no):
                x[r, kk, a] = xn[a]
                ea = xn[a] - work[r, oref + a]
                part[r, pc, a] += ea
                for b in range(no):
                    part[r, pc, o2 + a * no + b] += ea * (xn[b] - work[r, oref + b])
            if coupling:
                for a in range(no):
                    y[r, kk, a] = yn[a]
                    ea = yn[a] - work[r, orefy + a]
                    part[r, pc, o3 + a] += ea
                    for b in range(no):
                        part[r, pc, o4 + a * no + b] += ea * (yn[b] - work[r, orefy + b])
        part[r, pc, opw + 2] = _overflow_flag(x, y, r, lo, hi, part, r, pc, no, work, r, oref, orefy, coupling)


@njit(**_JIT)
def _pass_2(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save,
        part, pc, status):
    """The generic pass unrolled for two own components and at most two noise columns.

    Same arithmetic, in the same order, as the generic pass; the coefficients live in registers
    (``S2`` is symmetric: its off-diagonal sum is formed once, bitwise the generic pass's two).
    """
    _start_pass(x, y, r0, r1, lo, hi, own, mats, p, work, pw, coupling, save, part, pc, status)
    if not update:
        return
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        n = work.shape[1] - 8 - p
        oc, ocy, oref, orefy, _oxb, _oth = _work_offsets(n, 2)
        p00, p01, p10, p11 = Phi[i, 0, 0], Phi[i, 0, 1], Phi[i, 1, 0], Phi[i, 1, 1]
        c0, c1 = work[r, oc], work[r, oc + 1]
        sh0, sh1 = work[r, oref], work[r, oref + 1]
        d00, d10 = mats[MAT_DO, 0, 0], mats[MAT_DO, 1, 0]
        d01, d11 = mats[MAT_DO, 0, 1], mats[MAT_DO, 1, 1]
        xr = x[r, lo:hi]
        zr = z[r, zk, zlo:zlo + hi - lo]
        s0 = s1 = s00 = s01 = s11 = 0.0
        t0 = t1 = t00 = t01 = t11 = 0.0
        q00, q01, q10, q11 = Phiy[i, 0, 0], Phiy[i, 0, 1], Phiy[i, 1, 0], Phiy[i, 1, 1]
        e0_, e1_ = work[r, ocy], work[r, ocy + 1]
        u0, u1 = work[r, orefy], work[r, orefy + 1]
        yr = y[r, lo:hi]  # no rows without coupling
        for kk in range(hi - lo):
            w0 = 0.0
            w1 = 0.0
            if qo >= 1:
                g = zr[kk, 0]
                w0 = d00 * g
                w1 = d10 * g
            if qo == 2:
                h = zr[kk, 1]
                w0 += d01 * h
                w1 += d11 * h
            a0 = xr[kk, 0]
            a1 = xr[kk, 1]
            v0 = c0 + w0
            v0 += p00 * a0
            v0 += p01 * a1
            v1 = c1 + w1
            v1 += p10 * a0
            v1 += p11 * a1
            xr[kk, 0] = v0
            xr[kk, 1] = v1
            e0 = v0 - sh0
            e1 = v1 - sh1
            s0 += e0
            s00 += e0 * e0
            s01 += e0 * e1
            s1 += e1
            s11 += e1 * e1
            if coupling:
                b0 = yr[kk, 0]
                b1 = yr[kk, 1]
                v0 = e0_ + w0
                v0 += q00 * b0
                v0 += q01 * b1
                v1 = e1_ + w1
                v1 += q10 * b0
                v1 += q11 * b1
                yr[kk, 0] = v0
                yr[kk, 1] = v1
                e0 = v0 - u0
                e1 = v1 - u1
                t0 += e0
                t00 += e0 * e0
                t01 += e0 * e1
                t1 += e1
                t11 += e1 * e1
        part[r, pc, 0] = s0
        part[r, pc, 1] = s1
        part[r, pc, 2] = s00
        part[r, pc, 3] = s01
        part[r, pc, 4] = s01
        part[r, pc, 5] = s11
        part[r, pc, 6] = t0
        part[r, pc, 7] = t1
        part[r, pc, 8] = t00
        part[r, pc, 9] = t01
        part[r, pc, 10] = t01
        part[r, pc, 11] = t11
        # the moments clear the chunk (as _moments_bound, inline: no call per replicate)
        clear = (np.sqrt(s00) + abs(sh0) <= _HALF_OVERFLOW and np.sqrt(s11) + abs(sh1) <= _HALF_OVERFLOW)
        if coupling:
            clear = clear and np.sqrt(t00) + abs(u0) <= _HALF_OVERFLOW and np.sqrt(t11) + abs(u1) <= _HALF_OVERFLOW
        if not clear:
            part[r, pc, 14] = _scan_overflow(x, y, r, lo, hi, coupling)


@njit(**_JIT)
def _pass_1(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save,
        part, pc, status):
    """The generic pass unrolled for one own component and at most one noise column."""
    _start_pass(x, y, r0, r1, lo, hi, own, mats, p, work, pw, coupling, save, part, pc, status)
    if not update:
        return
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        n = work.shape[1] - 4 - p
        oc, ocy, oref, orefy, _oxb, _oth = _work_offsets(n, 1)
        p00 = Phi[i, 0, 0]
        c0 = work[r, oc]
        sh0 = work[r, oref]
        d00 = mats[MAT_DO, 0, 0] if qo == 1 else 0.0
        xr = x[r, lo:hi]
        zr = z[r, zk, zlo:zlo + hi - lo]
        s0 = s00 = t0 = t00 = 0.0
        q00 = Phiy[i, 0, 0]
        e0_ = work[r, ocy]
        u0 = work[r, orefy]
        yr = y[r, lo:hi]  # no rows without coupling
        for kk in range(hi - lo):
            w0 = 0.0
            if qo == 1:
                w0 = d00 * zr[kk, 0]
            v0 = c0 + w0
            v0 += p00 * xr[kk, 0]
            xr[kk, 0] = v0
            e0 = v0 - sh0
            s0 += e0
            s00 += e0 * e0
            if coupling:
                v0 = e0_ + w0
                v0 += q00 * yr[kk, 0]
                yr[kk, 0] = v0
                e0 = v0 - u0
                t0 += e0
                t00 += e0 * e0
        part[r, pc, 0] = s0
        part[r, pc, 1] = s00
        part[r, pc, 2] = t0
        part[r, pc, 3] = t00
        clear = np.sqrt(s00) + abs(sh0) <= _HALF_OVERFLOW
        if coupling:
            clear = clear and np.sqrt(t00) + abs(u0) <= _HALF_OVERFLOW
        if not clear:
            part[r, pc, 6] = _scan_overflow(x, y, r, lo, hi, coupling)


@njit(**_JIT)
def _pass(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save, part,
          pc, status):
    no = x.shape[2]
    if no == 2 and qo <= 2:
        _pass_2(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save,
                part, pc, status)
    elif no == 1 and qo <= 1:
        _pass_1(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save,
                part, pc, status)
    else:
        pass_generic(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update,
                     save, part, pc, status)


@njit(cache=True, nogil=True)
def pass_generic(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save,
                 part, pc, status):
    """Entry point of the generic pass (for tests: the unrolled passes must agree with it)."""
    _pass_generic(x, y, r0, r1, lo, hi, z, zk, zlo, own, mats, qo, p, Phi, Phiy, i, work, pw, coupling, update, save,
                  part, pc, status)


@njit(cache=True, nogil=True)
def chunk_pass(x, y, lo, hi, z, zlo, own, mats, dims, Phi, Phiy, i, work, pw, coupling, update, save, part, c,
               status):
    """One Euler-Maruyama step of the bulk rows ``lo..hi-1`` of ``x[r]``, chunk ``c``, for every
    replicate ``r`` of the arrays' leading axis with ``status[r] < 0``.

    If ``save``: accumulate ``exp(-pw |theta|^2)`` with ``theta = C x`` and (``coupling``)
    ``|x - y|^2`` of the states *before* the step. If ``update``: ``x <- Phi_i x + c + Do z``,
    ``y <- Phiy_i y + cy + Do z`` (the twin sees the same noise; ``z[r, 0, zlo:]`` holds the
    chunk's draws), and accumulate the moments of the new states about the next shifts.
    ``c, cy``, the shifts and the shared part of theta come from ``work[r]``; the sums go to
    ``part[r, c]``. The common small sizes run unrolled kernels with the same arithmetic.
    """
    _pass(x, y, 0, x.shape[0], lo, hi, z, 0, zlo, own, mats, dims[DIM_QO], dims[DIM_P], Phi, Phiy, i, work, pw,
          coupling, update, save, part, c, status)


# --------------------------------------------------------------------------- replicate level
@njit(**_JIT)
def _combine(part, no, st, o_s1, o_s2, o_t1, o_t2, with_moments, vec, r0, r1, status):
    """Sum each replicate's chunk rows in chunk order into its moments; ``(power, chaos,
    overflow)`` of the bulk go to ``vec[r, V_COMB * w:]``."""
    q = no * no
    o3 = no + q
    opw = 2 * no + 2 * q
    oc = V_COMB * (vec.shape[1] // N_VEC)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        if with_moments:
            for j in range(no):
                st[r, o_s1 + j] = 0.0
                st[r, o_t1 + j] = 0.0
            for j in range(q):
                st[r, o_s2 + j] = 0.0
                st[r, o_t2 + j] = 0.0
        power = 0.0
        chaos = 0.0
        flag = 0.0
        for c in range(part.shape[1]):
            if with_moments:
                for j in range(no):
                    st[r, o_s1 + j] += part[r, c, j]
                    st[r, o_t1 + j] += part[r, c, o3 + j]
                for j in range(q):
                    st[r, o_s2 + j] += part[r, c, no + j]
                    st[r, o_t2 + j] += part[r, c, o3 + no + j]
            power += part[r, c, opw]
            chaos += part[r, c, opw + 1]
            flag = max(flag, part[r, c, opw + 2])
        vec[r, oc] = power
        vec[r, oc + 1] = chaos
        vec[r, oc + 2] = flag


@njit(**_JIT)
def _references(n_agents, own, shr, st, o_xa, o_ref, o_s1, work, o_xb, vec, r0, r1, status):
    """Reference vectors of the bulk at ``e = 0`` (``V_XR`` the state, ``V_XBR`` the
    leave-one-out mean) and agent 0's leave-one-out mean (``work[r, o_xb:]``)."""
    nb = n_agents - 1.0
    inv = 1.0 / nb
    w = vec.shape[1] // N_VEC
    xr, xbr = V_XR * w, V_XBR * w
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(own.shape[0]):
            o = own[j]
            xa = st[r, o_xa + o]
            ref = st[r, o_ref + j]
            total = nb * ref + st[r, o_s1 + j] + xa
            vec[r, xr + o] = ref
            vec[r, xbr + o] = inv * (total - ref)
            work[r, o_xb + o] = inv * (total - xa)
        for j in range(shr.shape[0]):
            s = shr[j]
            vec[r, xr + s] = st[r, o_xa + s]
            vec[r, xbr + s] = st[r, o_xa + s]
            work[r, o_xb + s] = st[r, o_xa + s]


@njit(**_JIT)
def _save_moments(n_agents, own, shr, mats, n, p, pw, coupling, st, grid, slot, vec, r0, r1, status):
    """Save-grid row at one time from the moments: mean, mean ``|theta|^2``, agent 0's parts
    of power and chaos (the bulk's parts come from the chunk pass) and, with coupling, the
    limit mean ``m`` the twins see.

    ``theta = C x = C xr + (C E) e`` is affine in a bulk agent's shifted state, so the bulk
    sum of ``|theta|^2`` follows from the moments; ``V_XR`` holds ``xr``.
    """
    no = own.shape[0]
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, _ory, _ot1, _ot2, _oacc = _st_offsets(n, no)
    nb = n_agents - 1.0
    xr = V_XR * (vec.shape[1] // N_VEC)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(no):
            o = own[j]
            grid[r, slot, o] = (nb * st[r, o_ref + j] + st[r, o_s1 + j] + st[r, o_xa + o]) / n_agents
        for j in range(shr.shape[0]):
            grid[r, slot, shr[j]] = st[r, o_xa + shr[j]]
        th_bulk = 0.0
        th0 = 0.0
        for pp in range(p):
            b = 0.0
            t0 = 0.0
            for a in range(n):
                b += mats[MAT_C, pp, a] * vec[r, xr + a]
                t0 += mats[MAT_C, pp, a] * st[r, o_xa + a]
            th0 += t0 * t0
            lin = 0.0
            quad = 0.0
            for j in range(no):
                cj = mats[MAT_C, pp, own[j]]
                lin += cj * st[r, o_s1 + j]
                for l in range(no):
                    quad += cj * mats[MAT_C, pp, own[l]] * st[r, o_s2 + j * no + l]
            th_bulk += quad + 2.0 * b * lin + nb * b * b
        chaos0 = 0.0
        if coupling:
            for a in range(n):
                d = st[r, o_xa + a] - st[r, o_ya + a]
                chaos0 += d * d
                grid[r, slot, n + 3 + a] = st[r, o_mf + a]
        grid[r, slot, n] = (th_bulk + th0) / n_agents
        grid[r, slot, n + 1] = np.exp(-pw * th0)
        grid[r, slot, n + 2] = chaos0


@njit(**_JIT)
def _begin(i, kk, r0, r1, dt, n_agents, own, shr, mats, dims, pw, gains, H, dW0, save_slot, coupling, st, work, grid,
           status, vec):
    """First half of step ``i`` of replicates ``r0..r1-1`` (those with ``status < 0``): stage costs
    at ``t_i``, save-time moments, the bulk's affine coefficients ``c`` (and the twins' ``cy``)
    and the next shifts. ``dW0[r, kk]`` is the common-noise draw of the step."""
    no = own.shape[0]
    n, m, p = dims[DIM_N], dims[DIM_M], dims[DIM_P]
    q0 = dims[DIM_Q0]
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, o_ry, o_t1, o_t2, o_acc = _st_offsets(n, no)
    o_c, o_cy, o_rn, o_ryn, o_xb, o_th = _work_offsets(n, no)
    w = vec.shape[1] // N_VEC
    xr, xbr, tmp = V_XR * w, V_XBR * w, V_TMP * w
    nb = n_agents - 1.0
    half = 0.5 * dt
    _references(n_agents, own, shr, st, o_xa, o_ref, o_s1, work, o_xb, vec, r0, r1, status)
    # running cost at t_i (left-point rule)
    _bulk_cost(own, mats, MAT_Q, MAT_R, MAT_QBAR, MAT_S, gains, i, n, m, True, -1.0 / nb, vec, xbr, st, o_s1, o_s2,
               nb, H, i, 0, vec, o_acc, half, r0, r1, status)
    _agent_cost(mats, MAT_Q, MAT_R, MAT_QBAR, MAT_S, gains, i, n, m, True, st, o_xa, work, o_xb, vec, st, o_acc + 1,
                half, r0, r1, status)
    if coupling:
        _set_own(own, vec, xr, st, o_ry, r0, r1, status)
        _bulk_cost(own, mats, MAT_Q, MAT_R, MAT_QBAR, MAT_S, gains, i, n, m, True, 0.0, st, o_mf, st, o_t1, o_t2, nb,
                   H, i, 1, vec, o_acc + 2, half, r0, r1, status)
        _agent_cost(mats, MAT_Q, MAT_R, MAT_QBAR, MAT_S, gains, i, n, m, True, st, o_ya, st, o_mf, vec, st,
                    o_acc + 3, half, r0, r1, status)
        _set_own(own, vec, xr, st, o_ref, r0, r1, status)
    slot = save_slot[i]
    if slot >= 0:
        _save_moments(n_agents, own, shr, mats, n, p, pw, coupling, st, grid, slot, vec, r0, r1, status)
    # affine coefficients of the bulk update: the step of an agent with x_o = 0
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(no):
            o = own[j]
            vec[r, xr + o] = 0.0
            vec[r, xbr + o] = (nb * st[r, o_ref + j] + st[r, o_s1 + j] + st[r, o_xa + o]) / nb
    _drift(mats, gains, i, 0, n, m, vec, xr, vec, xbr, vec, tmp, r0, r1, status)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(no):
            o = own[j]
            v = dt * vec[r, tmp + o]
            for l in range(q0):
                v += mats[MAT_D0, o, l] * dW0[r, kk, l]
            work[r, o_c + j] = v
            work[r, o_rn + j] = st[r, o_ref + j] + st[r, o_s1 + j] / nb
    if coupling:
        _drift(mats, gains, i, 0, n, m, vec, xr, st, o_mf, vec, tmp, r0, r1, status)
        for r in range(r0, r1):
            if status[r] >= 0:
                continue
            for j in range(no):
                o = own[j]
                v = dt * vec[r, tmp + o]
                for l in range(q0):
                    v += mats[MAT_D0, o, l] * dW0[r, kk, l]
                work[r, o_cy + j] = v
                work[r, o_ryn + j] = st[r, o_ry + j] + st[r, o_t1 + j] / nb
    _theta_shared(mats, shr, p, st, work, o_th, r0, r1, status)


@njit(**_JIT)
def _end(i, kk, r0, r1, dt, n_agents, own, mats, dims, gains, z, zk, dW0, save_slot, coupling, part, st, work, grid,
         status, vec):
    """Second half of step ``i`` of replicates ``r0..r1-1``: combine the chunks, finish save-time
    statistics, step agent 0 (own draws ``z[r, zk, 0]``), its twin and the mean field limit;
    ``status[r] = i + 1`` on overflow."""
    no = own.shape[0]
    n, m = dims[DIM_N], dims[DIM_M]
    q0, qo = dims[DIM_Q0], dims[DIM_QO]
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, o_ry, o_t1, o_t2, _oacc = _st_offsets(n, no)
    _oc, _ocy, o_rn, o_ryn, o_xb, _oth = _work_offsets(n, no)
    w = vec.shape[1] // N_VEC
    tmp, noise, own_noise, comb = V_TMP * w, V_NOISE * w, V_OWN_NOISE * w, V_COMB * w
    _combine(part, no, st, o_s1, o_s2, o_t1, o_t2, True, vec, r0, r1, status)
    slot = save_slot[i]
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(no):
            st[r, o_ref + j] = work[r, o_rn + j]
            if coupling:
                st[r, o_ry + j] = work[r, o_ryn + j]
        if slot >= 0:
            grid[r, slot, n + 1] = (grid[r, slot, n + 1] + vec[r, comb]) / n_agents
            grid[r, slot, n + 2] = (grid[r, slot, n + 2] + vec[r, comb + 1]) / n_agents
        # common-noise increment D0 dW0 (all rows) plus agent 0's own noise on its own rows
        for a in range(n):
            v = 0.0
            for l in range(q0):
                v += mats[MAT_D0, a, l] * dW0[r, kk, l]
            vec[r, noise + a] = v
        for j in range(no):
            v = 0.0
            for l in range(qo):
                v += mats[MAT_DO, j, l] * z[r, zk, 0, l]
            vec[r, own_noise + j] = v
    if coupling:
        # twin of agent 0 (agent 0's feedback, the mean field in place of the others' mean)
        _drift(mats, gains, i, 1, n, m, st, o_ya, st, o_mf, vec, tmp, r0, r1, status)
        _euler(own, n, dt, st, o_ya, vec, tmp, noise, own_noise, r0, r1, status)
        # the mean field limit, stepped by the same scheme (no own noise)
        _drift(mats, gains, i, 0, n, m, st, o_mf, st, o_mf, vec, tmp, r0, r1, status)
        _euler(own, n, dt, st, o_mf, vec, tmp, noise, -1, r0, r1, status)
    _drift(mats, gains, i, 1, n, m, st, o_xa, work, o_xb, vec, tmp, r0, r1, status)
    _euler(own, n, dt, st, o_xa, vec, tmp, noise, own_noise, r0, r1, status)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        bad = vec[r, comb + 2] > 0.0
        for a in range(n):
            bad = bad or not abs(st[r, o_xa + a]) <= OVERFLOW
            if coupling:
                bad = bad or not abs(st[r, o_ya + a]) <= OVERFLOW or not abs(st[r, o_mf + a]) <= OVERFLOW
        if bad:
            status[r] = i + 1


@njit(**_JIT)
def _euler(own, n, dt, st, o, vec, tmp, noise, own_noise, r0, r1, status):
    """``x += dt drift + D0 dW0`` (+ own noise on own rows unless ``own_noise < 0``) for
    ``x = st[r, o:o+n]``, the drift in ``vec[r, tmp:]``."""
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for a in range(n):
            st[r, o + a] += dt * vec[r, tmp + a] + vec[r, noise + a]
        if own_noise >= 0:
            for j in range(own.shape[0]):
                st[r, o + own[j]] += vec[r, own_noise + j]


@njit(**_JIT)
def _terminal(r0, r1, n_agents, own, shr, mats, dims, gains, H, pw, slot, coupling, part, st, work, grid, scalars,
              status, vec):
    """Terminal cost and statistics at ``T`` of replicates ``r0..r1-1`` (``part``: a
    statistics-only pass over the bulk)."""
    no = own.shape[0]
    n, m, p = dims[DIM_N], dims[DIM_M], dims[DIM_P]
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, o_ry, o_t1, o_t2, o_acc = _st_offsets(n, no)
    _oc, _ocy, _orn, _oryn, o_xb, _oth = _work_offsets(n, no)
    w = vec.shape[1] // N_VEC
    xr, xbr, comb = V_XR * w, V_XBR * w, V_COMB * w
    nb = n_agents - 1.0
    hT = H.shape[0] - 1
    _combine(part, no, st, o_s1, o_s2, o_t1, o_t2, False, vec, r0, r1, status)
    _references(n_agents, own, shr, st, o_xa, o_ref, o_s1, work, o_xb, vec, r0, r1, status)
    # no control at T (the gains are not read)
    _bulk_cost(own, mats, MAT_Q_T, MAT_R, MAT_QBAR_T, MAT_S_T, gains, 0, n, m, False, -1.0 / nb, vec, xbr, st, o_s1,
               o_s2, nb, H, hT, 0, vec, o_acc, 0.5, r0, r1, status)
    _agent_cost(mats, MAT_Q_T, MAT_R, MAT_QBAR_T, MAT_S_T, gains, 0, n, m, False, st, o_xa, work, o_xb, vec, st,
                o_acc + 1, 0.5, r0, r1, status)
    if coupling:
        _set_own(own, vec, xr, st, o_ry, r0, r1, status)
        _bulk_cost(own, mats, MAT_Q_T, MAT_R, MAT_QBAR_T, MAT_S_T, gains, 0, n, m, False, 0.0, st, o_mf, st, o_t1,
                   o_t2, nb, H, hT, 1, vec, o_acc + 2, 0.5, r0, r1, status)
        _agent_cost(mats, MAT_Q_T, MAT_R, MAT_QBAR_T, MAT_S_T, gains, 0, n, m, False, st, o_ya, st, o_mf, vec, st,
                    o_acc + 3, 0.5, r0, r1, status)
        _set_own(own, vec, xr, st, o_ref, r0, r1, status)
    _save_moments(n_agents, own, shr, mats, n, p, pw, coupling, st, grid, slot, vec, r0, r1, status)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        grid[r, slot, n + 1] = (grid[r, slot, n + 1] + vec[r, comb]) / n_agents
        grid[r, slot, n + 2] = (grid[r, slot, n + 2] + vec[r, comb + 1]) / n_agents
        scalars[r, 0] = (st[r, o_acc] + st[r, o_acc + 1]) / n_agents
        scalars[r, 1] = st[r, o_acc + 1]
        scalars[r, 2] = (st[r, o_acc + 2] + st[r, o_acc + 3]) / n_agents
        scalars[r, 3] = st[r, o_acc + 3]
        scalars[r, 4] = grid[r, slot, n + 2]


@njit(**_JIT)
def _theta_shared(mats, shr, p, st, work, o_th, r0, r1, status):
    """The shared states' part of theta (agent 0's shared components are the replicate's)."""
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for pp in range(p):
            th = 0.0
            for j in range(shr.shape[0]):
                th += mats[MAT_C, pp, shr[j]] * st[r, shr[j]]
            work[r, o_th + pp] = th


# --------------------------------------------------------------------------- entry points
@njit(cache=True, nogil=True)
def init_replicate(zi, mean_o, F, x0, own, coupling, st, part):
    """Initial state of replicate 0 of ``st`` once every chunk's :func:`init_rows` filled
    ``part[0]``; agent 0 starts from row 0 of ``zi`` (its chunk's draws)."""
    n = x0.shape[0]
    no = own.shape[0]
    rank = zi.shape[1]
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, o_ry, o_t1, o_t2, o_acc = _st_offsets(n, no)
    for a in range(n):
        st[0, o_xa + a] = x0[a]
        st[0, o_mf + a] = x0[a]
    for j in range(no):
        v = mean_o[j]
        for l in range(rank):
            v += F[j, l] * zi[0, l]
        st[0, o_xa + own[j]] = v
        st[0, o_ref + j] = x0[own[j]]
        st[0, o_ry + j] = x0[own[j]]
    for a in range(n):
        st[0, o_ya + a] = st[0, o_xa + a]
    for j in range(4):
        st[0, o_acc + j] = 0.0
    vec = np.zeros((1, N_VEC * 3))
    _combine(part, no, st, o_s1, o_s2, o_t1, o_t2, True, vec, 0, 1, np.full(1, -1))
    if not coupling:
        for j in range(no):
            st[0, o_t1 + j] = 0.0
        for j in range(no * no):
            st[0, o_t2 + j] = 0.0


@njit(cache=True, nogil=True)
def terminal(n_agents, own, shr, mats, dims, gains, H, pw, slot, coupling, part, st, work, grid, scalars, status, vec):
    """Terminal cost and statistics of every replicate (compiled once; see :func:`_terminal`)."""
    _terminal(0, st.shape[0], n_agents, own, shr, mats, dims, gains, H, pw, slot, coupling, part, st, work, grid,
              scalars, status, vec)


@njit(cache=True, nogil=True)
def init_block(zi, mean_o, F, x0, own, coupling, chunk_rows, x, y, st, part):
    """Initial states of a batch of replicates (leading axis: replicate) from the draws of all
    their agents, ``zi[r, k]`` for agent ``k``; chunk ``c``'s bulk rows are
    ``chunk_rows[c] .. chunk_rows[c+1]-1``."""
    no = own.shape[0]
    ref0 = np.empty(no)
    for j in range(no):
        ref0[j] = x0[own[j]]
    for r in range(x.shape[0]):
        for c in range(chunk_rows.shape[0] - 1):
            lo, hi = chunk_rows[c], chunk_rows[c + 1]
            init_rows(zi[r, lo + 1:hi + 1], mean_o, F, ref0, coupling, x[r, lo:hi], y[r, lo:hi] if coupling else y[r],
                      part[r, c])
        init_replicate(zi[r], mean_o, F, x0, own, coupling, st[r:r + 1], part[r:r + 1])


@njit(cache=True, nogil=True)
def run_block(i0, i1, n_steps, dt, n_agents, own, shr, mats, dims, pw, Phi, Phiy, gains, H, save_slot, coupling,
              chunk_rows, z, dW0, x, y, st, work, part, grid, scalars, status):
    """Steps ``i0 .. i1-1`` of a batch of replicates, in lockstep (and the terminal step if
    ``i1 == n_steps``).

    Every step runs the replicate-level first half, the pass over the bulk ``x[r]`` chunk by
    chunk (bulk rows ``chunk_rows[c] .. chunk_rows[c+1]-1``, each chunk's sums in its own row of
    ``part``) and the second half; :func:`run_chunked` does the same with the chunks in
    parallel, so both drivers give bitwise identical results.

    ``z[r, i - i0]`` holds the own-noise draws of the N agents at step ``i`` (agent 0 first),
    ``dW0[r, i - i0]`` the common-noise draw. ``status[r]`` is set to the index of the first
    state that overflowed (and the replicate stops), -1 otherwise.
    """
    n, m, p, qo = dims[DIM_N], dims[DIM_M], dims[DIM_P], dims[DIM_QO]
    no = own.shape[0]
    R = st.shape[0]
    vec = np.zeros((R, N_VEC * max(max(n, m), max(p, 1))))
    for i in range(i0, i1):
        kk = i - i0
        _begin(i, kk, 0, R, dt, n_agents, own, shr, mats, dims, pw, gains, H, dW0, save_slot, coupling, st, work,
               grid, status, vec)
        for c in range(chunk_rows.shape[0] - 1):
            lo = chunk_rows[c]
            _pass(x, y, 0, R, lo, chunk_rows[c + 1], z, kk, lo + 1, own, mats, qo, p, Phi, Phiy, i, work, pw,
                  coupling, True, save_slot[i] >= 0, part, c, status)
        _end(i, kk, 0, R, dt, n_agents, own, mats, dims, gains, z, kk, dW0, save_slot, coupling, part, st, work,
             grid, status, vec)
    if i1 == n_steps:
        _theta_shared(mats, shr, p, st, work, 4 * no + n, 0, R, status)
        for c in range(chunk_rows.shape[0] - 1):
            lo = chunk_rows[c]
            chunk_pass(x, y, lo, chunk_rows[c + 1], z, lo + 1, own, mats, dims, Phi, Phiy, 0, work, pw, coupling,
                       False, True, part, c, status)
        terminal(n_agents, own, shr, mats, dims, gains, H, pw, save_slot[n_steps], coupling, part, st, work, grid,
                 scalars, status, vec)


# --------------------------------------------------------------------------- chunk-parallel driver
# One replicate with more agents than one chunk: every step runs the replicate-level first half
# (_begin), then each agent chunk's own-noise draws (from the chunk's SFC64 stream) and its pass,
# the chunks spread over threads by a numba prange over groups of consecutive chunks, then the
# second half (_end). The step loop is compiled, so a step costs one parallel launch (a few
# microseconds with OpenMP) instead of several Python calls per chunk. Each chunk writes its
# sums to its own row of ``part`` and _end combines them in chunk order: the numbers depend
# neither on the thread count nor on the groups, and equal run_block's bitwise (tests).
# (Kept in this file: numba's on-disk cache of a function is invalidated by changes to the
# file that defines it, not to the files of the functions it calls.)
_PJIT = dict(cache=True, nogil=True, parallel=True)


@njit(**_PJIT)
def init_chunked(n_agents, groups, states, r0, init_mean, F, x0, own, coupling, chunk_rows, bufs, zi0, x, y, st,
                 part):
    """Initial states of the replicate: chunk ``c`` draws its agents' ``r0`` normals each from
    ``states[c]`` (agent 0's, the first of chunk 0, go to ``zi0``)."""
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
            cnt = (hi - lo) * r0
            zi = buf[:cnt].reshape((hi - lo, r0))
            _fill(states[c], buf[:cnt], _KI, _WI, _FI)
            skip = 0
            if c == 0:
                skip = 1
                for l in range(r0):
                    zi0[0, l] = zi[0, l]
            rlo, rhi = chunk_rows[c], chunk_rows[c + 1]
            init_rows(zi[skip:], init_mean, F, ref0, coupling, x[0, rlo:rhi], y[0, rlo:rhi], part[0, c])
    init_replicate(zi0, init_mean, F, x0, own, coupling, st, part)


@njit(**_PJIT)
def _chunk_passes(n_agents, groups, states, qo, p, own, mats, Phi, Phiy, i, work, pw, coupling, update, save,
                  chunk_rows, bufs, z0, x, y, part, status):
    """Every chunk's draws (if ``update``) and pass, the groups in parallel."""
    G = groups.shape[0] - 1
    for g in prange(G):
        buf = bufs[g]
        z = buf.reshape((1, 1, CHUNK, qo))
        for c in range(groups[g], groups[g + 1]):
            lo = c * CHUNK
            hi = min(n_agents, lo + CHUNK)
            skip = 0
            if update:
                _fill(states[c], buf[:(hi - lo) * qo], _KI, _WI, _FI)
            if c == 0:
                skip = 1
                if update:
                    for l in range(qo):
                        z0[0, 0, 0, l] = buf[l]
            _pass(x, y, 0, 1, chunk_rows[c], chunk_rows[c + 1], z, 0, skip, own, mats, qo, p, Phi, Phiy, i, work,
                  pw, coupling, update, save, part, c, status)


@njit(**_JIT)
def run_chunked(i0, i1, n_steps, dt, n_agents, own, shr, mats, dims, pw, Phi, Phiy, gains, H, save_slot, coupling,
                chunk_rows, groups, states, common, bufs, z0, dW0, x, y, st, work, part, grid, scalars, status):
    """Steps ``i0 .. i1-1`` of one replicate (and its terminal step if ``i1 == n_steps``).

    ``states[c]`` is chunk ``c``'s SFC64 state, ``common`` the replicate's common-noise state
    (drawn from only if ``dims[DIM_Q0] > 0``); ``bufs[g]`` holds group ``g``'s draws of one
    chunk; ``z0, dW0`` agent 0's own and the common draws of the step. Stops after a step
    that overflowed (``status[0] >= 0``).
    """
    n, m, p, q0, qo = dims[DIM_N], dims[DIM_M], dims[DIM_P], dims[DIM_Q0], dims[DIM_QO]
    no = own.shape[0]
    N = int(n_agents)
    vec = np.zeros((1, N_VEC * max(max(n, m), max(p, 1))))
    for i in range(i0, i1):
        if q0 > 0:
            _fill(common, dW0[0, 0], _KI, _WI, _FI)
        _begin(i, 0, 0, 1, dt, n_agents, own, shr, mats, dims, pw, gains, H, dW0, save_slot, coupling, st, work,
               grid, status, vec)
        _chunk_passes(N, groups, states, qo, p, own, mats, Phi, Phiy, i, work, pw, coupling, True, save_slot[i] >= 0,
                      chunk_rows, bufs, z0, x, y, part, status)
        _end(i, 0, 0, 1, dt, n_agents, own, mats, dims, gains, z0, 0, dW0, save_slot, coupling, part, st, work,
             grid, status, vec)
        if status[0] >= 0:
            return
    if i1 == n_steps:
        _theta_shared(mats, shr, p, st, work, 4 * no + n, 0, 1, status)
        _chunk_passes(N, groups, states, qo, p, own, mats, Phi, Phiy, 0, work, pw, coupling, False, True, chunk_rows,
                      bufs, z0, x, y, part, status)
        terminal(n_agents, own, shr, mats, dims, gains, H, pw, save_slot[n_steps], coupling, part, st, work, grid,
                 scalars, status, vec)
