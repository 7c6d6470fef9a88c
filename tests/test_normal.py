"""The engine's sampler: SFC64 against numpy bit for bit, and the ziggurat's distribution."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from beamswarm.engine._normal import fill_raw, fill_standard_normal, sfc64_state

SEED = 20240611
#: Significance level of every hypothesis test below (two-sided).
ALPHA = 1e-3
Z_CRIT = stats.norm.isf(ALPHA / 2)
DRAWS = 10 ** 6


@pytest.fixture(scope="module")
def normals():
    out = np.empty(DRAWS)
    fill_standard_normal(sfc64_state(np.random.SeedSequence(SEED)), out)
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
    ("fourth moment", 4, 3.0, 96.0),       # E x^4 = 3, Var x^4 = 105 - 9
])
def test_moments(normals, name, power, expected, variance):
    estimate = float(np.mean(normals ** power))
    z = (estimate - expected) / math.sqrt(variance / DRAWS)
    assert abs(z) < Z_CRIT, f"{name}: {estimate:.6g} vs {expected}, z = {z:.2f} (seed {SEED}, alpha {ALPHA})"


@pytest.mark.parametrize("edge", [3.5, 4.5])
def test_tail_frequency(normals, edge):
    """Beyond ``|x| > edge`` (3.5: layers and tail; 4.5: the tail sampler beyond r = 3.654 only)."""
    p = math.erfc(edge / math.sqrt(2.0))
    count = int(np.sum(np.abs(normals) > edge))
    test = stats.binomtest(count, DRAWS, p)
    assert test.pvalue > ALPHA, (f"|x| > {edge}: {count} draws, expected {DRAWS * p:.1f}, p-value "
                                 f"{test.pvalue:.3g} (seed {SEED}, alpha {ALPHA})")
