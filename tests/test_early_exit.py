"""The engine's early exits label runs correctly and do not move the metrics."""
from __future__ import annotations

import pytest

from stickslip.linear import max_real_eigenvalue
from stickslip.models import RPM
from stickslip.parameters import Parameters
from stickslip.simulation import SimSettings, simulate_batch

FULL = SimSettings(early_exit=False)


@pytest.mark.parametrize("rpm, wob", [(100.0, 245.0), (140.0, 300.0), (160.0, 200.0)])
def test_a_decaying_oscillation_is_not_called_periodic(rpm, wob):
    # linearly stable points started near the equilibrium: the oscillation dies away
    assert max_real_eigenvalue(Parameters(), None, rpm * RPM, wob) < 0
    b = simulate_batch(rpm, wob, init="steady")
    assert b.metrics["status"][0] in ("settled", "ok")
    f = simulate_batch(rpm, wob, init="steady", settings=FULL)
    assert abs(b.metrics["sss"][0] - f.metrics["sss"][0]) < 1e-4


@pytest.mark.parametrize("rpm, wob", [(40.0, 300.0), (60.0, 245.0), (100.0, 245.0)])
def test_a_limit_cycle_is_periodic_and_skipping_it_is_exact(rpm, wob):
    b = simulate_batch(rpm, wob)
    f = simulate_batch(rpm, wob, settings=FULL)
    assert b.metrics["status"][0] == "periodic"
    assert b.steps[0] < 0.6 * f.steps[0]           # whole periods were skipped
    for key, tol in (("sss", 1e-4), ("period_s", 1e-5), ("stick_fraction", 5e-3)):
        assert b.metrics[key][0] == pytest.approx(f.metrics[key][0], abs=tol), key
    assert b.simulated_time[0] == pytest.approx(200.0)  # the run still ends at the horizon


def test_settled_bound_covers_the_rest_of_the_run():
    # far inside the stable region the run settles long before the window; its SSS is a
    # bound on what the full run shows there
    b = simulate_batch(160.0, 100.0)
    f = simulate_batch(160.0, 100.0, settings=FULL)
    assert b.metrics["status"][0] == "settled"
    assert b.simulated_time[0] < 150.0
    assert f.metrics["sss"][0] <= b.metrics["sss"][0] + 1e-12
    assert b.metrics["sss"][0] <= 1e-6
