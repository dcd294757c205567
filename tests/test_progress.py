"""The progress bar: silent for short work, plain lines (not carriage returns) when not on a terminal."""

import io

from toolkit.progress import Progress


def test_short_work_draws_nothing():
    out = io.StringIO()
    bar = Progress(100, "x", stream=out, delay=10.0)
    bar.advance(100)
    bar.close()
    assert out.getvalue() == ""


def test_log_stream_gets_lines_at_each_tenth():
    out = io.StringIO()
    bar = Progress(100, "run", stream=out, delay=0.0)
    for _ in range(100):
        bar._last = -1.0  # draw on every call; the 0.2 s throttle is for terminals
        bar.advance(1)
    bar.close()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert 10 <= len(lines) <= 11 and lines[-1].startswith("run [") and "100.0%" in lines[-1]
