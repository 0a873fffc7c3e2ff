"""stickslip: torsional stick-slip of drill-strings.

The package's parts (each a subpackage): :mod:`.parts` (the pieces of the closed loop,
one module each: strings, bit laws, the actuator, controllers, estimators), :mod:`.engine`
(their composition and the compiled kernel), :mod:`.models` (string, parameters,
linearisation), :mod:`.control` (strategies, field controllers' rules, observer design),
:mod:`.core` (the batch entry points ``simulate_batch``, ``run_batch``), :mod:`.sweeps` (maps,
tuning, ensembles, sensitivity, robust gains, compare), :mod:`.analysis` (measured logs),
:mod:`.plotting`, :mod:`.study` (the reproduction and its report), :mod:`.app` (the
explorer); the CLI (:mod:`.cli`) is a thin layer over them.
"""
import importlib
import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"

#: where each module of the flat layout (before the subpackages) lives now: ``import
#: stickslip.simulation`` still gives ``stickslip.core.simulation`` itself (one module
#: object, so monkeypatching either name patches both). ``stickslip.models`` and
#: ``stickslip.plotting`` are now packages that forward to ``.systems`` and ``.figures``.
MOVED = {
    "bitrock": "models.bitrock", "strings": "models.strings", "modes": "models.modes",
    "parameters": "models.parameters", "linear": "models.linear",
    "uncertainty": "models.uncertainty", "controllers": "control.controllers",
    "field_control": "control.field", "observer": "control.observer",
    "metrics": "core.metrics", "simulation": "core.simulation",
    "results": "core.results", "budget": "core.budget", "cluster": "core.cluster",
    "selfcheck": "core.selfcheck", "maps": "sweeps.maps", "tuning": "sweeps.tuning",
    "robust": "sweeps.robust", "probabilistic": "sweeps.probabilistic",
    "sensitivity": "sweeps.sensitivity", "ensembles": "sweeps.ensembles",
    "checkpoint": "sweeps.checkpoint", "compare": "sweeps.compare",
    "plot_field": "plotting.field", "plot_logs": "plotting.logs",
    "plot_robust": "plotting.robust", "plot_sobol": "plotting.sobol",
    "reproduce": "study.reproduce", "report": "study.report",
    "report_study": "study.narrative",
}


class _FlatLayout(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Resolves ``stickslip.<old>`` to the module's new place (see MOVED)."""

    def find_spec(self, fullname, path=None, target=None):
        pkg, _, name = fullname.rpartition(".")
        if pkg != __name__ or name not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        module = importlib.import_module(f"{__name__}.{MOVED[spec.name.rpartition('.')[2]]}")
        spec.loader_state = module.__spec__
        return module

    def exec_module(self, module):
        # the import system has set __spec__ to the alias's: give the module its own back
        module.__spec__ = module.__spec__.loader_state


sys.meta_path.append(_FlatLayout())


def _forward(package: str, module: str):
    """A package's ``__getattr__`` (PEP 562) that finds a missing name in its submodule
    ``module``, imported only then: ``stickslip.models.TwoDOF`` and
    ``stickslip.plotting.plot_map`` of the flat layout, where these were modules."""
    def __getattr__(name):
        target = importlib.import_module(f"{package}.{module}")
        try:
            return getattr(target, name)
        except AttributeError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
    return __getattr__
