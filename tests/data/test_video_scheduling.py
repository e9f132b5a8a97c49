"""Encoding AV1 never leaves a process under real-time scheduling.

PyAV's AV1 encoder (SVT-AV1), run as root, puts the thread that opens it, and the threads it
starts, under SCHED_FIFO 99 and leaves them so; everything started from that thread later
inherits it. In this suite that was an in-process `export lerobot --codec av1` turning an
xdist worker into a FIFO-99 process: its later children (loop processes, training jobs,
Chromium) then starved the other worker's control loops (FIFO 10), and keyboard jogs, slider
moves and camera frames stopped reaching the arm in tests that had nothing to do with video.
Each case runs in a child process, so a regression cannot poison the test process itself.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# Prints the calling thread's policy, the real-time threads of the process and the policy
# of a child started afterwards, after encoding 4 AV1 frames with WRITER (ours or raw PyAV).
CHILD = r"""
import json, os, subprocess, sys, tempfile
import numpy as np

def realtime():
    rt = (os.SCHED_FIFO, os.SCHED_RR)
    return sorted(int(t) for t in os.listdir("/proc/self/task")
                  if os.sched_getscheduler(int(t)) in rt)

path = os.path.join(tempfile.mkdtemp(), "v.mp4")
frame = np.zeros((64, 64, 3), np.uint8)
if sys.argv[1] == "ours":
    from robograsp.data.export.video import VideoWriter
    writer = VideoWriter(path, 10, 64, 64, codec="av1")
    for _ in range(4):
        writer.write(frame)
    during = realtime()
    writer.close()
else:
    import av
    container = av.open(path, "w")
    stream = container.add_stream("libsvtav1", rate=10)
    stream.width, stream.height, stream.pix_fmt = 64, 64, "yuv420p"
    for _ in range(4):
        container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
    during = realtime()
    container.mux(stream.encode(None))
    container.close()
child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                       capture_output=True, text=True, check=True).stdout
print(json.dumps({"caller": os.sched_getscheduler(0), "during": during, "after": realtime(),
                  "child": int(child)}))
"""


def _encode(writer: str) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", CHILD, writer], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="no POSIX scheduling")
def test_encoding_av1_leaves_no_thread_and_no_child_real_time() -> None:
    raw = _encode("raw")
    if raw["caller"] == os.SCHED_OTHER and not raw["during"]:
        pytest.skip("SVT-AV1 does not raise its priority here (not root?): nothing to undo")
    # What PyAV alone does on this machine: the caller stays FIFO and so does its child.
    assert raw["caller"] == os.SCHED_FIFO and raw["child"] == os.SCHED_FIFO, raw

    ours = _encode("ours")
    assert ours == {"caller": os.SCHED_OTHER, "during": [], "after": [],
                    "child": os.SCHED_OTHER}, ours
