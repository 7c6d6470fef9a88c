"""``beamswarm warmup``: compile the engine ahead into numba's on-disk cache."""

from __future__ import annotations

import sys


def register(sub):
    p = sub.add_parser(
        "warmup", help="compile the engine ahead (for CI images and clusters)",
        description="Compile the Monte Carlo engine into numba's on-disk cache (NUMBA_CACHE_DIR, else "
                    "__pycache__ beside the sources), so that the first simulate, compare, sweep or study of "
                    "a process loads machine code instead of compiling it: both drivers (whole replicates, "
                    "and one replicate split over agent chunks), on the complete graph and on an interaction "
                    "network, for each scenario's model shape. Prints the seconds of each kind.",
    )
    p.add_argument("scenarios", nargs="*", metavar="scenario",
                   help="scenario TOML files whose model shapes to compile (default: the paper scenario and its "
                        "shared line-of-sight variant)")
    p.add_argument("--no-networks", action="store_true", help="skip the interaction-network kernels")
    p.set_defaults(func=run)


def run(args):
    from ..engine.warmup import warmup
    from ._common import load

    models = [load(path).model for path in args.scenarios] or None
    times = warmup(models, networks=not args.no_networks, out=sys.stdout)
    print(f"engine ready: {len(times)} kind(s), {sum(times.values()):.1f} s")
    return 0
