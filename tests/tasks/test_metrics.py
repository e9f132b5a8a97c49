"""TSR and GSR classifiers on scripted successes and scripted failures, on the twin.

Failures are real grasps that a scoring bug would call successes: lifting the wrong
object, and holding the right object by the wrong part. Attempts are closures measured at
the fingers: a chattering command, pre-shaping or a slip must not inflate or fake them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robograsp.actions import Action
from robograsp.control.ee_controller import EEController
from robograsp.control.ik import IKController
from robograsp.experts.scripted import ScriptedExpert
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.twin import Twin
from robograsp.tasks.metrics import GraspMonitor, SuccessMonitor
from robograsp.tasks.objects import ObjectSpec, diameter_cup
from robograsp.tasks.registry import get_task


@dataclasses.dataclass
class Outcome:
    success: bool
    attempts: int
    grasps: int
    lifted: dict[str, float]


def run(robot: RobotSpec, ik: IKController, task_name: str, target: str, *,
        aim_at: str | None = None, grasp: ObjectSpec | None = None, seed: int = 0,
        placement: int = 0, seconds: float = 8.0) -> Outcome:
    """One scripted episode scored for `target`; the expert aims at `aim_at` (default the
    target) using `grasp` (default that object's own grasp region)."""
    task = get_task(task_name)
    rng = np.random.default_rng(seed)
    with Twin(robot, task, target, task.placement(target, placement, rng)) as twin:
        start_z = {n: float(twin.object_pose(n).pos[2]) for n in twin.objects}
        controller = EEController(twin, ik)
        expert = ScriptedExpert(twin, aim_at or target, rng, twin.ee_pose().pos, grasp=grasp)
        success, monitor = SuccessMonitor(twin, target), GraspMonitor(twin, target)

        def tick(gripper: float) -> None:
            monitor.update(gripper)
            success.update()

        while twin.time < seconds and not success.success:
            action = expert.act(0.1)
            controller.run(action, 0.1, tick)
        monitor.close()
        lifted = {n: float(twin.object_pose(n).pos[2]) - start_z[n] for n in twin.objects}
    return Outcome(success.success, monitor.attempts, monitor.successes, lifted)


@pytest.mark.parametrize("task_name,target", [
    ("pick_big", "big_block"),
    ("pick_cup", "grey_mug"),
    ("pick_cup", "blue_plastic_cup"),
    ("pick_cup", "red_paper_cup"),
    ("pick_goods", "tissue_pack"),
])
def test_expert_grasp_scores_as_success(rg6, rg6_ik, task_name, target) -> None:
    out = run(rg6, rg6_ik, task_name, target)
    assert out.success
    assert (out.attempts, out.grasps) == (1, 1)
    assert out.lifted[target] >= 0.10


@pytest.mark.parametrize("task_name,target,wrong", [
    ("pick_big", "big_block", "small_block"),
    ("pick_goods", "chocolate_bar", "biscuit_pack"),
])
def test_lifting_the_wrong_object_fails_both(rg6, rg6_ik, task_name, target, wrong) -> None:
    out = run(rg6, rg6_ik, task_name, target, aim_at=wrong)
    assert out.lifted[wrong] >= 0.10, "the scripted failure must really lift the other object"
    assert not out.success
    assert out.attempts == 1 and out.grasps == 0


def _as_diameter(obj: ObjectSpec, radius: float) -> ObjectSpec:
    return dataclasses.replace(diameter_cup("aim", radius, obj.height, (1, 1, 1, 1)),
                               name=obj.name)


def test_mug_held_by_its_body_is_not_a_handle_grasp(rg6, rg6_ik) -> None:
    mug = get_task("pick_cup").object("grey_mug")
    out = run(rg6, rg6_ik, "pick_cup", "grey_mug", grasp=_as_diameter(mug, 0.040))
    assert out.lifted["grey_mug"] >= 0.05, "the body grasp must really lift the mug"
    assert out.attempts == 1 and out.grasps == 0


def test_wall_cup_held_across_its_diameter_is_not_a_wall_grasp(rg6, rg6_ik) -> None:
    cup = get_task("pick_cup").object("blue_plastic_cup")
    out = run(rg6, rg6_ik, "pick_cup", "blue_plastic_cup", grasp=_as_diameter(cup, 0.042))
    assert out.lifted["blue_plastic_cup"] >= 0.05
    assert out.attempts == 1 and out.grasps == 0


def test_regrasp_counts_two_attempts(rg6, rg6_ik) -> None:
    """Closing on air, opening, then grasping properly: 2 attempts, 1 success (GSR 50%)."""
    task = get_task("pick_big")
    rng = np.random.default_rng(3)
    with Twin(rg6, task, "big_block", task.placement("big_block", 0, rng)) as twin:
        controller = EEController(twin, rg6_ik)
        monitor = GraspMonitor(twin, "big_block")
        above = twin.object_pose("big_block").pos + np.array([0.0, 0.0, 0.15])
        controller.run(Action(above, 0.0), 1.5, monitor.update)
        controller.run(Action(above, 1.0), 0.8, monitor.update)  # closes on nothing
        controller.run(Action(above, 0.0), 0.8, monitor.update)
        expert = ScriptedExpert(twin, "big_block", rng, twin.ee_pose().pos)
        while twin.time < 9.0:
            action = expert.act(0.1)
            controller.run(action, 0.1, monitor.update)
        monitor.close()
    assert monitor.attempts == 2
    assert monitor.successes == 1
    assert monitor.gsr == pytest.approx(0.5)


# --- what counts as an attempt: closures measured at the fingers, not command crossings -----

def _above_block(rg6, rg6_ik, seed: int = 3):
    """Twin, controller and monitor with the open gripper 15 cm above the big block."""
    task = get_task("pick_big")
    rng = np.random.default_rng(seed)
    twin = Twin(rg6, task, "big_block", task.placement("big_block", 0, rng))
    controller = EEController(twin, rg6_ik)
    monitor = GraspMonitor(twin, "big_block")
    above = twin.object_pose("big_block").pos + np.array([0.0, 0.0, 0.15])
    controller.run(Action(above, 0.0), 1.5, monitor.update)
    return twin, controller, monitor, above, rng


def test_command_chattering_around_half_is_no_attempt(rg6, rg6_ik) -> None:
    """A policy's command flickering 0.45/0.55 over the object, touching nothing: the fingers
    only twitch, so no attempt (a command-threshold count would say 20)."""
    twin, controller, monitor, above, _ = _above_block(rg6, rg6_ik)
    with twin:
        closures = []
        for i in range(40):
            controller.run(Action(above, 0.55 if i % 2 == 0 else 0.45), 0.05,
                           lambda g: (monitor.update(g), closures.append(twin.gripper_closure())))
        monitor.close()
        assert max(closures) > 0.5, "the chatter must really move the fingers past half"
        assert not any(all(twin.pad_contacts(n)) for n in twin.objects)
    assert (monitor.attempts, monitor.successes) == (0, 0)


@pytest.mark.parametrize("command", [0.2, 0.45])
def test_pre_shaping_is_no_attempt(rg6, rg6_ik, command) -> None:
    """Partly closing to a pre-grasp opening and opening again is not a grasp attempt."""
    twin, controller, monitor, above, _ = _above_block(rg6, rg6_ik)
    with twin:
        controller.run(Action(above, command), 1.0, monitor.update)
        assert twin.gripper_closure() == pytest.approx(command, abs=0.02)
        controller.run(Action(above, 0.0), 0.5, monitor.update)
        monitor.close()
    assert monitor.attempts == 0


def test_closing_on_air_is_one_failed_attempt(rg6, rg6_ik) -> None:
    twin, controller, monitor, above, _ = _above_block(rg6, rg6_ik)
    with twin:
        controller.run(Action(above, 1.0), 0.8, monitor.update)
        assert twin.gripper_closure() > 0.95
        assert monitor.attempts == 1, "the attempt starts once the fingers have closed"
        controller.run(Action(above, 0.0), 0.8, monitor.update)
        monitor.close()
    assert (monitor.attempts, monitor.successes) == (1, 0)


def test_two_closures_on_air_count_two_attempts(rg6, rg6_ik) -> None:
    twin, controller, monitor, above, _ = _above_block(rg6, rg6_ik)
    with twin:
        for _ in range(2):
            controller.run(Action(above, 1.0), 0.6, monitor.update)
            controller.run(Action(above, 0.0), 0.6, monitor.update)
        controller.run(Action(above, 0.0), 0.5, monitor.update)
        monitor.close()
    assert (monitor.attempts, monitor.successes) == (2, 0)


def _grasp_and_lift(rg6, rg6_ik):
    """The scripted expert grasps the big block and lifts it until the hold counts."""
    task = get_task("pick_big")
    rng = np.random.default_rng(0)
    twin = Twin(rg6, task, "big_block", task.placement("big_block", 0, rng))
    z0 = float(twin.object_pose("big_block").pos[2])
    controller = EEController(twin, rg6_ik)
    monitor = GraspMonitor(twin, "big_block")
    expert = ScriptedExpert(twin, "big_block", rng, twin.ee_pose().pos)
    while twin.time < 4.0:
        action = expert.act(0.1)
        controller.run(action, 0.1, monitor.update)
    assert float(twin.object_pose("big_block").pos[2]) - z0 >= 0.10
    return twin, controller, monitor, z0


def test_lifted_then_dropped_is_not_a_success(rg6, rg6_ik) -> None:
    """The grip relaxes to zero force (command = measured closure): the block slides out and
    falls while the fingers stay where they were. One attempt, failed."""
    twin, controller, monitor, z0 = _grasp_and_lift(rg6, rg6_ik)
    with twin:
        hold = twin.gripper_closure()
        closures = []
        controller.run(Action(twin.ee_pose().pos, hold), 1.0,
                       lambda g: (monitor.update(g), closures.append(twin.gripper_closure())))
        assert float(twin.object_pose("big_block").pos[2]) - z0 < 0.01, "the block must fall"
        assert min(closures) > hold - 0.03, "the fingers must not have opened"
        controller.run(Action(twin.ee_pose().pos, 0.0), 0.5, monitor.update)
        monitor.close()
    assert (monitor.attempts, monitor.successes) == (1, 0)


def test_lifted_then_released_stays_a_success(rg6, rg6_ik) -> None:
    """Opening the fingers on purpose loses the contact too, but that is a release."""
    twin, controller, monitor, _ = _grasp_and_lift(rg6, rg6_ik)
    with twin:
        controller.run(Action(twin.ee_pose().pos, 0.0), 1.0, monitor.update)
        monitor.close()
    assert (monitor.attempts, monitor.successes) == (1, 1)


def test_dropped_at_episode_end_is_not_a_success(rg6, rg6_ik) -> None:
    """The episode ends right after the block slipped out, the fingers still closed."""
    twin, controller, monitor, _ = _grasp_and_lift(rg6, rg6_ik)
    with twin:
        hold = twin.gripper_closure()
        controller.run(Action(twin.ee_pose().pos, hold), 0.6, monitor.update)
        monitor.close()
    assert (monitor.attempts, monitor.successes) == (1, 0)
