"""A reference for the control loop's timing: one thread alone in its own process, at the
loop's rate and scheduling, measuring only how late it wakes (`python -m
benchmarks.rt_probe --seconds 30 [--priority 10] [--hz 200] [--stall-ms 10]`; prints one
JSON line).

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


def probe(seconds: float, hz: float = 200.0, priority: int = 10,
          stall_ms: float | None = None) -> dict[str, object]:
    """stall_ms: also list every wake-up later than this, as [time.monotonic(), late ms]
    (the clock is system-wide, so another process can line them up with its events)."""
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
    stalls: list[list[float]] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        late = rate.lateness()
        lateness.append(late)
        if stall_ms is not None and late * 1000.0 > stall_ms:
            stalls.append([time.monotonic(), late * 1000.0])
        rate.sleep()
    late = np.array(lateness) * 1000.0
    return {"scheduling": scheduling, "wakeups": float(len(late)),
            "late_ms_p50": float(np.percentile(late, 50)),
            "late_ms_p99": float(np.percentile(late, 99)), "late_ms_max": float(late.max()),
            "over_a_period_per_s": float((late > rate.period * 1000.0).sum() / seconds),
            "skipped": float(rate.skipped), "stalls": stalls}


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.rt_probe")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--hz", type=float, default=200.0)
    parser.add_argument("--priority", type=int, default=10)
    parser.add_argument("--stall-ms", type=float, default=None,
                        help="list each wake-up later than this [ms] with its time")
    args = parser.parse_args()
    print(json.dumps(probe(args.seconds, args.hz, args.priority, args.stall_ms)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
