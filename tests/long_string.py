"""The benchmark's 3,337 m string (benchmarks/bench_scaling.py: 5" pipe over 6½" collars,
modal damping 0.05) cut into N elements, for the tests."""
import sys
from pathlib import Path

from stickslip.models.parameters import Parameters

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_scaling import LENGTH, config  # noqa: E402

__all__ = ["LENGTH", "string"]


def string(elements, tmp_path) -> Parameters:
    """The string in ``elements`` elements (max_element_length = LENGTH / elements)."""
    return Parameters.from_toml(config(elements, tmp_path))
