"""Deterministic-eta versus measured-mean feedback when the line of sight is shared.

    python analysis/shared_los_study.py scenarios/azel.toml OUT [--agents N] [--replicates R]
        [--steps K] [--seed S] [--threshold TAU] [--policies mfg,mfg-feedback,mfc,mfc-feedback]
        [--angle-unit mrad] [--time-unit s] [--threads 1]

With a shared line of sight (LoS) the LoS noise is common noise ``W^0``: the population mean
``xbar_t`` is random. The paper's feedback ``mfg``, ``u = -R^{-1}B'(phi x + chi_t)`` with the
deterministic ``chi_t = K_t eta_t``, is compared with ``mfg-feedback``, whose offset
``K_t xbar^{-k}_t`` uses the measured mean of the others (the equilibrium with common noise),
and likewise ``mfc`` with ``mfc-feedback``.

For each policy: expected cost per agent, RMS tracking error ``sqrt(E|theta|^2)`` of
``theta = C x`` (at ``T`` and over ``[0, T]``), mean received-power factor
``E exp(-2|theta|^2/divergence^2)`` (at ``T`` and over ``[0, T]``) and the outage
probability ``P(power_T < tau) = P(|theta_T|^2 > -divergence^2 ln(tau)/2)``. Monte Carlo
(Euler-Maruyama, ``K`` steps, all policies driven by the same random numbers) stands beside
the exact expectation of that Euler estimator (``beamswarm.exact.exact_cost(..., steps=K)``,
no dt bias) and, for the outage, the exact Gaussian tail (``beamswarm.link``: Imhof's formula
for ``p > 1``, two normal tails for ``p = 1``). Standard errors come from per-replicate values: agents
of one replicate share the LoS, so they are correlated and are not independent samples.

Writes OUT/report.md, OUT/table.csv, OUT/power_over_time.png and OUT/rms_over_time.png.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy import stats  # noqa: E402

from beamswarm import POLICIES, build_policy, load_scenario  # noqa: E402
from beamswarm.engine import simulate  # noqa: E402
from beamswarm.exact import exact_cost, exploitability  # noqa: E402
from beamswarm.link import (exact_link_values, mean_estimate, monte_carlo_link_values,  # noqa: E402
                            outage_threshold, time_average, z_score)

DEFAULT_POLICIES = "mfg,mfg-feedback,mfc,mfc-feedback"
#: (deterministic-offset policy, measured-mean policy) pairs compared pathwise.
PAIRS = (("mfg", "mfg-feedback"), ("mfc", "mfc-feedback"))
#: Level of the joint (Bonferroni) test of Monte Carlo against exact values.
ALPHA = 0.05

QUANTITIES = ("cost", "rms_T", "rms_avg", "power_T", "power_avg", "outage_T")


def quantity_labels(unit: str, tau: float) -> dict:
    return {
        "cost": "expected cost per agent J",
        "rms_T": f"RMS tracking error at T, sqrt(E|theta_T|^2) [{unit}]",
        "rms_avg": f"RMS tracking error over [0,T], sqrt((1/T) int E|theta|^2 dt) [{unit}]",
        "power_T": "mean power factor at T, E exp(-2|theta_T|^2/div^2)",
        "power_avg": "mean power factor over [0,T], (1/T) int E exp(-2|theta|^2/div^2) dt",
        "outage_T": f"P(power factor at T < {tau:g})",
    }


def offset_error(model, ex_mfg):
    """RMS over ``[0, T]`` of ``chi``'s error under ``mfg``: ``R^{-1}B'K_t (xbar^{-0}_t - eta_t)``.

    This is the difference between the offsets of ``mfg`` and of ``mfg-feedback`` along the
    ``mfg`` population, exact from the Gaussian moments of ``xbar^{-0}``.
    """
    n = model.n
    t = ex_mfg.times
    _, Lg, _ = build_policy(model, "mfg-feedback").sample(t)
    Kg, _, _ = build_policy(model, "mfg").sample(t)
    d_mean = ex_mfg.xi_mean[:, n:] - ex_mfg.eta
    d_cov = ex_mfg.xi_cov[:, n:, n:]
    msq = (np.einsum("tai,ti->ta", Lg, d_mean) ** 2).sum(axis=1) + np.einsum("tai,tij,taj->t", Lg, d_cov, Lg)
    return (math.sqrt(time_average(t, msq)),
            float(np.mean(np.linalg.norm(Kg, ord=2, axis=(1, 2)))),
            float(np.mean(np.linalg.norm(Lg, ord=2, axis=(1, 2)))))


# ------------------------------------------------------------------ the study
@dataclass(frozen=True)
class Study:
    """Everything the report, table and figures need."""

    scenario: str
    policies: tuple
    n_agents: int
    replicates: int
    steps: int
    seed: int
    tau: float
    c: float
    runs: dict
    exact: dict
    exact_continuous: dict
    mc: dict
    ex_values: dict
    ex_cont_values: dict
    eps_N: dict
    eps_inf: dict
    quad_err: float
    common_numbers: bool
    wall: float


def run_study(scenario, *, policies=tuple(DEFAULT_POLICIES.split(",")), n_agents=50, replicates=400, steps=200,
              seed=1, tau=0.5, threads=1, with_exploitability=True) -> Study:
    """Monte Carlo and exact values of every policy on one scenario (same seed for all)."""
    if not 0.0 < tau < 1.0:
        raise ValueError(f"threshold: expected 0 < tau < 1, got {tau!r}")
    unknown = [p for p in policies if p not in POLICIES]
    if unknown:
        raise ValueError(f"policies: unknown {unknown}; expected some of {', '.join(POLICIES)}")
    model = load_scenario(scenario).model
    c = outage_threshold(model.divergence, tau)
    t0 = time.perf_counter()
    runs, exact, exact_c, mc, exv, exc, eN, einf = {}, {}, {}, {}, {}, {}, {}, {}
    quad_err = 0.0
    for pol in policies:
        runs[pol] = simulate(model, pol, n_agents=n_agents, replicates=replicates, steps=steps, rng=seed,
                             threads=threads, save_every=1, return_final_states=True)
        exact[pol] = exact_cost(model, pol, n_agents=n_agents, steps=steps)
        if not np.allclose(runs[pol].save_times, exact[pol].times, rtol=0, atol=1e-12 * model.T):
            raise AssertionError("save grid and Euler grid differ")
        exact_c[pol] = exact_cost(model, pol, n_agents=n_agents, times=exact[pol].times)
        mc[pol] = {"cost": mean_estimate(runs[pol].cost), **monte_carlo_link_values(model, runs[pol], tau=tau)}
        for ex, values in ((exact[pol], exv), (exact_c[pol], exc)):
            link_values, outage = exact_link_values(model, ex, tau=tau)
            values[pol] = {"cost": ex.J_population, **link_values}
            quad_err = max(quad_err, outage.abserr)
        if with_exploitability:
            eN[pol] = exploitability(model, pol, n_agents=n_agents)
            einf[pol] = exploitability(model, pol, n_agents=math.inf)
    shared = np.flatnonzero(np.array(model.shared, dtype=bool))
    finals = [runs[p].final_states[..., shared] for p in policies]
    common = bool(shared.size) and all(np.array_equal(finals[0], f) for f in finals[1:])
    return Study(scenario=str(scenario), policies=tuple(policies), n_agents=n_agents, replicates=replicates,
                 steps=steps, seed=seed, tau=tau, c=c, runs=runs, exact=exact, exact_continuous=exact_c, mc=mc,
                 ex_values=exv, ex_cont_values=exc, eps_N=eN, eps_inf=einf, quad_err=quad_err,
                 common_numbers=common,
                 wall=time.perf_counter() - t0)


def pairs_of(study):
    return [(a, b) for a, b in PAIRS if a in study.policies and b in study.policies]


#: Expected "events" (agent samples times the smaller of p and 1 - p) below which the mean of a
#: [0, 1]-valued quantity is a rare-event estimate whose error bar is not trustworthy.
MIN_EVENTS = 10.0


def clt_credible(study, pol, q) -> bool:
    """Whether the normal approximation of the Monte Carlo error is credible for this row.

    The power factor and the outage indicator take values in [0, 1]; when their exact mean
    ``p`` is so close to 0 or 1 that ``min(p, 1-p) N R < MIN_EVENTS``, the sample mean is driven
    by a handful of samples (e.g. a power factor of 1e-23 far off the beam) and its z-score is
    meaningless, so such rows are kept out of the joint test.
    """
    if q in ("cost", "rms_T", "rms_avg"):
        return True
    p = study.ex_values[pol][q]
    return min(p, 1.0 - p) * study.n_agents * study.replicates >= MIN_EVENTS


def table(study) -> pd.DataFrame:
    """Long table: one row per (policy or pair, quantity)."""
    rows = []
    for pol in study.policies:
        for q in QUANTITIES:
            e = study.mc[pol][q]
            rows.append({"policy": pol, "quantity": q, "mc": e.value, "mc_stderr": e.stderr,
                         "exact": study.ex_values[pol][q], "z": z_score(e, study.ex_values[pol][q]),
                         "exact_continuous": study.ex_cont_values[pol][q], "tested": clt_credible(study, pol, q)})
        if pol in study.eps_N:
            for q, v in (("exploitability_N", study.eps_N[pol]), ("exploitability_inf", study.eps_inf[pol])):
                rows.append({"policy": pol, "quantity": q, "mc": np.nan, "mc_stderr": np.nan, "exact": np.nan,
                             "z": np.nan, "exact_continuous": v, "tested": False})
    for a, b in pairs_of(study):
        for q in QUANTITIES:
            e = study.mc[a][q] - study.mc[b][q]
            ex = study.ex_values[a][q] - study.ex_values[b][q]
            rows.append({"policy": f"{a} - {b}", "quantity": q, "mc": e.value, "mc_stderr": e.stderr, "exact": ex,
                         "z": z_score(e, ex),
                         "exact_continuous": study.ex_cont_values[a][q] - study.ex_cont_values[b][q],
                         "tested": clt_credible(study, a, q) and clt_credible(study, b, q)})
    df = pd.DataFrame(rows)
    df.insert(0, "scenario", Path(study.scenario).stem)
    for name, v in (("n_agents", study.n_agents), ("replicates", study.replicates), ("steps", study.steps),
                    ("seed", study.seed), ("tau", study.tau)):
        df[name] = v
    return df


# ------------------------------------------------------------------ figures
def _colors(policies):
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {p: cycle[i % len(cycle)] for i, p in enumerate(policies)}


def _over_time(study, path, *, kind, angle_unit, time_unit):
    """Levels for every policy (top) and deterministic - measured differences (bottom)."""
    colors = _colors(study.policies)
    z = stats.norm.ppf(0.975)
    fig, (ax, axd) = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True, height_ratios=(3, 2))

    def series(pol):
        res = study.runs[pol]
        if kind == "power":
            v = res.power_paths
            m = v.mean(axis=0)
            se = v.std(axis=0, ddof=1) / math.sqrt(v.shape[0])
            return m, se, v - m, np.asarray(study.exact[pol].attenuation)
        v = res.theta_sq_paths
        root = np.sqrt(v.mean(axis=0))
        infl = (v - v.mean(axis=0)) / (2.0 * np.where(root > 0, root, 1.0))
        se = infl.std(axis=0, ddof=1) / math.sqrt(v.shape[0])
        return root, se, infl, np.sqrt(study.exact[pol].theta_msq)

    data = {pol: series(pol) for pol in study.policies}
    t = study.runs[study.policies[0]].save_times
    for pol in study.policies:
        m, se, _, ex = data[pol]
        ax.fill_between(t, m - z * se, m + z * se, color=colors[pol], alpha=0.25, lw=0)
        ax.plot(t, m, color=colors[pol], lw=1.2, label=f"{pol}: Monte Carlo mean, 95% band")
        ax.plot(t, ex, color=colors[pol], lw=1.0, ls="--", label=f"{pol}: exact (Euler, K={study.steps})")
    for a, b in pairs_of(study):
        ma, _, ia, exa = data[a]
        mb, _, ib, exb = data[b]
        d = ma - mb
        se = (ia - ib).std(axis=0, ddof=1) / math.sqrt(ia.shape[0])
        axd.fill_between(t, d - z * se, d + z * se, color=colors[a], alpha=0.25, lw=0)
        axd.plot(t, d, color=colors[a], lw=1.2, label=f"{a} - {b}: Monte Carlo (same noise), 95% band")
        axd.plot(t, exa - exb, color=colors[a], lw=1.0, ls="--", label=f"{a} - {b}: exact")
    axd.axhline(0.0, color="0.5", lw=0.6)
    N, R = study.n_agents, study.replicates
    if kind == "power":
        ax.set_ylabel("mean power factor E exp(-2|theta|^2/div^2)  [dimensionless]")
        axd.set_ylabel("difference in mean power factor  [dimensionless]")
        ax.set_title(f"{Path(study.scenario).stem}: received-power factor, N={N}, R={R} replicates")
    else:
        ax.set_ylabel(f"RMS tracking error sqrt(E|theta|^2)  [{angle_unit}]")
        axd.set_ylabel(f"difference in RMS error  [{angle_unit}]")
        ax.set_title(f"{Path(study.scenario).stem}: RMS tracking error, N={N}, R={R} replicates")
    axd.set_xlabel(f"time t  [{time_unit}]")
    ax.legend(fontsize=7, ncol=2)
    if pairs_of(study):
        axd.legend(fontsize=7)
    ax.grid(alpha=0.3)
    axd.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


# ------------------------------------------------------------------ report
def _fmt(v, digits=6):
    return "" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}g}"


def report(study, df, *, angle_unit, time_unit, figures) -> str:
    labels = quantity_labels(angle_unit, study.tau)
    model = load_scenario(study.scenario).model
    z_rows = df[np.isfinite(df["z"]) & df["tested"]]
    untested = int(np.sum(df["quantity"].isin(QUANTITIES) & ~(np.isfinite(df["z"]) & df["tested"])))
    z_crit = stats.norm.ppf(1.0 - ALPHA / (2 * max(1, len(z_rows))))
    max_z = float(np.max(np.abs(z_rows["z"]))) if len(z_rows) else float("nan")
    lines = [
        f"# Shared line of sight: deterministic-eta versus measured-mean feedback ({Path(study.scenario).stem})",
        "",
        f"Scenario `{study.scenario}`; N = {study.n_agents} agents, R = {study.replicates} replicates, "
        f"K = {study.steps} Euler steps (dt = {model.T / study.steps:.4g} {time_unit}), seed {study.seed} for every "
        f"policy; divergence {model.divergence:g} {angle_unit}, outage threshold tau = {study.tau:g}, i.e. "
        f"|theta_T|^2 > {study.c:.6g} {angle_unit}^2. {study.wall:.1f} s on this machine.",
        "",
        "Monte Carlo: mean ± 1 standard error over replicates. Agents of one replicate share the LoS (the common "
        "noise), so they are correlated; every standard error is computed from per-replicate values (agent "
        "averages), never from agents as if independent. RMS values are sqrt of the mean square, with a "
        "delta-method error. *Exact (Euler)* is the exact expectation of the same Euler-Maruyama estimator at K "
        "steps (Gaussian moments, no dt bias), so z = (MC - exact)/s.e. should be standard normal; the outage "
        "probability is Imhof's exact tail of the Gaussian |theta_T|^2 (quadrature error "
        f"<= {study.quad_err:.1g}); with few outage events its z is only roughly normal. *Exact (continuous)* "
        "is the continuous-time value at the same N, shown to size the dt bias.",
        "",
        f"Joint check of all {len(z_rows)} z values (Bonferroni, alpha {ALPHA}): max |z| = {max_z:.2f} vs "
        f"{z_crit:.2f}: {'passed' if max_z <= z_crit else 'FAILED'}."
        + (f" {untested} rows are left out: zero standard error, or a [0, 1]-valued mean with fewer than "
           f"{MIN_EVENTS:g} expected events (min(p, 1-p) N R), whose error bar is not trustworthy."
           if untested else ""),
        "",
        "| quantity | policy | Monte Carlo ± s.e. | exact (Euler, K) | z | exact (continuous) |",
        "|---|---|---|---|---|---|",
    ]
    pol_rows = df[df["policy"].isin(study.policies) & df["quantity"].isin(QUANTITIES)]
    for q in QUANTITIES:
        for _, r in pol_rows[pol_rows["quantity"] == q].iterrows():
            lines.append(f"| {labels[q]} | {r.policy} | {_fmt(r.mc)} ± {_fmt(r.mc_stderr, 2)} | {_fmt(r.exact)} | "
                         f"{r.z:+.2f} | {_fmt(r.exact_continuous)} |")
    pairs = pairs_of(study)
    if pairs:
        lines += ["", "Pathwise differences, deterministic-offset minus measured-mean policy (same random numbers, "
                  "so most of the noise cancels):", "",
                  "| quantity | difference | Monte Carlo ± s.e. | exact (Euler, K) | z | exact (continuous) |",
                  "|---|---|---|---|---|---|"]
        for q in QUANTITIES:
            for a, b in pairs:
                r = df[(df["policy"] == f"{a} - {b}") & (df["quantity"] == q)].iloc[0]
                lines.append(f"| {labels[q]} | {a} - {b} | {_fmt(r.mc, 4)} ± {_fmt(r.mc_stderr, 2)} | "
                             f"{_fmt(r.exact, 4)} | {r.z:+.2f} | {_fmt(r.exact_continuous, 4)} |")
    if study.eps_N:
        lines += ["", "Exploitability (exact, continuous time): what one agent gains by its best response while "
                  "the others keep the policy. A Nash equilibrium has eps = 0 at N = inf; mfc and mfc-feedback are "
                  "social optima, not equilibria, and are listed for completeness.", "",
                  "| policy | eps_N (N = %d) | eps_inf |" % study.n_agents, "|---|---|---|"]
        for pol in study.policies:
            lines.append(f"| {pol} | {study.eps_N[pol]:.4g} | {study.eps_inf[pol]:.4g} |")
    lines += ["", "## What the comparison shows", ""] + explanation(study, model, df, angle_unit)
    lines += ["", "Figures: " + ", ".join(f"`{Path(p).name}`" for p in figures) + " (top: levels, Monte Carlo "
              "with 95% band and exact lines; bottom: pathwise differences).", ""]
    return "\n".join(lines)


#: For each quantity, +1 if a larger value is worse (cost, error, outage), -1 if better (power).
WORSE_IF_LARGER = {"cost": 1, "rms_T": 1, "rms_avg": 1, "power_T": -1, "power_avg": -1, "outage_T": 1}
_SHORT = {"cost": "cost per agent", "rms_T": "RMS error at T", "rms_avg": "RMS error over [0,T]",
          "power_T": "power factor at T", "power_avg": "power factor over [0,T]", "outage_T": "outage probability"}


def _verdicts(d):
    """One clause per quantity: is policy ``a`` better or worse, and does Monte Carlo resolve it."""
    parts = []
    for q in QUANTITIES:
        r = d.loc[q]
        mc = f"Monte Carlo: {r.mc:+.3g} ± {r.mc_stderr:.2g}"
        if r.exact == 0.0:
            parts.append(f"{_SHORT[q]} equal ({mc})")
            continue
        worse = WORSE_IF_LARGER[q] * r.exact > 0
        resolved = r.mc_stderr > 0 and abs(r.mc) > 2.0 * r.mc_stderr and np.sign(r.mc) == np.sign(r.exact)
        parts.append(f"{_SHORT[q]} {'worse' if worse else 'better'} by {abs(r.exact):.3g} "
                     f"({'resolved' if resolved else 'not resolved'} by {mc})")
    return parts


def explanation(study, model, df, angle_unit):
    """The report's discussion; every number in it comes from this run."""
    out = [
        "With a shared LoS every agent sees the same LoS noise W^0, so the population mean xbar_t is random: as "
        "N -> inf it tends to the conditional mean given W^0, not to the deterministic eta_t. eta_t is still the "
        "expectation of xbar_t, but a single realisation wanders with the LoS. The paper's feedback `mfg` computes "
        "its offset chi_t = K_t eta_t in advance, as if there were no common noise, so each agent's offset is wrong "
        "by R^{-1}B'K_t (xbar^{-k}_t - eta_t). The error has zero mean but all agents make it at once: it comes "
        "from the common noise, so it does not average out over agents and does not vanish as N -> inf. "
        "`mfg-feedback` takes its offset from the measured mean of the others, K_t xbar^{-k}_t, and that is the "
        "equilibrium of the game with common noise. No single agent gains by deviating from it except at "
        "O(1/N^2), whereas `mfg` stays exploitable even at N = inf wherever the common noise moves the part of "
        "the mean that chi responds to. Likewise `mfc-feedback`, not `mfc`, is the social optimum with common "
        "noise.",
        "",
    ]
    for a, b in pairs_of(study):
        d = df[df["policy"] == f"{a} - {b}"].set_index("quantity")
        J = study.ex_values[b]["cost"]
        rel = abs(d.loc["cost"].exact) / J
        out.append(f"* `{a}` against `{b}` (exact differences; the cost difference is {rel:.3%} of J): "
                   + "; ".join(_verdicts(d)) + ".")
    if "mfg" in study.policies and "mfg-feedback" in study.policies:
        rms_off, gain_x, gain_m = offset_error(model, study.exact["mfg"])
        if study.eps_N:
            out.append(
                f"* Exploitability: eps_inf = {study.eps_inf['mfg']:.3g} for `mfg` against "
                f"{study.eps_inf['mfg-feedback']:.1g} for `mfg-feedback` (eps_N = {study.eps_N['mfg']:.3g} against "
                f"{study.eps_N['mfg-feedback']:.2g} at N = {study.n_agents}). " + (
                    "With common noise, `mfg` is not an equilibrium, and this does not go away as N grows."
                    if study.eps_inf["mfg"] > 1e-9 * abs(study.ex_cont_values["mfg"]["cost"]) else
                    "Here eps_inf is zero to solver accuracy: at N = inf `mfg` is an equilibrium of this scenario "
                    "too, and its exploitability is a finite-N effect."))
        out.append(
            f"* Size of the effect: the offset error of `mfg` has RMS {rms_off:.3g} (control units, averaged over "
            f"[0, T]). The gain on the mean, |R^{{-1}}B'K_t| ~ {gain_m:.3g}, is {gain_m / gain_x:.2g} times the "
            f"gain on the agent's own state, |R^{{-1}}B'phi_t| ~ {gain_x:.3g} (time averages of spectral "
            "norms). The shared LoS is part of every agent's own "
            "state x, so phi x already tracks the realised LoS; only the part of the feedback that acts on the "
            "mean (herding: Gamma, Qbar) responds to the wrong mean.")
        dt_bias = study.ex_values["mfg"]["cost"] - study.ex_cont_values["mfg"]["cost"]
        gap = abs(df[(df["policy"] == "mfg - mfg-feedback") & (df["quantity"] == "cost")].iloc[0].exact)
        se = study.mc["mfg"]["cost"].stderr
        if gap > 0:
            out.append(
                f"* Scale: the dt bias of the cost at K = {study.steps} (Euler - continuous = {dt_bias:.4g}) is "
                f"{abs(dt_bias) / gap:.3g} times the policy gap {gap:.3g}, and the Monte Carlo error of one policy's "
                f"cost (± {se:.3g}) is {se / gap:.3g} times it. Hence Monte Carlo is compared with the exact Euler "
                "expectation at the same K, and the policies with each other pathwise, on the same random numbers.")
    out += [
        "",
        "Worse in what sense: the measured-mean feedback is each agent's best response for its whole cost "
        "(tracking, control effort and herding) against the mean that is actually realised, not for the "
        "tracking error alone. So the common-noise "
        "penalty of the deterministic-eta feedback shows up in the cost and the exploitability, not necessarily "
        "in every tracking statistic; see the signs above. The population cost is not what a Nash equilibrium "
        "minimises either, so even its ordering can change with the scenario. What does not change is that "
        "`mfg` is exploitable whenever the common noise moves the mean that chi depends on.",
        "",
        "Common random numbers: " + (
            "the shared states (LoS) at T are bitwise identical in every policy's run."
            if study.common_numbers else "the shared states differ between runs (no common random numbers)."),
    ]
    return out


# ------------------------------------------------------------------ entry point
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", help="scenario file with a shared LoS, e.g. scenarios/azel.toml")
    ap.add_argument("out", help="output folder")
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--replicates", type=int, default=400)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threshold", type=float, default=0.5, help="outage threshold tau on the power factor")
    ap.add_argument("--policies", default=DEFAULT_POLICIES)
    ap.add_argument("--angle-unit", default="angle units", help="label of theta's unit (mrad for azel)")
    ap.add_argument("--time-unit", default="time units", help="label of the time unit (s for azel)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    if not 0.0 < args.threshold < 1.0:
        ap.error(f"--threshold: expected 0 < tau < 1, got {args.threshold:g}")
    if not policies or any(p not in POLICIES for p in policies):
        ap.error(f"--policies: expected a comma-separated subset of {', '.join(POLICIES)}, got {args.policies!r}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    study = run_study(args.scenario, policies=policies, n_agents=args.agents, replicates=args.replicates,
                      steps=args.steps, seed=args.seed, tau=args.threshold, threads=args.threads)
    df = table(study)
    df.to_csv(out / "table.csv", index=False)
    figures = [
        _over_time(study, out / "power_over_time.png", kind="power", angle_unit=args.angle_unit,
                   time_unit=args.time_unit),
        _over_time(study, out / "rms_over_time.png", kind="rms", angle_unit=args.angle_unit,
                   time_unit=args.time_unit),
    ]
    text = report(study, df, angle_unit=args.angle_unit, time_unit=args.time_unit, figures=figures)
    (out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
