"""`stickslip selfcheck`: every check passes on the study's parameters, the output is
structured, failures give exit status 1 and bad input exit status 2."""
import json
import math
import subprocess
import sys

import pytest

from stickslip import cli
from stickslip.core import selfcheck
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate


@pytest.mark.slow
def test_cli_selfcheck_json_all_pass():
    p = subprocess.run([sys.executable, "-m", "stickslip.cli", "selfcheck", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    data = json.loads(p.stdout)
    assert data["passed"] is True
    names = [c["name"] for c in data["checks"]]
    assert names == list(selfcheck.CHECK_NAMES)
    for c in data["checks"]:
        assert set(c) == {"name", "value", "threshold", "passed", "status", "reason",
                          "description"}
        assert c["passed"] is True and math.isfinite(c["value"])
        assert c["status"] == "passed" and c["reason"] is None
    by = {c["name"]: c for c in data["checks"]}
    assert 3.5 <= by["rk4_order"]["value"] <= 4.5
    assert by["rk4_order"]["threshold"] == [3.5, 4.5]
    assert by["scipy_imposed"]["value"] < 1e-3 and by["scipy_s2"]["value"] < 1e-3
    assert by["energy_balance"]["value"] < 1e-5


def test_failing_check_exits_1_and_says_fail(monkeypatch, capsys):
    bad = selfcheck.CheckResult("energy_balance", 0.5, 1e-5, False, "forced failure")
    monkeypatch.setattr(selfcheck, "run_all", lambda params=None: [bad])
    assert cli.main(["selfcheck"]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert cli.main(["selfcheck", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["passed"] is False


def test_a_check_that_raises_is_a_failed_check(monkeypatch):
    def boom(params):
        raise RuntimeError("solver exploded")
    monkeypatch.setattr(selfcheck, "CHECKS", (boom,))
    monkeypatch.setattr(selfcheck, "CHECK_NAMES", ("boom",))
    [r] = selfcheck.run_all()
    assert r.name == "boom" and not r.passed and "solver exploded" in r.description


def test_bad_config_exits_2(tmp_path, capsys):
    assert cli.main(["selfcheck", "--config", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "not found" in err and "Traceback" not in err


def test_energy_residual_has_teeth():
    """Evaluated with the wrong damping, the balance is off by far more than its threshold."""
    params = Parameters()
    run = simulate(60.0, 245.0, settings=SimSettings(duration=30.0))
    from stickslip.core.metrics import energy_residual, energy_terms
    terms = energy_terms(run, params)
    res, w_in = energy_residual(terms), terms["w_in"]
    assert abs(res) / w_in < 1e-5
    wrong = params.with_string(damping=1.1 * params.string.damping)
    res_wrong = energy_residual(energy_terms(run, wrong))
    assert abs(res_wrong) / w_in > 1e-2


def test_scipy_solution_reproduces_the_steady_rotation():
    """The self-check's own scipy model: from rest under a stiff S1 loop at a stable point it
    ends turning at w_ref with the pipe twisted by -T_bit(w_ref) / k (docs/model.md §6)."""
    from stickslip.control.controllers import ControlLaw
    from stickslip.models.systems import RPM
    params = Parameters()
    sol = selfcheck.scipy_solution(params, 100.0, 200.0,
                                   ControlLaw(kP1=1e4, kD1=100.0, kW=100.0, wob_source="bit"),
                                   duration=200.0, rtol=1e-9)
    th0, thb, th0d, thbd = sol(200.0)
    w = 100.0 * RPM
    assert thbd == pytest.approx(w, rel=1e-6) and th0d == pytest.approx(w, rel=1e-6)
    k = params.string.stiffness
    assert th0 - thb == pytest.approx(-params.bit_rock.torque(w, 200.0) / k, rel=1e-6)


# --- issue 15, item 11: a stiff case is bounded, and what cannot be evaluated says so ----------
@pytest.mark.slow
def test_tiny_top_drive_inertia_runs_every_check(tmp_path, capsys):
    """inertia_top = 0.001 used to hang in DOP853 for more than 10 minutes (scipy_s2: a stable
    step ~2e-5 s over 200 s) and step_bound stopped the command on the MAX_STEPS guard. Now the
    reference is LSODA and agrees with the engine to ~1.4e-9; every check passes."""
    cfg = tmp_path / "stiff.toml"
    cfg.write_text("[string]\ninertia_top = 0.001\n")
    assert cli.main(["selfcheck", "--config", str(cfg), "--json"]) == 0
    by = {c["name"]: c for c in json.loads(capsys.readouterr().out)["checks"]}
    assert list(by) == list(selfcheck.CHECK_NAMES)
    assert all(c["status"] == "passed" for c in by.values())
    assert "scipy LSODA" in by["scipy_s2"]["description"]
    assert by["scipy_s2"]["value"] < 1e-8
    assert "scipy DOP853" in by["scipy_imposed"]["description"]  # not stiff: unchanged


def test_default_reference_is_dop853():
    params = Parameters()
    from stickslip.control.controllers import ControlLaw
    g = ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top")
    # the default s2 case: ~7e4 evaluations at the stability limit, far below a minute
    assert selfcheck.reference_method(params, 60.0, 245.0, g, 200.0, 30e-6) == "DOP853"
    stiff = params.with_string(inertia_top=0.001)
    assert selfcheck.reference_method(stiff, 60.0, 245.0, g, 200.0, 30e-6) == "LSODA"


def test_reference_past_its_time_bound_is_skipped_with_the_reason():
    from stickslip.control.controllers import ControlLaw
    g = ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top")
    r = selfcheck.scipy_agreement("scipy_s2", 60.0, 245.0, g, max_seconds=0.05)
    assert r.status == "skipped" and not r.passed and math.isnan(r.value)
    assert r.skipped.startswith("scipy LSODA reference did not reach 200 s within 0.05 s "
                                "of wall time (stopped at t = ")
    d = r.to_dict()
    assert d["status"] == "skipped" and d["reason"] == r.skipped and d["passed"] is False


def test_step_bound_does_not_trip_the_run_time_guard():
    """At inertia_top = 0.001 the upper-gain S1 step (~1.3e-6 s) would need more than
    MAX_STEPS steps over 200 s; step_bound runs nothing, so the guard does not apply."""
    r = selfcheck.step_bound(Parameters().with_string(inertia_top=0.001))
    assert r.status == "passed" and r.value <= 1.01


def test_a_check_the_engine_refuses_is_skipped(monkeypatch, capsys):
    from stickslip.validation import InputError

    def refused(params):
        raise InputError("case rpm=40, wob=300 kN: the stable step needs 1.55e+08 steps")
    monkeypatch.setattr(selfcheck, "CHECKS", (refused,))
    monkeypatch.setattr(selfcheck, "CHECK_NAMES", ("refused",))
    [r] = selfcheck.run_all()
    assert r.status == "skipped" and "the engine refuses the case: case rpm=40" in r.skipped
    assert cli.main(["selfcheck"]) == 0   # a skipped check verified nothing, failed nothing
    out = capsys.readouterr().out
    assert out.startswith("SKIP  refused") and "skipped: the engine refuses the case" in out


def test_run_all_rejects_what_is_not_parameters():
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="^params must be a Parameters object"):
        selfcheck.run_all({"inertia_top": 1.0})


def test_selfcheck_runs_on_a_string_from_geometry(tmp_path, capsys):
    """A 5-element 2 km string: the checks that apply to a chain pass (RK4 order from a
    quarter of the stable step, energy balance, the chain Jacobian against finite
    differences of the engine, the step bound at sampled states); the lumped scipy
    references are skipped with the reason."""
    cfg = tmp_path / "geo.toml"
    cfg.write_text('[string]\ntop_drive_inertia = 2900.0\nmax_element_length = 400.0\n'
                   '[string.damping]\nmodal_ratio = 0.05\n[[string.section]]\nlength = 2000.0\n'
                   'od = 0.127\nid = 0.10861\n')
    results = {r.name: r for r in selfcheck.run_all(Parameters.from_toml(cfg))}
    assert [n for n, r in results.items() if r.status == "skipped"] == ["scipy_imposed", "scipy_s2"]
    assert all(r.passed for n, r in results.items() if not n.startswith("scipy"))
    assert 3.9 < results["rk4_order"].value < 4.3
    # the skips fail nothing: it once exited 1 with every check passed or skipped
    assert cli.main(["selfcheck", "--config", str(cfg), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["passed"] and [c["status"] for c in d["checks"]].count("skipped") == 2


@pytest.mark.parametrize("example", ["lab_rig", "land_well_5km", "short_well_2km"])
def test_the_rk4_order_of_every_shipped_geometry_example_is_four(example):
    """It read -0.997 on the lab rig (after 353 s), 3.37 on the 5 km well: a 20 s horizon
    at a quarter of the stable step, and differences at rounding. Measured now: 4.18, 4.21,
    4.03, from a few hundred steps each."""
    from pathlib import Path
    cfg = Path(__file__).resolve().parents[1] / "examples" / f"{example}.toml"
    r = selfcheck.rk4_order(Parameters.from_toml(cfg))
    assert r.status == "passed" and 3.9 < r.value < 4.3, r
