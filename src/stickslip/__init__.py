"""stickslip: torsional stick-slip of drill-strings."""
__version__ = "0.1.0"
