"""The shared-memory slots between the app and its loop process: a reader in one process
never sees a row half-written by another, and a row that does not match its checksum is
not handed out. A real second process writes through the same memfd."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from teleop_app.control import shared

WIDTH = 64  # wide enough that an unguarded copy would often catch a write half done
WRITER = f"""
import sys, time
import numpy as np
from teleop_app.control import shared
table = shared.SlotTable(int(sys.argv[1]), {{"row": {WIDTH}}})
end = time.monotonic() + float(sys.argv[2])
k = 0
while time.monotonic() < end:
    k += 1
    table["row"].write(np.full({WIDTH}, float(k)))
print(k)
"""


def test_a_reader_never_sees_a_row_half_written_by_another_process() -> None:
    table = shared.SlotTable.create({"row": WIDTH})
    assert table["row"].read() is None  # nothing written yet
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(table.fd), "1.5"],
                              pass_fds=(table.fd,), stdout=subprocess.PIPE, text=True)
    reads, last = 0, 0.0
    deadline = time.monotonic() + 10.0
    while writer.poll() is None and time.monotonic() < deadline:
        row = table["row"].read()
        if row is None:
            continue
        assert np.all(row == row[0]), f"torn row: {np.unique(row)}"
        assert row[0] >= last  # and never an older row after a newer one
        last = float(row[0])
        reads += 1
    written = int(writer.communicate(timeout=10)[0])
    table.close_fd()
    assert written > 1000 and reads > 1000, (written, reads)
    final = table["row"].read()
    assert final is not None and final[0] == written


def test_a_row_that_does_not_match_its_checksum_is_not_returned() -> None:
    table = shared.SlotTable.create({"a": 3})
    table["a"].write(np.array([1.0, 2.0, 3.0]))
    other = shared.SlotTable(table.fd, table.sizes)  # the other process's mapping
    assert np.array_equal(other["a"].read(), [1.0, 2.0, 3.0])
    # A store from a write that landed out of order on a weakly ordered CPU looks like this.
    view = np.frombuffer(other._map, dtype=np.float64)
    view[2] = 99.0
    assert other["a"].read() is None
    table["a"].write(np.array([4.0, 5.0, 6.0]))  # the next whole write reads again
    assert np.array_equal(other["a"].read(), [4.0, 5.0, 6.0])
