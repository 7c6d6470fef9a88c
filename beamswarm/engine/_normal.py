"""Standard normals for the Monte Carlo engine: SFC64 and the ziggurat in numba.

Two samplers share the ziggurat construction below. ``"lanes"`` (the engine's default) advances
:data:`LANES` independent SFC64 generators together, so that the compiler turns their rounds
into vector instructions, and transforms their outputs in a branch-free pass with a 1024-layer
ziggurat (:data:`LANES_LAYERS`); the rare draws outside the rectangles (0.4%) are finished afterwards, in position order, from a separate SFC64 tail
stream. ``"sfc64"`` (the original sampler) is one SFC64 generator whose raw stream is numpy's
bit for bit, with the 256-layer ziggurat described next. A stream's state tells which sampler it belongs to by its length (4 words for
``"sfc64"``, :data:`STATE_WORDS` for ``"lanes"``), see :func:`fill_normals`.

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

The lanes sampler
-----------------
A state of :data:`STATE_WORDS` ``uint64`` words holds ``a, b, c, w`` of the :data:`LANES` lanes
(``LANES`` words each, lane-major within each), the four words of the tail stream and the
number ``p`` of normals drawn so far. Normal number ``p`` is the ziggurat of the next raw
output of lane ``p mod LANES`` (10 bits of layer, 1 of sign, 52 of magnitude); when it falls
outside the rectangles (0.4%), the wedge or tail test of that same draw, and any redraw, take
their bits from the tail stream. The tail stream
is consumed in the order of positions, so two fills of ``n`` and ``m`` normals give the same
numbers as one fill of ``n + m`` whatever the alignment. Per position the arithmetic is the
``"sfc64"`` sampler's with the larger tables (the sign is folded into a 2048-entry width
table, an exact negation). Lanes and the tail stream are seeded
from one :class:`numpy.random.SeedSequence` (``generate_state(3 (LANES + 1), uint64)``, three
words each, ``w = 1``, 12 rounds discarded, as numpy seeds :class:`numpy.random.SFC64`), so
each lane's raw stream is numpy's SFC64 from that state (tests). ``beamswarm bench`` reports
both samplers' rates.

The chunk-parallel driver of :mod:`beamswarm.engine._kernels` compiles ``_fill`` into its own
code; every kernel's cache is stamped with all kernel files (:mod:`beamswarm.engine._jit`), so
an edit here recompiles it.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ._jit import kernel

#: Layers of the ziggurat.
LAYERS = 256
#: Right edge of the base layer (start of the tail).
ZIGGURAT_R = 3.6541528853610088
#: Rounds the seeding discards (as numpy's SFC64).
_WARMUP = 12


#: Layers of the ``"lanes"`` sampler's ziggurat (four times fewer draws outside the rectangles:
#: 0.4% instead of 1.5%), and its base layer's right edge: the root of :func:`ziggurat_residual`.
LANES_LAYERS = 1024
LANES_R = 4.038849846109504


def ziggurat_residual(r: float, layers: int) -> float:
    """``v / x_1 + f(x_1) - 1`` for the edges built down from ``x_{layers-1} = r``: zero when the
    top layer's rectangle ends at ``f(0) = 1`` (``1`` if the edges run past the top first)."""
    v = r * math.exp(-0.5 * r * r) + math.sqrt(math.pi / 2.0) * math.erfc(r / math.sqrt(2.0))
    x = r
    for _ in range(layers - 2):
        a = v / x + math.exp(-0.5 * x * x)
        if a >= 1.0:
            return 1.0
        x = math.sqrt(-2.0 * math.log(a))
    return v / x + math.exp(-0.5 * x * x) - 1.0


def _ziggurat_tables(LAYERS=LAYERS, r=ZIGGURAT_R):
    """``(ki, wi, fi)``: acceptance bounds (``uint64``), layer widths / 2**52 and ``f`` at the edges.

    Edges ``x_{L-1} = r > x_{L-2} > ... > x_1 > x_0 = 0`` (``L = LAYERS``) with equal areas
    ``v = x_i (f(x_{i-1}) - f(x_i))``, ``v = r f(r) + int_r^inf f``; layer 0 is the base strip
    ``[0, v/f(r)] x [0, f(r)]`` of which ``[0, r]`` is in the rectangle and the rest the tail.
    """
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
_KI10, _WI10, _FI10 = _ziggurat_tables(LANES_LAYERS, LANES_R)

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
    return _finish(state, r, ki, wi, fi, _MASK8, _U8, ZIGGURAT_R, _INV_R)


@kernel
def _finish(state, r, ki, wi, fi, mask, shift, edge, inv_edge):
    """:func:`_slow` for a ziggurat of ``mask + 1`` layers (``shift`` bits of layer index) whose
    base layer ends at ``edge``."""
    a, b, c, w = state[0], state[1], state[2], state[3]
    while True:
        idx = np.intp(r & mask)
        r = r >> shift
        rabs = (r >> _U1) & _MASK52
        x = float(np.int64(rabs)) * wi[idx] * (1.0 - 2.0 * float(np.int64(r & _U1)))
        if rabs < ki[idx]:
            break
        if idx == 0:
            while True:
                u, a, b, c, w = _next(a, b, c, w)
                xx = -inv_edge * math.log1p(-float(np.int64(u >> _U11)) * _TO_UNIT)
                u, a, b, c, w = _next(a, b, c, w)
                yy = -math.log1p(-float(np.int64(u >> _U11)) * _TO_UNIT)
                if yy + yy > xx * xx:
                    break
            x = -(edge + xx) if (rabs >> _U8) & _U1 else edge + xx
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


# --------------------------------------------------------------------------- the lanes sampler
#: Independent SFC64 generators advanced together by the ``"lanes"`` sampler.
LANES = 16
#: Words of a ``"lanes"`` state: ``a, b, c, w`` of every lane, the tail stream, the position.
STATE_WORDS = 4 * LANES + 5
_TAIL = 4 * LANES
_POS = 4 * LANES + 4
#: Normals per vector pass (the raw outputs and the rejected positions stay in L1).
_BLOCK = 1024
# The sign bit (bit 10) folded into the layer index: 2048 entries, widths negated in the upper half.
_KIS = np.concatenate([_KI10, _KI10])
_WIS = np.concatenate([_WI10, -_WI10])
for _table in (_KIS, _WIS):
    _table.setflags(write=False)
_U10 = np.uint64(10)
_MASK10 = np.uint64(0x3FF)
_MASK11 = np.uint64(0x7FF)
_INV_LANES_R = 1.0 / LANES_R

#: Sampler names, and the length of their states.
SAMPLERS = {"lanes": STATE_WORDS, "sfc64": 4}


@numba.njit(inline="always")
def _lane_round(state, lane):
    """One SFC64 round (:func:`_next`) of lane ``lane`` of a ``"lanes"`` state, in place; its output."""
    t, a, b, c, w = _next(state[lane], state[LANES + lane], state[2 * LANES + lane], state[3 * LANES + lane])
    state[lane], state[LANES + lane], state[2 * LANES + lane], state[3 * LANES + lane] = a, b, c, w
    return t


@kernel
def _rounds(state, raw, rounds):
    """``rounds`` rounds of every lane: ``raw[g * LANES + l]`` is lane ``l``'s output of round ``g``.

    The loop over lanes has no dependence between iterations, so it compiles to vector
    instructions (the rotation to ``vprolq`` where AVX-512 has it; tests read the assembly).
    """
    for g in range(rounds):
        for l in range(LANES):
            raw[g * LANES + l] = _lane_round(state, l)


@kernel
def _transform(raw, out, rejected, m):
    """``out[q]`` = the ziggurat's rectangle value of ``raw[q]`` for ``q < m``, without a branch;
    the positions outside the rectangles go to ``rejected[:count]`` (in order); returns ``count``."""
    count = 0
    for q in range(m):
        r = raw[q]
        idx = r & _MASK11
        rabs = (r >> _U11) & _MASK52
        out[q] = float(np.int64(rabs)) * _WIS[idx]
        rejected[count] = q
        count += rabs >= _KIS[idx]
    return count


@kernel
def _lane_normal(state, lane):
    """One normal from lane ``lane`` (the head and tail of a fill not aligned to the lanes)."""
    t = _lane_round(state, lane)
    idx = t & _MASK11
    rabs = (t >> _U11) & _MASK52
    if rabs < _KIS[idx]:
        return float(np.int64(rabs)) * _WIS[idx]
    return _lanes_finish(state[_TAIL:_TAIL + 4], t)


@kernel
def _lanes_finish(tail, r):
    """The rest of a ``"lanes"`` draw outside the rectangles, from the tail stream."""
    return _finish(tail, r, _KI10, _WI10, _FI10, _MASK10, _U10, LANES_R, _INV_LANES_R)


@intrinsic
def _stack_words(typingctx, size):
    """A pointer to ``size`` 64-bit words on the stack of the calling kernel (``size`` a constant):
    the lanes' scratch, without a heap allocation per fill."""
    if not isinstance(size, types.IntegerLiteral):
        return None

    def codegen(context, builder, signature, args):
        return cgutils.alloca_once(builder, context.get_value_type(types.uint64), size=size.literal_value)

    return types.CPointer(types.uint64)(size), codegen


@kernel
def _fill_lanes(state, flat):
    """Fill ``flat`` with the next ``flat.size`` normals of the ``"lanes"`` stream ``state``."""
    n = flat.size
    p = state[_POS]
    j = 0
    while j < n and p % LANES != 0:
        flat[j] = _lane_normal(state, np.intp(p % LANES))
        j += 1
        p += 1
    if n - j >= LANES:
        raw = numba.carray(_stack_words(_BLOCK), _BLOCK)
        rejected = numba.carray(_stack_words(_BLOCK), _BLOCK)   # positions < _BLOCK, as uint64
        tail = state[_TAIL:_TAIL + 4]
        while n - j >= LANES:
            m = min(_BLOCK, (n - j) // LANES * LANES)
            _rounds(state, raw, m // LANES)
            out = flat[j:j + m]
            for i in range(_transform(raw, out, rejected, m)):
                q = rejected[i]
                out[q] = _lanes_finish(tail, raw[q])
            j += m
            p += m
    while j < n:
        flat[j] = _lane_normal(state, np.intp(p % LANES))
        j += 1
        p += 1
    state[_POS] = p


@kernel
def fill_normals(state, flat):
    """Fill the 1-d ``flat`` with standard normals from ``state``, of either sampler (told by
    its length: 4 words ``"sfc64"``, :data:`STATE_WORDS` ``"lanes"``)."""
    if state.shape[0] == 4:
        _fill(state, flat, _KI, _WI, _FI)
    else:
        _fill_lanes(state, flat)


def fill_standard_normal(state: np.ndarray, out: np.ndarray) -> None:
    """Fill the C-contiguous float64 array ``out`` with standard normals from ``state``.

    ``state`` is a stream of either sampler (``uint64[4]`` for ``"sfc64"``,
    ``uint64[STATE_WORDS]`` for ``"lanes"``); it advances in place, so consecutive fills
    continue one stream: two fills of ``n`` and ``m`` values give the same numbers as one fill
    of ``n + m``. The work is a ``nogil`` kernel, so threads fill their own buffers in parallel.
    """
    if out.dtype != np.float64 or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError("out: expected a writeable C-contiguous float64 array")
    if state.dtype != np.uint64 or state.ndim != 1 or state.shape[0] not in SAMPLERS.values():
        raise ValueError(f"state: expected a uint64 stream state of {sorted(SAMPLERS.values())} words")
    fill_normals(state, out.reshape(-1))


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
def _warmed(words, w0, out, o):
    """``out[o:o+4]`` = the SFC64 state from ``(a, b, c) = words[w0:w0+3]``, ``w = 1``, after
    the 12 rounds numpy discards."""
    out[o] = words[w0]
    out[o + 1] = words[w0 + 1]
    out[o + 2] = words[w0 + 2]
    out[o + 3] = _U1
    _advance(out[o:o + 4], _WARMUP)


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

    With ``out`` of :data:`STATE_WORDS` columns, the ``"lanes"`` states instead:
    ``generate_state(3 (LANES + 1), uint64)`` gives each lane and then the tail stream three
    words, each warmed up as above (:func:`lanes_state`).
    """
    generators = 1 if out.shape[1] == 4 else LANES + 1
    words = np.empty(3 * generators, dtype=np.uint64)
    tmp = np.empty(4, dtype=np.uint64)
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
        # generate_state(3 g, uint64): 6 g 32-bit words, paired little-endian, three per generator
        h = _SS_INIT_B
        for w in range(3 * generators):
            lo, h = _hashmix(pool[(2 * w) % _POOL], h, _SS_MULT_B)
            hi, h = _hashmix(pool[(2 * w + 1) % _POOL], h, _SS_MULT_B)
            words[w] = lo | (hi << _U32)
        if generators == 1:
            _warmed(words, 0, out[k], 0)
        else:
            for lane in range(LANES):
                _warmed(words, 3 * lane, tmp, 0)
                for j in range(4):
                    out[k, j * LANES + lane] = tmp[j]
            _warmed(words, 3 * LANES, out[k], _TAIL)
            out[k, _POS] = 0


def sfc64_state(seed_seq: np.random.SeedSequence) -> np.ndarray:
    """The SFC64 state (``uint64[4]``) numpy's ``SFC64(seed_seq)`` has after seeding."""
    state = np.empty(4, dtype=np.uint64)
    state[:3] = seed_seq.generate_state(3, np.uint64)
    state[3] = 1
    _advance(state, _WARMUP)
    return state


def lanes_state(seed_seq: np.random.SeedSequence) -> np.ndarray:
    """The ``"lanes"`` state (``uint64[STATE_WORDS]``) of ``seed_seq``, built with numpy's
    :class:`numpy.random.SFC64` (the reference the compiled seeding is tested against)."""
    words = seed_seq.generate_state(3 * (LANES + 1), np.uint64)
    state = np.zeros(STATE_WORDS, dtype=np.uint64)
    for g in range(LANES + 1):
        bitgen = np.random.SFC64()
        st = bitgen.state
        st["state"]["state"] = np.array([words[3 * g], words[3 * g + 1], words[3 * g + 2], 1], dtype=np.uint64)
        bitgen.state = st
        bitgen.random_raw(_WARMUP)
        abcw = bitgen.state["state"]["state"]
        if g < LANES:
            state[[g, LANES + g, 2 * LANES + g, 3 * LANES + g]] = abcw
        else:
            state[_TAIL:_TAIL + 4] = abcw
    return state
