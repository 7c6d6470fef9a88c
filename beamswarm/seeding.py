"""How randomness is given to the public API: one argument, ``rng=``, and one rule for it.

Every function that draws random numbers (:func:`beamswarm.simulate`, :func:`beamswarm.compare`,
:func:`beamswarm.link.link_report`, :func:`beamswarm.sweep`, :func:`beamswarm.run_sweep`,
:func:`beamswarm.link.link_study`) takes ``rng=`` and turns it into one non-negative integer seed
with :func:`resolve_seed`; the integer is recorded in the result, so that a run can be repeated.

``None``
    fresh OS entropy (63 bits of a new :class:`numpy.random.SeedSequence`), recorded;
an int ``>= 0``
    the seed itself;
a :class:`numpy.random.SeedSequence`
    63 bits of its state (a pure function of its entropy and spawn key, so spawned children give
    distinct, reproducible seeds);
a :class:`numpy.random.Generator`
    one draw, for a single run only (a seeded Generator gives a reproducible run). A sweep, a
    study and a set of runs that must share one seed (``keyed=True``) refuse it: their seeds are
    keyed per point and batch (:func:`beamswarm.sweeps.point_seed` ``(seed, N, b)``), so that
    units give the same numbers in any order on any worker, and a Generator's state would make
    them depend on the order of the draws.
"""

from __future__ import annotations

import numbers

from .errors import SimulationError

#: Seeds drawn from entropy, a SeedSequence or a Generator are below ``2**SEED_BITS``.
SEED_BITS = 63


def resolve_seed(rng, *, keyed: bool = False, field: str = "rng", error=SimulationError) -> int:
    """The integer seed of ``rng`` (see the module's rule); ``keyed=True`` refuses a Generator.

    Raises
    ------
    error
        (default :class:`beamswarm.errors.SimulationError`) in one line naming ``field`` and the
        forms it takes.
    """
    import numpy as np

    if rng is None:
        return int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(64 - SEED_BITS))
    if isinstance(rng, np.random.SeedSequence):
        return int(rng.generate_state(1, np.uint64)[0] >> np.uint64(64 - SEED_BITS))
    if isinstance(rng, np.random.Generator):
        if keyed:
            raise error(f"{field}: a numpy Generator cannot seed this: its seeds are keyed per point and batch, "
                            f"(seed, N, b), so give an int or a numpy SeedSequence")
        return int(rng.integers(0, 2 ** SEED_BITS))
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        if int(rng) < 0:
            raise error(f"{field}: expected a non-negative seed, got {rng!r}")
        return int(rng)
    forms = "None, a non-negative int or a numpy SeedSequence" + ("" if keyed else " or Generator")
    raise error(f"{field}: expected {forms}, got {rng!r}")


__all__ = ["resolve_seed", "SEED_BITS"]
