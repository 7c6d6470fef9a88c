"""pytest plugin of beamswarm: seeded fixtures, the ``statistical`` marker, a session summary of
p-values, and a false-positive-rate mode.

Registered through the ``pytest11`` entry point ``beamswarm`` (active once beamswarm is
installed; ``-p no:beamswarm`` disables it). See docs/testing.md.

Fixtures
--------
beamswarm_seed
    An integer seed per test: :class:`numpy.random.SeedSequence` of ``--beamswarm-seed`` and
    the SHA-256 of the test's node id (stable across runs and machines, distinct per test and
    per fpr rerun). Printed in the failure report (section ``beamswarm``).
beamswarm_rng
    ``numpy.random.default_rng(beamswarm_seed)``.
beamswarm_record
    ``record(p_value, name=..., alpha=None)``: keeps a p-value of the test (``alpha``
    defaults to the ``statistical`` marker's); the :mod:`beamswarm.testing` assertions take
    it as ``record=``.

Marker ``statistical(alpha=...)``: the test is a hypothesis test at level ``alpha``. The
terminal summary lists every recorded p-value with Holm-adjusted p-values over the whole
session at ``--beamswarm-family-alpha``. ``--beamswarm-fpr N`` parametrizes every marked test
that takes ``beamswarm_seed`` or ``beamswarm_rng`` over ``N`` seeds (``pytest_generate_tests``);
each rejection (an ``AssertionError``) is reported as an expected failure, and the summary
gives each test's rejection rate with a one-sided exact binomial test of ``rate <= alpha``
at ``--beamswarm-fpr-level``; the session fails when a rate is significantly above alpha.
"""

from __future__ import annotations

import hashlib
import re

import numpy as np
import pytest

from .testing import binomial_count_interval, holm_adjusted, rejection_rate

MARKER = "statistical"
FPR_FIXTURE = "beamswarm_fpr_index"
DEFAULT_SEED = 0
DEFAULT_FAMILY_ALPHA = 0.01
DEFAULT_FPR_LEVEL = 0.01

SEED_KEY = pytest.StashKey[dict]()
RECORDS_KEY = pytest.StashKey[list]()
STATE_KEY = pytest.StashKey["_Session"]()


def seed_of_test(base_seed: int, nodeid: str) -> int:
    """The seed of the test ``nodeid``: a 63-bit integer from ``SeedSequence([base_seed, sha256(nodeid)])``."""
    words = np.frombuffer(hashlib.sha256(nodeid.encode("utf-8")).digest(), dtype=np.uint32)
    state = np.random.SeedSequence([int(base_seed), *(int(w) for w in words)]).generate_state(1, dtype=np.uint64)
    return int(state[0] >> np.uint64(1))




class _Session:
    """What the plugin collects over a session (one per config, in its stash)."""

    def __init__(self, config):
        self.config = config
        self.records = []     # (nodeid, name, p_value, alpha)
        self.marked = {}      # nodeid -> alpha, for the marked tests that ran
        self.fpr = {}         # group id -> {"alpha", "rejected", "passed", "errors", "rejecting": [seeds]}


# --------------------------------------------------------------------------- options and marker
def pytest_addoption(parser):
    group = parser.getgroup("beamswarm", "beamswarm statistical tests")
    group.addoption("--beamswarm-seed", type=int, default=DEFAULT_SEED,
                    help=f"base seed of the beamswarm_seed / beamswarm_rng fixtures (default {DEFAULT_SEED})")
    group.addoption("--beamswarm-family-alpha", type=float, default=DEFAULT_FAMILY_ALPHA,
                    help="family-wise level of the session summary of p-values (Holm; default "
                         f"{DEFAULT_FAMILY_ALPHA})")
    group.addoption("--beamswarm-fpr", type=int, default=0, metavar="N",
                    help="rerun every statistical test over N seeds and report its rejection rate against its alpha")
    group.addoption("--beamswarm-fpr-level", type=float, default=DEFAULT_FPR_LEVEL,
                    help="level of the one-sided binomial test of each rejection rate (default "
                         f"{DEFAULT_FPR_LEVEL})")


def pytest_configure(config):
    config.addinivalue_line("markers", f"{MARKER}(alpha): a hypothesis test at level alpha; its p-values "
                                       "(beamswarm_record) enter the session summary, --beamswarm-fpr reruns it")
    for name in ("beamswarm_family_alpha", "beamswarm_fpr_level"):
        value = config.getoption(name)
        if not 0.0 < value < 1.0:
            raise pytest.UsageError(f"--{name.replace('_', '-')}: expected a level in (0, 1), got {value}")
    if config.getoption("beamswarm_fpr") < 0:
        raise pytest.UsageError("--beamswarm-fpr: expected a number of seeds >= 0")
    config.stash[STATE_KEY] = _Session(config)


def marker_alpha(node) -> float | None:
    """The ``alpha`` of a node's ``statistical`` marker (None when unmarked)."""
    mark = node.get_closest_marker(MARKER)
    if mark is None:
        return None
    alpha = mark.kwargs.get("alpha", mark.args[0] if mark.args else None)
    if not (isinstance(alpha, (int, float)) and 0.0 < alpha < 1.0):
        raise pytest.UsageError(f"{node.nodeid}: @pytest.mark.{MARKER} needs alpha in (0, 1), got {alpha!r}")
    return float(alpha)


# --------------------------------------------------------------------------- fpr: reruns by parametrization
def pytest_generate_tests(metafunc):
    n = metafunc.config.getoption("beamswarm_fpr")
    if n <= 0 or marker_alpha(metafunc.definition) is None:
        return
    if FPR_FIXTURE not in metafunc.fixturenames:
        metafunc.definition.warn(pytest.PytestWarning(
            f"{metafunc.definition.nodeid}: statistical test without beamswarm_seed or beamswarm_rng is not rerun "
            f"by --beamswarm-fpr (its randomness does not change with the seed)"))
        return
    metafunc.parametrize(FPR_FIXTURE, range(n), indirect=True, ids=[f"fpr{k}" for k in range(n)])


def _fpr_group(nodeid: str, k: int) -> str:
    """The node id without its ``fpr{k}`` parameter id (one group per test across its reruns)."""
    out = re.sub(rf"(?<=[\[-])fpr{k}(?=[\]-])", "", nodeid)
    return out.replace("[-", "[").replace("-]", "]").replace("--", "-").replace("[]", "")


# --------------------------------------------------------------------------- fixtures
@pytest.fixture
def beamswarm_fpr_index(request):
    """Index of the fpr rerun (``None`` outside ``--beamswarm-fpr``)."""
    return getattr(request, "param", None)


@pytest.fixture
def beamswarm_seed(request, beamswarm_fpr_index):
    """This test's integer seed (see :func:`seed_of_test`); shown in its failure report."""
    base = request.config.getoption("beamswarm_seed")
    seed = seed_of_test(base, request.node.nodeid)
    request.node.stash[SEED_KEY] = {"seed": seed, "base": base, "nodeid": request.node.nodeid,
                                    "rerun": beamswarm_fpr_index}
    return seed


@pytest.fixture
def beamswarm_rng(beamswarm_seed):
    """``numpy.random.default_rng(beamswarm_seed)``: the test's seeded Generator."""
    return np.random.default_rng(beamswarm_seed)


class Recorder:
    """``record(p_value, name=..., alpha=None)``: the p-values of one test (the ``beamswarm_record`` fixture)."""

    def __init__(self, nodeid: str, alpha: float | None, sink: list):
        self.nodeid, self.alpha, self._sink = nodeid, alpha, sink

    def __call__(self, p_value, *, name: str = "p", alpha: float | None = None) -> None:
        alpha = self.alpha if alpha is None else float(alpha)
        if alpha is None:
            raise ValueError(f"{self.nodeid}: record() needs alpha (or mark the test @pytest.mark.{MARKER}(alpha=...))")
        self._sink.append((str(name), float(p_value), alpha))

    @property
    def records(self) -> list:
        return list(self._sink)


@pytest.fixture
def beamswarm_record(request):
    """Keep p-values of this test for the session summary: ``beamswarm_record(p, name="cost")``."""
    sink = []
    request.node.stash[RECORDS_KEY] = sink
    return Recorder(request.node.nodeid, marker_alpha(request.node), sink)


# --------------------------------------------------------------------------- reports
def _section(item) -> str | None:
    seed = item.stash.get(SEED_KEY, None)
    recs = item.stash.get(RECORDS_KEY, None)
    lines = []
    if seed is not None:
        rerun = "" if seed["rerun"] is None else f", fpr rerun {seed['rerun']}"
        lines.append(f"beamswarm_seed = {seed['seed']} (--beamswarm-seed {seed['base']}, node id {seed['nodeid']!r}"
                     f"{rerun}); beamswarm_rng = numpy.random.default_rng({seed['seed']})")
    for name, p, alpha in recs or ():
        lines.append(f"p-value {name}: {p:.4g} (alpha {alpha:g}{', rejected' if p < alpha else ''})")
    return "\n".join(lines) if lines else None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    rep = yield
    if rep.when != "call":
        if rep.when == "setup" and rep.failed and (text := _section(item)):
            rep.sections.append(("beamswarm", text))
        return rep
    state = item.config.stash[STATE_KEY]
    text = _section(item)
    if rep.failed and text:
        rep.sections.append(("beamswarm", text))
    alpha = marker_alpha(item)
    if alpha is None:
        return rep
    state.marked[item.nodeid] = alpha
    for name, p, a in item.stash.get(RECORDS_KEY, ()):
        state.records.append((item.nodeid, name, p, a))
    params = getattr(getattr(item, "callspec", None), "params", {})
    k = params.get(FPR_FIXTURE)
    if k is None:
        return rep
    group = state.fpr.setdefault(_fpr_group(item.nodeid, k), {"alpha": alpha, "rejected": 0, "passed": 0,
                                                               "errors": 0, "rejecting": []})
    if rep.passed:
        group["passed"] += 1
    elif rep.failed and call.excinfo is not None and call.excinfo.errisinstance(AssertionError):
        group["rejected"] += 1
        seed = item.stash.get(SEED_KEY, {}).get("seed")
        group["rejecting"].append(seed)
        rep.outcome = "skipped"   # an expected rejection: counted in the rate, not a failure
        rep.wasxfail = f"rejected at beamswarm_seed {seed} (counted in the false-positive rate)"
    elif rep.failed:
        group["errors"] += 1
    return rep


def _fpr_verdicts(state):
    level = state.config.getoption("beamswarm_fpr_level")
    out = []
    for group, g in state.fpr.items():
        trials = g["rejected"] + g["passed"]
        out.append((group, g, rejection_rate(g["rejected"], trials, g["alpha"], level=level) if trials else None))
    return out


def pytest_sessionfinish(session, exitstatus):
    state = session.config.stash.get(STATE_KEY, None)
    if state is None:
        return
    if any(r is not None and r.exceeds_alpha for _, _, r in _fpr_verdicts(state)):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    state = config.stash.get(STATE_KEY, None)
    if state is None or not state.marked:
        return
    tr = terminalreporter
    if state.fpr:
        _fpr_summary(tr, state)
        return
    family = config.getoption("beamswarm_family_alpha")
    tr.write_sep("=", "beamswarm statistical tests")
    if not state.records:
        tr.write_line(f"{len(state.marked)} statistical test(s) ran; none recorded a p-value (beamswarm_record)")
        return
    adj = holm_adjusted([p for _, _, p, _ in state.records])
    tr.write_line(f"{len(state.records)} p-value(s) from {len(state.marked)} statistical test(s); Holm over the session "
                  f"at family level {family:g}")
    for (nodeid, name, p, alpha), a in zip(state.records, adj):
        verdict = "REJECTED" if a < family else "ok"
        tr.write_line(f"  {nodeid}  {name}: p = {p:.4g} (test alpha {alpha:g}{', rejected' if p < alpha else ''}), "
                      f"Holm-adjusted {a:.4g}  {verdict}")
    silent = sorted(set(state.marked) - {r[0] for r in state.records})
    for nodeid in silent:
        tr.write_line(f"  {nodeid}: no p-value recorded")
    n_rej = int(np.sum(adj < family))
    tr.write_line(f"session: {'REJECTED' if n_rej else 'consistent'} at family level {family:g} "
                  f"({n_rej} of {len(adj)} rejected after Holm; smallest adjusted p = {float(np.nanmin(adj)):.4g})")


def _fpr_summary(tr, state):
    level = state.config.getoption("beamswarm_fpr_level")
    tr.write_sep("=", "beamswarm false-positive rates")
    tr.write_line(f"--beamswarm-fpr {state.config.getoption('beamswarm_fpr')}: rejection = AssertionError; one-sided exact "
                  f"binomial test of rate <= alpha at level {level:g} (rejects iff the {1 - level:g} Clopper-Pearson "
                  f"lower bound exceeds alpha)")
    for group, g, r in _fpr_verdicts(state):
        if r is None:
            tr.write_line(f"  {group}: no completed rerun ({g['errors']} errors)")
            continue
        lo, hi = binomial_count_interval(r.trials, r.alpha, 1.0 - level)
        verdict = "EXCEEDS alpha" if r.exceeds_alpha else "ok"
        errors = f", {g['errors']} errors (not counted)" if g["errors"] else ""
        tr.write_line(f"  {group}: {r.rejections}/{r.trials} rejected = {r.rate:.4f} vs alpha {r.alpha:g} "
                      f"(expected count in [{lo}, {hi}] at {1 - level:g}; lower bound {r.lower_bound:.4f}, "
                      f"binomial p = {r.p_value:.3g}){errors}  {verdict}")
