"""The engine's sampler: SFC64 against numpy bit for bit, and the ziggurat's distribution."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from beamswarm.engine import _normal
from beamswarm.engine._normal import LANES, STATE_WORDS, fill_raw, fill_standard_normal, lanes_state, sfc64_state

SEED = 20240611
#: Significance level of every hypothesis test below (two-sided).
ALPHA = 1e-3
Z_CRIT = stats.norm.isf(ALPHA / 2)
#: Draws per sampler for the distribution tests.
DRAWS = 10 ** 7


@pytest.fixture(scope="module", params=["sfc64", "lanes"])
def normals(request):
    """10**7 normals of each sampler (the same tests check both)."""
    state = (sfc64_state if request.param == "sfc64" else lanes_state)(np.random.SeedSequence(SEED))
    out = np.empty(DRAWS)
    fill_standard_normal(state, out)
    return out


@pytest.mark.parametrize("seed, key", [(0, ()), (1, (0,)), (SEED, (3, 1, 2)), (2 ** 64 + 5, (7, 0))])
def test_raw_stream_is_numpys_sfc64(seed, key):
    bitgen = np.random.SFC64(np.random.SeedSequence(seed, spawn_key=key))
    state = sfc64_state(np.random.SeedSequence(seed, spawn_key=key))
    assert np.array_equal(state, bitgen.state["state"]["state"]), f"seed {seed}, key {key}"
    raw = np.empty(1000, dtype=np.uint64)
    fill_raw(state, raw[:400])
    fill_raw(state, raw[400:])  # the state advances in place
    assert np.array_equal(raw, bitgen.random_raw(1000)), f"seed {seed}, key {key}"
    assert np.array_equal(state, bitgen.state["state"]["state"]), f"seed {seed}, key {key}"


def test_compiled_seed_sequence_is_numpys():
    """The engine's streams: numpy's SeedSequence hashing redone in numba, bit for bit, over
    seeds of one to four 32-bit words (0, 2**32 - 1, 2**32, 128-bit OS entropy) and spawn keys
    of one to three entries, some beyond 32 bits."""
    from beamswarm.engine._rng import common_stream, common_streams, own_stream, own_streams

    g = np.random.default_rng(SEED)
    seeds = [0, 1, 2 ** 32 - 1, 2 ** 32, 2 ** 64 - 1, 2 ** 127 + 5, np.random.SeedSequence().entropy]
    seeds += [int(v) for v in g.integers(0, 2 ** 63, 40)]
    for seed in seeds:
        r, c = int(g.integers(0, 2 ** 40)) if seed % 2 else int(g.integers(0, 5000)), int(g.integers(0, 70))
        assert np.array_equal(own_stream(seed, r, c), sfc64_state(np.random.SeedSequence(seed, spawn_key=(r, 1, c))))
        assert np.array_equal(common_stream(seed, r), sfc64_state(np.random.SeedSequence(seed, spawn_key=(r, 0))))
    block = own_streams(SEED, 9, 3, 2)
    assert all(np.array_equal(block[j, c], own_stream(SEED, 9 + j, c)) for j in range(3) for c in range(2))
    assert np.array_equal(common_streams(SEED, 9, 2)[1], common_stream(SEED, 10))


def test_fills_continue_the_stream():
    one, two = np.empty(10_001), np.empty(10_001)
    fill_standard_normal(sfc64_state(np.random.SeedSequence(SEED)), one)
    state = sfc64_state(np.random.SeedSequence(SEED))
    fill_standard_normal(state, two[:3])
    fill_standard_normal(state, two[3:5000])
    fill_standard_normal(state, two[5000:].reshape(-1, 1))
    assert np.array_equal(one, two), f"seed {SEED}"


def test_rejects_non_contiguous_output():
    with pytest.raises(ValueError):
        fill_standard_normal(sfc64_state(np.random.SeedSequence(SEED)), np.empty((4, 4))[:, 0])


def test_same_algorithm_as_numpy_up_to_table_rounding():
    """numpy's ziggurat with tables recomputed here: equal draw for draw to ~1e-13 relative.

    The tables differ from numpy's in the last bits (so this is not bitwise), and a draw at a
    layer edge could be accepted by one and rejected by the other; none is in these 1e5 draws.
    """
    ours = np.empty(10 ** 5)
    fill_standard_normal(sfc64_state(np.random.SeedSequence(SEED)), ours)
    theirs = np.random.Generator(np.random.SFC64(np.random.SeedSequence(SEED))).standard_normal(ours.size)
    np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=0, err_msg=f"seed {SEED}")


def test_kolmogorov_smirnov(normals):
    p = stats.kstest(normals, "norm").pvalue
    assert p > ALPHA, f"KS p-value {p:.3g} <= alpha {ALPHA} (seed {SEED}, {DRAWS} draws)"


@pytest.mark.parametrize("name, power, expected, variance", [
    ("mean", 1, 0.0, 1.0),                 # E x = 0, Var x = 1
    ("second moment", 2, 1.0, 2.0),        # E x^2 = 1, Var x^2 = 3 - 1
    ("third moment", 3, 0.0, 15.0),        # E x^3 = 0, Var x^3 = E x^6 = 15
    ("fourth moment", 4, 3.0, 96.0),       # E x^4 = 3, Var x^4 = 105 - 9
])
def test_moments(normals, name, power, expected, variance):
    estimate = float(np.mean(normals ** power))
    z = (estimate - expected) / math.sqrt(variance / DRAWS)
    assert abs(z) < Z_CRIT, f"{name}: {estimate:.6g} vs {expected}, z = {z:.2f} (seed {SEED}, alpha {ALPHA})"


@pytest.mark.parametrize("edge", [3.0, 3.5, 4.0, 4.5, 5.0])
def test_tail_frequency(normals, edge):
    """Beyond ``|x| > edge``: 3 and 3.5 the layers and the tail, 4 to 5 the tail samplers only
    (beyond the base layers' edges, 3.654 for sfc64, 4.039 for lanes)."""
    p = math.erfc(edge / math.sqrt(2.0))
    count = int(np.sum(np.abs(normals) > edge))
    test = stats.binomtest(count, DRAWS, p)
    assert test.pvalue > ALPHA, (f"|x| > {edge}: {count} draws, expected {DRAWS * p:.1f}, p-value "
                                 f"{test.pvalue:.3g} (seed {SEED}, alpha {ALPHA})")


# ----------------------------------------------------------------------------- the lanes sampler
def test_lanes_seeding_is_numpys_and_each_lane_is_numpys_sfc64():
    """The compiled seeding equals the numpy reference (lanes_state), and lane l's raw outputs
    are numpy's SFC64 from lane l's state: positions l, l + LANES, ... of the stream are the
    ziggurat of that raw stream wherever it falls in a rectangle."""
    from beamswarm.engine._rng import own_stream, own_streams

    for seed, key in ((0, (0, 1, 0)), (SEED, (7, 1, 3)), (2 ** 70 + 1, (12345678901, 1, 2))):
        ref = lanes_state(np.random.SeedSequence(seed, spawn_key=key))
        assert np.array_equal(own_stream(seed, key[0], key[2], "lanes"), ref), f"seed {seed}, key {key}"
    block = own_streams(SEED, 4, 2, 3, "lanes")
    assert block.shape == (2, 3, STATE_WORDS)
    assert np.array_equal(block[1, 2], own_stream(SEED, 5, 2, "lanes"))
    state = lanes_state(np.random.SeedSequence(SEED))
    out = np.empty(64 * LANES)
    fill_standard_normal(state.copy(), out)
    for lane in (0, 5, LANES - 1):
        bitgen = np.random.SFC64()
        st = bitgen.state
        st["state"]["state"] = state[[lane, LANES + lane, 2 * LANES + lane, 3 * LANES + lane]]
        bitgen.state = st
        raw = bitgen.random_raw(64)
        idx = (raw & np.uint64(0x3FF)).astype(np.intp)  # 1024 layers, then the sign bit
        sign = 1.0 - 2.0 * ((raw >> np.uint64(10)) & np.uint64(1)).astype(float)
        rabs = (raw >> np.uint64(11)) & np.uint64((1 << 52) - 1)
        inside = rabs < _normal._KI10[idx]
        expected = rabs.astype(float) * _normal._WI10[idx] * sign
        got = out[lane::LANES]
        assert inside.sum() >= 55, f"lane {lane}: too few rectangle draws to compare (seed {SEED})"
        assert np.array_equal(got[inside], expected[inside]), f"lane {lane} (seed {SEED})"


@pytest.mark.parametrize("cuts", [(3,), (1, 2, 17, 40), (16, 1024, 1040), (5000,), (1023, 1025, 3000, 9999)])
def test_lanes_fills_continue_the_stream(cuts):
    """Any split of a fill (aligned or not to the lanes and the vector block) gives the same
    numbers and the same final state as one fill (the tail stream is consumed in position order)."""
    one, two = np.empty(10_007), np.empty(10_007)
    a = lanes_state(np.random.SeedSequence(SEED))
    b = a.copy()
    fill_standard_normal(a, one)
    edges = (0,) + cuts + (one.size,)
    for lo, hi in zip(edges[:-1], edges[1:]):
        fill_standard_normal(b, two[lo:hi])
    assert np.array_equal(one, two), f"cuts {cuts} (seed {SEED})"
    assert np.array_equal(a, b), f"cuts {cuts} (seed {SEED})"


@pytest.mark.parametrize("layers, edge", [(_normal.LAYERS, _normal.ZIGGURAT_R),
                                          (_normal.LANES_LAYERS, _normal.LANES_R)])
def test_ziggurat_edges_close_the_top_layer(layers, edge):
    """The base layer's edge is the root of the construction: the top rectangle ends at f(0) = 1
    (a sign change of the residual within a few ulps of the edge), and every layer has area v."""
    assert abs(_normal.ziggurat_residual(edge, layers)) < 1e-12
    assert _normal.ziggurat_residual(edge * (1 - 1e-12), layers) > 0 > _normal.ziggurat_residual(edge * (1 + 1e-12),
                                                                                                 layers)
    ki, wi, fi = _normal._ziggurat_tables(layers, edge)
    x = wi * 2.0 ** 52   # layer i's right edge x_i (layer 0: the base strip's v / f(r))
    v = x[0] * fi[-1]
    areas = x[1:] * (fi[:-1] - fi[1:])
    # double-precision recursion over <= 1024 layers: rounding accumulates to ~1e-13 relative
    np.testing.assert_allclose(areas, v, rtol=1e-10)


def test_lanes_state_is_checked():
    with pytest.raises(ValueError, match="state"):
        fill_standard_normal(np.zeros(7, dtype=np.uint64), np.empty(3))


def test_lanes_rounds_compile_to_vector_instructions():
    """The lanes' rounds are vectorised by the compiler (read from the assembly of a fresh,
    uncached compilation): 256- or 512-bit registers where the CPU has AVX2."""
    import llvmlite.binding as ll
    import numba

    if "+avx2" not in ll.get_host_cpu_features().flatten():
        pytest.skip("the host CPU has no AVX2")
    fresh = numba.njit(nogil=True)(_normal._rounds.py_func)
    fresh(lanes_state(np.random.SeedSequence(SEED)), np.empty(4 * LANES, dtype=np.uint64), 4)
    asm = fresh.inspect_asm(fresh.signatures[0])
    assert "ymm" in asm or "zmm" in asm, "the lanes' rounds did not vectorise"


def test_lanes_are_uncorrelated(normals):
    """Lag-k correlations for k = 1 .. 2 LANES (neighbouring lanes, and the same lane one round
    later): under independence sqrt(n) r_k is standard normal; Bonferroni over the lags at ALPHA.
    Also between the squares (dependence in scale)."""
    x = normals
    n = x.size
    lags = range(1, 2 * LANES + 1)
    crit = stats.norm.isf(ALPHA / (2 * 2 * len(lags)))
    sq = (x * x - 1.0) / math.sqrt(2.0)
    for k in lags:
        for name, v in (("x", x), ("x^2", sq)):
            z = float(np.dot(v[:-k], v[k:])) / math.sqrt(n - k)
            assert abs(z) < crit, f"lag {k} ({name}): z = {z:.2f} > {crit:.2f} (seed {SEED}, alpha {ALPHA})"


def test_lanes_streams_are_uncorrelated():
    """Neighbouring chunk streams of one replicate and the streams of neighbouring replicates:
    correlations of their draws (and squares) at the same positions, Bonferroni at ALPHA."""
    from beamswarm.engine._rng import own_streams

    n = 10 ** 6
    states = own_streams(SEED, 0, 2, 2, "lanes")
    draws = []
    for st in states.reshape(-1, STATE_WORDS):
        out = np.empty(n)
        fill_standard_normal(st, out)
        draws.append(out)
    pairs = [(0, 1), (0, 2), (1, 3), (2, 3)]
    crit = stats.norm.isf(ALPHA / (2 * 2 * len(pairs)))
    for i, j in pairs:
        for name, f in (("x", lambda v: v), ("x^2", lambda v: (v * v - 1.0) / math.sqrt(2.0))):
            z = float(np.dot(f(draws[i]), f(draws[j]))) / math.sqrt(n)
            assert abs(z) < crit, f"streams {i}, {j} ({name}): z = {z:.2f} (seed {SEED}, alpha {ALPHA})"
