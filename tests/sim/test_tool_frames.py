"""An arm described by its own MJCF tool site, whatever that site's convention: the spec
names the site's approach and closing axes, the spec is refused at load when they do not
point down / along base y at home, and the expert then picks with it as with the RG6."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from robograsp.collect import CollectConfig, _run_episode, demo_scene
from robograsp.control.ik import IKController
from robograsp.errors import RobotSpecError
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task

ASSETS = Path(__file__).resolve().parents[2] / "robograsp" / "sim" / "assets"


def pinch_site_arm(tmp: Path, approach: str | None, closing: str | None) -> Path:
    """The RG6 with a second tool site at the fingertips in the convention many published
    models use: +z is the approach direction, and the fingers close along the site's x."""
    # Columns: the new site's x, y, z in the RG6 tool site's frame.
    rot = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(9))
    xml = (ASSETS / "rg6.xml").read_text()
    tool = '<site name="rg6_tool"'
    assert tool in xml
    xml = xml.replace(tool, f'<site name="pinch" pos="0 0 -0.08" quat="{" ".join(map(str, quat))}" '
                            f'size="0.004" group="3"/>\n{tool}', 1)
    (tmp / "rg6_pinch.xml").write_text(xml)
    spec = yaml.safe_load((ASSETS / "rg6.yaml").read_text())
    spec.update(name="rg6_pinch", mjcf="rg6_pinch.xml", ee_site="pinch")
    for key, value in (("approach_axis", approach), ("closing_axis", closing)):
        if value is not None:
            spec[key] = value
    path = tmp / "rg6_pinch.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_a_site_of_another_convention_is_refused_naming_the_axis(tmp_path: Path) -> None:
    with pytest.raises(RobotSpecError, match=r"approach axis \(-z of site 'pinch'\).*"
                                             r"180 deg.*set 'approach_axis' to \+z"):
        load_robot_spec(pinch_site_arm(tmp_path, None, None))
    with pytest.raises(RobotSpecError, match=r"close along y.*set 'closing_axis' to \+x"):
        load_robot_spec(pinch_site_arm(tmp_path, "+z", "y"))
    with pytest.raises(RobotSpecError, match="'approach_axis' must be one of"):
        load_robot_spec(pinch_site_arm(tmp_path, "down", "x"))


def test_unknown_spec_keys_are_refused_with_the_valid_names(tmp_path: Path) -> None:
    path = pinch_site_arm(tmp_path, "+z", "x")
    data = yaml.safe_load(path.read_text())
    data["approach_axes"] = "+z"  # a typo that used to be ignored
    data["gripper"]["max_open"] = 0.1
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RobotSpecError, match=r"unknown field\(s\) approach_axes; valid: .*"
                                             r"approach_axis"):
        load_robot_spec(path)


@pytest.mark.parametrize(("task_name", "target"), [("pick_big", "big_block"),
                                                   ("pick_cup", "grey_mug"),
                                                   ("pick_cup", "blue_plastic_cup")])
def test_the_expert_picks_with_the_arms_own_site(tmp_path: Path, task_name: str,
                                                 target: str) -> None:
    robot = load_robot_spec(pinch_site_arm(tmp_path, "+z", "x"))
    assert not np.allclose(robot.tool_down, [1, 0, 0, 0])  # not the RG6's identity
    ik = IKController(robot)
    task = get_task(task_name)
    cfg = CollectConfig(task=task_name, episodes=1, out=tmp_path, record=False, robot=str(robot.source))
    for i in range(2):
        _, placement, rng = demo_scene(task, target, 0, i)
        with Twin(robot, task, target, placement, cfg.scene) as twin:
            ok, attempts, grasps, _ = _run_episode(cfg, task, twin, ik, rng, placement.index)
            # The tool really points down: the site's +z is the base's -z.
            z = twin.data.site("pinch").xmat.reshape(3, 3)[:, 2]
        assert ok and grasps == 1, (task_name, target, i, attempts)
        assert z[2] < -0.99
