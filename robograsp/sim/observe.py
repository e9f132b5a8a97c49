"""One control step's observation of the twin, in the episode schema's layout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robograsp.geometry import FloatArray
from robograsp.sim.scene import FRONT_CAMERA
from robograsp.sim.twin import Twin


@dataclass(frozen=True)
class Observation:
    """What the recorder stores per step (shapes as in robograsp.data.schema)."""

    images: dict[str, np.ndarray]
    extrinsics: dict[str, FloatArray]
    qpos: FloatArray
    ee_pose: FloatArray
    gripper: float
    grasp_box: FloatArray
    object_boxes: FloatArray
    object_poses: FloatArray
    timestamp: float
    grasp_obb: FloatArray
    object_obbs: FloatArray

    def as_step(self) -> dict[str, object]:
        """Keyword arguments of EpisodeWriter.add_step (add `action=`; the writer opened
        with obbs=True)."""
        return {
            "images": self.images, "extrinsics": self.extrinsics, "qpos": self.qpos,
            "ee_pose": self.ee_pose, "gripper": self.gripper, "grasp_box": self.grasp_box,
            "object_boxes": self.object_boxes, "object_poses": self.object_poses,
            "timestamp": self.timestamp, "grasp_obb": self.grasp_obb,
            "object_obbs": self.object_obbs,
        }


def observe(twin: Twin, render: bool = True, box_camera: str = FRONT_CAMERA) -> Observation:
    """Read the twin; grasp boxes are projected into `box_camera` (the front camera)."""
    boxes = np.stack([twin.grasp_box(n, box_camera) for n in twin.objects])
    obbs = np.stack([twin.grasp_obb(n, box_camera) for n in twin.objects])
    target = twin.objects.index(twin.target)
    return Observation(
        images={c: twin.render(c) for c in twin.cameras} if render else {},
        extrinsics={c: twin.extrinsics(c) for c in twin.cameras},
        qpos=twin.arm_qpos(),
        ee_pose=twin.ee_pose().as_array(),
        gripper=twin.gripper_closure(),
        grasp_box=boxes[target],
        object_boxes=boxes,
        object_poses=np.stack([twin.object_pose(n).as_array() for n in twin.objects]),
        timestamp=twin.time,
        grasp_obb=obbs[target],
        object_obbs=obbs,
    )
