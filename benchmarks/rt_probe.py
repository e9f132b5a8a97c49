"""A reference for the control loop's timing: one thread alone in its own process, at the
loop's rate and scheduling, measuring only how late it wakes (`python -m
benchmarks.rt_probe --seconds 30 [--priority 10] [--hz 200]`; prints one JSON line).

Run beside the app, it tells what the machine does to any real-time thread (the kernel,
the VM's CPU steal) apart from what the app's own threads do to its loop (the GIL): a
late tick the probe also sees is the machine's.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from teleop_app.control.loop import MIN_SLEEP_S
from teleop_app.timing import FixedRate


def probe(seconds: float, hz: float = 200.0, priority: int = 10) -> dict[str, float | str]:
    scheduling = "normal"
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            scheduling = f"SCHED_FIFO {priority}"
        except (OSError, AttributeError) as exc:
            scheduling = f"normal ({exc})"
    # The loop's own schedule (same skipping, same minimum sleep), so the two compare.
    rate = FixedRate(hz, min_sleep=MIN_SLEEP_S if scheduling.startswith("SCHED_FIFO")
                     else 0.0)
    lateness: list[float] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        lateness.append(rate.lateness())
        rate.sleep()
    late = np.array(lateness) * 1000.0
    return {"scheduling": scheduling, "wakeups": float(len(late)),
            "late_ms_p50": float(np.percentile(late, 50)),
            "late_ms_p99": float(np.percentile(late, 99)), "late_ms_max": float(late.max()),
            "over_a_period_per_s": float((late > rate.period * 1000.0).sum() / seconds)}


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.rt_probe")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--hz", type=float, default=200.0)
    parser.add_argument("--priority", type=int, default=10)
    args = parser.parse_args()
    print(json.dumps(probe(args.seconds, args.hz, args.priority)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
