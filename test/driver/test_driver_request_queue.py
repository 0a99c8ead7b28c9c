"""The hand-over of requests to the control thread (assembler_ros.driver.request_queue)."""

import concurrent.futures
import threading
import time

import pytest

from assembler_ros.driver.request_queue import PENDING, RequestQueue, Result

WAIT = 5.0  # s, far beyond any of these hand-overs


@pytest.fixture
def caller():
    """``caller(fn)``: run ``fn()`` on another thread (as a ROS callback would); a Future."""
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=2)
    yield pool.submit
    pool.shutdown(wait=True)


def arrived(requests: RequestQueue) -> None:
    """Wait until a caller's request is queued."""
    deadline = time.monotonic() + WAIT
    while not requests._queue.qsize() and time.monotonic() < deadline:
        time.sleep(0.001)


def served(requests: RequestQueue, now: float = 1.0) -> None:
    """Serve the request a caller is queuing (control thread side)."""
    arrived(requests)
    requests.serve(now)


def test_the_handler_runs_on_the_serving_thread_and_the_answer_waits_for_deliver(caller):
    requests = RequestQueue()
    seen = []

    def handler(now, x):
        seen.append((now, x, threading.current_thread()))
        return Result(True, "done")

    answer = caller(lambda: requests.call(handler, (7,), WAIT, WAIT))
    served(requests, now=3.5)
    assert seen == [(3.5, 7, threading.current_thread())]
    time.sleep(0.05)
    assert not answer.done()  # answered only once the cycle's snapshot is out
    requests.deliver()
    assert answer.result(WAIT) == Result(True, "done")


def test_a_failing_handler_answers_its_error_and_the_next_still_runs(caller):
    requests = RequestQueue()
    first = caller(lambda: requests.call(lambda now: 1 / 0, (), WAIT, WAIT))
    served(requests)
    second = caller(lambda: requests.call(lambda now: Result(True, "fine"), (), WAIT, WAIT))
    served(requests)
    requests.deliver()
    bad = first.result(WAIT)
    assert not bad.ok and bad.message.startswith("internal error: ZeroDivisionError")
    assert second.result(WAIT).ok


def test_a_pending_handler_answers_later_through_its_future(caller):
    requests = RequestQueue()
    fut = concurrent.futures.Future()
    kept = []

    def handler(now, f):
        kept.append(f)
        return PENDING

    answer = caller(lambda: requests.call(handler, (fut,), WAIT, WAIT, fut))
    served(requests)
    requests.deliver()
    time.sleep(0.05)
    assert kept == [fut] and not answer.done()
    requests.answer(kept[0], Result(False, "not confirmed"))
    requests.deliver()
    assert answer.result(WAIT) == Result(False, "not confirmed")


def test_a_request_not_started_in_time_is_cancelled_and_never_runs():
    requests = RequestQueue()
    ran = []
    late = requests.call(lambda now: ran.append(now) or Result(True, "late"), (), 0.01, WAIT)
    assert late == Result(False, "the control loop did not answer in time")
    requests.serve(1.0)
    requests.deliver()
    assert ran == []


def test_a_request_already_running_at_the_timeout_is_waited_for(caller):
    requests = RequestQueue()

    def slow(now):
        time.sleep(0.6)
        return Result(True, "slow")

    answer = caller(lambda: requests.call(slow, (), 0.3, WAIT))
    served(requests)
    requests.deliver()
    assert answer.result(WAIT) == Result(True, "slow")


def test_close_delivers_the_answers_and_fails_what_is_still_queued(caller):
    requests = RequestQueue()
    answered = caller(lambda: requests.call(lambda now: Result(True, "answered"), (), WAIT, WAIT))
    served(requests)
    queued = caller(lambda: requests.call(lambda now: pytest.fail("ran"), (), WAIT, WAIT))
    arrived(requests)
    requests.close("the driver closed")
    assert answered.result(WAIT) == Result(True, "answered")
    assert queued.result(WAIT) == Result(False, "the driver closed")
