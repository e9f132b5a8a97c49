"""The Recording panel's flows in headless Chromium, as an operator uses them (issue 24):

- the *Outcome* dropdown and the stored `auto` outcome (the twin's success check);
- the scene reset that *Stop + Save* does at once;
- *Re-record* and *Discard*;
- *Replay* of a saved episode picked in the *Episode* dropdown.

One app (the twin, on loopback) and one dashboard tab serve the whole module. Every test
clicks the dashboard's own buttons and dropdowns and checks what the operator would see:
the saved files (EpisodeReader), /api/status, the twin's scene and the page itself.

Lifting the target: the auto outcome needs the target held >= 10 cm up for >= 1 s, which
a test cannot do with the gripper in a few seconds. `_lift_target` does what a successful
grasp does to the scene: the target floats 15 cm above the table (gravity compensated on
that body only) until the block ends.
"""

from __future__ import annotations

import re
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.tasks.metrics import HOLD_TIME, LIFT_HEIGHT
from tests.browser.conftest import RunningApp, _two_free_ports

pytestmark = pytest.mark.slow

LIFT = LIFT_HEIGHT + 0.05  # [m] above where the target rests

# The front feed as the page shows it (the first camera <img>: the Cameras folder lists
# front, then wrist), drawn into a small grey canvas to compare with recorded frames.
SMALL_W, SMALL_H = 160, 120
# Two front images differ by the fraction of their pixels whose grey levels are more than
# DIFFERENT apart: about 0.02 when one object moved (the objects are small in the front
# view), close to 0 for the same frame after two JPEG encodings.
DIFFERENT = 40.0
NEAR, FAR = 0.004, 0.01
FRONT_PIXELS = f"""
() => {{
  const imgs = Array.from(document.querySelectorAll('img'))
    .filter((img) => img.src.startsWith('blob:') && img.complete && img.naturalWidth > 0);
  if (imgs.length === 0) return null;
  const img = imgs[0];  // Cameras folder: front first, then wrist
  const c = document.createElement('canvas');
  c.width = {SMALL_W}; c.height = {SMALL_H};
  const ctx = c.getContext('2d');
  ctx.imageSmoothingQuality = 'high';
  ctx.drawImage(img, 0, 0, {SMALL_W}, {SMALL_H});
  const d = ctx.getImageData(0, 0, {SMALL_W}, {SMALL_H}).data;
  const out = [];
  for (let i = 0; i < d.length; i += 4) out.push((d[i] + d[i + 1] + d[i + 2]) / 3);
  return out;
}}
"""


def _wait(predicate: Callable[[], Any], timeout: float, what: str | Callable[[], str],
          interval: float = 0.05) -> Any:
    """Poll predicate() until it is truthy; `what` (or what()) names it on a timeout."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for "
                        f"{what() if callable(what) else what}")
        time.sleep(interval)


@pytest.fixture(scope="module")
def app() -> Iterator[RunningApp]:
    from teleop_app.app import TeleopApp
    from teleop_app.config import AppConfig

    with tempfile.TemporaryDirectory(prefix="dashboard-flows-") as tmp:
        root = Path(tmp)
        port, xr_port = _two_free_ports()
        cfg = AppConfig(sim=True, task="pick_big", xr_http=True, port=port, xr_port=xr_port,
                        out=root / "rec", cert_dir=root / "certs")
        running = TeleopApp(cfg)
        try:
            running.start()
        except BaseException:
            running.stop()
            raise
        try:
            yield RunningApp(running, cfg.out)
        finally:
            running.stop()


class Tab:
    """The module's one dashboard tab, with the operator's gestures."""

    def __init__(self, page: Any, app: RunningApp) -> None:
        self.page = page
        self.app = app
        self.errors: list[str] = []
        page.on("pageerror", lambda exc: self.errors.append(str(exc)))

    def click(self, name: str) -> None:
        # Playwright waits for the button to be enabled: Stop + Save and Discard are
        # disabled until the status line (5 Hz) shows the recording.
        self.page.get_by_role("button", name=name, exact=True).click()

    def choose(self, dropdown: str, option: str) -> None:
        box = self.page.get_by_role("combobox", name=dropdown)
        box.click()
        self.page.get_by_role("option", name=option, exact=True).click()
        self.page.wait_for_function(
            "([el, v]) => el.value === v", arg=[box.element_handle(), option], timeout=5_000)

    def see(self, text: str, timeout: float = 10.0) -> None:
        self.page.get_by_text(text, exact=False).first.wait_for(state="visible",
                                                                timeout=timeout * 1000)

    def start_recording(self, frames: int = 3) -> dict[str, Any]:
        self.click("Start recording")
        return self.app.wait_for(lambda s: s["recording"] and s["frames"] >= frames,
                                 timeout=10.0, what=f"the recording to reach {frames} frames")

    def stop_and_save(self) -> Path:
        before = self.app.status()["episodes_saved"]
        self.click("Stop + Save")
        s = self.app.wait_for(lambda s: s["episodes_saved"] == before + 1
                              and s["message"].startswith("saved"), timeout=15.0,
                              what="Stop + Save to save the episode")
        assert not s["recording"] and s["error"] is None, s
        path = Path(s["last_saved"])
        assert path.is_file() and path.parent == self.app.out, s
        return path


@pytest.fixture(scope="module")
def tab(app: RunningApp, browser: Any) -> Iterator[Tab]:
    # Viser lights the 3D view with an HDRI by default; prefiltering it in software WebGL
    # (SwiftShader) stalls the page's first frames for ~6 s on this test machine, and the
    # lighting is not what these tests look at.
    app.app.dashboard.server.scene.configure_environment_map(hdri=None)
    context = browser.new_context(viewport={"width": 1024, "height": 1300})
    try:
        page = context.new_page()
        t = Tab(page, app)
        page.goto(app.dashboard_url)
        page.get_by_role("button", name="Start recording").wait_for(state="visible",
                                                                    timeout=30_000)
        yield t
    finally:
        context.close()


@pytest.fixture(autouse=True)
def _no_page_errors(request: pytest.FixtureRequest) -> Iterator[None]:
    yield
    if "tab" in request.fixturenames:
        t = request.getfixturevalue("tab")
        errors, t.errors[:] = list(t.errors), []
        assert not errors, f"errors on the dashboard page: {errors}"


# --- the twin's scene -------------------------------------------------------------------
def _objects(app: RunningApp) -> dict[str, np.ndarray]:
    robot = app.app.robot
    with robot.lock:
        twin = robot.twin
        return {n: twin.object_pose(n).pos.copy() for n in twin.objects}


@contextmanager
def _lift_target(app: RunningApp) -> Iterator[Callable[[], float]]:
    """Float the target LIFT above the table; yields the twin's clock (s)."""
    robot = app.app.robot
    with robot.lock:
        twin = robot.twin
        m, d = twin.model, twin.data
        body = m.body(twin.target).id
        joint = m.joint(f"{twin.target}_free").id
        qadr, vadr = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
        saved = float(m.body_gravcomp[body])
        m.body_gravcomp[body] = 1.0
        d.qpos[qadr + 2] += LIFT
        d.qvel[vadr:vadr + 6] = 0.0
        mujoco.mj_forward(m, d)

    def clock() -> float:
        with robot.lock:
            return float(twin.data.time)
    try:
        yield clock
    finally:
        with robot.lock:
            m.body_gravcomp[body] = saved


def _record_lifted(tab: Tab) -> None:
    """Record with the target held up for longer than the success check's hold time."""
    tab.start_recording()
    with _lift_target(tab.app) as clock:
        t0 = clock()
        _wait(lambda: clock() - t0 >= HOLD_TIME + 0.3, 10.0,
              "the twin to run the hold time with the target lifted")
        tab.app.wait_for(lambda s: s["frames"] >= 5, timeout=5.0, what="a few more frames")


def _success(path: Path) -> bool:
    with EpisodeReader(path) as reader:
        return bool(reader.meta.success)


# --- the tests --------------------------------------------------------------------------
def test_outcome_dropdown_and_the_auto_outcome(app: RunningApp, tab: Tab) -> None:
    """`auto` stores the twin's success check; success / failure override it either way."""
    tab.choose("Outcome", "auto")
    tab.start_recording()
    plain_auto = tab.stop_and_save()
    assert _success(plain_auto) is False, "Outcome auto, target left on the table: stored success"
    tab.see(f"saved {plain_auto.name} (failure)")

    _record_lifted(tab)
    lifted_auto = tab.stop_and_save()
    assert _success(lifted_auto) is True, "Outcome auto, target held up 1 s: stored failure"
    tab.see(f"saved {lifted_auto.name} (success)")

    tab.choose("Outcome", "failure")
    _record_lifted(tab)
    lifted_failure = tab.stop_and_save()
    assert _success(lifted_failure) is False, "Outcome failure, target held up: stored success"
    tab.see(f"saved {lifted_failure.name} (failure)")

    tab.choose("Outcome", "success")
    tab.start_recording()
    plain_success = tab.stop_and_save()
    assert _success(plain_success) is True, "Outcome success, target on the table: stored failure"
    tab.see(f"saved {plain_success.name} (success)")
    tab.choose("Outcome", "auto")


def test_stop_and_save_resets_the_scene(app: RunningApp, tab: Tab) -> None:
    """After Stop + Save the arm is home and the objects are at a fresh placement, resting
    on the table, whatever the operator left them like."""
    home = np.array(app.status()["ee_pos"])
    placed = _objects(app)
    tab.start_recording()
    # The operator moves the arm up, half closes the gripper and knocks the target 8 cm
    # aside, away from the other objects (the keyboard page's and headset's inputs end in
    # the same loop calls).
    app.app.loop.jog(np.array([0.0, 0.0, 0.06]))
    app.app.loop.set_gripper(0.5)
    app.wait_for(lambda s: s["ee_pos"][2] - home[2] > 0.05 and s["gripper_command"] == 0.5,
                 timeout=10.0, what="the arm to move up 6 cm, the gripper to close halfway")
    robot = app.app.robot
    target = robot.twin.target
    others = [p[:2] for n, p in placed.items() if n != target]
    push = max((np.array(v) for v in [(0.0, 0.08), (0.0, -0.08), (0.08, 0.0), (-0.08, 0.0)]),
               key=lambda v: min((np.linalg.norm(placed[target][:2] + v - o) for o in others),
                                 default=1.0))
    with robot.lock:
        twin = robot.twin
        joint = twin.model.joint(f"{target}_free").id
        adr = twin.model.jnt_qposadr[joint]
        twin.data.qpos[adr:adr + 2] += push
        mujoco.mj_forward(twin.model, twin.data)
    knocked = _objects(app)
    assert np.linalg.norm(knocked[target][:2] - placed[target][:2]) > 0.07, (placed, knocked)

    tab.stop_and_save()
    app.wait_for(lambda s: np.linalg.norm(np.array(s["ee_pos"]) - home) < 0.01
                 and s["gripper_command"] == 0.0, timeout=10.0,
                 what="the arm back home, the gripper open, after Stop + Save")
    now = _objects(app)
    moved = {n: float(np.linalg.norm(now[n][:2] - placed[n][:2])) for n in now}
    assert max(moved.values()) > 0.005, f"the scene was not re-placed: {moved}"
    assert np.linalg.norm(now[target][:2] - knocked[target][:2]) > 0.005, (
        f"the knocked target is still where it was knocked: {now[target]}")
    for name, pos in now.items():  # resting on the table as placed, not in the air
        assert abs(pos[2] - placed[name][2]) < 0.01, (name, pos, placed[name])


def test_rerecord_restarts_the_episode(app: RunningApp, tab: Tab) -> None:
    """Re-record drops the episode in progress (its file is gone) and records a new one,
    which Stop + Save then saves alone."""
    saved = app.status()["episodes_saved"]
    before = set(app.out.glob("*.hdf5"))
    tab.start_recording(frames=8)
    first = _wait(lambda: list(app.out.glob("*.partial")), 5.0, "the episode's partial file")
    assert len(first) == 1, first
    tab.click("Re-record")
    second = _wait(lambda: (p := list(app.out.glob("*.partial"))) and p != first and p,
                   10.0, "Re-record to replace the episode's file")
    assert len(second) == 1 and not first[0].exists(), (first, second)
    s = app.wait_for(lambda s: s["recording"] and s["frames"] >= 2, timeout=10.0,
                     what="the new episode to record")
    assert s["episodes_saved"] == saved, s
    path = tab.stop_and_save()
    assert path.name == second[0].name[: -len(".partial")], (path, second)
    assert set(app.out.glob("*.hdf5")) - before == {path}
    assert not list(app.out.glob("*.partial"))


def test_discard_drops_the_episode(app: RunningApp, tab: Tab) -> None:
    """Discard stops the episode and deletes its file: nothing new is saved."""
    s = app.status()
    saved, files = s["episodes_saved"], set(app.out.glob("*.hdf5"))
    tab.start_recording(frames=5)
    partial = _wait(lambda: list(app.out.glob("*.partial")), 5.0, "the episode's partial file")
    tab.click("Discard")
    s = app.wait_for(lambda s: not s["recording"] and s["message"] == "episode discarded",
                     timeout=10.0, what="Discard to stop the episode")
    tab.see("episode discarded")
    _wait(lambda: not partial[0].exists(), 10.0, f"{partial[0].name} to be deleted")
    assert s["episodes_saved"] == saved and s["error"] is None, s
    assert set(app.out.glob("*.hdf5")) == files
    assert not list(app.out.glob("*.partial"))


def _lifted_front_frames(path: Path) -> np.ndarray:
    """(n, SMALL_H, SMALL_W) grey front frames of the episode's steps with the target in
    the air, scaled as the page scales them."""
    from PIL import Image

    with EpisodeReader(path) as reader:
        z = reader.array(schema.OBJECT_POSES)[:, list(reader.meta.object_names)
                                              .index(reader.meta.target), 2]
        up = np.flatnonzero(z - z.min() > LIFT_HEIGHT)
        assert len(up) >= 3, f"{path.name}: the target is up in only {len(up)} frames"
        frames = [np.asarray(Image.fromarray(reader.image("front", int(t)))
                             .resize((SMALL_W, SMALL_H), Image.Resampling.BOX), np.float64)
                  .mean(axis=2) for t in up]
    return np.stack(frames)


def test_replay_of_a_saved_episode(app: RunningApp, tab: Tab) -> None:
    """Pick an older episode in the Episode dropdown and press Replay: the front feed shows
    that episode's frames (the target in the air, not the scene on the table now), the
    button counts its frames, and the live feed comes back at the end."""
    _record_lifted(tab)
    lifted = tab.stop_and_save()
    tab.start_recording()
    newest = tab.stop_and_save()  # the dropdown's default: replay must not pick this one
    with EpisodeReader(lifted) as reader:
        n = len(reader)
    up = _lifted_front_frames(lifted)
    dropdown = tab.page.get_by_role("combobox", name="Episode")
    _wait(lambda: dropdown.input_value() == newest.name, 5.0,
          "the Episode dropdown to offer the newest episode")
    tab.choose("Episode", lifted.name)

    def front_distance() -> float | None:
        """How far the page's front feed is from the nearest frame with the target up:
        the fraction of pixels that differ."""
        pixels = tab.page.evaluate(FRONT_PIXELS)
        if pixels is None:
            return None
        image = np.array(pixels, np.float64).reshape(SMALL_H, SMALL_W)
        return float((np.abs(up - image) > DIFFERENT).mean(axis=(1, 2)).min())

    live = [front_distance()]
    assert live[0] is not None and live[0] > FAR, f"the live feed already looks lifted: {live}"
    # The episode was recorded in the scene now loaded: the 3D view replays it too (the
    # target's frame, as sent to every tab). Its height is sampled on the server from the
    # click on: the page's feed lags the replay, and on a loaded run the replay had ended,
    # the target back on the table, by the time the page first showed it up.
    twin = app.app.robot.twin
    frame = app.app.dashboard.view._frames[twin.model.body(twin.target).id]
    rest = float(_objects(app)[twin.target][2])  # live: the target on the table
    heights: list[float] = []
    sampling = threading.Event()

    def sample_heights() -> None:
        while not sampling.wait(0.01):
            heights.append(float(frame.position[2]))

    sampler = threading.Thread(target=sample_heights, daemon=True)
    sampler.start()
    tab.click("Replay")
    progress = tab.page.get_by_role("button", name="Stop replay (", exact=False)
    progress.wait_for(state="visible", timeout=5_000)
    label = progress.inner_text().strip()

    seen: list[float] = []

    def shows_the_target_up() -> bool:
        d = front_distance()
        seen.append(-1.0 if d is None else d)
        return d is not None and d < NEAR

    _wait(shows_the_target_up, n / 10.0 + 5.0,
          lambda: f"the front feed to show {lifted.name} (differing pixels: live {live}, "
                  f"during the replay {[round(d, 4) for d in seen]})", interval=0.1)
    assert re.fullmatch(rf"Stop replay \(\d+/{n}\)", label), (
        f"the Replay button should count {lifted.name}'s {n} frames, says {label!r}")
    tab.see(f"replaying {lifted.name}")
    # The replay runs to its end: the button says Replay again, and the feed is live.
    tab.page.get_by_role("button", name="Replay", exact=True).wait_for(
        state="visible", timeout=(n / 10.0 + 10.0) * 1000)
    sampling.set()
    sampler.join(2)
    assert heights and max(heights) > rest + LIFT_HEIGHT, (
        f"the 3D view never showed the target up during the replay (rest z {rest:.3f}, "
        f"highest z {max(heights, default=float('nan')):.3f})")
    _wait(lambda: ((d := front_distance()) is not None and d > FAR), 5.0,
          "the live feed to come back after the replay")
    assert app.app.dashboard.player.error is None


def test_relabel_and_trash_a_saved_episode(app: RunningApp, tab: Tab) -> None:
    """Pick an older episode, relabel it, then move it to the trash: the file says the new
    outcome, then lies whole in <out>/trash/, and the dropdown no longer offers it."""
    from robograsp.data.layout import TRASH_DIR

    tab.choose("Outcome", "success")
    tab.start_recording()
    older = tab.stop_and_save()
    tab.choose("Outcome", "auto")
    tab.start_recording()
    newest = tab.stop_and_save()
    dropdown = tab.page.get_by_role("combobox", name="Episode")
    _wait(lambda: dropdown.input_value() == newest.name, 5.0, "the newest episode offered")
    tab.choose("Episode", older.name)
    tab.choose("Relabel as", "failure")
    tab.click("Relabel")
    tab.see(f"relabelled {older.name} failure")
    assert _success(older) is False
    with EpisodeReader(older) as reader:
        frames = len(reader)
    tab.click("Move to trash")
    tab.see(f"moved {older.name} to {TRASH_DIR}/")
    trashed = app.out / TRASH_DIR / older.name
    assert trashed.is_file() and not older.exists()
    with EpisodeReader(trashed) as reader:  # whole, with its new outcome
        assert len(reader) == frames and reader.meta.success is False
    _wait(lambda: dropdown.input_value() == newest.name, 5.0,
          "the dropdown to move to the newest episode")
    tab.page.get_by_role("combobox", name="Episode").click()
    offered = tab.page.get_by_role("option").all_inner_texts()
    tab.page.keyboard.press("Escape")
    assert older.name not in offered and newest.name in offered, offered
