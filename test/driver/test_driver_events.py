"""The event log and the bus notices (assembler_ros.driver.events)."""

import threading
import time

from assembler_ros.driver.events import EventLog, Notices
from assembler_ros.driver.safety import Action, Condition, Level


def test_events_are_numbered_from_one_and_read_after_a_number_oldest_first():
    log = EventLog()
    assert log.since(0) == []
    for k, level in enumerate(Level):
        log.append(level, f"e{k}")
    assert log.since(0) == [(k + 1, level, f"e{k}") for k, level in enumerate(Level)]
    assert log.since(1) == log.since(0)[1:] and log.since(len(Level)) == []


def test_only_the_newest_events_are_kept_and_the_numbering_goes_on():
    log = EventLog(size=3)
    for k in range(5):
        log.append(Level.OK, str(k))
    assert [seq for seq, _, _ in log.since(0)] == [3, 4, 5]
    log.append(Level.WARN, "next")
    assert log.since(4) == [(5, Level.OK, "4"), (6, Level.WARN, "next")]


def test_concurrent_appends_get_distinct_consecutive_numbers():
    log, n, threads = EventLog(size=10_000), 500, 4

    def write():
        for _ in range(n):
            log.append(Level.OK, "")

    workers = [threading.Thread(target=write) for _ in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert [seq for seq, _, _ in log.since(0)] == list(range(1, n * threads + 1))


def test_a_notice_is_logged_once_while_current_and_reported_with_its_latest_text():
    log = EventLog()
    notices = Notices(log, hold=60.0)
    notices.post("malformed", "first")
    notices.post("malformed", "second")
    notices.post("foreign", "other host", Level.ERROR)
    assert log.since(0) == [(1, Level.WARN, "first"), (2, Level.ERROR, "other host")]
    conditions = [Condition(Level.OK, Action.HOLD, "from the monitor")]
    notices.report(time.monotonic(), conditions)
    assert conditions[1:] == [
        Condition(Level.WARN, Action.NONE, "second"),
        Condition(Level.ERROR, Action.NONE, "other host"),
    ]
    assert conditions[0].text == "from the monitor"


def test_a_notice_expires_after_hold_and_is_logged_again_when_it_recurs():
    log = EventLog()
    notices = Notices(log, hold=1.0)
    notices.post("stall", "stalled")
    posted = time.monotonic()
    current: list[Condition] = []
    notices.report(posted + 0.5, current)
    assert [c.text for c in current] == ["stalled"]
    expired: list[Condition] = []
    notices.report(posted + 2.0, expired)
    assert expired == []
    notices.report(posted, expired)  # forgotten, not merely left out
    assert expired == []
    notices.post("stall", "stalled again")
    assert [text for _, _, text in log.since(0)] == ["stalled", "stalled again"]
