"""The kernel plan: everything the kernels need, derived once from model, policies and sizes."""

from __future__ import annotations

import math

import numpy as np

from ..defaults import SAMPLER
from ..errors import ModelError
from ..model.timevar import is_time_varying, on_grid
from ..policy import AffinePolicy
from . import _kernels as kn
from ._rng import CHUNK


def _sample(policy: AffinePolicy, times, what: str):
    try:
        K, L, k = policy.sample(times)
    except ModelError as exc:
        raise ModelError(f"{what}: {exc}") from exc
    return K, L, k


class _Plan:
    """Everything the kernels need, derived once from model, policies and sizes.

    ``kernel_model`` and ``kernel_plan`` are the :class:`beamswarm.engine._kernels.Model` and
    :class:`beamswarm.engine._kernels.Plan` tuples every kernel takes.
    """

    def __init__(self, model, policy, deviator, n_agents, steps, save_every, coupling, injected, sampler=SAMPLER):
        self.model = model
        self.sampler = sampler
        self.N = n_agents
        self.steps = steps
        self.dt = dt = model.T / steps
        if is_time_varying(model):
            if "C" in model.schedules:
                raise ModelError("the engine reads the output map C as a constant; it cannot vary in time")
            # the coefficients at the left points t_0 .. t_{steps-1}, like the gains; the
            # per-step arrays below are built from them (_time_varying)
            tv, model = on_grid(model, np.arange(steps) * dt), model.frozen(0.0)
        else:
            tv = None
        self.coupling = bool(coupling)
        n, m = model.n, model.m
        # a model without an output map runs with one zero output row (the kernels' layout has p >= 1);
        # its tracking-error and power statistics are reported as NaN (beamswarm.engine.simulate)
        self.C = model.C if model.has_tracking_error else np.zeros((1, n))
        self.n, self.m, self.p = n, m, self.C.shape[0]
        shared = np.array(model.shared, dtype=bool)
        self.own = np.flatnonzero(~shared).astype(np.int64)
        self.shr = np.flatnonzero(shared).astype(np.int64)
        own = self.own
        self.no = no = own.size
        # own noise: only the columns of D that reach an agent's own states
        D_o = model.D[own]
        self.cols = np.flatnonzero(np.any(D_o != 0.0, axis=0))
        self.qo = self.cols.size
        if tv is not None:   # the columns that act at some step
            self.cols = np.flatnonzero(np.any(tv.D[:, own] != 0.0, axis=(0, 1)))
            self.qo = self.cols.size
        self.cols0 = np.flatnonzero(np.any(model.D0 != 0.0, axis=0)) if model.q0 else np.zeros(0, dtype=np.int64)
        if tv is not None and model.q0:
            self.cols0 = np.flatnonzero(np.any(tv.D0 != 0.0, axis=(0, 1)))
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
        self.rank = self.init_F.shape[1]
        self.x0 = np.ascontiguousarray(model.x0, dtype=float)
        self.pw = model.power_rate
        # gains on the left points t_0 .. t_{steps-1}
        times = np.arange(steps) * dt
        self.policy_name = policy.name
        Kg, Lg, kg = _sample(policy, times, "policy")
        if deviator is None:
            self.deviator_name = None
            K0, L0, k0 = Kg, Lg, kg
        else:
            self.deviator_name = deviator.name
            K0, L0, k0 = _sample(deviator, times, "deviator")
        gains = np.zeros((steps, 2, m, 2 * n + 1))
        for who, (Kx, Lx, kx) in enumerate(((Kg, Lg, kg), (K0, L0, k0))):
            gains[:, who, :, :n] = Kx
            gains[:, who, :, n:2 * n] = Lx
            gains[:, who, :, 2 * n] = kx
        # model matrices, stacked and zero padded (see beamswarm.engine._kernels)
        W = max(n, m, self.p, self.q0e, self.qo, 1)
        mats = np.zeros((kn.N_MATS, W, W))
        for index, mat in ((kn.MAT_A, model.A), (kn.MAT_B, model.B), (kn.MAT_GAMMA, model.Gamma), (kn.MAT_Q, model.Q),
                           (kn.MAT_R, model.R), (kn.MAT_QBAR, model.Qbar), (kn.MAT_S, model.S),
                           (kn.MAT_Q_T, model.Q_T), (kn.MAT_QBAR_T, model.Qbar_T), (kn.MAT_S_T, model.S_T),
                           (kn.MAT_C, self.C), (kn.MAT_D0, self.D0), (kn.MAT_DO, self.Do)):
            mats[index, :mat.shape[0], :mat.shape[1]] = mat
        Phi, Phiy, H = _bulk_maps(model, Kg, Lg, own, n, dt, n_agents)
        # save grid
        idx = np.arange(0, steps + 1, save_every)
        if idx[-1] != steps:
            idx = np.append(idx, steps)
        self.save_idx = idx
        save_slot = np.full(steps + 1, -1, dtype=np.int64)
        save_slot[idx] = np.arange(idx.size)
        self.n_saves = idx.size
        # chunks of agents (global indices) and their rows among the bulk agents 1..N-1
        self.nchunks = -(-n_agents // CHUNK)
        self.bounds = [(c * CHUNK, min((c + 1) * CHUNK, n_agents)) for c in range(self.nchunks)]
        chunk_rows = np.array([max(lo, 1) - 1 for lo, _ in self.bounds] + [n_agents - 1], dtype=np.int64)
        self.grid_width = 2 * n + 3
        self.kernel_model = kn.Model(mats=mats, own=self.own, shr=self.shr, x0=self.x0, n=n, m=m, p=self.p,
                                     q0=self.q0e, qo=self.qo, pw=float(self.pw),
                                     width=kn.scratch_width(n, m, self.p))
        #: the drivers' ``spec``: selects (and compiles) the one bulk pass of these sizes
        self.pass_spec = kn.pass_spec(self.no, self.qo)
        step_mats = np.zeros((0,) + mats.shape)
        if tv is not None:
            step_mats, Phi, Phiy, H = self._time_varying(tv, mats, Kg, Lg, scale)
        self.kernel_plan = kn.Plan(dt=float(dt), n_agents=float(n_agents), n_steps=steps, coupling=self.coupling,
                                   gains=gains, Phi=Phi, Phiy=Phiy, H=H, save_slot=save_slot, chunk_rows=chunk_rows,
                                   mats=step_mats)

    def _time_varying(self, cf, mats0, Kg, Lg, scale):
        """Per-step ``mats``, ``Phi``, ``Phiy`` and ``H`` from the coefficients ``cf`` stacked on the
        left points (:class:`beamswarm.model.timevar.GridCoefficients`; terminal weights at T): the
        same formulas as for a constant model, step by step."""
        steps, n, own, dt, N = self.steps, self.n, self.own, self.dt, self.N
        mats = np.repeat(mats0[None], steps, axis=0)
        Do = cf.D[:, own][:, :, self.cols] * scale
        D0 = cf.D0[:, :, self.cols0] * scale
        for index, stack in ((kn.MAT_A, cf.A), (kn.MAT_B, cf.B), (kn.MAT_GAMMA, cf.Gamma), (kn.MAT_Q, cf.Q),
                             (kn.MAT_R, cf.R), (kn.MAT_QBAR, cf.Qbar), (kn.MAT_S, cf.S), (kn.MAT_D0, D0),
                             (kn.MAT_DO, Do)):
            mats[:, index] = 0.0
            mats[:, index, :stack.shape[1], :stack.shape[2]] = stack
        Phi, Phiy, H = _bulk_maps(cf, Kg, Lg, own, n, dt, N)
        return np.ascontiguousarray(mats), Phi, Phiy, H

    def batch(self, replicates, grid, scalars, status):
        """Zeroed kernel work arrays (:class:`beamswarm.engine._kernels.Batch`) of ``replicates``
        replicates writing into the given outputs."""
        return kn.new_batch(replicates, self.N - 1, self.no, self.coupling, self.nchunks, self.n, self.m, self.p,
                            grid, scalars, status)

    def normals(self, replicates: int) -> int:
        """Standard normals one run of ``replicates`` replicates draws."""
        return replicates * (self.N * self.rank + self.steps * (self.N * self.qo + self.q0e))


def _bulk_maps(c, Kg, Lg, own, n, dt, n_agents):
    """The bulk update and cost maps per step from coefficients ``c`` (the model, or its
    coefficients stacked on the left points): ``Phi = I + dt (A - B K - (Gamma - B L)/(N-1))_oo``
    and ``Phiy`` (the twins, no mean term) for ``x_o <- Phi x_o + c + Do z``; ``H`` the quadratic
    part of the bulk's stage cost (``[:, 0]`` agents, ``[:, 1]`` twins, row ``steps`` terminal;
    see beamswarm.engine._kernels.replicate._bulk_cost)."""
    steps, no = Kg.shape[0], own.size
    tr = lambda X: np.swapaxes(X, -1, -2)  # noqa: E731
    AK = c.A - c.B @ Kg
    GL = c.Gamma - c.B @ Lg
    I = np.eye(no)
    ix = np.ix_(np.arange(steps), own, own)
    Phi = np.ascontiguousarray(I + dt * (AK[ix] - GL[ix] / (n_agents - 1)))
    Phiy = np.ascontiguousarray(I + dt * AK[ix])
    E = np.eye(n)[:, own]
    slope = -1.0 / (n_agents - 1)
    Md = E - slope * c.S @ E
    Mu = -(Kg @ E + slope * Lg @ E)
    KE = Kg @ E
    MdT = E - slope * c.S_T @ E
    H = np.zeros((steps + 1, 2, no, no))
    H[:steps, 0] = E.T @ c.Q @ E + tr(Md) @ c.Qbar @ Md + tr(Mu) @ c.R @ Mu
    H[:steps, 1] = E.T @ (c.Q + c.Qbar) @ E + tr(KE) @ c.R @ KE
    H[steps, 0] = E.T @ c.Q_T @ E + MdT.T @ c.Qbar_T @ MdT
    H[steps, 1] = E.T @ (c.Q_T + c.Qbar_T) @ E
    return Phi, Phiy, H
