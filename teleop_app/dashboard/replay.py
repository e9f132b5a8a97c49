"""Replay of a saved episode in the dashboard: its camera frames and, when the episode was
recorded in the scene now loaded, the arm and objects in the 3D view."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.sim.twin import Twin

FrameSink = Callable[[dict[str, np.ndarray], mujoco.MjData | None, int, int], None]


class EpisodePlayer:
    """Plays one episode at its recorded rate on a background thread."""

    def __init__(self, path: Path, twin: Twin, sink: FrameSink) -> None:
        self.path = path
        self._twin = twin
        self._sink = sink
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self.error: str | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    @property
    def playing(self) -> bool:
        return self._thread.is_alive()

    def _pose_data(self, reader: EpisodeReader) -> tuple[mujoco.MjData, np.ndarray] | None:
        """A private MjData of the live model, if the episode's scene matches it."""
        meta = reader.meta
        twin = self._twin
        if (meta.task, meta.target, tuple(meta.object_names)) != (
                twin.task.name, twin.target, twin.objects):
            return None
        return mujoco.MjData(twin.model), reader.array(schema.OBJECT_POSES)

    def _run(self) -> None:
        try:
            with EpisodeReader(self.path) as reader:
                period = 1.0 / float(reader.meta.fps)
                qpos = reader.array(schema.QPOS)
                gripper = reader.array(schema.GRIPPER)[:, 0]
                posed = self._pose_data(reader)
                n = len(reader)
                for t in range(n):
                    if self._stop.is_set():
                        return
                    images = {c: reader.image(c, t) for c in reader.camera_names}
                    data = None
                    if posed is not None:
                        data, object_poses = posed
                        self._twin_pose(data, qpos[t], gripper[t], object_poses[t])
                    self._sink(images, data, t, n)
                    time.sleep(period)
        except Exception as exc:  # noqa: BLE001 - shown in the dashboard, never fatal
            self.error = str(exc)

    def _twin_pose(self, data: mujoco.MjData, q: np.ndarray, closure: float,
                   object_poses: np.ndarray) -> None:
        twin = self._twin
        m = twin.model
        spec = twin.robot
        for name, value in zip(spec.arm_joints, q):
            data.qpos[m.jnt_qposadr[m.joint(name).id]] = value
        g = spec.gripper
        for name in g.joints:
            data.qpos[m.jnt_qposadr[m.joint(name).id]] = (
                g.joint_open + closure * (g.joint_closed - g.joint_open))
        for name, pose in zip(twin.objects, object_poses):
            adr = m.jnt_qposadr[m.joint(f"{name}_free").id]
            data.qpos[adr:adr + 7] = pose
        mujoco.mj_kinematics(m, data)
