"""The fast exponential of the save-time power factor ``exp(-pw |theta|^2)``."""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel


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


@kernel(fastmath={"contract"})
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
