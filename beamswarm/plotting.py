"""Matplotlib figures. Every function takes results, draws, and returns the figure or axes.

The backend is whatever matplotlib picks; scripts and tests that write files call
``matplotlib.use("Agg")`` first (the CLI does).
"""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib.pyplot as plt

    return plt


def plot_solution(sol, ax=None, *, state_names=None):
    """``eta`` (solid) and ``chi`` (dashed) of one :class:`MeanFieldSolution` against time."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    n = sol.eta.shape[1]
    names = state_names or [f"x{i + 1}" for i in range(n)]
    for i in range(n):
        line, = ax.plot(sol.times, sol.eta[:, i], label=f"eta[{names[i]}]")
        ax.plot(sol.times, sol.chi[:, i], "--", color=line.get_color(), label=f"chi[{names[i]}]")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("eta (mean state), chi (offset)  [state units]")
    ax.set_title(f"{sol.concept.upper()} by {sol.method}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_differences(sol, ax=None):
    """L2 norm of consecutive iterate differences (the paper's Figs. 4b-7b), log scale."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    d = np.asarray(sol.differences)
    if d.size:
        ax.semilogy(np.arange(1, d.size + 1), np.maximum(d, 1e-300), "o-", ms=3, label=f"{sol.concept.upper()} {sol.method}")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, f"{sol.method}: not iterative\n(no iterate differences)", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_xlabel("iteration j")
    ax.set_ylabel("||iterate_j - iterate_(j-1)||_L2")
    ax.set_title(f"{sol.concept.upper()} iterate differences")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def plot_solve_report(poa, *, state_names=None):
    """A 2x2 figure: eta/chi and iterate differences for the MFG and the MFC."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    for row, sol in enumerate((poa.mfg, poa.mfc)):
        plot_solution(sol, axes[row, 0], state_names=state_names)
        plot_differences(sol, axes[row, 1])
    fig.suptitle(f"J_MFG = {poa.J_mfg:.6g}, J_MFC = {poa.J_mfc:.6g}, PoA = {poa.poa:.6f}")
    fig.tight_layout()
    return fig
