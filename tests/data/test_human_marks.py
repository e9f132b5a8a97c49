"""Per-step human marks of policy runs (/action_human): optional, written exactly when asked,
checked as 0/1."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from robograsp.data import schema
from robograsp.data.check import check_episode
from robograsp.data.reader import EpisodeReader
from robograsp.data.writer import EpisodeWriter
from robograsp.errors import EpisodeError
from tests.data.test_episode_roundtrip import make_cameras, make_meta, make_step


def test_human_marks_round_trip_and_are_checked(tmp_path: Path) -> None:
    cams = make_cameras()
    writer = EpisodeWriter(tmp_path, make_meta(source="policy"), cams, human_marks=True)
    marks = [False, True, True, False]
    for t, human in enumerate(marks):
        writer.add_step(**make_step(t, cams), human=human)
    with pytest.raises(EpisodeError, match="human"):
        writer.add_step(**make_step(4, cams))  # a mark is required on every step
    path = writer.save(success=False)
    with EpisodeReader(path) as r:
        np.testing.assert_array_equal(r.array(schema.ACTION_HUMAN), [0, 1, 1, 0])
    assert check_episode(path) == []
    with h5py.File(path, "r+") as f:
        f[schema.ACTION_HUMAN][2] = 0.5
    assert any("neither 0 nor 1" in p for p in check_episode(path))
    plain = EpisodeWriter(tmp_path, make_meta(), cams)
    with pytest.raises(EpisodeError, match="human"):
        plain.add_step(**make_step(0, cams), human=True)
    plain.discard()
