"""The episode writer in its own process: the same file as in-process, the same errors, and a
writer process that dies costs only its own episode."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from robograsp.data import schema
from robograsp.data.check import check_dataset
from robograsp.data.reader import EpisodeReader
from robograsp.data.writer_process import WriterProcess, WriterProcessError
from robograsp.errors import RoboGraspError
from tests.data.test_episode_roundtrip import make_cameras, make_meta, make_step


@pytest.fixture
def process() -> Iterator[WriterProcess]:
    proc = WriterProcess()
    proc.start()
    yield proc
    proc.close()


def test_an_episode_written_in_the_child_reads_back(tmp_path: Path,
                                                   process: WriterProcess) -> None:
    cams = make_cameras()
    writer = process.open(tmp_path, make_meta(), cams)
    assert writer.path.name.endswith(schema.PARTIAL_SUFFIX) and writer.path.exists()
    steps = [make_step(t, cams) for t in range(4)]
    for step in steps:
        writer.add_step(**step)
    with pytest.raises(RoboGraspError, match="timestamp"):  # the child's checks, verbatim
        writer.add_step(**{**make_step(0, cams), "timestamp": -1.0})
    path = writer.save(success=True, extra_attrs={"grasp_attempts": 1})
    assert path.suffix == schema.FILE_SUFFIX and len(writer) == 4
    with EpisodeReader(path) as r:
        assert r.meta.success and len(r) == 4 and r.meta.extras["grasp_attempts"] == 1
        np.testing.assert_allclose(r.array(schema.QPOS), [s["qpos"] for s in steps])
    assert check_dataset(tmp_path).ok


def test_a_dead_writer_process_costs_only_its_episode(tmp_path: Path,
                                                     process: WriterProcess) -> None:
    cams = make_cameras()
    first = process.open(tmp_path, make_meta(), cams)
    first.add_step(**make_step(0, cams))
    saved = first.save(success=True)
    doomed = process.open(tmp_path, make_meta(), cams)
    doomed.add_step(**make_step(0, cams))
    old_pid = process.pid
    assert old_pid is not None
    os.kill(old_pid, signal.SIGKILL)  # what a segfault in HDF5 looks like from here
    time.sleep(0.2)
    with pytest.raises(WriterProcessError, match="died"):
        doomed.add_step(**make_step(1, cams))
    doomed.discard()
    assert not doomed.path.exists()  # its partial is gone, not left to look like data
    again = process.open(tmp_path, make_meta(), cams)  # a fresh child takes over
    assert process.pid != old_pid
    again.add_step(**make_step(0, cams))
    second = again.save(success=False)
    report = check_dataset(tmp_path)
    assert report.ok and sorted(report.good) == sorted([saved, second])
