"""Standard normals for the Monte Carlo engine: SFC64 and a 256-layer ziggurat in numba.

The bit generator is Chris Doty-Humphrey's SFC64 on a ``uint64[4]`` state ``(a, b, c, w)``
(``w`` a counter),

.. math::

    t = a + b + w,\\quad w \\leftarrow w + 1,\\quad a \\leftarrow b \\oplus (b \\gg 11),\\quad
    b \\leftarrow c + (c \\ll 3),\\quad c \\leftarrow \\mathrm{rotl}(c, 24) + t,

returning ``t``. Seeded from a :class:`numpy.random.SeedSequence` as numpy seeds
:class:`numpy.random.SFC64` (``(a, b, c) = generate_state(3, uint64)``, ``w = 1``, then 12
rounds discarded), so the raw 64-bit stream equals numpy's bit for bit.

Normals come from the Marsaglia-Tsang ziggurat with 256 layers of area ``v`` under
``f(x) = exp(-x^2/2)``, base layer ``[0, r]`` plus the tail beyond ``r = 3.6541528853610088``,
in the 52-bit form numpy uses: one 64-bit draw gives the layer (8 bits), the sign (1 bit) and a
52-bit magnitude; the magnitude is accepted at once when inside the layer's rectangle under the
next layer (98.5% of draws), otherwise the wedge is tested against ``f`` and the tail is
sampled by Marsaglia's method. The tables are computed here from that construction (double
precision, ``v`` from ``r`` through ``erfc``); they agree with numpy's to about ``1e-14``
relative but not bitwise. So the normals are not numpy's bit for bit: most differ from numpy's
draw for draw in the last bits (at most ``4e-14`` relative in ``10**7`` draws, with no draw
accepted by one and rejected by the other there, which would make the streams part). The
distribution is the exact normal either way, up to the tables' rounding.

The chunk-parallel driver of :mod:`beamswarm.engine._kernels` compiles ``_fill`` into its own
code; every kernel's cache is stamped with all kernel files (:mod:`beamswarm.engine._jit`), so
an edit here recompiles it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._jit import kernel

#: Layers of the ziggurat.
LAYERS = 256
#: Right edge of the base layer (start of the tail).
ZIGGURAT_R = 3.6541528853610088
#: Rounds the seeding discards (as numpy's SFC64).
_WARMUP = 12


def _ziggurat_tables():
    """``(ki, wi, fi)``: acceptance bounds (``uint64``), layer widths / 2**52 and ``f`` at the edges.

    Edges ``x_255 = r > x_254 > ... > x_1 > x_0 = 0`` with equal areas
    ``v = x_i (f(x_{i-1}) - f(x_i))``, ``v = r f(r) + int_r^inf f``; layer 0 is the base strip
    ``[0, v/f(r)] x [0, f(r)]`` of which ``[0, r]`` is in the rectangle and the rest the tail.
    """
    r = ZIGGURAT_R
    v = r * math.exp(-0.5 * r * r) + math.sqrt(math.pi / 2.0) * math.erfc(r / math.sqrt(2.0))
    m = 2.0 ** 52
    ki = np.zeros(LAYERS, dtype=np.uint64)
    wi = np.zeros(LAYERS)
    fi = np.zeros(LAYERS)
    q = v / math.exp(-0.5 * r * r)
    ki[0] = int(r / q * m)
    wi[0] = q / m
    wi[LAYERS - 1] = r / m
    fi[0] = 1.0
    fi[LAYERS - 1] = math.exp(-0.5 * r * r)
    x_hi = r
    for i in range(LAYERS - 2, 0, -1):
        x = math.sqrt(-2.0 * math.log(v / x_hi + math.exp(-0.5 * x_hi * x_hi)))
        ki[i + 1] = int(x / x_hi * m)
        x_hi = x
        fi[i] = math.exp(-0.5 * x * x)
        wi[i] = x / m
    for table in (ki, wi, fi):
        table.setflags(write=False)
    return ki, wi, fi


# read-only constants, passed to the kernel as arguments
_KI, _WI, _FI = _ziggurat_tables()
_INV_R = 1.0 / ZIGGURAT_R

_U11 = np.uint64(11)
_U3 = np.uint64(3)
_U24 = np.uint64(24)
_U40 = np.uint64(40)
_U1 = np.uint64(1)
_U8 = np.uint64(8)
_MASK8 = np.uint64(0xFF)
_MASK52 = np.uint64(0x000FFFFFFFFFFFFF)
_TO_UNIT = 1.0 / 9007199254740992.0


@numba.njit(inline="always")
def _next(a, b, c, w):
    """One SFC64 round: ``(output, a, b, c, w)``."""
    t = a + b + w
    return t, b ^ (b >> _U11), c + (c << _U3), ((c << _U24) | (c >> _U40)) + t, w + _U1


@kernel
def _advance(state, rounds):
    a, b, c, w = state[0], state[1], state[2], state[3]
    for _ in range(rounds):
        _, a, b, c, w = _next(a, b, c, w)
    state[0], state[1], state[2], state[3] = a, b, c, w


@kernel
def fill_raw(state, out):
    """Fill ``out`` (``uint64``) with the raw 64-bit outputs of SFC64; ``state`` advances in place."""
    a, b, c, w = state[0], state[1], state[2], state[3]
    for j in range(out.size):
        t, a, b, c, w = _next(a, b, c, w)
        out.flat[j] = t
    state[0], state[1], state[2], state[3] = a, b, c, w


@kernel
def _slow(state, r, ki, wi, fi):
    """The rest of one draw whose first 64 bits ``r`` fell outside the rectangles (1.5%).

    Continues numpy's loop: the wedge test, or the tail beyond ``r`` (Marsaglia 1964), and fresh
    draws after a rejection; ``state`` advances in place.
    """
    a, b, c, w = state[0], state[1], state[2], state[3]
    while True:
        idx = np.intp(r & _MASK8)
        r = r >> _U8
        rabs = (r >> _U1) & _MASK52
        x = float(np.int64(rabs)) * wi[idx] * (1.0 - 2.0 * float(np.int64(r & _U1)))
        if rabs < ki[idx]:
            break
        if idx == 0:
            while True:
                u, a, b, c, w = _next(a, b, c, w)
                xx = -_INV_R * math.log1p(-float(np.int64(u >> _U11)) * _TO_UNIT)
                u, a, b, c, w = _next(a, b, c, w)
                yy = -math.log1p(-float(np.int64(u >> _U11)) * _TO_UNIT)
                if yy + yy > xx * xx:
                    break
            x = -(ZIGGURAT_R + xx) if (rabs >> _U8) & _U1 else ZIGGURAT_R + xx
            break
        u, a, b, c, w = _next(a, b, c, w)
        if (fi[idx - 1] - fi[idx]) * (float(np.int64(u >> _U11)) * _TO_UNIT) + fi[idx] < math.exp(-0.5 * x * x):
            break  # under the density in the wedge
        r, a, b, c, w = _next(a, b, c, w)
    state[0], state[1], state[2], state[3] = a, b, c, w
    return x


@kernel
def _fill(state, flat, ki, wi, fi):
    a, b, c, w = state[0], state[1], state[2], state[3]
    for j in range(flat.size):
        r, a, b, c, w = _next(a, b, c, w)
        idx = np.intp(r & _MASK8)
        rabs = (r >> _U8 >> _U1) & _MASK52
        if rabs < ki[idx]:  # inside the rectangle: 98.5% of draws
            # rabs < 2**52: the signed conversion is exact; the sign by a product, without a branch
            flat[j] = float(np.int64(rabs)) * wi[idx] * (1.0 - 2.0 * float(np.int64((r >> _U8) & _U1)))
        else:
            state[0], state[1], state[2], state[3] = a, b, c, w
            flat[j] = _slow(state, r, ki, wi, fi)
            a, b, c, w = state[0], state[1], state[2], state[3]
    state[0], state[1], state[2], state[3] = a, b, c, w


def fill_standard_normal(state: np.ndarray, out: np.ndarray) -> None:
    """Fill the C-contiguous float64 array ``out`` with standard normals from the SFC64 ``state``.

    ``state`` (``uint64[4]``) advances in place, so consecutive fills continue one stream: two
    fills of ``n`` and ``m`` values give the same numbers as one fill of ``n + m``. The work is
    a ``nogil`` kernel, so threads fill their own buffers in parallel.
    """
    if out.dtype != np.float64 or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError("out: expected a writeable C-contiguous float64 array")
    _fill(state, out.reshape(-1), _KI, _WI, _FI)


# numpy's SeedSequence (pool of four 32-bit words; numpy/random/bit_generator.pyx), in uint64
# arithmetic masked to 32 bits
_M32 = np.uint64(0xFFFFFFFF)
_SS_INIT_A = np.uint64(0x43B0D7E5)
_SS_MULT_A = np.uint64(0x931E8875)
_SS_INIT_B = np.uint64(0x8B51F9DD)
_SS_MULT_B = np.uint64(0x58F38DED)
_SS_MIX_L = np.uint64(0xCA01F9DD)
_SS_MIX_R = np.uint64(0x4973F715)
_U16 = np.uint64(16)
_U32 = np.uint64(32)
_POOL = 4


@kernel
def _words(value, out, at):
    """The 32-bit words of the non-negative ``value``, least significant first (``0`` is one
    word), written to ``out[at:]``; returns the new end."""
    v = np.uint64(value)
    out[at] = v & _M32
    at += 1
    v = v >> _U32
    while v > 0:
        out[at] = v & _M32
        at += 1
        v = v >> _U32
    return at


@kernel
def _hashmix(value, h, mult):
    """SeedSequence's hash of one word: ``(hashed value, next hash constant)``."""
    v = (value ^ h) & _M32
    h = (h * mult) & _M32
    v = (v * h) & _M32
    return v ^ (v >> _U16), h


@kernel
def _mix(x, y):
    r = (_SS_MIX_L * x - _SS_MIX_R * y) & _M32
    return r ^ (r >> _U16)


@kernel
def seeded_states(seed_words, keys, out):
    """``out[k]`` = the SFC64 state of ``SFC64(SeedSequence(seed, spawn_key=keys[k]))``.

    ``seed_words``: the 32-bit words of the seed, least significant first (``[0]`` for 0), as
    ``uint64``; ``keys`` ``(K, L)`` non-negative spawn keys. numpy's SeedSequence, bit for bit
    (tests): the seed's words (padded with zeros to the pool size) followed by the words of each
    key entry are hashed into a pool of four words, which ``generate_state(3, uint64)``
    expands; then the state is warmed up as :func:`sfc64_state` does. About 0.2 us a stream
    against 40 us for building the SeedSequence in Python, which matters for many small
    replicates.
    """
    ent = np.zeros(_POOL + seed_words.shape[0] + 2 * keys.shape[1], dtype=np.uint64)
    pool = np.zeros(_POOL, dtype=np.uint64)
    for k in range(keys.shape[0]):
        end = seed_words.shape[0]
        for j in range(end):
            ent[j] = seed_words[j]
        if end < _POOL:
            for j in range(end, _POOL):
                ent[j] = 0
            end = _POOL
        for j in range(keys.shape[1]):
            end = _words(keys[k, j], ent, end)
        h = _SS_INIT_A
        for i in range(_POOL):
            pool[i], h = _hashmix(ent[i], h, _SS_MULT_A)
        for i_src in range(_POOL):
            for i_dst in range(_POOL):
                if i_src != i_dst:
                    v, h = _hashmix(pool[i_src], h, _SS_MULT_A)
                    pool[i_dst] = _mix(pool[i_dst], v)
        for i_src in range(_POOL, end):
            for i_dst in range(_POOL):
                v, h = _hashmix(ent[i_src], h, _SS_MULT_A)
                pool[i_dst] = _mix(pool[i_dst], v)
        # generate_state(3, uint64): six 32-bit words, paired little-endian
        h = _SS_INIT_B
        for w in range(3):
            lo, h = _hashmix(pool[(2 * w) % _POOL], h, _SS_MULT_B)
            hi, h = _hashmix(pool[(2 * w + 1) % _POOL], h, _SS_MULT_B)
            out[k, w] = lo | (hi << _U32)
        out[k, 3] = _U1
        _advance(out[k], _WARMUP)


def sfc64_state(seed_seq: np.random.SeedSequence) -> np.ndarray:
    """The SFC64 state (``uint64[4]``) numpy's ``SFC64(seed_seq)`` has after seeding."""
    state = np.empty(4, dtype=np.uint64)
    state[:3] = seed_seq.generate_state(3, np.uint64)
    state[3] = 1
    _advance(state, _WARMUP)
    return state
