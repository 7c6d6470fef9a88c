"""Regenerate every figure the README shows, into docs/ (so none can go stale).

    python analysis/figures.py [--out docs] [--only gap_vs_N.png,...] [--tiny]

Each figure is drawn by beamswarm.plotting (or an analysis script's figure function) from a
run of the library on a committed scenario, at the sizes the README quotes:

* ``gap_vs_N.png``, ``cost_vs_N.png``: the paper-scenario sweep of the README
  (``beamswarm sweep scenarios/paper.toml --agents 2,5,...,1000 --replicates 1000 --steps 100
  --seed 1``, run in memory: the same numbers);
* ``link_shared_los.png``: ``beamswarm link scenarios/shared_los.toml --snr-db 10 --threshold 0.5
  --agents 20 --replicates 100 --steps 200 --seed 12``;
* ``network_gap_vs_N.png``: ``analysis/network_study.py scenarios/paper.toml`` (exact theory on
  five graph families, N = 10..320);
* ``solve_paper.png``: ``beamswarm solve scenarios/paper.toml --method newton --plot``;
* ``nplayer_gap_vs_N.png``: ``analysis/nplayer_study.py`` (the N-player Nash equilibria of the
  paper, shared-LoS and systemic-risk scenarios against their limit, exact).

``--tiny`` runs every figure at a small size (the test suite's smoke run: same code, other
numbers). About 1.5 minutes in all at the full size on the 2-core development machine (AMD EPYC,
loaded by other work), most of it the network study.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

#: Sizes of each run: the README's, and a tiny one for the smoke test.
SIZES = {
    "full": {"sweep": dict(n_agents=[2, 5, 10, 20, 50, 100, 200, 500, 1000], replicates=1000, steps=100),
             "link": dict(n_agents=20, replicates=100, steps=200),
             "network": dict(sizes=[10, 20, 40, 80, 160, 320]),
             "solve": dict(steps=2000),
             "nplayer": dict(agents="2,3,5,10,20,50,100,200,500,1000,10000,100000", fit_from=10)},
    "tiny": {"sweep": dict(n_agents=[2, 5, 10], replicates=40, steps=20),
             "link": dict(n_agents=5, replicates=20, steps=20),
             "network": dict(sizes=[10, 20, 40]),
             "solve": dict(steps=100),
             "nplayer": dict(agents="2,5,10,20,50", fit_from=5)},
}


def paper_sweep(size):
    """The README's paper sweep: its gap and cost figures."""
    from beamswarm import load_scenario
    from beamswarm.plotting import plot_sweep
    from beamswarm.sweeps import sweep

    model = load_scenario(SCENARIOS / "paper.toml").model
    result = sweep(model, "mfg", rng=1, **SIZES[size]["sweep"])
    figs = plot_sweep(result)
    for name, fig in figs.items():
        if name not in ("gap_vs_N", "cost_vs_N"):
            plt.close(fig)
    return {"gap_vs_N.png": figs["gap_vs_N"], "cost_vs_N.png": figs["cost_vs_N"]}


def shared_los_link(size):
    """The README's link command on the shared-LoS scenario."""
    from beamswarm import load_scenario
    from beamswarm.link import link_report

    model = load_scenario(SCENARIOS / "shared_los.toml").model
    report = link_report(model, tau=0.5, snr_db=10.0, rng=12, **SIZES[size]["link"])
    return {"link_shared_los.png": report.plot()}


def _script(name):
    """An analysis script as a module (its figure function is what the README shows)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "analysis" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def network_gaps(size):
    """analysis/network_study.py's figure: the exact gap on five graph families."""
    study = _script("network_study")
    df = study.run_study(SCENARIOS / "paper.toml", **SIZES[size]["network"])
    return {"network_gap_vs_N.png": study.figure(df)}


def paper_solve(size):
    """``beamswarm solve scenarios/paper.toml --method newton --plot``."""
    from beamswarm import load_scenario, price_of_anarchy
    from beamswarm.plotting import plot_solve_report

    model = load_scenario(SCENARIOS / "paper.toml").model
    poa = price_of_anarchy(model, method="newton", **SIZES[size]["solve"])
    return {"solve_paper.png": plot_solve_report(poa, state_names=model.state_names)}


def nplayer_gaps(size):
    """analysis/nplayer_study.py's figure: the three finite-N errors on its three default scenarios."""
    from beamswarm.sweeps.core import parse_agents

    study = _script("nplayer_study")
    sizes = SIZES[size]["nplayer"]
    agents = parse_agents(sizes["agents"])
    results = [study.study(path, agents, sizes["fit_from"]) for path in study.DEFAULT_SCENARIOS]
    return {"nplayer_gap_vs_N.png": study.figure(results, sizes["fit_from"])}


#: Every figure the README shows, by the function that draws it (one call may draw several).
FIGURES = {"gap_vs_N.png": paper_sweep, "cost_vs_N.png": paper_sweep, "link_shared_los.png": shared_los_link,
           "network_gap_vs_N.png": network_gaps, "solve_paper.png": paper_solve, "nplayer_gap_vs_N.png": nplayer_gaps}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs"), help="folder of the PNGs (default: docs/)")
    ap.add_argument("--only", default=None, help="comma-separated file names of FIGURES (default: all)")
    ap.add_argument("--tiny", action="store_true", help="small runs (a smoke test; not the README's numbers)")
    args = ap.parse_args(argv)
    names = list(FIGURES) if args.only is None else args.only.split(",")
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        ap.error(f"--only: unknown figure {unknown[0]!r}; figures: {', '.join(FIGURES)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    size = "tiny" if args.tiny else "full"
    done = set()
    for name in names:
        if name in done:
            continue
        t0 = time.perf_counter()
        for fname, fig in FIGURES[name](size).items():
            if fname in names:
                fig.savefig(out / fname, dpi=110)
                print(f"wrote {out / fname}")
                done.add(fname)
            plt.close(fig)
        print(f"  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
