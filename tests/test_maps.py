"""Stability maps (issue 3): the nonlinear map against point-by-point simulations, the early
exit against full-length runs, the linear map against the closed-form eigenvalues of the
1-DOF model, the Jacobian against the closed forms (tests/closed_forms.py) and finite
differences of the engine's right-hand side with the real bit law, independence of workers
and chunking, the NetCDF round trip, plots, tuned-map integration and the CLI through a
subprocess."""
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import xarray as xr

from closed_forms import imposed_equilibrium, lumped_jacobian, two_dof_equilibrium
from stickslip.engine.linearize import loop_rates
from stickslip.sweeps import maps
from stickslip.control.controllers import ControlLaw, get_strategy
from stickslip.models.linear import jacobian_rows, max_real_eigenvalue
from stickslip.sweeps.maps import DEFAULT_RPM, DEFAULT_WOB, MapResult, run_map
from stickslip.models.systems import RPM, ImposedSpeed, TwoDOF
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate
from stickslip.validation import InputError
from test_early_exit import EARLY_EXIT_SSS_BOUND

RPM3 = [60.0, 100.0, 140.0]          # a small grid: 3 rpm x 4 wob
WOB4 = [120.0, 180.0, 240.0, 300.0]
SHORT = SimSettings(duration=60.0)   # equality properties do not need the full horizon


def test_default_grid_is_the_spec_grid():
    np.testing.assert_array_equal(DEFAULT_RPM, np.linspace(40, 160, 10))
    np.testing.assert_array_equal(DEFAULT_WOB, np.linspace(100, 300, 10))
    m = run_map(method="linear")
    assert m.shape == (10, 10)
    assert m.rpm[0] == 40 and m.rpm[-1] == 160 and m.wob[0] == 100 and m.wob[-1] == 300
    assert m.dataset["rpm"].attrs["units"] == "RPM" and m.dataset["wob"].attrs["units"] == "kN"
    assert m.dataset.max_real_eig.dims == ("wob", "rpm")


# --- nonlinear map == point-by-point simulate ------------------------------------------------
@pytest.mark.parametrize("init", ["rest", "steady"])
def test_map_equals_point_by_point_simulate(init):
    m = run_map(rpm=RPM3, wob=WOB4, init=init, settings=SHORT)
    assert m.dataset.sss.dims == ("wob", "rpm")
    for i, w in enumerate(WOB4):
        for j, r in enumerate(RPM3):
            p = simulate(r, w, init=init, settings=SHORT, record=False)
            # the same engine on the same rows: exactly equal, not merely close
            assert m.sss[i, j] == p.sss
            assert m.status[i, j] == p.status
            np.testing.assert_array_equal(m["stick_fraction"][i, j], p.stick_fraction)
            np.testing.assert_array_equal(m["period_s"][i, j], p.period_s)
    # the short grid still spans both regimes, so the comparison covers both
    assert np.any(m.sss < 0.1) and np.any(m.sss > 0.5)


def test_fixed_gain_controlled_map_equals_simulate():
    gains = {"kP": 2e3, "kD": 300.0, "kW": 20.0}
    law = get_strategy("s2").law(gains)
    m = run_map("s2", rpm=[60.0, 120.0], wob=[150.0, 250.0], gains=gains, settings=SHORT)
    assert not m.tuned and json.loads(m.dataset.attrs["gains"]) == gains
    for i, w in enumerate([150.0, 250.0]):
        for j, r in enumerate([60.0, 120.0]):
            p = simulate(r, w, control=law, settings=SHORT, record=False)
            assert m.sss[i, j] == p.sss and m.status[i, j] == p.status


@pytest.mark.parametrize("init", ["rest", "steady"])
def test_early_exit_moves_sss_within_the_stated_bound_over_the_spec_map(init):
    """The study's defaults (200 s horizon, second half as window) over the study's 10 x 10 grid,
    against the bound stated in tests/test_early_exit.py (measured here <= 3.3e-5)."""
    fast = run_map(init=init)
    full = run_map(init=init, settings=SimSettings(early_exit=False))
    assert set(np.unique(full.status)) == {"ok"}
    exited = np.isin(fast.status, ["settled", "periodic"])
    assert exited.mean() > 0.5          # the early exit really ended most cases early
    assert np.all(np.isfinite(fast.sss)) and np.all(np.isfinite(full.sss))
    assert np.max(np.abs(fast.sss - full.sss)) <= EARLY_EXIT_SSS_BOUND
    # and it never flips a point across the stability tolerance
    np.testing.assert_array_equal(fast.stable(), full.stable())


# --- independence of workers, chunking, executor ---------------------------------------------
def test_result_independent_of_workers_and_chunking():
    ref = run_map(rpm=RPM3, wob=WOB4, settings=SHORT, workers=1)
    for kw in ({"workers": 2}, {"workers": 2, "chunk_size": 1}, {"workers": 1, "chunk_size": 5},
               {"chunk_size": 100}):
        assert run_map(rpm=RPM3, wob=WOB4, settings=SHORT, **kw).identical(ref), kw
    with ThreadPoolExecutor(2) as ex:
        assert run_map(rpm=RPM3, wob=WOB4, settings=SHORT, executor=ex).identical(ref)


def test_whole_unfinished_grid_goes_through_the_engine_in_chunks(case_counter):
    sizes = case_counter  # the engine's run (stickslip.engine.run.run): cases per call
    run_map(rpm=RPM3, wob=WOB4, settings=SHORT, chunk_size=5)
    assert sizes == [5, 5, 2]
    sizes.clear()
    run_map(rpm=RPM3, wob=WOB4, settings=SHORT)
    assert sum(sizes) == 12


# --- linear map -----------------------------------------------------------------------------
def _spec_torque(w, wob):
    """Spec §3 written out again here (complex-safe), independent of stickslip.models.bitrock."""
    b0, b1, b2, b3, wcal = 5671.0, 0.4775, 8.7854, 4.5595, 245.0
    return -b0 * (wob / wcal) * (np.tanh(b1 * w) + b2 * w / (1.0 + b3 * w * w))


def _slope_complex_step(w, wob, h=1e-20):
    """dT/dw by the complex step: exact to round-off."""
    return np.imag(_spec_torque(np.asarray(w) + 1j * h, wob)) / h


def _closed_form_max_real(params, w_ref, wob):
    """1-DOF: I x'' + (c - s) x' + k x = 0 -> lambda = a/2 +- sqrt(a^2/4 - k/I), a = (s-c)/I."""
    st = params.string
    s = _slope_complex_step(w_ref, wob)
    a = (s - st.damping) / st.inertia_bit
    disc = a * a / 4 - st.stiffness / st.inertia_bit
    return np.where(disc < 0, a / 2, a / 2 + np.sqrt(np.abs(disc)))


def test_linear_map_matches_closed_form_eigenvalues():
    params = Parameters()
    m = run_map(method="linear")
    R, W = np.meshgrid(m.rpm, m.wob)
    expect = _closed_form_max_real(params, R * RPM, W)
    # the Jacobian is the central differences (FD_STEP 1e-5) of the compiled right-hand side
    # (the old hand-written one matched to 1.7e-16 1/s): measured <= 2.9e-11 1/s
    # (|max Re| <= 0.44 1/s)
    np.testing.assert_allclose(m.max_real_eig, expect, rtol=0, atol=1e-10)
    # both signs occur on the study's grid, so the sign map is not trivially one colour
    assert (m.max_real_eig > 0).any() and (m.max_real_eig < 0).any()
    np.testing.assert_array_equal(m.status == "stable", expect < 0)
    assert m.stable_fraction() == np.mean(expect < 0)
    assert m.dataset.max_real_eig.attrs["units"] == "1/s"


def test_steady_map_broadly_agrees_with_the_linear_map():
    """Spec §6: from the perturbed equilibrium the map shows local stability, so it should
    broadly agree with the sign of the largest real eigenvalue part (the study's defaults)."""
    steady = run_map(init="steady")
    linear = run_map(method="linear")
    assert 0.2 < linear.stable_fraction() < 0.9          # both regions present
    assert np.mean(steady.stable() == linear.stable()) >= 0.9


def test_linear_map_of_a_controlled_strategy_uses_its_law():
    gains = {"kP": 5e3, "kD": 200.0, "kW": 30.0}
    law = get_strategy("s3").law(gains)
    m = run_map("s3", rpm=RPM3, wob=WOB4, method="linear", gains=gains)
    R, W = np.meshgrid(RPM3, WOB4)
    np.testing.assert_array_equal(m.max_real_eig, max_real_eigenvalue(Parameters(), law, R * RPM, W))
    # a stiff PD loop must move the map away from the imposed-speed one
    imp = run_map(rpm=RPM3, wob=WOB4, method="linear")
    assert not np.allclose(m.max_real_eig, imp.max_real_eig)


def _fd_jacobian(control, params, w, wob, z, idx, eps=1e-6):
    """Central differences of the engine's right-hand side with the real bit law (not the
    tangent the linearisation uses) in the coordinates ``idx``, all in one call."""
    n = len(idx)
    h = eps * np.maximum(1.0, np.abs(z[idx]))
    zz = np.repeat(z[None, :], 2 * n, axis=0)
    zz[2 * np.arange(n), idx] += h
    zz[2 * np.arange(n) + 1, idx] -= h
    dz, _ = loop_rates(control, params, w, wob, zz, real=True)
    return ((dz[0::2] - dz[1::2])[:, idx] / (2 * h[:, None])).T


@pytest.mark.parametrize("rpm,wob", [(60.0, 250.0), (120.0, 150.0)])
def test_jacobian_imposed_against_finite_differences(rpm, wob):
    params, model, w = Parameters(), ImposedSpeed(), rpm * RPM
    z = model.equilibrium(params, w, wob)
    # the closed form's twist (measured: equal to the last bit)
    np.testing.assert_allclose(z, imposed_equilibrium(params, w, wob), rtol=1e-15, atol=0)
    dz, _ = loop_rates(None, params, w, wob, z[None, :])
    assert np.max(np.abs(dz)) < 1e-9  # it is an equilibrium
    J = jacobian_rows(params, None, w, wob)  # (thb - w_ref t, thb')
    # against the closed form (central differences of the tangent loop, FD_STEP 1e-5):
    # measured max relative error per entry 1.6e-11, the zero entries exact
    np.testing.assert_allclose(J, lumped_jacobian(params, None, w, wob), rtol=1e-10, atol=0)
    J_fd = _fd_jacobian(None, params, w, wob, z, [1, 3])
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("source", ["top", "bit", "none"])
def test_jacobian_two_dof_with_wob_feedback_against_finite_differences(source):
    params = Parameters()
    law = ControlLaw(kP1=4e3, kP2=1.5e3, kD1=300.0, kD2=80.0,
                     kW=0.0 if source == "none" else 40.0, wob_source=source)
    model, w, wob = TwoDOF(law), 90.0 * RPM, 200.0
    z = model.equilibrium(params, w, wob)
    # the closed form's lag and twist: measured max relative error 1.1e-16
    np.testing.assert_allclose(z, two_dof_equilibrium(params, law, w, wob), rtol=1e-14, atol=0)
    dz, _ = loop_rates(law, params, w, wob, z[None, :])
    assert np.max(np.abs(dz)) < 1e-9
    J = jacobian_rows(params, law, w, wob)
    # against the closed form: measured max relative error per entry 6.8e-11, zeros exact
    np.testing.assert_allclose(J, lumped_jacobian(params, law, w, wob), rtol=3e-10, atol=0)
    J_fd = _fd_jacobian(law, params, w, wob, z, [0, 1, 2, 3])
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-6)
    if source != "none":  # the feedback really enters the Jacobian
        J0 = jacobian_rows(params, ControlLaw(kP1=4e3, kP2=1.5e3, kD1=300.0, kD2=80.0), w, wob)
        assert not np.allclose(J, J0)


# --- result object, NetCDF, JSON ---------------------------------------------------------------
@pytest.mark.parametrize("method", ["nonlinear", "linear"])
def test_netcdf_round_trip_is_identical(tmp_path, method):
    m = run_map(rpm=RPM3, wob=WOB4, method=method, settings=SHORT, init="steady")
    path = m.save(tmp_path / "m.nc")
    back = MapResult.load(path)
    assert back.identical(m) and back == m
    assert back.to_json_dict() == m.to_json_dict()
    a = back.dataset.attrs
    assert a["strategy"] == "imposed" and a["init"] == "steady" and a["method"] == method
    assert Parameters.from_dict(json.loads(a["parameters"])) == Parameters()
    assert back.settings == SHORT
    assert json.loads(a["grid"])["rpm"] == RPM3
    assert set(json.loads(a["versions"])) == {"stickslip", "numpy", "scipy", "numba", "xarray"}
    raw = xr.load_dataset(path, engine="h5netcdf")  # a plain NetCDF reader sees the units
    assert raw["rpm"].attrs["units"] == "RPM" and raw["wob"].attrs["units"] == "kN"
    # no temporary files left beside the output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.nc"]


def test_load_rejects_missing_and_foreign_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        MapResult.load(tmp_path / "nope.nc")
    (tmp_path / "junk.nc").write_text("not netcdf")
    with pytest.raises(InputError, match="cannot read"):
        MapResult.load(tmp_path / "junk.nc")
    xr.Dataset({"x": ("t", [1.0])}).to_netcdf(tmp_path / "other.nc", engine="h5netcdf")
    with pytest.raises(InputError, match="not a stickslip map"):
        MapResult.load(tmp_path / "other.nc")


def test_json_layout_and_stable_fraction():
    m = run_map(rpm=RPM3, wob=WOB4, settings=SHORT)
    d = m.to_json_dict()
    assert set(d) == {"rpm", "wob", "sss", "status"}
    assert d["rpm"] == RPM3 and d["wob"] == WOB4
    assert len(d["sss"]) == len(WOB4) and all(len(row) == len(RPM3) for row in d["sss"])
    for i, w in enumerate(WOB4):
        for j, r in enumerate(RPM3):
            assert d["sss"][i][j] == float(m.dataset.sss.sel(wob=w, rpm=r))
    json.dumps(d, allow_nan=False)  # strict JSON
    expect = np.mean([x < 0.1 for row in d["sss"] for x in row])
    assert m.stable_fraction() == expect
    assert m.stable_fraction(tol=10.0) == 1.0
    lin = run_map(rpm=RPM3, wob=WOB4, method="linear").to_json_dict()
    assert set(lin) == {"rpm", "wob", "max_real_eig"} and len(lin["max_real_eig"]) == 4



def test_stable_is_sss_below_the_tolerance_at_every_threshold():
    """stable(tol) against the map's own SSS and status, for a tolerance just below each
    point's SSS (that point is then just unstable: SSS in [tol, 1.5 tol)) and just above it,
    and for a map whose settings' stable_tol lies between two of its points' SSS."""
    m = run_map(rpm=RPM3, wob=WOB4, settings=SHORT)
    s = np.asarray(m.sss)
    turning = ~np.isin(np.asarray(m.status), ["stalled", "infeasible"])
    finite = np.sort(np.unique(s[np.isfinite(s)]))
    assert finite.size >= 6 and finite[0] < 0.1 < finite[-1]  # stable and stick-slip points
    for x in finite[finite > 0]:
        for tol in (x * (1 - 1e-9), x * (1 + 1e-9)):
            want = np.isfinite(s) & (s < tol) & turning
            np.testing.assert_array_equal(m.stable(tol), want)
            assert m.stable_fraction(tol) == want.mean()
    # the default tolerance: between two stick-slip points' SSS, closer to the lower one
    hi = finite[finite > 0.2]
    tol = float(hi[0] + 0.1 * (hi[1] - hi[0]))
    m2 = run_map(rpm=RPM3, wob=WOB4, settings=SimSettings(duration=60.0, stable_tol=tol))
    np.testing.assert_array_equal(m2.sss, m.sss)
    np.testing.assert_array_equal(m2.stable(), np.isfinite(s) & (s < tol) & turning)
    assert ((s >= tol) & (s < 1.5 * tol)).any()  # points a threshold of 1.5 tol would flip


# --- validation at the boundary ----------------------------------------------------------------
@pytest.mark.parametrize("kw,match", [
    ({"strategy": "s9"}, "strategy"),
    ({"method": "quadratic"}, "method"),
    ({"init": "hot"}, "init"),
    ({"rpm": [100.0, 60.0]}, "rpm"),
    ({"rpm": []}, "rpm"),
    ({"rpm": [0.0, 50.0]}, "rpm"),
    ({"rpm": [float("nan")]}, "rpm"),
    ({"wob": [-1.0, 100.0]}, "wob"),
    ({"wob": ["a"]}, "wob"),
    ({"gains": {"kP": 1.0}}, "not allowed with strategy imposed"),
    ({"strategy": "s1", "method": "linear"}, "needs gains"),
    ({"strategy": "s1", "method": "linear", "gains": {"kP": 1.0, "kX": 1.0}}, "unknown gain"),
    ({"strategy": "s1", "method": "linear", "gains": {"kP": 1.0, "kD": 2e3}}, "kD"),
    ({"warm_start": True}, "warm_start"),
    ({"warm_start": 1}, "warm_start"),
    ({"tune_options": {"xtol": 0.1}}, "tune_options"),
    ({"workers": 0}, "workers"),
    ({"chunk_size": 0}, "chunk_size"),
    ({"seed": -1}, "seed"),
    ({"params": {"k": 1}}, "params"),
    ({"settings": {"duration": 1}}, "settings"),
    ({"progress": "yes"}, "progress"),
])
def test_bad_input_raises_input_error(kw, match):
    kw = {"rpm": RPM3, "wob": WOB4, "method": kw.get("method", "linear"), **kw}
    with pytest.raises(InputError, match=match) as e:
        run_map(**kw)
    assert "\n" not in str(e.value)


def test_unwritable_output_fails_before_running(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        run_map(rpm=RPM3, wob=WOB4, settings=SHORT, out=tmp_path / "missing" / "m.nc")


# --- tuned maps: integration with tuning.tune_grid ---------------------------------------------
def _interrupt_after(n):
    def cb(done, total):
        if done >= n:
            raise KeyboardInterrupt
    return cb


#: a small tuned map with the real tuner: 6 points, short horizon, coarse step tolerance
TUNED = dict(rpm=[60.0, 120.0], wob=[150.0, 220.0, 290.0], settings=SimSettings(duration=30.0),
             tune_options={"xtol": 1 / 64}, seed=3)


@pytest.mark.parametrize("warm", [False, True])
def test_tuned_map_interrupted_midway_resumes_identically(tmp_path, warm):
    """Ctrl-C after 3 of 6 points (real tuner), cold and warm start: the checkpoint keeps
    them, the rerun tunes only the other 3 and equals the uninterrupted map bit for bit
    (with the warm start the kept points seed the rest of the sweep)."""
    ref = run_map("s2", **TUNED, warm_start=warm)
    assert ref.tuned and set(ref.gains) == {"kP", "kD", "kW"}
    assert ref.dataset["gain_kP"].attrs["units"] == "N·m/rad"
    assert ref.dataset["gain_kW"].attrs["units"] == "kN·s/rad"
    assert ref.dataset["cost"].attrs["units"] == "rad/s"
    out = tmp_path / "t.nc"
    with pytest.raises(maps.MapInterrupted) as e:
        run_map("s2", **TUNED, warm_start=warm, out=out, on_chunk=_interrupt_after(3))
    assert e.value.done == 3 and e.value.total == 6 and "rerun" in str(e.value)
    ck = tmp_path / "t.nc.ckpt"
    assert len(json.loads(ck.read_text())["points"]) == 3 and not out.exists()
    assert not (tmp_path / "t.nc.ckpt.lock").exists()   # the lock goes with the run
    seen = []
    res = run_map("s2", **TUNED, warm_start=warm, out=out,
                  on_chunk=lambda done, total: seen.append(done))
    assert seen == [4, 5, 6]                              # only the unfinished points
    assert res.identical(ref) and MapResult.load(out).identical(ref)
    assert not ck.exists()
    d = res.to_json_dict()
    assert set(d) == {"rpm", "wob", "sss", "status", "cost", "gains"}
    assert d["gains"]["kD"][1][0] == float(ref.dataset.gain_kD.sel(wob=220.0, rpm=60.0))


def test_interrupt_while_the_map_is_written_is_held_until_it_is_in_place(tmp_path,
                                                                          monkeypatch):
    """Ctrl-C arriving while the complete map is being saved: the file is still written and
    the checkpoint removed, and the interrupt then says the map is complete (not lost)."""
    import os
    import signal
    real = MapResult.save

    def save_with_ctrl_c(self, path):
        os.kill(os.getpid(), signal.SIGINT)
        return real(self, path)

    monkeypatch.setattr(MapResult, "save", save_with_ctrl_c)
    out = tmp_path / "m.nc"
    with pytest.raises(maps.MapInterrupted) as e:
        run_map(rpm=RPM3, wob=WOB4, settings=SHORT, out=out)
    assert e.value.done == e.value.total == 12 and e.value.written == out
    assert "complete" in str(e.value) and "interrupted" not in str(e.value)
    monkeypatch.setattr(MapResult, "save", real)
    assert MapResult.load(out).identical(run_map(rpm=RPM3, wob=WOB4, settings=SHORT))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.nc"]


def test_tuned_map_with_the_real_tuner_matches_tune_grid():
    from stickslip.sweeps import tuning
    s = SimSettings(duration=30.0)
    m = run_map("s1", rpm=[80.0], wob=[150.0, 250.0], settings=s, tune_options={"xtol": 1 / 64})
    direct = tuning.tune_grid("s1", [80.0, 80.0], [150.0, 250.0], params=Parameters(),
                              settings=s, init="rest", options={"xtol": 1 / 64},
                              warm_start=False, seed=0, workers=None, executor=None,
                              on_point=None)
    np.testing.assert_array_equal(m["gain_kP"].ravel(), direct["gains"]["kP"])
    np.testing.assert_array_equal(m["gain_kD"].ravel(), direct["gains"]["kD"])
    np.testing.assert_array_equal(m["cost"].ravel(), direct["cost"])
    np.testing.assert_array_equal(m.sss.ravel(), direct["sss"])
    for g, (lo, hi) in zip(("kP", "kD"), get_strategy("s1").bounds()):
        assert np.all((m.gains[g] >= lo) & (m.gains[g] <= hi))


def test_tuned_map_with_the_real_tuner_resumes_identically(tmp_path):
    kw = dict(rpm=[80.0], wob=[150.0, 250.0], settings=SimSettings(duration=30.0),
              tune_options={"xtol": 1 / 64})
    ref = run_map("s1", **kw)
    out = tmp_path / "t.nc"
    with pytest.raises(maps.MapInterrupted) as e:
        run_map("s1", **kw, out=out, on_chunk=_interrupt_after(1))
    assert e.value.done == 1
    assert run_map("s1", **kw, out=out).identical(ref)


# --- progress bar -----------------------------------------------------------------------------
def test_progress_bar_only_when_asked_or_on_a_terminal(capsys):
    run_map(rpm=RPM3, wob=WOB4, settings=SHORT)            # stderr is captured: not a TTY
    assert capsys.readouterr().err == ""
    run_map(rpm=RPM3, wob=WOB4, settings=SHORT, progress=True, chunk_size=4)
    err = capsys.readouterr().err
    assert "12/12 points" in err and "[" in err


# --- plots ------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["nonlinear", "linear"])
def test_plot_writes_png(tmp_path, method):
    m = run_map(rpm=RPM3, wob=WOB4, method=method, settings=SHORT)
    fig = m.plot(tmp_path / "m.png")
    data = (tmp_path / "m.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    ax = fig.axes[0]
    assert ax.get_xlabel() == "top-drive speed [RPM]" and ax.get_ylabel() == "weight-on-bit [kN]"
    if method == "nonlinear":
        assert "init = rest" in ax.get_title()
        assert "SSS" in fig.axes[1].get_ylabel()        # the colour bar is labelled
    else:
        assert "Linearized" in ax.get_title()


def test_plot_single_row_grid(tmp_path):
    m = run_map(rpm=[100.0], wob=WOB4, settings=SHORT)
    m.plot(tmp_path / "one.png")
    assert (tmp_path / "one.png").stat().st_size > 0


# --- CLI through a subprocess -----------------------------------------------------------------
def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "stickslip.cli", "map", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


@pytest.mark.slow
def test_cli_json_layout_matches_the_api(tmp_path):
    p = _cli("--rpm", "60:140:3", "--wob", "120:300:4", "--duration", "60", "--json",
             "--out", str(tmp_path / "m.nc"), "--plot", str(tmp_path / "m.png"))
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""                       # no progress bar when piped / --json
    d = json.loads(p.stdout)
    ref = run_map(rpm=RPM3, wob=WOB4, settings=SHORT)
    assert d == ref.to_json_dict()
    assert MapResult.load(tmp_path / "m.nc").identical(ref)
    assert (tmp_path / "m.png").stat().st_size > 0
    assert not (tmp_path / "m.nc.ckpt").exists()


@pytest.mark.slow
def test_cli_linear_json_and_text_table():
    p = _cli("--method", "linear", "--rpm", "60:140:3", "--wob", "120:300:4", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d == run_map(rpm=RPM3, wob=WOB4, method="linear").to_json_dict()
    p = _cli("--method", "linear", "--rpm", "60:140:3", "--wob", "120:300:4")
    assert p.returncode == 0 and "stable fraction" in p.stdout
    assert len(p.stdout.strip().splitlines()) == 1 + 1 + 4 + 1


@pytest.mark.parametrize("args", [
    ["--rpm", "140:60:3"],                  # reversed
    ["--rpm", "60:140:0"],                  # N < 1
    ["--rpm", "60:140"],                    # malformed
    ["--rpm", "60:x:3"],                    # non-numeric bound
    ["--wob", "100:100:3"],                 # empty range
    ["--rpm", "0:100:3"],                   # zero speed
    ["--strategy", "s7"],
    ["--method", "cubic"],
    ["--init", "warm"],
    ["--gains", "kP=1e4"],                  # gains for imposed
    ["--strategy", "s1", "--method", "linear"],
    ["--strategy", "s1", "--method", "linear", "--gains", "kP=1e4,kD=5000"],
    ["--strategy", "s1", "--method", "linear", "--gains", "kQ=1"],
    ["--warm-start"],
    ["--workers", "0"],
    ["--workers", "two"],
    ["--duration", "-5"],
    ["--out", "/nonexistent-dir/m.nc"],
    ["--config", "/nonexistent-dir/p.toml"],
])
def test_cli_bad_input_exits_2_with_one_line(args, capsys):
    """The whole catalogue in-process (fast); a few of them again through a subprocess."""
    from stickslip import cli

    try:
        rc = cli.main(["map", *args])
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    out, err = capsys.readouterr()
    assert rc == 2, (args, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in err
    assert out == ""


@pytest.mark.parametrize("args", [["--rpm", "140:60:3"], ["--workers", "two"],
                                  ["--gains", "kP=1e4"], ["--duration", "-5"]])
def test_cli_bad_input_subprocess(args):
    p = _cli(*args)
    assert p.returncode == 2, (args, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in p.stderr
    assert p.stdout == ""


def test_cli_ctrl_c_keeps_checkpoint_and_rerun_resumes(tmp_path, monkeypatch, capsys):
    """Ctrl-C inside the map (raised by a chunk callback) -> exit 130, checkpoint kept, the
    message says how to resume; the same command again finishes the map identically."""
    from stickslip import cli

    out = tmp_path / "m.nc"
    args = ["map", "--rpm", "60:140:3", "--wob", "120:300:4", "--duration", "60",
            "--out", str(out), "--json"]
    real = maps.run_map

    def interrupted(*a, **kw):
        return real(*a, **kw, chunk_size=2, on_chunk=_interrupt_after(6))

    monkeypatch.setattr(maps, "run_map", interrupted)
    assert cli.main(args) == 130
    err = capsys.readouterr().err
    assert "rerun the same command to resume" in err and "6 of 12" in err
    assert (tmp_path / "m.nc.ckpt").exists() and not out.exists()
    monkeypatch.setattr(maps, "run_map", real)
    assert cli.main(args) == 0
    d = json.loads(capsys.readouterr().out)
    ref = run_map(rpm=RPM3, wob=WOB4, settings=SHORT)
    assert d == ref.to_json_dict() and MapResult.load(out).identical(ref)
    assert not (tmp_path / "m.nc.ckpt").exists()


@pytest.mark.parametrize("kwargs, needle", [
    (dict(workers=10_000), "workers"),
    (dict(workers=0), "workers"),
    (dict(restart="no"), "restart"),
    (dict(checkpoint=5), "checkpoint"),
    (dict(method="linear", wob=[1.7e308]), "too extreme"),
])
def test_run_map_rejects_bad_options_by_name(kwargs, needle):
    from stickslip.validation import InputError
    with pytest.raises(InputError, match=needle):
        run_map(**{"rpm": [60.0], "wob": [200.0], **kwargs})


def test_a_linear_map_too_large_for_the_memory_is_refused_before_it_starts(tmp_path,
                                                                           capsys,
                                                                           monkeypatch):
    """A 5000-element string's linear map ran 77 s, then "out of memory": one case's
    linearisation is O(m²) (575 B per squared state measured at 2002 states)."""
    from stickslip import cli
    from stickslip.core import budget
    monkeypatch.setattr(budget, "available_memory", lambda: 24_000_000_000)
    cfg = tmp_path / "fine.toml"
    cfg.write_text('[string]\ntop_drive_inertia = 2900.0\nmax_element_length = 1.0\n'
                   '[string.damping]\nmodal_ratio = 0.05\n[[string.section]]\n'
                   'length = 5000.0\nod = 0.127\nid = 0.10861\n')
    assert cli.main(["map", "--config", str(cfg), "--method", "linear", "--rpm", "40:160:3",
                     "--wob", "100:300:3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "--method linear: the linearisation of this 10002-state loop needs about 60 GB" in err


def test_a_long_map_says_its_estimated_time_before_it_starts(monkeypatch, capsys):
    """A 100 x 100 map on a 5000-element string (about 33 h) was accepted without a word."""
    monkeypatch.setattr(maps, "SAY_ESTIMATE_SECONDS", 0.0)
    run_map("imposed", [60.0, 100.0], [150.0, 250.0], settings=SHORT, checkpoint=False)
    err = capsys.readouterr().err   # (not a terminal: the line, not the bar)
    assert "map imposed: 4 points, at most about" in err and "of computing on" in err
    assert "no checkpoint: give --out to keep finished points" in err
    run_map("imposed", [60.0, 100.0], [150.0, 250.0], settings=SHORT, progress=False,
            checkpoint=False)
    assert "at most about" not in capsys.readouterr().err
    monkeypatch.setattr(maps, "SAY_ESTIMATE_SECONDS", 1e9)
    run_map("imposed", [60.0, 100.0], [150.0, 250.0], settings=SHORT, progress=True,
            checkpoint=False)
    assert "at most about" not in capsys.readouterr().err
