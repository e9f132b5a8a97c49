"""PickCup-yaw: each mug stands at a random heading, so its grasp needs the wrist turned to
match; the task's actions carry the wrist yaw ([x, y, z, yaw, gripper])."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from robograsp.actions import TOP_DOWN, TOP_DOWN_YAW, Action, wrist_yaw
from robograsp.collect import CollectConfig, collect, demo_scene
from robograsp.control.ik import IKController
from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.episode import run_episode
from robograsp.errors import ConfigError, TaskError
from robograsp.experts.scripted import ScriptedExpert
from robograsp.geometry import wrap_half_turn, yaw_of
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.spec import TaskSpec

TASK = get_task("pick_cup_yaw")
MUGS = ("grey_mug", "green_mug")


def _scenes(target: str, n: int, seed: int = 0):
    """The placements of the first n demo scenes of `target`."""
    return [demo_scene(TASK, target, seed, i)[1] for i in range(n)]


def test_the_mugs_stand_at_the_drawn_heading_and_their_grasp_box_turns_with_them() -> None:
    robot = load_robot_spec("rg6")
    plain = get_task("pick_cup")
    headings, boxes = [], []
    for placement in _scenes("grey_mug", 6):
        yaw = placement.yaw("grey_mug")
        assert -np.pi / 2 <= yaw <= np.pi / 2
        with Twin(robot, TASK, "grey_mug", placement) as twin:
            measured = yaw_of(twin.object_pose("grey_mug").quat)
            assert measured == pytest.approx(yaw, abs=0.02)
            boxes.append(twin.grasp_box("grey_mug"))
        headings.append(yaw)
    assert np.ptp(headings) > 1.0  # headings really vary, over more than 57 deg
    # The handle's box moves round the mug: its centre follows the heading.
    assert np.ptp([b[1] for b in boxes]) > 0.05 and np.ptp([b[2] for b in boxes]) > 0.02
    # The cylinder cups are not turned, and the original task's draws are untouched by the
    # variant (the headings are drawn last).
    for placement in _scenes("red_paper_cup", 3):
        assert placement.yaws == {}
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    assert plain.placement("grey_mug", 2, rng_a).positions == \
        TASK.placement("grey_mug", 2, rng_b).positions


@pytest.mark.parametrize("target,episodes,needed", [
    ("grey_mug", 20, 19), ("green_mug", 20, 19), ("blue_plastic_cup", 8, 8),
    ("red_paper_cup", 8, 8), ("blue_plastic_cup_fewshot", 8, 8)])
def test_the_scripted_expert_lifts_every_target(target: str, episodes: int, needed: int) -> None:
    """The demonstrations' quality bar of the variant: >= 95 % on every target."""
    result = collect(CollectConfig(task=TASK.name, episodes=episodes, target=target, seed=1,
                                   record=False), progress=False)
    stats = result.per_target[target]
    assert stats.successes >= needed, (stats.successes, stats.episodes)
    assert stats.grasp_successes >= needed


def test_a_top_down_grasp_fails_a_mug_turned_away() -> None:
    """The wrist angle matters: on the same turned mugs, the expert with its wrist held
    top-down fails every one, and the expert turning its wrist lifts every one."""
    robot = load_robot_spec("rg6")
    ik = IKController(robot)
    turned = [p for p in _scenes("grey_mug", 16) if abs(p.yaw("grey_mug")) > 0.9][:4]
    assert len(turned) == 4
    for k, placement in enumerate(turned):
        outcomes = []
        for wrist in ("turned", "top-down"):
            with Twin(robot, TASK, "grey_mug", placement) as twin:
                expert = ScriptedExpert(twin, "grey_mug", np.random.default_rng(k),
                                        twin.ee_pose().pos)
                if wrist == "top-down":
                    expert.waypoints = [dataclasses.replace(w, yaw=0.0) for w in expert.waypoints]
                out = run_episode(twin, ik, lambda _s, e=expert: e.act(0.1), fps=10.0,
                                  max_seconds=12.0)
                outcomes.append((out.success, out.grasp_successes))
        assert outcomes[0] == (True, 1), (placement.yaw("grey_mug"), outcomes)
        assert outcomes[1][0] is False and outcomes[1][1] == 0, (placement.yaw("grey_mug"), outcomes)


def test_episodes_store_the_wrist_yaw_the_expert_commanded(tmp_path: Path) -> None:
    collect(CollectConfig(task=TASK.name, episodes=2, target="grey_mug", out=tmp_path, seed=4),
            progress=False)
    paths = sorted(tmp_path.glob("*.hdf5"))
    assert len(paths) == 2
    for path in paths:
        with EpisodeReader(path) as ep:
            assert tuple(ep.meta.action_layout) == TOP_DOWN_YAW
            action = ep.array(schema.ACTION)
            assert action.shape[1] == 5
            mug = ep.meta.object_names.index("grey_mug")
            heading = yaw_of(ep.array(schema.OBJECT_POSES)[0, mug, 3:])
            grasp = int(np.argmax(action[:, 4] > 0.9))  # the step the fingers close
            # At the grasp the wrist is turned to the mug's heading (a half turn is the same).
            assert action[grasp, 3] == pytest.approx(wrap_half_turn(heading), abs=0.03)
            # The tool really turned: its measured heading follows the command.
            tool = ep.array(schema.EE_POSE)[grasp + 3, 3:]
            turn = wrist_yaw(tool, load_robot_spec("rg6").tool_down)
            assert turn == pytest.approx(action[grasp, 3], abs=0.05)


def test_a_turned_wrist_has_no_place_in_a_top_down_action() -> None:
    a = Action(np.array([0.5, 0.0, 0.1]), 1.0, yaw=0.7)
    assert a.vector(TOP_DOWN_YAW).tolist() == [0.5, 0.0, 0.1, 0.7, 1.0]
    with pytest.raises(ConfigError, match="yaw"):
        a.vector(TOP_DOWN)
    assert Action.from_vector(TOP_DOWN_YAW, [0.5, 0.0, 0.1, 0.7, 1.3]).gripper == 1.0
    with pytest.raises(ConfigError, match="5 values"):
        Action.from_vector(TOP_DOWN, [0.5, 0.0, 0.1, 0.7, 1.0])
    with pytest.raises(ConfigError, match="action layout"):
        Action.from_vector(("x", "y", "z", "roll", "gripper"), [0, 0, 0, 0, 0])
    with pytest.raises(TaskError, match="wrist yaw"):
        dataclasses.replace(TASK, action_layout=TOP_DOWN)
    with pytest.raises(TaskError, match="not among"):
        TaskSpec(name="t", objects=TASK.objects, targets=TASK.targets, turned=("teapot",),
                 yaw_range=1.0, action_layout=TOP_DOWN_YAW)
