"""Start-up stays light: what ``import beamswarm``, the command-line parser and ``beamswarm solve``
load, checked in a fresh interpreter each (``sys.modules`` afterwards, no timing); and the lazy
public namespace (PEP 562) still offers every name it did."""

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

import beamswarm

ROOT = Path(__file__).resolve().parents[1]

#: Never needed to import the package: the engine's compiler, tables, plots, statistics, the cluster.
HEAVY = ("numba", "pandas", "matplotlib", "scipy.stats", "dask", "distributed")
#: Not needed to build the command line either.
NUMERIC = ("numpy", "scipy") + HEAVY

SUBPACKAGES = ("meanfield", "model", "engine", "exact", "sweeps", "link", "network", "testing")


def loaded_after(code: str, *, watch=NUMERIC) -> list:
    """The modules of ``watch`` in ``sys.modules`` after running ``code`` in a fresh interpreter
    started in the repository root (so that this checkout's package is the one imported)."""
    probe = (f"{code}\nimport sys, json\n"
             f"print(json.dumps([m for m in {tuple(watch)!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_beamswarm_loads_no_numerics():
    assert loaded_after("import beamswarm") == []


def test_building_the_parser_loads_no_numerics():
    assert loaded_after("import beamswarm.cli\nbeamswarm.cli.build_parser()") == []


@pytest.mark.parametrize("command", ["", "solve", "simulate", "sweep", "plot", "study", "bench", "link"])
def test_help_loads_no_numerics(command):
    """``python -m beamswarm [COMMAND] --help``: the help is printed, and nothing numeric loaded."""
    argv = ["beamswarm", *command.split(), "--help"]
    code = ("import contextlib, io, runpy, sys\n"
            f"sys.argv = {argv!r}\n"
            "text = io.StringIO()\n"
            "with contextlib.redirect_stdout(text):\n"
            "    try:\n"
            "        runpy.run_module('beamswarm', run_name='__main__', alter_sys=True)\n"
            "    except SystemExit as exc:\n"
            "        assert exc.code == 0, exc.code\n"
            "assert text.getvalue().startswith('usage: beamswarm'), text.getvalue()\n")
    assert loaded_after(code) == []


def test_solve_loads_neither_numba_nor_pandas_nor_matplotlib():
    code = ("import contextlib, io\n"
            "from beamswarm.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['solve', 'scenarios/paper.toml', '--json']) == 0\n")
    assert loaded_after(code, watch=HEAVY) == []


@pytest.mark.parametrize("module", [f"beamswarm.{name}" for name in SUBPACKAGES if name != "engine"]
                         + ["beamswarm.policy", "beamswarm.comparison", "beamswarm.plotting", "beamswarm.sweeps.study"])
def test_importing_a_module_loads_nothing_heavy(module):
    assert loaded_after(f"import {module}", watch=HEAVY) == []


def test_the_result_types_need_no_compiler():
    assert loaded_after("from beamswarm.engine import SimulationResult, concat_results", watch=HEAVY) == []


def test_every_public_name_resolves_in_a_fresh_interpreter():
    code = ("import beamswarm\n"
            "missing = [n for n in beamswarm.__all__ if getattr(beamswarm, n, None) is None]\n"
            "assert not missing, missing\n"
            "assert set(beamswarm.__all__) <= set(dir(beamswarm))\n"
            "from beamswarm import *\n")
    loaded_after(code)


@pytest.mark.parametrize("package", [None, *SUBPACKAGES])
def test_public_names_resolve_and_are_listed(package):
    mod = beamswarm if package is None else importlib.import_module(f"beamswarm.{package}")
    assert len(set(mod.__all__)) == len(mod.__all__)
    for name in mod.__all__:
        assert getattr(mod, name) is not None, f"{mod.__name__}.{name}"
    assert set(mod.__all__) <= set(dir(mod))


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        beamswarm.not_a_name
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        beamswarm.engine.not_a_name


def test_submodules_are_attributes():
    """``beamswarm.meanfield`` and the other submodules are reachable after ``import beamswarm``."""
    code = ("import beamswarm, types\n"
            "for name in ('meanfield', 'model', 'exact', 'policy', 'stats', 'tables', 'errors', 'defaults'):\n"
            "    assert isinstance(getattr(beamswarm, name), types.ModuleType), name\n")
    loaded_after(code)


@pytest.mark.parametrize("module, package, name", [
    ("beamswarm.comparison", "beamswarm", "compare"),
    ("beamswarm.sweeps.core", "beamswarm", "sweep"),
    ("beamswarm.engine.simulation", "beamswarm.engine", "simulate"),
    ("beamswarm.meanfield.solver", "beamswarm.meanfield", "solve"),
    ("beamswarm.exact.deviation", "beamswarm.exact", "best_response"),
])
def test_a_module_and_its_function_have_distinct_names(module, package, name):
    """``import beamswarm.comparison as m`` gives the module and ``beamswarm.compare`` the
    function, in either import order (a module named like a function would be shadowed by it)."""
    code = (f"import importlib, types\n"
            f"import {module} as m\n"
            f"assert isinstance(m, types.ModuleType), m\n"
            f"from {package} import {name} as value\n"
            f"import {package}\n"
            f"assert callable(value) and value.__name__ == {name!r}, value\n"
            f"assert {package}.{name} is value\n"
            f"assert importlib.import_module({module!r}) is m\n")
    loaded_after(code)


def test_the_parsers_choices_are_the_librarys():
    """The names the parser offers without importing the library (beamswarm.defaults) are the
    library's own."""
    from beamswarm import defaults, policy
    from beamswarm.engine import bench
    from beamswarm.meanfield import METHODS

    assert defaults.SOLVER_METHODS == METHODS
    assert policy.POLICIES is defaults.POLICIES
    assert (defaults.BENCH_AGENTS, defaults.BENCH_STEPS) == (bench.DEFAULT_AGENTS, bench.DEFAULT_STEPS)
    from beamswarm.engine import _normal

    assert defaults.SAMPLERS == tuple(_normal.SAMPLERS) and defaults.SAMPLER in defaults.SAMPLERS
