"""The parts of the closed loop, one module each (see :mod:`.base`), grouped by role:
:mod:`.strings`, :mod:`.bitlaws`, :mod:`.wob` (the actuator), :mod:`.controllers`,
:mod:`.estimators`; the engine's steppers are in :mod:`stickslip.engine.steppers`.

Every role package finds its parts by itself (:func:`registry`): a new bit law or
controller is one new module in its package, and nothing else changes.
"""
from __future__ import annotations

import functools
import importlib
import pkgutil


def registry(package: str, base) -> dict:
    """``{name: class}`` of the parts in ``package`` (a role's subpackage): every module
    of it is imported, and each subclass of ``base`` with a ``name`` defined in it counts."""
    return dict(_found(package, base))


@functools.cache  # the modules are imported once; a part is found by its module
def _found(package, base):
    pkg = importlib.import_module(package)
    found = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        mod = importlib.import_module(f"{package}.{info.name}")
        for obj in vars(mod).values():
            if (isinstance(obj, type) and issubclass(obj, base) and obj is not base
                    and obj.__module__ == mod.__name__ and obj.name):
                if obj.name in found and found[obj.name] is not obj:
                    raise ValueError(f"two parts are named {obj.name!r} in {package}")
                found[obj.name] = obj
    return found
