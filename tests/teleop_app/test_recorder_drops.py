"""A frame the recorder cannot take is counted, shown and stored, never silently lost.

The real recorder with its writer process, fed the twin's real snapshots much faster than
the writer can encode them (the camera thread never waits on the writer): the bounded
queue turns the excess away, `status().dropped` counts it (the dashboard's "dropped"
figure), and the saved episode's `dropped_frames` attr says how many, with every frame
that was accepted in the file."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from robograsp.actions import ACTION_LAYOUT
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.reader import EpisodeReader
from robograsp.sim.observe import observe
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import placement_rng
from teleop_app.recording.recorder import QUEUE_STEPS, Recorder


def test_frames_the_full_queue_turns_away_are_counted_and_stored(tmp_path: Path) -> None:
    task = get_task("pick_big")
    twin = Twin(load_robot_spec("rg6"), task, None,
                task.placement(None, None, placement_rng("demo", 0, 0)),
                SceneConfig(image_width=160, image_height=120))
    snapshot = observe(twin)
    cameras = {c: CameraInfo(c, 160, 120, twin.intrinsics(c)) for c in twin.cameras}
    meta = EpisodeMeta(task=task.name, target=twin.target, robot=twin.robot.name,
                       source="teleop", fps=30.0, class_names=task.class_names,
                       action_layout=ACTION_LAYOUT, joint_names=twin.robot.arm_joints,
                       object_names=twin.objects, prompt_box=None, seed=0)
    recorder = Recorder(tmp_path, action=lambda: np.array([0.4, 0.0, 0.3, 0.0]))
    try:
        recorder.start(meta, cameras)
        sent = 8 * QUEUE_STEPS
        start = time.monotonic()
        for i in range(sent):  # a camera far faster than the writer (no waiting here)
            recorder.on_snapshot(replace(snapshot, timestamp=i / 30.0))
        fed_in = time.monotonic() - start
        status = recorder.status()
        assert status.dropped > 0, (
            f"{sent} snapshots in {fed_in:.3f} s and none dropped: the queue never filled")
        assert status.dropped <= sent - QUEUE_STEPS, status  # a full queue's worth taken
        episode = recorder.stop()
        assert episode is not None
        recorder.save(episode, False)
        path = recorder.wait(episode, 60.0)
        assert path is not None, recorder.error
        with EpisodeReader(path) as reader:
            stored = int(reader.meta.extras["dropped_frames"])
            frames = len(reader)
            stamps = reader.array("timestamps")
        assert stored == status.dropped, (stored, status)
        assert frames == sent - stored, (frames, sent, stored)
        assert np.all(np.diff(stamps) > 0)  # the accepted frames, in order
    finally:
        recorder.close()
