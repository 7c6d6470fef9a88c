"""Compile the engine ahead into numba's on-disk cache (``beamswarm warmup``), for CI images
and clusters: every kind of run (:mod:`beamswarm.engine._warm`) of the given models."""

from __future__ import annotations

from ..model.timevar import is_time_varying
from ..policy import build_policy
from . import _warm
from .bench import paper_models
from .simulation import simulate


def warmup(models=None, *, networks=True, threads=2, out=None) -> dict:
    """Compile the engine ahead (for CI images and clusters): both drivers for each model, on
    the complete graph and (``networks``, models with constant coefficients) on a ring, into
    numba's on-disk cache.

    ``models`` defaults to the paper scenario and its shared line-of-sight variant
    (:func:`beamswarm.engine.bench.paper_models`). Returns ``{kind: seconds}``.
    """
    if models is None:
        models = list(paper_models().values())
    times = {}
    for model in models:
        policy = build_policy(model, "mfg")
        for chunked, t in ((False, threads), (True, threads), (True, 1)):
            graphs = networks and not is_time_varying(model)  # networks take constant coefficients
            for net in ((None, _warm.tiny_network()) if graphs else (None,)):
                res = simulate(model, policy, rng=0, threads=t, network=net,
                               **_warm.tiny_sizes(chunked, net is not None))
                for kind, seconds in res.compile_times.items():
                    if kind not in times:
                        times[kind] = seconds
                        if out is not None:
                            print(f"{model.name}: {kind} {seconds:.1f} s", file=out, flush=True)
    return times
