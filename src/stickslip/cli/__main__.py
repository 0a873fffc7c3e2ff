"""``python -m stickslip.cli``: the console script."""
from stickslip.cli import script

script()
