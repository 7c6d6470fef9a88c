"""Matplotlib figures. Every function takes results or DataFrames, draws, and returns the figure
or axes; none reads a file or runs a computation of the theory (results carry what is drawn).

The backend is whatever matplotlib picks; scripts and tests that write files call
``matplotlib.use("Agg")`` first (the CLI does).
"""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib.pyplot as plt

    return plt


#: Axis labels of the mean field quantities. The model carries no units: a state is in the
#: scenario's own unit (the paper's angle, mrad in azel.toml), a cost in cost units.
ETA_LABEL = "eta: mean state [state unit]"
CHI_LABEL = "chi: offset of the value gradient [cost unit / state unit]"
TIME_LABEL = "time t [s]"


def _integer_ticks(axis):
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(integer=True))


def plot_solution(sol, ax=None, *, state_names=None):
    """``eta`` (mean state) and ``chi`` (offset of the value gradient, ``u = -R^-1 B'(phi x + chi)``)
    of one :class:`MeanFieldSolution` against time, on two axes (their units differ).

    ``ax``: a pair of axes (eta, chi), or None for a new figure. Returns the pair.
    """
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(2, 1, figsize=(6.5, 6), sharex=True)
    ax_eta, ax_chi = np.asarray(ax).reshape(-1)[:2]
    n = sol.eta.shape[1]
    names = state_names or [f"x{i + 1}" for i in range(n)]
    for i in range(n):
        ax_eta.plot(sol.times, sol.eta[:, i], label=f"eta[{names[i]}]")
        ax_chi.plot(sol.times, sol.chi[:, i], label=f"chi[{names[i]}]")
    ax_eta.set_ylabel(ETA_LABEL)
    ax_chi.set_ylabel(CHI_LABEL)
    ax_chi.set_xlabel(TIME_LABEL)
    ax_eta.set_title(f"{sol.concept.upper()} by {sol.method}")
    for a, what in ((ax_eta, "state"), (ax_chi, "state")):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, title=what, title_fontsize=8)
    return np.array([ax_eta, ax_chi])


def plot_differences(sol, ax=None):
    """L2-in-time norm of consecutive iterate differences (the paper's Figs. 4b-7b), log scale,
    against the iteration number (integer ticks). A method that does not iterate has none: the
    axis says so."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    d = np.asarray(sol.differences)
    if d.size:
        ax.semilogy(np.arange(1, d.size + 1), np.maximum(d, 1e-300), "o-", ms=3,
                    label=f"{sol.concept.upper()} by {sol.method}")
        ax.legend(fontsize=8, title="concept, method", title_fontsize=8)
    else:
        ax.text(0.5, 0.5, f"{sol.method}: not iterative\n(no iterate differences)", ha="center", va="center",
                transform=ax.transAxes)
    _integer_ticks(ax.xaxis)
    ax.set_xlabel("iteration j")
    ax.set_ylabel("||y_j - y_(j-1)||_L2 [state, cost units]")
    ax.set_title(f"{sol.concept.upper()} iterate differences, y = (eta, chi)")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def plot_solve_report(poa, *, state_names=None):
    """``beamswarm solve --plot``: eta and chi of the MFG (solid) and the MFC (dashed) on two axes,
    and, when the method iterates, the iterate differences of both on a third."""
    plt = _plt()
    iterative = any(np.asarray(s.differences).size for s in (poa.mfg, poa.mfc))
    fig, axes = plt.subplots(1, 3 if iterative else 2, figsize=(15 if iterative else 11, 4.4))
    n = poa.mfg.eta.shape[1]
    names = state_names or [f"x{i + 1}" for i in range(n)]
    colors = [f"C{i}" for i in range(n)]
    every = max(1, poa.mfg.times.size // 12)
    for sol, style in ((poa.mfg, dict(ls="-")), (poa.mfc, dict(ls="--", marker="o", mfc="none", ms=5,
                                                               markevery=every))):
        for i in range(n):   # MFC with hollow markers: visible where it coincides with the MFG (a PoA-1 block)
            label = f"{sol.concept.upper()}, {names[i]}"
            axes[0].plot(sol.times, sol.eta[:, i], color=colors[i], label=label, **style)
            axes[1].plot(sol.times, sol.chi[:, i], color=colors[i], label=label, **style)
    for ax, ylabel, title in ((axes[0], ETA_LABEL, "mean state eta"), (axes[1], CHI_LABEL, "offset chi")):
        ax.set_xlabel(TIME_LABEL)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, title="concept, state", title_fontsize=8)
    if iterative:
        ax = axes[2]
        for sol, style in ((poa.mfg, "o-"), (poa.mfc, "s--")):
            d = np.asarray(sol.differences)
            if d.size:
                ax.semilogy(np.arange(1, d.size + 1), np.maximum(d, 1e-300), style, ms=3, label=sol.concept.upper())
        _integer_ticks(ax.xaxis)
        ax.set_xlabel("iteration j")
        ax.set_ylabel("||y_j - y_(j-1)||_L2 [state, cost units]")
        ax.set_title("iterate differences, y = (eta, chi)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, title="concept", title_fontsize=8)
    method = poa.mfg.method
    fig.suptitle(f"{method}: J_MFG = {poa.J_mfg:.6g}, J_MFC = {poa.J_mfc:.6g}, PoA = {poa.poa:.6f} "
                 f"(cost units per agent)" + ("" if iterative else f"; {method} does not iterate"))
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------- sweeps
def _ci(table, col, level=0.95):
    from .stats import z_quantile

    return z_quantile(level) * table[col]


def plot_cost_vs_n(table, ax=None, *, level=0.95):
    """The per-agent cost against N, on two axes so that its N-dependence shows.

    Top: the exact ``J^N - J^inf`` at the run's dt (what Monte Carlo estimates) and in continuous
    time, each cost measured from the mean field limit at its own discretisation: the Euler
    scheme's time-step bias (about the same at every N, and far larger than the N-dependence)
    cancels, and is given in the title. Bottom: the Monte Carlo mean minus its exact expectation
    at this dt, with its ``level`` interval (zero within the interval when engine and theory
    agree; the plain estimate's interval is wider than ``J^N - J^inf``, which the gap figure
    resolves with the coupled estimator).

    ``ax``: a pair of axes (top, bottom) or None for a new figure; returns the pair.
    """
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(2, 1, figsize=(6.5, 6.4), sharex=True, height_ratios=(3, 2))
    top, bottom = np.asarray(ax).reshape(-1)[:2]
    N = table["N"].to_numpy(dtype=float)
    limit_dt = (table["cost_exact_discrete"] - table["gap_exact"]).to_numpy(dtype=float)
    top.plot(N, table["gap_exact"], "o-", ms=4, label="exact, Euler at this dt (what Monte Carlo estimates)")
    top.plot(N, table["cost_exact_finite_n"] - table["cost_mean_field"], "s--", ms=3, mfc="none",
             label="exact, continuous time")
    top.axhline(0.0, color="k", lw=0.8, ls=":", label="mean field limit (N = inf)")
    top.set_ylabel("J^N - J^inf, per agent [cost units]")
    bias = float(np.median(limit_dt) - table["cost_mean_field"].iloc[0])
    steps = int(table["steps"].iloc[0]) if "steps" in table else None
    top.set_title(f"Cost per agent vs N ({table['policy'].iloc[0]}" + (f", K = {steps} steps" if steps else "")
                  + f"), each from its own limit:\nthe time-step bias J^inf(dt) - J^inf = {bias:.4g} cancels",
                  fontsize=9)
    top.legend(fontsize=8)
    h = _ci(table, "cost_stderr", level).to_numpy()
    resid = (table["cost_mean"] - table["cost_exact_discrete"]).to_numpy(dtype=float)
    bottom.errorbar(N, resid, yerr=h, fmt="o", ms=4, capsize=3,
                    label=f"Monte Carlo mean - exact at this dt, {level:.0%} CI "
                          f"({int(table['replicates'].iloc[0])} replicates)")
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.set_ylabel("Monte Carlo - exact [cost units]")
    bottom.set_xlabel("number of agents N")
    bottom.legend(fontsize=8)
    for a in (top, bottom):
        a.set_xscale("log")
        a.grid(True, which="both", alpha=0.3)
    return np.array([top, bottom])


def plot_gap_vs_n(table, ax=None, *, level=0.95, fit=None):
    """|J^N - J^inf| on log-log axes: variance-reduced estimates with CIs, exact gaps, 1/N, and the
    fitted slope ``fit`` (a :class:`beamswarm.stats.PowerLawFit`, e.g. ``SweepResult.gap_fit``) if given."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4.2))
    N = table["N"].to_numpy(dtype=float)
    g = table["gap_mean"].to_numpy()
    h = _ci(table, "gap_stderr", level).to_numpy()
    how = ("cost - exact J^inf, no twins on a graph" if "cost-minus-exact-limit" in set(table.get("gap_method", []))
           else "coupled, control variate")
    ax.errorbar(N, np.abs(g), yerr=np.minimum(h, 0.999 * np.abs(g)), fmt="o", ms=4, capsize=3,
                label=f"Monte Carlo ({how}), {level:.0%} CI")
    ax.plot(N, np.abs(table["gap_exact"]), "-", label="exact gap at this dt")
    if fit is not None:
        lo, hi = fit.slope_ci
        ax.plot(N, fit.predict(N), ":", color="C3",
                label=f"fit: slope {fit.slope:.3f} [{lo:.3f}, {hi:.3f}]")
    ref = np.abs(table["gap_exact"].iloc[0]) * N[0] / N
    ax.plot(N, ref, color="gray", lw=0.8, ls="--", label="1/N reference")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of agents N")
    ax.set_ylabel("|J^N - J^inf|, per agent [cost units]")
    steps = f", K = {int(table['steps'].iloc[0])} steps" if "steps" in table else ""
    ax.set_title(f"Finite-N cost gap ({table['policy'].iloc[0]}, {int(table['replicates'].iloc[0])} replicates"
                 f"{steps})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_exploitability_vs_n(table, ax=None, *, fit=None):
    """Exact epsilon-Nash exploitability eps_N (what one agent gains by best responding), with the
    fitted slope ``fit`` (e.g. ``SweepResult.exploitability_fit``) if given."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4.2))
    N = table["N"].to_numpy(dtype=float)
    eps = table["exploitability"].to_numpy()
    ok = np.isfinite(eps) & (eps > 0)
    if ok.any():
        ax.loglog(N[ok], eps[ok], "o-", ms=4, label="exact eps_N")
        if fit is not None:
            ax.plot(N[ok], fit.predict(N[ok]), ":", label=f"fit: slope {fit.slope:.3f}")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no exploitability\n(not an MFG policy)", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("number of agents N")
    ax.set_ylabel("eps_N = J^N(policy) - J^N(best response) [cost units]")
    ax.set_title("Exploitability of the mean field strategy")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def plot_chaos_vs_n(table, ax=None, *, level=0.95):
    """Propagation of chaos: E|x_T^k - twin_T^k|^2 against N, with a 1/N reference."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4.2))
    N = table["N"].to_numpy(dtype=float)
    c = table["chaos"].to_numpy()
    h = _ci(table, "chaos_stderr", level).to_numpy()
    ax.errorbar(N, c, yerr=np.minimum(h, 0.999 * c), fmt="o-", ms=4, capsize=3, label=f"Monte Carlo, {level:.0%} CI")
    ax.plot(N, c[0] * N[0] / N, color="gray", lw=0.8, ls="--", label="1/N reference")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of agents N")
    ax.set_ylabel("E|x_T - twin_T|^2 [state units^2]")
    ax.set_title("Propagation of chaos (synchronous coupling)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_mean_over_time(times, mean_avg, mean_second, eta, *, n_agents, replicates, state_names, ax=None):
    """Empirical mean over agents against eta (if given): replicate average and the 95% spread of xbar_t."""
    plt = _plt()
    n = mean_avg.shape[1]
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4.2))
    var = np.maximum(np.einsum("sii->si", mean_second) - mean_avg**2, 0.0)
    for i in range(n):
        line, = ax.plot(times, mean_avg[:, i], label=f"mean of xbar[{state_names[i]}]")
        sd = np.sqrt(var[:, i])
        ax.fill_between(times, mean_avg[:, i] - 1.96 * sd, mean_avg[:, i] + 1.96 * sd, color=line.get_color(),
                        alpha=0.2, label=f"95% spread of xbar[{state_names[i]}]")
        if eta is not None:
            ax.plot(times, eta[:, i], "k--", lw=0.8, label="eta (mean field)" if i == 0 else None)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("empirical mean state [state units]")
    ax.set_title(f"Empirical mean over agents, N = {n_agents}, {replicates} replicates")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def plot_sweep(result) -> dict:
    """The figures of a :class:`beamswarm.sweeps.SweepResult`: ``{name: Figure}`` with cost, gap,
    exploitability and chaos against N, the N-player game against its limit (``nash_vs_N``,
    :func:`plot_nash_vs_n`), and the empirical mean over time at three N (plot_mean_over_n)."""
    plt = _plt()
    table = result.table
    figures = {}
    fig, axes = plt.subplots(2, 1, figsize=(6.5, 6.4), sharex=True, height_ratios=(3, 2))
    plot_cost_vs_n(table, axes)
    fig.tight_layout()
    figures["cost_vs_N"] = fig
    for name, draw in (("gap_vs_N", lambda ax: plot_gap_vs_n(table, ax, fit=result.gap_fit)),
                       ("exploitability_vs_N", lambda ax: plot_exploitability_vs_n(table, ax,
                                                                                   fit=result.exploitability_fit)),
                       ("chaos_vs_N", lambda ax: plot_chaos_vs_n(table, ax))):
        if name == "chaos_vs_N" and not np.isfinite(table["chaos"].to_numpy(dtype=float)).any():
            continue    # no mean field twins (a sweep on an interaction network): no chaos to draw
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        draw(ax)
        fig.tight_layout()
        figures[name] = fig
    if "cost_nash_exact" in table:
        figures["nash_vs_N"] = plot_nash_vs_n(result.nash_table(), fits=result.nash_fits, title=table["policy"].iloc[0])
    if result.paths:
        figures["mean_over_time"] = plot_mean_over_n(result.paths, state_names=result.state_names)
    return figures


def plot_mean_over_n(paths, *, state_names, count=3):
    """The empirical mean over agents against eta at a few N (the smallest, the largest and one in
    between, of ``paths``, ``{N: PointPaths}``), one panel each on a common scale: the 95% spread
    of xbar_t shrinks like 1/sqrt(N) around eta."""
    plt = _plt()
    Ns = sorted(paths)
    pick = sorted({Ns[0], Ns[len(Ns) // 2], Ns[-1]})[:count]
    fig, axes = plt.subplots(1, len(pick), figsize=(4.6 * len(pick), 4.2), sharey=True, squeeze=False)
    for ax, N in zip(axes[0], pick):
        p = paths[N]
        plot_mean_over_time(p.save_times, p.mean_avg, p.mean_second, p.eta, n_agents=p.N, replicates=p.replicates,
                            state_names=state_names, ax=ax)
        ax.set_title(f"N = {p.N}, {p.replicates} replicates", fontsize=9)
        if ax is not axes[0, 0]:
            ax.set_ylabel("")
            ax.get_legend().remove()
    fig.suptitle("Empirical mean over agents xbar_t against the mean field eta_t, at the smallest, a middle and the "
                 "largest N of the sweep", fontsize=10)
    fig.tight_layout()
    return fig


def plot_comparison(cmp, ax=None):
    """A :class:`beamswarm.comparison.Comparison`: the empirical mean with its spread, its exact mean at
    the run's dt (dotted) and the mean field eta (dashed)."""
    res = cmp.simulation
    ax = plot_mean_over_time(res.save_times, res.mean_avg, res.mean_second, None, n_agents=res.n_agents,
                             replicates=res.replicates, state_names=res.state_names, ax=ax)
    idx = cmp.save_indices
    exact = cmp.reference.discrete.mean[idx]
    eta = cmp.reference.limit_discrete.eta[idx]
    for i in range(exact.shape[1]):
        ax.plot(res.save_times, exact[:, i], ":", color="k", lw=1.0, label="exact E xbar at this dt" if i == 0 else None)
        ax.plot(res.save_times, eta[:, i], "--", color="gray", lw=0.8, label="eta (N = inf)" if i == 0 else None)
    verdict = cmp.joint.verdict_line
    ax.set_title(f"{cmp.label}: N = {res.n_agents}, R = {res.replicates}; MC vs exact {verdict} "
                 f"(alpha {cmp.alpha:g})")
    ax.legend(fontsize=7)
    return ax


def plot_simulation(res, ax=None):
    """Replicate average of the empirical mean over agents with the 95% spread of xbar_t."""
    ax = plot_mean_over_time(res.save_times, res.mean_avg, res.mean_second, None, n_agents=res.n_agents,
                             replicates=res.replicates, state_names=res.state_names, ax=ax)
    ax.set_title(f"{res.policy}: N = {res.n_agents}, R = {res.replicates}, K = {res.steps}")
    return ax


def plot_exact(ex, ax=None, *, state_names=None):
    """Exact mean of the empirical mean with +-1.96 of its standard deviation, against eta."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4.2))
    n = ex.mean.shape[1]
    names = state_names or [f"x{i + 1}" for i in range(n)]
    sd = 1.96 * np.sqrt(np.maximum(np.einsum("sii->si", ex.mean_cov), 0.0))
    for i in range(n):
        line, = ax.plot(ex.times, ex.mean[:, i], label=f"E xbar[{names[i]}]")
        ax.fill_between(ex.times, ex.mean[:, i] - sd[:, i], ex.mean[:, i] + sd[:, i], color=line.get_color(), alpha=0.2)
        ax.plot(ex.times, ex.eta[:, i], "k--", lw=0.8, label="eta (N = inf)" if i == 0 else None)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("empirical mean state [state units]")
    ax.set_title(f"exact moments ({ex.method}), N = {ex.n_agents:g}, policy {ex.policy}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def plot_levels_and_differences(times, levels, differences, *, ylabel, difference_label, title, xlabel,
                                exact_label="exact", level=0.95):
    """Levels of several series (top) and pathwise differences of pairs of them (bottom).

    Each series is a Monte Carlo mean with its ``level`` band (``mean +- z stderr``) and an
    exact line (dashed); a difference ``a - b`` is drawn in the colour of ``a``.

    Parameters
    ----------
    times : ndarray (S,)
    levels : dict
        ``{name: (mean, stderr, exact)}``, arrays of shape ``(S,)``.
    differences : dict
        ``{(a, b): (mean, stderr, exact)}`` for the difference ``a - b`` of two levels (on the
        same random numbers, so its standard error is that of the pathwise difference).
    ylabel, difference_label, title, xlabel : str
        Labels of the top and bottom y axes, the title and the time axis (with units).
    exact_label : str
        Legend text of the exact lines of the levels (e.g. ``"exact (Euler, K=200)"``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .stats import z_quantile

    plt = _plt()
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colors = {name: cycle[i % len(cycle)] for i, name in enumerate(levels)}
    z = z_quantile(level)
    band = f"{level:.0%} band"
    fig, (ax, axd) = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True, height_ratios=(3, 2))
    for name, (m, se, ex) in levels.items():
        ax.fill_between(times, m - z * se, m + z * se, color=colors[name], alpha=0.25, lw=0)
        ax.plot(times, m, color=colors[name], lw=1.2, label=f"{name}: Monte Carlo mean, {band}")
        ax.plot(times, ex, color=colors[name], lw=1.0, ls="--", label=f"{name}: {exact_label}")
    for (a, b), (d, se, ex) in differences.items():
        color = colors.get(a, "k")
        axd.fill_between(times, d - z * se, d + z * se, color=color, alpha=0.25, lw=0)
        axd.plot(times, d, color=color, lw=1.2, label=f"{a} - {b}: Monte Carlo (same noise), {band}")
        axd.plot(times, ex, color=color, lw=1.0, ls="--", label=f"{a} - {b}: exact")
    axd.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel(ylabel)
    axd.set_ylabel(difference_label)
    ax.set_title(title)
    axd.set_xlabel(xlabel)
    ax.legend(fontsize=7, ncol=2)
    if differences:
        axd.legend(fontsize=7)
    ax.grid(alpha=0.3)
    axd.grid(alpha=0.3)
    fig.tight_layout()
    return fig


#: The y-axis label of each link metric (:data:`beamswarm.link.LINK_METRICS`); [1]: dimensionless.
LINK_AXIS_LABELS = {"power": "power factor h [1]", "outage": "outage probability [1]",
                    "ber": "bit-error rate [1]", "capacity": "capacity [bit per channel use]",
                    "link_up": "probability both directions up [1]", "pair_power": "round-trip power factor [1]"}


def plot_link_report(report, axes=None, *, level=0.95):
    """Link metrics over time: Monte Carlo means with ``level`` error bars against the exact values.

    One panel per metric of a :class:`~beamswarm.link.LinkReport` (its ``metrics`` and their
    ``descriptions``); returns the figure.
    """
    from .stats import z_quantile

    plt = _plt()
    if axes is None:
        fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True)
    axes = np.asarray(axes).reshape(-1)
    fig = axes[0].figure
    z = z_quantile(level)
    t = report.times
    for ax, m in zip(axes, report.metrics):
        est = report.mc[m]
        ax.errorbar(t, est.value, yerr=z * est.stderr, fmt="o", ms=3, lw=1, capsize=2,
                    label=f"Monte Carlo, {level:.0%} CI")
        ax.plot(t, report.exact[m], "-", lw=1.2, label=f"exact (Euler, K={report.steps})")
        ax.set_title(f"{m}: {report.descriptions[m]}", fontsize=9)
        ax.set_ylabel(LINK_AXIS_LABELS.get(m, f"{m} [1]"), fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[-3:]:
        ax.set_xlabel("time t [s]")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{report.name}: policy {report.policy}, N = {report.n_agents}, R = {report.replicates}, "
                 f"tau = {report.tau:g}, snr = {report.snr_db:g} dB", fontsize=10)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------- studies
def _field_label(column: str) -> str:
    """An axis label with the unit of a study's varied field (docs/scenarios.md)."""
    if column.endswith(" (scale)"):
        return f"{column[:-len(' (scale)')]}: scale factor on the scenario's value [1]"
    units = {"T": "s", "optical.divergence": "theta unit"}
    return f"{column} [{units.get(column, 'unit of the key, docs/scenarios.md')}]"


def plot_study(table, columns, *, policy, agents) -> dict:
    """PoA and the fitted slope of the gap in N (with its interval) against each varied field of a
    parameter study, one line per combination of the other fields' values.

    Lines that coincide are drawn with distinct markers and dash patterns, and the figure says
    that they coincide and by how much they differ at most (a PoA that does not depend on a
    field is a finding, not a drawing error).

    Parameters
    ----------
    table : pandas.DataFrame
        The study's table (``StudyResult.table``): one row per (point, N).
    columns : list of str
        The varied fields' columns, first varying slowest.
    policy : str
    agents : sequence of int
        The N of the sweeps (the slope's fit range).
    """
    plt = _plt()
    t = table.drop_duplicates("point")
    figs = {}
    markers, dashes = "osD^v<>", ["-", "--", ":", "-."]
    span = f"N = {min(agents)}..{max(agents)}"
    for col in columns:
        others = [c for c in columns if c != col]
        groups = list(t.groupby(others, sort=False)) if others else [((), t)]
        for quantity, ylabel, title in (
                ("PoA", "price of anarchy J_MFG / J_MFC [1]", f"Price of anarchy ({policy} against the social optimum)"),
                ("gap_slope", "slope of |J^N - J^inf| in N [1]", f"Order in N of the finite-N gap ({span}, 95% CI)")):
            fig, ax = plt.subplots(figsize=(6.2, 4.4))
            ys = []
            for j, (key, g) in enumerate(groups):
                key = key if isinstance(key, tuple) else (key,)
                label = ", ".join(f"{c} = {k:g}" if isinstance(k, (int, float)) else f"{c} = {k}"
                                  for c, k in zip(others, key)) or None
                x = g[col].to_numpy(dtype=float)
                y = g[quantity].to_numpy(dtype=float)
                ys.append(y)
                style = dict(marker=markers[j % len(markers)], ls=dashes[j % len(dashes)], ms=7 - j % 4,
                             mfc="none" if j % 2 else None, label=label)
                if quantity == "gap_slope":
                    err = np.vstack([y - g["gap_slope_ci_low"].to_numpy(dtype=float),
                                     g["gap_slope_ci_high"].to_numpy(dtype=float) - y])
                    ax.errorbar(x, y, yerr=err, capsize=3, **style)
                else:
                    ax.plot(x, y, **style)
            if quantity == "gap_slope":
                ax.axhline(-1.0, color="0.6", lw=0.8, ls="--", label="order -1 (1/N)")
            note = _coincide_note(ys, quantity)
            ax.set_xlabel(_field_label(col))
            ax.set_ylabel(ylabel)
            ax.set_title(f"{title}\nagainst {col}" + (f"\n({note})" if note else ""), fontsize=9)
            ax.grid(True, alpha=0.3)
            if others or quantity == "gap_slope":
                ax.legend(fontsize=8, title=", ".join(others) or None, title_fontsize=8)
            fig.tight_layout()
            name = col.replace(" (scale)", "_scale").replace(".", "_")
            figs[f"{'poa' if quantity == 'PoA' else 'gap_slope'}_vs_{name}"] = fig
    return figs


def _coincide_note(ys, quantity) -> str:
    """A note when several lines coincide to within 1e-3 of their range (or relative 1e-6)."""
    if len(ys) < 2 or len({y.size for y in ys}) != 1:
        return ""
    Y = np.vstack(ys)
    if not np.all(np.isfinite(Y)):
        return ""
    spread = float(np.max(Y.max(axis=0) - Y.min(axis=0)))
    scale = max(float(np.ptp(Y)), 1e-6 * float(np.max(np.abs(Y))))
    if spread > 1e-3 * scale and spread > 1e-6 * float(np.max(np.abs(Y))):
        return ""
    return f"the {len(ys)} lines coincide: {quantity} differs between them by at most {spread:.2g}"


# ---------------------------------------------------------------------- N-player Nash
def plot_nash(eq, axes=None):
    """A :class:`beamswarm.nash.NashEquilibrium`: its gains ``K_self``, ``K_others`` against the mean
    field feedback's (dashed) and the expected mean ``E xbar_t``; returns the figure."""
    plt = _plt()
    if axes is None:
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes = np.asarray(axes).reshape(-1)
    fig = axes[0].figure
    t = eq.times
    m, n = eq.n_controls, len(eq.state_names)
    for ax, key, title in ((axes[0], "K_self", "gain on the own state"), (axes[1], "K_others", "gain on the others' mean")):
        value, limit = getattr(eq, key), getattr(eq, f"{key}_limit")
        for i in range(m):
            for j in range(n):
                label = f"u{i + 1}:{eq.state_names[j]}"
                if value is not None:
                    line, = ax.plot(t, value[:, i, j], label=f"N = {eq.n_agents:g} {label}")
                    color = line.get_color()
                else:
                    color = None
                if limit is not None:
                    ax.plot(t, limit[:, i, j], "--", color=color, lw=0.9, label=f"mean field {label}")
        ax.set_title(f"{title} ({eq.information})" if value is not None else f"{title}: per agent on {eq.network}")
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for j in range(n):
        axes[2].plot(t, eq.mean[:, j], label=f"E xbar[{eq.state_names[j]}]")
    axes[2].set_xlabel("time t [s]")
    axes[2].set_title(f"expected mean, J^N = {eq.J:.8g}")
    axes[2].grid(alpha=0.3)
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_nash_vs_n(table, axes=None, *, fits=None, title=""):
    """The N-player game against its limit (a table with ``N`` and the columns of
    :data:`beamswarm.nash.scan.NASH_COLUMNS`: a sweep's, or :class:`beamswarm.nash.NashScan`'s).

    Left: ``J^N_Nash`` (closed and open loop), ``J^N_soc``, ``J^N`` of the mean field policy, and the
    limits ``J_MFG``, ``J_MFC``. Right, log-log: ``|J^N_Nash - J_MFG|``, the mean field policy's
    ``|J^N - J_MFG|`` and excess over the equilibrium ``J^N - J^N_Nash``, and ``eps_N``, each with its
    fitted order from ``fits`` (``{column: PowerLawFit}``). Returns the figure.
    """
    plt = _plt()
    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
    axes = np.asarray(axes).reshape(-1)
    fig = axes[0].figure
    fits = fits or {}
    N = table["N"].to_numpy(dtype=float)
    ax = axes[0]
    for col, style, label in (("cost_nash_exact", "o-", "J^N_Nash closed-loop"),
                              ("cost_nash_open_loop_exact", "s--", "J^N_Nash open-loop"),
                              ("cost_mean_field_policy", "^-", "J^N of the mean field policy"),
                              ("cost_social_exact", "v-", "J^N_soc (social optimum)")):
        y = table[col].to_numpy(dtype=float)
        if np.isfinite(y).any():
            ax.plot(N, y, style, ms=4, label=label)
    ax.axhline(float(table["cost_mfg"].iloc[0]), color="k", lw=0.9, ls=":", label="J_MFG")
    ax.axhline(float(table["cost_mfc"].iloc[0]), color="0.5", lw=0.9, ls="-.", label="J_MFC")
    ax.set_xscale("log")
    ax.set_xlabel("number of agents N")
    ax.set_ylabel("expected cost per agent [cost units]")
    ax.set_title(f"{title + ': ' if title else ''}costs at N and in the limit")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    for col, style, label in (("nash_gap", "o-", "|J^N_Nash - J_MFG| closed-loop"),
                              ("nash_open_loop_gap", "s--", "|J^N_Nash - J_MFG| open-loop"),
                              ("mean_field_policy_gap", "^-", "|J^N(mean field policy) - J_MFG|"),
                              ("mean_field_excess", "d-", "|J^N(mean field policy) - J^N_Nash|"),
                              ("exploitability", "x:", "eps_N of the mean field policy")):
        if col not in table:
            continue
        y = np.abs(table[col].to_numpy(dtype=float))
        ok = np.isfinite(y) & (y > 0)
        if not ok.any():
            continue
        fit = fits.get(col)
        if fit is not None:
            lo, hi = fit.slope_ci
            label += f": order {fit.slope:.3f} [{lo:.3f}, {hi:.3f}]"
        ax.loglog(N[ok], y[ok], style, ms=4, label=label)
    ax.set_xlabel("number of agents N")
    ax.set_ylabel("finite-N error [cost units]")
    ax.set_title("the three finite-N errors (fitted order in N)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
