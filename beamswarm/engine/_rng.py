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
them one step at a time. The bit generator is :class:`numpy.random.SFC64`, the fastest of
numpy's generators on this kind of hardware (about 20% faster normals than PCG64) and of good
statistical quality.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import SimulationError

#: Number of agents per random stream and per unit of parallel work.
CHUNK = 2 ** 14

#: The bit generator of every stream.
BIT_GENERATOR = np.random.SFC64


def resolve_seed(rng) -> int:
    """The integer seed of a run (SPEC 7: ``None``, an int or a :class:`numpy.random.Generator`).

    ``None`` draws fresh OS entropy; a Generator contributes one draw, so a seeded Generator
    gives a reproducible run. The returned int is recorded in the result.
    """
    if rng is None:
        return int(np.random.SeedSequence().entropy)
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(0, 2 ** 63))
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        if int(rng) < 0:
            raise SimulationError(f"rng: expected a non-negative seed, got {rng!r}")
        return int(rng)
    raise SimulationError(f"rng: expected None, a non-negative int or a numpy Generator, got {rng!r}")


def common_stream(seed: int, replicate: int) -> np.random.Generator:
    """Generator of replicate ``replicate``'s common noise."""
    return np.random.Generator(BIT_GENERATOR(np.random.SeedSequence(seed, spawn_key=(replicate, 0))))


def own_stream(seed: int, replicate: int, chunk: int) -> np.random.Generator:
    """Generator of the initial states and own noise of one agent chunk of one replicate."""
    return np.random.Generator(BIT_GENERATOR(np.random.SeedSequence(seed, spawn_key=(replicate, 1, chunk))))
