"""Replicate-level kernels: the two halves of a step around the bulk pass, the terminal step and
the initial state of a replicate. They work on the moments of the bulk, never on its agents.

Every helper loops over the replicates ``r0..r1-1`` itself (skipping those with ``status >=
0``), so that entering it costs once per step and batch, not once per replicate. A vector is an
``(array, offset)`` pair addressing ``array[r, offset:offset + length]``.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel
from .layout import (MAT_A, MAT_B, MAT_C, MAT_D0, MAT_DO, MAT_GAMMA, N_TOTALS, OVERFLOW, RUNNING_COST,
                     TERMINAL_COST, TOTAL_CHAOS, TOTAL_OVERFLOW, TOTAL_POWER, V_BD, V_BU, V_NOISE, V_OWN_NOISE, V_TMP,
                     V_XBR, V_XR, V_ZERO, part_offsets, st_offsets, step_mats, work_offsets)


@kernel
def _drift(model, plan, step, who, xv, xo, bv, bo, out, oo, r0, r1, status):
    """``out[r, oo:oo+n] = A x + B u + Gamma xbar``, ``u = -K x - L xbar - k`` (gains of ``who``
    at ``step``), with ``x = xv[r, xo:xo+n]`` and ``xbar = bv[r, bo:bo+n]``."""
    mats, gains, n, m = step_mats(model, plan, step), plan.gains, model.n, model.m
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for a in range(n):
            out[r, oo + a] = 0.0
        for j in range(m):
            u = -gains[step, who, j, 2 * n]
            for l in range(n):
                u -= gains[step, who, j, l] * xv[r, xo + l] + gains[step, who, j, n + l] * bv[r, bo + l]
            for a in range(n):
                out[r, oo + a] += mats[MAT_B, a, j] * u
        for a in range(n):
            acc = out[r, oo + a]
            for l in range(n):
                acc += mats[MAT_A, a, l] * xv[r, xo + l] + mats[MAT_GAMMA, a, l] * bv[r, bo + l]
            out[r, oo + a] = acc


@kernel
def _agent_cost(model, plan, cost, step, with_control, xv, xo, bv, bo, batch, ao, scale, r0, r1):
    """``st[r, ao] += scale (x'Qx + u'Ru + (x - S xbar)'Qbar(x - S xbar))`` for agent 0, with the
    matrices ``cost = (Q, R, Qbar, S)`` (``MAT_*`` indices), ``x = xv[r, xo:]``, ``xbar = bv[r, bo:]``
    and ``u`` with agent 0's gains at ``step`` (only ``with_control``)."""
    iq, ir, iqb, isg = cost
    mats, gains, n, m = step_mats(model, plan, step), plan.gains, model.n, model.m
    vec, st, status = batch.vec, batch.st, batch.status
    t = V_TMP * model.width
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
                u = -gains[step, 1, j, 2 * n]
                for l in range(n):
                    u -= gains[step, 1, j, l] * xv[r, xo + l] + gains[step, 1, j, n + l] * bv[r, bo + l]
                vec[r, t + j] = u
            for a in range(m):
                for b in range(m):
                    c += mats[ir, a, b] * vec[r, t + a] * vec[r, t + b]
        st[r, ao] += scale * c


@kernel
def _bulk_cost(model, plan, cost, step, with_control, slope, bv, bo, o_m1, o_m2, h_row, h_who, ao, scale, batch, r0,
               r1):
    """``st[r, ao] += scale *`` (sum over the bulk of the stage cost).

    A bulk agent has ``x^k = xr + E e_k`` (``xr`` in ``vec``, ``E`` embeds the own components)
    and ``xbar^{-k} = xbar_r + slope E e_k`` with ``xbar_r = bv[r, bo:bo+n]`` (``slope =
    -1/(N-1)`` for the leave-one-out mean, 0 for the mean field), so every term is
    ``(M e + b)' W (M e + b)`` and its bulk sum is ``tr(H S2) + 2 g'S1 + N_b b'Wb`` with the
    per-step matrix ``H = sum M'WM = plan.H[h_row, h_who]`` precomputed and ``g = sum M'W b``;
    moments ``S1, S2`` at ``st[r, o_m1]``, ``st[r, o_m2]`` (flat). ``cost = (Q, R, Qbar, S)`` as
    in :func:`_agent_cost`, the gains of the bulk at ``step``.
    """
    iq, ir, iqb, isg = cost
    mats, gains, own, n, m, H = step_mats(model, plan, step), plan.gains, model.own, model.n, model.m, plan.H
    vec, st, status = batch.vec, batch.st, batch.status
    nb = plan.n_agents - 1.0
    no = own.shape[0]
    w = model.width
    xr, bd, bu, qx, qd, ru = V_XR * w, V_BD * w, V_BU * w, V_NOISE * w, V_OWN_NOISE * w, V_ZERO * w
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        total = 0.0
        for j in range(no):
            for l in range(no):
                total += H[h_row, h_who, j, l] * st[r, o_m2 + j * no + l]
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
                u = -gains[step, 0, j, 2 * n]
                for l in range(n):
                    u -= gains[step, 0, j, l] * vec[r, xr + l] + gains[step, 0, j, n + l] * bv[r, bo + l]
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
                    g -= (gains[step, 0, c, o] + slope * gains[step, 0, c, n + o]) * vec[r, ru + c]
            lin += g * st[r, o_m1 + j]
        st[r, ao] += scale * (total + 2.0 * lin + nb * const)


@kernel
def _set_own(own, dst, dst_off, src, src_off, r0, r1, status):
    """``dst[r, dst_off + own[j]] = src[r, src_off + j]`` (scatter own components)."""
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(own.shape[0]):
            dst[r, dst_off + own[j]] = src[r, src_off + j]


@kernel
def _combine(n, no, with_moments, part, st, totals, status, r0, r1):
    """Sum each replicate's chunk rows in chunk order: into its moments ``S1, S2, T1, T2`` (if
    ``with_moments``) and into the bulk's ``totals[r]`` (power, chaos, overflow flag)."""
    q = no * no
    _oxa, _oya, _omf, _orf, o_s1, o_s2, _ory, o_t1, o_t2, _oacc = st_offsets(n, no)
    p_s1, p_s2, p_t1, p_t2, p_pw, p_ch, p_fl = part_offsets(no)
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
                    st[r, o_s1 + j] += part[r, c, p_s1 + j]
                    st[r, o_t1 + j] += part[r, c, p_t1 + j]
                for j in range(q):
                    st[r, o_s2 + j] += part[r, c, p_s2 + j]
                    st[r, o_t2 + j] += part[r, c, p_t2 + j]
            power += part[r, c, p_pw]
            chaos += part[r, c, p_ch]
            flag = max(flag, part[r, c, p_fl])
        totals[r, TOTAL_POWER] = power
        totals[r, TOTAL_CHAOS] = chaos
        totals[r, TOTAL_OVERFLOW] = flag


@kernel
def _references(model, plan, batch, r0, r1):
    """Reference vectors of the bulk at ``e = 0`` (``V_XR`` the state, ``V_XBR`` the
    leave-one-out mean) and agent 0's leave-one-out mean (``work[r, xbar0]``)."""
    own, shr, n = model.own, model.shr, model.n
    st, work, vec, status = batch.st, batch.work, batch.vec, batch.status
    o_xa, _oya, _omf, o_ref, o_s1, _os2, _ory, _ot1, _ot2, _oacc = st_offsets(n, own.shape[0])
    _oc, _ocy, _orn, _oryn, o_xb, _oth = work_offsets(n, own.shape[0])
    nb = plan.n_agents - 1.0
    inv = 1.0 / nb
    xr, xbr = V_XR * model.width, V_XBR * model.width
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


@kernel
def _save_moments(model, plan, batch, slot, r0, r1):
    """Save-grid row ``slot`` from the moments: mean, mean ``|theta|^2``, agent 0's parts of
    power and chaos (the bulk's parts come from the chunk pass) and, with coupling, the
    limit mean ``m`` the twins see.

    ``theta = C x = C xr + (C E) e`` is affine in a bulk agent's shifted state, so the bulk
    sum of ``|theta|^2`` follows from the moments; ``V_XR`` holds ``xr``.
    """
    own, shr, mats, n, p, pw = model.own, model.shr, model.mats, model.n, model.p, model.pw
    st, grid, vec, status = batch.st, batch.grid, batch.vec, batch.status
    no = own.shape[0]
    n_agents = plan.n_agents
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, _ory, _ot1, _ot2, _oacc = st_offsets(n, no)
    nb = n_agents - 1.0
    xr = V_XR * model.width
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
        if plan.coupling:
            for a in range(n):
                d = st[r, o_xa + a] - st[r, o_ya + a]
                chaos0 += d * d
                grid[r, slot, n + 3 + a] = st[r, o_mf + a]
        grid[r, slot, n] = (th_bulk + th0) / n_agents
        grid[r, slot, n + 1] = np.exp(-pw * th0)
        grid[r, slot, n + 2] = chaos0


@kernel
def theta_shared(model, batch, r0, r1):
    """The shared states' part of theta into ``work[r, theta_c]`` (agent 0's shared components
    are the replicate's)."""
    mats, shr, p = model.mats, model.shr, model.p
    st, work, status = batch.st, batch.work, batch.status
    o_th = work_offsets(model.n, model.own.shape[0])[5]
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for pp in range(p):
            th = 0.0
            for j in range(shr.shape[0]):
                th += mats[MAT_C, pp, shr[j]] * st[r, shr[j]]
            work[r, o_th + pp] = th


@kernel
def begin_step(model, plan, batch, step, dW0, draw, r0, r1):
    """First half of step ``step`` of replicates ``r0..r1-1`` (those with ``status < 0``): stage
    costs at ``t_step``, save-time moments, the bulk's affine coefficients ``c`` (and the twins'
    ``cy``) and the next shifts. ``dW0[r, draw]`` is the common-noise draw of the step."""
    own, n = model.own, model.n
    st, work, vec, status = batch.st, batch.work, batch.vec, batch.status
    coupling, dt = plan.coupling, plan.dt
    no = own.shape[0]
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, o_ry, o_t1, o_t2, o_acc = st_offsets(n, no)
    o_c, o_cy, o_rn, o_ryn, o_xb, _oth = work_offsets(n, no)
    w = model.width
    xr, xbr = V_XR * w, V_XBR * w
    nb = plan.n_agents - 1.0
    half = 0.5 * dt
    _references(model, plan, batch, r0, r1)
    # running cost at t_i (left-point rule)
    _bulk_cost(model, plan, RUNNING_COST, step, True, -1.0 / nb, vec, xbr, o_s1, o_s2, step, 0, o_acc, half, batch,
               r0, r1)
    _agent_cost(model, plan, RUNNING_COST, step, True, st, o_xa, work, o_xb, batch, o_acc + 1, half, r0, r1)
    if coupling:
        _set_own(own, vec, xr, st, o_ry, r0, r1, status)
        _bulk_cost(model, plan, RUNNING_COST, step, True, 0.0, st, o_mf, o_t1, o_t2, step, 1, o_acc + 2, half, batch,
                   r0, r1)
        _agent_cost(model, plan, RUNNING_COST, step, True, st, o_ya, st, o_mf, batch, o_acc + 3, half, r0, r1)
        _set_own(own, vec, xr, st, o_ref, r0, r1, status)
    slot = plan.save_slot[step]
    if slot >= 0:
        _save_moments(model, plan, batch, slot, r0, r1)
    # affine coefficients of the bulk update: the step of an agent with x_o = 0
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(no):
            o = own[j]
            vec[r, xr + o] = 0.0
            vec[r, xbr + o] = (nb * st[r, o_ref + j] + st[r, o_s1 + j] + st[r, o_xa + o]) / nb
    _affine_step(model, plan, batch, step, dW0, draw, vec, xbr, o_c, o_rn, o_ref, o_s1, r0, r1)
    if coupling:
        _affine_step(model, plan, batch, step, dW0, draw, st, o_mf, o_cy, o_ryn, o_ry, o_t1, r0, r1)
    theta_shared(model, batch, r0, r1)


@kernel
def _affine_step(model, plan, batch, step, dW0, draw, bv, bo, o_c, o_rn, o_ref, o_s, r0, r1):
    """The bulk's affine coefficients of step ``step``: ``c = dt (A 0 + B u(0, xbar) + Gamma
    xbar) + D0 dW0`` on the own rows into ``work[r, o_c:]`` (``x`` is ``V_XR``, zero on the own
    rows; ``xbar = bv[r, bo:]``), and the next reference ``ref + s / (N - 1)`` from ``st[r,
    o_ref:]`` and ``st[r, o_s:]`` into ``work[r, o_rn:]``. Called for the population (``xbar`` the
    others' mean) and for the twins (``xbar`` the mean field)."""
    own, mats, q0 = model.own, step_mats(model, plan, step), model.q0
    st, work, vec, status = batch.st, batch.work, batch.vec, batch.status
    w = model.width
    xr, tmp = V_XR * w, V_TMP * w
    nb = plan.n_agents - 1.0
    dt = plan.dt
    _drift(model, plan, step, 0, vec, xr, bv, bo, vec, tmp, r0, r1, status)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(own.shape[0]):
            o = own[j]
            v = dt * vec[r, tmp + o]
            for l in range(q0):
                v += mats[MAT_D0, o, l] * dW0[r, draw, l]
            work[r, o_c + j] = v
            work[r, o_rn + j] = st[r, o_ref + j] + st[r, o_s + j] / nb


@kernel
def _euler(model, plan, batch, o, with_own_noise, r0, r1):
    """``x += dt drift + D0 dW0`` (+ own noise on own rows if ``with_own_noise``) for
    ``x = st[r, o:o+n]``, the drift in ``V_TMP``, the noises in ``V_NOISE``, ``V_OWN_NOISE``."""
    own, st, vec, status = model.own, batch.st, batch.vec, batch.status
    dt = plan.dt
    w = model.width
    tmp, noise, own_noise = V_TMP * w, V_NOISE * w, V_OWN_NOISE * w
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for a in range(model.n):
            st[r, o + a] += dt * vec[r, tmp + a] + vec[r, noise + a]
        if with_own_noise:
            for j in range(own.shape[0]):
                st[r, o + own[j]] += vec[r, own_noise + j]


@kernel
def end_step(model, plan, batch, step, z, dW0, draw, r0, r1):
    """Second half of step ``step`` of replicates ``r0..r1-1``: combine the chunks, finish save-time
    statistics, step agent 0 (own draws ``z[r, draw, 0]``, common ``dW0[r, draw]``), its twin and
    the mean field limit; ``status[r] = step + 1`` on overflow."""
    own, mats, n, q0, qo = model.own, step_mats(model, plan, step), model.n, model.q0, model.qo
    st, work, vec, grid, totals, status = batch.st, batch.work, batch.vec, batch.grid, batch.totals, batch.status
    coupling, n_agents = plan.coupling, plan.n_agents
    no = own.shape[0]
    o_xa, o_ya, o_mf, o_ref, _os1, _os2, o_ry, _ot1, _ot2, _oacc = st_offsets(n, no)
    _oc, _ocy, o_rn, o_ryn, o_xb, _oth = work_offsets(n, no)
    w = model.width
    tmp, noise, own_noise = V_TMP * w, V_NOISE * w, V_OWN_NOISE * w
    _combine(n, no, True, batch.part, st, totals, status, r0, r1)
    slot = plan.save_slot[step]
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        for j in range(no):
            st[r, o_ref + j] = work[r, o_rn + j]
            if coupling:
                st[r, o_ry + j] = work[r, o_ryn + j]
        if slot >= 0:
            grid[r, slot, n + 1] = (grid[r, slot, n + 1] + totals[r, TOTAL_POWER]) / n_agents
            grid[r, slot, n + 2] = (grid[r, slot, n + 2] + totals[r, TOTAL_CHAOS]) / n_agents
        # common-noise increment D0 dW0 (all rows) plus agent 0's own noise on its own rows
        for a in range(n):
            v = 0.0
            for l in range(q0):
                v += mats[MAT_D0, a, l] * dW0[r, draw, l]
            vec[r, noise + a] = v
        for j in range(no):
            v = 0.0
            for l in range(qo):
                v += mats[MAT_DO, j, l] * z[r, draw, 0, l]
            vec[r, own_noise + j] = v
    if coupling:
        # twin of agent 0 (agent 0's feedback, the mean field in place of the others' mean)
        _drift(model, plan, step, 1, st, o_ya, st, o_mf, vec, tmp, r0, r1, status)
        _euler(model, plan, batch, o_ya, True, r0, r1)
        # the mean field limit, stepped by the same scheme (no own noise)
        _drift(model, plan, step, 0, st, o_mf, st, o_mf, vec, tmp, r0, r1, status)
        _euler(model, plan, batch, o_mf, False, r0, r1)
    _drift(model, plan, step, 1, st, o_xa, work, o_xb, vec, tmp, r0, r1, status)
    _euler(model, plan, batch, o_xa, True, r0, r1)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        bad = totals[r, TOTAL_OVERFLOW] > 0.0
        for a in range(n):
            bad = bad or not abs(st[r, o_xa + a]) <= OVERFLOW
            if coupling:
                bad = bad or not abs(st[r, o_ya + a]) <= OVERFLOW or not abs(st[r, o_mf + a]) <= OVERFLOW
        if bad:
            status[r] = step + 1


@kernel
def terminal(model, plan, batch):
    """Terminal cost and statistics at ``T`` of every replicate of the batch (``part``: a
    statistics-only pass over the bulk, see :func:`beamswarm.engine._kernels.bulk.make_pass`)."""
    own, n = model.own, model.n
    st, work, vec, grid, totals, scalars, status = (batch.st, batch.work, batch.vec, batch.grid, batch.totals,
                                                     batch.scalars, batch.status)
    coupling, n_agents = plan.coupling, plan.n_agents
    r0, r1 = 0, st.shape[0]
    no = own.shape[0]
    o_xa, o_ya, o_mf, o_ref, o_s1, o_s2, o_ry, o_t1, o_t2, o_acc = st_offsets(n, no)
    _oc, _ocy, _orn, _oryn, o_xb, _oth = work_offsets(n, no)
    xr, xbr = V_XR * model.width, V_XBR * model.width
    nb = n_agents - 1.0
    h_T = plan.n_steps
    slot = plan.save_slot[plan.n_steps]
    _combine(n, no, False, batch.part, st, totals, status, r0, r1)
    _references(model, plan, batch, r0, r1)
    # no control at T (the gains are not read)
    _bulk_cost(model, plan, TERMINAL_COST, 0, False, -1.0 / nb, vec, xbr, o_s1, o_s2, h_T, 0, o_acc, 0.5, batch, r0,
               r1)
    _agent_cost(model, plan, TERMINAL_COST, 0, False, st, o_xa, work, o_xb, batch, o_acc + 1, 0.5, r0, r1)
    if coupling:
        _set_own(own, vec, xr, st, o_ry, r0, r1, status)
        _bulk_cost(model, plan, TERMINAL_COST, 0, False, 0.0, st, o_mf, o_t1, o_t2, h_T, 1, o_acc + 2, 0.5, batch, r0,
                   r1)
        _agent_cost(model, plan, TERMINAL_COST, 0, False, st, o_ya, st, o_mf, batch, o_acc + 3, 0.5, r0, r1)
        _set_own(own, vec, xr, st, o_ref, r0, r1, status)
    _save_moments(model, plan, batch, slot, r0, r1)
    for r in range(r0, r1):
        if status[r] >= 0:
            continue
        grid[r, slot, n + 1] = (grid[r, slot, n + 1] + totals[r, TOTAL_POWER]) / n_agents
        grid[r, slot, n + 2] = (grid[r, slot, n + 2] + totals[r, TOTAL_CHAOS]) / n_agents
        scalars[r, 0] = (st[r, o_acc] + st[r, o_acc + 1]) / n_agents
        scalars[r, 1] = st[r, o_acc + 1]
        scalars[r, 2] = (st[r, o_acc + 2] + st[r, o_acc + 3]) / n_agents
        scalars[r, 3] = st[r, o_acc + 3]
        scalars[r, 4] = grid[r, slot, n + 2]


@kernel
def init_replicate(model, coupling, init_mean, init_F, zi, st, part):
    """Initial state of replicate 0 of ``st`` once every chunk's
    :func:`beamswarm.engine._kernels.bulk.init_rows` filled ``part[0]``; agent 0 starts from
    row 0 of ``zi`` (its chunk's draws)."""
    own, x0, n = model.own, model.x0, model.n
    no = own.shape[0]
    rank = zi.shape[1]
    o_xa, o_ya, o_mf, o_ref, _os1, _os2, o_ry, o_t1, o_t2, o_acc = st_offsets(n, no)
    for a in range(n):
        st[0, o_xa + a] = x0[a]
        st[0, o_mf + a] = x0[a]
    for j in range(no):
        v = init_mean[j]
        for l in range(rank):
            v += init_F[j, l] * zi[0, l]
        st[0, o_xa + own[j]] = v
        st[0, o_ref + j] = x0[own[j]]
        st[0, o_ry + j] = x0[own[j]]
    for a in range(n):
        st[0, o_ya + a] = st[0, o_xa + a]
    for j in range(4):
        st[0, o_acc + j] = 0.0
    _combine(n, no, True, part, st, np.zeros((1, N_TOTALS)), np.full(1, -1), 0, 1)
    if not coupling:
        for j in range(no):
            st[0, o_t1 + j] = 0.0
        for j in range(no * no):
            st[0, o_t2 + j] = 0.0
