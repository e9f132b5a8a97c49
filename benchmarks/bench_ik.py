"""IK: IKController.step at 100 Hz while tracking a target moving on a circle, driving the
twin's arm: step time, the IK's own error and the simulated arm's tracking error."""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import BenchResult, Sizes, make_twin, stats_ms, table
from robograsp.actions import Action
from robograsp.control.ee_controller import EEController
from robograsp.control.ik import IKController
from robograsp.geometry import Pose, rotation_angle
from robograsp.sim.robot_spec import RobotSpec
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import draw_scene


def bench_ik(robot: RobotSpec, sizes: Sizes) -> BenchResult:
    """IK steps at 100 Hz driving the twin's arm (as EEController does) round a circle.

    Two errors: the IK's own (its commanded configuration's tool vs the target) and the
    twin's (the simulated arm's measured tool vs the target, servo lag included).
    """
    ik = IKController(robot)
    dt = 0.01  # EEController's default ik_hz = 100
    center = np.array([0.48, 0.0, 0.20])
    radius = 0.10
    results: dict[str, object] = {"dt": dt, "center": center.tolist(), "radius": radius,
                                  "orientation": robot.tool_down.tolist(),
                                  "scene": "pick_cup / grey_mug (mug below the circle)"}
    cases: list[dict[str, object]] = []
    results["cases"] = cases
    rows = []
    twin = make_twin(robot, "pick_cup", "grey_mug", 0)
    try:
        for period in (4.0, 2.0):
            def target_at(t: float, period: float = period) -> Pose:
                a = 2 * np.pi * t / period
                return Pose.make(center + radius * np.array([np.cos(a), np.sin(a), 0.0]),
                                 robot.tool_down)

            twin.reset(draw_scene(get_task("pick_cup"), "demo", 0, 0, "grey_mug").placement)
            controller = EEController(twin, ik)  # re-seeds the IK from the twin's arm
            controller.run(Action(target_at(0.0).pos, 0.0), 2.5)  # get onto the circle and settle
            settled_mm = float(np.linalg.norm(twin.ee_pose().pos - target_at(0.0).pos)) * 1e3
            times, ik_err, arm_err, rot_err = [], [], [], []
            n = int(round(sizes.ik_periods * period / dt))
            for k in range(1, n + 1):
                target = target_at(k * dt)
                t0 = time.perf_counter()
                q = ik.step(target, dt)
                times.append(time.perf_counter() - t0)
                fk = ik.fk()
                ik_err.append(float(np.linalg.norm(fk.pos - target.pos)))
                rot_err.append(rotation_angle(fk.quat, target.quat))
                twin.command(q, 0.0)
                twin.step(dt)
                arm_err.append(float(np.linalg.norm(twin.ee_pose().pos - target.pos)))
            ie = np.asarray(ik_err) * 1e3
            ae = np.asarray(arm_err) * 1e3
            re = np.degrees(rot_err)
            s = stats_ms(times)
            speed = 2 * np.pi * radius / period

            def summary(e: np.ndarray) -> dict[str, float]:
                return {"mean": float(e.mean()), "p99": float(np.percentile(e, 99)),
                        "max": float(e.max())}

            cases.append({
                "period_s": period, "speed_m_s": speed, "step_ms": s,
                "settled_static_err_mm": settled_mm,
                "ik_pos_err_mm": summary(ie), "twin_pos_err_mm": summary(ae),
                "ik_rot_err_deg": {"mean": float(re.mean()), "max": float(re.max())}})
            rows.append((f"{speed:.3f}", s["n"], s["p50"], s["p99"], s["max"],
                         float(ie.mean()), float(ie.max()), float(ae.mean()),
                         float(np.percentile(ae, 99)), float(ae.max()), settled_mm))
    finally:
        twin.close()
    md = ("### IK (IKController.step at 100 Hz driving the twin, top-down tool, circle "
          "r = 0.10 m at z = 0.20 m around (0.48, 0))\n\n"
          + table(("speed m/s", "steps", "p50 ms", "p99 ms", "max ms", "IK err mean mm",
                   "IK err max mm", "arm err mean mm", "arm err p99 mm", "arm err max mm",
                   "arm err at rest mm"),
                  rows))
    return results, md
