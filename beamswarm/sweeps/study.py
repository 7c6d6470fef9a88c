"""Parameter studies: an N-sweep at every point of a grid of scenario parameters, and the price
of anarchy beside it.

A study file (TOML) names a scenario, the fields to vary and the sweep's settings::

    scenario = "../paper.toml"     # required; relative to the study file
    agents = [5, 20, 100]          # required
    replicates = 200               # required
    steps = 100                    # ? (default: the scenario's [run] steps, else 1000)
    seed = 1                       # ? (default 0)
    policy = "mfg"                 # ? (default "mfg")
    batch_size = 100               # ? (default: the sweep's rule, beamswarm.sweeps.default_batch_size)

    [[vary]]                       # one or more
    field = "cost.Qbar"            # a dotted key of the scenario's TOML data (any field it has)
    scale = [0.5, 1.0, 2.0]        # multiply every number of the field by each factor ...

    [[vary]]
    field = "T"
    values = [0.5, 1.0, 2.0]       # ... or replace the field by each value

The grid is the product of the ``[[vary]]`` lists, the first one varying slowest. Each point's
values are applied to the scenario's TOML data before the model is built
(:func:`beamswarm.model.scenario.scenario_from_data`, so the point is validated like a
scenario file). Layout of ``DIR``::

    study.json              the study's settings and its points (index, values)
    points/p<i>/            point i's sweep store (beamswarm.sweeps.run_sweep): resumable
    study.csv               one row per (point, N)
    poa_vs_<field>.png, gap_slope_vs_<field>.png   the figures (write_study_figures)

Rerunning resumes every point's sweep where it stopped; the table of an interrupted and resumed
study is byte-identical to an uninterrupted one (and to one run on any cluster).
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BeamswarmError
from ..policy import NASH_POLICIES, POLICIES
from ..stats import z_quantile
from .core import SweepError

#: The columns of a study's table after the varied fields' columns (one row per point and N).
STUDY_COLUMNS = ["N", "J_MFG", "J_MFC", "PoA", "gap_mean", "gap_stderr", "gap_ci_low", "gap_ci_high", "gap_exact",
                 "gap_slope", "gap_slope_ci_low", "gap_slope_ci_high", "exploitability", "gap_statistic", "gap_p_value"]
#: The study table's columns after :data:`STUDY_COLUMNS` that are not numbers: each row's gap check status
#: (pass, reject or not-testable in its point's joint gap test).
STATUS_COLUMNS = ["gap_status"]
#: Every key a study file may have: ``{table: (required, optional)}``, ``"vary"`` for each ``[[vary]]``
#: (exactly one of its optional keys); docs/scenarios.md describes each (tests/test_docs.py checks).
KEYS = {"": (("scenario", "agents", "replicates", "vary"), ("steps", "seed", "policy", "batch_size", "description")),
        "vary": (("field",), ("values", "scale"))}
_KEYS, _OPTIONAL = KEYS[""]
#: Most grid points of a study (the product of the [[vary]] lists' lengths).
MAX_POINTS = 1000


@dataclass(frozen=True)
class Vary:
    """One varied field: ``field`` (dotted key), ``how`` (``"values"`` or ``"scale"``), the list."""

    field: str
    how: str
    values: tuple

    @property
    def column(self) -> str:
        return self.field if self.how == "values" else f"{self.field} (scale)"

    def apply(self, data: dict, value, file: str) -> None:
        """Set (or scale) the field in the nested TOML ``data``, in place."""
        *parents, leaf = self.field.split(".")
        node = data
        for i, key in enumerate(parents):
            node = node.get(key) if isinstance(node, dict) else None
            if not isinstance(node, dict):
                raise SweepError(f"{file}: vary field '{self.field}': the scenario has no table "
                                 f"'{'.'.join(parents[:i + 1])}'")
        if leaf not in node:
            raise SweepError(f"{file}: vary field '{self.field}': the scenario has no such key; its keys here: "
                             f"{', '.join(sorted(node)) or '(none)'}")
        node[leaf] = value if self.how == "values" else _scaled(node[leaf], value, self.field, file)


def _scaled(v, factor, name, file):
    if isinstance(v, list):
        return [_scaled(x, factor, name, file) for x in v]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SweepError(f"{file}: vary field '{name}': scale needs numbers, the scenario has {v!r}")
    return v * factor


@dataclass(frozen=True)
class Study:
    """A parsed study file: the scenario's path and data, the varied fields, the sweep settings."""

    path: Path
    scenario_path: Path
    scenario_data: dict = field(repr=False)
    vary: tuple
    agents: tuple
    replicates: int
    steps: int | None
    seed: int
    policy: str
    batch_size: int | None

    def points(self) -> list:
        """Every grid point as a tuple of values (one per :attr:`vary`), first field slowest."""
        return list(itertools.product(*(v.values for v in self.vary)))

    def scenario_at(self, values):
        """The scenario with the point's values applied (validated)."""
        from ..model.scenario import scenario_from_data

        data = copy.deepcopy(self.scenario_data)
        for v, x in zip(self.vary, values):
            v.apply(data, x, str(self.path))
        label = ", ".join(f"{v.column} = {x!r}" for v, x in zip(self.vary, values))
        return scenario_from_data(data, f"{self.scenario_path} at {label}")

    def check_point(self, values):
        """The point's scenario (validated) and its sweep's plan, checked against the memory budget
        (:func:`beamswarm.sweeps.core.check_plan_size`); errors name the point."""
        from ..defaults import simulation_steps
        from .core import SweepPlan, check_plan_size

        scenario = self.scenario_at(values)
        try:
            plan = SweepPlan.make(agents=self.agents, replicates=self.replicates,
                                  steps=simulation_steps(self.steps, scenario), rng=self.seed, policy=self.policy,
                                  batch_size=self.batch_size, n_states=scenario.model.n, network=scenario.network)
            check_plan_size(scenario.model, plan)
        except BeamswarmError as exc:
            label = ", ".join(f"{v.column} = {x!r}" for v, x in zip(self.vary, values))
            raise type(exc)(f"{self.path} at {label}: {exc}", field=getattr(exc, "field", None)) from None
        return scenario

    def settings(self) -> dict:
        return {"scenario": str(self.scenario_path), "vary": [{"field": v.field, v.how: list(v.values)}
                                                              for v in self.vary],
                "agents": list(self.agents), "replicates": self.replicates, "steps": self.steps, "seed": self.seed,
                "policy": self.policy, "batch_size": self.batch_size}


def load_study(path) -> Study:
    """Read and check a study file (layout in the module docstring); errors are one line."""
    from ..model.scenario import read_scenario_text

    path = Path(path)
    try:
        data = tomllib.loads(read_scenario_text(path))
    except FileNotFoundError:
        raise SweepError(f"study file not found: {path}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: invalid TOML: {exc}") from None
    unknown = [k for k in data if k not in _KEYS + _OPTIONAL]
    missing = [k for k in _KEYS if k not in data]
    if unknown or missing:
        what = f"unknown key '{unknown[0]}'" if unknown else f"missing required key '{missing[0]}'"
        raise SweepError(f"{path}: {what}; keys: {', '.join(_KEYS)}; optional: {', '.join(_OPTIONAL)}")
    scen = (path.parent / str(data["scenario"])).resolve()
    try:
        scen_data = tomllib.loads(read_scenario_text(scen))
    except FileNotFoundError:
        raise SweepError(f"{path}: scenario file not found: {scen}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(f"{scen}: invalid TOML: {exc}") from None
    vary = data["vary"]
    if not isinstance(vary, list) or not vary:
        raise SweepError(f"{path}: 'vary' must be one or more [[vary]] tables")
    parsed, seen = [], set()
    for i, v in enumerate(vary):
        if not isinstance(v, dict) or not isinstance(v.get("field"), str) or sorted(v) not in (
                ["field", "values"], ["field", "scale"]):
            raise SweepError(f"{path}: [[vary]] {i + 1}: expected field = \"a.b\" and one of values = [...] "
                             f"or scale = [...], got {v!r}")
        how = "values" if "values" in v else "scale"
        values = v[how]
        if not isinstance(values, list) or not values:
            raise SweepError(f"{path}: [[vary]] {i + 1} ({v['field']}): {how} must be a non-empty list")
        bad = [x for x in values if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)]
        if bad:
            what = ("factors (finite numbers) that multiply every number of the field" if how == "scale" else
                    "finite numbers (the figures put them on an axis; scale a matrix field instead)")
            raise SweepError(f"{path}: [[vary]] {i + 1} ({v['field']}): {how} must be a list of {what}, got "
                             f"{bad[0]!r}")
        if v["field"] in seen:
            raise SweepError(f"{path}: [[vary]] {i + 1}: field '{v['field']}' is varied twice")
        seen.add(v["field"])
        parsed.append(Vary(field=v["field"], how=how, values=tuple(values)))
    policy = data.get("policy", "mfg")
    if policy not in POLICIES + NASH_POLICIES:
        raise SweepError(f"{path}: policy: expected one of {', '.join(POLICIES + NASH_POLICIES)}, got {policy!r}")

    def integer(key, minimum, default=None):
        x = data.get(key, default)
        if x is not None and (isinstance(x, bool) or not isinstance(x, int) or x < minimum):
            raise SweepError(f"{path}: {key}: expected an integer >= {minimum}, got {x!r}")
        return x

    agents = data["agents"]
    if not isinstance(agents, list) or not all(isinstance(a, int) and not isinstance(a, bool) for a in agents):
        raise SweepError(f"{path}: agents: expected a list of integers, got {agents!r}")
    study = Study(path=path, scenario_path=scen, scenario_data=scen_data, vary=tuple(parsed), agents=tuple(agents),
                  replicates=integer("replicates", 2), steps=integer("steps", 1), seed=integer("seed", 0, 0),
                  policy=policy, batch_size=integer("batch_size", 2))
    count = math.prod(len(v.values) for v in parsed)
    if count > MAX_POINTS:
        sizes = " x ".join(str(len(v.values)) for v in parsed)
        raise SweepError(f"{path}: a grid of {sizes} = {count} points is more than {MAX_POINTS} (each point is a "
                         f"model to build and check, a mean field solve and an N-sweep); vary fewer values")
    for values in study.points():    # every point is a valid model, and its sweep fits, before anything runs
        study.check_point(values)
    return study


@dataclass(frozen=True, repr=False)
class StudyResult:
    """A parameter study: one row per (point, N) (the varied fields' columns, then
    :data:`STUDY_COLUMNS`), and each point's sweep."""

    table: object
    study: Study
    sweeps: tuple   # SweepResult per point, in grid order

    def to_pandas(self):
        """Long format (:mod:`beamswarm.tables`): the key columns ``point``, one per varied field and
        ``N``, then ``quantity, component, time, replicate, value``; one scalar row per
        (point, N) and column of :data:`STUDY_COLUMNS` after ``N``."""
        from ..tables import keyed_long

        keys = ["point", *(v.column for v in self.study.vary), "N"]
        long = keyed_long(self.table, keys, STUDY_COLUMNS[1:])
        long.attrs.update(kind="study", policy=self.study.policy, replicates=self.study.replicates,
                          steps=self.study.steps, seed=self.study.seed)
        return long

    def plot(self):
        """``{name: Figure}``: PoA and the gap slope against each varied field (:func:`plot_study`)."""
        return plot_study(self)

    def joint_test(self, alpha: float | None = None):
        """Every (point, N) gap check of the study judged together (Holm over all rows at ``alpha``;
        the table's ``gap_status`` is each point's own family)."""
        from dataclasses import replace

        from ..checks import DEFAULT_ALPHA, JointTest, family_level

        alpha = DEFAULT_ALPHA if alpha is None else alpha
        rows = sum(len(s.table) for s in self.sweeps)
        checks = [replace(c, component=f"p{i} {c.component}", level=family_level(alpha, rows))
                  for i, s in enumerate(self.sweeps) for c in s.joint_gap_test(alpha).checks]
        return JointTest.of(checks, alpha)

    def __repr__(self) -> str:
        return (f"StudyResult(vary={[v.column for v in self.study.vary]}, points={len(self.study.points())}, "
                f"N={list(self.study.agents)}, rows={len(self.table)})")


def _point_rows(index, values, study, sweep, poa, level=0.95):
    fit = sweep.gap_fit
    slope, lo, hi = (math.nan, math.nan, math.nan) if fit is None else (fit.slope, *fit.slope_ci)
    z = z_quantile(level)
    gap = sweep.joint_gap_test()      # the point's own family (its N), Holm at the default level
    rows = []
    for (_, r), c in zip(sweep.table.iterrows(), gap.checks):
        row = {"point": index, **{v.column: x for v, x in zip(study.vary, values)}}
        row.update({"N": int(r["N"]), "J_MFG": poa.J_mfg, "J_MFC": poa.J_mfc, "PoA": poa.poa,
                    "gap_mean": r["gap_mean"], "gap_stderr": r["gap_stderr"],
                    "gap_ci_low": r["gap_mean"] - z * r["gap_stderr"], "gap_ci_high": r["gap_mean"] + z * r["gap_stderr"],
                    "gap_exact": r["gap_exact"], "gap_slope": slope, "gap_slope_ci_low": lo, "gap_slope_ci_high": hi,
                    "exploitability": r["exploitability"], "gap_statistic": c.statistic,
                    "gap_p_value": c.p_value, "gap_status": c.status})
        rows.append(row)
    return rows


def run_study(study, out, *, executor=None, client=None, retries=0, threads=None, progress=None, _after_point=None):
    """Run (or resume) a parameter study into the folder ``out``; returns its :class:`StudyResult`.

    ``study`` is a :class:`Study` or a study file's path. Points run one after the other, each
    point's batches on ``executor``/``client`` as in :func:`beamswarm.sweeps.run_sweep` (into
    ``out/points/p<i>``); ``out/study.csv`` is rewritten after each point.
    """
    import pandas as pd

    from ..defaults import simulation_steps
    from ..meanfield import price_of_anarchy
    from .store import FLOAT_FORMAT, Store, run_sweep

    study = study if isinstance(study, Study) else load_study(study)
    points = study.points()
    manifest = {"format": 1, **study.settings(), "points": [
        {"index": i, "folder": f"points/p{i:03d}", "values": {v.column: x for v, x in zip(study.vary, values)}}
        for i, values in enumerate(points)]}
    columns = ["point", *(v.column for v in study.vary), *STUDY_COLUMNS, *STATUS_COLUMNS]
    rows, sweeps = [], []
    with Store(out, kind="study") as store:
        path = Path(out) / "study.json"
        if path.exists():
            try:
                theirs = json.loads(path.read_text())
            except ValueError:
                theirs = None
            if theirs != json.loads(json.dumps(manifest)):
                raise SweepError(f"{out} holds a study with other settings (study.json differs); use another --out")
        store.write_text("study.json", json.dumps(manifest, indent=2))
        for i, values in enumerate(points):
            scenario = study.scenario_at(values)
            model = scenario.model
            res = run_sweep(model, n_agents=study.agents, replicates=study.replicates, out=Path(out) / f"points/p{i:03d}",
                            policy=study.policy, steps=simulation_steps(study.steps, scenario), rng=study.seed,
                            batch_size=study.batch_size, threads=threads, executor=executor, client=client,
                            retries=retries, progress=progress, network=scenario.network)
            poa = price_of_anarchy(model, steps=scenario.solver.get("steps"))
            rows += _point_rows(i, values, study, res, poa)
            sweeps.append(res)
            table = pd.DataFrame(rows, columns=columns)
            store.write_text("study.csv", table.to_csv(index=False, float_format=FLOAT_FORMAT))
            if _after_point is not None:
                _after_point(i)
    return StudyResult(table=pd.DataFrame(rows, columns=columns), study=study, sweeps=tuple(sweeps))


def plot_study(result) -> dict:
    """PoA and the fitted gap slope (with its interval) against each varied field, one line per
    combination of the other fields' values: ``{"poa_vs_<field>": Figure, "gap_slope_vs_<field>": ...}``
    (drawn by :func:`beamswarm.plotting.plot_study`)."""
    from ..plotting import plot_study as draw

    return draw(result.table, [v.column for v in result.study.vary], policy=result.study.policy,
                agents=result.study.agents)


def write_study_figures(result, out) -> list:
    """Save :func:`plot_study`'s figures as PNGs in ``out``; returns their paths."""
    import matplotlib.pyplot as plt

    paths = []
    for name, fig in plot_study(result).items():
        path = Path(out) / f"{name}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


__all__ = ["Study", "Vary", "StudyResult", "load_study", "run_study", "plot_study", "write_study_figures",
           "STUDY_COLUMNS", "STATUS_COLUMNS"]
