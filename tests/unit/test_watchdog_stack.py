"""The watchdog says where a stalled control loop was: the stack of the thread that started it."""

from __future__ import annotations

import threading
import time

from offboard.stream import Watchdog


def _a_blocking_call_in_the_control_loop(seconds: float) -> None:
    time.sleep(seconds)


def test_when_it_fires_it_records_the_watched_threads_stack():
    fired = threading.Event()
    wd = Watchdog(0.2, lambda reason: fired.set(), period_s=0.02)
    wd.start()
    try:
        _a_blocking_call_in_the_control_loop(0.6)
        assert fired.wait(2.0)
    finally:
        wd.stop()
    assert wd.fired and wd.stalled_stack is not None
    assert "_a_blocking_call_in_the_control_loop" in wd.stalled_stack


def test_a_loop_that_keeps_kicking_is_not_fired_and_has_no_stack():
    wd = Watchdog(0.3, lambda reason: None, period_s=0.02)
    wd.start()
    try:
        for _ in range(10):
            time.sleep(0.02)
            wd.kick("tick")
    finally:
        wd.stop()
    assert not wd.fired and wd.stalled_stack is None
