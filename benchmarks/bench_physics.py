"""Physics: ms of CPU per simulated second of the pick_cup scenes at the scene's physics
rate, no rendering: the arm idle at home, and scripted-expert grasps with physics and IK
timed apart."""

from __future__ import annotations

import time

from benchmarks.common import BenchResult, Sizes, make_twin, table
from robograsp.control.ee_controller import EEController
from robograsp.control.ik import IKController
from robograsp.experts.scripted import ScriptedExpert
from robograsp.geometry import Pose
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.tasks.metrics import SuccessMonitor
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import draw_scene


def bench_physics(robot: RobotSpec, sizes: Sizes) -> BenchResult:
    task = get_task("pick_cup")
    ik = IKController(robot)
    ik_dt = 0.01
    cases: list[dict[str, object]] = []
    results: dict[str, object] = {"physics_hz": SceneConfig().physics_hz, "cases": cases}
    rows = []

    # Idle: arm holding home, the cup resting on the table.
    twin = make_twin(robot, "pick_cup", "grey_mug", 0)
    try:
        n = int(round(sizes.physics_idle_s / ik_dt))
        t0 = time.perf_counter()
        for _ in range(n):
            twin.step(ik_dt)
        wall = time.perf_counter() - t0
        ms_per_s = wall / twin.time * 1e3
        cases.append({"case": "idle, grey_mug", "sim_s": twin.time,
                      "physics_ms_per_sim_s": ms_per_s})
        rows.append(("idle (arm at home)", "grey_mug", twin.time, ms_per_s, "-", "-",
                     1e3 / ms_per_s))
    finally:
        twin.close()

    # Expert grasps: physics timed apart from the IK that drives it.
    for target in task.target_names:
        twin = make_twin(robot, "pick_cup", target, 0)
        physics_s = ik_s = sim_s = 0.0
        loop_s = 0.0
        successes = 0
        try:
            for ep in range(sizes.physics_episodes):
                draw = draw_scene(task, "demo", 0, ep, target)
                rng = draw.rng
                twin.reset(draw.placement)
                controller = EEController(twin, ik)
                expert = ScriptedExpert(twin, target, rng, twin.ee_pose().pos)
                success = SuccessMonitor(twin, target)
                start = time.perf_counter()
                done_at = None
                while twin.time < 15.0:
                    action = expert.act(0.1)
                    gripper = action.gripper
                    goal = Pose.make(action.position, controller.orientation)
                    for _ in range(10):
                        t0 = time.perf_counter()
                        q = ik.step(goal, ik_dt)
                        t1 = time.perf_counter()
                        twin.command(q, gripper)
                        twin.step(ik_dt)
                        t2 = time.perf_counter()
                        ik_s += t1 - t0
                        physics_s += t2 - t1
                        success.update()
                    if success.success and done_at is None:
                        done_at = twin.time
                    if done_at is not None and twin.time - done_at >= 0.3:
                        break
                loop_s += time.perf_counter() - start
                sim_s += twin.time
                successes += int(success.success)
        finally:
            twin.close()
        case = {"case": "expert grasp", "target": target, "episodes": sizes.physics_episodes,
                "successes": successes, "sim_s": sim_s,
                "physics_ms_per_sim_s": physics_s / sim_s * 1e3,
                "ik_ms_per_sim_s": ik_s / sim_s * 1e3,
                "loop_ms_per_sim_s": loop_s / sim_s * 1e3}
        cases.append(case)
        rows.append(("expert grasp", target, sim_s, case["physics_ms_per_sim_s"],
                     case["ik_ms_per_sim_s"], case["loop_ms_per_sim_s"],
                     sim_s / loop_s))
    md = (f"### Physics (pick_cup scenes, {SceneConfig().physics_hz:.0f} Hz, no rendering)\n\n"
          + table(("case", "target", "sim s", "physics ms/sim s", "IK ms/sim s",
                   "whole loop ms/sim s", "x real time"), rows))
    return results, md
