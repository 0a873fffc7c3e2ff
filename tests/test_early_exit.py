"""The engine's early exits label runs correctly and do not move the metrics."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stickslip.models.linear import max_real_eigenvalue
from stickslip.models.systems import RPM
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate_batch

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


# --- recording never changes the metrics ------------------------------------------------------
RECORD_CASES = [(60.0, 245.0, None), (160.0, 100.0, None), (140.0, 245.0, None),
                (80.0, 200.0, "s3"), (100.0, 245.0, "stall")]


def _law(which):
    from stickslip.control.controllers import get_strategy
    if which == "s3":
        return get_strategy("s3").law({"kP": 1e4, "kD": 100.0, "kW": 50.0})
    if which == "stall":
        return get_strategy("s1").law({"kP": 0.0, "kD": 100.0})
    return None


@pytest.mark.parametrize("rpm, wob, which", RECORD_CASES)
def test_recording_gives_bit_identical_metrics(rpm, wob, which):
    from stickslip.core.simulation import simulate
    law = _law(which)
    plain = simulate_batch(rpm, wob, control=law)[0]
    rec = simulate(rpm, wob, control=law)                 # records by default
    assert rec.series is not None
    for k, x in plain.metrics.items():
        y = rec.metrics[k]
        assert x == y if isinstance(x, str) else np.array_equal(x, y, equal_nan=True), k
    assert (plain.steps, plain.simulated_time) == (rec.steps, rec.simulated_time)


def test_cli_json_is_the_same_with_and_without_csv(tmp_path, capsys):
    from stickslip import cli
    argv = ["simulate", "--rpm", "60", "--json"]
    assert cli.main(argv) == 0
    a = json.loads(capsys.readouterr().out)
    assert cli.main(argv + ["--csv", str(tmp_path / "s.csv")]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a == b and a["status"] == "periodic"
    assert (tmp_path / "s.csv").stat().st_size > 0


# --- the early exits' bound, over a range of configurations ----------------------------------
#: the largest SSS change from the early exits against full-length runs, stated in the
#: README; measured worst case over these configurations: 3.4e-5 (damping ratio 0.02). The
#: change comes from the step grid: after skipping whole periods the step points sample the
#: cycle's peaks at another phase (a tighter cycle_tol does not reduce it)
EARLY_EXIT_SSS_BOUND = 1e-4

_GRID_RPM = [40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 160.0]
_GRID_WOB = [100.0, 200.0, 300.0]


def _config(name):
    from stickslip.control.controllers import get_strategy
    from stickslip.models.parameters import DrillString
    modal = {"xi0.02": {"damping_ratio": 0.02}, "xi0.05": {"damping_ratio": 0.05},
             "xi0.1": {"damping_ratio": 0.1}, "xi0.5": {"damping_ratio": 0.5},
             "wn0.5": {"natural_frequency": 0.5}, "wn1.5": {"natural_frequency": 1.5},
             "Ib150": {"inertia_bit": 150.0}, "Ib800": {"inertia_bit": 800.0}}
    if name in modal:
        return Parameters(string=DrillString.from_modal(**modal[name])), None
    gains = {"s1": {"kP": 1e4, "kD": 100.0}, "s2": {"kP": 3e4, "kD": 300.0, "kW": 300.0}}
    return Parameters(), get_strategy(name).law(gains[name])


@pytest.mark.parametrize("name", ["xi0.02", "xi0.05", "xi0.1", "xi0.5", "wn0.5", "wn1.5",
                                  "Ib150", "Ib800", "s1", "s2"])
@pytest.mark.parametrize("init", ["rest", "steady"])
def test_early_exits_move_sss_within_the_stated_bound(name, init):

    params, law = _config(name)
    R, W = (a.ravel() for a in np.meshgrid(_GRID_RPM, _GRID_WOB))
    b = simulate_batch(R, W, params=params, control=law, init=init)
    f = simulate_batch(R, W, params=params, control=law, init=init, settings=FULL)
    assert set(b.metrics["status"]) & {"periodic", "settled"}   # the exits did happen
    assert np.max(np.abs(b.metrics["sss"] - f.metrics["sss"])) <= EARLY_EXIT_SSS_BOUND
