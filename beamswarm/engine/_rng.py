"""Seeding and random streams of the Monte Carlo engine.

One integer seed determines everything. Every replicate ``r`` (its *global* index, so that
runs split into batches with ``replicate_offset`` reproduce one long run) owns independent
streams, derived with :class:`numpy.random.SeedSequence` spawn keys:

``(r, 0)``
    the common noise ``dW^0`` of replicate ``r`` (drawn only if the model has common noise);
``(r, 1, c)``
    the initial states, then the own noise, of agent chunk ``c`` (agents
    ``c*CHUNK .. (c+1)*CHUNK - 1``; the chunk size is fixed, independent of the thread count;
    2**14 agents keep a chunk's states and draws in a core's cache and give threads enough
    pieces to share).

Each stream is consumed in a fixed order: the chunk's initial-state normals (agent-major), then
step by step the ``(agents, q)`` own-noise normals of the chunk; the common stream gives ``q0``
normals per step. Drawing several steps at once therefore gives the same numbers as drawing
them one step at a time. A stream is the ``uint64[4]`` state of an SFC64 bit generator, seeded
exactly as :class:`numpy.random.SFC64` seeds itself from the same SeedSequence (the raw 64-bit
outputs are numpy's, bit for bit; the SeedSequence hashing is redone in numba,
:func:`beamswarm.engine._normal.seeded_states`, bitwise numpy's and about 100 times faster), and filled with normals by the numba ziggurat of
:mod:`beamswarm.engine._normal` (``fill_standard_normal``, ``nogil``, about 3 ns a normal
against numpy's 11.7 ns on the benchmark machine); its normals match numpy's to ``4e-14``
relative, not bitwise.

That is the ``"sfc64"`` sampler. The default, ``"lanes"``, gives every stream
:data:`~beamswarm.engine._normal.LANES` SFC64 lanes and a tail stream, all seeded from the
same ``SeedSequence(seed, spawn_key=key)`` (:func:`beamswarm.engine._normal.lanes_state`), and
is about 1.35 times faster; the keys, the order of consumption and the reproducibility for any
thread count and batch split are the same. The two samplers give different numbers.
"""

from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from ._normal import SAMPLERS, seeded_states

#: Number of agents per random stream and per unit of parallel work.
CHUNK = 2 ** 14

#: numpy's counterpart of every stream's bit generator (same raw outputs from the same seed).
BIT_GENERATOR = np.random.SFC64


def check_sampler(sampler) -> str:
    """The sampler's name, or a :class:`~beamswarm.errors.SimulationError` naming the choices."""
    if sampler not in SAMPLERS:
        raise SimulationError(f"sampler: expected one of {', '.join(map(repr, SAMPLERS))}, got {sampler!r}")
    return sampler


def _states(seed: int, keys, sampler: str = "sfc64") -> np.ndarray:
    """Stream states ``(len(keys), SAMPLERS[sampler])`` of ``SeedSequence(seed, spawn_key=key)`` for each key."""
    words = [seed & 0xFFFFFFFF]
    rest = seed >> 32
    while rest:
        words.append(rest & 0xFFFFFFFF)
        rest >>= 32
    out = np.empty((len(keys), SAMPLERS[sampler]), dtype=np.uint64)
    seeded_states(np.array(words, dtype=np.uint64), np.asarray(keys, dtype=np.uint64).reshape(len(keys), -1), out)
    return out


def common_stream(seed: int, replicate: int, sampler: str = "sfc64") -> np.ndarray:
    """The stream state of replicate ``replicate``'s common noise (``uint64[4]`` for ``"sfc64"``)."""
    return _states(seed, [(replicate, 0)], sampler)[0]


def common_streams(seed: int, first: int, count: int, sampler: str = "sfc64") -> np.ndarray:
    """``(count, words)``: :func:`common_stream` of the replicates ``first .. first + count - 1``."""
    return _states(seed, [(r, 0) for r in range(first, first + count)], sampler)


def own_streams(seed: int, first: int, count: int, chunks: int, sampler: str = "sfc64") -> np.ndarray:
    """``(count, chunks, words)``: :func:`own_stream` of every chunk of the replicates ``first .. first + count - 1``."""
    keys = [(r, 1, c) for r in range(first, first + count) for c in range(chunks)]
    return _states(seed, keys, sampler).reshape(count, chunks, SAMPLERS[sampler])


def own_stream(seed: int, replicate: int, chunk: int, sampler: str = "sfc64") -> np.ndarray:
    """The stream state of the initial states and own noise of one agent chunk of one replicate."""
    return _states(seed, [(replicate, 1, chunk)], sampler)[0]
