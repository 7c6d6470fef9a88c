"""Tests of the N-agent Monte Carlo engine (beamswarm.engine)."""

from __future__ import annotations

import functools
import importlib
import json
import math
import os
import runpy
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from scipy import stats

from beamswarm.engine import CHUNK, SimulationNoise, concat_results, simulate
from beamswarm.engine import _kernels as kn
from beamswarm.engine import _jit, _normal
from beamswarm.engine._kernels import bulk, drivers, fastexp, layout, replicate
from beamswarm.errors import BeamswarmError, ModelError, SimulationError
from beamswarm.meanfield._continuous import dense
from beamswarm.model import LQModel, load_scenario
from beamswarm.policy import AffinePolicy, build_policy
from conftest import SCENARIOS, paper_model

ROOT = Path(__file__).resolve().parents[1]
SEED = 20240611
#: Relative rounding allowed between the engine and a direct computation of the same numbers in
#: another order (moments about shifts, bulk sums through H): about 4500 ulp, far above the
#: few-step, few-agent accumulation of the tests (K N n ops of one ulp each) and far below any
#: error of the scheme.
ROUNDING = 1e-12


def assert_rounding(got, want, what):
    """``|got - want| <= ROUNDING (|want| + max |want|)`` (atol + rtol |y|, atol on the array's scale)."""
    want = np.asarray(want)
    scale = float(np.max(np.abs(want))) if want.size else 0.0
    np.testing.assert_allclose(got, want, rtol=ROUNDING, atol=ROUNDING * scale, err_msg=f"{what} (seed {SEED})")


paper = paper_model


PER_REPLICATE = ("cost", "cost_agent0", "mean_T", "mean_paths", "theta_sq_paths", "power_paths", "twin_cost",
                 "twin_cost_agent0", "chaos_T_replicates", "chaos_paths", "limit_paths", "final_states",
                 "final_twin_states")
AVERAGES = ("mean_avg", "mean_second", "theta_mean", "theta_sq_mean", "power_mean", "chaos")


def assert_bitwise(a, b, names=PER_REPLICATE + AVERAGES, context=""):
    for name in names:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), f"{name}: one result lacks it {context}"
        if x is not None:
            assert np.array_equal(x, y), f"{name} differs {context} (seed {SEED})"


# ----------------------------------------------------------------------------- reference loop
def reference_loop(model, policy, deviator, noise, N, K):
    """The scheme of the spec, written out agent by agent in plain Python (no shortcuts)."""
    dt = model.T / K
    t = np.arange(K) * dt
    Kg, Lg, kg = policy.sample(t)
    K0, L0, k0 = (deviator or policy).sample(t)
    A, B, G, D, D0 = model.A, model.B, model.Gamma, model.D, model.D0
    pw = 2.0 / model.divergence ** 2
    out = {k: [] for k in ("cost", "cost0", "twin_cost", "twin_cost0", "mean", "chaos", "power", "theta_sq",
                           "final", "final_twin")}

    def stage(x, xbar, u, Q, Qb, S, R):
        d = x - S @ xbar
        c = x @ Q @ x + d @ Qb @ d + (0.0 if u is None else u @ R @ u)
        return 0.5 * c

    for r in range(noise["dW"].shape[0]):
        x = [noise["x_init"][r, k].copy() for k in range(N)]
        y = [v.copy() for v in x]
        m = model.x0.copy()
        J, Jy = np.zeros(N), np.zeros(N)
        rows = {k: [] for k in ("mean", "chaos", "power", "theta_sq")}

        def record():
            theta = [model.C @ v for v in x]
            rows["mean"].append(np.mean(x, axis=0))
            rows["theta_sq"].append(np.mean([th @ th for th in theta]))
            rows["power"].append(np.mean([np.exp(-pw * (th @ th)) for th in theta]))
            rows["chaos"].append(np.mean([np.sum((a - b) ** 2) for a, b in zip(x, y)]))

        for i in range(K):
            record()
            total = sum(x)
            dW0 = noise["dW0"][r, i]
            new_x, new_y = [], []
            for k in range(N):
                Kk, Lk, kk = (K0[i], L0[i], k0[i]) if k == 0 else (Kg[i], Lg[i], kg[i])
                xbar = (total - x[k]) / (N - 1)
                u = -Kk @ x[k] - Lk @ xbar - kk
                J[k] += stage(x[k], xbar, u, model.Q, model.Qbar, model.S, model.R) * dt
                dW = noise["dW"][r, i, k]
                new_x.append(x[k] + (A @ x[k] + B @ u + G @ xbar) * dt + D @ dW + D0 @ dW0)
                uy = -Kk @ y[k] - Lk @ m - kk
                Jy[k] += stage(y[k], m, uy, model.Q, model.Qbar, model.S, model.R) * dt
                new_y.append(y[k] + (A @ y[k] + B @ uy + G @ m) * dt + D @ dW + D0 @ dW0)
            m = m + ((A + G - B @ Kg[i] - B @ Lg[i]) @ m - B @ kg[i]) * dt + D0 @ dW0
            x, y = new_x, new_y
        record()
        total = sum(x)
        for k in range(N):
            xbar = (total - x[k]) / (N - 1)
            J[k] += stage(x[k], xbar, None, model.Q_T, model.Qbar_T, model.S_T, None)
            Jy[k] += stage(y[k], m, None, model.Q_T, model.Qbar_T, model.S_T, None)
        for key, value in (("cost", J.mean()), ("cost0", J[0]), ("twin_cost", Jy.mean()), ("twin_cost0", Jy[0]),
                           ("final", np.array(x)), ("final_twin", np.array(y))):
            out[key].append(value)
        for key in rows:
            out[key].append(np.array(rows[key]))
    return {k: np.array(v) for k, v in out.items()}


def generic_model():
    """Three states, two controls, three own and two common noises: the generic kernels."""
    g = np.random.default_rng(7)
    Q = np.diag([2.0, 1.0, 3.0])
    return LQModel(A=0.3 * g.standard_normal((3, 3)), B=g.standard_normal((3, 2)),
                   Gamma=0.2 * g.standard_normal((3, 3)), D=0.5 * g.standard_normal((3, 3)), D0=0.3 * g.standard_normal((3, 2)), Q=Q, Qbar=0.5 * Q, Q_T=Q,
                   Qbar_T=Q, R=np.eye(2), S=0.5 * np.eye(3), S_T=np.eye(3), x0=[1.0, -2.0, 0.5],
                   Sigma0=0.2 * np.eye(3), T=1.0, C=g.standard_normal((2, 3)), divergence=3.0, name="generic")


@pytest.mark.parametrize("case", ["own-los", "shared-los", "generic"])
def test_reproduces_reference_loop_with_injected_noise(case):
    """N=3, K=5, a deviator, common noise, coupling: every output to 1e-12 (relative)."""
    if case == "shared-los":
        model = paper(True, Gamma=[[0.5, 0.2], [0.0, 0.3]], D0=[[0.3], [math.sqrt(0.5)]],
                      Sigma0=np.diag([2.0, 0.0]))
    elif case == "own-los":
        model = paper(False, Gamma=[[0.5, 0.2], [0.1, 0.3]], D0=[[0.3], [0.2]], Sigma0=[[2.0, 0.3], [0.3, 1.0]])
    else:
        model = generic_model()
    if case == "generic":
        g = np.random.default_rng(8)
        policy = AffinePolicy.constant(g.standard_normal((2, 3)), g.standard_normal((2, 3)), g.standard_normal(2),
                                       name="random")
    else:
        policy = build_policy(model, "mfg-feedback")
    deviator = policy.shifted(dK=0.1 * np.ones((model.m, model.n)), dL=0.1 * np.ones((model.m, model.n)),
                              dk=np.ones(model.m), name="deviator")
    shared = np.array(model.shared, dtype=bool)
    N, K, R = 3, 5, 2
    g = np.random.default_rng(SEED)
    dt = model.T / K
    x_init = model.x0 + g.standard_normal((R, N, model.n)) * ~shared
    noise = {"dW": g.standard_normal((R, K, N, model.q)) * math.sqrt(dt),
             "dW0": g.standard_normal((R, K, model.q0)) * math.sqrt(dt), "x_init": x_init}
    ref = reference_loop(model, policy, deviator, noise, N, K)
    res = simulate(model, policy, n_agents=N, replicates=R, steps=K, deviator=deviator, coupling=True,
                   save_every=1, noise=SimulationNoise(**noise), return_final_states=True)
    pairs = {"cost": "cost", "cost_agent0": "cost0", "twin_cost": "twin_cost", "twin_cost_agent0": "twin_cost0",
             "mean_paths": "mean", "theta_sq_paths": "theta_sq", "power_paths": "power", "chaos_paths": "chaos",
             "final_states": "final", "final_twin_states": "final_twin"}
    for name, key in pairs.items():
        got, want = getattr(res, name), ref[key]
        assert_rounding(got, want, name)
    assert_rounding(res.mean_T, ref["mean"][:, -1], "mean_T")
    assert_rounding(res.chaos_T_replicates, ref["chaos"][:, -1], "chaos_T_replicates")
    assert res.seed is None and res.normals == 0
    # a dict works as well as the dataclass
    again = simulate(model, policy, n_agents=N, replicates=R, steps=K, deviator=deviator, coupling=True,
                     save_every=1, noise=noise)
    assert np.array_equal(again.cost, res.cost)


def test_limit_paths_are_the_mean_field_recursion_with_the_common_noise():
    """With coupling the engine reports the limit mean m the twins see: m_{i+1} = m_i +
    ((A + Gamma - B(K + L)) m_i - B k) dt + D0 dW0_i, here written out with the given dW0 (to
    1e-12); without common noise it is the deterministic recursion of the sweep's gap code."""
    from beamswarm.sweeps import limit_mean_path

    model = paper(True, Gamma=[[0.5, 0.2], [0.0, 0.3]], D0=[[0.3], [math.sqrt(0.5)]])
    policy = build_policy(model, "mfg-feedback")
    R, K, N = 3, 6, 4
    g = np.random.default_rng(SEED)
    dt = model.T / K
    noise = {"dW": g.standard_normal((R, K, N, model.q)) * math.sqrt(dt),
             "dW0": g.standard_normal((R, K, model.q0)) * math.sqrt(dt)}
    res = simulate(model, policy, n_agents=N, replicates=R, steps=K, coupling=True, save_every=1, noise=noise)
    Kg, Lg, kg = policy.sample(np.arange(K) * dt)
    m = np.tile(model.x0, (R, 1))
    want = [m]
    for i in range(K):
        F = model.A + model.Gamma - model.B @ (Kg[i] + Lg[i])
        m = m + (m @ F.T - model.B @ kg[i]) * dt + noise["dW0"][:, i] @ model.D0.T
        want.append(m)
    assert_rounding(res.limit_paths, np.stack(want, axis=1), "limit_paths")
    plain = paper()
    res = simulate(plain, "mfg", n_agents=N, replicates=2, steps=K, rng=SEED, coupling=True, save_every=1)
    assert_rounding(res.limit_paths, np.broadcast_to(limit_mean_path(plain, build_policy(plain, "mfg"), K),
                                                     res.limit_paths.shape), "limit_paths without common noise")
    assert simulate(plain, "mfg", n_agents=N, replicates=2, steps=K, rng=SEED).limit_paths is None


def scalar_common_noise_model():
    """The scalar scenario's model with a common noise added (n = m = p = 1: the narrowest
    scratch rows of the engine)."""
    return LQModel(A=[[0.5]], B=[[1.0]], Gamma=[[0.3]], D=[[0.4]], D0=[[0.3]], Q=[[1.0]], Qbar=[[0.5]], Q_T=[[1.0]],
                   Qbar_T=[[0.5]], R=[[1.0]], S=[[1.0]], S_T=[[1.0]], x0=[1.0], Sigma0=[[0.25]], T=1.0, C=[[1.0]],
                   divergence=1.0, name="scalar-common")


@pytest.mark.parametrize("name", [path.stem for path in SCENARIOS] + ["scalar-common-noise"])
def test_chaos_is_the_distance_of_the_final_states(name):
    """Regression (scratch rows too short for the bulk's totals in scalar models): the engine's
    E|x_T - y_T|^2 per replicate equals the mean over the agents of the returned final states'
    squared distance to their twins, to rounding (one sum of N terms: N ulp of the largest
    term), and is never negative; for every shipped scenario and a scalar model with common noise."""
    model = scalar_common_noise_model() if name == "scalar-common-noise" else load_scenario(
        ROOT / "scenarios" / f"{name}.toml").model
    for n_agents in (2, 5):
        res = simulate(model, "mfg", n_agents=n_agents, replicates=20, steps=20, rng=SEED, coupling=True,
                       return_final_states=True)
        terms = np.sum((res.final_states - res.final_twin_states) ** 2, axis=-1)
        direct = terms.mean(axis=1)
        tol = 4 * n_agents * np.finfo(float).eps * terms.max(axis=1)
        context = f"{name}, N={n_agents} (seed {SEED})"
        assert np.all(np.abs(res.chaos_T_replicates - direct) <= tol), (
            f"{context}: engine {res.chaos_T_replicates[:4]} vs direct {direct[:4]}")
        assert np.all(res.chaos_T_replicates >= 0.0), context
        assert np.all(res.chaos_paths >= 0.0), context


def test_kernel_cache_is_stamped_by_every_kernel_file(tmp_path):
    """numba's cache checks only a function's own file; the engine's kernels are stamped with the
    contents of every kernel file, so an edit anywhere (a comment too) invalidates all of them."""
    copies = []
    for path in _jit.KERNEL_FILES:
        copy = tmp_path / path.parent.name / path.name
        copy.parent.mkdir(exist_ok=True)
        copy.write_bytes(path.read_bytes())
        copies.append(copy)
    assert _jit.source_stamp(copies) == _jit.source_stamp()
    for copy in copies:
        text = copy.read_bytes()
        copy.write_bytes(text + b"# an edit\n")
        assert _jit.source_stamp(copies) != _jit.source_stamp(), copy.name
        copy.write_bytes(text)
        assert _jit.source_stamp(copies) == _jit.source_stamp(), copy.name
    # every kernel file of the engine is covered, and every compiled kernel uses the stamped cache
    engine = Path(_jit.__file__).parent
    with_kernels = {Path(m.__file__) for m in (bulk, fastexp, layout, replicate, drivers, _normal)}
    assert with_kernels <= set(_jit.KERNEL_FILES)
    assert set(engine.glob("_kernels/*.py")) <= set(_jit.KERNEL_FILES)
    dispatchers = [obj for m in (bulk, fastexp, layout, replicate, drivers, _normal) for obj in vars(m).values()
                   if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.py_func.__module__ == m.__name__]
    assert len(dispatchers) > 20
    for d in dispatchers:
        if d.targetoptions.get("inline") == "always":  # compiled into its callers, no cache of its own
            continue
        assert isinstance(d._cache, _jit.KernelCache), d.py_func.__qualname__
        assert d._cache._impl.locator.get_source_stamp() == _jit.source_stamp()
    for d in (kn.run_block, kn.run_chunked, kn.init_chunked):
        assert isinstance(d._cache, _jit.KernelCache)
    # each case of a generated pass has a name of its own: numba's symbols are qualified name and a
    # per-process counter, so cases compiled by two processes must not share a name (the cache
    # would hand one case the other's code)
    from beamswarm.engine._kernels import graph as kg
    passes = [bulk.pass_generic, *bulk._FIXED.values(), kg.graph_pass_generic, *kg._FIXED.values()]
    assert len({d.py_func.__qualname__ for d in passes}) == len(passes)
    with pytest.raises(RuntimeError, match="KERNEL_FILES"):
        _jit.kernel(lambda: None)


@pytest.mark.slow
def test_a_run_compiles_only_its_own_bulk_pass(tmp_path):
    """The drivers pick the pass from the type of ``spec`` (bulk.pass_spec): a run of the paper
    model (no = 2, qo = 2) on an empty numba cache compiles that pass and none of the others
    (slow: a cold compile of the engine)."""
    code = ("import json; from beamswarm.engine import simulate; from beamswarm.engine._kernels import bulk\n"
            "from beamswarm.policy import build_policy; from conftest import paper_model\n"
            "m = paper_model(); simulate(m, build_policy(m, 'mfg'), n_agents=5, replicates=2, steps=3, rng=1)\n"
            "print(json.dumps({f'{k[0]},{k[1]}': len(d.signatures) for k, d in bulk._FIXED.items()}"
            " | {'generic': len(bulk.pass_generic.signatures)}))")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          cwd=Path(__file__).parent, env=env)
    compiled = {k: v for k, v in json.loads(done.stdout.splitlines()[-1]).items() if v}
    assert compiled == {"2,2": 1}, compiled
    # it said so first, on stderr, in one line
    assert done.stderr.splitlines()[0].startswith("compiling the engine for this machine, once: about "), done.stderr


def test_first_call_is_timed_apart_and_warmup_compiles_ahead(tmp_path):
    """A run reports its kind's first-call seconds in compile_times (0 once the process ran that
    kind), apart from wall_time; `beamswarm warmup` records every kind it compiled beside the
    kernel cache, so that a later first run of those kinds prints no compile notice."""
    from beamswarm.engine import _warm

    model = paper_model()
    policy = build_policy(model, "mfg")
    first = simulate(model, policy, n_agents=3, replicates=2, steps=4, rng=1)
    (kind,) = first.compile_times
    assert kind == f"complete-block-{kn.pass_spec(2, 2).ndim}" and first.compile_time >= 0.0
    again = simulate(model, policy, n_agents=3, replicates=2, steps=4, rng=1)
    assert again.compile_times == {kind: 0.0}
    assert np.array_equal(first.cost, again.cost)
    done = subprocess.run([sys.executable, "-m", "beamswarm", "warmup", "--no-networks",
                           str(ROOT / "scenarios" / "paper.toml")], capture_output=True, text=True, check=True)
    lines = done.stdout.splitlines()
    kinds = {kind, kind.replace("block", "chunked"), kind.replace("block", "chunked-serial")}
    assert lines[-1].startswith("engine ready: 3 kind(s)"), done.stdout
    assert {line.split()[1] for line in lines[:-1]} == kinds
    assert kinds <= set(json.loads(_warm._marker().read_text()))
    done = subprocess.run([sys.executable, "-m", "beamswarm", "simulate", str(ROOT / "scenarios" / "paper.toml"), "--agents",
                           "3", "--replicates", "2", "--steps", "4", "--seed", "1", "--json"],
                          capture_output=True, text=True, check=True)
    assert "compiling the engine" not in done.stderr
    out = json.loads(done.stdout)
    assert out["compile_time_s"] >= 0.0 and out["wall_time_s"] >= 0.0


def pass_case(g, no, qo, rows, coupling, n=3, p=2, steps=4):
    """Kernel tuples for a bulk pass over the rows ``1 .. rows-1`` (chunk 1) of one replicate."""
    mats = np.zeros((kn.N_MATS, n, n))
    mats[kn.MAT_DO, :no, :qo] = g.random((no, qo))
    mats[kn.MAT_C, :p, :n] = g.random((p, n))
    model = kn.Model(mats=mats, own=np.arange(no), shr=np.arange(no, n), x0=np.zeros(n), n=n, m=1, p=p, q0=0, qo=qo,
                     pw=2.0, width=kn.scratch_width(n, 1, p))
    plan = kn.Plan(dt=0.1, n_agents=float(rows + 1), n_steps=steps, coupling=coupling,
                   gains=np.zeros((steps, 2, 1, 2 * n + 1)), Phi=g.random((steps, no, no)),
                   Phiy=g.random((steps, no, no)), H=np.zeros((steps + 1, 2, no, no)),
                   save_slot=np.full(steps + 1, -1), chunk_rows=np.array([0, 1, rows]))
    batch = kn.new_batch(1, rows, no, True, 2, n, 1, p, np.zeros((1, 1, 2 * n + 3)), np.zeros((1, kn.N_SCALARS)),
                         np.full(1, -1))
    batch.x[...] = g.random(batch.x.shape)
    batch.y[...] = g.random(batch.y.shape)
    batch.work[...] = g.random(batch.work.shape)
    return model, plan, batch


def copy_batch(batch):
    return kn.Batch(*(a.copy() for a in batch))


def test_specialised_passes_match_the_generic_pass_bitwise():
    """make_pass compiled for fixed sizes (every case of SPECIALISED, which bulk_pass picks) does
    the generic pass's arithmetic: states, moments, power and chaos equal bit for bit."""
    g = np.random.default_rng(SEED)
    rows = 37
    for no, qo in bulk.SPECIALISED:
        for coupling in (False, True):
            model, plan, batch = pass_case(g, no, qo, rows, coupling)
            z = g.standard_normal((1, 1, rows + 1, qo))
            for update, save in ((True, False), (True, True), (False, True)):
                generic, special, pieces = copy_batch(batch), copy_batch(batch), copy_batch(batch)
                bulk.pass_generic(model, plan, generic, 2, 0, 1, 1, z, 0, 1, update, save, 0, rows - 1)
                bulk.bulk_pass(bulk.pass_spec(no, qo), model, plan, special, 2, 0, 1, 1, z, 0, 1, update, save, 0, rows - 1)
                # the chunk stepped in three pieces (the fused draws of run_chunked): the same sums
                for k0, k1 in ((0, 5), (5, 6), (6, rows - 1)):
                    bulk.bulk_pass(bulk.pass_spec(no, qo), model, plan, pieces, 2, 0, 1, 1, z, 0, 1 + k0, update, save, k0, k1)
                case = f"no={no}, qo={qo}, coupling={coupling}, update={update}, save={save} (seed {SEED})"
                for name in ("x", "y", "part"):
                    assert np.array_equal(getattr(generic, name), getattr(special, name)), f"{name}: {case}"
                    assert np.array_equal(getattr(generic, name), getattr(pieces, name)), f"{name} in pieces: {case}"
                assert np.any(generic.part != 0.0), case


def test_kernel_exp_is_within_one_ulp_of_numpy():
    """The vectorized exp of the power factor: a 64-entry table and a degree-6 Taylor polynomial on
    |r| <= ln(2)/128 (truncation below 4e-20 relative), so only rounding is left (about one ulp:
    the table entry, the polynomial and the scaling each round once; asserted <= 2 ulp)."""
    g = np.random.default_rng(SEED)
    x = np.concatenate([-700.0 * g.random(200_000), -g.random(50_000), [0.0, -0.0, -1e-300, -700.0]])
    got = x.copy()
    fastexp.exp_nonpositive(got, got.size)
    want = np.exp(x)
    assert np.max(np.abs(got - want) / np.spacing(want)) <= 2.0, f"seed {SEED}"
    tiny = np.array([-746.0, -1e5, -np.inf, np.nan])
    fastexp.exp_nonpositive(tiny, tiny.size)
    assert np.all(tiny <= 5e-324) and np.all(tiny >= 0.0)
    # an argument's value does not depend on its position (vector body or scalar remainder),
    # which keeps the power sums independent of how replicates share a buffer
    one = np.empty(1)
    for i in range(0, x.size, 997):
        one[0] = x[i]
        fastexp.exp_nonpositive(one, 1)
        assert one[0] == got[i], f"{x[i]} (seed {SEED})"
    shifted = x.copy()
    fastexp.exp_nonpositive(shifted[3:], x.size - 3)
    assert np.array_equal(shifted[3:], got[3:]), f"seed {SEED}"


def test_overflow_flag_is_exact_at_the_threshold():
    """The pass clears a chunk from its moments and otherwise looks at every state: one state
    just past the threshold (or NaN) is flagged, one just below is not, by the generic and by
    the specialised pass."""
    g = np.random.default_rng(SEED)
    no, rows = 2, 50
    model, plan, batch = pass_case(g, no, 0, rows, False, n=2, p=1)
    plan = plan._replace(Phi=np.tile(np.eye(no), (4, 1, 1)), chunk_rows=np.array([0, 0, rows]))
    batch.work[...] = 0.0
    z = np.zeros((1, 1, rows, 0))
    flag = kn.part_width(no) - 1
    for value, flagged in ((kn.OVERFLOW, False), (np.nextafter(kn.OVERFLOW, np.inf), True), (np.nan, True),
                           (-0.9 * kn.OVERFLOW, False)):
        for run in (bulk.pass_generic, functools.partial(bulk.bulk_pass, bulk.pass_spec(no, 0))):
            batch.x[...] = 1.0
            batch.x[0, 17, 1] = value
            run(model, plan, batch, 0, 0, 1, 1, z, 0, 0, True, False, 0, rows)
            assert batch.part[0, 1, flag] == (1.0 if flagged else 0.0), (value, run)


# ----------------------------------------------------------------------------- convergence
def test_zero_noise_mean_and_cost_converge_at_first_order():
    """D = 0, no common noise, Sigma0 = 0: the empirical mean is the Euler solution of the mean
    equation, so its error against the solver's eta is ``c1 dt + c2 dt^2``; halving dt divides
    it by ``2 (1 + a dt) / (1 + a dt / 2) = 2 + a dt + O(dt^2)``, with ``a = c2/c1`` of the
    order of the closed-loop rates (|a| <~ 5 here), hence 2 +- 0.05 at dt <= 1/100 and closer to 2
    at the finer pair. The same holds for the left-point cost against ``J`` (2 +- 0.1)."""
    model = paper(D=np.zeros((2, 1)))
    sol = dense(model, "mfg")
    errors, cost_errors = [], []
    for K in (100, 200, 400):
        res = simulate(model, "mfg", n_agents=2, replicates=1, steps=K, save_every=K // 10, rng=SEED, coupling=True)
        errors.append(np.max(np.abs(res.mean_paths[0] - sol.eta(res.save_times))))
        cost_errors.append(abs(res.cost[0] - sol.J))
        assert res.chaos_T < 1e-18, f"K={K} (seed {SEED})"  # identical agents: the twins are the agents
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    cost_ratios = np.array(cost_errors[:-1]) / np.array(cost_errors[1:])
    assert np.all(np.abs(ratios - 2.0) < 0.05), f"{ratios} (seed {SEED})"
    assert abs(ratios[1] - 2.0) < abs(ratios[0] - 2.0), f"{ratios} (seed {SEED})"
    assert np.all(np.abs(cost_ratios - 2.0) < 0.1), f"{cost_ratios} (seed {SEED})"


@pytest.mark.parametrize("shared", [False, True], ids=["own-los", "shared-los"])
def test_mean_at_T_has_the_discrete_mean_and_variance(shared):
    """Linear dynamics: the empirical mean follows the same Euler scheme with noise
    ``D dWbar + D0 dW0``, ``dWbar ~ N(0, dt/N)``, so ``E xbar_K = m_K`` and
    ``Cov xbar_K = P_K`` with ``P_{i+1} = F_i P_i F_i' + (D D'/N + D0 D0') dt``,
    ``P_0 = Sigma0 / N``. z-test for the mean, chi-square test for each variance, alpha = 1e-3."""
    Sigma0 = np.diag([1.5, 0.0]) if shared else np.array([[1.5, 0.4], [0.4, 0.8]])
    model = paper(shared, Sigma0=Sigma0)
    N, R, K = 10, 400, 40
    res = simulate(model, "mfg", n_agents=N, replicates=R, steps=K, rng=SEED, threads=2)
    dt = model.T / K
    Kg, Lg, kg = build_policy(model, "mfg").sample(np.arange(K) * dt)
    m, P = model.x0.copy(), model.Sigma0 / N
    noise = (model.D @ model.D.T / N + model.D0 @ model.D0.T) * dt
    for i in range(K):
        F = np.eye(2) + dt * (model.A + model.Gamma - model.B @ Kg[i] - model.B @ Lg[i])
        m = F @ m - dt * model.B @ kg[i]
        P = F @ P @ F.T + noise
    alpha = 1e-3
    z = (res.mean_T.mean(axis=0) - m) / np.sqrt(np.diag(P) / R)
    assert np.all(np.abs(z) < stats.norm.ppf(1 - alpha / 2)), f"z = {z} (seed {SEED})"
    chi2 = (R - 1) * res.mean_T.var(axis=0, ddof=1) / np.diag(P)
    lo, hi = stats.chi2.ppf([alpha / 2, 1 - alpha / 2], R - 1)
    assert np.all((chi2 > lo) & (chi2 < hi)), f"chi2 = {chi2}, bounds ({lo:.1f}, {hi:.1f}) (seed {SEED})"


@pytest.mark.parametrize("n_agents", [5, CHUNK + 3], ids=["one-chunk", "two-chunks"])
def test_empirical_mean_follows_the_averaged_increments(n_agents):
    """With given increments the empirical mean obeys, exactly, the Euler recursion of the mean
    driven by the agents' average increment: ``xbar' = F_i xbar - B k_i dt + D mean_k(dW^k) +
    D0 dW0``, ``F_i = I + dt (A + Gamma - B K_i - B L_i)``; so every agent's draw must be used
    once, in its step (checked to rounding, in both drivers)."""
    model = paper(Gamma=[[0.5, 0.2], [0.1, 0.3]], D0=[[0.3], [0.2]])
    R, K = 2, 3
    dt = model.T / K
    g = np.random.default_rng(SEED)
    noise = {"dW": g.standard_normal((R, K, n_agents, 2)) * math.sqrt(dt),
             "dW0": g.standard_normal((R, K, 1)) * math.sqrt(dt),
             "x_init": model.x0 + g.standard_normal((R, n_agents, 2))}
    res = simulate(model, "mfg-feedback", n_agents=n_agents, replicates=R, steps=K, save_every=1, noise=noise,
                   threads=2)
    Kg, Lg, kg = build_policy(model, "mfg-feedback").sample(np.arange(K) * dt)
    xbar = noise["x_init"].mean(axis=1)
    for i in range(K):
        assert_rounding(res.mean_paths[:, i], xbar, f"mean at step {i}, N={n_agents}")
        F = np.eye(2) + dt * (model.A + model.Gamma - model.B @ Kg[i] - model.B @ Lg[i])
        xbar = (xbar @ F.T - dt * model.B @ kg[i] + noise["dW"][:, i].mean(axis=1) @ model.D.T
                + noise["dW0"][:, i] @ model.D0.T)
    assert_rounding(res.mean_T, xbar, f"mean at T, N={n_agents}")


# ----------------------------------------------------------------------------- shared LoS
def test_shared_los_is_one_process_per_replicate():
    model = paper(True)
    N, R, K = 6, 3, 20
    res = simulate(model, "mfg", n_agents=N, replicates=R, steps=K, rng=SEED, return_final_states=True)
    los = res.final_states[..., 1]
    assert np.all(los == los[:, :1]), f"agents of one replicate see different LoS states (seed {SEED})"
    assert np.unique(los[:, 0]).size == R, f"replicates share a LoS path (seed {SEED})"
    assert np.all(res.mean_T[:, 1] == los[:, 0])
    assert np.unique(res.final_states[..., 0]).size == N * R
    # one own normal per agent and step (pointing noise) plus one common normal: not 2N
    assert res.normals == R * K * (N + 1)
    assert simulate(paper(False), "mfg", n_agents=N, replicates=R, steps=K, rng=SEED).normals == R * K * 2 * N


# ----------------------------------------------------------------------------- reproducibility
@pytest.mark.parametrize("n_agents", [7, CHUNK + 5], ids=["one-chunk", "two-chunks"])
def test_bitwise_identical_for_one_and_two_threads(n_agents):
    model = paper(True, Sigma0=np.diag([0.5, 0.0]))
    policy = build_policy(model, "mfg")
    deviator = policy.shifted(dk=[2.0], name="deviator")
    R, K = (9, 12) if n_agents < CHUNK else (2, 4)
    kw = dict(n_agents=n_agents, replicates=R, steps=K, rng=SEED, coupling=True, deviator=deviator, save_every=2)
    one = simulate(model, policy, threads=1, **kw)
    two = simulate(model, policy, threads=2, **kw)
    assert_bitwise(one, two, context=f"between threads=1 and threads=2, N={n_agents}")


def test_chunk_groups_do_not_change_the_numbers():
    """Three chunks (the last one short) shared out as one, two or three groups of the compiled
    chunk-parallel driver (threads 1, 2, 3; numba may run fewer threads than groups)."""
    model = paper(True, Sigma0=np.diag([0.5, 0.0]))
    kw = dict(n_agents=2 * CHUNK + 5, replicates=1, steps=3, rng=SEED, coupling=True, save_every=2)
    runs = [simulate(model, "mfg", threads=t, **kw) for t in (1, 2, 3)]
    for other in runs[1:]:
        assert_bitwise(runs[0], other, context=f"between 1 and {other.threads} threads, three chunks")


def test_both_drivers_agree_bitwise():
    """Two chunks: 8 replicates run whole per thread, 2 replicates run chunk-parallel; the common
    replicates are bitwise equal (same per-chunk sums, combined in chunk order)."""
    model = paper(True, Sigma0=np.diag([0.5, 0.0]))
    kw = dict(n_agents=CHUNK + 5, steps=3, rng=SEED, coupling=True, save_every=1)
    whole = simulate(model, "mfg", replicates=8, threads=2, **kw)
    split = simulate(model, "mfg", replicates=2, threads=2, **kw)
    for name in PER_REPLICATE:
        a, b = getattr(whole, name), getattr(split, name)
        if a is not None:
            assert np.array_equal(a[:2], b), f"{name} differs between the drivers (seed {SEED})"


def test_one_batch_equals_two_halves():
    model = paper(Sigma0=np.diag([1.0, 0.5]))
    kw = dict(n_agents=5, steps=15, rng=SEED, coupling=True, save_every=3)
    whole = simulate(model, "mfc-feedback", replicates=8, **kw)
    first = simulate(model, "mfc-feedback", replicates=4, threads=2, **kw)
    second = simulate(model, "mfc-feedback", replicates=4, replicate_offset=4, **kw)
    joined = concat_results([first, second])
    assert_bitwise(whole, joined, context="between one batch and two halves")
    assert joined.replicates == 8 and joined.replicate_offset == 0
    with pytest.raises(SimulationError, match="replicate_offset"):
        concat_results([second, first])


def test_large_runs_keep_averages_only(monkeypatch):
    """Past the size limit the save-grid paths are dropped, replicates are processed in
    superblocks, and the averages and per-replicate scalars are unchanged."""
    sim = importlib.import_module("beamswarm.engine.simulation")  # the module, not the function

    model = paper(Sigma0=np.diag([1.0, 0.5]))
    kw = dict(n_agents=4, replicates=10, steps=12, rng=SEED, coupling=True, save_every=3)
    full = simulate(model, "mfg", **kw)
    monkeypatch.setattr(sim, "_PATH_LIMIT", 3 * full.save_times.size * (model.n + 3))
    small = simulate(model, "mfg", **kw)
    assert small.mean_paths is None and small.chaos_paths is None
    assert_bitwise(full, small, names=("cost", "cost_agent0", "mean_T", "twin_cost", "chaos_T_replicates"))
    for name in AVERAGES:
        assert_rounding(getattr(small, name), getattr(full, name), name)


def test_rng_accepts_none_int_and_generator():
    model = paper()
    kw = dict(n_agents=3, replicates=2, steps=4)
    a = simulate(model, "mfg", rng=np.random.default_rng(5), **kw)
    b = simulate(model, "mfg", rng=np.random.default_rng(5), **kw)
    assert a.seed == b.seed and np.array_equal(a.cost, b.cost)
    c = simulate(model, "mfg", rng=a.seed, **kw)
    assert np.array_equal(a.cost, c.cost)
    d = simulate(model, "mfg", rng=None, **kw)
    assert isinstance(d.seed, int) and np.array_equal(simulate(model, "mfg", rng=d.seed, **kw).cost, d.cost)
    with pytest.raises(SimulationError, match="rng"):
        simulate(model, "mfg", rng="seven", **kw)


# ----------------------------------------------------------------------------- errors
def test_bad_inputs_raise_with_the_field_name():
    model = paper()
    ok = dict(n_agents=3, replicates=2, steps=4)
    for field, value in (("n_agents", 1), ("replicates", 0), ("steps", 0), ("threads", 0), ("save_every", 0),
                         ("n_agents", 2.5), ("replicate_offset", -1)):
        with pytest.raises(SimulationError, match=field):
            simulate(model, "mfg", **{**ok, field: value})
    with pytest.raises(ModelError, match="policy"):
        simulate(model, "no-such-policy", **ok)   # ("nash" is a policy: beamswarm.nash)
    with pytest.raises(ModelError, match=r"\(m, n\)"):
        simulate(model, AffinePolicy.constant(np.zeros((1, 3))), **ok)
    bad = AffinePolicy.constant([[np.nan, 0.0]], name="broken")
    with pytest.raises(ModelError, match="gain K"):
        simulate(model, bad, **ok)
    with pytest.raises(ModelError, match="deviator"):
        simulate(model, "mfg", deviator=bad, **ok)
    with pytest.raises(SimulationError, match="dW"):
        simulate(model, "mfg", noise={"dW": np.zeros((2, 4, 3, 1))}, **ok)
    with pytest.raises(SimulationError, match="x_init"):
        shared = paper(True)
        simulate(shared, "mfg", noise={"dW": np.zeros((2, 4, 3, 1)), "dW0": np.zeros((2, 4, 1)),
                                        "x_init": np.zeros((2, 3, 2))}, **ok)
    assert issubclass(SimulationError, BeamswarmError)


@pytest.mark.parametrize("n_agents", [2, CHUNK + 1], ids=["one-chunk", "two-chunks"])
def test_overflow_is_detected_and_the_step_reported(n_agents):
    """x_i = 40 (1 + a dt)^i without noise or control: the first i with x_i > 1e150 is known."""
    a, T, K = 1e10, 20.0, 20
    model = paper(A=a * np.eye(2), Gamma=np.zeros((2, 2)), D=np.zeros((2, 1)), T=T, x0=[40.0, 40.0])
    first = next(i for i in range(K + 1) if 40.0 * (1.0 + a * T / K) ** i > kn.OVERFLOW)
    zero = AffinePolicy.constant(np.zeros((1, 2)), name="zero")
    with pytest.raises(SimulationError, match=rf"state overflowed at step {first} \(t={first * T / K:g}\) "
                                              r"in replicate 0: the closed loop is unstable"):
        simulate(model, zero, n_agents=n_agents, replicates=1, steps=K, rng=SEED)


# ----------------------------------------------------------------------------- outputs
def test_result_summaries_and_long_table():
    model = paper(True)
    res = simulate(model, "mfg-feedback", n_agents=4, replicates=5, steps=10, rng=SEED, coupling=True)
    assert res.cost_stderr == pytest.approx(np.std(res.cost, ddof=1) / math.sqrt(5))
    assert res.save_times[0] == 0.0 and res.save_times[-1] == pytest.approx(model.T)
    np.testing.assert_allclose(res.cost_gap, res.cost - res.twin_cost)
    np.testing.assert_allclose(res.theta_mean[:, 0], res.mean_avg[:, 0] - res.mean_avg[:, 1])
    assert np.all((res.power_mean > 0) & (res.power_mean <= 1))
    df = res.to_pandas()
    assert list(df.columns) == ["quantity", "component", "time", "replicate", "value"]
    assert df.loc[(df.quantity == "cost") & (df.replicate == 2), "value"].item() == res.cost[2]
    S = res.save_times.size
    assert (df["quantity"] == "mean").sum() == 2 * S
    assert (df["quantity"] == "cost").sum() == 5
    assert "chaos at T" in res.summary()


def test_progress_bar_on_a_terminal(monkeypatch, capsys):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    res = simulate(paper(), "mfg", n_agents=3, replicates=4, steps=10, rng=SEED, progress=True)
    assert res.replicates == 4
    assert "simulate N=3" in capsys.readouterr().err


def test_policy_name_and_default_steps():
    model = paper(D=np.zeros((2, 1)))
    res = simulate(model, "mfc", n_agents=2, replicates=1, rng=SEED)
    assert res.steps == 1000 and res.policy == "mfc"


# ----------------------------------------------------------------------------- CLI and bench
def test_cli_simulate_json(capsys):
    from beamswarm.cli import main

    path = ROOT / "scenarios" / "paper.toml"  # shipped with the repository, beside tests/
    rc = main(["simulate", str(path), "--agents", "20", "--replicates", "3", "--steps", "20", "--seed", "4",
               "--threads", "2", "--coupling", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("n_agents", "replicates", "steps", "seed", "policy", "cost_mean", "cost_stderr", "cost_mean_field",
                "mean_T", "agent_steps_per_s", "chaos_T"):
        assert key in out, key
    assert out["n_agents"] == 20 and out["seed"] == 4 and len(out["mean_T"]) == 2
    assert main(["simulate", str(path), "--agents", "20", "--replicates", "2", "--steps", "5"]) == 0
    assert "mean field limit" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(path), "--agents", "1", "--replicates", "2"])
    assert exc.value.code == 2 and "--agents" in capsys.readouterr().err


def test_an_unknown_sampler_is_refused_by_name():
    with pytest.raises(SimulationError, match="sampler: expected one of 'lanes', 'sfc64'"):
        simulate(paper(), "mfg", n_agents=3, replicates=1, steps=2, rng=SEED, sampler="box-muller")


def test_both_samplers_are_reproducible_and_differ():
    """Each sampler: the same numbers for any thread count; the two samplers: other numbers."""
    runs = {(s, t): simulate(paper(), "mfg", n_agents=40, replicates=6, steps=8, rng=SEED, sampler=s, threads=t)
            for s in ("lanes", "sfc64") for t in (1, 2)}
    for s in ("lanes", "sfc64"):
        assert np.array_equal(runs[(s, 1)].cost, runs[(s, 2)].cost), f"sampler {s} (seed {SEED})"
        assert runs[(s, 1)].sampler == s
    assert not np.array_equal(runs[("lanes", 1)].cost, runs[("sfc64", 1)].cost)


def test_bench_smoke(capsys):
    from beamswarm.cli import main

    assert main(["bench", "--agents", "300", "--steps", "4", "--threads", "2", "--network-agents", "400",
                 "--small-agents", "2,10", "--no-startup", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [s["n_agents"] for s in out["small"]] == [2, 10]
    assert all(s["agent_steps_per_s"] > 0 and s["cost_over_large"] > 0 for s in out["small"])
    assert {r["model"] for r in out["rows"]} == {"paper", "shared_los"}
    assert [r["network"] for r in out["rows"]][:3] == ["complete", "ring(10)", "erdos-renyi(20)"]
    assert {r["n_agents"] for r in out["rows"] if r["network"] != "complete"} == {400}
    row = out["rows"][0]
    for key in ("engine_agent_steps_per_s", "numpy_agent_steps_per_s", "rng_normals_per_s", "engine_over_numpy",
                "engine_over_rng", "engine_peak_mb", "rng_sfc64_normals_per_s", "engine_over_engine_sfc64"):
        assert row[key] > 0, key
    assert row["sampler"] == "lanes"


def test_bench_fresh_process_timings():
    """The start-up measurements run real processes and return positive wall times."""
    from beamswarm.engine.bench import first_call_overhead, startup_times

    times = startup_times(repeat=1)
    assert set(times) == {"import beamswarm", "beamswarm --help", "beamswarm solve scenarios/paper.toml"}
    assert all(v > 0 for v in times.values())
    assert math.isfinite(first_call_overhead(300, 1, repeat=1))


def test_bench_numpy_baseline_is_the_same_scheme():
    """Without noise both are deterministic: the baseline reproduces the engine's cost and power."""
    from beamswarm.engine.bench import numpy_euler

    model = paper(D=np.zeros((2, 1)), Sigma0=np.zeros((2, 2)))
    policy = build_policy(model, "mfg")
    res = simulate(model, policy, n_agents=3, replicates=1, steps=10, rng=SEED, save_every=1)
    cost, power = numpy_euler(model, policy, n_agents=3, steps=10, rng=np.random.default_rng(SEED), save_every=1)
    assert cost == pytest.approx(res.cost[0], rel=1e-12)
    assert power == pytest.approx(res.power_mean[-1], rel=1e-9)


def test_analysis_script_smoke(monkeypatch, capsys):
    script = ROOT / "analysis" / "bench_engine.py"
    monkeypatch.setattr(sys, "argv", [str(script), "--agents", "300", "--steps", "3", "--threads", "1",
                                      "--small-agents", "2", "--no-startup"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(script), run_name="__main__")
    assert exc.value.code == 0
    assert "engine benchmark" in capsys.readouterr().out


def test_a_model_without_outputs_runs_and_reports_no_tracking_metrics():
    """C and divergence absent (p = 0): the kernels handle the empty output (also under
    NUMBA_BOUNDSCHECK in CI); tracking error and power are NaN, costs match the same model with C."""
    with_c = paper(D=np.zeros((2, 1)))
    bare = paper(D=np.zeros((2, 1)), C=None, divergence=None)
    for coupling in (False, True):
        a = simulate(with_c, "mfg", n_agents=5, replicates=3, steps=10, rng=SEED, coupling=coupling)
        b = simulate(bare, "mfg", n_agents=5, replicates=3, steps=10, rng=SEED, coupling=coupling)
        np.testing.assert_array_equal(a.cost, b.cost, err_msg=f"seed {SEED}")
        assert b.theta_mean.shape == (b.save_times.size, 0)
        assert np.all(np.isnan(b.theta_sq_mean)) and np.all(np.isnan(b.power_mean))


def test_chunked_replicates_side_by_side_match_one_thread_bitwise():
    """Replicates of several chunks run one per thread (no barrier between threads) when there are
    as many as threads, each chunk in turn: the numbers of one thread (serial chunked driver) and
    of the chunk-parallel driver (one replicate on two threads), bit for bit."""
    model = paper_model()
    policy = build_policy(model, "mfg")
    kw = {"n_agents": CHUNK + 5, "steps": 3, "rng": 11, "coupling": True}
    one = simulate(model, policy, replicates=2, threads=1, **kw)
    two = simulate(model, policy, replicates=2, threads=2, **kw)
    assert "complete-chunked-serial-4" in one.compile_times and "complete-chunked-serial-4" in two.compile_times
    for name in ("cost", "cost_agent0", "twin_cost", "mean_T", "power_T_replicates", "chaos_T_replicates"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    split = simulate(model, policy, replicates=1, threads=2, **kw)  # one replicate, chunks over two threads
    assert "complete-chunked-4" in split.compile_times
    assert np.array_equal(split.cost, one.cost[:1]) and np.array_equal(split.mean_T, one.mean_T[:1])
