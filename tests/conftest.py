"""Fixtures shared by several test files."""
import pytest

from stickslip.core import engine as E


@pytest.fixture
def case_counter(monkeypatch):
    """The sizes of the batches the engine is asked to run (a resumed map that recomputes
    nothing leaves it empty)."""
    counted = []
    real = E.run_arrays

    def spy(fp, *a, **kw):
        counted.append(fp.shape[0])
        return real(fp, *a, **kw)

    monkeypatch.setattr(E, "run_arrays", spy)
    return counted
