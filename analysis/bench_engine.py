"""Benchmark the Monte Carlo engine (thin wrapper of ``beamswarm bench``).

Usage::

    python analysis/bench_engine.py [--agents 100000,1000000] [--steps 200] [--threads T] [--json]
"""

from __future__ import annotations

import sys

from beamswarm.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
