"""The exact Gaussian tail probability (Imhof) and the shared-LoS study script.

Closed forms first: ``|theta|^2`` with ``Sigma = s^2 I`` is ``s^2`` times a (noncentral)
chi-square, and in one dimension a difference of normal tails; a full 2-D integral of the
density over the disc is the second method for anisotropic covariances. Tolerances are the
quadrature's own error estimate plus a few rounding units of the reference.
"""

import importlib.util
import sys

import numpy as np
import pytest
from scipy import integrate, stats

from beamswarm.errors import ModelError
from beamswarm.exact.quadratic_forms import gaussian_quadratic_tail

ROUND = 8 * np.finfo(float).eps


def _close(res, expected):
    assert res.success, res.message
    assert abs(res.probability - expected) <= res.abserr + ROUND, (
        f"P = {res.probability!r}, expected {expected!r}, |diff| = {abs(res.probability - expected):.3g}, "
        f"quad error estimate {res.abserr:.3g}"
    )


# ------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("s, c", [(1.0, 2.0), (0.3, 0.05), (2.0, 30.0), (1e-3, 1e-6), (5.0, 0.01)])
def test_central_isotropic_2d_is_exponential(s, c):
    # |theta|^2 / s^2 ~ chi^2_2, whose tail is exp(-x/2)
    _close(gaussian_quadratic_tail([0.0, 0.0], s * s * np.eye(2), c), np.exp(-c / (2.0 * s * s)))


@pytest.mark.parametrize("p", [1, 2, 3, 4])
@pytest.mark.parametrize("s, c, norm_mu", [(1.0, 2.0, 0.7), (0.3, 0.5, 0.4), (2.0, 30.0, 3.0), (1.0, 80.0, 10.0)])
def test_noncentral_isotropic_is_ncx2(p, s, c, norm_mu):
    rng = np.random.default_rng(7)
    direction = rng.standard_normal(p)
    mu = norm_mu * direction / np.linalg.norm(direction)
    expected = stats.ncx2.sf(c / s ** 2, df=p, nc=norm_mu ** 2 / s ** 2)
    _close(gaussian_quadratic_tail(mu, s * s * np.eye(p), c), expected)


def test_rotated_isotropic_covariance_is_ncx2():
    # a covariance s^2 I written in a rotated basis has the same law
    a = 0.6
    Rm = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    S = Rm @ (0.49 * np.eye(2)) @ Rm.T
    _close(gaussian_quadratic_tail([0.5, -0.9], S, 1.3), stats.ncx2.sf(1.3 / 0.49, 2, (0.25 + 0.81) / 0.49))


@pytest.mark.parametrize("mu, s, c", [(0.0, 1.0, 1.0), (0.8, 0.5, 0.3), (-2.0, 0.7, 6.0)])
def test_one_dimension_is_two_normal_tails(mu, s, c):
    r = np.sqrt(c)
    expected = stats.norm.sf((r - mu) / s) + stats.norm.cdf((-r - mu) / s)
    _close(gaussian_quadratic_tail([mu], [[s * s]], c), expected)


def test_singular_covariance_keeps_the_deterministic_part():
    # theta = (m1 + s z, m2): |theta|^2 > c  <=>  (m1 + s z)^2 > c - m2^2
    m1, m2, s, c = 0.3, 0.4, 0.5, 0.6
    r = np.sqrt(c - m2 ** 2)
    res = gaussian_quadratic_tail([m1, m2], [[s * s, 0.0], [0.0, 0.0]], c)
    _close(res, stats.norm.sf((r - m1) / s) + stats.norm.cdf((-r - m1) / s))
    assert res.offset == pytest.approx(m2 ** 2)


def test_degenerate_cases_are_exact():
    assert gaussian_quadratic_tail([1.0, 1.0], np.zeros((2, 2)), 1.5).probability == 1.0
    assert gaussian_quadratic_tail([1.0, 1.0], np.zeros((2, 2)), 2.5).probability == 0.0
    assert gaussian_quadratic_tail([0.0, 0.0], np.eye(2), 0.0).probability == 1.0
    assert gaussian_quadratic_tail([0.0, 0.0], np.eye(2), -1.0).probability == 1.0


@pytest.mark.parametrize("mu, S, c", [
    ([0.3, -0.2], [[0.05, 0.02], [0.02, 0.01]], 0.2),
    ([1.5, -1.0], [[0.25, 0.05], [0.05, 0.04]], 3.0),
])
def test_anisotropic_matches_integral_over_the_disc(mu, S, c):
    # second method: 1 - integral of the N(mu, S) density over |theta|^2 <= c, in polar coordinates
    mu, S = np.asarray(mu), np.asarray(S)
    Si = np.linalg.inv(S)
    norm = 2.0 * np.pi * np.sqrt(np.linalg.det(S))

    def density_r(r, t):
        d = np.array([r * np.cos(t), r * np.sin(t)]) - mu
        return r * np.exp(-0.5 * d @ Si @ d) / norm

    inside, err = integrate.dblquad(density_r, 0.0, 2.0 * np.pi, 0.0, np.sqrt(c), epsabs=1e-13, epsrel=1e-13)
    res = gaussian_quadratic_tail(mu, S, c)
    assert res.success, res.message
    assert abs(res.probability - (1.0 - inside)) <= res.abserr + err + ROUND


def test_bad_covariance_is_refused():
    with pytest.raises(ModelError, match="semidefinite"):
        gaussian_quadratic_tail([0.0, 0.0], [[1.0, 0.0], [0.0, -1.0]], 1.0)
    with pytest.raises(ModelError, match="shape"):
        gaussian_quadratic_tail([0.0, 0.0], np.eye(3), 1.0)
    with pytest.raises(ModelError, match="symmetric"):
        gaussian_quadratic_tail([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]], 1.0)


# ------------------------------------------------------------------ the study script
@pytest.fixture(scope="module")
def study_module(root):
    name = "shared_los_study"
    spec = importlib.util.spec_from_file_location(name, root / "analysis" / "shared_los_study.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(name, None)


def test_theta_law_reproduces_exact_moments(study_module, root):
    # the per-agent Gaussian law of theta_T gives back exact_cost's E|theta|^2 and attenuation
    from beamswarm import load_scenario
    from beamswarm.exact import exact_cost

    model = load_scenario(root / "scenarios" / "azel.toml").model
    ex = exact_cost(model, "mfg", n_agents=7, steps=15)
    a = 2.0 / model.divergence ** 2
    att = 0.0
    for w, mu, S in study_module.theta_laws(model, ex):
        M = np.eye(mu.size) + 2.0 * a * S
        att += w * np.linalg.det(M) ** -0.5 * np.exp(-a * mu @ np.linalg.solve(M, mu))
    assert att == pytest.approx(ex.attenuation[-1], rel=1e-12)


def test_script_smoke(study_module, root, tmp_path):
    out = tmp_path / "study"
    rc = study_module.main([str(root / "scenarios" / "azel.toml"), str(out), "--agents", "5", "--replicates", "20",
                            "--steps", "10", "--seed", "3", "--policies", "mfg,mfg-feedback", "--angle-unit", "mrad",
                            "--time-unit", "s"])
    assert rc == 0
    for name in ("report.md", "table.csv", "power_over_time.png", "rms_over_time.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    text = (out / "report.md").read_text()
    for pol in ("mfg", "mfg-feedback"):
        assert f"| {pol} |" in text, pol
    assert "mfg - mfg-feedback" in text
    import pandas as pd

    df = pd.read_csv(out / "table.csv")
    assert set(df["policy"]) >= {"mfg", "mfg-feedback", "mfg - mfg-feedback"}
    rows = df[df["quantity"].isin(study_module.QUANTITIES)]
    assert np.all(np.isfinite(rows["mc"])) and np.all(np.isfinite(rows["exact"]))


def test_outage_probability_matches_exact(study_module, root):
    """Monte Carlo P(power_T < tau) within a Bonferroni z-bound of the exact value.

    tau = 0.85 puts the outage probability near 1/2 at this size, where the per-replicate
    fractions are close to normal. Both policies are tested at joint level alpha.
    """
    alpha, seed = 0.01, 20240611
    st = study_module.run_study(root / "scenarios" / "azel.toml", policies=["mfg", "mfg-feedback"], n_agents=10,
                                replicates=200, steps=20, seed=seed, tau=0.85, with_exploitability=False)
    z_crit = stats.norm.ppf(1.0 - alpha / (2 * len(st.policies)))
    for pol in st.policies:
        est, exact = st.mc[pol]["outage_T"], st.ex_values[pol]["outage_T"]
        assert 0.1 < exact < 0.9
        z = (est.value - exact) / est.stderr
        assert abs(z) <= z_crit, (
            f"{pol}: MC {est.value:.4f} +- {est.stderr:.4f} vs exact {exact:.4f}, z = {z:.2f} > {z_crit:.2f} "
            f"(alpha {alpha}, seed {seed})"
        )
