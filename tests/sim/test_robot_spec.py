"""Robot specs: built-in and by-path loading, clear errors, and a second arm through the twin.

Arm B (tests/assets/arm_b) is a 7-DoF arm that shares nothing with the built-in RG6 but the
spec format; building and stepping a task scene with it shows that the twin and the scene
take every name from the spec.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
import yaml

from robograsp.errors import ConfigError, RobotSpecError
from robograsp.sim.robot_spec import BUILTIN_SPECS, RobotSpec, load_robot_spec
from robograsp.sim.scene import FRONT_CAMERA, WRIST_CAMERA
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task

ARM_B_DIR = Path(__file__).resolve().parents[1] / "assets" / "arm_b"
ARM_B_YAML = ARM_B_DIR / "arm_b.yaml"
ARM_B_XML = ARM_B_DIR / "arm_b.xml"


def arm_b_data() -> dict[str, Any]:
    data = yaml.safe_load(ARM_B_YAML.read_text())
    assert isinstance(data, dict)
    return data


def write_variant(tmp_path: Path, data: dict[str, Any], name: str = "variant.yaml") -> Path:
    """Write a spec into tmp_path; a relative 'mjcf' is pointed at the real arm_b.xml."""
    data = dict(data)
    if "mjcf" in data and data["mjcf"] == "arm_b.xml":
        data["mjcf"] = str(ARM_B_XML)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def home_tool_pose(spec: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """Tool-site position and rotation matrix at home, by plain MuJoCo kinematics."""
    model = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    data = mujoco.MjData(model)
    for joint, q in zip(spec.arm_joints, spec.home_qpos):
        data.qpos[model.jnt_qposadr[model.joint(joint).id]] = q
    mujoco.mj_kinematics(model, data)
    site = data.site(spec.ee_site)
    return site.xpos.copy(), site.xmat.reshape(3, 3).copy()


# --- loading ------------------------------------------------------------------------------
def test_builtin_rg6_by_name() -> None:
    spec = load_robot_spec("rg6")
    assert "rg6" in BUILTIN_SPECS
    assert spec.name == "rg6"
    assert spec.mjcf.name == "rg6.xml" and spec.mjcf.is_file()
    assert spec.source is not None and spec.source.name == "rg6.yaml"
    assert len(spec.arm_joints) == len(spec.arm_actuators) == len(spec.home_qpos) == 6
    assert len(spec.velocity_limits) == 6
    assert spec.ee_site == "rg6_tool"
    assert len(spec.gripper.actuators) == 2 and len(spec.gripper.joints) == 2
    assert spec.wrist_camera is not None and spec.wrist_camera.body == "rg6_hand"
    pos, rot = home_tool_pose(spec)
    np.testing.assert_allclose(pos, [0.45, 0.0, 0.30], atol=1e-3)
    np.testing.assert_allclose(rot, np.eye(3), atol=1e-3)


@pytest.mark.parametrize("as_path", [False, True])
def test_arm_b_by_path_matches_file(as_path: bool) -> None:
    raw = arm_b_data()
    spec = load_robot_spec(ARM_B_YAML if as_path else str(ARM_B_YAML))
    assert spec.source == ARM_B_YAML
    assert spec.name == raw["name"] == "arm_b"
    assert spec.mjcf == (ARM_B_DIR / raw["mjcf"]).resolve() == ARM_B_XML
    assert spec.arm_joints == tuple(raw["arm_joints"])
    assert spec.arm_actuators == tuple(raw["arm_actuators"])
    assert spec.ee_site == raw["ee_site"]
    assert spec.home_qpos == tuple(float(v) for v in raw["home_qpos"])
    assert spec.velocity_limits == tuple(float(v) for v in raw["velocity_limits"])
    g, rg = spec.gripper, raw["gripper"]
    assert g.actuators == tuple(rg["actuators"]) and len(g.actuators) == 1
    assert g.joints == tuple(rg["joints"]) and len(g.joints) == 2
    assert g.pads == tuple(rg["pads"])
    assert (g.ctrl_open, g.ctrl_closed) == (rg["ctrl_open"], rg["ctrl_closed"])
    assert (g.joint_open, g.joint_closed) == (rg["joint_open"], rg["joint_closed"])
    assert g.max_opening == rg["max_opening"]
    w, rw = spec.wrist_camera, raw["wrist_camera"]
    assert w is not None
    assert w.body == rw["body"]
    assert w.pos == tuple(float(v) for v in rw["pos"])
    assert w.xyaxes == tuple(float(v) for v in rw["xyaxes"])
    assert w.fovy == float(rw["fovy"])


def test_arm_b_differs_from_rg6_beyond_names() -> None:
    rg6 = load_robot_spec("rg6")
    spec = load_robot_spec(ARM_B_YAML)
    assert "rg6" not in ARM_B_XML.read_text().lower()
    assert "rg6" not in ARM_B_YAML.read_text().lower()
    model = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    assert model.ngeom > 0 and not any(
        "rg6" in (mujoco.mj_id2name(model, obj, i) or "")
        for obj, n in ((mujoco.mjtObj.mjOBJ_BODY, model.nbody),
                       (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
                       (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
                       (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
                       (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu))
        for i in range(n))
    assert len(spec.arm_joints) == 7 != len(rg6.arm_joints)
    # One gripper motor; the second jaw follows through a joint equality.
    assert model.neq == 1 and model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    coupled = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(j))
               for j in (model.eq_obj1id[0], model.eq_obj2id[0])}
    assert coupled == set(spec.gripper.joints)
    # Arm bodies are gravity compensated; the pedestal (welded to the world) needs none.
    arm_bodies = [b for b in range(2, model.nbody)]
    assert all(model.body_gravcomp[b] == 1.0 for b in arm_bodies)
    # Home is the pose the spec promises: tool at (0.45, 0, 0.30), top-down (identity).
    pos, rot = home_tool_pose(spec)
    np.testing.assert_allclose(pos, [0.45, 0.0, 0.30], atol=1e-3)
    np.testing.assert_allclose(rot, np.eye(3), atol=1e-3)


# --- errors -------------------------------------------------------------------------------
@pytest.mark.parametrize("field, index", [
    ("arm_joints", 2), ("arm_actuators", 0), ("ee_site", None), ("gripper.joints", 1),
    ("gripper.actuators", 0), ("gripper.pads", 0), ("wrist_camera.body", None),
])
def test_name_not_in_mjcf(tmp_path: Path, field: str, index: int | None) -> None:
    data = arm_b_data()
    parent = data
    keys = field.split(".")
    for key in keys[:-1]:
        parent = parent[key]
    if index is None:
        parent[keys[-1]] = "no_such_thing"
    else:
        parent[keys[-1]][index] = "no_such_thing"
    path = write_variant(tmp_path, data)
    with pytest.raises(RobotSpecError) as info:
        load_robot_spec(path)
    msg = str(info.value)
    assert str(path) in msg
    assert f"'{field}' names 'no_such_thing'" in msg
    assert "arm_b.xml" in msg and "available:" in msg
    # The list of available names is the real one, for the right kind of object.
    expected = {"arm_joints": "armb_elbow", "arm_actuators": "armb_m_elbow",
                "ee_site": "armb_tcp", "gripper.joints": "armb_jaw_a_slide",
                "gripper.actuators": "armb_m_jaws", "gripper.pads": "armb_jaw_b_pad",
                "wrist_camera.body": "armb_gripper"}[field]
    assert expected in msg.split("available:")[1]


@pytest.mark.parametrize("field", ["name", "mjcf", "arm_joints", "arm_actuators", "ee_site",
                                   "gripper", "home_qpos"])
def test_missing_field(tmp_path: Path, field: str) -> None:
    data = arm_b_data()
    del data[field]
    path = write_variant(tmp_path, data)
    with pytest.raises(RobotSpecError, match=f"missing field '{field}'") as info:
        load_robot_spec(path)
    assert str(path) in str(info.value)


def test_missing_gripper_field(tmp_path: Path) -> None:
    data = arm_b_data()
    del data["gripper"]["pads"]
    with pytest.raises(RobotSpecError, match=r"missing field '(gripper\.)?pads'"):
        load_robot_spec(write_variant(tmp_path, data))


@pytest.mark.parametrize("field", ["home_qpos", "velocity_limits", "arm_actuators"])
def test_wrong_length(tmp_path: Path, field: str) -> None:
    data = arm_b_data()
    data[field] = data[field][:6]
    path = write_variant(tmp_path, data)
    with pytest.raises(RobotSpecError, match=f"'{field}' has 6 entries but 'arm_joints' has 7"):
        load_robot_spec(path)


def test_home_qpos_not_numbers(tmp_path: Path) -> None:
    data = arm_b_data()
    data["home_qpos"] = ["zero"] * 7
    with pytest.raises(RobotSpecError, match="'home_qpos' must be a list of numbers"):
        load_robot_spec(write_variant(tmp_path, data))


def test_unknown_builtin_name() -> None:
    with pytest.raises(RobotSpecError) as info:
        load_robot_spec("rg7")
    msg = str(info.value)
    assert "unknown robot 'rg7'" in msg and "rg6" in msg and ".yaml" in msg
    assert isinstance(info.value, ConfigError)


def test_missing_spec_file(tmp_path: Path) -> None:
    with pytest.raises(RobotSpecError, match="robot spec not found"):
        load_robot_spec(tmp_path / "nope.yaml")


def test_missing_mjcf_file(tmp_path: Path) -> None:
    data = arm_b_data()
    data["mjcf"] = "missing_arm.xml"  # relative to the spec, i.e. tmp_path/missing_arm.xml
    path = write_variant(tmp_path, data)
    with pytest.raises(RobotSpecError, match="'mjcf' file not found") as info:
        load_robot_spec(path)
    assert str(tmp_path / "missing_arm.xml") in str(info.value)


def test_relative_mjcf_resolves_next_to_spec(tmp_path: Path) -> None:
    (tmp_path / "copy.xml").write_text(ARM_B_XML.read_text())
    data = arm_b_data()
    data["mjcf"] = "copy.xml"
    spec = load_robot_spec(write_variant(tmp_path, data))
    assert spec.mjcf == (tmp_path / "copy.xml").resolve()


def test_mjcf_that_does_not_compile(tmp_path: Path) -> None:
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body></mujoco>")
    data = arm_b_data()
    data["mjcf"] = "broken.xml"
    with pytest.raises(RobotSpecError, match="does not compile"):
        load_robot_spec(write_variant(tmp_path, data))


def test_invalid_yaml(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(RobotSpecError, match="not valid YAML"):
        load_robot_spec(path)


# --- the twin with a second arm -----------------------------------------------------------
def test_twin_runs_pick_cup_with_arm_b() -> None:
    spec = load_robot_spec(ARM_B_YAML)
    task = get_task("pick_cup")
    placement = task.placement(None, 0, np.random.default_rng(0))
    with Twin(spec, task, None, placement) as twin:
        assert twin.cameras == (FRONT_CAMERA, WRIST_CAMERA)
        assert twin.robot is spec
        m = twin.model
        names = [mujoco.mj_id2name(m, obj, i) or ""
                 for obj, n in ((mujoco.mjtObj.mjOBJ_BODY, m.nbody),
                                (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
                                (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
                                (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu))
                 for i in range(n)]
        assert not any("rg6" in n for n in names)
        assert m.nu == 8  # 7 arm motors + 1 gripper motor
        np.testing.assert_allclose(twin.arm_qpos(), spec.home_qpos, atol=2e-3)
        assert np.linalg.norm(twin.ee_pose().pos - [0.45, 0.0, 0.30]) < 3e-3
        assert twin.gripper_closure() < 0.02

        # Hold home and close the gripper: the one motor drives both (coupled) jaws.
        twin.command(np.asarray(spec.home_qpos), 1.0)
        twin.step(0.5)
        assert twin.time == pytest.approx(0.5)
        assert twin.gripper_closure() > 0.95
        jaws = twin.data.qpos[[m.jnt_qposadr[m.joint(j).id] for j in spec.gripper.joints]]
        assert abs(jaws[0] - jaws[1]) < 1e-3
        np.testing.assert_allclose(twin.arm_qpos(), spec.home_qpos, atol=2e-3)
        cup = twin.object_pose(twin.target)
        assert abs(cup.pos[2]) < 0.01  # the cup rests on the table the scene added
        assert np.all(np.isfinite(twin.data.qpos))
