"""Passes over the bulk agents: one Euler-Maruyama step of a chunk of agents, its moments and
its save-time statistics (the only code whose cost grows with N).

One source, :func:`make_pass`, is compiled per dimension case: with the own components and
noise columns fixed (``no, qo`` in :data:`SPECIALISED`) every loop over components has a
constant trip count, so the compiler unrolls it and keeps the coefficients and the sums in
registers (its scratch vectors live on the stack); ``make_pass(0, 0)`` reads the sizes from
the arrays (any model). All cases do the same arithmetic in the same order, so they agree
bitwise (tests).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload

from .._jit import kernel
from .fastexp import exp_nonpositive
from .layout import HALF_OVERFLOW, MAT_C, MAT_DO, OVERFLOW, part_offsets, step_mats, work_offsets

#: Exponents per buffer of the save-time statistics (see :func:`_start_pass`).
_BLOCK = 1024
#: Agents from which a replicate's exponents fill buffers of their own (below: shared buffers).
_OWN_SLAB = 32
#: ``(no, qo)`` cases compiled with constant sizes; any other model runs the generic pass.
SPECIALISED = ((2, 0), (2, 1), (2, 2), (1, 0), (1, 1))


@kernel
def init_rows(zi, init_mean, init_F, ref, coupling, x, y, part):
    """Initial own states ``x = init_mean + init_F z`` of a block of bulk agents (and ``y = x``
    with coupling), and their moments about ``ref`` into the chunk's row ``part``."""
    nrow, no = x.shape
    rank = zi.shape[1]
    o_s1, o_s2, o_t1, _o_t2, _opw, _och, _ofl = part_offsets(no)
    for j in range(part.shape[0]):
        part[j] = 0.0
    for row in range(nrow):
        for a in range(no):
            v = init_mean[a]
            for j in range(rank):
                v += init_F[a, j] * zi[row, j]
            x[row, a] = v
            if coupling:
                y[row, a] = v
        for a in range(no):
            ea = x[row, a] - ref[a]
            part[o_s1 + a] += ea
            for b in range(no):
                part[o_s2 + a * no + b] += ea * (x[row, b] - ref[b])
    if coupling:
        for j in range(no + no * no):
            part[o_t1 + j] = part[j]


@kernel
def _start_pass(model, plan, batch, r0, r1, chunk, save):
    """Zero the chunk's row ``part[r, chunk]`` of every running replicate and, if ``save``, put
    there ``sum exp(-pw |theta|^2)`` and ``sum |x - y|^2`` over its bulk rows.

    ``theta = theta_c + C_o x`` (``theta_c`` the shared states' part, in ``work[r]``). Agent
    ``lo + j``'s term goes to partial sum ``j mod 4`` of its replicate, in agent order, and the
    four are added as ``(s0 + s1) + (s2 + s3)``. The exponentials are taken by the vectorized
    :func:`exp_nonpositive`, a buffer of :data:`_BLOCK` at a time: blocks of one replicate when
    it has :data:`_OWN_SLAB` agents or more, else the terms of consecutive replicates share a
    buffer (one call per buffer however few agents each has). Either way each term and each
    partial sum is the same (``exp_nonpositive`` does not depend on an argument's position,
    tests), so the result depends neither on the batch nor on the path.
    """
    x, y, work, part, status = batch.x, batch.y, batch.work, batch.part, batch.status
    mats, own, p, pw = model.mats, model.own, model.p, model.pw
    lo, hi = plan.chunk_rows[chunk], plan.chunk_rows[chunk + 1]
    no = x.shape[2]
    _oc, _ocy, _orf, _ory, _oxb, o_th = work_offsets(model.n, no)
    _s1, _s2, _t1, _t2, o_pw, o_ch, _ofl = part_offsets(no)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(part.shape[2]):
            part[r, chunk, j] = 0.0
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
        t_c = work[r, o_th]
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
            for row in range(lo, hi):
                if unrolled:
                    th = t_c
                    th += k0 * x[r, row, 0]
                    if no == 2:
                        th += k1 * x[r, row, 1]
                    th2 = th * th
                else:
                    th2 = 0.0
                    for pp in range(p):
                        th = work[r, o_th + pp]
                        for a in range(no):
                            th += mats[MAT_C, pp, own[a]] * x[r, row, a]
                        th2 += th * th
                buf[fill] = -pw * th2
                slot[fill] = base + ((row - lo) & 3)
                fill += 1
                if fill == _BLOCK:
                    exp_nonpositive(buf, fill)
                    for j in range(fill):
                        lanes[slot[j]] += buf[j]
                    fill = 0
        if plan.coupling:
            chaos = 0.0
            for row in range(lo, hi):
                for a in range(no):
                    d = x[r, row, a] - y[r, row, a]
                    chaos += d * d
            part[r, chunk, o_ch] = chaos
    exp_nonpositive(buf, fill)
    for j in range(fill):
        lanes[slot[j]] += buf[j]
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        b = 4 * (r - r0)
        part[r, chunk, o_pw] = (lanes[b] + lanes[b + 1]) + (lanes[b + 2] + lanes[b + 3])


@kernel
def _any_overflow(x, r, lo, hi):
    """Whether a component of the rows ``lo..hi-1`` of ``x[r]`` is beyond :data:`OVERFLOW` or not finite."""
    for row in range(lo, hi):
        for a in range(x.shape[2]):
            if not abs(x[r, row, a]) <= OVERFLOW:
                return True
    return False


@kernel
def scan_overflow(x, y, r, lo, hi, coupling):
    """1.0 if a state of the rows ``lo..hi-1`` of ``x[r]`` (or, with coupling, ``y[r]``) overflowed, else 0.0."""
    return 1.0 if _any_overflow(x, r, lo, hi) or (coupling and _any_overflow(y, r, lo, hi)) else 0.0


@intrinsic
def _stack_buffer(typingctx, size):
    """A pointer to ``size`` float64 on the stack of the calling kernel (``size`` a constant)."""
    if not isinstance(size, types.IntegerLiteral):
        return None
    count = max(1, size.literal_value)

    def codegen(context, builder, signature, args):
        return cgutils.alloca_once(builder, context.get_value_type(types.float64), size=count)

    return types.CPointer(types.float64)(size), codegen


def make_pass(NO, QO):
    """The bulk pass compiled for ``NO`` own components and ``QO`` own noise columns
    (``NO = 0``: any sizes, read from the arrays).

    Returns ``bulk_pass(model, plan, batch, step, r0, r1, chunk, z, z_step, z_row, update, save, k0, k1)``:
    one Euler-Maruyama step of the rows ``lo + k0 .. lo + k1 - 1`` of chunk ``chunk`` (bulk rows
    ``lo = plan.chunk_rows[chunk] .. plan.chunk_rows[chunk + 1] - 1``) of every replicate
    ``r0 <= r < r1`` still running. With ``k0 = 0``, first :func:`_start_pass` (zeroes the
    chunk's sums and, if ``save``, the statistics of the states before the step). If ``update``:
    ``x <- Phi_step x + c + Do z``, ``y <- Phiy_step y + cy + Do z`` (the twin sees the same
    noise; row ``lo + k0`` draws ``z[r, z_step, z_row]``), and the moments ``S1, S2``
    (``T1, T2``) of the new states about the next shifts added to ``part[r, chunk]`` in row
    order, so that a chunk stepped in consecutive pieces (draws made piece by piece, in cache)
    has the sums of one pass bit for bit; the piece ending the chunk (``k1 = hi - lo``) also
    sets the overflow flag. ``c, cy`` and the shifts come from ``work[r]``.
    """
    fixed = NO > 0
    # scratch: Phi, Phiy (no^2 each), Do (no qo), c, cy, ref, refy, xn, yn (no each), sums (2 no + 2 no^2)
    SCRATCH = 2 * NO * NO + NO * QO + 6 * NO + 2 * NO + 2 * NO * NO

    def bulk_pass(model, plan, batch, step, r0, r1, chunk, z, z_step, z_row, update, save, k0, k1):
        if k0 == 0:
            _start_pass(model, plan, batch, r0, r1, chunk, save)
        if not update:
            return
        x, y, work, part, status = batch.x, batch.y, batch.work, batch.part, batch.status
        coupling = plan.coupling
        no = NO if fixed else x.shape[2]
        qo = QO if fixed else model.qo
        lo, hi = plan.chunk_rows[chunk], plan.chunk_rows[chunk + 1]
        last = lo + k1 == hi
        o_c, o_cy, o_ref, o_refy, _oxb, _oth = work_offsets(model.n, no)
        o_s1, o_s2, o_t1, o_t2, _opw, _och, o_flag = part_offsets(no)
        n_sums = 2 * no + 2 * no * no
        size = 2 * no * no + no * qo + 6 * no + n_sums
        s = numba.carray(_stack_buffer(SCRATCH), SCRATCH) if fixed else np.empty(size)
        # offsets in the scratch s
        f_phi, f_phiy, f_do = 0, no * no, 2 * no * no
        f_c = f_do + no * qo
        f_cy, f_ref, f_refy, f_xn, f_yn = f_c + no, f_c + 2 * no, f_c + 3 * no, f_c + 4 * no, f_c + 5 * no
        f_sum = f_c + 6 * no
        mats = step_mats(model, plan, step)
        for a in range(no):
            for b in range(no):
                s[f_phi + a * no + b] = plan.Phi[step, a, b]
                s[f_phiy + a * no + b] = plan.Phiy[step, a, b]
            for j in range(qo):
                s[f_do + a * qo + j] = mats[MAT_DO, a, j]
        for r in range(r0, r1):
            if status[r] >= 0:
                continue
            for a in range(no):
                s[f_c + a] = work[r, o_c + a]
                s[f_cy + a] = work[r, o_cy + a]
                s[f_ref + a] = work[r, o_ref + a]
                s[f_refy + a] = work[r, o_refy + a]
            for j in range(n_sums):
                s[f_sum + j] = part[r, chunk, j]  # zero at the chunk's first piece (_start_pass)
            # views from row 0, so that no index below needs a negative-index check
            xr = x[r, lo + k0:lo + k1]
            yr = y[r, lo + k0:lo + k1]  # no rows without coupling
            zr = z[r, z_step, z_row:z_row + k1 - k0]
            for k in range(k1 - k0):
                for a in range(no):
                    w = 0.0
                    if qo > 0:
                        w = s[f_do + a * qo] * zr[k, 0]
                        for j in range(1, qo):
                            w += s[f_do + a * qo + j] * zr[k, j]
                    v = s[f_c + a] + w
                    for b in range(no):
                        v += s[f_phi + a * no + b] * xr[k, b]
                    s[f_xn + a] = v
                    if coupling:
                        v = s[f_cy + a] + w
                        for b in range(no):
                            v += s[f_phiy + a * no + b] * yr[k, b]
                        s[f_yn + a] = v
                for a in range(no):
                    xr[k, a] = s[f_xn + a]
                    ea = s[f_xn + a] - s[f_ref + a]
                    s[f_sum + o_s1 + a] += ea
                    for b in range(a, no):  # S2 is symmetric: its lower triangle is copied below
                        s[f_sum + o_s2 + a * no + b] += ea * (s[f_xn + b] - s[f_ref + b])
                if coupling:
                    for a in range(no):
                        yr[k, a] = s[f_yn + a]
                        ea = s[f_yn + a] - s[f_refy + a]
                        s[f_sum + o_t1 + a] += ea
                        for b in range(a, no):
                            s[f_sum + o_t2 + a * no + b] += ea * (s[f_yn + b] - s[f_refy + b])
            if last:
                for a in range(no):
                    for b in range(a):  # e_a e_b = e_b e_a exactly, so the copy is the sum of the lower products
                        s[f_sum + o_s2 + a * no + b] = s[f_sum + o_s2 + b * no + a]
                        s[f_sum + o_t2 + a * no + b] = s[f_sum + o_t2 + b * no + a]
            for j in range(n_sums):
                part[r, chunk, j] = s[f_sum + j]
            if not last:
                continue
            # |x_a| <= |x_a - ref_a| + |ref_a| <= sqrt(S2_aa) + |ref_a|: the moments clear the
            # usual chunk without looking at its agents (the factor 1/2 covers rounding; NaN or an
            # infinite sum fails the test); otherwise every state is looked at, so the verdict is exact
            clear = True
            for a in range(no):
                clear = clear and np.sqrt(s[f_sum + o_s2 + a * no + a]) + abs(s[f_ref + a]) <= HALF_OVERFLOW
                if coupling:
                    clear = clear and np.sqrt(s[f_sum + o_t2 + a * no + a]) + abs(s[f_refy + a]) <= HALF_OVERFLOW
            part[r, chunk, o_flag] = 0.0 if clear else scan_overflow(x, y, r, lo, hi, coupling)

    # A name of its own per case: numba names compiled functions by qualified name and a counter
    # of the compiling process, so two cases compiled by different processes could otherwise
    # carry the same symbol, and the second loaded from the cache would run the first's code.
    bulk_pass.__name__ = bulk_pass.__qualname__ = "bulk_pass_" + "_".join(map(str, (NO, QO)))
    return kernel(bulk_pass)


pass_generic = make_pass(0, 0)
#: The fixed-size passes, by ``(no, qo)`` (made at import, compiled when a run first needs one).
_FIXED = {case: make_pass(*case) for case in SPECIALISED}


def pass_spec(no: int, qo: int) -> np.ndarray:
    """The type marker of the pass for ``no`` own components and ``qo`` own noise columns: an
    empty array whose *number of dimensions* names the case, ``2 + i`` for case ``i`` of
    :data:`SPECIALISED`, 1 for the generic pass.

    The drivers take it as their argument ``spec``; its type selects the pass when a driver is
    compiled (:func:`bulk_pass`), so a run compiles only its own pass. (An array, not a tuple:
    a ``prange`` body takes only arrays and scalars.)
    """
    case = SPECIALISED.index((no, qo)) if (no, qo) in SPECIALISED else -1
    return np.zeros((0,) * (case + 2 if case >= 0 else 1))


def _pass_of_ndim(ndim):
    return _FIXED[SPECIALISED[ndim - 2]] if ndim >= 2 else pass_generic


def bulk_pass(spec, model, plan, batch, step, r0, r1, chunk, z, z_step, z_row, update, save, k0, k1):
    """:func:`make_pass`'s pass for the sizes of ``spec`` (:func:`pass_spec`)."""
    _pass_of_ndim(spec.ndim)(model, plan, batch, step, r0, r1, chunk, z, z_step, z_row, update, save, k0, k1)


@overload(bulk_pass)
def _bulk_pass_typed(spec, model, plan, batch, step, r0, r1, chunk, z, z_step, z_row, update, save, k0, k1):
    """In compiled code: the pass chosen from ``spec``'s type, the others never compiled."""
    chosen = _pass_of_ndim(spec.ndim)

    def impl(spec, model, plan, batch, step, r0, r1, chunk, z, z_step, z_row, update, save, k0, k1):
        chosen(model, plan, batch, step, r0, r1, chunk, z, z_step, z_row, update, save, k0, k1)

    return impl
