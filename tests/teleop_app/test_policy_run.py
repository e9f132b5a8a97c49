"""Closed-loop policy runs in the app: a really trained quick policy drives the twin through
the control loop's safety filter, is recorded as a source="policy" episode, and hands
control to the operator when the headset clutch engages (back only on Resume)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from robograsp.data import schema
from robograsp.data.check import check_episode
from robograsp.data.reader import open_episode
from teleop_app.app import TeleopApp
from teleop_app.policy_run.runner import PolicyRunError, RunConfig
from teleop_app.teleop.xr_messages import parse_xr_frame
from tests.teleop_app.conftest import start_app, train_quick_policy


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A quick RoboGrasp policy trained for a few steps on three expert episodes."""
    return train_quick_policy(tmp_path_factory.mktemp("policy_run"))


@pytest.fixture
def app(tmp_path: Path) -> Iterator[TeleopApp]:
    running = start_app(tmp_path)
    yield running
    running.stop()


def wait_for(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


class Headset:
    """XR frames into the app's XRInput at 60 Hz: the path the XR server feeds."""

    def __init__(self, app: TeleopApp) -> None:
        self.xr = app.xr
        self.squeeze = 0.0
        self.seq = 0
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._running.is_set():
            self.seq += 1
            self.xr.push(parse_xr_frame(json.dumps({
                "v": 1, "type": "xr_frame", "seq": self.seq, "t": time.monotonic() * 1000.0,
                "head": {"p": [0.0, 1.6, 0.0], "q": [0, 0, 0, 1]},
                "controllers": {"right": {"p": [0.1, 1.2, -0.3], "q": [0, 0, 0, 1],
                                          "buttons": [0.0, self.squeeze, 0, 0, 0, 0],
                                          "axes": [0, 0, 0, 0]}}})))
            time.sleep(1 / 60.0)

    def close(self) -> None:
        self._running.clear()
        self._thread.join()


def _commanded(app: TeleopApp) -> np.ndarray:
    return app.loop.status().target.pos.copy()


def test_a_policy_run_is_recorded_with_source_policy_inside_the_workspace(
        app: TeleopApp, quick_run: Path) -> None:
    start = _commanded(app)
    app.runner.start(RunConfig(quick_run, record=True))
    wait_for(lambda: app.runner.policy_steps >= 25, 60.0, "25 policy steps")
    assert app.status()["source"] == "policy"
    assert app.status()["policy_run"]["state"] == "policy"
    horizon = app.runner.horizon
    assert horizon is not None and horizon.shape[1] == 4
    path = app.runner.stop()
    assert app.runner.state == "stopped"
    wait_for(lambda: app.status()["source"] == "none", 1.0, "the loop to drop the plan")
    assert path is not None and path.exists(), app.runner.error
    assert check_episode(path) == []
    lo = np.asarray(app.safety_config.workspace_min)
    hi = np.asarray(app.safety_config.workspace_max)
    with open_episode(path) as ep:
        assert ep.meta.source == "policy"
        action = ep.array(schema.ACTION)
        ee = ep.array(schema.EE_POSE)[:, :3]
        human = ep.array(schema.ACTION_HUMAN)
    assert len(action) >= 15
    # Every commanded target passed the safety filter: inside the workspace box.
    assert np.all(action[:, :3] >= lo - 1e-9) and np.all(action[:, :3] <= hi + 1e-9)
    # The robot moved, under the policy's command.
    assert np.linalg.norm(action[-1, :3] - start) > 0.005
    assert np.max(np.linalg.norm(ee - ee[0], axis=1)) > 0.005
    assert not human.any()


def test_take_over_by_the_clutch_and_resume(app: TeleopApp, quick_run: Path) -> None:
    app.runner.start(RunConfig(quick_run, record=True))
    wait_for(lambda: app.runner.policy_steps >= 10, 60.0, "10 policy steps")
    headset = Headset(app)
    try:
        with pytest.raises(PolicyRunError, match="nothing to resume"):
            app.runner.resume()
        headset.squeeze = 1.0  # clutch: the operator takes over at once
        wait_for(lambda: app.runner.state == "operator", 1.0, "the take-over")
        wait_for(lambda: app.status()["source"] == "xr", 1.0, "the headset driving")
        steps = app.runner.policy_steps
        held = _commanded(app)  # the hand is still: the target must not move
        time.sleep(1.0)
        assert app.runner.policy_steps == steps
        assert np.linalg.norm(_commanded(app) - held) < 1e-6
        with pytest.raises(PolicyRunError, match="release the headset clutch"):
            app.runner.resume()
        headset.squeeze = 0.0  # released: control does not go back by itself
        wait_for(lambda: not app.loop.engaged, 1.0, "the release")
        time.sleep(0.8)
        assert app.runner.state == "operator" and app.runner.policy_steps == steps
        assert np.linalg.norm(_commanded(app) - held) < 1e-6
        assert app.status()["source"] == "none"
        app.runner.resume()
        wait_for(lambda: app.runner.policy_steps >= steps + 8, 30.0, "policy steps again")
        assert app.status()["source"] == "policy"
    finally:
        headset.close()
    path = app.runner.stop()
    assert path is not None, app.runner.error
    assert app.runner.takeovers == 1
    with open_episode(path) as ep:
        human = ep.array(schema.ACTION_HUMAN)
    # One contiguous human stretch (~1.8 s at 10 fps) between policy steps.
    marked = np.flatnonzero(human)
    assert marked.size >= 12, human
    assert np.all(np.diff(marked) == 1), human
    assert human[0] == 0 and human[-1] == 0


def test_run_policy_from_the_dashboard_panel(tmp_path: Path, quick_run: Path) -> None:
    from teleop_app.config import AppConfig
    from tests.teleop_app.conftest import free_port

    app = TeleopApp(AppConfig(sim=True, task="pick_big", xr_http=True, port=free_port(),
                              xr_port=free_port(), out=tmp_path / "rec",
                              cert_dir=tmp_path / "certs", jobs_dir=quick_run.parent))
    app.start(dashboard=True)
    try:
        panel = app.dashboard.policy_panel
        # The run folder under the jobs folder is offered; the form picks it by default.
        assert panel.checkpoint.value == str(quick_run)
        assert panel.record.value
        assert panel.guidance.value == 1.0  # samples as trained unless the operator asks
        panel.guidance.value = 2.0  # what docs/results/variants measured
        panel.run()
        wait_for(lambda: app.runner.policy_steps >= 15, 60.0, "15 policy steps")
        # The policy driving the arm samples with the guidance the form asked for.
        assert app.runner.policy.box_guidance == 2.0
        assert app.status()["policy_run"]["box_guidance"] == 2.0
        wait_for(lambda: "(guidance 2)" in panel.state_md.content, 5.0, "the state line")
        wait_for(lambda: panel.showing_chunk, 5.0, "the action chunk in the 3D scene")
        assert panel.run_btn.disabled and not panel.stop_btn.disabled
        front = app.rig.latest().images["front"]
        assert app.runner.box_source == "gt"  # no prompt, no detector: the twin's box
        assert not np.array_equal(panel.overlay(front), front)  # the box in use is drawn
        panel.run()  # a second run while one goes on is refused, with a message
        assert "stop it first" in app.message
        panel.stop_run()
        path = app.runner.saved
        assert path is not None and path.exists(), app.runner.error
        with open_episode(path) as ep:
            assert ep.meta.source == "policy"
        wait_for(lambda: not panel.showing_chunk, 5.0, "the chunk to be cleared")
        assert app.status()["policy_run"]["state"] == "stopped"
    finally:
        app.stop()


@pytest.mark.parametrize("weight", [-1.0, float("nan"), float("inf"), 25.0, True, "2"])
def test_a_bad_box_guidance_is_refused_before_anything_loads(quick_run: Path,
                                                             weight: object) -> None:
    from robograsp.errors import ConfigError

    with pytest.raises(ConfigError, match="box guidance must be a number in"):
        RunConfig(quick_run, box_guidance=weight)  # type: ignore[arg-type]


def _key(app: TeleopApp, key: str) -> None:
    """One key from a keyboard page, over the XR server's /ws as the page sends it."""
    import asyncio

    import aiohttp

    from tests.teleop_app.conftest import run_async

    async def press() -> None:
        async with aiohttp.ClientSession() as s, s.ws_connect(
                f"http://127.0.0.1:{app.cfg.xr_port}/ws?client=keyboard") as ws:
            await ws.receive(timeout=5.0)  # the first status: connected
            await ws.send_str(json.dumps({"v": 1, "type": "key", "key": key}))
            await ws.receive(timeout=5.0)
    run_async(asyncio.wait_for(press(), 15.0))


@pytest.mark.parametrize("how", ["gizmo", "keyboard"])
def test_take_over_by_the_gizmo_or_a_key_and_resume(app: TeleopApp, quick_run: Path,
                                                    how: str) -> None:
    """The dashboard's gizmo drag (the call its drag handler makes) and a keyboard page's
    jog key take the arm from a running policy just as the clutch does: the policy stops
    driving, the target goes where the operator put it and stays, until Resume."""
    app.runner.start(RunConfig(quick_run))
    wait_for(lambda: app.runner.policy_steps >= 5, 60.0, "5 policy steps")
    if how == "gizmo":
        goal = _commanded(app) + np.array([0.0, 0.0, 0.03])
        app.loop.set_gizmo_target(goal)
    else:
        _key(app, "r")  # R: +z by 1 cm from where the target is
    wait_for(lambda: app.runner.state == "operator", 2.0, f"the take-over by the {how}")
    if how == "keyboard":  # a second press, from where the first one left the target
        time.sleep(0.5)
        goal = _commanded(app) + np.array([0.0, 0.0, 0.01])
        _key(app, "r")
    wait_for(lambda: np.linalg.norm(_commanded(app) - goal) < 2e-3, 5.0,
             f"the target to go where the {how} put it")
    steps = app.runner.policy_steps
    time.sleep(1.0)
    assert app.runner.policy_steps == steps, "the policy still drove after the take-over"
    assert np.linalg.norm(_commanded(app) - goal) < 2e-3, (goal, _commanded(app))
    app.runner.resume()
    wait_for(lambda: app.runner.policy_steps >= steps + 5, 30.0, "policy steps again")
    assert app.status()["source"] == "policy"
    app.runner.stop()
    assert app.runner.takeovers == 1


def test_the_plan_is_drawn_on_the_front_panel_and_reported_while_the_policy_drives(
        app: TeleopApp, quick_run: Path) -> None:
    """The policy's intent as the operator sees it in the headset: its planned tool path on
    the front camera (the /video panels' images, cyan dots where it plans the gripper open,
    red where closed) and in the status (`policy_run.plan`); gone once the operator takes
    over."""
    from teleop_app.perception.overlay import PLAN_CLOSED, PLAN_OPEN, camera_views

    app.runner.start(RunConfig(quick_run))
    wait_for(lambda: app.runner.policy_steps >= 3 and app.runner.intent() is not None,
             60.0, "a plan")
    plan = app.runner.intent()
    assert plan is not None and plan.shape[1] == 4
    status = app.status()["policy_run"]["plan"]
    assert status is not None and status["steps"] == len(plan)
    snapshot = app.rig.latest()
    assert snapshot is not None
    shown = app.video.annotate(snapshot)["front"]
    bare = camera_views(snapshot, None, app.robot.twin.task.class_names, None)["front"]
    changed = np.any(shown != bare, axis=2)
    dots = np.all(shown == PLAN_OPEN, axis=2) | np.all(shown == PLAN_CLOSED, axis=2)
    assert dots.sum() >= 10, "no plan dots on the front panel"
    assert changed.sum() >= dots.sum()
    # The dots sit where the plan projects into the front camera.
    from robograsp.tasks.grasp_box import project_points
    uv, depth = project_points(plan[:, :3], app.rig.intrinsics("front"),
                               snapshot.extrinsics["front"])
    ys, xs = np.nonzero(dots)
    first = uv[int(np.argmax(depth > 0))]
    assert np.min(np.hypot(xs - first[0], ys - first[1])) < 3.0
    # The operator takes over: no plan is shown or reported.
    app.loop.set_gizmo_target(_commanded(app) + np.array([0.0, 0.0, 0.02]))
    wait_for(lambda: app.runner.state == "operator", 5.0, "the take-over")
    assert app.runner.intent() is None and app.status()["policy_run"]["plan"] is None
    app.runner.stop()


def test_in_a_wrist_yaw_task_the_policy_turns_the_wrist_and_a_top_down_one_is_refused(
        tmp_path: Path, quick_run: Path) -> None:
    """PickCup-yaw in the app: a plan's yaw reaches the arm (through the loop process's
    plan slot), a yaw policy's run records [x, y, z, yaw, gripper] with the yaw it
    commanded, and a top-down checkpoint is refused with the two layouts named."""
    from robograsp.actions import TOP_DOWN_YAW, wrist_yaw
    from teleop_app.control.loop import Plan

    app = start_app(tmp_path / "app", task="pick_cup_yaw", target="grey_mug")
    try:
        down = app.robot.spec.tool_down

        def turn() -> float:
            return wrist_yaw(app.loop.commanded.quat, down)

        assert abs(turn()) < 1e-6  # the app starts top-down
        # It also reads the box's angle: the twin's oriented box reaches it in the app.
        yaw_run = train_quick_policy(tmp_path / "yaw", task="pick_cup_yaw", target="grey_mug",
                                     box_angle=True)
        app.runner.start(RunConfig(yaw_run, record=True))
        wait_for(lambda: app.runner.policy_steps >= 15, 60.0, "15 policy steps")
        assert app.runner.intent() is not None and app.runner.intent().shape[1] == 4
        policy = app.runner.policy
        assert policy is not None and app.runner.box_source == "gt"
        seen = policy._history[-1]["box"]  # noqa: SLF001 - the features it planned from
        n = len(policy.class_names)
        assert np.abs(seen[n + 5:]).max() > 0.05, seen  # the turned mug's box is turned
        obb = app.runner.obb  # kept for the front panel, which draws it rotated
        assert obb is not None and obb[6] > 0
        path = app.runner.stop()

        # A plan turned 0.5 rad: the commanded target turns to it, within the rate limit.
        here = _commanded(app)
        app.loop.set_plan(Plan(here, 0.0, time.monotonic(), 30.0, generation=1, yaw=0.5))
        wait_for(lambda: abs(turn() - 0.5) < 1e-3, 5.0, "the wrist to turn to the plan's yaw")
        wait_for(lambda: abs(wrist_yaw(app.robot.read_state().ee_pose.quat, down) - 0.5) < 0.03,
                 5.0, "the arm to follow")
        # A plan beyond the actions' range is held at +-90 deg.
        app.loop.set_plan(Plan(here, 0.0, time.monotonic(), 30.0, generation=2, yaw=3.0))
        wait_for(lambda: abs(turn() - np.pi / 2) < 1e-3, 5.0, "the wrist to stop at 90 deg")
        time.sleep(0.2)
        assert abs(turn() - np.pi / 2) < 1e-3
        app.loop.set_plan(None)

        app.runner.start(RunConfig(quick_run))
        wait_for(lambda: app.runner.state == "error", 60.0, "the top-down policy's refusal")
        assert "action layout ['x', 'y', 'z', 'gripper']" in (app.runner.error or "")
        assert str(list(TOP_DOWN_YAW)) in (app.runner.error or "")
    finally:
        app.stop()
    assert path is not None and check_episode(path) == []
    with open_episode(path) as ep:
        assert tuple(ep.meta.action_layout) == TOP_DOWN_YAW
        action = ep.array(schema.ACTION)
        measured = [wrist_yaw(q, down) for q in ep.array(schema.EE_POSE)[:, 3:]]
    # The policy's yaw is commanded: an undertrained policy turns the wrist this way and
    # that, and the arm follows (were the yaw dropped, both would stay at 0).
    assert np.ptp(action[:, 3]) > 0.02 and np.ptp(measured) > 0.01


def test_the_front_panel_draws_the_rotated_box_a_policy_reading_the_angle_sees() -> None:
    from robograsp.tasks.grasp_box import obb_to_box
    from teleop_app.dashboard.policy_panel import BOX_COLOUR, draw_policy_box

    image = np.zeros((120, 160, 3), np.uint8)
    obb = np.array([0, 0.5, 0.5, 0.4, 0.1, np.pi / 4, 0.9])  # a handle turned 45 degrees
    box = obb_to_box(obb, 160, 120)
    green = np.all(draw_policy_box(image, box, "", obb) == BOX_COLOUR, axis=-1)
    plain = np.all(draw_policy_box(image, box, "") == BOX_COLOUR, axis=-1)
    x0, y0 = int((box[1] - box[3] / 2) * 160), int((box[2] - box[4] / 2) * 120)
    # The axis-aligned box's corner is on its own outline, not on the rotated box's, whose
    # own corner (centre + half the long side along 45 degrees + half the short across)
    # is drawn.
    assert plain[y0 + 1, x0 + 1] and not green[y0 + 1, x0 + 1]
    end = np.array([80, 60]) + np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)]) * 32 \
        + np.array([-np.sin(np.pi / 4), np.cos(np.pi / 4)]) * 8
    u, v = int(end[0]), int(end[1])
    assert green[v - 2:v + 3, u - 2:u + 3].any()
    # No oriented box present: the axis-aligned one, as before.
    none = np.zeros(7)
    assert np.array_equal(draw_policy_box(image, box, "", none), draw_policy_box(image, box, ""))
