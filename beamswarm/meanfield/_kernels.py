"""Numba kernels of the Crank-Nicolson sweeps (arrays in, preallocated arrays out)."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def forward_sweep(inv_f, exp_f, rhs, eta0, out):
    """``out[i+1] = inv_f[i] @ (exp_f[i] @ out[i] - rhs[i] - rhs[i+1])``, ``out[0] = eta0``."""
    K, n = inv_f.shape[0], eta0.shape[0]
    tmp = np.empty(n)
    for a in range(n):
        out[0, a] = eta0[a]
    for i in range(K):
        for a in range(n):
            s = -rhs[i, a] - rhs[i + 1, a]
            for b in range(n):
                s += exp_f[i, a, b] * out[i, b]
            tmp[a] = s
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += inv_f[i, a, b] * tmp[b]
            out[i + 1, a] = s


@nb.njit(cache=True, nogil=True)
def backward_sweep(inv_b, exp_b, rhs, chiT, out):
    """``out[i] = inv_b[i] @ (exp_b[i] @ out[i+1] + rhs[i] + rhs[i+1])``, ``out[K] = chiT``."""
    K, n = inv_b.shape[0], chiT.shape[0]
    tmp = np.empty(n)
    for a in range(n):
        out[K, a] = chiT[a]
    for i in range(K - 1, -1, -1):
        for a in range(n):
            s = rhs[i, a] + rhs[i + 1, a]
            for b in range(n):
                s += exp_b[i, a, b] * out[i + 1, b]
            tmp[a] = s
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += inv_b[i, a, b] * tmp[b]
            out[i, a] = s
