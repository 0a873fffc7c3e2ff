"""The progress bar: count, rate and the time left, drawn on the stream it is given."""
import io

from stickslip import progress
from stickslip.progress import ProgressBar


def test_the_bar_shows_the_count_the_rate_and_the_time_left(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    out = io.StringIO()
    bar = ProgressBar(1000, "map", stream=out, initial=200, unit="runs")
    clock[0] += 4.0
    bar.update(100)   # 100 runs in 4 s of this run: 25 runs/s, 700 left: 28 s
    line = out.getvalue().rsplit("\r", 1)[1]
    assert line.startswith("map [" + "#" * 9 + "-" * 21 + "]")   # 30 % of 30
    assert "300/1000 runs, 4 s, 25 runs/s, ~28 s left" in line
    clock[0] += 1.0
    bar.update(700)
    bar.close()
    last = out.getvalue().rsplit("\r", 1)[1]
    assert "1000/1000 runs, 5 s, 160 runs/s" in last and "left" not in last
