"""The package's layout: subpackages by part, computation free of plotting, and the flat
layout's module names still importing as the very same modules."""
from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys

import pytest

import stickslip

COMPUTATION = ("parts", "engine", "models", "control", "core", "sweeps", "analysis", "study")


def _modules(sub):
    pkg = importlib.import_module(f"stickslip.{sub}")
    return [f"stickslip.{sub}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)]


@pytest.mark.slow
def test_no_computation_module_imports_plotting():
    # a fresh interpreter: every module of the computing subpackages, and the CLI, imported;
    # matplotlib (and stickslip.plotting) may only come in when a figure is drawn
    names = [m for sub in COMPUTATION for m in _modules(sub)] + ["stickslip.cli"]
    code = ("import importlib, json, sys\n"
            f"for m in {names!r}: importlib.import_module(m)\n"
            "print(json.dumps(sorted(k for k in sys.modules if k.split('.')[0] == 'matplotlib'"
            " or k.startswith('stickslip.plotting'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert len(names) > 30
    assert json.loads(out.stdout) == []


@pytest.mark.parametrize("old", sorted(stickslip.MOVED))
def test_a_flat_name_is_the_moved_module_itself(old):
    moved = importlib.import_module(f"stickslip.{stickslip.MOVED[old]}")
    alias = importlib.import_module(f"stickslip.{old}")
    assert alias is moved
    assert alias.__spec__.name == moved.__name__ == f"stickslip.{stickslip.MOVED[old]}"


def test_flat_names_in_from_imports_and_monkeypatching(monkeypatch):
    from stickslip.metrics import summarize
    from stickslip.core import metrics
    from stickslip.simulation import simulate
    assert summarize is metrics.summarize
    assert simulate is importlib.import_module("stickslip.core.simulation").simulate
    monkeypatch.setattr("stickslip.maps.METHODS", ("linear",))
    assert importlib.import_module("stickslip.sweeps.maps").METHODS == ("linear",)


def test_the_two_old_modules_that_became_packages_forward():
    from stickslip.models import TwoDOF, systems
    from stickslip.plotting import figures, plot_map
    assert TwoDOF is systems.TwoDOF and plot_map is figures.plot_map
    with pytest.raises(AttributeError, match="has no attribute 'nothing'"):
        stickslip.models.nothing  # noqa: B018


def test_unknown_old_names_are_not_found():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("stickslip.no_such_module")


def test_no_engine_or_part_function_is_over_80_lines():
    """The kernel reads as small functions: none in stickslip.engine or stickslip.parts is
    longer than 80 lines (docstring included)."""
    import ast
    from pathlib import Path
    root = Path(stickslip.__file__).parent
    long = []
    for sub in ("engine", "parts"):
        for path in sorted((root / sub).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.FunctionDef) and node.end_lineno - node.lineno >= 80:
                    long.append(f"{path.relative_to(root)}:{node.lineno} {node.name}")
    assert long == []


def test_a_part_lives_in_one_module_found_by_its_role():
    """Each role's parts are the classes of its package's modules, one module each (a new
    bit law or controller is one new file): the registry finds them by module."""
    from stickslip.parts.bitlaws import laws
    from stickslip.parts.controllers import controllers, field_controllers
    from stickslip.parts.estimators import estimators
    from stickslip.parts.strings import strings
    for table in (laws(), controllers(), estimators(), strings()):
        modules = [cls.__module__ for cls in table.values()]
        assert len(set(modules)) == len(modules), table
    assert set(laws()) == {"tanh_rational", "none", "viscous", "exponential"}
    assert set(field_controllers()) == {"pi", "softtorque", "ztorque"}
    assert {"imposed", "pd"} <= set(controllers())
