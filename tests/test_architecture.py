"""Layers point down: no import cycles (function-level imports included), plotting draws only,
the CLI only parses, calls and prints, and no module reaches into another package's privates.

Checked on the source itself: every ``import`` statement of every module of the package,
wherever it stands (module level or inside a function), is resolved to the beamswarm module
it names; the graph of those edges must be acyclic. An import of a package counts as an edge
to the package's ``__init__``; a module's import of its own parent packages (implicit in
Python) is not an edge. A package that exports names lazily (PEP 562) lists their modules in
a table ``_EXPORTS = {".module": (names...)}``; each entry counts as an import of that module.
"""

import ast
from pathlib import Path

import pytest

import beamswarm

PKG = Path(beamswarm.__file__).parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _resolve(module: str, is_package: bool, node) -> list:
    """The beamswarm modules an import statement names."""
    out = []
    if isinstance(node, ast.Import):
        out = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".") if is_package else module.split(".")[:-1]
            base = base[:len(base) - (node.level - 1)]
            prefix = ".".join(base + ([node.module] if node.module else []))
        else:
            prefix = node.module or ""
        out.append(prefix)
        out += [f"{prefix}.{a.name}" for a in node.names]
    return [m for m in out if m in MODULES]


def _lazy_exports(module: str, tree) -> list:
    """The beamswarm modules of a package's lazy export table ``_EXPORTS`` (relative names)."""
    out = []
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets):
            for key in node.value.keys:
                relative = key.value
                level = len(relative) - len(relative.lstrip("."))
                base = module.split(".")[:len(module.split(".")) - (level - 1)]
                out.append(".".join(base + [relative[level:]]))
    return [m for m in out if m in MODULES]


def _edges():
    edges = {}
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        is_package = path.name == "__init__.py"
        targets = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                targets.update(_resolve(name, is_package, node))
        if is_package:
            targets.update(_lazy_exports(name, tree))
        ancestors = {".".join(name.split(".")[:k]) for k in range(1, name.count(".") + 1)}
        edges[name] = sorted(t for t in targets if t != name and t not in ancestors)
    return edges


EDGES = _edges()


def test_the_parser_sees_the_imports():
    """A check of the check: known edges are found, module- and function-level."""
    assert "beamswarm.policy" in EDGES["beamswarm.comparison"]        # module level
    assert "beamswarm.plotting" in EDGES["beamswarm.comparison"]      # inside Comparison.plot
    assert "beamswarm.engine" in EDGES["beamswarm.sweeps.core"]       # inside run_batch
    assert "beamswarm.comparison" in EDGES["beamswarm"]               # a lazy export (_EXPORTS)
    assert "beamswarm.engine.simulation" in EDGES["beamswarm.engine"]


def test_no_import_cycles():
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for t in EDGES[m]:
            if state.get(t) == "open":
                cycle = stack[stack.index(t):] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = "done"

    for m in EDGES:
        if m not in state:
            visit(m)


def test_plotting_draws_only():
    """plotting imports no beamswarm module but the statistics helpers, and opens no file."""
    assert set(EDGES["beamswarm.plotting"]) <= {"beamswarm.stats"}
    tree = ast.parse(MODULES["beamswarm.plotting"].read_text())
    called = {n.func.attr if isinstance(n.func, ast.Attribute) else getattr(n.func, "id", None)
              for n in ast.walk(tree) if isinstance(n, ast.Call)}
    assert not called & {"open", "savefig", "load", "read_csv", "read_text", "glob", "loads"}


def test_cli_only_parses_calls_and_prints():
    """The CLI does no numerics: no numpy, scipy or pandas outside the JSON conversion helper."""
    for name, path in MODULES.items():
        if not name.startswith("beamswarm.cli") or name == "beamswarm.cli._common":
            continue
        tree = ast.parse(path.read_text())
        imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        imported |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                     and not n.level}
        assert not imported & {"numpy", "scipy", "pandas"}, f"{name} imports {imported & {'numpy', 'scipy', 'pandas'}}"


def test_no_module_imports_another_packages_private_module():
    bad = []
    for src, targets in EDGES.items():
        for t in targets:
            private = any(part.startswith("_") for part in t.split(".")[1:])
            if not private:
                continue
            owner = ".".join(t.split(".")[:next(i for i, part in enumerate(t.split(".")) if part.startswith("_"))])
            if not (src == owner or src.startswith(owner + ".")):
                bad.append(f"{src} -> {t}")
    assert not bad, bad


def _bound_names(tree) -> set:
    """The names a package's ``__init__`` binds to objects of its own: its ``__all__``, the names of
    its lazy export table ``_EXPORTS``, ``from ... import name``, definitions and assignments (a
    submodule bound by ``from . import sub`` is the module itself, not a shadow)."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    names.add(t.id)
                    if t.id == "__all__":
                        names |= {e.value for e in node.value.elts}
                    if t.id == "_EXPORTS":
                        names |= {e.value for v in node.value.values for e in v.elts}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names |= {a.asname or a.name for a in node.names}
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
    return names


def shadowed_modules(modules: dict) -> list:
    """Modules whose package binds their name to something else (``beamswarm.compare`` the
    function beside a module ``beamswarm/compare.py``): ``import package.name as m`` would give
    that object, not the module."""
    packages = {n: p for n, p in modules.items() if p.name == "__init__.py"}
    out = []
    for name in modules:
        parent, _, leaf = name.rpartition(".")
        if parent in packages and leaf in _bound_names(ast.parse(packages[parent].read_text())):
            out.append(name)
    return sorted(out)


def test_no_public_module_is_shadowed_by_a_function(tmp_path):
    """Modules and the functions they hold have distinct names (beamswarm.comparison holds compare,
    beamswarm.sweeps holds sweep). The check of the check: a package whose ``__init__`` exports a
    function named like its module, directly or lazily, is found."""
    assert not shadowed_modules(MODULES)
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('from .run import run\n_EXPORTS = {".fit": ("fit",)}\n')
    for leaf in ("run", "fit", "other"):
        (pkg / f"{leaf}.py").write_text(f"def {leaf}():\n    pass\n")
    fake = {"pkg": pkg / "__init__.py", **{f"pkg.{leaf}": pkg / f"{leaf}.py" for leaf in ("run", "fit", "other")}}
    assert shadowed_modules(fake) == ["pkg.fit", "pkg.run"]


#: What makes a class a check: an exact value beside a test statistic or p-value.
_EXACT_FIELDS = {"exact", "expected", "exact_value"}
_TEST_FIELDS = {"z", "statistic", "statistics", "p_value", "p_values", "z_crit", "max_abs_z", "z_score", "tested",
                "passed"}
#: What makes a class a joint test: a critical value or a count of the untested (JointTest has neither).
_JOINT_FIELDS = {"z_crit", "max_abs_z", "untested", "bonferroni"}


def _class_fields(tree):
    """``{class name: set of annotated attribute names}`` of every class of a module."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            out[node.name] = {b.target.id for b in node.body if isinstance(b, ast.AnnAssign)
                              and isinstance(b.target, ast.Name)}
    return out


def test_no_second_class_carries_a_checks_fields():
    """One type for "Monte Carlo beside exact": beamswarm.checks.Check (and one family type,
    beamswarm.checks.JointTest). No other class has both an exact value and a test statistic or
    p-value, or a joint test's critical value (the old compare.Check, link.LinkCheck, link.JointCheck
    and testing.MeanTest would all be found: checked on the pre-change source); the parser sees
    Check itself."""
    found = {}
    for name, path in MODULES.items():
        for cls, fields in _class_fields(ast.parse(path.read_text())).items():
            if (fields & _EXACT_FIELDS and fields & _TEST_FIELDS) or fields & _JOINT_FIELDS:
                found[f"{name}.{cls}"] = sorted(fields & (_EXACT_FIELDS | _TEST_FIELDS | _JOINT_FIELDS))
    assert "beamswarm.checks.Check" in found                      # a check of the check
    assert set(found) == {"beamswarm.checks.Check"}, found


def test_one_z_and_p_function():
    """stats.two_sided_test is the only z/p function: no module defines another z_score or p-value helper."""
    names = {"z_score", "two_sided_p", "two_sided_p_value"}
    defined = [f"{m}.{n.name}" for m, path in MODULES.items() for n in ast.walk(ast.parse(path.read_text()))
               if isinstance(n, (ast.FunctionDef, ast.Assign)) and getattr(n, "name", None) in names]
    assigned = [f"{m}.{t.id}" for m, path in MODULES.items() for n in ast.walk(ast.parse(path.read_text()))
                if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name) and t.id in names]
    assert not defined and not assigned, defined + assigned


#: The fields of beamswarm.checks.Check: a class or named tuple with most of them is a second check type.
CHECK_FIELDS = {"quantity", "component", "time", "estimate", "stderr", "exact", "statistic", "p_value", "method",
                "status"}


def _record_types(tree) -> dict:
    """``{name: field names}`` of the classes (annotated attributes: dataclasses, NamedTuples) and of the
    ``namedtuple(...)`` / ``make_dataclass(...)`` calls of a module."""
    out = _class_fields(tree)
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None)) in (
                "namedtuple", "make_dataclass", "NamedTuple") and len(node.args) >= 2:
            name, spec = node.args[0], node.args[1]
            if isinstance(spec, ast.Constant) and isinstance(spec.value, str):
                names = set(spec.value.replace(",", " ").split())
            elif isinstance(spec, (ast.List, ast.Tuple)):
                names = {e.value if isinstance(e, ast.Constant) else
                         (e.elts[0].value if isinstance(e, ast.Tuple) and isinstance(e.elts[0], ast.Constant) else None)
                         for e in spec.elts}
            else:
                continue
            out[getattr(name, "value", "?")] = names
    return out


def second_check_types(sources: dict) -> list:
    """Record types other than ``beamswarm.checks.Check`` that carry at least half of a check's fields,
    an estimate and an exact value among them."""
    found = []
    for module, text in sources.items():
        for name, fields in _record_types(ast.parse(text)).items():
            if (module, name) == ("beamswarm.checks", "Check"):
                continue
            if {"estimate", "exact"} <= fields and len(fields & CHECK_FIELDS) >= len(CHECK_FIELDS) // 2:
                found.append(f"{module}.{name}")
    return sorted(found)


def test_no_second_record_type_carries_a_checks_field_set():
    """Check's own field set (dataclasses, NamedTuples, namedtuple() and make_dataclass() calls) lives in
    beamswarm.checks.Check only. The check of the check: Check's fields copied into a NamedTuple, a
    namedtuple() call or a dataclass elsewhere are found."""
    sources = {name: path.read_text() for name, path in MODULES.items()}
    assert CHECK_FIELDS <= _class_fields(ast.parse(sources["beamswarm.checks"]))["Check"]
    assert second_check_types(sources) == []
    fields = sorted(CHECK_FIELDS)
    fake = {"pkg.a": "from typing import NamedTuple\nclass LinkCheck(NamedTuple):\n"
                     + "".join(f"    {f}: float\n" for f in fields),
            "pkg.b": f"import collections\nMeanTest = collections.namedtuple('MeanTest', {' '.join(fields)!r})\n",
            "pkg.c": "from dataclasses import dataclass\n@dataclass\nclass Row:\n    estimate: float\n    exact: float\n"
                     "    stderr: float\n    p_value: float\n    status: str\n",
            "pkg.d": "class Fine:\n    estimate: float\n    exact: float\n"}
    assert second_check_types(fake) == ["pkg.a.LinkCheck", "pkg.b.MeanTest", "pkg.c.Row"]


#: Each shared constant's one home, and the patterns that would be a second copy of it.
RULE_HOMES = {
    "the memory budget 2**22": ("beamswarm.budget", r"PATH_VALUES = 2 \*\* 22\n", r"2\s*\*\*\s*22\b|\b4194304\b"),
    "the save grid steps // 50": ("beamswarm.defaults", r"SAVE_POINTS = 50\n", r"//\s*50\b"),
}


def rule_copies(sources: dict) -> list:
    """``module: rule`` wherever a rule's literal appears outside its home (code, comments and help text:
    a copy in a help string drifts too)."""
    import re

    return sorted(f"{module}: {rule}" for rule, (home, _, pattern) in RULE_HOMES.items()
                  for module, text in sources.items() if module != home and re.search(pattern, text))


def test_each_rule_is_written_once():
    """No literal ``2**22`` or ``steps // 50`` outside beamswarm.budget and beamswarm.defaults (the others
    read budget.PATH_VALUES and defaults.default_save_every). The check of the check: a copy is found."""
    sources = {name: path.read_text() for name, path in MODULES.items()}
    import re

    for home, definition, _ in RULE_HOMES.values():
        assert re.search(definition, sources[home]), home
    assert rule_copies(sources) == []
    fake = {"pkg.a": "LIMIT = 2 ** 22\n", "pkg.b": "every = max(1, n_steps // 50)\n", "pkg.c": "x = steps // 500\n"}
    assert rule_copies(fake) == ["pkg.a: the memory budget 2**22", "pkg.b: the save grid steps // 50"]


#: Public functions whose ``seed`` is not the Monte Carlo randomness the others take as ``rng=``.
SEED_PARAMETERS = {
    "beamswarm.sweeps.core.point_seed": "a pure function of an integer base seed and (N, b)",
    "beamswarm.network.network.read_edge_list": "the graph's own seed, as NetworkSpec.seed",
    "beamswarm.engine.bench.rng_only": "benchmark internals (engine/bench.py: the engine work's file)",
    "beamswarm.engine.bench.run_bench": "benchmark (engine/bench.py: the engine work's file; to be renamed)",
}


def seed_parameters(sources: dict) -> list:
    """Public functions and methods (no leading underscore, in a module without one) that take ``seed``."""
    found = []
    for module, text in sources.items():
        if any(part.startswith("_") for part in module.split(".")[1:]):
            continue
        tree = ast.parse(text)
        scopes = [(None, tree)] + [(n.name, n) for n in tree.body if isinstance(n, ast.ClassDef)]
        for owner, scope in scopes:
            for n in scope.body:
                if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and not n.name.startswith("_"):
                    args = n.args.args + n.args.kwonlyargs + n.args.posonlyargs
                    if any(a.arg == "seed" for a in args):
                        found.append(".".join(filter(None, (module, owner, n.name))))
    return sorted(found)


def test_no_public_function_takes_seed_where_the_others_take_rng():
    """Randomness is ``rng=`` (beamswarm.seeding); a public ``seed`` parameter is listed with its reason.
    The check of the check: a sweep function taking ``seed=`` is found."""
    sources = {name: path.read_text() for name, path in MODULES.items()}
    assert set(seed_parameters(sources)) == set(SEED_PARAMETERS)
    fake = {"pkg.run": "def sweep(model, policy=None, *, n_agents, seed=0):\n    pass\n"
                       "def _private(seed):\n    pass\n"
                       "class Plan:\n    @classmethod\n    def make(cls, *, seed):\n        pass\n",
            "pkg._hidden": "def sweep(seed):\n    pass\n"}
    assert seed_parameters(fake) == ["pkg.run.Plan.make", "pkg.run.sweep"]
