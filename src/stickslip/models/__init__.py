"""The model: the string (lumped or from pipe geometry), the bit-rock laws, the parameter
set read from TOML and its uncertainty, the study's lumped systems and equilibria, the
string's modes and the linearisation (docs/model.md §2-§5, §6.1, §13).

``stickslip.models.X`` for a name of :mod:`.systems` (the module ``stickslip.models`` was
before the package was grouped) still resolves to it."""
from .. import _forward

__getattr__ = _forward(__name__, "systems")
