"""Dropped-input warnings: at most one line per reason and second, and the lines still count every drop."""

from mtd_ros.core.throttle import ThrottledLog, counted


def test_a_flood_is_one_line_per_reason_per_period_and_the_lines_count_every_drop():
    now = [0.0]
    lines: list[str] = []
    log = ThrottledLog(lines.append, period=1.0, clock=lambda: now[0])
    for i in range(10_000):
        now[0] = i * 0.001  # 10 s of junk at 1 kHz, two reasons
        log("schema" if i % 3 else "json", f"dropped observation: bad {i}")
    log.flush()
    assert log.counts == {"schema": 6666, "json": 3334}
    assert 20 <= len(lines) <= 24  # one a second per reason, and the flush
    assert counted(lines) == 10_000
    assert lines[0] == "dropped observation: bad 0"  # the first drop is logged at once, alone


def test_rare_drops_are_each_logged_as_they_come():
    now = [0.0]
    lines: list[str] = []
    log = ThrottledLog(lines.append, clock=lambda: now[0])
    for i in range(5):
        now[0] = 2.0 * i
        log("repeat", f"step {i} was answered already")
    log.flush()
    assert lines == [f"step {i} was answered already" for i in range(5)] and counted(lines) == 5
