"""Robot specs: the one place that knows an arm's joint, actuator, site and geom names.

A spec is a small YAML file next to (or pointing at) an MJCF model. The twin, the IK
controller and the tasks only ever use names read from a spec, so any MJCF arm with a
parallel gripper works by writing one (see docs/robots.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import yaml

from robograsp.errors import RobotSpecError, unknown_choice

BUILTIN_SPECS = {"rg6": "rg6.yaml"}

# Tool-site axes a spec may name (the site's own frame in the MJCF).
AXES = {"x": (1, 0, 0), "+x": (1, 0, 0), "-x": (-1, 0, 0), "y": (0, 1, 0),
        "+y": (0, 1, 0), "-y": (0, -1, 0), "z": (0, 0, 1), "+z": (0, 0, 1),
        "-z": (0, 0, -1)}
# How far from straight down the tool may point at the home pose, and the closing axis
# from the base's y axis, before the spec is refused [deg]: every grasp is planned
# top-down with the fingers closing along base y.
HOME_TOLERANCE_DEG = 10.0

_KEYS = ("name", "mjcf", "arm_joints", "arm_actuators", "ee_site", "approach_axis",
         "closing_axis", "gripper", "home_qpos", "velocity_limits", "wrist_camera")
_GRIPPER_KEYS = ("actuators", "ctrl_open", "ctrl_closed", "joints", "joint_open",
                 "joint_closed", "pads", "max_opening")
_WRIST_KEYS = ("body", "pos", "xyaxes", "fovy")


@dataclass(frozen=True)
class GripperSpec:
    """A parallel-jaw gripper driven by one or more position actuators.

    actuators: driven together with the same control value.
    ctrl_open / ctrl_closed: actuator control at fully open / closed.
    joints, joint_open, joint_closed: joints whose mean position measures the opening.
    pads: the (left, right) finger geoms whose contacts define a grasp.
    max_opening: distance between the pads when fully open [m].
    """

    actuators: tuple[str, ...]
    ctrl_open: float
    ctrl_closed: float
    joints: tuple[str, ...]
    joint_open: float
    joint_closed: float
    pads: tuple[str, str]
    max_opening: float

    def ctrl(self, command: float) -> float:
        """Actuator control for a command in [0, 1] (0 = open, 1 = closed)."""
        c = min(max(command, 0.0), 1.0)
        return self.ctrl_open + c * (self.ctrl_closed - self.ctrl_open)

    def closure(self, joint_positions: list[float]) -> float:
        """Measured closure in [0, 1] from the gripper joints' positions."""
        mean = sum(joint_positions) / len(joint_positions)
        c = (mean - self.joint_open) / (self.joint_closed - self.joint_open)
        return min(max(c, 0.0), 1.0)


@dataclass(frozen=True)
class WristCameraMount:
    """Where the twin mounts its wrist camera: a body of the arm and a pose in that body.

    xyaxes follows MJCF: the camera's x and y axes in the body frame; it looks along -z.
    """

    body: str
    pos: tuple[float, float, float]
    xyaxes: tuple[float, float, float, float, float, float]
    fovy: float


@dataclass(frozen=True)
class RobotSpec:
    """Everything RoboGrasp needs to know about an arm. Poses are in the robot base frame."""

    name: str
    mjcf: Path
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    ee_site: str
    gripper: GripperSpec
    home_qpos: tuple[float, ...]
    velocity_limits: tuple[float, ...]
    wrist_camera: WristCameraMount | None
    source: Path | None = None
    # The tool site's own axes: the one pointing from the wrist out through the fingertips
    # (the approach direction), and the one the fingers close along. The defaults are the
    # RG6 site's (-z out of the hand, closing along y); a model's own pinch site often
    # approaches along +z.
    approach_axis: str = "-z"
    closing_axis: str = "y"

    def __post_init__(self) -> None:
        for field_name in ("approach_axis", "closing_axis"):
            if getattr(self, field_name) not in AXES:
                raise RobotSpecError(f"{self._where()}: {field_name!r} must be one of "
                                     f"{', '.join(AXES)}; got {getattr(self, field_name)!r}")
        if abs(np.dot(AXES[self.approach_axis], AXES[self.closing_axis])) > 0:
            raise RobotSpecError(f"{self._where()}: 'approach_axis' {self.approach_axis} and "
                                 f"'closing_axis' {self.closing_axis} must be different axes")
        n = len(self.arm_joints)
        for field_name in ("arm_actuators", "home_qpos", "velocity_limits"):
            if len(getattr(self, field_name)) != n:
                raise RobotSpecError(
                    f"{self._where()}: '{field_name}' has {len(getattr(self, field_name))} "
                    f"entries but 'arm_joints' has {n}"
                )
        if not self.mjcf.is_file():
            raise RobotSpecError(f"{self._where()}: 'mjcf' file not found: {self.mjcf}")

    def _where(self) -> str:
        return str(self.source) if self.source else f"robot spec {self.name!r}"

    @property
    def tool_down(self) -> np.ndarray:
        """The tool site's orientation (wxyz, base frame) for a top-down grasp: approach axis
        along -z of the base, fingers closing along base y. Identity for the RG6."""
        a = np.asarray(AXES[self.approach_axis], dtype=np.float64)
        c = np.asarray(AXES[self.closing_axis], dtype=np.float64)
        local = np.column_stack([a, c, np.cross(a, c)])
        world = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0],
                                 np.cross([0.0, 0.0, -1.0], [0.0, 1.0, 0.0])])
        rot = world @ local.T  # site frame -> base frame
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.reshape(9))
        return quat

    def check_home_points_down(self, model: mujoco.MjModel) -> None:
        """Refuse a spec whose named axes do not point down / along base y at the home
        pose: an arm whose tool site follows another convention would otherwise load and
        then drive its tool upwards in every episode."""
        data = mujoco.MjData(model)
        for joint, q in zip(self.arm_joints, self.home_qpos):
            data.qpos[model.jnt_qposadr[model.joint(joint).id]] = q
        mujoco.mj_kinematics(model, data)
        rot = data.site(self.ee_site).xmat.reshape(3, 3)
        approach = rot @ np.asarray(AXES[self.approach_axis], dtype=np.float64)
        closing = rot @ np.asarray(AXES[self.closing_axis], dtype=np.float64)
        off_down = np.degrees(np.arccos(np.clip(-approach[2], -1.0, 1.0)))
        off_y = np.degrees(np.arccos(np.clip(abs(closing[1]), 0.0, 1.0)))
        if off_down > HOME_TOLERANCE_DEG:
            down = [name for name, v in AXES.items() if len(name) == 2
                    and (rot @ np.asarray(v, dtype=np.float64))[2] < -0.9]
            raise RobotSpecError(
                f"{self._where()}: at home_qpos the tool's approach axis "
                f"({self.approach_axis} of site {self.ee_site!r}) points "
                f"{off_down:.0f} deg away from straight down (at most "
                f"{HOME_TOLERANCE_DEG:.0f}); "
                + (f"set 'approach_axis' to {down[0]}, the site axis that points down there"
                   if down else "no axis of the site points down there: fix home_qpos"))
        if off_y > HOME_TOLERANCE_DEG:
            along = [name for name, v in AXES.items() if len(name) == 2
                     and abs((rot @ np.asarray(v, dtype=np.float64))[1]) > 0.9]
            raise RobotSpecError(
                f"{self._where()}: at home_qpos the fingers close along "
                f"{self.closing_axis} of site {self.ee_site!r}, {off_y:.0f} deg away from "
                "the base's y axis; "
                + (f"set 'closing_axis' to {along[0]}, the site axis along base y there"
                   if along else "no axis of the site lies along base y: fix home_qpos"))

    def validate_against(self, model: mujoco.MjModel) -> None:
        """Check that every name in the spec exists in a compiled model."""
        checks: list[tuple[str, mujoco.mjtObj, tuple[str, ...]]] = [
            ("arm_joints", mujoco.mjtObj.mjOBJ_JOINT, self.arm_joints),
            ("arm_actuators", mujoco.mjtObj.mjOBJ_ACTUATOR, self.arm_actuators),
            ("ee_site", mujoco.mjtObj.mjOBJ_SITE, (self.ee_site,)),
            ("gripper.actuators", mujoco.mjtObj.mjOBJ_ACTUATOR, self.gripper.actuators),
            ("gripper.joints", mujoco.mjtObj.mjOBJ_JOINT, self.gripper.joints),
            ("gripper.pads", mujoco.mjtObj.mjOBJ_GEOM, self.gripper.pads),
        ]
        if self.wrist_camera is not None:
            checks.append(("wrist_camera.body", mujoco.mjtObj.mjOBJ_BODY, (self.wrist_camera.body,)))
        for field_name, obj_type, names in checks:
            available = [
                mujoco.mj_id2name(model, obj_type, i) for i in range(_count(model, obj_type))
            ]
            for name in names:
                if mujoco.mj_name2id(model, obj_type, name) < 0:
                    raise RobotSpecError(
                        f"{self._where()}: '{field_name}' names {name!r}, which is not in "
                        f"{self.mjcf.name}; available: {', '.join(a for a in available if a)}"
                    )


def _count(model: mujoco.MjModel, obj_type: mujoco.mjtObj) -> int:
    return {
        mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
        mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu,
        mujoco.mjtObj.mjOBJ_SITE: model.nsite,
        mujoco.mjtObj.mjOBJ_GEOM: model.ngeom,
        mujoco.mjtObj.mjOBJ_BODY: model.nbody,
    }[obj_type]


def _require(data: dict[str, Any], key: str, where: str, prefix: str = "") -> Any:
    if not isinstance(data, dict) or key not in data:
        raise RobotSpecError(f"{where}: missing field {prefix + key!r}")
    return data[key]


def _floats(value: Any, n: int | None, field_name: str, where: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise RobotSpecError(f"{where}: {field_name!r} must be a list of numbers") from exc
    if n is not None and len(out) != n:
        raise RobotSpecError(f"{where}: {field_name!r} must have {n} numbers, got {len(out)}")
    return out


def _known_keys(data: Any, valid: tuple[str, ...], where: str, prefix: str = "") -> None:
    """A misspelt or unsupported key is an error naming the valid ones, never ignored."""
    if not isinstance(data, dict):
        return
    unknown = [k for k in data if k not in valid]
    if unknown:
        raise RobotSpecError(f"{where}: unknown field(s) {', '.join(prefix + str(k) for k in unknown)}; "
                             f"valid: {', '.join(prefix + k for k in valid)}")


def parse_robot_spec(data: dict[str, Any], source: Path) -> RobotSpec:
    """Build a RobotSpec from parsed YAML; relative paths resolve against `source`'s folder."""
    where = str(source)
    if not isinstance(data, dict):
        raise RobotSpecError(f"{where}: expected a mapping at the top level")
    _known_keys(data, _KEYS, where)
    _known_keys(data.get("gripper"), _GRIPPER_KEYS, where, "gripper.")
    _known_keys(data.get("wrist_camera"), _WRIST_KEYS, where, "wrist_camera.")
    g = _require(data, "gripper", where)
    pads = tuple(str(p) for p in _require(g, "pads", where, "gripper."))
    if len(pads) != 2:
        raise RobotSpecError(f"{where}: 'gripper.pads' must name exactly two geoms (left, right)")
    gripper = GripperSpec(
        actuators=tuple(str(a) for a in _require(g, "actuators", where, "gripper.")),
        ctrl_open=float(_require(g, "ctrl_open", where, "gripper.")),
        ctrl_closed=float(_require(g, "ctrl_closed", where, "gripper.")),
        joints=tuple(str(j) for j in _require(g, "joints", where, "gripper.")),
        joint_open=float(_require(g, "joint_open", where, "gripper.")),
        joint_closed=float(_require(g, "joint_closed", where, "gripper.")),
        pads=(pads[0], pads[1]),
        max_opening=float(_require(g, "max_opening", where, "gripper.")),
    )
    wrist = None
    if data.get("wrist_camera"):
        w = data["wrist_camera"]
        pos = _floats(_require(w, "pos", where, "wrist_camera."), 3, "wrist_camera.pos", where)
        xy = _floats(_require(w, "xyaxes", where, "wrist_camera."), 6, "wrist_camera.xyaxes", where)
        wrist = WristCameraMount(
            body=str(_require(w, "body", where, "wrist_camera.")),
            pos=(pos[0], pos[1], pos[2]),
            xyaxes=(xy[0], xy[1], xy[2], xy[3], xy[4], xy[5]),
            fovy=float(w.get("fovy", 70.0)),
        )
    joints = tuple(str(j) for j in _require(data, "arm_joints", where))
    return RobotSpec(
        name=str(_require(data, "name", where)),
        mjcf=(source.parent / str(_require(data, "mjcf", where))).resolve(),
        arm_joints=joints,
        arm_actuators=tuple(str(a) for a in _require(data, "arm_actuators", where)),
        ee_site=str(_require(data, "ee_site", where)),
        gripper=gripper,
        home_qpos=_floats(_require(data, "home_qpos", where), None, "home_qpos", where),
        velocity_limits=_floats(
            data.get("velocity_limits", [2.0] * len(joints)), None, "velocity_limits", where
        ),
        wrist_camera=wrist,
        source=source,
        approach_axis=str(data.get("approach_axis", "-z")),
        closing_axis=str(data.get("closing_axis", "y")),
    )


def load_robot_spec(name_or_path: str | Path) -> RobotSpec:
    """Load a built-in spec by name ("rg6") or any spec YAML by path, and check it compiles."""
    text = str(name_or_path)
    if text in BUILTIN_SPECS:
        path = Path(str(resources.files("robograsp.sim") / "assets" / BUILTIN_SPECS[text]))
    else:
        path = Path(text)
        if path.suffix not in (".yaml", ".yml"):
            raise RobotSpecError(unknown_choice("robot", text, list(BUILTIN_SPECS)) +
                                 ", or a path to a robot spec .yaml")
    if not path.is_file():
        raise RobotSpecError(f"robot spec not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RobotSpecError(f"{path}: not valid YAML: {exc}") from exc
    spec = parse_robot_spec(data, path)
    try:
        model = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    except ValueError as exc:
        raise RobotSpecError(f"{path}: MJCF {spec.mjcf} does not compile: {exc}") from exc
    spec.validate_against(model)
    spec.check_home_points_down(model)
    return spec
