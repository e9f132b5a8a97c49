"""The headset page in headless Chromium with an emulated Quest 3 (IWER), end to end.

IWER replaces Chromium's own navigator.xr (forceInstall) before the page's scripts run;
the test then clicks "Enter VR" like an operator, drives the right controller from
Python, and reads the arm's response back through GET /api/status. The checks compare
displacements, never absolute positions: the grip pose carries a fixed offset from the
controller position, and the clutch maps hand displacement to target displacement.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from teleop_app.teleop.clutch import XR_TO_BASE
from teleop_app.teleop.safety import SafetyConfig

pytestmark = pytest.mark.slow

# Runs after IWER's UMD build (which defines window.IWER), before the page's xr.js.
INSTALL_IWER = """
(() => {
  const device = new IWER.XRDevice(IWER.metaQuest3);
  device.installRuntime({ forceInstall: true });
  window.__xrDevice = device;
  // Move the right controller by (dx, dy, dz) metres in the XR reference space, in
  // small linear steps over `ms` milliseconds (a hand moving, not a teleport).
  window.__moveRight = (dx, dy, dz, ms) => new Promise((resolve) => {
    const c = device.controllers.right;
    const p0 = [c.position.x, c.position.y, c.position.z];
    const t0 = performance.now();
    const step = () => {
      const a = Math.min(1, (performance.now() - t0) / ms);
      c.position.set(p0[0] + a * dx, p0[1] + a * dy, p0[2] + a * dz);
      if (a < 1) setTimeout(step, 10); else resolve([c.position.x, c.position.y, c.position.z]);
    };
    step();
  });
})();
"""

EE_TOL = 0.01       # [m] tracking tolerance while engaged
# The pose stream's floor beside the camera panels: twice the rate under which the default
# safety watchdog (SafetyConfig.stale_after, as a lab runs it; these tests' app waits 1 s)
# would hold the arm. The XR frame loop carries the
# poses, and in headless Chromium the panels are drawn in software (SwiftShader) by the
# same CPU: 15-17 Hz beside a loaded CI run, where a headset's GPU keeps its 72 Hz.
VIDEO_POSE_HZ = 2.0 / SafetyConfig().stale_after
HOLD_TOL = 0.002    # [m] the arm must not drift while the clutch is released


def _ee(s: dict[str, Any]) -> np.ndarray:
    return np.asarray(s["ee_pos"], dtype=float)


def _xr_to_base(d_xr: np.ndarray) -> np.ndarray:
    return XR_TO_BASE @ d_xr


def _open_headset(teleop_app: Any, browser: Any, iwer_js: str, video: bool) -> Any:
    context = browser.new_context()
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.add_init_script(script=iwer_js + "\n;" + INSTALL_IWER)
    url = teleop_app.headset_url
    if not video:
        url += ("&" if "?" in url else "?") + "video=0"
    page.goto(url)
    assert page.evaluate("window.isSecureContext"), "localhost over http must be secure"
    enter = page.locator("#enter-vr")
    enter.wait_for(state="visible")
    page.wait_for_function("!document.getElementById('enter-vr').disabled", timeout=10_000)
    enter.click()
    page.wait_for_function("document.getElementById('enter-vr').textContent === 'In VR'",
                           timeout=10_000)
    floor = 20.0 if not video else VIDEO_POSE_HZ
    teleop_app.wait_for(lambda s: s["xr_clients"] >= 1 and s["pose_hz"] > floor,
                        timeout=15.0, what=f"the headset to connect and stream at > {floor} Hz")
    return page, context, errors


@pytest.fixture
def headset(teleop_app: Any, browser: Any, iwer_js: str) -> Any:
    """The headset page, in VR, streaming poses, without the camera panels (`?video=0`):
    in software WebGL (SwiftShader) the panels' per-eye drawing costs the page CPU that a
    headset's GPU does not, and these tests are about the pose stream. Yields the page."""
    page, context, errors = _open_headset(teleop_app, browser, iwer_js, video=False)
    try:
        yield page
    finally:
        context.close()
        assert not errors, f"errors on the headset page: {errors}"


@pytest.fixture
def headset_video(teleop_app: Any, browser: Any, iwer_js: str) -> Any:
    """The headset page in VR with its camera panels and status board."""
    page, context, errors = _open_headset(teleop_app, browser, iwer_js, video=True)
    try:
        yield page
    finally:
        context.close()
        assert not errors, f"errors on the headset page: {errors}"


def _settle(app: Any, timeout: float = 5.0, still: float = 5e-4, span: float = 0.3
            ) -> dict[str, Any]:
    """Wait until the end effector has moved less than `still` over `span` seconds."""
    deadline = time.monotonic() + timeout
    window: list[tuple[float, np.ndarray, dict[str, Any]]] = []
    while True:
        s = app.status()
        now = time.monotonic()
        window.append((now, _ee(s), s))
        window = [w for w in window if now - w[0] <= span]
        if now - window[0][0] >= 0.8 * span:
            pts = np.array([w[1] for w in window])
            if float(np.ptp(pts, axis=0).max()) < still:
                return s
        if now > deadline:
            pytest.fail(f"the end effector did not settle within {timeout} s "
                        f"(moved more than {still * 1e3:.1f} mm per {span} s); last: {s}")
        time.sleep(0.03)


def _move(page: Any, d_xr: tuple[float, float, float], ms: int) -> None:
    page.evaluate("([dx, dy, dz, ms]) => window.__moveRight(dx, dy, dz, ms)", [*d_xr, ms])


def _button(page: Any, name: str, value: float) -> None:
    page.evaluate("([n, v]) => window.__xrDevice.controllers.right.updateButtonValue(n, v)",
                  [name, value])


@pytest.mark.parametrize("teleop_app", ["loopback", "lan-token"], indirect=True)
def test_clutch_moves_arm_by_controller_displacement(teleop_app: Any, headset: Any) -> None:
    page, app = headset, teleop_app
    s = app.status()
    assert not s["engaged"] and s["rejected_messages"] == 0, s

    _button(page, "squeeze", 1.0)
    app.wait_for(lambda s: s["engaged"] and s["source"] == "xr", timeout=5.0,
                 what="the clutch to engage on squeeze")
    start = _ee(_settle(app))

    # A path in the XR frame: forward (-z), left (-x), up (+y); ~2 s in small steps.
    path = [(0.0, 0.0, -0.10), (-0.08, 0.0, 0.0), (0.0, 0.05, 0.0)]
    for leg in path:
        _move(page, leg, 700)
        assert app.status()["engaged"], "the clutch let go while the grip was held"
    expected = _xr_to_base(np.sum(np.array(path), axis=0))
    np.testing.assert_allclose(expected, [0.10, 0.08, 0.05], atol=1e-12)  # the mapping

    s = app.wait_for(lambda s: np.linalg.norm(_ee(s) - start - expected) < EE_TOL, timeout=5.0,
                     what=f"the end effector to move by {expected} m")
    s = _settle(app)
    moved = _ee(s) - start
    assert np.linalg.norm(moved - expected) < EE_TOL, (moved, expected, s)
    assert s["engaged"] and s["source"] == "xr", s
    assert s["rejected_jumps"] == 0 and s["rejected_messages"] == 0, s
    # The page stamps each frame with its XR frame time (ms), which the app reads as the
    # headset's clock: on loopback a pose arrives within a few frames of its fastest.
    assert 0.0 <= s["pose_delay_ms"] < 150.0, s

    # Released: the arm holds wherever the hand goes.
    _button(page, "squeeze", 0.0)
    app.wait_for(lambda s: not s["engaged"], timeout=5.0, what="the clutch to release")
    held = _ee(_settle(app))
    _move(page, (0.06, -0.05, 0.08), 700)
    _move(page, (-0.02, 0.03, -0.04), 500)
    time.sleep(0.5)
    s = app.status()
    assert not s["engaged"], s
    drift = float(np.linalg.norm(_ee(s) - held))
    assert drift < HOLD_TOL, f"the arm drifted {drift * 1000:.2f} mm while released: {s}"

    # Re-engaging re-anchors at the new hand position: no jump.
    _button(page, "squeeze", 1.0)
    app.wait_for(lambda s: s["engaged"], timeout=5.0, what="the clutch to re-engage")
    time.sleep(0.3)
    s = app.status()
    assert np.linalg.norm(_ee(s) - held) < HOLD_TOL, ("re-engaging moved the arm", s)


def test_trigger_closes_gripper(teleop_app: Any, headset: Any) -> None:
    page, app = headset, teleop_app
    s0 = app.status()
    assert s0["gripper_command"] == 0.0, s0
    # The trigger drives the gripper while the clutch is engaged (the loop reads the
    # headset's gripper value only then).
    _button(page, "squeeze", 1.0)
    app.wait_for(lambda s: s["engaged"], timeout=5.0, what="the clutch to engage")
    _button(page, "trigger", 1.0)
    s = app.wait_for(lambda s: s["gripper_command"] > 0.99, timeout=5.0,
                     what="gripper_command to follow the trigger")
    assert s["gripper_command"] == pytest.approx(1.0, abs=0.01)
    s = app.wait_for(lambda s: s["gripper"] > s0["gripper"] + 0.3, timeout=5.0,
                     what="the gripper to close")
    assert s["gripper"] > s0["gripper"] + 0.3, s


def test_thumbstick_click_calibrates_the_heading(teleop_app: Any, headset: Any) -> None:
    """docs/teleop.md: face the robot's +x and click the thumbstick. With the headset
    turned 90 degrees left, a hand moved along the new forward (XR -x) moves the arm along
    +x after the click; before it, the same motion maps to the base's +y."""
    page, app = headset, teleop_app
    half = float(np.sqrt(0.5))
    page.evaluate("([y, w]) => window.__xrDevice.quaternion.set(0, y, 0, w)", [half, half])
    forward = (-0.08, 0.0, 0.0)  # the turned head's forward, in the XR frame

    def displacement(expected: np.ndarray, what: str) -> np.ndarray:
        """Clutch, move the hand forward, wait for the arm to get there (a bounded wait,
        not a settle that a loaded machine's pause can end early), release, hand back."""
        _button(page, "squeeze", 1.0)
        app.wait_for(lambda s: s["engaged"], timeout=5.0, what="the clutch to engage")
        start = _ee(_settle(app))
        _move(page, forward, 600)
        s = app.wait_for(lambda s: np.linalg.norm(_ee(s) - start - expected) < EE_TOL,
                         timeout=5.0, what=f"the arm to move by {expected} m ({what})")
        moved = _ee(s) - start
        _button(page, "squeeze", 0.0)
        app.wait_for(lambda s: not s["engaged"], timeout=5.0, what="the clutch to release")
        _move(page, tuple(-v for v in forward), 300)  # the hand back, clutch released
        return moved

    uncalibrated = _xr_to_base(np.array(forward))
    assert uncalibrated[1] > 0.07  # the default mapping: XR -x is the base's +y
    displacement(uncalibrated, "uncalibrated: along +y")

    _button(page, "thumbstick", 1.0)
    app.wait_for(lambda s: s["message"] == "headset calibrated", timeout=5.0,
                 what="the thumbstick click to calibrate the headset")
    _button(page, "thumbstick", 0.0)
    # Calibrated facing the robot's +x: the same hand motion now moves the arm along +x.
    displacement(np.array([0.08, 0.0, 0.0]), "calibrated: along +x")


def _video(page: Any) -> dict[str, Any]:
    return page.evaluate("() => Object.assign({}, window.__xrVideo)")


def _left(page: Any, name: str, value: float) -> None:
    page.evaluate("([n, v]) => window.__xrDevice.controllers.left.updateButtonValue(n, v)",
                  [name, value])


@pytest.mark.parametrize("teleop_app", ["fps30"], indirect=True)
def test_the_cameras_reach_the_headset_panels(teleop_app: Any, headset_video: Any) -> None:
    """In VR the page receives both cameras on /video and draws them; /api/status reports
    the rate and age the headset answered; beside the video the pose stream stays well above
    the rate at which the watchdog would hold the arm; left X hides the panels (frames are
    still taken, none drawn) and shows them again."""
    page, app = headset_video, teleop_app
    deadline = time.monotonic() + 20.0
    while _video(page)["drawn"] < 40:
        assert time.monotonic() < deadline, f"frames drawn in the headset: {_video(page)}"
        time.sleep(0.1)
    v = _video(page)
    width, height = app.app.rig.image_size("front")
    assert v["sizes"]["front"] == [width, height] and "wrist" in v["sizes"], v
    assert v["errors"] == 0, v
    s = app.wait_for(lambda s: s["xr_video_clients"] == 1 and s["xr_video_fps"]
                     and s["xr_video_age_ms_p50"] is not None, timeout=5.0,
                     what="/api/status to report the headset video")
    print(f"headset video: {s['xr_video_fps']} fps, age p50 {s['xr_video_age_ms_p50']} ms, "
          f"pose stream {s['pose_hz']} Hz")
    # A floor, not the figure (make bench measures that): frames keep coming, fresh. The
    # floor is low because headless Chromium draws in software (SwiftShader): 6.5 fps on a
    # quiet 2-core machine, 3.5 fps beside a full test run and a detector training.
    assert s["xr_video_fps"] >= 1.0 and s["xr_video_age_ms_p50"] < 1000.0, s
    assert s["pose_hz"] > VIDEO_POSE_HZ, f"the pose stream slowed beside the video: {s}"

    _left(page, "x-button", 1.0)
    page.wait_for_function("!window.__xrVideo.visible", timeout=5_000)
    _left(page, "x-button", 0.0)
    hidden = _video(page)
    time.sleep(1.0)
    later = _video(page)
    assert later["drawn"] == hidden["drawn"] and later["received"] > hidden["received"] + 3, (
        hidden, later)
    _left(page, "x-button", 1.0)
    page.wait_for_function("window.__xrVideo.visible", timeout=5_000)
    _left(page, "x-button", 0.0)
    shown = _video(page)["drawn"]
    page.wait_for_function(f"window.__xrVideo.drawn > {shown + 5}", timeout=10_000)


def _board(page: Any) -> list[str]:
    return list(page.evaluate("() => window.__xrHud.lines"))


def test_the_status_board_follows_the_app(teleop_app: Any, headset_video: Any) -> None:
    """The board above the panels says what the operator must know without the page:
    recording with its timer, the clutch, who controls, the safety state, the prompt."""
    page, app = headset_video, teleop_app

    def board_has(text: str, line: int) -> None:
        page.wait_for_function(f"(window.__xrHud.lines[{line}] || '').includes({text!r})",
                               timeout=10_000)

    board_has("clutch released", 1)
    board_has("prompt: none", 4)
    _button(page, "squeeze", 1.0)
    board_has("clutch ENGAGED", 1)
    board_has("you control the robot", 2)
    # A press is held until the app has seen it: the page reads the buttons once per XR
    # frame, and on a loaded machine a press and release between two frames is never seen
    # (an operator's press lasts a tenth of a second or more).
    _button(page, "a-button", 1.0)  # A: start recording
    app.wait_for(lambda s: s["recording"], timeout=10.0, what="A to start the recording")
    _button(page, "a-button", 0.0)
    board_has("REC", 0)
    app.wait_for(lambda s: s["episode_seconds"] > 0.5, timeout=10.0, what="0.5 s recorded")
    rec = _board(page)[0]
    assert "\u25cf REC" in rec and " s" in rec and "frames" in rec, rec
    _button(page, "a-button", 1.0)  # A again: stop and save
    app.wait_for(lambda s: not s["recording"], timeout=10.0, what="the recording to stop")
    _button(page, "a-button", 0.0)
    page.wait_for_function("!(window.__xrHud.lines[0] || '').includes('REC')", timeout=10_000)
    assert _board(page)[3].startswith("safety "), _board(page)
    from robograsp.prompt import PromptBox  # the dashboard's Prompt panel sets it so

    names = app.app.robot.twin.task.class_names
    app.app.set_prompt(PromptBox.from_corners((40, 40), (120, 110), 0, 320, 240))
    board_has(f"prompt: {names[0]}", 4)



@pytest.fixture(scope="module")
def quick_policy(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A quick RoboGrasp policy (tests/teleop_app/conftest.py)."""
    from tests.teleop_app.conftest import train_quick_policy

    return train_quick_policy(tmp_path_factory.mktemp("headset_policy"))


def test_the_board_shows_the_policys_plan_and_the_take_over(
        teleop_app: Any, headset_video: Any, quick_policy: Any) -> None:
    """During a policy run the board says the policy drives and what its plan does with the
    gripper (the plan's path is drawn on the front panel: tests/teleop_app/
    test_policy_run.py); the operator's grip takes over, and the board says so."""
    from teleop_app.policy_run.runner import RunConfig

    page, app = headset_video, teleop_app
    app.app.runner.start(RunConfig(quick_policy))
    try:
        page.wait_for_function(
            "(window.__xrHud.lines[5] || '').startsWith('policy drives')", timeout=60_000)
        line = _board(page)[5]
        assert "steps planned" in line and ("gripper" in line or "closes in" in line), line
        assert _board(page)[2].startswith("the policy drives"), _board(page)
        if shots := os.environ.get("ROBOGRASP_SCREENSHOT_DIR"):  # docs/images, on request
            drawn = page.evaluate("() => window.__xrVideo.drawn")  # frames with the plan
            page.wait_for_function("(n) => window.__xrVideo.drawn >= n + 3", arg=drawn,
                                   timeout=20_000)
            page.screenshot(path=str(Path(shots) / "headset_policy_run.png"))
        _button(page, "squeeze", 1.0)  # the grip takes the arm, as on the dashboard
        page.wait_for_function(
            "(window.__xrHud.lines[5] || '').startsWith('policy paused')", timeout=10_000)
        assert app.app.runner.state == "operator"
        assert _board(page)[2] == "you control the robot", _board(page)
        _button(page, "squeeze", 0.0)
    finally:
        app.app.runner.stop()

AIM_RIGHT = """
([tx, ty, tz]) => {
  // Turn the right controller so that its ray (as the page computes it) points at T.
  const c = window.__xrDevice.controllers.right, r = window.__xrVideo.ray;
  const norm = (v) => { const n = Math.hypot(...v); return v.map((x) => x / n); };
  const a = norm(r.d), b = norm([tx - r.o[0], ty - r.o[1], tz - r.o[2]]);
  const cr = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const [x1, y1, z1, w1] = norm([...cr, 1 + a[0] * b[0] + a[1] * b[1] + a[2] * b[2]]);
  const q = c.quaternion, x2 = q.x, y2 = q.y, z2 = q.z, w2 = q.w;
  c.quaternion.set(w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                   w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2);
}
"""


@pytest.mark.parametrize("teleop_app", ["goods"], indirect=True)
def test_pointing_at_an_item_on_the_front_panel_sets_the_prompt(teleop_app: Any,
                                                                headset_video: Any) -> None:
    """PickGoods: the right controller's ray on an item in the front panel, trigger pulled
    with the grip released, makes that item's box the prompt (in /api/status), whichever
    item the scene's target is."""
    page, app = headset_video, teleop_app
    page.wait_for_function("window.__xrVideo.drawn >= 3 && window.__xrVideo.ray",
                           timeout=20_000)
    twin = app.app.robot.twin
    names = list(twin.task.class_names)
    boxes = app.app.rig.latest().object_boxes
    item = next(b for b in boxes if b[5] > 0 and names[int(b[0])] != twin.target)
    cx, cy = float(item[1]), float(item[2])
    point = page.evaluate("([x, y]) => window.__xrVideo.panelPoint(x, y)", [cx, cy])
    assert point is not None
    for _ in range(4):  # the ray's origin moves as the controller turns: a few passes
        page.evaluate(AIM_RIGHT, point)
        time.sleep(0.15)
    pointing = page.evaluate("() => window.__xrVideo.pointing")
    assert pointing is not None and abs(pointing[0] - cx) < 0.02 and abs(pointing[1] - cy) < 0.02, (
        pointing, (cx, cy))
    assert app.status()["prompt"] is None
    _button(page, "trigger", 1.0)
    time.sleep(0.2)
    _button(page, "trigger", 0.0)
    s = app.wait_for(lambda s: s["prompt"] is not None, timeout=5.0,
                     what="the pointed item to become the prompt")
    assert s["prompt"]["name"] == names[int(item[0])] != twin.target, s["prompt"]
    np.testing.assert_allclose(s["prompt"]["grasp_box"][1:5], item[1:5], atol=0.01)
    assert s["message"] == f"prompt set from the headset: {names[int(item[0])]}", s["message"]
