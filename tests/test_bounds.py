"""Issue 17: the study's unstated choices as inputs -- tuning bounds and the two readings
of the weight-on-bit limit (saturate | constrain), and the sensitivity stage of reproduce."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from stickslip.core.metrics import STATUSES
from stickslip.control.controllers import check_bounds, get_strategy
from stickslip.sweeps.maps import run_map
from stickslip.models.parameters import ConfigError, tuning_from_dict
from stickslip.core.simulation import SimSettings, simulate
from stickslip.sweeps.tuning import tune
from stickslip.validation import InputError

SHORT = SimSettings(duration=60.0)


# --- bounds reach the optimiser ----------------------------------------------------------------
def test_tight_bounds_hold_and_change_the_result():
    """At 100 RPM, 245 kN the study-bounds S2 optimum uses kW = 1e3 (its upper bound); a
    bound of 20 must keep every tuned gain inside it and change the optimum."""
    free = tune("s2", 100, 245, settings=SHORT, starts=2)
    b = {"kP": (1e3, 5e4), "kD": (10.0, 500.0), "kW": (0.0, 20.0)}
    tight = tune("s2", 100, 245, settings=SHORT, starts=2, bounds=b)
    assert free.gains["kW"] > 20.0
    for g, (lo, hi) in b.items():
        assert lo <= tight.gains[g] <= hi
    assert tight.gains != free.gains and tight.cost >= free.cost
    assert tight.bounds == {g: list(x) for g, x in b.items()}
    # a bound pinned at one value fixes the gain exactly
    pinned = tune("s2", 100, 245, settings=SHORT, starts=2, bounds={"kW": (7.5, 7.5)})
    assert pinned.gains["kW"] == 7.5


def test_a_map_records_its_bounds_and_mode():
    m = run_map("s2", [100.0], [245.0], settings=SHORT, tune_options={"starts": 2},
                bounds={"kW": (0.0, 20.0)}, wob_limit_mode="constrain", checkpoint=False,
                progress=False)
    assert json.loads(m.dataset.attrs["bounds"]) == {"kP": [0.0, 1e5], "kD": [0.0, 1e3],
                                                     "kW": [0.0, 20.0]}
    assert m.dataset.attrs["wob_limit_mode"] == "constrain"
    assert m.gains["kW"].max() <= 20.0


@pytest.mark.parametrize("bounds,msg", [
    ({"kX": (0, 1)}, r"unknown gain 'kX' for s2"),
    ({"kP1": (0, 1)}, r"unknown gain 'kP1' for s2"),
    ({"kW": (5, 1)}, r"kW low \(5\) must be <= high \(1\)"),
    ({"kW": (-1, 1)}, r"kW low must be in \[0, 100000\]"),
    ({"kW": (0, float("inf"))}, r"kW high must be"),
    ({"kP": (0, 2e7)}, r"kP high must be in \[0, 1e\+07\]"),
    ({"kD": 5}, r"kD must be a pair"),
])
def test_bad_bounds_are_refused(bounds, msg):
    with pytest.raises(InputError, match=msg):
        check_bounds(get_strategy("s2"), bounds)


def test_bounds_on_an_untuned_map_are_refused():
    with pytest.raises(InputError, match="bounds apply to tuned maps only"):
        run_map("s2", [100.0], [245.0], gains={"kP": 1e4, "kD": 100, "kW": 1},
                bounds={"kW": (0, 1)}, checkpoint=False, progress=False)


def test_config_tuning_table():
    t = tuning_from_dict({"tuning": {"bounds": {"kW": [0, 200]}, "wob_limit": "constrain"}})
    assert t == {"bounds": {"kW": (0.0, 200.0)}, "wob_limit": "constrain"}
    for bad, msg in [({"tuning": {"bound": {}}}, "unknown key 'bound' in \\[tuning\\]"),
                     ({"tuning": {"bounds": {"kQ": [0, 1]}}}, "unknown key 'kQ'"),
                     ({"tuning": {"bounds": {"kW": [2, 1]}}}, "must be <= high"),
                     ({"tuning": {"wob_limit": "clip"}}, "wob_limit must be one of")]:
        with pytest.raises(ConfigError, match=msg):
            tuning_from_dict(bad)


@pytest.mark.slow
def test_cli_bounds(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[tuning.bounds]\nkW = [0, 30]\n")
    run = lambda *a: subprocess.run([sys.executable, "-m", "stickslip.cli", "tune", "--strategy",  # noqa: E731
                                     "s2", "--rpm", "100", "--wob", "245", "--duration", "60",
                                     "--starts", "2", "--json", *a],
                                    capture_output=True, text=True, timeout=300)
    p = run("--config", str(cfg), "--bounds", "kD=0:200")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["bounds"] == {"kP": [0.0, 1e5], "kD": [0.0, 200.0], "kW": [0.0, 30.0]}
    assert d["gains"]["kW"] <= 30.0 and d["gains"]["kD"] <= 200.0
    p = run("--bounds", "kW=0:x")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--bounds: kW needs numbers" in p.stderr


# --- the constraint reading ----------------------------------------------------------------
def test_saturate_clips_and_constrain_does_not():
    """Same gains: the saturated run keeps W within ±20 %; read as a constraint the command
    is not clipped, the (unrecorded) run stops infeasible and reports the excursion, and the
    recorded series shows the same unclipped command at t = 0 (from rest: kW w_ref / W_ref)."""
    g = {"kP": 1e4, "kD": 100.0, "kW": 10.0}
    s2 = get_strategy("s2")
    sat = simulate(100, 245, control=s2.law(g), settings=SHORT)
    assert np.nanmax(np.abs(sat.series["wob"] / 245.0 - 1)) <= 0.2 + 1e-12
    assert sat.wob_excursion == pytest.approx(0.2, rel=1e-12)
    con = simulate(100, 245, control=s2.law(g, wob_limit_mode="constrain"), settings=SHORT)
    start = 10.0 * (100 * np.pi / 30) / 245.0
    assert con.status == "infeasible" and np.isnan(con.sss)
    assert con.wob_excursion == pytest.approx(start, rel=1e-12)
    assert abs(con.series["wob"][0] / 245.0 - 1) == pytest.approx(start, rel=1e-12)


@pytest.mark.parametrize("strategy", ["s2", "s3"])
def test_constraint_reading_never_accepts_a_run_leaving_the_band(strategy):
    """Tuned under the constraint reading, the best run's recorded weight-on-bit stays in
    ±20 % (the recorded run has its own step, hence the small slack, measured < 1e-3);
    the same tuning under the saturating reading picks gains whose command leaves it."""
    for rpm, wob in [(60.0, 245.0), (140.0, 150.0)]:
        r = tune(strategy, rpm, wob, settings=SHORT, starts=2, wob_limit_mode="constrain")
        assert r.status != "infeasible" and r.wob_excursion <= 0.2
        law = get_strategy(strategy).law(r.gains, wob_limit_mode="constrain")
        run = simulate(rpm, wob, control=law, settings=SHORT, sample_interval=0.005)
        exc = np.abs(run.series["wob"] / wob - 1)
        assert np.all(np.isfinite(exc)) and exc.max() <= 0.2 * (1 + 1e-3)
        sat = tune(strategy, rpm, wob, settings=SHORT, starts=2)
        cmd = get_strategy(strategy).law(sat.gains, wob_limit_mode="constrain")
        assert simulate(rpm, wob, control=cmd, settings=SHORT, record=False).status == "infeasible"


def test_infeasible_is_never_stable():
    from stickslip.core.metrics import is_stable
    assert not is_stable([0.0], ["infeasible"], 0.1)[0]
    assert "infeasible" in STATUSES
