"""The MuJoCo twin: one task scene, stepped at the physics rate, rendered on demand.

The twin takes joint-position targets and a gripper command, exactly what a real arm driver
takes, and reports what a driver and a camera would: joint positions, the tool pose, the
gripper closure and images. It also exposes ground truth (object poses, contacts) that only
a simulator has, for the tasks' scoring and the scripted experts.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray, Pose, yaw_quat
from robograsp.sim.gl_compat import before_first_gl_context
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import FRONT_CAMERA, WRIST_CAMERA, SceneConfig, build_scene
from robograsp.tasks.grasp_box import box_from_points, intrinsics_from_fovy, obb_from_points
from robograsp.tasks.spec import Appearance, Placement, TaskSpec


class Twin:
    """Physics and cameras of one (robot, task, target) scene.

    Joint commands are held between calls (zero-order hold), as position-controlled
    servos do. Rendering is lazy so that runs without cameras never touch OpenGL.
    """

    def __init__(self, robot: RobotSpec, task: TaskSpec, target: str | None,
                 placement: Placement, config: SceneConfig | None = None) -> None:
        self.robot = robot
        self.task = task
        self.target = task.target(target).name
        self.config = config or SceneConfig()
        self.model = build_scene(robot, task, self.target, placement, self.config)
        robot.validate_against(self.model)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in robot.arm_joints])
        self._arm_act = np.array([m.actuator(a).id for a in robot.arm_actuators])
        self._grip_act = np.array([m.actuator(a).id for a in robot.gripper.actuators])
        self._grip_qadr = np.array(
            [m.jnt_qposadr[m.joint(j).id] for j in robot.gripper.joints])
        self._ee_site = m.site(robot.ee_site).id
        self._pads = tuple(m.geom(p).id for p in robot.gripper.pads)
        self.objects = tuple(task.target(self.target).present)
        self._obj_body = {n: m.body(n).id for n in self.objects}
        self._obj_qadr = {n: m.jnt_qposadr[m.joint(f"{n}_free").id] for n in self.objects}
        self.cameras = tuple(c for c in (FRONT_CAMERA, WRIST_CAMERA)
                             if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, c) >= 0)
        self._renderer: mujoco.Renderer | None = None
        # The looks as built, restored at every reset before an episode's appearance.
        self._light0 = m.light_diffuse.copy()
        self._rgba0 = m.geom_rgba.copy()
        self._table = m.geom("table").id
        self._obj_geoms = {n: np.flatnonzero(m.geom_bodyid == self._obj_body[n])
                           for n in self.objects}
        self.reset(placement)

    # --- lifecycle -------------------------------------------------------------------
    def reset(self, placement: Placement, q_arm: FloatArray | None = None) -> None:
        """Put the arm at `q_arm` (default: home), open the gripper, place the objects, and
        give the scene the placement's appearance (or the built one)."""
        self._apply_appearance(placement.appearance)
        mujoco.mj_resetData(self.model, self.data)
        q = np.asarray(self.robot.home_qpos if q_arm is None else q_arm, dtype=np.float64)
        self.data.qpos[self._arm_qadr] = q
        self.data.qpos[self._grip_qadr] = self.robot.gripper.joint_open
        for name in self.objects:
            x, y = placement.positions[name]
            adr = self._obj_qadr[name]
            self.data.qpos[adr:adr + 7] = [x, y, 0.0005, *yaw_quat(placement.yaw(name))]
        self.command(q, 0.0)
        mujoco.mj_forward(self.model, self.data)
        self.step(0.2)  # let objects settle onto the table before anything is recorded
        self.data.time = 0.0

    def _apply_appearance(self, looks: Appearance | None) -> None:
        m = self.model
        m.light_diffuse[:] = self._light0
        m.geom_rgba[:] = self._rgba0
        if looks is None:
            return
        m.light_diffuse[:] = np.clip(self._light0 * looks.light, 0.0, 1.0)
        m.geom_rgba[self._table, :3] = looks.table
        for name, tint in looks.tints.items():
            ids = self._obj_geoms[name]
            m.geom_rgba[ids, :3] = np.clip(self._rgba0[ids, :3] * np.asarray(tint), 0.0, 1.0)

    def view(self) -> "Twin":
        """A copy sharing the model, with its own MjData and renderer.

        Threads that render or score (the app's camera rig) work on a view refreshed with
        `copy_state_from`, so the physics thread is blocked only for the copy (microseconds),
        never for a render.
        """
        other = copy.copy(self)
        other.data = mujoco.MjData(self.model)
        other._renderer = None
        other.copy_state_from(self)
        return other

    def copy_state_from(self, other: "Twin") -> None:
        """Overwrite this twin's state with another's (same model)."""
        mujoco.mj_copyData(self.data, self.model, other.data)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> "Twin":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- commands and stepping ----------------------------------------------------------
    def command(self, q_arm: FloatArray, gripper: float) -> None:
        """Set joint-position targets (N,) [rad] and the gripper command (0 open, 1 closed)."""
        q = np.asarray(q_arm, dtype=np.float64)
        if q.shape != (len(self._arm_act),) or not np.all(np.isfinite(q)):
            raise ConfigError(f"arm command must be {len(self._arm_act)} finite values, got {q}")
        self.data.ctrl[self._arm_act] = q
        self.data.ctrl[self._grip_act] = self.robot.gripper.ctrl(float(gripper))

    def step(self, duration: float) -> None:
        """Advance the physics by `duration` [s] (rounded to whole physics steps)."""
        n = max(1, int(round(duration / self.model.opt.timestep)))
        mujoco.mj_step(self.model, self.data, nstep=n)

    @property
    def time(self) -> float:
        """Seconds since the last reset."""
        return float(self.data.time)

    # --- what a robot driver reports ----------------------------------------------------
    def arm_qpos(self) -> FloatArray:
        return self.data.qpos[self._arm_qadr].copy()

    def gripper_closure(self) -> float:
        """Measured closure, 0 = open, 1 = closed."""
        return self.robot.gripper.closure(list(self.data.qpos[self._grip_qadr]))

    def ee_pose(self) -> Pose:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self._ee_site])
        return Pose.make(self.data.site_xpos[self._ee_site], quat)

    # --- ground truth -------------------------------------------------------------------
    def object_pose(self, name: str) -> Pose:
        body = self._obj_body[name]
        return Pose.make(self.data.xpos[body], self.data.xquat[body])

    def pad_contacts(self, name: str) -> tuple[list[FloatArray], list[FloatArray]]:
        """World contact points between each pad (left, right) and object `name`."""
        body = self._obj_body[name]
        points: tuple[list[FloatArray], list[FloatArray]] = ([], [])
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            for side, pad in enumerate(self._pads):
                if pad in (g1, g2) and self.model.geom_bodyid[g2 if g1 == pad else g1] == body:
                    points[side].append(c.pos.copy())
        return points

    # --- cameras ------------------------------------------------------------------------
    def render(self, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB image from a camera (about 4-6 ms a frame on CPU Mesa, no MSAA)."""
        if camera not in self.cameras:
            raise ConfigError(f"unknown camera {camera!r}; valid: {', '.join(self.cameras)}")
        if self._renderer is None:
            before_first_gl_context()
            self._renderer = mujoco.Renderer(
                self.model, self.config.image_height, self.config.image_width)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render().copy()

    def intrinsics(self, camera: str) -> FloatArray:
        fovy = float(self.model.cam_fovy[self.model.camera(camera).id])
        return intrinsics_from_fovy(fovy, self.config.image_width, self.config.image_height)

    def extrinsics(self, camera: str) -> FloatArray:
        """(4, 4) camera-to-base transform (MuJoCo camera frame: looks along -z, y up)."""
        cam = self.model.camera(camera).id
        out = np.eye(4)
        out[:3, :3] = self.data.cam_xmat[cam].reshape(3, 3)
        out[:3, 3] = self.data.cam_xpos[cam]
        return out

    def _region_points(self, name: str) -> FloatArray:
        """The corners of object `name`'s grasp region in the base frame."""
        corners = self.task.object(name).region.corners()
        pose = self.object_pose(name)
        return corners @ pose.matrix()[:3, :3].T + pose.pos

    def grasp_box(self, name: str, camera: str = FRONT_CAMERA) -> FloatArray:
        """(6,) ground-truth grasp box of object `name` in `camera` (class = task class id)."""
        return box_from_points(self._region_points(name), self.intrinsics(camera),
                               self.extrinsics(camera), self.config.image_width,
                               self.config.image_height, self.task.class_names.index(name))

    def grasp_obb(self, name: str, camera: str = FRONT_CAMERA) -> FloatArray:
        """(7,) ground-truth oriented grasp box of `name` in `camera` (schema.OBB_FIELDS):
        the smallest rotated rectangle around the same projected region, so a turned mug's
        handle box turns with it."""
        return obb_from_points(self._region_points(name), self.intrinsics(camera),
                               self.extrinsics(camera), self.config.image_width,
                               self.config.image_height, self.task.class_names.index(name))
