"""`stickslip explore` without a browser: the page's validation and downloads
(stickslip.app.compute), the background map jobs, and the CLI subcommand."""
from __future__ import annotations

import csv
import io
import json
import sys
import time
import tomllib

import numpy as np
import pytest

from stickslip import cli
from stickslip.app import compute as C
from stickslip.control.controllers import get_strategy
from stickslip.sweeps.maps import run_map
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate

PAGE = dict(rpm=100, wob=245, init="rest", duration="200", window_start="", strategy="s1",
            kP="1e4", kD="100", kW="10", kP1="1e4", kP2="0", kD1="100", kD2="0")


def test_point_from_the_page_runs_as_the_api():
    p = C.read_point(dict(PAGE, rpm=120, duration="150", window_start="50"), Parameters())
    run = C.simulate_point(p)
    ref = simulate(120.0, 245.0, control=get_strategy("s1").law({"kP": 1e4, "kD": 100.0}),
                   settings=SimSettings(duration=150.0, window_start=50.0))
    assert run.sss == ref.sss and run.status == ref.status and ref.sss > 0.1  # stick-slip
    assert run.t.size == C.DISPLAY_SAMPLES + 1


@pytest.mark.parametrize("change, field, message", [
    (dict(kP="abc"), "kP", "kP must be a number [N·m/rad], got 'abc'"),
    (dict(kP="2e5"), "kP", "kP must be in [0, 100000] N·m/rad"),
    (dict(kD="-1"), "kD", "kD must be in [0, 1000] N·m·s/rad"),
    (dict(kD=""), "kD", "kD must be a number [N·m·s/rad], got ''"),
    (dict(strategy="s2", kW="5000"), "kW", "kW must be in [0, 1000] kN·s/rad"),
    (dict(duration="0"), "duration", "duration must be > 0 s"),
    (dict(duration="2001"), "duration", "duration must be at most 2000 s on this page"),
    (dict(window_start="300"), "window_start", "window_start must be < duration (200 s)"),
    (dict(rpm=0), "rpm", "rpm must be > 0 RPM"),
    (dict(wob=-5), "wob", "wob must be >= 0 kN"),
    (dict(init="moving"), "init", "init must be one of rest, steady"),
    (dict(strategy="s9"), "strategy", "strategy must be one of imposed, s1, s2, s3, s4"),
])
def test_invalid_values_name_their_field(change, field, message):
    with pytest.raises(C.FieldError) as e:
        C.simulate_point(C.read_point(dict(PAGE, **change), Parameters()))
    assert e.value.field == field and str(e.value).startswith(message), str(e.value)
    assert "\n" not in str(e.value)


def test_string_choices_and_their_errors(tmp_path):
    geo = C.load_string("example:land_well_5km.toml")
    assert C.modes_lines(geo)[0].startswith("mode 1: 0.1292 Hz")  # as `stickslip modes`
    bad = "data:text/plain;base64," + __import__("base64").b64encode(b"[string]\nfoo = 1\n").decode()
    with pytest.raises(C.FieldError) as e:
        C.load_string("upload", upload=bad, upload_name="mine.toml")
    assert e.value.field == "string" and "uploaded mine.toml" in str(e.value) and "foo" in str(e.value)
    with pytest.raises(C.FieldError, match="no file uploaded"):
        C.load_string("upload")
    with pytest.raises(C.FieldError, match="no example named"):
        C.load_string("example:nope.toml")


def test_geometry_string_runs_as_the_api():
    # the 5.2 km example (104 elements) in stick-slip over a short horizon: the page's run
    # is the API's, and it records every node (top-drive first, bit last) with its depth
    geo = C.load_string("example:land_well_5km.toml")
    p = C.read_point(dict(PAGE, strategy="imposed", duration="30"), geo)
    run = C.simulate_point(p)
    ref = simulate(100.0, 245.0, params=Parameters.from_toml(C.EXAMPLES / "land_well_5km.toml"),
                   settings=SimSettings(duration=30.0))
    assert run.sss == ref.sss and run.status == ref.status == "ok" and ref.sss > 1.0
    assert run.node_speed.shape == (105, C.DISPLAY_SAMPLES + 1)
    assert run.node_depth[0] == 0.0 and run.node_depth[-1] == pytest.approx(5200.0, rel=1e-12)
    np.testing.assert_array_equal(run.node_speed[-1], run.series["bit_speed"])
    assert C.cost_note(geo).startswith("104 elements (105 nodes)")


@pytest.mark.parametrize("choice", ["study", *[f"example:{p.name}" for p in C.examples()]])
def test_settings_toml_loads_back_as_the_same_parameters(choice):
    params = C.load_string(choice)
    p = C.Point(rpm=100.0, wob=245.0, params=params)
    assert Parameters.from_dict(tomllib.loads(C.settings_toml(p))) == params


def test_downloaded_toml_and_command_line_reproduce_the_page(tmp_path, capsys, monkeypatch):
    study = Parameters.from_toml(C.EXAMPLES / "study.toml").with_string(inertia_bit=350.0)
    p = C.read_point(dict(PAGE, rpm=90, wob=230, strategy="s2", duration="120"), study)
    page = C.simulate_point(p)
    (tmp_path / "stickslip_settings.toml").write_text(C.settings_toml(p))
    cmd = __import__("shlex").split(C.command_line(p))
    assert cmd[:2] == ["stickslip", "simulate"]
    monkeypatch.chdir(tmp_path)
    assert cli.main(cmd[1:] + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sss"] == page.sss and out["status"] == page.status
    # the CSV download is the command's --csv file
    assert (tmp_path / "stickslip_run.csv").read_bytes().decode() == C.csv_text(p)
    rows = list(csv.reader(io.StringIO(C.csv_text(p))))
    assert rows[0][0] == "t_s" and len(rows) == 1 + 12001  # 0.01 s over 120 s


def test_map_request_is_validated_and_capped():
    p = C.read_point(PAGE, Parameters())
    kw = C.map_request(p, "40:160:10", "100:300:10", "nonlinear", False)
    assert kw["gains"] == {"kP": 1e4, "kD": 100.0} and kw["rpm"].size == 10
    assert C.map_request(p, "40:160:10", "100:300:10", "nonlinear", True)["gains"] is None
    with pytest.raises(C.FieldError) as e:
        C.map_request(p, "40:160:21", "100:300:20", "nonlinear", False)
    assert e.value.field == "map_rpm" and "at most 400 points" in str(e.value)
    with pytest.raises(C.FieldError) as e:
        C.map_request(p, "40:160:11", "100:300:10", "nonlinear", True)
    assert "at most 100 points from this page (tuned)" in str(e.value)
    with pytest.raises(C.FieldError) as e:
        C.map_request(p, "40:160:10", "100:300", "nonlinear", False)
    assert e.value.field == "map_wob"
    with pytest.raises(C.FieldError) as e:
        C.map_request(p, "40:160:10", "100:300:10", "quadratic", False)
    assert e.value.field == "map_method"


def test_cell_of_a_tuned_map_runs_with_its_gains(tmp_path):
    ds_map = run_map("s1", [80.0, 120.0], [200.0], settings=SimSettings(duration=60.0),
                     progress=False, tune_options={"starts": 1, "max_evals": 20})
    p = C.point_from_map(ds_map, 120.0, 200.0)
    g = {k: float(a[0, 1]) for k, a in ds_map.gains.items()}
    assert p.gains == g and p.strategy == "s1" and p.settings.duration == 60.0
    run = C.simulate_point(p)
    assert run.sss == pytest.approx(float(ds_map.sss[0, 1]), rel=0, abs=0)
    hover = C.map_hover(ds_map)
    assert f"kP = {g['kP']:.5g} N·m/rad" in hover[0][1]


def test_stalled_cell_is_never_stable():
    assert C.verdict(0.0, "stalled", 0.1) == "stalled"
    assert C.verdict(0.05, "settled", 0.1) == "stable"
    assert C.verdict(0.5, "periodic", 0.1) == "stick-slip"
    assert C.verdict(None, "diverged", 0.1) == "undefined"


def _wait(cond, what, timeout=120.0):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.1)


@pytest.mark.parametrize("string", ["study", "land_well_5km"])
@pytest.mark.slow
def test_background_map_completes_as_run_map(tmp_path, string):
    """The page's background map equals run_map's, for the study's string and for a string
    from geometry (the N-node engine; a short horizon keeps it quick)."""
    from stickslip.app.jobs import Jobs
    from stickslip.sweeps.maps import MapResult
    jobs = Jobs(tmp_path)
    params = (Parameters() if string == "study"
              else Parameters.from_toml(C.EXAMPLES / f"{string}.toml"))
    try:
        kw = C.map_request(C.read_point(dict(PAGE, strategy="imposed", duration="60"),
                                        params), "60:140:3", "200:280:2", "nonlinear", False)
        job = jobs.start("a", kw)
        _wait(lambda: jobs.get("a").state != "running", "the map")
        assert job.state == "done" and job.done == job.total == 6, job.message
        got = MapResult.load(job.out)
        ref = run_map(**kw, progress=False)
        assert np.array_equal(got.sss, ref.sss) and np.array_equal(got.status, ref.status)
    finally:
        jobs.shutdown()


@pytest.mark.slow
def test_background_map_cancel_and_idle_session(tmp_path):
    from stickslip.app.jobs import Jobs
    jobs = Jobs(tmp_path, idle_timeout=1.0)
    try:
        # a tuned S4 map over 2000 s (~1 min of work): only a cancel ends it this soon
        kw = C.map_request(C.read_point(dict(PAGE, strategy="s4", duration="2000"),
                                        Parameters()), "40:160:5", "100:300:5", "nonlinear", True)
        job = jobs.start("a", kw)
        _wait(lambda: jobs.get("a").done > 0, "the first point")
        jobs.cancel("a")
        _wait(lambda: not job.alive, "the process to stop")
        assert job.state == "cancelled" and 0 < job.done < job.total
        assert not job.out.exists()
        job2 = jobs.start("b", kw)  # nobody polls session b: the watchdog stops its map
        _wait(lambda: not job2.alive, "the idle session's map to stop")
        assert job2.poll().state == "cancelled", job2.message
        assert 0 <= job2.done < job2.total and jobs.get("b") is None
    finally:
        jobs.shutdown()


def test_explore_without_the_extra_says_how_to_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "dash", None)  # import dash -> ImportError
    assert cli.main(["explore", "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert err == ("stickslip explore: error: stickslip explore needs the app extra: "
                   "pip install 'stickslip[app]' (Dash)\n")


def test_explore_bad_config_and_port(capsys, tmp_path):
    assert cli.main(["explore", "--no-browser", "--config", str(tmp_path / "none.toml")]) == 2
    assert "config: file not found" in capsys.readouterr().err
    assert cli.main(["explore", "--no-browser", "--port", "70000"]) == 2
    assert "--port must be" in capsys.readouterr().err


def test_explore_warns_off_loopback(monkeypatch, capsys):
    from stickslip.app import server
    seen = {}

    class FakeApp:
        def run(self, **kw):
            seen.update(kw)

    class FakeJobs:
        def shutdown(self):
            seen["shutdown"] = True

    monkeypatch.setattr(server, "create_app", lambda config, loopback=True: (
        FakeApp(), server.State(config=None, workdir=__import__("pathlib").Path("/nonexistent"),
                                jobs=FakeJobs())))
    assert cli.main(["explore", "--no-browser", "--host", "0.0.0.0", "--port", "8123"]) == 0
    err = capsys.readouterr().err
    assert "warning: serving on 0.0.0.0:8123: anyone who can reach this port can run" in err
    assert seen["host"] == "0.0.0.0" and seen["port"] == 8123 and seen["shutdown"]
    assert cli.main(["explore", "--no-browser"]) == 0
    assert "warning" not in capsys.readouterr().err and seen["host"] == "127.0.0.1"


def test_map_figure_never_colours_a_stalled_point():
    pytest.importorskip("dash")
    from stickslip.app.callbacks import map_figure
    m = run_map("imposed", [60.0, 100.0], [200.0, 245.0], settings=SimSettings(duration=60.0),
                progress=False)
    status = np.asarray(m.status).copy()
    status[1, 0] = "stalled"  # as a map with a stalled bit stores it
    m.dataset["status"] = (("wob", "rpm"), status)
    fig = map_figure(m)
    z = np.array(fig.data[0].z, dtype=float)
    assert np.isnan(z[1, 0]) and np.isfinite(np.delete(z.ravel(), 2)).all()
    stalled = [t for t in fig.data if t.name == "stalled"]
    assert len(stalled) == 1 and list(stalled[0].x) == [60.0] and list(stalled[0].y) == [245.0]
    assert f"stable fraction {m.stable_fraction():.3f}" in fig.layout.title.text
    assert m.stable_fraction() == float(np.mean((m.sss < m.stable_tol) & (status != "stalled")))


def test_space_time_figure_is_the_runs_node_speed_over_depth():
    pytest.importorskip("dash")
    from stickslip.app.callbacks import is_multi_node, space_time_figure
    from stickslip.models.systems import RPM
    geo = C.load_string("example:land_well_5km.toml")
    run = C.simulate_point(C.read_point(dict(PAGE, strategy="imposed", duration="30"), geo))
    assert is_multi_node(run)
    fig = space_time_figure(run)
    heat = fig["data"][0]
    assert heat["type"] == "heatmap" and fig["layout"]["yaxis"]["title"]["text"] == "depth [m]"
    np.testing.assert_array_equal(heat["y"], run.node_depth)
    np.testing.assert_array_equal(heat["x"], run.t)
    np.testing.assert_array_equal(heat["z"], run.node_speed / RPM)
    # the study's 2-DOF has no panel of its own
    assert not is_multi_node(C.simulate_point(C.read_point(dict(PAGE, duration="30"),
                                                           Parameters())))


# --- the page's boundary (loopback only, but a browser on the machine can reach it) ---------

@pytest.fixture(scope="module")
def page(tmp_path_factory):
    from stickslip.app.server import create_app
    app, state = create_app(workdir=tmp_path_factory.mktemp("page"))
    yield app.server.test_client()
    state.jobs.shutdown()


def test_only_loopback_host_names_are_answered(page):
    """DNS rebinding: a page of another site that resolves its name to 127.0.0.1."""
    assert page.get("/", headers={"Host": "127.0.0.1:8050"}).status_code == 200
    assert page.get("/", headers={"Host": "localhost:8050"}).status_code == 200
    r = page.get("/", headers={"Host": "evil.example:8050"})
    assert r.status_code == 400 and b"loopback address only" in r.data


def test_a_body_beyond_the_limit_is_refused_before_it_is_read(page):
    from stickslip.app.server import MAX_REQUEST_BYTES
    r = page.post("/_dash-update-component", data=b"x" * (MAX_REQUEST_BYTES + 1),
                  headers={"Host": "127.0.0.1"}, content_type="application/json")
    assert r.status_code == 413


@pytest.mark.parametrize("body", [b"not json", b'{"output": 3}', b"[]"])
def test_a_malformed_dash_request_is_a_400_not_a_traceback(page, body, capsys):
    r = page.post("/_dash-update-component", data=body, headers={"Host": "127.0.0.1"},
                  content_type="application/json")
    assert r.status_code == 400 and "Traceback" not in capsys.readouterr().err


def test_a_session_id_is_a_token_never_a_path(page):
    from dash.exceptions import PreventUpdate
    from stickslip.app.callbacks import checked_session
    assert checked_session("0f3a_b-9") == "0f3a_b-9"
    for bad in ("../../../../tmp/pwn", "a/b", "", "x" * 65, None, 3):
        with pytest.raises(PreventUpdate):
            checked_session(bad)
    r = page.post("/_stickslip/close", data="../../tmp/pwn", headers={"Host": "127.0.0.1"})
    assert r.status_code == 400


def test_an_uploaded_string_finer_than_the_page_runs_is_refused():
    """A 5000-element upload held a request for 63 s."""
    import base64
    toml = ('[string]\ntop_drive_inertia = 2900.0\nmax_element_length = 1.0\n'
            '[string.damping]\nmodal_ratio = 0.05\n[[string.section]]\nlength = 5000.0\n'
            'od = 0.127\nid = 0.10861\n')
    up = "data:application/toml;base64," + base64.b64encode(toml.encode()).decode()
    with pytest.raises(C.FieldError, match="has 5000 elements; the page runs strings of at "
                                           "most 1000"):
        C.load_string("upload", upload=up, upload_name="fine.toml")


def test_explore_on_a_port_in_use_is_one_line_before_serving(capsys):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert cli.main(["explore", "--no-browser", "--port", str(port)]) == 2
    cap = capsys.readouterr()
    assert "serving on" not in cap.out and cap.err.count("\n") == 1
    assert f"--port {port}: cannot serve on 127.0.0.1:{port}" in cap.err
