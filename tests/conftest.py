"""Fixtures shared by several test files."""
import pytest

from stickslip.engine import run as R


@pytest.fixture
def case_counter(monkeypatch):
    """The sizes of the batches the engine is asked to run (a resumed map that recomputes
    nothing leaves it empty)."""
    counted = []
    real = R.run

    def spy(prep, tol, idx=None, **kw):
        counted.append(prep.cases if idx is None else len(idx))
        return real(prep, tol, idx, **kw)

    monkeypatch.setattr(R, "run", spy)
    return counted


def pytest_collection_modifyitems(config, items):
    """A browser or a cluster test is slow too: ``-m "not slow"`` leaves them out."""
    for item in items:
        if item.get_closest_marker("browser") or item.get_closest_marker("cluster"):
            item.add_marker(pytest.mark.slow)
