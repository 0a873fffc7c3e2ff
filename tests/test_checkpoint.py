"""Checkpoints of long maps (issues 3 and 6): exact round trip, detection of truncated, edited
and foreign checkpoints, one run per checkpoint, and resume after Ctrl-C and after SIGKILL
giving exactly the uninterrupted map with no finished point recomputed."""
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from stickslip.sweeps import maps
from stickslip.sweeps.checkpoint import Checkpoint, fingerprint
from stickslip.sweeps.maps import MapResult, run_map
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings
from stickslip.validation import CheckpointError

RPM3 = [60.0, 100.0, 140.0]
WOB4 = [120.0, 180.0, 240.0, 300.0]
SHORT = SimSettings(duration=60.0)


# --- the checkpoint file -------------------------------------------------------------------
def _spec(**change):
    spec = {"strategy": "imposed", "rpm": np.array(RPM3), "wob": np.array(WOB4), "init": "rest",
            "method": "nonlinear", "parameters": Parameters().to_dict(),
            "settings": SHORT.to_dict(), "gains": None, "version": "0.1.0"}
    spec.update(change)
    return spec


def test_fingerprint_is_stable_and_sees_every_ingredient():
    base = fingerprint(_spec())
    assert base == fingerprint(_spec()) and len(base) == 64
    changed = [
        _spec(strategy="s1"), _spec(init="steady"), _spec(method="linear"),
        _spec(rpm=np.array([60.0, 100.0, 140.0000000001])), _spec(wob=np.array(WOB4[:3])),
        _spec(parameters=Parameters().with_string(damping=100.0).to_dict()),
        _spec(settings=SimSettings(duration=61.0).to_dict()), _spec(gains={"kP": 1.0}),
        _spec(version="0.2.0"),
    ]
    prints = [fingerprint(s) for s in changed]
    assert base not in prints and len(set(prints)) == len(prints)


def test_records_round_trip_exactly(tmp_path):
    path = tmp_path / "m.ckpt"
    values = [0.1 + 0.2, 1 / 3, 5e-324, -0.0, 1e308, float("nan"), 2.0 ** -1074 * 3]
    with Checkpoint(path, "f" * 64, len(values)) as ck:
        for k, x in enumerate(values):
            ck.add(k, {"sss": np.float64(x), "status": np.str_("periodic"),
                       "gains": {"kP": x}})
        ck.save()
    text = path.read_text()
    json.loads(text)                     # plain JSON (never pickle)
    with Checkpoint(path, "f" * 64, len(values)) as back:
        for k, x in enumerate(values):
            got = back.records[k]["sss"]
            assert (math.isnan(got) and math.isnan(x)) or (got == x and
                                                           math.copysign(1, got) == math.copysign(1, x))
            assert back.records[k]["status"] == "periodic"
            assert back.records[k]["gains"]["kP"] == x or math.isnan(x)


def _written(tmp_path, n=5):
    path = tmp_path / "m.ckpt"
    with Checkpoint(path, "a" * 64, n) as ck:
        for k in range(n - 1):
            ck.add(k, {"sss": k / 7, "status": "ok"})
        ck.save()
    return path


def test_truncated_checkpoint_is_detected_at_any_length(tmp_path):
    path = _written(tmp_path)
    data = path.read_bytes()
    for cut in sorted({1, 10, len(data) // 3, len(data) // 2, len(data) - 2, len(data) - 1}):
        path.write_bytes(data[:cut])
        with pytest.raises(CheckpointError, match="truncated or corrupt|checksum"):
            Checkpoint(path, "a" * 64, 5)
    path.write_bytes(b"")
    with pytest.raises(CheckpointError):
        Checkpoint(path, "a" * 64, 5)


def test_edited_checkpoint_fails_its_checksum(tmp_path):
    path = _written(tmp_path)
    doc = json.loads(path.read_text())
    doc["points"][1][1]["sss"] = 0.5                   # still valid JSON, values changed
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="checksum") as e:
        Checkpoint(path, "a" * 64, 5)
    assert "delete it" in str(e.value)                 # the message says what to do


def test_foreign_and_alien_files_are_rejected_and_restart_rebuilds(tmp_path):
    path = _written(tmp_path)
    with pytest.raises(CheckpointError, match="different map") as e:
        Checkpoint(path, "b" * 64, 5)
    assert "restart" in str(e.value)
    with Checkpoint(path, "b" * 64, 5, restart=True) as ck:
        assert ck.records == {} and not path.exists()
    for text in ('{"format": "something else"}', "[1, 2]", "NaN"):
        path.write_text(text)
        with pytest.raises(CheckpointError, match="not a stickslip map checkpoint"):
            Checkpoint(path, "a" * 64, 5)


def test_one_run_per_checkpoint(tmp_path):
    path = tmp_path / "m.ckpt"
    with Checkpoint(path, "a" * 64, 3):
        with pytest.raises(CheckpointError, match="in use"):
            Checkpoint(path, "a" * 64, 3)
    with Checkpoint(path, "a" * 64, 3) as ck:          # released on exit
        ck.add(0, {"sss": 0.0})
        ck.save()
        ck.remove()
    assert sorted(os.listdir(tmp_path)) == []


def test_failed_run_leaves_no_files(tmp_path):
    from stickslip.validation import NoEquilibriumError
    out = tmp_path / "m.nc"
    with pytest.raises(NoEquilibriumError):  # steady rotation needs a proportional gain
        run_map("s1", rpm=RPM3, wob=WOB4, gains={"kP": 0.0, "kD": 100.0}, init="steady",
                settings=SHORT, out=out)
    assert os.listdir(tmp_path) == []


# --- resuming maps ---------------------------------------------------------------------------
def _stop_after(n):
    def cb(done, total):
        if done >= n:
            raise KeyboardInterrupt
    return cb


@pytest.mark.parametrize("init", ["rest", "steady"])
def test_resume_after_ctrl_c_equals_uninterrupted(tmp_path, case_counter, init):
    ref = run_map(rpm=RPM3, wob=WOB4, settings=SHORT, init=init)
    out = tmp_path / "m.nc"
    case_counter.clear()
    with pytest.raises(maps.MapInterrupted) as e:
        run_map(rpm=RPM3, wob=WOB4, settings=SHORT, init=init, out=out, chunk_size=3,
                workers=1, on_chunk=_stop_after(6))
    assert isinstance(e.value, KeyboardInterrupt) and e.value.done == 6
    assert sum(case_counter) == 6
    ckpt = tmp_path / "m.nc.ckpt"
    assert ckpt.exists() and not out.exists()
    assert len(json.loads(ckpt.read_text())["points"]) == 6
    case_counter.clear()
    # resume with other chunking and workers: still the same map
    res = run_map(rpm=RPM3, wob=WOB4, settings=SHORT, init=init, out=out, chunk_size=4,
                  workers=2)
    assert sum(case_counter) == 6                       # only the unfinished points ran
    assert res.identical(ref) and MapResult.load(out).identical(ref)
    assert not ckpt.exists() and not (tmp_path / "m.nc.ckpt.lock").exists()


def test_finished_checkpoint_without_output_needs_no_engine(tmp_path, case_counter):
    ckpt = tmp_path / "m.ckpt"
    ref = run_map(rpm=RPM3, wob=WOB4, settings=SHORT)

    def crash_at_the_end(done, total):
        if done == total:
            raise KeyboardInterrupt

    with pytest.raises(maps.MapInterrupted):
        run_map(rpm=RPM3, wob=WOB4, settings=SHORT, checkpoint=ckpt, on_chunk=crash_at_the_end)
    case_counter.clear()
    assert run_map(rpm=RPM3, wob=WOB4, settings=SHORT, checkpoint=ckpt).identical(ref)
    assert case_counter == [] and not ckpt.exists()


def test_map_refuses_corrupt_or_foreign_checkpoint(tmp_path):
    out = tmp_path / "m.nc"
    ckpt = tmp_path / "m.nc.ckpt"
    with pytest.raises(maps.MapInterrupted):
        run_map(rpm=RPM3, wob=WOB4, settings=SHORT, out=out, chunk_size=4,
                on_chunk=_stop_after(4))
    good = ckpt.read_bytes()
    # another grid into the same output: not mixed in
    with pytest.raises(CheckpointError, match="different map"):
        run_map(rpm=RPM3, wob=WOB4[:3], settings=SHORT, out=out)
    with pytest.raises(CheckpointError, match="different map"):
        run_map(rpm=RPM3, wob=WOB4, settings=SHORT, out=out, init="steady")
    ckpt.write_bytes(good[: len(good) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        run_map(rpm=RPM3, wob=WOB4, settings=SHORT, out=out)
    assert ckpt.exists() and not out.exists()          # the evidence is left for the user
    ref = run_map(rpm=RPM3, wob=WOB4, settings=SHORT)
    assert run_map(rpm=RPM3, wob=WOB4, settings=SHORT, out=out, restart=True).identical(ref)
    assert not ckpt.exists()


@pytest.mark.slow
def test_cli_reports_a_corrupt_checkpoint_in_one_line(tmp_path):
    out = tmp_path / "m.nc"
    (tmp_path / "m.nc.ckpt").write_text('{"format": "stickslip.map-checkpoint", "format_ver')
    p = subprocess.run([sys.executable, "-m", "stickslip.cli", "map", "--rpm", "60:140:3",
                        "--wob", "120:300:4", "--duration", "60", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "checkpoint" in lines[0] and "restart" in lines[0]


_KILL_SCRIPT = textwrap.dedent("""
    import sys, time
    from stickslip.sweeps.maps import run_map
    from stickslip.core.simulation import SimSettings
    run_map(rpm={rpm}, wob={wob}, settings=SimSettings(duration=60.0), out=sys.argv[1],
            chunk_size=1, workers=1, on_chunk=lambda done, total: time.sleep(0.15))
""")


@pytest.mark.slow
def test_resume_after_sigkill_equals_uninterrupted(tmp_path, case_counter):
    """Kill the process (no clean-up runs) once some points are checkpointed; resume."""
    out = tmp_path / "m.nc"
    ckpt = tmp_path / "m.nc.ckpt"
    script = _KILL_SCRIPT.format(rpm=RPM3, wob=WOB4)
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        done = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if ckpt.exists():
                try:
                    done = len(json.loads(ckpt.read_text())["points"])
                except (OSError, ValueError):  # never expected: writes are atomic
                    raise AssertionError("checkpoint read while being written")
                if done >= 3:
                    break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists()
    kept = len(json.loads(ckpt.read_text())["points"])
    assert 3 <= kept < 12
    case_counter.clear()
    res = run_map(rpm=RPM3, wob=WOB4, settings=SHORT, out=out)
    assert sum(case_counter) == 12 - kept
    ref = run_map(rpm=RPM3, wob=WOB4, settings=SHORT)
    assert res.identical(ref) and MapResult.load(out).identical(ref)
    assert not ckpt.exists()
