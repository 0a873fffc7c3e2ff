"""The model: the string (lumped or from pipe geometry), the bit-rock laws, the parameter
set read from TOML and its uncertainty, the study's lumped systems and equilibria, the
string's modes and the linearisation (docs/model.md §2-§5, §6.1, §13).

``stickslip.models.X`` for a name of :mod:`.systems` (the module ``stickslip.models`` was
before the package was grouped) still resolves to it."""
import importlib


def __getattr__(name):
    # the flat layout's ``from stickslip.models import TwoDOF`` keeps working (PEP 562);
    # imported lazily so that importing a sibling never imports the systems first
    systems = importlib.import_module(f"{__name__}.systems")
    try:
        return getattr(systems, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
