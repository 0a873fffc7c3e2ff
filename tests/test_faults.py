"""Fault injection on `stickslip map ... --out X.nc` (issue 6): the real command is killed with
SIGKILL several times at random (seeded) moments and resumed; the result equals an
uninterrupted run. A truncated, corrupted or foreign checkpoint is detected and reported in
one line (never silently reused), and --restart rebuilds it. Unit-level checkpoint tests
live in test_checkpoint.py; this file drives the installed CLI as a user would."""
import json
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


from stickslip import cli  # noqa: E402
from stickslip.sweeps.maps import MapResult, run_map  # noqa: E402
from stickslip.core.simulation import SimSettings  # noqa: E402

EXE = shutil.which("stickslip", path=str(Path(sys.executable).parent))
CMD = [EXE] if EXE else [sys.executable, "-m", "stickslip.cli"]

#: big enough that the compiled map takes a few seconds on one thread (~20 checkpointed
#: chunks; 4800 points: ~3.1 s of work after the first chunk, measured; the 1600 of earlier
#: versions came down to ~1 s as the engine got faster, and the 3600 after them to ~2.3 s
#: once the kernel lost its reference counting: too little room, in a loaded suite, for
#: the tests that interrupt it after its first chunk), small enough for CI; the study's
#: default horizon
BIG = ["--rpm", "40:160:80", "--wob", "100:300:60"]
#: a small map for the corruption cases
SMALL = ["--rpm", "60:140:3", "--wob", "120:300:4", "--duration", "60"]


def ckpt_of(out: Path) -> Path:
    return Path(str(out) + ".ckpt")


def points_in(ckpt: Path) -> int:
    """Finished points in a checkpoint; it is replaced atomically, so any read is complete."""
    try:
        return len(json.loads(ckpt.read_text())["points"])
    except FileNotFoundError:
        return 0


def map_cmd(out, *extra):
    return CMD + ["map", *BIG, "--out", str(out), "--json", *extra]


def run_cli(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = e.code
    return code, *capsys.readouterr()


def assert_one_line_error(code, out, err, *words):
    assert code == 2 and out == "" and "Traceback" not in err, (code, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("stickslip map: error: "), err
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted map, written by the CLI on all threads."""
    out = tmp_path_factory.mktemp("ref") / "ref.nc"
    p = subprocess.run(map_cmd(out), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert not ckpt_of(out).exists()
    return MapResult.load(out)


@pytest.mark.slow
def test_sigkill_three_times_then_resume_equals_uninterrupted(tmp_path, reference):
    rng = random.Random(20240606)
    out = tmp_path / "m.nc"
    ck = ckpt_of(out)
    n = reference.sss.size
    kept_after_kill = []
    for _ in range(3):
        before = points_in(ck)
        # one thread, so the run lasts long enough to be killed in the middle
        proc = subprocess.Popen(map_cmd(out, "--workers", "1"), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE)
        try:
            # wait for fresh progress (two chunks saved by this run, timing one chunk), then
            # kill at a random moment within the next one or two chunks: mid-integration or
            # mid-checkpoint-write
            marks = []
            deadline = time.monotonic() + 120
            while proc.poll() is None and len(marks) < 2 and time.monotonic() < deadline:
                k = points_in(ck)
                if k > (marks[-1][1] if marks else before):
                    marks.append((time.monotonic(), k))
                time.sleep(0.002)
            chunk = marks[1][0] - marks[0][0] if len(marks) == 2 else 0.1
            time.sleep(rng.uniform(0.0, 1.5) * chunk)
            finished = proc.poll() is not None
            if not finished:
                proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if finished:  # the map completed before the kill: nothing more to interrupt
            break
        assert proc.returncode == -signal.SIGKILL
        # a killed map never leaves an output that looks finished ...
        assert not out.exists() or MapResult.load(out).identical(reference)
        kept = points_in(ck)
        assert before <= kept <= n  # ... and never loses checkpointed points
        kept_after_kill.append(kept)
    # at least two kills landed mid-map, with progress in between
    print("points kept after each kill:", kept_after_kill, "of", n)
    partial = [k for k in kept_after_kill if 0 < k < n]
    assert len(partial) >= 2 and partial == sorted(partial), kept_after_kill
    # resume to the end (all threads again: the result must not depend on them)
    p = subprocess.run(map_cmd(out), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    result = MapResult.load(out)
    assert result.identical(reference)
    assert json.loads(p.stdout)["sss"] == json.loads(json.dumps(reference.to_json_dict()))["sss"]
    assert not ck.exists() and not Path(str(ck) + ".lock").exists()
    visible = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("."))
    assert visible == ["m.nc"]


@pytest.mark.slow
def test_a_second_run_on_the_same_output_is_refused_while_the_first_runs(tmp_path, capsys):
    out = tmp_path / "m.nc"
    proc = subprocess.Popen(map_cmd(out, "--workers", "1"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and points_in(ckpt_of(out)) == 0 and time.monotonic() < deadline:
            time.sleep(0.005)
        if proc.poll() is not None:
            pytest.fail("the first map finished before it could be raced")
        code, o, e = run_cli(["map", *BIG, "--out", str(out), "--json"], capsys)
        running = proc.poll() is None
    finally:
        proc.wait(timeout=300)
    assert proc.returncode == 0
    assert running  # the first run held the checkpoint lock (~20 chunks still to go) ...
    assert_one_line_error(code, o, e, "in use")  # ... so the second was refused at once
    assert MapResult.load(out).shape == (60, 80)


# --- corrupt and foreign checkpoints through the CLI ---------------------------------------------
@pytest.fixture(scope="module")
def small_ref():
    return run_map("imposed", [60.0, 100.0, 140.0], [120.0, 180.0, 240.0, 300.0],
                   settings=SimSettings(duration=60.0), progress=False)


def partial_checkpoint(out: Path) -> bytes:
    """A genuine checkpoint of the SMALL map with some points done (Ctrl-C after a chunk)."""
    from stickslip.sweeps.maps import MapInterrupted

    def stop(done, total):
        if done >= 4:
            raise KeyboardInterrupt

    with pytest.raises(MapInterrupted):
        run_map("imposed", [60.0, 100.0, 140.0], [120.0, 180.0, 240.0, 300.0],
                settings=SimSettings(duration=60.0), out=out, chunk_size=4, on_chunk=stop,
                progress=False)
    return ckpt_of(out).read_bytes()


def _flip_digit(data: bytes) -> bytes:
    doc = json.loads(data)
    text = json.dumps(doc["points"][0][1]["sss"])
    i = data.index(text.encode())  # first occurrence: the first point's sss value
    digit = next(j for j in range(i, i + len(text)) if chr(data[j]).isdigit() and data[j] != ord("0"))
    return data[:digit] + (b"1" if data[digit] != ord("1") else b"2") + data[digit + 1:]


CORRUPTIONS = {
    "truncated-half": (lambda d: d[: len(d) // 2], "truncated or corrupt"),
    "truncated-last-byte": (lambda d: d[:-1], "truncated or corrupt"),
    "empty": (lambda d: b"", "truncated or corrupt"),
    "binary-garbage": (lambda d: bytes(random.Random(1).randrange(256) for _ in range(200)),
                       "checkpoint"),
    "one-digit-changed": (_flip_digit, "checksum"),
    "other-json": (lambda d: b'{"format": "netcdf", "points": []}', "not a stickslip map checkpoint"),
}


@pytest.mark.parametrize("kind", CORRUPTIONS)
def test_corrupt_checkpoint_is_rejected_then_restart_rebuilds(tmp_path, capsys, small_ref, kind):
    out = tmp_path / "m.nc"
    good = partial_checkpoint(out)
    damage, words = CORRUPTIONS[kind]
    bad = damage(good)
    assert bad != good
    ckpt_of(out).write_bytes(bad)
    code, o, e = run_cli(["map", *SMALL, "--out", str(out), "--json"], capsys)
    assert_one_line_error(code, o, e, words, "--restart")
    assert ckpt_of(out).read_bytes() == bad and not out.exists()  # evidence kept, nothing made
    code, o, e = run_cli(["map", *SMALL, "--out", str(out), "--json", "--restart"], capsys)
    assert code == 0, e
    assert MapResult.load(out).identical(small_ref) and not ckpt_of(out).exists()


def test_checkpoint_path_that_is_a_folder(tmp_path, capsys):
    out = tmp_path / "m.nc"
    ckpt_of(out).mkdir()
    code, o, e = run_cli(["map", *SMALL, "--out", str(out)], capsys)
    assert_one_line_error(code, o, e, "checkpoint", "is a directory")


@pytest.mark.parametrize("change", [
    ["--duration", "61"],                          # another horizon
    ["--rpm", "60:140:3", "--wob", "120:300:3"],   # another grid
    ["--init", "steady"],                          # another initial state
    ["--window-start", "20"],                      # another steady-state window
])
def test_checkpoint_of_another_configuration_is_not_reused(tmp_path, capsys, change):
    out = tmp_path / "m.nc"
    good = partial_checkpoint(out)
    argv = ["map", *SMALL, *change, "--out", str(out)]
    code, o, e = run_cli(argv, capsys)
    assert_one_line_error(code, o, e, "different map")
    assert ckpt_of(out).read_bytes() == good and not out.exists()


def test_checkpoint_is_not_reused_after_the_config_file_changes(tmp_path, capsys):
    cfg = tmp_path / "p.toml"
    cfg.write_text("[string]\ndamping_ratio = 0.25\n")
    out = tmp_path / "m.nc"
    argv = ["map", *SMALL, "--config", str(cfg), "--out", str(out)]
    from stickslip.sweeps.maps import MapInterrupted
    from stickslip.models.parameters import Parameters

    def stop(done, total):
        raise KeyboardInterrupt
    with pytest.raises(MapInterrupted):  # a partial map with this config
        run_map("imposed", [60.0, 100.0, 140.0], [120.0, 180.0, 240.0, 300.0],
                params=Parameters.from_toml(cfg), settings=SimSettings(duration=60.0), out=out,
                chunk_size=4, on_chunk=stop, progress=False)
    assert points_in(ckpt_of(out)) > 0
    cfg.write_text("[string]\ndamping_ratio = 0.3\n")  # same file name, other contents
    code, o, e = run_cli(argv, capsys)
    assert_one_line_error(code, o, e, "different map")
    cfg.write_text("[string]\ndamping_ratio = 0.25\n")  # back to the original: resumes
    code, o, e = run_cli(argv + ["--json"], capsys)
    assert code == 0, e
    ref = run_map("imposed", [60.0, 100.0, 140.0], [120.0, 180.0, 240.0, 300.0],
                  params=Parameters.from_toml(cfg), settings=SimSettings(duration=60.0),
                  progress=False)
    assert MapResult.load(out).identical(ref)


def test_checkpoint_of_another_version_is_not_reused(tmp_path, capsys, monkeypatch):
    import stickslip.sweeps.maps as maps
    out = tmp_path / "m.nc"
    partial_checkpoint(out)
    monkeypatch.setattr(maps, "__version__", "999.0")
    code, o, e = run_cli(["map", *SMALL, "--out", str(out)], capsys)
    assert_one_line_error(code, o, e, "different map")


@pytest.mark.slow
def test_output_killed_before_rename_never_looks_finished(tmp_path):
    """SIGKILL while the NetCDF is being written (the process stops inside the write): the
    target name never holds a partial file; a rerun completes it."""
    out = tmp_path / "m.nc"
    script = (
        "import os, signal, sys\n"
        "import stickslip.files as f\n"
        "real = f.os.replace\n"
        "def die(src, dst):\n"
        "    if str(dst).endswith('.nc'):\n"
        "        os.kill(os.getpid(), signal.SIGKILL)\n"
        "    real(src, dst)\n"
        "f.os.replace = die\n"
        "from stickslip.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n")
    p = subprocess.run([sys.executable, "-c", script, "map", *SMALL, "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == -signal.SIGKILL
    assert not out.exists()
    assert points_in(ckpt_of(out)) == 12  # every point was checkpointed before the write
    temps = [q for q in tmp_path.iterdir() if q.name.startswith(".m.nc.") and ".tmp" in q.name]
    assert temps  # the complete-but-unrenamed NetCDF is a hidden temporary, not m.nc
    p = subprocess.run(CMD + ["map", *SMALL, "--out", str(out)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert MapResult.load(out).shape == (4, 3) and not ckpt_of(out).exists()


# --- signals, tuned maps, reproduce's stage hand-over (issue 15) ----------------------------------
def _default_sigint():
    """In the child before exec: SIGINT handled by default and not blocked."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.slow
def test_ctrl_c_and_sigterm_keep_the_checkpoint_and_remove_the_lock(tmp_path, sig, status):
    out = tmp_path / "m.nc"
    # the child starts with SIGINT at its default and unblocked, as under a user's shell: a
    # child inherits an ignored (or blocked) SIGINT, and in a full CI suite the map ran to
    # its end through the Ctrl-C and exited 0 (in the suite only; SIGTERM passed; the same
    # failure as under a parent that ignores SIGINT)
    proc = subprocess.Popen(map_cmd(out, "--workers", "1"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and points_in(ckpt_of(out)) == 0 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert proc.poll() is None, "the map finished before it could be interrupted"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == status, err
    assert err.startswith("stickslip map: interrupted: ") and "kept in" in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert points_in(ckpt_of(out)) > 0 and not out.exists()
    assert not Path(str(ckpt_of(out)) + ".lock").exists()


TUNED_CLI = ["--strategy", "s2", "--rpm", "40:160:4", "--wob", "100:300:4", "--duration", "60"]


@pytest.mark.slow
def test_tuned_map_without_warm_start_killed_midway_resumes_equal(tmp_path):
    """A cold tuned map keeps finished points as it goes: SIGKILL once points are
    checkpointed leaves some (not all) of them, and the resumed map equals an uninterrupted
    one."""
    ref_out, out = tmp_path / "ref.nc", tmp_path / "m.nc"
    p = subprocess.run(CMD + ["map", *TUNED_CLI, "--out", str(ref_out)], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    proc = subprocess.Popen(CMD + ["map", *TUNED_CLI, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while proc.poll() is None and points_in(ckpt_of(out)) == 0 and time.monotonic() < deadline:
            time.sleep(0.002)
        assert proc.poll() is None, "the map finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    kept = points_in(ckpt_of(out))
    print("points kept after the kill:", kept, "of 16")
    assert 0 < kept < 16 and not out.exists()
    p = subprocess.run(CMD + ["map", *TUNED_CLI, "--out", str(out)], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert MapResult.load(out).identical(MapResult.load(ref_out))


@pytest.mark.slow
def test_reproduce_killed_as_a_stage_hands_over_loses_nothing(tmp_path):
    """SIGKILL right after the first tuned stage's checkpoint is removed: its data file is
    already in place (with its fingerprint), so the rerun reuses the stage."""
    from stickslip.study.reproduce import Plan, _stage_fingerprint, stages
    from stickslip.models.parameters import Parameters
    import xarray as xr
    script = (
        "import os, signal, sys\n"
        "import stickslip.sweeps.checkpoint as c\n"
        "real = c.Checkpoint.remove\n"
        "def remove(self):\n"
        "    real(self)\n"
        "    if 'fig06a' in self.path.name:\n"
        "        os.kill(os.getpid(), signal.SIGKILL)\n"
        "c.Checkpoint.remove = remove\n"
        "from stickslip.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n")
    p = subprocess.run([sys.executable, "-c", script, "reproduce", "--quick", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == -signal.SIGKILL, p.stderr
    st = next(s for s in stages(Plan.make(True, 0)) if s.key == "s1")
    with xr.open_dataset(tmp_path / "fig06a_s1.nc", engine="h5netcdf") as ds:
        fp = ds.attrs["reproduce_fingerprint"]
    from stickslip.core.simulation import SimSettings as S
    assert fp == _stage_fingerprint(st, Parameters(), S())
    p = subprocess.run(CMD + ["reproduce", "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert "s1" in prov["reused"] and not (tmp_path / ".reproduce.lock").exists()


@pytest.mark.slow
def test_ctrl_c_stops_a_long_kernel_run_within_2_s(tmp_path):
    """Ctrl-C landed only between kernel calls (a run on a 5000-element string exited 31 s
    after SIGINT): a long call runs in a worker thread and reads a stop flag every 256
    steps, and the set-up is O(N) (it took 12 s, uninterruptible, from a dense Jacobian).
    The 5000-element string, 2000 s without early exits, interrupted 1 s in."""
    import os
    import signal
    import threading
    import time
    from stickslip.models.parameters import Parameters
    from stickslip.core.simulation import SimSettings, simulate
    cfg = tmp_path / "fine.toml"
    cfg.write_text('[string]\ntop_drive_inertia = 2900.0\nmax_element_length = 1.0\n'
                   '[string.damping]\nmodal_ratio = 0.05\n[[string.section]]\n'
                   'length = 5000.0\nod = 0.127\nid = 0.10861\n')
    p = Parameters.from_toml(cfg)
    simulate(60, 245, params=p, settings=SimSettings(duration=0.01), record=False)  # compiled
    sent = {}

    def fire():
        time.sleep(1.0)
        sent["t"] = time.perf_counter()
        os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=fire, daemon=True).start()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        simulate(60, 245, params=p, settings=SimSettings(duration=2000.0, early_exit=False),
                 record=False)
    assert time.perf_counter() - sent["t"] < 2.0
    assert time.perf_counter() - t0 < 4.0
