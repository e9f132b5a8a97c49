"""The HDF5 episode schema: the one contract the recorder, datasets, detector, policies and
evaluation share. Writer (`writer.py`) and reader (`reader.py`) both import it; nothing else
spells a dataset path or attribute name.

One file per episode. Layout (T = number of control steps, N = arm joints, K = objects):

attrs (file root)
    format       "robograsp-episode"
    version      int, one of READABLE_VERSIONS; written as VERSION
    task         task name, e.g. "pick_cup"
    target       target object name, e.g. "grey_mug"
    robot        robot spec name
    source       "teleop" | "expert" | "policy"
    fps          control / recording rate [Hz]
    success      bool, the task-success verdict (lifted >= 10 cm and held >= 1 s)
    created      ISO-8601 UTC time the episode started
    cameras      JSON list of camera names
    class_names  JSON list; grasp-box class ids index into it (the task's object names)
    action_layout JSON list naming each action column, e.g. ["x", "y", "z", "gripper"]
    joint_names  JSON list of the N arm joints in qpos order
    object_names JSON list of the K objects in object_boxes / object_poses order
    prompt_box   float[6], only for prompted tasks (see GRASP_BOX_FIELDS)
    seed, placement, grasp_attempts, grasp_successes   ints, optional

/observations/images/<camera>   vlen uint8 (T,), one JPEG per step (attr encoding="jpeg",
                                height, width); the reader always yields (H, W, 3) uint8 RGB
/observations/camera_intrinsics/<camera>  float64 (3, 3) pinhole K [px]
/observations/camera_extrinsics/<camera>  float64 (T, 4, 4) camera-to-base transform, MuJoCo
                                camera convention (looks along -z, y up) [m]
/observations/qpos          float64 (T, N) arm joint positions [rad or m]
/observations/ee_pose       float64 (T, 7) tool site in the robot base frame: x, y, z [m],
                            qw, qx, qy, qz
/observations/gripper       float64 (T, 1) measured opening, 0 = open, 1 = closed
/observations/grasp_box     float64 (T, 6) the target's grasp box (GRASP_BOX_FIELDS)
/observations/object_boxes  float64 (T, K, 6) every object's grasp box
/observations/object_poses  float64 (T, K, 7) every object's pose in the base frame
/observations/grasp_box_pred float64 (T, 6) optional: the detector's box per step (class ids
                            in class_names), from `detector label` or the app's live detector
/observations/grasp_obb     float64 (T, 7) optional (version 2): the target's oriented grasp
                            box (OBB_FIELDS)
/observations/object_obbs   float64 (T, K, 7) optional (version 2): every object's oriented box
/observations/grasp_obb_pred float64 (T, 7) optional (version 2): an oriented detector's box
                            per step, from `detector label` or the app's live detector
                            (grasp_box_pred is then the axis-aligned box around it)
/action                     float64 (T, A) commanded action, columns per action_layout
/action_human               float64 (T,) optional, in source="policy" episodes: 1 where the
                            operator had taken over (the step's action is human), 0 where
                            the policy commanded it
/timestamps                 float64 (T,) seconds since the episode started
"""

from __future__ import annotations

from typing import Final

FORMAT: Final = "robograsp-episode"
# Version 2 added the optional oriented boxes (GRASP_OBB, OBJECT_OBBS, GRASP_OBB_PRED); a
# version-1 file is a version-2 file without them, so both are read.
VERSION: Final = 2
READABLE_VERSIONS: Final = (1, 2)
FILE_SUFFIX: Final = ".hdf5"
# Episodes being written carry this suffix until they are complete and renamed.
PARTIAL_SUFFIX: Final = ".partial"

SOURCES: Final = ("teleop", "expert", "policy")

# A grasp box: class id (index into class_names), centre and size normalised to [0, 1] by the
# image width / height, and a confidence; confidence 0 means "no box" (the rest is ignored).
GRASP_BOX_FIELDS: Final = ("class_id", "cx", "cy", "w", "h", "confidence")
NO_BOX: Final = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
# An oriented grasp box (robograsp/tasks/grasp_box.py): class id, centre normalised as above,
# side lengths divided by the image width (one scale for both, so the angle means the same
# in pixels), w >= h, the long side's angle in [0, pi) rad from the image's u axis towards v
# (Ultralytics' xywhr), and a confidence (0 = no box).
OBB_FIELDS: Final = ("class_id", "cx", "cy", "w", "h", "angle", "confidence")
NO_OBB: Final = (0.0,) * 7
# Loose bounds of a stored oriented box, in the units above: a grasp box may reach past the
# image's edge, but a centre outside these or a side over twice the image width is no box.
OBB_CENTRE_BOUNDS: Final = (-0.5, 1.5)
OBB_SIDE_BOUNDS: Final = (0.0, 2.0)

REQUIRED_ATTRS: Final = (
    "format",
    "version",
    "task",
    "target",
    "robot",
    "source",
    "fps",
    "success",
    "created",
    "cameras",
    "class_names",
    "action_layout",
    "joint_names",
    "object_names",
)
# Attributes stored as JSON strings (HDF5 has no portable list-of-strings attribute).
JSON_ATTRS: Final = ("cameras", "class_names", "action_layout", "joint_names", "object_names")

IMAGES: Final = "observations/images"
INTRINSICS: Final = "observations/camera_intrinsics"
EXTRINSICS: Final = "observations/camera_extrinsics"
QPOS: Final = "observations/qpos"
EE_POSE: Final = "observations/ee_pose"
GRIPPER: Final = "observations/gripper"
GRASP_BOX: Final = "observations/grasp_box"
GRASP_BOX_PRED: Final = "observations/grasp_box_pred"  # written by the detector, optional
OBJECT_BOXES: Final = "observations/object_boxes"
OBJECT_POSES: Final = "observations/object_poses"
GRASP_OBB: Final = "observations/grasp_obb"  # version 2, optional
OBJECT_OBBS: Final = "observations/object_obbs"  # version 2, optional
GRASP_OBB_PRED: Final = "observations/grasp_obb_pred"  # version 2, optional, the detector's
ACTION: Final = "action"
ACTION_HUMAN: Final = "action_human"  # policy runs with take-over, optional
TIMESTAMPS: Final = "timestamps"

IMAGE_ENCODING: Final = "jpeg"
JPEG_QUALITY: Final = 90

# Files are untrusted input. The reader refuses, before reading it, any dataset (or HDF5
# chunk) that would take more memory than this; frames are limited by `image_guard`
# (MAX_ENCODED_BYTES, MAX_DECODED_BYTES). 128 MiB holds (T, K, 7) object poses of 10 objects
# for 6 h at 10 Hz, and leaves room for the checker's temporaries inside ~256 MB.
MAX_DATASET_BYTES: Final = 128 * 2**20

# Per-step arrays: name -> trailing shape, with symbols resolved from the attrs at check time
# ("N" = len(joint_names), "K" = len(object_names), "A" = len(action_layout)).
STEP_ARRAYS: Final[dict[str, tuple[int | str, ...]]] = {
    QPOS: ("N",),
    EE_POSE: (7,),
    GRIPPER: (1,),
    GRASP_BOX: (6,),
    OBJECT_BOXES: ("K", 6),
    OBJECT_POSES: ("K", 7),
    ACTION: ("A",),
    TIMESTAMPS: (),
}

# Per-step arrays an episode may have or not (symbols as in STEP_ARRAYS): the writer creates
# them on request, the reader and the checker check those present.
OPTIONAL_STEP_ARRAYS: Final[dict[str, tuple[int | str, ...]]] = {
    GRASP_BOX_PRED: (6,),
    ACTION_HUMAN: (),
    GRASP_OBB: (7,),
    OBJECT_OBBS: ("K", 7),
    GRASP_OBB_PRED: (7,),
}
