"""Grid methods for the forward-backward system: direct, fixed-point, Newton.

All three solve the same Crank-Nicolson (trapezoidal) discretization on the grid
``t_i = i h``, ``h = T/K``:

.. math::

    \\frac{\\eta_{i+1}-\\eta_i}{h} = \\tfrac12(a_i\\eta_i + a_{i+1}\\eta_{i+1})
        - \\tfrac12 G(\\chi_i + \\chi_{i+1}), \\qquad
    -\\frac{\\chi_{i+1}-\\chi_i}{h} = \\tfrac12(b_i\\chi_i + b_{i+1}\\chi_{i+1})
        + \\tfrac12(M_i\\eta_i + M_{i+1}\\eta_{i+1}),

with ``eta_0 = x0`` and ``chi_K = M_T eta_K``; Newton also discretizes the Riccati
equation for ``phi`` the same way and solves for all three at once.

A time-varying model enters as its coefficients stacked on the grid
(:func:`beamswarm.model.timevar.on_grid`): ``a_i, b_i, M_i`` and ``G_i`` are read at ``t_i``.
(A coefficient that jumps, ``"previous"`` interpolation, costs the trapezoid rule one order in
the interval of the jump.)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SolverError
from . import _equations as eq
from ..model.timevar import point

#: Status codes of the iterative methods (see :mod:`beamswarm.meanfield.solver`).
STATUS_CONVERGED = 0
STATUS_MAX_ITERATIONS = 1
STATUS_STALLED = 2
#: The fixed-point iteration gives up when its damping falls below this.
DAMPING_FLOOR = 1e-6


def coefficient_stacks(model, concept, phi):
    """``a_i, b_i, M_i`` on the grid from ``phi_i`` (arrays (K+1, n, n))."""
    a, b, M = eq.fb_coefficients(model, concept, phi)
    return a, b, np.broadcast_to(M, phi.shape)


def l2_norm(h, *arrays) -> float:
    """Discrete L2-in-time norm ``sqrt(h sum_i |y_i|^2)`` of stacked grid functions."""
    return float(np.sqrt(h * sum(np.sum(np.asarray(y) ** 2) for y in arrays)))


def fb_residual(model, concept, h, phi, eta, chi) -> float:
    """Largest scaled residual of the discrete forward-backward equations."""
    a, b, M = coefficient_stacks(model, concept, phi)
    G = model.G
    aeta = np.einsum("kij,kj->ki", a, eta)
    bchi = np.einsum("kij,kj->ki", b, chi)
    Meta = np.einsum("kij,kj->ki", M, eta)
    Gchi = eq.apply(G, chi)
    r_eta = (eta[1:] - eta[:-1]) / h - 0.5 * (aeta[:-1] + aeta[1:]) + 0.5 * (Gchi[:-1] + Gchi[1:])
    r_chi = (chi[1:] - chi[:-1]) / h + 0.5 * (bchi[:-1] + bchi[1:]) + 0.5 * (Meta[:-1] + Meta[1:])
    r0 = eta[0] - model.x0
    rT = chi[-1] - eq.fb_terminal(model, concept) @ eta[-1]
    scale_eta = 1.0 + np.max(np.abs(eta))
    scale_chi = 1.0 + np.max(np.abs(chi))
    # rate equations are scaled by the size of the terms they balance
    s_eta = scale_eta * (1.0 + np.max(np.abs(a))) + scale_chi * np.max(np.abs(G))
    s_chi = scale_chi * (1.0 + np.max(np.abs(b))) + scale_eta * (1.0 + np.max(np.abs(M)))
    return float(max(np.max(np.abs(r_eta)) / s_eta, np.max(np.abs(r_chi)) / s_chi,
                     np.max(np.abs(r0)) / scale_eta, np.max(np.abs(rT)) / scale_chi))


def riccati_residual(model, h, phi) -> float:
    """Largest scaled residual of the Crank-Nicolson Riccati equations."""
    f = eq.riccati_rhs(model, phi)
    r = (phi[1:] - phi[:-1]) / h + 0.5 * (f[:-1] + f[1:])
    rT = phi[-1] - eq.riccati_terminal(model)
    scale = 1.0 + np.max(np.abs(phi))
    return float(max(np.max(np.abs(r)) / (scale * (1.0 + np.max(np.abs(f)) / scale)), np.max(np.abs(rT)) / scale))


# --------------------------------------------------------------------- direct
def fb_matrix(model, concept, h, phi, coefficients=None):
    """Sparse matrix and right side of the discrete FB system, unknowns per node ``[eta_i, chi_i]``.

    This is the paper's ``[eta; chi] = Sigma [eta; chi] + Pi`` written as ``(I - Sigma) z = Pi``.
    ``coefficients=(a, b, M)`` overrides the concept's stacks (used to solve the paper's
    equations as printed, for comparison).
    """
    n = model.n
    Kp1 = phi.shape[0]
    a, b, M = coefficient_stacks(model, concept, phi) if coefficients is None else coefficients
    G = model.G
    G_at = (lambda i: G) if G.ndim == 2 else (lambda i: G[i])
    I = np.eye(n)
    rows, cols, vals = [], [], []

    def put(r0, c0, block):
        rr, cc = np.nonzero(block)
        rows.append(r0 + rr)
        cols.append(c0 + cc)
        vals.append(block[rr, cc])

    node = 2 * n
    rhs = np.zeros(Kp1 * node)
    # eta_0 = x0 : equation rows 0..n-1
    put(0, 0, I)
    rhs[:n] = model.x0
    for i in range(Kp1 - 1):
        e_i, c_i = i * node, i * node + n
        e_j, c_j = (i + 1) * node, (i + 1) * node + n
        r_eta = (i + 1) * node          # forward equation for interval i
        r_chi = i * node + n            # backward equation for interval i
        put(r_eta, e_j, I / h - 0.5 * a[i + 1])
        put(r_eta, e_i, -I / h - 0.5 * a[i])
        put(r_eta, c_i, 0.5 * G_at(i))
        put(r_eta, c_j, 0.5 * G_at(i + 1))
        put(r_chi, c_j, I / h + 0.5 * b[i + 1])
        put(r_chi, c_i, -I / h + 0.5 * b[i])
        put(r_chi, e_i, 0.5 * M[i])
        put(r_chi, e_j, 0.5 * M[i + 1])
    # chi_K = M_T eta_K
    last = (Kp1 - 1) * node
    put(last + n, last + n, I)
    put(last + n, last, -eq.fb_terminal(model, concept))
    mat = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(Kp1 * node,) * 2)
    return mat, rhs


def solve_direct(model, concept, h, phi, coefficients=None):
    """One sparse LU solve of the discrete FB system."""
    mat, rhs = fb_matrix(model, concept, h, phi, coefficients)
    z = spla.spsolve(mat, rhs)
    if not np.all(np.isfinite(z)):
        raise SolverError(f"{concept.upper()} direct solve: the discrete forward-backward system is singular")
    z = z.reshape(phi.shape[0], 2, model.n)
    return z[:, 0, :].copy(), z[:, 1, :].copy(), {"iterations": 1, "differences": np.array([]),
                                                  "status": STATUS_CONVERGED, "message": "solved (one sparse LU solve)"}


# ---------------------------------------------------------------- fixed point
def _sweeps(model, concept, h, phi):
    """Precomputed forward (eta given chi) and backward (chi given eta) CN sweeps."""
    from . import _kernels  # numba, for the fixed point only

    n = model.n
    a, b, M = coefficient_stacks(model, concept, phi)
    G = model.G
    I = np.eye(n)
    inv_f = np.linalg.inv(I - 0.5 * h * a[1:])        # (I - h/2 a_{i+1})^{-1}
    exp_f = I + 0.5 * h * a[:-1]
    inv_b = np.linalg.inv(I - 0.5 * h * b[:-1])       # (I - h/2 b_i)^{-1}
    exp_b = I + 0.5 * h * b[1:]
    MT = eq.fb_terminal(model, concept)
    Kp1 = phi.shape[0]

    inv_f, exp_f = np.ascontiguousarray(inv_f), np.ascontiguousarray(exp_f)
    inv_b, exp_b = np.ascontiguousarray(inv_b), np.ascontiguousarray(exp_b)
    M = np.ascontiguousarray(M)

    def forward(chi):
        eta = np.empty((Kp1, n))
        _kernels.forward_sweep(inv_f, exp_f, np.ascontiguousarray(0.5 * h * eq.apply(G, chi)), model.x0, eta)
        return eta

    def backward(eta):
        chi = np.empty((Kp1, n))
        Meta = np.ascontiguousarray(0.5 * h * np.einsum("kij,kj->ki", M, eta))
        _kernels.backward_sweep(inv_b, exp_b, Meta, MT @ eta[-1], chi)
        return chi

    return forward, backward


def solve_fixed_point(model, concept, h, phi, *, damping=0.5, tol=1e-11, max_iterations=5000):
    """Damped Picard iteration on the mean flow.

    ``eta^{j+1} = (1 - w) eta^j + w F(eta^j)``, where ``F`` solves the backward equation for
    ``chi`` given ``eta`` and then the forward equation for ``eta`` given ``chi``. If the
    iterate difference grows, the damping ``w`` is halved (the map's Jacobian may have
    eigenvalues far left of 1, where only small ``w`` contracts).

    Stops when ``d_j <= tol (1 + |(eta, chi)|)`` (status 0), after ``max_iterations``
    (status 1) or when ``w`` falls below :data:`DAMPING_FLOOR` (status 2); the last iterate
    is returned in every case. A non-finite iterate raises :class:`SolverError`.
    """
    forward, backward = _sweeps(model, concept, h, phi)
    Kp1 = phi.shape[0]
    eta = np.tile(model.x0, (Kp1, 1))
    chi = backward(eta)
    w = float(damping)
    diffs = []
    scale = l2_norm(h, eta)
    status = STATUS_MAX_ITERATIONS
    for it in range(1, max_iterations + 1):
        eta_new = (1.0 - w) * eta + w * forward(chi)
        chi_new = backward(eta_new)
        d = l2_norm(h, eta_new - eta, chi_new - chi)
        if not np.isfinite(d):
            raise SolverError(f"{concept.upper()} fixed-point iteration diverged at iteration {it}")
        diffs.append(d)
        eta, chi = eta_new, chi_new
        scale = max(scale, l2_norm(h, eta, chi))
        if d <= tol * (1.0 + scale):
            status = STATUS_CONVERGED
            break
        if it > 1 and d > diffs[-2]:
            w *= 0.5
            if w < DAMPING_FLOOR:
                status = STATUS_STALLED
                break
    last = diffs[-1] if diffs else float("nan")
    if status == STATUS_CONVERGED:
        message = f"converged in {len(diffs)} iterations (last iterate difference {last:.3g}, relative tolerance {tol:.0e})"
    elif status == STATUS_STALLED:
        message = (f"{concept.upper()} fixed-point iteration stalled after {len(diffs)} iterations: the damping fell "
                   f"below {DAMPING_FLOOR:g} (last iterate difference {last:.3g}); try method 'direct' or 'newton'")
    else:
        message = (f"{concept.upper()} fixed-point iteration did not converge in {len(diffs)} iterations "
                   f"(last iterate difference {last:.3g}, damping {w:.3g}); try method 'direct' or 'newton'")
    return eta, chi, {"iterations": len(diffs), "differences": np.array(diffs), "damping": w,
                      "status": status, "message": message}


# --------------------------------------------------------------------- Newton
def _kron(X, Y):
    """Stacked Kronecker products ``X_k (x) Y_k`` (broadcast over the leading axis)."""
    k = np.einsum("...ab,...cd->...acbd", X, Y)
    return k.reshape(k.shape[:-4] + (X.shape[-2] * Y.shape[-2], X.shape[-1] * Y.shape[-1]))


def _rowvec_map(v):
    """Matrices of ``delta -> delta @ v_k`` on row-major ``vec(delta)``, for a stack ``v`` (s, n)."""
    s, n = v.shape
    return _kron(np.broadcast_to(np.eye(n), (s, n, n)), v[:, None, :])


class _Coo:
    """Collects stacked dense blocks into one sparse matrix."""

    def __init__(self):
        self.rows, self.cols, self.vals = [], [], []

    def put(self, r0, c0, blocks):
        blocks = np.asarray(blocks)
        r0 = np.broadcast_to(np.asarray(r0), blocks.shape[:-2])
        c0 = np.broadcast_to(np.asarray(c0), blocks.shape[:-2])
        nr, nc = blocks.shape[-2:]
        rr = r0[..., None, None] + np.arange(nr)[:, None]
        cc = c0[..., None, None] + np.arange(nc)[None, :]
        rr, cc = np.broadcast_arrays(rr, cc)
        self.rows.append(rr.ravel())
        self.cols.append(cc.ravel())
        self.vals.append(np.broadcast_to(blocks, rr.shape).ravel())

    def matrix(self, size):
        return sp.csc_matrix((np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))), shape=(size, size))


def riccati_initial_guess(model, K):
    """Explicit Euler march of the Riccati equation backward on the grid (Newton's start).

    Explicit Euler is unstable on a stiff Riccati equation (``h |G phi|`` of order 1 or more: a
    small control weight) and can blow up where the equation has a solution, so a blow-up here
    says that the step is too long for this start, not that there is no solution on ``[0, T]``.
    """
    h = model.T / K
    phi = np.empty((K + 1, model.n, model.n))
    phi[-1] = eq.riccati_terminal(model)
    for i in range(K - 1, -1, -1):
        phi[i] = phi[i + 1] + h * eq.riccati_rhs(point(model, i + 1), phi[i + 1])
        if not np.all(np.isfinite(phi[i])) or np.max(np.abs(phi[i])) > 1e12:
            from .decoupling import decoupling_solution

            decoupling_solution(model, "mfg")    # the adaptive integration says whether there is a solution
            stiff = h * float(np.linalg.norm(point(model, K).G @ phi[-1], 2))
            raise SolverError(f"Newton's start, an explicit Euler march of the Riccati equation at step h = {h:.3g}, "
                              f"blew up near t={i * h:.6g}: the equation is stiff at this step (h |G phi_T| = "
                              f"{stiff:.3g}) but has a solution on [0, T] (the decoupling method integrates it "
                              f"adaptively); give more steps, or use the decoupling method")
    return phi


def solve_newton(model, concept, h, K, *, tol=1e-12, max_iterations=50):
    """Newton's method on the whole discretized system (phi, eta, chi) at once.

    Unknowns per node ``[vec(phi_i), eta_i, chi_i]`` (row-major vec); equations: the
    Crank-Nicolson Riccati, forward and backward equations with their boundary conditions.
    The Riccati equation makes the system nonlinear; each Newton step is one sparse banded
    solve. The start is an explicit Euler march of the Riccati equation, ``eta = x0`` and
    ``chi = 0``; a backtracking line search on the residual norm guards the first steps.

    Stops when the iterate difference ``d_j <= tol (1 + |(phi, eta, chi)|)`` (status 0) or
    after ``max_iterations`` (status 1, the last iterate is returned). A singular Jacobian
    or a non-finite iterate raises :class:`SolverError`.
    """
    n = model.n
    nn = n * n
    node = nn + 2 * n
    Kp1 = K + 1
    A, Gam, G = model.A, model.Gamma, model.G
    I = np.eye(n)
    In = np.eye(nn)
    MT = eq.fb_terminal(model, concept)
    phiT = eq.riccati_terminal(model)
    base_df = _kron(eq._t(A), I) + _kron(I, eq._t(A))

    def unpack(z):
        zz = z.reshape(Kp1, node)
        return zz[:, :nn].reshape(Kp1, n, n), zz[:, nn:nn + n], zz[:, nn + n:]

    def residual(z):
        phi, eta, chi = unpack(z)
        f = eq.riccati_rhs(model, phi)
        a, b, M = coefficient_stacks(model, concept, phi)
        aeta = np.einsum("kij,kj->ki", a, eta)
        bchi = np.einsum("kij,kj->ki", b, chi)
        Meta = np.einsum("kij,kj->ki", M, eta)
        Gchi = eq.apply(G, chi)
        F = np.zeros((Kp1, node))
        # node i rows: [phi-eq of interval i | eta-eq of interval i-1 (eta_0 at i=0) | chi-eq of interval i]
        F[:-1, :nn] = ((phi[1:] - phi[:-1]) / h + 0.5 * (f[:-1] + f[1:])).reshape(K, nn)
        F[-1, :nn] = (phi[-1] - phiT).ravel()
        F[0, nn:nn + n] = eta[0] - model.x0
        F[1:, nn:nn + n] = (eta[1:] - eta[:-1]) / h - 0.5 * (aeta[:-1] + aeta[1:]) + 0.5 * (Gchi[:-1] + Gchi[1:])
        F[:-1, nn + n:] = (chi[1:] - chi[:-1]) / h + 0.5 * (bchi[:-1] + bchi[1:]) + 0.5 * (Meta[:-1] + Meta[1:])
        F[-1, nn + n:] = chi[-1] - MT @ eta[-1]
        return F.ravel()

    def jacobian(z):
        phi, eta, chi = unpack(z)
        a, b, M = coefficient_stacks(model, concept, phi)
        Ib = np.broadcast_to(I, (Kp1, n, n))
        # d riccati_rhs / d phi = kron(A',I) + kron(I,A') - kron(I,(G phi)') - kron(phi G, I)
        df = base_df - _kron(Ib, np.swapaxes(G @ phi, -1, -2)) - _kron(phi @ G, Ib)
        d_aeta = -G @ _rowvec_map(eta)                      # d(a eta)/dphi = -G delta eta
        d_bchi = -_rowvec_map(eq.apply(G, chi))                   # d(b chi)/dphi = -delta G chi
        if concept == "mfg":
            d_Meta = _rowvec_map(eq.apply(Gam, eta))        # d(M eta) = delta Gamma eta
        else:
            d_Meta = eq._t(Gam) @ _rowvec_map(eta) + _rowvec_map(eq.apply(Gam, eta))
        i = np.arange(K)
        p0, e0, c0 = i * node, i * node + nn, i * node + nn + n
        p1, e1, c1 = p0 + node, e0 + node, c0 + node
        coo = _Coo()
        coo.put(p0, p0, -In / h + 0.5 * df[:-1])
        coo.put(p0, p1, In / h + 0.5 * df[1:])
        coo.put(c0, c1, I / h + 0.5 * b[1:])
        coo.put(c0, c0, -I / h + 0.5 * b[:-1])
        coo.put(c0, e0, 0.5 * M[:-1])
        coo.put(c0, e1, 0.5 * M[1:])
        coo.put(c0, p0, 0.5 * (d_bchi[:-1] + d_Meta[:-1]))
        coo.put(c0, p1, 0.5 * (d_bchi[1:] + d_Meta[1:]))
        coo.put(e1, e1, I / h - 0.5 * a[1:])
        coo.put(e1, e0, -I / h - 0.5 * a[:-1])
        coo.put(e1, c0, np.broadcast_to(0.5 * G, (K, n, n)) if G.ndim == 2 else 0.5 * G[:-1])
        coo.put(e1, c1, np.broadcast_to(0.5 * G, (K, n, n)) if G.ndim == 2 else 0.5 * G[1:])
        coo.put(e1, p0, -0.5 * d_aeta[:-1])
        coo.put(e1, p1, -0.5 * d_aeta[1:])
        last = K * node
        coo.put(last, last, In)
        coo.put(last + nn + n, last + nn + n, I)
        coo.put(last + nn + n, last + nn, -MT)
        coo.put(nn, nn, I)
        return coo.matrix(Kp1 * node)

    z = np.zeros((Kp1, node))
    z[:, :nn] = riccati_initial_guess(model, K).reshape(Kp1, nn)
    z[:, nn:nn + n] = model.x0
    z = z.ravel()
    F = residual(z)
    fnorm = np.linalg.norm(F)
    diffs = []
    status = STATUS_MAX_ITERATIONS
    for it in range(1, max_iterations + 1):
        dz = spla.spsolve(jacobian(z), -F)
        if not np.all(np.isfinite(dz)):
            raise SolverError(f"{concept.upper()} Newton: singular Jacobian at iteration {it}")
        step = 1.0
        for _ in range(30):
            z_new = z + step * dz
            F_new = residual(z_new)
            fn_new = np.linalg.norm(F_new)
            if np.isfinite(fn_new) and fn_new <= (1.0 - 1e-4 * step) * fnorm:
                break
            step *= 0.5
        phi_o, eta_o, chi_o = unpack(z)
        phi_n, eta_n, chi_n = unpack(z_new)
        d = l2_norm(h, eta_n - eta_o, chi_n - chi_o, phi_n - phi_o)
        if not np.isfinite(d) or not np.isfinite(fn_new):
            raise SolverError(f"{concept.upper()} Newton diverged at iteration {it} (the Riccati solution may blow up)")
        diffs.append(d)
        z, F, fnorm = z_new, F_new, fn_new
        if d <= tol * (1.0 + l2_norm(h, eta_n, chi_n, phi_n)):
            status = STATUS_CONVERGED
            break
    last = diffs[-1] if diffs else float("nan")
    if status == STATUS_CONVERGED:
        message = f"converged in {len(diffs)} iterations (last iterate difference {last:.3g}, relative tolerance {tol:.0e})"
    else:
        message = (f"{concept.upper()} Newton did not converge in {len(diffs)} iterations "
                   f"(last iterate difference {last:.3g})")
    phi, eta, chi = unpack(z)
    return phi.copy(), eta.copy(), chi.copy(), {"iterations": len(diffs), "differences": np.array(diffs),
                                                "status": status, "message": message}
