"""The control loop asks for SCHED_FIFO and says what it got; bad priorities are refused."""

from __future__ import annotations

import os
import threading
import time

import pytest

from robograsp.errors import ConfigError
from teleop_app.app import TeleopApp
from teleop_app.control.loop import LoopConfig, set_realtime


def test_out_of_range_priorities_are_refused_naming_the_option() -> None:
    for bad in (-1, 100):
        with pytest.raises(ConfigError, match="--loop-priority"):
            LoopConfig(realtime_priority=bad)


def test_set_realtime_reports_what_the_thread_runs_under() -> None:
    assert set_realtime(0) == "normal"
    here = os.sched_getscheduler(0)
    box: list[str] = []
    # On a thread of its own: the policy sticks to the thread that asked for it.
    worker = threading.Thread(target=lambda: box.append(set_realtime(5)))
    worker.start()
    worker.join()
    got = box[0]
    if got == "SCHED_FIFO 5":
        assert os.sched_getscheduler(0) == here  # this thread is untouched
    else:
        assert got.startswith("normal (SCHED_FIFO 5 refused") and "CAP_SYS_NICE" in got


def test_the_app_status_says_how_the_loop_is_scheduled(app: TeleopApp) -> None:
    deadline = time.monotonic() + 5.0
    while app.status()["loop_scheduling"] == "not started" and time.monotonic() < deadline:
        time.sleep(0.01)  # the loop thread sets it as it starts
    s = app.status()["loop_scheduling"]
    assert s == "SCHED_FIFO 10" or s.startswith("normal (SCHED_FIFO 10 refused"), s


def test_start_up_heap_is_left_out_of_full_collections(app: TeleopApp) -> None:
    """A full collection over everything start-up built held the GIL for 160-180 ms;
    after start that heap is frozen, and status reports what full collections still cost."""
    import gc

    assert gc.get_freeze_count() > 10_000  # models, MuJoCo, servers: all frozen
    before = app.status()["gc_full_collections"]
    gc.collect()
    s = app.status()
    assert s["gc_full_collections"] == before + 1 and s["gc_full_pause_ms_last"] > 0.0
    assert s["gc_full_pause_ms_max"] >= s["gc_full_pause_ms_last"]
