"""Sweeps that cannot fit in memory are refused before they start, with the estimate and the
memory available in the message (issue 15, item 10); a 2-D rpm array is refused, not
flattened (item 13). The available memory is pinned by monkeypatching, so the tests do not
depend on the machine; one test reads the real value."""
import os

import numpy as np
import pytest

from stickslip.core import budget
from stickslip import cli
from stickslip.sweeps.maps import run_map
from stickslip.core.simulation import SimSettings, simulate_batch
from stickslip.sweeps.tuning import tune_grid
from stickslip.validation import InputError

SHORT = SimSettings(duration=5.0)
GRID_10K = dict(rpm=np.linspace(40.0, 160.0, 10_000), wob=np.linspace(100.0, 300.0, 10_000))


@pytest.fixture
def memory(monkeypatch):
    """Pin the available memory to ``memory(bytes)``."""
    def pin(n):
        monkeypatch.setattr(budget, "available_memory", lambda: n)
    return pin


def test_available_memory_is_read_from_the_machine():
    avail = budget.available_memory()
    total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert isinstance(avail, int) and 0 < avail <= total


def test_10k_by_10k_map_is_refused_with_the_estimate(memory):
    memory(8 * 10 ** 9)
    with pytest.raises(InputError) as e:
        run_map(settings=SHORT, progress=False, **GRID_10K)
    msg = str(e.value)
    # 1e8 points x 1000 B; half of the 8 GB may be used
    assert msg.startswith("rpm x wob: a nonlinear map of 10000 wob x 10000 rpm (1e+08 points) "
                          "needs about 100 GB of memory (~1 kB a point) and roughly ")
    assert "of computing on" in msg
    assert "8 GB is available and a sweep may use 50% of it (4 GB): use at most ~4e+06 points" \
        in msg
    with pytest.raises(InputError, match=r"^rpm x wob: a linear map .* needs about 60 GB"):
        run_map(method="linear", **GRID_10K)


def test_the_limit_is_the_share_of_the_available_memory(memory):
    """16 points of 1000 B fit in half of 32 kB; 20 do not."""
    memory(2 * 16 * budget.BYTES_PER_POINT["map"])
    m = run_map(rpm=[60.0, 80.0, 100.0, 120.0], wob=[150.0, 200.0, 250.0, 300.0],
                settings=SHORT, progress=False)
    assert m.shape == (4, 4)
    with pytest.raises(InputError, match=r"needs about 20 kB .* 32 kB is available .* "
                                         r"use at most ~16 points"):
        run_map(rpm=[60.0, 80.0, 100.0, 120.0, 140.0], wob=[150.0, 200.0, 250.0, 300.0],
                settings=SHORT, progress=False)


def test_simulate_batch_counts_broadcast_points_before_preparing(memory):
    memory(8 * 10 ** 9)
    # (10^4, 1) x (10^4,) broadcasts to 1e8 runs without allocating them here
    with pytest.raises(InputError, match=r"^rpm, wob: a batch \(1e\+08 points\) needs about "
                                         r"60 GB .* at least .* of computing"):
        simulate_batch(np.full((10_000, 1), 100.0), np.full(10_000, 200.0), settings=SHORT)


def test_simulate_batch_refuses_a_recording_that_cannot_fit(memory):
    memory(10 ** 6)  # 0.5 MB usable: 600 B a run unrecorded fits
    simulate_batch([100.0], [200.0], settings=SHORT, record=False)
    # 10 runs of 5001 samples (5 s at 1 ms) of every channel, 8 B each, do not
    with pytest.raises(InputError, match=r"^rpm, wob: a recorded batch \(10 points\)"):
        simulate_batch(np.full(10, 100.0), 200.0, settings=SHORT, record=True,
                       sample_interval=1e-3)


def test_tune_grid_refuses_what_its_cache_cannot_hold(memory):
    memory(10 ** 6)  # 0.5 MB usable; a point may cache up to max_evals = 2000 runs of 1.3 kB
    with pytest.raises(InputError, match=r"^rpm, wob: tuning s1 \(1 points\) needs about "
                                         r"2.6 MB .* and up to 2e\+03 simulations"):
        tune_grid("s1", [100.0], [200.0], settings=SHORT)


def test_cli_map_too_large_exits_2_with_one_line(memory, capsys):
    memory(8 * 10 ** 9)
    code = cli.main(["map", "--rpm", "40:160:10000", "--wob", "100:300:10000", "--json"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "needs about 100 GB" in err and "Traceback" not in err


@pytest.mark.parametrize("rpm", [[[40.0, 60.0], [80.0, 100.0]], np.ones((1, 3)) * 60.0])
def test_run_map_refuses_a_2d_rpm_array(rpm):
    with pytest.raises(InputError, match=r"^rpm must be a 1-D list of values \(RPM\), got an "
                                         r"array of shape"):
        run_map(rpm=rpm, wob=[200.0], method="linear")
