"""Prompting on the dashboard: drag a box on the front camera image, or click a detection.

"Draw prompt" shows the front feed as an image plane in the 3D view (FEED_CENTER, one
millimetre per pixel, away from the twin) and points each viewer's camera straight at it;
while it is on, a drag on the canvas (viser rect-select) sets the prompt box and a click
inside a drawn detection adopts that box. Screen points become image pixels through
teleop_app/perception/prompt.py, so the stored box is in exact image pixels. The prompt
lives in the recording session (`RecordingSession.prompt`): shown on both feeds, stored
with the next episode of a prompted task, and reported in /api/status.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
import viser

from robograsp.errors import RoboGraspError
from teleop_app.perception.overlay import draw_prompt
from teleop_app.perception.prompt import (
    FeedPlane,
    PromptBox,
    PromptError,
    ViewCamera,
    prompt_at,
)

if TYPE_CHECKING:
    from robograsp.sim.twin import Twin


class PromptHolder(Protocol):
    """Where the prompt lives (the recording session) and the status line it writes."""

    @property
    def prompt(self) -> PromptBox | None: ...

    def set_prompt(self, prompt: PromptBox | None) -> None: ...

    def notify(self, text: str) -> None: ...


class HasTwin(Protocol):
    @property
    def twin(self) -> Twin: ...  # the task's class names and target

FEED_CENTER = np.array([0.3, 2.0, 1.0])  # [m], world; well clear of the arm and the table
FEED_WXYZ = np.array([np.sqrt(0.5), -np.sqrt(0.5), 0.0, 0.0])  # image x -> +x, y -> -z
METRES_PER_PX = 0.001
VIEW_FOV = np.deg2rad(40.0)
AIM_SHIFT = 0.15  # of the image width


class PromptView:
    def __init__(self, server: viser.ViserServer, holder: PromptHolder, robot: HasTwin,
                 width: int, height: int) -> None:
        self.server, self.holder, self.robot = server, holder, robot
        self.plane = FeedPlane.from_pose(FEED_CENTER, FEED_WXYZ, METRES_PER_PX, width, height)
        self.active = False
        self._feed: viser.ImageHandle | None = None
        self._boxes = np.zeros((0, 6))
        gui = server.gui
        with gui.add_folder("Prompt"):
            self.toggle = gui.add_button("Draw prompt", icon="crosshair",
                                         hint="drag a box on the front image, or click a "
                                              "detected item")
            twin = robot.twin
            names = list(twin.task.class_names)
            self.cls = gui.add_dropdown("Class", names, initial_value=twin.target
                                        if twin.target in names else names[0])
            clear = gui.add_button("Clear prompt", icon="x")
            self.md = gui.add_markdown("no prompt")
        self.toggle.on_click(lambda _: self.stop_drawing() if self.active else self.start())
        clear.on_click(lambda _: self._set(None))

    # --- mode ---------------------------------------------------------------------------
    def start(self) -> None:
        """Show the feed plane, aim every viewer at it, and take drags and clicks."""
        w, h = self.plane.width, self.plane.height
        self._feed = self.server.scene.add_image(
            "/prompt_feed", np.zeros((h, w, 3), np.uint8), w * METRES_PER_PX,
            h * METRES_PER_PX, format="png", position=FEED_CENTER, wxyz=FEED_WXYZ,
            cast_shadow=False, receive_shadow=False)
        for client in self.server.get_clients().values():
            self.aim(client)
        self.server.scene.on_rect_select()(self._on_rect)
        self.server.scene.on_click()(self._on_click)
        self.active = True
        self.toggle.label = "Done (back to 3D view)"

    def aim(self, client: viser.ClientHandle) -> None:
        """Point `client`'s camera straight at the feed, the image filling ~70 % of the
        view's height."""
        distance = self.plane.height * METRES_PER_PX / 0.7 / (2 * np.tan(VIEW_FOV / 2))
        # Looking a little right of the centre puts the image left of the GUI panel.
        look = FEED_CENTER + AIM_SHIFT * self.plane.width * METRES_PER_PX * self.plane.right
        with client.atomic():
            client.camera.up_direction = -self.plane.down
            client.camera.fov = VIEW_FOV
            client.camera.position = look - distance * self.plane.normal
            client.camera.look_at = look

    def stop_drawing(self) -> None:
        self.server.scene.remove_rect_select_callback(self._on_rect)
        self.server.scene.remove_click_callback(self._on_click)
        if self._feed is not None:
            self._feed.remove()
            self._feed = None
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position = (1.2, -0.9, 0.9)
                client.camera.look_at = (0.3, 0.0, 0.1)
        self.active = False
        self.toggle.label = "Draw prompt"

    # --- events -------------------------------------------------------------------------
    def pixel_of_screen(self, client: viser.ClientHandle,
                        screen: tuple[float, float]) -> tuple[float, float] | None:
        cam = client.camera
        view = ViewCamera(np.asarray(cam.position), np.asarray(cam.wxyz), float(cam.fov),
                          float(cam.aspect))
        return self.plane.pixel(*view.ray(screen))

    def _on_rect(self, event: viser.SceneRectSelectEvent) -> None:
        a = self.pixel_of_screen(event.client, event.screen_min)
        b = self.pixel_of_screen(event.client, event.screen_max)
        if a is None or b is None:
            self._note("drag on the image")
            return
        names = list(self.robot.twin.task.class_names)
        label = names.index(self.cls.value) if self.cls.value in names else 0
        self._guard(lambda: self._set(PromptBox.from_corners(
            a, b, label, self.plane.width, self.plane.height)))

    def _on_click(self, event: viser.SceneClickEvent) -> None:
        uv = self.plane.pixel(np.asarray(event.ray_origin), np.asarray(event.ray_direction))
        if uv is None:
            return
        prompt = prompt_at(self._boxes, uv[0], uv[1], self.plane.width, self.plane.height)
        if prompt is None:
            self._note(f"no detection at pixel ({uv[0]:.0f}, {uv[1]:.0f})")
            return
        self._guard(lambda: self._set(prompt))

    def _set(self, prompt: PromptBox | None) -> None:
        self.holder.set_prompt(prompt)
        if prompt is None:
            self.md.content = "no prompt"
            return
        names = self.robot.twin.task.class_names
        x0, y0, x1, y1 = prompt.pixels()
        name = names[prompt.cls] if 0 <= prompt.cls < len(names) else str(prompt.cls)
        self.md.content = (f"**{name}** ({prompt.source}) x {x0}..{x1}, y {y0}..{y1} px")
        if name in names:
            self.cls.value = name

    def _note(self, text: str) -> None:
        self.holder.notify(text)

    def _guard(self, action: callable[[], object]) -> None:  # type: ignore[valid-type]
        try:
            action()
        except (PromptError, RoboGraspError) as exc:
            self._note(f"prompt: {exc}")

    # --- updates (the dashboard's thread) -----------------------------------------------
    def show(self, image: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """The front image (boxes already drawn) with the prompt; updates the feed plane.
        boxes: the detections drawn on it (K, 6), the ones a click can adopt."""
        self._boxes = np.atleast_2d(np.asarray(boxes, np.float64)).reshape(-1, 6)
        image = draw_prompt(image, self.holder.prompt)
        if self._feed is not None:
            self._feed.image = image
        return image
