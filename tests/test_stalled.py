"""A bit that hardly turns is ``stalled``: never stable, never a tuning optimum."""
from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from stickslip import cli  # noqa: E402
from stickslip.core.metrics import STATUSES  # noqa: E402
from stickslip.control.controllers import get_strategy  # noqa: E402
from stickslip.sweeps.maps import run_map  # noqa: E402
from stickslip.core.metrics import is_stable  # noqa: E402
from stickslip.models.systems import RPM  # noqa: E402
from stickslip.models.parameters import Parameters  # noqa: E402
from stickslip.study.reproduce import map_summary  # noqa: E402
from stickslip.core.simulation import SimSettings, prepare, simulate, simulate_batch  # noqa: E402
from stickslip.sweeps.tuning import PENALTY, CostFunction  # noqa: E402

#: measured: 5e-7 for a full run (the series is a second run on the sample grid); 2.8e-5
#: with early exits, whose window starts on a step grid shifted by the skipped periods
#: (the window's first step point moves by up to one step)
REL_MEAN = 1e-4

#: no proportional gain: the top drive cannot wind the string up and the bit creeps
STALL = {"kP": 0.0, "kD": 100.0}


def stall_law():
    return get_strategy("s1").law(STALL)


def test_a_creeping_bit_is_stalled_not_stable():
    r = simulate(100.0, 245.0, control=stall_law(), record=False)
    assert r.status == "stalled"
    assert r.sss < 1e-12 and r.stick_fraction == 1.0   # what once read as "stable"
    # the creep speed: the mean over the window equals the (constant) bit speed there
    assert r.bit_rpm_mean == pytest.approx(r.bit_rpm_min, rel=1e-8)
    assert r.bit_rpm_mean < SimSettings().stick_threshold * 100.0
    assert not is_stable(r.sss, r.status, SimSettings().stable_tol)


@pytest.mark.parametrize("rpm, early_exit", [(60.0, True), (60.0, False), (140.0, True)])
def test_mean_bit_speed_equals_the_recorded_series_mean(rpm, early_exit):
    # the engine's exact mean (from the deviation angle, across skipped periods) against the
    # trapezoidal mean of a full recorded run sampled finely; a turning bit is not stalled
    s = SimSettings(early_exit=early_exit)
    r = simulate(rpm, 245.0, settings=s, sample_interval=0.002)
    # the engine's window starts at its first step point at or after window_start
    dt = prepare(rpm, 245.0, settings=s).dt[0]
    tw = np.ceil(s.window / dt - 1e-9) * dt
    t, wb = r.t, r.series["bit_speed"]
    m = t > tw
    tt = np.concatenate([[tw], t[m]])
    ww = np.concatenate([[np.interp(tw, t, wb)], wb[m]])
    mean = np.trapezoid(ww, tt) / (tt[-1] - tt[0])
    assert r.status != "stalled"
    assert r.bit_rpm_mean * RPM == pytest.approx(mean, rel=REL_MEAN)


def test_a_stalled_map_cell_is_not_stable_and_json_says_why():
    m = run_map("s1", rpm=[60.0, 100.0], wob=[245.0], gains=STALL)
    assert (m.status == "stalled").all() and (m.sss < m.stable_tol).all()
    assert not m.stable().any() and m.stable_fraction() == 0.0
    d = m.to_json_dict()
    assert d["status"] == [["stalled", "stalled"]]          # same [i][j] layout as sss
    assert np.shape(d["status"]) == np.shape(d["sss"])
    assert map_summary(m)["stalled"] == 2 and map_summary(m)["stable_fraction"] == 0.0


def test_map_json_status_grid_matches_sss_layout():
    m = run_map(rpm=[60.0, 160.0], wob=[100.0, 245.0, 300.0],
                settings=SimSettings(duration=60.0))
    d = m.to_json_dict()
    assert np.shape(d["status"]) == np.shape(d["sss"]) == (3, 2)
    assert d["status"] == m.status.tolist()


def test_cli_map_marks_stalled_cells(capsys):
    argv = ["map", "--strategy", "s1", "--gains", "kP=0,kD=100", "--rpm", "60:100:2",
            "--wob", "200:245:2"]
    assert cli.main(argv + ["--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == [["stalled"] * 2] * 2
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("stalled") >= 4 and "stable fraction (SSS < 0.1, not stalled): 0.000" in out


def test_the_tuner_never_prefers_a_stalled_candidate():
    s = get_strategy("s3")
    cost = CostFunction(s, [100.0], [245.0], params=Parameters(), settings=SimSettings(),
                        init="rest")
    stalled = cost.unit([[0.0, 100.0, 0.0]])
    working = cost.unit([[1e4, 100.0, 50.0]])
    J = cost([0, 0], np.vstack([stalled, working]))
    assert cost.record(0, stalled[0])["status"] == "stalled"
    assert J[0] == PENALTY and J[1] < J[0]
    # its J as computed would have been low (no bit-speed range): below the working one's
    b = simulate_batch(100.0, 245.0, control=s.law({"kP": 0.0, "kD": 100.0, "kW": 0.0}))
    assert b.metrics["rms_top_error"][0] + b.metrics["bit_range"][0] < 2 * 100.0 * RPM
    # with a cutoff below the penalty the decision is the same: not accepted
    Jc = CostFunction(s, [100.0], [245.0], params=Parameters(), settings=SimSettings(),
                      init="rest")([0], stalled, cutoff=[J[1]])
    assert Jc[0] > J[1]


def test_plot_never_draws_a_stalled_cell_in_the_stable_colour():
    # one row of cells (drawn as a mesh); mark a stable cell stalled and draw it
    m = run_map(rpm=[100.0, 140.0, 160.0], wob=[100.0])
    assert m.stable()[0, 2]
    m.dataset["status"].values[0, 2] = "stalled"
    assert not m.stable()[0, 2]
    fig = m.plot()
    ax = fig.axes[0]
    mesh = [c for c in ax.collections if type(c).__name__ == "QuadMesh"][0]
    z = np.ma.masked_invalid(mesh.get_array()).reshape(1, 3)
    assert z.mask[0, 2] and not z.mask[0, :2].any()    # left unfilled, not the stable colour
    assert "stalled" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_engine_status_names_cover_stalled():
    assert "stalled" in STATUSES
